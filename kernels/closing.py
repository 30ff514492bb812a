"""Finger closing: each finger's workspace curve intersected with an object's distance field.

The paper's finger workspaces W_total (a 1-DoF curve per finger, the
thumb's 2-DoF patch) meet the object surface O in the contacts S. Here,
for one wrist pose and a pre-shape ``h_pre`` (nu,):

1. The thumb rotation (every actuator outside ``points.closing``) stays at
   its pre-shape value: the thumb is first swung to its place on the patch,
   then bends like a finger.
2. Every closing actuator c moves from ``h_pre[c]`` to 1 (fully closed);
   the coupled joints follow by ``hand_qpos``. Its clearance is
   ``min over the points of its links of sdf(point) - radius`` (capsules
   as axis points with their radius, ``kernels.hand_points``).
3. The clearance is evaluated on a fixed grid of ``steps`` closing values
   (all fingers at once, one FK per grid value, in one loop); the first grid
   value with clearance <= 0 brackets the first contact, and ``refine``
   bisection steps shrink the bracket. The result is the bracket's open
   side (clearance > 0, within ``(1 - h_pre) / (steps - 1) / 2**refine`` of
   the touching value), so a finger never ends inside the object. A thin
   feature crossed within one grid step (about 3.5 mm of fingertip travel
   at 32 steps) is missed. Fingers pass through each other (as in the
   MJCF). They stop at the object only and pass through the table
   (reported), or, with ``table_stop``, also stop where they first press
   ``table_depth`` into the table (world z = 0), as a real finger stalls
   there: such a finger is inactive, and a low object's grasp is not lost
   to a finger that misses it and would have curled through the table. A
   finger under that depth at its pre-shape takes part once it has come
   above it (the opposed thumb under a low palm).
4. A finger that reaches 1 without touching is inactive (its h = 1). A
   finger already touching at its pre-shape stays there, active.

Contacts (budget: one per closing actuator, in ``points.closing`` order; for
the Inspire hand 5: little, ring, middle, index, thumb): the finger's point of
least clearance at the result (refined between its capsule-axis neighbours
by a parabola through the three clearances), projected onto the surface,
``c = p - sdf(p) n`` with ``n`` the field's outward unit normal at p, then
moved onto the field's zero level by two Newton steps; the inward normal is
``-n`` (at p, off the surface, where a voxel field's normal is smoothest).
A finger that touches with two links at once reports the one of least
clearance. Penetration depths (m, >= 0): of every sample
point (palm, thumb base and all links) into the object at the result and at
the pre-shape, and into the table (world z = 0) at the result.

The object: ``PlacedField(field, pos, quat)``, an ``SDFField`` in its own
frame placed in the world at (pos (3,), quat (4,) wxyz); ``placed_field``
with no pose gives a field already in world coordinates (e.g. a cloud field
built from world-frame points). Everything follows the dtype of the wrist
position. One pose per call; batch with ``jax.vmap`` (the field, hand and
points with ``in_axes=None``); jit at the caller, with ``steps`` and
``refine`` static. The result ``h`` is piecewise constant in the pose (no
useful gradient); contacts are differentiable in the pose at fixed h.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edgs_kernels.hand_points import HandPoints, points_at
from edgs_kernels.kinematic_tree import KinematicTree
from edgs_kernels.rotations import quat_to_mat, rotvec_to_mat
from edgs_kernels.sdf import SDFField, sdf, sdf_and_normal

DEFAULT_STEPS = 32  # closing values on the grid (the first is the pre-shape, the last 1)
DEFAULT_REFINE = 6  # bisection steps on the first crossing
_FAR = 1e3  # m, clearance of "no point" (masked-out group members)
_TINY_CURVATURE = 1e-12  # m, least second difference of the clearance for a sub-sample refinement
_SURFACE_STEPS = 2  # Newton steps moving a projected contact onto the field's zero level
PALM_CONTACT_GAP = 0.003  # m: the palm counts as touching within this clearance


class PlacedField(NamedTuple):
    """An object's distance field placed in the world.

    field: ``SDFField`` in the object's frame; pos (3,) m, quat (4,) wxyz:
    the object frame's pose in the world.
    """

    field: SDFField
    pos: jax.Array
    quat: jax.Array


def placed_field(field: SDFField, pos=None, quat=None) -> PlacedField:
    """``PlacedField`` of ``field`` at (pos (3,), quat (4,)); default: the identity (world coordinates)."""
    dtype = field.origin.dtype
    pos = jnp.zeros(3, dtype) if pos is None else jnp.asarray(pos)
    quat = jnp.array([1.0, 0.0, 0.0, 0.0], dtype) if quat is None else jnp.asarray(quat)
    if pos.shape != (3,) or quat.shape != (4,):
        raise ValueError(f"placed_field needs pos (3,) and quat (4,) wxyz; got {pos.shape} and {quat.shape}")
    return PlacedField(field, pos, quat)


class Closing(NamedTuple):
    """Result of ``close_hand`` for one wrist pose (C = len(points.closing) contacts).

    h: (nu,) actuator values in [0, 1] at first contact (the input's thumb rotation kept).
    contact_pos: (C, 3) world m, on the object surface; contact_normal: (C, 3)
    inward unit normals (into the object), world; contact_active: (C,) bool,
    the finger touches; contact_geom: (C,) int32 hand geom of the touching
    point; clearance: (C,) m, each finger's clearance at the result (~0 when
    active). penetration_object / penetration_table: () m >= 0 at the result;
    initial_penetration: () m >= 0 into the object at the pre-shape;
    starts_inside: () bool, initial_penetration > 0 (an invalid candidate).
    palm_pos, palm_normal: (3,) the static part's (palm, thumb base) point of
    least clearance projected onto the surface, and the inward normal there;
    palm_clearance: () m; palm_active: () bool, within ``PALM_CONTACT_GAP``
    (a passive contact the closed fingers press the object against).
    """

    h: jax.Array
    contact_pos: jax.Array
    contact_normal: jax.Array
    contact_active: jax.Array
    contact_geom: jax.Array
    clearance: jax.Array
    penetration_object: jax.Array
    penetration_table: jax.Array
    initial_penetration: jax.Array
    starts_inside: jax.Array
    palm_pos: jax.Array
    palm_normal: jax.Array
    palm_clearance: jax.Array
    palm_active: jax.Array


class _Frame(NamedTuple):
    """Hand frame in the world (R (3, 3), t (3,)) and in the field's frame (R, t)."""

    R_world: jax.Array
    t_world: jax.Array
    R_field: jax.Array
    t_field: jax.Array


