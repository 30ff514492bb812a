"""One work unit of a sweep: chunk ``c`` of object ``o`` -> a table of ``config.chunk`` grasp rows.

The setting is DexGraspNet's: the object alone, a free-floating hand, no
table. Grasps are computed in the object frame (centre of mass at the
origin) lifted by ``LIFT`` m, so the closing kernel's table (world z = 0)
is far below every hand.

Sampling (seeded by the sweep seed, the object's name and the chunk, so a
chunk computed again is the same chunk): per nominal pose, a surface point
``s`` (area-weighted, from a fixed pool) with outward normal ``n``; the
approach ``a`` is ``-n`` tilted by up to ``config.tilt`` rad about a random
axis; the pinch axis ``V`` a random direction across ``a``; the nominal
orientation ``kernels.grasp_frame(V, a)``; the grasp centre ``c = s + d a``,
``d`` uniform in [``MIN_DEPTH``, ``dgcg.MAX_HALF_WIDTH``], sits at the
hand's grasp point ``g = (palm_x + d, 0, dgcg.GRASP_Z)`` (as DGCG's nominal
poses: the palm starts at the near face). ``kernels.sample_wrist_poses``
(K_o = 1) gives ``SAMPLES_PER_NOMINAL`` poses about it: D, a Gaussian
perturbation, and both with the pinch axis flipped. The thumb's pre-shape
rotation is uniform in [0, 1], the bending DOFs open.

Then ``kernels.evaluate_batch`` (guarded approach along the palm normal,
finger closing, wrenches, epsilon and force closure); with
``config.refine_steps`` every candidate descends ``kernels.grasp_energy``
(``kernels.refine_grasps``) and is closed and scored again from the open
pre-shape (no approach slide), as the planner's refinement does. With
``verify="pull"`` the force-closure candidates are simulated with
DexGraspBench's protocol (``edgs_jax.verify.verify_candidates``, MuJoCo C,
one thread per worker; a broken check stops its candidate's other pulls
with ``config.verify_stop`` "candidate"); the other rows' verdicts stay null.

Output frame: a mesh file's own frame (``MeshObjectModel.file_origin``) for
mesh objects, the object frame for built-in ones; ``object_pos`` /
``object_quat`` place the object frame in it, so
``verify_candidates(action, obj, (object_pos, object_quat))`` checks a row again.
"""

from __future__ import annotations

import functools
import hashlib
import time
from typing import NamedTuple

import numpy as np

from edgs_jax.sweep.config import SAMPLES_PER_NOMINAL, ObjectSource, SweepConfig

LIFT = 1.0  # m the object frame is raised above the kernels' table plane
MIN_DEPTH = 0.005  # m, the least depth of the grasp centre behind the surface point
SURFACE_POOL = 4096  # surface samples per object the nominal poses draw from
HAND_DOFS = 12


