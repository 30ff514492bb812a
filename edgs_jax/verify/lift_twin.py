"""Lift test of candidate grasps in a copy of the simulated scene (simulation in the loop).

``LiftTwin(robot, target)`` copies the robot's scene as it is now (every
object at its current pose, the same object models, timing and safety
envelope) into a second ``SimRobot``. Calling it on candidate actions
(k, 12) runs, for each one, the last part of a simulated execution with
``sim.execute_grasp`` itself: the arm rests at the candidate's pre-grasp
joints with the hand pre-shaped (``shift_bend(h, -PREGRASP_MARGIN)``: the
bending DOFs that much more open than h, the thumb rotation as in h), moves along the straight
joint-space approach to the grasp joints (the IK branches the planner's
motion takes from ``q_current``, ``dgr.grasp_joints``, at the planner's
pre-grasp distance; timed as the execution times its approach), closes to h,
then h + ``SQUEEZE`` (the lead-screw ratchet of ``SimRobot`` included),
lifts ``lift`` m and holds ``hold`` s. The verdict and its causes are
``execute_grasp``'s (a touch of the table or a neighbour on the approach:
"collision"; the target not lifted with the hand: "slip").

Where it differs from execution: the transfer to the pre-grasp is not
simulated (the arm starts there, at rest, so without the transfer's
tracking lag; a robot placed there touching the table or a neighbour counts
as a collision). ``run_plan`` closes that gap for a planned motion: the
arm starts at ``q_current`` and follows the whole timed path (transfer and
approach, ``sim.time_path``) as ``sim.execute_in_sim`` does
(the planner's ``path_check``: it runs after motion planning, on the top 3).
The hold is the execution's (``HOLD_TIME``, 2 s). ``judged=True`` runs each
candidate as the protocol's execution does instead (``sim.world.judged_execution``:
``execute_on_robot``'s closing until the hand settles, the lift, the transfer to the
place pose, the hold, and the world's judge), from the arm at rest at the pre-grasp
(the timed path's transfer leg there is 2 s at rest).
It needs what the scene holds: the objects' meshes, masses and friction,
i.e. a physics model of the world; the planner's own model is the depth
image.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edgs_jax.dgr import grasp_joints
from edgs_jax.errors import DriverError, EdgsError, InputError, SafetyEnvelopeError
from edgs_jax.planner.config import PlannerConfig
from edgs_jax.protocol import ACTION_DIM, HOLD_TIME, LIFT_HEIGHT, PREGRASP_MARGIN, shift_bend
from edgs_jax.sim.execute import APPROACH_TIME, CollisionMonitor, execute_grasp, time_path, timed_leg
from edgs_jax.sim.robot import SimRobot
from edgs_jax.sim.world import judged_execution


@dataclass(frozen=True, eq=False)
class LiftResult:
    """Per-candidate outcome of one ``LiftTwin`` call.

    success: (k,) bool. rise: (k,) m the target rose (NaN where not
    simulated to the end). cause: (k,) str, "" on success, else
    ``execute_grasp``'s ("collision", "ik", "missed", "slip"); "ik" also
    where no grasp joints exist, "collision" where the robot placed at the
    pre-grasp already touches the table or a neighbour, "safety" where a
    motion leaves the arm's safety envelope, "driver" where the hand does
    not settle. seconds: wall time of the call. backend: "lift" (``run``) or
    "path" (``run_plan``, the whole motion).
    """

    success: np.ndarray
    rise: np.ndarray
    cause: np.ndarray
    seconds: float
    backend: str = "lift"

    def records(self) -> list[dict]:
        """One JSON-ready dict per candidate."""
        return [{"success": bool(s), "cause": str(c), "rise_m": None if np.isnan(r) else float(r)}
                for s, c, r in zip(self.success, self.cause, self.rise)]


class _Plan(NamedTuple):
    """What ``execute_on_robot`` reads of a plan: joint waypoints (W, 6), the approach's start, the action (12,)."""

    trajectory: np.ndarray
    approach_index: int
    action: np.ndarray


@functools.cache
def grasp_joints_fn(distance: float):
    """``dgr.grasp_joints`` at pre-grasp ``distance`` m, jitted (cached per distance)."""
    from edgs_jax.arm_model import ur5_capsules

    ur5_capsules(with_hand=False)  # built here, outside any trace (the IK's table check reads it under vmap)
    return jax.jit(lambda a, q, T: grasp_joints(a, q, T, distance))


