"""How well the perceived twin, the hold margin and epsilon predict the true execution (issue 30).

Scenes: each of the paper's 11 objects alone on the table in ``--poses``
random poses drawn from ``--seed`` (tuning seeds only: 100 and up; the
protocol's test seeds 0-9 are refused). For each scene the planner runs on
the rendered depth image with the true mask and the object's material
(``plan_grasp``, default settings but ``--candidates`` samples) and a recording verifier: the candidates
it asks to verify (its best ``verify_top`` ranked ones) are the sample. Each
candidate is then

- executed in the true simulation as the protocol executes a plan: ``twin.LiftTwin(judged=True)``
  (``SimRobot`` + ``sim.world.judged_execution`` on a copy of the scene: the arm at the
  pre-grasp on the plan's IK branch, approach, close + squeeze, lift 10 cm, transfer 30 cm
  to the place pose, hold 2 s, the world's judge);
- scored by epsilon (the planner's, signed; force closure = epsilon > 0 and
  feasible), by the torque-limited hold margin (``verify.perceived_hold``:
  perceived mass, the RH56's limits), by the perceived twin
  (``verify.PerceivedTwin``: K twins, each verdict kept, so every K' <= K and
  quorum q are evaluated afterwards), by DexGraspBench's pulls on the
  perceived target, and by the oracle twin (the same floating-hand protocol
  in the true scene: true mesh, mass, friction, neighbours; an upper bound
  that isolates the twin's hand and protocol from perception: the check of
  the ratchet approximation against ``SimRobot``).

Reported: precision, recall and agreement of each predictor's verdict with
the execution's success (95% Wilson intervals on the agreement), AUC of the
continuous scores, and the twin's agreement for every (K', q).

Resumable: one JSON line per scene in ``--json PATH`` + ``.partial``. ``--merge A.json B.json ...``
summarises the scenes of several runs (several tuning seeds) as one.

    nice -n 10 python -m experiments.twin_agreement [--seed 100] [--poses 3] [--twins 8] [--json PATH]
    python -m experiments.twin_agreement --merge A.json B.json [--json PATH]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from edgs_jax import enable_compilation_cache  # noqa: E402  (quiets XLA's cache log before jax loads)

import numpy as np  # noqa: E402

from edgs_jax import objects  # noqa: E402
from edgs_jax.demo import upright  # noqa: E402
from edgs_jax.errors import EdgsError  # noqa: E402
from edgs_jax.execution import make_sim_robot  # noqa: E402
from edgs_jax.planner import PlannerConfig, plan_grasp  # noqa: E402
from edgs_jax.scene import Scene, settle_scene  # noqa: E402
from edgs_jax.twin import LiftTwin  # noqa: E402
from edgs_jax.verify.perceived import oracle_scene, perceived_scene  # noqa: E402
from edgs_jax.verify.perceived_api import PerceivedTwin, TwinConfig  # noqa: E402
from edgs_jax.verify.perceived_hold import hold_scores  # noqa: E402
from experiments._journal import Journal, write_result  # noqa: E402
from experiments._stats import wilson  # noqa: E402
from experiments._trials import QUORUM, TWINS  # noqa: E402

PAPER_OBJECTS = ("pringles_can", "paper_towel_roll", "tape", "cleanser_bottle", "toy_airplane", "spray_bottle",
                 "mustard_bottle", "spam_can", "wooden_block", "pitcher", "mug")
REGION = ((-0.05, 0.15), (-0.15, 0.15))  # (x, y) m of the object's centre (the single-object experiment's)
MIN_TUNING_SEED = 100
MARGIN_THRESHOLDS = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0)
EPSILON_THRESHOLDS = (0.0, 0.005, 0.01, 0.02)


def scenes(seed: int, poses: int):
    """(key, object name, Scene, planner seed) of every trial."""
    rng = np.random.default_rng(seed)
    for name in PAPER_OBJECTS:
        for k in range(poses):
            x, y, yaw = rng.uniform(*REGION[0]), rng.uniform(*REGION[1]), rng.uniform(-np.pi, np.pi)
            yield f"{name}/{k}", name, Scene(objects=(upright(name, x, y, yaw),)), int(rng.integers(1 << 30))


def _rows(plan, actions: np.ndarray) -> np.ndarray:
    """Index of each action (k, 12) among the plan's candidates (-1 where none matches)."""
    out = np.full(len(actions), -1)
    for i, a in enumerate(actions):
        hit = np.flatnonzero(np.all(np.abs(plan.candidates - a) < 1e-6, axis=1))
        out[i] = hit[0] if len(hit) else -1
    return out


