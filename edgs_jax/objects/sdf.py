"""Building voxel signed distance fields: of an object's mesh, and of a single-view cloud.

Both return ``edgs_kernels.sdf.SDFField`` (query with ``kernels.sdf`` /
``kernels.sdf_normal``): metres, negative inside, float32 values.

Mesh fields (``sdf_field``) are exact at the nodes: the unsigned distance is
the minimum point-triangle distance over the mesh's triangles (computed in
JAX, each block of 8^3 nodes against only the triangles that can be nearest
to it), and the sign is "inside one of the object's convex parts" (the mesh
is their union). Note the sign convention: trimesh's ``signed_distance`` is
positive inside; ours is negative inside.

Cloud fields (``cloud_sdf_field``): see its docstring for how the open
single-view cloud is closed.

Fixed node counts: both builders take ``shape=(nx, ny, nz)`` (or one int for
a cube) instead of ``voxel``; the voxel is then chosen so the grid, centred
on the object, covers it plus at least ``padding`` and at least one voxel on
every side. The grid shape is the array's shape, so every jitted function
over a field compiles once per shape: fields of one shape serve all objects
without recompiling (the voxel and origin are traced values).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from edgs_jax.errors import InputError
from edgs_kernels.sdf import SDFField, point_triangle_distance_sq

DEFAULT_VOXEL = 0.004  # m
DEFAULT_PADDING = 0.02  # m of grid around the object on every side
_BLOCK = 4  # nodes per block edge
_PAIRS_PER_CALL = 1 << 20  # node-triangle pairs evaluated per jitted call
_MIN_CANDIDATES = 32
_MIN_CLOUD_POINTS = 10
_RIM_RADIUS = 2.5  # lateral neighbourhood of a cloud point, in point spacings
_RIM_SHIFT = 0.5  # a point is on the rim when its neighbours' centroid is this far off, in spacings
_SIGN_VOTES = 4  # nearest skin points voting on the sign


def _grid(lo: np.ndarray, hi: np.ndarray, voxel: float, padding: float):
    """Grid origin (3,) and node counts (3,) covering [lo, hi] plus padding."""
    origin = lo - padding
    counts = np.ceil((hi + padding - origin) / voxel).astype(int) + 1
    return origin, np.maximum(counts, 2)


def _fixed_grid(lo: np.ndarray, hi: np.ndarray, shape: tuple, padding: float):
    """Grid origin (3,), voxel and node counts (3,) = shape, centred on [lo, hi].

    Per axis (n - 1) voxel >= extent + 2 max(padding, voxel): the voxel is the
    largest of (extent + 2 padding) / (n - 1) and extent / (n - 3) over the axes.
    """
    counts = np.asarray(shape, dtype=int)
    extent = np.maximum(hi - lo, 0.0)
    voxel = float(np.max(np.maximum((extent + 2.0 * padding) / (counts - 1), extent / (counts - 3))))
    if voxel <= 0.0:
        raise InputError(f"a fixed-shape field needs an object of non-zero size or padding > 0; got padding={padding}")
    origin = 0.5 * (lo + hi) - 0.5 * voxel * (counts - 1)
    return origin, voxel, counts


def _check_grid(voxel, padding: float, shape, builder: str):
    """Validated (voxel or None, padding, shape tuple or None) of a builder's grid arguments."""
    if shape is None:
        voxel = DEFAULT_VOXEL if voxel is None else voxel
        if not (np.isfinite(voxel) and voxel > 0.0 and np.isfinite(padding) and padding >= voxel):
            raise InputError(f"{builder} needs voxel > 0 and padding >= voxel (m); got voxel={voxel}, padding={padding}")
        return float(voxel), float(padding), None
    if voxel is not None:
        raise InputError(f"{builder}: pass either voxel or shape, not both (got voxel={voxel}, shape={shape})")
    dims = (shape,) * 3 if isinstance(shape, (int, np.integer)) else tuple(shape)
    if len(dims) != 3 or not all(isinstance(n, (int, np.integer)) and n >= 4 for n in dims):
        raise InputError(f"{builder}: shape must be an int or 3 ints, each >= 4 nodes; got {shape!r}")
    if not (np.isfinite(padding) and padding >= 0.0):
        raise InputError(f"{builder} needs padding >= 0 (m); got {padding}")
    return None, float(padding), tuple(int(n) for n in dims)


