"""The perceived twin: verification in a world built from the observation alone (``verify.perceived_api``).

References: the true execution's verdicts on ``power_grasp_action``'s known good power grasp of the
chips can (it holds and is carried to the execution's place pose; the same grasp 20 cm higher closes
on air), the execution's own carry (``sim.execute.carry_paths``: the place pose's offset), the same
rollout with the twins run one at a time (a twin's verdict does not depend on the others in the
batch), the rollouts run to the end against those stopped once the object is dropped, MuJoCo C
against MJX on a fixed small batch, and the leak guard of ``test_protocol``: the true world corrupted
after the frame is rendered leaves every verdict of the twin (and the plan) unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from leak_guard import corrupt_truth

from edgs_jax import objects, pipeline
from edgs_jax.dgcg import prepare_target
from edgs_jax.errors import InputError
from edgs_jax.planner import PlannerConfig
from edgs_jax.protocol import CARRY_RISE, LIFT_HEIGHT, TRANSFER_DISTANCE
from edgs_jax.sim import ObjectPlacement, Scene, settle_scene
from edgs_jax.sim.execute import make_sim_robot
from edgs_jax.sim.sensor import D435
from edgs_jax.verify import ProtocolSettings, build_verify_model
from edgs_jax.verify.closing import power_grasp_action
from edgs_jax.verify.model import as_pose_matrix
from edgs_jax.verify.perceived import oracle_scene, perceived_scene
from edgs_jax.verify.perceived_api import PerceivedTwin, PerceivedVerifier, TwinConfig
from edgs_jax.verify.perceived_c import TwinRunnerC
from edgs_jax.verify.perceived_model import twin_models
from edgs_jax.verify.lift_twin import grasp_joints_fn
from edgs_jax.verify.perceived_protocol import LiftCause, LiftSettings, carry_offsets, schedule, verdict
from edgs_kernels.stomp import StompConfig
from experiments import _trials as T

MIN_BACKEND_AGREEMENT = 0.95  # share of (candidate, twin) verdicts MuJoCo C and MJX must share (issue 30)
AIR = 0.2  # m the known grasp is raised to close on air
PLACE_TOLERANCE = 1e-3  # m between the carry's end and the place pose (IK and forward kinematics agree)
CARRIED_TOLERANCE = 0.03  # m the carried object's travel may differ from the hand's (it sits in the hand)
FIELD_NODES = PlannerConfig().field_nodes
# The pipeline test plans as test_protocol does (its compiled programs are shared), in 2 twins.
CONFIG = PlannerConfig(num_candidates=1024, stomp=StompConfig(num_iterations=12, num_rollouts=8))
SMALL_TWIN = TwinConfig(twins=2, quorum=1, backend="c", nthread=1)


@pytest.fixture(scope="module")
def can_world():
    """(robot, sensed observation, mask, planner target, good action, air action) of the can alone."""
    can = objects.get("pringles_can")
    robot = make_sim_robot(Scene(objects=(ObjectPlacement("pringles_can", (0.0, 0.0, can.rest_height + 0.001)),)))
    frame = robot.render()
    mask = frame.segmentation == 1
    obs = pipeline.sensed(frame, robot)
    target = prepare_target(obs.scene_depth(), obs.K, obs.T_world_camera, mask, None, FIELD_NODES)
    good = power_grasp_action(build_verify_model(can, can.mu, ProtocolSettings()),
                              as_pose_matrix(robot.object_poses()[0]), axis=2, height=0.155, half_width=0.038)
    air = good.copy()
    air[2] += AIR
    yield robot, obs, mask, target, good, air
    robot.close()


def _scene(can_world):
    robot, obs, mask, target, _, _ = can_world
    return perceived_scene(obs.scene_depth(), obs.K, obs.T_world_camera, mask, target, "cardboard")


def _arm(can_world):
    robot = can_world[0]
    return robot.joint_positions(), robot.T_world_base


def _carry(can_world, actions, settings=LiftSettings(), timestep=SMALL_TWIN.physics.timestep):
    q, T = _arm(can_world)
    _, q_grasp, ok = (np.asarray(x, float) for x in grasp_joints_fn(settings.pregrasp_distance)(
        np.asarray(actions, np.float32), np.asarray(q, np.float32), np.asarray(T, np.float32)))
    assert ok.all()
    return carry_offsets(q_grasp, T, settings, timestep)


def test_the_known_grasp_holds_and_is_carried_to_the_place_pose_and_air_misses(can_world):
    _, _, _, _, good, air = can_world
    twin = PerceivedTwin(_scene(can_world), TwinConfig(twins=4, quorum=1, backend="c", chunk=None), arm=_arm(can_world))
    result = twin.run(np.stack([good, air]))
    twin.close()
    assert result.success.tolist() == [True, False]
    assert result.passes[0] >= 1 and result.passes[1] == 0
    assert np.all(result.cause[1] == LiftCause.MISSED)  # the closed hand touches nothing in any twin
    lifted, s = result.held[0], twin.config.lift
    assert np.all(result.rise[0, lifted] >= s.min_lift_fraction * s.lift)
    # The object went where the hand went: up and over to the execution's place pose, not just up.
    end = _carry(can_world, good[None])[0][0, -1]
    np.testing.assert_allclose(result.carried[0, lifted], np.linalg.norm(end[:2]), atol=CARRIED_TOLERANCE)
    np.testing.assert_allclose(result.rise[0, lifted], end[2], atol=CARRIED_TOLERANCE)


def test_the_carry_is_the_executions_lift_and_transfer_to_the_place_pose(can_world):
    good = can_world[4]
    offsets, ok = _carry(can_world, good[None])
    assert ok.all()
    end = offsets[0, -1]
    assert abs(np.linalg.norm(end[:2]) - TRANSFER_DISTANCE) < PLACE_TOLERANCE
    assert abs(end[2] - (LIFT_HEIGHT + CARRY_RISE)) < PLACE_TOLERANCE
    lift_only, _ = _carry(can_world, good[None], LiftSettings(transfer=0.0))
    assert np.linalg.norm(lift_only[0, -1, :2]) < PLACE_TOLERANCE
    assert abs(lift_only[0, -1, 2] - LIFT_HEIGHT) < PLACE_TOLERANCE
    assert offsets.shape[1] > lift_only.shape[1]  # the transfer takes its own steps


def test_an_object_lifted_but_not_carried_is_a_slip():
    s = LiftSettings()
    ones, rise = np.ones(2, bool), np.full(2, s.lift + CARRY_RISE)
    ok, cause = verdict(~ones, ones, rise, np.array([s.transfer, 0.0]), ones, s)
    assert ok.tolist() == [True, False] and cause[1] == LiftCause.SLIP


def test_stopping_a_dropped_object_early_keeps_every_verdict_and_chunks_stop_at_the_first_pass(can_world):
    _, _, _, _, good, air = can_world
    low, open_hand = good.copy(), good.copy()
    low[2] -= 0.02
    open_hand[6:11] *= 0.3
    actions = np.stack([air, good, low, open_hand])
    runs = {}
    every = dataclasses.replace(SMALL_TWIN, chunk=None)
    for name, cfg in (("end", dataclasses.replace(every, lost_time=None)), ("stop", every),
                      ("chunk", dataclasses.replace(SMALL_TWIN, chunk=1))):
        twin = PerceivedTwin(_scene(can_world), cfg, arm=_arm(can_world))
        runs[name] = twin.run(actions)
        twin.close()
    np.testing.assert_array_equal(runs["end"].cause, runs["stop"].cause)
    assert runs["end"].success[1] and not runs["end"].success[0]
    chunk = runs["chunk"]  # air fails, the good grasp passes, the last two are not run
    np.testing.assert_array_equal(chunk.cause[:2], runs["end"].cause[:2])
    assert np.all(chunk.cause[2:] == LiftCause.NOT_RUN) and not chunk.success[2:].any()


def test_a_twins_verdict_does_not_depend_on_the_others_in_the_batch(can_world):
    """Twins rolled out together give each one's verdict alone (each on MjData made for its own model)."""
    _, _, _, _, good, _ = can_world
    scene = _scene(can_world)
    cfg = SMALL_TWIN
    models = twin_models(scene, PerceivedTwin(scene, cfg).perturbations, cfg.physics)
    sched = schedule(good[None], _carry(can_world, good[None])[0], cfg.lift, cfg.physics.timestep)

    def run(ms):
        runner = TwinRunnerC(ms, 1)
        try:
            return runner.run(sched, cfg.lift)
        finally:
            runner.close()

    both = run(models)
    for k, m in enumerate(models):
        alone = run([m])
        for name in ("collided", "touching_closed", "touching_end"):
            assert both[name][k] == alone[name][0], name
        for name in ("rise", "carried"):
            np.testing.assert_array_equal(both[name][k], alone[name][0])


