"""The EDGS grasp policy in one call: ``plan_grasp`` (DGCG + DGR).

The stages, as in the paper and ``design.md``; each is one call and timed:

    target     = prepare_target(depth, K, T, mask | cloud)      # cloud, normals, closed SDF, centre
    features   = extract_features(mask, depth, K, T)            # skeleton, C*, PCA -> V
    nominal    = nominal_pose(features, target)                 # pinch axis D aligned with V
    affordance = K_o of D (close the fingers at D, score)       # covariance ~ I / K_o
    candidates = sample N poses ~ N(D, Σ/K_o), close, score     # 12-D actions, epsilon, force closure
    refined    = (optional) gradient descent of the near misses   # kernels.refine_grasps, closed again
    ranked     = feasible force closure, by epsilon, reachable  # arm clear of the neighbours first
                                                                # (optionally verified in simulation)
    motions    = IK + STOMP for the top 3                       # motion cost sqrt(sum |dq|^2)
    best       = best-ranked within motion_slack of the cheapest # A_best (0: the paper's argmin)

Shapes are static for a given ``PlannerConfig``: one compile serves every
object and request (the field has a fixed node count, the obstacle cloud a
fixed size), except that the nominal-pose search of a wide upright, a low or a
crowded target (``dgcg.top_search``) has two more modes: a second compile of that stage.
The persistent compilation cache keeps the compiled programs across
processes.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edgs_jax import robots
from edgs_jax.arm_model import wrist_points
from edgs_jax.dgcg import CROWD_RADIUS, Target, clutter_points, crowded, nominal_modes, prepare_target
from edgs_jax.dgr import (
    ARM_CHECKED,
    ARM_CLUTTER_MARGIN,
    CLUTTER_POINTS,
    CLUTTER_VOXEL,
    Motions,
    arm_clutter_clearance,
    check_order,
    choose_best,
    home_configuration,
    lift_continuous,
    padded_cloud,
    plan_motions,
    reachable,
    scene_obstacles,
)
from edgs_jax.errors import InputError, NoGraspError, UnreachableError
from edgs_jax.features import ObjectFeatures, extract_features
from edgs_jax.objects.materials import MATERIALS
from edgs_jax.scene import UR5_BASE_POSE
from edgs_jax.sim import LIFT_HEIGHT, PREGRASP_MARGIN
from edgs_jax.verify.protocol import shift_bend
from edgs_jax.tabletop_field import clutter_field
from edgs_kernels.candidates import affordance, evaluate_batch
from edgs_kernels.clutter import approach_table_clearance, clutter_clearance
from edgs_kernels.closing import placed_field
from edgs_kernels.hand_points import hand_points
from edgs_kernels.refine import Clutter, grasp_energy, refine_grasps
from edgs_kernels.rotations import mat_to_rotvec, quat_to_mat, rotvec_to_mat
from edgs_kernels.sampling import sample_wrist_poses
from edgs_kernels.stomp import StompConfig

DEFAULT_MU = 0.5  # friction when neither mu nor a material is given (plastic)
# m between the hand's sample points in the clutter check: coarser than the closing's 3 mm (the
# check keeps a 5 mm margin and samples the approach every 2 cm; a flat neighbour is seen exactly).
CLEARANCE_SPACING = 0.008


def default_base_pose() -> np.ndarray:
    """T_world_base (4, 4) of the UR5 in the default table scene."""
    pos, quat = UR5_BASE_POSE
    T = np.eye(4)
    T[:3, :3] = np.asarray(quat_to_mat(jnp.asarray(quat, dtype=float)))
    T[:3, 3] = pos
    return T


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of ``plan_grasp`` (hashable; the sizes are static under jit).

    num_candidates: N wrist poses sampled around D (even). sigma: base
    standard deviations of the sampling at K_o = 1, 3 in metres then 3 in
    radians, about the nominal hand axes. thumb_spread: the thumb's pre-shape
    rotation (h[5]) is sampled uniformly this far either side of D's. num_edges, torsion (m):
    friction cone edges and the soft-finger coefficient. min_active: fingers
    a candidate must touch with. max_penetration: m, into the object or the
    table. closing_steps, closing_refine: the closing kernel's grid and
    bisection steps. table_stop: a closing finger also stops where it has pressed
    ``max_penetration`` into the table (inactive there: ``kernels.close_hand``) instead of curling
    through it, so a low target's grasp is not rejected for a finger that misses it. table_guard: each
    sampled pose is first raised clear of the table and its guarded approach stops at the table as well
    as at the object (``kernels.evaluate_candidate``; on by default: the plain planner, seed 0, won 5
    single-object attempts and lost none with it, application 6 won and 4 lost, object by object 49.4%
    -> 51.2%). field_nodes: the target field's nodes per axis.
    approach_travel: m of the guarded approach either side of each sampled
    pose (the hand slides along its palm normal until it first touches);
    approach_standoff: m it then stops short of that touch.
    pregrasp_distance: m the wrist backs off along the approach before the
    final straight move. nominal_tries: how many nominal poses (the best
    of distinct mode/pinch-direction groups) are sampled about in turn until
    one yields force closure the UR5 can reach (with a ``verifier``, at least
    ``verify_modes``). clutter_margin: m the hand and wrist keep from the
    other objects along that approach and when closed, table_margin: m the
    open hand keeps above the table on that approach (``kernels.clutter``);
    clutter_sweep: samples of the approach it checks. crowd_radius: m; a target with another
    object's point this close (horizontally) is also searched from straight above
    (``dgcg.crowded``; 0: only wide upright and low targets are). lift: m the wrist must be able to rise
    straight up from the grasp on the same IK branch (default ``sim.LIFT_HEIGHT``, the
    execution's and the lift check's; 0: not checked).
    top_k: candidates given to motion planning. motion_slack: A_best is the best-ranked
    collision-free one of them whose motion cost is within this fraction of the cheapest
    (0: the paper's argmin of the motion cost; ``dgr.choose_best``); where a ``verifier``
    passed some, it is chosen among those only (they rank first).
    verify_top: how many ranked candidates a ``verifier`` checks (if given).
    verify_modes: how many nominal modes are sampled and checked in turn while
    none of a mode's checked candidates passes the ``verifier`` (1: only the first), or
    while none of the verified ones' planned motions passes the ``path_check``.
    verify_feasible: with a ``verifier``, where no force-closure candidate of any mode passes it
    (with a ``path_check``: none whose planned motion passes that), each sampled mode's best
    ``verify_top`` feasible candidates outside force closure (by epsilon, reachable) are checked
    in turn, the modes in search order; the first mode with one that passes (and whose motion
    passes the ``path_check``) is chosen. Default False: force closure only, as the paper's DGR
    (the simulation, not the wrench model, then says that a grasp holds).
    require_verified: with a ``verifier``, raise NoGraspError where nothing passed it (and,
    with a ``path_check``, where no planned motion passed that) instead of returning the
    best-ranked unchecked plan (default False: that plan is returned, ``verified`` says so).
    (A ``path_check`` given to ``plan_grasp`` runs on the planned top k: ``dgr.check_order``.)
    refine_steps: gradient steps of ``kernels.refine_grasps`` on each mode's ``refine_count`` best
    candidates that are not clear force closure (blocked force closure first, then feasible, then
    the rest, by epsilon), every finger drawn onto the surface and the hand out of the clutter
    margin; each refined pose is closed and scored again by the same kernel (no approach slide)
    and joins the mode's candidates (0: off). refine_rate: its Adam learning rate, in
    ``kernels.refine.ACTION_SCALE`` units.
    """

    num_candidates: int = 1024
    sigma: tuple[float, ...] = (0.01, 0.01, 0.015, 0.3, 0.12, 0.12)
    thumb_spread: float = 0.2
    num_edges: int = 8
    torsion: float = 0.02
    min_active: int = 2
    max_penetration: float = 0.003
    closing_steps: int = 24
    closing_refine: int = 5
    table_stop: bool = True
    table_guard: bool = True
    field_nodes: int = 40
    pregrasp_distance: float = 0.08
    approach_travel: float = 0.03
    approach_standoff: float = 0.005
    clutter_margin: float = 0.005
    table_margin: float = 0.0
    clutter_sweep: int = 5
    crowd_radius: float = CROWD_RADIUS
    nominal_tries: int = 3
    lift: float = LIFT_HEIGHT
    top_k: int = 3
    motion_slack: float = 0.25
    verify_top: int = 16
    verify_modes: int = 1
    verify_feasible: bool = False
    require_verified: bool = False
    stomp: StompConfig = StompConfig()
    refine_steps: int = 0
    refine_count: int = 64
    refine_rate: float = 0.5

    def __post_init__(self):
        if self.refine_steps < 0 or (self.refine_steps and not 1 <= self.refine_count <= self.num_candidates):
            raise InputError(f"refine_steps must be >= 0 and refine_count in [1, num_candidates]; got "
                             f"{self.refine_steps}, {self.refine_count}")
        if self.verify_modes < 1:
            raise InputError(f"verify_modes must be >= 1 (1: only the first mode), got {self.verify_modes}")
        if not self.motion_slack >= 0:
            raise InputError(f"motion_slack must be >= 0 (0: the paper's argmin of the motion cost), got {self.motion_slack}")
        if not self.lift >= 0:
            raise InputError(f"lift must be >= 0 m (0: the lift is not checked), got {self.lift}")
        if not self.crowd_radius >= 0:
            raise InputError(f"crowd_radius must be >= 0 m (0: crowding never adds the top modes), "
                             f"got {self.crowd_radius}")


