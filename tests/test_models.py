"""Our MJCF models: structure, masses, geometry against the public figures, coupling, native map."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from edgs_jax import kernels as K
from edgs_jax import robots
from edgs_jax.errors import ModelError

HAND_JOINTS = (
    "little_proximal_joint", "little_intermediate_joint", "ring_proximal_joint", "ring_intermediate_joint",
    "middle_proximal_joint", "middle_intermediate_joint", "index_proximal_joint", "index_intermediate_joint",
    "thumb_yaw_joint", "thumb_pitch_joint", "thumb_intermediate_joint", "thumb_distal_joint",
)  # fmt: skip
HAND_ACTUATORS = ("little", "ring", "middle", "index", "thumb_bend", "thumb_rotation")
DRIVER_JOINTS = ("little_proximal_joint", "ring_proximal_joint", "middle_proximal_joint", "index_proximal_joint",
                 "thumb_pitch_joint", "thumb_yaw_joint")  # fmt: skip
HAND_SITES = ("palm", "little_tip", "ring_tip", "middle_tip", "index_tip", "thumb_tip")
UR5_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
# Facts (dex-urdf right hand; UR5 CB3 DH table and masses).
HAND_MASS = 0.540  # kg, the commercial figure we chose (URDF links + actuator-laden palm)
URDF_LINK_MASS = {"little_proximal": 0.00424, "little_intermediate": 0.00360, "ring_intermediate": 0.00457,
                  "middle_intermediate": 0.00504, "index_intermediate": 0.00457, "thumb_base": 0.00189,
                  "thumb_proximal": 0.00661, "thumb_intermediate": 0.00378, "thumb_distal": 0.00334}  # fmt: skip
PALM_WIDTH = 0.081  # m
FLANGE_TO_MIDDLE_TIP = 0.217  # m
DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
DH_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
UR5_MASS = {"base": 4.0, "shoulder_link": 3.7, "upper_arm_link": 8.393, "forearm_link": 2.33,
            "wrist_1_link": 1.219, "wrist_2_link": 1.219, "wrist_3_link": 0.1879}  # fmt: skip
# dex-urdf FK of the fingertip frames (facts 1.5, hand_base_link coordinates, 0.1 mm rounding).
TIPS_OPEN = {"index": (-0.0031, -0.2137, -0.0290), "middle": (-0.0031, -0.2171, -0.0069),
             "ring": (-0.0029, -0.2135, 0.0163), "little": (-0.0029, -0.2037, 0.0387),
             "thumb": (-0.0438, -0.1186, -0.1127)}  # fmt: skip
TIPS_CLOSED = {"index": (-0.0379, -0.0928, -0.0247), "middle": (-0.0382, -0.0903, -0.0070),
               "ring": (-0.0379, -0.0929, 0.0100), "little": (-0.0367, -0.0994, 0.0277),
               "thumb": (-0.0205, -0.1514, -0.0204)}  # fmt: skip
DISTAL = {"index": "index_intermediate", "middle": "middle_intermediate", "ring": "ring_intermediate",
          "little": "little_intermediate", "thumb": "thumb_distal"}  # fmt: skip

TABLE_TOL = 2e-4  # m: the facts' table is rounded to 0.1 mm
DH_TOL = 1e-10  # m and rotation entries, float64
MASS_TOL = 1e-4  # kg
SIM_TOL = 1e-6  # rad, MuJoCo steady state vs hand_qpos
PINCH_TOL = 3e-3  # m, index and thumb pad sites at the best grid pinch
SEEDS = (0, 1, 2)

_hand_qpos = jax.jit(jax.vmap(K.hand_qpos, in_axes=(None, 0)))


def _mj(model):
    m = mujoco.MjModel.from_xml_path(model.mjcf_path)
    return m, mujoco.MjData(m)


def test_hand_structure():
    hand = robots.inspire_hand()
    m, _ = _mj(hand)
    assert hand.jnt_names == HAND_JOINTS and hand.nq == 12
    assert all(t == K.JointType.HINGE for t in hand.jnt_type)
    assert np.all(m.jnt_limited == 1)
    assert hand.actuator_names == HAND_ACTUATORS
    assert tuple(hand.jnt_names[j] for j in hand.actuator_jntid) == DRIVER_JOINTS
    np.testing.assert_array_equal(np.asarray(hand.actuator_ctrlrange), np.asarray(hand.jnt_range)[list(hand.actuator_jntid)])
    assert np.all(m.actuator_biastype == mujoco.mjtBias.mjBIAS_AFFINE)  # position servos
    np.testing.assert_array_equal(m.actuator_biasprm[:, 1], -m.actuator_gainprm[:, 0])
    assert hand.body_names[1] == "hand" and hand.body_parentid[1] == 0 and not hand.body_jntids[1]
    np.testing.assert_array_equal(np.asarray(hand.body_pos[1]), 0.0)
    np.testing.assert_array_equal(np.asarray(hand.body_quat[1]), [1, 0, 0, 0])
    assert set(HAND_SITES) <= set(hand.site_names)
    assert m.neq == 6 and np.all(m.eq_type == mujoco.mjtEq.mjEQ_JOINT)


def test_hand_geoms_and_contacts():
    hand = robots.inspire_hand()
    m, _ = _mj(hand)
    palm_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == hand.body_id("hand")]
    link_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != hand.body_id("hand")]
    assert all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX for g in palm_geoms)
    assert all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE for g in link_geoms)
    assert len(link_geoms) == 12  # one capsule per link
    assert np.all(m.geom_condim == 4) and np.all(m.geom_contype == 2) and np.all(m.geom_conaffinity == 1)
    pads = [m.geom(DISTAL[f]).id for f in DISTAL]
    assert np.all(m.geom_friction[pads, 0] >= 1.0)
    width = 2 * m.geom("palm").size[1]
    assert abs(width - PALM_WIDTH) < 0.05 * PALM_WIDTH


def test_hand_masses():
    hand = robots.inspire_hand()
    masses = dict(zip(hand.body_names, np.asarray(hand.body_mass)))
    assert abs(sum(masses.values()) - HAND_MASS) < MASS_TOL * 10
    for body, mass in URDF_LINK_MASS.items():
        assert abs(masses[body] - mass) < MASS_TOL, body
    m, _ = _mj(hand)
    assert np.all(m.body_gravcomp[1:] == 1.0)
    assert np.all(m.body_inertia[1:] > 0)


def _tip_end(m, d, finger):
    """Fingertip end (the URDF tip frame): distal link z at the capsule's end plus its radius."""
    g = m.geom(DISTAL[finger])
    b = g.bodyid[0]
    length = 2 * g.size[1] + g.size[0]
    return d.xpos[b] + d.xmat[b].reshape(3, 3) @ np.array([0.0, 0.0, length])


