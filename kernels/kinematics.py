"""Forward kinematics of a ``KinematicTree``: body, geom and site frames.

``forward_kinematics(model, qpos)`` is MuJoCo's ``mj_kinematics`` for one
configuration: the same body order (world body 0 included), the same
``xpos`` / ``xquat`` (quaternions normalised, sign as MuJoCo's). Pure JAX,
one configuration per call: ``jax.vmap`` for batches, ``jax.jit`` at the
caller, differentiable in ``qpos`` (and in the model's values). Everything
follows the dtype of ``qpos``. ``forward_kinematics_batch`` computes the
same for a leading batch axis, in cache-sized chunks.

How: the joint motion of every body is turned into a local frame for all
bodies at once, then one ``lax.scan`` step per body (MuJoCo's order,
parents first) composes it with its parent's world frame. The step is
compiled once, so compile time stays flat in the number of bodies; an
unrolled tree compiled 4-10x slower here (XLA duplicates the shared
ancestors into every consumer) and ran no faster once batches are chunked.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edgs_kernels.kinematic_tree import JointType, KinematicTree
from edgs_kernels.rotations import quat_mul, quat_normalize, quat_rotate, quat_to_mat


class Kinematics(NamedTuple):
    """All frames of one configuration, in the world frame (MuJoCo's ``mjData`` names).

    xpos (nbody, 3), xquat (nbody, 4) wxyz, xmat (nbody, 3, 3);
    geom_xpos (ngeom, 3), geom_xmat (ngeom, 3, 3);
    site_xpos (nsite, 3), site_xmat (nsite, 3, 3).
    """

    xpos: jax.Array
    xquat: jax.Array
    xmat: jax.Array
    geom_xpos: jax.Array
    geom_xmat: jax.Array
    site_xpos: jax.Array
    site_xmat: jax.Array


def forward_kinematics(model: KinematicTree, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Body frames of one configuration.

    model: a ``KinematicTree``. qpos: (nq,) joint positions (rad for hinges,
    m for slides; free joints pos (3) + quat (4); ball joints quat (4)).
    Returns ``(xpos (nbody, 3), xquat (nbody, 4))`` in the world frame,
    equal to MuJoCo's ``data.xpos`` / ``data.xquat`` after ``mj_kinematics``.
    For tens of thousands of configurations, ``forward_kinematics_batch``
    (vmap in cache-sized chunks) is several times faster than one big vmap.
    """
    qpos = _check_qpos(model, qpos)
    frames = _body_frames(model, qpos)  # (nbody, 7)
    return frames[:, :3], frames[:, 3:]


def forward_kinematics_batch(model: KinematicTree, qpos: jax.Array, chunk: int = 2048) -> tuple[jax.Array, jax.Array]:
    """``forward_kinematics`` of a batch: qpos (n, nq), a leading batch axis.

    Returns ``(xpos (n, nbody, 3), xquat (n, nbody, 4))``, equal to
    ``jax.vmap(forward_kinematics)``, computed ``chunk`` configurations at
    a time (``lax.map`` with ``batch_size``; chunk is a static int). One
    vmap over 65,536 configurations streams every intermediate through
    memory; chunks of 1-4k stay in cache and ran 3-6x faster here.
    """
    qpos = jnp.asarray(qpos)
    if qpos.ndim != 2:
        raise ValueError(f"qpos must have shape (n, {model.nq}), got {qpos.shape}")
    return jax.lax.map(lambda q: forward_kinematics(model, q), qpos, batch_size=min(chunk, max(qpos.shape[0], 1)))


def _check_qpos(model: KinematicTree, qpos) -> jax.Array:
    qpos = jnp.asarray(qpos)
    if qpos.shape != (model.nq,):
        raise ValueError(f"qpos must have shape ({model.nq},) for {model.mjcf_path}, got {qpos.shape}")
    if not jnp.issubdtype(qpos.dtype, jnp.floating):
        raise TypeError(f"qpos must be a floating-point array, got {qpos.dtype}")
    for b, joints in enumerate(model.body_jntids):
        if len(joints) > 1:
            raise ValueError(f"body {model.body_names[b]!r} has {len(joints)} joints; one joint per body is supported")
    return qpos


def _body_frames(model: KinematicTree, qpos: jax.Array) -> jax.Array:
    """World frames (nbody, 7) = [pos (3), quat (4)] of one configuration qpos (nq,).

    Every body's frame relative to its parent (``_local_frames``) is computed
    for all bodies at once; a scan in MuJoCo's body order (parents first)
    then composes each with its parent's world frame. The scan body is
    compiled once, so compile time does not grow with the number of bodies.
    """
    local = _local_frames(model, qpos)  # (nbody, 7)
    world = jnp.zeros_like(local).at[0, 3].set(1.0)  # body 0 is the world: identity

    def compose(world, body):
        b, parent, frame = body
        pos, quat = _split(jax.lax.dynamic_index_in_dim(world, parent, keepdims=False))
        local_pos, local_quat = _split(frame)
        new_pos = _add(pos, _qrot(quat, local_pos))
        new_quat = _qmul(quat, local_quat)  # unit up to rounding; normalised once below
        return jax.lax.dynamic_update_index_in_dim(world, jnp.stack(new_pos + new_quat), b, 0), None

    bodies = np.arange(1, model.nbody, dtype=np.int32)
    parents = np.asarray(model.body_parentid[1:], dtype=np.int32)
    world, _ = jax.lax.scan(compose, world, (bodies, parents, local[1:]))
    # Normalising once here instead of in every step saves a third of the step's work.
    quat = world[:, 3:]
    return jnp.concatenate([world[:, :3], quat * jax.lax.rsqrt(jnp.sum(quat * quat, axis=1, keepdims=True))], axis=1)


def _local_frames(model: KinematicTree, qpos: jax.Array) -> jax.Array:
    """Each body's frame in its parent's frame, joint motion included: (nbody, 7).

    Hinge (axis a, anchor c, half angle with cos C, sin S): the local
    rotation is ``bq (C, S a) = C bq + S (bq (0, a))`` and the local offset
    ``bp + R(bq) (c - R c) = bp - 2 S C R(bq)(a x c) - 2 S^2 R(bq)(a x (a x c))``
    (rotation about the anchor, as ``mj_kinematics``). Slide: ``bp + d R(bq) a``.
    Ball: ``bq q`` about the anchor. Free: ``qpos`` itself (its body's parent is the world).
    """
    dtype = qpos.dtype
    kind, adr, jnt = _body_joints(model)
    dq = jnp.concatenate([qpos - model.qpos0.astype(dtype), jnp.zeros(1, dtype)])  # dq[nq] = 0: no joint
    bq, bp = model.body_quat.astype(dtype), model.body_pos.astype(dtype)
    has = (jnt >= 0)[:, None]
    axis = jnp.where(has, model.jnt_axis.astype(dtype)[np.maximum(jnt, 0)], 0.0)
    anchor = jnp.where(has, model.jnt_pos.astype(dtype)[np.maximum(jnt, 0)], 0.0)
    bq_axis = quat_mul(bq, jnp.concatenate([jnp.zeros_like(axis[:, :1]), axis], axis=-1))
    u1 = -2.0 * quat_rotate(bq, jnp.cross(axis, anchor))
    u2 = -2.0 * quat_rotate(bq, jnp.cross(axis, jnp.cross(axis, anchor)))
    u3 = quat_rotate(bq, axis)

    half = 0.5 * dq[np.where(kind == JointType.HINGE, adr, model.nq)][:, None]  # (nbody, 1)
    c, s = jnp.cos(half), jnp.sin(half)
    slide = dq[np.where(kind == JointType.SLIDE, adr, model.nq)][:, None]
    local_quat = c * bq + s * bq_axis
    local_pos = bp + (s * c) * u1 + (s * s) * u2 + slide * u3
    frames = jnp.concatenate([local_pos, local_quat], axis=1)  # (nbody, 7)
    for b in np.flatnonzero((kind == JointType.BALL) | (kind == JointType.FREE)):
        frames = frames.at[b].set(_ball_or_free_frame(kind[b], adr[b], qpos, bp[b], bq[b], anchor[b]))
    return frames


def _ball_or_free_frame(kind, adr, qpos, bp, bq, anchor):
    """Local frame (7,) of a body with a free or a ball joint."""
    if kind == JointType.FREE:
        return jnp.concatenate([qpos[adr : adr + 3], quat_normalize(qpos[adr + 3 : adr + 7])])
    q = quat_normalize(qpos[adr : adr + 4])
    offset = quat_rotate(bq, anchor - quat_rotate(q, anchor))
    return jnp.concatenate([bp + offset, quat_mul(bq, q)])


def _body_joints(model: KinematicTree):
    """Static per-body joint kind (-1 none), qpos address (nq: none) and joint id (-1 none), each (nbody,)."""
    kind = np.full(model.nbody, -1)
    adr = np.full(model.nbody, model.nq)
    jnt = np.full(model.nbody, -1)
    for b, joints in enumerate(model.body_jntids):
        for j in joints:
            kind[b], adr[b], jnt[b] = model.jnt_type[j], model.jnt_qposadr[j], j
    return kind, adr, jnt


# Quaternion algebra on component tuples (w, x, y, z) / (x, y, z) of
# scalars, for the scan step: the same formulas as ``rotations.quat_mul`` /
# ``quat_rotate``; under vmap every component is one
# contiguous (batch,) vector.
def _split(frame):
    return tuple(frame[k] for k in range(3)), tuple(frame[k] for k in range(3, 7))


def _add(a, b):
    return tuple(x + y for x, y in zip(a, b))


def _scale(v, s):
    return tuple(x * s for x in v)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _qmul(p, q):
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def _qrot(q, v):
    """v rotated by unit q: v + w t + u x t with t = 2 u x v."""
    u = q[1:]
    t = _scale(_cross(u, v), 2.0)
    return _add(_add(v, _scale(t, q[0])), _cross(u, t))


def geom_frames(model: KinematicTree, xpos: jax.Array, xquat: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World frames of the geoms: ``(geom_xpos (ngeom, 3), geom_xmat (ngeom, 3, 3))``.

    xpos (nbody, 3), xquat (nbody, 4): the output of ``forward_kinematics``.
    """
    return _attached_frames(model.geom_bodyid, model.geom_pos, model.geom_quat, xpos, xquat)


def site_frames(model: KinematicTree, xpos: jax.Array, xquat: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World frames of the sites: ``(site_xpos (nsite, 3), site_xmat (nsite, 3, 3))``.

    xpos (nbody, 3), xquat (nbody, 4): the output of ``forward_kinematics``.
    """
    return _attached_frames(model.site_bodyid, model.site_pos, model.site_quat, xpos, xquat)


def _attached_frames(bodyid, local_pos, local_quat, xpos, xquat):
    dtype = xpos.dtype
    if not bodyid:
        return jnp.zeros((0, 3), dtype), jnp.zeros((0, 3, 3), dtype)
    idx = np.asarray(bodyid)
    parent_pos, parent_quat = xpos[idx], xquat[idx]
    world_pos = parent_pos + quat_rotate(parent_quat, local_pos.astype(dtype))
    world_quat = quat_mul(parent_quat, local_quat.astype(dtype))
    return world_pos, quat_to_mat(world_quat)


def frames(model: KinematicTree, qpos: jax.Array) -> Kinematics:
    """Every frame of one configuration: bodies, geoms and sites (see ``Kinematics``).

    qpos: (nq,). Same conventions as ``forward_kinematics``.
    """
    xpos, xquat = forward_kinematics(model, qpos)
    geom_xpos, geom_xmat = geom_frames(model, xpos, xquat)
    site_xpos, site_xmat = site_frames(model, xpos, xquat)
    return Kinematics(xpos, xquat, quat_to_mat(xquat), geom_xpos, geom_xmat, site_xpos, site_xmat)


def site_positions(model: KinematicTree, qpos: jax.Array, names: tuple[str, ...]) -> jax.Array:
    """World positions (len(names), 3) of the named sites for one configuration qpos (nq,)."""
    xpos, xquat = forward_kinematics(model, qpos)
    ids = np.asarray([model.site_id(n) for n in names])
    bodies = np.asarray([model.site_bodyid[i] for i in ids])
    return xpos[bodies] + quat_rotate(xquat[bodies], model.site_pos[ids].astype(xpos.dtype))
