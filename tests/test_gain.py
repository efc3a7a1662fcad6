"""Expected information gain (eq. 4) against a literal full-grid computation and Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.gain import expected_gain
from swarm.params import SearchParams
from swarm.scanmodel import filter_probabilities
from swarm.sensor import ScanReport
from swarm.threatmap import ThreatMap

FULL = 50.0  # gain window in units of a: covers every grid used here


def h_bits(P: np.ndarray) -> np.ndarray:
    """Binary entropy in bits with 0 log 0 = 0."""
    P = np.asarray(P, dtype=float)
    h = np.zeros_like(P)
    for q in (P, 1.0 - P):
        m = q > 0
        h[m] -= q[m] * np.log2(q[m])
    return h


def literal_gain(params: SearchParams, P: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Eq. (4) literally: for every candidate and every one of the C cells, Pd, Pfa, q, P+ and
    P-, then H_before - sum_m [q h(P+) + (1-q) h(P-)] / C, in bits."""
    b = params.b
    ix, iy = np.meshgrid(np.arange(b), np.arange(b), indexing="ij")
    H_before = h_bits(P).sum() / params.C
    gains = []
    for cx, cy in candidates:
        offsets = np.stack([ix - cx, iy - cy], axis=-1)
        pd, pfa = filter_probabilities(params, offsets)
        q = pd * P + pfa * (1 - P)
        P_plus = pd * P / q
        P_minus = (1 - pd) * P / (1 - q)
        H_after = (q * h_bits(P_plus) + (1 - q) * h_bits(P_minus)).sum() / params.C
        gains.append(H_before - H_after)
    return np.array(gains)


def scanned_map(params: SearchParams, seed: int, scans: int = 25) -> ThreatMap:
    """A map built by integrating random scans with random detections."""
    rng = np.random.default_rng(seed)
    tm = ThreatMap(params)
    for _ in range(scans):
        position = tuple(int(v) for v in rng.integers(0, params.b, size=2))
        cells = np.unique(rng.integers(0, params.b, size=(int(rng.integers(0, 3)), 2)), axis=0)
        rep = ScanReport(scan=np.zeros(len(cells), dtype=np.int64), cells=cells.astype(np.int64))
        tm.integrate(position, int(rng.integers(1, 6)), rep)
    return tm


def arbitrary_map(params: SearchParams, logodds: np.ndarray) -> ThreatMap:
    tm = ThreatMap(params)
    tm.add_evidence((slice(0, params.b), slice(0, params.b)), logodds)
    return tm


