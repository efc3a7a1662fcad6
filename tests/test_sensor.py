"""The true sensor: Poisson false alarms in the 3a disc, Pd(r) = exp(-r/a), report format."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.params import SearchParams
from swarm.sensor import Sensor, SensorStreams, detection_probability, disc_offsets

CENTRE = (50, 50)  # far from the edges of the 100 x 100 grid: the whole 3a disc is on the grid


def test_false_alarms_per_scan_have_mean_lambda():
    params = SearchParams()
    n = 200_000
    rep = Sensor(params).sample(np.random.default_rng(1), CENTRE, None, n)
    mean = rep.scan.size / n
    # Poisson(0.05) per scan; two alarms in one cell of the same scan (merged) are negligible here
    assert abs(mean - params.lam) < 4 * math.sqrt(params.lam / n)
    counts = np.bincount(rep.scan, minlength=n)
    assert counts.var() == pytest.approx(params.lam, rel=0.05)  # Poisson: variance = mean


def test_many_false_alarms_merge_per_cell():
    # with lam = 5 over 253 cells the expected number of distinct alarm cells per scan is
    # N (1 - exp(-lam/N)) (Poisson thinning)
    params = SearchParams(lam=5.0)
    n = 20_000
    rep = Sensor(params).sample(np.random.default_rng(2), CENTRE, None, n)
    N = params.n_disc
    expected = N * (1 - math.exp(-params.lam / N))
    assert rep.scan.size / n == pytest.approx(expected, rel=0.01)


def test_false_alarm_cells_lie_in_the_sensing_disc_and_cover_it():
    params = SearchParams(lam=2.0)
    rep = Sensor(params).sample(np.random.default_rng(3), CENTRE, None, 20_000)
    offsets = rep.cells - CENTRE
    r2 = (offsets**2).sum(axis=1)
    assert r2.max() <= params.sensing_radius**2
    assert len({tuple(o) for o in offsets}) == params.n_disc == 253
    # uniform over the disc: every cell gets about the same share
    counts = np.unique(offsets, axis=0, return_counts=True)[1]
    expected = rep.scan.size / params.n_disc
    assert np.all(np.abs(counts - expected) < 5 * math.sqrt(expected))


@pytest.mark.parametrize("offset", [(0, 0), (0, 3), (6, 0), (3, 4), (-5, -5)])
def test_detection_rate_is_exp_minus_r_over_a(offset):
    params = SearchParams(lam=0.0, sigma_r=0.0, sigma_phi=0.0)
    target = (CENTRE[0] + offset[0], CENTRE[1] + offset[1])
    n = 20_000
    rep = Sensor(params).sample(np.random.default_rng(4), CENTRE, target, n)
    r = math.hypot(*offset)
    pd = math.exp(-r / params.a)
    rate = rep.scan.size / n
    assert abs(rate - pd) <= 4 * math.sqrt(pd * (1 - pd) / n) + 1e-12
    # noiseless: every detection is in the target's cell
    assert np.all(rep.cells == target)


def test_noisy_detections_land_at_or_next_to_the_target():
    params = SearchParams(lam=0.0)  # sigma_r = 0.1, sigma_phi = 0.002
    target = (CENTRE[0] + 4, CENTRE[1] - 2)
    rep = Sensor(params).sample(np.random.default_rng(5), CENTRE, target, 5_000)
    assert rep.scan.size > 1000
    miss = np.abs(rep.cells - target).max(axis=1)
    assert miss.max() <= 1
    assert np.mean(miss == 0) > 0.9


def test_reports_hold_at_most_one_entry_per_scan_and_cell():
    params = SearchParams(lam=300.0)  # many alarms per scan: duplicates must be merged
    rep = Sensor(params).sample(np.random.default_rng(6), (2, 3), (3, 3), 50)
    keys = [(int(s), int(x), int(y)) for s, (x, y) in zip(rep.scan, rep.cells)]
    assert len(keys) == len(set(keys))
    assert np.all(np.diff(rep.scan) >= 0)  # ascending scan index
    assert rep.scan.min() >= 0 and rep.scan.max() < 50
    # near the corner, the part of the disc off the grid is lost
    assert np.all((rep.cells >= 0) & (rep.cells < params.b))
    assert rep.cells.shape == (rep.scan.size, 2)


def test_empty_report():
    params = SearchParams(lam=0.0)
    rep = Sensor(params).sample(np.random.default_rng(0), CENTRE, None, 10)
    assert rep.empty and rep.scan.size == 0 and rep.cells.shape == (0, 2)


def test_seeded_sampling_is_reproducible():
    sensor = Sensor(SearchParams(lam=1.0))

    def draw(seed):
        return sensor.sample(np.random.default_rng(seed), CENTRE, (52, 49), 500)

    a, b, c = draw(9), draw(9), draw(10)
    np.testing.assert_array_equal(a.scan, b.scan)
    np.testing.assert_array_equal(a.cells, b.cells)
    assert a.scan.size != c.scan.size or not np.array_equal(a.cells, c.cells)


def test_helpers():
    assert detection_probability(0.0, 3.0) == 1.0
    np.testing.assert_allclose(detection_probability(np.array([3.0, 6.0]), 3.0), np.exp([-1.0, -2.0]))
    offsets = disc_offsets(9.0)
    assert len(offsets) == SearchParams().n_disc == 253
    assert (offsets**2).sum(axis=1).max() == 81
    assert len(disc_offsets(0.5)) == 1


@pytest.mark.parametrize("target", [(22, 20), None])
def test_batched_scans_draw_what_single_scans_draw(target):
    """With per-kind streams, n scans at once report exactly what n single scans report."""

    params = SearchParams(b=40, a=3.0, lam=0.8)
    sensor = Sensor(params)
    batch = sensor.sample(SensorStreams.from_seed(11), (20, 20), target, 200)
    streams = SensorStreams.from_seed(11)
    singles = [sensor.sample(streams, (20, 20), target, 1) for _ in range(200)]
    scans = np.concatenate([np.full(r.scan.size, k) for k, r in enumerate(singles)])
    cells = np.concatenate([r.cells for r in singles])
    assert batch.scan.size > 50
    np.testing.assert_array_equal(batch.scan, scans)
    np.testing.assert_array_equal(batch.cells, cells)
    # prefetching draws in blocks changes nothing either
    unbuffered = SensorStreams(*(np.random.default_rng(c) for c in np.random.SeedSequence(11).spawn(4)), block=1)
    direct = sensor.sample(unbuffered, (20, 20), target, 200)
    np.testing.assert_array_equal(batch.scan, direct.scan)
    np.testing.assert_array_equal(batch.cells, direct.cells)
