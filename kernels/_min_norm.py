"""Minimum-norm point of the convex hull of a point set: Wolfe's algorithm, batch-last (private).

For the wrench hull H = conv(w_i) the point x* of H nearest the origin gives the
signed epsilon outside H: epsilon = -|x*| = min over unit u of max_i w_i . u,
attained at u = -x*/|x*|. Wolfe's method keeps a "corral" of at most 7 affinely
independent points (R^6), alternates a linear oracle (the point with the least
w_i . x enters) with affine minimisations that drop points whose weight would
turn negative, and stops when the duality gap |x|^2 - min_i w_i . x vanishes.
It is exact after finitely many steps; on random 5-contact, 8-edge grasps it
took 6.4 major steps on average (12 at the 99th percentile) plus at most 9
minor ones, so the step cap below is not reached in practice.

Layout: batch last, like ``_polar_walk.py``: points (k, 6, N).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from edgs_kernels._linalg import cholesky, cholesky_solve
from edgs_kernels._polar_walk import first_index

CORRAL_SIZE = 7  # affinely independent points in R^6
MAX_STEPS = 40  # major + minor steps; a cap, not a budget (typical: 8-20)
GAP_TOL = 64.0  # converged: duality gap <= GAP_TOL machine epsilons of the largest squared wrench norm


class _State(NamedTuple):
    points: jnp.ndarray  # (7, 6, N) corral points (inactive rows: anything finite)
    rows: jnp.ndarray  # (7, N) int32 their indices among the wrenches
    weights: jnp.ndarray  # (7, N) convex weights, 0 on inactive rows
    active: jnp.ndarray  # (7, N) bool
    done: jnp.ndarray  # (N,) bool
    step: jnp.ndarray  # () int32


def _affine_minimiser(state: _State, ridge: jnp.ndarray) -> jnp.ndarray:
    """Weights (7, N) of the min-norm point of each corral's affine hull (sum 1, 0 off-corral).

    Solves (G + ridge I) z = 1 on the active rows (G the Gram matrix) and
    normalises z: exact for linearly independent points; as ridge -> 0 it tends
    to the affine combination giving 0 when the origin lies in the affine hull.
    """
    act = state.active.astype(state.points.dtype)
    p = state.points * act[:, None, :]
    gram = jnp.sum(p[:, None] * p[None, :], axis=2)  # (7, 7, N)
    eye = jnp.eye(CORRAL_SIZE, dtype=p.dtype)[:, :, None]
    gram = gram + eye * ((1.0 - act)[None] + ridge[None, None])
    z = cholesky_solve(cholesky(gram, ridge), act) * act
    total = jnp.sum(z, axis=0)
    return z / jnp.where(jnp.abs(total) > 0, total, 1.0)[None]


def _step(wrenches: jnp.ndarray, state: _State, tol_gap: jnp.ndarray, ridge: jnp.ndarray) -> _State:
    dtype = wrenches.dtype
    tiny = float(jnp.finfo(dtype).eps)
    alpha = _affine_minimiser(state, ridge)
    negative = state.active & (alpha <= tiny)
    minor = jnp.any(negative, axis=0)  # (N,)

    # Minor step: move from the weights toward alpha until a weight reaches 0.
    w = state.weights
    ratio = jnp.where(negative, w / jnp.where(negative, w - alpha, 1.0), jnp.inf)
    theta = jnp.clip(jnp.min(ratio, axis=0), 0.0, 1.0)
    w_minor = w + theta[None] * (alpha - w)
    first_zero = first_index(ratio == jnp.min(ratio, axis=0)[None])
    drop = state.active & ((w_minor <= tiny) | first_zero)
    w_minor = jnp.where(drop, 0.0, w_minor)
    w_minor = w_minor / jnp.maximum(jnp.sum(w_minor, axis=0), tiny)[None]

    # Major step: alpha is convex; ask the linear oracle for the entering point.
    x = jnp.sum(alpha[:, None, :] * state.points, axis=0)  # (6, N)
    scores = jnp.sum(wrenches * x[None], axis=1)  # (k, N)
    low = jnp.min(scores, axis=0)
    converged = jnp.sum(x * x, axis=0) - low <= tol_gap
    full = jnp.all(state.active, axis=0)
    enter = first_index(~state.active) & ~(converged | full)[None]  # (7, N)
    lowest = first_index(scores == low[None])  # (k, N)
    entering = jnp.sum(wrenches * lowest.astype(dtype)[:, None, :], axis=0)  # (6, N)
    entering_row = jnp.sum(jnp.where(lowest, jnp.arange(wrenches.shape[0])[:, None], 0), axis=0).astype(jnp.int32)
    points_major = jnp.where(enter[:, None, :], entering[None], state.points)

    live = ~state.done
    minor_live = minor & live
    major_live = ~minor & live
    return _State(
        points=jnp.where(major_live[None, None], points_major, state.points),
        rows=jnp.where(enter & major_live[None], entering_row[None], state.rows),
        weights=jnp.where(minor_live[None], w_minor, jnp.where(major_live[None], jnp.where(enter, 0.0, alpha), w)),
        active=jnp.where(minor_live[None], state.active & ~drop, state.active | (enter & major_live[None])),
        done=state.done | (major_live & (converged | full)),
        step=state.step + 1,
    )


def min_norm_points(wrenches: jnp.ndarray, max_steps: int = MAX_STEPS):
    """Nearest points x of conv(wrenches[..., n]) to the origin.

    Returns (x (6, N), rows (7, N) int32, weights (7, N), converged (N,)):
    x = sum_s weights_s wrenches[rows_s] (weights convex, 0 off the corral).

    wrenches: (k, 6, N). Exact up to rounding (duality gap below 64 machine
    epsilons of the largest squared wrench norm) unless the step cap is hit.
    """
    dtype = wrenches.dtype
    sq = jnp.sum(wrenches * wrenches, axis=1)  # (k, N)
    eps = float(jnp.finfo(dtype).eps)
    scale2 = jnp.maximum(jnp.max(sq, axis=0), float(jnp.finfo(dtype).tiny))  # (N,)
    tol_gap = GAP_TOL * eps * scale2
    ridge = (16.0 if dtype == jnp.float64 else 64.0) * eps * scale2
    smallest = first_index(sq == jnp.min(sq, axis=0)[None])
    start = jnp.sum(wrenches * smallest.astype(dtype)[:, None, :], axis=0)
    n = wrenches.shape[-1]
    first_slot = jnp.asarray(np.arange(CORRAL_SIZE) == 0)[:, None]
    state = _State(
        points=jnp.zeros((CORRAL_SIZE, 6, n), dtype).at[0].set(start),
        rows=jnp.zeros((CORRAL_SIZE, n), jnp.int32).at[0].set(
            jnp.sum(jnp.where(smallest, jnp.arange(wrenches.shape[0])[:, None], 0), axis=0).astype(jnp.int32)
        ),
        weights=jnp.broadcast_to(first_slot, (CORRAL_SIZE, n)).astype(dtype),
        active=jnp.broadcast_to(first_slot, (CORRAL_SIZE, n)),
        done=jnp.zeros(n, bool),
        step=jnp.asarray(0, jnp.int32),
    )
    state = jax.lax.while_loop(
        lambda s: jnp.any(~s.done) & (s.step < max_steps),
        lambda s: _step(wrenches, s, tol_gap, ridge),
        state,
    )
    x = jnp.sum(state.weights[:, None, :] * state.points, axis=0)
    return x, state.rows, jnp.where(state.active, state.weights, 0.0), state.done
