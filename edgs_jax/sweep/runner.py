"""``run``: a sweep's driver (resolve, check the directory, schedule the missing units, write, report).

    from edgs_jax import sweep
    sweep.run(["soda_can", "meshes/"], grasps=1024, out="sweep_out", engine="local", workers=2)
    table = sweep.load("sweep_out")             # pyarrow Table, one row a grasp

The directory's manifest names the configuration; the same call on the
same directory continues where a previous run stopped (the parts on disk
count, see ``store``); a call with another configuration is refused with
the differences named.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from edgs_jax.errors import InputError
from edgs_jax.sweep import store
from edgs_jax.sweep.config import (
    ObjectSource,
    SweepConfig,
    config_hash,
    describe_difference,
    resolve_objects,
    sweep_identity,
)
from edgs_jax.sweep.engines import make_engine


@dataclass
class SweepResult:
    """What one ``run`` call did.

    out: the directory. units: the sweep's work units; skipped: those already complete;
    written: parts this call wrote (rows: their rows, verified: rows given a verdict,
    simulated: those stepped in MuJoCo, i.e. not refused for penetration, passed: rows whose
    verdict is success). seconds: wall time of the call; first_part_s: seconds until its first
    part arrived (start-up included); write_s: the driver's seconds writing parts and manifests;
    part_times: seconds (since the start) at which each part arrived, part_rows / part_verified /
    part_simulated / part_passed: each part's counts, part_stages: its worker's seconds per stage
    and physics steps (``engines.unit_task``), in the same order. restarts: worker pools
    restarted after a worker died. engine, workers: how it ran.
    """

    out: Path
    config_hash: str
    units: int
    skipped: int
    written: int = 0
    rows: int = 0
    verified: int = 0
    simulated: int = 0
    passed: int = 0
    seconds: float = 0.0
    first_part_s: float | None = None
    write_s: float = 0.0
    part_times: list = field(default_factory=list)
    part_rows: list = field(default_factory=list)
    part_verified: list = field(default_factory=list)
    part_simulated: list = field(default_factory=list)
    part_passed: list = field(default_factory=list)
    part_stages: list = field(default_factory=list)
    restarts: int = 0
    engine: str = "local"
    workers: int = 1


def _package_version() -> str:
    from edgs_jax import __version__

    return __version__


def _prepare(directory: Path, identity: dict, digest: str, sources: list[ObjectSource]) -> dict:
    """The manifest to continue with: a new one, or the directory's own when its configuration matches."""
    old = store.read_manifest(directory)
    if old is None:
        leftovers = store.part_files(directory)
        if leftovers:
            raise InputError(f"{str(directory)!r} holds {len(leftovers)} sweep parts but no {store.MANIFEST}; "
                             "use another --out (or delete the parts)")
        return {"format": store.FORMAT, "version": store.VERSION, "package_version": identity["package_version"],
                "config_hash": digest, "identity": identity, "objects": [s.to_json() for s in sources],
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "parts": {}}
    if old.get("config_hash") != digest:
        why = describe_difference(old.get("identity", {}), identity) or ["(the hashes differ)"]
        raise InputError(f"{str(directory)!r} holds a sweep of another configuration (hash {old.get('config_hash')}, "
                         f"this one {digest}): " + "; ".join(why[:8]) + (" ..." if len(why) > 8 else "")
                         + ". Use another --out, or the same objects and settings to continue it")
    old["objects"] = [s.to_json() for s in sources]  # paths may have moved; the identity matched
    return old


def _reconcile(directory: Path, manifest: dict, units: dict, config: SweepConfig) -> set:
    """Keys of the units already complete on disk (the manifest's list rebuilt from the parts)."""
    store.remove_temporaries(directory)
    done, parts = set(), {}
    for key, path in store.part_files(directory).items():
        if key not in units:
            raise InputError(f"{path} belongs to no work unit of this sweep (object or chunk out of range)")
        expected = min(config.chunk, config.grasps - key[1] * config.chunk)
        rows = store.part_rows(path)
        if rows != expected:  # not this configuration's part: computed again
            path.unlink()
            continue
        done.add(key)
        parts[path.name] = manifest["parts"].get(path.name, {"object": key[0], "chunk": key[1], "rows": rows})
    manifest["parts"] = parts
    return done


