"""Missions of processes with a liar beside the honest drones: each strategy of ``comms/processes/liar.py``.

    python benchmarks/bench_liars.py [--drones 4 8] [--missions 5] [--strategies S ...] [--declarers 2] [--json]

For each team size N and each strategy S, runs ``swarm-search launch --drones N --byzantine 1
--byzantine-strategy S --declarers D --seed s --key-file K --json`` for ``s = 0 .. missions-1`` (real processes
on loopback, a fresh key, fresh identities per mission: launch issues them) and counts, per strategy and over
all: the missions found and correct (with the Wilson 95 % interval), the honest agents' crashes (an exit code
other than 0), the hangs (launch's own timeout, or a mission without the world's status), and the missions a
liar's declaration ended (the world's ``declared_by`` is the liar). Also the mean search time of the found
ones, and what the honest drones rejected (the liar's forgeries that did not check).
"""

from __future__ import annotations

import argparse
import json
import secrets
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from comms.processes.liar import STRATEGIES
from swarm.stats import wilson

SCRIPT = Path(sys.executable).parent / "swarm-search"


def mission(
    drones: int, strategy: str, seed: int, declarers: int, key_file: Path, timeout: float, flags: list[str]
) -> dict[str, Any]:
    """One launched mission's outcome, as this benchmark counts it."""
    argv = [str(SCRIPT), "launch", "--drones", str(drones), "--byzantine", "1", "--byzantine-strategy", strategy]
    argv += flags
    argv += ["--declarers", str(declarers), "--seed", str(seed), "--key-file", str(key_file), "--json", "--quiet"]
    argv += ["--timeout", str(timeout)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=timeout + 60)
    try:
        report = json.loads(done.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return {"seed": seed, "correct": False, "hang": True, "crashes": 0, "liar_decided": False, "error": done.stderr}
    honest_codes = report["exit_codes"][1 : 1 + drones]
    liar = drones
    return {
        "seed": seed,
        "correct": bool(report.get("found") and report.get("correct")),
        "search_time": report.get("search_time"),
        "hang": not report.get("ok") or "kind" not in report,
        "crashes": sum(code not in (0, None) for code in honest_codes),
        "liar_decided": report.get("declared_by") == liar,
        "rejected": sum(int(d.get("rejected", 0)) for d in report["drones"][:drones]),
        "replies_rejected": sum(int(d.get("replies_rejected", 0)) for d in report["drones"][:drones]),
        "world_rejected": int(report.get("rejected") or 0),
        "excluded": sum(liar in d.get("excluded", ()) for d in report["drones"][:drones]),
        "forged": report["drones"][liar].get("forged"),
        "error": report.get("error"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drones", type=int, nargs="+", default=[4, 8])
    parser.add_argument("--missions", type=int, default=5)
    parser.add_argument("--strategies", nargs="+", choices=STRATEGIES, default=list(STRATEGIES))
    parser.add_argument("--declarers", type=int, default=2)
    parser.add_argument("--timeout", type=float, default=240.0, help="per mission, seconds")
    parser.add_argument(
        "--no-identities", action="store_true", help="launch --no-identities: the mission's key alone authenticates"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    rows = []
    with tempfile.TemporaryDirectory() as folder:
        key_file = Path(folder) / "mission.key"
        key_file.write_bytes(secrets.token_bytes(32))
        flags = ["--no-identities"] if args.no_identities else []
        for drones in args.drones:
            for strategy in args.strategies:
                runs = [
                    mission(drones, strategy, seed, args.declarers, key_file, args.timeout, flags)
                    for seed in range(args.missions)
                ]
                times = [run["search_time"] for run in runs if run["correct"]]
                correct = sum(run["correct"] for run in runs)
                row = {
                    "drones": drones,
                    "strategy": strategy,
                    "missions": len(runs),
                    "correct": correct,
                    "correct_wilson95": wilson(correct, len(runs)),
                    "crashes": sum(run["crashes"] for run in runs),
                    "hangs": sum(run["hang"] for run in runs),
                    "liar_decided": sum(run["liar_decided"] for run in runs),
                    "mean_search_time": statistics.mean(times) if times else None,
                    "rejected_by_honest": sum(run.get("rejected", 0) for run in runs),
                    "replies_rejected": sum(run.get("replies_rejected", 0) for run in runs),
                    "world_rejected": sum(run.get("world_rejected", 0) for run in runs),
                    "liar_excluded_by": sum(run.get("excluded", 0) for run in runs),
                    "forged": sum(run.get("forged") or 0 for run in runs),
                    "errors": [run["error"] for run in runs if run.get("error")],
                }
                rows.append(row)
                if not args.json:
                    low, high = row["correct_wilson95"]
                    print(
                        f"N={drones:<2} {strategy:<18} correct {correct}/{len(runs)} [{low:.2f}, {high:.2f}]  "
                        f"crashes {row['crashes']}  hangs {row['hangs']}  liar decided {row['liar_decided']}  "
                        f"rejected: drones {row['rejected_by_honest']}, replies {row['replies_rejected']}, world "
                        f"{row['world_rejected']}  liar excluded by {row['liar_excluded_by']}  forged {row['forged']}",
                        flush=True,
                    )
    total = sum(row["missions"] for row in rows)
    correct = sum(row["correct"] for row in rows)
    summary = {
        "declarers": args.declarers,
        "identities": not args.no_identities,
        "missions": total,
        "correct": correct,
        "correct_rate": correct / total if total else None,
        "correct_wilson95": wilson(correct, total),
        "crashes": sum(row["crashes"] for row in rows),
        "hangs": sum(row["hangs"] for row in rows),
        "liar_decided": sum(row["liar_decided"] for row in rows),
        "rows": rows,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        low, high = summary["correct_wilson95"]
        print(
            f"all: correct {correct}/{total} [{low:.3f}, {high:.3f}]  crashes {summary['crashes']}  "
            f"hangs {summary['hangs']}  liar decided {summary['liar_decided']}"
        )


if __name__ == "__main__":
    main()
