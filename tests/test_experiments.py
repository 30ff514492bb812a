"""The grasping experiments' machinery: failure tables, category scenes, planner settings from the options."""

import json

import numpy as np

from edgs_jax.planner import PlannerConfig
from experiments import _trials as T
from experiments import application as A
from experiments import object_by_object as O


def _record(key, success, cause="", seed=4):
    return T.Attempt(key=key, target=key.split("/")[0], success=success, cause=cause, seed=seed)


def test_causes_and_application_summary():
    records = [_record("fruit/0", True), _record("fruit/1", False, "slip"), _record("household/0", False, "grounding"),
               _record("cluttered/0", False, "")]
    assert T.causes(records) == {"grounding": 1, "slip": 1, "other": 1}
    s = A.summarise(records)
    assert s["categories"]["fruit"]["success_rate"] == 0.5 and s["categories"]["fruit"]["attempts"] == 2
    assert s["overall_paper_categories"]["successes"] == 1 and s["overall_paper_categories"]["attempts"] == 3
    assert s["overall"]["success_rate"] == 0.25
    assert s["categories"]["vegetable"]["success_rate"] is None  # no attempts: null, not NaN (strict JSON)
    per = T.per_object(records)
    assert per["fruit"]["failure_causes"] == {"slip": 1} and per["fruit"]["ci95"][0] < 0.5 < per["fruit"]["ci95"][1]


def test_category_scenes_hold_their_category_seen_or_unseen():
    for category in ("fruit", "household", "vegetable"):
        names = set(A.category_names(category))
        scene = A.make_scene(category, np.random.default_rng(3), "seen", 4)
        assert 2 <= len(scene.objects) < A.CATEGORY_SIZE[1]
        assert {p.name for p in scene.objects} <= names
    new = A.category_names("fruit", "unseen", 4)
    assert new and not set(new) & set(A.category_names("fruit")) and all(n.endswith("_v4") for n in new)


def test_object_by_object_removes_what_was_carried():
    class Robot:
        def object_poses(self):
            return np.array([[0.0, 0.0, 0.30, 1, 0, 0, 0], [0.1, 0.0, 0.05, 1, 0, 0, 0], [0.2, 0.0, -0.5, 1, 0, 0, 0]])

    scene = T.Scene(objects=tuple(T.ObjectPlacement(n, (0.0, 0.0, 0.05)) for n in ("mug", "tape", "pitcher")))
    wrong = _record("scene0/tape/1", False, "wrong object")
    assert O._carried(Robot(), scene, wrong) == {0}  # the mug rose 25 cm: it went with the hand
    left = O._remaining(Robot(), scene, {0})
    assert [p.name for p in left.objects] == ["tape"]  # the pitcher fell off the table


def test_planner_settings_come_from_the_options(tmp_path):
    """The experiments' options reach the planner and the results file."""
    args = T.parse(T.parser("doc", "quick"), ["--quick", "--verify", "path", "--verify-modes", "4", "--refine-steps",
                                             "5", "--table-guard", "--seed", "102", "--crowd-radius", "0",
                                             "--verify-world", "oracle"])
    config = T.planner_config(args)
    assert (config.num_candidates, config.verify_modes, config.refine_steps, config.table_guard,
            config.crowd_radius) == (512, 4, 5, True, 0.0)
    assert args.seeds == [102]
    run = T.Run("single_object", args, {"poses": 1})
    assert run.protocol.verifier_world == "oracle" and run.protocol.label.startswith("upper bound")
    assert PlannerConfig.from_json(json.loads(json.dumps(run.config.to_json()))) == config
    default = T.planner_config(T.parse(T.parser("doc", "quick"), []))
    assert default == PlannerConfig() and T.parse(T.parser("doc", "quick"), []).seeds == list(T.REPORT_SEEDS)
    assert not T.planner_config(T.parse(T.parser("doc", "quick"), ["--no-table-guard"])).table_guard


def test_the_protocol_report_reads_the_figures_from_the_results(tmp_path):
    """The README's tables come from the results JSON: a run's rate, interval, seeds and causes; a run that is
    not there says so."""
    from experiments import protocol_report as R
    from experiments._stats import pooled

    rows = {4: [True, False, True], 5: [True, True, False], 6: [False, False, True]}
    doc = {**pooled(rows), "failure_causes": {"slip": 3, "ik": 1}, "poses": 1, "per_object": {}}
    (tmp_path / "protocol_single_object.json").write_text(json.dumps(doc))
    head = "\n".join(R.headline(tmp_path))
    assert "**55.6%** [26.7, 81.1] | 5 of 9 | 4: 66.7%, 5: 66.7%, 6: 33.3% | slip 3, ik 1 | 96.6%" in head
    assert "| object by object (4 scenes of 5-8 objects a seed) | not run |" in head
    assert "ideal sensor (`--ideal-sensor`) | not run" in "\n".join(R.ablations(tmp_path))


def test_twin_agreement_scores_each_predictor_and_the_margin_cull():
    """Precision, recall and agreement of a predictor over executed candidates, with the intervals of
    ``_stats.wilson``; the hold margin as a cull: the share it drops, of those that hold, and the twin after it."""
    from experiments import twin_agreement as G
    from experiments._stats import wilson

    truth = [True, True, True, False, False]
    twin = [[True, True, False, False], [True, True, True, False], [False, False, False, False],
            [True, True, False, False], [False, False, False, False]]
    margin = [3.0, 0.1, 2.0, 2.0, 0.1]
    cands = [dict(epsilon=0.01, force_closure=True, true=t, margin=m, twin=w, pull=False, oracle=t)
             for t, m, w in zip(truth, margin, twin)]
    s = G.summarise([dict(key="a/0", candidates=cands[:3]), dict(key="b/0", candidates=cands[3:])])
    assert s["candidates"] == 5 and s["true_success"] == 0.6
    rule = s["twin_rules"]["K=4 q=2"]  # passes rows 0, 1, 3: two hold, one does not
    assert (rule["tp"], rule["fp"], rule["fn"], rule["tn"]) == (2, 1, 1, 1)
    assert rule["precision_ci"] == wilson(2, 3) and rule["agreement_ci"] == wilson(3, 5)
    cull = s["culls"]["hold margin >= 1.0"]  # drops rows 1 and 4; row 1 holds
    assert cull["dropped"] == 0.4 and cull["held_dropped"] == 1 / 3
    assert s["predictors"]["oracle twin (true scene, upper bound)"]["agreement"] == 1.0


def test_compare_demo_ignores_the_timings_and_finds_a_changed_bit():
    from experiments.compare_demo import differing, untimed

    doc = {"timings": {"plan": 1.0}, "plan": {"action": [0.1, 0.2], "timings": {"total": 1.0}},
           "execution": {"success": False, "wall_seconds": 3.0}, "outputs": {"json": "a.json"}, "status": "x"}
    again = json.loads(json.dumps(doc))
    again["timings"]["plan"], again["plan"]["timings"]["total"], again["execution"]["wall_seconds"] = 2.0, 2.0, 4.0
    again["outputs"]["json"] = "b.json"
    assert differing(untimed(doc), untimed(again)) == []
    again["plan"]["action"][1] = float(np.nextafter(0.2, 1.0))
    again["execution"]["success"] = True
    assert differing(untimed(doc), untimed(again)) == ["execution.success", "plan.action"]