def _frames(scene: PlacedField, wrist_pos: jax.Array, wrist_rot: jax.Array) -> _Frame:
    dtype = wrist_pos.dtype
    R_wh = rotvec_to_mat(wrist_rot) if wrist_rot.shape == (3,) else wrist_rot.astype(dtype)
    R_wf = quat_to_mat(scene.quat.astype(dtype))
    t_wf = scene.pos.astype(dtype)
    return _Frame(R_wh, wrist_pos, R_wf.T @ R_wh, R_wf.T @ (wrist_pos - t_wf))


def _check(hand: KinematicTree, points: HandPoints, wrist_pos, wrist_rot, h_pre) -> None:
    if wrist_pos.shape != (3,) or wrist_rot.shape not in ((3,), (3, 3)):
        raise ValueError(
            f"wrist_pos must be (3,) and wrist_rot a rotation vector (3,) or matrix (3, 3); "
            f"got {wrist_pos.shape} and {wrist_rot.shape}"
        )
    if h_pre.shape != (hand.nu,):
        raise ValueError(f"h_pre must have shape ({hand.nu},) (actuators {hand.actuator_names}), got {h_pre.shape}")
    if not jnp.issubdtype(wrist_pos.dtype, jnp.floating):
        raise TypeError(f"wrist_pos must be floating point, got {wrist_pos.dtype}")
    if max(points.body) >= hand.nbody or len(points.closing) == 0:
        raise ValueError(f"{points!r} does not belong to {hand!r}")


