"""Several targets (issue 11, the model layer): the sensor, the world's judgement, the cleared cells, the
Monte Carlo's per-target summary and the command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm.actions import Scan
from swarm.montecarlo import Scenario, monte_carlo
from swarm.params import SearchParams
from swarm.sea import judge, random_targets, walk_seed
from swarm.sensor import Sensor, SensorStreams
from swarm.world import Mission, World

SMALL = SearchParams(b=30, a=3.0, t_max=3000.0)
"""A small sea (fast missions) with the paper's other defaults."""


def _streams(seed: int = 1) -> SensorStreams:
    return SensorStreams.from_seed(seed)


# --- the sensor ------------------------------------------------------------------------------------


def test_one_target_draws_what_the_single_target_sensor_draws():
    sensor = Sensor(SearchParams())
    for n in (1, 7, 30):
        single = sensor.sample(_streams(), (40, 40), (42, 45), n)
        listed = sensor.draw(_streams(), (40, 40), [(42, 45)], n).report()
        assert np.array_equal(single.scan, listed.scan) and np.array_equal(single.cells, listed.cells)
    empty = sensor.sample(_streams(), (40, 40), None, 30)
    none = sensor.draw(_streams(), (40, 40), [], 30).report()
    assert np.array_equal(empty.cells, none.cells)


def test_each_target_is_detected_independently_at_its_own_range():
    # no false alarms, no noise: every report is a target's own cell
    params = SearchParams(lam=0.0, sigma_r=0.0, sigma_phi=0.0)
    near, far = (50, 51), (50, 56)
    report = Sensor(params).draw(_streams(3), (50, 50), [near, far], 2000).report()
    cells = {tuple(c) for c in report.cells.tolist()}
    assert cells == {near, far}
    rate = {
        cell: np.mean([tuple(c) == cell for c in report.cells.tolist()]) * len(report.cells) / 2000 for cell in cells
    }
    # Pd = exp(-r/a): 0.717 at r = 1 and 0.189 at r = 6 (binomial sd over 2000 scans < 0.011)
    assert abs(rate[near] - np.exp(-1 / 3)) < 0.04
    assert abs(rate[far] - np.exp(-6 / 3)) < 0.04
    # one report per scan and cell, in scan order
    key = report.scan * 10_000 + report.cells[:, 0] * 100 + report.cells[:, 1]
    assert np.all(np.diff(key) > 0)


# --- the scenario ------------------------------------------------------------------------------------


def test_drawn_targets_are_distinct_and_the_first_is_the_single_targets():
    params = SearchParams(targets=5)
    for seed in range(20):
        cells = Mission(params, seed=seed).targets
        assert len(cells) == 5 == len(set(cells))
        assert cells[0] == Mission(SearchParams(), seed=seed).target
    rng = np.random.default_rng(0)
    tight = SearchParams(b=2, a=0.5, targets=4)
    assert sorted(random_targets(rng, tight)) == [(0, 0), (0, 1), (1, 0), (1, 1)]


def test_each_target_walks_from_its_own_seed_and_target_0_from_the_single_targets():
    assert walk_seed(7, 0).spawn_key == walk_seed(7).spawn_key
    keys = {walk_seed(7, k).spawn_key for k in range(4)}
    assert len(keys) == 4
    mission = Mission(SMALL.with_(targets=3, target_D=0.05), seed=7)
    assert mission.walks is not None and len(mission.walks) == 3


@pytest.mark.parametrize(
    ("target", "why"),
    [((3, 4), "gives 1 cells"), (((1, 1), (1, 1)), "gives 2 cells"), (((1, 1), (2, 2), (3, 3)), "gives 3 cells")],
)
def test_fixed_targets_must_be_k_distinct_cells(target, why):
    with pytest.raises(ValueError, match=rf"^target=.*{why}: give targets=2 distinct cells"):
        Mission(SMALL.with_(targets=2), target=target)


