"""The UR5 + hand collision capsules for planning, read from our MJCF (one geometry source).

``ur5_capsules()`` turns the collision geoms of ``models/ur5_inspire.xml``
into an ``edgs_kernels.ArmCapsules`` chain fixed in the UR5's DH frames,
which the STOMP and clearance kernels evaluate with the closed-form FK.
MJCF body k of the arm (1 = shoulder ... 6 = wrist 3) moves rigidly with DH
frame k, so each geom's end points are expressed once in its DH frame
(``T_frame_k^-1 T_geom`` at q = 0; constant in q, checked in the tests).

- Capsules and cylinders keep their axis and radius.
- Boxes (the palm) become the capsule along their longest axis whose
  radius is the half-diagonal of the other two: it contains the box's
  cross-section; its caps reach past the box's ends by at most that radius.
- The hand's geoms are taken at one hand configuration ``h`` (default open:
  an envelope of the pre-shape it travels in, whose bending DOFs are
  ``sim.PREGRASP_MARGIN`` more open than the grasp's, the curled fingers
  within the open hand's reach) and ride on DH frame 6 (the hand's root is
  the flange frame). Each finger's link capsules become the one capsule
  through their farthest end points (straight when open); the thumb's links
  (not in line) and the palm's boxes keep one capsule each; the knuckle
  blocks (inside the fingers' first capsules) are dropped: 12 capsules, so
  STOMP's cost stays low.
- The base body's geoms are left out: they cannot move and touch the table;
  the shoulder's are kept for the cloud but not checked against the table
  (``check_table``): with the base upright they turn at a constant height.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from edgs_jax import robots
from edgs_kernels.arm_collision import ArmCapsules
from edgs_kernels.hand import hand_qpos
from edgs_kernels.ur5 import ur5_fk_frames

_ARM_BODIES = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")


def _geom_axis_and_size(m: mujoco.MjModel, d: mujoco.MjData, g: int):
    """(centre (3,), unit axis (3,), half length, radius) of a capsule/cylinder/box geom, world frame."""
    R = d.geom_xmat[g].reshape(3, 3)
    size = m.geom_size[g]
    kind = int(m.geom_type[g])
    if kind in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
        return d.geom_xpos[g], R[:, 2], float(size[1]), float(size[0])
    if kind == int(mujoco.mjtGeom.mjGEOM_BOX):
        k = int(np.argmax(size))
        others = np.delete(size, k)
        return d.geom_xpos[g], R[:, k], float(size[k]), float(np.linalg.norm(others))
    raise ValueError(f"geom {m.geom(g).name!r} of type {mujoco.mjtGeom(kind).name} has no capsule form")


def _arm_frame(m: mujoco.MjModel, body: int) -> int | None:
    """DH frame index (1..6) of the arm body a body rides on, or None (world, base)."""
    while body > 0:
        name = m.body(body).name.removeprefix("robot/")
        if name in _ARM_BODIES:
            return _ARM_BODIES.index(name) + 1
        body = m.body_parentid[body]
    return None


def _merge(rows):
    """One capsule through the two farthest end points of a straight chain's capsules (largest radius)."""
    ends = [(r[0], r[1]) for r in rows] + [(r[2], r[3]) for r in rows]
    pts = np.array([p for _, p in ends])
    i, j = np.unravel_index(np.argmax(np.linalg.norm(pts[:, None] - pts[None], axis=-1)), (len(pts), len(pts)))
    return (ends[i][0], pts[i], ends[j][0], pts[j], max(r[4] for r in rows))


def _hand_group(m: mujoco.MjModel, g: int) -> str:
    """'palm' (kept geom by geom) or the name of a straight finger (merged into one capsule)."""
    body = m.body(int(m.geom_bodyid[g])).name.removeprefix("robot/")
    for finger in ("little", "ring", "middle", "index"):
        if body.startswith(finger):
            return finger
    return "palm"  # the palm, and the thumb, whose links are not in line


