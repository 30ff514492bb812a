"""Sample points of a hand's collision geoms, for distance-field clearance queries.

A capsule (MuJoCo ``size = (radius, half_length)`` along its geom z) is the
set of points within ``radius`` of its axis segment, so its signed clearance
to an object is ``min_t sdf(axis(t)) - radius``: the capsule is sampled as
points along the axis (both end points included, spacing at most
``capsule_spacing``), each carrying the capsule radius. A box is sampled on
its surface (a lattice on every face, edges and corners included, spacing at
most ``box_spacing``) with radius 0. Against the table plane both are exact
(the lowest point of a capsule's axis or of a box is an end point or a
corner); against an object the sampling error is bounded by the spacing:
along a capsule about ``(s / 2)^2 / (2 rho)`` for a clearance of curvature
radius ``rho`` near the contact (0.19 mm at s = 3 mm for a 6 mm capsule
touching an edge); on a box face an object surface of curvature radius R
pushed in is seen once deeper than about ``(s / sqrt 2)^2 / (2 R)``, while a
sharp object corner can hide between lattice points up to about ``s / 2``
deep (the box lattice only serves the penetration report).

Each point belongs to a *group*: the actuator whose deepest joint moves its
body (``-1``: a body no actuator moves, the palm). ``closing`` names the
actuators that close onto the object (for the Inspire hand: the four
fingers and the thumb bend, in the action's h order); points of other
groups (the palm, the thumb's rotation base) are *static* while closing.

``HandPoints`` is a pytree: the point offsets and radii are values
(``jax.Array``), the body/geom/group indices and the closing actuators are
static structure (tuples of int), so one compiled program serves a hand.
Build it once, outside ``jit``, with ``hand_points(hand)``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from edgs_kernels.hand import hand_qpos
from edgs_kernels.kinematic_tree import GeomType, KinematicTree
from edgs_kernels.kinematics import forward_kinematics
from edgs_kernels.rotations import quat_rotate, quat_to_mat

DEFAULT_CAPSULE_SPACING = 0.003  # m between axis points of a capsule
DEFAULT_BOX_SPACING = 0.008  # m between surface points of a box
# The Inspire hand's closing actuators, in the action's h order (thumb rotation is a pre-shape DOF).
INSPIRE_CLOSING = ("little", "ring", "middle", "index", "thumb_bend")


@dataclasses.dataclass(frozen=True, eq=False)
class HandPoints:
    """P sample points of a hand's collision geoms (see the module docstring).

    Values: ``local`` (P, 3) m, each point in its body's frame; ``radius``
    (P,) m, 0 for box surface points. Static: ``body``, ``geom``, ``group``
    (P,) tuples of int (body id, geom id, moving actuator or -1);
    ``prev``, ``next`` (P,) the neighbouring points along a capsule's axis
    (the point itself at an end and for box points); ``closing`` (C,)
    actuator ids that close onto the object; ``approach`` (Pa,) the points
    that can be the first to touch when the hand moves along its +x axis
    (``approach_points``; empty: all points).
    """

    local: jax.Array
    radius: jax.Array
    body: tuple
    geom: tuple
    group: tuple
    prev: tuple
    next: tuple
    closing: tuple
    approach: tuple = ()

    @property
    def moving(self) -> np.ndarray:
        """(Pm,) int indices of the points that move with a closing actuator."""
        return np.nonzero(np.isin(np.asarray(self.group), self.closing))[0]

    @property
    def static(self) -> np.ndarray:
        """(Ps,) int indices of the points that stay put while the fingers close."""
        return np.nonzero(~np.isin(np.asarray(self.group), self.closing))[0]

    def moving_finger(self) -> np.ndarray:
        """(Pm,) int: for each moving point, its closing actuator's index into ``closing``."""
        group = np.asarray(self.group)[self.moving]
        return np.array([self.closing.index(int(g)) for g in group], dtype=np.int64)

    def __repr__(self) -> str:
        return f"HandPoints(P={len(self.body)}, moving={len(self.moving)}, closing={self.closing})"


jax.tree_util.register_dataclass(
    HandPoints, data_fields=["local", "radius"],
    meta_fields=["body", "geom", "group", "prev", "next", "closing", "approach"],
)


