"""Executing a grasp: the timed joint path, the judged simulated execution, any ``Robot`` (real drivers).

- ``time_path``: the planner's waypoints as a trajectory at the controller's period.
- ``make_sim_robot`` / ``sim_envelope``: a ``SimRobot`` whose safety envelope has the
  palm-only hand box the planner's trajectories are made for.
- ``execute_grasp``: follow a joint path with the hand pre-shaped, close + squeeze, lift,
  hold, judge (``ExecutionRecord``); ``execute_in_sim`` does it for a plan (lift 10 cm,
  hold 2 s), with an optional ``SimTrace`` of body poses.
- ``execute_on_robot``: the same steps on any ``Robot`` through its drivers (no judge).
- ``joint_path``, ``lift_trajectory``, ``approach_path``: plain joint-space paths (rest to rest).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from edgs_jax._cache import StoredProgram
from edgs_jax.drivers.interface import Robot, stop_on_failure, validate_hand_command
from edgs_jax.drivers.ur import CB3_CONTROL_PERIOD, SafetyEnvelope, ur5_fk_frames
from edgs_jax.errors import InputError, UnreachableError
from edgs_jax.planner.config import PlannerConfig
from edgs_jax.protocol import (CARRY_RISE, HOLD_TIME, LIFT_HEIGHT, PREGRASP_MARGIN, SQUEEZE, TRANSFER_DISTANCE,
                               Progress, shift_bend)
from edgs_jax.sim.robot import SimRobot
from edgs_jax.sim.spec import Scene
from edgs_jax.transforms import rotvec_to_mat
from edgs_kernels.ur5 import ur5_ik_nearest

if TYPE_CHECKING:
    from edgs_jax.planner.result import GraspPlan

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

_ik_nearest = StoredProgram("ur5_ik_nearest", ur5_ik_nearest)  # (T_base_flange (4, 4), q (6,)) -> (q, ok)

__all__ = ["PALM_BOX", "MAX_JOINT_SPEED", "APPROACH_TIME", "TRANSFER_TIME", "TABLE_SLACK", "ExecutionRecord",
           "CollisionMonitor", "execute_grasp", "lift_trajectory", "approach_path", "joint_path", "sim_envelope",
           "make_sim_robot", "time_path", "timed_leg", "carry_paths", "SimTrace", "execute_in_sim", "RobotExecution",
           "execute_on_robot"]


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


@dataclass(frozen=True)
class ExecutionRecord:
    """What happened in one ``execute_grasp``.

    success: the target rose by at least ``min_lift_fraction`` of the lift
    and the hand still touched it after the hold. cause: "" on success,
    else "collision" (robot touched something other than the target while
    following the trajectory), "ik" (no IK solution for the lifted pose),
    "missed" (the closed hand does not touch the target), "slip" (the
    target did not rise with the hand, or was lost during the hold).
    lift_height: target's rise (m) from its start to the end of the hold.
    slip: target's displacement in the hand frame from the end of closing
    to the end of the hold (m). contact_count: hand-target contacts at the
    end. collisions: (robot geom, other geom) pairs touched on the way.
    approach_push: target displacement during the approach (m).
    tracking_error: largest arm joint tracking error over the approach (rad).
    sim_seconds / wall_seconds: simulated and real time of the execution.
    carry: m the target travelled horizontally; knocked_off: names of other objects
    that left the table; touches: phase -> (robot geom, other geom) contacts; phases: phase ->
    {"rise": m the target had risen, "touching": the hand touched it} as the phase began
    (``sim.world.judged_execution``, which also judges the transfer). detail: the error that ended the
    execution early ("phase: Type: message"; causes "safety", "ik", "driver"), else "".
    """

    success: bool
    cause: str
    lift_height: float
    slip: float
    contact_count: int
    collisions: tuple
    approach_push: float
    tracking_error: float
    sim_seconds: float
    wall_seconds: float
    carry: float = float("nan")
    knocked_off: tuple = ()
    touches: dict = field(default_factory=dict)
    phases: dict = field(default_factory=dict)
    detail: str = ""


def robot_mask(model, robot_geoms) -> np.ndarray:
    """(ngeom,) bool: True on the geom ids ``robot_geoms`` (what ``robot_touches`` reads)."""
    mask = np.zeros(model.ngeom, bool)
    mask[np.asarray(list(robot_geoms), int)] = True
    return mask


def robot_touches(data, is_robot: np.ndarray) -> list[tuple[int, int]]:
    """(robot geom, other geom) ids of the penetrating contacts between the robot and anything else, in
    contact order; is_robot: (ngeom,) bool (``robot_mask``). Read from the contact arrays at once (this runs
    after every physics step)."""
    contact = data.contact
    hit = np.flatnonzero(contact.dist < 0)
    if not len(hit):
        return []
    g1, g2 = contact.geom1[hit], contact.geom2[hit]
    swap = is_robot[g2]
    mine, other = np.where(swap, g2, g1), np.where(swap, g1, g2)
    keep = is_robot[mine] & ~is_robot[other]
    return list(zip(mine[keep].tolist(), other[keep].tolist()))


class CollisionMonitor:
    """Records robot contacts with anything but the target (geom-name pairs), after each step."""

    def __init__(self, robot: SimRobot, target_geoms: np.ndarray):
        self.is_robot = robot_mask(robot.model, robot.robot_geoms)
        self.allowed = set(target_geoms.tolist()) | set(robot.robot_geoms.tolist())
        self.hits: set = set()

    def __call__(self, robot: SimRobot) -> None:
        m = robot.model
        for g1, g2 in robot_touches(robot.data, self.is_robot):
            if g2 not in self.allowed:
                self.hits.add((m.geom(g1).name, m.geom(g2).name))


def _hand_target_contacts(robot: SimRobot, target_geoms: np.ndarray) -> int:
    robot_geoms, target = set(robot.robot_geoms.tolist()), set(target_geoms.tolist())
    d = robot.data
    return sum(1 for c in d.contact[: d.ncon] if c.dist < 0 and (
        (c.geom1 in robot_geoms and c.geom2 in target) or (c.geom2 in robot_geoms and c.geom1 in target)))


def _in_hand(robot: SimRobot, k: int) -> np.ndarray:
    """Target k's position in the hand frame (3,)."""
    T = robot.hand_pose()
    return T[:3, :3].T @ (robot.object_poses()[k, :3] - T[:3, 3])


