"""Evidence that must agree (swarm/trust.py and the fusion's corroboration rules, ``declarers > 1``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comms.wire.bus import CommModel
from envs.byzantine import STRATEGIES, Byzantine
from envs.cli.experiments import SIMULATION_KEY
from envs.team import Team
from swarm.fusion import EvidenceUpdate, Fusion, ScanBatch
from swarm.params import SearchParams, preset
from swarm.posterior import new_threat_map
from swarm.sea import Sea
from swarm.sensor import ScanReport
from swarm.trust import (
    batch_log_chance,
    decisive_evidence,
    false_alarms_log_bound,
    log_threshold,
    reports_log_chance,
)

PAPER = SearchParams(b=40, a=2.0, t_max=2000.0, declarers=2)
EXACT = preset("exact", b=40, a=2.0, t_max=2000.0, declarers=2)


def counts_of(report: ScanReport) -> np.ndarray:
    if report.cells.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(report.cells, axis=0, return_counts=True)[1]


# 2400 batches each (about 0.8 s): the paper's filter in the quick tier, the exact one in the slow tier
@pytest.mark.parametrize("params", [PAPER, pytest.param(EXACT, marks=pytest.mark.slow)], ids=["paper", "exact"])
def test_the_true_sensors_batches_are_possible_and_the_liars_are_not(params: SearchParams) -> None:
    """2400 batches of the simulated sensor (1 to 2000 scans, near and far from the target, at the edges) all
    pass; a decoy of 3000 scans, scans without a false alarm, and a batch at the wire's limits do not (a
    decoy of 1000 scans is near the bound: the own-scan tests below catch it)."""
    sea = Sea(params, 11, n_drones=1, target=(20, 20))
    rng = np.random.default_rng(0)
    disc = params.n_disc
    worst = 0.0
    for k in range(2400):
        n = int(rng.choice([1, 3, 15, 60, 300, 2000]))
        position = (20, 21) if k % 4 == 0 else (int(rng.integers(0, 40)), int(rng.integers(0, 40)))
        report = sea.scan(0, position, float(k), n).report()
        x, y = position
        reach = math.floor(params.sensing_radius / params.R0)
        on_grid = sum(
            1
            for i in range(-reach, reach + 1)
            for j in range(-reach, reach + 1)
            if i * i + j * j <= (params.sensing_radius / params.R0) ** 2 + 1e-9 and 0 <= x + i < 40 and 0 <= y + j < 40
        )
        worst = min(worst, batch_log_chance(params, on_grid, n, counts_of(report)))
    assert worst > log_threshold(params), worst
    assert batch_log_chance(params, disc, 3000, np.array([3000])) < log_threshold(params)
    assert batch_log_chance(params, disc, 65535, np.zeros(0, dtype=np.int64)) < -2000
    assert batch_log_chance(params, disc, 65535, np.full(disc, 65535 // disc)) < -400


def test_the_bounds_are_bounds() -> None:
    """``C(n, k) q^k`` bounds the binomial tail, and the target-side chance is the binomial probability."""
    params = PAPER
    q = params.false_alarm_probability
    for n, k in [(10, 1), (100, 2), (1000, 5)]:
        tail = sum(math.comb(n, j) * q**j * (1 - q) ** (n - j) for j in range(k, n + 1))
        assert math.log(tail) <= false_alarms_log_bound(params, k, n) + 1e-12
    pd = math.exp(-1.0 / params.a)
    chance = reports_log_chance(params, [((0, 0), 5, 2)], (1, 0))
    assert chance == pytest.approx(math.log(math.comb(5, 2) * pd**2 * (1 - pd) ** 3))
    assert reports_log_chance(params, [((3, 3), 2, 1)], (3, 3)) == -math.inf  # a miss at Pd = 1
    assert decisive_evidence(params) == pytest.approx(params.stop_logodds + 2 * math.log(40))


def batch(seq: int, position: tuple[int, int], scans: int, detections: list[tuple[int, int]]) -> EvidenceUpdate:
    cells = np.array(sorted(detections, key=lambda c: c[0] * 40 + c[1]), dtype=np.int64).reshape(-1, 2)
    return EvidenceUpdate(7, seq, 1.0, (ScanBatch(seq, position, scans, cells),), False)


@pytest.mark.parametrize("params", [PAPER, EXACT], ids=["paper", "exact"])
def test_detections_where_the_receivers_own_scans_saw_nothing_exclude_their_origin(params: SearchParams) -> None:
    """Origin 7 reports cell (10, 10) in 5 of 15 scans: a possible batch (a target there). The receiver then
    scans (10, 10) from on top of it and sees nothing: origin 7 is excluded and its evidence leaves the map."""
    receiver = new_threat_map(params)
    fusion = Fusion(0, receiver)
    before = receiver.logodds.copy()
    assert fusion.receive(batch(0, (10, 12), 15, [(10, 10)] * 5))
    assert not fusion.excluded and not np.array_equal(receiver.logodds, before)
    nothing = ScanReport(scan=np.zeros(0, dtype=np.int64), cells=np.zeros((0, 2), dtype=np.int64))
    for _ in range(3):
        receiver.integrate((10, 10), 1, nothing)
        fusion.note_scans(1.0, (10, 10), 1, np.zeros((0, 2), dtype=np.int64))
    assert fusion.excluded == {7: (10, 10)}
    np.testing.assert_allclose(receiver.logodds, before + receiver.own, rtol=0, atol=1e-9)
    assert not fusion.receive(batch(1, (10, 12), 15, [(10, 10)] * 5))  # nothing more of it is taken


def test_misses_where_the_receiver_detected_exclude_their_origin() -> None:
    """The receiver's own scans detect (10, 10) again and again; origin 7 claims 20 scans from on top of it
    without a report of it (impossible at Pd = 1): excluded."""
    params = EXACT
    receiver = new_threat_map(params)
    fusion = Fusion(0, receiver)
    seen = ScanReport(scan=np.zeros(1, dtype=np.int64), cells=np.array([[10, 10]], dtype=np.int64))
    while receiver.own[10, 10] < decisive_evidence(params):
        receiver.integrate((10, 11), 1, seen)
        fusion.note_scans(1.0, (10, 11), 1, np.array([[10, 10]], dtype=np.int64))
    fusion.receive(batch(0, (10, 10), 20, [(12, 12)]))
    assert fusion.excluded == {7: (10, 10)}


@pytest.mark.parametrize("params", [PAPER, EXACT], ids=["paper", "exact"])
@pytest.mark.parametrize("seed", range(5))
def test_an_honest_team_excludes_no_one_and_finds_the_target(params: SearchParams, seed: int) -> None:
    team = Team(params, seed, n_drones=4, comm=CommModel(), key=SIMULATION_KEY)
    result = team.run()
    assert result.correct
    assert team.links is not None and all(not peer.fusion.excluded for peer in team.links.peers)


SLOW_LIARS = ("decoy", "extreme", "impersonate")
"""The liars whose three missions take 0.3 to 1 s (the slow tier's); the others' are the quick tier's."""
assert set(SLOW_LIARS) <= set(STRATEGIES), SLOW_LIARS


@pytest.mark.parametrize(
    "strategy", [pytest.param(s, marks=pytest.mark.slow) if s in SLOW_LIARS else s for s in STRATEGIES]
)
def test_one_liar_decides_no_mission(strategy: str) -> None:
    """Each liar beside 3 honest drones, 3 missions, under the corroboration rules: every mission found and
    correct, the liar's own declaration never the judged one."""
    for seed in range(3):
        team = Team(EXACT, seed, n_drones=3, comm=CommModel(), key=SIMULATION_KEY, byzantine=Byzantine(1, strategy))
        result = team.run()
        assert result.correct, (strategy, seed)
        assert all(declaration.drone != 3 for declaration in result.declarations)
