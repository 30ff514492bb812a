"""Arm capsule clearance against scipy's bounded minimisation and the project's
MJCF link geoms; STOMP on two scenes where the straight line collides (a box
cloud in the way, a wrist swing through the table)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from edgs_jax import kernels as K
from edgs_jax import robots
from edgs_kernels import arm_collision, stomp

CLEARANCE_TOL = 1e-7  # m, capsule-point clearance vs scipy (float64)
AXIS_TOL = 1e-4  # m, our capsule axes vs the MJCF link geoms (forearm offset 0.01615 vs 0.0162)
TABLE_MARGIN_KEPT = 0.01  # m, table clearance the plans keep (half the cost margin)
BATCH_TOL = 1e-3  # rad, vmapped goals vs single plans (float32, 40 iterations)
DT = jnp.float32  # the planner's working precision in these tests
CAPSULES = K.ur5_capsules()
CONFIG = K.StompConfig()

_TRACES = []


def _plan(q_start, q_goal, key, scene, capsules):
    _TRACES.append(1)
    return K.stomp_plan(q_start, q_goal, key, scene, capsules, CONFIG)


plan = jax.jit(_plan)
plan_goals = jax.jit(lambda qs, qg, key, scene, caps: K.stomp_plan_goals(qs, qg, key, scene, caps, CONFIG))
plan_goals_seq = jax.jit(lambda qs, qg, key, scene, caps: K.stomp_plan_goals(qs, qg, key, scene, caps, CONFIG, sequential=True))
traj_costs = jax.jit(K.trajectory_costs)


def _box_cloud(center, half, n, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, size=(n, 3))
    pts[np.arange(n), rng.integers(0, 3, n)] = rng.choice([-1.0, 1.0], n)
    return np.asarray(center) + pts * np.asarray(half)


def _np_segment_distance(a, b, p):
    """(G, P) exact distances, NumPy."""
    ab = b - a
    t = np.clip(np.einsum("gpk,gk->gp", p[None] - a[:, None], ab) / np.sum(ab * ab, -1)[:, None], 0, 1)
    return np.linalg.norm(p[None] - (a[:, None] + t[..., None] * ab[:, None]), axis=-1)


def _upsampled(traj, factor=4):
    s = np.linspace(0, 1, factor, endpoint=False)
    seg = traj[:-1, None] + s[None, :, None] * (traj[1:] - traj[:-1])[:, None]
    return np.concatenate([seg.reshape(-1, 6), traj[-1:]])


_capsules_batch = jax.jit(jax.vmap(lambda q: arm_collision.capsules_world(q, jnp.eye(4, dtype=q.dtype), CAPSULES)))


def _capsule_ends(states):
    a, b = _capsules_batch(jnp.asarray(states, jnp.float64))
    return np.asarray(a), np.asarray(b)


@pytest.fixture(scope="module")
def box_scene():
    """The arm sweeps its pan joint with the hand down; a 0.3 m tall box stands under the sweep."""
    q_s = jnp.array([-1.0, -1.9, 1.9, -1.57, -1.57, 0.0], DT)
    q_g = jnp.array([1.0, -1.9, 1.9, -1.57, -1.57, 0.0], DT)
    pts = _box_cloud([-0.36, -0.11, 0.15], [0.05, 0.05, 0.15], 256)
    scene = K.StompScene(jnp.eye(4, dtype=DT), jnp.asarray(pts, DT), jnp.ones(len(pts), bool))
    return q_s, q_g, scene, pts


@pytest.fixture(scope="module")
def table_scene(box_scene):
    """Hand pointing down 0.2 m above the table; wrist 1 swings it through the table on the straight line."""
    q0 = np.array([0.0018885, -1.4814240, 2.1084953, -2.1978677, -1.5707963, 1.5726848])  # IK of that pose
    flange = np.asarray(jax.jit(K.ur5_fk)(jnp.asarray(q0)))
    np.testing.assert_allclose(flange[:3, 3], [-0.45, -0.11, 0.20], atol=1e-6)
    np.testing.assert_allclose(flange[:3, 2], [0.0, 0.0, -1.0], atol=1e-6)
    e4 = np.eye(6)[3]
    q_s, q_g = (jnp.asarray(np.asarray(q0) + d * e4, DT) for d in (-0.5, 1.2))
    _, _, scene, _ = box_scene
    return q_s, q_g, scene._replace(points_valid=jnp.zeros(scene.points.shape[0], bool))


@pytest.fixture(scope="module")
def box_plan(box_scene):
    q_s, q_g, scene, _ = box_scene
    return plan(q_s, q_g, jax.random.key(0), scene, CAPSULES)


def test_points_clearance_matches_scipy_minimisation():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-0.5, 0.5, (6, 3)), rng.uniform(-0.5, 0.5, (6, 3))
    b[0] = a[0]  # a degenerate capsule is a sphere
    radius, pts = rng.uniform(0.02, 0.08, 6), rng.uniform(-0.7, 0.7, (40, 3))
    valid = rng.uniform(size=40) > 0.3
    got = np.asarray(arm_collision.points_clearance(*map(jnp.asarray, (a, b, radius, pts, valid))))
    ref = np.empty(6)
    for g in range(6):
        dist = [minimize_scalar(lambda t: np.linalg.norm(a[g] + t * (b[g] - a[g]) - p), bounds=(0, 1), method="bounded", options={"xatol": 1e-12}).fun for p in pts[valid]]
        ref[g] = min(dist) - radius[g]
    np.testing.assert_allclose(got, ref, atol=CLEARANCE_TOL)
    none = arm_collision.points_clearance(*map(jnp.asarray, (a, b, radius, pts, np.zeros(40, bool))))
    np.testing.assert_array_equal(np.asarray(none), arm_collision.NO_POINT_CLEARANCE)
    table = arm_collision.table_clearance(*map(jnp.asarray, (a, b, radius)))
    np.testing.assert_allclose(np.asarray(table), np.minimum(a[:, 2], b[:, 2]) - radius, atol=1e-15)


def test_capsule_axes_follow_the_mjcf_links():
    m = mujoco.MjModel.from_xml_path(robots.ur5().mjcf_path)
    d = mujoco.MjData(m)
    q = np.random.default_rng(1).uniform(-math.pi, math.pi, (8, 6))
    a, b = _capsule_ends(q)
    for i in range(len(q)):
        d.qpos[:6] = q[i]
        mujoco.mj_kinematics(m, d)
        for geom, capsule in (("upper_arm", 1), ("forearm", 3)):
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, geom)
            axis, half = d.geom_xmat[g].reshape(3, 3)[:, 2], m.geom_size[g, 1]
            ends = np.stack([d.geom_xpos[g] - half * axis, d.geom_xpos[g] + half * axis])
            assert _np_segment_distance(a[i, capsule : capsule + 1], b[i, capsule : capsule + 1], ends).max() < AXIS_TOL


def test_smoothing_matrices_invert_the_acceleration_metric():
    n = 12
    L, M = stomp.smoothing_matrices(n)
    A = -2.0 * np.eye(n) + np.eye(n, k=1) + np.eye(n, k=-1)
    cov = L @ L.T
    assert abs(cov.max() - 1.0) < 1e-12
    np.testing.assert_allclose(A @ cov @ A.T * np.linalg.inv(A.T @ A).max(), np.eye(n), atol=1e-9)
    np.testing.assert_allclose(M.max(axis=0), 1.0 / n, atol=1e-15)


def test_motion_cost_and_straight_line():
    traj = np.random.default_rng(2).normal(size=(7, 6))
    np.testing.assert_allclose(float(K.motion_cost(jnp.asarray(traj))), np.sqrt(np.sum(np.diff(traj, axis=0) ** 2)), rtol=1e-12)
    line = np.asarray(K.straight_line(jnp.asarray(traj[0]), jnp.asarray(traj[-1]), 5))
    np.testing.assert_allclose(line[[0, -1]], traj[[0, -1]], atol=1e-15)
    np.testing.assert_allclose(np.diff(line, 2, axis=0), 0.0, atol=1e-12)
    assert np.isfinite(np.asarray(jax.grad(K.motion_cost)(jnp.zeros((3, 6))))).all()


def test_plan_keeps_endpoints_limits_and_dtype(box_scene, box_plan):
    q_s, q_g, _, _ = box_scene
    traj = np.asarray(box_plan.trajectory)
    assert box_plan.trajectory.dtype == DT and traj.shape == (CONFIG.num_timesteps, 6)
    np.testing.assert_array_equal(traj[0], np.asarray(q_s))
    np.testing.assert_array_equal(traj[-1], np.asarray(q_g))
    assert np.all(traj >= K.UR5_Q_LOWER.astype(np.float32)) and np.all(traj <= K.UR5_Q_UPPER.astype(np.float32))
    assert box_plan.cost_history.shape == (CONFIG.num_iterations,)
    np.testing.assert_allclose(float(box_plan.motion_cost), np.sqrt(np.sum(np.diff(traj, axis=0) ** 2)), rtol=1e-5)


def test_plan_goes_around_the_box_the_straight_line_hits(box_scene, box_plan):
    q_s, q_g, scene, pts = box_scene
    line = traj_costs(K.straight_line(q_s, q_g, CONFIG.num_timesteps), scene, CAPSULES)
    assert float(line.min_clearance) < 0.0 and float(line.collision) > 0.0
    assert bool(box_plan.collision_free) and float(box_plan.costs.collision) == 0.0
    assert float(box_plan.costs.total) < 0.1 * float(line.total)
    # Independent check between waypoints: NumPy distances on a 4x finer joint path.
    a, b = _capsule_ends(_upsampled(np.asarray(box_plan.trajectory, np.float64)))
    d = np.stack([_np_segment_distance(a[k], b[k], pts).min(axis=1) for k in range(len(a))]) - CAPSULES.radius
    assert d.min() > 0.0


def test_plan_lifts_the_hand_over_the_table(table_scene):
    q_s, q_g, scene = table_scene
    line = traj_costs(K.straight_line(q_s, q_g, CONFIG.num_timesteps), scene, CAPSULES)
    assert float(line.min_clearance) < -0.02
    for seed in (0, 1):
        res = plan(q_s, q_g, jax.random.key(seed), scene, CAPSULES)
        a, b = _capsule_ends(_upsampled(np.asarray(res.trajectory, np.float64)))
        table = np.minimum(a[..., 2], b[..., 2]) - CAPSULES.radius
        assert bool(res.collision_free) and table.min() > TABLE_MARGIN_KEPT
        assert float(res.costs.total) < float(line.total)


def test_plan_is_deterministic_for_a_seed_and_does_not_retrace(box_scene, box_plan):
    q_s, q_g, scene, _ = box_scene
    n_traces = len(_TRACES)
    again = plan(q_s, q_g, jax.random.key(0), scene, CAPSULES)
    np.testing.assert_array_equal(np.asarray(again.trajectory), np.asarray(box_plan.trajectory))
    other = plan(q_s + 0.01, q_g, jax.random.key(5), scene._replace(points=scene.points + 0.01), CAPSULES)
    assert np.abs(np.asarray(other.trajectory) - np.asarray(box_plan.trajectory)).max() > 1e-3
    assert len(_TRACES) == n_traces == 1


def test_goals_batched_match_single_plans(box_scene):
    q_s, q_g, scene, _ = box_scene
    goals = jnp.stack([q_g, q_g.at[0].set(0.6), q_g.at[1].add(0.2)])
    key = jax.random.key(3)
    batch = plan_goals(q_s, goals, key, scene, CAPSULES)
    assert batch.trajectory.shape == (3, CONFIG.num_timesteps, 6) and batch.motion_cost.shape == (3,)
    for g, k in enumerate(jax.random.split(key, 3)):
        single = plan(q_s, goals[g], k, scene, CAPSULES)
        np.testing.assert_allclose(np.asarray(batch.trajectory[g]), np.asarray(single.trajectory), atol=BATCH_TOL)
    seq = plan_goals_seq(q_s, goals, key, scene, CAPSULES)
    np.testing.assert_allclose(np.asarray(seq.trajectory), np.asarray(batch.trajectory), atol=BATCH_TOL)
    assert np.asarray(batch.collision_free).all()
    best = int(np.argmin(np.asarray(batch.motion_cost)))  # the paper's A_best over the candidates
    assert best == int(np.argmin([float(K.motion_cost(t)) for t in batch.trajectory]))