class LiftTwin:
    """Lift test of actions on a copy of ``robot``'s scene (see the module docstring).

    robot: the ``SimRobot`` whose scene, models, timing, envelope and base are
    copied (left untouched). target: the grasped object's index in that scene.
    q_current: (6,) the arm joints the plan starts from (default the robot's
    now). pregrasp_distance: m, the planner's (``PlannerConfig``).
    """

    def __init__(self, robot: SimRobot, target: int, q_current=None, lift: float = LIFT_HEIGHT,
                 hold: float = HOLD_TIME,
                 close_time: float = 1.0, lift_time: float = 1.0, min_lift_fraction: float = 0.8,
                 pregrasp_distance: float = PlannerConfig().pregrasp_distance, judged: bool = False):
        n_obj = len(robot.built.object_body)
        if not 0 <= target < n_obj:
            raise InputError(f"target must index one of the scene's {n_obj} objects, got {target}")
        if not (lift > 0 and hold >= 0 and close_time > 0 and lift_time > 0 and 0 < min_lift_fraction <= 1
                and pregrasp_distance >= 0):
            raise InputError("lift, close_time, lift_time must be positive, hold and pregrasp_distance >= 0, "
                             "min_lift_fraction in (0, 1]")
        q = robot.joint_positions() if q_current is None else np.asarray(q_current, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise InputError(f"q_current must be (6,) finite joint angles, got {q}")
        self.q_current = q.copy()
        self.twin = SimRobot(robot.built.current_scene(), q_home=self.q_current, catalog=robot.built.catalog(),
                             start_tolerance=robot.start_tolerance, control_period=robot.control_period,
                             settle_time=robot.settle_time, hold_force_factor=robot.hold_force_factor)
        self.twin.envelope = robot.envelope
        self.target, self.lift, self.hold = target, lift, hold
        self.close_time, self.lift_time, self.min_lift_fraction = close_time, lift_time, min_lift_fraction
        self.pregrasp_distance, self.judged = pregrasp_distance, bool(judged)
        self._target_geoms = self.twin.object_geoms(target)

    def close(self) -> None:
        self.twin.close()

    def __call__(self, actions) -> np.ndarray:
        """success (k,) bool of actions (k, 12) world (see ``run`` for the details)."""
        return self.run(actions).success

    def run(self, actions) -> LiftResult:
        """The lift test of every action (k, 12) world; see ``LiftResult``."""
        t0 = time.perf_counter()
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or not np.all(np.isfinite(actions)):
            raise InputError(f"actions must be finite (k, {ACTION_DIM}), got shape {actions.shape}")
        k = len(actions)
        success, rise, cause = np.zeros(k, bool), np.full(k, np.nan), np.full(k, "", dtype=object)
        if k == 0:
            return LiftResult(success, rise, cause.astype(str), time.perf_counter() - t0)
        q_pre, q_grasp, ok = (np.asarray(x) for x in grasp_joints_fn(float(self.pregrasp_distance))(
            jnp.asarray(actions, jnp.float32), jnp.asarray(self.q_current, jnp.float32),
            jnp.asarray(self.twin.T_world_base, jnp.float32)))
        for i in range(k):
            if not ok[i]:
                cause[i] = "ik"
                continue
            cause[i], rise[i] = self._one(q_pre[i].astype(np.float64), q_grasp[i].astype(np.float64), actions[i, 6:])
            success[i] = cause[i] == ""
        return LiftResult(success, rise, cause.astype(str), time.perf_counter() - t0)

    def run_plan(self, waypoints, approach_index: int, action) -> LiftResult:
        """The whole planned motion of one action (12,): the arm at rest at ``q_current`` with the hand
        open (as the robot stands before an execution), the timed path of ``waypoints`` (W, 6) (transfer
        to the pre-grasp at ``approach_index``, then the approach: ``sim.time_path``), close,
        lift and hold. A LiftResult of one."""
        t0 = time.perf_counter()
        waypoints, action = np.asarray(waypoints, dtype=np.float64), np.asarray(action, dtype=np.float64)
        if waypoints.ndim != 2 or waypoints.shape[1] != 6 or len(waypoints) < 2 or not np.all(np.isfinite(waypoints)):
            raise InputError(f"waypoints must be finite (W >= 2, 6) joint angles, got shape {waypoints.shape}")
        if not 1 <= int(approach_index) < len(waypoints):
            raise InputError(f"approach_index must lie in [1, {len(waypoints) - 1}], got {approach_index}")
        if action.shape != (ACTION_DIM,) or not np.all(np.isfinite(action)):
            raise InputError(f"action must be finite ({ACTION_DIM},), got shape {action.shape}")
        self.twin.reset(self.q_current)
        cause, rise = self._simulate(time_path(waypoints, int(approach_index), self.twin.control_period,
                                               self.q_current), action[6:])
        return LiftResult(np.array([cause == ""]), np.array([rise]), np.array([cause]), time.perf_counter() - t0,
                          backend="path")

    def _one(self, q_pre: np.ndarray, q_grasp: np.ndarray, h: np.ndarray) -> tuple[str, float]:
        r = self.twin
        r.reset(q_pre, shift_bend(h, -PREGRASP_MARGIN))
        placed = CollisionMonitor(r, self._target_geoms)
        placed(r)
        if placed.hits:  # placed touching the table or a neighbour: the transfer would hit it
            return "collision", np.nan
        if self.judged:
            plan = _Plan(trajectory=np.stack([q_pre, q_pre, q_grasp]), approach_index=2,
                         action=np.concatenate([np.zeros(6), h]))
            try:
                rec = judged_execution(r, plan, self.target, lift=self.lift)
            except EdgsError as exc:  # what the judge does not name (it names safety, ik, driver)
                return type(exc).__name__, np.nan
            return rec.cause, rec.lift_height
        return self._simulate(timed_leg(np.stack([q_pre, q_grasp]), APPROACH_TIME, r.control_period), h)

    def _simulate(self, path: np.ndarray, h: np.ndarray) -> tuple[str, float]:
        """``execute_grasp`` of the timed joint path (T, 6) and hand h (6,) on the twin: (cause, rise)."""
        r = self.twin
        try:
            rec = execute_grasp(r, path, r.control_period, h, target=self.target, lift=self.lift, hold=self.hold,
                                close_time=self.close_time, lift_time=self.lift_time,
                                min_lift_fraction=self.min_lift_fraction)
        except SafetyEnvelopeError:  # a motion leaves the arm's envelope (e.g. a wrist flip near a singularity)
            return "safety", np.nan
        except DriverError:
            return "driver", np.nan
        except EdgsError as exc:
            return type(exc).__name__, np.nan
        return rec.cause, rec.lift_height
