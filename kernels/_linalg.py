"""Tiny dense linear algebra unrolled into elementwise ops (private).

``jnp.linalg`` on a vmapped batch of 6x6 or 7x7 matrices calls LAPACK once per
matrix on CPU (measured here: ``eigh`` 6 us, ``solve`` 0.8 us per 6x6 matrix in
a batch of 10,000); these unrolled versions fuse into a few vectorised loops over
the batch instead. Shapes are static and small.
"""

from __future__ import annotations

import jax.numpy as jnp


def cholesky(a: jnp.ndarray, floor) -> list[list]:
    """Lower Cholesky factor of symmetric positive definite a (n, n, ...), as nested lists.

    Diagonal pivots are clamped below at ``floor`` (> 0), so the factor stays
    finite when a is (numerically) singular; callers regularise a beforehand.
    """
    n = a.shape[0]
    lower = [[None] * n for _ in range(n)]
    for j in range(n):
        acc = a[j, j]
        for p in range(j):
            acc = acc - lower[j][p] * lower[j][p]
        d = jnp.sqrt(jnp.maximum(acc, floor))
        lower[j][j] = d
        for i in range(j + 1, n):
            acc = a[i, j]
            for p in range(j):
                acc = acc - lower[i][p] * lower[j][p]
            lower[i][j] = acc / d
    return lower


def cholesky_solve(lower: list[list], b: jnp.ndarray) -> jnp.ndarray:
    """Solve L L^T x = b for the factor from :func:`cholesky`; b (n, ...) -> (n, ...)."""
    n = len(lower)
    z = [None] * n
    for i in range(n):
        acc = b[i]
        for p in range(i):
            acc = acc - lower[i][p] * z[p]
        z[i] = acc / lower[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        acc = z[i]
        for p in range(i + 1, n):
            acc = acc - lower[p][i] * x[p]
        x[i] = acc / lower[i][i]
    return jnp.stack(x)
