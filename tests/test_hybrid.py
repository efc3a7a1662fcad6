"""Hybrid and portfolio teams: drones that share every scan but navigate on their own."""

from __future__ import annotations

import json

import numpy as np
import pytest

from comms.wire.bus import CommModel
from envs.cli.experiments import SIMULATION_KEY, SwarmScenario, navigators
from envs.team import Team
from swarm.params import SearchParams, preset


def test_navigators_of_each_mode():
    assert navigators("hybrid", 4) == (0, 1, 2, 3)
    assert navigators("portfolio", 4) == (2, 3) and navigators("portfolio", 5) == (3, 4)
    assert navigators("fusion", 4) == navigators("independent", 4) == ()


@pytest.mark.parametrize("params", [SearchParams(b=60), preset("exact", b=60)], ids=["paper", "exact"])
def test_a_hybrid_drone_flies_as_an_independent_one_and_declares_on_the_fused_map(params):
    """Step for step, each drone of a hybrid team is where the same drone of an independent team is, and its
    navigation map is that drone's map; its fused map holds the others' scans as well."""
    seed, n = 3, 3
    hybrid = Team(params, seed, n_drones=n, comm=CommModel(), key=SIMULATION_KEY, navigators=range(n))
    alone = Team(params, seed, n_drones=n)
    missions = hybrid.mission, alone.mission
    ready = [m.ready() for m in missions]
    steps = 0
    while ready[0] and not missions[0].decided:
        assert ready[0] == ready[1]
        for mission, now in zip(missions, ready, strict=True):
            for i in now:
                mission.submit(i, mission.drones[i].decide(mission.time))
        ready = [m.advance() for m in missions]
        if missions[0].decided:  # the fused map declared: the hybrid drones' last scans stop there
            break
        steps += 1
        for mine, theirs in zip(missions[0].drones, missions[1].drones, strict=True):
            assert mine.position == theirs.position
            assert mine.navigation_map is not None
            np.testing.assert_array_equal(mine.navigation_map.logodds, theirs.threat_map.logodds)
    assert steps > 5
    fused, own = missions[0].drones[0].threat_map, missions[0].drones[0].navigation_map
    assert own is not None and not np.array_equal(fused.logodds, own.logodds)


def test_hybrid_and_portfolio_teams_run_as_scenarios():
    params = preset("exact", b=60)
    for mode in ("hybrid", "portfolio"):
        scenario = SwarmScenario(params=params, n_drones=4, mode=mode, target=(20, 30))
        row = scenario.run(1)
        assert row["declared"] and row["correct"]
        assert scenario.describe()["navigators"] == list(navigators(mode, 4))
        assert row == scenario.run(1)  # seeded


@pytest.mark.slow  # 14 rows of 2 runs, tables and a figure: about 1.5 s
def test_the_team_study_writes_its_tables_and_frontier(tmp_path):
    from swarm.cli.dispatch import main

    out = tmp_path / "teams"
    argv = ["team-study", "--runs", "2", "--drones", "2", "--filters", "paper", "--modes", "independent", "hybrid"]
    assert main([*argv, "--workers", "1", "--no-progress", "--out", str(out)]) == 0
    study = json.loads((out / "teams.json").read_text())
    rows = study["rows"]
    assert len(rows) == 7 * 2 and {r["target"] for r in rows} >= {"(35, 60)", "random"}
    for r in rows:
        if r["mode"] == "hybrid":  # a hybrid pair of the paper's filter: at most the independent team's time
            assert "over_independent" in r and r["over_independent_ci95"][0] <= r["over_independent"]
    assert "## paper filter, N = 2" in (out / "TEAMS.md").read_text()
    assert (out / "frontier.png").stat().st_size > 0
    with pytest.raises(SystemExit) as refused:
        main(["team-study", "--b", "50", "--out", str(tmp_path / "x")])
    assert refused.value.code == 2
