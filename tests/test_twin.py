"""LiftTwin: the lift test of candidate grasps in a copy of the scene.

References: ``sim.execute_grasp`` on the robot itself (the full execution:
approach, close, lift, hold) for the verdicts the twin must give on the same
grasps; the grasps are ``power_grasp_action``'s known good power grasp of
the can and variants of it that cannot hold.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation
import pytest

from edgs_jax import objects
from edgs_jax.errors import InputError
from edgs_jax.execution import make_sim_robot
from edgs_jax.pipeline import VerifierLog, sim_verifier, verify_protocol
from edgs_jax.scene import ObjectPlacement, Scene
from edgs_jax.dgr import grasp_joints
from edgs_jax.planner import PlannerConfig
from edgs_jax.sim import HOLD_TIME, LIFT_HEIGHT, PREGRASP_MARGIN, approach_path, execute_grasp
from edgs_jax.verify.protocol import shift_bend
from edgs_jax.twin import LiftTwin
from edgs_jax.verify import ProtocolSettings, build_verify_model
from edgs_jax.verify.closing import power_grasp_action
from edgs_jax.verify.model import as_pose_matrix

LIFT = 0.10  # m, the twin's and the execution's lift


@pytest.fixture(scope="module")
def can():
    return objects.get("pringles_can")


@pytest.fixture()
def robot(can):
    r = make_sim_robot(Scene(objects=(ObjectPlacement("pringles_can", (0.0, 0.0, can.rest_height + 0.001)),)))
    yield r
    r.close()


def _power_grasp(robot, can) -> np.ndarray:
    T_wo = as_pose_matrix(robot.object_poses()[0])
    vm = build_verify_model(can, can.mu, ProtocolSettings())
    return power_grasp_action(vm, T_wo, axis=2, height=0.155, half_width=0.038)


def _executed(robot, action):
    path, ok = approach_path(robot, action)
    assert ok
    return execute_grasp(robot, path, robot.control_period, action[6:])  # the twin's hold (HOLD_TIME)


def test_verdicts_match_the_execution(robot, can):
    good = _power_grasp(robot, can)
    above = good.copy()
    above[2] += 0.2  # closes on air 20 cm above the can
    actions = np.stack([good, above, good])
    q0, poses0 = robot.joint_positions().copy(), robot.object_poses().copy()
    twin = LiftTwin(robot, 0)
    result = twin.run(actions)
    alone = twin.run(good[None])
    twin.close()
    assert result.success.tolist() == [True, False, True], result
    assert result.cause.tolist() == ["", "missed", ""]
    assert result.rise[0] > 0.8 * LIFT and abs(result.rise[1]) < 2e-3
    # each candidate starts from the same state: the same grasp gives the same rise wherever it comes
    assert result.rise[0] == result.rise[2] == alone.rise[0]
    # the robot it copied is untouched
    np.testing.assert_array_equal(robot.joint_positions(), q0)
    np.testing.assert_array_equal(robot.object_poses(), poses0)
    # the execution of the same grasps on the robot itself gives the same verdicts
    assert _executed(robot, good).success
    robot.reset(q0)
    assert _executed(robot, above).cause == "missed"


def test_unreachable_grasps_fail_without_simulating(robot, can):
    good = _power_grasp(robot, can)
    far = good.copy()
    far[:3] += np.array([3.0, 0.0, 0.0])  # 3 m away: out of the UR5's reach
    result = LiftTwin(robot, 0).run(np.stack([far, good]))
    assert result.cause.tolist() == ["ik", ""]
    assert np.isnan(result.rise[0]) and result.success.tolist() == [False, True]


def test_bad_input_is_named(robot):
    with pytest.raises(InputError, match="target"):
        LiftTwin(robot, 3)
    twin = LiftTwin(robot, 0)
    with pytest.raises(InputError, match="actions"):
        twin.run(np.zeros((2, 11)))
    with pytest.raises(InputError, match="actions"):
        twin.run(np.full((1, 12), np.nan))
    assert twin.run(np.zeros((0, 12))).success.shape == (0,)
    with pytest.raises(InputError, match="verify"):
        verify_protocol("shake")


def test_sim_verifier_runs_the_lift_protocol(robot, can):
    log = VerifierLog()
    verify = sim_verifier(robot, 0, log, protocol="lift")
    assert verify(_power_grasp(robot, can)[None]).tolist() == [True]
    assert log.results[0].backend == "lift" and log.results[0].records()[0]["success"]
    assert verify_protocol(True) == "pull" and verify_protocol(False) is None


def test_a_neighbour_on_the_approach_is_a_collision(can):
    """The twin simulates the straight approach: an object standing where the hand passes on the
    way in (clear of the robot at the pre-grasp) stops the grasp as it stops the execution."""
    alone = make_sim_robot(Scene(objects=(ObjectPlacement("pringles_can", (0.0, 0.0, can.rest_height + 0.001)),)))
    good = _power_grasp(alone, can)
    alone.close()
    palm_normal = Rotation.from_rotvec(good[3:6]).as_matrix()[:, 0]
    spot = -0.08 * palm_normal[:2] / np.linalg.norm(palm_normal[:2])  # 1.7 cm clear of the can
    block = objects.get("spam_can")  # turned to stand 50 mm deep along the approach
    yaw = np.arctan2(palm_normal[1], palm_normal[0]) + np.pi / 2
    robot = make_sim_robot(Scene(objects=(
        ObjectPlacement("pringles_can", (0.0, 0.0, can.rest_height + 0.001)),
        ObjectPlacement("spam_can", (float(spot[0]), float(spot[1]), block.rest_height + 0.001),
                        (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))))))
    twin = LiftTwin(robot, 0)
    q_pre, _, ok = (np.asarray(x) for x in grasp_joints(jnp.asarray(good[None]), robot.joint_positions(), robot.T_world_base,
                                                        PlannerConfig().pregrasp_distance))
    assert ok[0]
    twin.twin.reset(q_pre[0].astype(float), shift_bend(good[6:], -PREGRASP_MARGIN))
    assert not twin.twin.contacts(twin.twin.object_geoms(1))  # the robot at the pre-grasp is clear of the block
    assert all("obj1" not in a + b for a, b, _ in robot.contacts(robot.object_geoms(0)))  # the can is clear of it
    result = twin.run(good[None])
    assert result.cause.tolist() == ["collision"], result
    assert _executed(robot, good).cause == "collision"
    robot.close()


def test_the_twin_holds_as_long_as_the_execution():
    """The lift check judges the grasp after the execution's hold (a 1 s hold passed grasps that
    creep in the hand and drop 1.0-1.7 s into the execution's 2 s)."""
    import inspect

    twin_hold = inspect.signature(LiftTwin).parameters["hold"].default
    assert twin_hold == inspect.signature(execute_grasp).parameters["hold"].default == HOLD_TIME == 2.0


def test_the_planner_the_twin_and_the_executions_lift_alike():
    """One lift height: the planner checks the IK of the lift the execution and the twin perform
    (``sim.LIFT_HEIGHT``), and the robot-agnostic execution lifts and holds the same."""
    import inspect

    from edgs_jax.execution import execute_on_robot

    lifts = {"planner": PlannerConfig().lift,
             "twin": inspect.signature(LiftTwin).parameters["lift"].default,
             "sim": inspect.signature(execute_grasp).parameters["lift"].default,
             "robot": inspect.signature(execute_on_robot).parameters["lift"].default}
    assert set(lifts.values()) == {LIFT_HEIGHT} and LIFT_HEIGHT == 0.10, lifts
    assert inspect.signature(execute_on_robot).parameters["hold_s"].default == HOLD_TIME