def name_seed(name: str) -> int:
    """A 64-bit integer of an object name (stable across processes and machines)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")


@functools.lru_cache(maxsize=16)
def load_object(source: ObjectSource):
    """The ``ObjectModel`` of a source (built-in from the registry; a mesh file read unregistered)."""
    from edgs_jax import objects
    from edgs_jax.errors import InputError
    from edgs_jax.objects.mesh_file import from_mesh

    if source.path is None:
        return objects.get(source.name)
    obj = from_mesh(source.path, source.name, material=source.material, mass=source.mass, density=source.density,
                    scale=source.scale, register=False)
    if source.mesh_hash and obj.mesh_hash != source.mesh_hash:
        raise InputError(f"mesh file {source.path!r} changed since the sweep started (geometry hash "
                         f"{obj.mesh_hash}, the sweep's {source.mesh_hash})")
    return obj


def _field(obj, field_nodes: int):
    """``objects.sdf_field(obj, shape=field_nodes)``, kept on disk in ``fields_dir`` (``_cache.stored_arrays``):
    one object's field takes seconds (the mug's about 2 s on one core), a stored one milliseconds, so each
    object's is computed once, not once per worker and run. The key holds the mesh's and its convex parts'
    geometry and the node count."""
    import jax.numpy as jnp

    from edgs_jax._cache import stored_arrays
    from edgs_jax.objects import sdf_field
    from edgs_jax.objects.mesh_file import geometry_hash
    from edgs_kernels.sdf import SDFField

    def compute() -> dict:
        field = sdf_field(obj, shape=field_nodes)
        return {k: np.asarray(getattr(field, k)) for k in SDFField._fields}

    key = (geometry_hash(obj.mesh), [geometry_hash(q) for q in obj.parts], field_nodes)
    arrays = stored_arrays(obj.name, key, compute, folder=fields_dir)
    return SDFField(*(jnp.asarray(arrays[k], jnp.float32) for k in SDFField._fields))


@functools.lru_cache(maxsize=16)
def _object_data(source: ObjectSource, field_nodes: int):
    """(model, field, surface points (P, 3), normals (P, 3), torque scale, output offset (3,))."""
    import trimesh

    obj = load_object(source)
    field = _field(obj, field_nodes)
    rng = np.random.default_rng(name_seed(obj.name))
    points, faces = trimesh.sample.sample_surface(obj.mesh, SURFACE_POOL, seed=rng)
    normals = np.asarray(obj.mesh.face_normals)[faces]
    scale = float(np.max(np.linalg.norm(np.asarray(obj.mesh.vertices), axis=1)))
    offset = np.zeros(3) if getattr(obj, "file_origin", None) is None else -np.asarray(obj.file_origin, float)
    return obj, field, np.asarray(points), normals, scale, offset


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _tilted(direction: np.ndarray, angle: np.ndarray, rng) -> np.ndarray:
    """Unit directions (M, 3) turned by ``angle`` (M,) about random axes across them."""
    side = _unit(np.cross(direction, rng.normal(size=direction.shape)))
    return _unit(np.cos(angle)[:, None] * direction + np.sin(angle)[:, None] * side)


def nominal_poses(rng, points, normals, config: SweepConfig, palm_x: float, count: int):
    """(approach a (M, 3), pinch axis V (M, 3), grasp centre c (M, 3), grasp point g (M, 3)), object frame."""
    from edgs_jax.dgcg import GRASP_Z, MAX_HALF_WIDTH

    pick = rng.integers(0, len(points), count)
    tilt = config.tilt * np.sqrt(rng.uniform(0.0, 1.0, count))  # uniform over the cap's area
    a = _tilted(-normals[pick], tilt, rng)
    v = _unit(np.cross(a, rng.normal(size=(count, 3))))
    depth = rng.uniform(MIN_DEPTH, MAX_HALF_WIDTH, count)
    c = points[pick] + depth[:, None] * a
    g = np.stack([palm_x + depth, np.zeros(count), np.full(count, GRASP_Z)], axis=1)
    return a, v, c, g


_FIELDS = ("action", "epsilon", "force_closure", "feasible", "num_active", "contact_pos", "contact_normal",
           "contact_active", "palm_active")  # what ``evaluate`` returns, in order


@functools.lru_cache(maxsize=1)
def _hand_model():
    """(hand model, its contact points: ``robots.inspire_hand_points``, read back from the artefact cache or
    made eagerly). Called before a stage is traced (``_stage``), never inside a trace; a worker that finds
    every stage exported skips it."""
    from edgs_jax import robots

    return robots.inspire_hand(), robots.inspire_hand_points()


class Traced(NamedTuple):
    """The settings the stages read when traced (the others reach them as arguments, or not at all): the
    exported stages' key, so sweeps that differ in grasps, seed, sampling or verification share them."""

    max_penetration: float
    torsion: float
    num_edges: int
    min_active: int
    closing_steps: int
    closing_refine: int
    refine_steps: int
    refine_rate: float

    @classmethod
    def of(cls, config: SweepConfig) -> Traced:
        return cls(*(getattr(config, f) for f in cls._fields))


