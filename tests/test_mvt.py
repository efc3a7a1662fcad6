"""The marginal-value phase length (swarm/mvt.py) and the phase study command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from swarm.cli.dispatch import main
from swarm.mvt import fresh_information, mvt_p_star, mvt_scans, phase_scans
from swarm.params import SearchParams
from swarm.scanmodel import filter_probabilities
from swarm.sensor import disc_offsets
from swarm.world import simulate


def _binary_count_information(n: int, prior: float, pd: float, pfa: float) -> float:
    """``I(o; K)`` by its definition, ``K`` the count of reports in ``n`` scans (math.comb, no numpy)."""

    def pmf(p: float) -> list[float]:
        return [math.comb(n, k) * p**k * (1 - p) ** (n - k) for k in range(n + 1)]

    def entropy(values: list[float]) -> float:
        return -sum(v * math.log(v) for v in values if v > 0)

    with_target, without = pmf(pd), pmf(pfa)
    mixture = [prior * a + (1 - prior) * b for a, b in zip(with_target, without, strict=True)]
    return entropy(mixture) - prior * entropy(with_target) - (1 - prior) * entropy(without)


@pytest.mark.parametrize("scans", [1, 2, 5])
def test_fresh_information_of_the_per_cell_filter_is_the_sum_of_its_cells(scans):
    params = SearchParams(a=2.0, b=60)
    offsets = disc_offsets(params.update_window * params.a)
    pd, pfa = filter_probabilities(params, offsets)
    by_hand = sum(_binary_count_information(scans, 0.5, float(d), float(f)) for d, f in zip(pd, pfa, strict=True))
    assert fresh_information(params, scans) == pytest.approx(by_hand, rel=1e-10)


def test_the_marginal_value_phase_maximises_the_rate():
    params = SearchParams(phase_length="mvt")
    n = mvt_scans(params)
    rates = [fresh_information(params, k) / (params.tau_b + k * params.tau0) for k in range(1, 12)]
    assert n == 1 + int(np.argmax(rates)) == 2  # the paper's defaults: two scans a phase
    assert mvt_p_star(params) == pytest.approx((1 - math.exp(-params.gamma)) ** 2, rel=1e-12)
    assert mvt_p_star(params) == pytest.approx(0.678, abs=5e-4)
    assert phase_scans(params) == 2 and phase_scans(SearchParams()) == SearchParams().phase_scans == 15
    gains = np.diff([fresh_information(params, k) for k in range(0, 12)])
    assert np.all(np.diff(gains) < 0)  # concave: each scan adds less than the one before


def test_a_mission_under_the_marginal_value_rule_scans_its_phases():
    params = SearchParams(phase_length="mvt")
    result = simulate(params, seed=4)
    log = result.drones[0]
    stays = log.flights + log.surface_moves + 1
    assert result.declared and log.scans <= 2 * stays


# the information of several scans against the enumeration of every count: tests/test_posterior.py


@pytest.mark.slow  # a phase study of both filters, a table and a figure: about 0.8 s
def test_the_phase_study_writes_its_table_and_figure(tmp_path, capsys):
    out = tmp_path / "phase"
    code = main(
        [
            "phase-study",
            "--runs",
            "2",
            "--a-values",
            "3",
            "--b",
            "30",
            "--target",
            "15,20",
            "--workers",
            "1",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    study = json.loads((out / "study.json").read_text())
    paper, exact = study["filters"]["paper"]["3"], study["filters"]["exact"]["3"]
    assert set(paper["rules"]) == {"mvt", "flux"} and set(exact["rules"]) == {"mvt"}  # no flux rule for one target
    assert paper["rules"]["mvt"]["scans"] == mvt_scans(SearchParams(b=30, phase_length="mvt"))
    assert len(paper["fixed"]) == 14 and paper["best_scans"] in {v["scans"] for v in paper["fixed"].values()}
    assert (out / "phase_study.png").stat().st_size > 0
    assert "| exact | 3 |" in (out / "STUDY.md").read_text()
    assert "ratio" in capsys.readouterr().out