def lift_trajectory(robot: SimRobot, lift: float, duration: float) -> tuple[np.ndarray, bool]:
    """Joint trajectory (T, 6) at ``robot.control_period`` raising the flange ``lift`` m (world z), and IK ok.

    IK: ``ur5_ik_nearest`` of the lifted flange pose from the current
    joints; ``joint_path`` (rest to rest) between the two.
    """
    q0 = robot.joint_positions()
    T_world = robot.site_pose("flange")  # the model's flange site is DH frame 6 (ur5.xml)
    T_world[2, 3] += lift
    q1, ok = _ik_nearest(jnp.asarray(np.linalg.solve(robot.T_world_base, T_world)), jnp.asarray(q0))
    return joint_path(np.stack([q0, np.asarray(q1, np.float64)]), duration, robot.control_period), bool(ok)


def approach_path(robot: SimRobot, action, standoff: float = 0.10, duration: float = 3.0) -> tuple[np.ndarray, bool]:
    """A plain approach (T, 6) to a 12-D world action, and whether IK found it: no obstacle avoidance.

    Joint-space ``joint_path`` from the current joints to the pose
    ``standoff`` m back along the palm normal (hand -x), then to the grasp
    pose, each by ``ur5_ik_nearest`` from the previous configuration (the
    hand frame is the flange frame). For tests and benchmarks; the
    planner's STOMP trajectories avoid obstacles.
    """
    a = np.asarray(action, dtype=np.float64)
    T_grasp = np.eye(4)
    T_grasp[:3, :3] = rotvec_to_mat(a[3:6])
    T_grasp[:3, 3] = a[:3]
    T_pre = T_grasp.copy()
    T_pre[:3, 3] -= standoff * T_grasp[:3, 0]
    q0 = robot.joint_positions()
    q_pre, ok1 = _ik_nearest(jnp.asarray(np.linalg.solve(robot.T_world_base, T_pre)), jnp.asarray(q0))
    q_g, ok2 = _ik_nearest(jnp.asarray(np.linalg.solve(robot.T_world_base, T_grasp)), q_pre)
    path = joint_path(np.stack([q0, np.asarray(q_pre, np.float64), np.asarray(q_g, np.float64)]), duration,
                      robot.control_period)
    return path, bool(ok1) and bool(ok2)



def joint_path(waypoints, duration: float, period: float = CB3_CONTROL_PERIOD) -> np.ndarray:
    """Joint trajectory (T, 6) at spacing ``period`` through waypoints (K, 6), rest to rest at each one.

    Each of the K - 1 legs takes ``duration / (K - 1)`` s with the cosine
    time scaling ``s = (1 - cos(pi t / T_leg)) / 2`` (zero velocity at both
    ends, bounded acceleration), so it passes ``SafetyEnvelope``'s
    rest-at-ends acceleration check for moderate moves.
    """
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[0] < 2 or not np.all(np.isfinite(w)) or not duration > 0 or not period > 0:
        raise InputError(f"joint_path needs finite waypoints (K >= 2, 6), duration > 0 and period > 0, got {w.shape}")
    n = max(2, int(round(duration / (len(w) - 1) / period)) + 1)
    s = (0.5 - 0.5 * np.cos(np.pi * np.linspace(0.0, 1.0, n)))[:, None]
    legs = [a + s * (b - a) for a, b in zip(w[:-1], w[1:])]
    return np.vstack([legs[0]] + [leg[1:] for leg in legs[1:]])


