"""Sweeps: a local sweep's rows, their reproduction, resume after killed workers and drivers, the refusal of
another configuration, and the same on a 2-CPU local Ray cluster.

The reference is one uninterrupted local sweep (module fixture); every interrupted and resumed sweep
of the same configuration must end with exactly its rows (same ids, same actions, same verdicts: the
computation is deterministic), none missing and none twice. A row is checked again by
``verify_candidates`` (MuJoCo C) from its own columns, and a mesh object's contacts against
trimesh's exact distance to the file's mesh.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pyarrow as pa
import pytest
import trimesh

from edgs_jax import __version__, cli, objects, sweep
from edgs_jax.errors import InputError
from edgs_jax.sweep import store
from edgs_jax.sweep.config import SweepConfig

GRASPS, CHUNK = 48, 4  # 12 units per object: enough that a kill lands mid-run
BOX = (0.05, 0.06, 0.08)  # m, the mesh object: a box standing on z = 0 in its file
CONTACT_TOLERANCE = 0.0025  # m, median distance of a contact from the mesh (about half a voxel)
# m, the pull figures of a row checked again here, where JAX runs in float64 (conftest): the workers
# computed the hand's joint angles in float32, and the 2 s pulls carry that 1e-7 rad difference on.
VERDICT_TOLERANCE = 1e-4
WAIT_S = 600  # s, the most a test waits for a run's progress (a loaded 2-core machine)
ray_missing = pytest.mark.skipif(__import__("importlib").util.find_spec("ray") is None,
                                 reason="ray is not installed: pip install -e '.[ray]' (the test extra has it)")


@pytest.fixture(scope="module")
def box_file(tmp_path_factory) -> Path:
    box = trimesh.creation.box(BOX)
    box.apply_translation((0.0, 0.0, BOX[2] / 2))
    path = tmp_path_factory.mktemp("meshes") / "crate.obj"
    box.export(path)
    return path


@pytest.fixture(scope="module")
def inputs(box_file) -> list[str]:
    return ["orange", str(box_file)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory, inputs):
    """(directory, result, table) of the uninterrupted local sweep, 2 workers."""
    out = tmp_path_factory.mktemp("sweeps") / "reference"
    result = sweep.run(inputs, grasps=GRASPS, chunk=CHUNK, out=out, workers=2, mass=0.2)
    return out, result, sweep.load(out)


def _sorted(table: pa.Table) -> dict:
    rows = table.to_pydict()
    order = sorted(range(table.num_rows), key=lambda i: (rows["object"][i], rows["grasp_id"][i]))
    return {k: [v[i] for i in order] for k, v in rows.items()}


def _same_rows(a: pa.Table, b: pa.Table) -> None:
    x, y = _sorted(a), _sorted(b)
    assert list(zip(x["object"], x["grasp_id"])) == list(zip(y["object"], y["grasp_id"]))
    assert np.array_equal(np.asarray(x["action"]), np.asarray(y["action"]))
    assert x["verified"] == y["verified"] and x["force_closure"] == y["force_closure"]


def _complete(table: pa.Table) -> None:
    keys = list(zip(table.column("object").to_pylist(), table.column("grasp_id").to_pylist()))
    assert len(keys) == len(set(keys)) == 2 * GRASPS  # none twice, none missing
    assert {k[1] for k in keys} == set(range(GRASPS))


def test_a_local_sweep_writes_every_grasp_once(reference):
    out, result, table = reference
    _complete(table)
    assert table.schema.equals(store.SCHEMA)
    assert result.units == result.written == 2 * GRASPS // CHUNK and result.skipped == 0
    manifest = store.read_manifest(out)
    assert len(manifest["parts"]) == result.units and manifest["config_hash"] == result.config_hash
    assert manifest["package_version"] == __version__
    rows = table.to_pydict()
    fc, verified = np.asarray(rows["force_closure"]), rows["verified"]
    assert fc.any() and all((v is not None) == f for v, f in zip(verified, fc))  # the force-closure rows, only
    assert not list(Path(out).glob(".*.tmp"))
    # Every part reports its worker's stages; the simulated rows (stepped in MuJoCo) are the verdicts not
    # refused at the penetration check, and they took physics steps.
    causes = rows["verify_cause"]
    assert result.verified == sum(v is not None for v in verified)
    assert result.simulated == sum(c not in (None, "PENETRATION") for c in causes)
    assert len(result.part_stages) == result.written and result.simulated > 0
    assert sum(p["steps"] for p in result.part_stages) >= result.simulated * SweepConfig().protocol.close_steps
    counts = {r["object"]: r for r in sweep.summary(out)}
    for name in ("orange", "crate"):
        mine = np.asarray(rows["object"]) == name
        assert counts[name]["grasps"] == mine.sum() == GRASPS
        assert counts[name]["force_closure"] == int(fc[mine].sum())
        assert counts[name]["passed"] == sum(v is True for v, m in zip(verified, mine) if m)


def test_rows_reproduce_their_verdicts_and_lie_in_the_files_frame(reference, box_file):
    from edgs_jax.verify import verify_candidates

    _, _, table = reference
    rows = table.to_pydict()
    crate = objects.from_mesh(box_file, "crate", mass=0.2, register=False)
    models = {"orange": objects.get("orange"), "crate": crate}
    checked = 0
    for name, model in models.items():
        simulated = [i for i, (o, v) in enumerate(zip(rows["object"], rows["verified"])) if o == name and v is not None]
        for i in simulated[:2]:
            again = verify_candidates(np.asarray(rows["action"][i]), model,
                                      (rows["object_pos"][i], rows["object_quat"][i]), backend="c", nthread=1,
                                      stop=SweepConfig().verify_stop)
            assert bool(again.success[0]) == rows["verified"][i]
            assert np.allclose(again.translation[0], rows["pull_translation"][i], atol=VERDICT_TOLERANCE,
                               equal_nan=True)
            checked += 1
    assert checked >= 2
    # The crate's rows are in its file's frame: the object frame (centre of mass) at the box's centre.
    mine = [i for i, o in enumerate(rows["object"]) if o == "crate"]
    assert np.allclose(np.asarray(rows["object_pos"])[mine], (0.0, 0.0, BOX[2] / 2), atol=1e-6)
    contacts = np.asarray(rows["contact_pos"])[mine][np.asarray(rows["contact_active"])[mine]]
    assert len(contacts)
    distance = np.abs(trimesh.proximity.signed_distance(trimesh.load(box_file, force="mesh"), contacts))
    assert np.median(distance) < CONTACT_TOLERANCE


def test_an_objects_field_is_computed_once_and_read_back_whole(tmp_path, monkeypatch):
    from edgs_jax.objects import sdf_field
    from edgs_jax.sweep import work

    monkeypatch.setattr(work, "fields_dir", lambda: tmp_path)
    orange = objects.get("orange")
    reference = sdf_field(orange, shape=12)
    work._field(orange, 12)
    (stored,) = tmp_path.glob("orange-*.npz")

    def _not_again(*args, **kwargs):
        raise AssertionError("the stored field was computed again")

    monkeypatch.setattr(objects, "sdf_field", _not_again)
    again = work._field(orange, 12)
    for name in ("origin", "voxel", "values"):
        np.testing.assert_array_equal(np.asarray(getattr(again, name)), np.asarray(getattr(reference, name)))
    monkeypatch.undo()
    monkeypatch.setattr(work, "fields_dir", lambda: tmp_path)
    stored.write_bytes(stored.read_bytes()[:64])  # a damaged file: computed again and written whole
    np.testing.assert_array_equal(np.asarray(work._field(orange, 12).values), np.asarray(reference.values))
    with np.load(stored) as data:
        np.testing.assert_array_equal(data["values"], np.asarray(reference.values))


def test_the_same_call_again_continues_and_another_configuration_is_refused(reference, inputs, tmp_path):
    out, first, table = reference
    again = sweep.run(inputs, grasps=GRASPS, chunk=CHUNK, out=out, workers=2, mass=0.2)
    assert again.skipped == again.units and again.written == 0 and again.config_hash == first.config_hash
    _same_rows(sweep.load(out), table)
    with pytest.raises(InputError, match=r"another configuration.*settings\.grasps: 48 there, 64 here"):
        sweep.run(inputs, grasps=64, chunk=CHUNK, out=out, mass=0.2)
    with pytest.raises(InputError, match=r"objects: \['orange', 'crate'\] there, \['orange'\] here"):
        sweep.run(["orange"], grasps=GRASPS, chunk=CHUNK, out=out)
    with pytest.raises(InputError, match=r"objects\[crate\]\.mass: 0\.2 there, 0\.3 here"):
        sweep.run(inputs, grasps=GRASPS, chunk=CHUNK, out=out, mass=0.3)
    with store.locked(out), pytest.raises(InputError, match="another sweep is writing"):
        sweep.run(inputs, grasps=GRASPS, chunk=CHUNK, out=out, mass=0.2)
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / store.part_name("orange", 0)).write_bytes(b"")
    with pytest.raises(InputError, match="sweep parts but no manifest.json"):
        sweep.run(["orange"], grasps=8, chunk=4, out=stray)


def test_edgs_sweep_summary_and_its_errors(reference, capsys):
    out, _, _ = reference
    assert cli.main(["sweep", "--summary", str(out)]) == 0
    text = capsys.readouterr().out
    assert "orange" in text and "crate" in text and f"{GRASPS}/{GRASPS}" in text
    assert cli.main(["sweep", "orange", "--grasps", "64", "--chunk", str(CHUNK), "--out", str(out)]) == 2
    assert "another configuration" in capsys.readouterr().err
    assert cli.main(["sweep", "no_such_object", "--out", str(out)]) == 2
    assert "neither a built-in object" in capsys.readouterr().err


# ----------------------------------------------------------------------------- killed runs


def _env() -> dict:
    env = dict(os.environ)
    env["EDGS_JAX_CACHE"] = jax.config.jax_compilation_cache_dir  # the test's compilation cache
    return env


def _driver(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "edgs_jax", "sweep", *args, "--no-progress", "--quiet"],
                            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)


def _parts(out: Path) -> int:
    return len(store.part_files(out)) if out.is_dir() else 0


def _wait_parts(out: Path, more_than: int, proc: subprocess.Popen) -> int:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        n = _parts(out)
        if n > more_than:
            return n
        if proc.poll() is not None:
            with proc.stderr:
                pytest.fail(f"the driver ended early ({proc.returncode}): {proc.stderr.read().decode()[-2000:]}")
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    proc.stderr.close()
    pytest.fail(f"no part after {WAIT_S} s")


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _kill_worker_then_driver(out: Path, proc: subprocess.Popen, workers) -> tuple[int, list[int]]:
    """Kills one worker once a part is written, the driver once another is: (parts then, the workers seen)."""
    _wait_parts(out, 0, proc)
    pids = workers(proc.pid)
    assert pids, "no worker process found"
    os.kill(pids[0], signal.SIGKILL)
    seen = _wait_parts(out, _parts(out), proc)
    pids = workers(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    return seen, pids


def test_a_killed_worker_and_a_killed_driver_lose_and_duplicate_nothing(reference, inputs, tmp_path):
    out = tmp_path / "killed"
    args = [*inputs, "--grasps", str(GRASPS), "--chunk", str(CHUNK), "--out", str(out), "--workers", "2",
            "--mass", "0.2"]
    proc = _driver(args)
    seen, workers = _kill_worker_then_driver(out, proc, _children)
    total = 2 * GRASPS // CHUNK
    assert 0 < _parts(out) < total, "the driver finished before it could be killed: make the sweep larger"
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers), "workers outlived their driver"
    result = sweep.run(inputs, grasps=GRASPS, chunk=CHUNK, out=out, workers=2, mass=0.2)
    assert result.skipped >= seen and result.skipped + result.written == total
    assert not list(out.glob(".*.tmp"))
    table = sweep.load(out)
    _complete(table)
    _same_rows(table, reference[2])


# ----------------------------------------------------------------------------- Ray


@pytest.fixture(scope="module")
def ray_cluster():
    import ray

    from edgs_jax.sweep.engines import ray_init

    ray_init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


def _ray_workers(_driver_pid: int) -> list[int]:
    """Ray worker processes running a sweep unit (their title names the task)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                title = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if title.startswith(b"ray::_ray_unit"):
                out.append(int(entry.name))
    return out


@ray_missing
def test_a_sweep_on_a_local_ray_cluster_survives_a_killed_worker_and_resumes(reference, inputs, tmp_path,
                                                                              ray_cluster):
    out = tmp_path / "ray"
    args = [*inputs, "--grasps", str(GRASPS), "--chunk", str(CHUNK), "--out", str(out), "--engine", "ray",
            "--address", ray_cluster, "--mass", "0.2"]
    proc = _driver(args)
    seen, _ = _kill_worker_then_driver(out, proc, _ray_workers)  # Ray reruns the killed worker's task
    total = 2 * GRASPS // CHUNK
    assert 0 < _parts(out) < total, "the driver finished before it could be killed: make the sweep larger"
    result = sweep.run(inputs, grasps=GRASPS, chunk=CHUNK, out=out, engine="ray", mass=0.2)
    assert result.engine == "ray" and result.skipped >= seen and result.skipped + result.written == total
    table = sweep.load(out)
    _complete(table)
    _same_rows(table, reference[2])