def _hand_frame(p_hand_base):
    """dex-urdf hand_base_link coordinates -> our hand frame: (x, y, z) -> (-x, -z, -y)."""
    x, y, z = p_hand_base
    return np.array([-x, -z, -y])


@pytest.mark.parametrize("pose", ["open", "closed"])
def test_fingertips_match_the_urdf_forward_kinematics(pose):
    hand = robots.inspire_hand()
    m, d = _mj(hand)
    if pose == "open":
        d.qpos[:] = 0.0  # the facts' table has every joint at 0
    else:
        d.qpos[:] = np.asarray(K.hand_qpos(hand, jnp.ones(6)))
    mujoco.mj_kinematics(m, d)
    table = TIPS_OPEN if pose == "open" else TIPS_CLOSED
    for finger, p in table.items():
        np.testing.assert_allclose(_tip_end(m, d, finger), _hand_frame(p), atol=TABLE_TOL, err_msg=finger)


def test_overall_length_and_palm_site():
    hand = robots.inspire_hand()
    m, d = _mj(hand)
    mujoco.mj_kinematics(m, d)
    middle = d.site("middle_tip").xpos
    assert abs(middle[2] - FLANGE_TO_MIDDLE_TIP) < 0.1 * FLANGE_TO_MIDDLE_TIP
    palm = d.site("palm").xpos
    box = m.geom("palm")
    assert abs(palm[0] - (box.pos[0] + box.size[0])) < 1e-9  # on the palmar face (+x)
    assert abs(palm[1]) < 1e-9 and abs(palm[2] - box.pos[2]) < 1e-9