def _group_min(values: jax.Array, mask: np.ndarray) -> tuple[jax.Array, jax.Array]:
    """Per group g, min and argmin of values (n,) over mask[g] (G, n): (G,), (G,) int."""
    masked = jnp.where(mask, values[None, :], _FAR)
    return jnp.min(masked, axis=1), jnp.argmin(masked, axis=1)


def _table_clearance(p_hand: jax.Array, radius: jax.Array, frame: _Frame) -> jax.Array:
    """(P,) m height above the table (world z = 0) of hand points (P, 3) in the hand frame, radii (P,) off."""
    return (p_hand @ frame.R_world.T + frame.t_world[None, :])[:, 2] - radius


def _finger_clearance(hand, points, field, frame, h, moving, mask) -> tuple[jax.Array, jax.Array]:
    """(C,) clearance of each closing finger at actuator values h (nu,) from the object, and (C,) from the
    table (world z = 0)."""
    p_hand = points_at(hand, points, h, moving)
    radius = points.radius[moving].astype(h.dtype)
    clearance = sdf(field, p_hand @ frame.R_field.T + frame.t_field[None, :]) - radius
    return _group_min(clearance, mask)[0], _group_min(_table_clearance(p_hand, radius, frame), mask)[0]


def _with_closing(h_pre: jax.Array, closing: np.ndarray, values: jax.Array) -> jax.Array:
    """h (nu,): h_pre with the closing actuators set to values (C,)."""
    return h_pre.at[closing].set(values)


def _first_contact(hand, points, field, frame, h_pre, moving, mask, steps, refine, table_stop=False, table_depth=0.0):
    """Closing values (C,) at first contact (1 where none), active (C,), clearance at the pre-shape (C,).

    One loop of ``steps + refine`` evaluations (one compiled clearance
    evaluation, so compile time stays small): iterations ``i < steps`` scan
    the grid ``h_pre + (1 - h_pre) i / (steps - 1)`` and record each finger's
    first touching value and the one before it; the later iterations bisect
    that bracket. With ``table_stop`` a finger also stops where it first
    presses ``table_depth`` m into the table; it is active only where the
    object is what it touches (the object's clearance at the bracket's
    touching side).
    """
    closing = np.asarray(points.closing)
    start = h_pre[closing]  # (C,)
    dtype = h_pre.dtype

    def grid(i):
        return start + (1.0 - start) * (i.astype(dtype) / (steps - 1))

    def body(i, state):
        lo, hi, found, initial, object_hi, armed, table_live = state
        scanning = i < steps
        x = jnp.where(scanning, grid(i), 0.5 * (lo + hi))
        clearance, table = _finger_clearance(hand, points, field, frame, _with_closing(h_pre, closing, x), moving,
                                             mask)
        if table_stop:
            # A finger takes part once it has been above the table (``armed``; the opposed thumb under a
            # low palm comes up as it closes); the table stops it only if it was above before this step
            # (an entry, not the way out). The bracket keeps that choice while it is bisected.
            under = table + table_depth <= 0.0
            armed_now = armed | (scanning & ~under)
            live = jnp.where(scanning, armed, table_live)
            touching = ((clearance <= 0.0) & (armed_now | ~scanning)) | (under & live)
            armed = armed_now
        else:
            live = table_live
            touching = clearance <= 0.0
        first = scanning & touching & ~found
        lo_scan = jnp.where(first, grid(jnp.maximum(i - 1, 0)), lo)
        hi_scan = jnp.where(first, x, hi)
        lo_bisect = jnp.where(found & ~touching, x, lo)
        hi_bisect = jnp.where(found & touching, x, hi)
        initial = jnp.where(i == 0, clearance, initial)
        moved_hi = jnp.where(scanning, first, found & touching)
        return (jnp.where(scanning, lo_scan, lo_bisect), jnp.where(scanning, hi_scan, hi_bisect),
                found | first, initial, jnp.where(moved_hi, clearance, object_hi), armed,
                jnp.where(first, live, table_live))

    ones = jnp.ones_like(start)
    no = ones < 0.0
    lo, _, found, initial, object_hi, _, _ = jax.lax.fori_loop(0, steps + refine, body,
                                                               (ones, ones, no, ones, ones, no, no))
    return lo, found & (object_hi <= 0.0), initial