def run_scene(key: str, name: str, scene: Scene, seed: int, twins: int, config: PlannerConfig) -> dict:
    """One scene's record: every verified candidate with its true outcome and every predictor."""
    t0 = time.perf_counter()
    robot = make_sim_robot(settle_scene(scene))
    obj = objects.get(name)
    rec = dict(key=key, object=name, seed=seed, candidates=[])
    try:
        obs = robot.render()
        mask = obs.segmentation == 1
        asked = []
        plan = plan_grasp(obs.scene_depth(), obs.K, obs.T_world_camera, mask, mu=obj.mu, config=config, seed=seed,
                          verifier=lambda a: (asked.append(np.array(a, float)), np.zeros(len(a), bool))[1])
        if not asked:
            rec["error"] = "the planner asked to verify nothing"
            return rec
        A = np.concatenate(asked)
        rows = _rows(plan, A)
        timings = dict(plan=plan.timings.get("total", float("nan")))
        t = time.perf_counter()
        arm = (robot.joint_positions(), robot.T_world_base)
        truth = LiftTwin(robot, 0, judged=True)
        true = truth.run(A)
        truth.close()
        timings["execution"] = time.perf_counter() - t
        t = time.perf_counter()
        ps = perceived_scene(obs.scene_depth(), obs.K, obs.T_world_camera, mask, plan.target, obj.material, obj.mu)
        timings["scene"] = time.perf_counter() - t
        twin = PerceivedTwin(ps, TwinConfig(twins=twins, quorum=1, backend="c", chunk=None), arm=arm)
        t = time.perf_counter()
        lift = twin.run(A)
        timings["twin"] = time.perf_counter() - t
        twin.close()
        t = time.perf_counter()
        pull = PerceivedTwin(ps, TwinConfig(protocol="pull", backend="c")).run(A).pull
        timings["pull"] = time.perf_counter() - t
        oracle = PerceivedTwin(oracle_scene(robot, 0), TwinConfig(twins=1, quorum=1, backend="c", chunk=None), arm=arm)
        orc = oracle.run(A)
        oracle.close()
        t = time.perf_counter()
        hold = hold_scores(A, plan.target, obj.mu, ps.target.mass)
        timings["hold"] = time.perf_counter() - t
        rec.update(perceived_mass=ps.target.mass, true_mass=obj.mass, parts=len(ps.target.parts),
                   neighbours=len(ps.obstacles), timings=timings)
        for i, a in enumerate(A):
            r = int(rows[i])
            rec["candidates"].append(dict(
                action=[round(float(v), 6) for v in a], row=r,
                epsilon=float(plan.epsilon[r]) if r >= 0 else None,
                force_closure=bool(plan.force_closure[r]) if r >= 0 else None,
                true=bool(true.success[i]), true_cause=str(true.cause[i]),
                true_rise=None if np.isnan(true.rise[i]) else float(true.rise[i]),
                margin=float(hold.margin[i]), scales=[float(s) for s in hold.scales[i]],
                twin=[bool(h) for h in lift.held[i]], twin_causes=lift.causes()[i],
                twin_rise=[None if np.isnan(v) else round(float(v), 4) for v in lift.rise[i]],
                twin_carried=[None if np.isnan(v) else round(float(v), 4) for v in lift.carried[i]],
                pull=bool(pull[i]), oracle=bool(orc.held[i, 0]), oracle_cause=orc.causes()[i][0]))
    except EdgsError as exc:
        rec["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        robot.close()
        rec["wall_s"] = time.perf_counter() - t0
    return rec


# ----------------------------------------------------------------------------- metrics


def scores(pred: np.ndarray, truth: np.ndarray) -> dict:
    """Precision, recall, agreement (each with its 95% Wilson interval) and counts of a bool predictor."""
    tp, fp = int(np.sum(pred & truth)), int(np.sum(pred & ~truth))
    fn, tn = int(np.sum(~pred & truth)), int(np.sum(~pred & ~truth))
    n = tp + fp + fn + tn
    agree = tp + tn
    return dict(precision=tp / (tp + fp) if tp + fp else float("nan"), precision_ci=wilson(tp, tp + fp),
                recall=tp / (tp + fn) if tp + fn else float("nan"), recall_ci=wilson(tp, tp + fn),
                agreement=agree / n if n else float("nan"), agreement_ci=wilson(agree, n),
                passed=tp + fp, tp=tp, fp=fp, fn=fn, tn=tn, n=n)


def culls(margin: np.ndarray, truth: np.ndarray, twin: np.ndarray) -> dict:
    """The hold margin as a cull before the twin, per threshold: the share of candidates it drops (the
    twin's rollouts saved), of those that hold in the execution it drops, and the twin's scores on what
    it keeps (a candidate culled counts as failed)."""
    out = {}
    for t in MARGIN_THRESHOLDS:
        keep = margin >= t
        out[f"hold margin >= {t}"] = dict(dropped=float(1 - keep.mean()) if len(keep) else float("nan"),
                                          held_dropped=float((~keep & truth).sum() / max(1, truth.sum())),
                                          twin_after=scores(keep & twin, truth))
    return out


def auc(score: np.ndarray, truth: np.ndarray) -> float:
    """Area under the ROC curve of a continuous score (ties count half)."""
    pos, neg = score[truth], score[~truth]
    if not len(pos) or not len(neg):
        return float("nan")
    greater = (pos[:, None] > neg[None, :]).mean()
    ties = (pos[:, None] == neg[None, :]).mean()
    return float(greater + 0.5 * ties)


def summarise(records: list[dict]) -> dict:
    """Every predictor's scores over the executed candidates of ``records``."""
    cands = [c for r in records for c in r.get("candidates", []) if c.get("epsilon") is not None]
    truth = np.array([c["true"] for c in cands], bool)
    eps = np.array([c["epsilon"] for c in cands], float)
    fc = np.array([c["force_closure"] for c in cands], bool)
    margin = np.array([c["margin"] for c in cands], float)
    held = np.array([c["twin"] for c in cands], bool).reshape(len(cands), -1)
    out = dict(candidates=len(cands), scenes=len(records), true_success=float(truth.mean()) if len(cands) else None,
               predictors={}, twin_rules={}, auc={})
    p = out["predictors"]
    p["all (no filter)"] = scores(np.ones(len(cands), bool), truth)
    p["force closure"] = scores(fc, truth)
    for t in EPSILON_THRESHOLDS[1:]:
        p[f"epsilon > {t}"] = scores(eps > t, truth)
    for t in MARGIN_THRESHOLDS:
        p[f"hold margin >= {t}"] = scores(margin >= t, truth)
    p["pull (perceived target)"] = scores(np.array([c["pull"] for c in cands], bool), truth)
    p["oracle twin (true scene, upper bound)"] = scores(np.array([c["oracle"] for c in cands], bool), truth)
    for k in range(1, held.shape[1] + 1):
        for q in range(1, k + 1):
            out["twin_rules"][f"K={k} q={q}"] = scores(held[:, :k].sum(axis=1) >= q, truth)
    best = max(out["twin_rules"].items(), key=lambda kv: (kv[1]["agreement"], -int(kv[0].split()[0][2:])))
    p[f"perceived twin ({best[0]}, best agreement)"] = best[1]
    p["perceived twin (nominal only, K=1)"] = out["twin_rules"]["K=1 q=1"]
    out["auc"] = dict(epsilon=auc(eps, truth), hold_margin=auc(margin, truth),
                      twin_pass_fraction=auc(held.mean(axis=1), truth))
    out["culls"] = culls(margin, truth, held[:, :TWINS].sum(axis=1) >= QUORUM)
    return out


def table(summary: dict) -> str:
    lines = [f"{summary['candidates']} executed candidates in {summary['scenes']} scenes, true success "
             f"{100 * (summary['true_success'] or 0):.1f}%",
             f"{'predictor':48s}{'passed':>8s}{'precision':>11s}{'recall':>8s}{'agreement':>11s}  95% CI"]
    for name, s in summary["predictors"].items():
        lo, hi = s["agreement_ci"]
        lines.append(f"{name:48s}{s['passed']:>8d}{100 * s['precision']:>10.1f}%{100 * s['recall']:>7.1f}%"
                     f"{100 * s['agreement']:>10.1f}%  [{100 * lo:.1f}, {100 * hi:.1f}]")
    for name, c in summary["culls"].items():
        t = c["twin_after"]
        lines.append(f"cull {name}: drops {100 * c['dropped']:.1f}% of the candidates, {100 * c['held_dropped']:.1f}% "
                     f"of those that hold; then the twin: precision {100 * t['precision']:.1f}%, recall "
                     f"{100 * t['recall']:.1f}%, agreement {100 * t['agreement']:.1f}%")
    for k in range(1, 1 + max(int(name.split()[0][2:]) for name in summary["twin_rules"])):
        rules = [(name, r) for name, r in summary["twin_rules"].items() if name.startswith(f"K={k} ")]
        lines.append(f"twins K={k}: " + ", ".join(f"q={name.split('=')[-1]} {100 * r['agreement']:.1f}%"
                                                  for name, r in rules))
    a = summary["auc"]
    lines.append(f"AUC: epsilon {a['epsilon']:.3f}, hold margin {a['hold_margin']:.3f}, twin pass fraction "
                 f"{a['twin_pass_fraction']:.3f}")
    return "\n".join(lines)


def merge(paths: list[str], out: str | None) -> dict:
    """The summary of several runs' scenes (their results JSON, or a run's ``.partial`` journal)."""
    runs, records = [], []
    for path in paths:
        text = Path(path).read_text()
        if path.endswith(".partial"):  # the journal: its header line, then one scene a line
            recs = [json.loads(line) for line in text.splitlines() if line.strip()]
            header = recs.pop(0)["header"] if recs and "header" in recs[0] else {}
            recs = [dict(r, tuning_seed=header["seed"]) if "seed" in header else r for r in recs]
            runs.append(dict(path=Path(path).name, scenes=len(recs), partial=True))
        else:
            run = json.loads(text)
            recs = [dict(r, tuning_seed=run["seed"]) for r in run["scenes"]]
            runs.append(dict(path=Path(path).name, seed=run["seed"], poses=run["poses"], twins=run["twins"],
                             scenes=len(recs)))
        records += recs
    summary = summarise(records)
    print(table(summary))
    result = dict(experiment="twin_agreement", merged=runs, summary=summary, scenes=records)
    if out:
        write_result(out, result)
    return result


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=MIN_TUNING_SEED, help="tuning seed (>= 100)")
    ap.add_argument("--poses", type=int, default=3, help="poses per object (11 objects)")
    ap.add_argument("--twins", type=int, default=8, help="perceived twins K per scene (the first unperturbed)")
    ap.add_argument("--candidates", type=int, default=512,
                    help="planner samples per mode (PlannerConfig.num_candidates; 512 keeps the run short)")
    ap.add_argument("--quick", action="store_true", help="2 objects x 1 pose, 4 twins")
    ap.add_argument("--json", help="write the results here (resumes from PATH.partial)")
    ap.add_argument("--merge", nargs="+", metavar="JSON", help="summarise these runs' scenes together (no run)")
    args = ap.parse_args(argv)
    if args.merge:
        return merge(args.merge, args.json)
    if args.seed < MIN_TUNING_SEED:
        ap.error(f"--seed {args.seed}: settings are chosen on tuning seeds ({MIN_TUNING_SEED} and up), never on "
                 "the protocol's test seeds")
    enable_compilation_cache()
    config = PlannerConfig(num_candidates=args.candidates)
    twins = 4 if args.quick else args.twins
    todo = list(scenes(args.seed, 1 if args.quick else args.poses))
    if args.quick:
        todo = todo[:2]
    header = dict(experiment="twin_agreement", seed=args.seed, poses=args.poses, twins=twins, quick=args.quick,
                  planner_candidates=args.candidates, config=config.to_json())
    run = hashlib.sha256(json.dumps(header, sort_keys=True, default=str).encode()).hexdigest()[:16]
    journal = Journal(args.json, header, {seed: run for *_, seed in todo})  # resumes PATH.partial of this run only
    start = time.perf_counter()
    for i, (key, name, scene, seed) in enumerate(todo, 1):
        if journal.done(key, seed):
            continue
        rec = journal.add(run_scene(key, name, scene, seed, twins, config))
        n_ok = sum(c["true"] for c in rec["candidates"])
        print(f"  [{i:2d}/{len(todo)}] {key:22s} {len(rec['candidates']):2d} candidates, {n_ok:2d} held "
              f"({rec['wall_s']:.0f} s, {(time.perf_counter() - start) / 60:.1f} min){' ' + rec['error'] if 'error' in rec else ''}",
              file=sys.stderr, flush=True)
    records = journal.records
    summary = summarise(records)
    print(table(summary))
    result = dict(experiment="twin_agreement", seed=args.seed, poses=args.poses, twins=twins, quick=args.quick,
                  planner_candidates=args.candidates,
                  summary=summary, scenes=records)
    journal.finish(args.json, result)
    return result


if __name__ == "__main__":
    main()