def _layout(lo: np.ndarray, hi: np.ndarray, voxel, padding: float, shape):
    """(origin (3,), voxel, counts (3,)) of a grid by voxel size or by fixed node counts."""
    if shape is None:
        origin, counts = _grid(lo, hi, voxel, padding)
        return origin, voxel, counts
    return _fixed_grid(lo, hi, shape, padding)


def _nodes(origin: np.ndarray, counts: np.ndarray, voxel: float) -> np.ndarray:
    axes = [origin[i] + voxel * np.arange(counts[i]) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)  # (nx, ny, nz, 3)


@jax.jit
def _block_distance(nodes: jax.Array, triangles: jax.Array) -> jax.Array:
    """nodes (b, m, 3), triangles (b, k, 3, 3) -> (b, m) distance to the nearest triangle."""

    def one(point, tris):
        return jnp.sqrt(jnp.min(point_triangle_distance_sq(point, tris)))

    return jax.vmap(jax.vmap(one, in_axes=(0, None)))(nodes, triangles)


def _candidates(blocks_lo, blocks_hi, upper, tri_lo, tri_hi) -> list[np.ndarray]:
    """Per block, the triangles whose box lies within the block's distance bound of the block's box."""
    out = []
    for start in range(0, len(blocks_lo), 256):  # (256, f) gaps at a time
        lo, hi = blocks_lo[start:start + 256, None], blocks_hi[start:start + 256, None]
        gap = np.maximum(0.0, np.maximum(tri_lo[None] - hi, lo - tri_hi[None]))  # (b, f, 3)
        near = np.einsum("bfi,bfi->bf", gap, gap) <= upper[start:start + 256, None] ** 2
        out += [np.nonzero(row)[0] for row in near]
    return out


