"""One search with the paper's strategy: print what happened and draw it.

python examples/single_search.py --seed 4 --out single_search.png
"""

from __future__ import annotations

import argparse

from swarm import PAPER_TARGET, SearchParams, World
from swarm.cli.plots import plot_run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--a", type=float, default=3.0, help="sensor range constant")
    parser.add_argument("--out", default="single_search.png", help="figure to write")
    args = parser.parse_args()

    params = SearchParams(a=args.a)
    result = World(params, seed=args.seed, target=PAPER_TARGET, keep_maps=True).run()
    log = result.drones[0]
    print(f"target {result.target}, start {log.start}")
    print(
        f"declared {result.declared_cell} at t = {result.search_time:.1f} ({'correct' if result.correct else 'wrong'})"
    )
    print(f"{log.scans} scans, {log.flights} flights, {log.surface_moves} surface moves")
    plot_run(result, params, args.out)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
