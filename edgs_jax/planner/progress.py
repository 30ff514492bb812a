"""Timing and progress of one ``plan_grasp`` call: stage laps, and what XLA compiles on the way.

``progress(stage, text)`` (the planner's callback; the CLI prints it) hears
the verifier's and the path check's counts, and each program XLA compiles
because the persistent compilation cache does not hold it yet (with where
that cache lives), so a first run is not silent while it compiles.
"""

from __future__ import annotations

import time

import jax

from edgs_jax._cache import COMPILE_EVENT
from edgs_jax.protocol import Progress

_CACHE_MISS = "/jax/compilation_cache/cache_misses"  # recorded when a compiled program is written to the cache
# (a StoredProgram compiles apart from that cache and records COMPILE_EVENT)
_listening: list[Clock] = []  # the clocks of the plans running now (innermost last)


def _on_event(event: str, **kwargs) -> None:
    if event in (_CACHE_MISS, COMPILE_EVENT) and _listening:
        _listening[-1].compiled()


jax.monitoring.register_event_listener(_on_event)


def _quiet(stage: str, text: str) -> None:
    del stage, text


class Clock:
    """Seconds per stage (``timings``; a stage lapped again adds up) and the plan's progress lines."""

    def __init__(self, progress: Progress | None = None):
        self.timings, self._t = {}, time.perf_counter()
        self.progress = progress or _quiet
        self.compiles = 0

    def lap(self, name: str, *arrays) -> None:
        """Ends stage ``name`` once ``arrays`` are computed."""
        jax.block_until_ready(arrays)
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self._t
        self._t = now

    def compiled(self) -> None:
        """A program was compiled (not in the persistent cache yet): say so, with where the cache lives."""
        self.compiles += 1
        where = jax.config.jax_compilation_cache_dir
        first = f"; a first run compiles for about a minute, later runs load them from {where}" if self.compiles == 1 else ""
        self.progress("plan", f"compiled program {self.compiles} (not in the compilation cache yet{first})")

    def __enter__(self) -> Clock:
        _listening.append(self)
        return self

    def __exit__(self, *exc) -> None:
        _listening.remove(self)