def unsigned_distance(mesh: trimesh.Trimesh, points: np.ndarray, voxel: float) -> np.ndarray:
    """Exact distance (nx, ny, nz) from grid points (nx, ny, nz, 3) of spacing ``voxel`` to the mesh.

    Nodes go in blocks of 8^3. A block's bound: the distance from its centre to
    the nearest of dense surface samples plus its half-diagonal bounds every
    node's distance; only triangles whose boxes lie within that bound of the
    block's box can hold a node's nearest point, and only those are tested.
    """
    shape = points.shape[:3]
    pad = [(0, (-s) % _BLOCK) for s in shape] + [(0, 0)]
    grid = np.pad(points, pad, mode="edge")
    nb = [s // _BLOCK for s in grid.shape[:3]]
    blocks = grid.reshape(nb[0], _BLOCK, nb[1], _BLOCK, nb[2], _BLOCK, 3).transpose(0, 2, 4, 1, 3, 5, 6)
    blocks = blocks.reshape(-1, _BLOCK**3, 3)
    blocks_lo, blocks_hi = blocks.min(axis=1), blocks.max(axis=1)
    samples, _ = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=voxel)
    centre_distance = cKDTree(samples).query(0.5 * (blocks_lo + blocks_hi))[0]
    upper = centre_distance + 0.5 * np.linalg.norm(blocks_hi - blocks_lo, axis=1)
    triangles = np.asarray(mesh.triangles, dtype=np.float32)
    candidates = _candidates(blocks_lo, blocks_hi, upper, triangles.min(1), triangles.max(1))
    distance = np.empty(blocks.shape[:2])
    sizes = np.array([max(_MIN_CANDIDATES, 1 << int(np.ceil(np.log2(max(len(c), 1))))) for c in candidates])
    for size in np.unique(sizes):
        chosen = np.nonzero(sizes == size)[0]
        per_call = max(1, _PAIRS_PER_CALL // (size * _BLOCK**3))
        for start in range(0, len(chosen), per_call):
            batch = chosen[start:start + per_call]
            index = np.stack([np.resize(candidates[b], size) for b in batch])  # repeats pad the list
            index = np.pad(index, ((0, per_call - len(batch)), (0, 0)), mode="edge")
            nodes = np.pad(blocks[batch], ((0, per_call - len(batch)), (0, 0), (0, 0)), mode="edge")
            result = _block_distance(nodes.astype(np.float32), triangles[index])
            distance[batch] = np.asarray(result)[: len(batch)]
    distance = distance.reshape(nb[0], nb[1], nb[2], _BLOCK, _BLOCK, _BLOCK).transpose(0, 3, 1, 4, 2, 5)
    return distance.reshape(grid.shape[:3])[: shape[0], : shape[1], : shape[2]]


def inside_parts(parts, points: np.ndarray) -> np.ndarray:
    """Boolean (n,): points (n, 3) inside any convex part (closed half-space test)."""
    inside = np.zeros(len(points), dtype=bool)
    for part in parts:
        lo, hi = part.bounds
        near = np.nonzero(np.all((points >= lo) & (points <= hi), axis=1))[0]
        offsets = points[near] @ part.face_normals.T - np.einsum("fi,fi->f", part.face_normals, part.triangles[:, 0])
        inside[near[np.all(offsets <= 0.0, axis=1)]] = True
    return inside


def sdf_field(obj, voxel: float | None = None, padding: float = DEFAULT_PADDING,
              shape: int | tuple[int, int, int] | None = None) -> SDFField:
    """Voxel SDF of ``obj.mesh`` in the object frame (an ``ObjectModel``), cached per geometry.

    voxel: node spacing, m (default ``DEFAULT_VOXEL``). padding: grid margin
    around the mesh bounds, m (the out-of-grid bound of ``kernels.sdf`` takes
    over beyond it). shape: fixed node counts (nx, ny, nz) or one int, each
    >= 4, instead of voxel (see the module docstring).
    """
    voxel, padding, shape = _check_grid(voxel, padding, shape, "sdf_field")
    return _mesh_field(obj.name, voxel, padding, obj.mesh, obj.parts, shape)


def _mesh_field(name, voxel, padding, mesh, parts, shape=None) -> SDFField:
    key = (name, voxel, padding, shape, _geometry_key(mesh))
    if key not in _FIELDS:
        origin, voxel, counts = _layout(mesh.bounds[0], mesh.bounds[1], voxel, padding, shape)
        nodes = _nodes(origin, counts, voxel)
        distance = unsigned_distance(mesh, nodes, voxel)
        inside = inside_parts(parts, nodes.reshape(-1, 3)).reshape(distance.shape)
        values = np.where(inside, -distance, distance)
        _FIELDS[key] = SDFField(jnp.asarray(origin, jnp.float32), jnp.asarray(voxel, jnp.float32),
                                jnp.asarray(values, jnp.float32))
    return _FIELDS[key]


def _geometry_key(mesh: trimesh.Trimesh) -> str:
    return mesh.identifier_hash


_FIELDS: dict = {}


def _view_direction(normals: np.ndarray, view_direction) -> np.ndarray:
    """Unit viewing direction (camera -> scene); default: against the mean normal."""
    if view_direction is None:
        mean = normals.mean(axis=0)
        if np.linalg.norm(mean) < 1e-6:
            raise InputError("cloud normals cancel out (no single view); pass view_direction")
        return -mean / np.linalg.norm(mean)
    v = np.asarray(view_direction, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0.0:
        raise InputError(f"view_direction must be a finite non-zero (3,) vector; got {view_direction!r}")
    return v / np.linalg.norm(v)


def _check_cloud(points, normals) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
        raise InputError(f"points and normals must both be (n, 3); got {points.shape} and {normals.shape}")
    if len(points) < _MIN_CLOUD_POINTS:
        raise InputError(f"cloud has {len(points)} points; at least {_MIN_CLOUD_POINTS} are needed")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
        raise InputError("cloud points or normals contain NaN or inf")
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    if np.any(length < 1e-9):
        raise InputError("cloud normals must be non-zero")
    return points, normals / length


def _closed_skin(points, normals, v, spacing, thickness):
    """Front points, their mirror images behind the rim, and side walls: (m, 3) points, (m, 3) normals."""
    depth = points @ v
    plane = max(depth.max(), depth.min() + 0.5 * thickness)  # mirror plane depth along v
    back = points + (2.0 * (plane - depth))[:, None] * v
    back_normals = normals - 2.0 * (normals @ v)[:, None] * v
    lateral = points - depth[:, None] * v
    neighbours = cKDTree(lateral).query_ball_point(lateral, r=_RIM_RADIUS * spacing)
    walls, wall_normals = [], []
    for i, near in enumerate(neighbours):
        outward = lateral[i] - lateral[near].mean(axis=0)
        if np.linalg.norm(outward) <= _RIM_SHIFT * spacing:
            continue  # interior point: its neighbours surround it
        steps = np.arange(spacing, 2.0 * (plane - depth[i]), spacing)
        walls.append(points[i] + steps[:, None] * v)
        wall_normals.append(np.repeat((outward / np.linalg.norm(outward))[None], len(steps), axis=0))
    skin = np.concatenate([points, back] + walls)
    return skin, np.concatenate([normals, back_normals] + wall_normals)


def cloud_sdf_field(points, normals, voxel: float | None = None, padding: float = DEFAULT_PADDING,
                    view_direction=None, thickness: float | None = None,
                    shape: int | tuple[int, int, int] | None = None) -> SDFField:
    """Voxel SDF of a single-view point cloud with normals, in the cloud's frame.

    points, normals: (n, 3) m and outward normals (toward the camera side);
    view_direction: (3,) camera -> scene (default: minus the mean normal).
    thickness: the object's assumed depth along the view ray, m (default: the
    cloud's smaller extent across the view ray, as for round objects).
    voxel: node spacing, m (default ``DEFAULT_VOXEL``); or shape: fixed node
    counts (nx, ny, nz) or one int, each >= 4 (see the module docstring).

    Closing the open cloud: the unseen back is assumed to mirror the seen front
    about a plane across the view ray at the depth of the deepest seen point
    (the silhouette rim), moved back so that the object is at least
    ``thickness`` deep; rim points (whose lateral neighbours lie to one side)
    are extruded along the view ray to the mirrored back as side walls. The
    field's magnitude is the distance to this closed skin of points (refined
    to the tangent plane within one point spacing), its sign the vote of the 4
    nearest skin points, ``sign(sum_j (q - p_j) . n_j / (|q - p_j| + s))``.
    Exact on the seen side up to the point spacing s; behind it, a prior.
    """
    voxel, padding, shape = _check_grid(voxel, padding, shape, "cloud_sdf_field")
    points, normals = _check_cloud(points, normals)
    v = _view_direction(normals, view_direction)
    flip = (normals @ v) > 0.0  # normals of a single view face the camera
    normals = np.where(flip[:, None], -normals, normals)
    spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))
    if thickness is None:
        lateral = points - (points @ v)[:, None] * v
        centred = lateral - lateral.mean(axis=0)
        axes = np.linalg.svd(centred, full_matrices=False)[2][:2]  # the two in-view principal axes
        thickness = float(np.ptp(centred @ axes.T, axis=0).min())
    skin, skin_normals = _closed_skin(points, normals, v, max(spacing, 1e-6), thickness)
    origin, voxel, counts = _layout(skin.min(axis=0), skin.max(axis=0), voxel, padding, shape)
    nodes = _nodes(origin, counts, voxel).reshape(-1, 3)
    distance, index = cKDTree(skin).query(nodes, k=_SIGN_VOTES)
    offset = nodes[:, None, :] - skin[index]  # (n, k, 3)
    along = np.einsum("nki,nki->nk", offset, skin_normals[index])
    vote = np.sum(along / (distance + spacing), axis=1)
    across = np.sqrt(np.maximum(distance[:, 0] ** 2 - along[:, 0] ** 2, 0.0))
    magnitude = np.sqrt(along[:, 0] ** 2 + np.maximum(across - spacing, 0.0) ** 2)
    values = np.where(vote < 0.0, -magnitude, magnitude).reshape(tuple(counts))
    return SDFField(jnp.asarray(origin, jnp.float32), jnp.asarray(voxel, jnp.float32),
                    jnp.asarray(values, jnp.float32))
