"""Executing a plan: the timed joint path, simulated execution (judged), any ``Robot`` (real drivers).

- ``time_path``: the planner's waypoints as a trajectory at the controller's period.
- ``make_sim_robot`` / ``sim_envelope``: a ``SimRobot`` whose safety envelope has the
  palm-only hand box the planner's trajectories are made for.
- ``execute_in_sim``: ``sim.execute_grasp`` of a plan (pre-shape, approach, close +
  squeeze, lift 10 cm, hold 2 s), with an optional ``SimTrace`` of body poses.
- ``execute_on_robot``: the same steps on any ``Robot`` through its drivers (no judge).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from edgs_jax.drivers.interface import Robot
from edgs_jax.drivers.ur import SafetyEnvelope, ur5_fk_frames
from edgs_jax.errors import UnreachableError
from edgs_jax.planner import GraspPlan, PlannerConfig
from edgs_jax.scene import Scene
from edgs_jax.sim import (HOLD_TIME, LIFT_HEIGHT, PREGRASP_MARGIN, SQUEEZE, ExecutionRecord, SimRobot, execute_grasp,
                          joint_path)
from edgs_jax.verify.protocol import shift_bend

# The arm's safety envelope in simulation: the driver's, with the hand box cut to the palm
# (the fingers' table clearance is the planner's closing kernel's job, at the same tolerance).
PALM_BOX = ((-0.028, -0.041, 0.0), (0.028, 0.041, 0.128))
MAX_JOINT_SPEED = 1.0  # rad/s peak of the timed transfer (well under the UR5's 3.14)
APPROACH_TIME = 1.5  # s for the final straight approach
TRANSFER_TIME = 2.0  # s, shortest transfer to the pre-grasp
TABLE_SLACK = 0.001  # m the envelope's table limit lies below the planner's: the planner checks its hand
# model's points against the table, the envelope the corners of a box around the palm (PALM_BOX), which
# stand out of the model by a few mm (a plan at the planner's 3 mm limit read 3.1 mm under the table at a
# corner). Deeper plans are still refused (one in clutter read 4.5 mm): the planner does not check the box

Progress = Callable[[str, str], None]  # progress(stage, text)

__all__ = ["PALM_BOX", "MAX_JOINT_SPEED", "APPROACH_TIME", "TRANSFER_TIME", "TABLE_SLACK", "sim_envelope",
           "make_sim_robot", "time_path", "timed_leg", "SimTrace", "execute_in_sim", "RobotExecution", "execute_on_robot"]


def sim_envelope(T_world_base: np.ndarray, max_penetration: float) -> SafetyEnvelope:
    """The simulated arm's ``SafetyEnvelope``: palm-only hand box, table limit at -(max_penetration
    + ``TABLE_SLACK``)."""
    return SafetyEnvelope(T_world_base=tuple(map(tuple, np.asarray(T_world_base, float))), hand_box=PALM_BOX,
                          min_height=-(max_penetration + TABLE_SLACK))


def make_sim_robot(scene: Scene, max_penetration: float = PlannerConfig().max_penetration, **kwargs) -> SimRobot:
    """``SimRobot(scene)`` with the simulation envelope (``sim_envelope``) the planner's trajectories pass."""
    robot = SimRobot(scene, **kwargs)
    robot.envelope = sim_envelope(robot.T_world_base, max_penetration)
    return robot


def time_path(waypoints: np.ndarray, approach_index: int, period: float, start=None) -> np.ndarray:
    """Timed joint trajectory (T, 6) at spacing ``period``: the transfer to the pre-grasp, then the approach.

    Each leg rests at both ends (cosine time scaling along the waypoints),
    takes at least ``TRANSFER_TIME`` / ``APPROACH_TIME`` s and peaks near
    ``MAX_JOINT_SPEED``. start: optional (6,) joints the first sample is set
    to (the arm's own where it stands: the plan's q_current went through float32).
    """
    transfer, approach = waypoints[: approach_index], waypoints[approach_index - 1:]
    legs = [timed_leg(transfer, TRANSFER_TIME, period), timed_leg(approach, APPROACH_TIME, period)]
    path = np.vstack([legs[0], legs[1][1:]])
    if start is not None:
        path[0] = start
    return path


def timed_leg(path: np.ndarray, minimum: float, period: float) -> np.ndarray:
    """Waypoints (W >= 2, 6) timed at spacing ``period``, resting at both ends (cosine time scaling
    along the waypoints): at least ``minimum`` s, peaking near ``MAX_JOINT_SPEED``. (T, 6)."""
    travel = np.abs(np.diff(path, axis=0)).sum(axis=0).max()
    duration = max(minimum, 0.5 * np.pi * travel / MAX_JOINT_SPEED)
    u = np.linspace(0.0, 1.0, max(2, int(round(duration / period)) + 1))
    s = (0.5 - 0.5 * np.cos(np.pi * u)) * (len(path) - 1)
    lo = np.minimum(np.floor(s).astype(int), len(path) - 2)
    frac = (s - lo)[:, None]
    return path[lo] * (1 - frac) + path[lo + 1] * frac


