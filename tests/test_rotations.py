"""Rotations against scipy's Rotation (an independent implementation)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from edgs_jax import kernels as K

TOL = 1e-12  # float64 agreement with scipy


def _random_quats(n, seed=0):
    q = Rotation.random(n, random_state=seed).as_quat(scalar_first=True)
    return np.where(q[:, :1] < 0, -q, q)


def test_quat_to_mat_and_back():
    q = _random_quats(200)
    mat = np.asarray(K.quat_to_mat(jnp.asarray(q)))
    np.testing.assert_allclose(mat, Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=TOL)
    np.testing.assert_allclose(np.asarray(K.mat_to_quat(jnp.asarray(mat))), q, atol=1e-10)


def test_rotvec_round_trip_matches_scipy():
    q = _random_quats(200, seed=1)
    rv = Rotation.from_quat(q, scalar_first=True).as_rotvec()
    np.testing.assert_allclose(np.asarray(K.quat_to_rotvec(jnp.asarray(q))), rv, atol=1e-10)
    np.testing.assert_allclose(np.asarray(K.rotvec_to_quat(jnp.asarray(rv))), q, atol=1e-12)


def test_quat_mul_and_rotate_match_scipy():
    a, b = _random_quats(50, 2), _random_quats(50, 3)
    ab = np.asarray(K.quat_mul(jnp.asarray(a), jnp.asarray(b)))
    ref = (Rotation.from_quat(a, scalar_first=True) * Rotation.from_quat(b, scalar_first=True)).as_quat(scalar_first=True)
    np.testing.assert_allclose(ab * np.sign(ab[:, :1]), ref * np.sign(ref[:, :1]), atol=TOL)
    v = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(
        np.asarray(K.quat_rotate(jnp.asarray(a), jnp.asarray(v))), Rotation.from_quat(a, scalar_first=True).apply(v), atol=TOL
    )


@pytest.mark.parametrize("shape", [(), (1,), (3, 1, 2)])
def test_broadcasts_over_batch_shapes(shape):
    r = jnp.asarray(np.random.default_rng(1).normal(size=shape + (3,)))
    assert K.rotvec_to_quat(r).shape == shape + (4,)
    assert K.rotvec_to_mat(r).shape == shape + (3, 3)
    assert K.mat_to_rotvec(K.rotvec_to_mat(r)).shape == shape + (3,)
    q = K.rotvec_to_quat(r)
    assert K.quat_mul(q, K.quat_conj(q)).shape == shape + (4,)
    assert K.pose_to_mat(r, q).shape == shape + (4, 4)


def test_small_angle_gradients_are_finite():
    f = lambda r: jnp.sum(K.rotvec_to_mat(r) * jnp.arange(9.0).reshape(3, 3))
    for r in (jnp.zeros(3), jnp.array([1e-9, 0.0, 0.0])):
        g = jax.grad(f)(r)
        assert np.all(np.isfinite(np.asarray(g)))
    # At zero the gradient is the derivative of the skew matrix: finite differences.
    eps = 1e-6
    g0 = np.asarray(jax.grad(f)(jnp.zeros(3)))
    fd = [(f(jnp.eye(3)[i] * eps) - f(-jnp.eye(3)[i] * eps)) / (2 * eps) for i in range(3)]
    np.testing.assert_allclose(g0, np.asarray(fd), atol=1e-6)
    q = jnp.array([1.0, 0.0, 0.0, 0.0])
    assert np.all(np.isfinite(np.asarray(jax.grad(lambda q: jnp.sum(K.quat_to_rotvec(q)))(q))))