def execute_grasp(robot: SimRobot, trajectory, dt: float, h, target: int = 0, lift: float = LIFT_HEIGHT,
                  hold: float = HOLD_TIME, squeeze: float = SQUEEZE, pregrasp_margin: float = PREGRASP_MARGIN,
                  close_time: float = 1.0, lift_time: float = 1.0, min_lift_fraction: float = 0.8) -> ExecutionRecord:
    """Follow ``trajectory`` (T, 6) with the hand pre-shaped, close to h (+ squeeze), lift, hold; judge.

    Pre-shape: the bending DOFs of h (6,) opened by ``pregrasp_margin``
    (thumb rotation as in h), settled before the approach. Closing: h,
    then h + ``squeeze`` on the bending DOFs, ``close_time`` s in all.
    Lift: ``lift`` m in ``lift_time`` s (``lift_trajectory``), then
    ``hold`` s. Raises what ``follow_trajectory`` / ``set_hand`` raise for
    bad input (nothing moves). See ``ExecutionRecord`` for the verdict.
    """
    wall, t0 = time.perf_counter(), robot.time
    h, _, _ = validate_hand_command(h)
    if np.any(np.isnan(h)):
        raise InputError("execute_grasp needs a complete h (no NaN)")
    n_obj = len(robot.built.object_body)
    if not 0 <= target < n_obj:
        raise InputError(f"target must index one of the scene's {n_obj} objects, got {target}")
    pre, sq = shift_bend(h, -pregrasp_margin), shift_bend(h, squeeze)
    geoms = robot.object_geoms(target)
    start = robot.object_poses()[target, :3].copy()
    robot.set_hand(pre)
    robot.wait_until_settled()
    monitor = CollisionMonitor(robot, geoms)
    robot.on_step.append(monitor)
    try:
        robot.follow_trajectory(trajectory, dt)
    finally:
        robot.on_step.remove(monitor)
    tracking = float(robot.last_tracking_error.max())
    push = float(np.linalg.norm(robot.object_poses()[target, :3] - start))
    robot.set_hand(h)
    robot.step(close_time / 2)
    robot.set_hand(sq)
    robot.step(close_time / 2)
    closed_in_hand = _in_hand(robot, target)
    touching = _hand_target_contacts(robot, geoms)
    q_lift, ok = lift_trajectory(robot, lift, lift_time)
    if ok and touching:
        robot.follow_trajectory(q_lift, robot.control_period)
        robot.step(hold)
    rise = float(robot.object_poses()[target, 2] - start[2])
    slip = float(np.linalg.norm(_in_hand(robot, target) - closed_in_hand))
    count = _hand_target_contacts(robot, geoms)
    if monitor.hits:
        cause = "collision"
    elif not ok:
        cause = "ik"
    elif not touching:
        cause = "missed"
    elif rise < min_lift_fraction * lift or count == 0:
        cause = "slip"
    else:
        cause = ""
    return ExecutionRecord(success=cause == "", cause=cause, lift_height=rise, slip=slip, contact_count=count,
                           collisions=tuple(sorted(monitor.hits)), approach_push=push, tracking_error=tracking,
                           sim_seconds=robot.time - t0, wall_seconds=time.perf_counter() - wall)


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
                     hold_s: float = HOLD_TIME, transfer: float = TRANSFER_DISTANCE, on_phase=None,
                     progress: Progress | None = None) -> RobotExecution:
    """The plan on any ``Robot`` (``RealRobot``, or ``sim.world.RobotView``): pre-shape (bending DOFs
    opened ``pregrasp_margin``), the timed path at ``period`` (the arm's controller period), close to h then
    h + ``squeeze``, lift ``lift`` m straight up (IK from the arm's joints), carry the object ``transfer`` m
    horizontally to the place pose (``place_joints``; 0: no transfer), hold ``hold_s``. Every command goes
    through the drivers' own checks. on_phase: callable told each phase's name as it starts ("pre-shape",
    "approach", "close", "lift", "transfer", "hold"). Raises UnreachableError where the lift or the place
    pose has no IK solution, and what the drivers raise; on any error or interrupt the robot is stopped first
    (``robot.stop()``: the arm halts, the hand holds; a failing stop is noted on the error, not raised instead).
    """
    with stop_on_failure(robot):
        return _execute(robot, plan, T_world_base, period, lift, squeeze, pregrasp_margin, lift_time, hold_s,
                        transfer, on_phase or (lambda name: None), progress or (lambda stage, text: None))


