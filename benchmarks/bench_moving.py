"""Benchmark of the filter's prediction step: a moving target searched with a static and a predicting filter.

    python benchmarks/bench_moving.py                 # human-readable
    python benchmarks/bench_moving.py --json          # one JSON line
    python benchmarks/bench_moving.py --profile       # where the predicting filter spends its time

The target diffuses (``--target-D``, default 0.05 cells²/a.u.) from the paper's cell (35, 60) at the paper's
parameters (a = 3, b = 100). For ``--seeds`` seeds, the same mission (same seed: same start, same walk of
the target, same sensor noise streams) is run with the static filter (``filter_D = 0``) and with the
predicting one (``filter_D = --filter-D``), in this process, alternately, ``--rounds`` times each. Per
seed: the median time of each; their ratio is the predicting filter's cost per mission relative to the
static filter's; the summary is the median ratio over the seeds (target: at most 2), and the ratio of the
total times. A mission's time depends on how long it searches, so the outcomes are reported too.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import statistics
import time

from swarm.params import SearchParams
from swarm.world import PAPER_TARGET, SearchResult, World


def _run(params: SearchParams, seed: int) -> tuple[float, SearchResult]:
    start = time.perf_counter()
    result = World(params, seed=seed, target=PAPER_TARGET, record=False).run()
    return time.perf_counter() - start, result


def compare(static: SearchParams, predicting: SearchParams, seeds: list[int], rounds: int) -> dict[str, object]:
    """Median time per mission of each filter, alternated per seed (the order swapped every round)."""
    per_seed = []
    for seed in seeds:
        times: dict[str, list[float]] = {"static": [], "predicting": []}
        outcomes: dict[str, SearchResult] = {}
        for r in range(rounds):
            order = ("static", "predicting") if r % 2 == 0 else ("predicting", "static")
            for name in order:
                seconds, outcomes[name] = _run(static if name == "static" else predicting, seed)
                times[name].append(seconds)
        s_ms, p_ms = (1e3 * statistics.median(times[name]) for name in ("static", "predicting"))
        per_seed.append(
            {
                "seed": seed,
                "static_ms": s_ms,
                "predicting_ms": p_ms,
                "ratio": p_ms / s_ms,
                "static_t": outcomes["static"].search_time,
                "predicting_t": outcomes["predicting"].search_time,
                "static_correct": outcomes["static"].correct,
                "predicting_correct": outcomes["predicting"].correct,
                "static_scans": outcomes["static"].drones[0].scans,
                "predicting_scans": outcomes["predicting"].drones[0].scans,
            }
        )

    def total(key: str) -> float:
        return float(sum(row[key] for row in per_seed))  # type: ignore[misc]

    return {
        "median_ratio": statistics.median(row["ratio"] for row in per_seed),  # type: ignore[misc]
        "total_ratio": total("predicting_ms") / total("static_ms"),
        "static_ms_per_mission": total("static_ms") / len(seeds),
        "predicting_ms_per_mission": total("predicting_ms") / len(seeds),
        "static_us_per_scan": 1e3 * total("static_ms") / total("static_scans"),
        "predicting_us_per_scan": 1e3 * total("predicting_ms") / total("predicting_scans"),
        "static_correct": f"{int(total('static_correct'))}/{len(seeds)}",
        "predicting_correct": f"{int(total('predicting_correct'))}/{len(seeds)}",
        "per_seed": per_seed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20, help="seeds timed (default: 20)")
    parser.add_argument("--rounds", type=int, default=3, help="timings per seed and filter (default: 3)")
    parser.add_argument("--target-D", type=float, default=0.05, help="the target's D (default: 0.05)")
    parser.add_argument("--filter-D", type=float, default=0.05, help="the predicting filter's D (default: 0.05)")
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    parser.add_argument("--profile", action="store_true", help="profile 5 missions of the predicting filter instead")
    args = parser.parse_args()
    static = SearchParams(target_D=args.target_D)
    predicting = static.with_(filter_D=args.filter_D)

    if args.profile:
        profile = cProfile.Profile()
        profile.runcall(lambda: [_run(predicting, seed) for seed in range(5)])
        pstats.Stats(profile).sort_stats("tottime").print_stats(20)
        return

    out = {
        "benchmark": "moving",
        "target_D": args.target_D,
        "filter_D": args.filter_D,
        "seeds": args.seeds,
        "rounds": args.rounds,
        **compare(static, predicting, list(range(args.seeds)), args.rounds),
    }
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"target_D = {args.target_D:g}: predicting filter (filter_D = {args.filter_D:g}) vs static, "
        f"{args.seeds} seeds x {args.rounds} rounds"
    )
    print(
        f"median time ratio per mission {out['median_ratio']:.2f} (target <= 2), total {out['total_ratio']:.2f}; "
        f"{out['static_ms_per_mission']:.1f} vs {out['predicting_ms_per_mission']:.1f} ms per mission, "
        f"{out['static_us_per_scan']:.0f} vs {out['predicting_us_per_scan']:.0f} us per scan; "
        f"correct {out['static_correct']} vs {out['predicting_correct']}"
    )
    for row in out["per_seed"]:  # type: ignore[attr-defined]
        print(
            f"  seed {row['seed']}: static {row['static_ms']:.1f} ms (t = {row['static_t']:.0f}), "
            f"predicting {row['predicting_ms']:.1f} ms (t = {row['predicting_t']:.0f}), ratio {row['ratio']:.2f}"
        )


if __name__ == "__main__":
    main()
