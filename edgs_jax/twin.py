"""Lift test of candidate grasps in a copy of the simulated scene (simulation in the loop).

``LiftTwin(robot, target)`` copies the robot's scene as it is now (every
object at its current pose) into a second ``SimRobot``. Calling it on
candidate actions (k, 12) runs, for each one, the last part of a simulated
execution with ``sim.execute_grasp`` itself: the arm rests at the
candidate's pre-grasp joints with the hand pre-shaped (bending DOFs opened by
``PREGRASP_MARGIN``, the thumb rotation as in h), moves along the straight
joint-space approach to the grasp joints (the IK branches the motion takes
from the robot's joints now, ``dgr.grasp_joints``; timed as the execution
times it), closes to h, then h + ``SQUEEZE`` (the lead-screw ratchet of
``SimRobot`` included), lifts ``lift`` m and holds ``hold`` s. The verdict
and its causes are ``execute_grasp``'s (a touch of the table or a neighbour
on the approach: "collision"; the target not lifted with the hand: "slip").

Where it differs from execution: the transfer to the pre-grasp is not
simulated (the arm starts there, at rest) and the hold is shorter by default
(1 s, execution 2 s).
It needs what the scene holds: the objects' meshes, masses and friction,
i.e. a physics model of the world; the planner's own model is the depth
image.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from edgs_jax.dgr import grasp_joints
from edgs_jax.errors import InputError, SafetyEnvelopeError
from edgs_jax.planner import PlannerConfig
from edgs_jax.drivers.interface import ARM_JOINT_NAMES
from edgs_jax.scene import ROBOT_PREFIX
from edgs_jax.execution import APPROACH_TIME, timed_leg
from edgs_jax.sim import PREGRASP_MARGIN, SimRobot, execute_grasp
from edgs_jax.verify.model import hand_joint_angles
from edgs_jax.verify.protocol import ACTION_DIM, BEND_DOFS

HAND_JOINT_COUNT = 12


@dataclass(frozen=True, eq=False)
class LiftResult:
    """Per-candidate outcome of one ``LiftTwin`` call.

    success: (k,) bool. rise: (k,) m the target rose (NaN where not
    simulated). cause: (k,) str, "" on success, else ``execute_grasp``'s
    ("collision", "ik", "missed", "slip"), "ik" also where no grasp joints
    exist, or "safety" (the lift leaves the arm's safety envelope). seconds: wall time of the call.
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


@functools.cache
def _grasp_joints_fn(distance: float):
    return jax.jit(lambda a, q, T: grasp_joints(a, q, T, distance))


class LiftTwin:
    """Lift test of actions on a copy of ``robot``'s scene (see the module docstring).

    robot: the ``SimRobot`` whose scene, arm joints and base are copied (left
    untouched). target: the grasped object's index in that scene.
    """

    def __init__(self, robot: SimRobot, target: int, lift: float = 0.10, hold: float = 1.0,
                 close_time: float = 1.0, lift_time: float = 1.0, min_lift_fraction: float = 0.8,
                 pregrasp_distance: float = PlannerConfig().pregrasp_distance):
        n_obj = len(robot.built.object_body)
        if not 0 <= target < n_obj:
            raise InputError(f"target must index one of the scene's {n_obj} objects, got {target}")
        if not (lift > 0 and hold >= 0 and close_time > 0 and lift_time > 0 and 0 < min_lift_fraction <= 1):
            raise InputError("lift, close_time, lift_time must be positive, hold >= 0, min_lift_fraction in (0, 1]")
        poses = robot.object_poses()
        scene = robot.built.scene
        placements = tuple(replace(p, pos=tuple(map(float, q[:3])), quat=tuple(map(float, q[3:] / np.linalg.norm(q[3:]))))
                           for p, q in zip(scene.objects, poses))
        self.q_current = robot.joint_positions().copy()
        self.twin = SimRobot(replace(scene, objects=placements), q_home=self.q_current,
                             hold_force_factor=robot.hold_force_factor)
        self.twin.envelope = robot.envelope
        self.target, self.lift, self.hold = target, lift, hold
        self.close_time, self.lift_time, self.min_lift_fraction = close_time, lift_time, min_lift_fraction
        self.pregrasp_distance = pregrasp_distance
        m = self.twin.model
        arm = {ROBOT_PREFIX + n + "_joint" for n in ARM_JOINT_NAMES}
        self._hand_qpos = np.array([m.jnt_qposadr[j] for j in range(m.njnt)
                                    if m.joint(j).name.startswith(ROBOT_PREFIX) and m.joint(j).name not in arm])
        if len(self._hand_qpos) != HAND_JOINT_COUNT:
            raise InputError(f"the scene's robot has {len(self._hand_qpos)} hand joints, the hand model {HAND_JOINT_COUNT}")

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
        q_pre, q_grasp, ok = _grasp_joints_fn(float(self.pregrasp_distance))(
            jnp.asarray(actions, jnp.float32), jnp.asarray(self.q_current, jnp.float32),
            jnp.asarray(self.twin.T_world_base, jnp.float32))
        q_pre, q_grasp, ok = np.asarray(q_pre, np.float64), np.asarray(q_grasp, np.float64), np.asarray(ok)
        for i in range(k):
            if not ok[i]:
                cause[i] = "ik"
                continue
            cause[i], rise[i] = self._one(q_pre[i], q_grasp[i], actions[i, 6:])
            success[i] = cause[i] == ""
        return LiftResult(success, rise, cause.astype(str), time.perf_counter() - t0)

    def _one(self, q_pre: np.ndarray, q_grasp: np.ndarray, h: np.ndarray) -> tuple[str, float]:
        r = self.twin
        pre = h.copy()
        pre[BEND_DOFS] = np.clip(h[BEND_DOFS] - PREGRASP_MARGIN, 0.0, 1.0)
        self._place(q_pre, pre)
        path = timed_leg(np.stack([q_pre, q_grasp]), APPROACH_TIME, r.control_period)
        try:
            rec = execute_grasp(r, path, r.control_period, h, target=self.target, lift=self.lift, hold=self.hold,
                                close_time=self.close_time, lift_time=self.lift_time,
                                min_lift_fraction=self.min_lift_fraction)
        except SafetyEnvelopeError:  # the lift leaves the arm's envelope (a wrist flip near a singularity)
            return "safety", np.nan
        return rec.cause, rec.lift_height

    def _place(self, q_arm: np.ndarray, h: np.ndarray) -> None:
        """The twin reset: objects at their poses, arm at rest at q_arm, hand at rest at h (servos there)."""
        r = self.twin
        r.reset(q_arm)
        r.data.qpos[self._hand_qpos] = hand_joint_angles(h[None])[0]
        r.set_hand(h)
        r._hand_ref[:] = h
        mujoco.mj_forward(r.model, r.data)
