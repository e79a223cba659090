"""Where a finished study's wall time went: trial seconds, steps and milliseconds a step per method.

    python scripts/study_wall.py out/study          # the table README's "The full study's wall time" quotes
    python scripts/study_wall.py out/study --json out/study_wall.json

Reads ``trials.csv`` (each trial's ``steps``) and ``trial_wall_times.csv`` (each trial's wall
seconds in its worker) that ``hitld study`` writes, and ``study.json``'s ``wall_s`` and
``simulated_s``. The trial seconds add up the workers' time, so on 2 workers they are about twice
the study's wall time.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path


def split(study: Path) -> dict[str, object]:
    """Per method: trials, trial wall seconds, steps and ms a step; with the study's totals."""
    for name in ("trials.csv", "trial_wall_times.csv", "study.json"):
        if not (study / name).is_file():
            raise SystemExit(f"{study / name} not found: is {study} the --out of a finished `hitld study`?")
    key = ("participant", "task", "method", "trial")
    with open(study / "trials.csv", newline="") as f:
        steps = {tuple(r[k] for k in key): int(r["steps"]) for r in csv.DictReader(f)}
    methods: dict[str, dict[str, float]] = defaultdict(lambda: {"trials": 0, "wall_s": 0.0, "steps": 0})
    with open(study / "trial_wall_times.csv", newline="") as f:
        for row in csv.DictReader(f):
            cell = methods[row["method"]]
            cell["trials"] += 1
            cell["wall_s"] += float(row["wall_s"])
            cell["steps"] += steps[tuple(row[k] for k in key)]
    for cell in methods.values():
        cell["ms_per_step"] = 1000.0 * cell["wall_s"] / max(cell["steps"], 1)
    info = json.loads((study / "study.json").read_text())
    return {
        "wall_s": info["wall_s"],
        "simulated_s": info["simulated_s"],
        "trial_wall_s": sum(c["wall_s"] for c in methods.values()),
        "methods": dict(methods),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", type=Path, help="a finished study's --out folder")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args(argv)
    result = split(args.study)
    print(
        f"study wall {result['wall_s']:.1f} s, simulated {result['simulated_s'] / 3600:.2f} h, "
        f"trial wall {result['trial_wall_s']:.0f} s"
    )
    print(f"{'method':<10} {'trials':>6} {'wall (s)':>9} {'steps':>9} {'ms/step':>8}")
    for method, cell in result["methods"].items():
        print(
            f"{method:<10} {cell['trials']:>6} {cell['wall_s']:>9.0f} {cell['steps']:>9,} "
            f"{cell['ms_per_step']:>8.2f}"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
