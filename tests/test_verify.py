"""Verification protocol: known grasps, a plain MuJoCo reference loop, MJX against MuJoCo C, bad input.

The known grasps are palm grasps of the Pringles can (``power_grasp_action``:
can axis along the hand's +y, palm 1 mm from the can, fingers closed to
first contact): the grasp itself, the same hand 15 cm back (closes on
air), and the hand 4 cm inside the can.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from edgs_jax import objects
from edgs_jax.errors import InputError
from edgs_jax.verify import (
    DIRECTIONS,
    FailureCause,
    ProtocolSettings,
    build_verify_model,
    close_on_object,
    finger_contacts,
    hand_poses_in_object,
    hand_schedule,
    verify_candidates,
)
from edgs_jax.verify.backend_mjx import mjx_runner
from edgs_jax.verify.closing import power_grasp_action
from edgs_jax.verify.model import as_pose_matrix, initial_qpos
from edgs_jax.verify.protocol import h_at_step, pose_change

# A short protocol for MJX on this CPU (same figures otherwise; both backends run it).
SHORT = ProtocolSettings(approach_steps=50, squeeze_steps=50, hold_steps=100)
REFERENCE_TRANSLATION_TOL = 2e-3  # m: rollout (cold solver start per segment) vs a plain mj_step loop
REFERENCE_ROTATION_TOL = math.radians(1.0)
FRAME_ROUNDOFF_TOL = 1e-4  # m: round-off of the world -> object frame change, grown by the contact dynamics
PENETRATION_TOL = 1e-4  # m: MJX's float32 convex collision depth vs MuJoCo C's
GOOD_MAX_TRANSLATION = 0.02  # m: the known grasp holds the can well inside the 5 cm threshold


@pytest.fixture(scope="module")
def can():
    return objects.get("pringles_can")


@pytest.fixture(scope="module")
def pose(can):
    yaw = 0.7
    return as_pose_matrix(np.array([0.1, -0.05, can.rest_height, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]))


@pytest.fixture(scope="module")
def grasps(can, pose):
    """(3, 12) world actions: good, far (15 cm back along the palm normal), penetrating (4 cm in)."""
    vm = build_verify_model(can, can.mu, ProtocolSettings())
    good = power_grasp_action(vm, pose, axis=2, height=0.155, half_width=0.038)
    far = good.copy()
    far[:3] -= 0.15 * (pose[:3, :3] @ np.array([1.0, 0.0, 0.0]))  # the palm faces object +x
    deep = power_grasp_action(vm, pose, axis=2, height=0.155, half_width=0.038, gap=-0.04)
    return np.stack([good, far, deep])


@pytest.fixture(scope="module")
def c_result(can, pose, grasps):
    return verify_candidates(grasps, can, pose, backend="c")


@pytest.fixture(scope="module")
def short_results(can, pose, grasps):
    """(MuJoCo C, MJX) on the short protocol; MJX compiles once here for the module."""
    return (verify_candidates(grasps, can, pose, backend="c", settings=SHORT),
            verify_candidates(grasps, can, pose, backend="mjx", settings=SHORT))


def test_known_good_grasp_passes(c_result):
    assert c_result.success[0] and c_result.cause[0] == FailureCause.NONE
    assert np.all(c_result.translation[0] < GOOD_MAX_TRANSLATION)
    assert c_result.failed_direction[0] == -1


def test_far_hand_fails_by_translation(c_result):
    assert not c_result.success[1] and c_result.causes[1] == "TRANSLATION"
    assert c_result.penetration[1] == 0.0
    assert np.all(c_result.translation[1] >= 0.05)  # nothing holds the can: every pull takes it away


def test_penetration_fails_without_simulation(c_result):
    assert c_result.causes[2] == "PENETRATION" and c_result.penetration[2] > 0.01
    assert np.all(np.isnan(c_result.translation[2]))


def _reference_protocol(vm, action, T_world_object, settings):
    """The protocol written plainly: per direction reset, close, pull, check (mj_step loop, early stop)."""
    m, d = vm.model, mujoco.MjData(vm.model)
    pos, quat = hand_poses_in_object(action[None], T_world_object)
    schedule = hand_schedule(action[None, 6:], settings)
    h = h_at_step(schedule, np.arange(settings.close_steps), settings)[0]
    lo, hi = m.actuator_ctrlrange.T
    force = DIRECTIONS * settings.force_accel * vm.mass @ T_world_object[:3, :3]
    trans, rot = np.zeros(len(force)), np.zeros(len(force))
    for i, f in enumerate(force):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = initial_qpos(vm, schedule[0])[0]
        d.mocap_pos[0], d.mocap_quat[0] = pos[0], quat[0]
        for hk in h:
            d.ctrl[:] = lo + hk * (hi - lo)
            mujoco.mj_step(m, d)
        d.xfrc_applied[vm.object_body, :3] = f
        for _ in range(settings.n_checks):
            for _ in range(settings.check_every):
                mujoco.mj_step(m, d)
            a = vm.object_qpos_adr
            t, r = pose_change(d.qpos[a:a + 3], d.qpos[a + 3:a + 7])
            trans[i], rot[i] = max(trans[i], t), max(rot[i], r)
            if t >= settings.max_translation or r >= settings.max_rotation:
                break
    return trans, rot


@pytest.mark.parametrize("which", [0, 1])
def test_rollout_matches_plain_step_loop(can, pose, grasps, c_result, which):
    vm = build_verify_model(can, can.mu, ProtocolSettings())
    trans, rot = _reference_protocol(vm, grasps[which], pose, ProtocolSettings())
    np.testing.assert_allclose(c_result.translation[which], trans, atol=REFERENCE_TRANSLATION_TOL)
    np.testing.assert_allclose(c_result.rotation[which], rot, atol=REFERENCE_ROTATION_TOL)


def test_mjx_agrees_with_mujoco_c(short_results):
    c, mjx = short_results
    assert c.success.tolist() == [True, False, False]
    assert mjx.backend == "mjx" and c.backend == "c"
    np.testing.assert_array_equal(mjx.success, c.success)
    np.testing.assert_array_equal(mjx.cause, c.cause)
    np.testing.assert_allclose(mjx.penetration, c.penetration, atol=PENETRATION_TOL)  # MJX vs C collision
    np.testing.assert_allclose(mjx.translation[0], c.translation[0], atol=REFERENCE_TRANSLATION_TOL)


def test_mjx_second_call_does_not_recompile(can, pose, grasps, short_results):
    runner = mjx_runner(build_verify_model(can, can.mu, SHORT))
    before = runner._segment._cache_size()
    again = verify_candidates(grasps, can, pose, backend="mjx", settings=SHORT)
    assert runner._segment._cache_size() == before
    np.testing.assert_array_equal(again.success, short_results[1].success)


def test_verdicts_do_not_depend_on_the_object_world_pose(can, pose, grasps, c_result):
    # The same grasp relative to the can, both shifted: the same physics in the object frame
    # (only round-off in the frame change differs).
    T2 = pose.copy()
    T2[:3, 3] += [0.2, 0.1, 0.0]
    A = grasps[:1].copy()
    A[0, :3] += [0.2, 0.1, 0.0]
    moved = verify_candidates(A, can, T2, backend="c")
    np.testing.assert_allclose(moved.translation[0], c_result.translation[0], atol=FRAME_ROUNDOFF_TOL)


def test_closing_stops_at_first_contact(can):
    vm = build_verify_model(can, can.mu, ProtocolSettings())
    pose = np.eye(4)
    A = power_grasp_action(vm, pose, axis=2, height=0.155, half_width=0.038)
    pos, quat = hand_poses_in_object(A[None], pose)
    touching, _ = finger_contacts(vm, pos[0], quat[0], A[6:])
    assert not touching.any()
    closer = A[6:].copy()
    closer[:5] = np.minimum(closer[:5] + 0.01, 1.0)
    touching, _ = finger_contacts(vm, pos[0], quat[0], closer)
    assert touching.all()
    np.testing.assert_array_equal(close_on_object(vm, pos[0], quat[0], A[11]), A[6:])


def test_hand_schedule_opens_and_squeezes_the_bending_dofs():
    s = ProtocolSettings()
    h = np.array([[0.5, 0.1, 0.95, 0.5, 0.5, 0.7]])
    pre, grasp, squeeze = hand_schedule(h, s)
    np.testing.assert_allclose(pre[0], [0.3, 0.0, 0.75, 0.3, 0.3, 0.7])
    np.testing.assert_allclose(squeeze[0], [0.6, 0.2, 1.0, 0.6, 0.6, 0.7])
    steps = h_at_step((pre, grasp, squeeze), np.array([-1, s.approach_steps - 1, s.close_steps - 1]), s)[0]
    np.testing.assert_allclose(steps, np.stack([pre[0], grasp[0], squeeze[0]]))


# Five sweep candidates on the soda can (object frame, object at the origin): two hold, two fail by translation in
# some directions only (one of them turns past 15 degrees before it moves 5 cm), one fails by rotation.
SODA_CAN_CANDIDATES = np.array([
    [-0.09234483540058136, 0.12475010752677917, -0.039048850536346436, 1.0811693668365479, 0.2803119719028473,
     0.10910723358392715, 0.29891306161880493, 0.20516306161880493, 0.11005435138940811, 0.10597826540470123,
     0.41576087474823, 0.9433833360671997],
    [-0.015838827937841415, -0.13317103683948517, 0.09390103816986084, -2.0363385677337646, -0.12443136423826218,
     0.319681853055954, 0.44021740555763245, 0.3804347813129425, 0.32472825050354004, 0.28125, 0.20108696818351746,
     0.9451212286949158],
    [0.012508021667599678, 0.11797062307596207, -0.053420066833496094, 0.6884813904762268, 0.023248743265867233,
     -0.9452213644981384, 0.4211956858634949, 0.30570656061172485, 0.395380437374115, 0.5176630616188049,
     0.44972825050354004, 0.8919640779495239],
    [-0.04247521236538887, -0.0985812395811081, -0.09335678815841675, -0.04736015200614929, 0.48090875148773193,
     1.498663306236267, 0.4076087176799774, 0.1616847813129425, 0.10597826540470123, 0.22146740555763245,
     0.64673912525177, 0.6036729216575623],
    [0.06796500086784363, 0.08158586919307709, 0.10596680641174316, 0.5301988124847412, -2.8221781253814697,
     0.6904975175857544, 0.55298912525177, 0.2554347813129425, 0.0937500074505806, 0.09239131212234497,
     0.10597826540470123, 0.8658207058906555],
])


def test_stopping_a_candidate_at_its_first_broken_check_keeps_every_verdict():
    """stop="candidate" (the sweep's) against the reference stop="direction" on a fixed batch."""
    soda = objects.get("soda_can")
    ref = verify_candidates(SODA_CAN_CANDIDATES, soda, np.eye(4), backend="c", nthread=1)
    fast = verify_candidates(SODA_CAN_CANDIDATES, soda, np.eye(4), backend="c", nthread=1, stop="candidate")
    assert fast.stop == "candidate" and ref.stop == "direction"
    assert ref.success.any() and not ref.success.all()  # the batch holds both outcomes
    np.testing.assert_array_equal(fast.success, ref.success)
    np.testing.assert_array_equal(fast.penetration, ref.penetration)
    held = ref.success
    np.testing.assert_array_equal(fast.translation[held], ref.translation[held])  # same physics, run to the end
    np.testing.assert_array_equal(fast.rotation[held], ref.rotation[held])
    # A failing candidate's pulls stop early: no maximum grows, the directions that broke first keep the
    # reference's figures, and some direction of the batch is cut short.
    failed = ~held
    assert np.all(fast.translation[failed] <= ref.translation[failed])
    assert np.all(fast.rotation[failed] <= ref.rotation[failed])
    s = ref.settings
    broken = (fast.translation >= s.max_translation) | (fast.rotation >= s.max_rotation)
    assert broken[failed].any(axis=1).all()
    np.testing.assert_array_equal(fast.translation[broken], ref.translation[broken])
    assert np.any(fast.translation[failed] < ref.translation[failed])
    # The cause is read where the candidate stopped: a grasp that turned too far before it moved too far is ROTATION.
    changed = fast.cause != ref.cause
    assert np.all(ref.cause[changed] == FailureCause.TRANSLATION)
    assert np.all(fast.cause[changed] == FailureCause.ROTATION)


def test_hand_joint_angles_of_a_batch_are_those_of_each_row():
    # The batch is padded to a power of two inside: no row may depend on the batch's size or padding.
    from edgs_jax.robots import hand_joint_angles

    h = np.random.default_rng(3).uniform(0.0, 1.0, (11, 6))
    rows = np.concatenate([hand_joint_angles(h[i:i + 1]) for i in range(len(h))])
    np.testing.assert_array_equal(hand_joint_angles(h), rows)
    assert hand_joint_angles(h[:0]).shape == (0, 12)


def test_stop_must_be_known(can, grasps):
    with pytest.raises(InputError, match="stop"):
        verify_candidates(grasps, can, np.eye(4), stop="object")


@pytest.mark.parametrize("bad, match", [
    (np.zeros((2, 11)), "shape"),
    (np.full((1, 12), np.nan), "not finite"),
    (np.concatenate([np.zeros(6), np.full(6, 1.5)])[None], "outside"),
    (np.zeros((0, 12)), "shape"),
])
def test_bad_actions_are_rejected(can, bad, match):
    with pytest.raises(InputError, match=match):
        verify_candidates(bad, can, np.eye(4))


def test_bad_arguments_are_rejected(can, grasps):
    with pytest.raises(InputError, match="backend"):
        verify_candidates(grasps, can, np.eye(4), backend="gpu")
    with pytest.raises(InputError, match="object_pose"):
        verify_candidates(grasps, can, np.eye(3))
    with pytest.raises(InputError, match="rotation"):
        verify_candidates(grasps, can, np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match="mu"):
        verify_candidates(grasps, can, np.eye(4), mu=-0.1)
    with pytest.raises(InputError, match="noslip"):
        verify_candidates(grasps, can, np.eye(4), backend="mjx", settings=ProtocolSettings(noslip_iterations=2))


@pytest.mark.parametrize("field, value", [("hold_steps", 120), ("timestep", 0.0), ("squeeze_delta", 1.5),
                                          ("directions", ((1.0, 1.0, 0.0),)), ("approach_steps", 0)])
def test_bad_settings_are_rejected(field, value):
    with pytest.raises(InputError, match=field if field != "directions" else "unit"):
        ProtocolSettings(**{field: value})


def test_records_are_json_ready(c_result):
    import json

    records = c_result.records()
    json.dumps(records)
    assert records[0]["success"] and records[2]["cause"] == "PENETRATION" and records[2]["translation_m"][0] is None
    assert records[1]["failed_direction"] == "-x"
