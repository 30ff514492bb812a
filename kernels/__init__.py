"""edgs_kernels: pure JAX kernels of edgs-jax (arrays in, arrays out).

Installed from the repository's ``kernels/`` folder under the unique import
name ``edgs_kernels``; ``from edgs_jax import kernels`` gives the same module.
This package never imports ``edgs_jax``.

Rules every kernel follows:
- One item per call (one configuration, one grasp, one pose); batch with
  ``jax.vmap``. Functions that take a leading batch axis say so.
- Structure is static and typed as NumPy/int (parent indices, joint types,
  contact budgets); values are ``jax.Array`` and traced (angles, poses, mu).
- No ``jax.jit`` inside kernels: callers jit at their entry points.
- Units: metres, radians, kilograms, seconds; quaternions w-x-y-z.
"""

from edgs_kernels import rotations
from edgs_kernels.rotations import (
    axis_angle_to_quat,
    mat_to_quat,
    mat_to_rotvec,
    pose_to_mat,
    quat_conj,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_to_mat,
    quat_to_rotvec,
    rotvec_to_mat,
    rotvec_to_quat,
    transform_points,
)

__all__ = [
    "rotations",
    "axis_angle_to_quat",
    "mat_to_quat",
    "mat_to_rotvec",
    "pose_to_mat",
    "quat_conj",
    "quat_mul",
    "quat_normalize",
    "quat_rotate",
    "quat_to_mat",
    "quat_to_rotvec",
    "rotvec_to_mat",
    "rotvec_to_quat",
    "transform_points",
]
