"""JAX's persistent compilation cache, shared by the CLI, tests and experiments, and programs kept traced beside it.

``enable_compilation_cache`` keeps XLA's compiled programs across processes;
``StoredProgram`` keeps a program's traced form (``jax.export``) and its compiled
executable beside it, so a later process neither traces, lowers nor compiles it;
``stored_arrays`` keeps a deterministic artefact (arrays a function of its key
and the code) the same way.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
import time
from pathlib import Path

from edgs_jax.atomic import write_atomic

ENV_VAR = "EDGS_JAX_CACHE"


def default_cache_dir() -> Path:
    """``$EDGS_JAX_CACHE``, else ``$XDG_CACHE_HOME/edgs_jax/xla`` (``~/.cache`` by default)."""
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "edgs_jax" / "xla"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path:
    """Turns on JAX's persistent compilation cache at ``path`` and returns it.

    Every compiled program is kept (no minimum compile time or size), so a
    second process with the same shapes starts warm. Entries that do not read
    back are removed first (``repair_compilation_cache``).
    """
    import jax

    cache = Path(path) if path is not None else default_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    repair_compilation_cache(cache)
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return cache


ENTRY_SUFFIX = "-cache"  # JAX's name for a compiled program's file in the cache folder ("-atime": its access time)
CHECKED_SUFFIX = "-checked.json"  # beside the cache: the entries already read back whole (name -> size, mtime)
WRITE_GRACE_S = 120.0  # an entry younger than this may still be being written by another process: checked later


def repair_compilation_cache(cache: Path) -> list[str]:
    """Removes the entries of JAX's persistent compilation cache in ``cache`` that do not read back; returns
    their names.

    JAX writes an entry in place (a process killed mid-write leaves it cut short) and never replaces an
    entry that exists: a damaged one is read, refused with a warning and compiled again on every later run.
    Each entry is read once as JAX reads it (its own decompression); the ones that fail are deleted, so the
    next compile writes them whole. Entries already read back are listed in ``<cache>-checked.json`` by size
    and modification time and not read again; entries younger than ``WRITE_GRACE_S`` are left for a later
    run. A damage the decompression cannot see (the format has no checksum) is not found here.
    """
    try:
        from jax._src.compilation_cache import decompress_executable, extract_executable_and_time
    except ImportError:  # another JAX: its format unknown here, nothing is judged
        return []
    record = cache.with_name(cache.name + CHECKED_SUFFIX)
    try:
        checked = json.loads(record.read_text())
        checked = checked if isinstance(checked, dict) else {}
    except (OSError, ValueError):
        checked = {}
    now, seen, removed = time.time(), {}, []
    try:
        entries = [e for e in os.scandir(cache) if e.name.endswith(ENTRY_SUFFIX) and e.is_file()]
    except OSError:
        return []
    for entry in entries:
        try:
            st = entry.stat()
        except OSError:  # removed meanwhile (another process's eviction)
            continue
        stamp = [st.st_size, st.st_mtime_ns]
        if checked.get(entry.name) == stamp:
            seen[entry.name] = stamp
            continue
        if now - st.st_mtime < WRITE_GRACE_S:
            continue
        try:
            executable, _ = extract_executable_and_time(decompress_executable(Path(entry.path).read_bytes()))
            whole = len(executable) > 0
        except OSError:
            continue
        except Exception:  # noqa: BLE001  (what JAX's own read would refuse: cut short, damaged)
            whole = False
        if whole:
            seen[entry.name] = stamp
            continue
        for name in (entry.name, entry.name[: -len(ENTRY_SUFFIX)] + "-atime"):
            (cache / name).unlink(missing_ok=True)
        removed.append(entry.name)
    if seen != checked:
        try:
            write_atomic(record, json.dumps(seen))
        except OSError:  # a read-only cache: checked again next time
            pass
    return removed


# ----------------------------------------------------------------------------- programs kept traced


PROGRAMS_SUFFIX = "-programs"  # the folder beside the compilation cache that holds the exported programs
ARTEFACTS_SUFFIX = "-artefacts"  # and the one that holds ``stored_arrays``' artefacts


def _beside_cache(suffix: str) -> Path | None:
    """``<cache><suffix>`` beside the persistent compilation cache; None while that cache is off."""
    import jax

    cache = jax.config.jax_compilation_cache_dir
    return Path(cache).with_name(Path(cache).name + suffix) if cache else None


def programs_dir() -> Path | None:
    """Where ``StoredProgram`` keeps its exported programs: beside the persistent compilation cache
    (``<cache>-programs``); None while that cache is off (nothing is written then)."""
    return _beside_cache(PROGRAMS_SUFFIX)


def artefacts_dir() -> Path | None:
    """Where ``stored_arrays`` keeps its artefacts (``<cache>-artefacts``); None while the cache is off."""
    return _beside_cache(ARTEFACTS_SUFFIX)


@functools.cache
def _code_digest() -> str:
    """sha256 of what a traced program is made of: edgs_jax's and edgs_kernels' sources, the robot models
    (their numbers are baked into the programs) and JAX's version."""
    import edgs_kernels
    import jax
    import jaxlib

    h = hashlib.sha256(f"jax {jax.__version__} jaxlib {jaxlib.__version__}".encode())
    for root in (Path(__file__).parent, Path(edgs_kernels.__file__).parent):
        for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".xml") and p.is_file()):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _signature(args) -> tuple:
    """(tree structure, each leaf's abstract value) of call arguments: what a traced program is for."""
    import jax

    leaves, tree = jax.tree.flatten(args)
    return str(tree), tuple(str(jax.typeof(x)) for x in leaves)  # e.g. "float32[1024,6]", "~float32[]" (weak)