def candidates_with_edges(b: int, rng: np.random.Generator) -> np.ndarray:
    corners_edges = np.array([[0, 0], [0, b - 1], [b - 1, 0], [b - 1, b - 1], [0, b // 2], [b // 2, b - 1], [1, 1]])
    return np.concatenate([corners_edges, rng.integers(0, b, size=(9, 2))])


SMALL = SearchParams(b=30, a=2.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_windowed_gain_equals_full_grid_sum_on_scanned_maps(seed):
    full = SMALL.with_(gain_window=FULL)
    tm = scanned_map(full, seed)
    rng = np.random.default_rng(100 + seed)
    cands = candidates_with_edges(full.b, rng)
    reference = literal_gain(full, tm.p, cands)
    gains = expected_gain(tm, cands)
    assert gains.shape == (len(cands),)
    np.testing.assert_allclose(gains, reference, rtol=1e-9, atol=0)
    # the default window (8a) loses almost nothing
    default = arbitrary_map(SMALL, tm.logodds)
    np.testing.assert_array_equal(default.p, tm.p)
    np.testing.assert_allclose(expected_gain(default, cands), reference, rtol=0.02)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("pfa_model", ["disc", "literal"])
def test_windowed_gain_equals_full_grid_sum_on_arbitrary_maps(seed, pfa_model):
    full = SMALL.with_(gain_window=FULL, pfa_model=pfa_model)
    rng = np.random.default_rng(seed)
    logodds = rng.normal(-1.0, 3.0, size=(full.b, full.b))
    tm = arbitrary_map(full, logodds)
    cands = candidates_with_edges(full.b, rng)
    reference = literal_gain(full, tm.p, cands)
    np.testing.assert_allclose(expected_gain(tm, cands), reference, rtol=1e-9, atol=0)
    default = arbitrary_map(full.with_(gain_window=8.0), logodds)
    # the 8a window is calibrated for the default filter; under `literal` (Pfa = lam/N_disc
    # everywhere) the far cells still carry a few per cent of the gain on this small grid
    rtol = 0.02 if pfa_model == "disc" else 0.05
    np.testing.assert_allclose(expected_gain(default, cands), reference, rtol=rtol)


def test_gain_at_paper_size_default_window_close_to_full_grid():
    params = SearchParams(b=60, a=3.0)
    rng = np.random.default_rng(5)
    logodds = rng.normal(0.0, 2.0, size=(params.b, params.b))
    cands = np.array([[0, 0], [30, 30], [59, 12], [5, 55]])
    reference = literal_gain(params, arbitrary_map(params, logodds).p, cands)
    np.testing.assert_allclose(expected_gain(arbitrary_map(params, logodds), cands), reference, rtol=0.02)
    full = params.with_(gain_window=FULL)
    np.testing.assert_allclose(expected_gain(arbitrary_map(full, logodds), cands), reference, rtol=1e-9)


def test_gain_is_non_negative():
    rng = np.random.default_rng(11)
    every_cell = np.stack(np.meshgrid(np.arange(SMALL.b), np.arange(SMALL.b), indexing="ij"), axis=-1).reshape(-1, 2)
    for tm in [ThreatMap(SMALL), scanned_map(SMALL, 4), arbitrary_map(SMALL, rng.normal(0, 5, (30, 30)))]:
        gains = expected_gain(tm, every_cell)
        assert np.all(gains > 0.0)


def test_fresh_map_gain_is_highest_in_the_middle():
    tm = ThreatMap(SMALL)
    g = expected_gain(tm, np.array([[15, 15], [0, 15], [0, 0]]))
    assert g[0] > g[1] > g[2] > 0
    # a fresh map's gain is translation invariant while the 8a window stays on the grid
    big = ThreatMap(SearchParams(b=60, a=2.0))
    g2 = expected_gain(big, np.array([[30, 30], [28, 31], [17, 43], [42, 20]]))
    np.testing.assert_allclose(g2, g2[0], rtol=1e-12)
    assert expected_gain(big, np.array([[15, 30]]))[0] < g2[0]


@pytest.mark.parametrize("ell", [-60.0, 60.0])
def test_gain_of_an_explored_region_is_zero(ell):
    # P ~ 0 or P ~ 1 everywhere the scan can reach: the scan cannot tell anything
    params = SMALL
    tm = ThreatMap(params)
    fresh = expected_gain(tm, np.array([[15, 15]]))[0]
    tm.add_evidence((slice(0, 30), slice(0, 30)), np.full((30, 30), ell))
    g = expected_gain(tm, np.array([[15, 15], [0, 0], [29, 3]]))
    assert np.all(np.abs(g) <= 1e-12 * fresh)
    # exploring only around the candidate leaves the gain of the far cells
    tm = ThreatMap(params)
    tm.add_evidence((slice(5, 26), slice(5, 26)), np.full((21, 21), ell))
    g_local = expected_gain(tm, np.array([[15, 15]]))[0]
    assert 0 < g_local < 0.05 * fresh


@pytest.mark.slow
def test_expected_gain_matches_monte_carlo_of_the_filter_model():
    params = SearchParams(b=20, a=2.0, gain_window=FULL)
    rng = np.random.default_rng(2024)
    tm = arbitrary_map(params, rng.normal(0.0, 1.5, size=(20, 20)))
    P = tm.p.copy()
    H_before = h_bits(P).mean()
    for candidate in [(10, 10), (0, 19)]:
        ix, iy = np.meshgrid(np.arange(20), np.arange(20), indexing="ij")
        pd, pfa = filter_probabilities(params, np.stack([ix - candidate[0], iy - candidate[1]], axis=-1))
        q = pd * P + pfa * (1 - P)
        n = 20_000
        detected = rng.random((n, 20, 20)) < q  # each cell independently, with probability q
        posterior = np.where(detected, pd * P / q, (1 - pd) * P / (1 - q))  # eqs. (2)-(3)
        reduction = H_before - h_bits(posterior).reshape(n, -1).mean(axis=1)
        mean, se = reduction.mean(), reduction.std(ddof=1) / np.sqrt(n)
        expected = expected_gain(tm, np.array([candidate]))[0]
        assert abs(mean - expected) < 4 * se
        assert se < 0.05 * expected  # the check is sharp enough to mean something