class _Mode(NamedTuple):
    """One sampled nominal mode inside ``plan_grasp``: the evaluated candidates and their clearance."""

    batch: object
    affordance: float
    nominal: np.ndarray
    pivot: np.ndarray
    clearance: np.ndarray
    table_clearance: np.ndarray
    blocked: np.ndarray


@dataclass(eq=False)
class GraspPlan:
    """The result of ``plan_grasp``.

    action: (12,) A_best = [wrist position (3) m, rotation vector (3), h (6)],
    world. candidates: (N, 12) every sampled action (N + refine_count with refinement). epsilon: (N,) signed.
    force_closure: (N,) bool (feasible force closure). feasible: (N,) bool.
    top3: (k, 12) the actions given to motion planning, best epsilon first;
    top3_index: (k,) their rows in ``candidates``; best: index into top3.
    trajectory: (T, 6) UR5 joints of A_best, q_current -> pre-grasp -> grasp;
    approach_index: first waypoint of the straight approach. motion_cost:
    (k,) rad. q_current: (6,). affordance: K_o. nominal: (6,) pose D;
    pivot: (3,) its grasp point in the hand frame (the sampling turns about it).
    contacts, contact_normals: (N, 5, 3) world (inward normals),
    contact_active: (N, 5), of every candidate (fingers little..index, thumb).
    opposition, normal_balance: (N,) the contacts' descriptors (``kernels.intersection``).
    palm_active: (N,) the palm touches (a passive sixth contact in the wrench set).
    clearance: (N,) m, least distance of the hand (and the wrist behind it)
    from the other objects over the final approach and at the closed grasp;
    table_clearance: (N,) m, its least height above the table on the
    approach (feasible needs clutter_margin and table_margin).
    features, target: the DGCG inputs. verified: (verify_top,) bool verdicts of
    the ``verifier`` on the chosen mode's best ranked candidates (None without
    one). path_verified: (k,) int8 verdicts of the ``path_check`` on the top k's
    planned motions, 1 passed, 0 failed, -1 not checked (None without one).
    timings: stage -> seconds.
    """

    action: np.ndarray
    candidates: np.ndarray
    epsilon: np.ndarray
    force_closure: np.ndarray
    feasible: np.ndarray
    top3: np.ndarray
    top3_index: np.ndarray
    best: int
    trajectory: np.ndarray
    approach_index: int
    motion_cost: np.ndarray
    collision_free: np.ndarray
    q_current: np.ndarray
    affordance: float
    nominal: np.ndarray
    pivot: np.ndarray
    contacts: np.ndarray
    contact_normals: np.ndarray
    contact_active: np.ndarray
    opposition: np.ndarray
    normal_balance: np.ndarray
    palm_active: np.ndarray
    clearance: np.ndarray
    table_clearance: np.ndarray
    mu: float
    features: ObjectFeatures
    target: Target
    verified: np.ndarray | None = None
    path_verified: np.ndarray | None = None
    timings: dict = field(default_factory=dict)

    @property
    def best_epsilon(self) -> float:
        """Epsilon of the chosen action."""
        return float(self.epsilon[self.top3_index[self.best]])


