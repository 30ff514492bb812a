"""Packaging promises: import names and the one-way dependency kernels -> nothing."""

import ast
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_kernels_reachable_under_both_names():
    import edgs_kernels
    from edgs_jax import kernels

    assert kernels is edgs_kernels


def test_no_bare_kernels_package_is_installed():
    spec = importlib.util.find_spec("kernels")
    assert spec is None or "edgs" not in str(spec.origin or "")


def test_kernels_never_import_edgs_jax():
    offenders = []
    for path in (ROOT / "kernels").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in ("edgs_jax", "mujoco", "torch", "trimesh", "scipy")]
    assert not offenders, f"kernels/ must stay pure JAX; found {offenders}"
