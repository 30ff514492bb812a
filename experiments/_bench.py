"""Shared output of the benchmarks: one JSON line on stdout, and the same line in ``--json PATH``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import numpy as np


def emit(summary: dict, path: str | None) -> dict:
    """Prints ``summary`` as one JSON line and writes it to ``path`` when given; returns it."""
    line = json.dumps(summary)
    print(line)
    if path:
        Path(path).write_text(line + "\n")
    return summary


def timed(f, *args, repeats: int = 5):
    """(cold s, warm median s over ``repeats`` later calls, result) of a jitted f on args."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        warm.append(time.perf_counter() - t0)
    return cold, float(np.median(warm)), out
