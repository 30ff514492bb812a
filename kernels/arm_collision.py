"""Capsule model of a UR5 with a hand on its flange, and its clearance to the
table plane (world z = 0) and to a scene point cloud.

Each capsule is a segment between two points fixed in DH frames (see
``ur5.ur5_fk_frames``: frame i's origin lies on the axis of joint i + 1)
plus a radius. The UR5's real links are offset sideways from the DH chain
along the parallel joint-2/3/4 axes (upper arm +0.13585 m, forearm +0.01615 m,
wrist 1 at +d4, public UR5 link offsets); the capsules follow those offsets.
Radii are slightly generous motor-housing radii (m). The hand is a capsule
along the flange z axis covering ``[hand_offset, hand_offset + hand_length]``
with the hand's half-width as radius (Inspire RH56: about 0.2 m long, 0.08 m
wide), so it does not depend on how the hand is turned about the flange.
The fixed base column is left out: it cannot move and always touches the table.

Clearance is the signed distance (m) from a capsule's surface to the obstacle:
negative when it penetrates.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from edgs_kernels.ur5 import UR5_DH, URDH, matmul4, safe_sqrt, ur5_fk_frames

# Clearance reported when a capsule has no valid point to measure against (m).
NO_POINT_CLEARANCE = 1e3


class ArmCapsules(NamedTuple):
    """Capsule chain (G capsules) fixed in DH frames.

    frame_a, frame_b: (G,) int32 DH frame index 0..6 of each end point;
    p_a, p_b: (G, 3) end points in those frames (m); radius: (G,) m;
    check_table: (G,) bool, include in the table clearance.
    """

    frame_a: np.ndarray
    p_a: np.ndarray
    frame_b: np.ndarray
    p_b: np.ndarray
    radius: np.ndarray
    check_table: np.ndarray

    @classmethod
    def from_rows(cls, rows, check_table=None) -> "ArmCapsules":
        """From rows (frame_a, p_a, frame_b, p_b, radius); check_table (G,) bool, default all."""
        fa, pa, fb, pb, rad = zip(*rows)
        return cls(
            frame_a=np.asarray(fa, np.int32),
            p_a=np.asarray(pa, np.float64),
            frame_b=np.asarray(fb, np.int32),
            p_b=np.asarray(pb, np.float64),
            radius=np.asarray(rad, np.float64),
            check_table=np.ones(len(rows), bool) if check_table is None else np.asarray(check_table, bool),
        )


def ur5_capsules(
    dh: URDH = UR5_DH,
    with_hand: bool = True,
    hand_length: float = 0.22,
    hand_radius: float = 0.045,
    hand_offset: float = 0.0,
) -> ArmCapsules:
    """The UR5 (+ hand) capsule model; NumPy arrays, float64.

    hand_length, hand_radius, hand_offset: m, along flange z from the flange.
    """
    shoulder, forearm = 0.13585, 0.01615  # sideways link offsets along the joint-2 axis (m)
    z = lambda s: (0.0, 0.0, s)  # noqa: E731  (a point on a frame's z axis)
    rows = [  # (frame_a, p_a, frame_b, p_b, radius)
        (1, z(0.0), 1, z(shoulder), 0.060),  # shoulder-lift motor
        (1, z(shoulder), 2, z(shoulder), 0.055),  # upper arm
        (2, z(forearm), 2, z(shoulder), 0.055),  # elbow motor
        (2, z(forearm), 3, z(forearm), 0.040),  # forearm
        (3, z(forearm), 4, z(0.0), 0.045),  # wrist 1 housing (frame 4 origin = frame 3 + d4 z3)
        (4, z(0.0), 5, z(0.0), 0.045),  # wrist 2
        (5, z(0.0), 6, z(0.0), 0.045),  # wrist 3 up to the flange
    ]
    if with_hand:
        r = min(hand_radius, 0.5 * hand_length)
        rows.append((6, z(hand_offset + r), 6, z(hand_offset + hand_length - r), hand_radius))
    return ArmCapsules.from_rows(rows)


def frames_to_world(T_world_base: jnp.ndarray, frames: jnp.ndarray) -> jnp.ndarray:
    """Frames (n, 4, 4) in the base frame mapped to the world by T_world_base (4, 4)."""
    return matmul4(jnp.broadcast_to(T_world_base, frames.shape), frames)


def capsules_from_frames(frames: jnp.ndarray, capsules: ArmCapsules) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Capsule end points (a (G, 3), b (G, 3)) from DH frames (7, 4, 4) in any common frame."""
    dtype = frames.dtype

    def ends(idx, p):
        T = frames[jnp.asarray(idx)]  # (G, 4, 4)
        return jnp.sum(T[:, :3, :3] * jnp.asarray(p, dtype)[:, None, :], axis=-1) + T[:, :3, 3]

    return ends(capsules.frame_a, capsules.p_a), ends(capsules.frame_b, capsules.p_b)


