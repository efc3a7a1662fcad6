"""The event-driven world: reproducibility, the paper's run, time accounting, policies."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from swarm.params import SearchParams
from swarm.policies import POLICIES, jump_candidates, make_policy
from swarm.world import PAPER_TARGET, World, simulate

SMALL = SearchParams(b=30, a=2.0, t_max=3000.0)


def run(params=None, **kwargs):
    return World(params or SearchParams(), **kwargs).run()


# --- reproducibility ---------------------------------------------------------------------------


def test_seeded_runs_are_bit_identical_in_one_process():
    a = run(seed=7, target=PAPER_TARGET)
    b = run(seed=7, target=PAPER_TARGET)
    assert a.row() == b.row()
    assert a.drones[0].path == b.drones[0].path
    assert a.drones[0].entropy == b.drones[0].entropy
    assert len(a.drones[0].path) > 2


def test_seeded_runs_are_bit_identical_across_processes():
    code = (
        "import json; from swarm.world import World, PAPER_TARGET; from swarm.params import SearchParams; "
        "print(json.dumps(World(SearchParams(), seed=11, target=PAPER_TARGET).run().row()))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    theirs = json.loads(out.stdout)
    ours = json.loads(json.dumps(run(seed=11, target=PAPER_TARGET).row()))
    assert theirs == ours
    # the rows compared are a real search's, not two truncated ones that would agree anyway
    assert theirs["declared"] == theirs["correct"] == 1 and 0 < theirs["search_time"] < SearchParams().t_max


def test_different_seeds_differ():
    rows = [run(seed=s, target=PAPER_TARGET).row() for s in range(4)]
    assert len({r["search_time"] for r in rows}) == 4
    assert len({(r["start_x"], r["start_y"]) for r in rows}) == 4


def test_random_target_is_drawn_from_the_seed():
    a, b = World(SMALL, seed=1), World(SMALL, seed=1)
    assert a.target == b.target
    targets = {World(SMALL, seed=s).target for s in range(20)}
    assert len(targets) > 10
    assert all(0 <= x < SMALL.b and 0 <= y < SMALL.b for x, y in targets)


def test_simulate_is_world_run():
    assert simulate(SMALL, seed=3).row() == World(SMALL, seed=3).run().row()


# --- the paper's setting -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "params",
    [
        SearchParams(),
        # eight missions of two targets or a moving one: 0.4 and 1 s
        pytest.param(SearchParams(targets=2), marks=pytest.mark.slow),
        pytest.param(SearchParams(target_D=0.05, filter_D=0.05), marks=pytest.mark.slow),
    ],
    ids=["paper", "two targets", "moving"],
)
def test_one_scan_an_event_is_the_batched_mission(params):
    """``batch_scans=False`` (how an env stepped scan by scan makes scans) changes the cost, not the mission:
    the single-scan update, its threshold check and the one-scan draw are the batch's."""
    for seed in range(4):
        batched = run(params, seed=seed, record=True)
        one_by_one = run(params, seed=seed, record=True, batch_scans=False)
        assert one_by_one.row() == batched.row()
        assert one_by_one.declarations == batched.declarations


def test_default_run_finds_the_paper_target():
    result = run(seed=0, target=PAPER_TARGET, keep_maps=True)
    assert result.declared and not result.timed_out
    assert result.declared_cell == PAPER_TARGET
    assert result.correct and result.within_one
    assert result.declared_by == 0
    assert 0 < result.search_time < SearchParams().t_max
    final = result.maps[0]
    assert final.max_probability() >= 1 - SearchParams().eps
    assert final.argmax() == PAPER_TARGET
    row = result.row()
    assert (row["declared_x"], row["declared_y"]) == PAPER_TARGET == (row["target_x"], row["target_y"])
    assert row["declared"] == row["correct"] == row["within_one"] == 1


@pytest.mark.parametrize("seed", [0, 1, 2, 5])
def test_time_accounting(seed):
    result = run(seed=seed, target=PAPER_TARGET)
    assert result.declared
    log = result.drones[0]
    assert result.search_time == pytest.approx(log.time_scanning + log.time_flying + log.time_surface, rel=1e-12)
    assert log.scans * 1.0 == log.time_scanning
    assert log.flights > 0
    # the path's clock ends at the declaration
    assert log.path[-1][0] == pytest.approx(result.search_time, rel=1e-12)
    times = [t for t, *_ in log.path]
    assert times == sorted(times)


