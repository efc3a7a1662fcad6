"""docs/wire.md is enough for an outside client: a client written from it alone joins real keyed missions.

The client (:mod:`wire_client`) uses ``zenoh`` and the standard library only, and runs the document's own recipe
("Joining a mission: a client's recipe": its code blocks are executed from the document). Here the project's code
only starts the missions (``launch``, ``world``, ``agent`` as processes on 127.0.0.1) and computes reference values
to compare with: the reference decoder, ``unseal_from``, the credentials, the fingerprint, the run's key.

- As a listener, the client joins a mission ``launch --no-identities`` started under a key file, with the
  documented credentials, learns the run with the run query, and checks the tag of every message it receives
  (binary and sealed JSON) and decodes each; the outcome it verifies is the one launch reports. A second client
  with another key is refused by Zenoh: its session opens, reaches no one, gets nothing and changes nothing.
- As drone 2 of a mission started by hand (recipe step 6's second way; its first, ``launch --no-identities
  --external-drone 2``, is checked to be accepted below), the client takes its start from the world, asks for its
  scans, publishes its tagged PHASEs, and the honest drones hold its batches, byte for byte: they hand them back in
  their copies (``?origin=2``).

Every wait is on a condition under a deadline (:func:`waiting.wait_until`).
"""

from __future__ import annotations

import json
import os
import random
import secrets
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager, suppress
from pathlib import Path
from typing import Any

import pytest
from attacker import endpoint, port_block
from waiting import wait_until
from wire_client import (
    DEFAULT_PARAMS,
    JOIN_LINE,
    PHASE,
    POSE,
    RECIPE,
    Client,
    credentials,
    encode,
    fingerprint,
    phase_payload,
    pose_payload,
    run_key,
    seal,
)

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = "import sys; from comms.cli.launch import launch_main; sys.exit(launch_main(sys.argv[1:]))"
WORLD = "import sys; from comms.cli.world import world_main; sys.exit(world_main(sys.argv[1:]))"
AGENT = "import sys; from comms.cli.agent import agent_main; sys.exit(agent_main(sys.argv[1:]))"
MODEL = ["--b", "30", "--a", "3", "--seed", "0"]
PARAMS: dict[str, Any] = {**DEFAULT_PARAMS, "b": 30, "declarers": 2}
"""The mission's parameters as the client knows them: §3's defaults, launch's ``--b 30``, and the two declarers
a team of processes has by default (in the team's parameters, not in the fingerprint)."""
DEADLINE = 30.0
"""Seconds any wait for something that must happen may take (on loopback it takes a few at most)."""


def reference_params() -> Any:
    from swarm.params import SearchParams

    return SearchParams(b=30, a=3.0, declarers=2)


def listening(port: int) -> bool:
    """Whether something accepts TCP connections on 127.0.0.1:``port`` (the world, once it is up)."""
    with socket.socket() as probe:
        probe.settimeout(1.0)
        return probe.connect_ex(("127.0.0.1", port)) == 0


@contextmanager
def processes(tmp_path: Path, *commands: tuple[str, Sequence[str]]) -> Iterator[list[subprocess.Popen[bytes]]]:
    """The ``(name, argv)`` commands as Python processes, stdout and stderr into ``tmp_path/<name>.out|err``;
    on the way out every one still running is stopped."""
    started: list[subprocess.Popen[bytes]] = []
    with ExitStack() as files:
        try:
            for name, argv in commands:
                out = files.enter_context((tmp_path / f"{name}.out").open("wb"))
                err = files.enter_context((tmp_path / f"{name}.err").open("wb"))
                started.append(
                    subprocess.Popen(
                        [sys.executable, "-c", *argv], stdout=out, stderr=err, cwd=ROOT, start_new_session=True
                    )
                )
            yield started
        finally:
            for process in started:
                if process.poll() is None:
                    process.terminate()
            for process in started:
                try:
                    process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()


def last_json(path: Path) -> dict[str, Any]:
    for line in reversed(path.read_text(errors="replace").strip().splitlines()):
        with suppress(ValueError):
            obj = json.loads(line)
            if isinstance(obj, dict):
                return obj
    raise AssertionError(f"no JSON line in {path.name}: {path.read_text(errors='replace')[-2000:]}")