def _execute(robot, plan, T_world_base, period, lift, squeeze, pregrasp_margin, lift_time, hold_s, transfer, phase,
             say) -> RobotExecution:
    """``execute_on_robot``'s steps (the caller stops the robot on a failure)."""
    t0 = time.perf_counter()
    h = np.asarray(plan.action[6:], float)
    pre, sq = shift_bend(h, -pregrasp_margin), shift_bend(h, squeeze)
    phase("pre-shape")
    robot.set_hand(pre)
    robot.wait_until_settled()
    phase("approach")
    say("execute", "approach")
    robot.follow_trajectory(time_path(plan.trajectory, plan.approach_index, period, robot.joint_positions()), period)
    phase("close")
    for command in (h, sq):
        robot.set_hand(command)
        robot.wait_until_settled()
    lifting, carrying = carry_paths(T_world_base, robot.joint_positions(), lift, lift_time, transfer, period)
    phase("lift")
    say("execute", "lift")
    robot.follow_trajectory(lifting, period)
    if transfer > 0:
        phase("transfer")
        say("execute", f"transfer {transfer:.2f} m")
        robot.follow_trajectory(carrying, period)
    phase("hold")
    _hold(robot, hold_s)
    state = robot.hand_state()
    return RobotExecution(lifted=True, h=np.asarray(state.h), force=np.asarray(state.force),
                          seconds=time.perf_counter() - t0)


def carry_paths(T_world_base, q_grasp, lift: float, lift_time: float, transfer: float,
                period: float) -> tuple[np.ndarray, np.ndarray | None]:
    """The arm's joint paths after the closing, at spacing ``period``: (lift (T1, 6): ``lift`` m straight up
    from joints q_grasp (6,) in ``lift_time`` s, rest to rest; transfer (T2, 6) to the place pose
    (``place_joints``, ``TRANSFER_TIME`` s at least; None where ``transfer`` is 0)). Raises
    UnreachableError where the lifted or the place pose has no IK solution."""
    T_base = np.asarray(T_world_base, float)
    q0 = np.asarray(q_grasp, float)
    q1 = _flange_ik(T_base, q0, np.array([0.0, 0.0, lift]), f"the lifted pose {lift} m above the grasp")
    lifting = joint_path(np.stack([q0, q1]), lift_time, period)
    if not transfer > 0:
        return lifting, None
    return lifting, timed_leg(np.stack([q1, place_joints(T_base, q1, transfer)]), TRANSFER_TIME, period)


MAX_PLACE_STEP = 1.5  # rad: a place pose whose joints lie further from the lifted ones is another IK branch


def place_joints(T_world_base, q_lifted, distance: float) -> np.ndarray:
    """(6,) joints of the place pose: the lifted flange carried ``distance`` m horizontally and
    ``CARRY_RISE`` m up, toward the arm's base first, else to the side away from the table's centre line,
    else the other side; the first direction with an IK solution on the lifted joints' branch."""
    T_base = np.asarray(T_world_base, float)
    p = (T_base @ ur5_fk_frames(np.asarray(q_lifted, float))[-1])[:3, 3]
    toward = T_base[:2, 3] - p[:2]
    side = np.array([0.0, 1.0 if p[1] >= 0 else -1.0])
    for u in (toward / max(np.linalg.norm(toward), 1e-9), side, -side):
        try:
            q = _flange_ik(T_base, q_lifted, np.array([*(distance * u), CARRY_RISE]), "")
        except UnreachableError:
            continue
        if np.abs(q - q_lifted).max() <= MAX_PLACE_STEP:
            return q
    raise UnreachableError(f"no place pose {distance} m from the lifted grasp (toward the base or to either side) "
                           "is within the UR5's reach on the grasp's IK branch")


def _flange_ik(T_base, q, offset, what: str) -> np.ndarray:
    """Joints (6,) putting the flange at its pose for joints q shifted by ``offset`` (3,) m in the world."""
    T = T_base @ ur5_fk_frames(np.asarray(q, float))[-1]
    T[:3, 3] += offset
    q1, ok = _ik_nearest(jnp.asarray(np.linalg.solve(T_base, T)), jnp.asarray(q))
    if not bool(ok):
        raise UnreachableError(f"{what or 'that pose'} is out of the UR5's reach")
    return np.asarray(q1, float)


def _hold(robot: Robot, seconds: float) -> None:
    """Lets ``seconds`` pass: a simulated robot steps (``wait`` or ``step``), a real one sleeps."""
    if hasattr(robot, "wait"):
        robot.wait(seconds)
    elif isinstance(robot, SimRobot):
        robot.step(seconds)
    else:
        time.sleep(seconds)
