"""Shared output of the benchmarks: one JSON line on stdout, and the same line in ``--json PATH``."""

from __future__ import annotations

import json
from pathlib import Path


def emit(summary: dict, path: str | None) -> dict:
    """Prints ``summary`` as one JSON line and writes it to ``path`` when given; returns it."""
    line = json.dumps(summary)
    print(line)
    if path:
        Path(path).write_text(line + "\n")
    return summary