def check_against_reference(client: Client) -> None:
    """Every message the client verified is what the implementation makes of the same bytes."""
    from comms.wire.codec import decode
    from comms.wire.protocol import unseal_from

    params = reference_params()
    assert client.fingerprint == params.fingerprint() and params.to_dict() == PARAMS
    assert client.run_key is not None
    for entry in client.verified:
        if "fields" in entry:
            fields, message = (
                entry["fields"],
                decode(entry["data"], b=30, params=params.fingerprint(), key=client.run_key),
            )
            assert (fields["kind"], fields["mission"], fields["sender"], fields["origin"]) == (
                message.kind.name,
                message.mission,
                message.sender,
                message.origin,
            )
            assert (fields["seq"], fields["time"]) == (message.seq, message.time)
            batches = [(b["seq"], b["cell"], b["scans"], b["detections"]) for b in fields.get("batches", [])]
            assert batches == [
                (batch.seq, batch.position, batch.scans, [tuple(cell) for cell in batch.detections.tolist()])
                for batch in message.batches
            ]
        else:
            obj, kind = entry["object"], entry["kind"]
            key = client.key if kind in ("run-reply", "start-reply") else client.run_key
            drone = None if kind in ("status", "declared") else obj.get("drone")
            assert unseal_from(entry["data"], key, client.mission, drone, kind) == obj