def _concrete(x, name: str) -> np.ndarray:
    try:
        return np.asarray(x, dtype=np.float64)
    except jax.errors.TracerArrayConversionError:
        raise TypeError(f"hand_points needs concrete model values ({name}); build it once outside jit") from None


def _body_groups(hand: KinematicTree) -> list[int]:
    """Per body: the actuator of the deepest actuated joint on its path to the root, or -1."""
    groups = []
    for b in range(hand.nbody):
        group, body = -1, b
        while body > 0 and group < 0:
            actuated = [hand.coupling_actuator[j] for j in hand.body_jntids[body] if hand.coupling_actuator[j] >= 0]
            group = actuated[-1] if actuated else -1
            body = hand.body_parentid[body]
        groups.append(group)
    return groups


def _capsule_axis(size: np.ndarray, spacing: float) -> np.ndarray:
    """(n, 3) points along a capsule's geom-frame z axis, ends included."""
    half = size[1]
    n = max(2, int(np.ceil(2.0 * half / spacing)) + 1)
    return np.stack([np.zeros(n), np.zeros(n), np.linspace(-half, half, n)], axis=-1)


def _box_surface(size: np.ndarray, spacing: float) -> np.ndarray:
    """(n, 3) lattice points on a box's surface (half sizes ``size``), corners included."""
    counts = [max(2, int(np.ceil(2.0 * s / spacing)) + 1) for s in size]
    axes = [np.linspace(-s, s, n) for s, n in zip(size, counts)]
    index = np.stack(np.meshgrid(*[np.arange(n) for n in counts], indexing="ij"), axis=-1).reshape(-1, 3)
    on_face = np.any((index == 0) | (index == np.array(counts) - 1), axis=1)
    index = index[on_face]
    return np.stack([axes[k][index[:, k]] for k in range(3)], axis=-1)


def hand_points(
    hand: KinematicTree,
    closing: tuple[str, ...] = INSPIRE_CLOSING,
    capsule_spacing: float = DEFAULT_CAPSULE_SPACING,
    box_spacing: float = DEFAULT_BOX_SPACING,
) -> HandPoints:
    """Sample points of every capsule and box geom of ``hand`` (NumPy, once, outside jit).

    closing: names of the actuators that close onto the object (their order
    is the contact order of ``kernels.close_hand``). Spacings in m. Raises
    ``ValueError`` for an unknown actuator name, a non-positive spacing or a
    geom type other than capsule and box.
    """
    if not (capsule_spacing > 0.0 and box_spacing > 0.0):
        raise ValueError(f"spacings must be > 0 m; got capsule {capsule_spacing}, box {box_spacing}")
    missing = [n for n in closing if n not in hand.actuator_names]
    if missing or not closing:
        raise ValueError(f"closing actuators {missing or closing} not in the model's {hand.actuator_names}")
    geom_pos, geom_quat = _concrete(hand.geom_pos, "geom_pos"), _concrete(hand.geom_quat, "geom_quat")
    geom_size = _concrete(hand.geom_size, "geom_size")
    groups = _body_groups(hand)
    local, radius, body, geom, prev, after = [], [], [], [], [], []
    for g, kind in enumerate(hand.geom_type):
        if kind == GeomType.CAPSULE:
            pts, r = _capsule_axis(geom_size[g], capsule_spacing), geom_size[g, 0]
        elif kind == GeomType.BOX:
            pts, r = _box_surface(geom_size[g], box_spacing), 0.0
        else:
            raise ValueError(f"geom {hand.geom_names[g]!r} has type {GeomType(kind).name}; only CAPSULE and BOX")
        start, index = len(body), len(body) + np.arange(len(pts))
        along = kind == GeomType.CAPSULE
        prev += [int(i) - 1 if along and i > start else int(i) for i in index]
        after += [int(i) + 1 if along and i < index[-1] else int(i) for i in index]
        local.append(geom_pos[g] + pts @ np.asarray(quat_to_mat(jnp.asarray(geom_quat[g]))).T)
        radius += [r] * len(pts)
        body += [hand.geom_bodyid[g]] * len(pts)
        geom += [g] * len(pts)
    points = HandPoints(
        local=jnp.asarray(np.concatenate(local)),
        radius=jnp.asarray(np.asarray(radius)),
        body=tuple(body),
        geom=tuple(geom),
        group=tuple(groups[b] for b in body),
        prev=tuple(prev),
        next=tuple(after),
        closing=tuple(hand.actuator_id(n) for n in closing),
    )
    return dataclasses.replace(points, approach=tuple(int(i) for i in approach_points(hand, points)))


