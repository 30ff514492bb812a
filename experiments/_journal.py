"""Attempt records that survive an interruption, and refuse to mix runs.

``Journal(path, header)`` keeps records in ``path + ".partial"`` (JSON
lines). Its first line is the run's header (experiment, protocol, planner
configuration, settings); every record carries its seed and the key of its
run (``_protocol.run_key``). Resuming a file written under another header is
refused with the fields that differ; a torn last line (the process died
mid-write) is dropped with a warning; a record of another run key is refused.
``finish`` writes the result atomically (temporary file, fsync, rename).
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

from edgs_jax.atomic import write_atomic
from edgs_jax.errors import InputError


def _differences(a, b, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _differences(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [f"{prefix[:-1]}: {a!r} in the file, {b!r} now"]


class Journal:
    """Records (dicts with ``key``, ``seed`` and ``run``) in a JSON-lines file headed by the run's header."""

    def __init__(self, path: str | None, header: dict, run_keys: dict[int, str]):
        self.path = Path(str(path) + ".partial") if path else None
        self.header, self.run_keys = json.loads(json.dumps(header, default=str)), dict(run_keys)
        self.records: list[dict] = []
        if self.path and self.path.exists():
            self._resume()
        elif self.path:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(self.path, json.dumps({"header": self.header}) + "\n")

    def _resume(self) -> None:
        text = self.path.read_text()
        lines = text.split("\n")
        torn = lines[-1] if lines and lines[-1].strip() else None  # a complete file ends with a newline
        rows = [ln for ln in lines[:-1] if ln.strip()]
        if torn is not None:
            print(f"warning: {self.path}: the last line was cut off mid-write ({len(torn)} bytes); dropped it, "
                  "that attempt runs again", file=sys.stderr)
        parsed = []
        for i, line in enumerate(rows):
            try:
                parsed.append(json.loads(line))
            except json.JSONDecodeError as err:
                if i == len(rows) - 1:  # the newline made it but the line is incomplete
                    print(f"warning: {self.path}: the last line is not JSON ({err}); dropped it", file=sys.stderr)
                    break
                raise InputError(f"{self.path}: line {i + 1} is not JSON ({err}); the file is damaged") from err
        if not parsed or "header" not in parsed[0]:
            raise InputError(f"{self.path} has no run header: it was not written by this version of the "
                             "experiments; remove it or give another --json path")
        diff = _differences(parsed[0]["header"], self.header)
        if diff:
            raise InputError(f"{self.path} holds records of another run; refusing to resume it (" + "; ".join(diff[:6])
                             + "). Remove it or give another --json path")
        for rec in parsed[1:]:
            if self.run_keys.get(int(rec.get("seed", -1))) != rec.get("run"):
                raise InputError(f"{self.path}: record {rec.get('key')!r} (seed {rec.get('seed')}) belongs to run "
                                 f"{rec.get('run')!r}, not this one; refusing to resume")
            self.records.append(rec)
        if torn is not None or len(parsed) - 1 < len(rows) - 1:  # rewrite without the dropped line
            write_atomic(self.path, "".join(json.dumps(r) + "\n" for r in [parsed[0], *self.records]))

    def done(self, key: str, seed: int) -> bool:
        return any(r["key"] == key and r["seed"] == seed for r in self.records)

    def of_seed(self, seed: int) -> list[dict]:
        return [r for r in self.records if r["seed"] == seed]

    def add(self, record: dict) -> dict:
        """Appends a record (its ``run`` set from its seed) and writes it through."""
        record = {**record, "run": self.run_keys[int(record["seed"])]}
        self.records.append(record)
        if self.path:
            with self.path.open("a") as f:
                f.write(json.dumps(record, default=str) + "\n")
                f.flush()
                os.fsync(f.fileno())
        return record

    def drop(self, predicate) -> None:
        """Forgets the records ``predicate(record)`` holds for (a unit run again from its start)."""
        self.records = [r for r in self.records if not predicate(r)]
        if self.path:
            write_atomic(self.path, "".join(json.dumps(r, default=str) + "\n"
                                            for r in [{"header": self.header}, *self.records]))

    def finish(self, path: str | None, result: dict) -> None:
        """The result JSON written atomically; the partial file removed."""
        if path:
            write_result(path, result)
            if self.path and self.path.exists():
                self.path.unlink()


def write_result(path, result: dict) -> None:
    """An experiment's result JSON, written atomically; a figure not measured (NaN, inf) is null."""
    write_atomic(path, json.dumps(_finite(result), indent=2, default=str, allow_nan=False))


def _finite(value):
    """``value`` with every NaN or infinite float (a figure not measured) as None: strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value