@functools.lru_cache(maxsize=4)
def _kernels(traced: Traced):
    """The stages for these settings, flat arrays in and out (so they export):
    (sample, evaluate, refine or None, hand qpos), each un-jitted."""
    import jax
    import jax.numpy as jnp

    from edgs_jax.planner import open_preshape
    from edgs_kernels.candidates import evaluate_batch
    from edgs_kernels.closing import placed_field
    from edgs_kernels.hand import hand_qpos
    from edgs_kernels.refine import grasp_energy, refine_grasps
    from edgs_kernels.sampling import grasp_frame, sample_wrist_poses
    from edgs_kernels.sdf import SDFField

    lift = jnp.array([0.0, 0.0, LIFT], jnp.float32)
    unit_quat = jnp.array([1.0, 0.0, 0.0, 0.0], jnp.float32)

    def sample(key, a, v, c, g, thumb, sigma):
        fallback = jnp.array([0.0, 0.0, -1.0], jnp.float32)
        R = jax.vmap(grasp_frame, in_axes=(0, 0, None))(v, a, fallback)  # (M, 3, 3)
        p = c + lift[None, :] - jnp.einsum("mij,mj->mi", R, g)
        keys = jax.random.split(key, a.shape[0])
        one = lambda k, p_, R_, g_: sample_wrist_poses(k, p_, R_, g_, sigma, jnp.float32(1.0),  # noqa: E731
                                                       SAMPLES_PER_NOMINAL)
        poses = jax.vmap(one)(keys, p, R, g).reshape(-1, 6)
        h_pre = jnp.zeros((poses.shape[0], 6), jnp.float32).at[:, 5].set(thumb)
        return poses, h_pre

    def evaluate(origin, voxel, values, poses, h_pre, mu, scale, travel, standoff):
        scene = placed_field(SDFField(origin, voxel, values), lift, unit_quat)
        hand, points = _hand_model()
        c = evaluate_batch(hand, points, scene, poses, h_pre, mu, lift, scale,
                           jnp.float32(traced.max_penetration), jnp.float32(traced.torsion), travel, standoff,
                           traced.num_edges, traced.min_active, traced.closing_steps, traced.closing_refine,
                           table_stop=False, table_guard=False)
        k = c.closing
        return (c.action, c.epsilon, c.force_closure, c.feasible, c.num_active, k.contact_pos, k.contact_normal,
                k.contact_active, k.palm_active)

    refine = None
    if traced.refine_steps > 0:
        def refine(origin, voxel, values, actions, active, palm, mu, scale):
            scene = placed_field(SDFField(origin, voxel, values), lift, unit_quat)
            hand, points = _hand_model()

            def energy(action, active_, palm_):
                return grasp_energy(hand, points, scene, action, active_, palm_, mu, lift, scale,
                                    jnp.float32(traced.torsion), num_edges=traced.num_edges)

            out = refine_grasps(energy, actions, active, palm, steps=traced.refine_steps,
                                learning_rate=traced.refine_rate).actions
            return out[:, :6], open_preshape(out[:, 6:])

    qpos = jax.vmap(lambda h: hand_qpos(_hand_model()[0], h))
    return sample, evaluate, refine, qpos


def export_cache_dir():
    """Where the exported stages are kept: ``sweep_exports`` beside JAX's compilation cache (None: not kept)."""
    import jax
    from pathlib import Path

    cache = jax.config.jax_compilation_cache_dir
    return None if not cache else Path(cache).parent / "sweep_exports"


def fields_dir():
    """Where the objects' fields are kept: ``sweep_fields`` beside the exported stages (None: not kept)."""
    folder = export_cache_dir()
    return None if folder is None else folder.parent / "sweep_fields"


