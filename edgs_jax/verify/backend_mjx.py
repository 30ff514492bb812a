"""The protocol on MJX (JAX), float32, every environment batched with ``vmap``.

Environments: candidate-major, ``len(directions)`` per candidate; every
environment runs the closing itself (the pull is switched on at
``close_steps``), so one compiled segment function (``check_every`` steps,
batch ``N * k``) serves the whole run: ``close_steps / check_every`` closing
segments, then ``n_checks`` hold segments, each followed by a pose check.
(MuJoCo C closes once per candidate and branches; the physics is the same.)

The compiled functions are cached per verification model and batch size
(``jax.jit`` keys on the shapes); the first call pays the compile
(``MjxRunner.compile`` does it ahead of time). Penetration runs
kinematics + collision in MJX on the same model (its float32 convex
collision depth is within ~1e-5 m of MuJoCo C's, so a candidate right at
the 1 cm threshold can flip). Reported maxima stop at the first check that
breaks a threshold, as on MuJoCo C, although MJX keeps simulating it.

Contact budget: MJX allocates every possible contact of every geom pair
(56 for the hand against a one-part object) and solves for all of them;
the model's numeric ``max_contact_points`` (``mjx_max_contacts``, 24)
keeps the deepest ones, about 3x faster. MuJoCo C keeps all (at most ~11
active in our grasps).

MJX features used, all supported by mujoco-mjx 3.17: a mocap root body
(MJX places the mocap body but not its children, so each environment's
model also carries the pose as the root body's offset: ``body_pos`` /
``body_quat`` are per-environment, the rest of the model is shared),
equality ``joint`` constraints (the finger couplings), position actuators,
implicitfast, elliptic cones with condim 4, geom priority, mesh geoms
(convex, <= 64 hull vertices) against capsules and boxes. Not in MJX:
noslip iterations (the protocol uses 0 on both backends).
"""

from __future__ import annotations

import contextlib
import functools
import io
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from edgs_jax.errors import InputError
from edgs_jax.verify.model import VerifyModel
from edgs_jax.verify.protocol import ProtocolSettings, h_at_step, keep_running, pose_change


def _import_mjx():
    with contextlib.redirect_stdout(io.StringIO()):  # mjx prints "Failed to import warp" to stdout
        from mujoco import mjx
    return mjx


def _put_model(vm: VerifyModel):
    mjx = _import_mjx()
    with warnings.catch_warnings():
        # MJX notes coplanar faces with > 20 vertices (cylinder caps) as a possible slowdown; reviewed.
        warnings.filterwarnings("ignore", message=r"Mesh .* has a coplanar face", category=UserWarning)
        with jax.enable_x64(False):
            return mjx.put_model(vm.model)


