"""Paired Monte Carlo comparison of the paper's strategy with the baselines.

Every policy sees the same seeds (targets, starts, sensor noise streams), so the differences are
measured on paired runs.

    python examples/compare_policies.py --runs 200
"""

from __future__ import annotations

import argparse

from swarm import PAPER_TARGET, Scenario, SearchParams, monte_carlo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--a", type=float, default=3.0)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--policies", nargs="+", default=["intermittent", "random", "levy", "sweep", "infotaxis"])
    args = parser.parse_args()

    params = SearchParams(a=args.a)
    print(f"{'policy':<14}{'mean':>9}{'95% CI':>20}{'declared':>10}{'correct':>10}")
    for policy in args.policies:
        scenario = Scenario(params=params, policy=policy, target=PAPER_TARGET)
        s = monte_carlo(scenario, args.runs, workers=args.workers).summary()
        lo, hi = s["mean_search_time_ci95"]
        print(
            f"{policy:<14}{s['mean_search_time']:>9.1f}{f'[{lo:.1f}, {hi:.1f}]':>20}"
            f"{100 * s['declared_rate']:>9.1f}%{100 * s['correct_rate']:>9.1f}%"
        )


if __name__ == "__main__":
    main()
