"""edgs-jax experiments and benchmarks; run each as ``python -m experiments.<name>``."""

import os

# XLA:CPU logs a harmless machine-feature line for every program loaded from the persistent
# compilation cache; the level must be set before jaxlib loads (a user's own setting wins).
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