@functools.lru_cache(maxsize=8)
def _candidates_fn(num_edges: int, min_active: int, steps: int, refine: int, table_stop: bool,
                   table_guard: bool):
    """jit(field, poses (N, 6), h_pre (N, 6), mu, center, L, max_penetration, torsion, travel) -> Candidate batch."""
    hand = robots.inspire_hand()
    points = hand_points(hand)

    def run(field, poses, h_pre, mu, center, scale, max_penetration, torsion, travel, standoff):
        return evaluate_batch(hand, points, placed_field(field), poses, h_pre, mu, center, scale,
                              max_penetration, torsion, travel, standoff, num_edges, min_active, steps, refine,
                              table_stop, table_guard)

    return jax.jit(run)


@functools.lru_cache(maxsize=4)
def _refine_fn(steps: int, num_edges: int, n_sweep: int):
    """jit(target field, clutter field, actions (R, 12), palm_active (R,), mu, center, L, torsion, margin,
    approach, rate) -> refined actions (R, 12): every finger drawn onto the surface, the penetration
    and clutter terms on the clearance check's points and the wrist, the approach with the execution's
    pre-shape (``sim.PREGRASP_MARGIN``)."""
    hand = robots.inspire_hand()
    points = hand_points(hand)
    coarse = hand_points(hand, capsule_spacing=CLEARANCE_SPACING, box_spacing=2 * CLEARANCE_SPACING)
    wrist = wrist_points()

    def run(field, cfield, actions, palm, mu, center, scale, torsion, margin, approach, rate):
        scene, every = placed_field(field), jnp.ones(len(points.closing), bool)
        clutter = Clutter(cfield, margin, approach, PREGRASP_MARGIN, wrist)

        def energy(action, palm_active):
            return grasp_energy(hand, points, scene, action, every, palm_active, mu, center, scale,
                                torsion, clutter, body_points=coarse, num_edges=num_edges, n_sweep=n_sweep)

        return refine_grasps(energy, actions, palm, steps=steps, learning_rate=rate).actions

    return jax.jit(run)


def _refine_order(c, clear: np.ndarray, count: int) -> np.ndarray:
    """(count,) rows of a batch to refine: not clear force closure; blocked force closure, then feasible,
    then the rest, each by epsilon."""
    eps = np.asarray(c.epsilon, dtype=float)
    fc, feas = np.asarray(c.force_closure), np.asarray(c.feasible)
    score = np.where(fc & clear, -np.inf, np.where(fc, 20.0 + eps, np.where(feas, 10.0 + eps, eps)))
    return np.argsort(-score, kind="stable")[:count]


def _concat(a, b):
    """Two candidate batches (or arrays) as one, a's rows first."""
    return jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a, b)


