"""The experiments' resume paths, each with a test that fails when its check is removed.

An experiment stopped mid-run (the process killed) resumes from ``--json PATH.partial``: single object and the
application scenarios skip the attempts already recorded; object by object runs a half-finished scene again
from its start (a scene is the unit of resumption: its later attempts depend on what the earlier ones left)
and reuses a finished one. The attempts here are scripted (no planning: the bookkeeping under test reads only
the records and the object poses the world holds afterwards); the process being stopped is a
``KeyboardInterrupt`` raised inside an attempt. The journal's own checks (another run, a torn or damaged last
line, no header) are in ``test_journal.py`` and here.
"""

import json

import numpy as np
import pytest

from edgs_jax.errors import InputError
from experiments import _trials as T
from experiments import object_by_object as O
from experiments import single_object as S
from experiments._journal import Journal

SEED = 4
NAMES = ("mug", "tape", "pitcher")


class _World:
    """The robot an attempt hands back, as the experiments read it: every object where it stood (a scripted
    attempt moves nothing), and ``close``."""

    def __init__(self, scene, worlds: list):
        self._poses = np.array([[*p.pos, *p.quat] for p in scene.objects], float)
        self.closed = False
        worlds.append(self)

    def object_poses(self) -> np.ndarray:
        return self._poses.copy()

    def close(self) -> None:
        self.closed = True


class _Calls(list):
    """The keys a scripted run attempted, in order, and the worlds it handed back (``worlds``)."""

    def __init__(self):
        super().__init__()
        self.worlds: list[_World] = []


def _scripted(monkeypatch, interrupt_at: int | None = None, failing=()):
    """Replaces ``Run.attempt`` by a scripted one for the test; returns the keys it was called with. The
    ``interrupt_at``-th call raises KeyboardInterrupt (the run is stopped there); a key in ``failing`` fails
    ("slip"), the others succeed; the worlds handed back are in ``calls.worlds``."""
    calls = _Calls()

    def attempt(self, scene, target, key, seed, rng):
        calls.append(key)
        if len(calls) == interrupt_at:
            raise KeyboardInterrupt
        ok = key not in failing
        name = scene.objects[0 if target is None else target].name
        record = T.Attempt(key=key, target=name, success=ok, cause="" if ok else "slip", seed=seed)
        return record, _World(scene, calls.worlds)

    monkeypatch.setattr(T.Run, "attempt", attempt)
    return calls


def _scene() -> T.Scene:
    return T.Scene(objects=tuple(T.ObjectPlacement(n, (0.1 * k, 0.0, 0.05)) for k, n in enumerate(NAMES)))


def _clear_scene(path, tries: int = 2):
    """object by object's ``run_scene`` on scene 0 as its ``main`` runs it (a fresh Run on ``--json path``,
    the scene's own generator); returns (the records it returned, the run)."""
    args = T.parse(T.parser("doc", "quick"), ["--json", str(path), "--seeds", str(SEED)])
    run = T.Run("object_by_object", args, {"scenes": 1, "tries": tries})
    records = O.run_scene(run, 0, _scene(), np.random.default_rng([SEED, 0]), tries, SEED, total=10)
    return records, run


def test_a_half_finished_scene_runs_again_from_its_start_and_counts_once(tmp_path, monkeypatch):
    out = tmp_path / "obo.json"
    calls = _scripted(monkeypatch, interrupt_at=3, failing={"scene0/tape/1"})
    with pytest.raises(KeyboardInterrupt):
        _clear_scene(out)
    first = list(calls)
    partial = [json.loads(line) for line in (tmp_path / "obo.json.partial").read_text().splitlines()[1:]]
    assert len(partial) == 2 and not partial[-1]["extra"]["scene_done"]  # stopped half-way through the scene

    calls = _scripted(monkeypatch, failing={"scene0/tape/1"})
    records, run = _clear_scene(out)
    assert calls[: len(first)] == first  # the scene ran again from its start, in the same order
    keys = [r.key for r in run.records(SEED)]
    assert keys == [r.key for r in records] == calls  # what the run counts is this scene's one pass
    assert len(keys) == len(set(keys))  # no attempt counted twice
    assert sum(r.success for r in run.records()) == len(NAMES)  # every object carried away once
    assert run.records(SEED)[-1].extra["scene_done"]
    assert calls.worlds and all(w.closed for w in calls.worlds)  # every world handed back was closed


def test_a_finished_scene_is_reused_without_an_attempt(tmp_path, monkeypatch):
    out = tmp_path / "obo.json"
    calls = _scripted(monkeypatch)
    done, _ = _clear_scene(out)
    assert len(calls) == len(NAMES)
    calls.clear()
    again, run = _clear_scene(out)
    assert calls == []  # nothing attempted again
    assert [r.key for r in again] == [r.key for r in done] == [r.key for r in run.records()]


