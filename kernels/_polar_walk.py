"""Vertex walks on the polar of the wrench hull, batch-last (private).

For H = conv(w_i) with the origin inside, epsilon = min over unit u of
max_i w_i . u = 1 / max{|y| : W y <= 1}: the farthest vertex of the polar
polytope P = {y : W y <= 1}. A point y on the boundary of P is a supporting
hyperplane of H (normal y/|y|, offset max_i w_i . y/|y|), so every point a walk
reaches gives an upper bound on epsilon.

One walk: from y = 0 move along a start direction until a constraint blocks
(the ray from the origin meets the boundary of P), then keep moving along free
directions of the current face (each move increases |y|) until six constraints
are active (a vertex), then pivot to the adjacent vertex of largest norm while
that increases |y| (best-neighbour rule). Every move is a simplex pivot on the
tableau T = W E (E: a 6x6 basis of move directions), O(k * 6) per step. If a
move meets no blocking constraint, P is unbounded: its direction d has
W d <= 0, so max_i w_i . d/|d| <= 0 and the origin is not interior; the walk
records d.

A walk stops at a local maximum of |y| and P has many: single walks reached the
global one 71-75% of the time on random 5-contact grasps (``quality.py`` has the
multi-start figures). So each lane (one grasp) runs walks back to back, from
start directions +-e_1, ..., +-e_6 of the lane's walk frame (the caller rotates
W into it), for a fixed budget of steps, keeping the farthest point reached:
no lane idles while others finish (a batch of independent walks would run until
its longest walk ends; walk lengths vary 7-30 steps, about 11 on average).

Degenerate vertices (facets through a whole friction polygon are common: its 8
edges are coplanar) are broken by perturbing the right-hand sides,
W y <= 1 + delta_i, delta_i < 1e-9 (float64) or 1e-4 (float32); callers
evaluate max_i w_i . u on the returned directions, so the perturbation only
steers the walk and never enters the value (beyond landing on the perturbed
vertex: float32 errors are ~4e-5 at the median). Smaller float32 perturbations
(1e-6) gave better medians but more walks stuck on near-ties: 1.3% instead of
0.4% of closed 3-5 contact grasps with epsilon >= 1e-3 off by more than 1%.

Layout: the batch ("lanes") is the *last* axis of every array, so elementwise
work vectorises across lanes and reductions run over leading axes (measured
here, float32, 4,096 lanes: the same step written for ``vmap``, batch first,
took 1.8x longer). ``argmin`` is avoided: XLA:CPU ran it 5x slower than
``min``. The ratio test packs the row index into the low mantissa bits of the
non-negative ratio (its bit pattern orders like its value), so one integer
``min`` gives step and blocking row; the truncation rounds steps down, which
keeps every slack >= 0 (exact steps cost float32 accuracy: 1.5% of closed
grasps > 1% off instead of 1.2%). Best chunk size here: 64-128 lanes
(0.30 us per lane-step, float32); 32 lanes: 0.52 (kernel launches), 256: 0.6
(cache).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

MAX_WALK_STEPS = 32  # a walk this long (rare cycling on degenerate vertices) is cut
_GOLDEN = 0.6180339887498949
# Start s moves first along column FIRST_MOVES[s % 12] (0-5: +e_q, 6-11: -e_q).
FIRST_MOVES = np.array([0, 7, 2, 9, 4, 11, 6, 1, 8, 3, 10, 5])


class _Lanes(NamedTuple):
    tableau: jnp.ndarray  # (k, 6, L) T = W E
    basis: jnp.ndarray  # (6, 6, L) E; column q is a move direction
    y: jnp.ndarray  # (6, L) current point of P
    slack: jnp.ndarray  # (k, L) b - W y >= 0
    basic_row: jnp.ndarray  # (6, L) int32 constraint tied to column q (-1: free column)
    walk_step: jnp.ndarray  # (L,) int32 steps into the current walk
    start: jnp.ndarray  # (L,) int32 index of the current walk
    best: jnp.ndarray  # (6, L) farthest point of P reached so far
    best_sq: jnp.ndarray  # (L,) its |y|^2 (0: none yet)
    best_rows: jnp.ndarray  # (6, L) int32 its active constraints (-1: none)
    best_mu: jnp.ndarray  # (6, L) their multipliers: y = sum_q mu_q w_{row_q}
    ray: jnp.ndarray  # (6, L) recession direction once unbounded, else 0
    unbounded: jnp.ndarray  # (L,) bool


def perturbed_rhs(k: int, dtype) -> np.ndarray:
    """(k, 1) right-hand sides 1 + delta_i, a fixed low-discrepancy pattern."""
    delta = 1e-9 if jnp.dtype(dtype) == jnp.float64 else 1e-4
    return (1.0 + delta * ((np.arange(k) * _GOLDEN) % 1.0))[:, None].astype(dtype)


def first_index(mask: jnp.ndarray) -> jnp.ndarray:
    """One-hot (same shape) of the first True along axis 0; all False where none."""
    n = mask.shape[0]
    iota = jnp.arange(n).reshape((n,) + (1,) * (mask.ndim - 1))
    first = jnp.min(jnp.where(mask, iota, n), axis=0)
    return iota == first[None]


def _first_position(mask: jnp.ndarray) -> jnp.ndarray:
    """Index (L,) of the first True along axis 0 (n where none)."""
    n = mask.shape[0]
    iota = jnp.arange(n, dtype=jnp.int32).reshape((n,) + (1,) * (mask.ndim - 1))
    return jnp.min(jnp.where(mask, iota, n), axis=0)


def _pack_row(ratio: jnp.ndarray, valid: jnp.ndarray, row, bits: int) -> jnp.ndarray:
    """Sortable integer keys of non-negative ratios with their row index in the low ``bits`` bits.

    For x >= 0 the IEEE bit pattern orders like the value, so one integer
    ``min`` over rows gives the (truncated) least ratio and the row attaining it.
    The truncation (``bits`` mantissa bits) only rounds the step down; callers
    take the decoded value, which never passes the true minimum.
    """
    itype = jnp.int64 if ratio.dtype == jnp.float64 else jnp.int32
    raw = jax.lax.bitcast_convert_type(jnp.maximum(ratio, 0.0), itype)
    return jnp.where(valid, (raw & ~((1 << bits) - 1)) | jnp.asarray(row, itype), jnp.iinfo(itype).max)


def _unpack(key: jnp.ndarray, bits: int, dtype):
    """(value (truncated, +inf for no row), row index) of packed keys."""
    itype = key.dtype
    none = key == jnp.iinfo(itype).max
    value = jax.lax.bitcast_convert_type(key & ~((1 << bits) - 1), dtype)
    return jnp.where(none, jnp.inf, value), (key & ((1 << bits) - 1)).astype(jnp.int32)


class _Move(NamedTuple):
    """The move each lane takes this step (all (L,) unless noted)."""

    q_on: jnp.ndarray  # (6, L) bool one-hot of the moving column
    sigma: jnp.ndarray  # +1: along +E_q, -1: along -E_q
    t: jnp.ndarray  # step length (0 where the lane stops)
    row: jnp.ndarray  # int32 blocking (entering) constraint
    stop: jnp.ndarray  # bool: no move (local maximum, unbounded, capped or exhausted)
    unbounded: jnp.ndarray  # bool: an allowed move meets no constraint
    ray_sign: jnp.ndarray  # (6, L) +-1 on the unbounded move's column, else 0
    y_e: jnp.ndarray  # (6, L) y . E_q: the multipliers where all columns are basic
    y_sq: jnp.ndarray  # |y|^2


def _ratio_tests(lanes: _Lanes, wnorm, bits: int, tol_ratio):
    """Step length and blocking row of the 12 moves +-E_q: (steps (12, L), rows (12, L), |E_q| (6, L))."""
    t_mat = lanes.tableau
    enorm = jnp.sqrt(jnp.sum(lanes.basis * lanes.basis, axis=0))  # (6, L)
    scaled = tol_ratio * wnorm[:, None, :] * enorm[None]
    ratio = lanes.slack[:, None, :] / t_mat
    rows_iota = jnp.arange(t_mat.shape[0])[:, None, None]
    key_plus = jnp.min(_pack_row(ratio, t_mat > scaled, rows_iota, bits), axis=0)
    key_minus = jnp.min(_pack_row(-ratio, t_mat < -scaled, rows_iota, bits), axis=0)
    steps, rows = _unpack(jnp.concatenate([key_plus, key_minus]), bits, t_mat.dtype)
    return steps, rows, enorm


def _choose(lanes: _Lanes, steps, rows, enorm, num_starts: int, tol_gain) -> _Move:
    """Best-neighbour rule: free moves first (they complete the vertex), then the largest |y| gain."""
    dtype = steps.dtype
    y_e = jnp.sum(lanes.y[:, None, :] * lanes.basis, axis=0)  # (6, L)
    finite = jnp.isfinite(steps)
    t_fin = jnp.where(finite, steps, 0.0)
    gain = 2.0 * t_fin * jnp.concatenate([y_e, -y_e]) + t_fin**2 * jnp.concatenate([enorm, enorm]) ** 2
    free = lanes.basic_row < 0
    first_move = jnp.asarray(FIRST_MOVES)[lanes.start % 12]  # (L,)
    allowed = jnp.where(
        (lanes.walk_step == 0)[None],
        jnp.arange(12)[:, None] == first_move[None],
        jnp.concatenate([free, jnp.ones_like(free)]),  # +E_q only while column q is free
    )
    any_free = jnp.any(free, axis=0)
    preferred = allowed & jnp.where(any_free[None], jnp.concatenate([free, free]), True)
    unbounded_move = allowed & ~finite
    unbounded = jnp.any(unbounded_move, axis=0)
    y_sq = jnp.sum(lanes.y * lanes.y, axis=0)
    score = jnp.where(preferred & finite, gain, -jnp.inf)
    best_gain = jnp.max(score, axis=0)
    improves = any_free | (best_gain > tol_gain * y_sq)
    stop = unbounded | ~improves | (lanes.walk_step >= MAX_WALK_STEPS) | (lanes.start >= num_starts)
    move = _first_position(score == best_gain[None])  # (L,)
    move_on = jnp.arange(12)[:, None] == move[None]
    ray_move = _first_position(unbounded_move)
    ray_on = jnp.arange(6)[:, None] == (ray_move % 6)[None]
    return _Move(
        q_on=jnp.arange(6)[:, None] == (move % 6)[None],
        sigma=jnp.where(move >= 6, -1.0, 1.0).astype(dtype),
        t=jnp.where(stop, 0.0, jnp.sum(jnp.where(move_on, t_fin, 0.0), axis=0)),
        row=jnp.max(jnp.where(move_on, rows, 0), axis=0),
        stop=stop,
        unbounded=unbounded,
        ray_sign=jnp.where(ray_on, jnp.where(ray_move >= 6, -1.0, 1.0)[None], 0.0).astype(dtype),
        y_e=y_e,
        y_sq=y_sq,
    )


def _pivot(lanes: _Lanes, mv: _Move):
    """Gauss-Jordan pivot on (row, q) and the step along sigma E_q: (tableau, basis, slack, y)."""
    t_mat = lanes.tableau
    k = t_mat.shape[0]
    i_on = (jnp.arange(k)[:, None] == mv.row[None]) & ~mv.stop[None]  # (k, L)
    col_t = jnp.sum(jnp.where(mv.q_on[None], t_mat, 0.0), axis=1)  # (k, L)
    col_e = jnp.sum(jnp.where(mv.q_on[None], lanes.basis, 0.0), axis=1)  # (6, L)
    row_t = jnp.sum(jnp.where(i_on[:, None], t_mat, 0.0), axis=0)  # (6, L)
    pivot = jnp.sum(jnp.where(mv.q_on, row_t, 0.0), axis=0)
    pivot = jnp.where(mv.stop | (pivot == 0), 1.0, pivot)[None]
    new_col_t = col_t / pivot
    new_col_e = col_e / pivot
    row_t = jnp.where(mv.stop[None], 0.0, row_t)
    q_on = mv.q_on[None]
    tableau = jnp.where(q_on, new_col_t[:, None], t_mat - new_col_t[:, None] * row_t[None])
    tableau = jnp.where(i_on[:, None], q_on.astype(t_mat.dtype), tableau)  # entering row = e_q exactly
    basis = jnp.where(q_on, new_col_e[:, None], lanes.basis - new_col_e[:, None] * row_t[None])
    step = (mv.t * mv.sigma)[None]
    slack = jnp.where(i_on, 0.0, jnp.maximum(lanes.slack - step * col_t, 0.0))
    return tableau, basis, slack, lanes.y + step * col_e


def _step(lanes: _Lanes, wrenches, wnorm, rhs, num_starts: int, bits: int, tol_ratio, tol_gain) -> _Lanes:
    steps, rows, enorm = _ratio_tests(lanes, wnorm, bits, tol_ratio)
    mv = _choose(lanes, steps, rows, enorm, num_starts, tol_gain)
    tableau, basis, slack, y = _pivot(lanes, mv)
    # Record the farthest point so far; a lane whose walk stops restarts at y = 0, T = W, E = I.
    restart = mv.stop & (lanes.start < num_starts)
    farther = ~mv.unbounded & (mv.y_sq > lanes.best_sq) & (lanes.walk_step > 0)
    new_ray = restart & mv.unbounded & ~lanes.unbounded
    ray_dir = jnp.sum(lanes.basis * mv.ray_sign[None], axis=1)
    eye = jnp.eye(6, dtype=tableau.dtype)[:, :, None]
    return _Lanes(
        tableau=jnp.where(restart[None, None], wrenches, tableau),
        basis=jnp.where(restart[None, None], eye, basis),
        y=jnp.where(restart[None], 0.0, y),
        slack=jnp.where(restart[None], rhs, slack),
        basic_row=jnp.where(restart[None], -1, jnp.where(mv.q_on & ~mv.stop[None], mv.row[None], lanes.basic_row)),
        walk_step=jnp.where(restart, 0, lanes.walk_step + 1),
        start=lanes.start + restart,
        best=jnp.where(farther[None], lanes.y, lanes.best),
        best_sq=jnp.where(farther, mv.y_sq, lanes.best_sq),
        best_rows=jnp.where(farther[None], lanes.basic_row, lanes.best_rows),
        best_mu=jnp.where(farther[None], mv.y_e, lanes.best_mu),
        ray=jnp.where(new_ray[None], ray_dir, lanes.ray),
        unbounded=lanes.unbounded | new_ray,
    )


def multi_walk(wrenches: jnp.ndarray, num_starts: int, budget: int):
    """Back-to-back walks per lane within a fixed step budget.

    wrenches: (k, 6, L), one grasp per lane (already in the walk frame).
    num_starts: walks per lane at most; budget: static total steps per lane.
    Returns (directions (3, 6, L), rows (2, 6, L), weights (2, 6, L),
    unbounded (L,)). Directions: the farthest point of P reached (unit), the
    running walk's point, and a recession direction where P is unbounded
    (``unbounded``); missing entries repeat an earlier one (never 0). For the
    first two, rows/weights are the active constraints and their normalised
    multipliers (y proportional to sum_q weight_q w_{row_q}; weights sum to 1,
    0 on free columns): the KKT weights that make d epsilon / d w_i = weight_i u.
    """
    k, _, lanes_n = wrenches.shape
    dtype = wrenches.dtype
    eps = float(jnp.finfo(dtype).eps)
    wnorm = jnp.sqrt(jnp.sum(wrenches * wrenches, axis=1))
    rhs = jnp.asarray(perturbed_rhs(k, dtype))
    bits = max(1, int(np.ceil(np.log2(k))))
    state = _Lanes(
        tableau=wrenches,
        basis=jnp.broadcast_to(jnp.eye(6, dtype=dtype)[:, :, None], (6, 6, lanes_n)),
        y=jnp.zeros((6, lanes_n), dtype),
        slack=jnp.broadcast_to(rhs, (k, lanes_n)),
        basic_row=jnp.full((6, lanes_n), -1, jnp.int32),
        walk_step=jnp.zeros(lanes_n, jnp.int32),
        start=jnp.zeros(lanes_n, jnp.int32),
        best=jnp.zeros((6, lanes_n), dtype),
        best_sq=jnp.zeros(lanes_n, dtype),
        best_rows=jnp.full((6, lanes_n), -1, jnp.int32),
        best_mu=jnp.zeros((6, lanes_n), dtype),
        ray=jnp.zeros((6, lanes_n), dtype),
        unbounded=jnp.zeros(lanes_n, bool),
    )
    state = jax.lax.fori_loop(
        0, budget, lambda _, s: _step(s, wrenches, wnorm, rhs, num_starts, bits, 64.0 * eps, 64.0 * eps), state
    )
    return _candidates(state)


def _candidates(state: _Lanes):
    """The outputs of :func:`multi_walk` from the final lane state."""
    lanes_n = state.y.shape[-1]
    dtype = state.y.dtype
    axis = jnp.zeros((6, lanes_n), dtype).at[0].set(1.0)
    current = _unit(state.y, axis)
    best = _unit(state.best, current)
    current = _unit(state.y, best)
    ray = jnp.where(state.unbounded[None], _unit(state.ray, best), best)
    y_e = jnp.sum(state.y[:, None, :] * state.basis, axis=0)
    has_best = state.best_sq > 0
    rows = jnp.stack([jnp.where(has_best[None], state.best_rows, state.basic_row), state.basic_row])
    weights = jnp.stack([jnp.where(has_best[None], state.best_mu, y_e), y_e])
    weights = jnp.where(rows >= 0, jnp.maximum(weights, 0.0), 0.0)
    total = jnp.sum(weights, axis=1, keepdims=True)
    weights = weights / jnp.where(total > 0, total, 1.0)
    return jnp.stack([best, current, ray]), jnp.maximum(rows, 0), weights, state.unbounded


def _unit(v: jnp.ndarray, fallback: jnp.ndarray) -> jnp.ndarray:
    """Columns of v (6, L) scaled to unit length; zero columns take ``fallback``."""
    sq = jnp.sum(v * v, axis=0)
    ok = sq > 0
    return jnp.where(ok[None], v / jnp.sqrt(jnp.where(ok, sq, 1.0))[None], fallback)
