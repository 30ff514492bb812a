"""One grasp candidate, end to end: close the fingers, build the wrenches, score.

The DGCG -> DGR core of the planner for one sampled wrist pose (batch with
``jax.vmap`` over poses and pre-shapes; the hand, its sample points and the
object field with ``in_axes=None``):

0. ``approach_until_contact``: the pre-shaped hand slides along its palm
   normal (``travel`` m either side of the sampled pose) until it first
   touches the object, so a palm that can reach the object presses on it
   (a power grasp) and none starts inside it.
1. ``close_hand``: every finger closes from the pre-shape until first contact
   with the object's distance field (the paper's ``S_i = W_total ∩ O``),
   giving h (6,) and one contact per closing finger.
2. ``contact_wrenches``: friction cones (``mu``, ``num_edges``) with the
   soft-finger torsion ``torsion`` (m) at the active finger contacts and at
   the palm where it touches (a passive contact: the closed fingers press the
   object against it, as in a power grasp), torques about the object centre
   divided by ``torque_scale``.
3. ``grasp_quality``: signed Ferrari-Canny epsilon and force closure.

A candidate is *feasible* when the hand does not start inside the object,
penetrates neither the object nor the table by more than ``max_penetration``
(m) at the closed configuration, and touches with at least ``min_active``
fingers. ``affordance`` maps the nominal pose's result to the paper's
``K_o = Φ(f_w(S, V, mu))`` in [K_MIN, 1].
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from edgs_kernels.closing import Closing, PlacedField, approach_until_contact, close_hand, raise_above_table
from edgs_kernels.rotations import rotvec_to_mat
from edgs_kernels.hand_points import HandPoints
from edgs_kernels.intersection import Intersection, intersection_features
from edgs_kernels.kinematic_tree import KinematicTree
from edgs_kernels.quality import grasp_quality
from edgs_kernels.wrench import contact_wrenches

K_MIN = 0.25  # least affordance: the widest sampling is 1/sqrt(K_MIN) = 2x the base sigma
EPSILON_SCALE = 0.02  # epsilon at which the quality half of f_w reaches tanh(1) ~ 0.76


class Candidate(NamedTuple):
    """Score of one candidate.

    action: (12,) [wrist position (3) m, rotation vector (3) rad, h (6)], world.
    closing: the ``Closing`` of the fingers (contacts, penetrations).
    epsilon: () signed Ferrari-Canny epsilon (wrench units). force_closure: () bool.
    num_active: () int32 touching fingers. feasible: () bool (module docstring).
    intersection: descriptors of the contacts (thumb opposition, normal
    balance, spread; ``kernels.intersection``).
    """

    action: jax.Array
    closing: Closing
    epsilon: jax.Array
    force_closure: jax.Array
    num_active: jax.Array
    feasible: jax.Array
    intersection: Intersection


def evaluate_candidate(
    hand: KinematicTree,
    points: HandPoints,
    scene: PlacedField,
    pose: jax.Array,
    h_pre: jax.Array,
    mu: jax.Array,
    center: jax.Array,
    torque_scale: jax.Array,
    max_penetration: jax.Array,
    torsion: jax.Array,
    travel: jax.Array,
    standoff: jax.Array,
    num_edges: int = 8,
    min_active: int = 2,
    steps: int = 32,
    refine: int = 6,
    table_stop: bool = False,
    table_guard: bool = False,
) -> Candidate:
    """Close, build wrenches and score one wrist pose.

    pose: (6,) [position (3) m, rotation vector (3)] of the hand root in the
    world. h_pre: (6,) pre-shape in [0, 1]. mu: () friction. center: (3,)
    object centre (m, world). torque_scale: () L (m). max_penetration: () m.
    torsion: () soft-finger coefficient (m; traced, so 0 gives hard contacts
    with the same compiled program). travel: () m of the guarded approach
    either side of the sampled pose; standoff: () m the hand stops short of
    the first touch (the returned action holds that pose). num_edges, min_active, steps,
    refine: static ints. table_stop: static bool, fingers also stop at the table, pressed
    ``max_penetration`` into it (``close_hand``). table_guard: static bool, the sampled pose is
    first raised clear of the table (``raise_above_table``: the pre-shaped hand at the approach's
    start above it) and the guarded approach stops at the table (``max_penetration`` into it) as well
    as at the object.
    """
    # Guarded approach along the palm normal, then the fingers close.
    if table_guard:
        pose = pose.at[:3].set(raise_above_table(hand, points, pose[:3], pose[3:], h_pre, travel))
    offset, touched, clear_at_start = approach_until_contact(hand, points, scene, pose[:3], pose[3:], h_pre, travel,
                                                             table=table_guard, table_depth=max_penetration)
    offset = jnp.where(touched, offset - standoff, offset)  # stop just short: the approach must not push
    pose = pose.at[:3].add(offset * rotvec_to_mat(pose[3:])[:, 0])
    closing = close_hand(hand, points, scene, pose[:3], pose[3:], h_pre, steps=steps, refine=refine,
                         table_stop=table_stop, table_depth=max_penetration)
    active = closing.contact_active
    # The fingers' contacts and, where it touches, the palm (a passive contact).
    wrenches = contact_wrenches(
        jnp.concatenate([closing.contact_pos, closing.palm_pos[None]]),
        jnp.concatenate([closing.contact_normal, closing.palm_normal[None]]),
        mu, center, torque_scale, num_edges=num_edges,
        mask=jnp.concatenate([active, closing.palm_active[None]]), torsion=torsion,
    )
    epsilon, fc = grasp_quality(wrenches)
    num_active = jnp.sum(active.astype(jnp.int32))
    feasible = (
        clear_at_start
        & ~closing.starts_inside
        & (closing.penetration_object <= max_penetration)
        & (closing.penetration_table <= max_penetration)
        & (num_active >= min_active)
    )
    action = jnp.concatenate([pose, closing.h.astype(pose.dtype)])
    return Candidate(action, closing, epsilon, fc & feasible, num_active, feasible,
                     intersection_features(closing, center))


def affordance(candidate: Candidate, num_fingers: int = 5) -> jax.Array:
    """K_o () in [K_MIN, 1] of the nominal pose's candidate.

    f_w averages the share of touching fingers and a squashed epsilon
    (``tanh(max(eps, 0) / EPSILON_SCALE)``), zero when the pose is infeasible;
    Φ maps it linearly onto [K_MIN, 1]. A nominal pose that already closes
    well is sampled tightly, a poor one widely (covariance ∝ I / K_o).
    """
    share = candidate.num_active.astype(candidate.epsilon.dtype) / num_fingers
    quality = jnp.tanh(jnp.maximum(candidate.epsilon, 0.0) / EPSILON_SCALE)
    f_w = jnp.where(candidate.feasible, 0.5 * (share + quality), 0.0)
    return K_MIN + (1.0 - K_MIN) * f_w


def evaluate_batch(hand, points, scene, poses, h_pre, mu, center, torque_scale, max_penetration, torsion, travel,
                   standoff, num_edges: int = 8, min_active: int = 2, steps: int = 32, refine: int = 6,
                   table_stop: bool = False, table_guard: bool = False) -> Candidate:
    """``evaluate_candidate`` over poses (N, 6) and pre-shapes (N, 6); every field gains a leading N axis."""
    one = lambda pose, pre: evaluate_candidate(  # noqa: E731
        hand, points, scene, pose, pre, mu, center, torque_scale, max_penetration, torsion, travel, standoff,
        num_edges, min_active, steps, refine, table_stop, table_guard,
    )
    return jax.vmap(one)(poses, h_pre)
