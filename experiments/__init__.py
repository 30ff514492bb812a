"""edgs-jax experiments and benchmarks; run each as ``python -m experiments.<name>``."""