def capsules_world(q: jnp.ndarray, T_world_base: jnp.ndarray, capsules: ArmCapsules, dh: URDH = UR5_DH) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Capsule end points in the world: (a (G, 3), b (G, 3)) m, for q (6,) rad.

    T_world_base: (4, 4) pose of the arm's DH base frame in the world.
    """
    return capsules_from_frames(frames_to_world(T_world_base, ur5_fk_frames(q, dh)), capsules)


def table_clearance(a: jnp.ndarray, b: jnp.ndarray, radius: jnp.ndarray) -> jnp.ndarray:
    """Clearance (G,) m of capsules (a, b (G, 3), radius (G,)) above the plane z = 0."""
    return jnp.minimum(a[:, 2], b[:, 2]) - radius


def _segment_point_sq_distance(a: jnp.ndarray, b: jnp.ndarray, p: jnp.ndarray) -> jnp.ndarray:
    """Squared distance (G, P) from points p (P, 3) to segments a -> b (G, 3).

    Written per coordinate on (G, P) planes (points transposed to (3, P)):
    XLA then fuses it into one loop instead of materialising (G, P, 3)
    temporaries, 2-4x faster batched on CPU.
    """
    ab = b - a  # (G, 3)
    ab2 = jnp.sum(ab * ab, axis=-1)  # (G,)
    inv = (1.0 / jnp.where(ab2 > 0.0, ab2, 1.0))[:, None]
    pT = p.T  # (3, P)
    ap = [pT[k][None, :] - a[:, k : k + 1] for k in range(3)]  # 3 x (G, P)
    t = jnp.clip((ap[0] * ab[:, 0:1] + ap[1] * ab[:, 1:2] + ap[2] * ab[:, 2:3]) * inv, 0.0, 1.0)
    d = [ap[k] - t * ab[:, k : k + 1] for k in range(3)]
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2]


def points_clearance(a: jnp.ndarray, b: jnp.ndarray, radius: jnp.ndarray, points: jnp.ndarray, points_valid: jnp.ndarray) -> jnp.ndarray:
    """Clearance (G,) m of each capsule to the nearest valid point.

    a, b: (G, 3); radius: (G,); points: (P, 3) world m; points_valid: (P,)
    bool. A capsule with no valid point gets ``NO_POINT_CLEARANCE``. The
    square root is taken after the minimum over points (one per capsule).
    """
    if points.shape[0] == 0:
        return jnp.full(radius.shape, NO_POINT_CLEARANCE, a.dtype)
    d2 = jnp.where(points_valid[None, :], _segment_point_sq_distance(a, b, points), jnp.inf)
    d2_min = jnp.min(d2, axis=-1)
    far = ~jnp.isfinite(d2_min)
    return jnp.where(far, NO_POINT_CLEARANCE, safe_sqrt(jnp.where(far, 1.0, d2_min)) - radius)


def clearance_from_frames(
    frames_world: jnp.ndarray, points: jnp.ndarray, points_valid: jnp.ndarray, capsules: ArmCapsules
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(table (G,), points (G,)) clearances in m from world DH frames (7, 4, 4).

    Capsules with ``check_table`` False report ``NO_POINT_CLEARANCE`` to the table.
    """
    a, b = capsules_from_frames(frames_world, capsules)
    radius = jnp.asarray(capsules.radius, frames_world.dtype)
    c_table = jnp.where(jnp.asarray(capsules.check_table), table_clearance(a, b, radius), NO_POINT_CLEARANCE)
    return c_table, points_clearance(a, b, radius, points, points_valid)


def arm_clearance(
    q: jnp.ndarray,
    T_world_base: jnp.ndarray,
    points: jnp.ndarray,
    points_valid: jnp.ndarray,
    capsules: ArmCapsules,
    dh: URDH = UR5_DH,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(table (G,), points (G,)) clearances in m of the arm at joints q (6,).

    T_world_base: (4, 4); points: (P, 3) world; points_valid: (P,) bool.
    """
    return clearance_from_frames(frames_to_world(T_world_base, ur5_fk_frames(q, dh)), points, points_valid, capsules)
