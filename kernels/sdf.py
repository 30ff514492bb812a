"""Signed distance fields on a voxel grid: trilinear distance and unit-normal queries.

``SDFField`` (a NamedTuple, so a pytree):
    origin: (3,) position of grid node (0, 0, 0) in the field's frame, m
    voxel: () node spacing, m
    values: (nx, ny, nz) signed distance at node (i, j, k) = origin + voxel * (i, j, k), m;
        negative inside, positive outside. nx, ny, nz >= 2; the grid shape is static
        (it is the array's shape), the values are traced.

Calls take one field and a batch of points, ``points: (p, 3)`` in the field's
frame (for an object field: the object frame; transform world points first).
Batch over fields or poses with ``jax.vmap``.

Inside the grid box the distance is the trilinear interpolant of the node
values and the normal its analytic gradient (piecewise bilinear per voxel),
normalised. Outside the box a point is not clamped silently: its value is
``trilinear(q_box) + |q - q_box|`` with ``q_box`` the nearest point of the box.
For a field whose object lies inside the grid (positive values on the box
boundary, which the builders' padding ensures) this is never negative: it is
at least ``|q - q_box|``, a lower bound of the true distance, and at most the
boundary value plus the offset, an upper bound (distance is 1-Lipschitz); it
is exact along the box faces' normals and grows without bound far away, and
its gradient points out of the box. Distances follow the points' dtype.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

# Squared gradient norm below which the normal is reported as the zero vector.
_TINY_GRADIENT_SQ = 1e-20

# The 8 corners of a voxel as index offsets, (8, 3).
_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int32)


class SDFField(NamedTuple):
    """Voxel signed distance field; see the module docstring for shapes and units."""

    origin: jax.Array  # (3,) m
    voxel: jax.Array  # () m
    values: jax.Array  # (nx, ny, nz) m


def _check(field: SDFField) -> None:
    shape = field.values.shape
    if len(shape) != 3 or min(shape) < 2:
        raise ValueError(f"SDFField.values must have shape (nx, ny, nz) with every n >= 2; got {shape}")


def _sdf_point(field: SDFField, q: jax.Array) -> jax.Array:
    """Signed distance () at one point q (3,)."""
    dtype = q.dtype
    origin = field.origin.astype(dtype)
    voxel = field.voxel.astype(dtype)
    last = jnp.asarray(field.values.shape, dtype=dtype) - 1.0  # (3,)
    u = (q - origin) / voxel  # grid coordinates
    u_box = jnp.clip(u, 0.0, last)
    base = jnp.clip(jnp.floor(u_box), 0.0, last - 1.0)
    t = u_box - base  # (3,) in [0, 1]
    # One gather of the 8 corners from the flattened grid (XLA:CPU runs it ~1.4x faster than a 3-D gather).
    shape = field.values.shape
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int32)
    linear = jnp.sum(base.astype(jnp.int32) * strides) + _CORNERS @ strides  # (8,)
    corner_values = field.values.reshape(-1)[linear].astype(dtype)  # (8,)
    weights = jnp.prod(jnp.where(_CORNERS == 1, t[None, :], 1.0 - t[None, :]), axis=-1)  # (8,)
    inside_value = jnp.sum(weights * corner_values)
    offset_sq = jnp.sum(((u - u_box) * voxel) ** 2)
    outside = offset_sq > 0.0
    offset = jnp.where(outside, jnp.sqrt(jnp.where(outside, offset_sq, 1.0)), 0.0)
    return inside_value + offset


def _unit(gradient: jax.Array) -> jax.Array:
    """Normalise (p, 3) gradients; a vanishing gradient gives the zero vector."""
    sq = jnp.sum(gradient * gradient, axis=-1, keepdims=True)
    ok = sq > _TINY_GRADIENT_SQ
    return jnp.where(ok, gradient / jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def sdf(field: SDFField, points: jax.Array) -> jax.Array:
    """Signed distance (p,) in m at points (p, 3) in the field's frame; differentiable."""
    _check(field)
    return jax.vmap(_sdf_point, in_axes=(None, 0))(field, points)


def sdf_normal(field: SDFField, points: jax.Array) -> jax.Array:
    """Unit outward normals (p, 3): the normalised gradient of ``sdf``.

    Points into increasing distance (out of the object); the inward contact
    normal is its negative. Zero where the gradient vanishes (a flat plateau
    of the interpolant, e.g. on a medial plane), so callers can mask it.
    """
    _, normal = sdf_and_normal(field, points)
    return normal


def sdf_and_normal(field: SDFField, points: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Signed distance (p,) and unit outward normal (p, 3) at points (p, 3), in one pass."""
    _check(field)
    value, gradient = jax.vmap(jax.value_and_grad(_sdf_point, argnums=1), in_axes=(None, 0))(field, points)
    return value, _unit(gradient)


def _dot(u: jax.Array, v: jax.Array) -> jax.Array:
    return jnp.sum(u * v, axis=-1)


def _ratio(numerator: jax.Array, denominator: jax.Array) -> jax.Array:
    ok = denominator != 0.0
    return jnp.where(ok, numerator / jnp.where(ok, denominator, 1.0), 0.0)


def point_triangle_distance_sq(point: jax.Array, triangles: jax.Array) -> jax.Array:
    """Squared distance (f,) m^2 from one point (3,) to each triangle (f, 3, 3) (vertices a, b, c).

    Closest point by Voronoi region of the triangle (vertex, edge or face;
    Ericson, Real-Time Collision Detection, 5.1.5), branch-free. Degenerate
    triangles fall back to an edge or vertex.
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    point = point[None, :]
    ab, ac = b - a, c - a
    d1, d2 = _dot(ab, point - a), _dot(ac, point - a)
    d3, d4 = _dot(ab, point - b), _dot(ac, point - b)
    d5, d6 = _dot(ab, point - c), _dot(ac, point - c)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    total = va + vb + vc
    closest = a + ab * _ratio(vb, total)[:, None] + ac * _ratio(vc, total)[:, None]  # face region
    regions = (  # later entries win: edges, then vertices
        ((va <= 0) & (d4 >= d3) & (d5 >= d6), b + (c - b) * _ratio(d4 - d3, (d4 - d3) + (d5 - d6))[:, None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * _ratio(d2, d2 - d6)[:, None]),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * _ratio(d1, d1 - d3)[:, None]),
        ((d6 >= 0) & (d5 <= d6), c),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    )
    for mask, candidate in regions:
        closest = jnp.where(mask[:, None], candidate, closest)
    return jnp.sum((point - closest) ** 2, axis=-1)
