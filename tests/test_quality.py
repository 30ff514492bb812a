"""Grasp-quality kernels vs independent references: qhull (epsilon), linprog (force
closure), NNLS (distance outside the hull), finite differences (gradients),
analytic grasps, and the definitions of cones and wrenches."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edgs_kernels import quality, wrench
from experiments.quality_reference import (
    active_rows,
    lp_force_closure,
    qhull_epsilon,
    qp_distance,
    random_contact_sets,
)

NUM_SETS = 2000  # random contact sets against qhull / linprog
REL_TOL_P99 = 0.01  # issue: relative epsilon error at the 99th percentile where closed
UPPER_BOUND_SLACK = 1e-9  # epsilon is an upper bound: never below qhull by more than this
MARGIN = 1e-6  # compare force-closure verdicts where the reference margin exceeds this
DIST_TOL = 1e-6  # |our distance - NNLS distance| outside the hull
F32_REL_TOL_P99 = 0.01  # float32, on closed sets with epsilon >= F32_MIN_EPS
F32_MIN_EPS = 1e-3
FD_STEP = 1e-6  # wrench units
FD_STEP_POINTS = 1e-8  # m: wrenches scale as 1/L ~ 20 per m, so this stays well below the temperature
FD_TOL = 1e-5  # relative, gradients vs central differences
DEF_TOL = 1e-12  # cone / wrench definitions vs numpy
CONTACTS = 5  # contact budget of every grasp below (fewer active contacts are masked)

_build = jax.jit(
    jax.vmap(lambda p, n, mu, m, c, s: wrench.contact_wrenches(p, n, mu, c, s, mask=m)),
)
_build_soft = jax.jit(
    jax.vmap(lambda p, n, mu, m, c, s: wrench.contact_wrenches(p, n, mu, c, s, mask=m, torsion=0.02)),
)
BLOCK = 64  # every solver call below runs on (BLOCK, 40, 6): one compile per dtype
_solve_block = jax.jit(jax.vmap(lambda w: (*quality.grasp_quality(w), quality.candidate_directions(w))))


def _quality(w):
    """(epsilon, force closure, candidate directions) of (N, 40, 6) wrenches, in fixed blocks."""
    w = np.asarray(w)
    n = len(w)
    padded = np.concatenate([w, np.repeat(w[:1], (-n) % BLOCK, axis=0)])
    outs = [_solve_block(jnp.asarray(padded[i : i + BLOCK])) for i in range(0, len(padded), BLOCK)]
    return tuple(np.concatenate([np.asarray(o[j]) for o in outs])[:n] for j in range(3))


def _contact_fn(fn):
    def f(points, normals, mu, mask, centre, scale):
        return fn(wrench.contact_wrenches(points, normals, mu, centre, scale, mask=mask))

    return f


GRAD_BATCH = 8
_grad_epsilon = jax.jit(jax.vmap(jax.grad(_contact_fn(quality.epsilon), argnums=(0, 1, 2))))
_grad_surrogate = jax.jit(jax.vmap(jax.grad(_contact_fn(quality.epsilon_surrogate), argnums=(0, 1, 2))))


def _pad(points, normals, mu, n_max=CONTACTS):
    n = len(points)
    pts = np.zeros((n_max, 3))
    nrm = np.tile([0.0, 0.0, 1.0], (n_max, 1))
    pts[:n], nrm[:n] = points, normals
    mus = np.full(n_max, 0.5)
    mus[:n] = mu
    return pts, nrm, mus, np.arange(n_max) < n


def _grasps(sets, soft=False):
    """Stack padded grasps [(points, normals, mu, centre, scale), ...] into (N, 40, 6) wrenches."""
    cols = [_pad(p, n, mu, 4 if soft else CONTACTS) for p, n, mu, _, _ in sets]
    args = [np.stack([c[i] for c in cols]) for i in range(4)]
    centre = np.stack([s[3] for s in sets])
    scale = np.array([s[4] for s in sets], float)
    build = _build_soft if soft else _build
    return np.asarray(build(*args, centre, scale)), args[3]


def _sphere(directions, mu, radius=0.04):
    d = np.asarray(directions, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    return (radius * d, -d, np.full(len(d), mu), np.zeros(3), radius)


@pytest.fixture(scope="module")
def random_sets():
    rng = np.random.default_rng(7)
    cs = random_contact_sets(rng, NUM_SETS, contacts=(3, CONTACTS))
    w = np.asarray(_build(cs.points, cs.normals, cs.mu, cs.mask, cs.center, cs.torque_scale))
    ref = np.array([qhull_epsilon(active_rows(wi, m))[0] for wi, m in zip(w, cs.mask)])
    eps, fc, _ = _quality(w)
    return w, cs.mask, ref, eps, fc


# ---------------------------------------------------------------- definitions


def test_friction_cone_matches_definition():
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        mu = rng.uniform(0, 1.2)
        edges = np.asarray(wrench.friction_cone(jnp.asarray(n), mu, 8))
        tangential = edges - n[None]
        np.testing.assert_allclose(edges @ n, 1.0, atol=DEF_TOL)
        np.testing.assert_allclose(np.linalg.norm(tangential, axis=1), mu, atol=DEF_TOL)
        # consecutive edges turn by 2 pi / 8 about +n
        for a, b in zip(tangential, np.roll(tangential, -1, axis=0)):
            if mu > 1e-6:
                cos = a @ b / mu**2
                sin = np.cross(a, b) @ n / mu**2
                assert np.isclose(np.arctan2(sin, cos), 2 * np.pi / 8, atol=1e-9)


def test_contact_wrenches_match_definition():
    rng = np.random.default_rng(1)
    pts, nrm = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    mu, centre, scale = rng.uniform(0.2, 1, 4), rng.normal(size=3), 0.3
    w = np.asarray(wrench.contact_wrenches(pts, nrm, mu, centre, scale, num_edges=6))
    assert w.shape == (24, 6)
    for i in range(4):
        cone = np.asarray(wrench.friction_cone(nrm[i], mu[i], 6))
        rows = w[6 * i : 6 * i + 6]
        np.testing.assert_allclose(rows[:, :3], cone, atol=DEF_TOL)
        np.testing.assert_allclose(rows[:, 3:], np.cross(pts[i] - centre, cone) / scale, atol=DEF_TOL)
    soft = np.asarray(wrench.contact_wrenches(pts, nrm, mu, centre, scale, num_edges=6, torsion=0.02))
    assert soft.shape == (4 * 8, 6) and wrench.wrenches_per_contact(6, 0.02) == 8
    for i in range(4):
        extra = soft[8 * i + 6 : 8 * i + 8]
        spin = np.cross(pts[i] - centre, nrm[i])
        np.testing.assert_allclose(extra[:, :3], [nrm[i], nrm[i]], atol=DEF_TOL)
        np.testing.assert_allclose(extra[:, 3:], [(spin + 0.02 * nrm[i]) / scale, (spin - 0.02 * nrm[i]) / scale], atol=DEF_TOL)


def test_mask_copies_an_active_contact_and_all_inactive_is_zero():
    rng = np.random.default_rng(2)
    pts, nrm = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    mask = np.array([False, True, False, True, True])
    w = np.asarray(wrench.contact_wrenches(pts, nrm, 0.5, np.zeros(3), 1.0, mask=mask))
    active = active_rows(w, mask)
    assert all(np.any(np.all(np.isclose(row, active, atol=0), axis=1)) for row in w)  # nothing new
    full = np.asarray(wrench.contact_wrenches(pts[mask], nrm[mask], 0.5, np.zeros(3), 1.0))
    np.testing.assert_array_equal(active, full)
    none = np.asarray(wrench.contact_wrenches(pts, nrm, 0.5, np.zeros(3), 1.0, mask=np.zeros(5, bool)))
    assert np.all(none == 0)


def test_torque_scale_and_enclosing_radius():
    rng = np.random.default_rng(3)
    v, c = rng.normal(size=(50, 3)), rng.normal(size=3)
    assert np.isclose(float(wrench.torque_scale(v, c)), np.linalg.norm(v - c, axis=1).max(), rtol=1e-12)
    w = rng.normal(size=(40, 6))
    mask = rng.random(40) < 0.6
    expect = np.linalg.norm(w[mask] - w[mask].mean(0), axis=1).max()
    assert np.isclose(float(quality.enclosing_radius(w, mask)), expect, rtol=1e-12)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match=r"\(k, 6\)"):
        quality.epsilon(jnp.zeros((10, 5)))
    with pytest.raises(ValueError, match="num_edges"):
        wrench.friction_cone(jnp.array([0.0, 0.0, 1.0]), 0.5, 2)
    with pytest.raises(ValueError, match="budget"):
        quality.epsilon(jnp.zeros((10, 6)), budget=0)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        wrench.contact_wrenches(np.zeros((3, 3)), np.zeros((2, 3)), 0.5, np.zeros(3), 1.0)


# ---------------------------------------------------------------- analytic grasps


def test_analytic_grasps():
    axis = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    tetra = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    equator = np.array([[np.cos(a), np.sin(a), 0.0] for a in 2 * np.pi * np.arange(3) / 3])
    hard = [
        _sphere(axis, 0.5),  # antipodal pinch: rank 5, epsilon 0
        _sphere(tetra, 0.5),
        _sphere(equator, 0.5),
        _sphere([[0.3, 0.1, -1], [-0.2, 0.3, -1], [0.1, -0.3, -1], [-0.2, -0.2, -1]], 0.3),  # all below
    ]
    w, mask = _grasps(hard)
    eps, fc, _ = _quality(w)
    assert abs(eps[0]) < 1e-9 and not fc[0]
    assert not lp_force_closure(active_rows(w[0], mask[0]))[0]
    for i in (1, 2):
        ref, ok = qhull_epsilon(active_rows(w[i], mask[i]))
        assert ok and ref > 0 and fc[i] and np.isclose(eps[i], ref, rtol=1e-6)
    # Cones confined to z > 0 (normals within 17 deg of +z, mu 0.3): the hull misses the origin.
    dist, _ = qp_distance(active_rows(w[3], mask[3]))
    assert not fc[3] and dist > 0.1 and np.isclose(-eps[3], dist, atol=DIST_TOL)

    soft, smask = _grasps([_sphere(axis, 0.5)], soft=True)  # the same pinch with torsion 0.02
    assert soft.shape[1:] == (40, 6)
    eps_s, fc_s, _ = _quality(soft)
    ref, ok = qhull_epsilon(active_rows(soft[0], smask[0]))
    assert ok and ref > 0 and fc_s[0] and np.isclose(eps_s[0], ref, rtol=1e-6)
    assert lp_force_closure(active_rows(soft[0], smask[0]))[0]


def test_rigid_motion_invariance():
    """Translating contacts and centre together leaves the wrenches unchanged; rotating
    them rotates forces and torques alike. (The 8-edge pyramids follow each normal's
    tangent frame, so rotating contacts also turns the pyramids about their normals:
    at the contact level epsilon is invariant only up to the pyramid's own error.)"""
    rng = np.random.default_rng(4)
    cs = random_contact_sets(rng, 6, contacts=(4, CONTACTS), fractions=(0.8, 0.2))
    shift = rng.normal(size=3)
    w0 = np.asarray(_build(cs.points, cs.normals, cs.mu, cs.mask, cs.center, cs.torque_scale))
    w1 = np.asarray(_build(cs.points + shift, cs.normals, cs.mu, cs.mask, cs.center + shift, cs.torque_scale))
    np.testing.assert_allclose(w1, w0, atol=1e-12)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    six = np.kron(np.eye(2), rot)  # the same rotation on forces and torques
    e0 = _quality(w0)[0]
    e1 = _quality(w0 @ six.T)[0]
    ref = np.array([qhull_epsilon(active_rows(w, m))[0] for w, m in zip(w0, cs.mask)])
    np.testing.assert_allclose(e1, e0, rtol=1e-6, atol=1e-9)
    closed = ref > MARGIN
    assert closed.sum() >= 2
    np.testing.assert_allclose(e0[closed], ref[closed], rtol=1e-6)


# ---------------------------------------------------------------- random sets vs scipy


def test_epsilon_against_qhull(random_sets):
    w, mask, ref, eps, fc = random_sets
    closed = ref > MARGIN
    assert 0.25 < closed.mean() < 0.75  # a real mix of closed and open sets
    rel = np.abs(eps[closed] - ref[closed]) / ref[closed]
    assert np.percentile(rel, 99) <= REL_TOL_P99, np.percentile(rel, [50, 99, 100])
    assert np.all(eps[closed] >= ref[closed] - UPPER_BOUND_SLACK)  # candidates only bound from above
    assert not np.any(np.isnan(eps))


def test_force_closure_against_linprog(random_sets):
    w, mask, ref, eps, fc = random_sets
    compared = undecided = 0
    for i in range(len(w)):
        verdict, s = lp_force_closure(active_rows(w[i], mask[i]))
        undecided += np.isnan(s)
        margin = s if verdict else (-ref[i] if s < 0 else 0.0)  # s < 0: LP infeasible, origin outside
        if margin > MARGIN:
            compared += 1
            assert fc[i] == verdict, (i, verdict, s, eps[i], ref[i])
    assert compared > 0.8 * len(w) and undecided < 0.01 * len(w)


def test_distance_outside_against_nnls(random_sets):
    w, mask, ref, eps, fc = random_sets
    outside = np.flatnonzero(ref < -MARGIN)[:150]
    assert len(outside) > 50
    for i in outside:
        dist, lower = qp_distance(active_rows(w[i], mask[i]))
        assert lower - DIST_TOL <= -eps[i] <= dist + DIST_TOL, (i, -eps[i], dist, lower)
        assert abs(-eps[i] - dist) <= DIST_TOL


def test_float32_against_qhull(random_sets):
    w, mask, ref, eps64, fc64 = random_sets
    eps, fc, _ = _quality(w.astype(np.float32))
    assert eps.dtype == np.float32
    big = ref >= F32_MIN_EPS
    rel = np.abs(eps[big] - ref[big]) / ref[big]
    assert np.percentile(rel, 99) <= F32_REL_TOL_P99
    clear = (ref >= F32_MIN_EPS) | (ref <= -F32_MIN_EPS)
    assert np.all(fc[clear] == (ref[clear] > 0))


# ---------------------------------------------------------------- batching, gradients, degenerate inputs


def test_single_nested_and_batched_calls_agree(random_sets):
    w, _, _, eps, _ = random_sets
    single = jax.jit(quality.epsilon)
    for i in range(3):
        assert np.isclose(float(single(jnp.asarray(w[i]))), eps[i], rtol=1e-12, atol=1e-15)
    nested = jax.jit(jax.vmap(jax.vmap(quality.epsilon)))(jnp.asarray(w[:6].reshape(2, 3, *w.shape[1:])))
    np.testing.assert_allclose(np.asarray(nested).reshape(-1), eps[:6], rtol=1e-12, atol=1e-15)
    before = _solve_block._cache_size()
    _quality(w[:BLOCK] * 1.5)
    assert _solve_block._cache_size() == before  # new values, same shapes: no retrace


COMPACT_BATCH = 2 * BLOCK + 22  # over two walk chunks, a multiple of neither chunk size
# Batched and single-grasp programs round differently (Wolfe stops anywhere within its
# duality-gap tolerance): 1.3e-10 relative seen on an outside grasp, as before the compaction.
COMPACT_RTOL = 1e-9
_solve_compact = jax.jit(jax.vmap(lambda w: (*quality.grasp_quality(w), quality.candidate_directions(w))))


def test_compaction_matches_single_grasps(random_sets):
    """Only grasps Wolfe does not certify outside run the polar walks (moved to the front of
    the batch and back): each grasp gets the result it gets alone, whatever the mix and
    order of inside and outside grasps, also with none or all of them inside."""
    w, _, ref, eps_fixture, fc_fixture = random_sets
    inside, outside = np.flatnonzero(ref > MARGIN), np.flatnonzero(ref < -MARGIN)
    assert len(inside) >= COMPACT_BATCH and len(outside) >= COMPACT_BATCH
    runs = np.resize([1, 3, 2, 4, 1, 1, 5, 2], COMPACT_BATCH)  # alternate runs, outside first
    kinds = np.concatenate([np.full(r, i % 2) for i, r in enumerate(runs)])[:COMPACT_BATCH]
    mixed = np.empty(COMPACT_BATCH, int)
    mixed[kinds == 0] = outside[: np.sum(kinds == 0)]
    mixed[kinds == 1] = inside[: np.sum(kinds == 1)]
    single = jax.jit(quality.grasp_quality)
    tiny = jax.jit(jax.vmap(quality.grasp_quality))
    for batch in (mixed, inside[:COMPACT_BATCH], outside[:COMPACT_BATCH], mixed[:3]):
        run = _solve_compact if len(batch) == COMPACT_BATCH else tiny
        eps, fc = (np.asarray(o) for o in run(jnp.asarray(w[batch]))[:2])
        alone = [single(jnp.asarray(w[i])) for i in batch]
        np.testing.assert_allclose(eps, [float(e) for e, _ in alone], rtol=COMPACT_RTOL, atol=1e-15)
        np.testing.assert_array_equal(fc, [bool(f) for _, f in alone])
        np.testing.assert_allclose(eps, eps_fixture[batch], rtol=COMPACT_RTOL, atol=1e-15)
        np.testing.assert_array_equal(fc, fc_fixture[batch])
    # Grasps certified outside skip the walks: their four candidates are all -x*/|x*|.
    u = np.asarray(_solve_compact(jnp.asarray(w[mixed]))[2])
    out = kinds == 0
    assert 0.3 < out.mean() < 0.7 and np.all(u[out] == u[out][:, :1])


def test_epsilon_gradient_matches_finite_differences():
    rng = np.random.default_rng(5)
    cs = random_contact_sets(rng, 40, contacts=(5, 5), fractions=(1.0, 0.0))
    w = np.asarray(_build(cs.points, cs.normals, cs.mu, cs.mask, cs.center, cs.torque_scale))
    ref = np.array([qhull_epsilon(x)[0] for x in w])
    eps = _quality(w)[0]
    pick = np.flatnonzero((ref > 1e-3) & np.isclose(eps, ref, rtol=1e-6))[:GRAD_BATCH]
    assert len(pick) == GRAD_BATCH
    args = (cs.points[pick], cs.normals[pick], cs.mu[pick], cs.mask[pick], cs.center[pick], cs.torque_scale[pick])
    g_points = np.asarray(_grad_epsilon(*args)[0])
    d = rng.normal(size=g_points.shape)
    plus = _quality(_build(args[0] + FD_STEP * d, *args[1:]))[0]
    minus = _quality(_build(args[0] - FD_STEP * d, *args[1:]))[0]
    fd = (plus - minus) / (2 * FD_STEP)
    np.testing.assert_allclose(fd, np.sum(g_points * d, axis=(1, 2)), rtol=FD_TOL, atol=1e-8)


def test_surrogate_gradient_matches_finite_differences():
    rng = np.random.default_rng(6)
    cs = random_contact_sets(rng, GRAD_BATCH, contacts=(5, 5))
    args = (cs.points, cs.normals, cs.mu, cs.mask, cs.center, cs.torque_scale)
    w = np.asarray(_build(*args))
    u = _quality(w)[2]
    f = jax.jit(jax.vmap(quality.soft_epsilon))
    grad_w = jax.jit(jax.vmap(jax.grad(quality.soft_epsilon)))
    d = rng.normal(size=w.shape)
    fd = (np.asarray(f(w + FD_STEP * d, u)) - np.asarray(f(w - FD_STEP * d, u))) / (2 * FD_STEP)
    np.testing.assert_allclose(fd, np.sum(np.asarray(grad_w(w, u)) * d, axis=(1, 2)), rtol=FD_TOL, atol=1e-8)
    # The public surrogate is that function at the solver's directions: its gradient
    # through the contacts is the chain rule of the one above.
    dp = rng.normal(size=cs.points.shape)
    step = FD_STEP_POINTS
    fd_p = (
        np.asarray(f(_build(cs.points + step * dp, *args[1:]), u)) - np.asarray(f(_build(cs.points - step * dp, *args[1:]), u))
    ) / (2 * step)
    g_points = np.asarray(_grad_surrogate(*args)[0])
    np.testing.assert_allclose(fd_p, np.sum(g_points * dp, axis=(1, 2)), rtol=FD_TOL, atol=1e-8)


def test_degenerate_inputs_stay_finite():
    p = np.array([[0.0, 0.0, 0.04], [0.0, 0.0, 0.04], [0.03, 0.0, 0.0], [0.0, 0.0, -0.04], [0.0, 0.04, 0.0]])
    n = -p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-12)
    cases = [
        (p, n, np.full(5, 0.5), np.array([1, 1, 0, 0, 0], bool)),  # coincident contacts
        (p, n, np.zeros(5), np.ones(5, bool)),  # zero friction
        (p, n, np.full(5, 0.5), np.array([1, 0, 0, 0, 0], bool)),  # a single contact
        (p, n, np.full(5, 0.5), np.zeros(5, bool)),  # no active contact
        (p, np.zeros_like(n), np.full(5, 0.5), np.ones(5, bool)),  # zero normals
    ]
    cases += cases[: GRAD_BATCH - len(cases)]
    args = [np.stack([c[j] for c in cases]) for j in range(4)]
    centre, scale = np.zeros((len(cases), 3)), np.full(len(cases), 0.04)
    eps, fc, u = _quality(_build(*args, centre, scale))
    assert np.all(np.isfinite(eps)) and np.all(np.isfinite(u)) and not np.any(fc)
    for grad in (_grad_epsilon, _grad_surrogate):
        grads = grad(*args, centre, scale)
        assert all(np.all(np.isfinite(np.asarray(g))) for g in grads)
