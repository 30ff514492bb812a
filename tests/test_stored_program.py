"""``StoredProgram``: a program traced once, kept (``jax.export``) and read back with the same results.

Tracing is seen by a Python side effect in the traced function (it runs
only while JAX traces); the reference is ``jax.jit`` of the same function.
"""

import hashlib
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edgs_jax import _cache
from edgs_jax._cache import DIGEST_BYTES, StoredProgram


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(_cache, "programs_dir", lambda: tmp_path)
    return tmp_path


def _counted():
    traced = []

    def affine(x, y, scale):
        traced.append(scale)
        return {"out": jnp.sin(x) * scale + y, "sum": jnp.sum(y)}

    return affine, traced


def test_traced_once_then_read_back_by_a_fresh_program(store):
    affine, traced = _counted()
    x, y = jnp.linspace(0.0, 1.0, 5, dtype=jnp.float32), np.ones(5, np.float32)
    first = StoredProgram("affine", affine, static_argnums=(2,))(x, y, 2.0)
    assert traced == [2.0] and len(list(store.glob("affine-*.jaxexport"))) == 1
    again = StoredProgram("affine", affine, static_argnums=(2,))  # as a later process holds it
    second = again(x, y, 2.0)
    assert traced == [2.0]  # read back: not traced again
    reference = jax.jit(affine, static_argnums=2)(x, y, 2.0)
    for got in (first, second):
        for key in reference:
            np.testing.assert_array_equal(np.asarray(got[key]), np.asarray(reference[key]))
    again(x, y, 3.0)  # another static value: its own program
    again(x[:4], y[:4], 2.0)  # another shape too
    assert len(list(store.glob("affine-*.jaxexport"))) == 3


def test_a_damaged_file_is_exported_again(store):
    affine, traced = _counted()
    x = jnp.ones(3, jnp.float32)
    StoredProgram("affine", affine, static_argnums=(2,))(x, x, 1.0)
    (path,) = store.glob("affine-*.jaxexport")
    path.write_bytes(b"not an exported program")
    out = StoredProgram("affine", affine, static_argnums=(2,))(x, x, 1.0)
    assert len(traced) == 2 and np.asarray(out["sum"]) == 3.0
    traced.clear()
    StoredProgram("affine", affine, static_argnums=(2,))(x, x, 1.0)
    assert traced == []  # the file written again reads back


def test_without_the_compilation_cache_it_is_a_plain_jit(tmp_path, monkeypatch):
    monkeypatch.setattr(_cache, "programs_dir", lambda: None)
    affine, traced = _counted()
    x = jnp.ones(3, jnp.float32)
    program = StoredProgram("affine", affine, static_argnums=(2,))
    program(x, x, 1.0)
    program(x, x, 1.0)
    assert traced == [1.0] and not list(tmp_path.iterdir())


