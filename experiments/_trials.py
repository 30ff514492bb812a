"""Shared machinery of the grasping experiments: one attempt under the evaluation protocol, records, tables.

An attempt is the whole system on a simulated UR5 + Inspire hand, as the
robot would run it (``experiments._protocol``): the world (``SimRobot``)
renders its camera through the depth-camera model; the system gets that frame
without its ground truth (``pipeline.sensed``), the request in a person's words
(written from the ground truth by ``experiments._requests``), RERE's mask and
friction, and the ``Robot`` interface; the plan runs through it and the world
judges (``sim.world.judged_execution``: grasp, lift, transfer >= 30 cm, hold;
no touch of a neighbour while approaching or closing; nothing knocked off the
table). Idealisations (``--oracle-mask``, ``--oracle-friction``,
``--ideal-sensor``, ``--verify-world oracle``) are labelled in every record.

Failure causes: "grounding" (a clarification question), "wrong object" (RERE's
mask lies on another object, or another object was carried), "no candidate",
"ik" (unreachable), "safety" (the drivers refused a motion), the execution's
"collision", "knocked off", "missed", "slip", "driver".

Seeds: ``--seeds`` (default ``REPORT_SEEDS``), test seeds 0-9 or tuning seeds
100-199 (``experiments._stats``). Records go to ``--json PATH`` + ``.partial``
as they finish; a resume refuses a file of another protocol or configuration.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, dataclass, field

import jax.numpy as jnp
import numpy as np

from edgs_jax import enable_compilation_cache, objects, setup_environment
from edgs_jax.demo import upright  # noqa: F401  (an object standing upright at (x, y), yaw)
from edgs_jax.errors import EdgsError, InputError
from edgs_jax.objects import unseen
from edgs_jax.pipeline import VERIFY_HELP, VERIFY_PROTOCOLS, run_request
from edgs_jax.planner import PlannerConfig, options, plan_grasp  # noqa: F401
from edgs_jax.sim import ObjectPlacement, Scene, settle_scene  # noqa: F401
from edgs_jax.sim.execute import make_sim_robot
from edgs_jax.sim.sensor import D435
from edgs_kernels.rotations import rotvec_to_mat
from experiments import _protocol, _requests, _stats
from experiments._journal import Journal

REPORT_SEEDS = (4, 5, 6)  # test seeds drawn after the settings were fixed (seeds 0-3 were looked at by earlier tuning)
CAUSES = ("grounding", "wrong object", "no candidate", "ik", "safety", "collision", "knocked off", "missed", "slip",
          "driver")
_STATUS_CAUSES = {"no_grasp": "no candidate", "unreachable": "ik", "clarification": "grounding"}
MIN_TARGET_SHARE = 0.5  # share of the planned mask that must lie on the target for the grounding to count
# The perceived twin's K and q: chosen on tuning seeds (experiments/twin_agreement.py, never on test seeds), with
# the twin's carry (lift, transfer, hold) and the executed truth carried too: on seeds 101 and 102 (130 executed
# candidates when chosen) q = 2 agreed best for every K >= 4; K = 4 q = 2 (86.9%) is the cheapest within 2 points of
# the best (88.5%, K = 5-8); experiments/README.md has the figures.
TWINS, QUORUM = 4, 2


@dataclass
class Attempt:
    """One grasp attempt (JSON-ready)."""

    key: str
    target: str
    success: bool
    cause: str
    seed: int
    epsilon: float | None = None
    lift_height: float | None = None
    carry: float | None = None
    plan_seconds: float | None = None
    wall_seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_json(cls, d: dict) -> Attempt:
        return cls(**{k: v for k, v in d.items() if k != "run"})


class Run:
    """One experiment's run: its options, protocol per seed, planner configuration and journal."""

    def __init__(self, experiment: str, args: argparse.Namespace, settings: dict):
        self.experiment, self.args = experiment, args
        self.seeds = tuple(args.seeds)
        roles = {_stats.seed_role(s) for s in self.seeds}
        if len(roles) > 1:
            raise InputError(f"--seeds mixes test and tuning seeds ({list(self.seeds)}): a run is one or the other")
        self.protocols = {s: _protocol.from_args(args, s) for s in self.seeds}
        self.protocol = self.protocols[self.seeds[0]]
        self.config = planner_config(args)
        self.settings = {"quick": args.quick, "verify": args.verify, **settings}
        self.twin = None
        if self.protocol.verifier_world == "perceived":  # the perceived twin's settings decide the records too
            self.twin = twin_config(args)
            self.settings["twin"] = {"twins": self.twin.twins, "quorum": self.twin.quorum,
                                     "protocol": self.twin.protocol, "seed": self.twin.seed,
                                     "chunk": self.twin.chunk, "lost_time": self.twin.lost_time,
                                     "transfer": self.twin.lift.transfer}
        header = {"experiment": experiment, "protocol": self.protocol.to_json(), "config": self.config.to_json(),
                  "settings": self.settings, "seeds": list(self.seeds)}
        keys = {s: _protocol.run_key(experiment, self.protocols[s], self.config.to_json(), self.settings, s)
                for s in self.seeds}
        self.journal = Journal(args.json, header, keys)
        self.start = time.perf_counter()

    def records(self, seed: int | None = None) -> list[Attempt]:
        rows = self.journal.records if seed is None else self.journal.of_seed(seed)
        return [Attempt.from_json(r) for r in rows]

    def done(self, key: str, seed: int) -> bool:
        return self.journal.done(key, seed)

    def add(self, record: Attempt, total: int) -> None:
        self.journal.add(asdict(record))
        progress(len(self.journal.records), total, record, self.start)

    def catalog(self):
        """The scenes' object catalogue: training and unseen names alike."""
        return unseen.catalog

    def attempt(self, scene: Scene, target: int | None, key: str, seed: int, rng: np.random.Generator):
        """(record, robot): one attempt on ``scene.objects[target]`` (None: one drawn from the objects a request
        can single out in the robot's view), asked for in a person's words written from the ground truth of
        that view (``request``). The robot holds the scene's final state: close it."""
        p, t0 = self.protocols[seed], time.perf_counter()
        robot = make_sim_robot(scene, self.config.max_penetration, catalog=self.catalog(),
                               sensor=None if p.sensor == "ideal" else D435, sensor_seed=seed)
        frame = robot.render()  # the world's frame, its truth with it (the harness judges with it)
        order = [target] if target is not None else [int(k) for k in rng.permutation(len(scene.objects))]
        requests = ((k, self.request(scene, frame.segmentation, k, rng)) for k in order)
        target, request = next(((k, r) for k, r in requests if r is not None), (order[0], None))
        placement = scene.objects[target]
        obj = self.catalog()(placement.name, placement.color)
        record = Attempt(key=key, target=placement.name, success=False, cause="", seed=seed,
                         extra={"unseen": unseen.is_unseen(placement.name), "request": request,
                                "objects": len(scene.objects)})
        try:
            mask = frame.segmentation == target + 1 if p.mask == "oracle" else None
            if mask is None and request is None:
                record.cause, record.extra["grounding"] = "grounding", "target not visible"
                return record, robot
            result = run_request(frame, text=request if mask is None else None, mask=mask, robot=robot,
                                 target=target, mu=obj.mu if p.friction == "oracle" else None, config=self.config,
                                 seed=seed, **verification(p.verifier_world, self.args.verify, self.twin))
            _record_result(record, result, frame, target)
        except EdgsError as exc:
            record.cause, record.extra["error"] = type(exc).__name__, str(exc)
        finally:
            record.wall_seconds = time.perf_counter() - t0
        return record, robot

    def request(self, scene: Scene, segmentation: np.ndarray, target: int, rng: np.random.Generator) -> str | None:
        """The target's shortest request in a person's words from the ground truth (None where it shows too
        little or nothing tells it apart)."""
        objs = [o for o in _requests.true_objects(scene, segmentation, self.catalog()) if o.pixels >= 60]
        mine = [o for o in objs if o.index == target]
        if not mine or mine[0].pixels < _requests.MIN_VISIBLE_PIXELS:
            return None
        req = _requests.answerable(objs, target, rng)
        return None if req is None else req.text

    def result(self, summary: dict) -> dict:
        """The results document: protocol, label, configuration, pooled rate with its interval, per seed,
        per object with failure causes, every trial."""
        rows = self.records()
        pooled = _stats.pooled({s: [r.success for r in rows if r.seed == s] for s in self.seeds})
        return {"experiment": self.experiment, "protocol": self.protocol.to_json(), "label": self.protocol.label,
                "seeds": list(self.seeds), "config": self.config.to_json(), "settings": self.settings,
                "success_rate": pooled["success_rate"], "ci95": pooled["ci95"], "attempts": pooled["attempts"],
                "successes": pooled["successes"], "per_seed": pooled["per_seed"],
                "mean_of_seeds": pooled["mean_of_seeds"], "per_object": per_object(rows),
                "failure_causes": causes(rows), **summary, "trials": [asdict(r) for r in rows]}

    def finish(self, result: dict) -> dict:
        self.journal.finish(self.args.json, result)
        return result


