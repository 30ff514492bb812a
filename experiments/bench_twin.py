"""The perceived twin's cost and its early stops, on fixed candidate batches of tuning scenes.

Batches: for each of the paper's objects alone on the table (``twin_agreement.scenes``: tuning
seed ``--seed``, one pose each) the planner's ranked candidates it asks to verify (its best
``verify_top``, as ``twin_agreement`` records them), and the twin of the rendered frame (the
true mask, the object's material). Each batch runs in K twins (MuJoCo C, ``--nthread`` threads)
four ways: every rollout to the end (``lost_time=None``), stopped once the object is dropped
(``perceived_c.LOST_TIME``), and candidate by candidate in rank order, 1 or 2 at a time
(``TwinConfig.chunk``), stopping after the first chunk with a pass. Reported per batch and in
all: the (candidate, twin) verdicts that differ from the run to the end, the first candidate
that passes (the one the planner takes), the physics steps simulated (the cost apart from the
machine's load), CPU seconds and wall seconds.

    nice -n 5 python -m experiments.bench_twin [--seed 100] [--objects mug tape] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from edgs_jax import enable_compilation_cache  # noqa: E402

import numpy as np  # noqa: E402

from edgs_jax import objects  # noqa: E402
from edgs_jax.execution import make_sim_robot  # noqa: E402
from edgs_jax.planner import PlannerConfig, plan_grasp  # noqa: E402
from edgs_jax.scene import settle_scene  # noqa: E402
from edgs_jax.verify.perceived import perceived_scene  # noqa: E402
from edgs_jax.verify.perceived_api import PerceivedTwin, TwinConfig  # noqa: E402
from edgs_jax.verify.perceived_protocol import LiftCause  # noqa: E402
from experiments._journal import write_result  # noqa: E402
from experiments._trials import QUORUM, TWINS  # noqa: E402
from experiments.twin_agreement import MIN_TUNING_SEED, PAPER_OBJECTS, scenes  # noqa: E402

MODES = {"to the end": dict(lost_time=None, chunk=None), "dropped stops": dict(chunk=None),
         "chunk 1": dict(chunk=1), "chunk 2": dict(chunk=2)}


def batch(name: str, scene, seed: int, candidates: int) -> dict | None:
    """The planner's verified candidates (k, 12), the perceived scene and the arm of one scene (None: none)."""
    robot = make_sim_robot(settle_scene(scene))
    try:
        obj, obs = objects.get(name), robot.render()
        mask, asked = obs.segmentation == 1, []
        plan = plan_grasp(obs.scene_depth(), obs.K, obs.T_world_camera, mask, mu=obj.mu, seed=seed,
                          config=PlannerConfig(num_candidates=candidates),
                          verifier=lambda a: (asked.append(np.array(a, float)), np.zeros(len(a), bool))[1])
        if not asked:
            return None
        ps = perceived_scene(obs.scene_depth(), obs.K, obs.T_world_camera, mask, plan.target, obj.material, obj.mu)
        return dict(actions=np.concatenate(asked), scene=ps, arm=(robot.joint_positions(), robot.T_world_base))
    finally:
        robot.close()


def run_modes(b: dict, twins: int, quorum: int, nthread: int) -> dict:
    """Each mode's verdicts and costs on one batch."""
    out, ref = {}, None
    for label, kw in MODES.items():
        twin = PerceivedTwin(b["scene"], TwinConfig(twins=twins, quorum=quorum, backend="c", nthread=nthread, **kw),
                             arm=b["arm"])
        runner = twin._lift_runner()
        c0, t0 = time.process_time(), time.perf_counter()
        r = twin.run(b["actions"])
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        steps = runner.env_steps
        twin.close()
        ref = r if ref is None else ref  # the first mode, every rollout to the end
        ran = r.cause != LiftCause.NOT_RUN
        passed = np.flatnonzero(r.success)
        out[label] = dict(wall_s=round(wall, 3), cpu_s=round(cpu, 3), env_steps=int(steps),
                          first_pass=int(passed[0]) if len(passed) else -1,
                          differing=int(np.sum((r.cause != ref.cause) & ran)), not_run=int(np.sum(~ran)),
                          pairs=int(r.cause.size))
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=MIN_TUNING_SEED, help="tuning seed (>= 100)")
    ap.add_argument("--objects", nargs="+", choices=PAPER_OBJECTS, help="only these objects")
    ap.add_argument("--twins", type=int, default=TWINS)
    ap.add_argument("--quorum", type=int, default=QUORUM)
    ap.add_argument("--nthread", type=int, default=2)
    ap.add_argument("--candidates", type=int, default=512, help="planner samples per mode")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    if args.seed < MIN_TUNING_SEED:
        ap.error(f"--seed {args.seed}: benchmarks of settings run on tuning seeds ({MIN_TUNING_SEED} and up)")
    enable_compilation_cache()
    rows = {}
    for key, name, scene, seed in scenes(args.seed, 1):
        if args.objects and name not in args.objects:
            continue
        b = batch(name, scene, seed, args.candidates)
        if b is None:
            continue
        rows[key] = dict(candidates=len(b["actions"]), modes=run_modes(b, args.twins, args.quorum, args.nthread))
        print(key, json.dumps(rows[key]["modes"]), flush=True)
    total = {m: {f: sum(r["modes"][m][f] for r in rows.values()) for f in ("wall_s", "cpu_s", "env_steps", "differing",
                                                                           "pairs", "not_run")} for m in MODES}
    same_first = all(len({r["modes"][m]["first_pass"] for m in MODES}) == 1 for r in rows.values())
    for m, t in total.items():
        print(f"{m:14s} physics steps {t['env_steps']:>9d}  cpu {t['cpu_s']:7.1f} s  wall {t['wall_s']:7.1f} s  "
              f"verdicts differing {t['differing']} of {t['pairs'] - t['not_run']} run")
    print(f"the first passing candidate is the same in every mode: {same_first} ({len(rows)} batches); load "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    result = dict(experiment="bench_twin", seed=args.seed, twins=args.twins, quorum=args.quorum, nthread=args.nthread,
                  load=os.getloadavg()[0], total=total, same_first_pass=same_first, batches=rows)
    if args.json:
        write_result(args.json, result)
    return result


if __name__ == "__main__":
    main()
