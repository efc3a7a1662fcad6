"""The threat map: eqs. (2)-(3) in log-odds against the probability form, eq. (5), stopping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.params import SearchParams
from swarm.scanmodel import filter_probabilities, log_likelihood_ratios
from swarm.sensor import ScanReport
from swarm.threatmap import ThreatMap, entropy_nats, logit, probability


def report(scans, cells) -> ScanReport:
    return ScanReport(
        scan=np.asarray(scans, dtype=np.int64).reshape(-1),
        cells=np.asarray(cells, dtype=np.int64).reshape(-1, 2),
    )


EMPTY = report([], [])


# --- an independent probability-form implementation of eqs. (2)-(3) -----------------------------


def hand_pd_pfa(params: SearchParams, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pd = exp(-r/a); Pfa = pfa_inside within the 3a disc, pfa_outside beyond; both clamped."""
    pd = np.exp(-np.asarray(r, dtype=float) / params.a)
    pfa = np.where(r <= params.sensing_radius + 1e-9, params.pfa_inside, params.pfa_outside)
    lo, hi = params.clamp, 1 - params.clamp
    return np.clip(pd, lo, hi), np.clip(pfa, lo, hi)


def probability_form_scan(params: SearchParams, P: np.ndarray, position, detected) -> np.ndarray:
    """One scan in probability form over the update window (cells within update_window * a).

    Without a detection P' = (1-Pd)P / ((1-Pd)P + (1-Pfa)(1-P)) (eq. 2); with one
    P' = Pd P / (Pd P + Pfa (1-P)) (eq. 3). A detected cell is updated wherever it is.
    """
    b = params.b
    ix, iy = np.meshgrid(np.arange(b), np.arange(b), indexing="ij")
    r = params.R0 * np.hypot(ix - position[0], iy - position[1])
    pd, pfa = hand_pd_pfa(params, r)
    in_window = r <= params.update_window * params.a + 1e-9
    hit = np.zeros((b, b), dtype=bool)
    for x, y in detected:
        hit[x, y] = True
    miss_p = (1 - pd) * P / ((1 - pd) * P + (1 - pfa) * (1 - P))
    hit_p = pd * P / (pd * P + pfa * (1 - P))
    return np.where(hit, hit_p, np.where(in_window, miss_p, P))


# --- eqs. (2)-(3) by hand ------------------------------------------------------------------------


def test_scripted_scans_match_hand_computation():
    params = SearchParams(b=40, a=3.0)
    tm = ThreatMap(params)
    drone = (20, 20)
    fa_cell = (20, 22)  # r = 2, a false alarm in scan 1
    far_cell = (23, 24)  # r = 5 (3-4-5), detected in scan 4
    lam = params.lam

    def miss(P, r, pfa):
        pd = min(math.exp(-r / 3.0), 1 - 1e-12)
        return (1 - pd) * P / ((1 - pd) * P + (1 - pfa) * (1 - P))

    def hit(P, r, pfa):
        pd = min(math.exp(-r / 3.0), 1 - 1e-12)
        return pd * P / (pd * P + pfa * (1 - P))

    # batch 1: three scans, a detection at fa_cell in the second one
    tm.integrate(drone, 3, report([1], [fa_cell]))
    # batch 2: two scans, a detection at far_cell in the second one
    tm.integrate(drone, 2, report([1], [far_cell]))

    P_drone, P_fa, P_far = 0.5, 0.5, 0.5
    for k in range(5):
        P_drone = miss(P_drone, 0.0, lam)
        P_fa = hit(P_fa, 2.0, lam) if k == 1 else miss(P_fa, 2.0, lam)
        P_far = hit(P_far, 5.0, lam) if k == 4 else miss(P_far, 5.0, lam)
    assert tm.p[drone] == pytest.approx(P_drone, rel=1e-9)
    assert tm.p[fa_cell] == pytest.approx(P_fa, rel=1e-9)
    assert tm.p[far_cell] == pytest.approx(P_far, rel=1e-9)
    # the false alarm raised its cell above the prior, then 3 empty scans brought it back down
    assert P_fa < 0.5 < hit(0.5, 2.0, lam)
    # the cell scanned from itself five times is almost certainly empty
    assert tm.p[drone] < 1e-50
    # a detection from afar raises the cell above 1/2
    assert tm.p[far_cell] > 0.5
    # a cell outside the 3a disc: Pfa = 0 (clamped) in the miss term
    outside = (20, 31)  # r = 11
    assert tm.p[outside] == pytest.approx(
        0.5 * (1 - math.exp(-11 / 3)) ** 5 / (0.5 * (1 - math.exp(-11 / 3)) ** 5 + 0.5 * (1 - 1e-12) ** 5), rel=1e-9
    )


