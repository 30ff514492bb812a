"""Gradient refinement (``kernels.refine``): the energy's gradient against central differences, the
descent against the exact kernel that closes the fingers again, the clutter term against the
planner's clearance check, and the batch against single candidates."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edgs_jax import robots
from edgs_kernels.candidates import evaluate_batch
from edgs_kernels.closing import contacts_at, placed_field
from edgs_kernels.clutter import clutter_clearance
from edgs_kernels.hand_points import hand_points
from edgs_kernels.quality import candidate_directions
from edgs_kernels.refine import ACTION_SCALE, Clutter, grasp_energy, refine_grasps
from edgs_kernels.sdf import SDFField
from edgs_kernels.wrench import contact_wrenches

# m and rad (float64) along a random unit direction: the fields are trilinear (kinks on the voxel faces), so
# the step is small enough that none of the ~10^3 sample points crosses a face between the two evaluations.
FD_STEP = 1e-8
FD_RTOL = 1e-5  # relative, directional derivative: jax.grad vs central differences
MU, TORSION = 0.6, 0.02
WRIST = np.array([0.0, 0.0, 0.3])  # hand root in the world, axes aligned; the table (z = 0) far below
CENTRE = WRIST + np.array([0.06, 0.0, 0.15])  # a sphere the open hand wraps (as in test_candidates)
RADIUS = 0.03
NEIGHBOUR = CENTRE + np.array([-0.04, -0.065, 0.0])  # a 3 cm sphere beside the little finger (hand -y)
BATCH = 32  # sampled candidates of the descent test (one compile)
STEPS = 40

hand = robots.inspire_hand()
points = hand_points(hand)


def _sphere_field(centre, radius, dtype, nodes=40, half=0.06):
    origin = np.asarray(centre) - half
    voxel = 2 * half / (nodes - 1)
    g = origin + voxel * np.stack(np.meshgrid(*[np.arange(nodes)] * 3, indexing="ij"), -1)
    values = np.linalg.norm(g - centre, axis=-1) - radius
    return SDFField(jnp.asarray(origin, dtype), jnp.asarray(voxel, dtype), jnp.asarray(values, dtype))


def _evaluate(scene, poses, h_pre, travel):
    f = jnp.float32
    return jax.jit(lambda p, h: evaluate_batch(
        hand, points, scene, p, h, f(MU), jnp.asarray(CENTRE, f), f(RADIUS), f(0.003), f(TORSION), f(travel),
        f(0.005 if travel else 0.0), table_stop=True))(jnp.asarray(poses, f), jnp.asarray(h_pre, f))


def _sampled(rng, n):
    poses = np.tile(np.concatenate([WRIST, np.zeros(3)]), (n, 1))
    poses[:, :3] += rng.normal(0.0, 0.015, (n, 3))
    poses[:, 3:] += rng.normal(0.0, 0.25, (n, 3))
    h_pre = np.zeros((n, 6))
    h_pre[:, 5] = rng.uniform(0.3, 1.0, n)
    return poses, h_pre


def _energy(scene, clutter, margin):
    """grasp_energy(action, palm_active) about the sphere, every finger drawn onto it, with the clutter term."""
    return lambda a, palm: grasp_energy(
        hand, points, scene, a, jnp.ones(5, bool), palm, jnp.float32(MU), jnp.asarray(CENTRE, jnp.float32),
        jnp.float32(RADIUS), jnp.float32(TORSION), clutter=Clutter(clutter, margin, jnp.float32(0.08), 0.3))


_refine32 = jax.jit(lambda scene, a, palm, clutter, margin: refine_grasps(
    _energy(scene, clutter, margin), a, palm, steps=STEPS, learning_rate=0.5))


def test_energy_gradient_matches_finite_differences():
    f64 = jnp.float64
    scene = placed_field(_sphere_field(CENTRE, RADIUS, np.float64))
    clutter = _sphere_field(NEIGHBOUR, 0.03, np.float64)
    c = _evaluate(placed_field(_sphere_field(CENTRE, RADIUS, np.float32)), *_sampled(np.random.default_rng(0), BATCH),
                  0.03)
    rng = np.random.default_rng(4)
    checked = 0
    for i in np.flatnonzero(np.asarray(c.num_active) >= 3):
        action = np.asarray(c.action[i], dtype=float)
        action[6:] = np.clip(action[6:], 0.05, 0.95)  # off the bounds of h, where the clip is not smooth
        action[:3] += 0.002 * rng.normal(size=3)  # off the closing's exact touch: every term has a slope
        active = np.asarray(c.closing.contact_active[i])
        palm = bool(c.closing.palm_active[i])
        touch = contacts_at(hand, points, scene, jnp.asarray(action[:3]), jnp.asarray(action[3:6]),
                            jnp.asarray(action[6:]))
        wrenches = contact_wrenches(jnp.concatenate([touch.pos, touch.palm_pos[None]]),
                                    jnp.concatenate([touch.normal, touch.palm_normal[None]]), MU,
                                    jnp.asarray(CENTRE), RADIUS, mask=jnp.asarray(np.append(active, palm)),
                                    torsion=TORSION)
        u = candidate_directions(wrenches)  # held fixed: the energy's quality term is smooth at fixed directions

        def energy(a):
            return grasp_energy(hand, points, scene, a, jnp.asarray(active), jnp.asarray(palm), f64(MU),
                                jnp.asarray(CENTRE), f64(RADIUS), f64(TORSION),
                                clutter=Clutter(clutter, 0.005, f64(0.08), 0.3), directions=u)

        terms = energy(jnp.asarray(action))
        if not (float(terms.gap) > 0 and float(terms.clutter) > 0 and float(terms.penetration) > 0):
            continue  # a grasp clear of the neighbour or the object: not every term would be checked
        g = np.asarray(jax.grad(lambda a: energy(a).total)(jnp.asarray(action)))
        d = rng.normal(size=12)
        d /= np.linalg.norm(d)
        fd = (float(energy(jnp.asarray(action + FD_STEP * d)).total)
              - float(energy(jnp.asarray(action - FD_STEP * d)).total)) / (2 * FD_STEP)
        np.testing.assert_allclose(g @ d, fd, rtol=FD_RTOL, atol=1e-6)
        checked += 1
        if checked == 4:
            break
    assert checked == 4


def test_refinement_closes_more_candidates_when_the_kernel_closes_them_again():
    scene = placed_field(_sphere_field(CENTRE, RADIUS, np.float32))
    poses, h_pre = _sampled(np.random.default_rng(0), BATCH)
    before = _evaluate(scene, poses, h_pre, 0.03)
    empty = _sphere_field(np.array([5.0, 5.0, 5.0]), 0.01, np.float32)  # no clutter anywhere near
    refined = _refine32(scene, before.action, before.closing.palm_active, empty, jnp.float32(0.005))
    assert np.asarray(refined.actions).shape == (BATCH, 12)
    assert np.all(np.asarray(refined.energy) <= np.asarray(refined.start_energy))
    a = np.asarray(refined.actions)
    pre = np.zeros((BATCH, 6))
    pre[:, 5] = a[:, 11]
    after = _evaluate(scene, a[:, :6], pre, 0.0)  # closed again from open, no approach slide
    fc0, fc1 = np.asarray(before.force_closure), np.asarray(after.force_closure)
    e1 = np.asarray(after.epsilon)
    assert fc1.sum() >= 2 * fc0.sum(), (fc0.sum(), fc1.sum())  # 9 -> 21 when written
    assert (fc1 & ~fc0).sum() >= 8
    assert np.median(e1[fc1 & ~fc0]) > 0.05  # not just across the boundary


def test_the_clutter_term_takes_the_hand_out_of_a_neighbour():
    scene = placed_field(_sphere_field(CENTRE, RADIUS, np.float32))
    poses, h_pre = _sampled(np.random.default_rng(0), BATCH)
    before = _evaluate(scene, poses, h_pre, 0.03)
    neighbour = _sphere_field(NEIGHBOUR, 0.03, np.float32)
    bend = np.asarray(points.closing)  # the approach opens the bending DOFs by 0.3, as the planner's check
    check = jax.jit(jax.vmap(lambda a: clutter_clearance(
        hand, points, neighbour, a[:6], a[6:].at[bend].add(-0.3).clip(0.0, 1.0), a[6:], jnp.float32(0.08))))
    c0 = np.asarray(check(before.action))
    fc0 = np.asarray(before.force_closure)
    intruding = fc0 & (c0 < 0.0)
    assert intruding.sum() >= 3  # force-closure grasps whose hand goes into the neighbour
    refined = _refine32(scene, before.action, before.closing.palm_active, neighbour, jnp.float32(0.005))
    c1 = np.asarray(check(refined.actions))
    assert np.median(c1[intruding] - c0[intruding]) > 0.005  # the hand backs out of it
    assert np.mean(c1[intruding] >= 0.0) >= 0.5


def test_a_batch_refines_each_candidate_on_its_own():
    scene = placed_field(_sphere_field(CENTRE, RADIUS, np.float32))
    c = _evaluate(scene, *_sampled(np.random.default_rng(1), BATCH), 0.03)
    other = _evaluate(scene, *_sampled(np.random.default_rng(2), BATCH), 0.03)
    empty = _sphere_field(np.array([5.0, 5.0, 5.0]), 0.01, np.float32)
    whole = np.asarray(_refine32(scene, c.action, c.closing.palm_active, empty, jnp.float32(0.005)).actions)
    half = BATCH // 2  # the second half replaced by other candidates, the first half permuted
    order = np.random.default_rng(3).permutation(half)
    mixed_a = jnp.concatenate([c.action[order], other.action[half:]])
    mixed_p = jnp.concatenate([c.closing.palm_active[order], other.closing.palm_active[half:]])
    mixed = np.asarray(_refine32(scene, mixed_a, mixed_p, empty, jnp.float32(0.005)).actions)
    np.testing.assert_allclose(mixed[:half], whole[order], atol=1e-5)
    assert not np.allclose(mixed[half:], whole[half:], atol=1e-3)


BOWL_TOL = 0.5  # ACTION_SCALE units (half an Adam step at learning rate 1) from the bowl's minimum


def test_any_energy_descends_to_its_minimum_with_h_kept_in_range():
    """A user's energy (a quadratic bowl about per-candidate targets, in ACTION_SCALE units): Adam reaches
    the targets, and a target with h outside [0, 1] ends on the bound; each candidate's best iterate is kept."""
    rng = np.random.default_rng(4)
    targets = rng.normal(0.0, 1.0, (6, 12)) * np.asarray(ACTION_SCALE) * 20
    targets[:, 6:] = rng.uniform(0.1, 0.9, (6, 6))
    targets[0, 6] = 1.3  # beyond the closed bound
    scale = jnp.asarray(ACTION_SCALE)

    def bowl(a, target):
        return jnp.sum(((a - target) / scale) ** 2)

    out = jax.jit(lambda a, t: refine_grasps(bowl, a, t, steps=400, learning_rate=1.0))(
        jnp.zeros((6, 12)).at[:, 6:].set(0.5), jnp.asarray(targets))
    expected = targets.copy()
    expected[0, 6] = 1.0
    assert np.max(np.abs(np.asarray(out.actions) - expected) / np.asarray(ACTION_SCALE)) < BOWL_TOL
    history = np.asarray(out.history)
    np.testing.assert_allclose(np.asarray(out.energy), history.min(axis=0))
    assert history.shape == (401, 6) and np.all(np.asarray(out.energy) < np.asarray(out.start_energy))


def test_bad_inputs_name_the_problem():
    scene = placed_field(_sphere_field(CENTRE, RADIUS, np.float32))
    energy = _energy(scene, _sphere_field(np.array([5.0, 5.0, 5.0]), 0.01, np.float32), 0.005)
    with pytest.raises(ValueError, match=r"actions must be \(N, 12\)"):
        refine_grasps(energy, jnp.zeros((2, 11)), jnp.zeros(2, bool))
    with pytest.raises(ValueError, match="steps >= 1"):
        refine_grasps(energy, jnp.zeros((2, 12)), jnp.zeros(2, bool), steps=0)
    with pytest.raises(ValueError, match="per-candidate argument 0 must have a leading axis of the 2 actions"):
        refine_grasps(energy, jnp.zeros((2, 12)), jnp.zeros(3, bool))
