"""One grasp candidate end to end, against an independent wrench + qhull evaluation of its contacts."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import ConvexHull

from edgs_jax import robots
from edgs_kernels.candidates import K_MIN, affordance, evaluate_batch
from edgs_kernels.closing import placed_field
from edgs_kernels.hand_points import hand_points
from edgs_kernels.sdf import SDFField
from edgs_kernels.wrench import contact_wrenches

EPSILON_TOLERANCE = 2e-3  # float32 kernel vs float64 qhull on the same contacts
MU, TORSION = 0.6, 0.02
WRIST = np.array([0.0, 0.0, 0.3])  # hand root in the world, axes aligned; the table (z = 0) is far below


def _sphere_field(centre, radius, nodes=40, half=0.06):
    origin = centre - half
    voxel = 2 * half / (nodes - 1)
    g = origin + voxel * np.stack(np.meshgrid(*[np.arange(nodes)] * 3, indexing="ij"), -1)
    values = np.linalg.norm(g - centre, axis=-1) - radius
    return SDFField(jnp.asarray(origin, jnp.float32), jnp.asarray(voxel, jnp.float32), jnp.asarray(values, jnp.float32))


def _qhull_epsilon(points, normals, center, scale):
    """qhull's epsilon of the contacts' primitive wrenches (the wrench builder is tested on its own)."""
    rows = contact_wrenches(jnp.asarray(points), jnp.asarray(normals), MU, jnp.asarray(center), scale,
                            num_edges=8, torsion=TORSION)
    hull = ConvexHull(np.asarray(rows, dtype=float))
    return -hull.equations[:, -1].max()


_evaluate = None


def _run(poses, h_pre, field, center, scale):
    global _evaluate
    if _evaluate is None:
        hand = robots.inspire_hand()
        points = hand_points(hand)
        _evaluate = jax.jit(lambda f, p, h, c, s: evaluate_batch(
            hand, points, placed_field(f), p, h, jnp.float32(MU), c, s, jnp.float32(0.003), jnp.float32(TORSION),
            jnp.float32(0.0), jnp.float32(0.0)))
    f32 = jnp.float32
    return _evaluate(field, jnp.asarray(poses, f32), jnp.asarray(h_pre, f32), jnp.asarray(center, f32), jnp.asarray(scale, f32))


def test_wrapped_sphere_scores_like_qhull_on_its_contacts():
    centre = WRIST + np.array([0.06, 0.0, 0.15])
    radius = 0.03
    field = _sphere_field(centre, radius)
    poses = np.tile(np.concatenate([WRIST, np.zeros(3)]), (3, 1))
    poses[1, 0] -= 0.3  # far from the sphere: nothing to touch
    h_pre = np.zeros((3, 6))
    h_pre[:, 5] = (0.9, 0.9, 0.5)
    c = _run(poses, h_pre, field, centre, radius)
    np.testing.assert_array_equal(np.asarray(c.action[:, 6:]), np.asarray(c.closing.h))
    np.testing.assert_array_equal(np.asarray(c.action[:, :6]), poses.astype(np.float32))
    assert int(c.num_active[1]) == 0 and not bool(c.feasible[1]) and not bool(c.force_closure[1])
    for i in (0, 2):
        active = np.concatenate([np.asarray(c.closing.contact_active[i]), [bool(c.closing.palm_active[i])]])
        if active.sum() < 2:
            continue
        pos = np.vstack([np.asarray(c.closing.contact_pos[i], float), np.asarray(c.closing.palm_pos[i], float)])
        nrm = np.vstack([np.asarray(c.closing.contact_normal[i], float), np.asarray(c.closing.palm_normal[i], float)])
        ref = _qhull_epsilon(pos[active], nrm[active], centre, radius)
        assert abs(float(c.epsilon[i]) - ref) < EPSILON_TOLERANCE
        assert bool(c.force_closure[i]) == (ref > 0 and bool(c.feasible[i]))
    assert bool(c.force_closure[0])


def test_affordance_lies_between_k_min_and_one():
    centre = WRIST + np.array([0.06, 0.0, 0.15])
    c = _run(np.tile(np.concatenate([WRIST, np.zeros(3)]), (2, 1)) + np.array([[0.0] * 6, [-0.3] + [0.0] * 5]),
             np.tile([0, 0, 0, 0, 0, 0.9], (2, 1)), _sphere_field(centre, 0.03), centre, 0.03)
    k = np.asarray(jax.vmap(affordance)(c))
    assert np.all((k >= K_MIN) & (k <= 1.0))
    assert k[0] > k[1] == K_MIN


GUARD_TOL = 1e-5  # m, lowest hand point of a guarded candidate's pre-shape below the table (float32)


def test_table_guard_keeps_the_hand_out_of_the_table_and_adds_feasible_candidates():
    """A 2.5 cm sphere on the table, palm-down poses about it, many of them with the pre-shaped hand in the
    table: with ``table_guard`` no candidate's pre-shaped hand is under the table where its approach ended
    (its orientation kept), none goes more than ``max_penetration`` into it closed, and more candidates are
    feasible than without."""
    from edgs_kernels.hand_points import points_at
    from edgs_kernels.rotations import rotvec_to_mat

    hand = robots.inspire_hand()
    points = hand_points(hand)
    centre, radius = np.array([0.0, 0.0, 0.025]), 0.025
    field = _sphere_field(centre, radius)
    rng = np.random.default_rng(3)
    n = 64
    down = np.array([0.0, np.pi / 2, 0.0])  # hand x (the palm normal) along world -z
    wrist = centre + np.array([-0.15, 0.0, 0.06])
    poses = np.c_[wrist + np.c_[rng.normal(0.0, 0.01, (n, 2)), rng.uniform(-0.05, 0.01, n)],
                  down + rng.normal(0.0, 0.1, (n, 3))].astype(np.float32)
    h_pre = np.zeros((n, 6), np.float32)
    h_pre[:, 5] = rng.uniform(0.5, 1.0, n)
    f32 = jnp.float32

    def run(guard):
        fn = jax.jit(lambda p, h: evaluate_batch(
            hand, points, placed_field(field), p, h, f32(MU), jnp.asarray(centre, f32), f32(radius), f32(0.003),
            f32(TORSION), f32(0.03), f32(0.005), table_stop=True, table_guard=guard))
        return jax.tree_util.tree_map(np.asarray, fn(jnp.asarray(poses), jnp.asarray(h_pre)))

    plain, guarded = run(False), run(True)
    local = np.asarray(jax.jit(jax.vmap(lambda h: points_at(hand, points, h)))(jnp.asarray(h_pre)))  # (n, P, 3)
    R = np.asarray(jax.vmap(rotvec_to_mat)(jnp.asarray(guarded.action[:, 3:6])))
    world = np.einsum("nij,npj->npi", R, local) + guarded.action[:, None, :3]
    assert np.min(world[..., 2] - np.asarray(points.radius)[None, :]) >= -GUARD_TOL
    np.testing.assert_allclose(guarded.action[:, 3:6], poses[:, 3:6])
    starts_low = np.asarray(plain.closing.penetration_table) > 0.003
    assert starts_low.sum() >= n // 4  # the case is built to put many hands into the table
    assert guarded.feasible.sum() > plain.feasible.sum()
    assert not (np.asarray(guarded.closing.penetration_table) > 0.003).any()
