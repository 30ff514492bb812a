"""Depth -> world-frame point clouds with normals (organised and masked)."""

from __future__ import annotations

import numpy as np

from edgs_jax.errors import InputError
from edgs_jax.perception.camera import Observation, backproject

# Fewest valid depth pixels a masked cloud may have.
MIN_CLOUD_POINTS = 10


def _pick_difference(points: np.ndarray, axis: int) -> np.ndarray:
    """Per-pixel difference to a neighbour along ``axis``: the shorter of forward and backward.

    Taking the shorter one keeps normals from mixing surfaces across depth
    edges. NaN where neither neighbour has depth.
    """
    diff = np.diff(points, axis=axis)  # (H, W-1, 3) or (H-1, W, 3): diff[i] = p[i+1] - p[i]
    sq = np.einsum("...k,...k->...", diff, diff)
    sq = np.where(np.isnan(sq), np.inf, sq)
    pad = [(0, 0)] * 3
    pad[axis] = (1, 0)
    bwd = np.pad(diff, pad, constant_values=np.nan)  # backward difference at i: p[i] - p[i-1]
    bwd_sq = np.pad(sq, pad[:2], constant_values=np.inf)
    pad[axis] = (0, 1)
    fwd = np.pad(diff, pad, constant_values=np.nan)
    fwd_sq = np.pad(sq, pad[:2], constant_values=np.inf)
    return np.where((fwd_sq <= bwd_sq)[..., None], fwd, bwd)


def organised_normals(points: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Unit normals (H, W, 3) of an organised cloud (H, W, 3), facing the camera at ``eye`` (3,).

    NaN where a pixel lacks a valid neighbour in either image direction.
    """
    n = np.cross(_pick_difference(points, 1), _pick_difference(points, 0))
    norm = np.sqrt(np.einsum("...k,...k->...", n, n))[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    n[~(norm[..., 0] > 0)] = np.nan
    flip = np.einsum("...k,...k->...", n, eye - points) < 0
    n[flip] *= -1.0
    return n


def cloud_with_normals(obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (H, W, 3) world, normals (H, W, 3) world, valid (H, W) bool) of a whole observation."""
    points = backproject(obs.depth, obs.K, obs.T_world_camera)
    normals = organised_normals(points, obs.T_world_camera[:3, 3])
    valid = np.isfinite(points[..., 0]) & np.isfinite(normals[..., 0])
    return points, normals, valid


def foreground_mask(obs: Observation, plane=None, min_height: float = 0.005) -> np.ndarray:
    """(H, W) bool: pixels with depth more than ``min_height`` above the table ``plane`` (default z = 0),
    the robot's own pixels (``obs.robot_mask``) left out."""
    from edgs_jax.perception.plane import TABLE_PLANE

    depth = obs.scene_depth()
    points = backproject(depth, obs.K, obs.T_world_camera)
    height = (plane or TABLE_PLANE).height(np.nan_to_num(points, nan=0.0))
    return (depth > 0) & (height > min_height)


def check_mask(mask, shape: tuple[int, int], name: str = "mask") -> np.ndarray:
    """``mask`` as (H, W) bool matching ``shape``, or InputError (wrong shape, dtype, empty)."""
    mask = np.asarray(mask)
    if mask.shape != tuple(shape):
        raise InputError(f"{name} must be (H, W) = {tuple(shape)} like the depth image, got {mask.shape}")
    if mask.dtype != bool:
        raise InputError(f"{name} must be a bool array, got dtype {mask.dtype}")
    if not mask.any():
        raise InputError(f"{name} is empty (no pixel set)")
    return mask


def masked_cloud(obs: Observation, mask, min_points: int = MIN_CLOUD_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """World points (n, 3) and unit normals (n, 3) of the pixels under ``mask`` that have depth.

    Raises InputError on a mask of the wrong size, an empty mask, or fewer
    than ``min_points`` pixels with depth under it.
    """
    mask = check_mask(mask, obs.shape)
    points, normals, valid = cloud_with_normals(obs)
    keep = mask & valid
    if keep.sum() < min_points:
        raise InputError(f"only {int(keep.sum())} of {int(mask.sum())} mask pixels have depth; need {min_points}")
    return points[keep], normals[keep]


def least_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Least distance (m) between point sets a (n, 3) and b (m, 3); inf when either is empty."""
    from scipy.spatial import cKDTree

    if not len(a) or not len(b):
        return float("inf")
    small, big = (a, b) if len(a) < len(b) else (b, a)
    return float(cKDTree(big).query(small)[0].min())


def voxel_thin(points: np.ndarray, voxel: float, max_points: int | None = None) -> np.ndarray:
    """Indices (k,) of one point per ``voxel`` m cell (the first, in input order), at most
    ``max_points`` of them (evenly spaced); deterministic."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    _, first = np.unique(np.floor(points / voxel).astype(np.int64), axis=0, return_index=True)
    first = np.sort(first)
    if max_points is not None and len(first) > max_points:
        first = first[np.linspace(0, len(first) - 1, max_points).astype(int)]
    return first


def points_above_table(depth, K, T_world_camera, min_height: float, exclude=None) -> np.ndarray:
    """(m, 3) world points of a depth image (H, W) higher than ``min_height`` m above the table
    (world z = 0), leaving out the pixels of ``exclude`` (H, W) bool."""
    depth = np.asarray(depth, dtype=float)
    world = backproject(np.where(np.isfinite(depth), depth, 0.0), K, T_world_camera)
    keep = (depth > 0) & np.isfinite(depth) & (world[..., 2] > min_height)
    if exclude is not None:
        keep &= ~np.asarray(exclude, bool)
    return world[keep]

