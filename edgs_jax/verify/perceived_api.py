"""``PerceivedTwin``: the planner's verifier in a world built from the observation alone.

    twin = PerceivedTwin.from_observation(depth, K, T_world_camera, mask, target, material="plastic",
                                          arm=(q_current, T_world_base))
    success = twin(actions)          # (k, 12) world actions -> (k,) bool: held in >= quorum of K twins
    result = twin.run(actions)       # per-twin verdicts, causes, rises, pass counts

The world: ``perceived.perceived_scene`` (target body from the planner's
completed shape, table from the plane fit, neighbours from the depth image),
K twins of it (``TwinConfig.twins``; the first unperturbed, the others drawn
by ``perceived_model.sample_perturbations`` from ``seed``). Protocols:
"lift" (``perceived_protocol``: approach, close, lift, the transfer to the
execution's place pose, hold, judged as ``sim.world`` judges; the carry is the
arm's: its joints and base calibration, ``arm``, give the IK branches and paths), "pull" (DexGraspBench's six
pulls, ``verify_candidates``, on the perceived target alone, unperturbed),
"both" (a candidate must pass each). Backends: "c" (MuJoCo C rollout,
threads), "mjx" (MJX, vmap over candidates x twins), "auto" (MJX on an
accelerator, else C).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import trimesh

from edgs_jax.errors import InputError
from edgs_jax.verify.api import default_backend, verify_candidates
from edgs_jax.verify.model import check_actions
from edgs_jax.verify.perceived import PerceivedScene, perceived_scene
from edgs_jax.verify.perceived_c import LOST_TIME
from edgs_jax.verify.perceived_model import TwinSettings, sample_perturbations, twin_models
from edgs_jax.verify.perceived_protocol import CAUSE_NAMES, LiftCause, LiftSettings, carry_offsets, schedule, verdict

PROTOCOLS = ("lift", "pull", "both")


@dataclass(frozen=True)
class TwinConfig:
    """Settings of a ``PerceivedTwin``: twins K and quorum q (a candidate passes where it holds in at
    least q of the K; chosen on tuning seeds, ``experiments/twin_agreement.py``), the perturbations'
    seed, protocol ("lift", "pull", "both"), backend ("auto", "c", "mjx"), MuJoCo C threads (None:
    all cores) and its early stop of a dropped object (``perceived_c.LOST_TIME``; None: off), chunk (None:
    every candidate at once; n: in the given (ranked) order n at a time, stopping after the first n that
    hold one which passes, the rest not run), the twin's physics and the lift protocol's timeline."""

    twins: int = 4  # K and q chosen on tuning seeds (experiments/_trials.TWINS, QUORUM)
    quorum: int = 2
    seed: int = 0
    protocol: str = "lift"
    backend: str = "auto"
    nthread: int | None = None
    lost_time: float | None = LOST_TIME
    chunk: int | None = 1  # the first pass in rank order, as all at once finds it (experiments/README.md)
    physics: TwinSettings = field(default_factory=TwinSettings)
    lift: LiftSettings = field(default_factory=LiftSettings)

    def __post_init__(self):
        if self.twins < 1 or not 1 <= self.quorum <= self.twins:
            raise InputError(f"TwinConfig needs twins >= 1 and 1 <= quorum <= twins, got {self.twins}, {self.quorum}")
        if self.protocol not in PROTOCOLS:
            raise InputError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if self.backend not in ("auto", "c", "mjx"):
            raise InputError(f"backend must be 'auto', 'c' or 'mjx', got {self.backend!r}")
        if self.chunk is not None and self.chunk < 1:
            raise InputError(f"chunk must be None or >= 1 candidates, got {self.chunk}")


@dataclass(frozen=True, eq=False)
class TwinResult:
    """Verdicts of one ``PerceivedTwin.run`` on k actions and K twins.

    success: (k,) bool, the config's verdict; passes: (k,) twins that held it (lift); held: (k, K)
    bool; cause: (k, K) int8 ``perceived_protocol.LiftCause``; rise: (k, K) m (NaN where not lifted);
    carried: (k, K) m the object's horizontal travel (NaN where not lifted);
    pull: (k,) bool DexGraspBench's pulls on the perceived target (None unless asked for);
    seconds; backend.
    """

    success: np.ndarray
    passes: np.ndarray | None
    held: np.ndarray | None
    cause: np.ndarray | None
    rise: np.ndarray | None
    carried: np.ndarray | None
    pull: np.ndarray | None
    seconds: float
    backend: str

    def causes(self) -> list[list[str]]:
        """Cause names (k, K) ("" where it held)."""
        return [[CAUSE_NAMES[int(c)] for c in row] for row in self.cause] if self.cause is not None else []

    def records(self) -> list[dict]:
        """One JSON-ready dict per candidate: the verdict, the twins that held it, each twin's cause and
        rise (m, null where not lifted), the pulls' verdict where run."""
        causes = self.causes()
        out = []
        for i in range(len(self.success)):
            rec = {"success": bool(self.success[i])}
            if self.passes is not None:
                rec["twins_held"] = int(self.passes[i])
            if causes:
                rec["causes"] = causes[i]
            if self.rise is not None:
                rec["rise_m"] = [None if not np.isfinite(r) else float(r) for r in self.rise[i]]
                rec["carried_m"] = [None if not np.isfinite(r) else float(r) for r in self.carried[i]]
            if self.pull is not None:
                rec["pull"] = bool(self.pull[i])
            out.append(rec)
        return out


