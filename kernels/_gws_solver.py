"""Batched direction solver behind ``quality.py`` (private).

Turns a batch of wrench sets into candidate directions u whose support values
max_i w_i . u bound the signed epsilon from above: the farthest polar vertex
found by the walks (``_polar_walk.py``), the running walk's point, a
recession direction where the polar is unbounded, and -x*/|x*| from the point
x* of the hull nearest the origin (``_min_norm.py``).

Order of work. Wolfe's method runs on every grasp first (chunks of
``MIN_NORM_CHUNK``). Where it certifies the origin outside the hull (converged,
|x*|^2 above its gap tolerance, hence min_i w_i . x* > 0), -x*/|x*| is the
exact minimiser and the walks cannot improve on it: all four candidates are
-x*/|x*|. The remaining grasps (inside, on the boundary, or not certified) are
moved to the front of the batch by a stable permutation, and a while_loop runs
the walks on just the ceil(count / ``CHUNK``) chunks that hold them; the
results are gathered back. Buffers are fixed size, only the trip count
depends on the data. A grasp's result does not depend on the other grasps in
its batch (up to the rounding of the compiled program, as before). Speed
against the previous order of work (walks on every grasp): ``quality.py``.

Layout: batch-last inside the chunks; ``directions_fn`` wraps the solver in
``custom_vmap`` so that ``jax.vmap`` of a per-grasp function hands the whole
batch to it in one call.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_batching import custom_vmap

from edgs_kernels._linalg import cholesky, cholesky_solve
from edgs_kernels._min_norm import CORRAL_SIZE, GAP_TOL, min_norm_points
from edgs_kernels._polar_walk import multi_walk

MAX_STARTS = 12  # walks per grasp at most (the step budget usually ends them first)
NUM_CANDIDATES = 4
CHUNK = 64  # grasps per inner batch of the walks: keeps their tableaux in cache
# Grasps per inner batch of Wolfe's method (its loop runs until the chunk's slowest grasp
# ends). Whole kernel, 10,000 grasps, float32: 0.282 s at 32, 0.293 at 16, 0.306 at 64;
# float64 within 4% of each other (64 best).
MIN_NORM_CHUNK = 32
_FRAME_SEED = 20240611


def _fixed_frame() -> np.ndarray:
    """A fixed random rotation of R^6 (a seeded draw): fills the walk frames' other axes."""
    q, r = np.linalg.qr(np.random.default_rng(_FRAME_SEED).normal(size=(6, 6)))
    return q * np.sign(np.diag(r))[None, :]


def _walk_frames(w_t: jnp.ndarray) -> jnp.ndarray:
    """Orthonormal walk frames R (6, 6, C) for wrenches w_t (k, 6, C), batch last.

    Column 0 is -C^-1 m/|.| (m the mean wrench, C the wrench covariance): the
    direction in which the origin sits nearest the wrench cloud's edge in
    Mahalanobis terms. The first walk starts along it: it reached the farthest
    polar vertex in 89% of closed random grasps, against 75% for a fixed
    direction. The other columns orthonormalise a fixed random frame against it.
    """
    k = w_t.shape[0]
    dtype = w_t.dtype
    mean = jnp.mean(w_t, axis=0)  # (6, C)
    centred = w_t - mean[None]
    cov = jnp.sum(centred[:, :, None] * centred[:, None, :], axis=0) / k  # (6, 6, C)
    ridge = 1e-9 * jnp.maximum(jnp.sum(jnp.diagonal(cov, axis1=0, axis2=1), axis=-1), jnp.finfo(dtype).tiny)
    cov = cov + ridge[None, None] * jnp.eye(6, dtype=dtype)[:, :, None]
    first = -cholesky_solve(cholesky(cov, ridge), mean)  # (6, C)
    fixed = jnp.asarray(_fixed_frame(), dtype)  # (6, 6)
    # Householder reflection taking the fixed frame's first axis f_0 to the unit
    # first direction u: R = H F is orthonormal with R e_1 = u.
    u = _unit_columns(first, fixed[:, 0])
    v = fixed[:, :1] - u  # (6, C)
    vv = jnp.sum(v * v, axis=0)
    scale = jnp.where(vv > 1e-12, 2.0 / jnp.where(vv > 1e-12, vv, 1.0), 0.0)  # u = f_0: H = I
    proj = jnp.sum(v[:, None, :] * fixed[:, :, None], axis=0)  # (6, C): v . f_j
    return fixed[:, :, None] - scale[None, None] * v[:, None, :] * proj[None]  # (6, 6, C)


