"""A declaration that must be confirmed (``declarers = 2``, swarm/sea.py's ``Sea.declare``): one drone's say-so
makes a suspect, a second drone's declaration of the same cell is judged; in the simulator and the processes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from comms.wire.bus import CommModel
from envs import ThreatSearchEnv
from envs.byzantine import Byzantine
from envs.cli.experiments import SIMULATION_KEY, SwarmScenario
from envs.team import Team
from swarm.params import SearchParams
from swarm.sea import Declaration, Sea
from swarm.sensor import Cell
from swarm.world import Mission, SearchResult

SMALL = SearchParams(b=30, a=2.0, t_max=2000.0, declarers=2)


def test_a_cell_is_judged_once_two_distinct_drones_declared_it() -> None:
    sea = Sea(SMALL, 0, n_drones=3, target=(5, 5))
    assert sea.declare(1.0, 0, (5, 5), (5, 6)) is None
    assert sea.suspects == {(5, 5): [0]}
    assert sea.declare(2.0, 0, (5, 5)) is None  # the same drone again confirms nothing
    assert sea.declare(2.5, 2, (9, 9)) is None
    judged = sea.declare(3.0, 1, (5, 5), (5, 7))
    assert judged is not None and (judged.time, judged.drone, judged.target, judged.distance) == (3.0, 1, 0, 2.0)
    assert sea.decided and sea.suspects == {(9, 9): [2]} and sea.declarations == [judged]


def test_with_one_declarer_every_declaration_is_judged() -> None:
    sea = Sea(SMALL.with_(declarers=1), 0, n_drones=3, target=(5, 5))
    judged = sea.declare(1.0, 0, (4, 4))
    assert judged is not None and judged.target is None and sea.suspects == {}


def test_a_mission_needs_as_many_drones_as_declarers() -> None:
    with pytest.raises(ValueError, match="declarers=2 needs as many drones: the mission has 1"):
        Mission(SMALL, n_drones=1)
    with pytest.raises(ValueError, match="declarers=0 is out of range"):
        SearchParams(declarers=0)
    with pytest.raises(ValueError, match="declarers=2 needs as many drones: the env has 1"):
        ThreatSearchEnv(1, SMALL)


@pytest.mark.parametrize("seed", range(4))
def test_a_team_confirms_its_finds_and_a_false_declaration_decides_nothing(seed: int) -> None:
    """A fused team finds the target with two declarers as with one, a little later; a liar's declaration of a
    random cell at time 0 stays a suspect, and the mission is the honest team's."""
    comm = CommModel()
    one = Team(SMALL.with_(declarers=1), seed, n_drones=3, comm=comm, key=SIMULATION_KEY).run()
    two = Team(SMALL, seed, n_drones=3, comm=comm, key=SIMULATION_KEY).run()
    assert two.correct and two.search_time >= one.search_time
    lied = Team(SMALL, seed, n_drones=3, comm=comm, key=SIMULATION_KEY, byzantine=Byzantine(1, "false-declaration"))
    result = lied.run()
    assert result.search_time == two.search_time and result.declarations == two.declarations
    assert [drones for cell, drones in lied.mission.sea.suspects.items() if 3 in drones] == [[3]]


def declarations_made(seed: int) -> tuple[list[tuple[int, Cell]], SearchResult]:
    """Every declaration made in mission ``seed`` of a fused team of 4 (suspects too), and the outcome."""
    team = Team(SMALL, seed, n_drones=4, comm=CommModel(), key=SIMULATION_KEY)
    made: list[tuple[int, Cell]] = []
    declare = team.mission.sea.declare

    def spy(time: float, drone: int, cell: Cell, position: Cell | None = None) -> Declaration | None:
        made.append((drone, cell))
        return declare(time, drone, cell, position)

    team.mission.sea.declare = spy  # type: ignore[method-assign]
    return made, team.run()


def test_the_judged_declaration_follows_a_suspect_by_another_drone() -> None:
    """Over missions of a team of 4, the drone whose declaration is judged had a suspect of that cell made by
    another drone before it: the mission's declarations are never one drone's."""
    for seed in range(6):
        made, result = declarations_made(seed)
        last = result.declarations[-1]
        assert any(drone != last.drone and cell == last.cell for drone, cell in made), made


LAUNCH = "import sys; from comms.cli.launch import launch_main; sys.exit(launch_main(sys.argv[1:]))"


@pytest.mark.slow
@pytest.mark.zenoh
def test_processes_in_lockstep_confirm_as_the_simulator_does() -> None:
    """Three drone processes with ``--declarers 2`` in lockstep (launch's drones announce their intents): the
    mission is the environment's in mode fusion+intent, bit for bit, and a little later than with one declarer."""
    seed = 2
    flags = ["--b", "30", "--a", "2", "--t-max", "2000", "--declarers", "2", "--drones", "3", "--seed", str(seed)]
    done = subprocess.run(
        [sys.executable, "-c", LAUNCH, *flags, "--insecure", "--lockstep", "--timeout", "60", "--json", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    env = SwarmScenario(params=SMALL, n_drones=3, mode="fusion+intent").run(seed)
    one = SwarmScenario(params=SMALL.with_(declarers=1), n_drones=3, mode="fusion+intent").run(seed)
    assert report["found"] and report["correct"]
    assert report["search_time"] == env["search_time"] > one["search_time"]
    assert [env["declared_x"], env["declared_y"]] == report["declared_cell"]


@pytest.mark.parametrize(
    ("flags", "declarers"),
    [
        (["--drones", "2"], 2),  # a team of processes: any of its drones may be compromised
        (["--drones", "1"], 1),  # nobody could confirm
        (["--drones", "3", "--declarers", "1"], 1),  # as given
        (["--drones", "3", "--targets", "2"], 1),  # several targets: an option
        (["--drones", "3", "--target-D", "0.05", "--filter-D", "0.05"], 1),  # a moving target: an option
    ],
)
def test_a_team_of_processes_confirms_its_declarations_by_default(flags: list[str], declarers: int) -> None:
    from comms.cli.options import parse_command
    from comms.cli.world import add_world_arguments, world_config

    args = parse_command(add_world_arguments, [*flags, "--insecure"], "world")
    assert world_config(args).mission.params.declarers == declarers
