"""Benchmark of the searcher: Monte Carlo throughput and speed-up over the literal reference.

    python benchmarks/bench_search.py                 # human-readable
    python benchmarks/bench_search.py --json          # one JSON line
    python benchmarks/bench_search.py --profile       # where one process spends its time

1. ``runs_per_second``: the default Monte Carlo (paper parameters, a = 3, target (35,60), random
   start) over ``--workers`` processes (default: all cores), ``--runs`` runs.
2. ``speedup_vs_literal``: for ``--ref-seeds`` seeds, one run by :class:`swarm.world.World` and
   the same run by the literal full-grid implementation (:mod:`swarm.reference`), timed
   alternately in this process, ``--repeats`` times each; the ratio of the medians per seed and
   the median over seeds. Both implementations draw the same random numbers, so the script also
   reports whether they reached the same outcome.
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import json
import pstats
import statistics
import time

from swarm.montecarlo import Scenario, default_workers, monte_carlo
from swarm.params import SearchParams
from swarm.reference import reference_run
from swarm.world import PAPER_TARGET, SearchResult, World


def _timed(fn) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    start = time.perf_counter()
    value = fn()
    return time.perf_counter() - start, value


def _world_run(params: SearchParams, seed: int) -> SearchResult:
    return World(params, seed=seed, target=PAPER_TARGET, record=False).run()


def speedup(params: SearchParams, seeds: list[int], repeats: int) -> dict[str, object]:
    """Median time per run of World and of the literal reference, alternated, per seed."""
    per_seed = []
    agree = 0
    for seed in seeds:
        fast, slow = [], []
        world_run = functools.partial(_world_run, params, seed)
        literal_run = functools.partial(reference_run, params, seed, PAPER_TARGET)
        for _ in range(repeats):
            t, ours = _timed(world_run)
            fast.append(t)
            t, literal = _timed(literal_run)
            slow.append(t)
        same = ours.search_time == literal.search_time and ours.declared_cell == literal.declared_cell  # type: ignore[attr-defined]
        agree += int(same)
        per_seed.append(
            {
                "seed": seed,
                "search_time": ours.search_time,  # type: ignore[attr-defined]
                "world_ms": 1e3 * statistics.median(fast),
                "literal_ms": 1e3 * statistics.median(slow),
                "ratio": statistics.median(slow) / statistics.median(fast),
                "same_outcome": same,
            }
        )
    return {
        "speedup_vs_literal": statistics.median(r["ratio"] for r in per_seed),
        "same_outcome": f"{agree}/{len(seeds)}",
        "per_seed": per_seed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=400, help="Monte Carlo runs (default: 400)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--ref-seeds", type=int, default=6, help="seeds timed against the reference (default: 6)")
    parser.add_argument("--repeats", type=int, default=3, help="timings per seed and implementation (default: 3)")
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    parser.add_argument("--profile", action="store_true", help="profile 50 serial runs instead")
    args = parser.parse_args()
    params = SearchParams()

    if args.profile:
        profile = cProfile.Profile()
        profile.runcall(lambda: [World(params, seed=s, target=PAPER_TARGET, record=False).run() for s in range(50)])
        pstats.Stats(profile).sort_stats("tottime").print_stats(20)
        return

    workers = args.workers or default_workers()
    scenario = Scenario(params=params, target=PAPER_TARGET)
    serial = monte_carlo(scenario, max(args.runs // 4, 20), workers=1)
    pooled = monte_carlo(scenario, args.runs, workers=workers)
    ref = speedup(params, list(range(args.ref_seeds)), args.repeats)
    out = {
        "benchmark": "search",
        "runs": args.runs,
        "workers": workers,
        "runs_per_second": pooled.summary()["runs_per_second"],
        "runs_per_second_one_worker": serial.summary()["runs_per_second"],
        "mean_search_time": pooled.summary()["mean_search_time"],
        **ref,
    }
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"Monte Carlo: {out['runs_per_second']:.1f} runs/s on {workers} workers ({args.runs} runs), "
        f"{out['runs_per_second_one_worker']:.1f} runs/s on one"
    )
    print(
        f"World vs literal full-grid reference: median speed-up {out['speedup_vs_literal']:.1f}x, "
        f"same outcome {out['same_outcome']}"
    )
    for row in ref["per_seed"]:  # type: ignore[union-attr]
        print(
            f"  seed {row['seed']}: t = {row['search_time']:.1f}, World {row['world_ms']:.1f} ms, "
            f"literal {row['literal_ms']:.1f} ms, ratio {row['ratio']:.1f}, same {row['same_outcome']}"
        )


if __name__ == "__main__":
    main()