def test_log_likelihood_ratios_are_eqs_2_and_3():
    params = SearchParams()
    offsets = np.array([[0, 0], [3, 4], [0, 9], [0, 10], [40, 0]])
    r = np.array([0.0, 5.0, 9.0, 10.0, 40.0])
    pd, pfa = hand_pd_pfa(params, r)
    miss, hit = log_likelihood_ratios(params, offsets)
    np.testing.assert_allclose(miss, np.log1p(-pd) - np.log1p(-pfa), rtol=1e-12)
    np.testing.assert_allclose(hit, np.log(pd / pfa), rtol=1e-12)
    f_pd, f_pfa = filter_probabilities(params, offsets)
    np.testing.assert_allclose(f_pd, pd, rtol=1e-15)
    np.testing.assert_array_equal(f_pfa, pfa)
    # clamped into [1e-12, 1 - 1e-12]: finite log-odds everywhere
    assert f_pd[0] == 1 - 1e-12 and f_pfa[-1] == 1e-12
    assert np.all(np.isfinite(miss)) and np.all(np.isfinite(hit))


def test_the_detection_cap_bounds_a_detections_evidence_and_leaves_misses_alone():
    offsets = np.array([[0, 0], [3, 4], [0, 9], [0, 12], [40, 0]])
    free = SearchParams(pfa_model="literal")
    capped = free.with_(hit_cap=3.4)
    miss, hit = log_likelihood_ratios(free, offsets)
    capped_miss, capped_hit = log_likelihood_ratios(capped, offsets)
    np.testing.assert_array_equal(capped_miss, miss)
    np.testing.assert_array_equal(capped_hit, np.minimum(hit, 3.4))
    assert hit[0] > capped.stop_logodds > capped_hit[0] == 3.4  # uncapped, one detection at the drone declares
    assert capped_hit[-1] == hit[-1] < 3.4  # weak far detections are what they were


def test_with_the_cap_two_detections_do_not_declare_and_three_do():
    """At the drone's own cell (Pd clamped to 1 - 1e-12, so no miss there is possible): a detection a scan."""
    params = SearchParams(b=30, a=2.0, pfa_model="literal", hit_cap=3.4)
    position = (15, 15)
    tm = ThreatMap(params)
    here = np.array([position])
    for scans, stopped in ((1, False), (1, False), (1, True)):
        report = ScanReport(scan=np.zeros(1, dtype=np.int64), cells=here)
        assert tm.integrate(position, scans, report, params.stop_logodds) == (1, stopped)
    assert tm.logodds[position] == pytest.approx(3 * 3.4, rel=1e-12)
    uncapped = ThreatMap(params.with_(hit_cap=0.0))
    first = ScanReport(scan=np.zeros(1, dtype=np.int64), cells=here)
    assert uncapped.integrate(position, 1, first, params.stop_logodds) == (1, True)


@pytest.mark.parametrize("pfa_model", ["disc", "literal", "disc_tail"])
def test_logodds_equals_probability_form_after_random_scans(pfa_model):
    params = SearchParams(b=30, a=2.0, pfa_model=pfa_model)  # update window 20 cells < grid diagonal
    rng = np.random.default_rng(12345)
    tm = ThreatMap(params)
    P = np.full((params.b, params.b), 0.5)
    for _ in range(40):
        position = tuple(int(v) for v in rng.integers(0, params.b, size=2))
        n_scans = int(rng.integers(1, 5))
        scans, cells = [], []
        for k in range(n_scans):
            for _ in range(rng.poisson(0.7)):
                # detections anywhere on the grid, including outside the update window
                scans.append(k)
                cells.append(tuple(int(v) for v in rng.integers(0, params.b, size=2)))
        unique = sorted(set(zip(scans, cells)))
        rep = report([s for s, _ in unique], [c for _, c in unique])
        done, stopped = tm.integrate(position, n_scans, rep)
        assert (done, stopped) == (n_scans, False)
        for k in range(n_scans):
            P = probability_form_scan(params, P, position, [c for s, c in unique if s == k])
    assert np.all(P > 1e-290)  # stays away from the clipping of the log-odds at +-700
    np.testing.assert_allclose(tm.p, P, rtol=1e-9, atol=0)
    np.testing.assert_allclose(tm.p, probability(tm.logodds.copy()), rtol=1e-15)


