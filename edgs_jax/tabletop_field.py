"""A closed distance field of a single-view tabletop object: the seen surface extruded to the table.

A camera sees an object's top and the side facing it; the object stands on
the table (world z = 0). The completion used here fills every grid column
under a seen point down to the table: a node (x, y, z) is inside when
0 <= z <= top(x, y), with ``top`` the highest seen point in the node's
column cell (footprint holes of one cell are closed). This is exact for
prisms and upright or lying convex shapes seen from above, and overfills
below overhangs (a mug's handle, the far side of a lying banana's bow),
which only makes the hand keep clear of space it cannot see.

The field is the signed Euclidean distance transform of that occupancy on
a cubic grid with a fixed node count (one compile for every object):
negative inside, positive outside, accurate to about half a voxel. Its
interior centroid is the planner's estimate of the centre of mass.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from scipy import ndimage

from edgs_kernels.sdf import SDFField

PADDING = 0.025  # m of free grid around the object on every side (the closing fingers' approach)


def _grid(points: np.ndarray, nodes: int):
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    lo[2] = 0.0  # the column reaches the table
    lo, hi = lo - PADDING, hi + PADDING
    voxel = float(np.max(hi - lo) / (nodes - 1))
    centre = 0.5 * (lo + hi)
    origin = centre - 0.5 * voxel * (nodes - 1)
    return origin, voxel


def occupancy(points: np.ndarray, nodes: int):
    """(inside (n, n, n) bool, origin (3,), voxel) of the extruded object on an n^3 grid."""
    origin, voxel = _grid(points, nodes)
    ij = np.floor((points[:, :2] - origin[:2]) / voxel + 0.5).astype(int)
    ok = np.all((ij >= 0) & (ij < nodes), axis=1)
    top = np.full((nodes, nodes), -np.inf)
    np.maximum.at(top, (ij[ok, 0], ij[ok, 1]), points[ok, 2])
    seen = np.isfinite(top)
    closed = ndimage.binary_closing(seen, structure=np.ones((3, 3), bool)) | seen
    filled = ndimage.maximum_filter(np.where(seen, top, -np.inf), size=3)
    top = np.where(seen, top, np.where(closed, filled, -np.inf))
    z = origin[2] + voxel * np.arange(nodes)
    inside = (z[None, None, :] >= 0.0) & (z[None, None, :] <= top[:, :, None])
    return inside, origin, voxel


def tabletop_field(points: np.ndarray, nodes: int = 40) -> SDFField:
    """SDFField (world coordinates, n^3 nodes) of a tabletop object's seen points (m, 3) world."""
    inside, origin, voxel = occupancy(np.asarray(points, dtype=float), nodes)
    outside_dist = ndimage.distance_transform_edt(~inside)
    inside_dist = ndimage.distance_transform_edt(inside)
    # Nodes on either side of the boundary are half a voxel from it.
    values = np.where(inside, -(inside_dist - 0.5), outside_dist - 0.5) * voxel
    return SDFField(jnp.asarray(origin, jnp.float32), jnp.asarray(voxel, jnp.float32),
                    jnp.asarray(values, jnp.float32))


def interior_nodes(field: SDFField) -> np.ndarray:
    """(m, 3) world positions of the field's interior nodes above the table (z >= 0)."""
    idx = np.argwhere(np.asarray(field.values) < 0.0)
    nodes = np.asarray(field.origin) + float(field.voxel) * idx
    return nodes[nodes[:, 2] >= 0.0]
