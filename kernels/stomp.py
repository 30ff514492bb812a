"""STOMP trajectory optimisation for the UR5 + hand (Kalakrishnan et al., ICRA 2011).

A trajectory is ``T`` joint-space waypoints (T, 6) rad from ``q_start`` to
``q_goal`` (both pinned: the goal pose constraint), initialised on the
straight line. Each of a fixed number of iterations (``lax.scan``, so one
compile serves every call of the same static sizes):

1. K noisy rollouts ``theta + eps_k`` with smooth noise ``eps ~ N(0, R^-1)``
   (``R = A^T A``, A the finite-difference acceleration matrix of the free
   waypoints; R^-1 scaled to a maximum of 1, then times the per-joint
   standard deviation, which decays geometrically per iteration), clipped
   into the joint limits (MoveIt's JointLimits noisy filter).
2. Per-waypoint state cost ``S_{k,i}`` of each rollout: collision of the arm
   and hand capsules with the table (world z = 0) and the scene cloud (hinge
   on a margin, m), a soft joint-limit margin (rad), an approach pose cost
   (flange orientation and approach-line deviation from the goal, ramped in
   over the last ``approach_steps`` waypoints) and the local acceleration cost.
3. Per-waypoint weights ``P_{k,i} = exp(-h (S_{k,i} - min_k) / (max_k - min_k))``
   normalised over k (stomp_core's convention; h = ``sensitivity``).
   stomp_core (ROS 1) fixes h = 10, the default here; MoveIt 2's
   ``stomp_moveit.yaml`` uses 0.5, which weighs rollouts almost evenly and
   suits its 1000-iteration budget, not a 40-iteration one.
4. Update ``theta += M (sum_k P_k * eps_k)``, M = R^-1 with every column
   scaled to a maximum of 1/N (the paper's smoothing projection), then clipped
   into the limits.

The noise-free trajectory is costed every iteration (as an extra rollout,
before that iteration's update) and the cheapest one seen is returned, so
the result never costs more than the straight line (iteration 0). Cost
units: smoothness is the integral of the squared joint acceleration over a
unit-duration trajectory (rad^2/s^3), collision is metres of margin
violation summed over capsules and waypoints, joint limits radians, pose
dimensionless; ``StompWeights`` scales each. The approach pose cost is the
paper's "pose constraint" (the hand stays aligned with the target while it
closes in); the pinned last waypoint is the goal pose itself.

Cost per iteration is ``(K + 2) * T`` arm configurations against ``P``
cloud points (brute force, 8 capsules each), so time grows linearly in P:
voxel-downsample the obstacle cloud to a few hundred points. float32 is the
intended working precision (about 3x faster than float64 here).

Limits: collisions are checked at waypoints (and, for the reported minimum
clearance, at the midpoints between them), not swept; no self-collision; the
scene cloud should exclude the grasp target (the hand must reach it) and the
table's own points (the plane covers them): mask them out with ``points_valid``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edgs_kernels.arm_collision import ArmCapsules, clearance_from_frames, frames_to_world
from edgs_kernels.ur5 import UR5_DH, UR5_Q_LOWER, UR5_Q_UPPER, URDH, safe_sqrt, ur5_fk, ur5_fk_frames


class StompConfig(NamedTuple):
    """Static sizes and schedule (hashable: pass as a static jit argument)."""

    num_timesteps: int = 40  # T waypoints, start and goal included (MoveIt's default 40)
    num_rollouts: int = 12  # K noisy rollouts per iteration
    num_iterations: int = 40  # fixed iteration count
    sensitivity: float = 10.0  # h of the exponentiated cost (stomp_core: 10; MoveIt 2 yaml: 0.5)
    noise_stddev: tuple[float, ...] = (0.35, 0.35, 0.35, 0.3, 0.3, 0.3)  # rad, peak per joint
    noise_decay: float = 0.95  # noise scale factor per iteration
    approach_steps: int = 8  # last waypoints that carry the approach pose cost


class StompWeights(NamedTuple):
    """Cost weights and margins (traced values: changing them does not recompile)."""

    smoothness: float = 0.02
    collision: float = 100.0
    joint_limits: float = 10.0
    pose: float = 1.0
    table_margin: float = 0.02  # m
    points_margin: float = 0.03  # m
    limit_margin: float = 0.05  # rad inside each joint limit
    pose_length: float = 0.05  # m, scale of the approach-line deviation


class StompScene(NamedTuple):
    """T_world_base: (4, 4) arm base (DH frame 0) in the world; points: (P, 3)
    obstacle cloud in the world (m); points_valid: (P,) bool mask."""

    T_world_base: jnp.ndarray
    points: jnp.ndarray
    points_valid: jnp.ndarray


class StompCosts(NamedTuple):
    """Weighted cost terms () and the minimum clearance () m (waypoints and midpoints)."""

    total: jnp.ndarray
    smoothness: jnp.ndarray
    collision: jnp.ndarray
    joint_limits: jnp.ndarray
    pose: jnp.ndarray
    min_clearance: jnp.ndarray


class StompResult(NamedTuple):
    """trajectory: (T, 6) rad; costs: StompCosts; collision_free: () bool
    (min clearance > 0); motion_cost: () rad; cost_history: (num_iterations,)
    total cost of the noise-free trajectory at each iteration."""

    trajectory: jnp.ndarray
    costs: StompCosts
    collision_free: jnp.ndarray
    motion_cost: jnp.ndarray
    cost_history: jnp.ndarray


def motion_cost(trajectory: jnp.ndarray) -> jnp.ndarray:
    """The paper's A_best criterion sqrt(sum_k |q_{k+1} - q_k|^2), rad; trajectory (T, 6)."""
    dq = jnp.diff(trajectory, axis=0)
    return safe_sqrt(jnp.sum(dq * dq))


