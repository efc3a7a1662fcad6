"""Evidence that must agree: the tests by which a drone excludes an origin whose claims its own scans contradict.

A drone fuses every origin's batches (:mod:`swarm.fusion`), and the mission's key says only that a batch comes
from a key holder: a broken or reprogrammed drone can claim anything. What a receiver can check is whether the
claims are *possible* given what its own scans established. With ``declarers > 1`` (the corroboration rules,
:attr:`swarm.params.SearchParams.declarers`) it does so at every cell where its own evidence is decisive,
``|E_own(c)| >= Λ`` with ``Λ = logit(1 - ε) + ln b²`` (:func:`decisive_evidence`): when the filter is the
sensor's exact likelihood (``--preset exact``), Ville's inequality bounds the chance that its own scans' likelihood
ratio ever exceeds ``e^Λ`` at a cell where it is wrong by ``e^-Λ``, so at any of the ``b²`` cells by ``ε`` (the
paper's filter is not the sensor's likelihood, and its own evidence carries no such bound):

- **detections where it saw nothing** (``E_own(c) <= -Λ``): if ``c`` holds no target, an honest origin's reports
  of ``c`` are false alarms, each scan whose disc covers ``c`` reporting it with the sensor's probability
  ``q = 1 - exp(-λ/N_disc)``. An origin that reported ``c`` ``k`` times in ``n`` such scans did so with
  probability ``P(Bin(n, q) >= k) <= C(n, k) q^k`` (the union bound over the ``k``-subsets of its scans);
- **misses where it detected** (``E_own(c) >= Λ``): if ``c`` holds the target, an origin's batch of ``n`` scans
  at distance ``r`` reports ``c`` ``k`` times with probability ``Bin(k; n, Pd(r))``, the product over its
  batches being the chance of all its reports of ``c``; zero for a miss at ``Pd = 1``;
- **a batch the sensor cannot produce**, tested on arrival with no scan of the receiver's own: ``n`` scans from
  one cell report a Poisson-binomial number ``F`` of false alarms with mean ``μ = n q D`` (``D`` the disc's cells
  on the grid), and besides at most ``n`` detections of each of the ``K`` targets. Fewer false alarms beyond the
  ``K`` most reported cells (which may hold the targets) than ``μ`` allows (``P(F <= k) <= e^{-μ} (eμ/k)^k``,
  Chernoff), more reports than ``μ + nK`` allows, or a cell beyond those ``K`` reported more often than false
  alarms allow (``C(n, k) q^k``): the batch is forged (:func:`batch_log_chance`). At the paper's parameters 1000
  scans whose only reports are of one cell happen with probability below ``e^-23``; 65535 scans without a
  report, ``e^-2988``.

The origin is excluded once any chance is below ``α / b²`` (:data:`EXCLUSION_ALPHA`, ``α = 10^-6``): each test
excludes an honest origin (where the receiver's own verdict is right) with probability at most ``α / b²``, so
that ``b²`` tests of one receiver do with at most ``α``. Its evidence is then taken out of the map
(log-likelihood ratios add, so they subtract exactly) and nothing more of it is taken. The tests use the
simulated sensor's true ``Pd`` and ``q``; they hold for static targets only (a moving target makes old evidence
stale), and are off for moving ones.

When everyone is honest nothing is excluded but with probability ``α`` plus that of the receiver's own scans
being wrong at ``Λ`` (``ε``), and the fusion is the exact sum it was (the 1e-9 test of tests/test_fusion.py).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Final

import numpy as np

from swarm.params import SearchParams
from swarm.sensor import Cell, detection_probability

EXCLUSION_ALPHA: Final = 1e-6
"""The chance per receiver, origin and mission that a test excludes an honest origin at a cell whose verdict the
receiver's own scans got right."""


def corroborating(params: SearchParams) -> bool:
    """Whether the corroboration rules apply: ``declarers > 1`` and static targets."""
    return params.declarers > 1 and not params.target_moves