# --- eq. (5) ------------------------------------------------------------------------------------


def literal_entropy_bits(P: np.ndarray) -> float:
    P = np.asarray(P, dtype=float)
    h = np.zeros_like(P)
    for q in (P, 1.0 - P):
        m = q > 0
        h[m] -= q[m] * np.log2(q[m])
    return float(h.mean())


@pytest.mark.parametrize("b", [30, 100])
def test_fresh_map_entropy_is_exactly_one(b):
    tm = ThreatMap(SearchParams(b=b))
    assert np.all(tm.p == 0.5)
    assert tm.entropy() == 1.0


def test_entropy_stays_in_unit_interval_and_matches_literal_formula():
    params = SearchParams(b=40, a=3.0)
    rng = np.random.default_rng(7)
    tm = ThreatMap(params)
    for _ in range(30):
        position = tuple(int(v) for v in rng.integers(0, params.b, size=2))
        cells = rng.integers(0, params.b, size=(int(rng.integers(0, 3)), 2))
        rep = report(np.zeros(len(cells), dtype=int), np.unique(cells, axis=0))
        tm.integrate(position, int(rng.integers(1, 4)), rep)
        entropy = tm.entropy()
        assert 0.0 <= entropy <= 1.0
        assert entropy == pytest.approx(literal_entropy_bits(tm.p), abs=1e-12)
    # arbitrary evidence from elsewhere, including saturated cells
    tm.add_evidence((slice(0, 40), slice(0, 40)), rng.normal(0.0, 30.0, size=(40, 40)))
    tm.add_evidence((slice(3, 5), slice(3, 5)), np.full((2, 2), 800.0))
    assert 0.0 <= tm.entropy() <= 1.0
    assert tm.entropy() == pytest.approx(literal_entropy_bits(tm.p), abs=1e-12)


def test_entropy_decreases_after_an_empty_scan():
    params = SearchParams(b=40)
    tm = ThreatMap(params)
    before = tm.entropy()
    for position in [(20, 20), (20, 20), (5, 30), (0, 0)]:
        tm.integrate(position, 1, EMPTY)
        after = tm.entropy()
        assert after < before
        before = after


def test_entropy_nats_is_stable():
    ell = np.array([-800.0, -50.0, -1.0, 0.0, 1.0, 50.0, 800.0])
    h = entropy_nats(ell)
    assert h[3] == math.log(2.0)
    np.testing.assert_allclose(h, h[::-1], rtol=1e-15)  # symmetric in the log-odds
    # finite at |ℓ| = 800, where a saturated cell holds no uncertainty; h rises towards ℓ = 0
    assert np.all(np.isfinite(h)) and h[0] == h[-1] == 0.0
    assert np.all(np.diff(h[:4]) > 0)
    p = 1 / (1 + math.exp(1.0))
    assert h[2] == pytest.approx(-p * math.log(p) - (1 - p) * math.log(1 - p), rel=1e-14)
    assert logit(0.5) == 0.0 and logit(0.999) == pytest.approx(math.log(999.0))


# --- stopping at the declaration threshold -----------------------------------------------------


def test_integrate_stops_at_the_scan_that_crosses_the_threshold():
    params = SearchParams(b=40)
    tm = ThreatMap(params)
    drone, cell = (20, 20), (20, 22)  # r = 2
    stop = logit(1 - params.eps)
    step = math.log(math.exp(-2 / 3) / params.lam)  # log(Pd / Pfa) per detection
    expected = math.ceil(stop / step)  # 3 at the defaults
    assert expected == 3
    rep = report(range(10), [cell] * 10)  # a detection of the same cell in every scan
    done, stopped = tm.integrate(drone, 10, rep, stop_logodds=stop)
    assert (done, stopped) == (expected, True)
    assert tm.logodds[cell] == pytest.approx(expected * step, rel=1e-12)
    assert tm.logodds[cell] >= stop > tm.logodds[cell] - step
    # the scanning cell got exactly `expected` empty-scan updates, not 10
    miss0 = math.log1p(-(1 - 1e-12)) - math.log(1 - params.lam)  # Pd(0) clamped to 1 - 1e-12
    assert tm.logodds[drone] == pytest.approx(expected * miss0, rel=1e-9)


