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


def matmul4(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Product of 4x4 transforms (..., 4, 4) as broadcast multiply-adds.

    XLA on CPU runs tiny batched ``dot``s slowly (float32 ~15x slower than
    this form under vmap), so kinematics chains use it instead of ``@``.
    """
    shape = jnp.broadcast_shapes(a.shape, b.shape)
    a, b = jnp.broadcast_to(a, shape), jnp.broadcast_to(b, shape)
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def ur5_fk_frames(q: jnp.ndarray, dh: URDH = UR5_DH) -> jnp.ndarray:
    """DH frames 0..6 in the base frame: (7, 4, 4) for q (6,) rad.

    Frame 0 is the identity, frame 6 the flange; frame i's origin lies on the
    axis of joint i + 1 (its z axis).
    """
    frames = [jnp.eye(4, dtype=q.dtype)]
    for i, ((d, a), (ca, sa)) in enumerate(zip(_dh_lengths(dh), _ALPHA_CS)):
        frames.append(matmul4(frames[-1], dh_transform(q[i], d, a, ca, sa)))
    return jnp.stack(frames)


def ur5_fk(q: jnp.ndarray, dh: URDH = UR5_DH) -> jnp.ndarray:
    """Flange pose T_base_flange (4, 4) for joint angles q (6,) rad."""
    out = dh_transform(q[0], *_dh_lengths(dh)[0], *_ALPHA_CS[0])
    for i in range(1, 6):
        out = matmul4(out, dh_transform(q[i], *_dh_lengths(dh)[i], *_ALPHA_CS[i]))
    return out


# The safe functions below never let a fallback value stand in for a real
# one: XLA may recompute a predicate and its operand in different fusions
# with different rounding, so ``where(p, f(where(p, x, 1)), 0)`` can pair a
# true outer ``p`` with the inner fallback. Their fallbacks are the clamped
# values themselves, so a disagreement changes results by rounding only.


def safe_sqrt(y: jnp.ndarray) -> jnp.ndarray:
    """sqrt(max(y, 0)) with a finite gradient everywhere (zero at y <= 0)."""
    floor = float(jnp.finfo(y.dtype).eps) ** 2
    return jnp.where(y > 0.0, jnp.sqrt(jnp.maximum(y, floor)), 0.0)


def _unit_sqrt(x: jnp.ndarray) -> jnp.ndarray:
    """sqrt(max(1 - x^2, 0)), gradient-safe at |x| >= 1."""
    return safe_sqrt(1.0 - x * x)


def _safe_arccos(x: jnp.ndarray, tol: float) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(arccos(clip(x, -1, 1)), |x| <= 1 + tol); finite value and gradient everywhere."""
    return jnp.arctan2(_unit_sqrt(x), x), jnp.abs(x) <= 1.0 + tol


def _safe_atan2(y: jnp.ndarray, x: jnp.ndarray, ok: jnp.ndarray) -> jnp.ndarray:
    """atan2(y, x) where ``ok`` (set it where (x, y) is not ~0), else 0; gradient finite at (0, 0)."""
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 0.0), jnp.where(ok, x, 1.0)), 0.0)