@pytest.mark.parametrize("damage", ["cut", "flipped", "digest"])
def test_a_damaged_stored_program_is_exported_again_and_rewritten(store, damage):
    affine, traced = _counted()
    x = jnp.linspace(0.0, 1.0, 5, dtype=jnp.float32)
    reference = np.asarray(StoredProgram("affine", affine, static_argnums=(2,))(x, x, 2.0)["out"])
    (path,) = store.glob("affine-*.jaxexport")
    blob = bytearray(path.read_bytes())
    if damage == "cut":
        blob = blob[: len(blob) // 2]
    else:  # one byte of the program (a change jax.export itself may read without complaint), or of the digest
        i = len(blob) // 2 if damage == "flipped" else len(blob) - DIGEST_BYTES // 2
        blob[i] ^= 0x10
    path.write_bytes(bytes(blob))
    again = np.asarray(StoredProgram("affine", affine, static_argnums=(2,))(x, x, 2.0)["out"])
    assert len(traced) == 2  # traced and exported again
    np.testing.assert_array_equal(again, reference)
    data = path.read_bytes()  # written whole again: its sha256 matches what precedes it
    assert data != bytes(blob) and hashlib.sha256(data[:-DIGEST_BYTES]).digest() == data[-DIGEST_BYTES:]
    StoredProgram("affine", affine, static_argnums=(2,))(x, x, 2.0)
    assert len(traced) == 2  # and read back by the next


# ----------------------------------------------------------------------------- stored_arrays


@pytest.fixture
def artefacts(tmp_path, monkeypatch):
    monkeypatch.setattr(_cache, "artefacts_dir", lambda: tmp_path)
    return tmp_path


def _counted_arrays(calls):
    def compute():
        calls.append(1)
        return {"x": np.arange(5, dtype=np.float32) / 3, "i": np.array([3, 1, 2])}

    return compute


def test_stored_arrays_are_computed_once_and_read_back_the_same(artefacts):
    calls = []
    first = _cache.stored_arrays("thing", (1, 0.5), _counted_arrays(calls))
    again = _cache.stored_arrays("thing", (1, 0.5), _counted_arrays(calls))
    assert len(calls) == 1 and len(list(artefacts.glob("thing-*.npz"))) == 1
    for key in first:
        assert again[key].dtype == first[key].dtype and again[key].tobytes() == first[key].tobytes()


def test_a_changed_key_or_source_misses_the_stored_arrays(artefacts, monkeypatch):
    calls = []
    _cache.stored_arrays("thing", (1, 0.5), _counted_arrays(calls))
    _cache.stored_arrays("thing", (1, 0.25), _counted_arrays(calls))  # another input
    assert len(calls) == 2
    monkeypatch.setattr(_cache, "_code_digest", lambda: "another version of the sources")
    _cache.stored_arrays("thing", (1, 0.5), _counted_arrays(calls))
    assert len(calls) == 3 and len(list(artefacts.glob("thing-*.npz"))) == 3


@pytest.mark.parametrize("damage", ["cut", "flipped", "not npz"])
def test_damaged_stored_arrays_are_computed_again_and_rewritten(artefacts, damage):
    calls = []
    reference = _cache.stored_arrays("thing", (), _counted_arrays(calls))
    (path,) = artefacts.glob("thing-*.npz")
    blob = bytearray(path.read_bytes())
    if damage == "cut":
        blob = blob[: len(blob) // 2]
    elif damage == "flipped":
        blob[len(blob) // 2] ^= 0x10
    else:  # whole and checksummed, but no npz inside
        blob = bytearray(b"no arrays here" + hashlib.sha256(b"no arrays here").digest())
    path.write_bytes(bytes(blob))
    again = _cache.stored_arrays("thing", (), _counted_arrays(calls))
    assert len(calls) == 2 and again["x"].tobytes() == reference["x"].tobytes()
    _cache.stored_arrays("thing", (), _counted_arrays(calls))
    assert len(calls) == 2  # written whole again


def test_without_the_compilation_cache_stored_arrays_are_computed_each_time(tmp_path, monkeypatch):
    monkeypatch.setattr(_cache, "artefacts_dir", lambda: None)
    calls = []
    _cache.stored_arrays("thing", (), _counted_arrays(calls))
    _cache.stored_arrays("thing", (), _counted_arrays(calls))
    assert len(calls) == 2 and not list(tmp_path.iterdir())


def test_the_stored_hand_points_are_the_kernel_s_to_the_bit(artefacts):
    from edgs_jax import robots
    from edgs_kernels.hand_points import hand_points

    reference = hand_points(robots.inspire_hand(), capsule_spacing=0.008, box_spacing=0.016)
    made = robots.inspire_hand_points.__wrapped__(0.008, 0.016)  # computed, then read back from the file
    read = robots.inspire_hand_points.__wrapped__(0.008, 0.016)
    assert len(list(artefacts.glob("inspire_hand_points-*.npz"))) == 1
    for points in (made, read):
        for name in ("local", "radius"):
            got, want = getattr(points, name), getattr(reference, name)
            assert got.dtype == want.dtype and np.asarray(got).tobytes() == np.asarray(want).tobytes()
        for name in ("body", "geom", "group", "prev", "next", "closing", "approach"):
            assert getattr(points, name) == getattr(reference, name)


# ----------------------------------------------------------------------------- compiled executables


@pytest.fixture
def lowerings():
    """A list that grows by one each time JAX lowers a program to MLIR while the test runs."""
    seen = []

    def listen(event, duration, **kwargs):
        if event.endswith("jaxpr_to_mlir_module_duration"):
            seen.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    yield seen
    jax.monitoring.unregister_event_duration_listener(listen)


def test_a_later_process_reads_the_executable_back_and_neither_lowers_nor_compiles(store, lowerings):
    affine, traced = _counted()
    x, y = jnp.linspace(0.0, 1.0, 5, dtype=jnp.float32), np.ones(5, np.float32)
    first = StoredProgram("affine", affine, static_argnums=(2,))(x, y, 2.0)
    (record,) = store.glob("affine-*.xla")
    lowerings.clear()
    second = StoredProgram("affine", affine, static_argnums=(2,))(x, y, 2.0)  # as a later process holds it
    assert traced == [2.0] and lowerings == []
    for key in first:
        np.testing.assert_array_equal(np.asarray(second[key]), np.asarray(first[key]))
    again = StoredProgram("affine", affine, static_argnums=(2,))
    again(x, y, 3.0)  # another program: its own executable
    assert len(list(store.glob("affine-*.xla"))) == 2 and record.exists()


@pytest.mark.parametrize("damage", ["flipped", "foreign"])
def test_a_damaged_or_foreign_executable_record_is_compiled_again_and_rewritten(store, lowerings, damage):
    import pickle

    affine, _ = _counted()
    x = jnp.linspace(0.0, 1.0, 5, dtype=jnp.float32)
    reference = np.asarray(StoredProgram("affine", affine, static_argnums=(2,))(x, x, 2.0)["out"])
    (record,) = store.glob("affine-*.xla")
    if damage == "flipped":
        blob = bytearray(record.read_bytes())
        blob[len(blob) // 2] ^= 0x10
        record.write_bytes(bytes(blob))
    else:  # whole and checksummed, but naming a class that is not JAX's
        _cache.write_checked(record, pickle.dumps(os.path.join))
    lowerings.clear()
    again = np.asarray(StoredProgram("affine", affine, static_argnums=(2,))(x, x, 2.0)["out"])
    assert lowerings  # compiled again
    np.testing.assert_array_equal(again, reference)
    lowerings.clear()
    StoredProgram("affine", affine, static_argnums=(2,))(x, x, 2.0)
    assert lowerings == []  # and written whole: read back by the next


def test_a_stored_program_s_compile_is_reported_to_the_planner_s_clock(store):
    from edgs_jax.planner.progress import Clock

    affine, _ = _counted()
    x = jnp.ones(4, jnp.float32)
    lines = []
    with Clock(lambda stage, text: lines.append((stage, text))) as clock:
        StoredProgram("affine", affine, static_argnums=(2,))(x, x, 5.0)
    assert clock.compiles >= 1 and lines[0][0] == "plan" and "compiled program 1" in lines[0][1]
    with Clock() as clock:
        StoredProgram("affine", affine, static_argnums=(2,))(x, x, 5.0)  # read back: nothing compiled
    assert clock.compiles == 0


def test_other_compiler_flags_miss_the_executable_record(store, monkeypatch):
    affine, _ = _counted()
    x = jnp.ones(4, jnp.float32)
    StoredProgram("affine", affine, static_argnums=(2,))(x, x, 1.0)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    _cache._machine_digest.cache_clear()
    try:
        StoredProgram("affine", affine, static_argnums=(2,))(x, x, 1.0)
    finally:
        _cache._machine_digest.cache_clear()
    assert len(list(store.glob("affine-*.xla"))) == 2
