"""Where work units run: ``local`` (one process per core here) or ``ray`` (a Ray cluster).

Both run ``unit_task`` on (object source, chunk, configuration) and hand the
driver a unit's Arrow table; the driver alone writes parts and the manifest,
so workers need no shared file system. Each worker process runs JAX on one
CPU device with one XLA thread and MuJoCo C on one thread (``WORKER_ENV``),
so N workers use N cores without contending.

- ``LocalEngine``: a ``ProcessPoolExecutor`` of spawned processes. A worker
  that dies (killed, out of memory) breaks the pool; the engine starts a
  fresh one and submits the units that had not come back again (up to
  ``MAX_RESTARTS`` times). A worker whose driver dies exits (it watches its
  parent), so a killed run leaves no processes behind.
- ``RayEngine``: remote tasks (``num_cpus=1``) on the cluster at ``address``
  ("auto": the running cluster; "HOST:PORT"; None: the cluster this process
  already joined, else a new local one of ``workers`` CPUs); at most twice
  the cluster's CPUs in flight. Ray reruns a task whose worker died
  (``max_retries``).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from edgs_jax.errors import EdgsError, InputError

ENGINES = ("local", "ray")
MAX_RESTARTS = 3  # fresh pools after worker deaths before the run gives up
RAY_RETRIES = 3
# One XLA thread and one MuJoCo thread per worker (read when JAX's CPU backend starts in the worker).
WORKER_ENV = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
              "OMP_NUM_THREADS": "1", "TF_CPP_MIN_LOG_LEVEL": "3"}


class WorkerError(EdgsError):
    """A work unit failed inside a worker (the message carries the worker's error)."""


def unit_task(unit: tuple) -> tuple:
    """Runs one unit in a worker: (key, source, chunk, config) -> (key, Arrow table, (candidates s, verify s), stats).

    stats: candidates, verified (rows given a verdict), simulated (those stepped in MuJoCo: not refused
    for penetration), passed, pid, stages (``work.compute_unit``'s seconds per stage and physics steps,
    with table_s: the Arrow conversion).
    """
    from edgs_jax.sweep import store, work

    key, source, chunk, config = unit
    rows = work.compute_unit(source, chunk, config)
    t0 = time.perf_counter()
    table = store.to_table(rows)
    stages = dict(rows["_stages"], table_s=time.perf_counter() - t0)
    simulated = rows["_verify_mask"] & (rows["verify_cause"] != "PENETRATION")
    stats = {"candidates": len(rows["grasp_id"]), "verified": int(rows["_verify_mask"].sum()),
             "simulated": int(simulated.sum()), "passed": int(sum(v is True for v in rows["verified"])),
             "pid": os.getpid(), "stages": stages}
    return key, table, rows["_seconds"], stats


def cores() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


# ----------------------------------------------------------------------------- local


def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(0)  # the driver is gone: nobody will read this worker's results
        time.sleep(0.5)


def _init_worker(parent: int, cache_dir: str | None) -> None:
    os.environ.update(WORKER_ENV)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    from edgs_jax import enable_compilation_cache

    enable_compilation_cache(cache_dir)


class LocalEngine:
    """Work units on ``workers`` spawned processes of this machine (module docstring)."""

    name = "local"

    def __init__(self, workers: int | None = None, cache_dir: str | None = None):
        self.workers = int(workers or cores())
        if self.workers < 1:
            raise InputError(f"workers must be >= 1, got {workers}")
        self.cache_dir = cache_dir
        self.restarts = 0
        self._pool = None

    def _new_pool(self) -> ProcessPoolExecutor:
        import multiprocessing

        return ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker, initargs=(os.getpid(), self.cache_dir))

    def run(self, units: list[tuple]) -> Iterator[tuple]:
        """Yields ``unit_task``'s results as units complete (any order)."""
        pending = {u[0]: u for u in units}
        while pending:
            self._pool = self._new_pool()
            futures = {self._pool.submit(unit_task, u): k for k, u in pending.items()}
            try:
                while futures:
                    done, _ = wait(futures, return_when=FIRST_COMPLETED)
                    for f in done:
                        key = futures.pop(f)
                        result = _result(f)
                        pending.pop(key)
                        yield result
            except BrokenProcessPool:
                self.restarts += 1
                if self.restarts > MAX_RESTARTS:
                    raise WorkerError(f"worker processes died {self.restarts} times; the completed parts are "
                                      "kept: run the same command again to resume") from None
            finally:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)


