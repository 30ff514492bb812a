"""The planner's compiled programs: each built once per static setting and kept.

Every program has fixed shapes for a given ``PlannerConfig`` (the field's
node count, N candidates, the obstacle and clutter clouds' sizes, padded
chunks), so one compile serves every object and request. Each is a
``StoredProgram`` (``edgs_jax._cache``): with the persistent compilation
cache on, its traced form is kept beside it, so a later process neither
traces nor compiles it. A factory ``*_fn(static settings)`` returns the
program; the module-level ones take their static arguments by position.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from edgs_jax import robots
from edgs_jax._cache import StoredProgram
from edgs_jax.arm_model import wrist_points
from edgs_jax.dgr import Motions, arm_clutter_clearance, lift_continuous, plan_motions, reachable
from edgs_jax.protocol import PREGRASP_MARGIN, shift_bend
from edgs_kernels.candidates import Candidate, evaluate_batch
from edgs_kernels.closing import Closing, placed_field
from edgs_kernels.clutter import approach_table_clearance, clutter_clearance
from edgs_kernels.intersection import Intersection
from edgs_kernels.refine import Clutter, grasp_energy, refine_grasps
from edgs_kernels.rotations import mat_to_rotvec
from edgs_kernels.sampling import sample_wrist_poses
from edgs_kernels.sdf import SDFField
from edgs_kernels.stomp import StompConfig

# m between the hand's sample points in the clutter check: coarser than the closing's 3 mm (the
# check keeps a 5 mm margin and samples the approach every 2 cm; a flat neighbour is seen exactly).
CLEARANCE_SPACING = 0.008
LIFT_CHUNK = 128  # force-closure candidates per lift check (padded: one compile)

for _tuple in (SDFField, Candidate, Closing, Intersection, Motions):  # the programs' argument and result types
    try:
        jax.export.register_namedtuple_serialization(_tuple, serialized_name=f"{_tuple.__module__}.{_tuple.__name__}")
    except ValueError:  # registered already (this module loaded again)
        pass


@functools.lru_cache(maxsize=8)
def candidates_fn(num_edges: int, min_active: int, steps: int, refine: int, table_stop: bool,
                  table_guard: bool):
    """jit(field, poses (N, 6), h_pre (N, 6), mu, center, L, max_penetration, torsion, travel) -> Candidate batch."""
    hand = robots.inspire_hand()
    points = robots.inspire_hand_points()

    def run(field, poses, h_pre, mu, center, scale, max_penetration, torsion, travel, standoff):
        return evaluate_batch(hand, points, placed_field(field), poses, h_pre, mu, center, scale,
                              max_penetration, torsion, travel, standoff, num_edges, min_active, steps, refine,
                              table_stop, table_guard)

    return StoredProgram("candidates", run, settings=(num_edges, min_active, steps, refine, table_stop, table_guard))


@functools.lru_cache(maxsize=4)
def refine_fn(steps: int, num_edges: int, n_sweep: int):
    """jit(target field, clutter field, actions (R, 12), palm_active (R,), mu, center, L, torsion, margin,
    approach, rate) -> refined actions (R, 12): every finger drawn onto the surface, the penetration
    and clutter terms on the clearance check's points and the wrist, the approach with the execution's
    pre-shape (``protocol.PREGRASP_MARGIN``)."""
    hand = robots.inspire_hand()
    points = robots.inspire_hand_points()
    coarse = robots.inspire_hand_points(CLEARANCE_SPACING, 2 * CLEARANCE_SPACING)
    wrist = wrist_points()

    def run(field, cfield, actions, palm, mu, center, scale, torsion, margin, approach, rate):
        scene, every = placed_field(field), jnp.ones(len(points.closing), bool)
        clutter = Clutter(cfield, margin, approach, PREGRASP_MARGIN, wrist)

        def energy(action, palm_active):
            return grasp_energy(hand, points, scene, action, every, palm_active, mu, center, scale,
                                torsion, clutter, body_points=coarse, num_edges=num_edges, n_sweep=n_sweep)

        return refine_grasps(energy, actions, palm, steps=steps, learning_rate=rate).actions

    return StoredProgram("refine", run, settings=(steps, num_edges, n_sweep))


def open_preshape(h: jax.Array) -> jax.Array:
    """The open pre-shape a refined action (..., 6) is closed again from: bending DOFs 0, h's thumb rotation."""
    return jnp.zeros_like(h).at[..., 5].set(h[..., 5])