@functools.lru_cache(maxsize=1)
def _code_hash() -> str:
    """Hash of the code the stages are traced from (kernels, this module, the hand model)."""
    from pathlib import Path

    import edgs_kernels

    root = Path(__file__).resolve().parents[1]  # edgs_jax/
    files = sorted(Path(edgs_kernels.__file__).parent.glob("*.py")) + sorted((root / "models").glob("*.xml"))
    files += [Path(__file__), root / "robots.py", *sorted((root / "planner").glob("*.py"))]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


_STAGES: dict = {}


def _stage(tag: str, fn, args: tuple, traced: Traced):
    """``jax.jit(fn)``, through an exported (serialised StableHLO) copy on disk where possible: a new
    worker then skips tracing and lowering (seconds), and the compilation cache skips the compile."""
    import json

    import jax

    spec = [(tuple(a.shape), str(a.dtype)) for a in args]
    key = hashlib.sha256(json.dumps([tag, traced._asdict(), spec, jax.__version__, _code_hash()],
                                    sort_keys=True).encode()).hexdigest()[:24]
    if key in _STAGES:
        return _STAGES[key]
    folder = export_cache_dir()
    path = None if folder is None else folder / f"{tag}-{key}.jaxexport"
    from edgs_jax._cache import read_exported, write_exported

    exported = None if path is None else read_exported(path)  # a damaged or cut-short file is removed: None
    if exported is None:
        _hand_model()  # built here, outside the trace: inside it its eager programs would be staged out
        exported = jax.export.export(jax.jit(fn))(*args)
        if path is not None:
            write_exported(path, exported)  # checksummed, atomic
    call = jax.jit(exported.call)
    _STAGES[key] = call
    return call


def _palm_x() -> float:
    from edgs_jax import robots

    hand = robots.inspire_hand()
    return float(np.asarray(hand.site_pos)[hand.site_names.index("palm"), 0])


