"""The verification protocol: settings, the six pull directions, the hand schedule, the verdict.

DexGraspBench's simulated-success test (``fc_mocap``), ported to our hand:

1. The hand's root body is a mocap body held at the candidate pose; the
   object is a free body at its known pose; gravity is off.
2. The fingers start at the pre-grasp shape ``h_pre`` and the position
   servos are driven linearly ``h_pre -> h`` over ``approach_steps``, then
   ``h -> h_squeeze`` over ``squeeze_steps`` (two linear stages, as the
   benchmark does).
3. An external force ``force_accel * mass`` (N) pulls at the object's centre
   of mass along one of world +x, -x, +y, -y, +z, -z for ``hold_steps``
   steps (2 s) with the servos at ``h_squeeze``; every direction starts from
   the same initial state (the scene is reset between directions).
4. Success: in every direction, at every check (every ``check_every``
   steps of the hold), the object's centre of mass stays within
   ``max_translation`` of its initial position and its orientation within
   ``max_rotation`` of its initial orientation (the palm does not move, so
   this is also relative to the palm). A grasp whose hand penetrates the
   object by more than ``max_penetration`` at the grasp configuration
   (hand at ``h``, object at its initial pose) fails without simulation.

Hand shapes: ``h`` is the grasp (contact) configuration of the 12-D action.
The five bending DOFs (little, ring, middle, index, thumb bend) open by
``pregrasp_margin`` for ``h_pre`` and close by ``squeeze_delta`` for
``h_squeeze`` (clipped to [0, 1]); the thumb rotation stays at its ``h``
value in every stage (squeezing it would swing the thumb sideways, not into
the object).

Deviations from DexGraspBench (main branch), all chosen so that MJX and
MuJoCo C run the same physics:

- ``noslip_iterations = 0`` (DexGraspBench: 2): MJX has no noslip solver.
- Object mass and friction are the object's own (DexGraspBench: 0.1 kg and
  mu 0.6 for every object); torsional friction 0.02 as there.
- The hand's servo gains are our MJCF's (kp 5, thumb bend 10; DexGraspBench
  also uses kp 5).
- Penetration is measured at the grasp configuration (DexGraspBench checks
  the pre-grasp keyframe before simulating and reports the grasp's).
- Newton solver capped at 20 iterations / 20 line-search iterations
  (MuJoCo's defaults 100 / 50) and tolerance 1e-6 (1e-8), for MJX's sake;
  MuJoCo C's verdicts are unchanged by the caps (measured).
- The hand's closing runs once per candidate and each direction starts
  from its end state: the same as resetting and closing again, since the
  closing has no external force and the physics is deterministic.

Stopping (``STOPS``): the directions run side by side and each stops at
its first check that breaks a threshold ("direction": every direction's
maxima are complete). With "candidate" a broken check stops every
direction of its candidate, as DexGraspBench's loop stops at the first
failed direction: the verdict (success) is the same, the other directions'
maxima are those up to that check, and the cause and failed direction are
read from the directions that broke there.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from edgs_jax.errors import InputError
from edgs_jax import protocol
from edgs_jax.protocol import ACTION_DIM, shift_bend  # noqa: F401  (the shared definitions, re-exported)

# World pull directions, in DexGraspBench's order: -x, +x, -y, +y, -z, +z.
DIRECTIONS = np.array(
    [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]
)
DIRECTION_NAMES = ("-x", "+x", "-y", "+y", "-z", "+z")
BEND_DOFS = np.asarray(protocol.BEND_DOFS)  # the bending DOFs as an index array
N_DIRECTIONS = len(DIRECTION_NAMES)
STOPS = ("direction", "candidate")  # what a broken check stops (module docstring)


class FailureCause(enum.IntEnum):
    """Why a candidate failed (``NONE``: it passed)."""

    NONE = 0
    PENETRATION = 1  # hand inside the object by more than max_penetration at the grasp configuration
    TRANSLATION = 2  # the object moved more than max_translation in some direction
    ROTATION = 3  # the object turned more than max_rotation (and moved less than max_translation)
    UNSTABLE = 4  # the simulation produced a non-finite state


@dataclass(frozen=True)
class ProtocolSettings:
    """Every figure of the protocol (see the module docstring). Times in steps of ``timestep`` s."""

    timestep: float = 0.004
    impratio: float = 10.0
    noslip_iterations: int = 0
    # Newton solver caps (MuJoCo's defaults: 100 / 50). With 20 / 20, MuJoCo C's verdicts on 64 perturbed
    # grasps equal those at 100 / 50 (displacements within 1e-5 m); 10 line-search iterations are too few
    # (elliptic cones, impratio 10). Lower caps matter to MJX, whose batched while-loops run to the
    # slowest environment.
    solver_iterations: int = 20
    solver_ls_iterations: int = 20
    solver_tolerance: float = 1e-6  # MJX runs in float32: 1e-8 (MuJoCo's default) is out of its reach
    mjx_max_contacts: int = 24  # MJX keeps the deepest this many contacts (MuJoCo C has no budget)
    torsional_friction: float = 0.02
    pregrasp_margin: float = 0.2
    squeeze_delta: float = 0.1
    approach_steps: int = 100
    squeeze_steps: int = 100
    hold_steps: int = 500
    check_every: int = 50
    force_accel: float = 10.0  # m/s^2; the pull is force_accel * mass newtons
    max_translation: float = 0.05
    max_rotation: float = math.radians(15.0)
    max_penetration: float = 0.01
    directions: tuple = field(default=tuple(map(tuple, DIRECTIONS)))

    def __post_init__(self):
        positive = ("timestep", "impratio", "force_accel", "max_translation", "max_rotation", "max_penetration",
                "solver_tolerance")
        for name in positive:
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise InputError(f"ProtocolSettings.{name} must be positive and finite, got {getattr(self, name)}")
        counts = ("approach_steps", "squeeze_steps", "hold_steps", "check_every", "solver_iterations",
                  "solver_ls_iterations", "mjx_max_contacts")
        for name in counts:
            if int(getattr(self, name)) < 1:
                raise InputError(f"ProtocolSettings.{name} must be a positive integer, got {getattr(self, name)}")
        for name in ("hold_steps", "close_steps"):
            if getattr(self, name) % self.check_every:
                raise InputError(f"{name} ({getattr(self, name)}) must be a multiple of check_every "
                                 f"({self.check_every})")
        for name in ("pregrasp_margin", "squeeze_delta", "torsional_friction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"ProtocolSettings.{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.noslip_iterations < 0:
            raise InputError(f"noslip_iterations must be >= 0, got {self.noslip_iterations}")
        d = np.asarray(self.directions, dtype=float)
        if d.ndim != 2 or d.shape[1] != 3 or len(d) < 1 or not np.allclose(np.linalg.norm(d, axis=1), 1.0):
            raise InputError(f"directions must be (k, 3) unit vectors, got {d.tolist()}")

    @property
    def n_checks(self) -> int:
        """Checks per direction during the hold."""
        return self.hold_steps // self.check_every

    @property
    def close_steps(self) -> int:
        """Steps before the pull starts (approach + squeeze)."""
        return self.approach_steps + self.squeeze_steps

    @property
    def steps_per_candidate(self) -> int:
        """Physics steps per candidate (closing once, then every direction's hold)."""
        return self.close_steps + len(self.directions) * self.hold_steps


def hand_schedule(h: np.ndarray, settings: ProtocolSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(h_pre, h, h_squeeze), each (N, 6), for grasp configurations h (N, 6) in [0, 1]."""
    h = np.asarray(h, dtype=np.float64)
    return shift_bend(h, -settings.pregrasp_margin), h, shift_bend(h, settings.squeeze_delta)


def h_at_step(schedule: tuple[np.ndarray, np.ndarray, np.ndarray], step: np.ndarray,
              settings: ProtocolSettings) -> np.ndarray:
    """Servo targets (N, S, 6) at closing steps ``step`` (S,) (0-based; >= close_steps holds h_squeeze).

    Step k applies the target reached at the end of step k: stage 1 ramps
    h_pre -> h over approach_steps, stage 2 h -> h_squeeze over squeeze_steps.
    """
    pre, h, squeeze = schedule
    step = np.asarray(step, dtype=np.float64)
    a = np.clip((step + 1.0) / settings.approach_steps, 0.0, 1.0)[None, :, None]
    b = np.clip((step + 1.0 - settings.approach_steps) / settings.squeeze_steps, 0.0, 1.0)[None, :, None]
    return pre[:, None] + a * (h - pre)[:, None] + b * (squeeze - h)[:, None]


def verdict(translation: np.ndarray, rotation: np.ndarray, penetration: np.ndarray,
            settings: ProtocolSettings) -> tuple[np.ndarray, np.ndarray]:
    """(success (N,) bool, cause (N,) int8 ``FailureCause``) from per-direction maxima (N, 6) and depth (N,)."""
    finite = np.all(np.isfinite(translation), axis=1) & np.all(np.isfinite(rotation), axis=1)
    too_deep = penetration > settings.max_penetration
    moved = np.any(np.nan_to_num(translation, nan=np.inf) >= settings.max_translation, axis=1)
    turned = np.any(np.nan_to_num(rotation, nan=np.inf) >= settings.max_rotation, axis=1)
    cause = np.full(len(penetration), FailureCause.NONE, dtype=np.int8)
    cause[turned] = FailureCause.ROTATION
    cause[moved] = FailureCause.TRANSLATION
    cause[~finite] = FailureCause.UNSTABLE
    cause[too_deep] = FailureCause.PENETRATION
    return cause == FailureCause.NONE, cause


def first_failed_direction(translation: np.ndarray, rotation: np.ndarray, settings: ProtocolSettings) -> np.ndarray:
    """(N,) index of the first direction that broke a threshold, -1 where none did."""
    bad = (np.nan_to_num(translation, nan=np.inf) >= settings.max_translation) | (
        np.nan_to_num(rotation, nan=np.inf) >= settings.max_rotation)
    return np.where(bad.any(axis=1), np.argmax(bad, axis=1), -1)


def pose_change(pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) from the origin and rotation angle (rad) from the identity of poses (..., 3), (..., 4) wxyz.

    The object starts at the origin, unrotated, in the simulation frame, so
    these are its displacement and turn since the start.
    """
    pos, quat = np.asarray(pos, np.float64), np.asarray(quat, np.float64)
    norm = np.linalg.norm(quat, axis=-1)
    w = np.abs(quat[..., 0]) / np.where(norm > 0, norm, 1.0)
    return np.linalg.norm(pos, axis=-1), 2.0 * np.arccos(np.clip(w, 0.0, 1.0))


def keep_running(alive: np.ndarray, ok: np.ndarray, k: int, stop: str) -> np.ndarray:
    """(m,) bool: which running environments go on after a check.

    alive: (m,) indices of the running environments among N k, candidate-major
    (candidate ``i``'s directions are ``i k .. i k + k - 1``); ok: (m,) their
    check passed. ``stop`` as ``STOPS`` (module docstring).
    """
    if stop == "direction":
        return ok
    broken = np.unique(alive[~ok] // k)
    return ok & ~np.isin(alive // k, broken)
