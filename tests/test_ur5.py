"""UR5 closed-form FK/IK against an independent NumPy DH product, MuJoCo C
``mj_kinematics`` on the project's MJCF, finite differences, and round trips."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from edgs_jax import kernels as K
from edgs_jax import robots
from edgs_kernels import ur5 as U

FK_TOL = 1e-12  # float64, against the NumPy DH product
MUJOCO_TOL = 1e-10  # float64, against MuJoCo C on the MJCF
ROUND_TRIP_TOL = 1e-9  # float64, FK(IK(T)) == T entrywise
ROUND_TRIP_TOL_F32 = 2e-4  # float32
RECOVER_TOL = 1e-8  # the generating configuration is among the solutions (rad)
FD_TOL = 1e-7  # jacfwd against central differences (step 1e-6)
N_POSES = 400
N_NEAREST = 64

ZERO = jnp.zeros(6)
LOWER, UPPER = jnp.asarray(U.UR5_Q_LOWER), jnp.asarray(U.UR5_Q_UPPER)
_IK_TRACES = []


def _ik_batch(T, q_ref, q_lower, q_upper):
    _IK_TRACES.append(T.dtype)
    return jax.vmap(K.ur5_ik, in_axes=(0, None, None, None))(T, q_ref, q_lower, q_upper)


# One jitted function per kernel, shared by all tests (arrays, never None, so one trace per dtype).
fk_batch = jax.jit(jax.vmap(K.ur5_fk))
ik_batch = jax.jit(_ik_batch)
fk_solutions = jax.jit(jax.vmap(jax.vmap(K.ur5_fk)))
nearest_batch = jax.jit(jax.vmap(K.ur5_ik_nearest))
ik_jacobian = jax.jit(jax.jacfwd(lambda T: K.ur5_ik(T)[0]))
fk_one = jax.jit(K.ur5_fk)
fk_jacobian = jax.jit(jax.jacfwd(K.ur5_fk))
frames_batch = jax.jit(jax.vmap(K.ur5_fk_frames))


def _dh_reference(q: np.ndarray) -> np.ndarray:
    """T06 as the product of elementary transforms Rz Tz Tx Rx (NumPy)."""
    dh = U.UR5_DH
    d = [dh.d1, 0, 0, dh.d4, dh.d5, dh.d6]
    a = [0, dh.a2, dh.a3, 0, 0, 0]
    alpha = [math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0]

    def rz(t):
        c, s = math.cos(t), math.sin(t)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def rx(t):
        c, s = math.cos(t), math.sin(t)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def tr(x, z):
        T = np.eye(4)
        T[0, 3], T[2, 3] = x, z
        return T

    out = np.eye(4)
    for i in range(6):
        out = out @ rz(q[i]) @ tr(0, d[i]) @ tr(a[i], 0) @ rx(alpha[i])
    return out


def _ik_one(T, q_ref=ZERO):
    """ur5_ik of one pose through the shared batched function (one compile)."""
    sols, valid = ik_batch(jnp.broadcast_to(jnp.asarray(T), (N_POSES, 4, 4)), jnp.asarray(q_ref, jnp.float64), LOWER, UPPER)
    return np.asarray(sols[0]), np.asarray(valid[0])


def _random_q(n, seed, span=math.pi):
    return np.random.default_rng(seed).uniform(-span, span, size=(n, 6))


def _angle_diff(a, b):
    return np.abs(np.remainder(a - b + math.pi, 2 * math.pi) - math.pi)


@pytest.fixture(scope="module")
def round_trip():
    q = _random_q(N_POSES, seed=0)
    T = fk_batch(jnp.asarray(q))
    sols, valid = ik_batch(T, ZERO, LOWER, UPPER)
    return q, np.asarray(T), np.asarray(sols), np.asarray(valid), np.asarray(fk_solutions(sols))


def test_fk_matches_numpy_dh_product():
    q = _random_q(64, seed=1, span=2 * math.pi)
    ref = np.stack([_dh_reference(x) for x in q])
    np.testing.assert_allclose(np.asarray(fk_batch(jnp.asarray(q))), ref, atol=FK_TOL)
    np.testing.assert_allclose(np.asarray(fk_one(jnp.zeros(6)))[:3, 3], [-0.81725, -0.19145, -0.005491], atol=FK_TOL)


def test_fk_matches_mujoco_flange_site_and_body_origins():
    m = mujoco.MjModel.from_xml_path(robots.ur5().mjcf_path)
    d = mujoco.MjData(m)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "flange")
    bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")]
    q = _random_q(32, seed=2, span=2 * math.pi)
    q[:, 2] = np.clip(q[:, 2], -math.pi, math.pi)
    frames = np.asarray(frames_batch(jnp.asarray(q)))
    T = np.asarray(fk_batch(jnp.asarray(q)))
    for i in range(len(q)):
        d.qpos[:6] = q[i]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(T[i, :3, 3], d.site_xpos[site], atol=MUJOCO_TOL)
        np.testing.assert_allclose(T[i, :3, :3], d.site_xmat[site].reshape(3, 3), atol=MUJOCO_TOL)
        # Body k + 1 of the chain sits at the origin of DH frame k (k = 1..5).
        np.testing.assert_allclose(frames[i, 1:6, :3, 3], d.xpos[bodies], atol=MUJOCO_TOL)


def test_fk_follows_float32_and_jacfwd_matches_finite_differences():
    q = _random_q(1, seed=3)[0]
    assert fk_batch(jnp.asarray(q[None], jnp.float32)).dtype == jnp.float32
    jac = np.asarray(fk_jacobian(jnp.asarray(q)))  # (4, 4, 6)
    h = 1e-6
    plus, minus = (np.asarray(fk_batch(jnp.asarray(q + sgn * h * np.eye(6)))) for sgn in (1.0, -1.0))  # (6, 4, 4)
    fd = np.moveaxis((plus - minus) / (2 * h), 0, -1)
    np.testing.assert_allclose(jac, fd, atol=FD_TOL)


def test_ik_round_trip_on_random_poses(round_trip):
    q, T, sols, valid, T_back = round_trip
    assert np.all(np.isfinite(sols))
    assert valid.any(axis=1).all(), "every pose made by FK is reachable"
    err = np.abs(T_back - T[:, None]).max(axis=(-1, -2))  # (N, 8)
    assert err[valid].max() < ROUND_TRIP_TOL
    # Generic poses have 2, 4, 6 or 8 solutions; most have all 8.
    counts = valid.sum(axis=1)
    assert set(np.unique(counts)) <= {2, 4, 6, 8} and np.mean(counts == 8) > 0.5


def test_ik_recovers_the_generating_configuration(round_trip):
    q, _, sols, valid, _ = round_trip
    dist = np.where(valid, _angle_diff(sols, q[:, None]).max(axis=-1), np.inf).min(axis=1)
    assert dist.max() < RECOVER_TOL


def test_ik_solutions_lie_in_limits_nearest_zero(round_trip):
    _, _, sols, valid, _ = round_trip
    assert np.all(sols >= U.UR5_Q_LOWER) and np.all(sols <= U.UR5_Q_UPPER)
    assert np.all(np.abs(sols[valid]) <= math.pi + 1e-12)  # q_ref = 0 gives the (-pi, pi] equivalents


def test_ik_with_tight_limits_keeps_exactly_the_solutions_inside(round_trip):
    q, T, sols, valid, _ = round_trip
    lo = np.array([-1.0, -math.pi, -2.5, -math.pi, -2.0, -1.5])
    hi = -lo
    tight, tight_valid = map(np.asarray, ik_batch(jnp.asarray(T), ZERO, jnp.asarray(lo), jnp.asarray(hi)))
    # Independent count: a full-range solution stays iff each angle has a 2 pi equivalent in [lo, hi].
    has_equiv = np.zeros(sols.shape, bool)
    for k in (-1, 0, 1):
        cand = sols + 2 * math.pi * k
        has_equiv |= (cand >= lo) & (cand <= hi)
    expected = valid & has_equiv.all(axis=-1)
    np.testing.assert_array_equal(tight_valid, expected)
    assert 0 < expected.sum() < valid.sum()  # the limits bind on this set
    assert np.all(tight[tight_valid] >= lo) and np.all(tight[tight_valid] <= hi)
    np.testing.assert_allclose(_angle_diff(tight, sols)[tight_valid], 0.0, atol=1e-12)


def test_ik_wraps_to_the_reference():
    q = _random_q(N_POSES, seed=4)
    q_ref = jnp.asarray([5.0, -5.0, 0.0, 4.0, -4.0, 6.0])
    sols, valid = map(np.asarray, ik_batch(fk_batch(jnp.asarray(q)), q_ref, LOWER, UPPER))
    base, _ = map(np.asarray, ik_batch(fk_batch(jnp.asarray(q)), ZERO, LOWER, UPPER))
    ref = np.broadcast_to(np.asarray(q_ref), sols.shape)
    np.testing.assert_allclose(_angle_diff(sols, base)[valid], 0.0, atol=1e-12)
    # Each angle is the in-limit 2 pi equivalent nearest the reference.
    cands = sols[..., None] + 2 * math.pi * np.arange(-2, 3)
    inside = (cands >= U.UR5_Q_LOWER[:, None] - 1e-12) & (cands <= U.UR5_Q_UPPER[:, None] + 1e-12)
    best = np.where(inside, np.abs(cands - ref[..., None]), np.inf).min(axis=-1)
    np.testing.assert_allclose(np.abs(sols - ref)[valid], best[valid], atol=1e-12)


@pytest.mark.parametrize("q5", [0.0, 1e-13, 1e-10, 1e-7, math.pi, math.pi - 1e-11])
def test_ik_at_and_near_the_wrist_singularity(q5):
    q = _random_q(N_POSES, seed=5)
    q[:, 4] = q5
    T = fk_batch(jnp.asarray(q))
    sols, valid = ik_batch(T, ZERO, LOWER, UPPER)
    err = np.abs(np.asarray(fk_solutions(sols)) - np.asarray(T)[:, None]).max(axis=(-1, -2))
    assert np.all(np.isfinite(np.asarray(sols))) and np.asarray(valid).any(axis=1).all()
    assert err[np.asarray(valid)].max() < ROUND_TRIP_TOL


def test_singular_wrist_takes_q6_from_the_reference_where_reachable():
    bent = fk_one(jnp.asarray([0.3, -1.2, 1.4, -0.5, 0.0, 0.7]))
    stretched = fk_one(jnp.asarray([0.3, -1.2, 0.15, -0.5, 0.0, 0.7]))  # q6 in [0.67, 2.82] keeps it reachable
    n_moved = 0
    for T, q6_ref, reachable in ((bent, 0.0, True), (bent, 1.1, True), (stretched, 1.5, True), (stretched, 0.0, False)):
        sols, valid = _ik_one(T, [0, 0, 0, 0, 0, q6_ref])
        sols = sols[valid]
        singular = np.abs(np.sin(sols[:, 4])) < 1e-9  # the other shoulder branch is regular
        kept = singular & (np.abs(sols[:, 5] - q6_ref) < 1e-12)
        assert kept.sum() >= (2 if reachable else 0) and singular.sum() >= 2
        # A singular branch moves q6 only as far as the elbow's reach needs: the elbow is then at its limit.
        moved = singular & ~kept
        assert np.all(np.minimum(np.abs(sols[moved, 2]), math.pi - np.abs(sols[moved, 2])) < 1e-3)
        n_moved += moved.sum()
        err = np.abs(np.asarray(fk_solutions(jnp.asarray(sols[None]))) - np.asarray(T)).max()
        assert err < ROUND_TRIP_TOL
    assert n_moved > 0


def test_unreachable_poses_are_all_invalid_and_finite():
    rng = np.random.default_rng(6)
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[0, :3, 3] = [1.3, 0.4, 0.2]  # beyond the reach (|a2| + |a3| + ... < 1.05 m)
    poses[1, :3, 3] = [0.0, 0.0, 0.5]  # wrist centre inside the d4 cylinder about the base axis
    poses[1, :3, :3] = np.diag([1.0, -1.0, -1.0])
    poses[2, :3, 3] = rng.normal(size=3) * 3.0 + 3.0
    sols, valid = ik_batch(jnp.asarray(np.resize(poses, (N_POSES, 4, 4))), ZERO, LOWER, UPPER)
    assert not np.asarray(valid).any() and np.all(np.isfinite(np.asarray(sols)))
    q_cur = np.full((N_NEAREST, 6), 0.2)
    q, ok = nearest_batch(jnp.asarray(np.resize(poses, (N_NEAREST, 4, 4))), jnp.asarray(q_cur))
    assert not np.asarray(ok).any()
    np.testing.assert_array_equal(np.asarray(q), q_cur)


def test_ik_gradients_are_finite_at_degenerate_poses():
    singular = fk_one(jnp.asarray([0.3, -1.2, 1.4, -0.5, 0.0, 0.7]))
    far = jnp.eye(4).at[:3, 3].set(jnp.asarray([1.3, 0.4, 0.2]))
    for T in (singular, far):
        g = ik_jacobian(T)
        assert np.all(np.isfinite(np.asarray(g)))


def test_nearest_solution_is_the_branch_next_to_the_current_joints():
    q_cur = _random_q(N_NEAREST, seed=7, span=math.pi - 0.1)
    q_target = q_cur + np.random.default_rng(8).normal(scale=0.02, size=q_cur.shape)
    q, ok = nearest_batch(fk_batch(jnp.asarray(q_target)), jnp.asarray(q_cur))
    assert np.asarray(ok).all()
    np.testing.assert_allclose(np.asarray(q), q_target, atol=RECOVER_TOL)


def test_ik_float32_round_trip_including_stretched_and_singular():
    # A third of the poses have a near-stretched elbow, a third a near-singular wrist:
    # where float32 rounding puts arccos/sqrt arguments right at their edges.
    q = _random_q(N_POSES, seed=9)
    rng = np.random.default_rng(9)
    q[0::3, 2] = rng.normal(scale=1e-3, size=len(q[0::3]))
    q[1::3, 4] = rng.normal(scale=1e-6, size=len(q[1::3]))
    q = q.astype(np.float32)
    T = fk_batch(jnp.asarray(q))
    sols, valid = ik_batch(T, ZERO.astype(jnp.float32), LOWER.astype(jnp.float32), UPPER.astype(jnp.float32))
    assert T.dtype == sols.dtype == jnp.float32
    back = np.asarray(fk_solutions(sols.astype(jnp.float64)))
    err = np.abs(back - np.asarray(T, np.float64)[:, None]).max(axis=(-1, -2))
    assert np.asarray(valid).any(axis=1).mean() > 0.99 and err[np.asarray(valid)].max() < ROUND_TRIP_TOL_F32


def test_jitted_ik_does_not_retrace(round_trip):
    n = len(_IK_TRACES)
    for seed in (10, 11):
        T = fk_batch(jnp.asarray(_random_q(N_POSES, seed)))
        jax.block_until_ready(ik_batch(T, jnp.asarray(np.full(6, 0.1 * seed)), LOWER, UPPER))
    assert len(_IK_TRACES) == n and _IK_TRACES.count(jnp.dtype(jnp.float64)) == 1