@pytest.mark.parametrize("value", [0, -1, 901, 2.0, True, "2"])
def test_targets_is_validated(value):
    with pytest.raises(ValueError, match=r"^targets="):
        SMALL.with_(targets=value)


# --- the world's judgement ---------------------------------------------------------------------------


def test_judge_finds_the_first_target_in_the_cell_and_says_when_one_is_near():
    assert judge((5, 5), {0: (1, 1), 2: (5, 5)}) == (2, True)
    assert judge((5, 5), {0: (5, 6)}) == (None, True)
    assert judge((5, 5), {0: (9, 9)}) == (None, False)
    assert judge((5, 5), {}) == (None, False)


def _boost(mission: Mission, drone: int, cell: tuple[int, int]) -> None:
    """Evidence from elsewhere that puts ``cell`` of ``drone``'s map above the declaration threshold."""
    region = (slice(cell[0], cell[0] + 1), slice(cell[1], cell[1] + 1))
    mission.drones[drone].threat_map.add_evidence(region, np.array([[2.0 * mission.params.stop_logodds]]))


def test_a_false_declaration_is_counted_cleared_everywhere_and_the_search_goes_on():
    mission = Mission(SMALL.with_(targets=2), seed=0, n_drones=3, target=((3, 3), (20, 20)))
    _boost(mission, 1, (10, 10))
    mission.check_declaration(1, 5.0)
    assert mission.declaration is None and mission.ready() == [0, 1, 2]
    (false,) = mission.declarations
    assert (false.time, false.drone, false.cell, false.target, false.within_one) == (5.0, 1, (10, 10), None, False)
    for drone in mission.drones:
        assert drone.threat_map.logodds[10, 10] == pytest.approx(-SMALL.stop_logodds)
        assert drone.threat_map.p[10, 10] == pytest.approx(SMALL.eps)
    # evidence arriving later at a declared cell: cleared again, never declared twice
    _boost(mission, 2, (10, 10))
    mission.check_declaration(2, 6.0)
    assert len(mission.declarations) == 1
    assert mission.drones[2].threat_map.logodds[10, 10] == pytest.approx(-SMALL.stop_logodds)


def test_the_kth_declaration_ends_the_mission_and_the_result_reports_each_target():
    mission = Mission(SMALL.with_(targets=2), seed=0, n_drones=2, target=((3, 3), (20, 20)))
    _boost(mission, 0, (20, 20))
    mission.check_declaration(0, 4.0)
    _boost(mission, 1, (3, 4))
    mission.check_declaration(1, 9.0)
    assert mission.declaration == (9.0, 1, (3, 4)) and mission.ready() == []
    result = mission.result()
    assert result.declared and not result.correct and result.within_one
    assert result.found_times == (None, 4.0) and result.found == 1 and result.false_declarations == 1
    assert result.targets == ((3, 3), (20, 20))
    row = result.row()
    assert (row["targets"], row["found"], row["false_declarations"], row["time_to_1"]) == (2, 1, 1, 4.0)
    assert np.isnan(row["time_to_2"])


def test_two_high_cells_of_one_map_are_two_declarations_at_once():
    mission = Mission(SMALL.with_(targets=3), seed=0, target=((3, 3), (20, 20), (7, 7)))
    _boost(mission, 0, (3, 3))
    _boost(mission, 0, (20, 20))
    mission.check_declaration(0, 2.0)
    assert [(d.cell, d.target) for d in mission.declarations] == [((3, 3), 0), ((20, 20), 1)]
    assert mission.declaration is None


def test_a_found_target_is_no_longer_sensed():
    params = SMALL.with_(targets=2, lam=0.0, sigma_r=0.0, sigma_phi=0.0)
    mission = Mission(params, seed=0, target=((10, 10), (25, 25)), starts=[(10, 10)])
    detections: list[np.ndarray] = []
    mission.on_scan(lambda drone, time, scans, cells: detections.append(cells))
    mission.submit(0, Scan(40))
    mission.advance()
    # the target under the drone (Pd = 1) declares itself after a few scans; the rest of the phase sees nothing
    assert [d.target for d in mission.declarations] == [0]
    assert mission.drones[0].log.scans == 40
    assert all(tuple(c) == (10, 10) for c in detections[0].tolist())
    before = len(detections)
    mission.submit(0, Scan(20))
    mission.advance()
    assert len(detections) == before + 1
    assert (10, 10) not in {tuple(c) for c in detections[-1].tolist()}


