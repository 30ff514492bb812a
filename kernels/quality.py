"""Grasp quality from contact wrenches: epsilon, force closure, a smooth surrogate.

One grasp per call (``wrenches`` (k, 6), e.g. from :func:`contact_wrenches`);
batch with ``jax.vmap`` (a ``custom_vmap`` hands the whole batch to a
batch-last solver). Float32 and float64 follow the input.

Definitions (``design.md``). H = conv(w_1..w_k) is the grasp wrench space (L1).
Force closure: the origin lies strictly inside H. Epsilon (Ferrari-Canny, L1):
the radius of the largest origin-centred ball inside H, i.e. the smallest facet
offset of H. Here epsilon is *signed*: outside H it is minus the distance from
the origin to H. Both cases are one formula,

    epsilon = min over unit u of h(u),    h(u) = max_i w_i . u  (support function),

so the value is continuous across the boundary of force closure and tells a
refiner how far a grasp is from closing.

Algorithm. Every direction u gives h(u) >= epsilon; the solver proposes a few
directions and epsilon is the least support value among them: an upper bound,
exact when a proposal is the minimiser.
- Outside H the minimiser is u = -x*/|x*|, x* the point of H nearest the origin:
  a convex QP, solved exactly by Wolfe's min-norm-point method (``_min_norm.py``).
  It runs on every grasp first; where it certifies the origin outside H (a
  converged x* with min_i w_i . x* > 0), epsilon = -|x*| and the walks below are
  skipped (``_gws_solver.py``: the batch is reordered so that only the chunks
  holding the other grasps run them).
- Inside H, epsilon = 1/max{|y| : W y <= 1}, the farthest vertex of the polar
  polytope P; each vertex of P is a facet of H. ``_polar_walk.py`` runs simplex-
  style tableau walks on P (ray from 0 to the boundary, free moves to a vertex,
  then best-neighbour pivots while |y| grows), back to back from different start
  directions within a fixed pivot budget per grasp (``budget``), and keeps the
  farthest vertex. A walk that meets an unbounded edge proves the origin is not
  interior and returns that recession direction (h <= 0 there).
- Measured on random 5-contact, 8-edge grasps (qhull as the truth): a single
  walk ends at the farthest vertex for 75% of closed grasps (89% when the
  first start is the Mahalanobis direction -C^-1 m of the wrench cloud, used
  here); best-neighbour pivots beat steepest-multiplier (Dantzig) pivots (47%
  for one walk, 91% exact with 8 walks against 99.4%); misses are nearly
  independent across starts; a tabu search continuing past local maxima was
  worse than restarts at equal step counts (0.8-6% of grasps off by > 1%
  against 0.5%). Error against the budget (float64 against qhull where closed,
  on the benchmark's 5-contact grasps, two seeds of 10,000, and 3-5 contact sets,
  2,000 and 10,000; ``experiments/bench_quality.py`` prints a sweep): at the
  default 96 steps p99 ~8e-10 and 0.25-0.36% of closed grasps more than 1% high,
  the rest exact; 88 steps 0.34-0.51%, 80 steps 0.44-0.63%, 72 steps 0.57-0.82%,
  64 steps 0.73-1.14% (on three of the four sets over the 1% that a p99 <= 1%
  goal allows). The errors are all-or-nothing (a missed facet), so the share
  above 1% is the margin that counts, not the p99. 96 is kept: 88 or 80 steps
  would still meet that goal in float64 (1.07x, 1.12x faster than 96) but about
  double float32's share above 1% where epsilon >= 1e-3 (the test's 2,000 sets:
  0.41% at 96 steps, 0.81% at 88, 0.95% at 80, against its 1% limit).
- Speed of skipping the walks (2-core CPU under load 4.5-5, warm, same process
  and inputs against the previous order of work, walks on every grasp):
  ``experiments/bench_quality.py``'s 10,000 grasps (40-41% certified outside)
  float32 1.86x (35,400 grasps/s), float64 1.49x (18,600); a planner-like batch
  of 1,024 of them with 51 in force closure (93-95% certified outside) 4.4x
  float32 (13 ms against 59), 4.8x float64.
- Rejected alternatives, measured: qhull facet enumeration (exact; 1,660
  facets and 4-15 ms per 40-wrench grasp here, load-dependent); direction
  sampling (an upper bound; 72% high at the median in the issue's trial);
  an expanding polytope (EPA, exact) simulated with qhull: 5.6 iterations on
  average, but its inner hull already has 352 facets on average and 1,417 at
  most, too many for fixed-size batched buffers.

Force closure is ``epsilon > tol``, tol = 128 machine epsilons of the largest
wrench norm. It matches the LP test outside the band |epsilon| <= tol: outside
H Wolfe's distance is exact; a polar walk that meets an unbounded direction
gives h <= ~0 (origin on or outside the boundary); inside, every candidate is
an upper bound, so a true epsilon above tol is never reported below it.
Float32 (measured on 3-5 contact sets against qhull, 2,000 and 10,000): where
epsilon >= 1e-3 (wrench units) the p99 relative error is 3-6e-4 and 0.2-0.4% of
closed grasps are off by more than 1% (float64: 0.3%); below that, float32
rounding of the far polar vertices (|y| ~ 1/epsilon) dominates (errors of 1-15%
at epsilon ~ 1e-5; over all closed grasps the p99 is 2-11%, against float64's
~8e-10): use float64 where near-boundary values matter. The float32 verdict
matched qhull's on every test grasp with |epsilon| >= 1e-3; nearer the boundary
it differs from the LP's on 8 of 9,961 benchmark grasps and 79 of 9,820 3-5
contact sets (float64: 0 and 2, the two with qhull epsilon ~ 0).

Gradients: ``epsilon`` differentiates as d epsilon / d w_i = lambda_i u*, the
envelope theorem with the KKT weights lambda of the minimising direction u*
(the facet's barycentric weights of the foot point inside H, Wolfe's weights
outside): exact wherever epsilon is differentiable. :func:`epsilon_surrogate`
is smooth with finite gradients everywhere (its own docs).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from edgs_kernels._gws_solver import MAX_STARTS, directions_fn

DEFAULT_BUDGET = 96  # pivot steps of the polar walks per grasp (chosen by measurement: module docs)
DEFAULT_TEMPERATURE = 1e-3  # wrench units (unit normal force; torques divided by L)
_FC_TOL = 128.0  # machine epsilons of the largest wrench norm


def _check(wrenches) -> jnp.ndarray:
    wrenches = jnp.asarray(wrenches)
    if wrenches.ndim != 2 or wrenches.shape[-1] != 6 or wrenches.shape[0] < 1:
        raise ValueError(f"wrenches must be (k, 6) with k >= 1 for one grasp (vmap for batches); got {wrenches.shape}")
    if not jnp.issubdtype(wrenches.dtype, jnp.floating):
        wrenches = wrenches.astype(jnp.float32)
    return wrenches


def solve(wrenches: jnp.ndarray, budget: int = DEFAULT_BUDGET):
    """The exact solver's output for one grasp, constant for autodiff.

    wrenches: (k, 6). budget: static pivot steps of the polar walks.
    Returns (directions (4, 6) unit rows, rows (4, 7) int32, weights (4, 7)).
    Directions: the farthest polar vertex the walks reached, the last walk's
    point, a recession direction where the polar is unbounded (else a repeat),
    and -x*/|x*| for the point x* of the hull nearest the origin; each bounds
    epsilon from above through its support value. Where Wolfe's method
    certifies the origin outside the hull the walks are skipped and all four
    are -x*/|x*|. rows/weights: the KKT weights
    of each (convex; the hull point sum_j weight_j w_{row_j} lies on the
    supporting plane), so that d epsilon / d w_{row_j} = weight_j u. Under
    ``jax.vmap`` the whole batch goes to the batch-last solver in one call
    (``custom_vmap``).
    """
    wrenches = jax.lax.stop_gradient(_check(wrenches))
    if int(budget) < 1:
        raise ValueError(f"budget must be an int >= 1 (pivot steps), got {budget!r}")
    return tuple(jax.lax.stop_gradient(o) for o in directions_fn(MAX_STARTS, int(budget))(wrenches))


def candidate_directions(wrenches: jnp.ndarray, budget: int = DEFAULT_BUDGET) -> jnp.ndarray:
    """The solver's candidate directions, (4, 6) unit rows (:func:`solve`)."""
    return solve(wrenches, budget)[0]