class StoredProgram:
    """``jax.jit(fn)`` whose traced, lowered and compiled forms are kept on disk, so a later process
    neither traces, lowers nor compiles it.

    On the first call for a given static and argument signature the program
    is exported (``jax.export``) into ``programs_dir()``, under a name made of
    ``name``, the static arguments, the signature, JAX's version and a digest
    of the package's sources, and its executable kept beside it
    (``compiled_program``); a later process reads both back and calls it.
    Without the compilation cache (or without flatbuffers, which serialising
    needs) it is a plain ``jax.jit``. static_argnums: positions of hashable
    arguments baked in; settings: anything else ``fn`` has baked in (a
    factory's arguments), for the name.
    """

    def __init__(self, name: str, fn, static_argnums: tuple[int, ...] = (), settings: tuple = ()):
        self.name, self.fn, self.static_argnums, self.settings = name, fn, tuple(static_argnums), settings
        self._programs: dict = {}

    def __call__(self, *args):
        static = tuple(args[i] for i in self.static_argnums)
        dynamic = tuple(a for i, a in enumerate(args) if i not in self.static_argnums)
        key = (static, _signature(dynamic))
        program = self._programs.get(key)
        if program is None:
            program = self._programs[key] = self._program(static, dynamic, key)
        return program(*dynamic)

    def _program(self, static: tuple, dynamic: tuple, key: tuple):
        import jax

        def run(*values):
            values, full = iter(values), []
            for i in range(len(static) + len(dynamic)):
                full.append(static[self.static_argnums.index(i)] if i in self.static_argnums else next(values))
            return self.fn(*full)

        jitted = jax.jit(run)
        where = programs_dir()
        if where is None:
            return jitted
        digest = hashlib.sha256(repr((self.name, self.settings, key, jax.config.jax_enable_x64, jax.default_backend(),
                                      _code_digest())).encode()).hexdigest()[:32]
        path = where / f"{self.name}-{digest}.jaxexport"
        exported = read_exported(path)
        if exported is None:
            exported = jax.export.export(jitted)(*dynamic)
            write_exported(path, exported)
        return compiled_program(where, self.name, exported, dynamic)


@functools.cache
def _machine_digest() -> str:
    """A short digest of what an XLA executable is built for: the backend's version, the device kind and
    count, the processor, ``XLA_FLAGS`` (an executable of another machine or compiler setting is never
    loaded)."""
    import platform

    import jax

    device = jax.devices()[0]
    what = (device.client.platform, device.client.platform_version, device.device_kind, jax.device_count(),
            platform.machine(), platform.processor(), _cpu_flags(), os.environ.get("XLA_FLAGS", ""))
    return hashlib.sha256(repr(what).encode()).hexdigest()[:12]


def _cpu_flags() -> str:
    """The processor's feature flags (Linux ``/proc/cpuinfo``; "" elsewhere)."""
    try:
        with open("/proc/cpuinfo") as f:
            return next((line for line in f if line.startswith(("flags", "Features"))), "")
    except OSError:
        return ""


COMPILE_EVENT = "/edgs_jax/stored_program/compile"  # recorded (jax.monitoring) when a stored program compiles
_PICKLED_MODULES = ("jax.", "jaxlib.", "numpy", "ml_dtypes")  # what a stored executable's record may name,
_PICKLED_CLASSES = (("collections", "OrderedDict"),)  # and these


def compiled_program(where: Path, name: str, exported, args: tuple):
    """``jax.jit(exported.call)`` compiled for ``args``, its executable kept in ``where`` and read back by a
    later process, which then neither lowers nor looks the program up in the compilation cache.

    The file is named by ``name`` and the sha256 of the exported program,
    JAX's version and the machine (``_machine_digest``): a source change that
    leaves the program as it was keeps its executable. The record is JAX's
    own (``jax.experimental.serialize_executable``, a pickle read back naming
    only JAX's, jaxlib's and NumPy's classes and OrderedDict) with its
    sha256; it is made from a compile apart from the compilation cache (an
    executable read from that cache does not serialise whole). Where none can
    be made or read, the program is compiled through the compilation cache.
    """
    import jax
    import jaxlib

    call = jax.jit(exported.call)
    try:
        program = bytes(exported.serialize())
    except (ImportError, ValueError, TypeError):  # not serialisable: no name for its executable
        return call
    digest = hashlib.sha256(program + f"jax {jax.__version__} jaxlib {jaxlib.__version__}".encode()).hexdigest()[:32]
    path = where / f"{name}-{digest}-{_machine_digest()}.xla"
    in_tree, out_tree = jax.tree.structure((tuple(args), {})), exported.out_tree
    blob = read_checked(path)
    if blob is not None:
        try:
            return _load_executable(blob, in_tree, out_tree)
        except Exception:  # noqa: BLE001  (another JAX's record, or not one: compiled and written again)
            path.unlink(missing_ok=True)
    try:
        from jax.experimental.serialize_executable import serialize

        jax.monitoring.record_event(COMPILE_EVENT)
        with _without_compilation_cache():
            compiled = call.lower(*args).compile()
        blob, stored_in, stored_out = serialize(compiled)
    except Exception:  # noqa: BLE001  (a program JAX cannot compile apart or serialise: the usual way)
        return call
    if stored_in == in_tree and stored_out == out_tree:
        try:
            write_checked(path, blob)
        except OSError:  # a read-only cache
            pass
    return compiled


