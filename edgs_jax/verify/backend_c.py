"""The protocol on MuJoCo C: ``mujoco.rollout`` over a thread pool, float64.

Stage 1 (closing) runs once per candidate; its final state seeds the six
pull directions (stage 2), which equals resetting the scene and closing
again for each direction (the closing has no external force and the
physics is deterministic). Stage 2 runs in segments of ``check_every``
steps; after each segment the object pose is checked and environments that
already broke a threshold stop there (their verdict cannot change), as
DexGraspBench stops early; with ``stop="candidate"`` so do the other
directions of their candidate (``protocol.keep_running``). Candidates are
processed in chunks so that the state trajectories rollout returns stay
small.

Every rollout call restarts the constraint solver cold (rollout returns no
warm-start), identically for every candidate.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
from mujoco import rollout

from edgs_jax.verify.model import VerifyModel
from edgs_jax.verify.protocol import ProtocolSettings, h_at_step, keep_running, pose_change

_S = mujoco.mjtState
_STAGE1_SPEC = int(_S.mjSTATE_CTRL | _S.mjSTATE_MOCAP_POS | _S.mjSTATE_MOCAP_QUAT)
_STAGE2_SPEC = _STAGE1_SPEC | int(_S.mjSTATE_XFRC_APPLIED)
_FULL = int(_S.mjSTATE_FULLPHYSICS)
CHUNK = 256  # candidates per rollout batch (bounds the returned state trajectories)


class CRunner:
    """Thread pool and per-thread MjData for one verification model."""

    def __init__(self, vm: VerifyModel, nthread: int | None = None):
        self.vm = vm
        self.nthread = max(1, int(nthread or os.cpu_count() or 1))
        self.datas = [mujoco.MjData(vm.model) for _ in range(self.nthread)]
        self.pool = rollout.Rollout(nthread=self.nthread)
        m = vm.model
        self.nstate = mujoco.mj_stateSize(m, _FULL)
        # Offsets inside a FULLPHYSICS state: [time, qpos, qvel, act, ...].
        self.qpos_off = 1
        self.nbody = m.nbody
        self.steps = 0  # physics steps run so far (environments x steps, every rollout call)

    def close(self) -> None:
        self.pool.close()

    def initial_states(self, qpos: np.ndarray) -> np.ndarray:
        """(N, nstate) FULLPHYSICS states at rest with the given qpos (N, nq)."""
        m, d = self.vm.model, self.datas[0]
        out = np.zeros((len(qpos), self.nstate))
        for i, q in enumerate(qpos):
            mujoco.mj_resetData(m, d)
            d.qpos[:] = q
            mujoco.mj_getState(m, d, out[i], _FULL)
        return out

    def _object_pose(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Object position (..., 3) and quaternion (..., 4) from FULLPHYSICS states (..., nstate)."""
        a = self.qpos_off + self.vm.object_qpos_adr
        return states[..., a:a + 3], states[..., a + 3:a + 7]

    def run(self, qpos0: np.ndarray, mocap_pos: np.ndarray, mocap_quat: np.ndarray, schedule,
            settings: ProtocolSettings, force_world: np.ndarray, stop: str = "direction"):
        """(translation (N, k), rotation (N, k)) maxima over the checks, for k pull forces (k, 3) N;
        ``stop`` as ``protocol.STOPS``."""
        n = len(qpos0)
        trans, rot = np.zeros((n, len(force_world))), np.zeros((n, len(force_world)))
        for lo in range(0, n, CHUNK):
            sl = slice(lo, min(n, lo + CHUNK))
            sched = tuple(s[sl] for s in schedule)
            trans[sl], rot[sl] = self._run_chunk(qpos0[sl], mocap_pos[sl], mocap_quat[sl], sched, settings,
                                                 force_world, stop)
        return trans, rot

    def _rollout(self, states, control, spec, nstep):
        out, _ = self.pool.rollout(self.vm.model, self.datas, states, control, control_spec=spec, nstep=nstep)
        self.steps += len(states) * nstep
        return out

    def _run_chunk(self, qpos0, mocap_pos, mocap_quat, schedule, settings, force_world, stop):
        vm = self.vm
        n, k = len(qpos0), len(force_world)
        ctrl = self._ctrl(h_at_step(schedule, np.arange(settings.close_steps), settings))  # (n, S, nu)
        mocap = np.concatenate([mocap_pos, mocap_quat], axis=1)  # (n, 7)
        control = np.concatenate([ctrl, np.broadcast_to(mocap[:, None], (n, ctrl.shape[1], 7))], axis=2)
        states = self._rollout(self.initial_states(qpos0), control, _STAGE1_SPEC, settings.close_steps)[:, -1]
        # Stage 2: k environments per candidate, candidate-major.
        states = np.repeat(states, k, axis=0)
        xfrc = np.zeros((n * k, self.nbody, 6))
        xfrc[:, vm.object_body, :3] = np.tile(force_world, (n, 1))
        # Control vectors follow mjtState's bit order: ctrl, xfrc_applied, mocap_pos, mocap_quat.
        control2 = np.concatenate([np.repeat(ctrl[:, -1], k, axis=0), xfrc.reshape(n * k, -1),
                                   np.repeat(mocap, k, axis=0)], axis=1)
        trans, rot = np.zeros(n * k), np.zeros(n * k)
        alive = np.arange(n * k)
        for _ in range(settings.n_checks):
            seg = self._rollout(states[alive], control2[alive, None], _STAGE2_SPEC, settings.check_every)
            states[alive] = seg[:, -1]
            pos, quat = self._object_pose(seg[:, -1])
            t, r = pose_change(pos, quat)
            trans[alive], rot[alive] = np.maximum(trans[alive], t), np.maximum(rot[alive], r)
            ok = np.isfinite(t) & (t < settings.max_translation) & (r < settings.max_rotation)
            trans[alive[~np.isfinite(t)]] = np.nan
            alive = alive[keep_running(alive, ok, k, stop)]
            if not len(alive):
                break
        return trans.reshape(n, k), rot.reshape(n, k)

    def _ctrl(self, h: np.ndarray) -> np.ndarray:
        lo, hi = self.vm.model.actuator_ctrlrange.T
        return lo + h * (hi - lo)