def test_time_accounting_with_other_scan_duration():
    params = SearchParams(tau0=0.5, V0=10.0, v0=2.0)
    result = run(params, seed=4, target=PAPER_TARGET)
    assert result.declared
    log = result.drones[0]
    assert log.scans * 0.5 == log.time_scanning
    assert result.search_time == pytest.approx(log.time_scanning + log.time_flying + log.time_surface, rel=1e-12)


def test_flight_and_surface_times_follow_the_speeds():
    params = SearchParams(b=40, a=2.0)
    result = run(params, seed=2)
    log = result.drones[0]
    flown = moved = 0.0
    for (_, x0, y0, _), (_, x1, y1, kind) in zip(log.path, log.path[1:]):
        d = float(np.hypot(x1 - x0, y1 - y0))
        if kind == "fly":
            flown += d
        elif kind == "move":
            moved += d
        else:
            assert d == 0  # scans do not move the drone
    assert log.time_flying == pytest.approx(flown / params.V0, rel=1e-12)
    assert log.time_surface == pytest.approx(moved / params.v0, rel=1e-12, abs=1e-12)


def test_truncation_at_t_max():
    params = SearchParams(t_max=5.0)  # less than one diffusion phase of 15 scans
    result = run(params, seed=0, target=PAPER_TARGET, starts=[(90, 5)])
    assert not result.declared and result.timed_out
    assert result.search_time == params.t_max
    assert result.declared_cell is None and result.declared_by is None
    assert not result.correct and not result.within_one
    log = result.drones[0]
    assert log.scans == 5 and log.time_scanning == 5.0 and log.flights == 0
    row = result.row()
    assert row["declared"] == 0 and (row["declared_x"], row["declared_y"]) == (-1, -1)


def test_truncation_drops_a_flight_that_would_end_after_t_max():
    params = SearchParams(t_max=16.0)
    result = run(params, seed=3, target=PAPER_TARGET, starts=[(90, 5)])
    assert not result.declared and result.search_time == 16.0
    log = result.drones[0]
    assert log.time_scanning + log.time_flying + log.time_surface <= 16.0


# --- policies ----------------------------------------------------------------------------------


