"""UR5 forward and closed-form inverse kinematics (standard DH, all 8 branches).

Frames: the arm's base frame is standard-DH frame 0 (z up along the shoulder
pan axis; ROS ``base``, i.e. ``base_link`` turned 180 degrees about z); the
flange frame is DH frame 6 (ROS ``tool0``: z out of the flange). Joint order
shoulder_pan, shoulder_lift, elbow, wrist_1, wrist_2, wrist_3; radians; metres.

DH convention: ``T_{i-1,i} = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with
``alpha = (pi/2, 0, 0, pi/2, -pi/2, 0)`` and zero joint offsets.

Inverse kinematics follows the classic geometric decomposition (Hawkins 2013,
Andersen 2018): shoulder pan from the wrist-2 centre (2 branches), wrist 2
from the flange z axis (2, the sign of q5), wrist 3 from the orientation, then
a planar 3R problem for joints 2-4 with the elbow up/down (2). Branch ``b`` in
``0..7`` is ``b = 4 * shoulder + 2 * wrist + elbow`` where a set bit takes the
minus sign (of the shoulder ``arccos``, of q5, of the elbow ``arccos``).

Wrist singularity (``|sin q5| < 1e-2 * sqrt(eps)``, about 1.5e-10 in float64,
3.5e-6 in float32): joints 2, 3, 4 and 6 are parallel and one of them is
free; we take ``q6 = q_ref[5]`` (the reference, default 0) and let joints 2-4
absorb the rest, so a continuous reference gives a continuous choice. If that
q6 would put the wrist out of the elbow's reach, q6 moves to the nearest angle
that keeps it reachable. The pose error of that choice is about ``2 |sin q5|`` (m, rad), below
3e-10 in float64. ``q5`` itself comes from an ``atan2`` of the orientation, so
it keeps full precision next to the singularity.

Joint limits: every angle is mapped to its 2*pi-equivalent inside
``[q_lower, q_upper]`` nearest ``q_ref`` (default 0, so angles land in
``(-pi, pi]`` when the limits allow); a branch whose angle has no equivalent
inside the limits, or whose ``arccos`` argument leaves [-1, 1] (out of reach),
is invalid. Invalid rows hold ``q_ref`` (finite, never NaN).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

_TWO_PI = 2.0 * math.pi


class URDH(NamedTuple):
    """Standard-DH lengths (m) of a UR arm; ``alpha`` is fixed by the UR layout."""

    d1: float
    a2: float
    a3: float
    d4: float
    d5: float
    d6: float


# UR5 (CB3) nominal kinematics (ur_kinematics UR5_PARAMS; CB3 manual).
UR5_DH = URDH(d1=0.089159, a2=-0.425, a3=-0.39225, d4=0.10915, d5=0.09465, d6=0.0823)
# UR5e nominal kinematics (Universal Robots' DH table).
UR5E_DH = URDH(d1=0.1625, a2=-0.425, a3=-0.3922, d4=0.1333, d5=0.0997, d6=0.0996)

# Position limits (rad): +-2 pi on every joint, the elbow cut to +-pi (ROS description).
UR5_Q_LOWER = np.array([-_TWO_PI, -_TWO_PI, -math.pi, -_TWO_PI, -_TWO_PI, -_TWO_PI])
UR5_Q_UPPER = -UR5_Q_LOWER

# (cos alpha, sin alpha) per joint, exact so that zeros stay exact.
_ALPHA_CS = ((0.0, 1.0), (1.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 0.0))

# Branch signs (8,): +1 / -1 of the shoulder, wrist and elbow arccos.
_BRANCH = np.array([[1 - 2 * ((b >> s) & 1) for s in (2, 1, 0)] for b in range(8)], dtype=np.float64)


def _dh_lengths(dh: URDH) -> tuple[tuple[float, float], ...]:
    """(d_i, a_i) per joint."""
    return ((dh.d1, 0.0), (0.0, dh.a2), (0.0, dh.a3), (dh.d4, 0.0), (dh.d5, 0.0), (dh.d6, 0.0))


def dh_transform(theta: jnp.ndarray, d: float, a: float, cos_alpha: float, sin_alpha: float) -> jnp.ndarray:
    """One standard-DH link transform (..., 4, 4) for joint angles theta (...)."""
    ct, st = jnp.cos(theta), jnp.sin(theta)
    zero, one = jnp.zeros_like(theta), jnp.ones_like(theta)
    rows = [
        [ct, -st * cos_alpha, st * sin_alpha, a * ct],
        [st, ct * cos_alpha, -ct * sin_alpha, a * st],
        [zero, zero + sin_alpha, zero + cos_alpha, zero + d],
        [zero, zero, zero, one],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def ur5_fk_frames(q: jnp.ndarray, dh: URDH = UR5_DH) -> jnp.ndarray:
    """DH frames 0..6 in the base frame: (7, 4, 4) for q (6,) rad.

    Frame 0 is the identity, frame 6 the flange; frame i's origin lies on the
    axis of joint i + 1 (its z axis).
    """
    frames = [jnp.eye(4, dtype=q.dtype)]
    for i, ((d, a), (ca, sa)) in enumerate(zip(_dh_lengths(dh), _ALPHA_CS)):
        frames.append(frames[-1] @ dh_transform(q[i], d, a, ca, sa))
    return jnp.stack(frames)


def ur5_fk(q: jnp.ndarray, dh: URDH = UR5_DH) -> jnp.ndarray:
    """Flange pose T_base_flange (4, 4) for joint angles q (6,) rad."""
    out = dh_transform(q[0], *_dh_lengths(dh)[0], *_ALPHA_CS[0])
    for i in range(1, 6):
        out = out @ dh_transform(q[i], *_dh_lengths(dh)[i], *_ALPHA_CS[i])
    return out


def _rigid_inverse(T: jnp.ndarray) -> jnp.ndarray:
    """Inverse (..., 4, 4) of rigid transforms T (..., 4, 4)."""
    R_t = jnp.swapaxes(T[..., :3, :3], -1, -2)
    p = -jnp.einsum("...ij,...j->...i", R_t, T[..., :3, 3])
    top = jnp.concatenate([R_t, p[..., None]], axis=-1)
    return jnp.concatenate([top, T[..., 3:, :]], axis=-2)


def _safe_arccos(x: jnp.ndarray, tol: float) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(arccos(clip(x)), |x| <= 1 + tol); finite value and gradient everywhere."""
    inside = jnp.abs(x) < 1.0
    x_in = jnp.where(inside, x, 0.0)
    edge = jnp.where(x > 0, 0.0, math.pi)
    return jnp.where(inside, jnp.arccos(x_in), edge), jnp.abs(x) <= 1.0 + tol


