"""Cheap descriptors of the intersection S = W_total ∩ O at one wrist pose.

The paper scores a wrist pose by its intersection S (four finger points
I_1..I_4 and the thumb's curve L_thumb) through an affordance
``K_o = Phi(f_w(S, V, mu))``; the planner composes ``f_w`` and ``Phi``
from the descriptors here. All work on the output of ``close_hand`` for one
pose (batch with ``jax.vmap``) and are differentiable in the contacts where
the masks are fixed.

- ``intersection_features(closing, center)``: counts, thumb opposition,
  normal balance, spread, centring and a validity flag (``Intersection``).
- ``thumb_contact_curve(...)``: L_thumb, the thumb's first contacts over a
  fixed set of rotation values (the thumb's 2-DoF patch: rotation, then bend).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from edgs_kernels.closing import DEFAULT_REFINE, DEFAULT_STEPS, Closing, PlacedField, close_hand
from edgs_kernels.hand_points import HandPoints
from edgs_kernels.kinematic_tree import KinematicTree

DEFAULT_PENETRATION_TOLERANCE = 1e-3  # m, deepest allowed hand penetration for a valid candidate
_TINY = 1e-12


class Intersection(NamedTuple):
    """Descriptors of one pose's contacts (C = number of contacts, the thumb last for the Inspire hand).

    n_active: () number of touching fingers (float). thumb_active: () bool.
    opposition: () in [0, 1], the best ``max(0, -n_thumb . n_i)`` over the
    other touching fingers (1: a finger presses straight against the thumb;
    0 without the thumb or another finger). normal_balance: () in [0, 1],
    ``1 - |sum_i n_i| / n_active`` over the touching contacts (1: the inward
    normals cancel, a necessary sign of a frictionless equilibrium; 0 with
    fewer than two). spread: () m, the largest distance between two touching
    contacts. centroid_offset: () m, from the touching contacts' centroid to
    ``center`` (0 when none touch). valid: () bool, no start inside the
    object and no penetration of the object or the table over the tolerance.
    """

    n_active: jax.Array
    thumb_active: jax.Array
    opposition: jax.Array
    normal_balance: jax.Array
    spread: jax.Array
    centroid_offset: jax.Array
    valid: jax.Array


def _norm(v: jax.Array) -> jax.Array:
    sq = jnp.sum(v * v, axis=-1)
    ok = sq > _TINY**2
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def intersection_features(
    closing: Closing,
    center: jax.Array,
    thumb: int = -1,
    penetration_tolerance: float = DEFAULT_PENETRATION_TOLERANCE,
) -> Intersection:
    """Descriptors of one ``Closing`` (see ``Intersection``).

    center: (3,) m, world, the object's centre (centre of mass, or the cloud
    centroid). thumb: static index of the thumb's contact (default the last,
    the Inspire order). penetration_tolerance: m.
    """
    active = closing.contact_active
    c, n = closing.contact_pos, closing.contact_normal  # (C, 3), (C, 3)
    dtype = c.dtype
    weight = active.astype(dtype)  # (C,)
    count = jnp.sum(weight)
    thumb_on = active[thumb]
    others = weight.at[thumb].set(0.0)
    opposition = jnp.max(others * jnp.maximum(-(n @ n[thumb]), 0.0)) * thumb_on.astype(dtype)
    several = count >= 2.0
    balance = 1.0 - _norm(jnp.sum(weight[:, None] * n, axis=0)) / jnp.maximum(count, 1.0)
    pair = weight[:, None] * weight[None, :]
    spread = jnp.max(pair * _norm(c[:, None, :] - c[None, :, :]))
    centroid = jnp.sum(weight[:, None] * c, axis=0) / jnp.maximum(count, 1.0)
    offset = jnp.where(count > 0.0, _norm(centroid - center.astype(dtype)), 0.0)
    tolerance = jnp.asarray(penetration_tolerance, dtype)
    valid = (~closing.starts_inside) & (closing.penetration_object <= tolerance) & (
        closing.penetration_table <= tolerance)
    return Intersection(count, thumb_on, opposition, jnp.where(several, balance, 0.0), spread, offset, valid)


class ThumbCurve(NamedTuple):
    """L_thumb sampled at R rotation values: contact_pos (R, 3) world, contact_normal (R, 3) inward,
    active (R,) bool, bend (R,) the thumb-bend value at first contact (1 where it closes freely)."""

    contact_pos: jax.Array
    contact_normal: jax.Array
    active: jax.Array
    bend: jax.Array


def thumb_contact_curve(
    hand: KinematicTree,
    points: HandPoints,
    scene: PlacedField,
    wrist_pos: jax.Array,
    wrist_rot: jax.Array,
    h_pre: jax.Array,
    rotations: jax.Array,
    rotation_actuator: int,
    bend_actuator: int,
    steps: int = DEFAULT_STEPS,
    refine: int = DEFAULT_REFINE,
) -> ThumbCurve:
    """The thumb's first contacts for each rotation value of ``rotations`` (R,) in [0, 1].

    The pre-shape h_pre (nu,) with its thumb rotation replaced by each value
    is closed by ``close_hand``; the thumb's contact (the closing entry of
    ``bend_actuator``) is kept. rotation_actuator, bend_actuator: static
    actuator ids (Inspire: 5 thumb_rotation, 4 thumb_bend). Cost: R closings.
    """
    h_pre = jnp.asarray(h_pre)
    rotations = jnp.asarray(rotations, h_pre.dtype)
    if rotations.ndim != 1:
        raise ValueError(f"rotations must be (R,), got {rotations.shape}")
    if bend_actuator not in points.closing or rotation_actuator in points.closing:
        raise ValueError(f"bend_actuator must close and rotation_actuator must not (closing: {points.closing})")
    k = points.closing.index(bend_actuator)

    def one(rotation):
        result = close_hand(hand, points, scene, wrist_pos, wrist_rot, h_pre.at[rotation_actuator].set(rotation),
                            steps=steps, refine=refine)
        return result.contact_pos[k], result.contact_normal[k], result.contact_active[k], result.h[bend_actuator]

    return ThumbCurve(*jax.vmap(one)(rotations))
