"""The torque-limited hold score of candidate actions before simulation (``kernels.hold`` on the planner's target).

``hold_scores(actions, target, mu, mass)`` runs ``kernels.hold.grasp_hold``
on every action (batched, jit-compiled once per dtype) with:

- contacts from the planner's completed field (``dgcg.Target.field``) at the
  action's h, the centre and torque scale of the target;
- loads: DexGraspBench's six pulls, ``kernels.hold.PULL_ACCEL`` (10 m/s^2) x
  ``mass`` along world +-x, +-y, +-z at the centre (the -z pull covers
  gravity, 9.81 m/s^2); ``mass`` is the perceived one
  (``perceived.target_body``: volume x the material's density prior);
- actuator limits (``hand_limits``): the hand MJCF's servo force ranges, which
  are the RH56's measured fingertip force thresholds (about 7 N for the
  fingers, 13 N for the thumb bend; ``facts/hardware.md`` 1.10) through the
  links' lever arms; a load that drives a DOF open meets the lead screw,
  ``HOLD_FACTOR_ASSUMED`` (3) x that limit; the motor pulls a DOF open with at
  most its limit.

``HOLD_FACTOR_ASSUMED`` is an assumption, not a sourced figure: no holding
(back-drive) limit of the RH56's lead screws is published. ``facts/hardware.md``
1.10 gives the driving forces only (index 7.06 N, middle 6.47 N, thumb bend
12.93 N at raw 1000); its middle-finger "force-limit overshoot" (a peak of
1556 against a limit of 500 at speed 1000) is a transient of the force
control, not a static holding limit, and is not used. The value is the
simulator's own assumption (``sim.robot.HOLD_FORCE_FACTOR``), so that the
score and the world share one hand model; where the figure is measured on
hardware, it replaces both.

The margin (>= 1: every pull held within the limits) ranks and culls
candidates; its gradient in the action's pose (at fixed h) is the LP's
(``kernels.hold``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from edgs_jax import robots
from edgs_jax.sim.robot import HOLD_FORCE_FACTOR
from edgs_jax.verify.model import check_actions
from edgs_kernels.closing import placed_field
from edgs_kernels.hold import DEFAULT_CAP, HoldMargin, grasp_hold, hold_loads


HOLD_FACTOR_ASSUMED = HOLD_FORCE_FACTOR  # holding limit / driving limit of the lead screws: an ASSUMPTION (docstring)


@functools.cache
def hand_limits(hold_factor: float = HOLD_FACTOR_ASSUMED) -> tuple[np.ndarray, np.ndarray]:
    """(tau_lo (6,), tau_hi (6,)) N m at the six driver joints: minus the driving limit, and
    ``hold_factor`` x it (the lead screws' holding limit)."""
    m = mujoco.MjModel.from_xml_path(str(robots.model_path(robots.HAND_FILE)))
    force = np.asarray(m.actuator_forcerange, float)
    return force[:, 0].copy(), hold_factor * force[:, 1]


@functools.cache
def _batch(num_edges: int, with_torsion: bool):
    hand = robots.inspire_hand()
    points = robots.inspire_hand_points()

    def one(field, action, mu, center, scale, loads, lo, hi, torsion, cap):
        return grasp_hold(hand, points, placed_field(field), action, mu, center, scale, loads, lo, hi,
                          num_edges=num_edges, torsion=torsion if with_torsion else 0.0, cap=cap)

    return jax.jit(jax.vmap(one, in_axes=(None, 0, None, None, None, None, None, None, None, None)))


def hold_scores(actions, target, mu: float, mass: float, torsion: float = 0.02, num_edges: int = 8,
                hold_factor: float = HOLD_FACTOR_ASSUMED, cap: float = DEFAULT_CAP, dtype=jnp.float32) -> HoldMargin:
    """``kernels.hold.HoldMargin`` of every action (k, 12) world on the planner's ``Target`` (NumPy arrays:
    margin (k,), scales (k, 6), converged (k,), tau (k, 6, 6)). mu: friction; mass: kg; torsion: the
    soft-finger coefficient (m, the planner's); dtype: float32 (the planner's) or float64."""
    A = check_actions(actions)
    lo, hi = hand_limits(float(hold_factor))
    field = jax.tree.map(lambda x: jnp.asarray(x, dtype), target.field)
    c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    out = _batch(int(num_edges), bool(torsion))(field, c(A), c(mu), c(target.center), c(target.torque_scale),
                                               c(hold_loads(mass)), c(lo), c(hi), c(torsion), c(cap))
    return HoldMargin(*(np.asarray(x) for x in out))
