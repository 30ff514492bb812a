"""Voxel SDF kernel and field builders against trimesh's exact distance, finite
differences, and geometric single-view clouds of a sphere and a box."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from edgs_jax import objects
from edgs_jax.errors import InputError
from edgs_kernels.sdf import SDFField, point_triangle_distance_sq, sdf_and_normal, sdf_normal
from edgs_kernels.sdf import sdf as sdf_query
from mesh_reference import signed_distance

VOXEL = 0.005  # m, test grids (coarser than the default to keep the suite fast)
PADDING = 0.015  # m
NODE_TOLERANCE = 1e-5  # m, node values vs the exact distance (float32 storage)
QUERY_TOLERANCE = VOXEL  # m, interpolated distance vs exact anywhere in the grid
NORMAL_TOLERANCE_DEG = 10.0  # away from edges (the exact field turns < SMOOTH_DEG over the cell)
SMOOTH_DEG = 5.0
MIN_SMOOTH_POINTS = 10  # of SAMPLES near-surface points (the faceted apple has the fewest)
FACET_DEG = 15.0  # cells across a facet kink below this (the 28-gon can: 12.9 degrees)
GRADIENT_RTOL = 1e-6  # jax.grad vs central differences of the float64 interpolant
FD_STEP = 1e-7  # m
TRIANGLE_TOLERANCE = 1e-12  # m, point-triangle distance vs trimesh (float64)
CLOUD_OFFSET = 0.004  # m, offsets off the seen surface that must get the right sign
SIGN_DEPTH = 0.6 * VOXEL  # m, inward points at least this deep (exactly) must read negative
SAMPLES = 500

OBJECTS = ("spam_can", "apple", "mug")


@pytest.fixture(scope="module")
def fields():
    return {name: objects.sdf_field(objects.get(name), voxel=VOXEL, padding=PADDING) for name in OBJECTS}


def _grid_box(field):
    lo = np.asarray(field.origin, dtype=np.float64)
    return lo, lo + float(field.voxel) * (np.array(field.values.shape) - 1)


_query = jax.jit(sdf_query)
_query_normal = jax.jit(sdf_and_normal)


@pytest.mark.parametrize("name", OBJECTS)
def test_mesh_field_matches_exact_distance(fields, name):
    field, mesh = fields[name], objects.get(name).mesh
    rng = np.random.default_rng(0)
    values = np.asarray(field.values)
    index = np.stack([rng.integers(0, n, SAMPLES) for n in values.shape], axis=-1)
    nodes = np.asarray(field.origin) + float(field.voxel) * index
    node_error = np.abs(values[tuple(index.T)] - signed_distance(mesh, nodes))
    assert node_error.max() < NODE_TOLERANCE
    lo, hi = _grid_box(field)
    points = rng.uniform(lo, hi, size=(SAMPLES, 3))
    error = np.abs(np.asarray(_query(field, jnp.asarray(points))) - signed_distance(mesh, points))
    assert error.max() < QUERY_TOLERANCE


def _near_surface(mesh, rng):
    """(SAMPLES, 3) points within 1.5 voxels of the surface, off it by at least 0.1 voxel."""
    face = rng.choice(len(mesh.faces), size=SAMPLES, p=mesh.area_faces / mesh.area)
    weights = rng.dirichlet(np.ones(3), size=SAMPLES)
    on_surface = np.einsum("nk,nki->ni", weights, mesh.triangles[face])
    offset = rng.uniform(0.1, 1.5, SAMPLES) * rng.choice([-1.0, 1.0], SAMPLES) * VOXEL
    return on_surface + offset[:, None] * mesh.face_normals[face]


def _cell_directions(mesh, points):
    """Exact field directions (n, 9, 3) at each point and the 8 corners of the cube of
    half-size VOXEL around it (which holds every node its trilinear value uses)."""
    corners = VOXEL * np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T
    stencil = (points[:, None, :] + np.concatenate([np.zeros((1, 3)), corners])[None]).reshape(-1, 3)
    closest, distance, _ = trimesh.proximity.closest_point(mesh, stencil)
    sign = np.sign(signed_distance(mesh, stencil))
    direction = (stencil - closest) / np.maximum(distance, 1e-12)[:, None] * sign[:, None]
    return direction.reshape(len(points), 9, 3)


def _angle_deg(u, v):
    return np.degrees(np.arccos(np.clip(np.einsum("...i,...i->...", u, v), -1.0, 1.0)))


@pytest.mark.parametrize("name", OBJECTS + ("pringles_can",))
def test_normals_away_from_edges(fields, name):
    """Where the exact field turns by less than a bound over the voxel cube (no edge or facet
    kink of that size inside it), the normal is within that bound of the exact direction."""
    mesh = objects.get(name).mesh
    field = fields[name] if name in fields else objects.sdf_field(objects.get(name), voxel=VOXEL, padding=PADDING)
    points = _near_surface(mesh, np.random.default_rng(1))
    direction = _cell_directions(mesh, points)
    _, normal = _query_normal(field, jnp.asarray(points))
    turn = _angle_deg(direction, direction[:, :1]).max(axis=1)  # (n,) largest turn of the field in the cube
    error = _angle_deg(np.asarray(normal), direction[:, 0])
    smooth = turn < SMOOTH_DEG
    assert smooth.sum() >= MIN_SMOOTH_POINTS
    assert error[smooth].max() < NORMAL_TOLERANCE_DEG
    facets = turn < FACET_DEG  # cells crossing a mild facet kink: the error stays below the kink
    assert error[facets].max() < FACET_DEG


def test_out_of_grid_points_are_outside_and_bounded(fields):
    field = fields["apple"]
    lo, hi = _grid_box(field)
    centre = 0.5 * (lo + hi)
    directions = np.random.default_rng(2).normal(size=(64, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for reach in (0.01, 0.1, 10.0):
        points = centre + (0.5 * np.linalg.norm(hi - lo) + reach) * directions
        value, normal = _query_normal(field, jnp.asarray(points))
        box_distance = np.linalg.norm(points - np.clip(points, lo, hi), axis=1)
        exact = signed_distance(objects.get("apple").mesh, points)
        assert np.all(np.asarray(value) >= box_distance - 1e-9)  # never inside, at least the box distance
        assert np.all(np.asarray(value) <= exact + 2.0 * np.linalg.norm(hi - lo))  # and bounded above
        outward = np.einsum("ni,ni->n", np.asarray(normal), points - np.clip(points, lo, hi))
        assert np.all(outward > 0.0)
    beyond = np.array([[hi[0] + 0.05, centre[1], centre[2]]])
    face = np.array([[hi[0], centre[1], centre[2]]])
    assert float(_query(field, jnp.asarray(beyond))[0]) == pytest.approx(float(_query(field, jnp.asarray(face))[0]) + 0.05)


def _float64(field: SDFField) -> SDFField:
    return SDFField(*(jnp.asarray(x, jnp.float64) for x in field))


def test_gradient_matches_finite_differences(fields):
    field = _float64(fields["mug"])
    lo, hi = _grid_box(field)
    rng = np.random.default_rng(3)
    cells = rng.integers(0, np.array(field.values.shape) - 1, size=(64, 3))
    inside = lo + VOXEL * (cells + rng.uniform(0.05, 0.95, size=(64, 3)))  # off the cell faces
    outside = hi + rng.uniform(0.01, 0.05, size=(16, 3))
    points = jnp.asarray(np.concatenate([inside, outside]))
    total = lambda p: jnp.sum(sdf_query(field, p))  # noqa: E731
    gradient = np.asarray(jax.grad(total)(points))
    steps = [FD_STEP * e[None, :] for e in np.eye(3)]
    fd = np.stack([(np.asarray(sdf_query(field, points + h)) - np.asarray(sdf_query(field, points - h)))
                   / (2.0 * FD_STEP) for h in steps], axis=-1)
    np.testing.assert_allclose(gradient, fd, rtol=GRADIENT_RTOL, atol=GRADIENT_RTOL)
    unit = gradient / np.linalg.norm(gradient, axis=1, keepdims=True)
    np.testing.assert_allclose(np.asarray(sdf_normal(field, points)), unit, atol=1e-12)
    assert np.all(np.isfinite(np.asarray(jax.grad(total)(jnp.asarray(lo[None])))))  # on the grid corner


def test_float32_points_give_float32_and_no_retrace(fields):
    field = fields["spam_can"]
    points = jnp.zeros((8, 3), jnp.float32)
    assert _query(field, points).dtype == jnp.float32
    value, normal = _query_normal(field, points)
    assert value.dtype == normal.dtype == jnp.float32
    before = _query._cache_size()
    shifted = SDFField(field.origin, field.voxel, field.values + 0.001)  # new values, same shapes
    _query(shifted, points + 0.01)
    assert _query._cache_size() == before


def test_field_shape_and_builder_inputs_are_checked():
    flat = SDFField(jnp.zeros(3), jnp.asarray(0.01), jnp.zeros((1, 4, 4)))
    with pytest.raises(ValueError, match="every n >= 2"):
        sdf_query(flat, jnp.zeros((2, 3)))
    with pytest.raises(InputError, match="voxel > 0"):
        objects.sdf_field(objects.get("apple"), voxel=0.0)


def test_point_triangle_distance_matches_trimesh():
    rng = np.random.default_rng(4)
    triangles = rng.normal(size=(200, 3, 3))
    triangles[:10, 2] = triangles[:10, 1]  # degenerate: a segment
    triangles[10:20, 1:] = triangles[10:20, :1]  # degenerate: a point
    points = rng.normal(size=(200, 3)) * 2.0
    ours = np.sqrt(np.asarray(jax.vmap(lambda p, t: point_triangle_distance_sq(p, t[None])[0])(
        jnp.asarray(points), jnp.asarray(triangles))))
    closest = trimesh.triangles.closest_point(triangles[20:], points[20:])
    np.testing.assert_allclose(ours[20:], np.linalg.norm(points[20:] - closest, axis=1), atol=TRIANGLE_TOLERANCE)
    a, b = triangles[:10, 0], triangles[:10, 1]
    t = np.clip(np.einsum("ni,ni->n", points[:10] - a, b - a) / np.einsum("ni,ni->n", b - a, b - a), 0.0, 1.0)
    np.testing.assert_allclose(ours[:10], np.linalg.norm(points[:10] - (a + t[:, None] * (b - a)), axis=1),
                               atol=TRIANGLE_TOLERANCE)
    np.testing.assert_allclose(ours[10:20], np.linalg.norm(points[10:20] - triangles[10:20, 0], axis=1),
                               atol=TRIANGLE_TOLERANCE)


# Single-view clouds, generated geometrically: rays of a pinhole camera hitting a shape.
CAMERA = np.array([0.30, 0.10, 0.40])


def _rays(target, count=110, half_angle=0.3):
    forward = (target - CAMERA) / np.linalg.norm(target - CAMERA)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    a, b = np.meshgrid(np.linspace(-half_angle, half_angle, count), np.linspace(-half_angle, half_angle, count))
    rays = forward + a.reshape(-1, 1) * right + b.reshape(-1, 1) * up
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def _sphere_cloud(centre, radius):
    rays = _rays(centre)
    along = rays @ (CAMERA - centre)
    disc = along**2 - (np.sum((CAMERA - centre) ** 2) - radius**2)
    hit = disc > 0.0
    points = CAMERA + (-along[hit] - np.sqrt(disc[hit]))[:, None] * rays[hit]
    return points, (points - centre) / radius


def _box_cloud(lo, hi):
    rays = _rays(0.5 * (lo + hi))
    with np.errstate(divide="ignore"):
        t0, t1 = (lo - CAMERA) / rays, (hi - CAMERA) / rays
    t_near, t_far = np.minimum(t0, t1), np.maximum(t0, t1)
    hit = t_near.max(axis=1) < t_far.min(axis=1)
    points = CAMERA + t_near[hit].max(axis=1)[:, None] * rays[hit]
    axis = t_near[hit].argmax(axis=1)
    normals = np.zeros_like(points)
    normals[np.arange(len(points)), axis] = -np.sign(rays[hit][np.arange(len(points)), axis])
    return points, normals


def _box_sdf(points, lo, hi):
    """Exact signed distance of an axis-aligned box."""
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    q = np.abs(points - centre) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_cloud_field_signs(shape):
    rng = np.random.default_rng(5)
    if shape == "sphere":
        centre, radius = np.array([0.0, 0.0, 0.04]), 0.04
        points, normals = _sphere_cloud(centre, radius)
        exact = lambda q: np.linalg.norm(q - centre, axis=1) - radius  # noqa: E731
        known_inside = centre + rng.uniform(-1.0, 1.0, (200, 3)) * 0.5 * radius / np.sqrt(3.0)
    else:
        lo, hi = np.array([-0.03, -0.05, 0.0]), np.array([0.03, 0.05, 0.08])
        points, normals = _box_cloud(lo, hi)
        exact = lambda q: _box_sdf(q, lo, hi)  # noqa: E731
        known_inside = rng.uniform(lo + 0.01, hi - 0.01, (200, 3))
    field = objects.cloud_sdf_field(points, normals, voxel=VOXEL, padding=PADDING)
    spacing = np.median(np.linalg.norm(np.diff(points, axis=0), axis=1))
    assert np.abs(np.asarray(_query(field, jnp.asarray(points)))).max() < max(VOXEL, 2.0 * spacing)
    outward = points + CLOUD_OFFSET * normals
    assert np.all(np.asarray(_query(field, jnp.asarray(outward))) > 0.0)
    # Inward offsets of points facing the camera that land clearly inside (deeper than SIGN_DEPTH,
    # so not on a neighbouring face; the interpolant blurs signs within about half a voxel).
    towards = CAMERA - points.mean(axis=0)
    facing = normals @ towards > 0.5 * np.linalg.norm(towards)
    inward = (points - CLOUD_OFFSET * normals)[facing]
    inward = inward[exact(inward) < -SIGN_DEPTH]
    assert len(inward) > 0.5 * facing.sum()
    assert np.all(np.asarray(_query(field, jnp.asarray(inward))) < 0.0)
    assert np.all(np.asarray(_query(field, jnp.asarray(known_inside))) < 0.0)
    assert float(_query(field, jnp.asarray([[1.0, 1.0, 1.0]]))[0]) > 1.0


def test_cloud_inputs_are_checked():
    points, normals = _sphere_cloud(np.zeros(3), 0.04)
    with pytest.raises(InputError, match="NaN"):
        objects.cloud_sdf_field(np.where(np.arange(len(points))[:, None] == 3, np.nan, points), normals)
    with pytest.raises(InputError, match="at least"):
        objects.cloud_sdf_field(points[:5], normals[:5])
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        objects.cloud_sdf_field(points, normals[:-1])


# Fixed node counts: one grid shape for every object, so jitted queries compile once.
FIXED_SHAPE = (24, 20, 28)


def test_fixed_shape_fields_fit_and_share_one_compile():
    query = jax.jit(lambda field, p: sdf_query(field, p))  # its own compile cache
    points = np.random.default_rng(6).uniform(-0.05, 0.05, size=(SAMPLES, 3))
    sizes = []
    for name in ("spam_can", "mug"):
        obj = objects.get(name)
        field = objects.sdf_field(obj, shape=FIXED_SHAPE, padding=PADDING)
        assert field.values.shape == FIXED_SHAPE
        lo, hi = _grid_box(field)
        voxel = float(field.voxel)
        margin = np.minimum(obj.mesh.bounds[0] - lo, hi - obj.mesh.bounds[1])  # (3,) grid beyond the mesh
        assert np.all(margin >= max(PADDING, voxel) - 1e-6)
        assert margin.min() == pytest.approx(max(PADDING, voxel), abs=1e-6)  # the smallest voxel that fits
        values = np.asarray(field.values)
        boundary = np.concatenate([values[[0, -1]].ravel(), values[:, [0, -1]].ravel(), values[:, :, [0, -1]].ravel()])
        assert boundary.min() > 0.0
        inside = np.all((points >= lo) & (points <= hi), axis=1)
        exact = signed_distance(obj.mesh, points[inside])
        assert np.abs(np.asarray(query(field, jnp.asarray(points)))[inside] - exact).max() < voxel
        sizes.append(query._cache_size())
    assert sizes[0] == sizes[1] == 1


def test_fixed_shape_cloud_field_and_arguments():
    points, normals = _sphere_cloud(np.array([0.0, 0.0, 0.04]), 0.04)
    field = objects.cloud_sdf_field(points, normals, shape=20, padding=PADDING)
    assert field.values.shape == (20, 20, 20)
    assert np.abs(np.asarray(_query(field, jnp.asarray(points)))).max() < float(field.voxel)
    with pytest.raises(InputError, match="either voxel or shape"):
        objects.sdf_field(objects.get("apple"), voxel=0.004, shape=32)
    with pytest.raises(InputError, match=">= 4 nodes"):
        objects.cloud_sdf_field(points, normals, shape=(32, 32))
    with pytest.raises(InputError, match=">= 4 nodes"):
        objects.sdf_field(objects.get("apple"), shape=3)
