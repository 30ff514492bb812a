"""A batch split across JAX CPU devices (``edgs_jax.parallel``) equals the single-device result."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from edgs_jax import kernels as K
from edgs_jax import parallel, robots

SHARD_TOL = 0.0  # m: each row is computed by the same program on every device, so bit-identical


def _qpos(model, n, seed=0):
    lo, hi = np.asarray(model.jnt_range).T
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, model.nq)).astype(np.float32)


def test_shard_batch_on_one_device_is_the_function():
    hand = robots.inspire_hand()
    q = _qpos(hand, 5)
    xpos, xquat = parallel.shard_batch(lambda x: K.forward_kinematics_batch(hand, x), devices=jax.devices("cpu")[:1])(q)
    ref_pos, ref_quat = jax.jit(K.forward_kinematics_batch)(hand, q)
    np.testing.assert_allclose(xpos, ref_pos, atol=SHARD_TOL)
    np.testing.assert_allclose(xquat, ref_quat, atol=SHARD_TOL)


def test_shard_batch_on_two_devices_pads_and_cuts():
    """In a fresh process with two CPU devices: an odd batch (padded by one row) equals the single-device FK."""
    script = textwrap.dedent(
        """
        import jax, numpy as np
        from edgs_jax import parallel, robots, kernels as K
        assert parallel.use_cpu_cores(2) == 2
        hand = robots.inspire_hand()
        lo, hi = np.asarray(hand.jnt_range).T
        q = np.random.default_rng(1).uniform(lo, hi, size=(7, hand.nq)).astype(np.float32)
        fk = parallel.shard_batch(lambda x: K.forward_kinematics_batch(hand, x, chunk=2))
        xpos, xquat = fk(q)
        assert xpos.shape == (7, hand.nbody, 3), xpos.shape
        assert len(xpos.sharding.device_set) == 2, xpos.sharding
        ref_pos, ref_quat = jax.jit(K.forward_kinematics_batch, static_argnames="chunk")(hand, q, chunk=2)
        placed = parallel.place_batch(q[:6])  # split once: the same rows come back
        assert len(placed.sharding.device_set) == 2
        again, _ = fk(placed)
        assert np.abs(np.asarray(again) - np.asarray(ref_pos)[:6]).max() == 0.0
        print(float(np.abs(np.asarray(xpos) - np.asarray(ref_pos)).max()),
              float(np.abs(np.asarray(xquat) - np.asarray(ref_quat)).max()))
        """
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    err_pos, err_quat = map(float, run.stdout.split()[-2:])
    assert err_pos <= SHARD_TOL and err_quat <= SHARD_TOL


def test_use_cpu_cores_after_start_names_the_problem():
    jax.devices()  # the backend runs (it has since the first test)
    have = len(jax.devices("cpu"))
    assert parallel.use_cpu_cores(have) == have  # the count in place: a no-op
    with pytest.raises(RuntimeError, match="already started"):
        parallel.use_cpu_cores(have + 1)


def test_shard_batch_rejects_mismatched_batches():
    fn = parallel.shard_batch(lambda a, b: a + b)
    with pytest.raises(ValueError, match="leading batch axis"):
        fn(np.zeros(4), np.zeros(3))
    with pytest.raises(ValueError, match="empty batch"):
        fn(np.zeros(0), np.zeros(0))
