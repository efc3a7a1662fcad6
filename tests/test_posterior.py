"""The exact preset: the ranged sensor, the exact filter and one target's posterior against hand computation."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import swarm.gain as gain_module
from swarm.calibration import reliability
from swarm.gain import best_candidate, best_gain_candidate, expected_gain
from swarm.params import SearchParams, preset
from swarm.posterior import TargetPosterior, information_resolution, new_threat_map, target_information
from swarm.scanmodel import EXCLUDED, filter_probabilities, log_likelihood_ratios
from swarm.sensor import ScanReport, Sensor, SensorStreams
from swarm.threatmap import ThreatMap
from swarm.world import World, simulate


def _grid_offsets(params: SearchParams, position: tuple[int, int]) -> np.ndarray:
    ii, jj = np.meshgrid(np.arange(params.b), np.arange(params.b), indexing="ij")
    return np.stack([ii - position[0], jj - position[1]], axis=-1)


def _report_likelihood_ratio(params: SearchParams, position: tuple[int, int], detected: np.ndarray) -> np.ndarray:
    """``P(D | target in c) / P(D | no target)`` for every cell ``c``, from the sensor's model written out: each disc
    cell reported with chance ``q`` by false alarms, the target's cell also by its detection ``Pd``."""
    offsets = _grid_offsets(params, position)
    r = params.R0 * np.hypot(offsets[..., 0], offsets[..., 1])
    inside = r <= params.sensing_radius + 1e-9
    pd = np.where(inside, np.exp(-r / params.a), 0.0)
    q = -math.expm1(-params.lam / params.n_disc)
    reported_if_target = 1.0 - (1.0 - pd) * (1.0 - q)
    ratio = np.where(detected, reported_if_target / q, (1.0 - reported_if_target) / (1.0 - q))
    return np.where(inside, ratio, 1.0)


def test_the_exact_preset_is_the_ranged_sensor_without_noise_and_its_filter():
    p = preset("exact")
    assert (p.sensor, p.pfa_model, p.sigma_r, p.sigma_phi, p.hit_cap) == ("ranged", "exact", 0.0, 0.0, 0.0)
    assert p.one_target_posterior and p.exact
    assert p.false_alarm_probability == pytest.approx(1.0 - math.exp(-0.05 / 253), rel=1e-15)
    assert p.prior_logodds == pytest.approx(math.log(1e-4 / (1.0 - 1e-4)), rel=1e-15)
    # the paper's missions keep their fingerprint: the sensor field enters it only when it is not the paper's
    assert "sensor" not in SearchParams().to_dict() and preset("exact").to_dict()["sensor"] == "ranged"


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"pfa_model": "exact"}, "sensor"),
        ({"pfa_model": "exact", "sensor": "ranged"}, "sigma_r"),
        ({"pfa_model": "exact", "sensor": "ranged", "sigma_r": 0.0}, "sigma_phi"),
        ({"pfa_model": "exact", "sensor": "ranged", "sigma_r": 0.0, "sigma_phi": 0.0, "hit_cap": 3.0}, "hit_cap"),
        ({"sensor": "sonar"}, "sensor"),
        ({**preset("exact").to_dict(), "phase_length": "flux"}, "phase_length"),
    ],
)
def test_inconsistent_exact_parameters_are_refused_by_name(changes, field):
    with pytest.raises(ValueError, match=f"^{field}="):
        SearchParams(**changes)


def test_the_ranged_sensor_never_detects_beyond_its_disc_and_detects_with_pd_inside():
    p = preset("exact")
    sensor = Sensor(p)
    streams = SensorStreams.from_seed(3)
    beyond = sensor.draw(streams, (50, 50), [(50, 60)], 20000)  # r = 10 > 3a = 9
    assert beyond.true_scan.size == 0
    inside = sensor.draw(streams, (50, 50), [(50, 56)], 20000)  # r = 6
    rate = inside.true_scan.size / 20000
    pd = math.exp(-2.0)
    assert abs(rate - pd) < 4.0 * math.sqrt(pd * (1 - pd) / 20000)
    assert np.all(inside.true_cells == (50, 56))  # no position noise: the target's own cell
    paper = Sensor(SearchParams()).draw(SensorStreams.from_seed(3), (50, 50), [(50, 60)], 20000)
    assert paper.true_scan.size > 0  # the paper's sensor does detect at r = 10