def straight_line(q_start: jnp.ndarray, q_goal: jnp.ndarray, num_timesteps: int) -> jnp.ndarray:
    """Joint-space straight line (T, 6) from q_start (6,) to q_goal (6,)."""
    s = jnp.linspace(0.0, 1.0, num_timesteps, dtype=q_start.dtype)[:, None]
    return q_start[None] + s * (q_goal - q_start)[None]


def smoothing_matrices(num_free: int) -> tuple[np.ndarray, np.ndarray]:
    """(L, M), both (N, N) float64, for N free waypoints.

    L L^T = R^-1 / max(R^-1) (the noise covariance); M = R^-1 with each column
    scaled to a maximum of 1/N (the update projection).
    """
    A = -2.0 * np.eye(num_free) + np.eye(num_free, k=1) + np.eye(num_free, k=-1)
    R_inv = np.linalg.inv(A.T @ A)
    R_inv = 0.5 * (R_inv + R_inv.T)
    L = np.linalg.cholesky(R_inv / R_inv.max())
    M = R_inv / (num_free * R_inv.max(axis=0, keepdims=True))
    return L, M


def _approach_ramp(num_timesteps: int, approach_steps: int) -> np.ndarray:
    """(T,) weight of the pose cost: 0 before the approach, rising to 1 at the goal."""
    if approach_steps <= 0:
        return np.zeros(num_timesteps)
    i = np.arange(num_timesteps)
    return np.clip((i - (num_timesteps - 1 - approach_steps)) / approach_steps, 0.0, 1.0)


def _accel_cost(traj: jnp.ndarray) -> jnp.ndarray:
    """(T,) local smoothness 0.5 |q''|^2 dt at each waypoint (0 at the ends), unit duration."""
    n = traj.shape[0] - 1
    acc = traj[:-2] - 2.0 * traj[1:-1] + traj[2:]
    local = 0.5 * jnp.sum(acc * acc, axis=-1) * float(n) ** 3
    zero = jnp.zeros((1,), traj.dtype)
    return jnp.concatenate([zero, local, zero])


def _pose_cost(T_base_flange: jnp.ndarray, T_goal: jnp.ndarray, pose_length) -> jnp.ndarray:
    """() orientation + approach-line error of a flange pose (4, 4) against T_goal (4, 4)."""
    rot = 0.5 * jnp.sum((T_base_flange[:3, :3] - T_goal[:3, :3]) ** 2)  # 2 (1 - cos angle)
    d = T_base_flange[:3, 3] - T_goal[:3, 3]
    z = T_goal[:3, 2]
    along = jnp.dot(d, z)
    lateral = d - along * z
    ahead = jnp.maximum(along, 0.0)  # past the goal along the approach axis
    return rot + (jnp.sum(lateral * lateral) + ahead * ahead) / pose_length**2


def _waypoint_terms(q, scene: StompScene, capsules: ArmCapsules, weights: StompWeights, T_goal, lo, hi, dh):
    """Weighted terms (3,) = (collision, joint limits, pose before the ramp) and
    the minimum clearance () m of one waypoint q (6,)."""
    frames = ur5_fk_frames(q, dh)  # (7, 4, 4) in the base frame
    c_table, c_points = clearance_from_frames(frames_to_world(scene.T_world_base, frames), scene.points, scene.points_valid, capsules)
    coll = jnp.sum(jnp.maximum(weights.table_margin - c_table, 0.0) + jnp.maximum(weights.points_margin - c_points, 0.0))
    over = jnp.maximum(q - (hi - weights.limit_margin), 0.0) + jnp.maximum((lo + weights.limit_margin) - q, 0.0)
    pose = _pose_cost(frames[6], T_goal, weights.pose_length)
    clearance = jnp.minimum(jnp.min(c_table), jnp.min(c_points))
    return jnp.stack([weights.collision * coll, weights.joint_limits * jnp.sum(over), weights.pose * pose]), clearance


