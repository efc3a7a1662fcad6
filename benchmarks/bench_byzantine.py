"""The simulator's liars at Monte Carlo scale: each strategy against the honest team on the same seeds.

    python benchmarks/bench_byzantine.py [--drones 8] [--runs 300] [--strategies S ...] [--undefended] [--json]

Runs ``swarm-search swarm-mc --drones N --runs R --out DIR`` for the honest team with one declarer (the
simulator's default) and with two (``--declarers 2``: the confirmation and trust rules, design §7.1), then
``--byzantine 1 --byzantine-strategy S`` for each strategy (whose default is two declarers), seeds ``0 .. R-1``
for all. Per row: found and correct with its Wilson 95 % interval, the mean search time with its 95 % interval,
and the mean search time over the honest two-declarer team's on the same seeds (paired bootstrap 95 %
interval). ``--undefended`` adds each strategy with ``--declarers 1`` (what a liar does without the rules).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from envs.byzantine import STRATEGIES
from swarm.stats import mean_ci, paired_ratio_ci, wilson

SCRIPT = Path(sys.executable).parent / "swarm-search"


def runs(drones: int, count: int, folder: Path, name: str, *flags: str) -> list[dict[str, str]]:
    """The per-run rows of one ``swarm-mc``."""
    out = folder / name
    argv = [str(SCRIPT), "swarm-mc", "--drones", str(drones), "--runs", str(count), "--no-progress"]
    subprocess.run([*argv, "--out", str(out), *flags], check=True, capture_output=True, text=True)
    with (out / "runs.csv").open() as file:
        return list(csv.DictReader(file))


def row(name: str, rows: list[dict[str, str]], honest: np.ndarray | None) -> dict[str, Any]:
    times = np.array([float(r["search_time"]) for r in rows])
    correct = sum(int(r["correct"]) for r in rows)
    mean = mean_ci(times)
    out: dict[str, Any] = {
        "row": name,
        "runs": len(rows),
        "correct": correct,
        "correct_wilson95": wilson(correct, len(rows)),
        "mean_search_time": mean.mean,
        "mean_search_time_ci95": [mean.low, mean.high],
    }
    if honest is not None and len(honest) == len(times):
        out["over_honest"] = paired_ratio_ci(times, honest)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drones", type=int, default=8)
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--strategies", nargs="+", choices=STRATEGIES, default=list(STRATEGIES))
    parser.add_argument("--undefended", action="store_true", help="also each strategy with --declarers 1")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    table = []
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        one = runs(args.drones, args.runs, folder, "honest_d1")
        two = runs(args.drones, args.runs, folder, "honest_d2", "--declarers", "2")
        honest = np.array([float(r["search_time"]) for r in two])
        table.append(row("honest, --declarers 1", one, None))
        table.append(row("honest, --declarers 2", two, None))
        table[-1]["over_declarers_1"] = paired_ratio_ci(honest, np.array([float(r["search_time"]) for r in one]))
        for strategy in args.strategies:
            liar = ["--byzantine", "1", "--byzantine-strategy", strategy]
            table.append(row(strategy, runs(args.drones, args.runs, folder, strategy, *liar), honest))
            if args.undefended:
                rows = runs(args.drones, args.runs, folder, f"undefended_{strategy}", *liar, "--declarers", "1")
                table.append(row(f"{strategy}, --declarers 1", rows, honest))
    if args.json:
        print(json.dumps({"benchmark": "byzantine", "drones": args.drones, "runs": args.runs, "rows": table}))
        return
    for entry in table:
        low, high = entry["correct_wilson95"]
        ratio = entry.get("over_honest") or entry.get("over_declarers_1")
        shown = "" if ratio is None else f"  ratio {ratio[0]:.3f} [{ratio[1]:.3f}, {ratio[2]:.3f}]"
        mean, (mlow, mhigh) = entry["mean_search_time"], entry["mean_search_time_ci95"]
        print(
            f"{entry['row']:<32} correct {entry['correct']}/{entry['runs']} [{100 * low:.1f}, {100 * high:.1f}] %  "
            f"mean T {mean:.1f} [{mlow:.1f}, {mhigh:.1f}]{shown}"
        )


if __name__ == "__main__":
    main()