def test_integrate_stops_after_empty_scans_then_detections():
    params = SearchParams(b=40)
    tm = ThreatMap(params)
    stop = logit(1 - params.eps)
    drone, cell = (10, 10), (10, 13)  # r = 3: Pd = exp(-1)
    pd = math.exp(-1.0)
    miss, hit = math.log((1 - pd) / (1 - params.lam)), math.log(pd / params.lam)
    # scans 0-3 empty, a detection at `cell` in every scan from 4 on
    rep = report(range(4, 20), [cell] * 16)
    done, stopped = tm.integrate(drone, 20, rep, stop_logodds=stop)
    k = next(k for k in range(1, 17) if 4 * miss + k * hit >= stop)
    assert (done, stopped) == (4 + k, True)
    assert tm.logodds[cell] == pytest.approx(4 * miss + k * hit, rel=1e-12)


def test_integrate_without_crossing_does_every_scan():
    params = SearchParams(b=40)
    tm = ThreatMap(params)
    done, stopped = tm.integrate((20, 20), 7, report([2], [(20, 25)]), stop_logodds=logit(1 - params.eps))
    assert (done, stopped) == (7, False)


def test_rim_cell_rising_without_detection_stops_inside_a_run_of_empty_scans():
    # At r = 9 = 3a (the rim of the sensing disc) Pd = exp(-3) < Pfa = lam, so an empty scan
    # raises P there; a run of empty scans must stop at the scan where the rim cell crosses.
    params = SearchParams(b=40)
    tm = ThreatMap(params)
    stop = logit(1 - params.eps)
    drone, rim = (20, 20), (29, 20)
    rise = math.log((1 - math.exp(-3.0)) / (1 - params.lam))
    assert rise > 0
    tm.add_evidence((slice(29, 30), slice(20, 21)), np.array([[stop - 2.5 * rise]]))
    done, stopped = tm.integrate(drone, 10, EMPTY, stop_logodds=stop)
    assert (done, stopped) == (3, True)
    assert tm.logodds[rim] >= stop


# --- evidence bookkeeping ----------------------------------------------------------------------


def test_own_is_logodds_minus_prior():
    params = SearchParams(b=30, a=2.0)
    rng = np.random.default_rng(3)
    prior = rng.normal(0.0, 1.0, size=(30, 30))
    tm = ThreatMap(params, prior=prior)
    np.testing.assert_array_equal(tm.logodds, prior)
    for _ in range(10):
        position = tuple(int(v) for v in rng.integers(0, 30, size=2))
        tm.integrate(position, 3, report([1], [(int(rng.integers(0, 30)), int(rng.integers(0, 30)))]))
    np.testing.assert_allclose(tm.own, tm.logodds - tm.prior, rtol=0, atol=1e-12)
    assert np.any(tm.own != 0)
    with pytest.raises(ValueError):
        tm.prior[0, 0] = 1.0  # the prior is read-only


def test_add_evidence_from_others_changes_logodds_but_not_own():
    params = SearchParams(b=30, a=2.0)
    tm = ThreatMap(params)
    tm.integrate((10, 10), 2, EMPTY)
    own = tm.own.copy()
    logodds = tm.logodds.copy()
    region = (slice(5, 9), slice(20, 25))
    delta = np.arange(20, dtype=float).reshape(4, 5) / 4
    tm.add_evidence(region, delta)
    np.testing.assert_array_equal(tm.own, own)
    np.testing.assert_allclose(tm.logodds[region], logodds[region] + delta, rtol=1e-15)
    np.testing.assert_allclose(tm.p[region], 1 / (1 + np.exp(-(logodds[region] + delta))), rtol=1e-14)
    expected = logodds.copy()
    expected[region] += delta
    assert tm.max_probability() == pytest.approx(1 / (1 + math.exp(-expected.max())), rel=1e-14)
    assert tm.max_probability() > 0.99
    assert tm.argmax() == (8, 24) == np.unravel_index(np.argmax(expected), expected.shape)
    tm.add_evidence(region, -delta, own=True)
    np.testing.assert_allclose(tm.own[region], own[region] - delta, rtol=1e-15)