@functools.lru_cache(maxsize=4)
def _capsules(with_hand: bool, h: tuple[float, ...]) -> ArmCapsules:
    m = mujoco.MjModel.from_xml_path(str(robots.model_path(robots.UR5_HAND_FILE)))
    d = mujoco.MjData(m)
    hand = robots.inspire_hand()
    with jax.ensure_compile_time_eval():  # callers may be tracing a jitted function
        d.qpos[6:18] = np.asarray(hand_qpos(hand, jnp.asarray(h, dtype=jnp.float32)), dtype=float)
        frames = np.asarray(ur5_fk_frames(jnp.zeros(6, jnp.float32)), dtype=float)
    mujoco.mj_kinematics(m, d)
    rows, hand_rows = [], {}
    for g in range(m.ngeom):
        frame = _arm_frame(m, int(m.geom_bodyid[g]))
        if frame is None or m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
            continue
        in_hand = m.body(int(m.geom_bodyid[g])).name.removeprefix("robot/") not in _ARM_BODIES
        if in_hand and (not with_hand or m.geom(g).name.startswith("knuckle")):
            continue  # the knuckle blocks lie inside the fingers' first capsules
        centre, axis, half, radius = _geom_axis_and_size(m, d, g)
        inv = np.linalg.inv(frames[frame])
        a = inv[:3, :3] @ (centre - half * axis) + inv[:3, 3]
        b = inv[:3, :3] @ (centre + half * axis) + inv[:3, 3]
        row = (frame, a, frame, b, radius)
        group = _hand_group(m, g) if in_hand else None
        if group in (None, "palm"):
            rows.append(row)
        else:
            hand_rows.setdefault(group, []).append(row)
    rows += [_merge(parts) for parts in hand_rows.values()]
    # The shoulder (DH frame 1) turns about the base's vertical axis: with the base upright on the
    # table its height never changes, so it is not checked against the table.
    return ArmCapsules.from_rows(rows, check_table=[row[0] != 1 for row in rows])


def ur5_capsules(with_hand: bool = True, h=None) -> ArmCapsules:
    """Collision capsules of the UR5 (and the hand at ``h`` (6,), default open) in DH frames."""
    h = tuple(float(x) for x in (np.zeros(6) if h is None else np.asarray(h, dtype=float)))
    return _capsules(bool(with_hand), h)


WRIST_SPACING = 0.01  # m between sample points along a wrist capsule's axis


@functools.lru_cache(maxsize=1)
def _wrist_points() -> tuple[np.ndarray, np.ndarray]:
    m = mujoco.MjModel.from_xml_path(str(robots.model_path(robots.UR5_HAND_FILE)))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    names = [m.body(b).name.removeprefix("robot/") for b in range(m.nbody)]
    hand = names.index(robots.HAND_ROOT)
    R_h, p_h = d.xmat[hand].reshape(3, 3), d.xpos[hand]
    wrist2, wrist3 = names.index(_ARM_BODIES[-2]), names.index(_ARM_BODIES[-1])
    pts, rad = [], []
    for g in range(m.ngeom):
        body = int(m.geom_bodyid[g])
        if body not in (wrist2, wrist3) or m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
            continue
        centre, axis, half, radius = _geom_axis_and_size(m, d, g)
        c, a = R_h.T @ (centre - p_h), R_h.T @ axis
        if body == wrist2 and not (abs(abs(a[2]) - 1.0) < 1e-6 and np.hypot(c[0], c[1]) < 1e-6):
            continue  # turns about the last joint relative to the hand: not fixed in the hand frame
        n = max(2, int(np.ceil(2 * half / WRIST_SPACING)) + 1)
        for t in np.linspace(-half, half, n):
            pts.append(c + t * a)
            rad.append(radius)
    return np.asarray(pts, np.float64), np.asarray(rad, np.float64)


def wrist_points() -> tuple[np.ndarray, np.ndarray]:
    """(points (W, 3) m in the hand root's frame, radii (W,) m) along the UR5 wrist's last capsules.

    The flange (wrist 3 link) turns with the hand, and the wrist 3 motor
    housing is a cylinder about the last joint's axis, so both are fixed in
    the hand frame: the clutter clearance checks them with the hand's own
    points (the links before them depend on the IK and are left to STOMP).
    Cylinders are sampled like capsules (axis points carrying the radius).
    """
    pts, rad = _wrist_points()
    return pts.copy(), rad.copy()
