"""A literal, full-grid implementation of the paper's searcher, for validation and benchmarks.

Every scan updates all ``C`` cells with eqs. (2)-(3) in probability form; every candidate's
reward is eq. (4) summed over all ``C`` cells with the posterior maps ``P⁺``, ``P⁻`` written
out; ``Pd`` and ``Pfa`` are recomputed from the distances each time. It draws its random
numbers exactly as :class:`swarm.world.World` does (same seed layout, same sensor, same
candidate draws), so for a seed both follow the same mission unless rounding flips a decision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.arrays import BoolArray, FloatArray
from swarm.gain import best_candidate
from swarm.params import SearchParams
from swarm.policies import exponential_lengths, jump_candidates
from swarm.sensor import Cell, Sensor, SensorStreams


def _pd_pfa(params: SearchParams, position: Cell) -> tuple[FloatArray, FloatArray]:
    b = params.b
    x, y = np.meshgrid(np.arange(b), np.arange(b), indexing="ij")
    r: FloatArray = params.R0 * np.hypot(x - position[0], y - position[1])
    pd = np.exp(-r / params.a)
    pfa = np.where(r <= params.sensing_radius + 1e-9, params.pfa_inside, params.pfa_outside)
    lo, hi = params.clamp, 1.0 - params.clamp
    return np.clip(pd, lo, hi), np.clip(pfa, lo, hi)


def _h(p: FloatArray) -> FloatArray:
    p = np.clip(p, 1e-300, 1.0)
    q = np.clip(1.0 - p, 1e-300, 1.0)
    return -(p * np.log2(p) + q * np.log2(q))


def literal_update(params: SearchParams, p: FloatArray, position: Cell, detected: BoolArray) -> FloatArray:
    """Eqs. (2)-(3) over the whole grid; ``detected`` is a boolean ``(b, b)`` mask."""
    pd, pfa = _pd_pfa(params, position)
    miss = (1 - pd) * p / ((1 - pd) * p + (1 - pfa) * (1 - p))
    hit = pd * p / (pd * p + pfa * (1 - p))
    return np.where(detected, hit, miss)


def literal_gain(params: SearchParams, p: FloatArray, position: Cell) -> float:
    """Eq. (4): ``H - E[H⁺]`` in bits for a scan from ``position``, over all cells."""
    pd, pfa = _pd_pfa(params, position)
    q = pd * p + pfa * (1 - p)
    p_hit = pd * p / q
    p_miss = (1 - pd) * p / (1 - q)
    return float((_h(p) - q * _h(p_hit) - (1 - q) * _h(p_miss)).sum()) / params.C


@dataclass(frozen=True)
class ReferenceResult:
    search_time: float
    declared: bool
    declared_cell: Cell | None
    scans: int
    flights: int


def reference_run(params: SearchParams, seed: int, target: Cell) -> ReferenceResult:
    """One mission of the paper's strategy, computed literally over the full grid."""
    scenario, stream = np.random.SeedSequence(seed).spawn(2)
    scenario_rng = np.random.default_rng(scenario)
    x0, y0 = scenario_rng.integers(0, params.b, size=2)
    position: Cell = (int(x0), int(y0))
    sensor_seed, policy_seed = stream.spawn(2)
    sensor_rng, policy_rng = SensorStreams.from_seed(sensor_seed), np.random.default_rng(policy_seed)
    sensor = Sensor(params)
    p = np.full((params.b, params.b), 0.5)
    now, scans, flights = 0.0, 0, 0
    n = round(params.n)
    while True:
        count = min(n, math.floor((params.t_max - now) / params.tau0 + 1e-9))
        report = sensor.sample(sensor_rng, position, target, count)
        for k in range(count):
            detected = np.zeros((params.b, params.b), dtype=bool)
            cells = report.cells[report.scan == k]
            detected[cells[:, 0], cells[:, 1]] = True
            p = literal_update(params, p, position, detected)
            now += params.tau0
            scans += 1
            if p.max() >= 1 - params.eps:
                cell = divmod(int(np.argmax(p)), params.b)
                return ReferenceResult(now, True, cell, scans, flights)
        if count < n:
            return ReferenceResult(params.t_max, False, None, scans, flights)
        if p.max() >= params.zeta:
            suspect = divmod(int(np.argmax(p)), params.b)
            if suspect != position:
                now += params.R0 * math.dist(position, suspect) / params.v0
                if now > params.t_max:
                    return ReferenceResult(params.t_max, False, None, scans, flights)
                position = suspect
            continue
        cands = jump_candidates(policy_rng, params, position, exponential_lengths(params), params.A)
        gains = [literal_gain(params, p, (int(c[0]), int(c[1]))) for c in cands]
        # a tie within the rounding of a sum over the b² cells goes to the first candidate, as in the policy
        best = cands[best_candidate(gains, 8.0 * params.b**2 * float(np.finfo(np.float64).eps) / params.C)]
        now += params.R0 * math.dist(position, best) / params.V0
        if now > params.t_max:
            return ReferenceResult(params.t_max, False, None, scans, flights)
        position = (int(best[0]), int(best[1]))
        flights += 1
