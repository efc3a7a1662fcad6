"""Several targets, static or moving, in a mission of processes (``launch --targets K``), and forged notices.

The world judges each declaration at its time against the targets not found yet and tells the team of every
judged declaration but the last (a sealed notice on ``swarm/<M>/world/declared``); the agents clear its cell
and search on until the ``K``-th; in lockstep the mission is the simulator's, bit for bit. Each mission is
small (3 drones, a 30 x 30 or 40 x 40 sea, ``a = 3``) and takes a few seconds; every launch has its own
``--timeout`` and its subprocess a hard one above it.
"""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
import zenoh
from attacker import PARAMS, Attacker, Launch

from comms.net.auth import credentials
from comms.wire.protocol import NOTICE, Notice, world_key
from envs.cli.experiments import SwarmScenario
from swarm.params import SearchParams
from swarm.sensor import Cell
from swarm.world import Mission

# whole missions as processes: the slow tier, as the other process tests
pytestmark = [pytest.mark.zenoh, pytest.mark.slow]
"""Every test here starts processes that open real Zenoh sessions on 127.0.0.1."""

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = "import sys; from comms.cli.launch import launch_main; sys.exit(launch_main(sys.argv[1:]))"
TINY = ["--b", "30", "--a", "3", "--t-max", "2000"]
TINY_PARAMS = SearchParams(b=30, a=3.0, t_max=2000.0)
"""The parameters :data:`TINY` gives the mission."""
DRONES = 3
MOVING = ["--target-D", "0.05", "--filter-D", "0.05"]
"""Targets on a random walk, and a filter that predicts it."""
ATTEMPTS = 3
"""Missions of moving targets run at most, until one has found both: the model itself declares a neighbour of a
moving target now and then (6 of the simulator's 100 missions of seeds 0-99 here, each one cell off; none of
100 static ones), and free-running processes are not reproducible."""
NOTICE_GAP = 3.0
"""Mission time from the world's judging a declaration to the end at which every drone has heard its notice:
the world judges it once every drone's clock has passed it, and holds a drone more than ``--max-lead`` (1)
ahead, so every drone makes scans after the notice is put."""
WRONG = b"not the mission's key, 32 bytes."
"""The key the attacker tags with (it has none of the mission's)."""


def launch(*flags: str) -> dict[str, Any]:
    """``launch --json`` of a :data:`TINY` mission of :data:`DRONES` with ``flags`` (a generated key); its report."""
    done = subprocess.run(
        [sys.executable, "-c", LAUNCH, *TINY, "--drones", str(DRONES), "--timeout", "45", "--json", "--quiet", *flags],
        capture_output=True,
        text=True,
        timeout=90,
        cwd=ROOT,
    )
    assert done.stdout.strip(), done.stderr
    report: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    assert done.returncode == 0, f"error: {report.get('error')}; stderr: {done.stderr[-2000:]}"
    return report


def cells(value: Any) -> set[Cell]:
    """The cells of a JSON list of ``[x, y]``."""
    return {(int(x), int(y)) for x, y in value}


def assert_every_target_found(report: dict[str, Any], k: int) -> None:
    """The mission ran to its ``K``-th declaration, each of which found a target, and every child exited 0;
    no agent knew of a declared cell but the world's declarations and its own, and each took the world's
    notices of the declarations before the last (when the last came at least :data:`NOTICE_GAP` later: the
    drones then all scanned after the world had put them, and their outcome can come no sooner)."""
    assert report["ok"] and report["found"] and not report["forced"], report.get("error")
    assert report["exit_codes"] == [0] * (DRONES + 1), (report["stderr"], report["drones"])
    targets, declarations = report["targets"], report["declarations"]
    assert len(targets) == k and len(declarations) == k
    assert all(t["found_time"] is not None and t["found_by"] in range(DRONES) for t in targets), targets
    assert report["correct"] and report["false_declarations"] == 0
    # judged in time order; the last ended the mission
    times = [d["time"] for d in declarations]
    assert times == sorted(times) and report["search_time"] == times[-1]
    assert sorted(t["found_time"] for t in targets) == times
    judged = cells(d["cell"] for d in declarations)
    told = cells(d["cell"] for d in declarations[:-1]) if times[-1] - times[-2] >= NOTICE_GAP else set()
    for drone in report["drones"]:
        assert drone["status_seen"] and set(drone["notices"]) <= set(range(k - 1)), drone
        own = {(d["x"], d["y"]) for d in drone["declarations"]}
        known = cells(drone["declared_cells"])
        assert told <= known <= judged | own, (drone["drone"], known, judged, own)
        assert len(drone["notices"]) == k - 1 or not told, drone


@pytest.mark.parametrize("seed", [0, 3])
def test_two_static_targets_are_both_found(seed: int) -> None:
    report = launch("--seed", str(seed), "--targets", "2")
    assert_every_target_found(report, 2)
    # the world's targets are the simulator's (its seed layout), each found where it is
    expected = Mission(TINY_PARAMS.with_(targets=2), seed=seed, n_drones=DRONES, record=False).targets
    assert [tuple(t["cell"]) for t in report["targets"]] == expected
    assert "target_tracks" not in report


def cell_of(x: float, b: int) -> int:
    """The cell of coordinate ``x`` (:class:`swarm.sea.TargetWalk`'s: the edges' outer halves are the edge
    cells')."""
    return min(max(math.floor(x + 0.5), 0), b - 1)


