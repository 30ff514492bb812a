"""``verify_candidates``: the protocol of ``protocol.py`` on a batch of 12-D actions, on either backend.

Actions are in the world frame (``A = [p, rotvec, h]``, the pose of the
hand's root body and its six commands); the object sits at a known world
pose. Both are turned into the object's frame, where the scene is
simulated (``model.py``); the six pull directions stay world +-x, +-y,
+-z. Backends: ``"c"`` (MuJoCo C rollout, threads, float64), ``"mjx"``
(MJX, vmap, float32), ``"auto"`` (MJX when JAX's default backend is a GPU
or TPU, else MuJoCo C: on a CPU MuJoCo C is the faster one).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import jax
import numpy as np

from edgs_jax.errors import InputError
from edgs_jax.verify.backend_c import CRunner
from edgs_jax.verify.backend_mjx import mjx_runner
from edgs_jax.verify.model import (
    VerifyModel,
    as_pose_matrix,
    build_verify_model,
    check_actions,
    hand_poses_in_object,
    initial_qpos,
    penetration_depth,
)
from edgs_jax.verify.protocol import (
    DIRECTION_NAMES,
    STOPS,
    FailureCause,
    ProtocolSettings,
    first_failed_direction,
    hand_schedule,
    verdict,
)

BACKENDS = ("auto", "c", "mjx")


@dataclass(frozen=True, eq=False)
class VerifyResult:
    """Per-candidate verdicts of one ``verify_candidates`` call.

    success: (N,) bool. cause: (N,) int8 ``FailureCause`` codes.
    translation, rotation: (N, k) m / rad, the largest displacement and
    turn of the object over the hold checks of each pull direction (NaN
    where the candidate was not simulated because of penetration; on both
    backends a direction's maxima stop at the first check that breaks a
    threshold, so its value is the one that broke it; with ``stop`` "candidate"
    a failing candidate's other directions stop at that check too).
    penetration: (N,) m,
    deepest hand-object penetration at the grasp configuration.
    failed_direction: (N,) index of the first direction that broke a
    threshold (-1: none). stop: what a broken check stopped (``STOPS``).
    steps: physics steps simulated (environments x steps; MJX runs every
    environment to the end). seconds: wall time of the call.
    """

    success: np.ndarray
    cause: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    penetration: np.ndarray
    failed_direction: np.ndarray
    backend: str
    seconds: float
    settings: ProtocolSettings
    stop: str = "direction"
    steps: int = 0

    @property
    def causes(self) -> tuple[str, ...]:
        """Failure cause names per candidate ("NONE" where it passed)."""
        return tuple(FailureCause(int(c)).name for c in self.cause)

    @property
    def success_rate(self) -> float:
        """Fraction of candidates that passed."""
        return float(np.mean(self.success)) if len(self.success) else 0.0

    def records(self) -> list[dict]:
        """One JSON-ready dict per candidate."""
        names = DIRECTION_NAMES if self.translation.shape[1] == len(DIRECTION_NAMES) else None
        out = []
        for i in range(len(self.success)):
            out.append({
                "success": bool(self.success[i]), "cause": self.causes[i],
                "penetration_m": float(self.penetration[i]),
                "translation_m": _nan_none(self.translation[i]), "rotation_rad": _nan_none(self.rotation[i]),
                "failed_direction": (names[self.failed_direction[i]] if names and self.failed_direction[i] >= 0
                                     else int(self.failed_direction[i])),
            })
        return out


def _nan_none(x) -> list:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(x)]


def default_backend() -> str:
    """"mjx" when JAX's default backend is an accelerator, else "c" (MuJoCo C is faster on CPUs)."""
    return "mjx" if jax.default_backend() in ("gpu", "cuda", "rocm", "tpu") else "c"


@functools.lru_cache(maxsize=8)
def _c_runner(vm: VerifyModel, nthread: int | None) -> CRunner:
    return CRunner(vm, nthread)


def _run_c(vm, grasp_qpos, start_qpos, mocap_pos, mocap_quat, schedule, force_sim, nthread, stop):
    """(depth (N,), translation (N, k), rotation (N, k), steps) on MuJoCo C; penetrating candidates are not
    simulated."""
    settings, n, k = vm.settings, len(grasp_qpos), len(force_sim)
    depth = penetration_depth(vm, grasp_qpos, mocap_pos, mocap_quat)
    trans, rot = np.full((n, k), np.nan), np.full((n, k), np.nan)
    sim = np.flatnonzero(depth <= settings.max_penetration)
    runner = _c_runner(vm, nthread)
    before = runner.steps
    if len(sim):
        trans[sim], rot[sim] = runner.run(start_qpos[sim], mocap_pos[sim], mocap_quat[sim],
                                          tuple(s[sim] for s in schedule), settings, force_sim, stop)
    return depth, trans, rot, runner.steps - before


def _run_mjx(vm, grasp_qpos, start_qpos, mocap_pos, mocap_quat, schedule, force_sim, nthread, stop):
    """The same on MJX; every candidate is simulated (static shapes), penetrating ones reported as NaN."""
    del nthread
    runner = mjx_runner(vm)
    depth = runner.penetration(grasp_qpos, mocap_pos, mocap_quat)
    trans, rot = runner.run(start_qpos, mocap_pos, mocap_quat, schedule, vm.settings, force_sim, stop)
    deep = depth > vm.settings.max_penetration
    trans[deep], rot[deep] = np.nan, np.nan
    return depth, trans, rot, trans.size * (vm.settings.close_steps + vm.settings.hold_steps)


def verify_candidates(actions, obj, object_pose, mu: float | None = None, backend: str = "auto",
                      settings: ProtocolSettings | None = None, nthread: int | None = None,
                      stop: str = "direction") -> VerifyResult:
    """Simulated grasp success of candidates (DexGraspBench's protocol; see ``protocol.py``).

    actions: (N, 12) or (12,) world-frame actions [p (3) m, rotvec (3) rad,
    h (6) in [0, 1]] (pose of the hand's root body, then the grasp
    configuration). obj: an ``edgs_jax.objects`` model (``.parts``,
    ``.mass``, ``.inertia``, ``.mu``). object_pose: T_world_object as (4, 4),
    (7,) [x, y, z, qw, qx, qy, qz] or (pos, quat). mu: friction (default
    ``obj.mu``, its material's). backend: "auto", "c" or "mjx". settings:
    ``ProtocolSettings`` (default: the protocol's figures). nthread: MuJoCo
    C threads (default: all cores). stop: "direction" (each pull stops at its
    own broken check) or "candidate" (a broken check stops the candidate's
    every pull: the same success, fewer steps; ``protocol.py``).
    """
    start = time.perf_counter()
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if stop not in STOPS:
        raise InputError(f"stop must be one of {STOPS}, got {stop!r}")
    backend = default_backend() if backend == "auto" else backend
    settings = settings or ProtocolSettings()
    A = check_actions(actions)
    T_world_object = as_pose_matrix(object_pose)
    vm = build_verify_model(obj, float(obj.mu if mu is None else mu), settings)
    mocap_pos, mocap_quat = hand_poses_in_object(A, T_world_object)
    schedule = hand_schedule(A[:, 6:], settings)
    force_world = np.asarray(settings.directions, float) * settings.force_accel * vm.mass  # (k, 3) N
    force_sim = force_world @ T_world_object[:3, :3]  # into the object frame: R^T f, row-wise
    grasp_qpos, start_qpos = initial_qpos(vm, schedule[1]), initial_qpos(vm, schedule[0])
    run = _run_c if backend == "c" else _run_mjx
    depth, trans, rot, steps = run(vm, grasp_qpos, start_qpos, mocap_pos, mocap_quat, schedule, force_sim, nthread,
                                   stop)
    success, cause = verdict(trans, rot, depth, settings)
    return VerifyResult(success=success, cause=cause, translation=trans, rotation=rot, penetration=depth,
                        failed_direction=first_failed_direction(trans, rot, settings), backend=backend,
                        seconds=time.perf_counter() - start, settings=settings, stop=stop, steps=int(steps))
