"""Attacks on a keyed mission of processes: a real attacker's Zenoh session on 127.0.0.1 against ``launch``.

Each mission is small (4 drones on a 40 x 40 sea, ``a = 3``, a key file), on ports known in advance
(``launch --base-port``), and the attacker (``tests/attacker.py``: :class:`attacker.Attacker`) connects to
every one of them before they listen. Two kinds of attacker:

- the *outsider* has neither key nor password: Zenoh refuses its session outright, so it sees no token and
  nothing it puts arrives (no counter of the mission moves);
- the *password holder* has the mission's Zenoh credentials (:func:`comms.net.auth.apply`) but not the key: Zenoh
  admits it, it hears everything, declares tokens and queryables and puts anything, but it cannot tag. This
  exercises the message-level defences: the mission must still end found and correct, and what it sent be
  rejected (and counted where the protocol counts it).

Every wait is bounded: each launch has its own ``--timeout`` and :class:`~attacker.Launch` a hard one
above it; every attacker thread stops when the test leaves its block.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import re
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from attacker import (
    DRONES,
    PARAMS,
    Attacker,
    Launch,
    Team,
    attacking,
    mission_id,
    processes_with,
    run_launch,
    summary,
    target_of,
)

from comms.net.auth import credentials
from comms.processes.world import BARRIER_WAIT, SILENCE
from comms.wire.message import Kind, Phase
from comms.wire.peer import DronePeer
from comms.wire.protocol import SEAL_TAG_SIZE, parse_key, seal

pytestmark = [pytest.mark.zenoh, pytest.mark.slow]
"""Real missions on 127.0.0.1 under attack: about three minutes on 2 cores."""

SEED = 0
"""The seed of most missions here (target :func:`target_of(SEED) <attacker.target_of>`)."""
OTHER_SEED = 1
"""Another seed, another target: the second mission of the replay and concurrency tests."""
WRONG = b"not the mission's key, 32 bytes."
"""The key the attacker tags with (it has none of the mission's)."""
FLOOD_BOUND = 10.0
"""A flooded mission's wall time must stay below this many times the unflooded one's (the target is 3)."""
OUTSIDER_BOUND = 3.0
"""An outsider's mission's wall time must stay below this many times the unattacked one's: nothing of its
arrives, but its flood runs on the same machine (about 1.3-1.7 here, on 2 CPUs)."""
FAST_RETRY_CFG = "connect/retry:{period_init_ms:20,period_max_ms:100,period_increase_factor:1.5}"


needs_proc = pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc to find the children")


@pytest.fixture(scope="module")
def key(key_file: Path) -> bytes:
    return key_file.read_bytes()


def holder(run: Launch, key: bytes, tmp_path: Path, name: str = "holder", **kwargs: Any) -> Attacker:
    """A password holder of ``run``'s mission: Zenoh admits it, but it has not the key."""
    return Attacker(run.ports, run.mission, key, tmp_path / name, **kwargs)


def outsider(run: Launch, **kwargs: Any) -> Attacker:
    """An attacker with neither key nor password."""
    return Attacker(run.ports, run.mission, None, **kwargs)


def assert_found(report: dict[str, Any], seed: int = SEED) -> None:
    """The mission ran to its end, found the target of ``seed`` and declared exactly it; no traceback."""
    assert report["ok"], summary(report)
    assert report["found"] and report["correct"], summary(report)
    assert report["target"] == target_of(seed) and report["declared_cell"] == target_of(seed), summary(report)
    assert all("Traceback" not in text for text in report["stderr"].values()), summary(report)


def counters(report: dict[str, Any], name: str) -> list[int]:
    """Every agent's counter ``name`` (0 when it printed none)."""
    return [drone.get(name, 0) or 0 for drone in report["drones"]]


def request_of(payload: bytes) -> dict[str, Any]:
    """The JSON of a sealed query (anyone on the session can read it; only the tag is secret)."""
    try:
        obj = json.loads(payload[:-SEAL_TAG_SIZE])
    except ValueError:
        return {}
    return obj if isinstance(obj, dict) else {}


def drone_of(key: str) -> int:
    """The drone id a key names: ``.../world/<what>/<id>`` or ``swarm/<M>/drone/<id>/...``."""
    last = key.rsplit("/", 1)[1]
    return int(last) if last.isdigit() else parse_key(key).drone


def forged_codec(mission: int, origin: int, key: bytes | None = WRONG) -> list[bytes]:
    """Well-formed codec messages of ``origin`` (the mission's grid and parameter fingerprint) tagged under
    ``key`` (None: untagged): an INTENT, a POSE and a LOG, which a receiver checks down to the tag."""
    peer = DronePeer(PARAMS, origin, mission=mission, key=key)
    peer.scanned(1.0, (5, 5), 3, np.array([[5, 6]], dtype=np.int64))
    peer.flush(2.0)
    log = peer.keyframe(2.0)
    assert log is not None
    return [peer.intent(2.0, (3, 3)).data, peer.pose(2.0, (3, 3), Phase.SCAN).data, log]


def forged_controls(mission: int, drone: int, password: str, deep: bool = True) -> list[bytes]:
    """Declarations and reports of ``drone`` as an attacker can make them: JSON of the right shape, tagged
    under a key of its own, under the Zenoh password it holds, untagged, with a truncated tag, or random
    (and, with ``deep``, 100 kB of nested brackets)."""
    objects = [
        {"mission": mission, "drone": drone, "x": 1, "y": 2, "time": 0.0},
        {"mission": mission, "drone": drone, "time": 1e6, "done": True, "published": 0},
    ]
    out = [os.urandom(40), os.urandom(SEAL_TAG_SIZE), b"{}", *([b"[" * 100_000] if deep else [])]
    for obj in objects:
        out += [seal(obj, WRONG), seal(obj, password.encode()), seal(obj, None), seal(obj, WRONG)[:-1]]
    return out


# ---- the unattacked reference and a recording of a whole mission


@pytest.fixture(scope="module")
def baseline(key_file: Path) -> dict[str, Any]:
    """The mission of :data:`SEED` with nobody attacking, twice: the reference wall time is their mean (one
    run's varies by a fifth or so here)."""
    reports = [run_launch(key_file, mission_id(), SEED) for _ in range(2)]
    for report in reports:
        assert_found(report)
    return {**reports[0], "wall_seconds": sum(report["wall_seconds"] for report in reports) / len(reports)}


def _record(key_file: Path, key: bytes, directory: Path) -> tuple[Launch, Attacker, dict[str, Any]]:
    """One mission of :data:`SEED` recorded by a password holder (see :func:`recording`)."""
    run = Launch(key_file, mission_id(), SEED)
    recorder = holder(run, key, directory, record=True)
    with attacking(run, recorder):
        for i in range(DRONES):
            for what in ("start", "scan"):
                recorder.queryable(f"swarm/{run.mission}/world/{what}/{i}", lambda where, query: [])
        report = run.wait()
        status_key = f"swarm/{run.mission}/world/status"
        # the status is put last: wait for it to arrive
        assert recorder.until(lambda: any(key == status_key for key, _ in list(recorder.samples)), 5.0)
    assert_found(report)
    return run, recorder, report


@pytest.fixture(scope="module")
def recording(key_file: Path, key: bytes, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Mission A (:data:`SEED`) recorded whole by a password holder: every sample on ``swarm/<M>/**``, every
    liveliness token, and the start and scan queries (its queryables on the world's keys take them and
    finalize them without a reply, which costs the mission nothing: the world's reply is kept).

    A recording is only useful whole. Its session reaches each process as that process starts listening; on a
    loaded machine a short mission has once ended before the recorder reached one drone (none of its samples
    recorded): the mission is then recorded again, at most twice more."""
    for _ in range(3):
        run, recorder, report = _record(key_file, key, tmp_path_factory.mktemp("recorder"))
        keys = {key for key, _ in recorder.samples}
        tokens = {token for token, _ in recorder.tokens}
        reached = all(
            f"swarm/{run.mission}/drone/{i}/report" in keys and f"swarm/{run.mission}/alive/{i}" in tokens
            for i in range(DRONES)
        )
        if reached:
            break
    # what it holds: the status, every drone's declarations or reports and evidence, their tokens, queries
    assert f"swarm/{run.mission}/world/status" in keys, sorted(keys)
    assert reached, f"three recordings each missed a drone: {sorted(keys)}"
    assert any(key.endswith("/evidence") for key in keys)
    # (a drone whose start query went out before the recorder reached its session is missing here)
    assert any("/start/" in key for key, _ in recorder.queries) and any("/scan/" in key for key, _ in recorder.queries)
    return {
        "mission": run.mission,
        "samples": list(recorder.samples),
        "tokens": sorted({token for token, up in recorder.tokens if up}),
        "queries": list(recorder.queries),
        "report": report,
    }


def replay(recorded: dict[str, Any], pause: float = 0.05) -> Callable[[Attacker], None]:
    """Declare every recorded token, then put every recorded sample and send every recorded query again, in
    the recorded order, over and over (``pause`` seconds between two passes) until stopped."""

    def attack(attacker: Attacker) -> None:
        for token in recorded["tokens"]:
            attacker.token(token)
        while not attacker.stop.is_set():
            for key, data in recorded["samples"]:
                attacker.put(key, data)
            for key, data in recorded["queries"]:
                attacker.ask(key, data)
            attacker.stop.wait(pause)

    return attack


def flood(mission: int, password: str) -> Sequence[Callable[[Attacker], None]]:
    """At the attacker's full rate, garbage on every drone's evidence, pose and intent keys and control keys,
    and the world's status (puts, one thread), and queries on the world's start keys, every drone's keyframe
    key and the world's scan keys (another thread, which shares the interpreter with the
    first: together about 60-85 000 messages per second here). The payloads cost the receivers the most they
    can: well-formed messages of the mission that fail only at their tag, and random bytes."""
    puts: list[tuple[str, bytes]] = []
    for i in range(DRONES):
        codec = [*forged_codec(mission, i), os.urandom(40)]
        for channel in ("evidence", "pose", "intent"):
            puts += [(f"swarm/{mission}/drone/{i}/{channel}", data) for data in codec]
        controls = forged_controls(mission, i, password, deep=False)
        for what in ("declare", "report"):
            puts += [(f"swarm/{mission}/drone/{i}/{what}", data) for data in controls]
    status = {"mission": mission, "found": True, "correct": False, "declared_cell": [0, 0], "drones": []}
    puts += [(f"swarm/{mission}/world/status", seal(status, WRONG))]
    gets: list[tuple[str, bytes]] = []
    for i in range(DRONES):
        request = {"mission": mission, "drone": i, "req": 2**62, "x": 0, "y": 0, "n": 1, "time": 0.0}
        gets += [(f"swarm/{mission}/world/scan/{i}", seal(request, WRONG))]
        gets += [(f"swarm/{mission}/world/start/{i}", seal({**request, "challenge": "0" * 32}, WRONG))]
        gets += [(f"swarm/{mission}/drone/{i}/keyframe", b"")]
    random.Random(7).shuffle(puts)

    def put_all(attacker: Attacker) -> None:
        session = attacker.session
        while not attacker.stop.is_set():
            for key, data in puts:
                session.put(key, data)
            attacker.sent += len(puts)

    def ask_all(attacker: Attacker) -> None:
        while not attacker.stop.is_set():
            for key, data in gets:
                attacker.ask(key, data, timeout=0.5)

    return put_all, ask_all


def ratio(report: dict[str, Any], baseline: dict[str, Any]) -> float:
    return float(report["wall_seconds"] / baseline["wall_seconds"])


# ---- (a) record and replay across two missions


def test_a_recorded_mission_replayed_into_the_next_one_changes_nothing(
    key_file: Path, key: bytes, tmp_path: Path, recording: dict[str, Any]
) -> None:
    """Mission B has A's id and key but another seed (another target); everything recorded of A (samples,
    tokens, start and scan queries) is replayed into it from before its start, repeatedly."""
    assert target_of(OTHER_SEED) != target_of(SEED)
    run = Launch(key_file, recording["mission"], OTHER_SEED)
    with attacking(run, holder(run, key, tmp_path), replay(recording)) as replayer:
        report = run.wait()
    assert not replayer.errors, replayer.errors
    # B found its own target: no replayed declaration or status of A decided it
    assert_found(report, OTHER_SEED)
    assert report["declared_cell"] != recording["report"]["declared_cell"]
    assert replayer.sent > len(recording["samples"])  # more than one pass
    # A's scan queries, declarations and reports are under A's run key: B's world dropped them
    assert report["rejected"] > 0
    # A's status (A's run key) reached B's agents and was dropped; so was A's evidence
    assert sum(counters(report, "status_rejected")) > 0
    assert sum(counters(report, "rejected")) > 0
    assert all(drone["trusted"] for drone in report["world_drones"])
    print(f"replay: {replayer.sent} messages replayed; world rejected {report['rejected']}")


# ---- (b) liveliness spoofing around a kill


@needs_proc
def test_a_spoofed_token_does_not_keep_a_killed_drone_waited_for(key_file: Path, key: bytes, tmp_path: Path) -> None:
    """The attacker holds a token on ``alive/1`` for the whole mission; launch SIGKILLs drone 1 after 1 s."""
    began = time.monotonic()
    run = Launch(key_file, mission_id(), SEED, "--kill-drone", "1", "--kill-after", "1")
    spoofer = holder(run, key, tmp_path)
    with spoofer:
        spoofer.token(f"swarm/{run.mission}/alive/1")
        with run:
            report = run.wait()
    wall = time.monotonic() - began
    assert report["killed"]["drone"] == 1 and report["killed"]["running"]
    assert_found(report)
    assert report["declared_by"] != 1
    victim = report["world_drones"][1]
    # the world heard the spoofed token (drone 1 is "alive" to it), yet did not wait for it past the silence
    assert victim["alive"], victim
    assert victim["gone"] or victim["silent"], victim
    assert all(report["world_drones"][i]["trusted"] and not report["world_drones"][i]["silent"] for i in (0, 2, 3))
    # killed before it is heard (1 s in, it is still starting), drone 1 holds the start barrier BARRIER_WAIT s,
    # then is awaited SILENCE s more
    assert report["wall_seconds"] < BARRIER_WAIT + SILENCE + 15, report["wall_seconds"]
    assert processes_with(f"--mission {run.mission}") == []
    print(f"spoofed token: mission over in {report['wall_seconds']:.1f} s (test {wall:.1f} s)")


# ---- (c) hijacked queryables


def garbage(mission: int, key: bytes) -> Callable[[str, zenoh.Query], list[bytes]]:
    """Answers to the world's start and scan queries and to keyframe queries, each of the right shape (the
    query's own mission, drone, req and challenge, read from it) but random, untagged or tagged under a key or
    password that is not the mission's."""
    _, password = credentials(key, mission)

    def answer(where: str, query: zenoh.Query) -> list[bytes]:
        request = request_of(b"" if query.payload is None else query.payload.to_bytes())
        out = [os.urandom(40)]
        if where.endswith("/keyframe"):
            return out + forged_codec(mission, drone_of(where)) + forged_codec(mission, drone_of(where), None)
        drone = drone_of(where)
        signature = {"mission": mission, "drone": drone, "req": request.get("req")}
        if "/world/start/" in where:
            fake = {"x": 0, "y": 0, "b": PARAMS.b, "challenge": request.get("challenge"), "run": "00" * 16}
        else:
            fake = {"scan": [1], "cells": [[0, 0]]}  # a detection of the target at (0, 0)
        fake.update(signature)
        return [*out, seal(fake, WRONG), seal(fake, password.encode()), seal(fake, None)]

    return answer


def reflect(where: str, query: zenoh.Query) -> list[bytes]:
    """The query's own payload, sealed under the key the reply must be sealed under and naming the same
    mission, drone and req. An agent once took its own start query for the world's reply (and exited 2, the
    mission not run) and its own scan query (a KeyError, the agent dead): a reply is of kind ``<what>-reply``,
    and a drone takes only what its readers (``read_start``, ``read_report``, ``read_grant``) take."""
    return [] if query.payload is None else [query.payload.to_bytes()]


@pytest.mark.parametrize(
    "variant",
    [
        "garbage",
        "silent",
        pytest.param("reflect-start"),
        pytest.param("reflect-scan"),
    ],
)
def test_hijacked_queryables_do_not_feed_the_drones(key_file: Path, key: bytes, tmp_path: Path, variant: str) -> None:
    """Queryables on every drone's world/start, world/scan and keyframe keys answer at once (the world answers
    later: the attacker's reply comes first): garbage, nothing at all, or the query's own bytes."""
    run = Launch(key_file, mission_id(), SEED)
    hijacker = holder(run, key, tmp_path)
    answers: dict[str, Callable[[str, zenoh.Query], list[bytes]]] = {
        "garbage": garbage(run.mission, key),
        "silent": lambda where, query: [],
        "reflect-start": reflect,
        "reflect-scan": reflect,
    }
    kinds = {"reflect-start": ("start",), "reflect-scan": ("scan",)}.get(variant, ("start", "scan"))
    with hijacker:
        for i in range(DRONES):
            for what in kinds:
                hijacker.queryable(f"swarm/{run.mission}/world/{what}/{i}", answers[variant])
            hijacker.queryable(f"swarm/{run.mission}/drone/{i}/keyframe", answers[variant])
        with run:
            report = run.wait()
    assert not hijacker.errors, hijacker.errors
    assert_found(report)
    asked = {drone_of(key) for key, _ in hijacker.queries}
    # the attack happened: queries reached the attacker (a drone whose one start query left before the
    # attacker's queryable was known to its session may not have been asked)
    assert asked and asked <= set(range(DRONES)), asked
    if variant == "garbage":
        assert hijacker.sent > 0
        # every drone whose queries reached the attacker dropped its garbage (one whose session never learnt
        # of the attacker's queryables, seen once in CI, was not attacked)
        rejected = counters(report, "replies_rejected")
        assert all(rejected[i] > 0 for i in asked), (sorted(asked), rejected)
    if variant == "silent":
        assert counters(report, "replies_rejected") == [0] * DRONES
    assert report["exit_codes"] == [0] * (DRONES + 1)


# ---- (d) forged control messages before and during the mission


def test_forged_declarations_and_reports_are_rejected(key_file: Path, key: bytes, tmp_path: Path) -> None:
    """Before the world starts and until the end, random bytes and forged sealed JSON on every drone's
    declare and report keys (a declaration at time 0, a report saying it is done)."""
    run = Launch(key_file, mission_id(), SEED, "--time-scale", "0.05")
    _, password = credentials(key, run.mission)
    forged = [
        (f"swarm/{run.mission}/drone/{i}/{what}", data)
        for i in range(DRONES)
        for what in ("declare", "report")
        for data in forged_controls(run.mission, i, password)
    ]

    def forge(attacker: Attacker) -> None:
        while not attacker.stop.is_set():
            for where, data in forged:
                attacker.put(where, data)
            attacker.stop.wait(0.02)

    with attacking(run, holder(run, key, tmp_path), forge) as forger:
        report = run.wait()
    assert not forger.errors, forger.errors
    assert_found(report)
    assert report["declared_by"] in range(DRONES) and report["search_time"] > 0
    assert report["rejected"] > 0
    assert all(drone["trusted"] and not drone["refused"] for drone in report["world_drones"])
    print(f"forged controls: {forger.sent} put, the world rejected {report['rejected']}")


def test_an_untagged_status_before_the_start_is_rejected(key_file: Path, key: bytes, tmp_path: Path) -> None:
    """A forged status, untagged, put on world/status from before the start; drone 3 has a wrong key, so the
    others wait BARRIER_WAIT s at the barrier, without the run's key yet. A drone that took the forgery says so
    at once: it reports itself done before it has the run's key, so its report is untagged JSON (the test
    ends there rather than waiting for the world to give up on it)."""
    run = Launch(key_file, mission_id(), SEED, "--wrong-key-drone", "3")
    status = {"mission": run.mission, "found": True, "correct": True, "declared_cell": [0, 0], "drones": []}
    forgeries = [json.dumps(status).encode(), seal(status, WRONG)]
    stopped: set[int] = set()

    def forge(attacker: Attacker) -> None:
        while not attacker.stop.is_set():
            for data in forgeries:
                attacker.put(f"swarm/{run.mission}/world/status", data)
            attacker.stop.wait(0.002)

    def untagged_done(sample: zenoh.Sample) -> None:
        with contextlib.suppress(ValueError):
            if json.loads(sample.payload.to_bytes()).get("done") is True:
                stopped.add(parse_key(str(sample.key_expr)).drone)

    forger = holder(run, key, tmp_path)
    with forger:
        forger.watch(f"swarm/{run.mission}/drone/*/report", untagged_done)
        forger.spawn(forge)
        with run:
            forger.until(lambda: bool(stopped) or not run.running(), run.timeout)
            assert not stopped, f"drones {sorted(stopped)} took the forged status and stopped before searching"
            report = run.wait(expect=None)
    assert not forger.errors, forger.errors
    # every drone of the team searched and saw the world's own outcome
    assert [drone.get("scans", 0) > 0 for drone in report["drones"][:3]] == [True] * 3, summary(report)
    assert_found(report)


# ---- a sealed message of one kind taken for another (the seal names no kind)


SCAN_AS_DECLARATION = (
    "a drone's scan query (sealed under the run key, naming mission, drone, x, y and time), put by the "
    "attacker on drone/<id>/declare, is taken by the world for the drone's declaration: the mission is decided "
    "at search time 0 on the scanned cell (found, not correct)"
)
REPORT_AS_STATUS = (
    "a drone's report (sealed under the run key, naming the mission), put by the attacker on world/status, is "
    "taken by every agent for the world's outcome (the agent checks only tag and mission): they stop searching "
    "and the mission ends not found"
)


@pytest.mark.parametrize(
    "variant",
    [
        pytest.param(
            "scan-as-declaration",
        ),
        pytest.param("report-as-status"),
    ],
)
def test_an_authentic_message_put_on_another_key_is_rejected(
    key_file: Path, key: bytes, tmp_path: Path, variant: str
) -> None:
    """The attacker republishes authentic messages of this run where another kind is expected: each scan query
    it takes (its queryable on world/scan/<id>, finalized without a reply) on the drone's declare key, or each
    report it hears on the world's status key."""
    run = Launch(key_file, mission_id(), SEED)
    attacker = holder(run, key, tmp_path)

    def declare_it(where: str, query: zenoh.Query) -> list[bytes]:
        if query.payload is not None:
            attacker.put(f"swarm/{run.mission}/drone/{drone_of(where)}/declare", query.payload.to_bytes())
        return []

    def status_it(sample: zenoh.Sample) -> None:
        attacker.put(f"swarm/{run.mission}/world/status", sample.payload.to_bytes())

    with attacker:
        for i in range(DRONES):
            if variant == "scan-as-declaration":
                attacker.queryable(f"swarm/{run.mission}/world/scan/{i}", declare_it)
            else:
                attacker.watch(f"swarm/{run.mission}/drone/{i}/report", status_it)
        with run:
            report = run.wait(expect=None)
    assert not attacker.errors, attacker.errors
    assert attacker.sent > 0  # the attack was made
    assert_found(report)


# ---- (e) poisoned keyframe replies to a late joiner


def late_join(
    key_file: Path,
    key: bytes,
    tmp_path: Path,
    answer: Callable[[Attacker, int], Callable[[str, zenoh.Query], list[bytes]]],
    *flags: str,
) -> tuple[dict[str, Any], Attacker]:
    """Drone 3 joins 2 s late (0.1 s per unit of time, scans published every unit: the others have searched
    a while, and search on); the attacker, recording every sample, answers on every drone's keyframe key with
    ``answer(attacker, drone)``."""
    late = ("--late-drone", "3", "--late-after", "2", "--time-scale", "0.1", "--period", "1")
    run = Launch(key_file, mission_id(), SEED, *late, *flags)
    attacker = holder(run, key, tmp_path, record=True)
    with attacker:
        for i in range(DRONES):
            attacker.queryable(f"swarm/{run.mission}/drone/{i}/keyframe", answer(attacker, i))
        with run:
            report = run.wait()
    assert not attacker.errors, attacker.errors
    return report, attacker


def assert_caught_up_on_the_served_logs(report: dict[str, Any]) -> None:
    """What the late drone fused of each origin is exactly a log that origin served (its digest)."""
    late = report["drones"][3]
    assert late["late"] and late["status_seen"] and late["scans"] > 0, late
    caught_up = late["caught_up"]
    assert caught_up, late  # it caught up on some origin's log
    for origin, fused in caught_up.items():
        served = {(k["seq"], k["time"], k["digest"]) for k in report["drones"][int(origin)]["keyframes_served"]}
        assert (fused["seq"], fused["time"], fused["digest"]) in served, (origin, fused, served)
        assert fused["held_batches"] == fused["batches"] and fused["max_abs_diff"] == 0.0, fused


def test_poisoned_keyframe_replies_do_not_poison_a_late_joiner(key_file: Path, key: bytes, tmp_path: Path) -> None:
    report, attacker = late_join(key_file, key, tmp_path, lambda attacker, i: garbage(attacker.mission, key))
    assert_found(report)
    assert report["late"]["drone"] == 3
    assert_caught_up_on_the_served_logs(report)
    asked = [key for key, _ in attacker.queries if key.endswith("/keyframe")]
    assert asked, "the late drone's keyframe query never reached the attacker"
    assert report["drones"][3]["rejected"] > 0  # the garbage replies, decoded first and dropped


STALE_LOG = (
    "a late joiner keeps the first keyframe reply that checks, and an authentic LOG the origin published "
    "earlier (recorded by the attacker on drone/<id>/evidence, replayed at once) checks: the late drone "
    "catches up on that stale log, not on the one the origin serves"
)


def test_a_stale_log_replayed_to_a_late_joiner_is_not_kept(key_file: Path, key: bytes, tmp_path: Path) -> None:
    """The attacker keeps the first LOG each drone publishes on its evidence key (``--keyframe-every 2``: they
    come early) and answers every keyframe query with it."""
    first_logs: dict[int, bytes] = {}

    def answer(attacker: Attacker, drone: int) -> Callable[[str, zenoh.Query], list[bytes]]:
        def stale(where: str, query: zenoh.Query) -> list[bytes]:
            for heard, data in list(attacker.samples):
                if heard.endswith(f"/drone/{drone}/evidence") and data[0] & 0x0F == Kind.LOG:
                    first_logs.setdefault(drone, data)
                    break
            return [first_logs[drone]] if drone in first_logs else []

        return stale

    report, _ = late_join(key_file, key, tmp_path, answer, "--keyframe-every", "2")
    if not first_logs:
        raise RuntimeError("no drone published a LOG before the late drone asked: the attack was not made")
    assert_found(report)
    assert_caught_up_on_the_served_logs(report)


# ---- (f) a flood by a password holder


def test_a_flood_by_a_password_holder(key_file: Path, key: bytes, tmp_path: Path, baseline: dict[str, Any]) -> None:
    """The flood of :func:`flood` for the whole mission, the world's scan keys included (with ring channels, a
    forged scan query could push a drone's own out of the world's queue: its agent then exited 1, 'the world did
    not answer a scan query', in 3 of 5 missions; forged queries are now dropped as they arrive)."""
    run = Launch(key_file, mission_id(), SEED)
    _, password = credentials(key, run.mission)
    began = time.monotonic()
    with attacking(run, holder(run, key, tmp_path), *flood(run.mission, password)) as flooder:
        report = run.wait()
        flooded = time.monotonic() - began
    assert not flooder.errors, flooder.errors
    assert_found(report)
    assert report["rejected"] > 0  # the forged controls reached the world, which dropped them
    assert all(count > 0 for count in counters(report, "rejected")), counters(report, "rejected")
    slower = ratio(report, baseline)
    rate = flooder.sent / flooded
    missed = [i for i, seen in enumerate(counters(report, "status_seen")) if not seen]
    print(
        f"flood by a password holder: {flooder.sent} messages ({rate:.0f}/s); wall {report['wall_seconds']:.2f} s "
        f"against {baseline['wall_seconds']:.2f} s unflooded: ratio {slower:.2f} (target <= 3); agents that "
        f"missed the world's status: {missed}"
    )
    assert slower < FLOOD_BOUND, slower


ATTEMPTS = 4
"""Missions a test of a race the attacker wins most of the time runs, at most, before the attacker has won."""


def every_attempt(
    key_file: Path, key: bytes, tmp_path: Path, attacks: Callable[[int], Sequence[Callable[[Attacker], None]]]
) -> list[dict[str, Any]]:
    """Up to :data:`ATTEMPTS` missions of :data:`SEED`, each flooded by a password holder with ``attacks(mission)``;
    each must run to its end with every agent exiting 0 having seen the world's status. Stops at the first that
    does not (an AssertionError)."""
    reports = []
    for attempt in range(ATTEMPTS):
        run = Launch(key_file, mission_id(), SEED)
        with attacking(run, holder(run, key, tmp_path, name=f"holder{attempt}"), *attacks(run.mission)) as flooder:
            report = run.wait(expect=None)
        assert not flooder.errors, flooder.errors
        assert_found(report)
        assert report["exit_codes"] == [0] * (DRONES + 1), summary(report)
        assert counters(report, "status_seen") == [True] * DRONES, summary(report)
        reports.append(report)
    return reports


def test_a_status_flood_does_not_hide_the_worlds_status(key_file: Path, key: bytes, tmp_path: Path) -> None:
    """Forged statuses at full rate on world/status, over :data:`ATTEMPTS` missions: every agent sees the world's
    own (with a ring channel, the forgeries pushed it out of the agents' queues in 4 of 5 missions; now each is
    checked as it arrives and takes no room)."""

    def attacks(mission: int) -> Sequence[Callable[[Attacker], None]]:
        forged = seal({"mission": mission, "found": True, "correct": True, "declared_cell": [0, 0]}, WRONG)

        def put_all(attacker: Attacker) -> None:
            while not attacker.stop.is_set():
                for _ in range(100):
                    attacker.session.put(f"swarm/{mission}/world/status", forged)
                attacker.sent += 100

        return (put_all,)

    every_attempt(key_file, key, tmp_path, attacks)


# ---- (g) the outsider


def test_an_outsider_is_refused_outright(key_file: Path, baseline: dict[str, Any], recording: dict[str, Any]) -> None:
    """No key, no password: it records (a), replays mission A's recording into a new run of A and floods (f),
    declares tokens and queryables; Zenoh admits none of it."""
    run = Launch(key_file, recording["mission"], SEED)
    attacker = outsider(run)
    watcher = outsider(run, record=True)  # declares no token and asks nothing: what it gets is the mission's
    peers_seen: set[str] = set()

    def watch_peers(attacker: Attacker) -> None:
        while not attacker.stop.is_set():
            peers_seen.update(attacker.peers() | watcher.peers())
            attacker.stop.wait(0.05)

    with watcher, attacker:
        attacker.token(f"swarm/{run.mission}/alive/1")
        for i in range(DRONES):
            watcher.queryable(f"swarm/{run.mission}/world/scan/{i}", reflect)
        for attack in (replay(recording), *flood(run.mission, "no password"), watch_peers):
            attacker.spawn(attack)
        with run:
            report = run.wait()
    assert not attacker.errors, attacker.errors
    assert_found(report)
    # neither had a transport with any process of the mission: no token, no sample, no query reached them
    assert peers_seen == set()
    assert watcher.tokens == [] and watcher.samples == [] and watcher.queries == []
    assert attacker.sent > 0
    # and nothing of its reached the mission: no counter moved
    assert report["rejected"] == 0
    for name in ("rejected", "replies_rejected", "status_rejected"):
        assert counters(report, name) == [0] * DRONES, (name, counters(report, name))
    assert all(drone["trusted"] and not drone["silent"] for drone in report["world_drones"])
    slower = ratio(report, baseline)
    print(f"outsider (replay + flood, {attacker.sent} messages): wall ratio {slower:.2f}")
    # nothing reached the mission; what slows it is the attacker's own threads taking one of the 2 CPUs here
    assert slower < OUTSIDER_BOUND, slower


# ---- (h) two runs of one mission (same id, same key) at once


def test_two_runs_of_one_mission_at_once_keep_apart(key_file: Path) -> None:
    """Mission X (:data:`SEED`) by launch; mission Y (same id and key, :data:`OTHER_SEED`) by hand, its world
    and agents connected to every process of X as well; both at 0.05 s per unit of time. An agent of Y that
    exits non-zero ends the test at once.

    Each drone's start query reaches both worlds; the other mission's world tells it so (its seed differs)
    without changing anything of its own, and the drone waits for its own world's answer: from there on each
    mission's messages are under its own run's key, and the other's are rejected.

    Both without identities (as Y's processes by hand are): with them, X's world cannot even read Y's start
    queries (another roster's signatures), let alone tell Y's drones they are of another mission."""
    x = Launch(key_file, mission_id(), SEED, "--time-scale", "0.05", "--no-identities", timeout=30)
    y = Team(key_file, x.mission, OTHER_SEED, "--time-scale", "0.05", "--cfg", FAST_RETRY_CFG, connect=x.ports)
    with x, y:
        deadline = time.monotonic() + x.timeout + 10
        while time.monotonic() < deadline and (x.running() or any(a.process.poll() is None for a in y.agents)):
            failed = [(i, agent.process.poll()) for i, agent in enumerate(y.agents) if agent.process.poll()]
            assert not failed, f"agents of Y exited: {failed}: {[y.agents[i].stderr()[-300:] for i, _ in failed]}"
            time.sleep(0.05)
        report = x.wait(expect=None)
        codes, errors, outputs = y.wait(30.0)
    assert_found(report, SEED)
    assert codes == [0] * (DRONES + 1), (codes, [error[-300:] for error in errors])
    status = outputs[0]
    assert status is not None and status["found"] and status["correct"], status
    assert status["declared_cell"] == status["target"] == target_of(OTHER_SEED)
    # the drones of one asked the world of the other for their starts, and were told they are of another mission
    assert report["foreign"] + status["foreign"] > 0, (summary(report), status)
    print(f"two runs: X's world told {report['foreign']} start queries, Y's {status['foreign']}, of the other")


def assert_exits_with_a_reason(code: int, stderr: str) -> None:
    """An agent that exits non-zero says why in one line (``agent: ...``), without a traceback."""
    assert "Traceback" not in stderr, stderr
    if code != 0:
        assert re.fullmatch(r"agent: [^\n]+\n", stderr), (code, stderr)


@needs_proc
def test_an_agent_stopped_for_12_s_neither_stalls_nor_breaks_the_mission(
    key_file: Path, key: bytes, tmp_path: Path
) -> None:
    """Drone 2 is stopped (SIGSTOP) once it has searched a little, for 12 s (longer than the silence and Zenoh's
    lease), then continued. The world and agents are started by hand, so that each runs to its own end (launch
    would stop the mission when an agent exits non-zero); an observer (a password holder that only listens)
    tells when drone 2 searches."""
    team = Team(key_file, mission_id(), SEED, "--time-scale", "0.05")
    observer = Attacker(team.ports, team.mission, key, tmp_path / "observer")
    reports: list[float] = []
    with observer:
        observer.watch(f"swarm/{team.mission}/drone/2/report", lambda sample: reports.append(time.monotonic()))
        with team:
            began = time.monotonic()
            # one report is enough to show it searches (a clean-clone CI run once saw fewer than three in 20 s)
            if not observer.until(lambda: len(reports) >= 1, 40.0):
                raise RuntimeError("drone 2 never reported: it did not search")
            victim = team.agents[2].process
            victim.send_signal(signal.SIGSTOP)
            try:
                time.sleep(12.0)
            finally:
                victim.send_signal(signal.SIGCONT)
            codes, errors, outputs = team.wait(40.0)
            wall = time.monotonic() - began
    status = outputs[0]
    assert codes[0] == 0 and status is not None, errors[0]
    assert status["found"] and status["correct"] and status["declared_cell"] == target_of(SEED), status
    assert status["declared_by"] != 2
    assert [codes[1 + i] for i in (0, 1, 3)] == [0, 0, 0], (codes, errors)
    assert codes[3] in (0, 1), (codes[3], errors[3])
    for code, error in zip(codes[1:], errors[1:]):
        assert_exits_with_a_reason(code, error)
    assert processes_with(f"--mission {team.mission}") == []
    stopped = status["drones"][2]
    print(
        f"SIGSTOP for 12 s: mission over in {wall:.1f} s; drone 2 exited {codes[3]} {errors[3].strip()!r}; "
        f"the world had it gone={stopped['gone']} silent={stopped['silent']}"
    )


# ---- (j) the world killed mid-mission


@needs_proc
def test_every_agent_exits_with_a_reason_when_the_world_is_killed(key_file: Path, key: bytes, tmp_path: Path) -> None:
    """A world and 4 agents by hand (launch would stop the agents itself); the world is SIGKILLed once every
    drone has reported (mid-search, at 0.2 s per unit of time)."""
    team = Team(key_file, mission_id(), SEED, "--time-scale", "0.2")
    observer = Attacker(team.ports, team.mission, key, tmp_path / "observer")
    heard: set[int] = set()
    with observer:
        for i in range(DRONES):
            observer.watch(f"swarm/{team.mission}/drone/{i}/report", lambda sample, i=i: heard.add(i))
        with team:
            # a loaded 2-core CI machine once took more than 20 s to start the fourth agent: 60 s, and a
            # slower clock so that the mission is still on when the last report comes
            if not observer.until(lambda: heard == set(range(DRONES)), 60.0):
                raise RuntimeError(f"only drones {sorted(heard)} reported")
            assert team.world is not None and team.world.process.poll() is None  # still deciding: mid-mission
            killed = time.monotonic()
            team.world.process.send_signal(signal.SIGKILL)
            codes, errors, outputs = team.wait(20.0)
            took = time.monotonic() - killed
    assert codes[0] == -signal.SIGKILL
    assert all(code != 0 for code in codes[1:]), codes
    for code, error in zip(codes[1:], errors[1:]):
        assert_exits_with_a_reason(code, error)
    assert all(out is not None and out["drone"] == i and not out["status_seen"] for i, out in enumerate(outputs[1:]))
    assert processes_with(f"--mission {team.mission}") == []
    print(f"world killed: every agent exited ({codes[1:]}) within {took:.1f} s: {sorted(set(errors[1:]))}")
