"""Convex building blocks of the procedural objects (metres, object-build frame).

Every function returns one convex ``trimesh.Trimesh`` (the convex hull of a
point set) with at most ``MAX_HULL_VERTICES`` vertices, the MJX limit for
convex-convex collision, or a list of such pieces (``tube``). Point counts are
fixed by the segment arguments, so the same call always gives the same mesh.
"""

from __future__ import annotations

import numpy as np
import trimesh

from edgs_jax.errors import ModelError

# MJX's convex-convex collision takes meshes of at most this many hull vertices.
MAX_HULL_VERTICES = 64


def hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of points (k, 3); raises if it has more than 64 vertices."""
    part = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    if len(part.vertices) > MAX_HULL_VERTICES:
        raise ModelError(
            f"convex part has {len(part.vertices)} hull vertices; at most "
            f"{MAX_HULL_VERTICES} are valid (MJX convex limit): use fewer segments"
        )
    return part


def circle(radius: float, segments: int, phase: float = 0.0) -> np.ndarray:
    """(segments, 2) vertices of a regular polygon inscribed in a circle of ``radius``."""
    theta = phase + 2.0 * np.pi * np.arange(segments) / segments
    return radius * np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def rounded_rect(size_x: float, size_y: float, corner: float, corner_segments: int = 4) -> np.ndarray:
    """(4 * (corner_segments + 1), 2) outline of a rectangle with rounded corners."""
    corner = min(corner, 0.5 * size_x, 0.5 * size_y)
    half = np.array([0.5 * size_x - corner, 0.5 * size_y - corner])
    outline = []
    for quadrant, sign in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        start = 0.5 * np.pi * quadrant
        theta = start + 0.5 * np.pi * np.arange(corner_segments + 1) / corner_segments
        centre = half * np.array(sign)
        outline.append(centre + corner * np.stack([np.cos(theta), np.sin(theta)], axis=-1))
    return np.concatenate(outline)


def loft(rings: list[tuple[np.ndarray, float]]) -> trimesh.Trimesh:
    """Hull of planar outlines ``(xy (k, 2), z)`` stacked along z (a convex loft)."""
    points = [np.column_stack([xy, np.full(len(xy), z)]) for xy, z in rings]
    return hull(np.concatenate(points))


def prism(outline_xy: np.ndarray, z0: float, z1: float) -> trimesh.Trimesh:
    """Convex outline (k, 2) extruded from z0 to z1."""
    return loft([(outline_xy, z0), (outline_xy, z1)])


def cylinder(radius: float, z0: float, z1: float, segments: int = 24, xy=(0.0, 0.0)) -> trimesh.Trimesh:
    """Upright cylinder (regular polygon of ``segments`` sides) from z0 to z1."""
    return prism(circle(radius, segments) + np.asarray(xy), z0, z1)


def frustum(r0: float, r1: float, z0: float, z1: float, segments: int = 24) -> trimesh.Trimesh:
    """Upright truncated cone: radius r0 at z0, r1 at z1."""
    return loft([(circle(r0, segments), z0), (circle(r1, segments), z1)])


def box(size, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """Axis-aligned box of full edge lengths ``size`` (3,) around ``centre``."""
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    return hull(corners * np.asarray(size) + np.asarray(centre))


def sphere_points(radius, centre=(0.0, 0.0, 0.0), rings: int = 5, segments: int = 12) -> np.ndarray:
    """(rings * segments + 2, 3) points on an ellipsoid of semi-axes ``radius`` (scalar or (3,))."""
    polar = np.pi * np.arange(1, rings + 1) / (rings + 1)
    azimuth = 2.0 * np.pi * np.arange(segments) / segments
    polar, azimuth = np.meshgrid(polar, azimuth, indexing="ij")
    unit = np.stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=-1
    ).reshape(-1, 3)
    unit = np.concatenate([unit, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    return unit * np.asarray(radius, dtype=np.float64) + np.asarray(centre, dtype=np.float64)


def ellipsoid(radii, centre=(0.0, 0.0, 0.0), rings: int = 5, segments: int = 12) -> trimesh.Trimesh:
    """Ellipsoid of semi-axes ``radii`` (3,) (or a sphere for a scalar), 62 vertices by default.

    An odd ring count samples the equator and 4 | segments samples the x and y
    poles, so the extents are exactly ``2 * radii``.
    """
    return hull(sphere_points(radii, centre, rings, segments))


def _frame(axis: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose third column is the unit ``axis``."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def capsule(p0, p1, radius0: float, radius1: float | None = None, segments: int = 12) -> trimesh.Trimesh:
    """Hull of two spheres (a capsule, tapered when ``radius1`` differs), 50 vertices."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    radius1 = radius0 if radius1 is None else radius1
    rotation = _frame(p1 - p0)
    # Each end: a hemisphere of two rings plus its pole (2 * segments + 1 points).
    ends = []
    for centre, radius, sign in ((p0, radius0, -1.0), (p1, radius1, 1.0)):
        polar = np.array([0.5 * np.pi, 0.25 * np.pi])
        azimuth = 2.0 * np.pi * np.arange(segments) / segments
        polar, azimuth = np.meshgrid(polar, azimuth, indexing="ij")
        local = np.stack(
            [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), sign * np.cos(polar)], -1
        ).reshape(-1, 3)
        local = np.concatenate([local, [[0.0, 0.0, sign]]])
        ends.append(centre + radius * local @ rotation.T)
    return hull(np.concatenate(ends))