def _trajectory_terms(trajs, scene, capsules, weights, T_goal, ramp, lo, hi, dh):
    """Per-waypoint weighted terms (B, T, 4) = (smoothness, collision, joint limits,
    pose) and clearance (B, T) of trajectories (B, T, 6), one flat vmap over B * T."""
    B, T = trajs.shape[:2]
    flat = trajs.reshape(B * T, 6)
    terms, clear = jax.vmap(_waypoint_terms, in_axes=(0,) + (None,) * 7)(flat, scene, capsules, weights, T_goal, lo, hi, dh)
    terms = terms.reshape(B, T, 3) * jnp.stack([jnp.ones_like(ramp), jnp.ones_like(ramp), ramp], axis=-1)[None]
    smooth = weights.smoothness * jax.vmap(_accel_cost)(trajs)
    return jnp.concatenate([smooth[..., None], terms], axis=-1), clear.reshape(B, T)


def _midpoints(traj: jnp.ndarray) -> jnp.ndarray:
    """(T, 6) midpoints between the waypoints of traj (T, 6), the last one repeated."""
    mid = 0.5 * (traj[1:] + traj[:-1])
    return jnp.concatenate([mid, mid[-1:]], axis=0)


def _costs(term_sums: jnp.ndarray, min_clearance: jnp.ndarray) -> StompCosts:
    """StompCosts from summed terms (4,) and a clearance ()."""
    return StompCosts(jnp.sum(term_sums), term_sums[0], term_sums[1], term_sums[2], term_sums[3], min_clearance)


def _as_scene(scene: StompScene, dtype) -> StompScene:
    return StompScene(
        jnp.asarray(scene.T_world_base, dtype), jnp.asarray(scene.points, dtype).reshape(-1, 3), jnp.asarray(scene.points_valid, bool)
    )


def _limits(dtype, q_lower, q_upper):
    lo = jnp.asarray(UR5_Q_LOWER if q_lower is None else q_lower, dtype)
    hi = jnp.asarray(UR5_Q_UPPER if q_upper is None else q_upper, dtype)
    return lo, hi


def trajectory_costs(
    trajectory: jnp.ndarray,
    scene: StompScene,
    capsules: ArmCapsules,
    weights: StompWeights = StompWeights(),
    approach_steps: int = StompConfig().approach_steps,
    q_lower: jnp.ndarray | None = None,
    q_upper: jnp.ndarray | None = None,
    dh: URDH = UR5_DH,
) -> StompCosts:
    """STOMP's cost terms of any trajectory (T, 6) rad whose last waypoint is the goal.

    The minimum clearance also covers the midpoints between waypoints.
    """
    dtype = trajectory.dtype
    scene = _as_scene(scene, dtype)
    lo, hi = _limits(dtype, q_lower, q_upper)
    ramp = jnp.asarray(_approach_ramp(trajectory.shape[0], approach_steps), dtype)
    T_goal = ur5_fk(trajectory[-1], dh)
    both = jnp.stack([trajectory, _midpoints(trajectory)])
    terms, clear = _trajectory_terms(both, scene, capsules, weights, T_goal, ramp, lo, hi, dh)
    return _costs(jnp.sum(terms[0], axis=0), jnp.min(clear))


def _exp_weights(S: jnp.ndarray, sensitivity) -> jnp.ndarray:
    """(K, N) per-waypoint rollout weights from costs S (K, N), summing to 1 over K."""
    s_min, s_max = jnp.min(S, axis=0), jnp.max(S, axis=0)
    span = s_max - s_min
    span = jnp.where(span > 1e-8, span, 1.0)
    w = jnp.exp(-sensitivity * (S - s_min[None]) / span[None])
    return w / jnp.sum(w, axis=0, keepdims=True)


