"""The tabletop completion field against analytic signed distances of a box on the table."""

import numpy as np

from edgs_jax.tabletop_field import interior_nodes, tabletop_field
from edgs_kernels.sdf import sdf

HALF = np.array([0.04, 0.025, 0.03])  # box half extents (m), resting on z = 0
CENTRE = np.array([0.02, -0.01, HALF[2]])
VOXEL_SLACK = 1.0  # errors within about one voxel (EDT on nodes + trilinear interpolation)


def _seen_points(spacing=0.002):
    """Top face and the -x side face of the box (what a camera above and in front sees)."""
    xs = np.arange(-HALF[0], HALF[0], spacing)
    ys = np.arange(-HALF[1], HALF[1], spacing)
    zs = np.arange(0.0, 2 * HALF[2], spacing)
    top = np.array([(x, y, 2 * HALF[2]) for x in xs for y in ys])
    front = np.array([(-HALF[0], y, z) for y in ys for z in zs])
    return np.vstack([top, front]) + CENTRE * np.array([1, 1, 0])


def _box_sdf(p):
    q = np.abs(p - CENTRE) - HALF
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def test_field_matches_the_box_within_a_voxel():
    field = tabletop_field(_seen_points(), nodes=40)
    voxel = float(field.voxel)
    rng = np.random.default_rng(0)
    p = CENTRE + rng.uniform(-1.4, 1.4, size=(4000, 3)) * HALF
    p = p[p[:, 2] > 0.0]
    err = np.abs(np.asarray(sdf(field, p)) - _box_sdf(p))
    assert err.max() < VOXEL_SLACK * voxel + 1e-3
    # Sign: inside negative, outside positive, away from the surface.
    far = np.abs(_box_sdf(p)) > voxel
    assert np.all(np.sign(np.asarray(sdf(field, p[far]))) == np.sign(_box_sdf(p[far])))


def test_interior_centroid_is_the_box_centre():
    field = tabletop_field(_seen_points(), nodes=40)
    np.testing.assert_allclose(interior_nodes(field).mean(axis=0), CENTRE, atol=float(field.voxel))


def test_grid_shape_is_fixed():
    small = tabletop_field(_seen_points() * 0.5, nodes=32)
    large = tabletop_field(_seen_points() * 2.0, nodes=32)
    assert small.values.shape == large.values.shape == (32, 32, 32)