def capsule_chain(points, radius: float, radius_end: float | None = None, segments: int = 12) -> list:
    """Capsules along a polyline (n, 3), radius varying linearly to ``radius_end``."""
    points = np.asarray(points, dtype=np.float64)
    radius_end = radius if radius_end is None else radius_end
    radii = np.linspace(radius, radius_end, len(points))
    return [capsule(points[i], points[i + 1], radii[i], radii[i + 1], segments) for i in range(len(points) - 1)]


def tube(r_in0: float, r_out0: float, z0: float, z1: float, r_in1: float | None = None,
         r_out1: float | None = None, segments: int = 16, arc_points: int = 3) -> list:
    """Hollow (optionally tapered) tube as ``segments`` convex sectors.

    Sector i spans angles [i, i + 1] * 2 pi / segments: its inner face is the
    chord of the inner polygon (convex), its outer face ``arc_points`` points on
    the outer circle. Radii (r_in0, r_out0) at z0 and (r_in1, r_out1) at z1.
    """
    r_in1 = r_in0 if r_in1 is None else r_in1
    r_out1 = r_out0 if r_out1 is None else r_out1
    pieces = []
    for i in range(segments):
        a0, a1 = 2.0 * np.pi * i / segments, 2.0 * np.pi * (i + 1) / segments
        inner = np.array([[np.cos(a0), np.sin(a0)], [np.cos(a1), np.sin(a1)]])
        angles = np.linspace(a0, a1, arc_points)
        outer = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        rings = [(np.concatenate([r_in0 * inner, r_out0 * outer]), z0),
                 (np.concatenate([r_in1 * inner, r_out1 * outer]), z1)]
        pieces.append(loft(rings))
    return pieces


def arc(radius: float, start: float, stop: float, count: int, centre=(0.0, 0.0, 0.0), plane: str = "xz") -> np.ndarray:
    """(count, 3) points on a circular arc of angles [start, stop] in a coordinate plane."""
    theta = np.linspace(start, stop, count)
    u, v = radius * np.cos(theta), radius * np.sin(theta)
    zeros = np.zeros_like(theta)
    axes = {"xz": (u, zeros, v), "xy": (u, v, zeros), "yz": (zeros, u, v)}[plane]
    return np.stack(axes, axis=-1) + np.asarray(centre, dtype=np.float64)
