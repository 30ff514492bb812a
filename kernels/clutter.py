"""Clearance of a grasp candidate from the clutter around its target.

The target's own field decides contacts (``closing``); the other objects of
the scene are one more distance field (``clutter``, world coordinates). A
candidate is clear of the clutter when every hand sample point keeps
``sdf - radius`` above a margin:

- along the final straight approach: the pre-shaped hand at ``n_sweep``
  offsets from the pre-grasp (``approach`` m back along minus the palm
  normal) to the grasp pose;
- at the grasp pose with the fingers closed to h (the closing sweeps the
  fingers between the two; with both ends clear a thin object between them
  is the only miss).

``approach_table_clearance`` is the same sweep against the table plane
(world z = 0); the closed hand's table penetration is the closing's.

Optional ``rigid`` points (fixed in the hand root's frame, each with a
radius: the arm's wrist behind the hand) are checked along the approach and
at the grasp too.

One candidate per call; ``jax.vmap`` over candidates.
"""

from __future__ import annotations

import jax.numpy as jnp

from edgs_kernels.hand_points import HandPoints, points_at
from edgs_kernels.kinematic_tree import KinematicTree
from edgs_kernels.rotations import rotvec_to_mat
from edgs_kernels.sdf import SDFField, sdf


def approach_sweep(hand, points, pose, h_pre, approach, n_sweep, rigid):
    """(points (n_sweep * P, 3) world, radii) of the pre-shaped hand from the pre-grasp to the grasp."""
    dtype = pose.dtype
    R = rotvec_to_mat(pose[3:])
    radius = points.radius.astype(dtype)
    local = points_at(hand, points, h_pre.astype(dtype))
    if rigid is not None:
        local = jnp.concatenate([local, jnp.asarray(rigid[0], dtype)])
        radius = jnp.concatenate([radius, jnp.asarray(rigid[1], dtype)])
    at_grasp = local @ R.T + pose[None, :3]  # (P, 3)
    back = -jnp.linspace(0.0, 1.0, n_sweep, dtype=dtype)[:, None, None] * (approach * R[:, 0])[None, None, :]
    return (at_grasp[None] + back).reshape(-1, 3), jnp.tile(radius, n_sweep)


def clutter_clearance(
    hand: KinematicTree,
    points: HandPoints,
    clutter: SDFField,
    pose: jnp.ndarray,
    h_pre: jnp.ndarray,
    h: jnp.ndarray,
    approach: jnp.ndarray,
    n_sweep: int = 5,
    rigid: tuple | None = None,
) -> jnp.ndarray:
    """() m: the least clearance of the hand from the clutter over the approach and the closed grasp.

    pose: (6,) [position, rotation vector] of the hand root at the grasp
    (world). h_pre, h: (nu,) pre-shape and closed actuator values.
    approach: () m of straight approach before the grasp. clutter: field in
    world coordinates. n_sweep: static number of approach samples (>= 2).
    rigid: optional (points (W, 3) m in the hand root frame, radii (W,) m).
    """
    dtype = pose.dtype
    sweep, r_sweep = approach_sweep(hand, points, pose, h_pre, approach, n_sweep, rigid)
    R = rotvec_to_mat(pose[3:])
    closed_pts = points_at(hand, points, h.astype(dtype)) @ R.T + pose[None, :3]
    c_sweep = jnp.min(sdf(clutter, sweep) - r_sweep)
    c_closed = jnp.min(sdf(clutter, closed_pts) - points.radius.astype(dtype))
    return jnp.minimum(c_sweep, c_closed)


def approach_table_clearance(
    hand: KinematicTree,
    points: HandPoints,
    pose: jnp.ndarray,
    h_pre: jnp.ndarray,
    approach: jnp.ndarray,
    n_sweep: int = 5,
    rigid: tuple | None = None,
) -> jnp.ndarray:
    """() m: the least height of the pre-shaped hand (and ``rigid``) above the table z = 0 on the approach.

    Arguments as ``clutter_clearance``; negative when the open hand would
    scrape the table on its way in.
    """
    sweep, r_sweep = approach_sweep(hand, points, pose, h_pre, approach, n_sweep, rigid)
    return jnp.min(sweep[:, 2] - r_sweep)