@contextlib.contextmanager
def _without_compilation_cache():
    """JAX's persistent compilation cache off for what runs inside (as it was after); process-wide, so
    another thread compiling meanwhile skips the cache too."""
    import jax
    from jax._src import compilation_cache

    was = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    compilation_cache.reset_cache()
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", was)
        compilation_cache.reset_cache()


def _load_executable(blob: bytes, in_tree, out_tree):
    """``jax.experimental.serialize_executable.deserialize_and_load`` with an unpickler that refuses any
    class outside ``_PICKLED_MODULES`` and ``_PICKLED_CLASSES``."""
    import jax
    from jax.experimental import serialize_executable as se

    class Unpickler(se._JaxPjrtUnpickler):
        def find_class(self, module, name):
            if not module.startswith(_PICKLED_MODULES) and (module, name) not in _PICKLED_CLASSES:
                raise ValueError(f"a stored executable names {module}.{name}")
            return super().find_class(module, name)

    backend = jax.devices()[0].client
    executable, args_info, no_kwargs = Unpickler(io.BytesIO(blob), backend, backend.devices()).load()
    return jax.stages.Compiled(executable.load(), [], in_tree.unflatten(args_info), out_tree, no_kwargs=no_kwargs)


DIGEST_BYTES = 32  # a stored file ends in the sha256 of what precedes it


def read_checked(path: Path) -> bytes | None:
    """The content of a file ``write_checked`` wrote, or None where there is none or it is cut short or
    damaged (its trailing sha256 does not match; such a file is removed)."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    blob, digest = data[:-DIGEST_BYTES], data[-DIGEST_BYTES:]
    if len(data) <= DIGEST_BYTES or hashlib.sha256(blob).digest() != digest:
        path.unlink(missing_ok=True)
        return None
    return blob


def write_checked(path: Path, blob: bytes) -> None:
    """``blob`` and its sha256, written atomically (a reader never sees half a file)."""
    write_atomic(path, blob + hashlib.sha256(blob).digest())


def read_exported(path: Path):
    """The exported program at ``path``, or None where there is none or it does not read back: cut short or
    damaged (``read_checked``), or not a program. A damaged file is removed (the caller exports the program
    again and writes it whole)."""
    import jax

    blob = read_checked(path)
    if blob is None:
        return None
    try:
        return jax.export.deserialize(bytearray(blob))
    except Exception:  # noqa: BLE001  (any file that does not read back is exported again)
        path.unlink(missing_ok=True)
        return None


def write_exported(path: Path, exported) -> None:
    """Writes an exported program and its sha256 (``write_checked``); skipped where it cannot be serialised
    (no flatbuffers, a pytree node without a serialisation)."""
    try:
        blob = bytes(exported.serialize())
    except (ImportError, ValueError, TypeError):
        return
    write_checked(path, blob)


def stored_arrays(name: str, key, compute, folder=None) -> dict:
    """``compute()``'s dict of NumPy arrays, kept in ``folder()`` (default ``artefacts_dir``; a folder of
    None: not kept) and read back by a later process.

    ``compute`` must be deterministic in ``key`` (a repr-able value: the
    arguments) and the package's code: the file is named by ``name`` and the
    sha256 of ``key``, JAX's version and the sources (``_code_digest``), so a
    changed input or source misses. Saved as ``.npz`` (no pickles) with its
    sha256; a damaged file is computed again. Without the compilation cache,
    ``compute()`` each time.
    """
    import numpy as np

    where = (artefacts_dir if folder is None else folder)()
    if where is None:
        return compute()
    digest = hashlib.sha256(repr((name, key, _code_digest())).encode()).hexdigest()[:32]
    path = where / f"{name}-{digest}.npz"
    blob = read_checked(path)
    if blob is not None:
        try:
            with np.load(io.BytesIO(blob), allow_pickle=False) as stored:
                return {k: stored[k] for k in stored.files}
        except Exception:  # noqa: BLE001  (not an npz after all: computed and written again)
            path.unlink(missing_ok=True)
    arrays = {k: np.asarray(v) for k, v in compute().items()}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    try:
        write_checked(path, buf.getvalue())
    except OSError:  # a read-only cache: computed again next time
        pass
    return arrays