@pytest.mark.parametrize("seed", [0, 3])
def test_two_moving_targets_are_both_found(seed: int) -> None:
    for _ in range(ATTEMPTS):
        report = launch("--seed", str(seed), "--targets", "2", *MOVING)
        if report["false_declarations"] == 0:
            break
        # the model's miss, not the protocol's: a cell next to a target not found yet
        assert report["ok"] and all(d["within_one"] for d in report["declarations"]), report["declarations"]
        print(f"seed {seed}: a false declaration, next to a target ({report['declarations']}): run again")
    assert_every_target_found(report, 2)
    assert report["team"]["params"]["target_D"] == report["team"]["params"]["filter_D"] == 0.05
    tracks = report["target_tracks"]
    starts = Mission(TINY_PARAMS.with_(targets=2), seed=seed, n_drones=DRONES, record=False).targets
    for k, (target, track) in enumerate(zip(report["targets"], tracks, strict=True)):
        assert tuple(track[0][1:]) == starts[k] and track[0][0] == 0.0  # the walk starts at the drawn cell
        assert len({(x, y) for _, x, y in track}) > 1, track  # and moves
        # judged at the declaration's time: the cell found is where the walk was then
        when = target["found_time"]
        _, x, y = [point for point in track if point[0] <= when][-1]
        assert [cell_of(x, TINY_PARAMS.b), cell_of(y, TINY_PARAMS.b)] == target["cell"], (k, target, when)
    print(
        f"2 moving targets (seed {seed}): found at {[t['found_time'] for t in report['targets']]}, "
        f"search time {report['search_time']:.1f}, wall {report['wall_seconds']:.2f} s"
    )


@pytest.mark.parametrize("motion", [[], MOVING], ids=["static", "moving"])
def test_two_targets_in_lockstep_are_the_simulators_mission(motion: list[str]) -> None:
    """In lockstep the world grants no step past a declaration it has not judged, and each drone waits for
    the notices the world counted in its grant: every drone clears a declared cell at its first point after
    the declaration, as the simulator's drones do, and the mission is the environment's, bit for bit."""
    seed = 1
    report = launch("--seed", str(seed), "--targets", "2", "--lockstep", *motion)
    assert_every_target_found(report, 2)
    # one declarer: a team's default with several targets (swarm.cli.options.team_declarers)
    params = TINY_PARAMS.with_(targets=2, **({"target_D": 0.05, "filter_D": 0.05} if motion else {}))
    env = SwarmScenario(params=params, n_drones=DRONES, mode="fusion+intent").run(seed)
    found = sorted(t["found_time"] for t in report["targets"])
    assert [env["time_to_1"], env["time_to_2"], env["search_time"]] == [*found, report["search_time"]]
    assert [env["declared_x"], env["declared_y"]] == report["declared_cell"]
    assert sum(drone["published"] for drone in report["drones"]) == env["messages_sent"]


def test_forged_and_replayed_notices_change_no_agents_map(tmp_path: Path) -> None:
    """A password holder (Zenoh admits it; it has not the key) puts, from before the start to the end, notices
    of declarations on the world's notice key: of both targets' cells and of a decoy cell, numbered as the
    world numbers them, untagged, tagged under a key of its own, under its Zenoh password, truncated, or under
    the mission's key (not the run's); and it replays every authentic notice the world puts. Taken, a forgery
    would clear a target's cell in every map, and a replay clear it again."""
    key_file = tmp_path / "mission.key"
    key_file.write_bytes(os.urandom(32))
    key = key_file.read_bytes()
    mission = random.randrange(10**6, 10**7)
    params = PARAMS.with_(targets=2)
    targets = Mission(params, seed=0, n_drones=DRONES, record=False).targets
    decoy = next(cell for cell in ((0, 0), (0, 1)) if cell not in targets)
    run = Launch(key_file, mission, 0, "--targets", "2", drones=DRONES)
    _, password = credentials(key, mission)
    notices = [Notice(number, 0, cell, 1.0) for number in range(3) for cell in (*targets, decoy)]
    forged = [notice.sealed(mission, wrong) for notice in notices for wrong in (WRONG, None, password.encode(), key)]
    forged += [data[:-1] for data in forged[::4]] + [os.urandom(40)]
    heard: set[bytes] = set()
    lock = threading.Lock()
    where = world_key(mission, NOTICE)

    def hear(sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        if data not in forged:  # the world's own (or the attacker's replays of it)
            with lock:
                heard.add(data)

    def forge(attacker: Attacker) -> None:
        while not attacker.stop.is_set():
            with lock:
                authentic = list(heard)
            for data in [*forged, *authentic]:
                attacker.put(where, data)
            attacker.stop.wait(0.005)

    forger = Attacker(run.ports, mission, key, tmp_path / "holder")
    with forger:
        forger.watch(where, hear)
        forger.spawn(forge)
        with run:
            report = run.wait()
    assert not forger.errors, forger.errors
    assert_every_target_found(report, 2)
    assert [tuple(t["cell"]) for t in report["targets"]] == targets
    # the forgeries reached the agents, which dropped them (an agent's world link is reached only once the
    # attacker has learnt its address by gossip: not always, as with test_attacks' forged statuses); no agent
    # took a notice but the world's (number 0), nor knew the decoy declared
    rejected = [drone["notices_rejected"] for drone in report["drones"]]
    assert sum(rejected) > 0, rejected
    for drone in report["drones"]:
        assert decoy not in cells(drone["declared_cells"]), drone
    # the world's state: its declarations are its drones', none of the decoy
    assert all(d["drone"] in range(DRONES) and tuple(d["cell"]) != decoy for d in report["declarations"])
    replayed = [drone["notices_replayed"] for drone in report["drones"]]
    if heard:
        # the world's notice, replayed while the mission went on: the agents dropped the copies
        assert len(heard) == 1 and sum(replayed) > 0, (len(heard), replayed)
    print(
        f"forged notices: {forger.sent} put ({len(heard)} authentic heard and replayed); the agents dropped "
        f"{rejected} forged and {replayed} replayed"
    )
