"""Strict test settings: rank promotion raises, warnings are errors (pyproject),
float64 enabled so reference comparisons run in double precision (tests that
check float32 behaviour pass float32 arrays explicitly), and JAX's persistent
compilation cache in the repository's ``.cache/`` so reruns start warm."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")  # see edgs_jax/__init__.py

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

from edgs_jax import enable_compilation_cache  # noqa: E402

enable_compilation_cache(os.environ.get("EDGS_JAX_CACHE", Path(__file__).resolve().parents[1] / ".cache" / "xla"))
