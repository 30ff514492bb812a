"""One grasp request, stage by stage: hear -> ground -> plan (-> verify) -> execute.

    from edgs_jax.pipeline import make_sim_robot, run_request
    robot = make_sim_robot(scene)                             # the UR5 + hand in a table scene
    result = run_request(robot=robot, text="give me the red mug")
    result.status, result.plan.action, result.execution.success

The stages, each one function of this module and timed in ``result.timings``:

    voice    hear(text | audio | microphone, vocabulary)     -> Heard: T_orig, confidence
    rere     ground(T_orig, observation, segmenter)          -> EnrichResult: T_final, mask, mu | a question
    plan     plan_request(observation, mask, ...)            -> GraspPlan (DGCG + DGR)
    verify   sim_verifier(robot, target)                     -> the planner's verifier (simulation in the loop)
    execute  execute_in_sim(robot, plan, target)             -> ExecutionRecord (judged)
             execute_on_robot(robot, plan, T_world_base)     -> RobotExecution (any ``Robot``: real drivers)
             (both in ``edgs_jax.sim.execute``, re-exported here)

The observation is the caller's (a camera frame) or, given a ``SimRobot``,
rendered from the robot's own scene (through its sensor model), so the plan
is executed in the world it was made from. The system sees only what a
robot would (``sensed``): a simulated frame's ground-truth ids and the
renderer's robot pixels are dropped, and the robot's own pixels are masked
from its model at its joints (``perception.self_mask``). In simulation the
plan runs through the ``Robot`` interface as on the real arm
(``sim.world.judged_execution``) and the world judges it. Outcomes are
statuses, not exceptions (``STATUSES``): a clarification question, speech
not understood, no force-closure grasp, out of reach, a failed execution.
Bad input still raises ``InputError``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np

from edgs_jax.drivers.interface import Robot
from edgs_jax.errors import (
    DriverError,
    InputError,
    NoGraspError,
    NoSpeechError,
    RecognitionError,
    SafetyEnvelopeError,
    UnreachableError,
)
from edgs_jax.perception.camera import Observation, check_pose
from edgs_jax.planner import GraspPlan, PlannerConfig, plan_grasp
from edgs_jax.protocol import VERIFY_HELP, VERIFY_PROTOCOLS, Progress, default_base_pose  # noqa: F401  (re-exported)
from edgs_jax.sim.execute import (  # noqa: F401  (re-exported: the execution stage)
    APPROACH_TIME,
    MAX_JOINT_SPEED,
    PALM_BOX,
    TRANSFER_TIME,
    ExecutionRecord,
    RobotExecution,
    SimTrace,
    execute_in_sim,
    execute_on_robot,
    make_sim_robot,
    sim_envelope,
    time_path,
)
from edgs_jax.sim.robot import SimRobot
from edgs_jax.sim.world import judged_execution
from edgs_jax.transforms import quat_to_mat
from edgs_jax.verify.lift_twin import LiftTwin

TARGET_BOX_PADDING = 0.005  # m around an object's box when matching a mask to the scene's objects
MIN_TARGET_SHARE = 0.5  # share of the mask's points that must lie on the matched object
MAX_REQUEST_CHARS = 500  # a typed request is a sentence or two (RERE parses one object phrase): longer is refused
STATUSES = ("success", "executed", "planned", "clarification", "not_understood", "no_grasp", "unreachable",
            "execution_failed")

__all__ = ["STATUSES", "MAX_REQUEST_CHARS", "Heard", "perceive", "perceived_vocabulary", "RequestResult", "VerifierLog", "hear", "ground", "plan_request", "scene_target",
           "sim_verifier", "SimVerifier", "run_request", "make_sim_robot", "sim_envelope", "time_path",
           "execute_in_sim", "execute_on_robot", "SimTrace", "RobotExecution"]


def _quiet(stage: str, text: str) -> None:
    del stage, text


# ----------------------------------------------------------------------------- voice


@dataclass(frozen=True)
class Heard:
    """The request as text (T_orig): typed (``source`` "text") or recognised ("speech", with confidence)."""

    text: str
    source: str
    confidence: float | None = None
    audio: str | None = None
    speech_s: tuple[float, float] | None = None  # detected onset, offset in the audio
    timings: dict = field(default_factory=dict)


def hear(text: str | None = None, audio=None, vocabulary=None, microphone_s: float | None = None) -> Heard:
    """T_orig from ``text``, a WAV file ``audio`` or the microphone (listening ``microphone_s`` s).

    vocabulary: the scene's ``voice.Vocabulary`` (the recogniser's grammar);
    None: free recognition. Raises NoSpeechError, RecognitionError ("please
    repeat"), AudioDeviceError (no microphone), InputError (not a WAV).
    """
    given = [x is not None for x in (text, audio, microphone_s)]
    if sum(given) != 1:
        raise InputError("give exactly one request: text, an audio file or microphone seconds")
    if text is not None:
        if not str(text).strip():
            raise InputError("the request text is empty; say which object to grasp")
        if len(str(text)) > MAX_REQUEST_CHARS:
            raise InputError(f"the request text is {len(str(text))} characters; at most MAX_REQUEST_CHARS = "
                             f"{MAX_REQUEST_CHARS} (a sentence naming the object to grasp)")
        return Heard(text=str(text).strip(), source="text")
    from edgs_jax import voice

    t0 = time.perf_counter()
    source = voice.capture_microphone(microphone_s) if microphone_s is not None else audio
    rec = voice.recognize(source, vocabulary)
    cap = rec.capture
    timings = dict(rec.timings, total=time.perf_counter() - t0)
    return Heard(text=rec.text, source="speech", confidence=float(rec.confidence),
                 audio=None if audio is None else str(audio),
                 speech_s=None if cap is None else (float(cap.start_s), float(cap.stop_s)), timings=timings)


# ----------------------------------------------------------------------------- RERE


def ground(text: str, observation: Observation, segmenter=None, segments=None):
    """RERE: ``rere.enrich`` of T_orig on the observation -> ``EnrichResult`` (T_final, mask, mu or a question).

    segmenter: class-agnostic ``InstanceSegmenter`` (default
    ``GeometricSegmenter``; ``OracleSegmenter`` reads rendered ground truth).
    segments: RERE's attributes of the frame's segments from ``perceive`` (skips segmenting again).
    """
    from edgs_jax.rere import enrich

    return enrich(text, observation, segmenter=segmenter, segments=segments)


PERCEIVED_MIN_PROB = 0.2  # an object name a segment gives at least this probability joins the speech grammar
PERCEIVED_COLOR_PROB = 0.1  # and each colour word the segment gives at least this, bound to that name


def perceive(observation: Observation, segmenter=None) -> list:
    """RERE's view of a frame before any request: every segment's attributes (``rere.describe_segments``
    of the segmenter's masks; default ``GeometricSegmenter``)."""
    from edgs_jax.perception import GeometricSegmenter
    from edgs_jax.rere import describe_segments
    from edgs_jax.rere.calibrate import default_model

    masks = (segmenter or GeometricSegmenter()).segment(observation)
    return describe_segments(observation, masks, default_model()) if masks else []


def perceived_vocabulary(segments):
    """The speech grammar from what the camera sees, not from the scene's object list: each segment's
    likeliest object name and any other it gives at least ``PERCEIVED_MIN_PROB``, each bound to the
    colours (at least ``PERCEIVED_COLOR_PROB``), shape and material words RERE sees on that segment. No
    segment: the whole object set's names, unbound (a request can still be heard and answered "I can't
    see ...")."""
    from edgs_jax import objects
    from edgs_jax.voice import Vocabulary
    from edgs_jax.voice.vocabulary import MATERIAL_WORDS, SHAPE_WORDS

    words: dict[str, list[str]] = {}
    for seg in segments:
        probs = seg.instance_probs
        colours = [c for c, p in seg.color_probs.items() if p >= PERCEIVED_COLOR_PROB] or [seg.color]
        seen = [*colours, *SHAPE_WORDS.get(seg.shape, ()), *MATERIAL_WORDS.get(seg.material, ())]
        for name in [n for n in probs if n == seg.instance or probs[n] >= PERCEIVED_MIN_PROB]:
            words.setdefault(name, []).extend(seen)
    if not words:
        return Vocabulary.from_names(objects.names())
    known = set(objects.names())
    return Vocabulary(objects={n: tuple(objects.get(n).synonyms) if n in known else () for n in words},
                      attributes={n: tuple(dict.fromkeys(w)) for n, w in words.items()})


# ----------------------------------------------------------------------------- planning


def plan_request(observation: Observation, mask, *, mu=None, material=None, q_current=None, T_world_base=None,
                 config: PlannerConfig | None = None, seed: int = 0, verifier=None, path_check=None,
                 progress: Progress | None = None) -> GraspPlan:
    """``plan_grasp`` on an observation's depth image (the robot's own pixels left out: ``scene_depth``) and
    camera (see ``edgs_jax.planner.plan_grasp``)."""
    return plan_grasp(observation.scene_depth(), observation.K, observation.T_world_camera, mask, mu=mu, material=material,
                      q_current=q_current, T_world_base=T_world_base, config=config, seed=seed, verifier=verifier,
                      path_check=path_check, progress=progress)


def scene_target(robot: SimRobot, observation: Observation, mask) -> int:
    """Index of the scene object the target mask lies on (for judging an execution).

    The mask's pixels are lifted to the world with the observation's depth
    and camera, and counted inside each object's box (its mesh bounds in its
    own frame, padded ``TARGET_BOX_PADDING``) at its current pose; the object
    holding most of them wins. InputError when no object holds at least
    ``MIN_TARGET_SHARE`` of them (the images do not show this scene).
    """
    mask = np.asarray(mask, bool)
    if mask.shape != observation.shape:
        raise InputError(f"mask must be (H, W) = {observation.shape}, got {mask.shape}")
    points = observation.points_world()[mask & (observation.depth > 0)]
    if not len(points):
        raise InputError("the target mask covers no pixel with depth")
    poses = robot.object_poses()
    counts = []
    for obj, pose in zip(robot.built.objects, poses):
        R = quat_to_mat(pose[3:])
        local = (points - pose[:3]) @ R  # world -> object frame
        lo, hi = np.asarray(obj.mesh.bounds, float) + [[-TARGET_BOX_PADDING], [TARGET_BOX_PADDING]]
        counts.append(int(np.all((local >= lo) & (local <= hi), axis=1).sum()))
    if not counts:
        raise InputError("the scene holds no objects to execute a grasp on")
    best = int(np.argmax(counts))
    if counts[best] < MIN_TARGET_SHARE * len(points):
        name = robot.built.scene.objects[best].name
        raise InputError(f"the target mask matches no object of the scene: at most {counts[best]} of its "
                         f"{len(points)} points lie on one ({name}); do the images show this scene?")
    return best


@dataclass
class VerifierLog:
    """What a ``sim_verifier`` did: one ``VerifyResult`` per call, and the seconds spent."""

    results: list = field(default_factory=list)
    seconds: float = 0.0


def verify_protocol(verify) -> str | None:
    """The verification protocol ``run_request``'s ``verify`` names: None (off), "pull", "lift" or "path"
    (True is "pull"); a clear error for anything else."""
    if verify is None or verify is False:
        return None
    if verify is True:
        return "pull"
    if verify not in VERIFY_PROTOCOLS:
        raise InputError(f"verify must be False, True or one of {VERIFY_PROTOCOLS}, got {verify!r}")
    return verify


def sim_verifier(robot: SimRobot, target: int, log: VerifierLog | None = None, backend: str = "auto",
                 protocol: str = "pull", q_current=None, pregrasp_distance: float = PlannerConfig().pregrasp_distance):
    """The planner's ``verifier``: actions (k, 12) -> success (k,) on the target object at its current
    pose in the robot's scene (its own mesh, mass and friction); calls are kept in ``log``.

    protocol "pull": ``verify_candidates`` (DexGraspBench's test: the hand held in space, six pulls of
    10 m/s^2 x mass; ``backend`` picks MuJoCo C or MJX). "lift": ``verify.lift_twin.LiftTwin`` (a copy of the
    scene: the arm at the pre-grasp, then the execution's approach, close, lift and hold, with the IK
    branches the plan takes from ``q_current`` at ``pregrasp_distance``). "path": "lift", and the
    returned verifier's ``path_check`` (the planner's) simulates a planned motion whole in the same
    copy (``LiftTwin.run_plan``: from ``q_current``, transfer included); it is None otherwise.
    """
    return SimVerifier(robot, target, log, backend, verify_protocol(protocol), q_current, pregrasp_distance)


class SimVerifier:
    """What ``sim_verifier`` returns: callable actions (k, 12) -> success (k,) bool, and ``path_check``
    (waypoints (W, 6), approach_index, action (12,)) -> bool for the "path" protocol (else None)."""

    def __init__(self, robot, target, log, backend, protocol, q_current, pregrasp_distance):
        from edgs_jax.verify import verify_candidates

        self._pull = functools.partial(verify_candidates, obj=robot.built.objects[target],
                                       object_pose=robot.object_poses()[target].copy(), backend=backend)
        self.log = log
        self.twin = (LiftTwin(robot, target, q_current, pregrasp_distance=pregrasp_distance)
                     if protocol in ("lift", "path") else None)
        self.path_check = self._path if protocol == "path" else None

    def __call__(self, actions) -> np.ndarray:
        return self._logged(lambda: self.twin.run(actions) if self.twin is not None else self._pull(actions)).success

    def _path(self, waypoints, approach_index: int, action) -> bool:
        return bool(self._logged(lambda: self.twin.run_plan(waypoints, approach_index, action)).success[0])

    def _logged(self, run):
        t0 = time.perf_counter()
        result = run()
        if self.log is not None:
            self.log.results.append(result)
            self.log.seconds += time.perf_counter() - t0
        return result


# ----------------------------------------------------------------------------- the whole request


@dataclass(eq=False)
class RequestResult:
    """Everything one ``run_request`` produced; stages that did not run are None.

    status: one of ``STATUSES``; message: the question, the failure or "".
    heard: T_orig. enrichment: RERE's ``EnrichResult``. mask: (H, W) bool
    target mask planned on. mu, material: the friction used and its source
    class. plan: ``GraspPlan``. verification: ``VerifierLog`` (with
    ``verify``) or the ``verify.PerceivedVerifier`` (``verify_world="perceived"``). target: scene object index (simulation). execution:
    ``ExecutionRecord`` (simulation) or ``RobotExecution``. trace: body
    poses of the simulated execution (``record_sim``). timings: stage ->
    seconds ("render", "voice", "rere", "plan", "verify", "execute",
    "total"). error: the exception behind a failed status, if any.
    observation: the frame the system saw (``sensed``); truth: the simulated
    frame with its ground truth (for judging; None for a caller's frame).
    """

    status: str
    message: str
    observation: Observation | None
    heard: Heard | None = None
    enrichment: object | None = None
    mask: np.ndarray | None = None
    mu: float | None = None
    material: str | None = None
    plan: GraspPlan | None = None
    verification: VerifierLog | None = None
    target: int | None = None
    execution: ExecutionRecord | RobotExecution | None = None
    trace: SimTrace | None = None
    timings: dict = field(default_factory=dict)
    error: Exception | None = None
    truth: Observation | None = None

    @property
    def ok(self) -> bool:
        """The request reached its goal: planned (no execution asked), executed, or succeeded in simulation."""
        return self.status in ("success", "executed", "planned")


class _Stages:
    """Timing of the stages of one request (``timings`` is the result's)."""

    def __init__(self, timings: dict, progress: Progress):
        self.timings, self.progress = timings, progress
        self._start = time.perf_counter()

    def start(self, stage: str, text: str) -> float:
        self.progress(stage, text)
        return time.perf_counter()

    def done(self, stage: str, t0: float, minus: float = 0.0) -> None:
        self.timings[stage] = self.timings.get(stage, 0.0) + time.perf_counter() - t0 - minus

    def finish(self) -> None:
        self.timings["total"] = time.perf_counter() - self._start


def _outcome(result: RequestResult, status: str, message: str, error: Exception | None = None) -> RequestResult:
    result.status, result.message, result.error = status, message, error
    return result


def _control_period(robot: Robot) -> float:
    period = getattr(robot, "control_period", None) or getattr(getattr(robot, "arm", None), "control_period", None)
    if not period:
        raise InputError(f"{type(robot).__name__} has no control_period (nor an arm with one)")
    return float(period)


def _resolve_friction(result: RequestResult, mu, material) -> None:
    """mu: given > the given material's > RERE's (already in ``result``) > the planner's default."""
    from edgs_jax.planner.config import DEFAULT_MU
    from edgs_jax.rere import material_mu

    if mu is not None:
        result.mu, result.material = float(mu), None
    elif material is not None:
        result.mu, result.material = material_mu(material), material
    elif result.mu is None:
        result.mu = DEFAULT_MU


_SELF_MASKS: dict = {}  # T_world_base bytes -> SelfMask (its robot model, made once; rays hold no GL context)


def sensed(observation: Observation, robot=None, T_world_base=None) -> Observation:
    """What the system may see of a frame: no ground-truth ids or names, no renderer's robot pixels; the
    robot's own pixels from its model at its joints (``perception.self_mask``) where ``robot`` reports its
    joints and hand (the base pose: ``T_world_base``, else the robot's own, else the default)."""
    from dataclasses import replace

    from edgs_jax.perception.self_mask import SelfMask

    obs = replace(observation, segmentation=None, instance_names={}, robot_mask=None)
    if robot is None:
        return obs
    if T_world_base is None:
        T_world_base = getattr(robot, "T_world_base", None)
    T = np.asarray(default_base_pose() if T_world_base is None else T_world_base, float)
    key = T.tobytes()
    if key not in _SELF_MASKS:
        # Rays, not GL: a GL context kept across other renderers' lifetimes read back wrong depth once another
        # EGL context was freed (the whole frame masked); the rays cost ~50 ms a frame.
        _SELF_MASKS[key] = SelfMask(T, backend="raycast")
    return replace(obs, robot_mask=_SELF_MASKS[key].mask(obs, robot.joint_positions(), robot.hand_state().h))


def run_request(observation: Observation | None = None, *, text: str | None = None, audio=None,
                microphone_s: float | None = None, mask=None, robot: Robot | None = None, target: int | None = None,
                vocabulary=None, segmenter=None, mu: float | None = None, material: str | None = None,
                q_current=None, T_world_base=None, config: PlannerConfig = PlannerConfig(), seed: int = 0,
                verify: bool | str = False, verifier=None, path_check=None, execute: bool = True,
                record_sim: bool = False, progress: Progress | None = None, verify_world: str = "oracle",
                twin=None) -> RequestResult:
    """A grasp request end to end (see the module docstring); returns a ``RequestResult``.

    observation: the RGB-D frame; None renders one from ``robot`` (a
    ``SimRobot``). text / audio / microphone_s: the request (one of them),
    heard with ``vocabulary`` (a ``voice.Vocabulary``; "perceived": built from
    the segments RERE sees in the frame, ``perceived_vocabulary``). mask: (H, W) bool target mask: skips RERE.
    robot: a ``SimRobot`` (plans from its joints and base, executes in its
    scene and judges the grasp) or any other ``Robot`` (executes with
    ``execute_on_robot``; give ``T_world_base``). target: the scene object
    to judge (default: the one the mask lies on, ``scene_target``).
    segmenter: RERE's instance segmenter. mu / material: override the
    friction RERE read from the target's material class. verify: check the
    ranked candidates in simulation before the top 3 are taken (needs a
    ``SimRobot``): True or "pull", "lift" or "path" (``sim_verifier``: a copy of the TRUE scene, an
    upper bound). verify_world: "oracle" (that copy of the true scene, the default for ``verify``) or
    "perceived": ``verify.PerceivedVerifier``, a twin built from the sensed frame alone (the planner's
    completed target, the table plane, the neighbours from depth; RERE's mask, material and friction),
    K perturbed twins and a quorum (``twin``: a ``verify.TwinConfig``, default its defaults; ``verify``
    "lift" or "pull", when given, sets its protocol; "path" needs the true scene); no robot needed, and
    ``result.verification`` is the verifier itself (its ``results`` and ``seconds``). verifier /
    path_check: the planner's, given directly; not with ``verify``. execute: run the plan on
    ``robot``. record_sim: keep the simulated body poses (``result.trace``). progress: callable
    (stage, text) told when each stage starts.
    """
    stages = _Stages({}, progress or _quiet)
    sim = isinstance(robot, SimRobot)
    if T_world_base is not None:
        T_world_base = check_pose(T_world_base, "T_world_base")
    if execute and robot is not None and not sim:  # what executing needs, known before planning
        if T_world_base is None:
            raise InputError("executing on a real robot needs T_world_base (the arm's base in the world)")
        _control_period(robot)
    if observation is None:
        if not sim:
            raise InputError("give an observation (an RGB-D frame), or a SimRobot to render one from its scene")
        t0 = stages.start("render", "rendering the camera of the robot's scene")
        observation = robot.render()
        stages.done("render", t0)
    if not isinstance(observation, Observation):
        raise InputError(f"observation must be an edgs_jax Observation, got {type(observation).__name__}")
    if verify_world not in ("oracle", "perceived"):
        raise InputError(f"verify_world must be 'oracle' or 'perceived', got {verify_world!r}")
    perceived = verify_world == "perceived"
    if not perceived and twin is not None:
        raise InputError("twin (a TwinConfig) configures the perceived twin: give verify_world='perceived'")
    if perceived and (verifier is not None or path_check is not None):
        raise InputError("give either verify_world='perceived' or a verifier / path_check, not both")
    verify = verify_protocol(verify) if not perceived else _perceived_twin_config(verify, twin)
    if verify and not sim and not perceived:
        raise InputError("verification simulates the target object's model: it needs a SimRobot (a scene)")
    if verify and (verifier is not None or path_check is not None):
        raise InputError("give either verify (a simulation of the scene) or a verifier / path_check, not both")
    truth = observation if sim else None
    observation = sensed(observation, robot, T_world_base) if sim or robot is not None else observation
    result = RequestResult(status="planned", message="", observation=observation, timings=stages.timings,
                           truth=truth)
    asked = any(x is not None for x in (text, audio, microphone_s))
    if mask is None and not asked:
        raise InputError("give a request (text, audio or microphone) or a target mask")
    rere_frame = truth if (segmenter is not None and getattr(segmenter, "reads_ground_truth", False)
                           and truth is not None) else observation
    segments = None
    if isinstance(vocabulary, str):
        if vocabulary != "perceived":
            raise InputError(f"vocabulary must be a voice.Vocabulary, None or 'perceived', got {vocabulary!r}")
        vocabulary = None
        if text is None and asked:  # the grammar from what the camera sees, before listening
            t0 = stages.start("rere", "perceiving the table for the speech grammar")
            segments = perceive(rere_frame, segmenter)
            vocabulary = perceived_vocabulary(segments)
            stages.done("rere", t0)
    if asked:
        t0 = stages.start("voice", "listening" if text is None else "reading the request")
        try:
            result.heard = hear(text, audio, vocabulary, microphone_s)
        except (NoSpeechError, RecognitionError) as exc:
            stages.done("voice", t0)
            stages.finish()
            return _outcome(result, "not_understood", str(exc), exc)
        stages.done("voice", t0)
        stages.progress("voice", f"T_orig: {result.heard.text!r}")
    if mask is None:
        t0 = stages.start("rere", f"grounding {result.heard.text!r}")
        result.enrichment = e = ground(result.heard.text, rere_frame, segmenter, segments)
        stages.done("rere", t0)
        stages.progress("rere", f"T_final: {e.enriched!r}" if e.question is None else f"question: {e.question}")
        if e.question is not None:
            stages.finish()
            return _outcome(result, "clarification", e.question)
        mask, result.material, result.mu = e.mask, e.material, e.mu
    result.mask = np.asarray(mask)
    _resolve_friction(result, mu, material)
    _plan_stage(result, stages, robot, target, q_current, T_world_base, config, seed, verify, execute,
                (verifier, path_check))
    if result.plan is not None and execute and robot is not None:
        _execute_stage(result, stages, robot, T_world_base, record_sim)
    stages.finish()
    return result


def _perceived_twin_config(verify, twin):
    """The ``TwinConfig`` of a perceived-twin request: ``twin`` (default ``TwinConfig()``), its protocol
    set by ``verify`` where that names "lift" or "pull"."""
    from dataclasses import replace

    from edgs_jax.verify.perceived_api import TwinConfig

    config = TwinConfig() if twin is None else twin
    if not isinstance(config, TwinConfig):
        raise InputError(f"twin must be a verify.TwinConfig, got {type(config).__name__}")
    protocol = None if verify is None or verify is False else verify_protocol(verify)
    if protocol == "path":
        raise InputError("the perceived twin has no arm: the 'path' protocol simulates the whole motion in the "
                         "true scene (verify_world='oracle'); use 'lift' or 'pull'")
    return config if protocol is None else replace(config, protocol=protocol)


def _plan_stage(result, stages, robot, target, q_current, T_world_base, config, seed, verify, execute,
                given=(None, None)) -> None:
    sim = isinstance(robot, SimRobot)
    if robot is not None and q_current is None:
        q_current = robot.joint_positions()
    if T_world_base is None:
        T_world_base = getattr(robot, "T_world_base", None)
        T_world_base = default_base_pose() if T_world_base is None else T_world_base
    perceived = verify is not None and verify is not False and not isinstance(verify, str)  # a TwinConfig
    if sim and (target is not None or execute or (verify and not perceived)):  # the judge's: which scene object
        result.target = scene_target(robot, result.truth, result.mask) if target is None else int(target)
    verifier, path_check = given
    if perceived:
        from edgs_jax.planner.plan import planned_arm
        from edgs_jax.verify.perceived_api import PerceivedVerifier

        material = result.material or getattr(result.enrichment, "material", None)  # RERE's class: the density
        arm = planned_arm(T_world_base, q_current)[::-1]  # the arm the planner plans from (its home without a robot)
        result.verification = verifier = PerceivedVerifier(result.observation, result.mask, material, result.mu,
                                                           verify, config.field_nodes, arm=arm)
        path_check = None
    elif verify:
        result.verification = VerifierLog()
        verifier = sim_verifier(robot, result.target, result.verification, protocol=verify, q_current=q_current,
                                pregrasp_distance=config.pregrasp_distance)
    t0 = stages.start("plan", f"DGCG + DGR, {config.num_candidates} candidates")
    try:
        result.plan = plan_request(result.observation, result.mask, mu=result.mu, q_current=q_current,
                                   T_world_base=T_world_base, config=config, seed=seed, verifier=verifier,
                                   path_check=verifier.path_check if verify and not perceived else path_check,
                                   progress=stages.progress)
    except NoGraspError as exc:
        _outcome(result, "no_grasp", str(exc), exc)
    except UnreachableError as exc:
        _outcome(result, "unreachable", str(exc), exc)
    finally:
        if perceived:
            verifier.close()
    verify_s = result.verification.seconds if result.verification is not None else 0.0
    stages.done("plan", t0, minus=verify_s)
    if verify:
        stages.timings["verify"] = verify_s


def _execute_stage(result, stages, robot, T_world_base, record_sim) -> None:
    """The plan on the robot; whatever stops it is the result's status "execution_failed" with the cause
    (``execute_on_robot`` has stopped the robot by then). An interrupt is raised (the robot stopped too)."""
    sim = isinstance(robot, SimRobot)
    t0 = stages.start("execute", "simulated execution" if sim else f"executing on {type(robot).__name__}")
    try:
        if sim:
            result.trace = SimTrace(progress=stages.progress) if record_sim else None
            result.execution = rec = judged_execution(robot, result.plan, result.target, result.trace,
                                                      progress=stages.progress)
            message = rec.cause + (f": {rec.detail}" if rec.detail else "")
            _outcome(result, "success" if rec.success else "execution_failed", message)
        else:
            result.execution = execute_on_robot(robot, result.plan, T_world_base, _control_period(robot),
                                                progress=stages.progress)
            _outcome(result, "executed", "")
    except SafetyEnvelopeError as exc:
        _outcome(result, "execution_failed", f"safety: {exc}", exc)
    except UnreachableError as exc:
        _outcome(result, "execution_failed", f"ik: {exc}", exc)
    except DriverError as exc:
        _outcome(result, "execution_failed", f"driver: {exc}", exc)
    except Exception as exc:  # noqa: BLE001 - any other error mid-execution: the robot is stopped, the result kept
        _outcome(result, "execution_failed", f"{type(exc).__name__}: {exc}", exc)
    finally:
        stages.done("execute", t0)