def test_index_and_thumb_pads_meet_in_a_pinch():
    hand = robots.inspire_hand()
    m, d = _mj(hand)
    index_geom, thumb_geom = m.geom("index_intermediate").id, m.geom("thumb_distal").id
    fromto = np.zeros(6)
    best = (np.inf, None)
    grid = [(i, r, b) for i in np.linspace(0.4, 0.7, 16) for r in np.linspace(0.6, 1.0, 9) for b in np.linspace(0.3, 0.7, 9)]
    h = np.zeros((len(grid), 6))
    h[:, 3], h[:, 5], h[:, 4] = np.array(grid).T
    for hi, q in zip(h, np.asarray(_hand_qpos(hand, jnp.asarray(h)))):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        gap = np.linalg.norm(d.site("index_tip").xpos - d.site("thumb_tip").xpos)
        if gap < best[0]:
            best = (gap, hi)
    assert best[0] < PINCH_TOL, best
    d.qpos[:] = np.asarray(K.hand_qpos(hand, jnp.asarray(best[1])))
    mujoco.mj_kinematics(m, d)
    assert mujoco.mj_geomDistance(m, d, index_geom, thumb_geom, 0.05, fromto) < 1e-3  # the pads touch


@pytest.mark.parametrize("seed", SEEDS)
def test_hand_qpos_satisfies_the_equality_constraints(seed):
    hand = robots.inspire_hand()
    m, _ = _mj(hand)
    h = np.random.default_rng(seed).uniform(0, 1, size=(16, 6))
    qpos = np.asarray(_hand_qpos(hand, jnp.asarray(h)))
    for e in range(m.neq):
        q1 = qpos[:, m.jnt_qposadr[m.eq_obj1id[e]]] - m.qpos0[m.jnt_qposadr[m.eq_obj1id[e]]]
        x = qpos[:, m.jnt_qposadr[m.eq_obj2id[e]]] - m.qpos0[m.jnt_qposadr[m.eq_obj2id[e]]]
        np.testing.assert_allclose(q1, np.polyval(m.eq_data[e, 4::-1], x), atol=1e-12)
    lo, hi = m.actuator_ctrlrange.T
    np.testing.assert_allclose(qpos[:, m.jnt_qposadr[m.actuator_trnid[:, 0]]], lo + h * (hi - lo), atol=1e-12)
    assert np.all(qpos >= m.jnt_range[:, 0] - 1e-12) and np.all(qpos <= m.jnt_range[:, 1] + 1e-12)
    np.testing.assert_allclose(np.asarray(jax.vmap(K.hand_h_from_qpos, in_axes=(None, 0))(hand, jnp.asarray(qpos))), h, atol=1e-12)


@pytest.mark.parametrize("h", [np.zeros(6), np.ones(6), np.array([0.2, 0.9, 0.5, 0.7, 0.35, 0.6])])
def test_hand_qpos_is_mujocos_steady_state(h):
    """Servos at ctrl = lo + h (hi - lo), coupled joints by the equality constraints, after 3 s of simulation."""
    hand = robots.inspire_hand()
    m, d = _mj(hand)
    d.ctrl[:] = np.asarray(K.hand_ctrl(hand, jnp.asarray(h)))
    for _ in range(1500):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.qpos, np.asarray(K.hand_qpos(hand, jnp.asarray(h))), atol=SIM_TOL)


def test_native_command_round_trip():
    raw = np.arange(0, 1001)
    np.testing.assert_array_equal(np.asarray(K.hand_native_command(K.hand_h_from_native(jnp.asarray(raw)))), raw)
    h = np.random.default_rng(3).uniform(0, 1, 200)
    back = np.asarray(K.hand_h_from_native(K.hand_native_command(jnp.asarray(h))))
    assert np.abs(back - h).max() <= 0.5e-3 + 1e-12
    np.testing.assert_array_equal(np.asarray(K.hand_native_command(jnp.asarray([0.0, 1.0, -0.2, 1.3]))), [1000, 0, 1000, 0])
    assert K.hand_native_command(jnp.zeros(6)).dtype == jnp.int32


def test_hand_qpos_rejects_bad_h():
    hand = robots.inspire_hand()
    with pytest.raises(ValueError, match=r"h must have shape \(6,\)"):
        K.hand_qpos(hand, jnp.zeros(5))


def _dh_fk(q):
    """Standard DH: T06 = prod Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) (numpy, float64)."""
    T = np.eye(4)
    for qi, d, a, alpha in zip(q, DH_D, DH_A, DH_ALPHA):
        ct, st, ca, sa = np.cos(qi), np.sin(qi), np.cos(alpha), np.sin(alpha)
        T = T @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])
    return T