@dataclass(frozen=True, eq=False)
class PerceivedObject:
    """The perceived target as ``verify_candidates`` takes an object: its frame at the centre of mass
    (world axes), parts as trimesh hulls, mass, inertia, mu."""

    name: str
    parts: tuple
    mass: float
    inertia: np.ndarray
    mu: float


def perceived_object(scene: PerceivedScene) -> tuple[PerceivedObject, np.ndarray]:
    """(object, T_world_object (4, 4)) of the scene's target for the pull protocol."""
    b = scene.target
    parts = tuple(trimesh.convex.convex_hull(np.asarray(p) - b.com) for p in b.parts)
    T = np.eye(4)
    T[:3, 3] = b.com
    return PerceivedObject(name=f"perceived_{b.material}", parts=parts, mass=b.mass, inertia=b.inertia, mu=b.mu), T


class PerceivedTwin:
    """A verifier built from one observation (see the module docstring). scene: a ``PerceivedScene``;
    arm: (q_current (6,) rad, T_world_base (4, 4)), the arm's joints now and its base calibration (the
    carry's IK branches and paths; needed by the "lift" protocol)."""

    def __init__(self, scene: PerceivedScene, config: TwinConfig = TwinConfig(), arm=None):
        self.scene, self.config = scene, config
        self.arm = None if arm is None else _check_arm(arm)
        self.backend = default_backend() if config.backend == "auto" else config.backend
        self.perturbations = sample_perturbations(scene, config.twins, config.seed)
        self._runner = None
        self._pull = None

    @classmethod
    def from_observation(cls, depth, K, T_world_camera, mask, target, material: str | None = None,
                         mu: float | None = None, config: TwinConfig = TwinConfig(), arm=None) -> PerceivedTwin:
        """The twin of one observation: depth (H, W) m (the planner's, robot pixels removed), K (3, 3),
        T_world_camera (4, 4), the target mask (H, W) bool, the planner's ``dgcg.Target`` of it, RERE's
        material class and friction (see ``perceived.perceived_scene``), the arm (see the class)."""
        return cls(perceived_scene(depth, K, T_world_camera, mask, target, material, mu), config, arm)

    def _lift_runner(self):
        if self._runner is None:
            if self.backend == "c":
                from edgs_jax.verify.perceived_c import TwinRunnerC

                self._runner = TwinRunnerC(twin_models(self.scene, self.perturbations, self.config.physics),
                                           self.config.nthread, self.config.lost_time)
            else:
                from edgs_jax.verify.perceived_mjx import TwinRunnerMjx

                self._runner = TwinRunnerMjx(twin_models(self.scene, self.perturbations, self.config.physics,
                                                         sensors=False))
        return self._runner

    def close(self) -> None:
        if self._runner is not None and hasattr(self._runner, "close"):
            self._runner.close()
        self._runner = None

    def __call__(self, actions) -> np.ndarray:
        """success (k,) bool of actions (k, 12) world."""
        return self.run(actions).success

    def run(self, actions) -> TwinResult:
        """Every protocol the config names on actions (k, 12) world; see ``TwinResult``."""
        t0 = time.perf_counter()
        A = np.asarray(actions, dtype=np.float64)
        if A.ndim != 2 or A.shape[1] != 12:
            raise InputError(f"actions must be (k, 12) world actions, got shape {A.shape}")
        if len(A) == 0:
            empty = np.zeros(0, bool)
            return TwinResult(empty, None, None, None, None, None, None, 0.0, self.backend)
        A = check_actions(A)
        cfg, k = self.config, len(A)
        success = np.ones(k, bool)
        passes = held = cause = rise = carried = pull = None
        if cfg.protocol in ("lift", "both"):
            held, cause, rise, carried = self._lift(A)
            passes = held.sum(axis=1)
            success &= passes >= cfg.quorum
        if cfg.protocol in ("pull", "both"):
            if self._pull is None:
                self._pull = perceived_object(self.scene)
            obj, T = self._pull
            pull = verify_candidates(A, obj, T, backend=self.backend, nthread=cfg.nthread).success
            success &= pull
        return TwinResult(success=success, passes=passes, held=held, cause=cause, rise=rise, carried=carried,
                          pull=pull, seconds=time.perf_counter() - t0, backend=self.backend)

    def _lift(self, A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(held (k, K) bool, cause (k, K) int8, rise (k, K) m, carried (k, K) m) of the lift protocol on actions
        A (k, 12); the candidates the arm cannot carry (no IK) are not simulated, nor (``chunk``) those after the
        first chunk where one passes."""
        if self.arm is None:
            raise InputError("the lift protocol needs the arm (PerceivedTwin(..., arm=(q_current, T_world_base))): "
                             "the carry follows the arm's own IK branches and paths")
        from edgs_jax.verify.lift_twin import grasp_joints_fn

        cfg, (q_current, T_world_base) = self.config, self.arm
        _, q_grasp, ok = (np.asarray(x) for x in grasp_joints_fn(float(cfg.lift.pregrasp_distance))(
            np.asarray(A, np.float32), np.asarray(q_current, np.float32), np.asarray(T_world_base, np.float32)))
        carry, reachable = carry_offsets(q_grasp.astype(np.float64), T_world_base, cfg.lift, cfg.physics.timestep)
        run = np.flatnonzero(ok.astype(bool) & reachable)
        K = cfg.twins
        held, rise, carried = np.zeros((len(A), K), bool), np.full((len(A), K), np.nan), np.full((len(A), K), np.nan)
        cause = np.full((len(A), K), LiftCause.UNREACHABLE, np.int8)
        cause[run] = LiftCause.NOT_RUN
        for rows in np.split(run, np.arange(cfg.chunk, len(run), cfg.chunk)) if cfg.chunk else [run]:
            if not len(rows):
                continue
            obs = self._lift_runner().run(schedule(A[rows], carry[rows], cfg.lift, cfg.physics.timestep), cfg.lift)
            ok_run, why = verdict(obs["collided"], obs["touching_closed"], obs["rise"], obs["carried"],
                                  obs["touching_end"], cfg.lift)
            held[rows], cause[rows] = ok_run.reshape(-1, K), why.reshape(-1, K)
            rise[rows], carried[rows] = obs["rise"].reshape(-1, K), obs["carried"].reshape(-1, K)
            if cfg.chunk and (held[rows].sum(axis=1) >= cfg.quorum).any():
                break
        return held, cause, rise, carried


def _check_arm(arm) -> tuple[np.ndarray, np.ndarray]:
    """(q (6,), T (4, 4)) float64 of an ``arm`` pair, checked as the planner checks them (joints within the
    UR5's limits, a rigid base pose), or a clear error."""
    from edgs_jax.perception.camera import check_pose
    from edgs_jax.planner.checks import check_joints

    try:
        q, T = arm
    except (TypeError, ValueError) as exc:
        raise InputError(f"arm must be a pair (q_current (6,), T_world_base (4, 4)), got {arm!r}") from exc
    return check_joints(q, "arm's q_current"), check_pose(T, "arm's T_world_base")


class PerceivedVerifier:
    """The planner's ``verifier`` in the perceived world of one observation: actions (k, 12) -> (k,) bool.

    Built from what the system sees only: the observation's depth image (the robot's pixels removed,
    ``Observation.scene_depth``), its camera, the target mask (RERE's), the material class and friction
    after grounding, the arm's joints and base calibration (``arm``, as ``PerceivedTwin``). The planner's
    completed target (``dgcg.prepare_target`` with the planner's ``field_nodes``: the same field the
    planner builds from the same inputs) and the twin are made on the first call, so a plan that verifies
    nothing costs nothing. ``results`` keeps every ``TwinResult``; ``seconds`` the time spent (the first
    call's build included); ``path_check`` is None (the perceived twin has no arm model, only its carry:
    the "path" protocol needs the true scene).
    """

    path_check = None

    def __init__(self, observation, mask, material: str | None = None, mu: float | None = None,
                 config: TwinConfig = TwinConfig(), field_nodes: int = 40, arm=None):
        self.depth = np.asarray(observation.scene_depth(), dtype=np.float64)
        self.K, self.T_world_camera = np.asarray(observation.K), np.asarray(observation.T_world_camera)
        self.mask = np.asarray(mask, bool)
        self.material, self.mu, self.config, self.field_nodes = material, mu, config, int(field_nodes)
        self.arm = arm
        self.twin: PerceivedTwin | None = None
        self.results: list[TwinResult] = []
        self.seconds = 0.0

    def build(self) -> PerceivedTwin:
        """The twin (made once): the perceived scene of the observation and K perturbations of it."""
        if self.twin is None:
            from edgs_jax.dgcg import prepare_target

            target = prepare_target(self.depth, self.K, self.T_world_camera, self.mask, None, self.field_nodes)
            self.twin = PerceivedTwin.from_observation(self.depth, self.K, self.T_world_camera, target.mask, target,
                                                       self.material, self.mu, self.config, self.arm)
        return self.twin

    def __call__(self, actions) -> np.ndarray:
        t0 = time.perf_counter()
        result = self.build().run(actions)
        self.results.append(result)
        self.seconds += time.perf_counter() - t0
        return result.success

    def close(self) -> None:
        if self.twin is not None:
            self.twin.close()