def open_preshape(h: jax.Array) -> jax.Array:
    """The open pre-shape a refined action (..., 6) is closed again from: bending DOFs 0, h's thumb rotation."""
    return jnp.zeros_like(h).at[..., 5].set(h[..., 5])


def approach_preshape(h: jax.Array) -> jax.Array:
    """The hand the execution approaches with, for h (..., 6): the bending DOFs ``sim.PREGRASP_MARGIN``
    more open (clipped at 0), the thumb rotation as in h."""
    return shift_bend(h, -PREGRASP_MARGIN)


@functools.lru_cache(maxsize=4)
def _clearance_fn(n_sweep: int):
    """jit(clutter field, actions (N, 12), approach m) -> (N,) clearance from the other objects, (N,) height
    above the table on the approach; the approach with the execution's pre-shape (``sim.PREGRASP_MARGIN``)."""
    hand = robots.inspire_hand()
    points = hand_points(hand, capsule_spacing=CLEARANCE_SPACING, box_spacing=2 * CLEARANCE_SPACING)
    wrist = wrist_points()

    def one(field, action, approach):
        h = action[6:]
        h_open = approach_preshape(h)
        objects = clutter_clearance(hand, points, field, action[:6], h_open, h, approach, n_sweep, wrist)
        table = approach_table_clearance(hand, points, action[:6], h_open, approach, n_sweep, wrist)
        return objects, table

    return jax.jit(jax.vmap(one, in_axes=(None, 0, None)))


def _clear(clearances, config) -> np.ndarray:
    """(N,) bool: clear of the other objects by ``clutter_margin`` and above the table on the approach."""
    objects_m, table_m = (np.asarray(a) for a in clearances)
    return (objects_m >= config.clutter_margin) & (table_m >= config.table_margin)


def _with_clearance(c, clear):
    """The candidate batch with feasibility (and so force closure) also requiring clearance (N,) bool."""
    return c._replace(feasible=c.feasible & clear, force_closure=c.force_closure & clear)


@functools.lru_cache(maxsize=4)
def _sample_fn(num_samples: int):
    def run(key, p, R, pivot, sigma, k_o, lo, hi):
        k_pose, k_thumb = jax.random.split(key)
        poses = sample_wrist_poses(k_pose, p, R, pivot, sigma, k_o, num_samples)
        thumb = jax.random.uniform(k_thumb, (num_samples,), poses.dtype, lo, hi)
        h_pre = jnp.zeros((num_samples, 6), poses.dtype).at[:, 5].set(thumb)
        return poses, h_pre

    return jax.jit(run)


@functools.lru_cache(maxsize=4)
def _motions_fn(distance: float, stomp: StompConfig):
    return jax.jit(functools.partial(plan_motions, distance=distance, stomp=stomp))


_reachable = jax.jit(reachable, static_argnums=2)
LIFT_CHUNK = 128  # force-closure candidates per lift check (padded: one compile)
_lift_continuous = jax.jit(lift_continuous, static_argnums=(3, 4))
_arm_clutter_clearance = jax.jit(arm_clutter_clearance, static_argnums=3)


def lift_reachable(actions: np.ndarray, indices: np.ndarray, q_current, T_world_base, config: PlannerConfig
                   ) -> np.ndarray:
    """(N,) bool: ``dgr.lift_continuous`` of actions (N, 12) at ``indices`` (the rest False), in padded
    chunks of ``LIFT_CHUNK`` (a fixed shape: one compile)."""
    f32 = jnp.float32
    ok = np.zeros(len(actions), bool)
    for start in range(0, len(indices), LIFT_CHUNK):
        chunk = indices[start:start + LIFT_CHUNK]
        ok[chunk] = np.asarray(_lift_continuous(
            jnp.asarray(actions[np.resize(chunk, LIFT_CHUNK)], f32), jnp.asarray(q_current, f32),
            jnp.asarray(T_world_base, f32), config.pregrasp_distance, config.lift))[: len(chunk)]
    return ok


def _palm_x() -> float:
    hand = robots.inspire_hand()
    return float(np.asarray(hand.site_pos)[hand.site_names.index("palm"), 0])


# The nominal-pose search (paper: the workspace/object intersection at D): around every mode,
# offsets of the grasp point along the approach (hand x) and the fingers (hand z), both pinch
# directions, three thumb rotations.
_GRID_X = (0.0,)  # the guarded approach searches along the palm normal
_GRID_Z = (-0.04, -0.02, 0.0, 0.02, 0.04)
_GRID_THUMB = (0.2, 0.45, 0.7, 0.95)
_GROUP_ROWS = len(_GRID_X) * len(_GRID_Z) * len(_GRID_THUMB)  # grid rows of one (mode, pinch direction)


def _nominal_grid(modes):
    """(poses (G, 6), h_pre (G, 6), pivots (G, 3)) of the nominal-pose search; flips turn about the pivot.

    A row's pivot is its grasp point in the hand frame: the point that sits
    at the grasp centre when the row's offset is undone.
    """
    frames = [(p + R @ g, R_k, g) for p, R, g in modes for R_k in (R, R * _FLIP)]
    rotvecs = np.asarray(_rotvecs(jnp.asarray(np.stack([R_k for _, R_k, _ in frames]))), dtype=float)
    poses, pre, pivots = [], [], []
    for (grasp_point, R_k, g), r_k in zip(frames, rotvecs):
        for dx in _GRID_X:
            for dz in _GRID_Z:
                offset = np.array([dx, 0.0, dz])
                for thumb in _GRID_THUMB:
                    poses.append(np.concatenate([grasp_point + R_k @ (offset - g), r_k]))
                    pre.append(np.array([0.0, 0.0, 0.0, 0.0, 0.0, thumb]))
                    pivots.append(g - offset)
    return np.stack(poses), np.stack(pre), np.stack(pivots)


