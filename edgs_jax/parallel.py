"""One batch on every CPU core: JAX CPU devices and a sharded batch map.

XLA runs most of a CPU program on one thread, so a batched kernel on a
2-core machine leaves a core idle. JAX can present the CPU as several
devices; ``shard_batch`` splits a batch's leading axis across them
(``jax.shard_map``, no communication), one shard per core.

    import jax
    from edgs_jax import parallel
    parallel.use_cpu_cores()          # before JAX's first computation
    fk = parallel.shard_batch(lambda q: kernels.forward_kinematics_batch(hand, q))
    xpos, xquat = fk(qpos)            # qpos (n, nq) -> (n, nbody, 3), (n, nbody, 4)

Measured (``experiments/bench_fk.py``, 2-core CPU, hand FK at 65,536):
about 1.8x the single-device ``forward_kinematics_batch``.
"""

from __future__ import annotations

import os
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P


def use_cpu_cores(n: int | None = None) -> int:
    """Presents the CPU to JAX as ``n`` devices (default: one per core); returns the device count.

    Must run before JAX's first computation (JAX fixes its devices when its
    backend starts). Called later with a different count it raises
    ``RuntimeError`` saying so; with the count already in place it is a no-op.
    """
    n = int(n if n is not None else (os.cpu_count() or 1))
    if n < 1:
        raise ValueError(f"use_cpu_cores needs n >= 1, got {n}")
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:
        have = len(jax.devices("cpu"))
        if have != n:
            raise RuntimeError(
                f"JAX's CPU backend already started with {have} device(s); call use_cpu_cores({n}) "
                "right after importing jax, before any computation") from None
    return len(jax.devices("cpu"))


def shard_batch(fn: Callable, devices=None) -> Callable:
    """``fn`` over a batch split across ``devices`` (default: all CPU devices), jitted.

    fn: maps arrays with a leading batch axis n (one or more positional
    arguments, the same n) to a pytree of arrays with that leading axis; no
    cross-row dependence (each row's result depends only on its inputs, as
    under ``vmap``). Returns a function of the same arguments. A batch that
    does not divide by the device count is padded with copies of its last
    row, and the padding is cut from the result.
    """
    devices = list(devices) if devices is not None else jax.devices("cpu")
    ndev = len(devices)
    if ndev == 1:
        sharded = jax.jit(fn)
    else:
        mesh = Mesh(np.array(devices), ("batch",))
        sharded = jax.jit(jax.shard_map(fn, mesh=mesh, in_specs=P("batch"), out_specs=P("batch"), check_vma=False))

    def run(*args):
        args = [jnp.asarray(a) for a in args]
        if not args:
            raise ValueError("shard_batch needs at least one batched argument")
        n = args[0].shape[0] if args[0].ndim else None
        if n is None or any(a.ndim == 0 or a.shape[0] != n for a in args):
            raise ValueError(f"shard_batch: every argument needs the same leading batch axis, got {[a.shape for a in args]}")
        if n == 0:
            raise ValueError("shard_batch: empty batch")
        pad = -n % ndev
        if pad:
            args = [jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]) for a in args]
        out = sharded(*args)
        return jax.tree.map(lambda x: x[:n], out) if pad else out

    return run