def twin_config(args: argparse.Namespace):
    """The perceived twin's ``TwinConfig`` of parsed options: --twins K, --quorum q, the --verify protocol
    (default lift), MuJoCo C (the CPU backend)."""
    from edgs_jax.verify.perceived_api import TwinConfig

    return TwinConfig(twins=args.twins, quorum=args.quorum, protocol=args.verify or "lift", backend="c")


def verification(world: str, verify, twin) -> dict:
    """``run_request``'s verification arguments for a protocol's verifier world."""
    if world == "oracle":
        return {"verify": verify}
    if world == "perceived":
        return {"verify_world": "perceived", "twin": twin}
    return {"verify": None}


def _record_result(record: Attempt, result, frame, target: int) -> None:
    """Fills the attempt from a ``RequestResult``: grounding, epsilon, planning time, verdict or cause."""
    e = result.enrichment
    if e is not None:
        record.extra.update(t_final=e.enriched, question=e.question, material=e.material)
    record.extra["mu"] = result.mu
    if "verify" in result.timings:
        record.extra["verify_seconds"] = round(result.timings["verify"], 3)
    if result.mask is not None:
        on = float(np.mean(frame.segmentation[np.asarray(result.mask, bool)] == target + 1)) if result.mask.any() else 0.0
        record.extra["mask_on_target"] = round(on, 4)
        record.extra["grounding"] = "ok" if on >= MIN_TARGET_SHARE else "wrong object"
    elif result.status == "clarification":
        record.extra["grounding"] = "question"
    if result.plan is not None:
        plan = result.plan
        record.epsilon, record.plan_seconds = plan.best_epsilon, plan.timings["total"]
        b = int(plan.top3_index[plan.best])
        record.extra.update(  # the chosen grasp, for the failure analysis
            action=[round(float(v), 5) for v in plan.action],
            approach_z=round(float(rotvec_to_mat(jnp.asarray(plan.action[3:6]))[2, 0]), 4),  # palm normal, world z
            fingers=int(plan.contact_active[b].sum()), palm=bool(plan.palm_active[b]),
            opposition=round(float(plan.opposition[b]), 4), force_closure=int(plan.force_closure.sum()),
            chosen_force_closure=bool(plan.force_closure[b]))
        if plan.verified is not None:  # the verified ones rank first: the chosen one passed if among them
            passed = int(plan.verified.sum())
            record.extra.update(verified=int(len(plan.verified)), verify_passed=passed,
                                chosen_verified=bool(plan.best < passed))
        if plan.path_verified is not None:
            pv = plan.path_verified
            record.extra.update(path_checked=int((pv >= 0).sum()), path_passed=int((pv == 1).sum()),
                                chosen_path_verified=bool(pv[plan.best] == 1))
    if result.status in _STATUS_CAUSES:
        record.cause, record.extra["error"] = _STATUS_CAUSES[result.status], result.message
    elif result.execution is None:
        record.cause, record.extra["error"] = "safety", str(result.error)
    else:
        ex = result.execution
        record.success, record.cause, record.lift_height, record.carry = ex.success, ex.cause, ex.lift_height, ex.carry
        if not ex.success and record.extra.get("grounding") == "wrong object":
            record.cause = "wrong object"  # the robot went for what RERE picked
        record.extra["collisions"] = [list(c) for c in ex.collisions][:4]
        record.extra["phases"] = ex.phases
        if ex.detail:
            record.extra["error"] = ex.detail
        if ex.knocked_off:
            record.extra["knocked_off"] = list(ex.knocked_off)