def test_prior_must_be_a_finite_grid():
    params = SearchParams(b=10, a=1.0)
    with pytest.raises(ValueError, match="prior"):
        ThreatMap(params, prior=np.zeros((9, 10)))
    with pytest.raises(ValueError, match="prior"):
        ThreatMap(params, prior=np.full((10, 10), np.inf))


def test_entropy_is_right_after_many_updates_between_queries():
    # more updated regions than the map tracks individually between two entropy() calls
    params = SearchParams(b=30, a=2.0)
    rng = np.random.default_rng(8)
    tm = ThreatMap(params)
    assert tm.entropy() == 1.0
    for _ in range(150):
        x, y = rng.integers(0, 27, size=2)
        tm.add_evidence((slice(x, x + 3), slice(y, y + 3)), rng.normal(0.0, 2.0, size=(3, 3)))
        position = tuple(int(v) for v in rng.integers(0, 30, size=2))
        tm.integrate(position, 1, report([0], [(int(rng.integers(0, 30)), int(rng.integers(0, 30)))]))
    assert tm.entropy() == pytest.approx(literal_entropy_bits(tm.p), abs=1e-12)


def hand_logodds_scan(params: SearchParams, ell: np.ndarray, position, detected) -> np.ndarray:
    """One scan in log-odds form, from hand-computed Pd and Pfa, over the update window."""
    b = params.b
    ix, iy = np.meshgrid(np.arange(b), np.arange(b), indexing="ij")
    r = params.R0 * np.hypot(ix - position[0], iy - position[1])
    pd, pfa = hand_pd_pfa(params, r)
    miss = np.where(r <= params.update_window * params.a + 1e-9, np.log1p(-pd) - np.log1p(-pfa), 0.0)
    new = ell + miss
    for x, y in detected:
        new[x, y] = ell[x, y] + math.log(pd[x, y]) - math.log(pfa[x, y])
    return new


def test_same_cell_detected_in_several_scans_of_a_batch():
    params = SearchParams(b=40)
    tm = ThreatMap(params)
    drone, cell, far = (20, 20), (22, 21), (20, 38)  # far: outside the 3a disc, inside the window
    rep = report([0, 0, 2, 3, 3, 4], [cell, far, cell, cell, far, (19, 19)])
    assert tm.integrate(drone, 6, rep) == (6, False)
    ell = np.zeros((40, 40))
    for k in range(6):
        ell = hand_logodds_scan(params, ell, drone, [c for s, c in zip(rep.scan, map(tuple, rep.cells)) if s == k])
    np.testing.assert_allclose(tm.logodds, ell, rtol=1e-12, atol=1e-12)


def test_batched_stopping_equals_scan_by_scan_stopping():
    # Random batches on maps close to the threshold: integrate() must stop after exactly the
    # scan at which some cell first reaches stop_logodds, whatever shortcut it takes.
    params = SearchParams(b=24, a=2.0)  # update window 20 cells: part of the grid is outside
    stop = logit(1 - params.eps)
    rng = np.random.default_rng(99)
    stops = 0
    for _ in range(150):
        start = rng.uniform(stop - 6.0, stop - 0.05, size=(24, 24))
        start[rng.random((24, 24)) < 0.6] = 0.0
        tm = ThreatMap(params, prior=start)
        position = tuple(int(v) for v in rng.integers(0, 24, size=2))
        n_scans = int(rng.integers(1, 16))
        scans, cells = [], []
        for k in range(n_scans):
            # mostly in the 3a disc (false alarms), sometimes anywhere (beyond it Pfa = 0: certain)
            found = {tuple(int(v) for v in np.clip(position + rng.integers(-4, 5, size=2), 0, 23))}
            if rng.random() < 0.06:
                found.add(tuple(int(v) for v in rng.integers(0, 24, size=2)))
            for c in found if rng.random() < 0.5 else ():
                scans.append(k)
                cells.append(c)
        done, stopped = tm.integrate(position, n_scans, report(scans, cells), stop_logodds=stop)
        ell, expected_done, expected_stop = start.copy(), n_scans, False
        for k in range(n_scans):
            ell = hand_logodds_scan(params, ell, position, [c for s, c in zip(scans, cells) if s == k])
            if ell.max() >= stop:
                expected_done, expected_stop = k + 1, True
                break
        assert (done, stopped) == (expected_done, expected_stop)
        np.testing.assert_allclose(tm.logodds, ell, rtol=1e-12, atol=1e-9)
        stops += stopped
    assert 30 < stops < 120  # both outcomes are exercised


