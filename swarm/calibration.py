"""Reliability tables: does a filter's posterior match the truth?

Among the cells to which a drone's map gives probability ``p``, a calibrated filter finds the target in a
fraction ``p`` of them. :func:`reliability` runs missions with targets drawn from the filter's own prior
(uniform over the cells, each drone starting at a uniform cell) and, takes one snapshot per run: drone 0's map
at its first decision after a time drawn uniformly, apart from the mission (a stopping time of what the drone
has seen, at which a posterior must hold as at any other). It bins every cell's probability and counts the
bins' cells that hold a target not yet found. A bin agrees with its truth when the mean probability of its cells
lies in the Wilson 95 % interval of the fraction that held a target; a table agrees when all its bins do at a
family-wise 95 % (Bonferroni over the bins). One snapshot per run keeps the runs
independent (two snapshots of one run are not: a target cell a near miss pushed down stays down); within a
snapshot at most one cell of a bin holds the one target, a negative dependence that makes the interval wider
than it need be, never narrower.

The paper's filter is not meant to pass: its prior ``P_0 = 1/2`` per cell stands for thousands of targets and
its ``Pfa`` for cells inside the disc is 253 times the sensor's; the exact filter (``preset exact``) is.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from swarm.arrays import FloatArray, IntArray
from swarm.params import SearchParams
from swarm.stats import wilson
from swarm.world import World

DEFAULT_EDGES: tuple[float, ...] = (0.0, 1e-5, 1e-4, 1e-3, 1e-2, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 0.99, 1.0)
"""Bin edges of probability: logarithmic below 0.1, where almost every cell of a one-target map lies, linear
above (the last bin holds ``p = 1``)."""


@dataclass(frozen=True)
class ReliabilityBin:
    """One bin of a reliability table."""

    low: float
    high: float
    cells: int
    """Cell-snapshots whose probability fell in ``[low, high)``."""
    mean_probability: float
    """Their mean probability (NaN for an empty bin)."""
    holding: int
    """How many of them held a target."""
    truth_low: float
    truth_high: float
    """The Wilson 95 % interval of ``holding / cells``."""

    @property
    def truth(self) -> float:
        """The fraction of the bin's cells that held a target (NaN for an empty bin)."""
        return self.holding / self.cells if self.cells else float("nan")

    @property
    def agrees(self) -> bool:
        """The mean probability lies in the Wilson 95 % interval of the truth (an empty bin agrees)."""
        return self.cells == 0 or self.truth_low <= self.mean_probability <= self.truth_high


@dataclass(frozen=True)
class ReliabilityTable:
    """The reliability of one filter over ``runs`` missions (:func:`reliability`)."""

    params: SearchParams
    runs: int
    drones: int
    snapshots: int
    """Maps binned: one per run that was still on at its snapshot's time."""
    bins: tuple[ReliabilityBin, ...]

    @property
    def outside(self) -> int:
        """The bins whose mean probability lies outside their truth's 95 % interval (a calibrated filter leaves
        about one in twenty of the non-empty bins outside)."""
        return sum(not b.agrees for b in self.bins)

    @property
    def agrees(self) -> bool:
        """Every bin agrees with its truth at a family-wise 95 %: each within its Wilson interval at
        ``1 - 0.05 / m`` for the ``m`` non-empty bins (Bonferroni), so that a calibrated filter passes 19 tables
        in 20 whatever the number of bins."""
        used = [b for b in self.bins if b.cells]
        if not used:
            return True
        z = NormalDist().inv_cdf(1.0 - 0.025 / len(used))
        for b in used:
            low, high = wilson(b.holding, b.cells, z)
            if not low <= b.mean_probability <= high:
                return False
        return True

    def to_dict(self) -> dict[str, object]:
        """A JSON-serialisable form."""
        return {
            "params": self.params.to_dict(),
            "runs": self.runs,
            "drones": self.drones,
            "snapshots": self.snapshots,
            "agrees": self.agrees,
            "outside_95": self.outside,
            "bins": [
                {
                    "low": b.low,
                    "high": b.high,
                    "cells": b.cells,
                    "mean_probability": None if b.cells == 0 else b.mean_probability,
                    "holding": b.holding,
                    "truth": None if b.cells == 0 else b.truth,
                    "truth_ci95": [b.truth_low, b.truth_high],
                    "agrees": b.agrees,
                }
                for b in self.bins
            ],
        }


