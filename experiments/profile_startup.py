"""Where a warm ``edgs demo`` process spends its time, stage by stage (a profile; no timed test).

    python -m experiments.profile_startup [--json PATH]

Runs ``edgs demo --say "give me the red mug" --no-record`` inside this
process with the caches as they are (run a demo once first for a warm
profile), timing each stage from the demo's own progress lines: imports,
scene and robot, render + sensor + self-mask, voice, RERE, plan, execute,
report. JAX's tracing, lowering and compile-or-load seconds (``jax.monitoring``)
and the time spent reading ``StoredProgram``'s executables are summed. The same
request then runs again in the process: its stage times are compute alone (every
program in memory). Prints one JSON line; times depend on the machine's load.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import io
import json
import os
import tempfile
import time
from pathlib import Path

from experiments._bench import emit, json_path
from experiments.bench_startup import REQUEST

T0 = time.perf_counter()
JAX_EVENTS = ("jaxpr_trace_duration", "jaxpr_to_mlir_module_duration", "backend_compile_duration",
              "cache_retrieval_time_sec")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=json_path, metavar="PATH", help="also write the JSON line here")
    args = ap.parse_args(argv)

    import jax

    from edgs_jax import _cache, console
    from edgs_jax.cli import main as edgs

    seconds = collections.Counter()
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, duration, **kw: seconds.update({event.rsplit("/", 1)[-1]: duration}))
    stamps, report = {}, console.Reporter.__call__

    def stamped(self, stage, text):
        stamps.setdefault(stage, time.perf_counter() - T0)
        return report(self, stage, text)

    load = getattr(_cache, "_load_executable", None)  # None: code without executable records (a baseline)

    def timed_load(*a):
        t0 = time.perf_counter()
        try:
            return load(*a)
        finally:
            seconds["executable_records"] += time.perf_counter() - t0

    console.Reporter.__call__ = stamped
    if load is not None:
        _cache._load_executable = timed_load
    out = Path(tempfile.mkdtemp(prefix="edgs_profile_"))
    runs = []
    for name in ("first", "again"):
        with contextlib.redirect_stdout(io.StringIO()):
            edgs(["demo", "--say", REQUEST, "--no-record", "--quiet", "--out", str(out), "--json",
                  str(out / f"{name}.json")])
        runs.append((time.perf_counter() - T0, json.loads((out / f"{name}.json").read_text())["timings"]))
    (end, timings), (_, again) = runs
    result = {"benchmark": "startup_profile", "import_s": stamps["scene"],
              "scene_robot_s": stamps["sensor"] - stamps["scene"],
              "render_sensor_selfmask_s": stamps["voice"] - stamps["sensor"],
              **{f"{k}_s": timings[k] for k in ("voice", "rere", "plan", "execute")},
              "report_s": end - stamps["execute"] - timings["execute"], "process_s": end,
              "jax_s": {k: seconds[k] for k in JAX_EVENTS}, "executable_records_s": seconds["executable_records"],
              "again_compute_s": {k: again[k] for k in ("voice", "rere", "plan", "execute")},
              "load_1min": os.getloadavg()[0]}
    result = json.loads(json.dumps(result), parse_float=lambda v: round(float(v), 2))
    return emit(result, args.json)


if __name__ == "__main__":
    main()
