"""``plan_grasp``: the EDGS grasp policy (DGCG + DGR) in one call, stage by stage as the paper has it.

    target   = prepare_target(depth, K, T, mask | cloud)   # segmented cloud, normals, closed SDF, centre
    features = extract_features(mask, depth, K, T)         # skeleton, C*, PCA -> V
    search.nominal_poses(features)                         # pinch axis D aligned with V, affordance K_o
    choice   = search.choose()                             # per mode: N poses ~ N(D, sigma / K_o), closed
                                                           # and scored (epsilon, force closure), ranked
                                                           # (reachable, arm clear), (verified), IK + STOMP
    plan     = the choice as a GraspPlan                   # A_best within motion_slack of the cheapest

The walk over the modes is ``planner.search``; the compiled programs are
``planner.compiled`` (fixed shapes for a given ``PlannerConfig``: one
compile serves every object and request).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from edgs_jax.dgcg import clutter_points, prepare_target
from edgs_jax.dgcg_features import extract_features
from edgs_jax.dgr import home_configuration, scene_obstacles
from edgs_jax.errors import InputError, NoGraspError
from edgs_jax.objects.materials import MATERIALS
from edgs_jax.perception.camera import check_pose
from edgs_jax.planner.checks import check_joints
from edgs_jax.planner.config import DEFAULT_MU, PlannerConfig
from edgs_jax.planner.progress import Clock, Progress
from edgs_jax.planner.result import GraspPlan
from edgs_jax.planner.search import Choice, Search
from edgs_jax.protocol import default_base_pose


def plan_grasp(
    depth,
    K,
    T_world_camera,
    mask=None,
    *,
    cloud=None,
    mu: float | None = None,
    material: str | None = None,
    q_current=None,
    T_world_base=None,
    obstacles=None,
    config: PlannerConfig | None = None,
    seed: int = 0,
    verifier: Callable[[np.ndarray], np.ndarray] | None = None,
    clutter=None,
    path_check: Callable[[np.ndarray, int, np.ndarray], bool] | None = None,
    progress: Progress | None = None,
) -> GraspPlan:
    """The best 12-D grasp action of the target, and the UR5 trajectory reaching it.

    depth: (H, W) metres along camera z (0 = no return). K: (3, 3) intrinsics.
    T_world_camera: (4, 4) camera pose, OpenCV axes, in a world frame whose
    z = 0 plane is the table. mask: (H, W) bool target mask; or cloud:
    (points (n, 3), normals (n, 3)) of the target in the world (outward
    normals of any nonzero length: normalised). mu: friction,
    or material: a name in ``edgs_jax.objects.MATERIALS`` (default plastic).
    q_current: (6,) current UR5 joints within its limits (default: a home pose above the table).
    T_world_base: (4, 4) UR5 base (DH frame 0) in the world (default: the
    table scene's; a proper rigid transform: a reflected or scaled one is
    refused). obstacles: optional (points (P, 3), valid (P,)) scene
    cloud for STOMP (default: the depth image above the table, the target
    included: the transfer to the pre-grasp stays clear of it). clutter:
    optional (m, 3) world points of the other objects the hand must keep
    clear of (default: the depth image above the table outside the target
    mask). config: ``PlannerConfig`` (default its defaults). verifier:
    optional callable actions (k, 12) -> success (k,) bool run on the best
    ``config.verify_top`` ranked candidates before the top 3 are taken
    (simulation in the loop). path_check: optional callable (waypoints (W,
    6), approach_index, action (12,)) -> bool run on the top k's planned
    motions after motion planning, A_best first (``dgr.check_order``): the
    first that passes becomes A_best; where none of a verified mode's does,
    the later modes with verified candidates (up to ``verify_modes``) are
    planned and checked in turn, and if none passes, the first A_best stays
    (e.g. ``verify.lift_twin.LiftTwin.run_plan``, the whole motion
    simulated). progress: optional callable (stage, text) told what the
    verification and the compiler do. Deterministic for a given ``seed``.
    Raises InputError (bad input), NoGraspError (no feasible force-closure
    candidate; carries the best epsilon), UnreachableError (out of reach).
    """
    config = PlannerConfig() if config is None else config
    with Clock(progress) as clock:
        mu = _resolve_mu(mu, material)
        T_world_base, q_current = planned_arm(T_world_base, q_current)
        target = prepare_target(depth, K, T_world_camera, mask, cloud, config.field_nodes)
        clock.lap("target")
        features = extract_features(target.mask, target.depth, K, T_world_camera, points=target.solid)
        clock.lap("features")
        clutter = _clutter(depth, K, T_world_camera, target.mask, clutter)
        obstacles = scene_obstacles(depth, K, T_world_camera) if obstacles is None else obstacles
        search = Search(config, target, mu, q_current, T_world_base, clutter, obstacles, seed, verifier, path_check,
                        clock)
        search.nominal_poses(features)
        choice = search.choose()
        _require_verified(choice, config)
        clock.timings["total"] = sum(clock.timings.values())
        return _grasp_plan(choice, q_current, mu, features, target, clock.timings)


def planned_arm(T_world_base, q_current) -> tuple[np.ndarray, np.ndarray]:
    """(T_world_base (4, 4), q_current (6,)): the given ones checked (a proper rigid transform; joints within
    the UR5's limits), else the table scene's base and home."""
    T_world_base = default_base_pose() if T_world_base is None else check_pose(T_world_base, "T_world_base")
    if q_current is None:
        return T_world_base, home_configuration(T_world_base)
    return T_world_base, check_joints(q_current, "q_current")


def _clutter(depth, K, T_world_camera, mask, clutter) -> np.ndarray:
    """(m, 3) world points of the other objects: the given ones checked, else the depth image's."""
    clutter = clutter_points(depth, K, T_world_camera, mask) if clutter is None else np.asarray(clutter, float)
    if clutter.ndim != 2 or clutter.shape[1] != 3 or not np.isfinite(clutter).all():
        raise InputError(f"clutter must be finite (m, 3) world points, got shape {clutter.shape}")
    return clutter


def _resolve_mu(mu, material) -> float:
    if mu is not None:
        mu = float(mu)
        if not 0.0 <= mu < 5.0:
            raise InputError(f"mu must lie in [0, 5), got {mu}")
        return mu
    if material is None:
        return DEFAULT_MU
    if material not in MATERIALS:
        raise InputError(f"unknown material {material!r}; known: {sorted(MATERIALS)}")
    return float(MATERIALS[material].mu)


def _require_verified(choice: Choice, config: PlannerConfig) -> None:
    """NoGraspError where ``require_verified`` and the chosen candidates passed no check there was."""
    if not config.require_verified or choice.verified is None:
        return
    held = choice.path_verified[choice.best] == 1 if choice.path_verified is not None else choice.any_verified
    if not held:
        what = "the path check" if choice.path_verified is not None and choice.any_verified else "the verifier"
        raise NoGraspError(
            f"no candidate passes {what} (require_verified; {int(np.asarray(choice.mode.batch.force_closure).sum())} "
            f"force-closure candidates in the chosen mode, up to {config.verify_modes} modes checked)",
            best_epsilon=float(np.asarray(choice.mode.batch.epsilon, dtype=float)[choice.order[0]]))


def _grasp_plan(choice: Choice, q_current, mu, features, target, timings) -> GraspPlan:
    mode, top, motions, best = choice.mode, choice.top, choice.motions, choice.best
    batch = mode.batch
    actions = np.asarray(batch.action, dtype=float)
    return GraspPlan(
        action=actions[top[best]],
        candidates=actions,
        epsilon=np.asarray(batch.epsilon, dtype=float),
        force_closure=np.asarray(batch.force_closure),
        feasible=np.asarray(batch.feasible),
        top3=actions[top],
        top3_index=top,
        best=best,
        trajectory=np.asarray(motions.trajectory[best], dtype=float),
        approach_index=int(motions.approach_index),
        motion_cost=np.asarray(motions.motion_cost, dtype=float),
        collision_free=np.asarray(motions.collision_free) & np.asarray(motions.ik_ok),
        q_current=q_current,
        affordance=mode.affordance,
        nominal=mode.nominal,
        pivot=mode.pivot,
        contacts=np.asarray(batch.closing.contact_pos),
        contact_normals=np.asarray(batch.closing.contact_normal),
        contact_active=np.asarray(batch.closing.contact_active),
        opposition=np.asarray(batch.intersection.opposition),
        normal_balance=np.asarray(batch.intersection.normal_balance),
        palm_active=np.asarray(batch.closing.palm_active),
        clearance=mode.clearance,
        table_clearance=mode.table_clearance,
        mu=mu,
        features=features,
        target=target,
        verified=choice.verified,
        path_verified=choice.path_verified,
        timings=timings,
    )