def compute_unit(source: ObjectSource, chunk: int, config: SweepConfig) -> dict:
    """The rows of chunk ``chunk`` of ``source`` as a dict of NumPy columns (``store.SCHEMA``'s names)."""
    import jax
    import jax.numpy as jnp

    t0 = time.perf_counter()
    obj, field, surface, normals, scale, offset = _object_data(source, config.field_nodes)
    object_s = time.perf_counter() - t0
    traced = Traced.of(config)
    sample, evaluate, refine, qpos = _kernels(traced)
    f32 = jnp.float32
    rng = np.random.default_rng([config.seed, name_seed(source.name), chunk])
    count = config.chunk // SAMPLES_PER_NOMINAL
    a, v, c, g = nominal_poses(rng, surface, normals, config, _palm_x(), count)
    thumb = rng.uniform(0.0, 1.0, config.chunk)
    key = jax.random.key_data(jax.random.PRNGKey(int(rng.integers(0, 2**31 - 1))))
    args = (key, *(jnp.asarray(x, f32) for x in (a, v, c, g, thumb)), jnp.asarray(config.sigma, f32))
    poses, h_pre = _stage("sample", sample, args, traced)(*args)
    grid = (jnp.asarray(field.origin, f32), jnp.asarray(field.voxel, f32), jnp.asarray(field.values, f32))
    mu = f32(obj.mu if config.mu is None else config.mu)
    args = (*grid, poses, h_pre, mu, f32(scale), f32(config.approach_travel), f32(config.approach_standoff))
    run = _stage("evaluate", evaluate, args, traced)
    out = dict(zip(_FIELDS, run(*args)))
    if refine is not None:
        args = (*grid, out["action"], out["contact_active"], out["palm_active"], mu, f32(scale))
        pose, pre = _stage("refine", refine, args, traced)(*args)
        out = dict(zip(_FIELDS, run(*grid, pose, pre, mu, f32(scale), f32(0.0), f32(0.0))))
    out = jax.block_until_ready(out)  # the stages run asynchronously: their time is theirs, not the rows'
    candidates_s = time.perf_counter() - t0
    first = chunk * config.chunk
    n = min(config.chunk, config.grasps - first)  # the last chunk may be partly used
    out = {k: np.asarray(v) for k, v in out.items()}
    action = out["action"].astype(np.float64)[:n]
    shift = offset - np.array([0.0, 0.0, LIFT])  # work frame -> output frame
    out_action = action.copy()
    out_action[:, :3] += shift
    fc = out["force_closure"][:n]
    rows = {
        "object": np.full(n, obj.name, dtype=object),
        "grasp_id": np.arange(first, first + n, dtype=np.int64),
        "chunk": np.full(n, chunk, dtype=np.int32),
        "mesh_hash": np.full(n, getattr(obj, "mesh_hash", "") or _builtin_hash(obj), dtype=object),
        "scale": np.full(n, float(getattr(obj, "scale", 1.0))),
        "object_pos": np.repeat(offset[None], n, axis=0),
        "object_quat": np.repeat(np.array([[1.0, 0.0, 0.0, 0.0]]), n, axis=0),
        "action": out_action,
        "hand_qpos": _hand_qpos(qpos, out["action"][:, 6:], traced)[:n],
        "epsilon": out["epsilon"].astype(np.float64)[:n],
        "force_closure": fc,
        "feasible": out["feasible"][:n],
        "num_active": out["num_active"].astype(np.int8)[:n],
        "contact_pos": out["contact_pos"].astype(np.float64)[:n] + shift,
        "contact_normal": out["contact_normal"].astype(np.float64)[:n],
        "contact_active": out["contact_active"][:n],
        "palm_active": out["palm_active"][:n],
        "mu": np.full(n, float(mu)),
    }
    t1 = time.perf_counter()
    rows.update(_verify(obj, action, fc, config, n))
    verify_s = time.perf_counter() - t1
    rows["_seconds"] = (candidates_s, time.perf_counter() - t0 - candidates_s)
    rows["_stages"] = {"object_s": object_s, "candidates_s": candidates_s - object_s, "rows_s": t1 - t0 - candidates_s,
                       "verify_s": verify_s, "steps": rows.pop("_steps")}
    return rows


def _hand_qpos(qpos, h: np.ndarray, traced: Traced) -> np.ndarray:
    import jax.numpy as jnp

    args = (jnp.asarray(h, jnp.float32),)
    return np.asarray(_stage("qpos", qpos, args, traced)(*args), dtype=np.float64)


def _builtin_hash(obj) -> str:
    from edgs_jax.objects.mesh_file import geometry_hash

    return geometry_hash(obj.mesh)


def _verify(obj, action: np.ndarray, fc: np.ndarray, config: SweepConfig, n: int) -> dict:
    """The verification columns: verdicts of the force-closure rows, null elsewhere (and with verify "none")."""
    k = len(config.protocol.directions)
    out = {"verified": np.full(n, None, dtype=object), "verify_cause": np.full(n, None, dtype=object),
           "penetration": np.full(n, np.nan), "pull_translation": np.full((n, k), np.nan),
           "pull_rotation": np.full((n, k), np.nan), "_verify_mask": np.zeros(n, bool), "_steps": 0}
    rows = np.flatnonzero(fc)
    if config.verify == "none" or not len(rows):
        return out
    from edgs_jax.verify import verify_candidates

    local = action[rows].copy()
    local[:, 2] -= LIFT  # the object frame, object at the origin
    result = verify_candidates(local, obj, np.eye(4), mu=None if config.mu is None else config.mu, backend="c",
                               settings=config.protocol, nthread=1, stop=config.verify_stop)
    out["verified"][rows] = result.success.tolist()
    out["verify_cause"][rows] = list(result.causes)
    out["penetration"][rows] = result.penetration
    out["pull_translation"][rows] = result.translation
    out["pull_rotation"][rows] = result.rotation
    out["_verify_mask"][rows] = True
    out["_steps"] = result.steps
    return out