def test_exact_log_likelihood_ratios_are_the_sensors():
    p = preset("exact")
    offsets = np.array([[0, 0], [0, 1], [3, 4], [0, 9], [0, 10], [7, 7]])
    miss, hit = log_likelihood_ratios(p, offsets)
    q = p.false_alarm_probability
    r = np.hypot(offsets[:, 0], offsets[:, 1])
    pd = np.exp(-r / 3.0)
    expected_hit = np.log((1 - (1 - pd) * (1 - q)) / q)
    assert miss[0] == EXCLUDED  # a miss at r = 0 proves the cell empty
    np.testing.assert_allclose(miss[1:4], np.log1p(-pd[1:4]), rtol=1e-14)
    np.testing.assert_allclose(hit[:4], expected_hit[:4], rtol=1e-13)
    # beyond 3a = 9 (r = 10, r = 9.9) nothing is reported, whatever the target: the ratios are 1
    assert miss[4] == hit[4] == miss[5] == hit[5] == 0.0
    pi, q_cells = filter_probabilities(p, offsets)
    np.testing.assert_allclose(pi[:4], 1 - (1 - pd[:4]) * (1 - q), rtol=1e-15)
    assert q_cells[4] == pi[4] == 0.0


def test_the_per_cell_exact_filter_is_bayes_rule_with_independent_cells():
    """Several targets: each cell's posterior odds are its prior K/C times the report's likelihood ratio."""
    p = preset("exact", b=24, targets=3)
    tm = new_threat_map(p)
    assert type(tm) is ThreatMap
    position = (10, 12)
    report = ScanReport(scan=np.array([0, 1, 1]), cells=np.array([[10, 13], [10, 13], [4, 12]]))
    tm.integrate(position, 3, report)
    odds = np.full((24, 24), 3 / (576 - 3))
    for s in range(3):
        detected = np.zeros((24, 24), bool)
        cells = report.cells[report.scan == s]
        detected[cells[:, 0], cells[:, 1]] = True
        ratio = _report_likelihood_ratio(p, position, detected)
        odds = odds * np.where(ratio == 0.0, math.exp(EXCLUDED), ratio)
    np.testing.assert_allclose(tm.p, odds / (1 + odds), rtol=1e-12, atol=1e-300)


def test_one_targets_posterior_is_bayes_rule_over_the_cells():
    p = preset("exact", b=30)
    tm = new_threat_map(p)
    assert isinstance(tm, TargetPosterior)
    np.testing.assert_allclose(tm.p, 1 / 900, rtol=1e-14)
    assert tm.entropy() == pytest.approx(math.log2(900) / 900, rel=1e-13)
    posterior = np.full((30, 30), 1 / 900)
    sensor = Sensor(p)
    streams = SensorStreams.from_seed(8)
    for position in [(5, 5), (6, 8), (20, 3), (29, 29), (6, 8)]:
        report = sensor.sample(streams, position, (7, 7), 4)
        if position == (6, 8):  # a false alarm or two where the sensor might put them
            report = ScanReport(np.concatenate([report.scan, [1]]), np.concatenate([report.cells, [[9, 9]]]))
        tm.integrate(position, 4, report)
        for s in range(4):
            detected = np.zeros((30, 30), bool)
            cells = report.cells[report.scan == s]
            detected[cells[:, 0], cells[:, 1]] = True
            posterior = posterior * _report_likelihood_ratio(p, position, detected)
            posterior = posterior / posterior.sum()
    assert tm.p.sum() == pytest.approx(1.0, abs=1e-13)
    # the own cells scanned from (r = 0) are excluded: e^-700 of the rest, not 0
    excluded = posterior == 0.0
    np.testing.assert_allclose(tm.p[~excluded], posterior[~excluded], rtol=1e-11)
    assert np.all(tm.p[excluded] < 1e-300)
    positive = tm.p[tm.p > 0]
    assert tm.entropy() == pytest.approx(-(positive * np.log2(positive)).sum() / 900, rel=1e-12)
    others = float(np.sort(tm.p.ravel())[:-1].sum())  # 1 - max p, which rounds to 0 here
    assert tm.max_logodds() == pytest.approx(math.log(tm.p.max() / others), rel=1e-9)


