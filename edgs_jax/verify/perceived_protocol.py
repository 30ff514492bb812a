"""The perceived twin's lift protocol: the execution's timeline as precomputed per-step inputs, and its verdict.

For each 12-D action ``[p, rotvec, h]`` (world; the hand root's pose and
grasp configuration) the floating hand (``perceived_model``) follows what the
protocol's execution (``sim.execute.execute_on_robot``) does after the arm reached
the pre-grasp:

1. settle ``settle_time`` s: the hand at the pre-grasp (``pregrasp_distance``
   m back along minus the palm normal, ``dgr.pregrasp_actions``), pre-shaped
   (``shift_bend(h, -PREGRASP_MARGIN)``: the bending DOFs that much more
   open, the thumb rotation as in h); the object settles on the table;
2. approach ``approach_time`` s to the grasp pose on a straight line with
   the cosine time scaling of the execution's legs, then ``arm_settle`` s at
   rest there (``SimRobot.settle_time``);
3. close ``close_time`` s: the servo targets move to h at ``HAND_MAX_RATE``
   (h per s), at half time to h + ``SQUEEZE`` on the bending DOFs (clipped);
4. the carry, the arm's own joint paths after the closing (``sim.execute.carry_paths``:
   ``lift`` m straight up in ``lift_time`` s, then ``transfer`` m to the place pose the
   execution chooses, ``CARRY_RISE`` higher, timed as its transfer), each followed by
   ``arm_settle`` s; the flange's positions by forward kinematics (the hand keeps the
   candidate's orientation: the twin's root only translates). Every carry is padded at
   the place pose to the longest the execution can take (a transfer leg of
   ``MAX_PLACE_STEP`` rad at ``MAX_JOINT_SPEED``), so a candidate's timeline does not
   depend on the others in its batch (a shorter carry holds up to 0.4 s longer);
5. hold ``hold`` s.

The verdict is the execution's (``sim.world.judged_execution``): "collision" where the
hand touches the table or a neighbour during stages 1-2 (the arm following its
trajectory), "missed" where it does not touch the object at the end of stage 3, "slip"
where the object did not rise by ``min_lift_fraction`` of the lift, travel
``min_carry_fraction`` of the transfer horizontally, or the hand no longer touches it at
the end, "unreachable" where the arm has no IK solution for the grasp, the lifted or the
place pose (not simulated), else success. The hand root's path
(its servo targets in the frame of its base, the pre-grasp pose) and the
hand's servo targets for every step are computed here once per candidate,
so a whole run is an open-loop rollout.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from edgs_jax.errors import InputError
from edgs_jax.planner.config import PlannerConfig
from edgs_jax.protocol import (HOLD_TIME, LIFT_FRACTION, LIFT_HEIGHT, PREGRASP_MARGIN, SQUEEZE, TRANSFER_DISTANCE,
                               TRANSFER_FRACTION, shift_bend)
from edgs_jax.sim.execute import APPROACH_TIME
from edgs_jax.sim.robot import HAND_MAX_RATE
from edgs_jax.verify.model import check_actions

__all__ = ["CAUSE_NAMES", "TRANSFER_DISTANCE", "LiftCause", "LiftSettings", "Phases", "Ratchet", "Schedule",
           "carry_offsets", "phases", "ratchet_updates", "schedule", "verdict"]


class LiftCause(enum.IntEnum):
    """Why a twin rollout failed (``NONE``: it held)."""

    NONE = 0
    COLLISION = 1  # the hand touched the table or a neighbour on the approach
    MISSED = 2  # the closed hand does not touch the object
    SLIP = 3  # the object did not rise with the hand or was lost
    UNSTABLE = 4  # the simulation produced a non-finite state
    UNREACHABLE = 5  # no IK solution for the grasp, the lifted or the place pose (not simulated)
    NOT_RUN = 6  # not simulated: an earlier candidate passed (``TwinConfig.chunk``)


CAUSE_NAMES = {LiftCause.NONE: "", LiftCause.COLLISION: "collision", LiftCause.MISSED: "missed",
               LiftCause.SLIP: "slip", LiftCause.UNSTABLE: "unstable",
               LiftCause.UNREACHABLE: "ik", LiftCause.NOT_RUN: "not run"}


@dataclass(frozen=True)
class LiftSettings:
    """The timeline of the perceived lift protocol (module docstring); seconds and metres."""

    pregrasp_distance: float = PlannerConfig().pregrasp_distance
    pregrasp_margin: float = PREGRASP_MARGIN
    squeeze: float = SQUEEZE
    hand_rate: float = HAND_MAX_RATE
    settle_time: float = 0.1
    approach_time: float = APPROACH_TIME
    arm_settle: float = 0.1
    close_time: float = 1.0
    lift: float = LIFT_HEIGHT
    lift_time: float = 1.0
    transfer: float = TRANSFER_DISTANCE
    hold: float = HOLD_TIME
    min_lift_fraction: float = LIFT_FRACTION
    min_carry_fraction: float = TRANSFER_FRACTION

    def __post_init__(self):
        for name in ("approach_time", "close_time", "lift_time", "hand_rate"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise InputError(f"LiftSettings.{name} must be positive, got {getattr(self, name)}")
        for name in ("pregrasp_distance", "settle_time", "arm_settle", "lift", "transfer", "hold"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise InputError(f"LiftSettings.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("min_lift_fraction", "min_carry_fraction"):
            if not 0 < getattr(self, name) <= 1:
                raise InputError(f"LiftSettings.{name} must lie in (0, 1], got {getattr(self, name)}")


@dataclass(frozen=True)
class Phases:
    """Step counts of the protocol's phases at a time step: approach (stages 1-2), close (3), carry
    (4-6: lift, transfer, hold), and the step the lift (and transfer) end."""

    approach: int
    close: int
    carry: int
    lifted: int

    @property
    def total(self) -> int:
        return self.approach + self.close + self.carry


def phases(settings: LiftSettings, timestep: float, moved: int) -> Phases:
    """The protocol's step counts at ``timestep`` s; moved: steps of the carry (stage 4)."""
    n = lambda t: int(round(t / timestep))  # noqa: E731
    s = settings
    approach = n(s.settle_time) + n(s.approach_time) + n(s.arm_settle)
    return Phases(approach=approach, close=n(s.close_time), carry=moved + n(s.hold), lifted=moved)


