"""The windowed, batched World against the literal full-grid implementation of the paper."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.gain import expected_gain
from swarm.params import SearchParams
from swarm.reference import literal_gain, reference_run
from swarm.sensor import ScanReport
from swarm.threatmap import ThreatMap
from swarm.world import World

# Windows larger than the grid's diagonal: the World must then compute exactly what the
# literal implementation computes, scan for scan and decision for decision.
FULL = {"b": 30, "a": 2.0, "update_window": 25.0, "gain_window": 25.0, "t_max": 3000.0}


@pytest.mark.parametrize("pfa_model", ["disc", "literal"])
@pytest.mark.parametrize("seed", range(6))
def test_world_follows_the_literal_reference_mission(seed: int, pfa_model: str) -> None:
    params = SearchParams(**FULL, pfa_model=pfa_model)
    target = (11, 19)
    ours = World(params, seed=seed, target=target, record=False).run()
    literal = reference_run(params, seed, target)
    assert ours.declared == literal.declared
    assert ours.declared_cell == literal.declared_cell
    assert ours.search_time == pytest.approx(literal.search_time, rel=1e-12)
    assert ours.drones[0].scans == literal.scans
    assert ours.drones[0].flights == literal.flights


def test_repeated_detections_of_one_cell_in_a_batch_all_count() -> None:
    params = SearchParams(b=40, a=3.0)
    batch = ThreatMap(params)
    one_by_one = ThreatMap(params)
    cells = np.array([[20, 21]] * 4 + [[25, 20]])
    scans = np.array([1, 3, 4, 9, 9])
    batch.integrate((20, 20), 12, ScanReport(scan=scans, cells=cells))
    for k in range(12):
        mine = scans == k
        one_by_one.integrate((20, 20), 1, ScanReport(scan=np.zeros(mine.sum(), dtype=np.int64), cells=cells[mine]))
    np.testing.assert_allclose(batch.logodds, one_by_one.logodds, rtol=0, atol=1e-12)


def test_literal_gain_matches_windowed_gain_with_full_window() -> None:
    params = SearchParams(b=24, a=2.0, gain_window=20.0)
    rng = np.random.default_rng(5)
    tm = ThreatMap(params)
    tm.add_evidence((slice(None), slice(None)), rng.normal(0.0, 3.0, size=(24, 24)))
    cells = rng.integers(0, 24, size=(10, 2))
    ours = expected_gain(tm, cells)
    literal = [literal_gain(params, tm.p, (int(x), int(y))) for x, y in cells]
    np.testing.assert_allclose(ours, literal, rtol=1e-9)