def stomp_plan(
    q_start: jnp.ndarray,
    q_goal: jnp.ndarray,
    key: jax.Array,
    scene: StompScene,
    capsules: ArmCapsules,
    config: StompConfig = StompConfig(),
    weights: StompWeights = StompWeights(),
    q_lower: jnp.ndarray | None = None,
    q_upper: jnp.ndarray | None = None,
    dh: URDH = UR5_DH,
) -> StompResult:
    """Optimise a trajectory from q_start (6,) to q_goal (6,) rad (both inside the limits).

    key: a JAX PRNG key; scene: StompScene; capsules: from
    ``arm_collision.ur5_capsules``. ``config`` is static under jit. Batch over
    goals with ``stomp_plan_goals`` (or ``jax.vmap``).
    """
    dtype = q_start.dtype
    q_goal = jnp.asarray(q_goal, dtype)
    T, K, n_iter = config.num_timesteps, config.num_rollouts, config.num_iterations
    N = T - 2
    scene = _as_scene(scene, dtype)
    lo, hi = _limits(dtype, q_lower, q_upper)
    L_np, M_np = smoothing_matrices(N)
    L, M = jnp.asarray(L_np, dtype), jnp.asarray(M_np, dtype)
    sigma = jnp.asarray(config.noise_stddev, dtype)
    ramp = jnp.asarray(_approach_ramp(T, config.approach_steps), dtype)
    T_goal = ur5_fk(q_goal, dh)

    def full(theta):  # (..., N, 6) -> (..., T, 6)
        shape = theta.shape[:-2] + (1, 6)
        return jnp.concatenate([jnp.broadcast_to(q_start, shape), theta, jnp.broadcast_to(q_goal, shape)], axis=-2)

    def step(carry, xs):
        theta, best = carry  # best = (theta (N, 6), cost (), term sums (4,), clearance ())
        z, scale = xs  # (K, N, 6) standard normal, (6,) noise scale of this iteration
        noise = jnp.einsum("ij,kjd->kid", L, z) * scale[None, None]
        noisy = jnp.clip(theta[None] + noise, lo[None, None], hi[None, None])  # (K, N, 6)
        eps = noisy - theta[None]
        current = full(theta)
        # K noisy rollouts, the noise-free trajectory, and its midpoints (only their clearance is used).
        trajs = jnp.concatenate([full(noisy), current[None], _midpoints(current)[None]], axis=0)
        terms, clear = _trajectory_terms(trajs, scene, capsules, weights, T_goal, ramp, lo, hi, dh)
        S = jnp.sum(terms, axis=-1)  # (K + 2, T)
        P = _exp_weights(S[:K, 1:-1], config.sensitivity)  # (K, N)
        update = M @ jnp.einsum("kn,knd->nd", P, eps)
        now = (theta, jnp.sum(S[K]), jnp.sum(terms[K], axis=0), jnp.min(clear[K:]))
        best = jax.tree.map(lambda a, b: jnp.where(now[1] < best[1], a, b), now, best)
        return (jnp.clip(theta + update, lo[None], hi[None]), best), now[1]

    # One flat draw for all iterations: XLA compiles a 1-D threefry draw ~10x faster than a 4-D one.
    z_all = jax.random.normal(key, (n_iter * K * N * 6,), dtype).reshape(n_iter, K, N, 6)
    scales = sigma[None] * (jnp.asarray(config.noise_decay, dtype) ** jnp.arange(n_iter, dtype=dtype))[:, None]
    theta0 = straight_line(q_start, q_goal, T)[1:-1]
    best0 = (theta0, jnp.asarray(jnp.inf, dtype), jnp.zeros(4, dtype), jnp.asarray(0.0, dtype))
    (_, best), history = jax.lax.scan(step, (theta0, best0), (z_all, scales))
    traj = full(best[0])
    costs = _costs(best[2], best[3])
    return StompResult(traj, costs, costs.min_clearance > 0.0, motion_cost(traj), history)


def stomp_plan_goals(
    q_start: jnp.ndarray,
    q_goals: jnp.ndarray,
    key: jax.Array,
    scene: StompScene,
    capsules: ArmCapsules,
    config: StompConfig = StompConfig(),
    weights: StompWeights = StompWeights(),
    q_lower: jnp.ndarray | None = None,
    q_upper: jnp.ndarray | None = None,
    dh: URDH = UR5_DH,
    sequential: bool = False,
) -> StompResult:
    """``stomp_plan`` for G goals q_goals (G, 6) at once; every field gains a leading G axis.

    Goal g uses ``jax.random.split(key, G)[g]``. The goals are vmapped;
    ``sequential=True`` (static) runs them one after another with
    ``lax.map`` instead, same results, which is faster on a CPU in float64
    (vmap's wider temporaries; in float32 the two are on par).
    """
    keys = jax.random.split(key, q_goals.shape[0])
    plan = lambda qg, k: stomp_plan(q_start, qg, k, scene, capsules, config, weights, q_lower, q_upper, dh)  # noqa: E731
    if sequential:
        return jax.lax.map(lambda args: plan(*args), (q_goals, keys))
    return jax.vmap(plan)(q_goals, keys)
