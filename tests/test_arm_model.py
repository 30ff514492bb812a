"""Planning capsules read from the MJCF against MuJoCo C's own geom poses."""

import jax.numpy as jnp
import mujoco
import numpy as np

from edgs_jax import robots
from edgs_jax.arm_model import ur5_capsules
from edgs_kernels.arm_collision import capsules_world

POSITION_TOLERANCE = 1e-5  # m (float32 closed-form FK against MuJoCo's float64 kinematics)


def test_capsule_ends_follow_mujoco_at_random_joints():
    m = mujoco.MjModel.from_xml_path(str(robots.model_path(robots.UR5_HAND_FILE)))
    d = mujoco.MjData(m)
    caps = ur5_capsules(with_hand=False)
    names = [m.geom(g).name for g in range(m.ngeom)
             if m.geom_bodyid[g] > 1 and m.body(int(m.geom_bodyid[g])).name.endswith("_link")]
    assert len(names) == len(caps.radius)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-3.0, 3.0, 6)
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        a, b = (np.asarray(x) for x in capsules_world(jnp.asarray(q, jnp.float32), jnp.eye(4, dtype=jnp.float32), caps))
        for k, name in enumerate(names):
            g = m.geom(name).id
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            half = m.geom_size[g, 1]
            ends = np.stack([d.geom_xpos[g] - half * axis, d.geom_xpos[g] + half * axis])
            np.testing.assert_allclose(np.stack([a[k], b[k]]), ends, atol=POSITION_TOLERANCE)
            assert np.isclose(caps.radius[k], m.geom_size[g, 0])


def test_hand_capsules_ride_on_the_flange_and_cover_the_hand():
    arm, full = ur5_capsules(with_hand=False), ur5_capsules(with_hand=True)
    extra = slice(len(arm.radius), None)
    assert np.all(full.frame_a[extra] == 6)
    # 4 palm boxes, 4 straight fingers, 4 thumb links.
    assert len(full.radius) - len(arm.radius) == 12
    # The palm box (half extents ~0.02 x 0.041 x 0.02) becomes a capsule containing its cross-section.
    assert full.radius[extra].max() >= 0.028 - 1e-3


def test_hand_capsules_contain_every_hand_geom_sample():
    """Points on the open hand's MJCF geoms (MuJoCo C) lie inside the planning capsules."""
    m = mujoco.MjModel.from_xml_path(str(robots.model_path(robots.UR5_HAND_FILE)))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    caps = ur5_capsules(with_hand=True)
    a, b = (np.asarray(x) for x in capsules_world(jnp.zeros(6, jnp.float32), jnp.eye(4, dtype=jnp.float32), caps))
    r = caps.radius
    hand_bodies = {m.body(i).name for i in range(m.nbody)} - {"world", "base", "shoulder_link", "upper_arm_link",
                                                             "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link"}
    for g in range(m.ngeom):
        if m.body(int(m.geom_bodyid[g])).name not in hand_bodies or m.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
            continue
        axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
        for s in np.linspace(-1, 1, 5):
            p = d.geom_xpos[g] + s * m.geom_size[g, 1] * axis
            t = np.clip(np.sum((p - a) * (b - a), 1) / np.maximum(np.sum((b - a) ** 2, 1), 1e-12), 0, 1)
            dist = np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1) - r
            assert dist.min() <= -m.geom_size[g, 0] + 2e-3, m.geom(g).name