def test_single_object_resumes_the_attempts_not_yet_recorded(tmp_path, monkeypatch):
    out = tmp_path / "single.json"
    argv = ["--quick", "--names", "mug", "tape", "--json", str(out)]
    calls = _scripted(monkeypatch, interrupt_at=2)
    with pytest.raises(KeyboardInterrupt):
        S.main(argv)
    first = list(calls)
    calls = _scripted(monkeypatch)
    result = S.main(argv)
    assert calls == first[1:]  # only the attempt that had not finished
    keys = [t["key"] for t in result["trials"]]
    assert sorted(keys) == sorted(first) and result["attempts"] == 2
    assert json.loads(out.read_text())["attempts"] == 2 and not (tmp_path / "single.json.partial").exists()
    assert calls.worlds and all(w.closed for w in calls.worlds)


def test_the_application_scenarios_resume_the_trials_not_yet_recorded(tmp_path, monkeypatch):
    from experiments import application as A

    out = tmp_path / "app.json"
    argv = ["--quick", "--json", str(out)]
    calls = _scripted(monkeypatch, interrupt_at=3)
    with pytest.raises(KeyboardInterrupt):
        A.main(argv)
    first = list(calls)
    calls = _scripted(monkeypatch)
    result = A.main(argv)
    assert calls[0] == first[-1] and not set(calls) & set(first[:-1])  # on from the unfinished trial
    keys = [t["key"] for t in result["trials"]]
    assert len(keys) == len(set(keys)) == 2 * len(A.CATEGORIES)
    assert calls.worlds and all(w.closed for w in calls.worlds)


def test_a_damaged_line_is_refused_and_a_garbled_last_line_dropped(tmp_path, capsys):
    """A last line that made its newline but not its content (a filesystem that kept the length and lost
    the data) is dropped like a torn one; a damaged line before it is refused (the file is not the run's)."""
    out = tmp_path / "r.json"
    header = {"experiment": "x", "config": {}}
    j = Journal(str(out), header, {SEED: "run4"})
    for i in range(3):
        j.add({"key": f"mug/{i}", "seed": SEED, "success": True})
    partial = tmp_path / "r.json.partial"
    lines = partial.read_text().splitlines(keepends=True)
    partial.write_text("".join(lines[:-1]) + "\0" * (len(lines[-1]) - 1) + "\n")
    assert [r["key"] for r in Journal(str(out), header, {SEED: "run4"}).records] == ["mug/0", "mug/1"]
    assert "not JSON" in capsys.readouterr().err
    assert partial.read_text() == "".join(lines[:-1])  # rewritten without it
    partial.write_text(lines[0] + '{"key": "mug/0", "se\n' + "".join(lines[2:]))
    with pytest.raises(InputError, match="line 2 is not JSON"):
        Journal(str(out), header, {SEED: "run4"})
    partial.write_text("".join(lines[1:]))
    with pytest.raises(InputError, match="no run header"):
        Journal(str(out), header, {SEED: "run4"})


def _agreement_scene(calls, interrupt_at=None):
    """A scripted ``twin_agreement.run_scene``: one executed candidate a scene, held in 3 of 4 twins."""

    def run_scene(key, name, scene, seed, twins, config):
        calls.append(key)
        if len(calls) == interrupt_at:
            raise KeyboardInterrupt
        cand = dict(epsilon=0.05, force_closure=True, true=True, margin=2.0, twin=[True, True, True, False],
                    pull=False, oracle=True)
        return dict(key=key, object=name, seed=seed, candidates=[cand], wall_s=0.0)

    return run_scene


def test_twin_agreement_resumes_its_scenes_and_refuses_another_runs_journal(tmp_path, monkeypatch):
    from experiments import twin_agreement as G

    out = tmp_path / "agree.json"
    argv = ["--quick", "--json", str(out)]
    calls = []
    monkeypatch.setattr(G, "run_scene", _agreement_scene(calls, interrupt_at=2))
    with pytest.raises(KeyboardInterrupt):
        G.main(argv)
    first = list(calls)
    with pytest.raises(InputError, match="planner_candidates"):  # another run's journal is not resumed
        G.main(argv + ["--candidates", "256"])
    calls = []
    monkeypatch.setattr(G, "run_scene", _agreement_scene(calls))
    result = G.main(argv)
    assert calls == first[1:]  # only the scene that had not finished
    assert sorted(r["key"] for r in result["scenes"]) == sorted(first) and result["summary"]["candidates"] == 2
    assert json.loads(out.read_text())["summary"]["candidates"] == 2 and not (tmp_path / "agree.json.partial").exists()