def test_the_cell_to_declare_skips_and_clears_the_cells_declared_before() -> None:
    """A declared cell on top of the map is cleared to ``-stop`` (never declared twice) and the next one
    that reached ``1 - ε`` is declared; below ``1 - ε`` there is none."""
    params = SearchParams(b=10)
    stop = params.stop_logodds
    tm = ThreatMap(params)
    tm.clear((2, 3), stop + 2.0)
    tm.clear((7, 1), stop + 1.0)
    tm.clear((5, 5), stop - 0.5)
    assert tm.cell_to_declare(set(), stop) == ((2, 3), 0)
    assert tm.cell_to_declare({(2, 3)}, stop) == ((7, 1), 1)
    assert tm.logodds[2, 3] == -stop and tm.p[2, 3] == pytest.approx(1 / (1 + math.exp(stop)))
    assert tm.cell_to_declare({(2, 3), (7, 1)}, stop) == (None, 1)
    assert tm.logodds[7, 1] == -stop and tm.logodds[5, 5] == stop - 0.5  # below 1 - ε: left as it was
    assert tm.cell_to_declare(set(), stop) == (None, 0)


def test_the_bound_answers_the_threshold_checks_as_one_pass_does():
    """The map's bound of its largest log-odds keeps the declaration check and the suspect check exact: through
    own scans, others' windows and cells, clears and predictions, ``reaches`` and ``probability_reaches`` say
    what one pass over the grid says, and the bound is never below the maximum."""
    rng = np.random.default_rng(4)
    params = SearchParams(b=40, filter_D=0.02)
    tm = ThreatMap(params)
    for step in range(300):
        x, y = (int(v) for v in rng.integers(0, 40, size=2))
        kind = step % 5
        if kind == 0:
            cells = rng.integers(0, 40, size=(int(rng.integers(0, 4)), 2))
            tm.integrate((x, y), 1, ScanReport(scan=np.zeros(len(cells), dtype=np.int64), cells=cells))
        elif kind == 1:
            region = (slice(x, min(x + 5, 40)), slice(y, min(y + 5, 40)))
            tm.add_evidence(region, rng.normal(0.0, 3.0, size=tm.logodds[region].shape))
        elif kind == 2:
            tm.add_cell_evidence(np.array([[x, y]]), np.array([rng.normal(0.0, 5.0)]))
        elif kind == 3:
            tm.clear((x, y), -params.stop_logodds)
        else:
            tm.predict_to(tm.time + 1.0)
        assert tm._bound >= tm.logodds.max()
        for threshold in (params.stop_logodds, 0.0, 2.0, float(tm.logodds.max())):
            assert tm.reaches(threshold) == (tm.logodds.max() >= threshold)
        for zeta in (params.zeta, 0.5, 0.999, float(tm.p.max())):
            assert tm.probability_reaches(zeta) == (tm.p.max() >= zeta)


def test_a_map_without_its_own_record_decides_the_same():
    """``keep_own=False`` (the team simulations' maps) changes no mission, and its record cannot be read."""
    from swarm.world import Mission, World

    params = SearchParams(b=60, t_max=600.0)
    kept = [World(params, seed=seed, n_drones=2, record=False).run().row() for seed in range(3)]
    lean = []
    for seed in range(3):
        world = World(params, seed=seed, n_drones=2, record=False)
        mission = Mission(params, seed=seed, n_drones=2, record=False, keep_own=False)
        for drone, lean_drone in zip(world.drones, mission.drones, strict=True):
            lean_drone.policy = drone.policy
        world.mission, world.drones = mission, mission.drones
        lean.append(world.run().row())
    assert lean == kept
    with pytest.raises(ValueError, match="keep_own"):
        _ = mission.drones[0].threat_map.own
