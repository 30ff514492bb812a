"""The perceived lift protocol on MuJoCo C: ``mujoco.rollout`` over a thread pool, float64.

Environments are candidate-major: environment ``e`` is candidate ``e // K``
in twin ``e % K`` (K perturbed twins, one ``TwinModel`` each; rollout takes
one model per environment). The run goes phase by phase (approach, close,
carry), each in open-loop segments of at most ``SEGMENT_STEPS`` steps;
the environments whose verdict is already fixed stop: a touch of the table
or a neighbour on the approach, no touch of the object after closing, and
(``lost_time``) a hand that has touched nothing of the object for that long
during the carry (it dropped it: a slip; the object's rise and travel are
where it was then). The contact sensors of the twin (hand subtree against the
world body's geoms / the object) give the touches at every step.

Each rollout call starts the constraint solver cold (rollout returns no
warm start), identically for every environment.
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np
from mujoco import rollout

from edgs_jax.errors import InputError
from edgs_jax.verify.model import hand_joint_angles
from edgs_jax.verify.perceived_model import HAND_SERVOS
from edgs_jax.verify.perceived_protocol import LiftSettings, Ratchet, Schedule, ratchet_updates

_S = mujoco.mjtState
_CONTROL = int(_S.mjSTATE_CTRL | _S.mjSTATE_MOCAP_POS | _S.mjSTATE_MOCAP_QUAT)  # the base pose: not in FULLPHYSICS
_FULL = int(_S.mjSTATE_FULLPHYSICS)
SEGMENT_STEPS = 125  # steps per rollout call (bounds the state trajectories it returns)
LOST_TIME = 0.1  # s without a touch of the object during the carry after which a rollout stops as a slip


def servo_ctrl(twin, h: np.ndarray) -> np.ndarray:
    """Servo controls (..., 6) (rad) for targets h (..., 6) in [0, 1] (the servos' ctrlrange)."""
    lo, hi = twin.model.actuator_ctrlrange[:HAND_SERVOS].T
    return lo + h * (hi - lo)


def segments(ph, updates: np.ndarray, max_steps: int) -> list[tuple[int, int]]:
    """[(start, stop)] steps of the open-loop segments: cut at the phase ends, the ratchet's updates
    and every ``max_steps``."""
    cuts = sorted({0, ph.approach, ph.approach + ph.close, ph.total, *map(int, updates)})
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        out += [(s, min(b, s + max_steps)) for s in range(a, b, max_steps)]
    return out


def initial_state(twin, data: mujoco.MjData, base: np.ndarray, h0: np.ndarray) -> np.ndarray:
    """(nstate,) FULLPHYSICS state at rest: the hand at configuration h0 (6,) with its root at the base, the
    object at the twin's start pose (the base pose itself, base (7,) [pos, quat], is user state: the
    rollout's controls carry it)."""
    m = twin.model
    mujoco.mj_resetData(m, data)
    data.qpos[twin.hand_qpos] = hand_joint_angles(h0[None])[0]
    data.qpos[twin.object_qpos:twin.object_qpos + 7] = twin.pose0
    data.mocap_pos[twin.mocap], data.mocap_quat[twin.mocap] = base[:3], base[3:]
    out = np.zeros(mujoco.mj_stateSize(m, _FULL))
    mujoco.mj_getState(m, data, out, _FULL)
    return out


class TwinRunnerC:
    """Thread pool and, per twin, per-thread MjData for K twins of one scene (equal size signatures);
    lost_time: s (None: every rollout runs to the end; see the module docstring). ``env_steps`` counts the
    physics steps simulated over all runs (the cost, apart from the machine's load)."""

    def __init__(self, twins, nthread: int | None = None, lost_time: float | None = LOST_TIME):
        if not twins:
            raise InputError("TwinRunnerC needs at least one twin model")
        if any(t.sensor_static < 0 or t.sensor_target < 0 for t in twins):
            raise InputError("the MuJoCo C runner needs twins built with sensors=True")
        if lost_time is not None and not lost_time > 0:
            raise InputError(f"lost_time must be positive or None, got {lost_time}")
        self.twins, self.lost_time = tuple(twins), lost_time
        self.nthread = max(1, int(nthread or os.cpu_count() or 1))
        # One set of MjData per twin: a rollout of twin k on an MjData made for twin j != k went wrong
        # (the hand touched the table on the approach in the second twin only; in MuJoCo 3.17 an MjData
        # keeps something of the model it was made for, though the size signatures match).
        self.datas = [[mujoco.MjData(t.model) for _ in range(self.nthread)] for t in twins]
        self.pool = rollout.Rollout(nthread=self.nthread)
        self._variants: dict = {}
        self.env_steps = 0

    def close(self) -> None:
        self.pool.close()

    def _model(self, k: int, mask: np.ndarray, ratchet: Ratchet) -> mujoco.MjModel:
        """Twin k's model with the holding servos on the DOFs of ``mask`` (6,) (cached)."""
        key = (k, mask.tobytes())
        if key not in self._variants:
            m = copy.copy(self.twins[k].model)
            gain, force = ratchet.servo(mask)
            m.actuator_gainprm[:HAND_SERVOS, 0] = gain
            m.actuator_biasprm[:HAND_SERVOS, 1] = -gain
            m.actuator_forcerange[:HAND_SERVOS] = force
            self._variants[key] = m
        return self._variants[key]

    def run(self, sched: Schedule, settings: LiftSettings) -> dict:
        """Per environment (N K,) observations: collided, touching_closed, rise (m), carried (m, horizontal),
        touching_end (bool)."""
        K, n = len(self.twins), len(sched.base)
        t0 = self.twins[0]
        cand, twin_of = np.repeat(np.arange(n), K), np.tile(np.arange(K), n)
        ph, E = sched.phases, n * K
        states = np.stack([initial_state(self.twins[k], self.datas[k][0], sched.base[i], sched.h0[i])
                           for i, k in zip(cand, twin_of)])
        p0 = np.array([self.twins[k].pose0[:3] for k in twin_of])
        target = servo_ctrl(t0, sched.h)  # (N, T, 6): the same ranges in every twin
        s = t0.settings
        ratchet = Ratchet(E, t0.servo_kp, t0.servo_force, s.hold_force_factor, s.hold_stiffness)
        updates = ratchet_updates(ph, s.ratchet_period, s.timestep)
        q_adr = 1 + t0.driver_qpos  # FULLPHYSICS: [time, qpos, ...]
        collided, touching, touching_end = np.zeros(E, bool), np.zeros(E, bool), np.zeros(E, bool)
        rise, carried = np.full(E, np.nan), np.full(E, np.nan)
        untouched = np.zeros(E, int)  # steps since the hand last touched the object (the carry)
        lost_steps = np.inf if self.lost_time is None else max(1, int(round(self.lost_time / s.timestep)))
        alive = np.arange(E)
        for s0, s1 in segments(ph, updates, SEGMENT_STEPS):
            if not len(alive):
                break
            rows = alive
            models = [self._model(k, m, ratchet) for k, m in zip(twin_of[rows], ratchet.mask[rows])]
            ctrl = ratchet.ctrl(rows, target[cand[rows], s0:s1])
            base = np.broadcast_to(sched.base[cand[rows], None], (len(rows), s1 - s0, 7))
            control = np.concatenate([ctrl, sched.root[cand[rows], s0:s1], base], axis=2)
            out = np.empty((len(rows), s1 - s0, states.shape[1]))
            sens = np.empty((len(rows), s1 - s0, t0.model.nsensordata))
            for k in np.unique(twin_of[rows]):  # one call per twin, on that twin's own MjData (see the class)
                sel = np.flatnonzero(twin_of[rows] == k)
                out[sel], sens[sel] = self.pool.rollout([models[j] for j in sel], self.datas[k], states[rows[sel]],
                                                        control[sel], control_spec=_CONTROL)
            states[rows] = out[:, -1]
            self.env_steps += len(rows) * (s1 - s0)
            if s0 >= ph.approach:
                ratchet.observe(rows, out[:, :, q_adr])
            if s1 <= ph.approach:
                collided[rows] |= np.any(sens[:, :, t0.sensor_static] > 0, axis=1)
            if s1 == ph.approach:
                alive = rows[~collided[rows]]
            elif s1 == ph.approach + ph.close:
                t = sens[:, -1, t0.sensor_target] > 0
                touching[rows] = t
                ratchet.update(rows, out[:, -1, q_adr], target[cand[rows], s1 - 1], lock_all=True)
                alive = rows[t]
            elif s1 in updates:
                ratchet.update(rows, out[:, -1, q_adr], target[cand[rows], s1 - 1])
            done = np.full(len(rows), s1 == ph.total)
            if s0 >= ph.approach + ph.close:
                touch = sens[:, :, t0.sensor_target] > 0  # (rows, S)
                last = np.where(touch.any(axis=1), s1 - s0 - 1 - np.argmax(touch[:, ::-1], axis=1), -1)
                untouched[rows] = np.where(last >= 0, s1 - s0 - 1 - last, untouched[rows] + s1 - s0)
                done |= untouched[rows] >= lost_steps
            if done.any():
                end, a = rows[done], 1 + t0.object_qpos
                finite = np.all(np.isfinite(states[end]), axis=1)
                moved = states[end, a:a + 3] - p0[end]
                rise[end] = np.where(finite, moved[:, 2], np.nan)
                carried[end] = np.where(finite, np.linalg.norm(moved[:, :2], axis=1), np.nan)
                touching_end[end] = sens[done, -1, t0.sensor_target] > 0
                alive = np.setdiff1d(alive, end)
        return dict(collided=collided, touching_closed=touching | collided, rise=rise, carried=carried,
                    touching_end=touching_end)