APPROACH_AXIS = np.array([1.0, 0.0, 0.0])  # hand frame: the palm normal, the guarded approach's direction
_INSIDE_TOL = 1e-6  # m: a point this far inside another box counts as interior
_FACE_TOL = 1e-6  # m: a point this close to a face's plane lies on it (float32 models round ~1e-8)


def approach_points(hand: KinematicTree, points: HandPoints, axis: np.ndarray = APPROACH_AXIS) -> np.ndarray:
    """(Pa,) indices of the points that can be first to touch as the hand translates along ``axis`` (hand frame).

    A convex geom moving along ``axis`` first touches an object at a surface
    point whose outward normal n has ``n . axis >= 0``, and the hand (a union
    of geoms) first touches at a point inside no other geom. So, of the
    static bodies' boxes (the palm, which no actuator moves; its frame is
    fixed in the hand's), the face points whose every face turns away from
    ``axis`` and the points strictly inside another static box are dropped;
    capsule points and everything that moves with an actuator are kept (the
    fingers' pose varies with the pre-shape).
    """
    group = np.asarray(points.group)
    geom = np.asarray(points.geom)
    box = np.asarray(points.radius) == 0.0
    static_box = (group < 0) & box
    if not static_box.any():
        return np.arange(len(group))
    xpos, xquat = (np.asarray(a, dtype=np.float64) for a in forward_kinematics(hand, jnp.zeros(hand.nq)))
    R_body = np.asarray(quat_to_mat(jnp.asarray(xquat)), dtype=np.float64)  # (nbody, 3, 3), one call
    R_geom_local = np.asarray(quat_to_mat(jnp.asarray(_concrete(hand.geom_quat, "geom_quat"))), dtype=np.float64)
    geom_pos = _concrete(hand.geom_pos, "geom_pos")
    geom_size = _concrete(hand.geom_size, "geom_size")
    local = _concrete(points.local, "local")
    boxes = sorted(set(geom[static_box].tolist()))
    frames = {}  # box geom -> (centre (3,), rotation (3, 3), half sizes (3,)), hand frame
    for g in boxes:
        b = hand.geom_bodyid[g]
        frames[g] = (xpos[b] + R_body[b] @ geom_pos[g], R_body[b] @ R_geom_local[g], geom_size[g])
    keep = np.ones(len(group), dtype=bool)
    for g in boxes:
        idx = np.flatnonzero(static_box & (geom == g))
        b = hand.geom_bodyid[g]
        q = xpos[b] + local[idx] @ R_body[b].T  # (k, 3) hand frame
        c, R, size = frames[g]
        u = (q - c) @ R  # in the box's own frame
        on_face = np.abs(np.abs(u) - size) <= _FACE_TOL  # (k, 3) the faces each point lies on
        facing = (np.sign(u) * (axis @ R)[None, :]) >= -1e-9  # outward normal of face k . axis >= 0
        keep[idx] = ~on_face.any(axis=1) | (on_face & facing).any(axis=1)
        for g2 in boxes:
            if g2 != g:
                c2, R2, size2 = frames[g2]
                keep[idx] &= ~np.all(np.abs((q - c2) @ R2) < size2 - _INSIDE_TOL, axis=1)
    return np.flatnonzero(keep)


def points_in_hand(points: HandPoints, xpos: jax.Array, xquat: jax.Array, index: np.ndarray) -> jax.Array:
    """Hand-frame positions (n, 3) of the points ``index`` (n,) given body frames.

    xpos (nbody, 3), xquat (nbody, 4): ``forward_kinematics`` output (hand frame,
    the root body at the origin).
    """
    body = np.asarray(points.body)[index]
    local = points.local[index].astype(xpos.dtype)
    return xpos[body] + quat_rotate(xquat[body], local)  # (n, 3)


def points_at(hand: KinematicTree, points: HandPoints, h: jax.Array, index: np.ndarray | None = None) -> jax.Array:
    """Hand-frame positions (n, 3) of the sample points ``index`` (default all) at actuator values h (nu,)."""
    xpos, xquat = forward_kinematics(hand, hand_qpos(hand, h))
    return points_in_hand(points, xpos, xquat, np.arange(len(points.body)) if index is None else index)

