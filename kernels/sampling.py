"""DGCG wrist-pose construction and Gaussian sampling around the pinch axis D.

Hand frame (the root body of the Inspire MJCF): +x is the palm normal (the
palm faces +x), +y runs along the row of knuckles toward the index/thumb
side, +z along the extended fingers.

Nominal orientation ``R_D`` from the feature vector ``V`` and an approach
hint ``a`` (the direction the palm should travel, e.g. straight down or
along the camera ray): the knuckle row is laid along the object's main axis
(``y = V``) so the fingers wrap *across* it, the palm faces the object
(``x`` = the part of ``a`` orthogonal to ``V``) and ``z = x × y``.

Sampling (paper Eq. for G(m)): ``m ~ N(D, Σ)`` with ``Σ = diag(σ_p² I₃,
σ_r² I₃) / K_o``. A sample is applied in the nominal hand frame,
``R = R_D exp(δr)`` and the grasp point ``g`` (a point of the hand frame,
``pivot``) moved by ``R_D δp``: rotations turn the hand about ``g``, not about
the wrist. ``δp`` in metres along the hand's axes, ``δr`` a rotation vector
in radians about them. ``σ_p`` and ``σ_r`` carry the units;
``K_o`` in (0, 1] is the affordance, so a well-afforded grasp is sampled
tightly. Half of the samples use the pinch axis flipped (``R_D`` turned by π
about its x axis through ``g``, ``y = -V``), since ``V`` has no preferred sign.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from edgs_kernels.rotations import mat_to_rotvec, rotvec_to_mat

# Below this norm the approach hint is treated as parallel to V.
_PARALLEL_EPS = 1e-6


def _unit(v: jnp.ndarray) -> jnp.ndarray:
    n = jnp.linalg.norm(v)
    return v / jnp.where(n > 0, n, 1.0)


def grasp_frame(feature_axis: jnp.ndarray, approach: jnp.ndarray, fallback: jnp.ndarray) -> jnp.ndarray:
    """Nominal hand orientation R_world_hand (3, 3) for an object axis.

    feature_axis: (3,) unit V (world). approach: (3,) unit direction the palm
    moves toward the object (world). fallback: (3,) approach used where
    ``approach`` is (nearly) parallel to V.
    Columns: x = palm normal, y = V, z = fingers.
    """
    y = _unit(feature_axis)
    x = approach - jnp.dot(approach, y) * y
    x_fb = fallback - jnp.dot(fallback, y) * y
    x = jnp.where(jnp.linalg.norm(x) > _PARALLEL_EPS, x, x_fb)
    x = _unit(x)
    z = jnp.cross(x, y)
    return jnp.stack([x, y, z], axis=1)


def flip_pinch(R: jnp.ndarray) -> jnp.ndarray:
    """R turned by π about its own x axis (the same palm normal, pinch axis reversed)."""
    return jnp.concatenate([R[:, :1], -R[:, 1:]], axis=1)


def sample_wrist_poses(
    key: jax.Array,
    p_nominal: jnp.ndarray,
    R_nominal: jnp.ndarray,
    pivot: jnp.ndarray,
    sigma: jnp.ndarray,
    affordance: jnp.ndarray,
    num_samples: int,
) -> jnp.ndarray:
    """Gaussian wrist poses around D = (p_nominal, R_nominal), perturbed about a grasp point.

    key: PRNG key. p_nominal: (3,) world. R_nominal: (3, 3) world. pivot:
    (3,) the grasp point in the hand frame (m): rotations and the pinch flip
    turn the hand about it, so the grasp point stays put (turning about the
    wrist would swing it by the hand's length). sigma: (6,) standard
    deviations at K_o = 1 (3 in metres along the nominal hand axes, 3 in
    radians). affordance: () K_o in (0, 1]. num_samples: static N (even; the
    second half uses the flipped pinch axis; sample 0 of each half is D
    itself or its flip). Returns (N, 6) poses [p (3), r (3) rotation vector].
    """
    dtype = p_nominal.dtype
    scale = sigma.astype(dtype) / jnp.sqrt(jnp.clip(affordance, 1e-3, 1.0)).astype(dtype)
    half = num_samples // 2
    noise = jax.random.normal(key, (num_samples, 6), dtype=dtype) * scale[None, :]
    noise = noise.at[0].set(0.0).at[half].set(0.0)  # keep the nominal poses
    R_base = jnp.where(jnp.arange(num_samples)[:, None, None] < half, R_nominal, flip_pinch(R_nominal))
    grasp_point = p_nominal + R_nominal @ pivot.astype(dtype)

    def one(delta, R0):
        R = R0 @ rotvec_to_mat(delta[3:])
        p = grasp_point + R0 @ delta[:3] - R @ pivot.astype(dtype)
        return jnp.concatenate([p, mat_to_rotvec(R)])

    return jax.vmap(one)(noise, R_base)
