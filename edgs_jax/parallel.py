"""One batch on every CPU core: JAX CPU devices and a sharded batch map.

XLA runs most of a CPU program on one thread, so a batched kernel on a
2-core machine leaves a core idle. JAX can present the CPU as several
devices; ``shard_batch`` splits a batch's leading axis across them
(``jax.shard_map``, no communication), one shard per core.

    import jax
    from edgs_jax import parallel
    parallel.use_cpu_cores()          # before JAX's first computation
    fk = parallel.shard_batch(lambda q: kernels.forward_kinematics_batch(hand, q, chunk=512))
    qpos = parallel.place_batch(qpos)   # optional: split once
    xpos, xquat = fk(qpos)            # qpos (n, nq) -> (n, nbody, 3), (n, nbody, 4)

Measured (``experiments/bench_fk.py``, 2-core CPU, hand FK at 65,536):
about 1.8x the single-device ``forward_kinematics_batch``.
"""

from __future__ import annotations

import functools
import os
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P


def use_cpu_cores(n: int | None = None) -> int:
    """Presents the CPU to JAX as ``n`` devices (default: one per core); returns the device count.

    Must run before JAX's first computation (JAX fixes its devices when its
    backend starts). Called later with a different count it raises
    ``RuntimeError`` saying so; with the count already in place it is a no-op.
    """
    n = int(n if n is not None else _cores())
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


def _cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS reports one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def batch_sharding(devices=None) -> NamedSharding:
    """The sharding ``shard_batch`` splits a batch with: leading axis across ``devices`` (default: all CPU devices).

    ``jax.device_put(x, batch_sharding())`` places a batch once, so repeated
    calls on it skip the split (x's leading axis must divide by the device count).
    """
    devices = list(devices) if devices is not None else jax.devices("cpu")
    return NamedSharding(Mesh(np.array(devices), ("batch",)), P("batch"))


def place_batch(x, devices=None):
    """``x`` (n, ...) placed with ``batch_sharding(devices)`` when n divides by the device count
    (repeated ``shard_batch`` calls on it then skip the split), else ``x`` unchanged."""
    devices = list(devices) if devices is not None else jax.devices("cpu")
    x = jnp.asarray(x)
    if len(devices) > 1 and x.shape[0] % len(devices) == 0:
        return jax.device_put(x, batch_sharding(devices))
    return x


def shard_batch(fn: Callable, in_axes=0, devices=None) -> Callable:
    """``fn`` over a batch split across ``devices`` (default: all CPU devices), jitted.

    fn: maps its positional arguments to a pytree of arrays with a leading
    batch axis n; no cross-row dependence (each row's result depends only on
    its inputs, as under ``vmap``). in_axes: 0 (every argument batched) or a
    tuple with 0 (array with leading axis n) or None (a pytree of arrays given
    whole to every device; its leaves are traced, so static values such as a
    chunk size belong in ``fn``'s closure) per argument. Returns a function of
    the same arguments. A batch that does not divide by the device count is
    padded with copies of its last row, and the padding is cut from the
    result; an empty batch raises ``ValueError``.
    """
    devices = list(devices) if devices is not None else jax.devices("cpu")
    ndev = len(devices)

    def specs(nargs):
        axes = (0,) * nargs if in_axes == 0 else tuple(in_axes)
        if len(axes) != nargs or any(a not in (0, None) for a in axes):
            raise ValueError(f"shard_batch: in_axes must be 0 or a tuple of 0/None per argument ({nargs}), got {in_axes}")
        return axes

    @functools.lru_cache(maxsize=4)
    def compiled(axes):
        if ndev == 1:
            return jax.jit(fn)
        mesh = Mesh(np.array(devices), ("batch",))
        in_specs = tuple(P("batch") if a == 0 else P() for a in axes)
        return jax.jit(jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=P("batch"), check_vma=False))

    def run(*args):
        axes = specs(len(args))
        batched = [i for i, a in enumerate(axes) if a == 0]
        if not batched:
            raise ValueError("shard_batch needs at least one batched argument")
        args = [jnp.asarray(a) if i in batched else a for i, a in enumerate(args)]
        shapes = [args[i].shape for i in batched]
        n = shapes[0][0] if shapes[0] else None
        if n is None or any(not s or s[0] != n for s in shapes):
            raise ValueError(f"shard_batch: every batched argument needs the same leading batch axis, got {shapes}")
        if n == 0:
            raise ValueError("shard_batch: empty batch")
        pad = -n % ndev
        if pad:
            for i in batched:
                args[i] = jnp.concatenate([args[i], jnp.repeat(args[i][-1:], pad, axis=0)])
        out = compiled(axes)(*args)
        return jax.tree.map(lambda x: x[:n], out) if pad else out

    return run
