"""Application scenarios (paper Table 5) in simulation: fruits, household items, vegetables, clutter.

Each trial is a settled table scene of several objects of one category
(fruits, household items, vegetables: 3-5 distinct objects of the object
set's category) or of every category mixed ("cluttered": 5-7 objects). One
object is asked for by a text request in the words a person would use: the
target's shortest distinguishing description from the scene's ground truth
("give me the red apple", "hand me the sponge"). The whole front half runs
as in the system: RERE on the rendered frame with the class-agnostic
segmenter (no ground-truth mask), then ``plan_grasp`` on RERE's mask with
RERE's friction, and execution on the simulated UR5 + Inspire hand (lift
10 cm, hold 2 s). A request RERE resolves to another object, or answers
with a question, fails with cause "grounding". Success per category and
overall (the paper's three categories, and all four), the paper's figures
beside ours.

    python -m experiments.application [--seed N] [--quick] [--json PATH] [--trials K]
"""

from __future__ import annotations

import time

import numpy as np

from experiments import _trials as T

from edgs_jax import objects  # noqa: E402
from edgs_jax.rere import enrich  # noqa: E402
from edgs_jax.rere import describe as ds  # noqa: E402
from edgs_jax.rere import lexicon as lx  # noqa: E402
from edgs_jax.scene import sample_cluttered_scene  # noqa: E402
from experiments.rere_grounding import ground_truth_segments  # noqa: E402

PAPER = {"fruit": 98.3, "household": 94.2, "vegetable": 95.8}  # paper Table 5, 120 real attempts each
PAPER_OVERALL = 96.1
CATEGORIES = ("fruit", "household", "vegetable", "cluttered")
CATEGORY_SIZE = (3, 6)  # objects per category scene: [lo, hi)
CLUTTER_SIZE = (5, 8)
MIN_TARGET_SHARE = 0.5  # share of RERE's mask that must lie on the target for the grounding to count
PREFIXES = ("give me ", "please pass me ", "can you pick up ", "hand me ", "grab ")


def category_names(category: str) -> list[str]:
    """The object names a scene of ``category`` draws from (all names for "cluttered")."""
    names = objects.names()
    if category == "cluttered":
        return list(names)
    return [n for n in names if objects.get(n).category == category]


def make_scene(category: str, rng: np.random.Generator) -> T.Scene:
    lo, hi = CLUTTER_SIZE if category == "cluttered" else CATEGORY_SIZE
    names = category_names(category)
    for n in range(int(rng.integers(lo, hi)), 1, -1):
        try:
            return sample_cluttered_scene(rng, min(n, len(names)), names=names)
        except T.EdgsError:
            continue
    raise T.EdgsError(f"could not place 2 {category} objects on the table")


def request_for(scene: T.Scene, obs, target: int, entries: dict, rng) -> str | None:
    """The target's shortest distinguishing description (ground truth), or None when it is not visible."""
    gt, ids = ground_truth_segments(scene, obs)
    if target + 1 not in ids:
        return None
    j = ids.index(target + 1)
    return PREFIXES[rng.integers(len(PREFIXES))] + ds.describe(gt[j], gt[:j] + gt[j + 1:], entries)


def rere_mask_fn(scene: T.Scene, target: int, entries: dict, rng):
    """observation -> (RERE's mask or None, record extras): the request, T_final, whether it hit the target."""

    def fn(obs):
        text = request_for(scene, obs, target, entries, rng)
        if text is None:
            return None, {"request": None, "grounding": "target not visible"}
        result = enrich(text, obs)
        extra = {"request": text, "t_final": result.enriched, "question": result.question}
        if result.mask is None:
            extra["grounding"] = "question"
            return None, extra
        on_target = float(np.mean(obs.segmentation[result.mask] == target + 1))
        extra["mask_on_target"] = on_target
        if on_target < MIN_TARGET_SHARE:
            extra["grounding"] = "wrong object"
            return None, extra
        extra["grounding"] = "ok"
        return result.mask, extra

    return fn


def trials(seed: int, per_category: int):
    for c, category in enumerate(CATEGORIES):
        for k in range(per_category):
            yield f"{category}/{k}", category, np.random.default_rng([seed, c, k])


def summarise(records) -> dict:
    rows = {}
    for category in CATEGORIES:
        mine = [r for r in records if r.key.startswith(category + "/")]
        rows[category] = {"attempts": len(mine), "successes": int(sum(r.success for r in mine)),
                          "success_rate": T.rate(mine), "failure_causes": T.causes(mine)}
    paper3 = [r for r in records if r.key.split("/")[0] in PAPER]
    return {"categories": rows, "overall_paper_categories": T.rate(paper3), "overall": T.rate(records)}


def print_table(summary: dict, seed: int) -> None:
    print(f"\nApplication scenarios (seed {seed})")
    print(f"{'category':12s} {'attempts':>9s} {'ours (sim)':>11s} {'EDGS (paper)':>13s}   failure causes")
    for category, row in summary["categories"].items():
        paper = f"{PAPER[category]:.1f}%" if category in PAPER else "-"
        print(f"{category:12s} {row['attempts']:9d} {100 * row['success_rate']:10.1f}% {paper:>13s}   "
              f"{row['failure_causes']}")
    print(f"{'overall (3)':12s} {'':9s} {100 * summary['overall_paper_categories']:10.1f}% {PAPER_OVERALL:12.1f}%")
    print(f"{'overall (4)':12s} {'':9s} {100 * summary['overall']:10.1f}%")


def main(argv=None) -> dict:
    parser = T.parser(__doc__, "2 trials per category, 512 candidates")
    parser.add_argument("--trials", type=int, default=10, help="trials per category")
    args = parser.parse_args(argv)
    T.setup()
    per_category = 2 if args.quick else args.trials
    config = T.planner_config(args)
    entries = {e.name: e for e in lx.default_entries()}
    journal = T.Journal(args.json)
    start, total = time.perf_counter(), per_category * len(CATEGORIES)
    for key, category, rng in trials(args.seed, per_category):
        if journal.done(key):
            continue
        try:
            scene = make_scene(category, rng)
        except T.EdgsError as exc:
            record = T.Attempt(key=key, target="", success=False, cause="scene", seed=args.seed,
                               extra={"error": str(exc)})
        else:
            target = int(rng.integers(len(scene.objects)))
            record = T.attempt(scene, target, key, int(rng.integers(1 << 30)), config,
                               mask_fn=rere_mask_fn(scene, target, entries, rng), verify=args.verify)
            record.extra["objects"] = len(scene.objects)
        journal.add(record)
        T.progress(len(journal.records), total, record, start)
    summary = summarise(journal.records)
    print_table(summary, args.seed)
    result = {"experiment": "application", **T.settings(args),
              "success_rate": summary["overall"], **summary, "paper": {**PAPER, "overall": PAPER_OVERALL},
              "trials": [r.__dict__ for r in journal.records]}
    journal.finish(args.json, result)
    return result


if __name__ == "__main__":
    main()
