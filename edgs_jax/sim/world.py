"""A plan run as a real robot runs it, judged by the simulated world.

The system commands ``RobotView``: the ``Robot`` interface of a ``SimRobot``
and nothing of its scene, so the execution is ``execute_on_robot``, the same
steps the real drivers take (pre-shape, approach, close, lift, transfer to the
place pose, hold). The world keeps the truth and judges: ``PhaseJudge`` watches
every physics step, labelled by the phase the execution announces, and
``judge`` decides the attempt as the paper counts it: the target lifted and
carried at least ``TRANSFER_FRACTION`` of the transfer, held to the end; no
touch of anything but the target by the hand or arm during the approach (the
table included) nor of a neighbour during the closing; no other object knocked
off the table.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from edgs_jax.drivers.interface import HandState, Robot
from edgs_jax.errors import DriverError, InputError, SafetyEnvelopeError, UnreachableError
from edgs_jax.protocol import LIFT_FRACTION, LIFT_HEIGHT, TRANSFER_DISTANCE, TRANSFER_FRACTION
from edgs_jax.sim.execute import ExecutionRecord, execute_on_robot, robot_mask, robot_touches

OFF_TABLE_Z = -0.05  # m: an object whose centre is below this left the table


class RobotView(Robot):
    """The ``Robot`` interface of a ``SimRobot`` and nothing else: what a system may command and read."""

    def __init__(self, robot):
        self._robot = robot

    @property
    def control_period(self) -> float:
        return self._robot.control_period

    @property
    def T_world_base(self) -> np.ndarray:
        """(4, 4) the arm's calibrated base pose."""
        return self._robot.T_world_base.copy()

    def joint_positions(self) -> np.ndarray:
        return self._robot.joint_positions()

    def follow_trajectory(self, q, dt) -> None:
        self._robot.follow_trajectory(q, dt)

    def set_hand(self, h, speed=1.0, force=1.0) -> None:
        self._robot.set_hand(h, speed, force)

    def hand_state(self) -> HandState:
        return self._robot.hand_state()

    def wait_until_settled(self, timeout: float = 3.0, poll_s: float = 0.01, stable_s: float = 0.1) -> HandState:
        return self._robot.wait_until_settled(timeout, poll_s, stable_s)

    def wait(self, seconds: float) -> None:
        """Lets ``seconds`` pass with the current commands (the simulation steps)."""
        self._robot.step(seconds)

    def stop(self) -> None:
        self._robot.stop()

    def close(self) -> None:
        """The world owns the simulation: nothing to release here."""


@dataclass
class PhaseJudge:
    """A ``SimRobot.on_step`` monitor: the robot's contacts with anything but the target, by phase.

    touches: phase -> set of (robot geom, other geom) names ("table" for the table). is_robot: (ngeom,)
    bool on the robot's geoms (``sim.execute.robot_mask``).
    """

    is_robot: np.ndarray
    target_geoms: set
    robot: object = None
    target: int = 0
    phase: str = "start"
    touches: dict = field(default_factory=dict)
    starts: dict = field(default_factory=dict)  # phase -> (target position (3,), hand touches it) as it began

    def __call__(self, robot) -> None:
        m = robot.model
        for g1, g2 in robot_touches(robot.data, self.is_robot):
            if g2 not in self.target_geoms:
                self.touches.setdefault(self.phase, set()).add((m.geom(g1).name, m.geom(g2).name))

    def set_phase(self, name: str) -> None:
        if self.robot is not None:
            self.starts[name] = (self.robot.object_poses()[self.target, :3].copy(), _touching(self.robot, self.target))
        self.phase = name