def test_a_one_target_posterior_stops_at_the_scan_that_declares():
    p = preset("exact", b=20)
    tm = TargetPosterior(p)
    # three detections of (10, 11) from (10, 10) in scans 0, 1, 2 of 6: the declaration comes after one of them
    report = ScanReport(scan=np.array([0, 1, 2]), cells=np.array([[10, 11], [10, 11], [10, 11]]))
    done, stopped = tm.integrate((10, 10), 6, report, p.stop_logodds)
    assert stopped and done in (1, 2, 3)
    assert tm.p[10, 11] >= 1 - p.eps
    again = TargetPosterior(p)
    first = ScanReport(scan=report.scan[report.scan < done - 1], cells=report.cells[report.scan < done - 1])
    again.integrate((10, 10), done - 1, first)
    assert again.p.max() < 1 - p.eps  # one scan fewer does not declare


def _information_by_enumeration(params: SearchParams, p: np.ndarray, position: tuple[int, int], n: int = 1) -> float:
    """``H(C) - E H(C | K)`` in nats over every vector of the disc cells' report counts ``K_j`` in ``n`` scans from
    ``position`` (for one scan, every report: the definition of eq. 4's role)."""
    offsets = _grid_offsets(params, position)
    pi, q = filter_probabilities(params, offsets)
    disc = [tuple(c) for c in np.argwhere(q > 0)]
    choose = np.array([math.comb(n, k) for k in range(n + 1)])
    in_disc = q > 0
    q_safe = np.where(in_disc, q, 0.5)
    positive = p[p > 0]
    prior_entropy = float(-(positive * np.log(positive)).sum())
    expected = 0.0
    for counts in itertools.product(range(n + 1), repeat=len(disc)):
        k = np.zeros(p.shape, dtype=np.int64)
        for cell, c in zip(disc, counts, strict=True):
            k[cell] = c
        empty = float(np.prod((choose[k] * q_safe**k * (1 - q_safe) ** (n - k))[in_disc]))
        ratio = np.where(in_disc, (pi / q_safe) ** k * ((1 - pi) / (1 - q_safe)) ** (n - k), 1.0)
        joint = p * ratio * empty
        total = float(joint.sum())
        if total == 0.0:
            continue
        posterior = joint[joint > 0] / total
        expected += total * float(-(posterior * np.log(posterior)).sum())
    return prior_entropy - expected


@pytest.mark.parametrize(
    ("lam", "a", "b", "position"),
    [
        pytest.param(0.8, 0.7, 5, (2, 2), marks=pytest.mark.slow),  # a disc of 13 cells: 2^13 reports, 0.4 s
        (0.8, 0.7, 5, (0, 0)),
        (3.0, 0.6, 5, (1, 3)),
        (0.05, 0.6, 6, (2, 2)),
        (0.3, 0.6, 6, (5, 0)),
    ],
)
def test_target_information_is_the_expectation_over_every_report(lam, a, b, position):
    params = preset("exact", b=b, a=a, lam=lam)
    tm = TargetPosterior(params)
    tm.logodds[...] = np.random.default_rng(b + int(10 * lam)).normal(0.0, 2.0, (b, b))
    tm._normalise()
    exact = _information_by_enumeration(params, tm.p, position)
    assert target_information(tm, [position])[0] == pytest.approx(exact, abs=1e-12, rel=1e-11)


# two scans of a disc of 9 cells: 3^9 count vectors (1 s), the slow tier's; three of 5 cells (4^5) the quick tier's
@pytest.mark.parametrize(("scans", "a"), [pytest.param(2, 0.6, marks=pytest.mark.slow), (3, 0.34)])
def test_target_information_of_several_scans_is_the_expectation_over_every_count(scans, a):
    params = preset("exact", b=5, a=a, lam=0.8)
    tm = TargetPosterior(params)
    tm.logodds[...] = np.random.default_rng(scans).normal(0.0, 1.5, (5, 5))
    tm._normalise()
    exact = _information_by_enumeration(params, tm.p, (2, 1), scans)
    assert target_information(tm, [(2, 1)], scans)[0] == pytest.approx(exact, abs=1e-11, rel=1e-10)