def _unit_columns(v: jnp.ndarray, fallback: np.ndarray) -> jnp.ndarray:
    sq = jnp.sum(v * v, axis=0)
    ok = sq > jnp.finfo(v.dtype).tiny
    return jnp.where(ok[None], v / jnp.sqrt(jnp.where(ok, sq, 1.0))[None], fallback[:, None])


def _nearest_chunk(wrenches: jnp.ndarray):
    """(C, k, 6) -> Wolfe's nearest points x (C, 6), rows (C, 7) int32, weights (C, 7)."""
    nearest, rows, weights, _ = min_norm_points(jnp.transpose(wrenches, (1, 2, 0)))  # (6, C), (7, C) x 2
    return nearest.T, rows.T, weights.T


def _walk_chunk(wrenches: jnp.ndarray, num_starts: int, budget: int):
    """(C, k, 6) -> walk directions (C, 3, 6), rows (C, 2, 7) int32, weights (C, 2, 7).

    Directions: the walks' farthest point, the running walk's point, a
    recession direction (or a repeat), in the grasp's own coordinates.
    rows/weights: the KKT weights of the first two (d epsilon / d w_row =
    weight * u), padded from the walks' 6 to the corral's 7 with weight 0.
    """
    w_t = jnp.transpose(wrenches, (1, 2, 0))  # (k, 6, C) batch last
    frame = _walk_frames(w_t)  # (6, 6, C)
    w_frame = jnp.sum(w_t[:, :, None, :] * frame[None], axis=1)  # (k, 6, C) = W R
    walked, rows, weights, _ = multi_walk(w_frame, num_starts, budget)  # (3, 6, C), (2, 6, C) x 2
    walked = jnp.sum(frame[None] * walked[:, None, :, :], axis=2)  # u = R u'
    pad = [(0, 0), (0, CORRAL_SIZE - rows.shape[1]), (0, 0)]
    rows, weights = jnp.pad(rows, pad), jnp.pad(weights, pad)
    return jnp.transpose(walked, (2, 0, 1)), jnp.transpose(rows, (2, 0, 1)), jnp.transpose(weights, (2, 0, 1))


def _padded(x: jnp.ndarray, chunk: int) -> tuple[jnp.ndarray, int]:
    """(x (N, ...) padded with copies of row 0 to a multiple of the chunk, the chunk: min(chunk, N))."""
    n = x.shape[0]
    chunk = min(chunk, n)
    pad = (-n) % chunk
    if pad:
        x = jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])])
    return x, chunk


def _chunked(fn, x: jnp.ndarray, chunk: int):
    """fn over x (N, ...) in chunks of ``chunk`` rows (the last padded with copies of row 0); outputs (N, ...)."""
    n = x.shape[0]
    x, chunk = _padded(x, chunk)
    chunks = x.reshape((-1, chunk) + x.shape[1:])
    if chunks.shape[0] == 1:
        out = jax.tree.map(lambda o: o[None], fn(chunks[0]))
    else:
        out = jax.lax.map(fn, chunks)
    return jax.tree.map(lambda o: o.reshape((-1,) + o.shape[2:])[:n], out)


def _leading_walks(wrenches: jnp.ndarray, count: jnp.ndarray, num_starts: int, budget: int):
    """The walks' outputs (:func:`_walk_chunk`) for the first ``count`` of N grasps (traced count).

    Runs ceil(count / CHUNK) chunks in a while_loop over fixed-size buffers;
    rows from ``count`` on up to the end of the last chunk run walks too, the
    others stay zero.
    """
    n, k, _ = wrenches.shape
    dtype = wrenches.dtype
    wrenches, chunk = _padded(wrenches, CHUNK)
    size = wrenches.shape[0]
    out = (
        jnp.zeros((size, NUM_CANDIDATES - 1, 6), dtype),
        jnp.zeros((size, 2, CORRAL_SIZE), jnp.int32),
        jnp.zeros((size, 2, CORRAL_SIZE), dtype),
    )
    num_chunks = (count.astype(jnp.int32) + chunk - 1) // chunk
    zero = jnp.zeros((), jnp.int32)

    def body(state):
        i, out = state
        at = (i * chunk, zero, zero)
        block = jax.lax.dynamic_slice(wrenches, at, (chunk, k, 6))
        new = _walk_chunk(block, num_starts, budget)
        return i + 1, tuple(jax.lax.dynamic_update_slice(o, v, at) for o, v in zip(out, new))

    _, out = jax.lax.while_loop(lambda s: s[0] < num_chunks, body, (zero, out))
    return tuple(o[:n] for o in out)