def close_hand(
    hand: KinematicTree,
    points: HandPoints,
    scene: PlacedField,
    wrist_pos: jax.Array,
    wrist_rot: jax.Array,
    h_pre: jax.Array,
    steps: int = DEFAULT_STEPS,
    refine: int = DEFAULT_REFINE,
    table_stop: bool = False,
    table_depth=0.0,
) -> Closing:
    """Close every finger of one hand pose onto the object until first contact (module docstring).

    hand: the hand's ``KinematicTree`` (root body at the origin = wrist mount).
    points: ``hand_points(hand)``. scene: ``PlacedField`` of the object.
    wrist_pos (3,) m, wrist_rot (3,) rotation vector or (3, 3) matrix: the
    root body's pose in the world. h_pre (nu,) in [0, 1]: the pre-shape
    (thumb rotation included). steps >= 2, refine >= 0: static ints.
    table_stop: static bool, a finger also stops at the table (inactive there), where it
    has pressed ``table_depth`` () m into it (e.g. the penetration a candidate may have).
    """
    wrist_pos, wrist_rot, h_pre = jnp.asarray(wrist_pos), jnp.asarray(wrist_rot), jnp.asarray(h_pre)
    _check(hand, points, wrist_pos, wrist_rot, h_pre)
    if int(steps) < 2 or int(refine) < 0:
        raise ValueError(f"close_hand needs steps >= 2 and refine >= 0; got steps={steps}, refine={refine}")
    dtype = wrist_pos.dtype
    h_pre = jnp.clip(h_pre.astype(dtype), 0.0, 1.0)
    frame = _frames(scene, wrist_pos, wrist_rot)
    moving, static = points.moving, points.static
    finger = points.moving_finger()
    mask = finger[None, :] == np.arange(len(points.closing))[:, None]  # (C, Pm)
    closed, active, initial_fingers = _first_contact(hand, points, scene.field, frame, h_pre, moving, mask,
                                                     int(steps), int(refine), bool(table_stop),
                                                     jnp.asarray(table_depth, dtype))
    h = _with_closing(h_pre, np.asarray(points.closing), closed)
    static_object, static_table = _static_clearance(hand, points, scene.field, frame, h_pre, static)
    contact = _contacts(hand, points, scene, frame, h, moving, mask)
    palm_pos, palm_normal, palm_clear = _palm_contact(hand, points, scene, frame, h_pre, static)
    initial = jnp.maximum(-jnp.minimum(jnp.min(initial_fingers), static_object), 0.0)
    return Closing(
        h=h,
        contact_pos=contact.pos,
        contact_normal=contact.normal,
        contact_active=active,
        contact_geom=contact.geom,
        clearance=contact.clearance,
        penetration_object=jnp.maximum(-jnp.minimum(jnp.min(contact.clearance), static_object), 0.0),
        penetration_table=jnp.maximum(-jnp.minimum(contact.table, static_table), 0.0),
        initial_penetration=initial,
        starts_inside=initial > 0.0,
        palm_pos=palm_pos,
        palm_normal=palm_normal,
        palm_clearance=palm_clear,
        palm_active=(palm_clear <= PALM_CONTACT_GAP) & (initial <= 0.0),
    )


