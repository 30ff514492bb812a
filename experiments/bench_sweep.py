"""Sweep throughput: simulation-verified grasps/s and candidates/s, 1 and 2 workers, local and Ray, same work.

Every run sweeps the same objects with the same configuration (``edgs_jax.sweep``: sampled wrist
poses, closing, epsilon and force closure, DexGraspBench's six pulls on the force-closure
candidates with MuJoCo C) into a fresh directory, so each produces the same rows. Before the timed
runs one small sweep fills the disk caches (exported stages, compiled programs, convex parts); it
is reported as ``prep_s``.

Per run: ``wall_s`` (the call, worker start-up included: cold), ``first_part_s`` (start-up until
the first part), and warm rates over the parts after each worker's first (start-up excluded):
candidates/s (rows), simulated/s (the "verified grasps": rows that went through the simulation,
stepped in MuJoCo, held or not; rows refused at the penetration check are counted apart), held/s
(rows whose verdict is success); the cold rates divide by ``wall_s``. Scaling efficiency = warm
rate with 2 workers / (2 x with 1). Ray runs start a local cluster of as many CPUs as workers (its
start is outside the timings).

Breakdown (per run, the warm parts): the workers' seconds per stage (object set-up: mesh, SDF
field, surface samples; candidates: sampling, closing, epsilon, force closure; rows; verify: the
penetration check and the pulls; table: Arrow), the driver's part and manifest writes, MuJoCo steps
per simulated grasp and microseconds per step. The pulls bound the rate: a worker simulates at most
1 / (steps per grasp x seconds per step) grasps/s. ``--stops direction candidate`` runs the
reference stop (every pull to its own end) and the sweep's (a broken check ends the candidate) on
the same work, back to back.

Anchors (not run here): BODex, 49.8 grasps/s synthesised on one RTX 3090 (Shadow hand; above 75%
of them hold in its simulation); DexGraspNet, 1.32 M grasps on 5,355 objects (about 247 per
object), synthesis time not published.

    python -m experiments.bench_sweep [--quick] [--objects orange soda_can mug] [--grasps 128]
        [--engines local ray] [--stops candidate] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time

import numpy as np

from experiments._bench import json_path

STAGES = ("object_s", "candidates_s", "rows_s", "verify_s", "table_s")  # a worker's stages (engines.unit_task)

BODEX_GRASPS_PER_S = 49.8  # BODex, Table III: Shadow hand, one RTX 3090
DEXGRASPNET = {"grasps": 1_320_000, "objects": 5355}


def _warm_rates(result, workers: int) -> dict:
    """Rates over the parts after the first ``workers`` arrived (each worker's start-up left out)."""
    times = np.asarray(result.part_times)
    rows, sims, held = (np.asarray(x) for x in (result.part_rows, result.part_simulated, result.part_passed))
    if len(times) <= workers:
        return {"candidates_per_s": None, "simulated_per_s": None, "held_per_s": None, "warm_parts": 0}
    window = times[-1] - times[workers - 1]
    tail = slice(workers, None)
    return {"candidates_per_s": float(rows[tail].sum() / window), "simulated_per_s": float(sims[tail].sum() / window),
            "held_per_s": float(held[tail].sum() / window), "warm_parts": int(len(times) - workers),
            "warm_window_s": float(window)}


def _breakdown(result, workers: int) -> dict:
    """Seconds per stage summed over the warm parts, the driver's writes, steps per simulated grasp, us per step."""
    warm = result.part_stages[workers:]
    out = {k: float(sum(p[k] for p in warm)) for k in STAGES}
    steps, simulated = sum(p["steps"] for p in warm), sum(result.part_simulated[workers:])
    first = result.part_stages[0] if result.part_stages else None
    out.update(write_s=result.write_s, steps=int(steps),
               steps_per_simulated=steps / simulated if simulated else None,
               us_per_step=1e6 * out["verify_s"] / steps if steps else None,
               first_part_compute_s=None if first is None else float(sum(first[k] for k in STAGES)))
    out["startup_s"] = (None if first is None or result.first_part_s is None
                        else result.first_part_s - out["first_part_compute_s"])
    return out


def _run(engine: str, workers: int, objects, config, root: str) -> dict:
    from edgs_jax import sweep

    out = os.path.join(root, f"{engine}_{workers}_{config.verify_stop}")
    ray = None
    if engine == "ray":
        import ray

        from edgs_jax.sweep.engines import ray_init

        ray_init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        result = sweep.run(objects, config=config, out=out, engine=engine, workers=workers, progress=False)
    finally:
        if ray is not None:
            ray.shutdown()
    table = sweep.load(out)
    fc = np.asarray(table.column("force_closure").to_pylist())
    return {"engine": engine, "workers": workers, "stop": config.verify_stop, "wall_s": result.seconds,
            "first_part_s": result.first_part_s, "rows": result.rows, "verified": result.verified,
            "simulated": result.simulated, "refused_penetration": result.verified - result.simulated,
            "held": result.passed, "force_closure_rate": float(fc.mean()),
            "held_rate": result.passed / max(result.simulated, 1), "config_hash": result.config_hash,
            "cold_simulated_per_s": result.simulated / result.seconds,
            "cold_held_per_s": result.passed / result.seconds,
            "verdicts": _verdicts(table), **_warm_rates(result, workers), "breakdown": _breakdown(result, workers)}


def _verdicts(table) -> list:
    """(object, grasp_id, verified) of every row, in a fixed order: the same work gives the same list."""
    cols = [table.column(c).to_pylist() for c in ("object", "grasp_id", "verified")]
    return sorted(zip(*cols), key=lambda r: (r[0], r[1]))


def _efficiency(runs: list[dict], engine: str, stop: str, key: str) -> float | None:
    one = next((r[key] for r in runs if (r["engine"], r["stop"], r["workers"]) == (engine, stop, 1)), None)
    two = next((r[key] for r in runs if (r["engine"], r["stop"], r["workers"]) == (engine, stop, 2)), None)
    return None if not one or not two else two / (2.0 * one)


def _fmt(x, spec=".1f") -> str:
    return "-" if x is None else format(x, spec)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", nargs="+", default=["orange", "soda_can", "mug"])
    ap.add_argument("--grasps", type=int, default=128, help="candidates per object (default 128)")
    ap.add_argument("--chunk", type=int, default=16, help="candidates per part (default 16)")
    ap.add_argument("--engines", nargs="+", default=["local", "ray"], choices=("local", "ray"))
    ap.add_argument("--stops", nargs="+", default=["candidate"], choices=("candidate", "direction"),
                    help="SweepConfig.verify_stop values to run (default: the sweep's, candidate)")
    ap.add_argument("--quick", action="store_true", help="one object, 64 grasps: a smoke run")
    ap.add_argument("--json", type=json_path, metavar="PATH", help="also write the JSON line here")
    args = ap.parse_args(argv)
    from edgs_jax import enable_compilation_cache, sweep
    from edgs_jax.sweep.config import SweepConfig

    import jax  # noqa: I001
    from experiments._bench import emit

    enable_compilation_cache()
    objects = args.objects[:1] if args.quick else args.objects
    grasps = 64 if args.quick else args.grasps
    root = tempfile.mkdtemp(prefix="bench_sweep_")
    try:
        t0 = time.perf_counter()
        sweep.run(objects, config=SweepConfig(grasps=args.chunk, chunk=args.chunk, verify_stop=args.stops[0]),
                  out=os.path.join(root, "prep"), workers=1, progress=False)
        prep_s = time.perf_counter() - t0
        load_start = _load()
        runs = []
        for stop in args.stops:
            config = SweepConfig(grasps=grasps, chunk=args.chunk, verify_stop=stop)
            for engine in args.engines:
                for workers in (1, 2):
                    runs.append(_run(engine, workers, objects, config, root))
                    print(f"  {engine} x{workers} stop={stop}: {runs[-1]['wall_s']:.1f} s, load {_load():.2f}",
                          flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    same_verdicts = len({json.dumps(r.pop("verdicts")) for r in runs}) == 1
    same_work = all(len({r["config_hash"] for r in runs if r["stop"] == s}) == 1 for s in args.stops) and same_verdicts
    load = _load()
    print(f"sweep of {', '.join(objects)}: {grasps} candidates each, {args.chunk} per part; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average {load_start:.2f} at "
          f"the start, {load:.2f} at the end (other users' processes share these cores); jax {jax.__version__}; "
          f"prep (caches) {prep_s:.1f} s; the same verdict on every row in every run: {same_verdicts}")
    _print_runs(runs)
    _print_breakdown(runs)
    eff = {f"{e}/{s}": {"candidates": _efficiency(runs, e, s, "candidates_per_s"),
                        "simulated": _efficiency(runs, e, s, "simulated_per_s")}
           for s in args.stops for e in args.engines}
    for key, v in eff.items():
        print(f"scaling efficiency 1 -> 2 workers, {key}: candidates {_fmt(v['candidates'], '.1%')}, "
              f"simulated {_fmt(v['simulated'], '.1%')}")
    summary = dict(bench="sweep", quick=args.quick, objects=objects, grasps=grasps, chunk=args.chunk,
                   cores=os.cpu_count(), load_average_start=load_start, load_average=load, jax=jax.__version__,
                   prep_s=prep_s, runs=runs, scaling_efficiency=eff, same_work=same_work,
                   anchors={"bodex_grasps_per_s": BODEX_GRASPS_PER_S, "dexgraspnet": DEXGRASPNET})
    return emit(summary, args.json)


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _print_runs(runs: list[dict]) -> None:
    print(f"{'engine':<7}{'stop':>10}{'workers':>8}{'wall s':>8}{'1st part s':>11}{'cand/s':>8}{'simulated/s':>12}"
          f"{'held/s':>8}{'cold sim/s':>11}{'vs BODex':>9}")
    for r in runs:
        ratio = None if r["simulated_per_s"] is None else r["simulated_per_s"] / BODEX_GRASPS_PER_S
        print(f"{r['engine']:<7}{r['stop']:>10}{r['workers']:>8}{r['wall_s']:>8.1f}{_fmt(r['first_part_s']):>11}"
              f"{_fmt(r['candidates_per_s']):>8}{_fmt(r['simulated_per_s'], '.2f'):>12}"
              f"{_fmt(r['held_per_s'], '.2f'):>8}{r['cold_simulated_per_s']:>11.2f}{_fmt(ratio, '.3f'):>9}")
    print(f"{'BODex':<7}{'':>10}{'GPU':>8}{'-':>8}{'-':>11}{'-':>8}{BODEX_GRASPS_PER_S:>12.2f}{'-':>8}{'-':>11}"
          f"{1.0:>9.3f}   (RTX 3090, Shadow hand, synthesised grasps; >75% hold in its simulation)")
    print(f"{'DexGraspNet':<16}{DEXGRASPNET['grasps']:,} grasps on {DEXGRASPNET['objects']:,} objects; "
          "synthesis time not published")
    refused = {r["refused_penetration"] for r in runs}
    print(f"rows refused at the penetration check (a verdict without simulation, not counted as simulated): {refused}")


def _print_breakdown(runs: list[dict]) -> None:
    """The warm parts' worker seconds per stage (share of their sum), the driver's writes, the pulls' bound."""
    print("breakdown over the warm parts (worker seconds, share):")
    for r in runs:
        b = r["breakdown"]
        total = sum(b[k] for k in STAGES) or float("nan")
        parts = ", ".join(f"{k[:-2]} {b[k]:.2f} ({b[k] / total:.0%})" for k in STAGES)
        bound = (None if not b["steps_per_simulated"] or not b["us_per_step"]
                 else 1e6 / (b["steps_per_simulated"] * b["us_per_step"]))
        print(f"  {r['engine']} x{r['workers']} stop={r['stop']}: {parts}; driver writes {b['write_s']:.2f} s; "
              f"start-up {_fmt(b['startup_s'], '.1f')} s + first part {_fmt(b['first_part_compute_s'], '.1f')} s; "
              f"{_fmt(b['steps_per_simulated'], '.0f')} steps per simulated grasp at {_fmt(b['us_per_step'], '.1f')}"
              f" us: at most {_fmt(bound, '.1f')} simulated/s per worker")


if __name__ == "__main__":
    main()