def _flat_directions(wrenches: jnp.ndarray, num_starts: int, budget: int):
    """(N, k, 6) -> directions (N, 4, 6), rows (N, 4, 7) int32, weights (N, 4, 7).

    Candidates: the walks' farthest point, the running walk's point, a
    recession direction (or a repeat), -x*/|x*|; rows/weights: the KKT weights
    of each (d epsilon / d w_row = weight * u); the last uses Wolfe's.
    Wolfe's method runs on every grasp first. Where it certifies the origin
    outside the hull (converged: duality gap |x|^2 - min_i w_i . x within its
    tolerance, and |x|^2 above that tolerance, so min_i w_i . x > 0), -x*/|x*|
    is the exact minimiser and fills all four slots. The other grasps (origin
    inside or on the boundary, or Wolfe not converged) are moved to the front
    of the batch (a stable permutation) and only the chunks holding them run
    the polar walks; their directions are gathered back.
    """
    n = wrenches.shape[0]
    dtype = wrenches.dtype
    nearest, corral_rows, corral_weights = _chunked(_nearest_chunk, wrenches, MIN_NORM_CHUNK)  # (N, 6), (N, 7) x 2
    sq = jnp.sum(nearest * nearest, axis=-1)
    low = jnp.min(jnp.sum(wrenches * nearest[:, None, :], axis=-1), axis=-1)  # min_i w_i . x
    scale2 = jnp.maximum(jnp.max(jnp.sum(wrenches * wrenches, axis=-1), axis=-1), jnp.finfo(dtype).tiny)
    tol = GAP_TOL * jnp.finfo(dtype).eps * scale2
    ok = sq > jnp.finfo(dtype).tiny
    outside = ok & (sq > tol) & (sq - low <= tol)
    walk = ~outside
    # Stable compaction: grasps needing walks first, in batch order, then the rest.
    ahead = jnp.cumsum(walk.astype(jnp.int32)) - 1
    count = ahead[-1] + 1
    behind = count + jnp.cumsum(outside.astype(jnp.int32)) - 1
    position = jnp.where(walk, ahead, behind)  # (N,) a permutation: grasp -> slot
    order = jnp.zeros(n, jnp.int32).at[position].set(jnp.arange(n, dtype=jnp.int32))  # slot -> grasp
    walked, walk_rows, walk_weights = (o[position] for o in _leading_walks(wrenches[order], count, num_starts, budget))

    outward = jnp.where(ok[:, None], -nearest / jnp.sqrt(jnp.where(ok, sq, 1.0))[:, None], walked[:, 0])
    directions = jnp.where(
        walk[:, None, None], jnp.concatenate([walked, outward[:, None]], axis=1), outward[:, None]
    )  # (N, 4, 6)
    rows = jnp.where(
        walk[:, None, None],
        jnp.concatenate([walk_rows, jnp.broadcast_to(corral_rows[:, None], (n, 2, CORRAL_SIZE))], axis=1),
        corral_rows[:, None],
    )
    weights = jnp.where(
        walk[:, None, None],
        jnp.concatenate([walk_weights, jnp.broadcast_to(corral_weights[:, None], (n, 2, CORRAL_SIZE))], axis=1),
        corral_weights[:, None],
    )
    return directions, rows, weights


@functools.lru_cache(maxsize=None)
def directions_fn(num_starts: int, budget: int):
    """custom_vmap: under vmap the batch reaches the batch-last solver as one array.

    (..., k, 6) -> directions (..., 4, 6), rows (..., 4, 7), weights (..., 4, 7).
    """

    @custom_vmap
    def directions(wrenches):
        lead = wrenches.shape[:-2]
        flat = wrenches.reshape((-1,) + wrenches.shape[-2:])
        return tuple(o.reshape(lead + o.shape[1:]) for o in _flat_directions(flat, num_starts, budget))

    @directions.def_vmap
    def _rule(axis_size, in_batched, wrenches):
        if not in_batched[0]:
            wrenches = jnp.broadcast_to(wrenches, (axis_size,) + wrenches.shape)
        return directions(wrenches), (True, True, True)

    return directions
