"""The perceived lift protocol on MJX (JAX), float32: vmap over twins (outer) and candidates (inner).

The K twins' MJX models are stacked leaf by leaf (their arrays differ in
values only: masses, inertias, centres of mass, friction, the parts'
scaled vertices; ``perceived_model``) and the outer ``vmap`` maps over
them; candidates share their twin's model. One ``lax.scan`` runs the whole
timeline per environment; the step carries what MuJoCo C's runner keeps
between segments, with the same rules at the same steps
(``perceived_protocol.Ratchet``, ``ratchet_updates``): the lock mask, floors
and furthest positions of the six DOFs, set into each step's actuator gains,
force limits and controls (the model's actuator fields are per environment).
The hand's base (a mocap body) is placed per environment through its model
offset (MJX moves a mocap body but not its children). The hand's touches
come from the contacts MJX computes in each step (its
contact sensors have no subtree matching): a contact between a hand geom and
the table or a neighbour on the approach, the count with the object at the
end of the closing and at the end. Every environment runs to the end (static
shapes); the verdict is the same function of the same observations as on
MuJoCo C.

The compiled function is cached per runner and batch shape; the first call
pays the compile (minutes on a CPU; MJX is the GPU path).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from edgs_jax.errors import InputError
from edgs_jax.verify.model import hand_joint_angles
from edgs_jax.verify.perceived_c import servo_ctrl
from edgs_jax.verify.perceived_model import HAND_SERVOS
from edgs_jax.verify.perceived_protocol import LOCK_TOLERANCE, LiftSettings, Schedule, ratchet_updates


def _mjx():
    with contextlib.redirect_stdout(io.StringIO()):  # mjx prints "Failed to import warp" to stdout
        from mujoco import mjx
    return mjx


@contextlib.contextmanager
def _config():
    """MJX traces in float32 with NumPy-style rank promotion (its internals rely on it)."""
    with jax.enable_x64(False), jax.numpy_rank_promotion("allow"):
        yield


def _stack(values, path: str):
    """Stack the twins' values of one model field: JAX arrays along a new leading axis; structure
    (dataclasses, tuples) recursively; anything else (NumPy fields, which MJX reads at trace time for
    shapes and addresses, not for the dynamics: the collision geometry is ``_impl.mesh_convex``'s JAX
    arrays) from the first twin."""
    first = values[0]
    if isinstance(first, jax.Array):
        if any(v.shape != first.shape for v in values):
            raise InputError(f"the twins' MJX models differ in the shape of {path}; they must share one scene's "
                             "geometry")
        return jnp.stack(values)
    if dataclasses.is_dataclass(first) and not isinstance(first, type):
        return first.replace(**{f.name: _stack([getattr(v, f.name) for v in values], f"{path}.{f.name}")
                                for f in dataclasses.fields(first)})
    if isinstance(first, (tuple, list)):
        if any(len(v) != len(first) for v in values):
            raise InputError(f"the twins' MJX models differ in the length of {path}")
        return type(first)(_stack([v[i] for v in values], f"{path}[{i}]") for i in range(len(first)))
    return first


def stack_models(models):
    """One MJX model whose JAX array fields carry a leading twin axis (K, ...) (see ``_stack``)."""
    return _stack(list(models), "model")


def _model_axes(stacked, base):
    """in_axes of a stacked model: 0 for the stacked array leaves, None elsewhere."""
    flat_s, treedef = jax.tree_util.tree_flatten(stacked)
    flat_b = jax.tree_util.tree_leaves(base)
    if len(flat_s) != len(flat_b):
        raise InputError("the stacked twin model does not match its first twin's structure")
    axes = [0 if s.ndim == b.ndim + 1 else None for s, b in zip(flat_s, flat_b)]
    return jax.tree_util.tree_unflatten(treedef, axes)


class TwinRunnerMjx:
    """Compiled MJX protocol for K twins of one scene (``perceived_model.TwinModel``s built with sensors=False)."""

    def __init__(self, twins):
        if not twins:
            raise InputError("TwinRunnerMjx needs at least one twin model")
        self.twins = tuple(twins)
        self.mjx = _mjx()
        t0 = twins[0]
        with warnings.catch_warnings(), _config():
            warnings.filterwarnings("ignore", message=r"Mesh .* has a coplanar face", category=UserWarning)
            models = [self.mjx.put_model(t.model) for t in twins]
        self.stacked = stack_models(models)
        self.axes = _model_axes(self.stacked, models[0])
        ngeom = t0.model.ngeom
        self.is_hand = np.isin(np.arange(ngeom), t0.hand_geoms)
        self.is_static = np.isin(np.arange(ngeom), t0.static_geoms)
        self.is_object = np.isin(np.arange(ngeom), t0.object_geoms)
        s = t0.settings
        self.kp, self.force = t0.servo_kp, t0.servo_force
        self.factor, self.stiffness = s.hold_force_factor, s.hold_stiffness
        self._fn = jax.jit(jax.vmap(jax.vmap(self._one, in_axes=(None, 0, 0, 0, 0, None)),
                                    in_axes=(self.axes, 0, None, None, None, None)))

    # -- traced, one environment -------------------------------------------------------------------

    def _one(self, mx, qpos0, base, root, target, flags):
        """(collided, touching_closed, pos_end (3,), touching_end, finite) of one environment: base (7,) the hand
        base's pose, root (T, 3) m the root's targets, target (T, 6) rad the hand servos', flags (T, 5)
        bool: approach, observe, update, lock_all, close_end."""
        mjx, t0 = self.mjx, self.twins[0]
        n_hand = HAND_SERVOS
        # MJX places a mocap body but not its children: the base's own offset carries its pose.
        mx = mx.replace(body_pos=mx.body_pos.at[t0.base].set(base[:3]), body_quat=mx.body_quat.at[t0.base].set(base[3:]))
        f32 = jnp.float32
        kp, force = jnp.asarray(self.kp, f32), jnp.asarray(self.force, f32)
        driver = jnp.asarray(t0.driver_qpos)
        is_hand, is_static, is_object = (jnp.asarray(a) for a in (self.is_hand, self.is_static, self.is_object))
        d = mjx.make_data(mx).replace(qpos=qpos0, mocap_pos=base[None, :3], mocap_quat=base[None, 3:])
        nu = kp.shape[0]
        carry0 = (d, jnp.zeros(nu, bool), jnp.full(nu, -jnp.inf, f32), jnp.full(nu, -jnp.inf, f32),
                  jnp.zeros((), bool), jnp.zeros((), bool), jnp.zeros((), bool))

        def step(carry, xs):
            d, mask, floor, qmax, collided, touch_closed, touch_now = carry
            root_t, target_t, flag = xs
            approach, observe, update, lock_all, close_end = flag[0], flag[1], flag[2], flag[3], flag[4]
            gain = jnp.where(mask, self.stiffness * kp, kp)
            limit = jnp.where(mask[:, None], self.factor * force, force)
            m_t = mx.replace(actuator_gainprm=mx.actuator_gainprm.at[:n_hand, 0].set(gain),
                             actuator_biasprm=mx.actuator_biasprm.at[:n_hand, 1].set(-gain),
                             actuator_forcerange=mx.actuator_forcerange.at[:n_hand].set(limit))
            safe_floor = jnp.where(mask, floor, 0.0)
            motor = jnp.clip(kp * (target_t - safe_floor), force[:, 0], force[:, 1])
            ctrl = jnp.where(mask, safe_floor + motor / (self.stiffness * kp), target_t)
            d = d.replace(ctrl=jnp.concatenate([ctrl, root_t]))
            d = mjx.step(m_t, d)
            con = d._impl.contact
            active = con.dist - con.includemargin < 0
            g1, g2 = con.geom[:, 0], con.geom[:, 1]
            static = active & ((is_hand[g1] & is_static[g2]) | (is_hand[g2] & is_static[g1]))
            grip = active & ((is_hand[g1] & is_object[g2]) | (is_hand[g2] & is_object[g1]))
            touching = jnp.any(grip)
            collided = collided | (approach & jnp.any(static))
            touch_closed = jnp.where(close_end, touching, touch_closed)
            q = d.qpos[driver]
            qmax = jnp.where(observe, jnp.maximum(qmax, q), qmax)
            closing = target_t >= q - LOCK_TOLERANCE
            qmax_u = jnp.where(closing, qmax, q)
            back = q < qmax_u - LOCK_TOLERANCE
            mask_u = closing & (mask | back | lock_all)
            floor_u = jnp.where(mask_u, qmax_u, -jnp.inf)
            mask, floor, qmax = (jnp.where(update, a, b) for a, b in ((mask_u, mask), (floor_u, floor), (qmax_u, qmax)))
            return (d, mask, floor, qmax, collided, touch_closed, touching), None

        (d, _, _, _, collided, touch_closed, touch_end), _ = jax.lax.scan(step, carry0, (root, target, flags))
        pos = d.qpos[t0.object_qpos:t0.object_qpos + 3]
        finite = jnp.all(jnp.isfinite(d.qpos))
        return collided, touch_closed, pos, touch_end, finite

    # -- host side ---------------------------------------------------------------------------------

    def flags(self, ph, timestep: float) -> np.ndarray:
        """(T, 5) bool per step: approach, observe, update, lock_all, close_end (module docstring)."""
        T = ph.total
        t = np.arange(T)
        updates = set(ratchet_updates(ph, self.twins[0].settings.ratchet_period, timestep).tolist())
        after = t + 1
        return np.stack([t < ph.approach, t >= ph.approach, np.isin(after, list(updates)),
                         after == ph.approach + ph.close, t == ph.approach + ph.close - 1], axis=1)

    def run(self, sched: Schedule, settings: LiftSettings) -> dict:
        """The same per-environment (N K,) observations as ``TwinRunnerC.run`` (candidate-major)."""
        del settings
        K, n = len(self.twins), len(sched.base)
        t0 = self.twins[0]
        qpos = np.zeros((K, n, t0.model.nq))
        angles = hand_joint_angles(sched.h0)
        for k, tw in enumerate(self.twins):
            qpos[k][:, tw.hand_qpos] = angles
            qpos[k, :, tw.object_qpos:tw.object_qpos + 7] = tw.pose0
        target = servo_ctrl(t0, sched.h)
        flags = self.flags(sched.phases, t0.settings.timestep)
        with _config():
            out = self._fn(self.stacked, jnp.asarray(qpos, jnp.float32), jnp.asarray(sched.base, jnp.float32),
                           jnp.asarray(sched.root, jnp.float32), jnp.asarray(target, jnp.float32), jnp.asarray(flags))
        collided, touch_closed, touch_end, finite = (np.asarray(out[i]).T.reshape(-1) for i in (0, 1, 3, 4))  # (n K,)
        start = np.tile([tw.pose0[:3] for tw in self.twins], (n, 1))  # (n K, 3) candidate-major
        moved = np.swapaxes(np.asarray(out[2]), 0, 1).reshape(-1, 3) - start
        kept = finite & touch_closed & ~collided
        rise = np.where(kept, moved[:, 2], np.nan)
        carried = np.where(kept, np.linalg.norm(moved[:, :2], axis=1), np.nan)
        return dict(collided=collided.astype(bool), touching_closed=touch_closed.astype(bool) | collided.astype(bool),
                    rise=rise, carried=carried, touching_end=touch_end.astype(bool))
