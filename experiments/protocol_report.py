"""The README's tables of the evaluation protocol, from the results JSON of the runs (nothing typed by hand).

Reads ``experiments/results/protocol_*.json`` (the runs listed in ``RUNS``; a run not there is shown as
not run) and prints, as Markdown: the headline table (the protocol on test seeds, pooled rate with its
95% Wilson interval, attempts, each seed, failure causes, beside the paper's figure), the ablation table
(what each idealisation was worth) and the per-object table of single object.

    python -m experiments.protocol_report [--results experiments/results]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
# (file stem, the part of its JSON (None: the whole run), row label, the paper's figure or None)
HEADLINE = (
    ("protocol_single_object", None, "single object, seen objects (8 poses x 11 objects a seed)", "96.6%"),
    ("protocol_single_object_unseen", None, "single object, unseen objects (2 poses x 18 a seed)", None),
    ("protocol_object_by_object", None, "object by object (4 scenes of 5-8 objects a seed)", "95.5%"),
    ("protocol_application", "overall_paper_categories", "application, the paper's 3 categories (6 trials each a seed)",
     "96.1%"),
    ("protocol_application", None, "application, with cluttered scenes of all categories", None),
)
# Pairs of runs on the same scenes (the same seeds and pose draws: the same --poses).
ABLATIONS = (
    ("protocol_single_seen", "the protocol (D435 model, RERE's mask and friction)"),
    ("protocol_single_object_p2_ideal_sensor", "ideal sensor (`--ideal-sensor`)"),
    ("protocol_single_object_p2_oracle_inputs", "ideal sensor, true mask and friction (`--ideal-sensor --oracle-mask "
                                                "--oracle-friction`)"),
    ("protocol_single_object_p1", "the protocol"),
    ("protocol_single_perceived_twin", "+ the perceived twin without the transfer (previous round), K = 4, q = 1"),
    ("protocol_single_perceived_twin_carry", "+ the perceived twin, the execution's carry, K = 4, q = 2, first pass "
                                             "(`--verify-world perceived`)"),
    ("protocol_single_object_oracle_verifier", "upper bound: verifier sees the true scene (`--verify lift "
                                               "--verify-world oracle`)"),
)
PAPER_NAMES = {"pringles_can": "Pringles", "paper_towel_roll": "Roll", "tape": "Tape", "cleanser_bottle": "Cleaner",
               "toy_airplane": "Airplane", "spray_bottle": "Sprayer", "mustard_bottle": "Mustard", "spam_can": "Spam",
               "wooden_block": "Block", "pitcher": "Pitcher", "mug": "Cup"}
PAPER_SINGLE = {"pringles_can": 100, "paper_towel_roll": 100, "tape": 100, "cleanser_bottle": 100,
                "toy_airplane": 62.5, "spray_bottle": 100, "mustard_bottle": 100, "spam_can": 100,
                "wooden_block": 100, "pitcher": 100, "mug": 100}


def load(results: Path, stem: str) -> dict | None:
    path = results / f"{stem}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _rate(d: dict) -> str:
    if not d.get("attempts"):
        return "-"
    lo, hi = d["ci95"]
    return f"**{_pct(d['success_rate'])}** [{100 * lo:.1f}, {100 * hi:.1f}]"


def _causes(d: dict) -> str:
    c = d.get("failure_causes") or {}
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items(), key=lambda kv: -kv[1])) or "-"


def _seeds(d: dict) -> str:
    return ", ".join(f"{s}: {_pct(r['success_rate'])}" for s, r in d["per_seed"].items())


def headline(results: Path) -> list[str]:
    out = ["| experiment (test seeds 4, 5, 6) | success [95% CI] | attempts | per seed | failures | EDGS (paper, real robot) |",
           "|---|---|---|---|---|---|"]
    for stem, part, label, paper in HEADLINE:
        d = load(results, stem)
        if d is None:
            out.append(f"| {label} | not run | | | | {paper or '-'} |")
            continue
        row = d if part is None else d[part]
        seeds, causes = (_seeds(d), _causes(d)) if part is None else ("", "")
        out.append(f"| {label} | {_rate(row)} | {row['successes']} of {row['attempts']} | {seeds} | {causes} | "
                   f"{paper or '-'} |")
    return out


def ablations(results: Path) -> list[str]:
    out = ["| single object, seen objects, test seeds 4-6 | success [95% CI] | attempts | failures |", "|---|---|---|---|"]
    for stem, label in ABLATIONS:
        d = load(results, stem)
        n = None if d is None else d.get("poses")
        poses = "" if d is None else f", {n} pose" + ("" if n == 1 else "s")
        row = "not run | | " if d is None else f"{_rate(d)} | {d['successes']} of {d['attempts']} | {_causes(d)}"
        out.append(f"| {label}{poses} | {row} |")
    return out


def per_object(results: Path, stem: str = "protocol_single_object") -> list[str]:
    d = load(results, stem)
    if d is None:
        return []
    names = [n for n in PAPER_NAMES if n in d["per_object"]]
    out = ["| | " + " | ".join(PAPER_NAMES[n] for n in names) + " | mean |", "|---" * (len(names) + 2) + "|",
           "| EDGS (paper, real robot) | " + " | ".join(f"{PAPER_SINGLE[n]:g}" for n in names) + " | 96.6 |",
           "| **ours, the protocol** | " + " | ".join(f"{100 * d['per_object'][n]['success_rate']:.0f}" for n in names)
           + f" | **{100 * d['success_rate']:.1f}** |",
           "| attempts | " + " | ".join(str(d["per_object"][n]["attempts"]) for n in names) + f" | {d['attempts']} |",
           "| failures | " + " | ".join(_causes(d["per_object"][n]) for n in names) + " | |"]
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    for title, lines in (("headline", headline(args.results)), ("ablations", ablations(args.results)),
                         ("single object per object", per_object(args.results))):
        print(f"\n<!-- {title} -->")
        print("\n".join(lines))


if __name__ == "__main__":
    main()