def approach_preshape(h: jax.Array) -> jax.Array:
    """The hand the execution approaches with, for h (..., 6): the bending DOFs ``protocol.PREGRASP_MARGIN``
    more open (clipped at 0), the thumb rotation as in h."""
    return shift_bend(h, -PREGRASP_MARGIN)


@functools.lru_cache(maxsize=4)
def clearance_fn(n_sweep: int):
    """jit(clutter field, actions (N, 12), approach m) -> (N,) clearance from the other objects, (N,) height
    above the table on the approach; the approach with the execution's pre-shape (``protocol.PREGRASP_MARGIN``)."""
    hand = robots.inspire_hand()
    points = robots.inspire_hand_points(CLEARANCE_SPACING, 2 * CLEARANCE_SPACING)
    wrist = wrist_points()

    def one(field, action, approach):
        h = action[6:]
        h_open = approach_preshape(h)
        objects = clutter_clearance(hand, points, field, action[:6], h_open, h, approach, n_sweep, wrist)
        table = approach_table_clearance(hand, points, action[:6], h_open, approach, n_sweep, wrist)
        return objects, table

    return StoredProgram("clearance", jax.vmap(one, in_axes=(None, 0, None)), settings=(n_sweep,))


@functools.lru_cache(maxsize=4)
def sample_fn(num_samples: int):
    """jit(key, p (3,), R (3, 3), pivot (3,), sigma (6,), K_o, lo, hi) -> (poses (N, 6), h_pre (N, 6)): N wrist
    poses about (p, R) turning about the pivot, the thumb's pre-shape rotation uniform in [lo, hi]."""

    def run(key, p, R, pivot, sigma, k_o, lo, hi):
        k_pose, k_thumb = jax.random.split(key)
        poses = sample_wrist_poses(k_pose, p, R, pivot, sigma, k_o, num_samples)
        thumb = jax.random.uniform(k_thumb, (num_samples,), poses.dtype, lo, hi)
        h_pre = jnp.zeros((num_samples, 6), poses.dtype).at[:, 5].set(thumb)
        return poses, h_pre

    return StoredProgram("sample", run, settings=(num_samples,))


@functools.lru_cache(maxsize=4)
def motions_fn(distance: float, stomp: StompConfig):
    """jit(actions (G, 12), q_current (6,), T_world_base, obstacles (P, 3), valid (P,), key) -> ``dgr.Motions``."""
    return StoredProgram("motions", functools.partial(plan_motions, distance=distance, stomp=stomp),
                         settings=(distance, stomp))


reachable_fn = StoredProgram("reachable", reachable, static_argnums=(2,))  # (actions (N, 12), T, distance) -> (N,)
lift_continuous_fn = StoredProgram("lift_continuous", lift_continuous, static_argnums=(3, 4))
arm_clutter_clearance_fn = StoredProgram("arm_clutter_clearance", arm_clutter_clearance, static_argnums=(3,))
rotvecs_fn = StoredProgram("rotvecs", jax.vmap(mat_to_rotvec))  # (M, 3, 3) -> (M, 3), one dispatch for the whole grid


def lift_reachable(actions: np.ndarray, indices: np.ndarray, q_current, T_world_base, config) -> np.ndarray:
    """(N,) bool: ``dgr.lift_continuous`` of actions (N, 12) at ``indices`` (the rest False), in padded
    chunks of ``LIFT_CHUNK`` (a fixed shape: one compile); ``config``: the ``PlannerConfig``."""
    f32 = jnp.float32
    ok = np.zeros(len(actions), bool)
    for start in range(0, len(indices), LIFT_CHUNK):
        chunk = indices[start:start + LIFT_CHUNK]
        ok[chunk] = np.asarray(lift_continuous_fn(
            jnp.asarray(actions[np.resize(chunk, LIFT_CHUNK)], f32), jnp.asarray(q_current, f32),
            jnp.asarray(T_world_base, f32), config.pregrasp_distance, config.lift))[: len(chunk)]
    return ok


def palm_x() -> float:
    """m: the palm site's offset along the hand's x axis (the grasp point's reference)."""
    hand = robots.inspire_hand()
    return float(np.asarray(hand.site_pos)[hand.site_names.index("palm"), 0])
