"""The deployable processes: a world and agents as real subprocesses on loopback, through ``launch``.

Each mission is small (a 40 x 40 sea, ``a = 3``) and runs in a couple of seconds; every launch has its own
hard timeout (``--timeout``) and the test's subprocess another one above it, so nothing can hang.
"""

from __future__ import annotations

import contextlib
import json
import random
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh
from attacker import Child
from waiting import wait_until

from comms.cli.agent import agent_main
from comms.cli.world import world_main
from comms.net.zenoh_bus import make_config
from comms.processes.agent import QUERY_TIMEOUT, batches_digest
from comms.processes.launch import free_ports
from comms.processes.monitor import Monitor
from comms.processes.world import WorldService
from comms.wire.protocol import reply_to, seal, unseal, world_key
from swarm.params import SearchParams
from swarm.sea import mission_seeds
from swarm.world import Mission

pytestmark = pytest.mark.zenoh
"""Every test here opens real Zenoh sessions (or starts processes that do) on 127.0.0.1."""

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = "import sys; from comms.cli.launch import launch_main; sys.exit(launch_main(sys.argv[1:]))"
WORLD = "import sys; from comms.cli.world import world_main; sys.exit(world_main(sys.argv[1:]))"
AGENT = "import sys; from comms.cli.agent import agent_main; sys.exit(agent_main(sys.argv[1:]))"
SMALL = ["--b", "40", "--a", "3", "--t-max", "2000"]


def launch(*flags: str, timeout: float = 90.0, expect: int = 0) -> dict:
    """Run ``launch --json`` with ``flags`` in a subprocess; its report (the last line of its output)."""
    done = subprocess.run(
        [sys.executable, "-c", LAUNCH, *SMALL, "--timeout", "45", "--json", *flags],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )
    assert done.stdout.strip(), done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert done.returncode == expect, f"error: {report.get('error')}; stderr: {done.stderr[-2000:]}"
    return report


def net(port: int, *connect: int) -> list[str]:
    """Network flags of a process listening on 127.0.0.1:``port`` and connecting to the ``connect`` ports."""
    flags = ["--mode", "peer", "--no-multicast-scouting", "--listen", f"tcp/127.0.0.1:{port}"]
    for other in connect:
        flags += ["--connect", f"tcp/127.0.0.1:{other}"]
    return flags


