"""Object-by-object grasping in clutter (paper Table 4) in simulation.

Cluttered scenes of 5-8 of the paper's objects (random upright placements,
settled by physics). The objects are grasped and removed one at a time, in a
random order, by the full pipeline (rendered RGB-D from the robot's own
scene, the target's mask, ``plan_grasp``, execution on the simulated UR5 +
Inspire hand). A lifted object is taken out of the scene; the others stay
where the attempt left them (pushed, toppled). An object that fails is tried
again later, at most ``--tries`` times; one knocked off the table is gone.
Success = successful grasps / attempts, as in the paper. Its table (real
robot, other hands and scenes) is printed beside ours for reference.

    python -m experiments.object_by_object [--seed N] [--quick] [--json PATH] [--scenes K]
"""

from __future__ import annotations

import time

import numpy as np

from edgs_jax.scene import sample_cluttered_scene
from experiments import _trials as T
from experiments.single_object import PAPER_OBJECTS

PAPER_ROWS = {"HGCNet": 16.4, "GraspTTA": 6.0, "ISAGrasp": 54.8, "DexGraspNet 2.0": 90.7, "EDGS (paper)": 95.5}
OFF_TABLE_Z = -0.05  # m: an object whose centre falls below this left the table


def _clutter(rng: np.random.Generator, n: int) -> T.Scene:
    """A settled scene of up to ``n`` distinct paper objects (fewer if they do not fit)."""
    for k in range(n, 2, -1):
        try:
            return sample_cluttered_scene(rng, k, names=list(PAPER_OBJECTS))
        except T.EdgsError:
            continue
    raise T.EdgsError("could not place 3 paper objects on the table")


def _remaining(robot, scene: T.Scene, keep: list[int]) -> T.Scene:
    """The scene's objects ``keep`` at the poses the robot's simulation left them in."""
    poses = robot.object_poses()
    placements = []
    for k in keep:
        p = scene.objects[k]
        pos, quat = poses[k, :3], poses[k, 3:]
        if pos[2] < OFF_TABLE_Z:
            continue
        placements.append(T.ObjectPlacement(p.name, tuple(map(float, pos)), tuple(map(float, quat)), p.color))
    return T.Scene(objects=tuple(placements))


def run_scene(index: int, scene: T.Scene, rng, config, tries: int, journal, start, total, verify: bool = False):
    """Clears one scene; returns its attempt records (also appended to the journal).

    A scene is the unit of resumption: a finished scene's records are reused,
    a half-finished one is run again from the start.
    """
    prefix = f"scene{index}/"
    mine = [r for r in journal.records if r.key.startswith(prefix)]
    if mine and mine[-1].extra.get("scene_done"):
        return mine
    journal.records = [r for r in journal.records if not r.key.startswith(prefix)]
    tried: dict[str, int] = {}
    records = []
    while scene.objects:
        order = [k for k in rng.permutation(len(scene.objects)) if tried.get(scene.objects[k].name, 0) < tries]
        if not order:
            break
        k = int(order[0])
        name = scene.objects[k].name
        tried[name] = tried.get(name, 0) + 1
        record, robot = T.attempt_with_robot(scene, k, f"{prefix}{name}/{tried[name]}", int(rng.integers(1 << 30)),
                                             config, verify=verify)
        record.extra["objects_left"] = len(scene.objects)
        keep = [j for j in range(len(scene.objects)) if not (j == k and record.success)]
        scene = _remaining(robot, scene, keep)
        robot.close()
        record.extra["scene_done"] = not scene.objects or all(
            tried.get(p.name, 0) >= tries for p in scene.objects)
        journal.add(record)
        records.append(record)
        T.progress(len(journal.records), total, record, start)
    return records


def main(argv=None) -> dict:
    parser = T.parser(__doc__, "2 scenes of 3-4 objects, 512 candidates")
    parser.add_argument("--scenes", type=int, default=10)
    parser.add_argument("--tries", type=int, default=2, help="attempts per object at most")
    args = parser.parse_args(argv)
    T.setup()
    n_scenes = 2 if args.quick else args.scenes
    sizes = np.random.default_rng(args.seed).integers(3, 5, n_scenes) if args.quick else \
        np.random.default_rng(args.seed).integers(5, 9, n_scenes)
    config = T.planner_config(args)
    journal = T.Journal(args.json)
    start = time.perf_counter()
    total = int(np.sum(sizes) * 1.3)
    per_scene = []
    for i, n in enumerate(sizes):
        rng = np.random.default_rng([args.seed, i])  # per scene, so a resumed run draws the same scenes
        scene = _clutter(rng, int(n))
        records = run_scene(i, scene, rng, config, args.tries, journal, start, total, args.verify)
        per_scene.append({"scene": i, "objects": len(scene.objects), "attempts": len(records),
                          "successes": int(sum(r.success for r in records))})

    records = journal.records
    rate = T.rate(records)
    print(f"\nObject-by-object grasping, {n_scenes} cluttered scenes (seed {args.seed})")
    print(f"{'method':18s} {'success':>8s}")
    for method, value in PAPER_ROWS.items():
        print(f"{method:18s} {value:7.1f}%")
    print(f"{'ours (sim)':18s} {100 * rate:7.1f}%   ({sum(r.success for r in records)} of {len(records)} attempts)")
    cleared = sum(s["successes"] == s["objects"] for s in per_scene)
    print(f"scenes cleared: {cleared} of {n_scenes}; failure causes: {T.causes(records)}")
    result = {
        "experiment": "object_by_object", **T.settings(args), "success_rate": rate,
        "attempts": len(records), "successes": int(sum(r.success for r in records)), "scenes": per_scene,
        "failure_causes": T.causes(records), "paper": PAPER_ROWS, "trials": [r.__dict__ for r in records],
    }
    journal.finish(args.json, result)
    return result


if __name__ == "__main__":
    main()
