"""Shared machinery of the grasping experiments: one simulated grasp attempt, records, tables.

An attempt is the whole pipeline on a simulated UR5 + Inspire hand (MuJoCo
C): render the camera image from the same scene the robot stands in, take
the target's mask (the ground truth, or RERE's for a spoken/text request),
``plan_grasp`` from the depth image, time the planned joint path, execute it
(pre-shape, approach, close to h + squeeze, lift 10 cm, hold 2 s) and judge
it (``edgs_jax.sim.execute_grasp``). Failure causes: "no candidate" (no
force-closure candidate), "ik" (unreachable), "grounding" (the request did
not resolve to the target), "safety" (the timed trajectory broke the arm's
safety envelope), and the execution's "collision", "missed", "slip".

Records are appended to a JSON-lines file as they finish, so an interrupted
run resumes where it stopped (``--json`` path + ``.partial``).
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from edgs_jax import enable_compilation_cache  # noqa: E402  (sets XLA's log level before jax loads)

import numpy as np  # noqa: E402

from edgs_jax import objects  # noqa: E402
from edgs_jax.drivers.ur import SafetyEnvelope  # noqa: E402
from edgs_jax.errors import EdgsError, NoGraspError, SafetyEnvelopeError, UnreachableError  # noqa: E402
from edgs_jax.planner import PlannerConfig, plan_grasp  # noqa: E402
from edgs_jax.scene import ObjectPlacement, Scene, settle_scene  # noqa: E402,F401
from edgs_jax.sim import SimRobot, execute_grasp, joint_path  # noqa: E402

# The arm's safety envelope in simulation: the driver's, with the hand box
# cut to the palm (the fingers' table clearance is the planner's closing
# kernel's job, at the same tolerance).
PALM_BOX = ((-0.028, -0.041, 0.0), (0.028, 0.041, 0.128))
MAX_JOINT_SPEED = 1.0  # rad/s peak of the timed transfer (well under the UR5's 3.14)
APPROACH_TIME = 1.5  # s for the final straight approach
CAUSES = ("no candidate", "ik", "grounding", "safety", "collision", "missed", "slip")


@dataclass
class Attempt:
    """One grasp attempt (JSON-ready)."""

    key: str
    target: str
    success: bool
    cause: str
    seed: int
    epsilon: float | None = None
    lift_height: float | None = None
    plan_seconds: float | None = None
    wall_seconds: float = 0.0
    extra: dict = field(default_factory=dict)


def envelope(T_world_base: np.ndarray, max_penetration: float) -> SafetyEnvelope:
    return SafetyEnvelope(T_world_base=tuple(map(tuple, T_world_base)), hand_box=PALM_BOX,
                          min_height=-max_penetration)


def time_path(waypoints: np.ndarray, approach_index: int, period: float) -> np.ndarray:
    """Timed joint trajectory (T, 6): the transfer to the pre-grasp, then the approach, each rest to rest."""
    transfer, approach = waypoints[: approach_index], waypoints[approach_index - 1:]
    legs = []
    for path, minimum in ((transfer, 2.0), (approach, APPROACH_TIME)):
        travel = np.abs(np.diff(path, axis=0)).sum(axis=0).max()
        duration = max(minimum, 0.5 * np.pi * travel / MAX_JOINT_SPEED)
        u = np.linspace(0.0, 1.0, max(2, int(round(duration / period)) + 1))
        s = (0.5 - 0.5 * np.cos(np.pi * u)) * (len(path) - 1)
        lo = np.minimum(np.floor(s).astype(int), len(path) - 2)
        frac = (s - lo)[:, None]
        legs.append(path[lo] * (1 - frac) + path[lo + 1] * frac)
    return np.vstack([legs[0], legs[1][1:]])


def attempt(scene: Scene, target: int, key: str, seed: int, config: PlannerConfig, mask_fn=None) -> Attempt:
    """One grasp attempt on object ``target`` (index into ``scene.objects``).

    mask_fn: optional observation -> (mask, extra dict) (e.g. RERE on a
    request); default the ground-truth mask. Returns the attempt record;
    the robot (with the scene's final state) is returned by ``attempt_with_robot``.
    """
    record, robot = attempt_with_robot(scene, target, key, seed, config, mask_fn)
    robot.close()
    return record


def attempt_with_robot(scene, target, key, seed, config, mask_fn=None):
    t0 = time.perf_counter()
    name = scene.objects[target].name
    obj = objects.get(name, scene.objects[target].color)
    robot = SimRobot(scene)
    robot.envelope = envelope(robot.T_world_base, config.max_penetration)
    record = Attempt(key=key, target=name, success=False, cause="", seed=seed)
    try:
        obs = robot.render()
        if mask_fn is None:
            mask, extra = obs.segmentation == target + 1, {}
        else:
            mask, extra = mask_fn(obs)
        record.extra.update(extra)
        if mask is None:
            record.cause = "grounding"
            return record, robot
        plan = plan_grasp(obs.depth, obs.K, obs.T_world_camera, mask, mu=obj.mu,
                          q_current=robot.joint_positions(), T_world_base=robot.T_world_base,
                          config=config, seed=seed)
        record.epsilon, record.plan_seconds = plan.best_epsilon, plan.timings["total"]
        trajectory = time_path(plan.trajectory, plan.approach_index, robot.control_period)
        trajectory[0] = robot.joint_positions()
        result = execute_grasp(robot, trajectory, robot.control_period, plan.action[6:], target=target)
        record.success, record.cause, record.lift_height = result.success, result.cause, result.lift_height
        record.extra["collisions"] = [list(c) for c in result.collisions][:4]
    except NoGraspError as exc:
        record.cause, record.extra["error"] = "no candidate", str(exc)
    except UnreachableError as exc:
        record.cause, record.extra["error"] = "ik", str(exc)
    except SafetyEnvelopeError as exc:
        record.cause, record.extra["error"] = "safety", str(exc)
    except EdgsError as exc:
        record.cause, record.extra["error"] = type(exc).__name__, str(exc)
    finally:
        record.wall_seconds = time.perf_counter() - t0
    return record, robot


class Journal:
    """Attempt records in a JSON-lines file: resume skips keys already there."""

    def __init__(self, path: str | None):
        self.path = Path(path + ".partial") if path else None
        self.records: list[Attempt] = []
        if self.path and self.path.exists():
            for line in self.path.read_text().splitlines():
                if line.strip():
                    self.records.append(Attempt(**json.loads(line)))

    def done(self, key: str) -> bool:
        return any(r.key == key for r in self.records)

    def add(self, record: Attempt) -> None:
        self.records.append(record)
        if self.path:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a") as f:
                f.write(json.dumps(asdict(record)) + "\n")

    def finish(self, path: str | None, result: dict) -> None:
        if path:
            Path(path).write_text(json.dumps(result, indent=2))
            if self.path and self.path.exists():
                self.path.unlink()


def progress(i: int, n: int, record: Attempt, start: float) -> None:
    status = "ok" if record.success else (record.cause or "fail")
    eta = (time.perf_counter() - start) / max(i, 1) * (n - i)
    print(f"  [{i:3d}/{n}] {record.key:34s} {status:12s} ({record.wall_seconds:4.1f} s, eta {eta / 60:4.1f} min)",
          file=sys.stderr, flush=True)


def causes(records) -> dict:
    out = {c: 0 for c in CAUSES}
    for r in records:
        if not r.success:
            out[r.cause or "other"] = out.get(r.cause or "other", 0) + 1
    return {k: v for k, v in out.items() if v}


def rate(records) -> float:
    return float(np.mean([r.success for r in records])) if records else float("nan")


def upright(name: str, x: float, y: float, yaw: float, color=None) -> ObjectPlacement:
    """An object resting upright at (x, y) with a yaw (radians)."""
    obj = objects.get(name, color)
    z = -float(np.asarray(obj.mesh.vertices)[:, 2].min()) + 0.002
    return ObjectPlacement(name, (float(x), float(y), z), (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))),
                           color)


def setup() -> None:
    enable_compilation_cache()
