"""The clutter field (the rest of the scene) and the hand's clearance from it."""

import jax
import jax.numpy as jnp
import numpy as np

from edgs_jax import robots
from edgs_jax.tabletop_field import clutter_field
from edgs_kernels.clutter import approach_table_clearance, clutter_clearance
from edgs_kernels.hand import hand_qpos
from edgs_kernels.hand_points import points_in_hand
from edgs_kernels.kinematics import forward_kinematics
from edgs_kernels.hand_points import hand_points
from edgs_kernels.rotations import rotvec_to_mat
from edgs_kernels.sdf import sdf

HALF = np.array([0.03, 0.03, 0.05])  # a box of clutter resting on the table at CENTRE
CENTRE = np.array([0.1, 0.1, HALF[2]])


def _box_points(spacing=0.004):
    xs, ys = (np.arange(-h, h + 1e-9, spacing) for h in HALF[:2])
    return np.array([(x, y, 2 * HALF[2]) for x in xs for y in ys]) + CENTRE * np.array([1, 1, 0])


def test_field_of_a_box_and_of_nothing():
    field = clutter_field(_box_points(), CENTRE)
    voxel = float(field.voxel)
    far = np.array([[-0.3, -0.3, 0.1]])
    inside = CENTRE[None]
    assert float(sdf(field, jnp.asarray(inside))[0]) < 0
    assert float(sdf(field, jnp.asarray(far))[0]) > 0.3
    # 2 cm beside the box's side wall: about 2 cm away (within a voxel).
    beside = CENTRE + np.array([HALF[0] + 0.02, 0.0, 0.0])
    assert abs(float(sdf(field, jnp.asarray(beside[None]))[0]) - 0.02) < voxel
    empty = clutter_field(np.zeros((0, 3)), CENTRE)
    assert empty.values.shape == field.values.shape
    assert float(jnp.min(empty.values)) > 0.5


def test_hand_clearance_sees_the_box_on_the_approach_and_after_closing():
    hand = robots.inspire_hand()
    pts = hand_points(hand)
    field = clutter_field(_box_points(), CENTRE)
    fn = jax.jit(lambda pose, h_pre, h, a: clutter_clearance(hand, pts, field, pose, h_pre, h, a))
    f32 = jnp.float32
    open_h, closed_h = jnp.zeros(6, f32), jnp.full(6, 0.8, f32)
    far_pose = jnp.asarray([-0.2, -0.3, 0.3, 0.0, 0.0, 0.0], f32)
    assert float(fn(far_pose, open_h, closed_h, f32(0.08))) > 0.1
    # Palm facing +x, fingers up, the hand 4 cm behind the box: clear at the grasp,
    # but an 8 cm approach from -x starts inside the box... placed on the other side: hand at +x of it.
    pose = jnp.asarray([CENTRE[0] - HALF[0] - 0.06, CENTRE[1], 0.02, 0.0, 0.0, 0.0], f32)
    clear_short = float(fn(pose, open_h, open_h, f32(0.0)))
    assert clear_short > 0.0
    through = jnp.asarray([CENTRE[0] + HALF[0] + 0.01, CENTRE[1], 0.02, 0.0, 0.0, 0.0], f32)
    assert float(fn(through, open_h, open_h, f32(0.12))) < 0.0  # the approach sweeps through the box


def test_table_clearance_of_the_approach():
    hand = robots.inspire_hand()
    pts = hand_points(hand)
    f32 = jnp.float32
    open_h = jnp.zeros(6, f32)
    # Palm facing down, the approach from 8 cm higher: clear 10 cm above the table; 5 mm above it
    # the fingers' capsules (radius > 5 mm) reach into it. Exact against the lowest sample point.
    down = jnp.asarray([0.0, np.pi / 2, 0.0], f32)  # a quarter turn about y: the palm normal (hand x) -> -z
    assert float(rotvec_to_mat(down)[2, 0]) < -0.99
    fn = jax.jit(lambda pose: approach_table_clearance(hand, pts, pose, open_h, f32(0.08)))
    for height in (0.10, 0.005):
        pose = jnp.concatenate([jnp.asarray([0.0, 0.0, height], f32), down])
        local = np.asarray(points_in_hand(pts, *forward_kinematics(hand, hand_qpos(hand, open_h)),
                                          np.arange(len(pts.body))))
        world = local @ np.asarray(rotvec_to_mat(down)).T + np.array([0.0, 0.0, height])
        expected = float(np.min(world[:, 2] - np.asarray(pts.radius)))  # the grasp end is the lowest
        assert abs(float(fn(pose)) - expected) < 1e-6
    assert float(fn(jnp.concatenate([jnp.asarray([0.0, 0.0, 0.10], f32), down]))) > 0.0
    assert float(fn(jnp.concatenate([jnp.asarray([0.0, 0.0, 0.005], f32), down]))) < 0.0


def test_wrist_points_ride_on_the_wrist_geoms_at_any_arm_pose():
    import mujoco

    from edgs_jax.arm_model import wrist_points

    local, radius = wrist_points()
    assert len(local) >= 4 and np.all(radius > 0.03)
    m = mujoco.MjModel.from_xml_path(str(robots.model_path(robots.UR5_HAND_FILE)))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    names = [m.body(b).name.removeprefix("robot/") for b in range(m.nbody)]
    hand = names.index(robots.HAND_ROOT)
    wrist_geoms = [g for g in range(m.ngeom) if names[m.geom_bodyid[g]] in ("wrist_2_link", "wrist_3_link")]
    for _ in range(3):
        d.qpos[:6] = rng.uniform(-np.pi, np.pi, 6)
        mujoco.mj_kinematics(m, d)
        world = local @ d.xmat[hand].reshape(3, 3).T + d.xpos[hand]
        for p, r in zip(world, radius):
            # Each point lies on the axis of a wrist geom of its radius (within 1e-9 m).
            gaps = []
            for g in wrist_geoms:
                if abs(m.geom_size[g, 0] - r) > 1e-12:
                    continue
                axis, c, half = d.geom_xmat[g].reshape(3, 3)[:, 2], d.geom_xpos[g], m.geom_size[g, 1]
                t = np.clip((p - c) @ axis, -half, half)
                gaps.append(np.linalg.norm(p - (c + t * axis)))
            assert min(gaps) < 1e-9
