"""A plan run through the robot interface and judged by the simulated world (grasp, lift, transfer, hold;
touches by phase), on a known-good power grasp of a can (it passes the pull protocol too)."""

import types

import jax.numpy as jnp
import numpy as np
import pytest

from edgs_jax import objects
from edgs_jax.protocol import LIFT_HEIGHT, TRANSFER_DISTANCE
from edgs_jax.sim import ObjectPlacement, Scene
from edgs_jax.sim.execute import make_sim_robot, robot_mask, robot_touches
from edgs_jax.sim.world import LIFT_FRACTION, TRANSFER_FRACTION, RobotView, judged_execution
from edgs_jax.transforms import rotvec_to_mat
from edgs_jax.verify import ProtocolSettings, build_verify_model
from edgs_jax.verify.closing import power_grasp_action
from edgs_jax.verify.model import as_pose_matrix
from edgs_kernels.ur5 import ur5_ik_nearest

STANDOFF = 0.10  # m the plan's pre-grasp lies back along the palm normal


def _plan(robot, action):
    """A plan-like record: waypoints home -> pre-grasp -> grasp by the arm's nearest IK, the approach from
    the pre-grasp."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotvec_to_mat(action[3:6]), action[:3]
    T_pre = T.copy()
    T_pre[:3, 3] -= STANDOFF * T[:3, 0]
    q0 = robot.joint_positions()
    q_pre, ok1 = ur5_ik_nearest(jnp.asarray(np.linalg.solve(robot.T_world_base, T_pre)), jnp.asarray(q0))
    q_g, ok2 = ur5_ik_nearest(jnp.asarray(np.linalg.solve(robot.T_world_base, T)), q_pre)
    assert bool(ok1) and bool(ok2)
    return types.SimpleNamespace(action=np.asarray(action, float), approach_index=2,
                                 trajectory=np.stack([q0, np.asarray(q_pre, float), np.asarray(q_g, float)]))


def _world(extra=()):
    can = objects.get("pringles_can")
    scene = Scene(objects=(ObjectPlacement("pringles_can", (0.0, 0.0, can.rest_height + 0.001)), *extra))
    robot = make_sim_robot(scene)
    vm = build_verify_model(can, can.mu, ProtocolSettings())
    action = power_grasp_action(vm, as_pose_matrix(robot.object_poses()[0]), axis=2, height=0.155, half_width=0.038)
    return robot, action[0] if np.ndim(action) == 2 else action


def test_a_held_grasp_is_lifted_carried_and_held():
    robot, action = _world()
    try:
        record = judged_execution(robot, _plan(robot, action), 0)
    finally:
        robot.close()
    assert record.success and record.cause == "", record
    assert record.lift_height >= LIFT_FRACTION * LIFT_HEIGHT and record.carry >= TRANSFER_FRACTION * TRANSFER_DISTANCE
    assert list(record.phases) == ["pre-shape", "approach", "close", "lift", "transfer", "hold"]
    assert record.phases["lift"]["touching"] and record.phases["hold"]["rise"] >= LIFT_FRACTION * LIFT_HEIGHT
    assert not record.touches.get("approach") and record.knocked_off == ()


def test_closing_on_air_is_missed_and_a_neighbour_in_the_way_is_a_collision():
    robot, action = _world()
    high = action.copy()
    high[:3] += (0.0, 0.0, 0.2)  # 20 cm above the can
    try:
        record = judged_execution(robot, _plan(robot, high), 0)
    finally:
        robot.close()
    assert record.cause == "missed" and not record.phases["lift"]["touching"]
    # A block standing where the hand passes on its way in: the approach touches it.
    R = rotvec_to_mat(action[3:6])
    block = objects.get("wooden_block")
    where = action[:3] - 0.5 * STANDOFF * R[:, 0]
    robot, action = _world((ObjectPlacement("wooden_block", (float(where[0]), float(where[1]),
                                                              block.rest_height + 0.001)),))
    try:
        record = judged_execution(robot, _plan(robot, action), 0)
    finally:
        robot.close()
    assert record.cause == "collision" and any("obj1" in other for _, other in record.touches["approach"])


def test_the_view_shows_the_robot_and_nothing_of_the_scene():
    robot, _ = _world()
    try:
        view = RobotView(robot)
        assert np.array_equal(view.joint_positions(), robot.joint_positions())
        assert np.array_equal(view.T_world_base, robot.T_world_base)
        for name in ("built", "object_poses", "render", "model", "data", "contacts"):
            with pytest.raises(AttributeError):
                getattr(view, name)
    finally:
        robot.close()


def test_robot_touches_reads_the_contact_arrays_as_a_loop_over_contacts_would():
    rng = np.random.default_rng(3)
    robot_geoms = {2, 5, 7}
    for n in (0, 1, 40):
        g = rng.integers(0, 9, (n, 2))
        contact = types.SimpleNamespace(dist=rng.normal(0.0, 1e-3, n), geom1=g[:, 0], geom2=g[:, 1])
        expected = []
        for dist, g1, g2 in zip(contact.dist, g[:, 0].tolist(), g[:, 1].tolist()):
            if dist >= 0:
                continue
            if g2 in robot_geoms:
                g1, g2 = g2, g1
            if g1 in robot_geoms and g2 not in robot_geoms:
                expected.append((g1, g2))
        got = robot_touches(types.SimpleNamespace(contact=contact), robot_mask(types.SimpleNamespace(ngeom=9),
                                                                                robot_geoms))
        assert got == expected and (n < 40 or expected)