def progress(i: int, n: int, record: Attempt, start: float) -> None:
    status = "ok" if record.success else (record.cause or "fail")
    eta = (time.perf_counter() - start) / max(i, 1) * max(n - i, 0)
    print(f"  [{i:3d}/{n}] s{record.seed} {record.key:34s} {status:12s} ({record.wall_seconds:4.1f} s, "
          f"eta {eta / 60:4.1f} min)", file=sys.stderr, flush=True)


def causes(records) -> dict:
    out = {c: 0 for c in CAUSES}
    for r in records:
        if not r.success:
            out[r.cause or "other"] = out.get(r.cause or "other", 0) + 1
    return {k: v for k, v in out.items() if v}


def per_object(records) -> dict:
    """Object name -> its rate, 95% interval and failure causes."""
    out = {}
    for name in dict.fromkeys(r.target for r in records):
        mine = [r for r in records if r.target == name]
        out[name] = {**_stats.rate(r.success for r in mine).to_json(), "failure_causes": causes(mine)}
    return out


def rate(records) -> _stats.Rate:
    return _stats.rate(r.success for r in records)


def setup() -> None:
    setup_environment()
    enable_compilation_cache()


def parser(doc: str, quick_help: str) -> argparse.ArgumentParser:
    """The grasping experiments' shared options: --seeds, --quick, --json, --verify, the protocol's and the
    planner's (``planner.options``: --config FILE and one option per ``PlannerConfig`` field)."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=list(REPORT_SEEDS),
                   help=f"test seeds (0-9) or tuning seeds (100-199); default {' '.join(map(str, REPORT_SEEDS))}")
    p.add_argument("--seed", type=int, default=None, help="one seed (the same as --seeds N)")
    p.add_argument("--quick", action="store_true", help=quick_help)
    p.add_argument("--json", help="write the results here (resumes from PATH.partial)")
    p.add_argument("--verify", nargs="?", const="pull", default=None, choices=VERIFY_PROTOCOLS, help=VERIFY_HELP)
    _protocol.add_arguments(p)
    g = p.add_argument_group("perceived twin (--verify-world perceived)")
    g.add_argument("--twins", type=int, default=TWINS, help=f"perturbed twins K per request (default {TWINS})")
    g.add_argument("--quorum", type=int, default=QUORUM,
                   help=f"a candidate passes where it holds in at least this many of the K (default {QUORUM})")
    options.add_arguments(p.add_argument_group("planner", "with --verify: verify_modes, verify_feasible and "
                                                          "require_verified (an attempt nothing passed counts "
                                                          "as no candidate) act on the check"))
    return p


def parse(p: argparse.ArgumentParser, argv) -> argparse.Namespace:
    """Parsed options; ``--seed N`` is ``--seeds N``; ``--quick`` runs the first seed only."""
    args = p.parse_args(argv)
    args.seeds = [args.seed] if args.seed is not None else list(args.seeds)
    if args.quick:
        args.seeds = args.seeds[:1]
    return args


def planner_config(args: argparse.Namespace) -> PlannerConfig:
    """The planner settings of an experiment's parsed options (``planner.options.config_of``): 512 candidates
    for --quick, else the defaults; the --config file and the options given over them."""
    return options.config_of(args, **({"num_candidates": 512} if args.quick else {}))


def table(rows: dict, title: str, columns=("success", "attempts", "failure causes")) -> None:
    """Prints ``rows`` (label -> ``per_object``-style dict) with rates, intervals and causes."""
    print(f"\n{title}")
    print(f"{'':22s} {'success [95% CI]':>26s} {'n':>5s}   failure causes")
    for label, row in rows.items():
        if not row["attempts"]:
            print(f"{label:22s} {'-':>26s} {0:5d}")
            continue
        lo, hi = row["ci95"]
        print(f"{label:22s} {100 * row['success_rate']:6.1f}% [{100 * lo:5.1f}, {100 * hi:5.1f}]      "
              f"{row['attempts']:5d}   {row.get('failure_causes', {})}")