def test_target_information_of_a_perfect_sensor_is_the_binary_entropy():
    """With ``q -> 0`` and ``Pd = 1`` a scan tells whether the target is in its own cell: ``h(p)``."""
    params = preset("exact", b=40, lam=1e-9)
    tm = TargetPosterior(params)
    tm.logodds[...] = -50.0
    tm.logodds[20, 20] = math.log(0.3 / 0.7) + math.log(1599)  # p(20, 20) = 0.3, the rest of the mass far
    tm.logodds[0, 0] = 0.0
    tm._normalise()
    p0 = float(tm.p[20, 20])
    assert target_information(tm, [(20, 20)])[0] == pytest.approx(
        -(p0 * math.log(p0) + (1 - p0) * math.log(1 - p0)), rel=1e-6
    )


def test_the_gain_of_a_one_target_posterior_ranks_candidates_by_its_information():
    params = preset("exact")
    tm = TargetPosterior(params)
    rng = np.random.default_rng(2)
    for _ in range(6):
        tm.integrate(
            tuple(int(v) for v in rng.integers(0, 100, 2)), 15, ScanReport(np.zeros(0, int), np.zeros((0, 2), int))
        )
    cells = rng.integers(0, 100, (16, 2))
    gains = expected_gain(tm, cells)
    np.testing.assert_allclose(gains, target_information(tm, cells) / (math.log(2) * params.C), rtol=1e-15)
    assert best_gain_candidate(tm, cells) == int(np.argmax(gains))
    assert np.all(gains >= 0)


@pytest.mark.slow  # 25 steps of a mission, every candidate's information computed: about 0.5 s
def test_the_bounded_search_chooses_what_the_full_computation_chooses():
    """The per-cell sum of eq. (4) bounds one target's information from above; pruned by it, the choice is the
    same as computing every candidate, along a mission's maps."""
    params = preset("exact")
    world = World(params, seed=3, record=False)
    mission = world.mission
    rng = np.random.default_rng(0)
    ready = mission.ready()
    checked = 0
    while ready and checked < 25:
        for i in ready:
            mission.submit(i, world.drones[i].decide(mission.time))
        ready = mission.advance()
        tm = world.drones[0].threat_map
        cells = np.concatenate([rng.integers(0, 100, (14, 2)), [[50, 50], [49, 50]]])
        full = expected_gain(tm, cells)
        bound = gain_module._gains_at(tm, gain_module._centres(tm, cells))
        assert np.all(bound >= full * (1 - 1e-12))
        assert best_gain_candidate(tm, cells) == best_candidate(full, information_resolution(params))
        checked += 1
    assert checked == 25


def test_exact_missions_are_seeded_and_find_the_target():
    params = preset("exact")
    first = simulate(params, seed=11, record=False)
    again = simulate(params, seed=11, record=False)
    assert first.row() == again.row()
    assert first.declared and first.correct
    team = World(params, seed=5, n_drones=3, record=False).run()
    assert team.declared and team.correct


@pytest.mark.slow  # a reliability table of 320 missions: about 0.8 s
def test_the_exact_filter_is_calibrated_where_the_paper_filter_is_not():
    """A reliability table on a small sea (one snapshot per run): every bin of the exact filter agrees with its truth
    (family-wise 95 %); the paper's filter, whose unscanned cells stay at P = 1/2, does not."""
    small = {"b": 20, "t_max": 2000.0}
    exact = reliability(preset("exact", **small), runs=300, seed=0, horizon=30.0)
    assert exact.snapshots >= 150
    assert exact.agrees, [(b.low, b.mean_probability, b.truth, b.truth_low, b.truth_high) for b in exact.bins]
    assert sum(b.holding for b in exact.bins) == exact.snapshots  # one target in every snapshot
    assert sum(b.cells for b in exact.bins) == 400 * exact.snapshots
    paper = reliability(SearchParams(**small), runs=20, seed=0, horizon=30.0)
    assert not paper.agrees
    # the cells never scanned, at P = 1/2, all but never hold the target
    unscanned = max((b for b in paper.bins if b.low >= 0.3 and b.high <= 0.7), key=lambda b: b.cells)
    assert unscanned.cells > 1000 and unscanned.truth_high < 0.02
