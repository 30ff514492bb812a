"""Whether two ``edgs demo --json`` documents hold the same result to the bit (a check for changes that
must not change behaviour, e.g. start-up work).

    python -m experiments.compare_demo before.json after.json

Everything is compared but what is timed or named by the run: ``timings``, the plan's ``timings``, the
execution's ``wall_seconds`` and the ``outputs``' paths. JSON keeps a float64 exactly (its shortest repr
round-trips), so equal documents mean the same chosen 12-D action, candidates, trajectory and execution
record. Prints the chosen action's float32 bytes and the keys that differ; exits 1 where any does.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

UNTIMED = (("timings",), ("plan", "timings"), ("execution", "wall_seconds"), ("outputs",))


def untimed(doc: dict) -> dict:
    """A copy of a demo document without what differs from run to run (``UNTIMED``)."""
    doc = json.loads(json.dumps(doc))
    for path in UNTIMED:
        parent = doc
        for key in path[:-1]:
            parent = parent.get(key) or {}
        parent.pop(path[-1], None)
    return doc


def differing(a: dict, b: dict) -> list[str]:
    """Top-level keys (and, under a differing dict, its keys as "key.sub") where two documents differ."""
    out = []
    for key in sorted(set(a) | set(b)):
        if a.get(key) == b.get(key):
            continue
        if isinstance(a.get(key), dict) and isinstance(b.get(key), dict):
            out += [f"{key}.{k}" for k in sorted(set(a[key]) | set(b[key])) if a[key].get(k) != b[key].get(k)]
        else:
            out.append(key)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("before")
    ap.add_argument("after")
    args = ap.parse_args(argv)
    a, b = (untimed(json.loads(open(p).read())) for p in (args.before, args.after))
    for name, doc in (("before", a), ("after", b)):
        action = (doc.get("plan") or {}).get("action")
        print(f"{name}: action {np.asarray(action, np.float32).tobytes().hex() if action else None}")
    diff = differing(a, b)
    print("identical" if not diff else f"differ: {', '.join(diff)}")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