def decisive_evidence(params: SearchParams) -> float:
    """``Λ = logit(1 - ε) + ln b²``: own evidence (nats) at least this far from 0 settles a cell (the module's
    docstring)."""
    return params.stop_logodds + 2.0 * math.log(params.b)


def log_threshold(params: SearchParams) -> float:
    """``log(α / b²)``: a claim less likely than this under honesty excludes its origin."""
    return math.log(EXCLUSION_ALPHA) - 2.0 * math.log(params.b)


def false_alarms_log_bound(params: SearchParams, reports: int, scans: int) -> float:
    """``log(C(n, k) q^k) >= log P(Bin(n, q) >= k)``: an upper bound of the log chance that an honest origin's
    ``scans`` scans covering an empty cell report it ``reports`` times (0 when ``k = 0``)."""
    if reports <= 0:
        return 0.0
    if reports > scans:
        return -math.inf
    q = params.false_alarm_probability
    log_choose = math.lgamma(scans + 1) - math.lgamma(reports + 1) - math.lgamma(scans - reports + 1)
    return min(0.0, log_choose + reports * math.log(q))


def reports_log_chance(params: SearchParams, batches: Iterable[tuple[Cell, int, int]], cell: Cell) -> float:
    """``Σ log Bin(k; n, Pd(r))`` over ``batches`` of ``(position, scans n, reports k of cell)``: the log chance of
    an origin's reports of ``cell`` if ``cell`` holds the target (``r``: from the batch's position to ``cell``;
    the ranged sensor sees nothing beyond ``3a``)."""
    total = 0.0
    for position, scans, reports in batches:
        r = params.R0 * math.dist(position, cell)
        if params.sensor == "ranged" and r > params.sensing_radius:
            continue
        pd = float(detection_probability(r, params.a))
        misses = scans - reports
        if pd >= 1.0:
            if misses:
                return -math.inf
            continue
        log_choose = math.lgamma(scans + 1) - math.lgamma(reports + 1) - math.lgamma(misses + 1)
        total += log_choose + (reports * math.log(pd) if reports else 0.0) + misses * math.log1p(-pd)
    return total


def _chernoff_log(mean: float, count: float) -> float:
    """``log(e^{-μ} (eμ/k)^k)``: the Chernoff bound of ``P(F <= k)`` for ``k < μ`` and of ``P(F >= k)`` for
    ``k > μ``, ``F`` a sum of independent Bernoulli draws of mean ``μ`` (0 on the other side of ``μ``)."""
    if mean <= 0.0:
        return 0.0 if count <= 0.0 else -math.inf
    if count <= 0.0:
        return -mean
    return min(0.0, -mean + count - count * math.log(count / mean))


def batch_log_chance(params: SearchParams, grid_cells: int, scans: int, counts: np.ndarray) -> float:
    """An upper bound of the log chance that the true sensor's ``scans`` scans from one cell, whose disc holds
    ``grid_cells`` cells of the grid, reported its cells ``counts`` times (one count per reported cell, over the
    batch): the least of the module's three tests for a batch (0: nothing implausible).

    Too few: the cells beyond the ``K`` most reported hold only false alarms, all of them but those that fell
    on the ``K`` (at most ``m`` in all, except with probability ``α/2``: no cell holds more than ``m/K`` false
    alarms, a union bound over the disc), so that ``P(beyond <= x) <= P(F <= x + m) + α/2``."""
    q = params.false_alarm_probability
    mean = scans * q * grid_cells
    ranked = np.sort(counts)[::-1]
    k = params.targets
    half = log_threshold(params) - math.log(2.0)
    per_cell = 1
    while per_cell < scans and math.log(grid_cells) + false_alarms_log_bound(params, per_cell, scans) > half:
        per_cell += 1
    beyond = int(ranked[k:].sum())
    fewest = _chernoff_log(mean, beyond + k * per_cell) if beyond + k * per_cell < mean else 0.0
    surplus = int(ranked.sum()) - scans * k
    most = _chernoff_log(mean, surplus) if surplus > mean else 0.0
    crowded = false_alarms_log_bound(params, int(ranked[k]), scans) if ranked.size > k else 0.0
    return min(fewest, most, crowded)
