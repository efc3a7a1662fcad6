"""Monte Carlo evaluation over a process pool, with common random numbers.

Run ``i`` uses seed ``base_seed + i`` whatever the policy or the parameters, so two
configurations evaluated with the same seeds see the same targets, starts and sensor noise
streams: their difference is measured on paired runs.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeAlias

import numpy as np

from swarm.arrays import FloatArray
from swarm.params import SearchParams
from swarm.policies import PolicyKwargs
from swarm.sensor import Cell
from swarm.stats import mean_ci, wilson
from swarm.world import World

Row: TypeAlias = dict[str, float]
"""One run's flat result record (a line of ``runs.csv``): numbers by column, counts and flags as ints."""
JSONObject: TypeAlias = dict[str, Any]
"""A JSON object (a summary, a configuration's description): values of any JSON type."""


class RunSpec(Protocol):
    """What a Monte Carlo runs: one mission per seed, described for the summary."""

    # Read-only, so that frozen dataclasses (Scenario, envs' SwarmScenario) satisfy the protocol.
    @property
    def params(self) -> SearchParams:
        """The missions' parameters (the summary records them)."""
        ...

    def run(self, seed: int) -> Row:
        """One mission with ``seed``; its flat result row."""
        ...

    def describe(self) -> JSONObject:
        """What the summary says about the configuration (policy, drones, target, ...)."""
        ...


@dataclass(frozen=True)
class Scenario:
    """What a Monte Carlo evaluates: parameters, policy, number of drones and target."""

    params: SearchParams = field(default_factory=SearchParams)
    policy: str = "intermittent"
    policy_kwargs: PolicyKwargs = field(default_factory=dict)
    n_drones: int = 1
    target: Cell | None = None
    """Fixed target cell, or ``None`` for a uniformly random one per run."""

    def run(self, seed: int) -> Row:
        """One mission with ``seed``; its flat result row."""
        world = World(
            self.params,
            seed=seed,
            n_drones=self.n_drones,
            policy=self.policy,
            policy_kwargs=self.policy_kwargs,
            target=self.target,
            record=False,
        )
        return world.run().row()

    def describe(self) -> JSONObject:
        return {
            "policy": self.policy,
            "policy_kwargs": self.policy_kwargs,
            "n_drones": self.n_drones,
            "target": list(self.target) if self.target else "random",
        }


def _run_chunk(args: tuple[RunSpec, list[int]]) -> list[Row]:
    scenario, seeds = args
    return [scenario.run(seed) for seed in seeds]


def default_workers() -> int:
    """Worker processes by default: every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def iterate_runs(scenario: RunSpec, runs: int, base_seed: int = 0, workers: int | None = None) -> Iterator[Row]:
    """Result rows of runs ``base_seed .. base_seed + runs - 1``, in seed order."""
    if runs < 1:
        raise ValueError(f"runs={runs!r} is out of range: runs must be >= 1")
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers={workers!r} is out of range: workers must be >= 1")
    seeds = list(range(base_seed, base_seed + runs))
    if workers == 1:
        for seed in seeds:
            yield scenario.run(seed)
        return
    # Small chunks keep the progress bar live and the two cores evenly loaded with heavy tails.
    size = max(1, min(16, runs // (8 * workers)))
    chunks = [(scenario, seeds[i : i + size]) for i in range(0, runs, size)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for rows in pool.map(_run_chunk, chunks):
            yield from rows


@dataclass(frozen=True)
class MonteCarloResult:
    """Rows of all runs and their summary."""

    scenario: RunSpec
    rows: list[Row]
    wall_seconds: float
    workers: int
    base_seed: int

    def times(self, successful_only: bool = True) -> FloatArray:
        """Search times (of the runs that declared, by default)."""
        return np.array([r["search_time"] for r in self.rows if r["declared"] or not successful_only], dtype=np.float64)

    def summary(self) -> JSONObject:
        """Statistics with uncertainty: mean ± 95 % CI, median, p90, Wilson intervals."""
        n = len(self.rows)
        declared = sum(int(r["declared"]) for r in self.rows)
        correct = sum(int(r["correct"]) for r in self.rows)
        within = sum(int(r["within_one"]) for r in self.rows)
        times = self.times()
        ci = mean_ci(times)
        return {
            "runs": n,
            **self.scenario.describe(),
            "base_seed": self.base_seed,
            "success_rate": declared / n,
            "success_ci95": list(wilson(declared, n)),
            "correct_rate": correct / n,
            "correct_ci95": list(wilson(correct, n)),
            "within_one_rate": within / n,
            "within_one_ci95": list(wilson(within, n)),
            "mean_search_time": ci.mean,
            "mean_search_time_ci95": [ci.low, ci.high],
            "median_search_time": float(np.median(times)) if times.size else math.nan,
            "p90_search_time": float(np.percentile(times, 90)) if times.size else math.nan,
            "failures": {"timeout": n - declared, "wrong_cell": declared - correct},
            "mean_scans": float(np.mean([r["scans"] for r in self.rows])),
            "mean_flights": float(np.mean([r["flights"] for r in self.rows])),
            "mean_surface_moves": float(np.mean([r["surface_moves"] for r in self.rows])),
            "wall_seconds": self.wall_seconds,
            "workers": self.workers,
            "runs_per_second": n / self.wall_seconds if self.wall_seconds > 0 else math.inf,
            "params": self.scenario.params.to_dict(),
        }

    def write(self, out: str | Path) -> Path:
        """Write ``runs.csv`` (one row per run) and ``summary.json`` into ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        with (out / "runs.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(self.rows[0]))
            writer.writeheader()
            writer.writerows(self.rows)
        (out / "summary.json").write_text(json.dumps(self.summary(), indent=2) + "\n")
        return out


def monte_carlo(
    scenario: RunSpec,
    runs: int,
    base_seed: int = 0,
    workers: int | None = None,
    progress: bool | str = False,
) -> MonteCarloResult:
    """Run ``runs`` missions of ``scenario`` (seeds ``base_seed + i``) over ``workers`` processes.

    ``progress`` shows a tqdm bar (a string is used as its label).
    """
    if runs < 1:
        raise ValueError(f"runs={runs!r} is out of range: runs must be >= 1")
    workers = default_workers() if workers is None else workers
    start = time.perf_counter()
    rows: Iterable[Row] = iterate_runs(scenario, runs, base_seed, workers)
    if progress:
        from tqdm import tqdm

        label = progress if isinstance(progress, str) else str(scenario.describe().get("policy", "runs"))
        rows = tqdm(rows, total=runs, desc=label, unit="run", leave=False, dynamic_ncols=True)
    collected = list(rows)
    return MonteCarloResult(scenario, collected, time.perf_counter() - start, workers, base_seed)