class Touch(NamedTuple):
    """Contacts of a hand held at a fixed configuration (``contacts_at``; C = len(points.closing)).

    pos: (C, 3) world m on the surface, each finger's point of least clearance projected onto it;
    normal: (C, 3) inward unit normals, world; clearance: (C,) m (~0 where the finger touches,
    negative inside). palm_pos, palm_normal: (3,) the same for the static points (palm, thumb
    base); palm_clearance: () m.
    """

    pos: jax.Array
    normal: jax.Array
    clearance: jax.Array
    palm_pos: jax.Array
    palm_normal: jax.Array
    palm_clearance: jax.Array


def contacts_at(hand: KinematicTree, points: HandPoints, scene: PlacedField, wrist_pos: jax.Array,
                wrist_rot: jax.Array, h: jax.Array) -> Touch:
    """Every finger's and the palm's contact with the object for the hand at h (nu,), no closing.

    The contacts ``close_hand`` reports at its result, for any configuration: wrist_pos (3,) m,
    wrist_rot (3,) rotation vector or (3, 3), world. Differentiable in the pose and in h (the
    point of least clearance is chosen per finger, so the gradient is that of the chosen point).
    """
    wrist_pos, h = jnp.asarray(wrist_pos), jnp.asarray(h)
    frame = _frames(scene, wrist_pos, jnp.asarray(wrist_rot))
    moving = points.moving
    mask = points.moving_finger()[None, :] == np.arange(len(points.closing))[:, None]
    contact = _contacts(hand, points, scene, frame, h.astype(wrist_pos.dtype), moving, mask)
    palm_pos, palm_normal, palm_clear = _palm_contact(hand, points, scene, frame, h.astype(wrist_pos.dtype),
                                                      points.static)
    return Touch(contact.pos, contact.normal, contact.clearance, palm_pos, palm_normal, palm_clear)


def _palm_contact(hand, points, scene, frame, h, static):
    """(pos (3,) world on the surface, inward normal (3,) world, clearance () m) of the static points."""
    dtype = h.dtype
    if len(static) == 0:
        zero = jnp.zeros(3, dtype)
        return zero, zero, jnp.asarray(_FAR, dtype)
    p_hand = points_at(hand, points, h, static)
    radius = points.radius[static].astype(dtype)
    p_field = p_hand @ frame.R_field.T + frame.t_field[None, :]
    clearance = sdf(scene.field, p_field) - radius
    k = jnp.argmin(clearance)
    d, outward = sdf_and_normal(scene.field, p_field[k][None, :])
    on_surface = p_field[k] - d[0] * outward[0]
    R_wf = quat_to_mat(scene.quat.astype(dtype))
    return on_surface @ R_wf.T + scene.pos.astype(dtype), -(outward[0] @ R_wf.T), clearance[k]


APPROACH_GRID = 16  # the approach's least advance is 2 travel / (APPROACH_GRID - 1) (4 mm at 3 cm travel)


