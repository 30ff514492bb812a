"""Gradient refinement of grasp actions: a differentiable grasp energy and a batched optax descent.

Every term is a pure JAX function of the 12-D action a = [p (3), r (3), h (6)]
(world wrist pose, rotation vector, hand configuration), so ``jax.grad``
refines many candidates at once. For one action, with the fingers that should
touch (``active`` (C,), e.g. a closing's ``contact_active``) and whether the
palm does:

- quality: ``-soft_epsilon / QUALITY_SCALE`` of the contact wrenches at the
  action (``closing.contacts_at``: each finger's point of least clearance,
  projected onto the surface; the friction cones of ``wrench``), over the
  exact solver's candidate directions at the current wrenches, held constant
  (``quality.epsilon_surrogate``). Raising it pushes the grasp into, or deeper
  into, force closure.
- gap: ``sum (clearance / GAP_SCALE)^2`` over the active contacts: the
  touching fingers stay on the surface while the hand moves.
- penetration: ``sum (max(-c, 0) / PENETRATION_SCALE)^2`` over every hand
  sample point, c its clearance from the object and from the table (world
  z = 0).
- clutter (with a ``Clutter``): ``sum (max(margin - c, 0) / CLUTTER_SCALE)^2``
  over the closed hand and the approach sweep (the hand opened by
  ``approach_open`` on its closing DOFs, ``approach`` m back along its palm
  normal; ``kernels.clutter.approach_sweep``), c the clearance from the other
  objects.

The energy is their weighted sum (``RefineWeights``). ``refine_grasps`` runs
Adam on the actions (of this energy or of any other function of the action)
in the units of ``ACTION_SCALE`` (about one such step per iteration at
learning rate 1), keeps h in [0, 1] and returns each candidate's
lowest-energy iterate. The contacts it ends on are a proposal: the caller
re-scores the refined pose with the exact kernel (``candidates``), which closes
the fingers again, so a refined candidate is judged exactly like a sampled one.

Batch: ``refine_grasps`` is vmapped inside; Adam's statistics are elementwise,
so each candidate's descent is independent of the others in its batch.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from edgs_kernels.closing import PlacedField, contacts_at
from edgs_kernels.clutter import approach_sweep
from edgs_kernels.hand_points import HandPoints, points_at
from edgs_kernels.kinematic_tree import KinematicTree
from edgs_kernels.quality import DEFAULT_TEMPERATURE, candidate_directions, soft_epsilon
from edgs_kernels.rotations import quat_to_mat, rotvec_to_mat
from edgs_kernels.sdf import SDFField, sdf
from edgs_kernels.wrench import contact_wrenches

QUALITY_SCALE = 0.01  # epsilon (wrench units) worth one unit of energy
GAP_SCALE = 0.002  # m: an active contact this far off the surface costs one unit
PENETRATION_SCALE = 0.002  # m: a point this deep in the object or the table costs one unit
CLUTTER_SCALE = 0.005  # m: a point this far inside the clutter margin costs one unit
# One Adam step at learning rate 1 moves each coordinate by about this: 2 mm, 0.02 rad, 0.02 of h.
ACTION_SCALE = np.array([0.002] * 3 + [0.02] * 3 + [0.02] * 6)


class RefineWeights(NamedTuple):
    """Weights of the energy's terms (module docstring); 0 switches a term off."""

    quality: float = 1.0
    gap: float = 1.0
    penetration: float = 1.0
    clutter: float = 1.0


class Energy(NamedTuple):
    """One action's energy: total () and its terms (), unweighted; quality is the soft epsilon itself."""

    total: jax.Array
    quality: jax.Array
    gap: jax.Array
    penetration: jax.Array
    clutter: jax.Array


class Refined(NamedTuple):
    """Result of ``refine_grasps`` for N actions.

    actions: (N, 12) each candidate's lowest-energy iterate; energy: (N,) its energy;
    start_energy: (N,) the energy of the input; history: (steps + 1, N) the energy at every iterate.
    """

    actions: jax.Array
    energy: jax.Array
    start_energy: jax.Array
    history: jax.Array