class _Tally:
    def __init__(self, edges: Sequence[float]) -> None:
        self.edges = np.asarray(edges, dtype=float)
        if self.edges.ndim != 1 or self.edges.size < 2 or np.any(np.diff(self.edges) <= 0):
            raise ValueError(f"edges={list(edges)!r} is out of range: edges must be at least two increasing numbers")
        if self.edges[0] > 0.0 or self.edges[-1] < 1.0:
            raise ValueError(f"edges={list(edges)!r} is out of range: edges must cover [0, 1]")
        k = self.edges.size - 1
        self.cells = np.zeros(k, dtype=np.int64)
        self.sums = np.zeros(k)
        self.holding = np.zeros(k, dtype=np.int64)
        self.snapshots = 0

    def add(self, p: FloatArray, targets: Sequence[tuple[int, int]]) -> None:
        flat = p.reshape(-1)
        index: IntArray = np.clip(np.searchsorted(self.edges, flat, side="right") - 1, 0, self.cells.size - 1)
        self.cells += np.bincount(index, minlength=self.cells.size)
        self.sums += np.bincount(index, weights=flat, minlength=self.cells.size)
        for x, y in targets:
            self.holding[index[x * p.shape[1] + y]] += 1
        self.snapshots += 1

    def merge(self, other: _Tally) -> None:
        self.cells += other.cells
        self.sums += other.sums
        self.holding += other.holding
        self.snapshots += other.snapshots

    def bins(self) -> tuple[ReliabilityBin, ...]:
        out = []
        for k in range(self.cells.size):
            n, hits = int(self.cells[k]), int(self.holding[k])
            low, high = wilson(hits, n) if n else (0.0, 1.0)
            mean = float(self.sums[k] / n) if n else math.nan
            out.append(ReliabilityBin(float(self.edges[k]), float(self.edges[k + 1]), n, mean, hits, low, high))
        return tuple(out)


def _tally_runs(
    params: SearchParams, seeds: range, n_drones: int, edges: tuple[float, ...], policy: str, horizon: float
) -> _Tally:
    """The snapshots of the runs of ``seeds`` (:func:`reliability`)."""
    tally = _Tally(edges)
    for seed in seeds:
        world = World(params, seed=seed, n_drones=n_drones, policy=policy, record=False)
        # the snapshot's time, drawn apart from the mission's streams: a stopping time of the drone's own data
        when = float(np.random.default_rng(np.random.SeedSequence([seed, 0x5AFE])).uniform(0.0, horizon))
        mission = world.mission
        ready = mission.ready()
        while ready:
            if 0 in ready and mission.time >= when:
                targets = [cell for cell, found in zip(mission.targets, mission.found, strict=True) if found is None]
                tally.add(world.drones[0].threat_map.p, targets)
                break
            for i in ready:
                mission.submit(i, world.drones[i].decide(mission.time))
            ready = mission.advance()
    return tally


def reliability(
    params: SearchParams,
    runs: int,
    seed: int = 0,
    n_drones: int = 1,
    edges: Sequence[float] = DEFAULT_EDGES,
    policy: str = "intermittent",
    horizon: float = 600.0,
    workers: int = 1,
) -> ReliabilityTable:
    """The reliability table of ``params``' filter over ``runs`` missions of seeds ``seed, seed + 1, ...`` (targets
    and starts drawn uniformly), each giving drone 0's map at its first decision after a time drawn uniformly in
    ``[0, horizon]`` from its seed (a run over before it gives none), in ``workers`` processes (the same counts
    for any number, the means to rounding)."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs={runs!r} is out of range: runs must be an integer >= 1")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers={workers!r} is out of range: workers must be an integer >= 1")
    if not (isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon >= 0):
        raise ValueError(f"horizon={horizon!r} is out of range: horizon must be a finite number >= 0")
    tally = _Tally(edges)  # checks the edges before any work
    edges = tuple(float(e) for e in edges)
    chunks = [range(seed + k, seed + runs, workers) for k in range(min(workers, runs))]
    if len(chunks) == 1:
        parts = [_tally_runs(params, chunks[0], n_drones, edges, policy, horizon)]
    else:
        context = multiprocessing.get_context("forkserver" if os.name == "posix" else "spawn")
        with ProcessPoolExecutor(len(chunks), mp_context=context) as pool:
            futures = [pool.submit(_tally_runs, params, c, n_drones, edges, policy, horizon) for c in chunks]
            parts = [f.result() for f in futures]
    for part in parts:
        tally.merge(part)
    return ReliabilityTable(params, runs, n_drones, tally.snapshots, tally.bins())
