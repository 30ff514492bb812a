"""Independent references for the grasp-quality kernels, and the random contact sets.

Shared by ``tests/test_quality.py`` and ``experiments/bench_quality.py``:
- :func:`qhull_epsilon`: Ferrari-Canny epsilon from ``scipy.spatial.ConvexHull``
  in 6-D (the smallest facet offset), as GraspIt and DexGraspBench compute it.
- :func:`lp_force_closure`: the LP test. The origin is strictly inside conv(W)
  iff W positively spans R^6, i.e. rank W = 6 and some strictly positive
  combination of the wrenches vanishes; ``linprog`` maximises the margin s in
  sum_i l_i w_i = 0, l_i >= s, sum_i l_i = 1.
- :func:`qp_distance`: distance from the origin to conv(W) by NNLS (the
  simplex constraint as a heavy row), polished on its support and certified by
  the duality gap.
- :func:`random_contact_sets`: contacts on random ellipsoids (mixed closure),
  normals confined to a half-space (no closure), and near-degenerate sets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog, nnls
from scipy.spatial import ConvexHull, QhullError

# Relative singular value below which a wrench set counts as rank deficient.
RANK_TOL = 1e-9


@dataclass(frozen=True)
class ContactSets:
    """Random contact sets padded to a fixed budget (inactive rows masked out)."""

    points: np.ndarray  # (N, n, 3) m
    normals: np.ndarray  # (N, n, 3) inward unit normals
    mu: np.ndarray  # (N, n)
    mask: np.ndarray  # (N, n) bool
    center: np.ndarray  # (N, 3) object centre
    torque_scale: np.ndarray  # (N,) m
    kind: np.ndarray  # (N,) str: "ellipsoid", "half_space", "near_degenerate"


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _ellipsoid_set(rng: np.random.Generator, n: int, half_space: bool):
    axes = rng.uniform(0.5, 1.5, 3) * rng.uniform(0.02, 0.1)  # object sizes 1-15 cm
    d = rng.normal(size=(n, 3))
    if half_space:
        d[:, 0] = np.abs(d[:, 0]) + 0.2
    d = _unit(d)
    centre = rng.normal(scale=0.3, size=3)
    points = centre + d * axes
    normals = _unit(-(points - centre) / axes**2)
    normals = _unit(normals + 0.15 * rng.normal(size=(n, 3)))
    if half_space:  # all normals with a positive x component: they cannot cancel
        normals[:, 0] = np.abs(normals[:, 0]) + 0.05
        normals = _unit(normals)
    return points, normals, centre, axes.max()


def _near_degenerate_set(rng: np.random.Generator, n: int):
    points, normals, centre, scale = _ellipsoid_set(rng, n, False)
    choice = rng.integers(4)
    if choice == 0:  # two coincident contacts
        points[1] = points[0] + 1e-9 * rng.normal(size=3)
        normals[1] = normals[0]
    elif choice == 1:  # antipodal pinch plus contacts almost on the pinch line
        axis = _unit(rng.normal(size=3))
        for i in range(n):
            side = 1.0 if i % 2 == 0 else -1.0
            points[i] = centre + side * scale * axis + 1e-4 * scale * rng.normal(size=3)
            normals[i] = _unit(-side * axis + 1e-4 * rng.normal(size=3))
    elif choice == 2:  # all contacts nearly coplanar with the centre
        points[:, 2] = centre[2] + 1e-6 * rng.normal(size=n)
    else:  # tiny friction everywhere
        pass
    return points, normals, centre, scale, choice == 3


def random_contact_sets(rng: np.random.Generator, num: int, contacts=(3, 5), mu=(0.2, 1.0), fractions=(0.7, 0.2)):
    """Random grasps: ellipsoids (mixed closure), half-space normals, near-degenerate sets.

    contacts: (min, max) contact count, padded to max with masked rows.
    fractions: shares of ellipsoid and half-space sets; the rest are near-degenerate.
    """
    n_max = contacts[1]
    out = {k: [] for k in ("points", "normals", "mu", "mask", "center", "torque_scale", "kind")}
    for _ in range(num):
        n = int(rng.integers(contacts[0], contacts[1] + 1))
        r = rng.random()
        mu_i = rng.uniform(mu[0], mu[1], n)
        if r < fractions[0]:
            kind = "ellipsoid"
            points, normals, centre, scale = _ellipsoid_set(rng, n, False)
        elif r < fractions[0] + fractions[1]:
            kind = "half_space"
            points, normals, centre, scale = _ellipsoid_set(rng, n, True)
        else:
            kind = "near_degenerate"
            points, normals, centre, scale, tiny_mu = _near_degenerate_set(rng, n)
            if tiny_mu:
                mu_i = np.full(n, 1e-3)
        pad = n_max - n
        out["points"].append(np.concatenate([points, np.zeros((pad, 3))]))
        out["normals"].append(np.concatenate([normals, np.tile([[0.0, 0.0, 1.0]], (pad, 1))]))
        out["mu"].append(np.concatenate([mu_i, np.full(pad, 0.5)]))
        out["mask"].append(np.arange(n_max) < n)
        out["center"].append(centre)
        out["torque_scale"].append(scale)
        out["kind"].append(kind)
    return ContactSets(**{k: np.asarray(v) for k, v in out.items()})


def active_rows(wrenches: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Rows of a padded (n * r, 6) wrench array that belong to active contacts."""
    per_contact = wrenches.shape[0] // mask.shape[0]
    return wrenches[np.repeat(mask, per_contact)]