@pytest.mark.parametrize("policy", sorted(POLICIES))
def test_every_policy_runs_to_completion(policy):
    result = run(SMALL, seed=1, policy=policy, target=(20, 9), starts=[(3, 25)], keep_maps=True)
    # seeded: every policy declares the target well before t_max (infotaxis, the slowest, at t = 629 of 3000),
    # and the mission's clock stops at the declaring scan
    assert result.declared and result.correct and not result.timed_out
    log = result.drones[0]
    assert log.scans > 0 and log.path[-1][3] == "scan"
    assert result.search_time == log.path[-1][0] < SMALL.t_max
    assert result.search_time == pytest.approx(log.time_scanning + log.time_flying + log.time_surface, rel=1e-12)
    # the entropy trace is the map's: its value at the start, then after every scan, ending at the final map's
    assert [t for t, _ in log.entropy] == [0.0, *(t for t, _, _, kind in log.path if kind == "scan")]
    entropy = [h for _, h in log.entropy]
    assert entropy[0] == pytest.approx(1.0, abs=1e-15)
    assert entropy[-1] == result.maps[0].entropy()
    assert entropy[-1] < entropy[0]
    # the running minimum of the trace falls (the envelope), detections may raise H briefly
    envelope = np.minimum.accumulate(entropy)
    assert envelope[-1] < envelope[len(envelope) // 2] or envelope[-1] < 0.5
    assert all(0 <= x < SMALL.b and 0 <= y < SMALL.b for _, x, y, _ in log.path)
    if policy in ("intermittent", "infotaxis"):
        assert log.surface_moves + log.flights > 0
    if policy == "infotaxis":
        assert log.flights == 0
    else:
        assert log.flights > 0


@pytest.mark.parametrize("policy", ["intermittent", "random", "levy", "sweep"])
def test_intermittent_policies_find_the_target_on_a_small_grid(policy):
    found = [run(SMALL, seed=s, policy=policy, target=(20, 9)).correct for s in range(3)]
    assert sum(found) >= 2


def test_two_drones():
    result = run(SMALL, seed=5, n_drones=2, target=(20, 9), starts=[(2, 2), (27, 27)])
    assert len(result.drones) == 2
    assert [d.start for d in result.drones] == [(2, 2), (27, 27)]
    assert result.declared and result.declared_by in (0, 1)
    for log in result.drones:
        assert log.scans > 0
    decider = result.drones[result.declared_by]
    assert decider.time_scanning + decider.time_flying + decider.time_surface == pytest.approx(result.search_time)
    row = result.row()
    assert row["scans"] == sum(d.scans for d in result.drones)
    again = run(SMALL, seed=5, n_drones=2, target=(20, 9), starts=[(2, 2), (27, 27)])
    assert again.row() == row


def solo_declaration_times(params, seed, n_drones, target):
    """Each drone of a World run alone: the drones of World do not share evidence, so the team's
    declaration must be the earliest of theirs."""
    times = []
    for i in range(n_drones):
        world = World(params, seed=seed, n_drones=n_drones, target=target)
        # keep drone i alone: same sensor and policy streams (its index), same start
        world.mission.drones = world.drones = [world.drones[i]]
        result = world.run()
        times.append(result.search_time if result.declared else np.inf)
    return times


@pytest.mark.parametrize("seed", [120, 128, 131])
def test_multi_drone_declaration_is_the_earliest_of_the_drones(seed):
    # seed 128: drone 1 alone declares at t = 14.6, inside a batch of scans that started at 12.6;
    # the world stops at the first event that starts after drone 0's declaration (23.3), before
    # it has processed drone 1's batch, and reports 23.3.
    target = (20, 9)
    team = World(SMALL, seed=seed, n_drones=3, target=target).run()
    times = solo_declaration_times(SMALL, seed, 3, target)
    assert team.declared
    assert team.search_time == pytest.approx(min(times), rel=1e-12)
    assert team.declared_by == int(np.argmin(times))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"target": (100, 5)},
        {"target": (-1, 5)},
        {"target": (5, 100)},
        {"target": "ab"},
        {"target": (1, 2, 3)},
        {"starts": [(0, 0), (1, 1)]},
        {"starts": [(0, 100)]},
        {"n_drones": 2, "starts": [(0, 0)]},
        {"n_drones": 0},
        {"policy": "teleport"},
    ],
)
def test_bad_scenarios_raise(kwargs):
    with pytest.raises(ValueError):
        World(SearchParams(), seed=0, **kwargs)


def test_policy_arguments_are_validated():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="mu"):
        make_policy("levy", SMALL, rng, mu=1.0)
    with pytest.raises(ValueError, match="neighbours"):
        make_policy("infotaxis", SMALL, rng, neighbours=6)
    with pytest.raises(ValueError, match="spacing"):
        make_policy("sweep", SMALL, rng, spacing=0.0)
    with pytest.raises(ValueError, match="policy"):
        make_policy("nope", SMALL, rng)


def test_jump_candidates_stay_on_the_grid():
    params = SearchParams(b=30, a=2.0)
    rng = np.random.default_rng(0)
    cells = jump_candidates(rng, params, (0, 0), lambda r, k: r.exponential(15.0, size=k), 500)
    assert cells.shape == (500, 2) and cells.dtype == np.int64
    assert np.all((cells >= 0) & (cells < params.b))
    # from a corner only a quarter of directions survive: all jumps land in the first quadrant
    assert len({tuple(c) for c in cells}) > 100


def test_batched_scans_are_for_a_lone_drone_only():
    from swarm.world import Mission

    with pytest.raises(ValueError, match="batch_scans"):
        Mission(SMALL, n_drones=2, batch_scans=True)
    assert Mission(SMALL, n_drones=1).batch_scans and not Mission(SMALL, n_drones=2).batch_scans