def wrap_to_limits(q: jnp.ndarray, q_ref: jnp.ndarray, q_lower: jnp.ndarray, q_upper: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """2*pi-equivalent of each angle inside the limits, nearest the reference.

    q: (..., 6) rad; q_ref, q_lower, q_upper: (6,). Returns (q_wrapped (..., 6),
    in_limits (..., 6)). The reference is clipped into the limits first; then
    the equivalent within pi of it is the answer unless it leaves the limits,
    in which case the next one back toward the reference is the only candidate.
    """
    tol = 64.0 * float(jnp.finfo(q.dtype).eps) * _TWO_PI
    ref = jnp.broadcast_to(jnp.clip(q_ref, q_lower, q_upper), q.shape)
    lo, hi = jnp.broadcast_to(q_lower, q.shape), jnp.broadcast_to(q_upper, q.shape)
    nearest = ref + (jnp.remainder(q - ref + math.pi, _TWO_PI) - math.pi)
    wrapped = jnp.where(nearest > hi + tol, nearest - _TWO_PI, jnp.where(nearest < lo - tol, nearest + _TWO_PI, nearest))
    inside = (wrapped >= lo - tol) & (wrapped <= hi + tol)
    return jnp.clip(wrapped, lo, hi), inside


def _limits(dtype, q_lower, q_upper) -> tuple[jnp.ndarray, jnp.ndarray]:
    lo = jnp.asarray(UR5_Q_LOWER if q_lower is None else q_lower, dtype=dtype)
    hi = jnp.asarray(UR5_Q_UPPER if q_upper is None else q_upper, dtype=dtype)
    return lo, hi


def _singular_q6(T: jnp.ndarray, dh: URDH, p5: jnp.ndarray, s1: jnp.ndarray, c1: jnp.ndarray, q6_ref: jnp.ndarray) -> jnp.ndarray:
    """Singular-wrist q6 (2,), one per shoulder branch (s1, c1 (2,)): the angle
    nearest q6_ref that keeps the planar 3R sub-problem reachable.

    With z6 parallel to the joint-2 axis, the wrist-1 centre moves on a circle
    of radius d5 as q6 turns; its squared distance from the shoulder in the
    arm plane is ``A + B cos(q6 - phi0)`` and must lie in
    ``[(|a2| - |a3|)^2, (|a2| + |a3|)^2]`` (shrunk by 1e-9 relative).
    """
    R = T[:3, :3]
    # Components along the frame-1 axes x1 = (c1, s1, 0) and y1 = base z.
    cx, cy = c1 * p5[0] + s1 * p5[1], p5[2] - dh.d1
    Xx, Xy = c1 * R[0, 0] + s1 * R[1, 0], R[2, 0]
    Yx, Yy = c1 * R[0, 1] + s1 * R[1, 1], R[2, 1]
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


def _shoulder(T: jnp.ndarray, dh: URDH, tol: float):
    """Shoulder pan for the 2 shoulder branches: (q1, s1, c1, ok) each (2,), and p5 (3,).

    ``q1 = atan2(p5y, p5x) +- arccos(d4 / r) + pi/2`` with p5 the wrist-2
    centre; its sine and cosine come from angle sums, without trigonometry.
    """
    R, p = T[:3, :3], T[:3, 3]
    p5 = p - dh.d6 * R[:, 2]
    r2 = p5[0] ** 2 + p5[1] ** 2
    r_ok = r2 > dh.d4**2 * 1e-6
    inv_r = 1.0 / jnp.sqrt(jnp.where(r_ok, r2, 1.0))
    ca, sa = jnp.where(r_ok, p5[0] * inv_r, 1.0), jnp.where(r_ok, p5[1] * inv_r, 0.0)
    cphi = dh.d4 * inv_r
    sphi = jnp.array([1.0, -1.0], T.dtype) * _unit_sqrt(cphi)  # (2,) +- sin(arccos)
    cos_sum, sin_sum = ca * cphi - sa * sphi, sa * cphi + ca * sphi  # angle of p5 +- phi
    s1, c1 = cos_sum, -sin_sum  # plus pi/2
    ok = jnp.broadcast_to(r_ok & (jnp.abs(cphi) <= 1.0 + tol), (2,))
    return jnp.arctan2(s1, c1), s1, c1, ok, p5


def _wrist(T: jnp.ndarray, dh: URDH, s1, c1, p5, q6_ref: jnp.ndarray):
    """Wrist 2 and 3 for (shoulder, wrist) branches: q5, s5, c5, q6, s6, c6, each (2, 2).

    ``u = n^T R`` with ``n = (s1, -c1, 0)`` equals ``(s5 c6, -s5 s6, c5)``;
    q5 from ``atan2`` keeps full precision next to the singularity.
    """
    R = T[:3, :3]
    u0, u1, u2 = (R[0, j] * s1 - R[1, j] * c1 for j in range(3))  # (2,) each
    s5_sq = u0**2 + u1**2
    s5_abs = safe_sqrt(s5_sq)
    singular = (s5_abs < 1e-2 * math.sqrt(float(jnp.finfo(T.dtype).eps)))[:, None]
    q6_sing = _singular_q6(T, dh, p5, s1, c1, q6_ref)[:, None]  # (2, 1)
    w = jnp.array([1.0, -1.0], T.dtype)[None, :]  # wrist sign, (1, 2)
    s5, c5 = w * s5_abs[:, None], jnp.broadcast_to(u2[:, None], (2, 2))
    inv = (1.0 / jnp.maximum(s5_abs, float(jnp.finfo(T.dtype).tiny) ** 0.5))[:, None]
    s6 = jnp.where(singular, jnp.sin(q6_sing), -w * u1[:, None] * inv)
    c6 = jnp.where(singular, jnp.cos(q6_sing), w * u0[:, None] * inv)
    q6 = jnp.where(singular, q6_sing, _safe_atan2(s6, c6, (s5_sq > 0.0)[:, None]))
    return jnp.arctan2(s5, c5), s5, c5, q6, s6, c6


def _planar(T: jnp.ndarray, dh: URDH, tol: float, s1, c1, s5, c5, s6, c6):
    """q2, q3, q4 and validity for all branches, each (2, 2, 2) (shoulder, wrist, elbow).

    Works on ``T14 = T01^-1 T T46^-1`` written out by components (small matrix
    products are slow under vmap on CPU): the wrist-1 centre is
    ``o4 = p + R (d5 s6, d5 c6, -d6)`` and the x axis of frame 4 is
    ``R (c5 c6, -c5 s6, -s5)``; frame 1 has axes x1 = (c1, s1, 0), y1 = z.
    """
    R, p = T[:3, :3], T[:3, 3]
    s1, c1 = s1[:, None], c1[:, None]
    o4 = [p[i] + R[i, 0] * (dh.d5 * s6) + R[i, 1] * (dh.d5 * c6) - R[i, 2] * dh.d6 for i in range(3)]
    x4 = [R[i, 0] * (c5 * c6) - R[i, 1] * (c5 * s6) - R[i, 2] * s5 for i in range(3)]
    px, py = c1 * o4[0] + s1 * o4[1], o4[2] - dh.d1  # (2, 2)
    r14_00, r14_10 = c1 * x4[0] + s1 * x4[1], x4[2]
    c3 = (px**2 + py**2 - dh.a2**2 - dh.a3**2) / (2.0 * dh.a2 * dh.a3)
    ok3 = jnp.abs(c3) <= 1.0 + tol
    e = jnp.array([1.0, -1.0], T.dtype)[None, None, :]  # elbow sign
    s3, c3 = e * _unit_sqrt(c3)[..., None], jnp.broadcast_to(c3[..., None], (2, 2, 2))
    q3 = jnp.arctan2(s3, c3)
    # q2 = angle(px + i py) - angle(k), k = a2 + a3 e^{i q3}: one atan2 of p * conj(k).
    kx, ky = dh.a2 + dh.a3 * c3, dh.a3 * s3
    px, py = px[..., None], py[..., None]
    p_ok = px**2 + py**2 > 0.0
    q2 = _safe_atan2(py * kx - px * ky, px * kx + py * ky, p_ok)
    q4 = jnp.arctan2(r14_10, r14_00)[..., None] - q2 - q3
    return q2, q3, q4, ok3[..., None] & p_ok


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
    q1, s1, c1, ok1, p5 = _shoulder(T_base_flange, dh, tol)  # (2,)
    q5, s5, c5, q6, s6, c6 = _wrist(T_base_flange, dh, s1, c1, p5, q_ref[5])  # (2, 2)
    q2, q3, q4, ok3 = _planar(T_base_flange, dh, tol, s1, c1, s5, c5, s6, c6)  # (2, 2, 2)
    full = lambda x: jnp.broadcast_to(x.reshape(x.shape + (1,) * (3 - x.ndim)), (2, 2, 2)).reshape(8)  # noqa: E731
    raw = jnp.stack([full(x) for x in (q1, q2, q3, q4, q5, q6)], axis=-1)  # (8, 6), b = 4 sh + 2 wr + el
    sol, in_limits = wrap_to_limits(raw, q_ref, lo, hi)
    valid = full(ok1) & full(ok3) & jnp.all(in_limits, axis=-1) & jnp.all(jnp.isfinite(raw), axis=-1)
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