def approach_until_contact(
    hand: KinematicTree,
    points: HandPoints,
    scene: PlacedField,
    wrist_pos: jax.Array,
    wrist_rot: jax.Array,
    h_pre: jax.Array,
    travel: jax.Array,
    steps: int = 10,
    refine: int = 5,
    table: bool = False,
    table_depth: jax.Array = 0.0,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Guarded approach: slide the pre-shaped hand along its palm normal until it first touches.

    The hand at ``h_pre`` (nu,) starts ``travel`` m back from the wrist pose
    (wrist_pos (3,), wrist_rot (3,) or (3, 3), world) along minus its +x axis
    and moves forward up to ``travel`` m past it. Each of ``steps`` advances
    moves by the hand's clearance c (over the sample points that can lead
    the approach, ``points.approach``: the least distance to the object less
    the point's radius; a distance field cannot be crossed in less, up to the
    voxel field's interpolation, which the bisection absorbs when an advance
    lands inside) or by ``2 travel / (APPROACH_GRID - 1)``, whichever is
    larger, so a far hand jumps and a near one walks the grid (a feature
    thinner than a grid step can be crossed, as with a fixed grid). The first
    advance that touches brackets the contact, and bisection shrinks the
    bracket for the remaining iterations (``refine`` plus the advances left);
    the stop is the bracket's clear side. Returns ``(offset () m along hand
    +x, touched () bool, clear_at_start () bool)``: a hand that reaches
    +travel untouched stops there; one still short of it after ``steps``
    advances (sliding past the object, clearance below the grid step all the
    way) stops where it got, untouched; a hand whose leading points already
    touch at -travel reports ``clear_at_start`` False (its offset is then
    meaningless). table: static bool, the table (world z = 0) stops the
    approach too, once a sample point of the hand (any, not only the leading
    ones) is ``table_depth`` m into it (the depth a closed candidate may
    reach, ``close_hand``'s); ``touched`` then says the approach was stopped,
    by the object or by the table.
    """
    wrist_pos, h_pre = jnp.asarray(wrist_pos), jnp.asarray(h_pre)
    dtype = wrist_pos.dtype
    travel = jnp.asarray(travel, dtype)
    frame = _frames(scene, wrist_pos, jnp.asarray(wrist_rot))
    leading = np.asarray(points.approach) if points.approach else np.arange(len(points.body))
    p_field = points_at(hand, points, h_pre.astype(dtype), leading) @ frame.R_field.T + frame.t_field[None, :]
    radius = points.radius[leading].astype(dtype)
    axis = frame.R_field[:, 0]  # hand +x in the field frame
    grid_step = 2.0 * travel / (APPROACH_GRID - 1)

    def object_clearance(a):
        return jnp.min(sdf(scene.field, p_field + a * axis[None, :]) - radius)

    if table:  # every point's height at offset 0, and its change per m along hand +x
        low = jnp.min(_table_clearance(points_at(hand, points, h_pre.astype(dtype)), points.radius.astype(dtype),
                                       frame)) + jnp.asarray(table_depth, dtype)
        drop = frame.R_world[2, 0]

    def clearance(a):
        if not table:
            return object_clearance(a)
        return jnp.minimum(object_clearance(a), low + a * drop)

    def body(i, state):
        lo, hi, found, c_lo = state  # lo: clear offset (clearance c_lo); hi: touching offset once found
        advancing = (i < steps) & ~found
        done = advancing & (lo >= travel)
        x = jnp.where(advancing, jnp.minimum(lo + jnp.maximum(c_lo, grid_step), travel), 0.5 * (lo + hi))
        c = clearance(x)
        touching = c <= 0.0
        bracket = advancing | found  # a touch while advancing opens the bracket; bisection keeps it
        new_lo = jnp.where(touching | ~bracket, lo, x)
        new_c = jnp.where(touching | ~bracket, c_lo, c)
        new_hi = jnp.where(touching & bracket, x, hi)
        new = (new_lo, new_hi, found | (advancing & touching), new_c)
        return tuple(jnp.where(done, old, n) for old, n in zip(state, new))

    c_start = clearance(-travel)
    init = (-travel, travel, jnp.asarray(False), c_start)
    lo, _, found, _ = jax.lax.fori_loop(0, steps + refine, body, init)
    return lo, found, c_start > 0.0


def raise_above_table(hand: KinematicTree, points: HandPoints, wrist_pos: jax.Array, wrist_rot: jax.Array,
                      h_pre: jax.Array, travel: jax.Array, clearance: jax.Array = 0.0) -> jax.Array:
    """(3,) wrist_pos raised along world z just enough that the hand at ``h_pre`` (nu,), ``travel`` m
    back along minus its palm normal (where ``approach_until_contact`` starts), keeps ``clearance`` m
    above the table (world z = 0) with every sample point; unchanged where it already does.
    wrist_rot: (3,) rotation vector or (3, 3), world."""
    wrist_pos, h_pre = jnp.asarray(wrist_pos), jnp.asarray(h_pre)
    dtype = wrist_pos.dtype
    R = rotvec_to_mat(wrist_rot) if jnp.shape(wrist_rot) == (3,) else jnp.asarray(wrist_rot, dtype)
    heights = points_at(hand, points, h_pre.astype(dtype)) @ R[2] + wrist_pos[2] - points.radius.astype(dtype)
    at_start = jnp.min(heights) - jnp.asarray(travel, dtype) * R[2, 0]
    return wrist_pos.at[2].add(jnp.maximum(jnp.asarray(clearance, dtype) - at_start, 0.0))


def _static_clearance(hand, points, field, frame, h, static) -> tuple[jax.Array, jax.Array]:
    """Least clearance () m of the static points (palm, thumb base) to the object and to the table z = 0."""
    if len(static) == 0:
        far = jnp.asarray(_FAR, h.dtype)
        return far, far
    p_hand = points_at(hand, points, h, static)
    radius = points.radius[static].astype(h.dtype)
    object_clearance = sdf(field, p_hand @ frame.R_field.T + frame.t_field[None, :]) - radius
    return jnp.min(object_clearance), jnp.min(_table_clearance(p_hand, radius, frame))


class _Contacts(NamedTuple):
    pos: jax.Array  # (C, 3) world, on the surface
    normal: jax.Array  # (C, 3) inward, world
    geom: jax.Array  # (C,) int32
    clearance: jax.Array  # (C,) m
    table: jax.Array  # () m, least table clearance of the moving points


def _contacts(hand, points, scene, frame, h, moving, mask) -> _Contacts:
    """Each finger's touching point at h (nu,) on the surface, with its normal, and the table clearance.

    The finger's sample of least clearance is refined along its capsule axis
    (the vertex of the parabola through it and its two axis neighbours), then
    projected onto the surface (``p - sdf(p) n``) and moved onto the field's
    zero level by ``_SURFACE_STEPS`` Newton steps along the local normal.
    """
    p_hand = points_at(hand, points, h, moving)  # (Pm, 3)
    radius = points.radius[moving].astype(h.dtype)
    p_field = p_hand @ frame.R_field.T + frame.t_field[None, :]
    clearance = sdf(scene.field, p_field) - radius
    _, which = _group_min(clearance, mask)  # (C,) indices into moving
    prev = jnp.asarray(np.searchsorted(moving, np.asarray(points.prev)[moving]))[which]
    after = jnp.asarray(np.searchsorted(moving, np.asarray(points.next)[moving]))[which]
    f_prev, f_mid, f_next = clearance[prev], clearance[which], clearance[after]
    curvature = f_prev - 2.0 * f_mid + f_next
    interior = (prev != which) & (after != which) & (curvature > _TINY_CURVATURE)
    shift = jnp.where(interior, jnp.clip(0.5 * (f_prev - f_next) / jnp.where(interior, curvature, 1.0), -1.0, 1.0), 0.0)
    p_touch = p_field[which] + shift[:, None] * 0.5 * (p_field[after] - p_field[prev])  # (C, 3)
    distance, outward = sdf_and_normal(scene.field, p_touch)

    def newton(_, x):
        d, n = sdf_and_normal(scene.field, x)
        return x - d[:, None] * n

    on_surface = jax.lax.fori_loop(0, _SURFACE_STEPS, newton, p_touch - distance[:, None] * outward)  # field frame
    R_wf = quat_to_mat(scene.quat.astype(h.dtype))
    table = jnp.min(_table_clearance(p_hand, radius, frame))
    geom = jnp.asarray(np.asarray(points.geom)[moving], jnp.int32)[which]
    contact_pos = on_surface @ R_wf.T + scene.pos.astype(h.dtype)[None, :]
    return _Contacts(contact_pos, -(outward @ R_wf.T), geom, distance - radius[which], table)