def processes_with(marker: str) -> list[int]:
    """Pids of the processes whose command line holds ``marker`` (read from /proc)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if marker in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    pids.append(int(entry.name))
            except OSError:
                continue  # the process ended while we looked
    return pids


def test_seal_round_trip_and_tamper() -> None:
    key = b"mission key"
    data = seal({"x": 1, "y": 2, "time": 3.5}, key)
    assert unseal(data, key) == {"x": 1, "y": 2, "time": 3.5}
    assert unseal(data, b"other key") is None
    assert unseal(data[:-1] + bytes([data[-1] ^ 1]), key) is None
    assert unseal(seal({"a": 1}, None), None) == {"a": 1}
    assert unseal(b"not json", None) is None


def test_world_uses_the_missions_seed_layout() -> None:
    params = SearchParams(b=40, a=3.0)
    service = WorldService(params, seed=5, n_drones=3, target=None)
    mission = Mission(params, seed=5, n_drones=3)
    assert service.sea.targets == mission.targets
    team = {"params": params.to_dict()}
    starts = [service.start(i, {"team": team}) for i in range(3)]
    assert [(start["x"], start["y"]) for start in starts] == [d.position for d in mission.drones]
    # drone i's policy seed, as an agent process takes it, is the simulator's
    _, seeds = mission_seeds(5, 3)
    for i, policy_seed in enumerate(mission.sea.policy_seeds):
        assert np.array_equal(seeds[i][1].generate_state(4), policy_seed.generate_state(4))


def test_world_serves_only_authentic_fresh_queries_and_a_forgery_changes_nothing() -> None:
    key, other = b"k" * 32, b"o" * 32
    now = [100.0]
    service = WorldService(SearchParams(b=40, a=3.0), seed=5, n_drones=3, target=None, key=key, clock=lambda: now[0])
    run = service.run_key
    assert run is not None and run != key and len(service.run) == 16
    query = {"kind": "scan", "mission": 9, "drone": 1, "req": 1, "x": 3, "y": 4, "n": 1, "time": 0.0}
    assert service.request(1, "scan", seal(query, run), 9) == query
    assert service.request(1, "scan", seal(query, run), 9) is None  # replayed: req does not grow
    assert service.request(1, "scan", seal({**query, "req": 2}, other), 9) is None  # forged
    assert service.request(1, "scan", seal({**query, "req": 3}, key), 9) is None  # the mission's key, not the run's
    assert service.request(1, "scan", seal({**query, "req": 4, "drone": 2}, run), 9) is None  # another's
    assert service.request(1, "scan", seal({**query, "req": 5, "mission": 8}, run), 9) is None  # another mission
    assert service.request(1, "scan", seal({**query, "req": True}, run), 9) is None
    assert service.request(1, "scan", b"garbage", 9) is None
    start = {"kind": "start", "mission": 9, "drone": 2, "req": 1}
    assert service.request(2, "start", seal(start, key), 9) is None  # a start needs its challenge
    assert service.request(2, "start", seal({**start, "challenge": "a" * 32}, run), 9) is None  # under the key
    assert service.request(1, "scan", seal({**query, "req": 9, "kind": "sync"}, run), 9) is None  # another kind
    assert service.rejected == 10 and service.last_request[1] == 1
    assert set(service.contact) == {1}  # no rejected query counted as contact
    assert service.request(1, "scan", seal({**query, "req": 10}, run), 9) is not None
    # the run's nonce is given with a fresh challenge; the start reply repeats the drone's
    assert service.request(2, "start", seal({**start, "challenge": "b" * 32}, key), 9) is not None
    reply = service.start(2, {"challenge": "b" * 32, "team": service.team})
    assert reply["challenge"] == "b" * 32 and bytes.fromhex(reply["run"]) == service.run
    # presence is authenticated: drone 0, never heard, is awaited only until the barrier has been open a while
    assert service.ready() is False
    now[0] += 6.0
    assert service.ready() is True
    assert service.awaited() == [0, 1, 2]
    now[0] += 11.0
    assert service.awaited() == []  # silent for longer than the silence: gone, whatever tokens exist
    service.holding = {2}
    assert service.awaited() == [2]  # a held query: it is there


def test_a_mission_without_a_key_needs_insecure(capsys: pytest.CaptureFixture[str]) -> None:
    assert world_main(["--drones", "2", *SMALL]) == 2
    assert agent_main(["--id", "0", "--drones", "2", *SMALL]) == 2
    assert "needs a key" in capsys.readouterr().err


def test_the_world_refuses_a_start_whose_team_differs() -> None:
    params = SearchParams(b=40, a=3.0)
    team = {"params": params.to_dict(), "policy": "intermittent", "policy_kwargs": {}}
    service = WorldService(params, seed=5, n_drones=3, target=None, team=team)
    assert "refused" not in service.start(0, {"team": team})
    refusals = {
        1: {"team": {**team, "params": params.with_(lam=0.1).to_dict(), "policy": "levy"}},
        2: {},  # no team at all
    }
    reasons = {drone: service.start(drone, request)["refused"] for drone, request in refusals.items()}
    assert "lam: mission 0.05, this drone 0.1" in reasons[1]
    assert "policy: mission 'intermittent', this drone 'levy'" in reasons[1]
    assert "no parameters given" in reasons[2]
    # a refused drone is not waited for; the one that was let in is
    assert service.awaited() == [0]
    status = service.outcome(live={0, 1, 2}, seen={0, 1, 2}, force=False)
    assert status is None  # drone 0 still searches
    status = service.outcome(live={0, 1, 2}, seen={0, 1, 2}, force=True)
    assert status is not None and status["team"] == team
    assert [drone["trusted"] for drone in status["drones"]] == [False, False, False]  # nobody was heard here


@pytest.mark.slow
def test_a_drone_whose_parameters_differ_is_refused_and_says_why() -> None:
    ports = free_ports(3)  # the world, agent 0, agent 1
    mission = str(random.randrange(10**6, 10**7))  # marks these processes in the process table
    # one declarer: a team of two whose second drone is refused has nobody to confirm a declaration
    shared = ["--mission", mission, "--drones", "2", "--seed", "0", "--b", "40", "--t-max", "2000", "--insecure"]
    shared += ["--declarers", "1"]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True, "cwd": ROOT}
    commands = [
        [sys.executable, "-c", WORLD, *shared, "--a", "4", *net(ports[0])],
        [sys.executable, "-c", AGENT, "--id", "0", *shared, "--a", "4", *net(ports[1], ports[0])],
        # drone 1 was given another sensor range: the world must not let it into the mission
        [sys.executable, "-c", AGENT, "--id", "1", *shared, "--a", "3", *net(ports[2], ports[0], ports[1])],
    ]
    began = time.monotonic()
    started = [subprocess.Popen(command, **pipes) for command in commands]
    try:
        outputs = [process.communicate(timeout=45) for process in reversed(started)][::-1]
    finally:
        for process in started:
            if process.poll() is None:
                process.kill()
                process.wait()
    wall = time.monotonic() - began
    (world_out, world_err), (good_out, good_err), (bad_out, bad_err) = outputs
    # the refused agent is told at its start, and exits 2 with one line naming the parameter and both values
    assert started[2].returncode == 2, (bad_out, bad_err)
    refusal = [line for line in bad_err.splitlines() if line.startswith("agent: ")]
    assert len(refusal) == 1 and "Traceback" not in bad_err, bad_err
    assert refusal[0].startswith("agent: the world refused this drone: ")
    assert re.search(r"\ba: mission 4\.0, this drone 3\.0\b", refusal[0]), refusal[0]
    counters = json.loads(bad_out.strip().splitlines()[-1])  # still printed on the way out
    assert counters["drone"] == 1 and counters["scans"] == 0 and not counters["declared"]
    # the mission went on without it: the drone of the mission's team found the target, the world did not
    # wait for the refused one, and its status names the team it ran
    assert [process.returncode for process in started[:2]] == [0, 0], (world_err, good_err)
    status = json.loads(world_out.strip().splitlines()[-1])
    assert status["found"] and status["correct"] and status["declared_by"] == 0 and not status["forced"]
    # both were heard under the key; the one of another team was refused
    assert [(drone["trusted"], drone["refused"]) for drone in status["drones"]] == [(True, False), (True, True)]
    assert status["team"]["params"] == SearchParams(b=40, a=4.0, t_max=2000.0).to_dict()
    assert json.loads(good_out.strip().splitlines()[-1])["scans"] > 0
    assert wall < 30
    assert processes_with(f"--mission {mission}") == []


@contextlib.contextmanager
def holding_world() -> Iterator[tuple[zenoh.Session, int, Child, threading.Event, list[zenoh.Query]]]:
    """A world of the test's own (a real session on 127.0.0.1) that answers one drone's start and holds every
    scan query, with that drone running as a process: ``(session, mission, agent, asked, held)``, ``asked``
    set once a scan query is held. The held queries are released on the way out."""
    world_port, agent_port = free_ports(2)
    mission = random.randrange(10**6, 10**7)
    held: list[zenoh.Query] = []
    asked = threading.Event()

    def start(query: zenoh.Query) -> None:
        request = unseal(query.payload.to_bytes(), None)
        if request is None:
            return
        answer = {"x": 5, "y": 5, "b": 40, "challenge": request["challenge"], "run": "0" * 32}
        query.reply(world_key(mission, "start", 0), seal(reply_to(mission, 0, "start", request, answer), None))

    def hold(query: zenoh.Query) -> None:
        held.append(query)
        asked.set()

    conf = make_config(listen=[f"tcp/127.0.0.1:{world_port}"], multicast_scouting=False)
    shared = ["--mission", str(mission), "--drones", "1", "--seed", "0", *SMALL, "--insecure"]
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(zenoh.open(conf))
        stack.enter_context(session.declare_queryable(world_key(mission, "start", 0), start))
        stack.enter_context(session.declare_queryable(world_key(mission, "scan", 0), hold))
        stack.enter_context(session.liveliness().declare_token(world_key(mission, "alive")))
        agent = Child([sys.executable, "-c", AGENT, "--id", "0", *shared, *net(agent_port, world_port)])
        stack.callback(agent.close)
        assert asked.wait(timeout=20), agent.stderr()
        try:
            yield session, mission, agent, asked, held
        finally:
            for query in held:
                with query:
                    pass


def test_a_drone_whose_query_the_world_never_answers_stops_on_the_status() -> None:
    """The world may end a mission with a drone's query still unanswered (it arrived as the world's loop
    ended, so nobody releases it): the drone stops on the world's status, not at the query's 30 s timeout.

    The world holds the scan query and then puts its status, as a world ending at that moment does."""
    with holding_world() as (session, mission, agent, _, held):
        status = {"kind": "status", "mission": mission, "found": False, "forced": True}
        ended = time.monotonic()
        for _ in range(3):
            session.put(world_key(mission, "status"), seal(status, None))
            time.sleep(0.05)
        code = agent.wait(timeout=QUERY_TIMEOUT)
        stopped = time.monotonic() - ended
        out, err = agent.stdout(), agent.stderr()
        assert len(held) == 1  # the scan query the world never answered
    assert code == 0, err
    assert stopped < QUERY_TIMEOUT / 3, stopped
    counters = json.loads(out.strip().splitlines()[-1])
    assert counters["status_seen"] and counters["waiting"] is None and counters["scans"] == 0


def test_a_drone_stopped_from_outside_says_what_it_was_waiting_for() -> None:
    """SIGTERM (launch stopping a child that outstays the world) while the world holds the drone's scan
    query: the drone exits 143 and its exit line names the query it was in."""
    with holding_world() as (_, _, agent, _, _):
        agent.process.terminate()
        code = agent.wait(timeout=QUERY_TIMEOUT)
        out, err = agent.stdout(), agent.stderr()
    assert code == 128 + signal.SIGTERM, err
    counters = json.loads(out.strip().splitlines()[-1])
    assert counters["waiting"] == "query scan" and not counters["status_seen"]


@pytest.mark.slow
def test_launch_two_drones_find_the_target() -> None:
    report = launch("--drones", "2", "--seed", "0", "--insecure")
    assert report["ok"] and report["error"] is None
    assert report["found"] and report["correct"]
    assert 0 < report["search_time"] < 2000
    # every child ran to its end and was reaped by launch
    assert report["exit_codes"] == [0, 0, 0]
    assert len(report["drones"]) == 2
    # the world holds a drone that runs ahead (--max-lead): both search, however they are scheduled
    assert all(drone["scans"] > 0 for drone in report["drones"])
    # who hears how much depends on how the processes are scheduled: only the totals are certain
    assert sum(drone["sent"] for drone in report["drones"]) > 0
    assert sum(drone["received"] for drone in report["drones"]) > 0
    assert all(drone["rejected"] == 0 and drone["status_seen"] for drone in report["drones"])
    assert not report["forced"]
    print(f"launch wall time: {report['wall_seconds']:.2f} s")


# A drone with the wrong key shut out of a launched mission: tests/test_launch.py's
# test_base_port_puts_the_world_and_the_agents_on_known_ports (the same 3-drone launch, which takes JOIN_TIMEOUT).


def test_launch_fails_fast_and_stops_the_agents_when_the_world_dies() -> None:
    # a target off the 40 x 40 grid: the world refuses to start, the agents must not be left waiting
    report = launch("--drones", "2", "--insecure", "--target", "99,99", expect=1)
    assert not report["ok"] and "world exited with 2" in report["error"]
    assert report["wall_seconds"] < 20  # well before the 45 s timeout: launch did not wait for it
    assert report["exit_codes"][0] == 2 and all(code is not None for code in report["exit_codes"])


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc to find the children")
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_launch_stops_its_children_when_interrupted(sig: signal.Signals) -> None:
    mission = str(random.randrange(10**6, 10**7))  # marks this launch's children in the process table
    # the paper's 100 x 100 sea at 0.05 s per unit of time: minutes of mission, interrupted once both drones search
    (port,) = free_ports(1)
    world = f"tcp/127.0.0.1:{port}"
    argv = ["--mission", mission, "--drones", "2", "--insecure", "--time-scale", "0.05", "--timeout", "60"]
    process = subprocess.Popen(
        [sys.executable, "-c", LAUNCH, *argv, "--listen", world],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=ROOT,
    )
    try:
        # a passive listener on the world's endpoint sees the drones' clocks: mid-mission is when both are past 0
        conf = make_config(connect=[world], multicast_scouting=False)
        with Monitor(conf, int(mission), SearchParams(), None) as monitor:

            def searching() -> bool:
                drones = monitor.view.drones
                return len(drones) == 2 and all(state.clock > 0 for state in drones.values())

            wait_until(searching, 40.0, "both drones' clocks past 0 (the mission under way)", step=monitor.poll)
        assert len(processes_with(f"--mission {mission}")) == 4  # launch, the world and two agents
        process.send_signal(sig)
        code = process.wait(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert code == (130 if sig == signal.SIGINT else 128 + sig)
    assert processes_with(f"--mission {mission}") == []


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc to find the children")
@pytest.mark.slow
def test_a_drone_killed_mid_mission_is_noticed_and_the_others_finish() -> None:
    mission = str(random.randrange(10**6, 10**7))  # marks this launch's children in the process table
    # killed once launch's monitor sees drone 1's clock at 5 a.u.: mid-search whatever the machine's load
    # (the mission is decided later, at 0.2 s per unit of time)
    began = time.monotonic()
    report = launch(
        *("--mission", mission, "--drones", "4", "--seed", "0", "--insecure", "--time-scale", "0.2"),
        *("--kill-drone", "1", "--kill-at-clock", "5"),
        *("--period", "5"),  # evidence every 5 units of time: the mission is decided well within the timeout
        timeout=60.0,
    )
    wall = time.monotonic() - began
    assert report["ok"] and report["error"] is None
    assert report["killed"]["drone"] == 1 and report["killed"]["running"]  # launch killed it, while it ran
    assert report["killed"]["clock"] >= 5.0
    assert report["found"] and report["correct"] and report["declared_by"] != 1
    # the world noticed its token go: it did not wait for it, and reports it gone (the others not)
    world_drones = report["world_drones"]
    assert [drone["gone"] for drone in world_drones] == [False, True, False, False]
    assert not world_drones[1]["alive"] and all(world_drones[i]["alive"] for i in (0, 2, 3))
    assert 0 < world_drones[1]["clock"] < report["search_time"]  # it was killed mid-search
    assert not report["forced"]  # decided on the live drones' clocks, not by the grace timeout
    # the other drones noticed too, and ran to the world's status
    for i in (0, 2, 3):
        assert 1 in report["drones"][i]["peers_gone"] and report["drones"][i]["status_seen"]
    # the killed child's SIGKILL is launch's doing; every other child exited 0, and none is left running
    assert report["exit_codes"] == [0, 0, -signal.SIGKILL, 0, 0]
    assert processes_with(f"--mission {mission}") == []
    assert wall < 60
    print(f"fault test wall time: {wall:.2f} s (launch: {report['wall_seconds']:.2f} s)")


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc to find the children")
@pytest.mark.slow
def test_a_drone_that_joins_late_catches_up_on_the_keyframes() -> None:
    mission = str(random.randrange(10**6, 10**7))  # marks this launch's children in the process table
    # drone 2's process starts once launch's monitor sees drones 0 and 1 at 3 a.u.: it joins mid-search
    began = time.monotonic()
    report = launch(
        *("--mission", mission, "--drones", "3", "--seed", "0", "--insecure", "--time-scale", "0.2"),
        *("--late-drone", "2", "--late-at-clock", "3"),
        *("--period", "1"),  # scans go out (and into the logs) every unit of time, not only on leaving a cell
        timeout=60.0,
    )
    wall = time.monotonic() - began
    assert report["ok"] and report["error"] is None
    assert report["found"] and report["correct"] and not report["forced"]
    assert report["late"]["drone"] == 2 and report["late"]["clock"] >= 3.0 and report["exit_codes"] == [0, 0, 0, 0]
    late = report["drones"][2]
    assert late["late"] and late["status_seen"] and late["scans"] > 0  # it joined and searched
    # on joining it requested the others' logs and fused them: for each origin, what it then held of that
    # origin's scans is exactly the log the origin served (the same batches: the digest the origin took
    # of its log when it served it, as many batches held as the log has, and the evidence they add)
    caught_up = late["caught_up"]
    assert sorted(caught_up) == ["0", "1"]
    for origin in (0, 1):
        fused = caught_up[str(origin)]
        served = {(k["seq"], k["time"], k["digest"]) for k in report["drones"][origin]["keyframes_served"]}
        assert (fused["seq"], fused["time"], fused["digest"]) in served
        assert fused["held_batches"] == fused["batches"] and fused["max_abs_diff"] == 0.0, fused
        # mid-mission: the origin had searched (its log is not empty) and the mission went on
        assert fused["batches"] > 0 and fused["digest"] != batches_digest(())
        assert 0 < fused["time"] < report["search_time"]
    assert processes_with(f"--mission {mission}") == []
    assert wall < 60
    print(f"late-join test wall time: {wall:.2f} s (launch: {report['wall_seconds']:.2f} s)")


@pytest.mark.slow
def test_a_restarted_drone_takes_back_its_evidence_and_resumes() -> None:
    mission = str(random.randrange(10**6, 10**7))
    # drone 1 is SIGKILLed once its clock is at 5 a.u., mid-search, and started again at once; it resumes
    # where it scanned last, at its clock
    report = launch(
        *("--mission", mission, "--drones", "3", "--seed", "0", "--insecure", "--time-scale", "0.2"),
        *("--kill-drone", "1", "--kill-at-clock", "5", "--restart"),
        *("--period", "1"),  # as in the late-join test: the others hold drone 1's scans when it is killed
        timeout=60.0,
    )
    assert report["ok"] and report["found"] and report["correct"] and not report["forced"]
    assert report["killed"]["running"] and report["restarted"]["drone"] == 1
    assert report["exit_codes"] == [0, 0, 0, 0]  # the new run of drone 1 ended cleanly
    again = report["drones"][1]
    assert again["resumed"] and again["status_seen"] and again["scans"] > 0
    # it took back, bit for bit, the batches of its earlier run that the others held: the copy one holder
    # served, or the union of the holders' copies (each may miss some), never an empty log
    restored = again["restored"]
    copies = {i: [c for c in report["drones"][i]["copies_served"] if c["origin"] == 1] for i in (0, 2)}
    assert restored["holders"] and set(restored["holders"]) <= {i for i in (0, 2) if copies[i]}
    served = {(c["seq"], c["digest"]) for i in restored["holders"] for c in copies[i]}
    if (restored["seq"], restored["digest"]) not in served:
        # the union of several copies: newest batch the newest any holder had
        assert len(restored["holders"]) > 1 and restored["seq"] == max(seq for seq, _ in served)
    assert restored["batches"] > 0 and restored["digest"] != batches_digest(())
    assert sorted(again["caught_up"]) == ["0", "2"]
    assert processes_with(f"--mission {mission}") == []