@pytest.mark.parametrize("moving", [False, True])
def test_a_phase_batched_or_scanned_one_by_one_gives_the_same_mission(moving):
    params = SMALL.with_(targets=2, **({"target_D": 0.05, "filter_D": 0.05, "filter_step": 2.0} if moving else {}))
    results = []
    for batch in (True, False):
        world = World(params, seed=3, record=False)
        world.mission.batch_scans = batch
        results.append(world.run())
    assert results[0].row() == results[1].row()
    assert results[0].declarations == results[1].declarations


def test_missions_find_every_target_and_reproduce_from_their_seed():
    params = SMALL.with_(targets=3)
    for seed in range(4):
        result = World(params, seed=seed, record=False).run()
        assert result.correct and result.found == 3 and result.false_declarations == 0
        times = [t for t in result.found_times if t is not None]
        assert max(times) == result.search_time
        again = World(params, seed=seed, record=False).run()
        assert again.row() == result.row() and again.declarations == result.declarations


def test_a_team_shares_its_declarations():
    result = World(SMALL.with_(targets=3), seed=1, n_drones=4, record=False, keep_maps=True).run()
    assert result.found == 3 and result.maps is not None
    for declaration in result.declarations[:-1]:
        # cleared in every map (and only misses or false alarms since: found targets are not sensed)
        assert all(m.logodds[declaration.cell] < 0 for m in result.maps)


# --- Monte Carlo and the command line ---------------------------------------------------------------


def test_the_summary_reports_the_time_to_each_target_and_the_false_declarations():
    result = monte_carlo(Scenario(params=SMALL.with_(targets=3)), runs=6, workers=1)
    summary = result.summary()
    assert summary["targets"] == 3 and summary["correct_rate"] == 1.0
    per_target = summary["time_to_kth_target"]
    assert [row["k"] for row in per_target] == [1, 2, 3]
    means = [row["mean_time"] for row in per_target]
    assert means == sorted(means) and means[-1] == pytest.approx(summary["mean_search_time"])
    assert summary["false_declarations"] == 0 and summary["mean_found"] == 3.0
    single = monte_carlo(Scenario(params=SMALL), runs=2, workers=1).summary()
    assert "targets" not in single and "time_to_kth_target" not in single


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    command = [str(Path(sys.executable).parent / "swarm-search"), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=120)


@pytest.mark.slow  # the command as a process
def test_mc_with_several_targets_draws_them_instead_of_the_papers_cell():
    done = _cli("mc", "--runs", "4", "--workers", "1", "--b", "30", "--targets", "2", "--json", "--no-progress")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["target"] == "random" and summary["targets"] == 2 and summary["params"]["targets"] == 2


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--targets", "0"], "--targets"),
        # each bad command line a process (about 0.4 s): the first in the quick tier, the others in the slow one
        pytest.param(
            ["--targets", "2", "--target", "3,4;3,4"],
            "--target: 2 cells, 1 distinct: give --targets=2",
            marks=pytest.mark.slow,
        ),
        pytest.param(
            ["--targets", "2", "--target", "3,4"],
            "--target: 1 cells, 1 distinct: give --targets=2",
            marks=pytest.mark.slow,
        ),
        pytest.param(["--targets", "2", "--target", "3,4;5,400"], "--target=5,400: is off the", marks=pytest.mark.slow),
    ],
)
def test_bad_targets_on_the_command_line_are_one_line_errors(args, message):
    done = _cli("mc", "--runs", "2", "--workers", "1", *args, "--no-progress")
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert message in done.stderr and "Traceback" not in done.stderr
