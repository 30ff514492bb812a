"""edgs-jax: voice-driven dexterous grasping (EDGS) on batched JAX kernels.

Public names are re-exported here; everything else is private.
"""

import edgs_kernels as kernels
from edgs_jax import errors
from edgs_jax._cache import enable_compilation_cache

__version__ = "0.1.0"

__all__ = [
    "kernels",
    "errors",
    "enable_compilation_cache",
    "__version__",
]
