"""The planner's walk over nominal modes: sample, close and score, rank, verify, plan the motion, choose.

A ``Search`` holds what every step needs (the config, the target and its
clutter, the compiled programs' common arguments, the verifier and path
check, the clock); ``choose`` walks the modes in the nominal search's
order and returns the ``Choice`` that is executed:

1. the first mode (of ``nominal_tries``; with a verifier at least
   ``verify_modes``) whose force-closure candidates the UR5 reaches;
2. without a verifier, that mode. With one, it and the later modes (up to
   ``verify_modes`` in all) in turn: its best ``verify_top`` ranked
   candidates are checked, and a mode where one passes gets its motions
   planned (with a path check, the top k's motions are checked too). The
   first that passes every check is chosen, else the first mode with a
   verified candidate, else the first mode;
3. with ``verify_feasible``, where that chosen mode passed nothing: every
   sampled mode's best feasible candidates outside force closure, checked
   the same way; the first that passes replaces it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edgs_jax.dgcg import crowded, nominal_modes
from edgs_jax.dgr import ARM_CHECKED, ARM_CLUTTER_MARGIN, ARM_CLUTTER_POINTS, ARM_CLUTTER_VOXEL, Motions, check_order
from edgs_jax.dgr import choose_best, padded_cloud
from edgs_jax.errors import NoGraspError, UnreachableError
from edgs_jax.planner import compiled
from edgs_jax.planner.checks import verdicts
from edgs_jax.planner.nominal import nominal_grid, search_order, thumb_range
from edgs_jax.tabletop_field import clutter_field
from edgs_kernels.candidates import affordance
from edgs_kernels.rotations import rotvec_to_mat

f32 = jnp.float32


class Mode(NamedTuple):
    """One sampled nominal mode: its evaluated candidates (N, or N + refine_count) and their clearance."""

    batch: object  # kernels.Candidate batch, feasibility and force closure with the clearance
    affordance: float  # K_o of its nominal pose
    nominal: np.ndarray  # (6,) D
    pivot: np.ndarray  # (3,) D's grasp point in the hand frame
    clearance: np.ndarray  # (N,) m from the other objects
    table_clearance: np.ndarray  # (N,) m above the table on the approach
    blocked: np.ndarray  # (N,) bool force closure but not clear of the neighbours


@dataclass(eq=False)
class Choice:
    """A mode and what the search found out about it, filled in step by step."""

    mode: Mode
    order: np.ndarray  # candidate rows ranked (force closure, or a pool), best first
    verified: np.ndarray | None = None  # (verify_top,) bool verdicts of the verifier; None: not checked
    top: np.ndarray | None = None  # (top_k,) rows given to motion planning
    motions: Motions | None = None
    best: int = 0  # A_best's index into top
    path_verified: np.ndarray | None = None  # (top_k,) int8 verdicts of the path check: 1, 0, -1 not run

    @property
    def any_verified(self) -> bool:
        return self.verified is not None and bool(self.verified.any())


class Search:
    """The search of one ``plan_grasp`` call (see the module docstring)."""

    def __init__(self, config, target, mu: float, q_current: np.ndarray, T_world_base: np.ndarray,
                 clutter: np.ndarray, obstacles, seed: int, verifier, path_check, clock):
        self.config, self.target, self.mu = config, target, mu
        self.q_current, self.T_world_base, self.clutter, self.obstacles = q_current, T_world_base, clutter, obstacles
        self.verifier, self.path_check, self.clock = verifier, path_check, clock
        self.checking = verifier is not None and config.verify_top > 0
        self.fallback = config.verify_feasible and self.checking
        self.cfield = clutter_field(clutter, target.center)
        self.clearance = compiled.clearance_fn(config.clutter_sweep)
        self.evaluate = compiled.candidates_fn(config.num_edges, config.min_active, config.closing_steps,
                                               config.closing_refine, config.table_stop, config.table_guard)
        self.approach = jnp.asarray(config.pregrasp_distance, f32)
        self.common = (jnp.asarray(mu, f32), jnp.asarray(target.center, f32), jnp.asarray(target.torque_scale, f32))
        self.limits = (jnp.asarray(config.max_penetration, f32), jnp.asarray(config.torsion, f32),
                       jnp.asarray(config.approach_travel, f32), jnp.asarray(config.approach_standoff, f32))
        self.k_sample, self.k_motion = jax.random.split(jax.random.PRNGKey(seed))
        self.neighbours = padded_cloud(clutter, ARM_CLUTTER_VOXEL, ARM_CLUTTER_POINTS)  # the arm check's cloud
        self.sampled: list[Mode] = []  # every mode sampled, in search order (the feasible fallback's)

    # ------------------------------------------------------------------ nominal poses

    def nominal_poses(self, features) -> None:
        """The nominal-pose search (``planner.nominal``): the grid closed on the target, its groups ordered."""
        modes = nominal_modes(features, self.target, self.T_world_base[:3, 3], compiled.palm_x(),
                              crowd=crowded(self.target, self.clutter, self.config.crowd_radius))
        self.grid, self.h_grid, self.pivots = nominal_grid(modes)
        at_grid = self.evaluate(self.target.field, jnp.asarray(self.grid, f32), jnp.asarray(self.h_grid, f32),
                                *self.common, *self.limits)
        self.at_grid = _with_clearance(at_grid, self._clear(self.clearance(self.cfield, at_grid.action, self.approach)))
        self.order_d = search_order(self.at_grid)
        self.clock.lap("affordance", self.at_grid.epsilon)

    # ------------------------------------------------------------------ one mode

    def sample(self, attempt: int, best_d: int) -> Mode:
        """Candidates sampled about grid row best_d (a nominal D), evaluated, with their clearance."""
        config, target = self.config, self.target
        grid = self.grid
        p_d, R_d = grid[best_d, :3], np.asarray(rotvec_to_mat(jnp.asarray(grid[best_d, 3:])))
        k_o = float(affordance(jax.tree.map(lambda a, i=best_d: np.asarray(a)[i], self.at_grid)))  # NumPy rows
        poses, h_pre = compiled.sample_fn(config.num_candidates)(
            jax.random.fold_in(self.k_sample, attempt) if attempt else self.k_sample, jnp.asarray(p_d, f32),
            jnp.asarray(R_d, f32), jnp.asarray(self.pivots[best_d], f32), jnp.asarray(config.sigma, f32),
            jnp.asarray(k_o, f32), *(jnp.asarray(v, f32) for v in thumb_range(self.h_grid[best_d, 5], config)),
        )
        batch = self.evaluate(target.field, poses, h_pre, *self.common, *self.limits)
        objects_m, table_m = (np.asarray(a, dtype=float) for a in self.clearance(self.cfield, batch.action, self.approach))
        clear = self._clear((objects_m, table_m))
        if config.refine_steps > 0:
            # The near misses descend the grasp energy; their poses are closed again by the same kernel
            # (no approach slide: the descent chose the depth) and join the mode as rows N.. of the batch.
            self.clock.lap("candidates", batch.epsilon)
            rows = _refine_order(batch, clear, config.refine_count)
            refined = compiled.refine_fn(config.refine_steps, config.num_edges, config.clutter_sweep)(
                target.field, self.cfield, batch.action[rows], batch.closing.palm_active[rows], *self.common,
                jnp.asarray(config.torsion, f32), jnp.asarray(config.clutter_margin, f32), self.approach,
                jnp.asarray(config.refine_rate, f32))
            pre = compiled.open_preshape(refined[:, 6:])
            max_penetration, torsion = self.limits[:2]
            no_slide = (jnp.zeros((), f32), jnp.zeros((), f32))  # travel, standoff
            again = self.evaluate(target.field, refined[:, :6], pre, *self.common, max_penetration, torsion, *no_slide)
            o2, t2 = (np.asarray(a, dtype=float) for a in self.clearance(self.cfield, again.action, self.approach))
            batch, objects_m, table_m = _concat(batch, again), np.concatenate([objects_m, o2]), np.concatenate([table_m, t2])
            clear = np.concatenate([clear, self._clear((o2, t2))])
            self.clock.lap("refine")
        blocked = np.asarray(batch.force_closure) & ~clear
        return Mode(_with_clearance(batch, jnp.asarray(clear)), k_o, grid[best_d], self.pivots[best_d], objects_m,
                    table_m, blocked)

    def rank(self, mode: Mode, pool: np.ndarray | None = None) -> np.ndarray:
        """The force-closure candidates' rows (or pool's, (N,) bool), ranked: by epsilon, reachable only
        (the lift too), those whose arm comes near a neighbour last (among the best ARM_CHECKED; padded: a
        fixed shape). UnreachableError where the UR5 reaches none."""
        config, T_world_base = self.config, self.T_world_base
        what = "force-closure" if pool is None else "pooled"
        pool = np.asarray(mode.batch.force_closure) if pool is None else pool
        epsilon = np.asarray(mode.batch.epsilon, dtype=float)
        reach = np.asarray(compiled.reachable_fn(mode.batch.action, jnp.asarray(T_world_base, f32),
                                                 config.pregrasp_distance))
        if config.lift > 0:
            reach = reach & compiled.lift_reachable(np.asarray(mode.batch.action), np.flatnonzero(pool & reach),
                                                    self.q_current, T_world_base, config)
        order = np.argsort(-np.where(pool, epsilon, -np.inf), kind="stable")[: int(pool.sum())]
        order = order[reach[order]]
        if len(order) == 0:
            raise UnreachableError(
                f"none of the {int(pool.sum())} {what} candidates is reachable by the UR5 "
                f"({'grasp, pre-grasp and lift' if config.lift > 0 else 'grasp and pre-grasp'}) from its base at "
                f"{np.round(T_world_base[:3, 3], 3).tolist()} (target centre {np.round(self.target.center, 3).tolist()})")
        head = order[:ARM_CHECKED]
        arm_clear = np.asarray(compiled.arm_clutter_clearance_fn(
            jnp.asarray(np.asarray(mode.batch.action)[np.resize(head, ARM_CHECKED)], f32),
            jnp.asarray(self.q_current, f32), jnp.asarray(T_world_base, f32), config.pregrasp_distance,
            *self.neighbours))[: len(head)]
        blocked_arm = arm_clear < ARM_CLUTTER_MARGIN
        return np.concatenate([head[~blocked_arm], order[ARM_CHECKED:], head[blocked_arm]])

    def ranked(self, attempt: int, best_d: int) -> Choice | None:
        """The mode sampled about grid row best_d with its ranked force-closure candidates, or None without
        force closure; UnreachableError where the UR5 reaches none of them."""
        mode = self.sample(attempt, best_d)
        self.sampled.append(mode)
        self.clock.lap("candidates", mode.batch.epsilon)
        if not np.asarray(mode.batch.force_closure).any():
            return None
        try:
            return Choice(mode, self.rank(mode))
        finally:
            self.clock.lap("ranking")

    def verify(self, choice: Choice) -> None:
        """The verifier on the best ``verify_top`` ranked candidates; those that pass rank first."""
        top = self.config.verify_top
        checked = choice.order[:top]
        verified = verdicts(self.verifier(np.asarray(choice.mode.batch.action, dtype=float)[checked]), len(checked),
                            self.verifier)
        if verified.any():
            choice.order = np.concatenate([checked[verified], choice.order[top:]])
        choice.verified = verified
        self.clock.lap("ranking")
        self.clock.progress("verify", f"mode {self._index(choice.mode)}: {int(verified.sum())} of {len(verified)} "
                                      "checked candidates pass")

    def plan_motion(self, choice: Choice) -> None:
        """IK + STOMP for the choice's top k, A_best among them; with a path check, the planned motions
        checked in ``dgr.check_order`` until one passes (it becomes A_best)."""
        config = self.config
        actions = np.asarray(choice.mode.batch.action, dtype=float)
        top = choice.order[: config.top_k]
        if len(top) < config.top_k:  # static shapes for the motion planner: repeat the last one
            top = np.concatenate([top, np.repeat(top[-1:], config.top_k - len(top))])
        motions: Motions = compiled.motions_fn(config.pregrasp_distance, config.stomp)(
            jnp.asarray(actions[top], f32), jnp.asarray(self.q_current, f32), self.T_world_base,
            jnp.asarray(self.obstacles[0], f32), jnp.asarray(self.obstacles[1]), self.k_motion)
        self.clock.lap("motion", motions.trajectory)
        # The verified (ranked first) are the ones A_best is chosen from, where any has IK: an unchecked
        # candidate must not displace them through a cheaper motion.
        trusted = np.arange(len(top)) < (int(choice.verified.sum()) if choice.any_verified else len(top))
        ik_trusted = np.asarray(motions.ik_ok) & trusted
        best = choose_best(motions._replace(ik_ok=ik_trusted) if ik_trusted.any() else motions, config.motion_slack)
        path_verified = None
        if self.path_check is not None:
            path_verified = np.full(len(top), -1, dtype=np.int8)
            waypoints = np.asarray(motions.trajectory, dtype=float)
            order = check_order(motions, best, top, trusted)
            for n, i in enumerate(order, 1):
                path_verified[i] = verdicts(self.path_check(waypoints[i], int(motions.approach_index),
                                                            actions[top[i]]), None, self.path_check)
                self.clock.progress("verify", f"mode {self._index(choice.mode)}: planned motion {n} of {len(order)} "
                                              f"{'holds' if path_verified[i] else 'fails'} in the path check")
                if path_verified[i]:
                    best = int(i)
                    break
            self.clock.lap("path check")
        choice.top, choice.motions, choice.best, choice.path_verified = top, motions, best, path_verified

    def passed(self, choice: Choice) -> bool:
        """Whether a choice passed the checks there are (the path check where there is one, else the verifier)."""
        if self.path_check is not None:
            return choice.path_verified is not None and bool((choice.path_verified == 1).any())
        return choice.any_verified

    # ------------------------------------------------------------------ the walk

    def choose(self) -> Choice:
        """The mode and candidates to execute (the module docstring's steps 1-3)."""
        config = self.config
        modes = iter(enumerate(self.order_d))
        first, unreachable = None, None
        tries = max(1, config.nominal_tries, config.verify_modes if self.checking else 0)
        for attempt, best_d in itertools.islice(modes, tries):
            try:
                first = self.ranked(attempt, best_d)
            except UnreachableError as exc:  # force closure the arm cannot reach: the next group too
                unreachable = exc
                continue
            if first is not None:
                break
        if first is None:
            return self._without_force_closure(unreachable)
        kept = None  # the first mode whose motions were planned
        for choice in itertools.chain([first], self._later(itertools.islice(modes, config.verify_modes - 1))):
            if self.checking:
                self.verify(choice)
                if not choice.verified.any():
                    continue
            self.plan_motion(choice)
            kept = kept or choice
            if not self.checking or self.passed(choice):
                kept = choice
                break
        if kept is None:  # no mode had a verified candidate: the first mode stays
            kept = first
            self.plan_motion(first)
        if self.fallback and not self.passed(kept):
            kept = self._feasible() or kept
        return kept

    def _later(self, rows):
        """The later modes with reachable force closure (their ``Choice``), sampled as they are asked for."""
        for attempt, best_d in rows:
            try:
                choice = self.ranked(attempt, best_d)
            except UnreachableError:
                continue
            if choice is not None:
                yield choice

    def _feasible(self) -> Choice | None:
        """The first sampled mode whose best feasible candidates outside force closure hold one that passes
        the verifier (and the path check), or None (``verify_feasible``)."""
        for mode in self.sampled:
            pool = np.asarray(mode.batch.feasible) & ~np.asarray(mode.batch.force_closure)
            if not pool.any():
                continue
            try:
                choice = Choice(mode, self.rank(mode, pool))
            except UnreachableError:
                continue
            self.verify(choice)
            if choice.verified.any():
                self.plan_motion(choice)
                if self.passed(choice):
                    return choice
        return None

    def _without_force_closure(self, unreachable: UnreachableError | None) -> Choice:
        """No mode tried had reachable force closure: the feasible fallback's choice, else the error."""
        found = self._feasible() if unreachable is None and self.fallback else None
        if found is not None:
            return found
        if unreachable is not None:
            raise unreachable
        mode = self.sampled[-1]
        epsilon, feasible = np.asarray(mode.batch.epsilon, dtype=float), np.asarray(mode.batch.feasible)
        best = float(epsilon[feasible].max()) if feasible.any() else float(epsilon.max())
        raise NoGraspError(
            f"no force-closure candidate among {len(epsilon)} ({int(feasible.sum())} feasible, "
            f"{int(mode.blocked.sum())} more blocked by neighbouring objects); "
            f"best epsilon {best:.4g} (mu = {self.mu})", best_epsilon=best)

    # ------------------------------------------------------------------ helpers

    def _clear(self, clearances) -> np.ndarray:
        """(N,) bool: clear of the other objects by ``clutter_margin`` and above the table on the approach."""
        objects_m, table_m = (np.asarray(a) for a in clearances)
        return (objects_m >= self.config.clutter_margin) & (table_m >= self.config.table_margin)

    def _index(self, mode: Mode) -> int:
        """1-based position of a mode in the search order (for progress lines)."""
        return next(i for i, m in enumerate(self.sampled, 1) if m is mode)


def _refine_order(c, clear: np.ndarray, count: int) -> np.ndarray:
    """(count,) rows of a batch to refine: not clear force closure; blocked force closure, then feasible,
    then the rest, each by epsilon."""
    eps = np.asarray(c.epsilon, dtype=float)
    fc, feas = np.asarray(c.force_closure), np.asarray(c.feasible)
    score = np.where(fc & clear, -np.inf, np.where(fc, 20.0 + eps, np.where(feas, 10.0 + eps, eps)))
    return np.argsort(-score, kind="stable")[:count]


def _concat(a, b):
    """Two candidate batches (or arrays) as one, a's rows first."""
    return jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a, b)


def _with_clearance(c, clear):
    """The candidate batch with feasibility (and so force closure) also requiring clearance (N,) bool."""
    return c._replace(feasible=c.feasible & clear, force_closure=c.force_closure & clear)