def support(wrenches: jnp.ndarray, directions: jnp.ndarray) -> jnp.ndarray:
    """Support function h(u) = max_i w_i . u of the wrench set; directions (m, 6) -> (m,)."""
    return jnp.max(jnp.sum(wrenches[:, None, :] * directions[None, :, :], axis=-1), axis=0)


def epsilon(wrenches: jnp.ndarray, budget: int = DEFAULT_BUDGET) -> jnp.ndarray:
    """Signed Ferrari-Canny epsilon (L1) of one grasp, ().

    wrenches: (k, 6). > 0: force closure, the radius of the largest
    origin-centred ball in the hull; <= 0: minus the distance from the origin to
    the hull. budget: static pivot steps of the polar walks (module docs).
    Value: min over the solver's directions of the support function. Gradient:
    d epsilon / d w_i = lambda_i u* (envelope theorem; lambda the KKT weights of
    the minimising direction u*), exact wherever epsilon is differentiable.
    """
    wrenches = _check(wrenches)
    directions, rows, weights = solve(wrenches, budget)
    values = support(wrenches, directions)  # (4,)
    best = jnp.argmin(values)
    u = directions[best]
    picked = jnp.sum(weights[best][:, None] * jnp.take(wrenches, rows[best], axis=0), axis=0)  # (6,)
    linear = picked @ u  # equals the value at an exact KKT point; carries the gradient
    return jax.lax.stop_gradient(values[best] - linear) + linear


