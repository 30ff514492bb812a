"""SimRobot: the Robot interface, validators shared with the real drivers, tracking, the hand, a grasp.

References: the UR5 closed-form FK kernel for the flange pose the MuJoCo
scene reports; the drivers' own validators for the errors; the hand's
commanded h for what the simulated hand reaches.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from edgs_jax import objects
from edgs_jax.drivers.interface import HandStatus, Robot, validate_hand_command, validate_trajectory
from edgs_jax.errors import DriverError, InputError, SafetyEnvelopeError
from edgs_jax.scene import ObjectPlacement, Scene
from edgs_jax.sim import HOME_Q, SimRobot, approach_path, execute_grasp, joint_path
from edgs_jax.verify import ProtocolSettings, build_verify_model, verify_candidates
from edgs_jax.verify.closing import power_grasp_action
from edgs_jax.verify.model import as_pose_matrix
from edgs_kernels.ur5 import ur5_fk

FK_TOL = 1e-6  # m / rotation-matrix entries: MuJoCo's flange site vs the DH kernel
TRACKING_TOL = 0.02  # rad: largest joint error while following a 2 s move
FINAL_TOL = 2e-3  # rad: joints after the trajectory's settle time
HAND_TOL = 0.02  # h units: an unobstructed hand at its target


def _scene(can):
    return Scene(objects=(ObjectPlacement("pringles_can", (0.0, 0.0, can.rest_height + 0.001)),))


@pytest.fixture(scope="module")
def can():
    return objects.get("pringles_can")


@pytest.fixture()
def robot(can):
    r = SimRobot(_scene(can))
    yield r
    r.close()


def test_implements_the_robot_interface(robot):
    assert isinstance(robot, Robot)
    np.testing.assert_allclose(robot.joint_positions(), HOME_Q)
    h, force, status = robot.hand_state()
    assert h.shape == force.shape == status.shape == (6,)


def test_flange_matches_the_fk_kernel(robot):
    T = robot.T_world_base @ np.asarray(ur5_fk(jnp.asarray(robot.joint_positions())))
    np.testing.assert_allclose(robot.site_pose("flange"), T, atol=FK_TOL)
    np.testing.assert_allclose(robot.hand_pose(), T, atol=FK_TOL)  # hand frame = flange frame


def test_follows_a_trajectory(robot):
    q0 = robot.joint_positions()
    q1 = q0 + np.array([0.3, 0.2, -0.25, 0.2, 0.3, -0.4])
    traj = joint_path(np.stack([q0, q1]), 2.0, robot.control_period)
    t0 = robot.time
    robot.follow_trajectory(traj, robot.control_period)
    assert robot.time - t0 == pytest.approx(2.0 + robot.settle_time, abs=2 * robot.model.opt.timestep)
    assert robot.last_tracking_error.max() < TRACKING_TOL
    np.testing.assert_allclose(robot.joint_positions(), q1, atol=FINAL_TOL)


def _same_error(call, reference):
    with pytest.raises(InputError) as ours:
        call()
    with pytest.raises(InputError) as theirs:
        reference()
    assert str(ours.value) == str(theirs.value)


def test_rejects_bad_commands_like_the_drivers(robot):
    for q, dt in ((np.zeros((3, 5)), 0.01), (np.zeros((3, 6)), -1.0), (np.full((2, 6), np.nan), 0.01)):
        _same_error(lambda: robot.follow_trajectory(q, dt), lambda: validate_trajectory(q, dt))
    bad_h = np.array([0.0, 0.0, 0.0, 0.0, 1.2, 0.0])
    _same_error(lambda: robot.set_hand(bad_h), lambda: validate_hand_command(bad_h))
    _same_error(lambda: robot.set_hand(np.zeros(6), speed=2.0), lambda: validate_hand_command(np.zeros(6), speed=2.0))
    q = np.repeat(robot.joint_positions()[None], 3, axis=0)
    with pytest.raises(InputError, match="controller period"):
        robot.follow_trajectory(q, 0.001)
    far = q + 0.05
    with pytest.raises(SafetyEnvelopeError, match="start_tolerance"):
        robot.follow_trajectory(far, 0.01)
    jump = q.copy()
    jump[-1, 0] += 0.5
    with pytest.raises(SafetyEnvelopeError, match="velocity|acceleration"):
        robot.follow_trajectory(jump, 0.01)
    assert robot.time == 0.0  # nothing ran


def test_set_hand_reaches_h(robot):
    h = np.array([0.6, 0.5, 0.4, 0.3, 0.5, 0.8])
    robot.set_hand(h)
    state = robot.wait_until_settled()
    np.testing.assert_allclose(state.h, h, atol=HAND_TOL)
    assert all(int(s) == HandStatus.POSITION_REACHED for s in state.status)
    robot.set_hand(np.array([np.nan, 0.0, np.nan, np.nan, np.nan, np.nan]))  # NaN keeps a target
    state = robot.wait_until_settled()
    np.testing.assert_allclose(state.h[[0, 1, 5]], [0.6, 0.0, 0.8], atol=HAND_TOL)


HOLD_DRIFT_TOL = 0.02  # rad: how far a self-locking DOF may give way under a load below its holding limit
GIVE_WAY = 0.1  # rad: a load above the limit (or a backdrivable servo) moves the DOF at least this far


def _pushed_open(robot, load_factor: float) -> float:
    """The index finger closed to h 0.5, then an opening torque of load_factor x its driving limit for 0.5 s:
    how far (rad) it gave way."""
    m, d = robot.model, robot.data
    act = m.actuator("robot/index").id
    joint = m.actuator_trnid[act, 0]
    robot.set_hand(np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0]))
    robot.wait_until_settled()
    before = float(d.qpos[m.jnt_qposadr[joint]])
    d.qfrc_applied[m.jnt_dofadr[joint]] = -load_factor * robot._hand_forcerange[3, 1]  # the driving limit
    robot.step(0.5)
    d.qfrc_applied[:] = 0.0
    return before - float(d.qpos[m.jnt_qposadr[joint]])


def test_hand_dofs_hold_against_a_load_like_lead_screws(can):
    """A load twice the driving limit does not drive a finger back (the RH56's screws); a plain servo gives
    way; a load over the holding limit moves it."""
    held = SimRobot(_scene(can))
    plain = SimRobot(_scene(can), hold_force_factor=1.0)
    try:
        assert abs(_pushed_open(held, 2.0)) < HOLD_DRIFT_TOL
        assert _pushed_open(plain, 2.0) > GIVE_WAY
        assert _pushed_open(held, 1.5 * held.hold_force_factor) > GIVE_WAY
    finally:
        held.close()
        plain.close()
    with pytest.raises(InputError, match="hold_force_factor"):
        SimRobot(_scene(can), hold_force_factor=0.5)


def test_closed_robot_refuses_commands(can):
    r = SimRobot(_scene(can))
    r.close()
    r.close()  # idempotent
    with pytest.raises(DriverError):
        r.set_hand(np.zeros(6))


def test_renders_the_scene(robot):
    obs = robot.render()
    assert obs.rgb.shape == (480, 640, 3) and obs.depth.shape == (480, 640)
    assert (obs.segmentation == 1).any()  # the can is in view


def _grasp_trajectory(robot, action):
    path, ok = approach_path(robot, action)
    assert ok
    return path


def test_known_good_grasp_lifts_the_can(robot, can):
    T_wo = as_pose_matrix(robot.object_poses()[0])
    vm = build_verify_model(can, can.mu, ProtocolSettings())
    action = power_grasp_action(vm, T_wo, axis=2, height=0.155, half_width=0.038)
    assert verify_candidates(action, can, T_wo).success[0]  # it also passes the verification protocol
    record = execute_grasp(robot, _grasp_trajectory(robot, action), robot.control_period, action[6:])
    assert record.success and record.cause == "", record
    assert record.lift_height > 0.08 and record.slip < 0.01 and record.contact_count > 0
    assert record.collisions == () and record.tracking_error < TRACKING_TOL


def test_grasp_that_closes_on_air_is_missed(robot, can):
    T_wo = as_pose_matrix(robot.object_poses()[0])
    vm = build_verify_model(can, can.mu, ProtocolSettings())
    action = power_grasp_action(vm, T_wo, axis=2, height=0.155, half_width=0.038)
    action[:3] += np.array([0.0, 0.0, 0.2])  # 20 cm above the can
    record = execute_grasp(robot, _grasp_trajectory(robot, action), robot.control_period, action[6:], hold=0.2)
    assert not record.success and record.cause == "missed"
    assert math.isclose(record.lift_height, 0.0, abs_tol=2e-3)


def test_the_simulated_envelope_lies_table_slack_below_the_planners_limit():
    from edgs_jax.execution import PALM_BOX, TABLE_SLACK, sim_envelope

    env = sim_envelope(np.eye(4), 0.003)
    assert env.min_height == pytest.approx(-(0.003 + TABLE_SLACK)) and env.hand_box == PALM_BOX
