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
RISE_AGREEMENT = 1e-6  # m, the twin's rise against the execution's for the same plan (same physics; the copied
# scene's poses agree to ~1e-9 m)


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


def _motion(robot, action, via=None):
    """Waypoints (W, 6) home -> [via] -> pre-grasp -> grasp of an action, and the approach index."""
    q_pre, q_grasp, ok = (np.asarray(x, float)[0] for x in grasp_joints(
        jnp.asarray(action[None]), robot.joint_positions(), robot.T_world_base, PlannerConfig().pregrasp_distance))
    assert ok
    q0 = robot.joint_positions()
    if via is None:
        return np.stack([q0, q_pre, q_grasp]), 2
    from scipy.interpolate import CubicSpline

    transfer = CubicSpline([0.0, 0.5, 1.0], np.stack([q0, via, q_pre]), bc_type="clamped")(np.linspace(0, 1, 61))
    return np.vstack([transfer, q_grasp]), len(transfer)  # a smooth transfer through via


def test_the_whole_planned_motion_matches_the_execution_of_that_plan(robot, can):
    """run_plan simulates the plan as execute_in_sim runs it, from the robot's joints at rest: the
    transfer too. A transfer that sweeps the hand through the can's place knocks it over in both,
    alike, where the lift check (which starts at the pre-grasp) passes the same grasp."""
    from types import SimpleNamespace

    from edgs_jax.execution import execute_in_sim

    good = _power_grasp(robot, can)
    q0 = robot.joint_positions().copy()
    waypoints, k = _motion(robot, good)
    inside = good.copy()
    inside[:3] += 0.06 * Rotation.from_rotvec(good[3:6]).as_matrix()[:, 0] + [0.0, 0.0, 0.05]  # palm in the can
    through = _motion(robot, inside)[0][2]  # grasp joints of that pose, on the way to the real pre-grasp
    swept, k_swept = _motion(robot, good, via=through)
    twin = LiftTwin(robot, 0)
    results = [twin.run_plan(w, i, good) for w, i in ((waypoints, k), (swept, k_swept))]
    assert twin.run(good[None]).success.tolist() == [True]  # the lift check does not see the transfer
    twin.close()
    executed = []
    for w, i in ((waypoints, k), (swept, k_swept)):
        robot.reset(q0)
        executed.append(execute_in_sim(robot, SimpleNamespace(trajectory=w, approach_index=i, action=good), 0))
    assert results[0].success.tolist() == [True] and executed[0].success
    assert executed[1].cause == "missed" and executed[1].approach_push > 0.1  # knocked away before the grasp
    assert results[1].cause.tolist() == [executed[1].cause], (results[1], executed[1])
    for r, e in zip(results, executed):
        assert abs(r.rise[0] - e.lift_height) < RISE_AGREEMENT, (r.rise, e.lift_height)


def test_the_path_protocol_gives_the_planner_a_path_check(robot, can):
    log = VerifierLog()
    assert sim_verifier(robot, 0, log, protocol="lift").path_check is None
    pull = sim_verifier(robot, 0, log, protocol="pull")  # DexGraspBench's pulls on the can where it stands
    above = _power_grasp(robot, can)
    above[2] += 0.2
    assert pull(np.stack([_power_grasp(robot, can), above])).tolist() == [True, False]
    assert pull.path_check is None and log.results.pop().backend == "c"
    verifier = sim_verifier(robot, 0, log, protocol="path")
    good = _power_grasp(robot, can)
    assert verifier(good[None]).tolist() == [True]
    assert verifier.path_check(*_motion(robot, good), good) is True
    assert [r.backend for r in log.results] == ["lift", "path"] and log.seconds > 0
    twin = LiftTwin(robot, 0)
    with pytest.raises(InputError, match="waypoints"):
        twin.run_plan(np.zeros((1, 6)), 1, good)
    with pytest.raises(InputError, match="approach_index"):
        twin.run_plan(np.zeros((3, 6)), 3, good)
    with pytest.raises(InputError, match="action"):
        twin.run_plan(np.zeros((3, 6)), 2, good[:6])


def test_a_request_with_the_path_protocol_executes_the_motion_its_twin_ran(robot, can):
    """run_request(verify="path"): the planner gets the twin's path check; the chosen motion passed it
    and the execution of that plan on the robot succeeds as the twin's did."""
    from edgs_jax.pipeline import run_request
    from edgs_kernels.stomp import StompConfig

    config = PlannerConfig(num_candidates=512, stomp=StompConfig(num_iterations=12, num_rollouts=8))
    obs = robot.render()
    result = run_request(obs, mask=obs.segmentation == 1, robot=robot, target=0, config=config, verify="path")
    plan = result.plan
    assert plan.path_verified is not None and plan.path_verified[plan.best] == 1, plan.path_verified
    assert result.execution.success and result.status == "success"
    ran = [r for r in result.verification.results if r.backend == "path"]
    assert len(ran) == int((plan.path_verified >= 0).sum())  # one logged twin run per motion checked
    assert result.timings["verify"] > 0
    from edgs_jax.report import plan_json

    assert plan_json(plan)["path_verified_top3"] == plan.path_verified.tolist()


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