def force_closure_tolerance(wrenches: jnp.ndarray) -> jnp.ndarray:
    """Epsilon below which a grasp is not called force closure, ()."""
    wrenches = jnp.asarray(wrenches)
    scale = jnp.sqrt(jnp.max(jnp.sum(wrenches * wrenches, axis=-1)))
    return _FC_TOL * jnp.finfo(wrenches.dtype).eps * scale


def grasp_quality(wrenches: jnp.ndarray, budget: int = DEFAULT_BUDGET) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(epsilon (), force_closure () bool) of one grasp from one computation."""
    wrenches = _check(wrenches)
    eps = epsilon(wrenches, budget)
    return eps, eps > jax.lax.stop_gradient(force_closure_tolerance(wrenches))


def force_closure(wrenches: jnp.ndarray, budget: int = DEFAULT_BUDGET) -> jnp.ndarray:
    """Whether the origin lies strictly inside the wrench hull, () bool (module docs)."""
    return grasp_quality(wrenches, budget)[1]


def soft_epsilon(wrenches: jnp.ndarray, directions: jnp.ndarray, temperature=DEFAULT_TEMPERATURE) -> jnp.ndarray:
    """Smooth min over ``directions`` of a smooth max over wrenches, ().

    soft_epsilon = -t log sum_u exp(-h_t(u) / t), h_t(u) = t log sum_i exp(w_i . u / t),
    t = temperature (wrench units). Smooth in ``wrenches`` with finite gradients
    for any finite input; for fixed directions it lies within
    [min_u h(u) - t log m, min_u h(u) + t log k] (m directions, k wrenches).
    """
    t = jnp.asarray(temperature, wrenches.dtype)
    scores = jnp.sum(wrenches[:, None, :] * directions[None, :, :], axis=-1)  # (k, m)
    h_soft = t * jax.nn.logsumexp(scores / t, axis=0)  # (m,)
    return -t * jax.nn.logsumexp(-h_soft / t)


def epsilon_surrogate(
    wrenches: jnp.ndarray, temperature=DEFAULT_TEMPERATURE, budget: int = DEFAULT_BUDGET
) -> jnp.ndarray:
    """Differentiable surrogate of the signed epsilon for gradient refinement, ().

    wrenches: (k, 6). The exact solver picks the candidate directions U
    (:func:`candidate_directions`: the walks' farthest and last points, a
    recession direction, -x*/|x*|; the minimiser of h among them), held
    constant (for a grasp certified outside the hull, -x*/|x*| four times: the
    surrogate is then h_t(u*) - t log 4); the surrogate is
    :func:`soft_epsilon` over U. Its gradient is the exact gradient of that
    smooth function at fixed U (by the envelope theorem it tends to a
    subgradient of epsilon as temperature -> 0). It spreads over all wrenches
    near the support in near-minimising directions (a grasp far from closure
    still gets a direction: push the hull's nearest face across the origin),
    and it is finite at degenerate inputs (coincident contacts, mu = 0, one
    contact, all-zero wrenches). Value: within about temperature * log k of
    epsilon where the walks are exact.
    """
    wrenches = _check(wrenches)
    return soft_epsilon(wrenches, candidate_directions(wrenches, budget), temperature)


def enclosing_radius(wrenches: jnp.ndarray, row_mask: jnp.ndarray | None = None) -> jnp.ndarray:
    """The paper's second figure: radius of the smallest sphere about the hull's centre enclosing it, ().

    wrenches: (k, 6); row_mask: (k,) bool rows to use (None: all). The centre is
    the mean of the wrench points (the hull's vertex centroid; the volume
    centroid would need the hull). Pass the mask of active rows when inactive
    contacts were padded with copies, which would shift the mean. Not a
    force-closure measure: rank by :func:`epsilon`.
    """
    wrenches = _check(wrenches)
    weight = jnp.ones(wrenches.shape[0], wrenches.dtype) if row_mask is None else jnp.asarray(row_mask, wrenches.dtype)
    centre = jnp.sum(weight[:, None] * wrenches, axis=0) / jnp.maximum(jnp.sum(weight), 1.0)
    sq = jnp.max(jnp.where(weight > 0, jnp.sum((wrenches - centre[None, :]) ** 2, axis=-1), 0.0))
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)
