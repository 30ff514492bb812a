"""Friction cones and contact wrenches (one grasp per call; batch with ``jax.vmap``).

Definitions (``design.md``): a contact has a point ``c`` (m), an inward unit normal
``n`` (into the object) and a friction coefficient ``mu``. Its friction cone is
linearised with ``m`` edges; edge ``k`` is the force

    f_k = n + mu * (cos a_k t1 + sin a_k t2),   a_k = 2 pi k / m,

(unit normal component, an inscribed pyramid of the circular cone) with ``t1, t2``
a tangent basis of ``n``. The wrench of a force ``f`` at ``c`` about the object
centre ``c_obj`` is ``[f, (c - c_obj) x f / L]``; ``L`` (m) is the torque scale,
by default the object's largest radius from ``c_obj`` (GraspIt's ``maxRadius``,
:func:`torque_scale`). Values of epsilon are comparable only between grasps that
share the same ``L`` convention (DexGraspBench uses the mean contact radius,
BODex an OBB length, graspnetAPI 0.01).

Soft-finger option (``torsion`` = gamma, m): a soft contact also transmits a
torque about its normal of at most ``gamma * f_n``. It adds the two wrenches of
the pure normal force with the extreme torsional torque, ``[n, ((c - c_obj) x n
+/- gamma n) / L]``, per contact: the convex hull of the edges and these two
points is inscribed in both the elliptic (GraspIt) and the box soft-contact
model, as the pyramid is inscribed in the circular cone. DexGraspBench's MuJoCo
setting is gamma = 0.02 m. Without it a two-contact pinch is never force closure
(nothing resists rotation about the line through the contacts).
"""

from __future__ import annotations

from numbers import Real

import jax.numpy as jnp
import numpy as np

# Normals shorter than this are treated as zero (the safe normalisation returns 0).
_TINY_NORM = 1e-12