def test_the_recipe_computes_what_the_implementation_does() -> None:
    """The recipe's credentials, run key, fingerprint and seal are the implementation's, for keys of any bytes."""
    from comms.net.auth import credentials as reference_credentials
    from comms.wire.protocol import run_key as reference_run_key
    from comms.wire.protocol import seal as reference_seal

    for key in (b"abc\n", secrets.token_hex(32).encode(), os.urandom(32), "clé".encode()):
        for mission in (0, 7, 2**32 - 1):
            assert credentials(key, mission) == reference_credentials(key, mission)
        nonce = secrets.token_hex(16)
        assert run_key(key, nonce) == reference_run_key(key, bytes.fromhex(nonce))
        obj = {"kind": "report", "mission": 7, "drone": 2, "time": 1.5, "done": False}
        assert seal(obj, key) == reference_seal(obj, key)
    assert fingerprint(DEFAULT_PARAMS) == 459031901
    assert fingerprint(PARAMS) == reference_params().fingerprint()
    (line,) = [line.strip() for line in RECIPE.splitlines() if "launch: world listening on" in line]
    match = JOIN_LINE.search(line)
    assert match is not None and (match[1], match[2]) == ("tcp/127.0.0.1:7460", "1234")


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_client_of_the_document_verifies_every_message_of_a_keyed_mission(tmp_path: Path) -> None:
    began = time.monotonic()
    key_file = tmp_path / "mission.key"
    # the key is the file's bytes: hex text and a newline, neither decoded nor stripped
    key_file.write_bytes(secrets.token_hex(32).encode() + b"\n")
    key = key_file.read_bytes()
    base = port_block(3)
    mission = random.randrange(10**6, 10**9)
    # 0.05 s of wall time per unit of mission time, evidence every unit and a LOG every 4th: some 3 s of traffic
    argv = [LAUNCH, *MODEL, "--drones", "2", "--no-identities", "--key-file", str(key_file), "--mission", str(mission)]
    argv += ["--base-port", str(base), "--time-scale", "0.05", "--period", "1", "--keyframe-every", "4"]
    argv += ["--json", "--quiet", "--timeout", "45"]
    with processes(tmp_path, ("launch", argv)) as (launch,):
        # recipe step 1: the mission id and the world's endpoint, from launch's first line
        err = tmp_path / "launch.err"
        wait_until(lambda: JOIN_LINE.search(err.read_text()), DEADLINE, "launch's join line")
        match = JOIN_LINE.search(err.read_text())
        assert match is not None
        world, joined = match[1], int(match[2])
        assert (world, joined) == (endpoint(base), mission)
        # a session opened before the world listens joins only at Zenoh's next retry (1, 2, 4 s later): wait
        wait_until(lambda: listening(base), DEADLINE, "the world to listen")
        wrong_key = secrets.token_hex(32).encode() + b"\n"
        with (
            Client(key, joined, [world], tmp_path / "client", PARAMS) as client,
            Client(wrong_key, joined, [world], tmp_path / "intruder", PARAMS) as intruder,
        ):
            # step 2: admitted by the mission's peers
            wait_until(client.connected, DEADLINE, "the client's session to reach the mission")
            # step 3: the run query, asked again while the world is not up
            wait_until(client.learn_run, DEADLINE, "the world's answer to the run query", interval=0.2)
            # meanwhile the intruder, another key's session, does what the client does and forges: it reaches no one
            assert not intruder.learn_run() and intruder.keyframes(timeout=0.5) == []
            forged_key = os.urandom(32)  # it cannot know the run's key: it tags under a key of its own
            evidence = encode(
                PHASE, joined, intruder.fingerprint, 0, 2**62, 1.0, phase_payload((3, 4), 5, []), forged_key
            )
            intruder.put(f"swarm/{joined}/drone/0/evidence", evidence)
            intruder.put(
                f"swarm/{joined}/drone/1/pose",
                encode(POSE, joined, intruder.fingerprint, 1, 2**62, 1.0, pose_payload((3, 4), 0), forged_key),
            )
            done = {"kind": "report", "mission": joined, "drone": 0, "time": 0.0, "done": True}
            intruder.put(f"swarm/{joined}/drone/0/report", seal(done, forged_key))
            intruder.put(f"swarm/{joined}/drone/0/report", seal(done, wrong_key))
            assert intruder.get(f"swarm/{joined}/world/start/1", seal({"kind": "start"}, wrong_key), timeout=0.5) == []

            # once both drones have sent evidence, their logs (step 4's catch-up); then all until the outcome (step 5)
            def both_sent() -> bool:
                return {entry["fields"]["sender"] for entry in client.of_kind("PHASE")} == {0, 1}

            wait_until(both_sent, DEADLINE, "evidence from both drones", step=client.verify)
            logs = client.keyframes()
            assert {entry["fields"]["sender"] for entry in logs} == {0, 1}
            wait_until(lambda: client.status is not None, DEADLINE, "the mission's status", step=client.verify)
            # the world puts its status 5 times; every copy is checked too
            wait_until(lambda: len(client.of_kind("status")) == 5, 5.0, "the status's five copies", step=client.verify)

            assert not intruder.connected()
            assert intruder.received() == 0 and intruder.tokens == [] and intruder.replies_seen == 0
        launch.wait(timeout=DEADLINE)
    client.verify()  # what came after the status too
    report = last_json(tmp_path / "launch.out")
    assert launch.returncode == 0 and report["ok"] and report["found"] and report["correct"], report

    # every message received checked, and there were many, of every kind
    assert client.failed == []
    assert client.received() + len(logs) == len(client.verified)  # every sample and every keyframe reply
    kinds = Counter(entry["kind"] for entry in client.verified)
    assert {"PHASE", "LOG", "POSE", "INTENT", "report", "declare", "status"} <= set(kinds), kinds
    assert len(client.verified) >= 30 and kinds["PHASE"] >= 5, kinds
    assert {entry["fields"]["sender"] for entry in client.of_kind("PHASE")} == {0, 1}
    assert len({entry["data"] for entry in client.of_kind("status")}) == 1
    assert {key for key, present in client.tokens if present} >= {
        f"swarm/{joined}/alive/0",
        f"swarm/{joined}/world/alive",
    }
    check_against_reference(client)
    # the outcome the client verified is launch's
    status = client.status
    assert status is not None
    assert {name: report[name] for name in status if name != "drones"} == {
        name: value for name, value in status.items() if name != "drones"
    }
    assert status["drones"] == report["world_drones"]
    # and the intruder changed nothing: neither the world nor a drone dropped anything
    assert report["rejected"] == 0 and all(drone["rejected"] == 0 for drone in report["world_drones"])
    assert all(drone["rejected"] == 0 for drone in report["drones"])
    print(
        f"wire client: {len(client.verified)} messages verified {dict(kinds)}; "
        f"{time.monotonic() - began:.1f} s (launch {report['wall_seconds']:.1f} s)"
    )


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_client_of_the_document_joins_as_a_drone_and_the_honest_drones_take_its_evidence(tmp_path: Path) -> None:
    from comms.wire.protocol import run_key as reference_run_key

    began = time.monotonic()
    key_file = tmp_path / "mission.key"
    key_file.write_bytes(os.urandom(32))  # any bytes
    key = key_file.read_bytes()
    base = port_block(3)
    mission = random.randrange(10**6, 10**9)
    me = 2  # the client; the world, drones 0 and 1 are processes started by hand, as recipe step 6 says
    shared = [*MODEL, "--mission", str(mission), "--drones", "3", "--key-file", str(key_file)]
    net = ["--mode", "peer", "--no-multicast-scouting"]
    world = [WORLD, *shared, *net, "--listen", endpoint(base)]
    agents = [
        [AGENT, "--id", str(i), *shared, *net, "--listen", endpoint(base + 1 + i)]
        + [flag for port in [base, *range(base + 1, base + 1 + i)] for flag in ("--connect", endpoint(port))]
        for i in range(2)
    ]
    team = {"seed": 0, "params": PARAMS, "policy": "intermittent", "policy_kwargs": {}, "lockstep": False}
    sent: list[dict[str, Any]] = []
    with processes(tmp_path, ("world", world), ("agent0", agents[0]), ("agent1", agents[1])) as children:
        wait_until(lambda: listening(base), DEADLINE, "the world to listen")
        with Client(key, mission, [endpoint(base)], tmp_path / "client", PARAMS) as client:
            wait_until(client.connected, DEADLINE, "the client's session to reach the world")
            # the world holds the start until every drone of the team has asked
            start = client.join(me, team, deadline=time.monotonic() + DEADLINE)
            assert client.run_key == reference_run_key(key, bytes.fromhex(start["run"]))
            cell, clock = (start["x"], start["y"]), float(start.get("time", 0.0))
            seq = time.time_ns() // 1000  # the first number above any earlier run's
            evidence = f"swarm/{mission}/drone/{me}/evidence"

            def report(done: bool) -> None:
                body = {"kind": "report", "mission": mission, "drone": me, "time": clock, "done": done}
                body.update(published=len(sent), sent=2 * len(sent), received=client.received())
                body.update(accepted=len(client.verified), rejected=len(client.failed), overflowed=0)
                client.put(f"swarm/{mission}/drone/{me}/report", seal(body, client.run_key))

            pending: list[tuple[int, int]] = []  # the detections of the scans not sent yet
            scans = 0

            def scan() -> None:
                """One scan from the start cell: the world's report, and the clock moves on by tau0."""
                nonlocal clock, scans
                pending.extend(client.scan(me, cell, 1, clock, len(sent)))
                clock += PARAMS["tau0"]
                scans += 1

            def send() -> None:
                """The PHASE of the scans not sent yet (one batch), then a pose and a report."""
                nonlocal seq, scans
                seq += 1
                detections = sorted(pending)
                payload = phase_payload(cell, scans, detections)
                client.put(
                    evidence, encode(PHASE, mission, client.fingerprint, me, seq, clock, payload, client.run_key)
                )
                sent.append({"seq": seq, "cell": cell, "scans": scans, "detections": detections})
                pending.clear()
                scans = 0
                pose = encode(POSE, mission, client.fingerprint, me, seq, clock, pose_payload(cell, 0), client.run_key)
                client.put(f"swarm/{mission}/drone/{me}/pose", pose)
                report(done=False)

            def held_by_both() -> bool:
                """Whether each honest drone's copy of this drone's batches holds every batch sent, as sent."""
                copies = {entry["fields"]["sender"]: entry["fields"] for entry in client.keyframes(origin=me)}
                return sorted(copies) == [0, 1] and all(
                    copy["origin"] == me and copy["batches"] == sent for copy in copies.values()
                )

            for _ in range(2):
                for _ in range(4):
                    scan()
                send()
            # an honest drone takes a batch in at its first event point past the batch's time, and its scans wait
            # for this drone's clock (--max-lead): scan on until both hold every batch sent
            while not held_by_both():
                client.verify()
                assert client.status is None, "the mission ended before the honest drones held this drone's batches"
                assert time.monotonic() < began + DEADLINE, "the honest drones never held this drone's batches"
                scan()
            if scans:
                send()
            report(done=True)
            wait_until(lambda: client.status is not None, DEADLINE, "the mission's status", step=client.verify)
            for child in children:
                child.wait(timeout=DEADLINE)
            client.verify()
    assert [child.returncode for child in children] == [0, 0, 0]
    status, summaries = last_json(tmp_path / "world.out"), [last_json(tmp_path / f"agent{i}.out") for i in range(2)]
    assert status["found"] and status["correct"] and status["declared_by"] in (0, 1), status
    # the world took the client for a drone of the team: trusted, done, its last report's counters and clock
    mine = status["drones"][me]
    assert mine["trusted"] and mine["done"] and not mine["refused"], mine
    assert mine["sent"] == 2 * len(sent) and mine["clock"] >= clock, mine
    assert status["rejected"] == 0 and all(drone["rejected"] == 0 for drone in status["drones"])
    # the honest drones excluded nobody (its batches passed their trust tests) and rejected nothing
    assert all(summary["excluded"] == [] and summary["rejected"] == 0 for summary in summaries), summaries
    assert client.status == status and client.failed == []
    kinds = Counter(entry["kind"] for entry in client.verified)
    assert {"start-reply", "scan-reply", "PHASE", "POSE", "LOG", "report", "status"} <= set(kinds), kinds
    check_against_reference(client)
    print(
        f"wire client as drone {me}: {len(sent)} batches sent, held by both honest drones; "
        f"{len(client.verified)} messages verified {dict(kinds)}; {time.monotonic() - began:.1f} s"
    )


def test_launch_takes_an_external_drone_without_identities(tmp_path: Path) -> None:
    """The recipe's first way for a stdlib client to join as a drone: ``launch --no-identities --external-drone K``
    (drone K then signs nothing; the mission's key alone authenticates). With a key and neither ``--identities`` nor
    ``--no-identities``, launch still refuses it (tests/test_bad_input.py)."""
    from comms.cli.launch import add_launch_arguments, launch_config
    from swarm.cli.options import CommandParser

    key_file = tmp_path / "mission.key"
    key_file.write_bytes(os.urandom(32))
    parser = CommandParser(prog="launch")
    add_launch_arguments(parser)
    args = parser.parse_args(["--drones", "3", "--external-drone", "2", "--no-identities", "--key-file", str(key_file)])
    config = launch_config(args)
    assert config.external_drone == 2 and config.identities_off and config.mission.late_drone == 2
