"""The hand's actuator space: normalised commands h, joint angles, native commands.

h (nu,) in [0, 1], one value per position actuator in the model's actuator
order; for the Inspire hand (little, ring, middle, index, thumb_bend,
thumb_rotation), 0 open, 1 closed (thumb_rotation 1 = swung in across the
palm). The actuator command is ``ctrl = lo + h * (hi - lo)`` with
``(lo, hi)`` the actuator's ctrlrange (the driver joint's range).

Native Inspire command (ANGLE_SET / ANGLE_ACT registers, 0..1000, 1000 =
open): ``raw = round(1000 * (1 - h))``, inverse ``h = 1 - raw / 1000``.
The hand's own calibration between raw units and joint angles is not
published; this linear map is the convention its public drivers use.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from edgs_kernels.kinematic_tree import KinematicTree

NATIVE_OPEN = 1000  # native command of a fully open DOF (h = 0)


def hand_ctrl(hand: KinematicTree, h: jax.Array) -> jax.Array:
    """Actuator commands (nu,) (rad) of normalised commands h (nu,), clipped to [0, 1]."""
    h = _check_h(hand, h)
    lo, hi = hand.actuator_ctrlrange.astype(h.dtype).T
    return lo + jnp.clip(h, 0.0, 1.0) * (hi - lo)


def hand_qpos(hand: KinematicTree, h: jax.Array) -> jax.Array:
    """Joint angles (nq,) at which the hand settles for normalised commands h (nu,).

    Driver joints take their actuator's command, coupled joints follow by
    the model's equality constraints (``coupling_coef``); joints without an
    actuator stay at ``qpos0``. h is clipped to [0, 1] as MuJoCo clamps ctrl
    to ctrlrange. Differentiable in h inside (0, 1).
    """
    ctrl = hand_ctrl(hand, h)
    joints = np.array([j for j, a in enumerate(hand.coupling_actuator) if a >= 0], dtype=np.int64)
    qpos = hand.qpos0.astype(ctrl.dtype)
    if joints.size == 0:
        return qpos
    actuators = np.array([hand.coupling_actuator[j] for j in joints], dtype=np.int64)
    adr = np.array([hand.jnt_qposadr[j] for j in joints], dtype=np.int64)
    coef = hand.coupling_coef.astype(ctrl.dtype)[joints]  # (k, 2)
    return qpos.at[adr].set(coef[:, 0] + coef[:, 1] * ctrl[actuators])


def hand_h_from_qpos(hand: KinematicTree, qpos: jax.Array) -> jax.Array:
    """Normalised commands h (nu,) that put the driver joints at qpos (nq,) (not clipped).

    The inverse of ``hand_qpos`` on the driver joints; coupled joints are
    ignored.
    """
    qpos = jnp.asarray(qpos)
    if qpos.shape != (hand.nq,):
        raise ValueError(f"qpos must have shape ({hand.nq},), got {qpos.shape}")
    adr = np.array([hand.jnt_qposadr[j] for j in hand.actuator_jntid], dtype=np.int64)
    lo, hi = hand.actuator_ctrlrange.astype(qpos.dtype).T
    return (qpos[adr] - lo) / (hi - lo)


def hand_native_command(h: jax.Array) -> jax.Array:
    """Native Inspire commands (int32, 0..1000, 1000 open) of normalised h (clipped to [0, 1]); any shape."""
    h = jnp.clip(jnp.asarray(h), 0.0, 1.0)
    return jnp.round(NATIVE_OPEN * (1.0 - h)).astype(jnp.int32)


def hand_h_from_native(raw: jax.Array, dtype=None) -> jax.Array:
    """Normalised h of native Inspire commands raw (0..1000, any shape); ``h = 1 - raw / 1000``.

    dtype: the float dtype of the result (default: JAX's default float).
    """
    raw = jnp.asarray(raw)
    dtype = dtype or jnp.result_type(float)
    return 1.0 - raw.astype(dtype) / NATIVE_OPEN


def _check_h(hand: KinematicTree, h: jax.Array) -> jax.Array:
    h = jnp.asarray(h)
    if h.shape != (hand.nu,):
        raise ValueError(f"h must have shape ({hand.nu},) (one value per actuator {hand.actuator_names}), got {h.shape}")
    if not jnp.issubdtype(h.dtype, jnp.floating):
        raise TypeError(f"h must be a floating-point array, got {h.dtype}")
    return h