def qhull_epsilon(wrenches: np.ndarray) -> tuple[float, bool]:
    """(min facet offset of the 6-D hull, hull_ok). Positive iff the origin is inside.

    hull_ok is False when qhull fails (a flat or degenerate set): such a hull has
    no interior, so the origin is not strictly inside.
    """
    try:
        hull = ConvexHull(wrenches)
    except QhullError:
        return 0.0, False
    return float(np.min(-hull.equations[:, -1])), True


def lp_force_closure(wrenches: np.ndarray) -> tuple[bool, float]:
    """(verdict, margin): positive spanning of R^6 via linprog plus a rank check.

    margin: the LP's s (> 0 iff a strictly positive vanishing combination
    exists), -1 if the LP is infeasible (origin outside the hull), 0 for a
    rank-deficient set (then the origin cannot be interior), NaN where no HiGHS
    method converged.
    """
    k = wrenches.shape[0]
    # variables [l_1..l_k, s]; maximise s
    c = np.zeros(k + 1)
    c[-1] = -1.0
    a_eq = np.zeros((7, k + 1))
    a_eq[:6, :k] = wrenches.T
    a_eq[6, :k] = 1.0
    b_eq = np.zeros(7)
    b_eq[6] = 1.0
    a_ub = np.hstack([-np.eye(k), np.ones((k, 1))])  # s - l_i <= 0
    for method in ("highs", "highs-ipm", "highs-ds"):  # fall back where HiGHS' default stalls
        res = linprog(c, A_ub=a_ub, b_ub=np.zeros(k), A_eq=a_eq, b_eq=b_eq, bounds=[(0, None)] * k + [(None, None)], method=method)
        if res.status in (0, 2):
            break
    if res.status == 2:
        return False, -1.0
    if res.status != 0:
        return False, float("nan")  # undecided: no method converged (near-degenerate sets)
    s = float(res.x[-1])
    sv = np.linalg.svd(wrenches, compute_uv=False)
    if sv[-1] <= RANK_TOL * max(sv[0], 1e-300):
        return False, 0.0
    return s > 0, s


def qp_distance(wrenches: np.ndarray, weight: float = 1e4) -> tuple[float, float]:
    """(distance from the origin to conv(W), certified lower bound on it).

    ``scipy.optimize.nnls`` on [W^T; r 1^T] l = [0; r] (the simplex constraint
    as a heavy row, r = weight), then the exact affine minimiser on the
    solution's support; the lower bound min_i w_i . x / |x| follows from the
    separating hyperplane through x.
    """
    k = wrenches.shape[0]
    a = np.vstack([wrenches.T, np.full((1, k), weight)])
    b = np.concatenate([np.zeros(6), [weight]])
    lam, _ = nnls(a, b, maxiter=50 * k)
    lam = lam / lam.sum()
    x = wrenches.T @ lam
    support = lam > 1e-12
    pts = wrenches[support]
    if 1 <= pts.shape[0] <= 7:  # polish: min-norm point of the support's affine hull
        m = np.block([[pts @ pts.T, np.ones((pts.shape[0], 1))], [np.ones((1, pts.shape[0])), np.zeros((1, 1))]])
        sol = np.linalg.lstsq(m, np.concatenate([np.zeros(pts.shape[0]), [1.0]]), rcond=None)[0][:-1]
        if np.all(sol >= -1e-12):
            cand = pts.T @ sol
            if cand @ cand <= x @ x:
                x = cand
    dist = float(np.linalg.norm(x))
    lower = float(np.min(wrenches @ x) / dist) if dist > 0 else 0.0
    return dist, max(lower, 0.0)
