"""Single-object grasping (paper Table 3) in simulation.

Each of the paper's 11 objects, alone on the table in 8 random poses
(position in the workspace, yaw), grasped by the full pipeline from a
rendered RGB-D image with the target's mask: ``plan_grasp`` -> execution on
the simulated UR5 + Inspire hand (approach, close, lift 10 cm, hold 2 s).
Success: the object is lifted and held. The paper's rows (real robot,
other hands) are printed beside ours for reference.

    python -m experiments.single_object [--seed N] [--quick] [--json PATH] [--poses K]
"""

from __future__ import annotations

import time

import numpy as np

from experiments import _trials as T

PAPER_OBJECTS = ("pringles_can", "paper_towel_roll", "tape", "cleanser_bottle", "toy_airplane", "spray_bottle",
                 "mustard_bottle", "spam_can", "wooden_block", "pitcher", "mug")
PAPER_COLUMNS = ("Pringles", "Roll", "Tape", "Cleaner", "Airplane", "Sprayer", "Mustard", "Spam", "Block",
                 "Pitcher", "Cup")
# Paper Table 3 (real robot, 8 poses per object); None = not reported.
PAPER_ROWS = {
    "ISAGrasp": (60, 80, 80, None, None, None, None, None, None, None, None),
    "DexDiffuser": (60, None, None, 100, 20, 80, 100, None, None, None, None),
    "Matak": (100, None, None, None, None, None, 35, 100, 65, 67, None),
    "DextrAH-G": (100, None, None, 100, 60, None, None, 100, None, 80, 80),
    "EDGS (paper)": (100, 100, 100, 100, 62.5, 100, 100, 100, 100, 100, 100),
}
PAPER_MEAN = 96.6
REGION = ((-0.05, 0.15), (-0.15, 0.15))  # (x, y) m of the object's centre


def trials(seed: int, poses: int):
    rng = np.random.default_rng(seed)
    for name in PAPER_OBJECTS:
        for k in range(poses):
            x, y = rng.uniform(*REGION[0]), rng.uniform(*REGION[1])
            yaw = rng.uniform(-np.pi, np.pi)
            yield f"{name}/{k}", name, T.Scene(objects=(T.upright(name, x, y, yaw),)), int(rng.integers(1 << 30))


def _row(values):
    return "".join(f"{'-' if v is None else f'{v:.0f}%':>9s}" for v in values)


def main(argv=None) -> dict:
    parser = T.parser(__doc__, "1 pose per object, 512 candidates")
    parser.add_argument("--poses", type=int, default=8)
    args = parser.parse_args(argv)
    T.setup()
    poses = 1 if args.quick else args.poses
    config = T.planner_config(args)
    journal = T.Journal(args.json)
    todo = list(trials(args.seed, poses))
    start = time.perf_counter()
    for i, (key, _, scene, seed) in enumerate(todo, 1):
        if journal.done(key):
            continue
        record = T.attempt(T.settle_scene(scene), 0, key, seed, config, verify=args.verify)
        journal.add(record)
        T.progress(i, len(todo), record, start)

    records = journal.records
    per_object = {n: T.rate([r for r in records if r.target == n]) for n in PAPER_OBJECTS}
    ours = [100 * per_object[n] for n in PAPER_OBJECTS]
    print(f"\nSingle-object grasping, {poses} poses per object (seed {args.seed}); success %")
    print(f"{'method':14s}" + "".join(f"{c:>9s}" for c in PAPER_COLUMNS) + f"{'mean':>9s}")
    for method, row in PAPER_ROWS.items():
        vals = [v for v in row if v is not None]
        print(f"{method:14s}{_row(row)}{(PAPER_MEAN if method.startswith('EDGS') else np.mean(vals)):8.1f}%")
    mean = float(np.mean(ours))
    print(f"{'ours (sim)':14s}{_row(ours)}{mean:8.1f}%")
    print(f"failure causes: {T.causes(records)}")
    result = {
        "experiment": "single_object", **T.settings(args), "poses": poses,
        "success_rate": T.rate(records), "mean_object_success": mean / 100,
        "per_object": per_object, "failure_causes": T.causes(records),
        "paper": {"columns": PAPER_COLUMNS, "rows": PAPER_ROWS, "edgs_mean": PAPER_MEAN},
        "trials": [r.__dict__ for r in records],
    }
    journal.finish(args.json, result)
    return result


if __name__ == "__main__":
    main()