def run(objects, grasps: int = SweepConfig.grasps, out="sweep_out", *, engine: str = "local",
        workers: int | None = None, address: str | None = None, verify: str = "pull", refine_steps: int = 0,
        chunk: int = SweepConfig.chunk, seed: int = 0, config: SweepConfig | None = None, scale: float = 1.0,
        mass: float | None = None, density: float | None = None, material: str = "plastic",
        progress: bool | None = None, cache_dir: str | None = None) -> SweepResult:
    """Runs (or continues) a sweep; returns a ``SweepResult``.

    objects: built-in names, mesh files or folders of them (``config.resolve_objects``; mesh
    files read with ``scale``, ``material`` and ``mass`` or ``density``). grasps: candidates per
    object; chunk: per work unit. verify: "pull" or "none". refine_steps: gradient steps (0: off).
    config: a whole ``SweepConfig`` instead of grasps/chunk/seed/verify/refine_steps. out: the
    directory. engine: "local" or "ray"; workers: processes (default: one per core; on Ray the
    cluster's CPUs); address: the Ray cluster ("auto", "HOST:PORT"). progress: a tqdm bar on
    stderr (None: when stderr is a terminal). cache_dir: the workers' JAX compilation cache
    (default: this process's, else the default).
    """
    t0 = time.perf_counter()
    if config is None:
        config = SweepConfig(grasps=grasps, chunk=chunk, seed=seed, verify=verify, refine_steps=refine_steps)
    sources = resolve_objects(objects, scale=scale, mass=mass, density=density, material=material)
    identity = sweep_identity(config, sources, _package_version())
    digest = config_hash(identity)
    directory = Path(out)
    units = {(s.name, c): (s, c) for s in sources for c in range(config.chunks)}
    with store.locked(directory):
        manifest = _prepare(directory, identity, digest, sources)
        done = _reconcile(directory, manifest, units, config)
        store.write_manifest(directory, manifest)
        todo = [(key, s, c, config) for key, (s, c) in units.items() if key not in done]
        result = SweepResult(directory, digest, len(units), len(done), engine=engine)
        if todo:
            _execute(todo, manifest, directory, config, result, engine, workers, address, progress, cache_dir, t0,
                     sum(min(config.chunk, config.grasps - c * config.chunk) for (_, c) in done))
        result.seconds = time.perf_counter() - t0
    return result


def _cache_dir(cache_dir):
    if cache_dir is not None:
        return str(cache_dir)
    import jax

    return jax.config.jax_compilation_cache_dir or None


def _bar(total: int, initial: int, progress: bool | None):
    from tqdm import tqdm

    disable = (not sys.stderr.isatty()) if progress is None else not progress
    return tqdm(total=total, initial=initial, unit="grasp", desc="sweep", disable=disable, dynamic_ncols=True,
                smoothing=0.1, file=sys.stderr)


def _execute(todo, manifest, directory, config, result, engine, workers, address, progress, cache_dir, t0, done_rows):
    runner = make_engine(engine, workers, address, _cache_dir(cache_dir))
    result.workers = runner.workers
    total = len(manifest["identity"]["objects"]) * config.grasps
    bar = _bar(total, done_rows, progress)
    parts_total = result.units
    try:
        for key, table, seconds, stats in runner.run(todo):
            t_write = time.perf_counter()
            path = store.write_part(directory, key[0], key[1], table)
            manifest["parts"][path.name] = {"object": key[0], "chunk": key[1], "rows": table.num_rows,
                                            "verified": stats["verified"], "passed": stats["passed"],
                                            "candidates_s": round(seconds[0], 4), "verify_s": round(seconds[1], 4)}
            store.write_manifest(directory, manifest)
            result.write_s += time.perf_counter() - t_write
            now = time.perf_counter() - t0
            result.first_part_s = now if result.first_part_s is None else result.first_part_s
            result.part_times.append(now)
            result.part_rows.append(table.num_rows)
            result.part_verified.append(stats["verified"])
            result.part_simulated.append(stats["simulated"])
            result.part_passed.append(stats["passed"])
            result.part_stages.append(stats["stages"])
            result.written += 1
            result.rows += table.num_rows
            result.verified += stats["verified"]
            result.simulated += stats["simulated"]
            result.passed += stats["passed"]
            bar.update(table.num_rows)
            bar.set_postfix_str(f"parts {len(manifest['parts'])}/{parts_total}, verified {result.verified}, "
                                f"passed {result.passed}", refresh=False)
    finally:
        bar.close()
        result.restarts = runner.restarts
        runner.close()