_FLIP = np.array([1.0, -1.0, -1.0])  # kernels.flip_pinch on a NumPy R: the pinch axis reversed about x
_rotvecs = jax.jit(jax.vmap(mat_to_rotvec))  # (M, 3, 3) -> (M, 3), one dispatch for the whole grid


def _thumb_range(best: float, config) -> tuple[float, float]:
    """The sampled thumb rotations: ``config.thumb_spread`` either side of the search's best, in [0, 1]."""
    return max(best - config.thumb_spread, 0.0), min(best + config.thumb_spread, 1.0)


def _grid_score(c) -> np.ndarray:
    """Order of the search: force closure by epsilon, then feasible by epsilon, then touching fingers."""
    eps = np.asarray(c.epsilon, dtype=float)
    fc, feas = np.asarray(c.force_closure), np.asarray(c.feasible)
    return np.where(fc, 10.0 + eps, np.where(feas, eps, -10.0 + np.asarray(c.num_active) / 5.0))


def _resolve_mu(mu, material) -> float:
    if mu is not None:
        mu = float(mu)
        if not 0.0 <= mu < 5.0:
            raise InputError(f"mu must lie in [0, 5), got {mu}")
        return mu
    if material is None:
        return DEFAULT_MU
    if material not in MATERIALS:
        raise InputError(f"unknown material {material!r}; known: {sorted(MATERIALS)}")
    return float(MATERIALS[material].mu)


class _Clock:
    def __init__(self):
        self.timings, self._t = {}, time.perf_counter()

    def lap(self, name: str, *arrays) -> None:
        jax.block_until_ready(arrays)
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self._t  # a stage lapped again adds up
        self._t = now


