"""The declaring distance (issue 24): each declaration's distance from the declaring drone to its target, the
Monte Carlo rows' and summaries' account of it, and the line the ``mc`` command prints."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from comms.wire.bus import CommModel
from envs.cli.experiments import SIMULATION_KEY, SwarmScenario
from envs.team import Team
from swarm.cli.dispatch import main
from swarm.montecarlo import Scenario, mission_row, monte_carlo
from swarm.params import SearchParams
from swarm.sea import Sea
from swarm.sensor import Cell
from swarm.stats import wilson
from swarm.world import Mission, SearchResult, World

SMALL = SearchParams(b=40, a=2.0, t_max=2000.0)


def _logged_position(result: SearchResult, drone: int, time: float) -> Cell:
    """Where ``drone``'s log puts it at ``time``: the latest point of its path not after it (a drone declares at
    a cell, at the end of a move or between scans, and its path has a point at every move's end)."""
    path = result.drones[drone].path
    _, x, y, _ = [point for point in path if point[0] <= time][-1]
    return x, y


def _by_hand(params: SearchParams, result: SearchResult) -> list[float]:
    """Each declaration's distance computed from the logs: to the target it found (its cell then), or, for a
    false one, to the nearest target not found before (static targets)."""
    found: set[int] = set()
    distances = []
    for d in result.declarations:
        x, y = _logged_position(result, d.drone, d.time)
        if d.target is not None:
            tx, ty = d.cell
            distances.append(params.R0 * math.sqrt((x - tx) ** 2 + (y - ty) ** 2))
            found.add(d.target)
        else:
            left = [cell for k, cell in enumerate(result.targets) if k not in found]
            distances.append(params.R0 * min(math.hypot(x - cx, y - cy) for cx, cy in left))
    return distances


@pytest.mark.parametrize(("params", "n_drones", "seeds"), [(SearchParams(), 1, range(4)), (SMALL, 4, range(4))])
def test_the_distance_is_the_declarers_from_its_logged_position(params, n_drones, seeds):
    for seed in seeds:
        result = World(params, seed=seed, n_drones=n_drones).run()
        assert result.declared
        assert [d.distance for d in result.declarations] == pytest.approx(_by_hand(params, result))
        assert result.declaring_distance == result.declarations[-1].distance
        assert mission_row(result)["declaring_distance"] == result.declaring_distance


def test_several_targets_and_a_false_declaration_measure_to_the_nearest_target_left():
    params = SMALL.with_(targets=3, R0=2.0)
    for seed in range(2):
        result = World(params, seed=seed, n_drones=2).run()
        assert [d.distance for d in result.declarations] == pytest.approx(_by_hand(params, result))
    sea = Sea(params, 0, 1, target=((3, 3), (20, 20), (30, 4)))
    hit = sea.judge(1.0, 0, (20, 20), position=(23, 24))
    assert hit is not None and hit.target == 1 and hit.distance == pytest.approx(2.0 * 5.0)
    false = sea.judge(2.0, 0, (10, 10), position=(24, 20))
    # (20, 20) is found: the nearest left is (30, 4), not (3, 3)
    assert false is not None and false.target is None
    assert false.distance == pytest.approx(2.0 * math.hypot(6, 16))
    unplaced = sea.judge(3.0, 0, (11, 11))  # a judge not told where the drone was (a world process)
    assert unplaced is not None and math.isnan(unplaced.distance)


def test_a_declaration_from_elsewhere_is_measured_from_where_the_drone_is():
    mission = Mission(SMALL.with_(targets=2), seed=0, n_drones=2, target=((3, 3), (20, 20)), starts=[(0, 0), (9, 9)])
    region = (slice(20, 21), slice(20, 21))
    mission.drones[1].threat_map.add_evidence(region, np.array([[2.0 * SMALL.stop_logodds]]))
    mission.check_declaration(1, 5.0)
    (declaration,) = mission.declarations
    assert declaration.target == 1 and declaration.distance == pytest.approx(math.hypot(11, 11))
    assert math.isnan(mission.result().declaring_distance)  # one of two: the mission goes on


def test_a_fused_teams_row_has_the_declarers_distance():
    scenario = SwarmScenario(params=SMALL, n_drones=4, mode="fusion")
    for seed in range(3):
        row = scenario.run(seed)
        team = Team(SMALL, seed, n_drones=4, comm=CommModel(), policy_kwargs=scenario.kwargs(), key=SIMULATION_KEY)
        result = team.run()
        assert row["declared"] and row["search_time"] == result.search_time
        last = result.declarations[-1]
        # the mission ends at the declaration: the declarer is still where it declared
        x, y = team.mission.drones[last.drone].position
        target_x, target_y = result.target
        assert row["declaring_distance"] == pytest.approx(math.hypot(x - target_x, y - target_y))


def test_the_summary_counts_the_declared_runs_beyond_the_sensing_disc():
    result = monte_carlo(Scenario(params=SMALL), 12, base_seed=3, workers=1)
    rows = result.rows
    declared = [r["declaring_distance"] for r in rows if r["declared"]]
    assert declared and all(not math.isnan(d) for d in declared)
    assert all(math.isnan(r["declaring_distance"]) for r in rows if not r["declared"])
    summary = result.summary()
    radius = 3.0 * SMALL.a
    beyond = sum(d > radius for d in declared)
    ordered = sorted(declared)
    middle = len(ordered) // 2
    median = ordered[middle] if len(ordered) % 2 else (ordered[middle - 1] + ordered[middle]) / 2
    assert summary["declaring_distance_median"] == pytest.approx(median)
    assert summary["declaring_distance_beyond_3a"] == pytest.approx(beyond / len(declared))
    assert summary["declaring_distance_beyond_3a_count"] == beyond
    assert summary["declaring_distance_runs"] == len(declared)
    assert summary["declaring_distance_radius"] == radius
    assert summary["declaring_distance_beyond_3a_ci95"] == list(wilson(beyond, len(declared)))


def test_a_summary_without_declarations_says_nan():
    result = monte_carlo(Scenario(params=SMALL.with_(t_max=5.0)), 2, workers=1)
    summary = result.summary()
    assert summary["declaring_distance_runs"] == 0 and summary["declaring_distance_beyond_3a_count"] == 0
    assert math.isnan(summary["declaring_distance_median"]) and math.isnan(summary["declaring_distance_beyond_3a"])


def test_mc_prints_the_declaring_distance_line(capsys):
    assert main(["mc", "--runs", "4", "--workers", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    line = next(line for line in out.splitlines() if line.startswith("declaring distance:"))
    pattern = (
        r"declaring distance: median (\d+\.\d) a\.u\., (\d+\.\d) % beyond 3a = 9 "
        r"\(Wilson 95% [\d.]+ - [\d.]+\), 4 declared"
    )
    match = re.fullmatch(pattern, line)
    assert match, line
    result = monte_carlo(Scenario(params=SearchParams(), target=(35, 60)), 4, workers=1)
    summary = result.summary()
    assert float(match[1]) == pytest.approx(summary["declaring_distance_median"], abs=0.05)
    assert float(match[2]) == pytest.approx(100 * summary["declaring_distance_beyond_3a"], abs=0.05)
