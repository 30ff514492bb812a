"""Rotations: unit quaternions (w, x, y, z, MuJoCo's order), matrices, rotation vectors.

Every function broadcasts over leading batch axes (``...``) and follows the
dtype of its input. Small-angle branches use the double-``where`` pattern so
values *and* gradients stay finite at the identity.
"""

from __future__ import annotations

import jax.numpy as jnp

# Below this angle (radians) the rotation-vector maps switch to their Taylor series.
_SMALL_ANGLE = 1e-6


def quat_mul(q1: jnp.ndarray, q2: jnp.ndarray) -> jnp.ndarray:
    """Hamilton product ``q1 * q2``; q: (..., 4) wxyz."""
    w1, x1, y1, z1 = jnp.moveaxis(q1, -1, 0)
    w2, x2, y2, z2 = jnp.moveaxis(q2, -1, 0)
    return jnp.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_conj(q: jnp.ndarray) -> jnp.ndarray:
    """Conjugate (the inverse of a unit quaternion); q: (..., 4)."""
    return jnp.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def quat_normalize(q: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion; q: (..., 4), non-zero."""
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def quat_rotate(q: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_to_mat(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrix (..., 3, 3) of unit quaternions q (..., 4)."""
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def mat_to_quat(mat: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion (..., 4), w >= 0, of rotation matrices (..., 3, 3).

    Shepperd's method: the largest of the four candidate divisors is used, so
    the result is accurate for every rotation.
    """
    m = mat
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            jnp.stack([m[..., 2, 1] - m[..., 1, 2], 1 + 2 * m[..., 0, 0] - tr, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            jnp.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - tr, m[..., 1, 2] + m[..., 2, 1]], -1),
            jnp.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 + 2 * m[..., 2, 2] - tr], -1),
        ],
        axis=-2,
    )  # (..., 4 candidates, 4)
    diag = jnp.stack([1 + tr, 1 + 2 * m[..., 0, 0] - tr, 1 + 2 * m[..., 1, 1] - tr, 1 + 2 * m[..., 2, 2] - tr], -1)
    best = jnp.argmax(diag, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q)
    return jnp.where(q[..., :1] < 0, -q, q)


def rotvec_to_quat(r: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion (..., 4) of rotation vectors r (..., 3) (axis * angle, radians)."""
    sq = jnp.sum(r * r, axis=-1)
    small = sq < _SMALL_ANGLE**2
    safe = jnp.sqrt(jnp.where(small, 1.0, sq))
    # sin(a/2)/a and cos(a/2), with their series near zero.
    k = jnp.where(small, 0.5 - sq / 48.0, jnp.sin(0.5 * safe) / safe)
    w = jnp.where(small, 1.0 - sq / 8.0, jnp.cos(0.5 * safe))
    return jnp.concatenate([w[..., None], k[..., None] * r], axis=-1)


def quat_to_rotvec(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation vector (..., 3), angle in [0, pi], of unit quaternions q (..., 4)."""
    q = jnp.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    sq = jnp.sum(v * v, axis=-1)
    small = sq < _SMALL_ANGLE**2
    safe_sq = jnp.where(small, 1.0, sq)
    s = jnp.sqrt(safe_sq)
    angle = 2.0 * jnp.arctan2(s, q[..., 0])
    # angle / sin(angle/2), series 2 + ... near zero (w ~ 1).
    k = jnp.where(small, 2.0 / q[..., 0], angle / s)
    return k[..., None] * v


def rotvec_to_mat(r: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrix (..., 3, 3) of rotation vectors r (..., 3)."""
    return quat_to_mat(rotvec_to_quat(r))


def mat_to_rotvec(mat: jnp.ndarray) -> jnp.ndarray:
    """Rotation vector (..., 3) of rotation matrices (..., 3, 3)."""
    return quat_to_rotvec(mat_to_quat(mat))


def axis_angle_to_quat(axis: jnp.ndarray, angle: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion (..., 4) turning by ``angle`` (...) about unit ``axis`` (..., 3)."""
    half = 0.5 * angle
    return jnp.concatenate([jnp.cos(half)[..., None], jnp.sin(half)[..., None] * axis], axis=-1)


def pose_to_mat(pos: jnp.ndarray, quat: jnp.ndarray) -> jnp.ndarray:
    """Homogeneous transform (..., 4, 4) from position (..., 3) and quaternion (..., 4)."""
    rot = quat_to_mat(quat)
    top = jnp.concatenate([rot, pos[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=pos.dtype), top.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def transform_points(pos: jnp.ndarray, quat: jnp.ndarray, points: jnp.ndarray) -> jnp.ndarray:
    """Points (..., 3) mapped from a frame (pos (..., 3), quat (..., 4)) to its parent."""
    return pos + quat_rotate(quat, points)