def _safe_unit(v: jnp.ndarray) -> jnp.ndarray:
    """v / |v| along the last axis, 0 (with finite gradients) where |v| ~ 0."""
    sq = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = sq > _TINY_NORM**2
    return jnp.where(ok, v / jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def tangent_frame(normal: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Orthonormal tangents ``(t1, t2)``, each (3,), with ``(t1, t2, n)`` right-handed.

    normal: (3,) unit vector. Branchless construction (Duff et al., 2017); it is
    smooth except across the plane n_z = 0, where the frame flips (any global
    tangent field on the sphere must be discontinuous somewhere). The cone's edge
    set rotates with the frame; epsilon of an ``m``-edge pyramid changes with it
    only by the pyramid's own approximation error.
    """
    nx, ny, nz = normal[0], normal[1], normal[2]
    sign = jnp.where(nz >= 0, 1.0, -1.0).astype(normal.dtype)
    a = -1.0 / (sign + nz)  # |sign + nz| >= 1: no division by zero
    b = nx * ny * a
    t1 = jnp.stack([1.0 + sign * nx * nx * a, sign * b, -sign * nx])
    t2 = jnp.stack([b, sign + ny * ny * a, -ny])
    return t1, t2


def friction_cone(normal: jnp.ndarray, mu, num_edges: int = 8) -> jnp.ndarray:
    """Edges of the linearised friction cone, (num_edges, 3).

    normal: (3,) inward unit normal (normalised safely; finite for a zero
    normal). mu: () friction coefficient >= 0. num_edges: static int >= 3.
    Edge k = n + mu (cos a_k t1 + sin a_k t2), a_k = 2 pi k / num_edges.
    """
    n = _safe_unit(jnp.asarray(normal))
    mu = jnp.asarray(mu, dtype=n.dtype)
    return _cone_edges(n[None, :], mu[None], num_edges)[0]


def _has_torsion(torsion) -> bool:
    """Static: a Python number 0 (or None) means hard point contacts."""
    if torsion is None:
        return False
    if isinstance(torsion, Real):
        return float(torsion) != 0.0
    return True  # an array (possibly traced): soft contacts, shape known statically


def wrenches_per_contact(num_edges: int = 8, torsion=0.0) -> int:
    """Rows that :func:`contact_wrenches` emits per contact (static int)."""
    return int(num_edges) + (2 if _has_torsion(torsion) else 0)


def contact_wrenches(
    points: jnp.ndarray,
    normals: jnp.ndarray,
    mu,
    center: jnp.ndarray,
    torque_scale,
    num_edges: int = 8,
    mask: jnp.ndarray | None = None,
    torsion=0.0,
) -> jnp.ndarray:
    """Primitive contact wrenches of one grasp, (n * r, 6), r = num_edges (+2 with torsion).

    points: (n, 3) contact points (m). normals: (n, 3) inward unit normals.
    mu: () or (n,) friction coefficients. center: (3,) object centre c_obj (m).
    torque_scale: () L (m) > 0. num_edges: static int. mask: (n,) bool or None,
    active contacts of a fixed contact budget. torsion: torsional friction gamma
    (m), () or (n,); the Python number 0 means hard contacts (no extra rows), any
    other value (traced arrays included) adds 2 rows per contact (module docs).

    Rows are contact-major: row ``i * r + j`` is edge ``j`` of contact ``i``; each
    row is ``[f (3), (c - c_obj) x f / L (3)]``.

    Inactive contacts contribute nothing: their rows are replaced by copies of
    the first active contact's rows, so the point set, its hull, epsilon and
    force closure are exactly those of the active contacts alone (duplicated
    points change no hull). With no active contact every row is 0: the hull is
    the origin, epsilon 0, no force closure. Gradients of the copied rows flow to
    the active contact they copy.
    """
    points = jnp.asarray(points)
    dtype = points.dtype
    normals = jnp.asarray(normals, dtype=dtype)
    if points.ndim != 2 or points.shape[-1] != 3 or normals.shape != points.shape:
        raise ValueError(f"points and normals must both be (n, 3); got {points.shape} and {normals.shape}")
    n_contacts = points.shape[0]
    mu = jnp.broadcast_to(jnp.asarray(mu, dtype=dtype), (n_contacts,))
    center = jnp.asarray(center, dtype=dtype)
    inv_scale = 1.0 / jnp.asarray(torque_scale, dtype=dtype)

    unit_n = _safe_unit(normals)  # (n, 3)
    forces = _cone_edges(unit_n, mu, num_edges)  # (n, m, 3)
    if _has_torsion(torsion):
        gamma = jnp.broadcast_to(jnp.asarray(torsion, dtype=dtype), (n_contacts,))
        normal_force = jnp.broadcast_to(unit_n[:, None, :], (n_contacts, 2, 3))
        forces = jnp.concatenate([forces, normal_force], axis=1)  # (n, m + 2, 3)
    arm = (points - center[None, :])[:, None, :]  # (n, 1, 3)
    torques = jnp.cross(jnp.broadcast_to(arm, forces.shape), forces)  # (n, r, 3)
    if _has_torsion(torsion):
        spin = jnp.asarray([1.0, -1.0], dtype=dtype)[None, :, None] * (gamma[:, None, None] * unit_n[:, None, :])
        torques = torques.at[:, num_edges:, :].add(spin)
    rows = jnp.concatenate([forces, torques * inv_scale], axis=-1)  # (n, r, 6)
    if mask is not None:
        rows = _replace_inactive(rows, jnp.asarray(mask, dtype=bool))
    return rows.reshape(n_contacts * rows.shape[1], 6)


def _cone_edges(unit_n: jnp.ndarray, mu: jnp.ndarray, num_edges: int) -> jnp.ndarray:
    """(n, 3) normals, (n,) mu -> (n, num_edges, 3) cone edges."""
    if int(num_edges) < 3:
        raise ValueError(f"num_edges must be an int >= 3, got {num_edges!r}")
    t1, t2 = tangent_frame(unit_n.T)  # each (3, n)
    angles = 2.0 * np.pi * np.arange(num_edges) / num_edges
    cos_a = jnp.asarray(np.cos(angles), dtype=unit_n.dtype)[None, :, None]
    sin_a = jnp.asarray(np.sin(angles), dtype=unit_n.dtype)[None, :, None]
    tangential = cos_a * t1.T[:, None, :] + sin_a * t2.T[:, None, :]  # (n, m, 3)
    return unit_n[:, None, :] + mu[:, None, None] * tangential


def _replace_inactive(rows: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    """rows (n, r, 6), mask (n,): inactive contacts copy the first active one; none active -> 0."""
    first = jnp.argmax(mask)  # index of the first True (0 if none)
    onehot = (jnp.arange(mask.shape[0]) == first).astype(rows.dtype)
    donor = jnp.sum(onehot[:, None, None] * rows, axis=0)  # (r, 6)
    donor = jnp.where(jnp.any(mask), donor, 0.0)
    return jnp.where(mask[:, None, None], rows, donor[None])


def torque_scale(vertices: jnp.ndarray, center: jnp.ndarray) -> jnp.ndarray:
    """GraspIt's torque scale: the largest distance (m) from ``center`` to a vertex, ().

    vertices: (V, 3) object surface points (mesh vertices or a cloud), m.
    center: (3,) object centre (centre of mass, or the cloud centroid). The
    gradient is that of the farthest vertex (finite also when all coincide).
    """
    vertices = jnp.asarray(vertices)
    d = vertices - jnp.asarray(center, dtype=vertices.dtype)[None, :]
    sq = jnp.max(jnp.sum(d * d, axis=-1))
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)