def _cosine(steps: int) -> np.ndarray:
    """(steps,) the cosine time scaling s(t) in (0, 1] at the end of each step."""
    u = np.arange(1, steps + 1) / steps
    return 0.5 - 0.5 * np.cos(np.pi * u)


def carry_offsets(q_grasp: np.ndarray, T_world_base, settings: LiftSettings,
                  timestep: float) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (N, C, 3) m, ok (N,) bool): the flange's displacement (world) from its grasp pose at the end
    of each step of the carry (stage 4) for the arm at grasp joints q_grasp (N, 6): ``sim.execute.carry_paths``
    at ``timestep``, each leg followed by ``arm_settle`` s at rest, padded at the end to the longest carry the
    execution can take (the module docstring). ok False where the lifted or the place pose has no IK solution
    (its offsets zero)."""
    from edgs_jax.drivers.ur import ur5_fk_frames
    from edgs_jax.errors import UnreachableError
    from edgs_jax.sim.execute import MAX_JOINT_SPEED, MAX_PLACE_STEP, TRANSFER_TIME, carry_paths

    s, T = settings, np.asarray(T_world_base, float)
    rest = int(round(s.arm_settle / timestep))
    longest = max(TRANSFER_TIME, 0.5 * np.pi * MAX_PLACE_STEP / MAX_JOINT_SPEED) if s.transfer > 0 else 0.0
    bound = int(round(s.lift_time / timestep)) + rest + (int(round(longest / timestep)) + 1 + rest if longest else 0)
    paths, ok = [], np.ones(len(q_grasp), bool)
    for i, q in enumerate(np.asarray(q_grasp, float)):
        try:
            legs = [leg for leg in carry_paths(T, q, s.lift, s.lift_time, s.transfer, timestep) if leg is not None]
        except UnreachableError:
            ok[i] = False
            paths.append(np.zeros((1, 3)))
            continue
        q_steps = np.concatenate([np.concatenate([leg[1:], np.repeat(leg[-1:], rest, axis=0)]) for leg in legs])
        p = (T @ ur5_fk_frames(q_steps)[:, -1])[:, :3, 3]  # (C, 3) world flange positions
        paths.append(p - (T @ ur5_fk_frames(q)[-1])[:3, 3])
    steps = max([bound] + [len(p) for p in paths])
    return np.stack([np.concatenate([p, np.repeat(p[-1:], steps - len(p), axis=0)]) for p in paths]), ok


def _ramp(start: np.ndarray, goal: np.ndarray, steps: int, rate: float, dt: float) -> np.ndarray:
    """(N, steps, 6) targets moving from start (N, 6) toward goal (N, 6) at ``rate`` per s, then held."""
    t = dt * np.arange(1, steps + 1)[None, :, None]
    gap = (goal - start)[:, None, :]
    return start[:, None, :] + np.sign(gap) * np.minimum(np.abs(gap), rate * t)


@dataclass(frozen=True, eq=False)
class Schedule:
    """Per-step inputs of N candidates, T = ``phases.total`` steps: root (N, T, 3) m, the hand root's
    position in the frame of its base; h (N, T, 6) servo targets; base (N, 7) [pos, quat wxyz] the base
    (the pre-grasp pose, fixed); h0 (N, 6) the start configuration (the pre-shape)."""

    root: np.ndarray
    h: np.ndarray
    base: np.ndarray
    h0: np.ndarray
    phases: Phases


def schedule(actions, carry: np.ndarray, settings: LiftSettings, timestep: float) -> Schedule:
    """The protocol's inputs for actions (N, 12) world and their carries (N, C, 3) m (``carry_offsets``; see the
    module docstring)."""
    A = check_actions(actions)
    carry = np.asarray(carry, float)
    if carry.ndim != 3 or carry.shape[0] != len(A) or carry.shape[2] != 3 or not np.all(np.isfinite(carry)):
        raise InputError(f"carry must be finite (N = {len(A)}, C, 3) offsets, got shape {carry.shape}")
    s, ph = settings, phases(settings, timestep, carry.shape[1])
    R = Rotation.from_rotvec(A[:, 3:6])
    quat = R.as_quat(scalar_first=True)  # (N, 4)
    palm = R.as_matrix()[:, :, 0]  # (N, 3) palm normal
    grasp = A[:, :3]
    pre = grasp - s.pregrasp_distance * palm
    steps = lambda t: int(round(t / timestep))  # noqa: E731
    legs = [np.repeat(pre[:, None], steps(s.settle_time), axis=1),
            pre[:, None] + _cosine(steps(s.approach_time))[None, :, None] * (grasp - pre)[:, None],
            np.repeat(grasp[:, None], steps(s.arm_settle) + ph.close, axis=1),
            grasp[:, None] + carry,
            np.repeat((grasp + carry[:, -1])[:, None], steps(s.hold), axis=1)]
    pos = np.concatenate(legs, axis=1)  # (N, T, 3) world
    root = np.einsum("nji,ntj->nti", R.as_matrix(), pos - pre[:, None])  # in the base frame
    h = A[:, 6:]
    h_pre, h_sq = shift_bend(h, -s.pregrasp_margin), shift_bend(h, s.squeeze)
    first = ph.close // 2
    to_h = _ramp(h_pre, h, first, s.hand_rate, timestep)
    to_sq = _ramp(h, h_sq, ph.close - first, s.hand_rate, timestep)
    targets = np.concatenate([np.repeat(h_pre[:, None], ph.approach, axis=1), to_h, to_sq,
                              np.repeat(h_sq[:, None], ph.carry, axis=1)], axis=1)
    base = np.concatenate([pre, quat], axis=1)
    return Schedule(root=root, h=targets, base=base, h0=h_pre, phases=ph)


def verdict(collided: np.ndarray, touching_closed: np.ndarray, rise: np.ndarray, carried: np.ndarray,
            touching_end: np.ndarray, settings: LiftSettings) -> tuple[np.ndarray, np.ndarray]:
    """(success (N,) bool, cause (N,) int8 ``LiftCause``) from the per-rollout observations (N,) each:
    collided on the approach, touching at the end of closing, rise (m, NaN if unstable), carried (m, the
    object's horizontal travel), touching at the end."""
    cause = np.full(len(collided), LiftCause.NONE, np.int8)
    low = ~(np.nan_to_num(rise, nan=-np.inf) >= settings.min_lift_fraction * settings.lift)
    short = ~(np.nan_to_num(carried, nan=-np.inf) >= settings.min_carry_fraction * settings.transfer)
    cause[low | short | ~touching_end] = LiftCause.SLIP
    cause[~np.isfinite(rise)] = LiftCause.UNSTABLE
    cause[~touching_closed] = LiftCause.MISSED
    cause[collided] = LiftCause.COLLISION
    return cause == LiftCause.NONE, cause


LOCK_TOLERANCE = 0.002  # rad a DOF must fall below the furthest position it reached for its lock to engage


def ratchet_updates(ph: Phases, period: float, timestep: float) -> np.ndarray:
    """Steps (sorted, int) at which the ratchet is updated: every ``period`` s from the closing on, and at
    the end of the closing (where every DOF locks)."""
    every = max(1, int(round(period / timestep)))
    steps = np.arange(ph.approach + every, ph.total, every)
    return np.union1d(steps, [ph.approach + ph.close]).astype(int)


class Ratchet:
    """``SimRobot``'s lead-screw ratchet, applied between open-loop segments (E environments).

    A DOF locks where, at an update, it lies more than ``LOCK_TOLERANCE`` below the furthest
    position it reached since the closing began (the load drove it back), and every DOF locks at
    the end of the closing (the lift and the hold load every one of them; all are driven closed).
    Updates come every ``period`` s from the closing to the end; at each, a locked DOF's floor
    moves up to its furthest position, so a finger the screw still drives forward keeps closing
    (by up to the motor's force over the holding gain per update).
    A locked DOF's servo is ``SimRobot``'s holding servo: gain ``stiffness`` x kp and force limit
    ``factor`` x the driving limit, its target ``floor + clip(kp (target - floor), limits) /
    (stiffness kp)``, so that at its furthest position (``floor``) it pushes with the motor's capped
    force and below it a stiff spring adds, as there. Between updates nothing changes (SimRobot
    checks every step: a DOF may yield for up to one update period before it locks).

    kp: (6,) driving gains; force: (6, 2) driving limits; factor: holding limit over driving limit;
    stiffness: holding gain over driving gain. State: mask (E, 6) bool locked, floor (E, 6) rad,
    qmax (E, 6) rad the furthest position so far.
    """

    def __init__(self, n_env: int, kp, force, factor: float, stiffness: float):
        self.kp, self.force = np.asarray(kp, float), np.asarray(force, float)
        self.factor, self.stiffness = float(factor), float(stiffness)
        self.mask = np.zeros((n_env, len(self.kp)), bool)
        self.floor = np.full((n_env, len(self.kp)), -np.inf)
        self.qmax = np.full((n_env, len(self.kp)), -np.inf)
        self.active = factor > 1.0

    def observe(self, rows: np.ndarray, q: np.ndarray) -> None:
        """Driver joint positions q (E', S, 6) of environments ``rows`` (E',) over a segment."""
        self.qmax[rows] = np.maximum(self.qmax[rows], q.max(axis=1))

    def update(self, rows: np.ndarray, q: np.ndarray, target: np.ndarray, lock_all: bool = False) -> None:
        """At an update: q (E', 6) the driver joints now, target (E', 6) their driving targets (rad).

        A DOF driven closed (its target at or past it) locks where the load drove it back (below its
        furthest position), or in any case with ``lock_all``; a locked DOF's floor follows its furthest
        position (the screw still turns forward). A DOF pushed past its target is not driven closed: it
        unlocks and its furthest position starts again from where it is (``SimRobot``'s rule)."""
        if not self.active:
            return
        closing = target >= q - LOCK_TOLERANCE
        qmax = np.where(closing, self.qmax[rows], q)
        back = q < qmax - LOCK_TOLERANCE
        mask = closing & (self.mask[rows] | back | lock_all)
        self.qmax[rows] = qmax
        self.floor[rows] = np.where(mask, qmax, -np.inf)
        self.mask[rows] = mask

    def ctrl(self, rows: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Servo controls (E', S, 6) for driving targets ``target`` (E', S, 6) rad."""
        floor = self.floor[rows][:, None]
        motor = np.clip(self.kp * (target - floor), self.force[:, 0], self.force[:, 1])
        held = floor + motor / (self.stiffness * self.kp)
        return np.where(self.mask[rows][:, None], held, target)

    def servo(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(gain (..., 6), forcerange (..., 6, 2)) of the servos for lock masks (..., 6)."""
        gain = np.where(mask, self.stiffness * self.kp, self.kp)
        force = np.where(mask[..., None], self.factor * self.force, self.force)
        return gain, force