def _result(future):
    exc = future.exception()
    if exc is None:
        return future.result()
    if isinstance(exc, BrokenProcessPool):
        raise exc
    if isinstance(exc, EdgsError):
        raise exc
    raise WorkerError(f"a work unit failed in a worker: {type(exc).__name__}: {exc}") from exc


# ----------------------------------------------------------------------------- ray


def _ray():
    try:
        import ray
    except ImportError:
        raise InputError("--engine ray needs Ray: pip install 'edgs-jax[ray]'") from None
    return ray


CONNECT_TIMEOUT_S = 5.0


def _check_reachable(address: str) -> None:
    """InputError at once where HOST:PORT takes no TCP connection (Ray itself retries for minutes)."""
    import socket

    if address == "auto" or address.startswith(("ray://", "local")):
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise InputError(f"--address must be auto or HOST:PORT (the head node's GCS port, 6379 by default), "
                         f"got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise InputError(f"no Ray cluster answers at --address {address!r} ({exc}); start one with "
                         "'ray start --head' or leave --address out for a local one") from None


def ray_init(**kwargs):
    """``ray.init(**kwargs)`` without JAX's fork warning: Ray's node start forks child processes that exec at
    once (JAX warns about any fork once its backend runs in this process)."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
        return _ray().init(**kwargs)


class RayEngine:
    """Work units as Ray tasks (module docstring)."""

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None, cache_dir: str | None = None):
        ray = _ray()
        self.restarts = 0
        self._started = False
        if not ray.is_initialized():
            if address is None:
                ray_init(num_cpus=int(workers or cores()), include_dashboard=False, log_to_driver=False)
            else:
                _check_reachable(address)
                try:
                    ray_init(address=address, log_to_driver=False)
                except (ConnectionError, RuntimeError, ValueError) as exc:
                    raise InputError(f"no Ray cluster answers at --address {address!r} ({exc}); start one with "
                                     "'ray start --head' or leave --address out for a local one") from exc
            self._started = True
        elif address not in (None, "auto"):
            raise InputError(f"this process already joined a Ray cluster; cannot also join {address!r}")
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = int(workers or cpus)
        self.window = 2 * self.workers
        env = dict(WORKER_ENV)
        if cache_dir:
            env["EDGS_JAX_CACHE"] = cache_dir
        self._task = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(_ray_unit).options(
            runtime_env={"env_vars": env})

    def run(self, units: list[tuple]) -> Iterator[tuple]:
        ray = _ray()
        queue = list(units)
        flight: dict = {}
        while queue or flight:
            while queue and len(flight) < self.window:
                u = queue.pop(0)
                flight[self._task.remote(u)] = u[0]
            done, _ = ray.wait(list(flight), num_returns=1)
            for ref in done:
                flight.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                    if isinstance(cause, EdgsError):
                        raise cause from None
                    raise WorkerError(f"a work unit failed on the cluster: {cause}") from None
                except ray.exceptions.WorkerCrashedError as exc:
                    raise WorkerError(f"a Ray worker died {RAY_RETRIES + 1} times on one unit; the completed "
                                      f"parts are kept: run again to resume ({exc})") from None

    def close(self) -> None:
        if self._started:
            _ray().shutdown()


_RAY_READY = []


def _ray_unit(unit: tuple) -> tuple:
    if not _RAY_READY:
        from edgs_jax import enable_compilation_cache

        enable_compilation_cache()
        _RAY_READY.append(True)
    return unit_task(unit)


def make_engine(engine: str, workers: int | None = None, address: str | None = None, cache_dir: str | None = None):
    """The engine named ``engine`` ("local" or "ray")."""
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {ENGINES}, got {engine!r}")
    if workers is not None and workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    if engine == "local":
        if address is not None:
            raise InputError("--address is for --engine ray")
        return LocalEngine(workers, cache_dir)
    return RayEngine(address, workers, cache_dir)
