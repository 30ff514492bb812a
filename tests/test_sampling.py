"""Wrist-pose construction and Gaussian sampling (DGCG)."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from edgs_kernels.sampling import flip_pinch, grasp_frame, sample_wrist_poses

ORTHO_TOL = 1e-10
COV_REL_TOL = 0.05  # sample standard deviation vs sigma / sqrt(K_o), 40k samples

_sample = jax.jit(sample_wrist_poses, static_argnums=6)


def test_grasp_frame_lays_knuckles_along_the_axis():
    rng = np.random.default_rng(0)
    for _ in range(20):
        v = rng.normal(size=3); v /= np.linalg.norm(v)
        a = rng.normal(size=3); a /= np.linalg.norm(a)
        R = np.asarray(grasp_frame(jnp.asarray(v), jnp.asarray(a), jnp.array([0.0, 0.0, -1.0])))
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=ORTHO_TOL)
        assert np.linalg.det(R) > 0
        np.testing.assert_allclose(R[:, 1], v, atol=ORTHO_TOL)
        assert R[:, 0] @ a > 0  # the palm faces along the approach


def test_grasp_frame_falls_back_when_approach_is_parallel():
    v = jnp.array([0.0, 0.0, 1.0])
    R = np.asarray(grasp_frame(v, -v, jnp.array([1.0, 0.0, 0.0])))
    np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=ORTHO_TOL)
    assert np.all(np.isfinite(R))


def test_samples_follow_the_covariance_and_keep_the_nominal():
    R0 = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix()
    p0 = np.array([0.1, -0.05, 0.2])
    sigma = jnp.array([0.01, 0.02, 0.015, 0.1, 0.2, 0.05])
    k_o = 0.5
    n = 40000
    pivot = np.array([0.05, 0.0, 0.15])
    poses = np.array(_sample(jax.random.PRNGKey(0), jnp.asarray(p0), jnp.asarray(R0), jnp.asarray(pivot), sigma,
                             jnp.asarray(k_o), n))
    assert poses.shape == (n, 6)
    np.testing.assert_allclose(poses[0, :3], p0, atol=1e-12)
    np.testing.assert_allclose(Rotation.from_rotvec(poses[0, 3:]).as_matrix(), R0, atol=1e-10)
    R_flip = np.asarray(flip_pinch(jnp.asarray(R0)))
    np.testing.assert_allclose(Rotation.from_rotvec(poses[n // 2, 3:]).as_matrix(), R_flip, atol=1e-10)
    # The flip turns the hand about the grasp point, which stays where it was.
    grasp = p0 + R0 @ pivot
    np.testing.assert_allclose(poses[n // 2, :3] + R_flip @ pivot, grasp, atol=1e-12)
    # Recover the hand-frame perturbations of the first half (of the grasp point) and check their spread.
    first = poses[1 : n // 2]
    R = Rotation.from_rotvec(first[:, 3:]).as_matrix()
    dp = (first[:, :3] + R @ pivot - grasp) @ R0
    dr = (Rotation.from_matrix(R0).inv() * Rotation.from_rotvec(first[:, 3:])).as_rotvec()
    std = np.concatenate([dp.std(axis=0), dr.std(axis=0)])
    np.testing.assert_allclose(std, np.asarray(sigma) / np.sqrt(k_o), rtol=COV_REL_TOL)


def test_sampling_is_deterministic_per_key_and_does_not_retrace():
    args = (jnp.zeros(3), jnp.eye(3), jnp.array([0.05, 0.0, 0.15]), jnp.full(6, 0.01), jnp.asarray(1.0), 64)
    a = _sample(jax.random.PRNGKey(3), *args)
    b = _sample(jax.random.PRNGKey(3), *args)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    before = _sample._cache_size()
    _sample(jax.random.PRNGKey(4), *args)
    assert _sample._cache_size() == before