@pytest.mark.slow
def test_mujoco_c_and_mjx_agree_on_a_fixed_batch(can_world):
    """4 candidates x 2 twins of the true can's scene (``oracle_scene``: the backends apart from perception).
    Slow: MJX compiles the protocol's scan on a CPU for minutes (9 min on the shared 2-core machine)."""
    robot, _, _, _, good, air = can_world
    low, open_hand = good.copy(), good.copy()
    low[2] -= 0.02
    open_hand[6:11] *= 0.3
    actions = np.stack([good, air, low, open_hand])
    scene = oracle_scene(robot, 0)
    verdicts = {}
    for backend in ("c", "mjx"):
        twin = PerceivedTwin(scene, dataclasses.replace(SMALL_TWIN, backend=backend), arm=_arm(can_world))
        verdicts[backend] = twin.run(actions).held
        twin.close()
    agree = np.mean(verdicts["c"] == verdicts["mjx"])
    assert agree >= MIN_BACKEND_AGREEMENT, verdicts
    assert verdicts["c"][:, 0].tolist()[:2] == [True, False]  # the known grasp holds, air does not


def _request(scene, corrupt: bool, monkeypatch):
    robot = make_sim_robot(scene, CONFIG.max_penetration, sensor=D435, sensor_seed=7)
    frame = robot.render()  # the world renders; what follows is the system's part
    if corrupt:  # the true world the system must not read (as test_protocol's leak guard)
        corrupt_truth(robot, scene, monkeypatch)
    try:
        return pipeline.run_request(frame, text="give me the mug", robot=robot, config=CONFIG, seed=0, execute=False,
                                    verify_world="perceived", twin=SMALL_TWIN)
    finally:
        monkeypatch.undo()
        robot.close()


