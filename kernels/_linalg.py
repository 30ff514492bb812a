"""Tiny dense linear algebra on batch-last arrays (private).

``jnp.linalg`` on a batch of 6x6 or 7x7 matrices calls LAPACK once per matrix
on CPU (measured here: ``eigh`` 6 us, ``solve`` 0.8 us per 6x6 matrix in a
batch of 10,000). These versions act on (n, n, ...) arrays with the batch in
the trailing axes and unroll over columns, so each step is one vectorised
operation over the whole batch.
"""

from __future__ import annotations

import jax.numpy as jnp


def cholesky(a: jnp.ndarray, floor) -> jnp.ndarray:
    """Lower Cholesky factor L (n, n, ...) of symmetric positive definite a (n, n, ...).

    Pivots are clamped below at ``floor`` (> 0, broadcastable to the batch), so
    L stays finite when a is (numerically) singular; callers regularise a.
    """
    n = a.shape[0]
    rows = jnp.arange(n).reshape((n,) + (1,) * (a.ndim - 2))
    cols = []
    for j in range(n):
        v = a[:, j]
        for p in range(j):
            v = v - cols[p] * cols[p][j][None]
        d = jnp.sqrt(jnp.maximum(v[j], floor))
        cols.append(jnp.where(rows >= j, v / d[None], 0.0))
    return jnp.stack(cols, axis=1)


def cholesky_solve(lower: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Solve L L^T x = b for L from :func:`cholesky`; b (n, ...) -> (n, ...)."""
    n = lower.shape[0]
    rows = jnp.arange(n).reshape((n,) + (1,) * (b.ndim - 1))
    z = b
    for j in range(n):  # forward: L z = b, column by column
        zj = (z[j] / lower[j, j])[None]
        z = jnp.where(rows == j, zj, jnp.where(rows > j, z - lower[:, j] * zj, z))
    x = z
    for j in reversed(range(n)):  # backward: L^T x = z, using row j of L
        xj = (x[j] / lower[j, j])[None]
        x = jnp.where(rows == j, xj, jnp.where(rows < j, x - lower[j] * xj, x))
    return x