class SimTrace:
    """A ``SimRobot.on_step`` monitor: body poses every ``every_s`` simulated seconds (for the recording),
    and ``progress("execute", ...)`` once per simulated second."""

    def __init__(self, every_s: float = 0.02, progress: Progress | None = None):
        self.every_s, self.progress = every_s, progress or (lambda stage, text: None)
        self.times, self.xpos, self.xquat = [], [], []
        self._next, self._next_report = -np.inf, 1.0

    def __call__(self, robot: SimRobot) -> None:
        t = robot.time
        if t >= self._next:
            self.times.append(t)
            self.xpos.append(robot.data.xpos.copy())
            self.xquat.append(robot.data.xquat.copy())
            self._next = t + self.every_s - 1e-9
        if t >= self._next_report:
            self.progress("execute", f"{t:.0f} s simulated")
            self._next_report += 1.0

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times (T,), xpos (T, nbody, 3), xquat (T, nbody, 4)) relative to the first sample."""
        t = np.asarray(self.times)
        return t - (t[0] if len(t) else 0.0), np.asarray(self.xpos), np.asarray(self.xquat)


def execute_in_sim(robot: SimRobot, plan: GraspPlan, target: int, trace: SimTrace | None = None) -> ExecutionRecord:
    """The plan on the simulated robot: timed path, pre-shape, approach, close + squeeze, lift 10 cm, hold 2 s.

    target: index of the grasped object in the robot's scene (the verdict's).
    Raises SafetyEnvelopeError when the timed path leaves the arm's envelope
    (nothing moves).
    """
    trajectory = time_path(plan.trajectory, plan.approach_index, robot.control_period, robot.joint_positions())
    if trace is not None:
        robot.on_step.append(trace)
    try:
        return execute_grasp(robot, trajectory, robot.control_period, plan.action[6:], target=target)
    finally:
        if trace is not None:
            robot.on_step.remove(trace)


@dataclass(frozen=True)
class RobotExecution:
    """What ``execute_on_robot`` did on a ``Robot`` (no judge: a real robot has no ground truth).

    lifted: the lift ran. h: (6,) the hand's positions after the hold;
    force: (6,) N. seconds: wall time.
    """

    lifted: bool
    h: np.ndarray
    force: np.ndarray
    seconds: float


def execute_on_robot(robot: Robot, plan: GraspPlan, T_world_base, period: float, lift: float = LIFT_HEIGHT,
                     squeeze: float = SQUEEZE, pregrasp_margin: float = PREGRASP_MARGIN, lift_time: float = 1.0,
                     hold_s: float = HOLD_TIME) -> RobotExecution:
    """The plan on any ``Robot`` (``RealRobot``, or a ``SimRobot`` as a stand-in) with the steps of
    ``execute_grasp``: pre-shape (bending DOFs opened ``pregrasp_margin``), the timed path at ``period``
    (the arm's controller period), close to h then h + ``squeeze``, lift ``lift`` m straight up (IK
    from the arm's joints), hold ``hold_s``. Every command goes through the drivers' own checks.
    """
    import jax.numpy as jnp

    from edgs_kernels.ur5 import ur5_ik_nearest

    t0 = time.perf_counter()
    h = np.asarray(plan.action[6:], float)
    pre, sq = shift_bend(h, -pregrasp_margin), shift_bend(h, squeeze)
    robot.set_hand(pre)
    robot.wait_until_settled()
    robot.follow_trajectory(time_path(plan.trajectory, plan.approach_index, period, robot.joint_positions()), period)
    for command in (h, sq):
        robot.set_hand(command)
        robot.wait_until_settled()
    q0 = robot.joint_positions()
    T_base = np.asarray(T_world_base, float)
    T_world_flange = T_base @ ur5_fk_frames(q0)[-1]
    T_world_flange[2, 3] += lift
    q1, ok = ur5_ik_nearest(jnp.asarray(np.linalg.solve(T_base, T_world_flange)), jnp.asarray(q0))
    if not bool(ok):
        raise UnreachableError(f"the lifted pose {lift} m above the grasp is out of the UR5's reach")
    robot.follow_trajectory(joint_path(np.stack([q0, np.asarray(q1, float)]), lift_time, period), period)
    _hold(robot, hold_s)
    state = robot.hand_state()
    return RobotExecution(lifted=True, h=np.asarray(state.h), force=np.asarray(state.force),
                          seconds=time.perf_counter() - t0)


def _hold(robot: Robot, seconds: float) -> None:
    if isinstance(robot, SimRobot):
        robot.step(seconds)
    else:
        time.sleep(seconds)