def plan_grasp(
    depth,
    K,
    T_world_camera,
    mask=None,
    *,
    cloud=None,
    mu: float | None = None,
    material: str | None = None,
    q_current=None,
    T_world_base=None,
    obstacles=None,
    config: PlannerConfig = PlannerConfig(),
    seed: int = 0,
    verifier: Callable[[np.ndarray], np.ndarray] | None = None,
    clutter=None,
    path_check: Callable[[np.ndarray, int, np.ndarray], bool] | None = None,
) -> GraspPlan:
    """The best 12-D grasp action of the target, and the UR5 trajectory reaching it.

    depth: (H, W) metres along camera z (0 = no return). K: (3, 3) intrinsics.
    T_world_camera: (4, 4) camera pose, OpenCV axes, in a world frame whose
    z = 0 plane is the table. mask: (H, W) bool target mask; or cloud:
    (points (n, 3), normals (n, 3)) of the target in the world. mu: friction,
    or material: a name in ``edgs_jax.objects.MATERIALS`` (default plastic).
    q_current: (6,) current UR5 joints (default: a home pose above the table).
    T_world_base: (4, 4) UR5 base (DH frame 0) in the world (default: the
    table scene's). obstacles: optional (points (P, 3), valid (P,)) scene
    cloud for STOMP (default: the depth image above the table, the target
    included: the transfer to the pre-grasp stays clear of it). clutter:
    optional (m, 3) world points of the other objects the hand must keep
    clear of (default: the depth image above the table outside the target
    mask). verifier: optional callable actions (k, 12) -> success (k,) bool
    run on the best ``config.verify_top`` ranked candidates before the top 3
    are taken (simulation in the loop). path_check: optional callable
    (waypoints (W, 6), approach_index, action (12,)) -> bool run on the top k's
    planned motions after motion planning, A_best first (``dgr.check_order``):
    the first that passes becomes A_best; where none of a verified mode's
    does, the later modes with verified candidates (up to ``verify_modes``)
    are planned and checked in turn, and if none passes, the first A_best
    stays (e.g. ``twin.LiftTwin.run_plan``, the whole motion simulated). Deterministic for a given ``seed``.
    Raises InputError (bad input), NoGraspError (no feasible force-closure
    candidate; carries the best epsilon), UnreachableError (out of reach).
    """
    clock = _Clock()
    mu = _resolve_mu(mu, material)
    T_world_base = default_base_pose() if T_world_base is None else np.asarray(T_world_base, float)
    q_current = home_configuration(T_world_base) if q_current is None else np.asarray(q_current, float)
    if q_current.shape != (6,) or not np.isfinite(q_current).all():
        raise InputError(f"q_current must be 6 finite joint angles (rad), got {q_current.shape}")
    if config.num_candidates < 2 or config.num_candidates % 2:
        raise InputError(f"num_candidates must be even and >= 2, got {config.num_candidates}")
    target = prepare_target(depth, K, T_world_camera, mask, cloud, config.field_nodes)
    clock.lap("target")
    features = extract_features(target.mask, target.depth, K, T_world_camera, points=target.solid)
    clock.lap("features")
    clutter = clutter_points(depth, K, T_world_camera, target.mask) if clutter is None else np.asarray(clutter, float)
    if clutter.ndim != 2 or clutter.shape[1] != 3 or not np.isfinite(clutter).all():
        raise InputError(f"clutter must be finite (m, 3) world points, got shape {clutter.shape}")
    cfield = clutter_field(clutter, target.center)
    clearance = _clearance_fn(config.clutter_sweep)
    approach = jnp.asarray(config.pregrasp_distance, jnp.float32)

    modes = nominal_modes(features, target, T_world_base[:3, 3], _palm_x(),
                          crowd=crowded(target, clutter, config.crowd_radius))
    evaluate = _candidates_fn(config.num_edges, config.min_active, config.closing_steps, config.closing_refine,
                              config.table_stop, config.table_guard)
    f32 = jnp.float32
    common = (jnp.asarray(mu, f32), jnp.asarray(target.center, f32), jnp.asarray(target.torque_scale, f32))
    limits = (jnp.asarray(config.max_penetration, f32), jnp.asarray(config.torsion, f32),
              jnp.asarray(config.approach_travel, f32), jnp.asarray(config.approach_standoff, f32))
    grid, h_grid, pivots = _nominal_grid(modes)
    at_grid = evaluate(target.field, jnp.asarray(grid, f32), jnp.asarray(h_grid, f32), *common, *limits)
    at_grid = _with_clearance(at_grid, _clear(clearance(cfield, at_grid.action, approach), config))
    key = jax.random.PRNGKey(seed)
    k_sample, k_motion = jax.random.split(key)
    # Sampling about the best nominal pose D; where it yields no force closure, or none the UR5 can
    # reach, about the best pose of the next (mode, pinch direction) group, up to ``nominal_tries``
    # (same shapes: no recompile).
    group = np.arange(len(grid)) // _GROUP_ROWS
    order_d, seen = [], set()
    for i in np.argsort(-_grid_score(at_grid), kind="stable"):
        if group[i] not in seen:
            seen.add(group[i])
            order_d.append(int(i))
    clock.lap("affordance", at_grid.epsilon)
    def sample_mode(attempt: int, best_d: int) -> _Mode:
        """Candidates sampled about grid row best_d (a nominal D), evaluated, with their clearance."""
        p_d, R_d = grid[best_d, :3], np.asarray(rotvec_to_mat(jnp.asarray(grid[best_d, 3:])))
        k_o = float(affordance(jax.tree.map(lambda a, i=best_d: a[i], at_grid)))
        poses, h_pre = _sample_fn(config.num_candidates)(
            jax.random.fold_in(k_sample, attempt) if attempt else k_sample, jnp.asarray(p_d, f32),
            jnp.asarray(R_d, f32), jnp.asarray(pivots[best_d], f32), jnp.asarray(config.sigma, f32),
            jnp.asarray(k_o, f32), *(jnp.asarray(v, f32) for v in _thumb_range(h_grid[best_d, 5], config)),
        )
        batch = evaluate(target.field, poses, h_pre, *common, *limits)
        objects_m, table_m = (np.asarray(a, dtype=float) for a in clearance(cfield, batch.action, approach))
        clear = _clear((objects_m, table_m), config)
        if config.refine_steps > 0:
            # The near misses descend the grasp energy; their poses are closed again by the same kernel
            # (no approach slide: the descent chose the depth) and join the mode as rows N.. of the batch.
            clock.lap("candidates", batch.epsilon)
            rows = _refine_order(batch, clear, config.refine_count)
            refined = _refine_fn(config.refine_steps, config.num_edges, config.clutter_sweep)(
                target.field, cfield, batch.action[rows], batch.closing.palm_active[rows], *common,
                jnp.asarray(config.torsion, f32), jnp.asarray(config.clutter_margin, f32), approach,
                jnp.asarray(config.refine_rate, f32))
            pre = open_preshape(refined[:, 6:])
            max_penetration, torsion = limits[:2]
            no_slide = (jnp.zeros((), f32), jnp.zeros((), f32))  # travel, standoff
            again = evaluate(target.field, refined[:, :6], pre, *common, max_penetration, torsion, *no_slide)
            o2, t2 = (np.asarray(a, dtype=float) for a in clearance(cfield, again.action, approach))
            batch, objects_m, table_m = _concat(batch, again), np.concatenate([objects_m, o2]), np.concatenate([table_m, t2])
            clear = np.concatenate([clear, _clear((o2, t2), config)])
            clock.lap("refine")
        blocked = np.asarray(batch.force_closure) & ~clear
        return _Mode(_with_clearance(batch, jnp.asarray(clear)), k_o, grid[best_d], pivots[best_d], objects_m,
                     table_m, blocked)

    def rank(mode: _Mode, pool: np.ndarray | None = None) -> np.ndarray:
        """The force-closure candidates' indices (or pool's, (N,) bool), ranked: by epsilon, reachable only
        (the lift too), those whose arm comes near a neighbour last (among the best ARM_CHECKED; padded: a
        fixed shape)."""
        what = "force-closure" if pool is None else "pooled"
        pool = np.asarray(mode.batch.force_closure) if pool is None else pool
        epsilon = np.asarray(mode.batch.epsilon, dtype=float)
        reach = np.asarray(_reachable(mode.batch.action, jnp.asarray(T_world_base, f32), config.pregrasp_distance))
        if config.lift > 0:
            reach = reach & lift_reachable(np.asarray(mode.batch.action), np.flatnonzero(pool & reach), q_current,
                                           T_world_base, config)
        order = np.argsort(-np.where(pool, epsilon, -np.inf), kind="stable")[: int(pool.sum())]
        order = order[reach[order]]
        if len(order) == 0:
            raise UnreachableError(
                f"none of the {int(pool.sum())} {what} candidates is reachable by the UR5 "
                f"({'grasp, pre-grasp and lift' if config.lift > 0 else 'grasp and pre-grasp'}) from its base at "
                f"{np.round(T_world_base[:3, 3], 3).tolist()} (target centre {np.round(target.center, 3).tolist()})")
        head = order[:ARM_CHECKED]
        arm_clear = np.asarray(_arm_clutter_clearance(
            jnp.asarray(np.asarray(mode.batch.action)[np.resize(head, ARM_CHECKED)], f32), jnp.asarray(q_current, f32),
            jnp.asarray(T_world_base, f32), config.pregrasp_distance, *neighbours))[: len(head)]
        blocked_arm = arm_clear < ARM_CLUTTER_MARGIN
        return np.concatenate([head[~blocked_arm], order[ARM_CHECKED:], head[blocked_arm]])

    def verify(mode: _Mode, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(order with the verified among the best ``verify_top`` first, verdicts (verify_top,))."""
        checked = order[: config.verify_top]
        verified = np.asarray(verifier(np.asarray(mode.batch.action, dtype=float)[checked]), dtype=bool)
        if verified.any():
            order = np.concatenate([checked[verified], order[config.verify_top:]])
        return order, verified

    neighbours = padded_cloud(clutter, CLUTTER_VOXEL, CLUTTER_POINTS)  # the arm check's cloud, every mode's
    sampled: list[_Mode] = []  # every mode sampled, in search order (verify_feasible goes through them again)

    def ranked(attempt: int, best_d: int) -> tuple[_Mode, np.ndarray | None]:
        """(mode sampled about grid row best_d, its ranked force-closure candidates or None without force
        closure); raises UnreachableError where the UR5 reaches none of them."""
        mode = sample_mode(attempt, best_d)
        sampled.append(mode)
        clock.lap("candidates", mode.batch.epsilon)
        if not np.asarray(mode.batch.force_closure).any():
            return mode, None
        try:
            return mode, rank(mode)
        finally:
            clock.lap("ranking")

    order, unreachable = None, None
    # With a verifier, the search for a first mode goes as far as the verifier may check modes: what
    # it finds there is checked before it is executed.
    tries = max(1, config.nominal_tries, config.verify_modes if verifier is not None and config.verify_top > 0 else 0)
    for used, best_d in enumerate(order_d[:tries]):
        try:
            mode, order = ranked(used, best_d)
        except UnreachableError as exc:  # force closure the arm cannot reach: the next group too
            unreachable = exc
            continue
        if order is not None:
            break

    obstacles = scene_obstacles(depth, K, T_world_camera) if obstacles is None else obstacles

    def motion_stage(choice):
        """(top (k,), motions, best, path verdicts (k,) int8 or None) of a (mode, order, verdicts)."""
        mode, order, verified = choice
        actions = np.asarray(mode.batch.action, dtype=float)
        top = order[: config.top_k]
        if len(top) < config.top_k:  # static shapes for the motion planner: repeat the last one
            top = np.concatenate([top, np.repeat(top[-1:], config.top_k - len(top))])
        motions: Motions = _motions_fn(config.pregrasp_distance, config.stomp)(
            jnp.asarray(actions[top], f32), jnp.asarray(q_current, f32), T_world_base,
            jnp.asarray(obstacles[0], f32), jnp.asarray(obstacles[1]), k_motion)
        clock.lap("motion", motions.trajectory)
        # The verified (ranked first) are the ones A_best is chosen from, where any has IK: an unchecked
        # candidate must not displace them through a cheaper motion.
        trusted = np.arange(len(top)) < (int(verified.sum()) if verified is not None and verified.any() else len(top))
        ik_trusted = np.asarray(motions.ik_ok) & trusted
        best = choose_best(motions._replace(ik_ok=ik_trusted) if ik_trusted.any() else motions, config.motion_slack)
        path_verified = None
        if path_check is not None:
            path_verified = np.full(len(top), -1, dtype=np.int8)
            waypoints = np.asarray(motions.trajectory, dtype=float)
            for i in check_order(motions, best, top, trusted):
                path_verified[i] = bool(path_check(waypoints[i], int(motions.approach_index), actions[top[i]]))
                if path_verified[i]:
                    best = int(i)
                    break
            clock.lap("path check")
        return top, motions, best, path_verified

    def passed_checks(choice, staged) -> bool:
        """Whether a (mode, order, verdicts) and its motion stage passed the checks there are."""
        if path_check is not None:
            return bool((staged[3] == 1).any())
        return choice[2] is not None and bool(choice[2].any())

    def feasible_choice():
        """((mode, order, verdicts), motion stage) of the first sampled mode whose best feasible candidates
        outside force closure hold one that passes the verifier (and the path check), or None."""
        for other in sampled:
            pool = np.asarray(other.batch.feasible) & ~np.asarray(other.batch.force_closure)
            if not pool.any():
                continue
            try:
                pooled = rank(other, pool)
            except UnreachableError:
                continue
            pooled, pooled_verified = verify(other, pooled)
            clock.lap("ranking")
            if pooled_verified.any():
                choice = (other, pooled, pooled_verified)
                staged = motion_stage(choice)
                if passed_checks(choice, staged):
                    return choice, staged
        return None

    fallback = config.verify_feasible and verifier is not None and config.verify_top > 0
    found = feasible_choice() if order is None and unreachable is None and fallback else None
    if order is None and found is None and unreachable is not None:
        raise unreachable
    if order is None and found is None:
        epsilon, feasible = np.asarray(mode.batch.epsilon, dtype=float), np.asarray(mode.batch.feasible)
        best = float(epsilon[feasible].max()) if feasible.any() else float(epsilon.max())
        raise NoGraspError(
            f"no force-closure candidate among {len(epsilon)} ({int(feasible.sum())} feasible, "
            f"{int(mode.blocked.sum())} more blocked by neighbouring objects); "
            f"best epsilon {best:.4g} (mu = {mu})", best_epsilon=best)
    if found is None:
        verified = None
        if verifier is not None and config.verify_top > 0:
            order, verified = verify(mode, order)
        later = iter(enumerate(order_d[used + 1: used + config.verify_modes], start=used + 1))

        def next_verified():
            """(mode, order, verdicts) of the next nominal mode (up to verify_modes in all) with a candidate
            that passes the verifier, or None."""
            for attempt, best_d in later:
                try:
                    other, other_order = ranked(attempt, best_d)
                except UnreachableError:
                    continue
                if other_order is None:
                    continue
                other_order, other_verified = verify(other, other_order)
                if other_verified.any():
                    return other, other_order, other_verified
            return None

        # None of the checked holds: the next nominal modes are sampled and checked in turn; the first with a
        # verified candidate replaces this one, else this one stays.
        choice = (mode, order, verified)
        if verified is not None and not verified.any():
            choice = next_verified() or choice
        clock.lap("ranking")
        staged = motion_stage(choice)
        if path_check is not None and choice[2] is not None and choice[2].any():
            # Every verified motion failed the path check: the later modes with verified candidates, in turn;
            # if none of theirs passes either, the first stays.
            first = (choice, staged)
            while not passed_checks(choice, staged):
                choice = next_verified()
                clock.lap("ranking")
                if choice is None:
                    choice, staged = first
                    break
                staged = motion_stage(choice)
        if fallback and not passed_checks(choice, staged):
            # Nothing in force closure held: the feasible candidates outside it, mode by mode.
            found = feasible_choice()
    if found is not None:
        choice, staged = found
    mode, order, verified = choice
    top, motions, best, path_verified = staged
    if config.require_verified and verified is not None:
        held = path_verified[best] == 1 if path_verified is not None else bool(verified.any())
        if not held:
            what = "the path check" if path_verified is not None and verified.any() else "the verifier"
            raise NoGraspError(
                f"no candidate passes {what} (require_verified; {int(np.asarray(mode.batch.force_closure).sum())} "
                f"force-closure candidates in the chosen mode, up to {config.verify_modes} modes checked)",
                best_epsilon=float(np.asarray(mode.batch.epsilon, dtype=float)[order[0]]))
    batch = mode.batch
    actions = np.asarray(batch.action, dtype=float)
    epsilon = np.asarray(batch.epsilon, dtype=float)
    fc = np.asarray(batch.force_closure)
    feasible = np.asarray(batch.feasible)
    clock.timings["total"] = sum(clock.timings.values())
    return GraspPlan(
        action=actions[top[best]],
        candidates=actions,
        epsilon=epsilon,
        force_closure=fc,
        feasible=feasible,
        top3=actions[top],
        top3_index=top,
        best=best,
        trajectory=np.asarray(motions.trajectory[best], dtype=float),
        approach_index=int(motions.approach_index),
        motion_cost=np.asarray(motions.motion_cost, dtype=float),
        collision_free=np.asarray(motions.collision_free) & np.asarray(motions.ik_ok),
        q_current=q_current,
        affordance=mode.affordance,
        nominal=mode.nominal,
        pivot=mode.pivot,
        contacts=np.asarray(batch.closing.contact_pos),
        contact_normals=np.asarray(batch.closing.contact_normal),
        contact_active=np.asarray(batch.closing.contact_active),
        opposition=np.asarray(batch.intersection.opposition),
        normal_balance=np.asarray(batch.intersection.normal_balance),
        palm_active=np.asarray(batch.closing.palm_active),
        clearance=mode.clearance,
        table_clearance=mode.table_clearance,
        mu=mu,
        features=features,
        target=target,
        verified=verified,
        path_verified=path_verified,
        timings=clock.timings,
    )