@pytest.mark.parametrize("name", ["ur5", "ur5_hand"])
def test_flange_site_is_dh_frame_6(name):
    model = robots.ur5() if name == "ur5" else robots.ur5_with_hand()
    m, d = _mj(model)
    q = np.random.default_rng(4).uniform(m.jnt_range[:6, 0], m.jnt_range[:6, 1], size=(50, 6))
    q[0] = 0.0
    for qi in q:
        d.qpos[:6] = qi
        mujoco.mj_kinematics(m, d)
        T = _dh_fk(qi)
        np.testing.assert_allclose(d.site("flange").xpos, T[:3, 3], atol=DH_TOL)
        np.testing.assert_allclose(d.site("flange").xmat.reshape(3, 3), T[:3, :3], atol=DH_TOL)
    np.testing.assert_allclose(_dh_fk(np.zeros(6))[:3, 3], [-0.81725, -0.19145, -0.00549], atol=1e-5)


def test_ur5_structure():
    arm = robots.ur5()
    m, _ = _mj(arm)
    assert arm.jnt_names == UR5_JOINTS and all(t == K.JointType.HINGE for t in arm.jnt_type)
    limits = np.asarray(arm.jnt_range)
    np.testing.assert_allclose(limits[[0, 1, 3, 4, 5]], np.tile([-2 * np.pi, 2 * np.pi], (5, 1)), atol=1e-12)
    np.testing.assert_allclose(limits[2], [-np.pi, np.pi], atol=1e-12)
    masses = dict(zip(arm.body_names, np.asarray(arm.body_mass)))
    for body, mass in UR5_MASS.items():
        assert abs(masses[body] - mass) < MASS_TOL, body
    assert arm.nu == 6 and tuple(arm.jnt_names[j] for j in arm.actuator_jntid) == UR5_JOINTS
    assert all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE for g in range(m.ngeom) if m.geom_bodyid[g] > 1)
    assert np.all(m.geom_contype == 2) and np.all(m.geom_conaffinity == 1)


def test_combined_model_mounts_the_hand_on_the_flange():
    both, hand = robots.ur5_with_hand(), robots.inspire_hand()
    m, d = _mj(both)
    mh, dh = _mj(hand)
    assert both.jnt_names == UR5_JOINTS + HAND_JOINTS
    assert both.actuator_names == ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3") + HAND_ACTUATORS
    assert m.neq == 6 and abs(m.body_subtreemass[m.body("hand").id] - HAND_MASS) < MASS_TOL * 10
    rng = np.random.default_rng(5)
    for _ in range(10):
        d.qpos[:] = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
        dh.qpos[:] = d.qpos[6:]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_kinematics(mh, dh)
        R = d.site("flange").xmat.reshape(3, 3)
        np.testing.assert_allclose(d.xpos[m.body("hand").id], d.site("flange").xpos, atol=1e-12)
        np.testing.assert_allclose(d.xmat[m.body("hand").id].reshape(3, 3), R, atol=1e-12)
        for site in HAND_SITES:  # the hand's own kinematics, carried by the flange
            np.testing.assert_allclose(d.site(site).xpos, d.site("flange").xpos + R @ dh.site(site).xpos, atol=1e-12)


def test_combined_file_is_generated_from_the_two_models():
    text = robots.model_path(robots.UR5_HAND_FILE).read_text()
    assert text == robots.compose_ur5_inspire_xml(), "run edgs_jax.robots.write_ur5_inspire_xml()"


def test_loaders_are_cached_and_name_their_file():
    assert robots.inspire_hand() is robots.inspire_hand()
    for model, name in [(robots.inspire_hand(), robots.HAND_FILE), (robots.ur5(), robots.UR5_FILE),
                        (robots.ur5_with_hand(), robots.UR5_HAND_FILE)]:  # fmt: skip
        assert model.mjcf_path.endswith(name)
    with pytest.raises(KeyError, match="no site named 'nose'"):
        robots.inspire_hand().site_id("nose")


_NONLINEAR_COUPLING = """
<mujoco><worldbody><body><joint name="a"/><geom size="0.1"/>
  <body><joint name="b"/><geom size="0.1"/></body></body></worldbody>
  <equality><joint joint1="b" joint2="a" polycoef="0 1 0.5 0 0"/></equality>
  <actuator><position joint="a" kp="1"/></actuator></mujoco>
"""


def test_bad_models_raise_model_error(tmp_path):
    with pytest.raises(ModelError, match="could not load"):
        robots.load_mjcf(tmp_path / "missing.xml")
    path = tmp_path / "nonlinear.xml"
    path.write_text(_NONLINEAR_COUPLING)
    with pytest.raises(ModelError, match="polycoef"):
        robots.load_mjcf(path)