def test_run_request_plans_with_the_perceived_twin_that_never_reads_the_true_scene(monkeypatch):
    scene = settle_scene(Scene(objects=(T.upright("mug", 0.05, 0.0, 0.3), T.upright("banana", -0.05, 0.15, 1.0))))
    clean = _request(scene, False, monkeypatch)
    assert clean.status == "planned", clean.message
    v = clean.verification
    assert isinstance(v, PerceivedVerifier) and v.results and v.twin.scene.source == "perceived"
    assert clean.plan.verified is not None and len(clean.plan.verified) == CONFIG.verify_top
    assert "verify" in clean.timings
    corrupted = _request(scene, True, monkeypatch)
    assert corrupted.status == "planned"
    w = corrupted.verification
    assert w.twin.scene.target.mass == v.twin.scene.target.mass
    for a, b in zip(v.results, w.results):  # the same verdicts, twin by twin
        np.testing.assert_array_equal(a.held, b.held)
        np.testing.assert_array_equal(a.cause, b.cause)
    np.testing.assert_array_equal(clean.plan.verified, corrupted.plan.verified)
    np.testing.assert_array_equal(clean.plan.action, corrupted.plan.action)


def test_the_perceived_twin_refuses_what_it_cannot_run(can_world):
    robot, obs, mask, _, good, _ = can_world

    with pytest.raises(InputError, match="path"):
        pipeline.run_request(obs, mask=mask, robot=robot, verify="path", verify_world="perceived", execute=False)
    with pytest.raises(InputError, match="verify_world"):
        pipeline.run_request(obs, mask=mask, robot=robot, twin=SMALL_TWIN, execute=False)
    with pytest.raises(InputError, match="quorum"):
        TwinConfig(twins=2, quorum=3)
    with pytest.raises(InputError, match="chunk"):
        TwinConfig(chunk=0)
    with pytest.raises(InputError, match="arm"):
        PerceivedTwin(_scene(can_world), SMALL_TWIN).run(good[None])
    with pytest.raises(InputError, match="arm"):
        PerceivedTwin(_scene(can_world), SMALL_TWIN, arm=(np.zeros(5), np.eye(4)))
    assert isinstance(PerceivedVerifier(obs, mask), PerceivedVerifier)  # nothing is built before a call