def _safe_atan2(y: jnp.ndarray, x: jnp.ndarray, ok: jnp.ndarray) -> jnp.ndarray:
    """atan2(y, x) where ``ok``, else 0; gradient finite at (0, 0)."""
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 0.0), jnp.where(ok, x, 1.0)), 0.0)


def wrap_to_limits(q: jnp.ndarray, q_ref: jnp.ndarray, q_lower: jnp.ndarray, q_upper: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """2*pi-equivalent of each angle inside the limits, nearest the reference.

    q: (..., 6) rad; q_ref, q_lower, q_upper: (6,). Returns (q_wrapped (..., 6),
    in_limits (..., 6)); the reference is clipped into the limits first, so
    three candidates (k = -1, 0, 1 turns from the nearest) suffice.
    """
    tol = 64.0 * jnp.finfo(q.dtype).eps * _TWO_PI
    ref = jnp.broadcast_to(jnp.clip(q_ref, q_lower, q_upper), q.shape)
    lo, hi = jnp.broadcast_to(q_lower, q.shape), jnp.broadcast_to(q_upper, q.shape)
    nearest = ref + (jnp.remainder(q - ref + math.pi, _TWO_PI) - math.pi)
    turns = _TWO_PI * jnp.array([0.0, -1.0, 1.0], dtype=q.dtype)
    cands = nearest[..., None] + jnp.broadcast_to(turns, q.shape + (3,))  # (..., 6, 3)
    inside = (cands >= (lo - tol)[..., None]) & (cands <= (hi + tol)[..., None])
    dist = jnp.where(inside, jnp.abs(cands - ref[..., None]), jnp.inf)
    pick = jnp.argmin(dist, axis=-1)
    wrapped = jnp.take_along_axis(cands, pick[..., None], axis=-1)[..., 0]
    return jnp.clip(wrapped, lo, hi), jnp.any(inside, axis=-1)


def _limits(dtype, q_lower, q_upper) -> tuple[jnp.ndarray, jnp.ndarray]:
    lo = jnp.asarray(UR5_Q_LOWER if q_lower is None else q_lower, dtype=dtype)
    hi = jnp.asarray(UR5_Q_UPPER if q_upper is None else q_upper, dtype=dtype)
    return lo, hi


def _singular_q6(T: jnp.ndarray, dh: URDH, p5: jnp.ndarray, s1: jnp.ndarray, c1: jnp.ndarray, q6_ref: jnp.ndarray) -> jnp.ndarray:
    """q6 (8,) for a singular wrist: the angle nearest q6_ref that keeps the
    planar 3R sub-problem reachable.

    With z6 parallel to the joint-2 axis, the wrist-1 centre moves on a circle
    of radius d5 as q6 turns; its squared distance from the shoulder in the
    arm plane is ``A + B cos(q6 - phi0)`` and must lie in
    ``[(|a2| - |a3|)^2, (|a2| + |a3|)^2]`` (shrunk by 1e-9 relative).
    """
    R = T[:3, :3]
    x1 = jnp.stack([c1, s1, jnp.zeros_like(c1)], axis=-1)  # (8, 3) frame-1 x axis; its y axis is base z
    v = p5 - jnp.array([0.0, 0.0, dh.d1], dtype=T.dtype)
    cx, cy = x1 @ v, jnp.broadcast_to(v[2], c1.shape)
    Xx, Xy = x1 @ R[:, 0], jnp.broadcast_to(R[2, 0], c1.shape)
    Yx, Yy = x1 @ R[:, 1], jnp.broadcast_to(R[2, 1], c1.shape)
    cX, cY = cx * Xx + cy * Xy, cx * Yx + cy * Yy
    A = cx**2 + cy**2 + dh.d5**2
    h2 = cX**2 + cY**2
    h_ok = h2 > 1e-24
    B = 2.0 * dh.d5 * jnp.sqrt(jnp.where(h_ok, h2, 1.0))
    phi0 = _safe_atan2(cX, cY, h_ok)
    lo2 = (abs(dh.a2) - abs(dh.a3)) ** 2 * (1.0 + 1e-9)
    hi2 = (abs(dh.a2) + abs(dh.a3)) ** 2 * (1.0 - 1e-9)
    psi = jnp.remainder(q6_ref - phi0 + math.pi, _TWO_PI) - math.pi
    x = jnp.cos(psi)
    x_c = jnp.clip(x, (lo2 - A) / B, (hi2 - A) / B)
    moved, _ = _safe_arccos(x_c, 0.0)
    psi = jnp.where((x_c == x) | ~h_ok, psi, jnp.where(psi >= 0.0, 1.0, -1.0) * moved)
    return phi0 + psi


def _shoulder_and_wrist(T: jnp.ndarray, dh: URDH, sign: jnp.ndarray, tol: float, q6_ref: jnp.ndarray):
    """q1, q5, q6 (8,) and their validity (8,) from the flange pose T (4, 4)."""
    R, p = T[:3, :3], T[:3, 3]
    p5 = p - dh.d6 * R[:, 2]  # wrist-2 centre (on the joint-5 axis)
    r2 = p5[0] ** 2 + p5[1] ** 2
    r_ok = r2 > dh.d4**2 * 1e-6
    r = jnp.sqrt(jnp.where(r_ok, r2, 1.0))
    phi, ok1 = _safe_arccos(dh.d4 / r, tol)
    q1 = _safe_atan2(p5[1], p5[0], r_ok) + sign[:, 0] * phi + 0.5 * math.pi
    s1, c1 = jnp.sin(q1), jnp.cos(q1)
    # u = n^T R with n = (s1, -c1, 0): u = (s5 c6, -s5 s6, c5). Taking q5 from
    # atan2 (not the positional arccos, which equals u[2] algebraically) keeps
    # full precision near the wrist singularity.
    u0 = R[0, 0] * s1 - R[1, 0] * c1
    u1 = R[0, 1] * s1 - R[1, 1] * c1
    u2 = R[0, 2] * s1 - R[1, 2] * c1
    s5_sq = u0**2 + u1**2
    s5_abs = jnp.where(s5_sq > 0.0, jnp.sqrt(jnp.where(s5_sq > 0.0, s5_sq, 1.0)), 0.0)
    q5 = sign[:, 1] * jnp.arctan2(s5_abs, u2)
    singular = s5_abs < 1e-2 * math.sqrt(float(jnp.finfo(T.dtype).eps))
    q6_singular = _singular_q6(T, dh, p5, s1, c1, q6_ref)
    q6 = jnp.where(singular, q6_singular, _safe_atan2(-sign[:, 1] * u1, sign[:, 1] * u0, ~singular))
    return q1, q5, q6, r_ok & ok1


def _planar(T: jnp.ndarray, dh: URDH, sign: jnp.ndarray, tol: float, q1, q5, q6):
    """q2, q3, q4 (8,) and validity (8,) of the planar 3R sub-problem."""
    (d1, _), _, _, _, (d5, _), (d6, _) = _dh_lengths(dh)
    T01 = dh_transform(q1, d1, 0.0, *_ALPHA_CS[0])  # (8, 4, 4)
    T46 = dh_transform(q5, d5, 0.0, *_ALPHA_CS[4]) @ dh_transform(q6, d6, 0.0, *_ALPHA_CS[5])
    T14 = _rigid_inverse(T01) @ jnp.broadcast_to(T, T01.shape) @ _rigid_inverse(T46)
    px, py = T14[:, 0, 3], T14[:, 1, 3]
    c3 = (px**2 + py**2 - dh.a2**2 - dh.a3**2) / (2.0 * dh.a2 * dh.a3)
    acos3, ok3 = _safe_arccos(c3, tol)
    q3 = sign[:, 2] * acos3
    p_ok = px**2 + py**2 > 0.0
    q2 = _safe_atan2(py, px, p_ok) - jnp.arctan2(dh.a3 * jnp.sin(q3), dh.a2 + dh.a3 * jnp.cos(q3))
    q4 = jnp.arctan2(T14[:, 1, 0], T14[:, 0, 0]) - q2 - q3
    return q2, q3, q4, ok3 & p_ok


def ur5_ik(
    T_base_flange: jnp.ndarray,
    q_ref: jnp.ndarray | None = None,
    q_lower: jnp.ndarray | None = None,
    q_upper: jnp.ndarray | None = None,
    dh: URDH = UR5_DH,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """All 8 closed-form solutions of a flange pose.

    T_base_flange: (4, 4) flange pose in the base frame (m). q_ref: (6,) rad,
    the reference for angle wrapping and the singular-wrist choice (default 0).
    q_lower, q_upper: (6,) rad (default the UR5 limits). Returns
    ``(solutions (8, 6) rad, valid (8,) bool)``, branch order in the module
    docstring; invalid rows hold ``q_ref``. Duplicate rows appear at
    boundaries (e.g. a stretched elbow gives equal elbow branches).
    """
    dtype = T_base_flange.dtype
    q_ref = jnp.zeros(6, dtype) if q_ref is None else jnp.asarray(q_ref, dtype)
    lo, hi = _limits(dtype, q_lower, q_upper)
    tol = 64.0 * float(jnp.finfo(dtype).eps)
    sign = jnp.asarray(_BRANCH, dtype=dtype)
    q1, q5, q6, ok_a = _shoulder_and_wrist(T_base_flange, dh, sign, tol, q_ref[5])
    q2, q3, q4, ok_b = _planar(T_base_flange, dh, sign, tol, q1, q5, q6)
    raw = jnp.stack([q1, q2, q3, q4, q5, q6], axis=-1)  # (8, 6)
    sol, in_limits = wrap_to_limits(raw, q_ref, lo, hi)
    valid = ok_a & ok_b & jnp.all(in_limits, axis=-1) & jnp.all(jnp.isfinite(raw), axis=-1)
    return jnp.where(valid[:, None], sol, jnp.broadcast_to(q_ref, sol.shape)), valid


def ur5_ik_nearest(
    T_base_flange: jnp.ndarray,
    q_current: jnp.ndarray,
    q_lower: jnp.ndarray | None = None,
    q_upper: jnp.ndarray | None = None,
    dh: URDH = UR5_DH,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """The valid IK solution nearest the current joints.

    T_base_flange: (4, 4); q_current: (6,) rad. Solutions are first wrapped to
    the equivalents nearest ``q_current`` inside the limits, so the distance
    ``|q - q_current|`` is the joint travel (the angle-wrapped distance unless a
    limit forces the long way round). Returns ``(q (6,), ok ())``; when no
    branch is valid, ``q = q_current`` and ``ok = False``.
    """
    q_current = jnp.asarray(q_current, T_base_flange.dtype)
    sols, valid = ur5_ik(T_base_flange, q_current, q_lower, q_upper, dh)
    dist = jnp.where(valid, jnp.sum((sols - q_current[None]) ** 2, axis=-1), jnp.inf)
    best = jnp.argmin(dist)
    ok = jnp.any(valid)
    return jnp.where(ok, sols[best], q_current), ok