class MjxRunner:
    """Compiled MJX functions for one verification model (float32)."""

    def __init__(self, vm: VerifyModel):
        if vm.settings.noslip_iterations:
            raise InputError("MJX has no noslip solver: use ProtocolSettings(noslip_iterations=0) with backend 'mjx'")
        self.vm = vm
        self.mjx = _import_mjx()
        self.mx = _put_model(vm)
        self._root = int(vm.model.body_mocapid.tolist().index(0))  # the hand's root (the one mocap body)
        self._init = jax.jit(jax.vmap(self._make_data))
        self._segment = jax.jit(jax.vmap(self._segment_one))
        self._depth = jax.jit(jax.vmap(self._depth_one))

    # -- traced, one environment each ---------------------------------------------------------

    def _model(self, mocap_pos, mocap_quat):
        """The model with the hand's root body placed at the pose (MJX moves only the mocap body
        itself to ``mocap_pos``, not its children, so the root's own offset carries the pose)."""
        mx = self.mx
        return mx.replace(body_pos=mx.body_pos.at[self._root].set(mocap_pos),
                          body_quat=mx.body_quat.at[self._root].set(mocap_quat))

    def _make_data(self, qpos, mocap_pos, mocap_quat):
        d = self.mjx.make_data(self.mx)
        return d.replace(qpos=qpos, mocap_pos=mocap_pos[None], mocap_quat=mocap_quat[None])

    def _segment_one(self, d, ctrl, force):
        """Steps d through ctrl (S, nu) with a world force (3,) on the object; returns (d, pos (3,), quat (4,))."""
        mx = self._model(d.mocap_pos[0], d.mocap_quat[0])
        xfrc = jnp.zeros_like(d.xfrc_applied).at[self.vm.object_body, :3].set(force)
        d = d.replace(xfrc_applied=xfrc)

        def step(d, u):
            return self.mjx.step(mx, d.replace(ctrl=u)), None

        d, _ = jax.lax.scan(step, d, ctrl)
        a = self.vm.object_qpos_adr
        return d, d.qpos[a:a + 3], d.qpos[a + 3:a + 7]

    def _depth_one(self, qpos, mocap_pos, mocap_quat):
        mx = self._model(mocap_pos, mocap_quat)
        d = self._make_data(qpos, mocap_pos, mocap_quat)
        d = self.mjx.kinematics(mx, d)
        d = self.mjx.collision(mx, d)
        dist = d._impl.contact.dist  # every candidate pair here is hand-object
        return jnp.maximum(0.0, -jnp.min(dist))

    # -- host side ----------------------------------------------------------------------------

    def compile(self, n_candidates: int, n_directions: int = 6) -> None:
        """Compiles (or loads from the persistent cache) every function a batch of this size runs.

        Ahead-of-time: nothing is simulated; the next ``run`` of that size
        loads the programs from JAX's compilation cache (when enabled).
        """
        f32, nq, nu, nb = jnp.float32, self.vm.model.nq, self.vm.model.nu, n_candidates * n_directions
        spec = lambda *shape: jax.ShapeDtypeStruct(shape, f32)  # noqa: E731
        with _mjx_config():
            self._depth.lower(spec(n_candidates, nq), spec(n_candidates, 3), spec(n_candidates, 4)).compile()
            init = self._init.lower(spec(nb, nq), spec(nb, 3), spec(nb, 4))
            init.compile()
            d = jax.eval_shape(self._init, spec(nb, nq), spec(nb, 3), spec(nb, 4))
            seg = self.vm.settings.check_every
            self._segment.lower(d, spec(nb, seg, nu), spec(nb, 3)).compile()

    def penetration(self, qpos: np.ndarray, mocap_pos: np.ndarray, mocap_quat: np.ndarray) -> np.ndarray:
        """(N,) deepest hand-object penetration (m) at the given configurations, MJX collision."""
        with _mjx_config():
            return np.asarray(self._depth(*_f32(qpos, mocap_pos, mocap_quat)), dtype=np.float64)

    def run(self, qpos0, mocap_pos, mocap_quat, schedule, settings: ProtocolSettings, force_world, stop="direction"):
        """(translation (N, k), rotation (N, k)) maxima over the checks, for k pull forces (k, 3) N."""
        n, k = len(qpos0), len(force_world)
        seg = settings.check_every
        n_close = settings.close_steps // seg
        h = h_at_step(schedule, np.arange(settings.close_steps), settings)  # (N, S, 6)
        lo, hi = self.vm.model.actuator_ctrlrange.T
        ctrl = np.repeat(lo + h * (hi - lo), k, axis=0)  # (N k, S, nu)
        force = np.tile(np.asarray(force_world, float), (n, 1))  # (N k, 3)
        rep = lambda x: np.repeat(x, k, axis=0)  # noqa: E731
        with _mjx_config():
            d = self._init(*_f32(rep(qpos0), rep(mocap_pos), rep(mocap_quat)))
            zero = jnp.zeros((n * k, 3), jnp.float32)
            for i in range(n_close):
                d, _, _ = self._segment(d, jnp.asarray(ctrl[:, i * seg:(i + 1) * seg], jnp.float32), zero)
            hold = jnp.asarray(ctrl[:, -seg:], jnp.float32)
            hold = jnp.broadcast_to(hold[:, -1:], hold.shape)
            f = jnp.asarray(force, jnp.float32)
            trans, rot = np.zeros(n * k), np.zeros(n * k)
            alive = np.ones(n * k, bool)  # as on MuJoCo C, maxima stop at the first check that breaks a threshold
            for _ in range(settings.n_checks):
                d, pos, quat = self._segment(d, hold, f)
                t, r = pose_change(pos, quat)
                trans[alive], rot[alive] = np.fmax(trans, t)[alive], np.fmax(rot, r)[alive]
                trans[alive & ~np.isfinite(t)] = np.nan
                ok = np.isfinite(t) & (t < settings.max_translation) & (r < settings.max_rotation)
                running = np.flatnonzero(alive)
                alive[running[~keep_running(running, ok[running], k, stop)]] = False
        return trans.reshape(n, k), rot.reshape(n, k)


def _f32(*arrays):
    return tuple(jnp.asarray(np.asarray(a), jnp.float32) for a in arrays)


@contextlib.contextmanager
def _mjx_config():
    """MJX traces in float32 with NumPy-style rank promotion (its internals rely on it)."""
    with jax.enable_x64(False), jax.numpy_rank_promotion("allow"):
        yield


@functools.lru_cache(maxsize=8)
def mjx_runner(vm: VerifyModel) -> MjxRunner:
    """The cached ``MjxRunner`` of a verification model."""
    return MjxRunner(vm)