class Clutter(NamedTuple):
    """The other objects for the clutter term.

    field: ``SDFField`` of them in world coordinates; margin: () m the hand keeps from them;
    approach: () m of straight approach along minus the palm normal that is swept too;
    approach_open: () h units the closing DOFs are opened by on that approach; rigid: optional
    (points (W, 3) m, radii (W,) m) fixed in the hand frame (the wrist behind it).
    """

    field: SDFField
    margin: jax.Array | float = 0.0
    approach: jax.Array | float = 0.0
    approach_open: jax.Array | float = 0.0
    rigid: tuple | None = None


def _sq_excess(c: jax.Array, limit, scale: float) -> jax.Array:
    return jnp.sum((jnp.maximum(limit - c, 0.0) / scale) ** 2)


def grasp_energy(
    hand: KinematicTree,
    points: HandPoints,
    scene: PlacedField,
    action: jax.Array,
    active: jax.Array,
    palm_active: jax.Array,
    mu: jax.Array,
    center: jax.Array,
    torque_scale: jax.Array,
    torsion: jax.Array,
    clutter: Clutter | None = None,
    weights: RefineWeights = RefineWeights(),
    body_points: HandPoints | None = None,
    directions: jax.Array | None = None,
    num_edges: int = 8,
    n_sweep: int = 5,
    temperature=DEFAULT_TEMPERATURE,
) -> Energy:
    """The energy of one action (12,) (module docstring); differentiable in the action.

    active: (C,) bool fingers that should touch (``points.closing`` order); palm_active: () bool.
    mu, center (3,), torque_scale, torsion: as ``contact_wrenches``. clutter: optional ``Clutter``
    (the other objects, the margin and the approach swept; None: no clutter term). body_points:
    the sample points of the penetration and clutter terms (default ``points``; a coarser set of
    the same hand is cheaper, e.g. the planner's clearance points); the contacts always use
    ``points``. directions: optional (4, 6) support directions of the quality term (default: the
    exact solver's at the current wrenches, held constant); n_sweep, num_edges: static ints.
    """
    dtype = action.dtype
    pose, h = action[:6], jnp.clip(action[6:], 0.0, 1.0)
    touch = contacts_at(hand, points, scene, pose[:3], pose[3:], h)
    mask = jnp.concatenate([jnp.asarray(active, bool), jnp.asarray(palm_active, bool)[None]])
    wrenches = contact_wrenches(
        jnp.concatenate([touch.pos, touch.palm_pos[None]]), jnp.concatenate([touch.normal, touch.palm_normal[None]]),
        mu, center, torque_scale, num_edges=num_edges, mask=mask, torsion=torsion)
    if directions is None:
        directions = candidate_directions(jax.lax.stop_gradient(wrenches))
    quality = soft_epsilon(wrenches, jax.lax.stop_gradient(directions), temperature)
    gaps = jnp.concatenate([touch.clearance, touch.palm_clearance[None]])
    gap = jnp.sum(jnp.where(mask, (gaps / GAP_SCALE) ** 2, 0.0))
    # Every sample point at h, in the world and in the object's frame.
    body = points if body_points is None else body_points
    R = rotvec_to_mat(pose[3:])
    radius = body.radius.astype(dtype)
    p_world = points_at(hand, body, h) @ R.T + pose[None, :3]
    R_wf = quat_to_mat(scene.quat.astype(dtype))
    p_field = (p_world - scene.pos.astype(dtype)[None, :]) @ R_wf
    penetration = (_sq_excess(sdf(scene.field, p_field) - radius, 0.0, PENETRATION_SCALE)
                   + _sq_excess(p_world[:, 2] - radius, 0.0, PENETRATION_SCALE))
    crowd = jnp.zeros((), dtype)
    if clutter is not None:
        closing = np.asarray(points.closing)
        h_open = h.at[closing].set(jnp.clip(h[closing] - clutter.approach_open, 0.0, 1.0))
        sweep, r_sweep = approach_sweep(hand, body, pose, h_open, jnp.asarray(clutter.approach, dtype), n_sweep,
                                        clutter.rigid)
        crowd = (_sq_excess(sdf(clutter.field, sweep) - r_sweep, clutter.margin, CLUTTER_SCALE)
                 + _sq_excess(sdf(clutter.field, p_world) - radius, clutter.margin, CLUTTER_SCALE))
    total = (-weights.quality * quality / QUALITY_SCALE + weights.gap * gap + weights.penetration * penetration
             + weights.clutter * crowd)
    return Energy(total, quality, gap, penetration, crowd)


