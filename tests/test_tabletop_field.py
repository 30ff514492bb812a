"""The tabletop completion field against analytic signed distances of a box and a small sphere on the table."""

import numpy as np

from edgs_jax.tabletop_field import interior_nodes, is_low_round, occupancy, tabletop_field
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


def _sphere_points(radius, spacing=0.0015):
    """A sphere resting on z = 0 at the origin as a camera above and in front (-x) sees it: its upper
    half and the front of its lower half."""
    n = max(int(4 * np.pi * radius**2 / spacing**2), 200)
    k = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1 - 2 * k / n), np.pi * (1 + 5**0.5) * k
    unit = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1)
    seen = (unit[:, 2] >= 0.0) | (unit[:, 0] < -0.3)
    return radius * unit[seen] + np.array([0.0, 0.0, radius])


def _sphere_sdf(p, radius):
    return np.linalg.norm(p - np.array([0.0, 0.0, radius]), axis=1) - radius


def test_a_low_sphere_is_closed_by_mirroring():
    """A 3.2 cm sphere (a strawberry's size): extruded to the table its lower half would be solid out to
    the equator's radius; mirrored about mid-height the field matches the sphere within a voxel."""
    radius = 0.016
    pts = _sphere_points(radius)
    assert is_low_round(pts)
    field = tabletop_field(pts, nodes=40)
    voxel = float(field.voxel)
    rng = np.random.default_rng(1)
    p = rng.uniform(-1.3, 1.3, size=(4000, 3)) * radius + np.array([0.0, 0.0, radius])
    p = p[p[:, 2] > 0.0]
    err = np.abs(np.asarray(sdf(field, p)) - _sphere_sdf(p, radius))
    assert err.max() < VOXEL_SLACK * voxel + 1e-3
    extruded, origin, v = occupancy(pts, 40)  # the premise: the extrusion fills under the equator
    nodes = origin + v * np.argwhere(extruded)
    assert (_sphere_sdf(nodes, radius) > 2 * v).sum() > 50


def test_only_low_round_targets_are_mirrored():
    """A box, a 3 cm high box (a sponge's flat top), a sphere 6 cm high and a lying elongated ellipsoid
    (a tube) keep the extrusion; the last two would change if mirrored."""
    assert not is_low_round(_seen_points())  # 6 cm box
    assert not is_low_round(_seen_points() * np.array([1.0, 1.0, 0.5]))
    for pts in (_sphere_points(0.03), _sphere_points(0.014) * np.array([4.0, 1.0, 1.0])):
        assert not is_low_round(pts)
        inside = np.asarray(tabletop_field(pts, nodes=40).values) < 0
        np.testing.assert_array_equal(inside, occupancy(pts, 40)[0])
        assert (inside != occupancy(pts, 40, mirror=True)[0]).sum() > 50
