"""Independent mesh references for the object and SDF tests (NumPy and trimesh only).

trimesh's ray-based ``contains`` (and so the sign of its ``signed_distance``)
misclassifies some points of tube-shaped meshes (paper towel roll, tape);
the generalised winding number is exact for a closed, consistently wound
mesh, so the references take their sign from it.
"""

from __future__ import annotations

import numpy as np
import trimesh

_CHUNK = 256


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(n,) winding numbers of points (n, 3): 1 inside, 0 outside (van Oosterom-Strackee solid angles)."""
    out = []
    for start in range(0, len(points), _CHUNK):
        rel = mesh.triangles[None] - points[start:start + _CHUNK, None, None, :]  # (n, f, 3, 3)
        a, b, c = rel[:, :, 0], rel[:, :, 1], rel[:, :, 2]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        dot = lambda u, v: np.einsum("nfi,nfi->nf", u, v)  # noqa: E731
        numerator = dot(a, np.cross(b, c))
        denominator = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
        out.append(np.sum(2.0 * np.arctan2(numerator, denominator), axis=1) / (4.0 * np.pi))
    return np.concatenate(out)


def signed_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(n,) exact signed distance, our convention (negative inside): trimesh's closest
    point for the magnitude, the winding number for the sign."""
    _, distance, _ = trimesh.proximity.closest_point(mesh, points)
    return np.where(winding_number(mesh, points) > 0.5, -distance, distance)