def judged_execution(robot, plan, target: int, trace=None, progress=None, lift: float = LIFT_HEIGHT,
                     transfer: float = TRANSFER_DISTANCE) -> ExecutionRecord:
    """``plan`` executed through ``RobotView(robot)`` (``execute_on_robot``), judged on scene object ``target``.

    A driver refusal or fault mid-way (safety envelope, IK of the lift or the
    place pose, the hand not settling) ends the attempt as "safety", "ik" or
    "driver", the robot stopped (``execute_on_robot``); the record says so,
    the error in its ``detail``. Any other error is raised (the robot stopped
    too). trace: optional ``SimTrace``.
    """
    n = len(robot.built.object_body)
    if not 0 <= target < n:
        raise InputError(f"target must index one of the scene's {n} objects, got {target}")
    wall, t0 = time.perf_counter(), robot.time
    start = robot.object_poses().copy()
    judge = PhaseJudge(robot_mask(robot.model, robot.robot_geoms), set(robot.object_geoms(target).tolist()), robot,
                       target)
    monitors = [judge] + ([trace] if trace is not None else [])
    robot.on_step.extend(monitors)
    failure, detail = "", ""
    try:
        execute_on_robot(RobotView(robot), plan, robot.T_world_base, robot.control_period, lift=lift,
                         transfer=transfer, on_phase=judge.set_phase, progress=progress)
    except (SafetyEnvelopeError, UnreachableError, DriverError) as exc:
        failure = _FAILURES[next(k for k in _FAILURES if isinstance(exc, k))]
        detail = f"{judge.phase}: {type(exc).__name__}: {exc}"
    finally:
        for m in monitors:
            robot.on_step.remove(m)
    return replace(_verdict(robot, target, start, judge, failure, lift, transfer, wall, t0), detail=detail)


_FAILURES = {SafetyEnvelopeError: "safety", UnreachableError: "ik", DriverError: "driver"}  # error -> cause


def _verdict(robot, k, start, judge, failure, lift, transfer, wall, t0) -> ExecutionRecord:
    now = robot.object_poses()
    moved = now[:, :3] - start[:, :3]
    rise, carry = float(moved[k, 2]), float(np.linalg.norm(moved[k, :2]))
    touches = {p: sorted(v) for p, v in judge.touches.items()}
    half = np.asarray(robot.built.scene.table.size) / 2
    off = tuple(robot.built.scene.objects[j].name for j in range(len(now)) if j != k and (
        now[j, 2] < OFF_TABLE_Z or (now[j, 2] < 0.0 and np.any(np.abs(now[j, :2]) > half))))
    held = _touching(robot, k)
    others = [j for j in range(len(now)) if j != k and moved[j, 2] > LIFT_FRACTION * lift and _touching(robot, j)]
    # The approach touches nothing at all; the closing nothing but the target and the table.
    hit = touches.get("approach", []) + [t for t in touches.get("close", []) if t[1] != "table"]
    if hit:
        cause = "collision"
    elif failure:
        cause = failure
    elif off:
        cause = "knocked off"
    elif others:
        cause = "wrong object"
    elif not _grasped(judge):
        cause = "missed"
    elif rise < LIFT_FRACTION * lift or carry < TRANSFER_FRACTION * transfer or not held:
        cause = "slip"
    else:
        cause = ""
    return ExecutionRecord(success=cause == "", cause=cause, lift_height=rise, slip=float("nan"),
                           contact_count=_touching(robot, k, count=True), collisions=tuple(hit),
                           approach_push=float(np.linalg.norm(moved[k])) if cause == "collision" else float("nan"),
                           tracking_error=float(robot.last_tracking_error.max()), sim_seconds=robot.time - t0,
                           wall_seconds=time.perf_counter() - wall, carry=carry, knocked_off=off,
                           touches=touches, phases={p: {"rise": round(float(pos[2] - start[k, 2]), 4),
                                                        "touching": bool(t)} for p, (pos, t) in judge.starts.items()})


def _grasped(judge: PhaseJudge) -> bool:
    """Whether the closed hand touched the target as the lift began (else the grasp missed it)."""
    return "lift" in judge.starts and judge.starts["lift"][1]


def _touching(robot, k: int, count: bool = False):
    """Whether the hand touches object k now (or the number of such contacts)."""
    mine, hand = set(robot.object_geoms(k).tolist()), set(robot.robot_geoms.tolist())
    d = robot.data
    n = sum(1 for c in d.contact[: d.ncon] if c.dist < 0 and (
        (c.geom1 in mine and c.geom2 in hand) or (c.geom2 in mine and c.geom1 in hand)))
    return n if count else n > 0
