"""edgs-jax: voice-driven dexterous grasping (EDGS) on batched JAX kernels.

Public names are re-exported here; everything else is private.
"""

import os
import sys

# XLA:CPU logs a spurious "machine type doesn't match" error line for every
# executable loaded from the persistent compilation cache (its tuning flags
# +prefer-no-gather/-scatter are not host features). The variable must be set
# before jaxlib loads; a user's own setting wins.
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

# Headless rendering: MuJoCo picks its GL backend from MUJOCO_GL when it loads
# (below). On Linux with an EGL library, EGL unless the user chose one; without
# it the scene renderer falls back to ray casting.
if sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ:
    import ctypes.util

    if ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"

import edgs_kernels as kernels  # noqa: E402
from edgs_jax import errors  # noqa: E402
from edgs_jax import objects, robots  # noqa: E402
from edgs_jax._cache import enable_compilation_cache  # noqa: E402
from edgs_jax.planner import GraspPlan, PlannerConfig, plan_grasp  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "kernels",
    "errors",
    "robots",
    "objects",
    "plan_grasp",
    "PlannerConfig",
    "GraspPlan",
    "enable_compilation_cache",
    "__version__",
]