def refine_grasps(energy_fn, actions: jax.Array, *per_candidate, steps: int = 30, learning_rate=1.0) -> Refined:
    """Adam descent of an energy of the action for actions (N, 12), each candidate on its own.

    energy_fn(action (12,), *row) -> ``Energy`` (its total is descended) or a () scalar, row: the
    candidate's slice of each array of ``per_candidate`` (leading axis N), e.g. ``grasp_energy`` with
    the shared arguments bound and (active, palm_active) per candidate::

        energy = lambda a, active, palm: grasp_energy(hand, points, scene, a, active, palm, mu, c, L, torsion)
        refine_grasps(energy, actions, active, palm_active, steps=40, learning_rate=0.5)

    steps: static number of gradient steps (>= 1); learning_rate in ``ACTION_SCALE`` units; h is kept
    in [0, 1]. A non-finite gradient entry is treated as zero. Jit at the caller (``steps`` static).
    """
    actions = jnp.asarray(actions)
    if actions.ndim != 2 or actions.shape[1] != 12:
        raise ValueError(f"actions must be (N, 12) [position, rotation vector, h], got {actions.shape}")
    if int(steps) < 1:
        raise ValueError(f"refine_grasps needs steps >= 1, got {steps}")
    for k, x in enumerate(per_candidate):
        if jnp.ndim(x) == 0 or jnp.shape(x)[0] != actions.shape[0]:
            raise ValueError(f"per-candidate argument {k} must have a leading axis of the {actions.shape[0]} "
                             f"actions, got shape {jnp.shape(x)}")
    dtype = actions.dtype
    scale = jnp.asarray(ACTION_SCALE, dtype)

    def energy(z, *row):
        e = energy_fn(z * scale, *row)
        return e.total if isinstance(e, Energy) else e

    batch = jax.vmap(energy)

    def total(z):
        e = batch(z, *per_candidate)
        return jnp.sum(e), e

    optimizer = optax.adam(learning_rate)
    h_hi = (1.0 / scale[6:])[None, :]

    def step(carry, _):
        z, state, best_z, best_e = carry
        (_, e), g = jax.value_and_grad(total, has_aux=True)(z)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        better = e < best_e
        best_z = jnp.where(better[:, None], z, best_z)
        best_e = jnp.where(better, e, best_e)
        updates, state = optimizer.update(g, state, z)
        z = optax.apply_updates(z, updates)
        z = z.at[:, 6:].set(jnp.clip(z[:, 6:], 0.0, h_hi))
        return (z, state, best_z, best_e), e

    z0 = actions / scale[None, :]
    init = (z0, optimizer.init(z0), z0, jnp.full(actions.shape[0], jnp.inf, dtype))
    (z, _, best_z, best_e), history = jax.lax.scan(step, init, None, length=int(steps))
    last = total(z)[1]  # the final iterate counts too
    better = last < best_e
    best_z = jnp.where(better[:, None], z, best_z)
    best_e = jnp.where(better, last, best_e)
    return Refined(best_z * scale[None, :], best_e, history[0], jnp.concatenate([history, last[None]]))
