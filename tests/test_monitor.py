"""``monitor`` and ``replay``: a real mission watched, recorded and replayed bit for bit; forged traffic
dropped; bad recordings refused.

Sessions are peers on ``tcp/127.0.0.1`` with multicast scouting off; each test has its own mission id and
every wait a deadline.
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh
from PIL import Image

import comms.cli.replay
from comms.cli.monitor import open_live_plot
from comms.cli.replay import replay_main
from comms.net.auth import admitted
from comms.net.zenoh_bus import ZenohBus, make_config
from comms.processes.launch import free_ports
from comms.processes.monitor import Monitor, watch
from comms.wire.codec import encode
from comms.wire.message import Message, Phase
from comms.wire.protocol import MAX_MISSION, control_key, drone_key, run_key, seal, unseal_from, world_key
from comms.wire.recording import NO_OBSERVER, MissionView, Recording, RecordingError, Stop, load_recording
from swarm.fusion import EvidenceUpdate, Fusion, ScanBatch
from swarm.params import SearchParams
from swarm.threatmap import ThreatMap

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(sys.executable).parent / "swarm-search"
SMALL = ["--b", "40", "--a", "3", "--t-max", "2000"]
PARAMS = SearchParams(b=40, a=3.0, t_max=2000.0)
"""The parameters SMALL gives a process: the messages carry their fingerprint, a monitor needs the same."""
KEY = b"0123456789abcdef0123456789abcdef"
RUN = bytes(range(16))
"""The run of the tests' stand-in world (:func:`world_run`)."""
RUN_KEY = run_key(KEY, RUN)
DEADLINE = 5.0


@contextlib.contextmanager
def world_run(session: zenoh.Session, mission: int) -> Iterator[None]:
    """A stand-in world on ``session``: it answers run queries with :data:`RUN`, as the world does."""

    def answer(query: zenoh.Query) -> None:
        asked = unseal_from(query.payload.to_bytes() if query.payload else b"", None, mission, None)
        if asked is not None:
            reply = {"kind": "run-reply", "mission": mission, "challenge": asked.get("challenge"), "run": RUN.hex()}
            query.reply(world_key(mission, "run"), seal(reply, KEY))

    with session.declare_queryable(world_key(mission, "run"), answer):
        yield


def wait_until(
    predicate: Callable[[], bool], timeout: float = DEADLINE, step: Callable[[], object] = lambda: None
) -> bool:
    """Call ``step`` and poll ``predicate`` until it holds (True) or ``timeout`` seconds have passed (False)."""
    deadline = time.monotonic() + timeout
    while True:
        step()
        if predicate():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)


@pytest.fixture
def mission(request: pytest.FixtureRequest) -> int:
    """A mission id of this test's own, so that no other test's messages can reach it."""
    return zlib.crc32(request.node.nodeid.encode()) % MAX_MISSION


def net(port: int, *connect: int) -> list[str]:
    flags = ["--mode", "peer", "--no-multicast-scouting", "--listen", f"tcp/127.0.0.1:{port}"]
    for other in connect:
        flags += ["--connect", f"tcp/127.0.0.1:{other}"]
    return flags


def batch(seq: int, position: tuple[int, int] = (5, 6), scans: int = 2, detections: tuple = ((5, 7),)) -> ScanBatch:
    """A scan batch of ``scans`` scans from ``position`` that detected at ``detections`` (sorted by x*b + y)."""
    cells = np.array(sorted(detections, key=lambda c: c[0] * PARAMS.b + c[1]), dtype=np.int64).reshape(-1, 2)
    return ScanBatch(seq, position, scans, cells)


def evidence_bytes(
    mission: int,
    batches: tuple[ScanBatch, ...],
    key: bytes | None,
    *,
    origin: int = 0,
    keyframe: bool = False,
    time: float = 1.0,
    params: int = PARAMS.fingerprint(),
) -> bytes:
    """A PHASE (one batch) or LOG (``keyframe``) message of ``origin``'s ``batches``, encoded under ``key``."""
    update = EvidenceUpdate(origin, batches[-1].seq, time, batches, keyframe)
    return encode(Message.evidence(update, mission=mission, params=params, b=PARAMS.b), key)


def reference_map(*updates: EvidenceUpdate) -> np.ndarray:
    """The log-odds of a fresh map that fused ``updates`` (what a monitor's view must then hold)."""
    fusion = Fusion(NO_OBSERVER, ThreatMap(PARAMS))
    for update in updates:
        fusion.receive(update)
    return fusion.threat_map.logodds.copy()


def replayed(lines: list[str], path: Path) -> MissionView:
    """The view a recording's ``lines`` rebuild (written to ``path`` and read as replay reads it)."""
    path.write_text("".join(lines))
    recording = load_recording(path)
    view = recording.view()
    for line, event in recording.events:
        recording.apply(view, line, event)
    return view


def assert_same_view(replay: MissionView, live: MissionView) -> None:
    """The replayed view is the live one: the map bit for bit, every drone's state, the status."""
    assert replay.threat_map.logodds.tobytes() == live.threat_map.logodds.tobytes()
    assert replay.threat_map.p.tobytes() == live.threat_map.p.tobytes()
    assert replay.drones == live.drones
    for drone in live.drones:
        assert replay.fusion.batches_of(drone) == live.fusion.batches_of(drone)
    assert (replay.status, replay.world_alive, replay.t) == (live.status, live.world_alive, live.t)


@contextlib.contextmanager
def processes() -> Iterator[list[subprocess.Popen[bytes]]]:
    """A list to start processes into; each one still running on the way out is killed."""
    started: list[subprocess.Popen[bytes]] = []
    try:
        yield started
    finally:
        for process in started:
            if process.poll() is None:
                process.kill()
            process.wait()


@pytest.mark.slow
@pytest.mark.zenoh
def test_monitor_watches_and_records_a_mission_that_replay_draws(mission: int, tmp_path: Path) -> None:
    key_file = tmp_path / "mission.key"
    key_file.write_bytes(KEY)
    record, out, err = tmp_path / "mission.jsonl", tmp_path / "monitor.out", tmp_path / "monitor.err"
    shared = ["--mission", str(mission), "--drones", "2", "--seed", "0", *SMALL, "--key-file", str(key_file)]
    ports = free_ports(4)  # monitor, world, agent 0, agent 1
    began = time.monotonic()
    with processes() as started, out.open("wb") as stdout, err.open("wb") as stderr:
        monitor = [str(SCRIPT), "monitor", "--mission", str(mission), *SMALL, "--key-file", str(key_file)]
        monitor += ["--record", str(record), "--interval", "0.2", "--duration", "60", *net(ports[0])]
        started.append(subprocess.Popen(monitor, stdout=stdout, stderr=stderr, cwd=ROOT))
        # the monitor prints its first block once subscribed: the mission starts after it
        up = wait_until(lambda: out.stat().st_size > 0 or started[0].poll() is not None, timeout=15.0)
        assert up and started[0].poll() is None, f"the monitor did not start: {err.read_text()}"
        world = "import sys; from comms.cli.world import world_main; sys.exit(world_main(sys.argv[1:]))"
        agent = "import sys; from comms.cli.agent import agent_main; sys.exit(agent_main(sys.argv[1:]))"
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": ROOT}
        started.append(subprocess.Popen([sys.executable, "-c", world, *shared, *net(ports[1], ports[0])], **quiet))
        for i in range(2):
            # --period 0: evidence after every scan, so the declaring scan's evidence is on the wire too
            flags = ["--id", str(i), "--period", "0", *shared, *net(ports[2 + i], *ports[: 2 + i])]
            started.append(subprocess.Popen([sys.executable, "-c", agent, *flags], **quiet))
        code = started[0].wait(timeout=60)
        assert [p.wait(timeout=20) for p in started[1:]] == [0, 0, 0]
    wall = time.monotonic() - began
    text = out.read_text()
    assert code == 0, (text, err.read_text())
    assert "outcome: found" in text and "(correct)" in text

    recording = load_recording(record)
    assert recording.header["mission"] == mission and recording.header["params"] == PARAMS.to_dict()
    assert recording.header["secure"]
    view = recording.view()
    for line, event in recording.events:
        recording.apply(view, line, event)
    status = view.status
    assert status is not None and status["found"] and status["correct"]
    assert sorted(view.drones) == [0, 1]
    for state in view.drones.values():
        assert state.messages > 0 and state.track and state.counters and state.done
    # the fused map (prior + both drones' latest evidence) points at the cell the team declared
    assert view.threat_map.argmax() == tuple(status["declared_cell"]) == tuple(status["target"])
    declared = view.drones[status["declared_by"]].declared
    assert declared is not None and declared[0] == tuple(status["declared_cell"])
    end = recording.events[-1][1]
    assert end["type"] == "end" and end["reason"] == "status" and end["rejected"] == {}
    # compact: evidence events carry only the batches new to the monitor (a log repeats what is held), so
    # that each batch of each drone is recorded once
    evidence = [event for _, event in recording.events if event["type"] == "evidence"]
    assert evidence
    for drone in (0, 1):
        seqs = [batch[0] for event in evidence if event["drone"] == drone for batch in event["batches"]]
        assert seqs and len(seqs) == len(set(seqs)) == view.fusion.batches_of(drone)

    figures = tmp_path / "figures"
    began_replay = time.monotonic()
    assert replay_main([str(record), "--out", str(figures), "--gif", "--frames", "8", "--fps", "4"]) == 0
    replay_wall = time.monotonic() - began_replay
    with Image.open(figures / "final.png") as png:
        assert png.format == "PNG" and png.size[0] > 500
    with Image.open(figures / "replay.gif") as gif:
        # 8 frames of 250 ms (Pillow merges equal consecutive frames into longer ones)
        assert gif.format == "GIF" and 1 < gif.n_frames <= 8
        durations = []
        for frame in range(gif.n_frames):
            gif.seek(frame)
            durations.append(gif.info["duration"])
        assert sum(durations) == 8 * 250
    print(f"mission watched in {wall:.2f} s, replay drawn in {replay_wall:.2f} s")


@pytest.mark.slow
@pytest.mark.zenoh
def test_the_replay_of_a_live_recording_is_the_live_view_bit_for_bit(mission: int, tmp_path: Path) -> None:
    # the monitor in this process (its live view at hand), a real mission of a world and two agents
    key_file = tmp_path / "mission.key"
    key_file.write_bytes(KEY)
    shared = ["--mission", str(mission), "--drones", "2", "--seed", "1", *SMALL, "--key-file", str(key_file)]
    ports = free_ports(4)  # monitor, world, agent 0, agent 1
    conf = make_config(listen=[f"tcp/127.0.0.1:{ports[0]}"], multicast_scouting=False)
    record = io.StringIO()
    shown = io.StringIO()
    with admitted(KEY, mission, conf), processes() as started, Monitor(conf, mission, PARAMS, KEY, record) as monitor:
        world = "import sys; from comms.cli.world import world_main; sys.exit(world_main(sys.argv[1:]))"
        agent = "import sys; from comms.cli.agent import agent_main; sys.exit(agent_main(sys.argv[1:]))"
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": ROOT}
        started.append(subprocess.Popen([sys.executable, "-c", world, *shared, *net(ports[1], ports[0])], **quiet))
        # Until the monitor has the run's key it rejects what is tagged under it (bad_tag, as it must): the
        # agents start once it has, so that the recording holds the whole mission.
        assert wait_until(lambda: bool(monitor.key), step=monitor.poll)
        for i in range(2):
            flags = ["--id", str(i), "--period", "0", *shared, *net(ports[2 + i], *ports[: 2 + i])]
            started.append(subprocess.Popen([sys.executable, "-c", agent, *flags], **quiet))
        assert watch(monitor, interval=0.5, duration=60, out=shown) == 0, shown.getvalue()
        assert [p.wait(timeout=20) for p in started] == [0, 0, 0]
    live = monitor.view
    assert live.status is not None and live.status["found"] and monitor.rejections() == {}
    assert sorted(live.drones) == [0, 1] and all(live.fusion.batches_of(i) > 0 for i in (0, 1))
    assert np.any(live.threat_map.logodds != 0.0)
    assert_same_view(replayed(record.getvalue().splitlines(keepends=True), tmp_path / "mission.jsonl"), live)


@pytest.mark.zenoh
def test_monitor_drops_forged_and_garbage_messages(mission: int, tmp_path: Path) -> None:
    (port,) = free_ports(1)
    conf = make_config(listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    peer_conf = make_config(connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    record = io.StringIO()
    with (
        Monitor(conf, mission, PARAMS, KEY, record) as monitor,
        zenoh.open(peer_conf) as session,
        world_run(session, mission),
    ):
        assert wait_until(lambda: monitor.key == RUN_KEY, step=monitor.poll)  # it learns the run from the world
        seq = iter(range(10**6))

        def pose() -> None:
            message = Message.pose(
                mission=mission,
                params=PARAMS.fingerprint(),
                origin=0,
                seq=next(seq),
                time=0.0,
                b=PARAMS.b,
                cell=(3, 4),
                phase=Phase.SCAN,
            )
            session.put(drone_key(mission, 0, "pose"), encode(message, RUN_KEY))
            monitor.poll()

        # valid poses until one arrives: the subscriptions match from then on
        assert wait_until(lambda: 0 in monitor.view.drones, step=pose)
        before = monitor.view.threat_map.logodds.copy()
        forged = {
            drone_key(mission, 0, "evidence"): [
                b"junk",  # too_short
                evidence_bytes(mission, (batch(1),), b"not the mission's key" * 2),  # bad_tag
                evidence_bytes(mission, (batch(2),), None),  # untagged
                # well signed, but another mission's, or scans made under other parameters
                evidence_bytes(mission + 1, (batch(3),), RUN_KEY),  # other_mission
                evidence_bytes(mission, (batch(4),), RUN_KEY, params=PARAMS.with_(a=4.0).fingerprint()),
            ],
            f"swarm/{mission}/drone/007/evidence": [evidence_bytes(mission, (batch(5),), RUN_KEY)],  # bad_key
            control_key(mission, 0, "declare"): [seal({"mission": mission, "drone": 0, "x": 1, "y": 1}, b"x" * 32)],
            world_key(mission, "status"): [seal({"mission": mission, "found": True}, None)],  # bad_status
        }
        for key_expr, payloads in forged.items():
            for payload in payloads:
                session.put(key_expr, payload)
        expected = {"too_short": 1, "bad_tag": 1, "untagged": 1, "other_mission": 1, "params_mismatch": 1}
        expected.update(bad_key=1, bad_control=1, bad_status=1)
        assert wait_until(lambda: monitor.rejections() == expected, step=monitor.poll), monitor.rejections()
        assert np.array_equal(monitor.view.threat_map.logodds, before)  # nothing forged reached the map
        assert monitor.view.status is None and monitor.view.drones[0].declared is None
        assert monitor.view.fusion.batches_of(0) == 0

        # a genuine message is taken in (its scans' evidence, as any receiver computes it); the same bytes
        # again are a replay, and change nothing
        first = EvidenceUpdate(0, 10, 1.0, (batch(10),), False)
        genuine = evidence_bytes(mission, first.batches, RUN_KEY)
        session.put(drone_key(mission, 0, "evidence"), genuine)
        assert wait_until(lambda: monitor.view.fusion.batches_of(0) == 1, step=monitor.poll)
        after = monitor.view.threat_map.logodds.copy()
        assert np.array_equal(after, reference_map(first)) and np.any(after != before)
        session.put(drone_key(mission, 0, "evidence"), genuine)
        assert wait_until(lambda: monitor.rejections().get("replay") == 1, step=monitor.poll)
        assert np.array_equal(monitor.view.threat_map.logodds, after)

        # a log repeats the batch held and brings a new one: only the new one counts, and is recorded; a
        # phase that carries a batch the log brought is accepted and changes nothing
        second = batch(11, position=(30, 20), scans=3, detections=((30, 21), (30, 21), (31, 20)))
        log = EvidenceUpdate(0, 11, 2.0, (batch(10), second), True)
        session.put(drone_key(mission, 0, "evidence"), evidence_bytes(mission, log.batches, RUN_KEY, keyframe=True))
        assert wait_until(lambda: monitor.view.fusion.batches_of(0) == 2, step=monitor.poll)
        assert np.array_equal(monitor.view.threat_map.logodds, reference_map(first, log))
        held = monitor.view.threat_map.logodds.copy()
        accepted = monitor.decoder.accepted
        session.put(drone_key(mission, 0, "evidence"), evidence_bytes(mission, (second,), RUN_KEY, time=2.0))
        assert wait_until(lambda: monitor.decoder.accepted == accepted + 1, step=monitor.poll)
        assert np.array_equal(monitor.view.threat_map.logodds, held)

        # the forged status did not end the watch: only the duration does, and the view says what was dropped
        shown = io.StringIO()
        assert watch(monitor, interval=0.1, duration=0.3, out=shown) == 1
        assert "rejected 9" in shown.getvalue() and "replay 1" in shown.getvalue()
        assert "ended (duration) without the world's status" in shown.getvalue()

    lines = record.getvalue().splitlines(keepends=True)
    events = [json.loads(line) for line in lines[1:]]
    recorded = [event["batches"] for event in events if event["type"] == "evidence"]
    # what each evidence event carries: the new batch, the log's new batch only, nothing
    assert recorded == [
        [[10, 5, 6, 2, [5, 7]]],
        [[11, 30, 20, 3, [30, 21, 30, 21, 31, 20]]],
        [],
    ]
    assert events[-1]["type"] == "end" and events[-1]["rejected"] == {**expected, "replay": 1}
    assert_same_view(replayed(lines, tmp_path / "recording.jsonl"), monitor.view)


@pytest.mark.zenoh
def test_a_monitor_joining_mid_mission_catches_up_on_the_drones_keyframes(mission: int) -> None:
    port, peer = free_ports(2)
    log = EvidenceUpdate(
        1, 7, 50.0, (batch(3, (3, 4), 5, ((3, 5), (3, 5))), batch(7, (20, 30), 8, ((19, 30), (20, 31)))), True
    )
    keyframe = encode(Message.evidence(log, mission=mission, params=PARAMS.fingerprint(), b=PARAMS.b), RUN_KEY)
    conf = make_config(listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    drone_conf = make_config(
        listen=[f"tcp/127.0.0.1:{peer}"], connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False
    )
    world_conf = make_config(connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    with (
        Monitor(conf, mission, PARAMS, KEY) as monitor,
        zenoh.open(world_conf) as world,
        world_run(world, mission),
        ZenohBus(drone_conf, mission, 1) as drone,
    ):
        assert wait_until(lambda: monitor.key == RUN_KEY, step=monitor.poll)
        drone.set_keyframe_provider(lambda: keyframe)
        assert wait_until(lambda: 1 in monitor.view.drones and monitor.view.drones[1].alive, step=monitor.poll)
        stop = threading.Event()

        def serve() -> None:  # the drone's own loop, which answers keyframe queries as it drains
            while not stop.is_set():
                drone.drain()
                time.sleep(0.002)

        server = threading.Thread(target=serve)
        server.start()
        try:
            answered = monitor.catch_up(timeout=DEADLINE)
        finally:
            stop.set()
            server.join()
        assert answered == 1 and monitor.rejections() == {}
        # the drone's whole log at once: the map holds both batches, as a drone fusing the log would
        assert monitor.view.fusion.batches_of(1) == 2 and monitor.view.drones[1].clock == 50.0
        np.testing.assert_array_equal(monitor.view.threat_map.logodds, reference_map(log))


def test_plot_without_a_display_warns_and_goes_on(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    err = io.StringIO()
    assert open_live_plot(MissionView(1, SearchParams(b=10)), err) is None
    assert "no display" in err.getvalue()


HEADER = {
    "format": "swarm-search-recording",
    "version": 2,
    "mission": 3,
    "params": SearchParams(b=10).to_dict(),
    "secure": True,
}
EVIDENCE = {"t": 0.1, "type": "evidence", "drone": 0, "seq": 0, "time": 1.0, "batches": [[0, 5, 5, 2, [5, 6]]]}


@pytest.mark.slow
def test_a_well_formed_recording_replays(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the EVIDENCE event the malformed cases below spoil is itself fine
    path = tmp_path / "recording.jsonl"
    path.write_text(json.dumps(HEADER) + "\n" + json.dumps(EVIDENCE) + "\n")
    assert replay_main([str(path), "--out", str(tmp_path / "out")]) == 0
    final = tmp_path / "out" / "final.png"
    assert capsys.readouterr() == (f"{final}\n", "")  # the figure written, and not a word on stderr
    with Image.open(final) as png:
        assert png.format == "PNG"
    recording = load_recording(path)
    assert recording.stopped_at is None and recording.lines == 2 and [line for line, _ in recording.events] == [2]
    # the event applies: its batch is held, and the cell it detected (5, 6) is the map's most probable
    view = _view_of([EVIDENCE])
    assert view.fusion.batches_of(0) == 1 and view.threat_map.argmax() == (5, 6)


def _bad_evidence(**fields: object) -> list[str]:
    return [json.dumps(HEADER), json.dumps({**EVIDENCE, **fields})]


@pytest.mark.parametrize(
    ("lines", "problem"),
    [
        (None, "no such file"),
        ([], "empty: no header"),
        (["", "  "], "empty: no header"),
        (["{not json"], "line 1: not JSON"),
        ([json.dumps(HEADER)[:-5]], "line 1: not JSON"),  # the header itself cut short
        (['{"format": "something else"}'], "line 1: not a swarm-search-recording header"),
        ([json.dumps({**HEADER, "version": 1})], "line 1: version 1, this replay reads 2"),
        ([json.dumps({**HEADER, "params": [10, 10]})], "line 1: params [10, 10] is not an object"),
        ([json.dumps({**HEADER, "params": {"b": 1}})], "line 1: b=1 is out of range"),
        ([json.dumps({**HEADER, "params": {"b": 10, "wind": 3}})], "argument 'wind'"),
        ([json.dumps({**HEADER, "mission": "3"})], "line 1: mission '3' is not an integer"),
        ([json.dumps(HEADER), "[1, 2]"], "line 2: not a JSON object"),
        ([json.dumps(HEADER), "", '{"t": 0.1, "ty'], "line 3: not JSON"),  # no valid event before the cut
        ([json.dumps(HEADER), '{"type": "pose", "t": "soon"}'], "line 2: an event needs a time t"),
        ([json.dumps(HEADER), '{"type": "pose", "t": 1' + "0" * 400 + "}"], "line 2: an event needs a time t"),
        ([json.dumps(HEADER), '{"t": 0.1, "type": "pose", "drone": 0}'], "line 2: malformed 'pose' event"),
        (_bad_evidence(batches=[[0, 10, 5, 2, []]]), "line 2: malformed 'evidence' event"),
        (_bad_evidence(batches=[[0, 5, 5, 2, [5, 10]]]), "line 2: malformed 'evidence' event"),
        (_bad_evidence(batches=[[0, 5, 5, 2, [5, 6, 7]]]), "line 2: malformed 'evidence' event"),
        (_bad_evidence(batches=[[0, 5, 5, 0, []]]), "line 2: malformed 'evidence' event"),
        (_bad_evidence(batches=[[-1, 5, 5, 2, []]]), "line 2: malformed 'evidence' event"),
        (_bad_evidence(batches=[[0, 5, 5]]), "line 2: malformed 'evidence' event"),
        (_bad_evidence(batches="not a list of batches"), "line 2: malformed 'evidence' event"),
        (_bad_evidence(batches=[[0, 5, 5, 2, [5, 2**70]]]), "line 2: malformed 'evidence' event"),
        (_bad_evidence(time=float("inf")), "line 2: malformed 'evidence' event"),
        ([json.dumps(HEADER), '{"t": 0.1, "type": "teleport"}'], "line 2: malformed 'teleport' event"),
    ],
    ids=[
        "missing",
        "empty",
        "blank",
        "not-json",
        "header-cut",
        "foreign",
        "version",
        "params-not-object",
        "params-invalid",
        "params-unknown",
        "mission",
        "not-object",
        "first-event-cut",
        "time",
        "time-huge-integer",
        "pose",
        "batch-off-grid",
        "detection-off-grid",
        "detections-odd",
        "no-scans",
        "negative-seq",
        "batch-short",
        "batches-not-list",
        "detection-past-int64",
        "clock-infinite",
        "type",
    ],
)
def test_replay_of_a_bad_recording_exits_2_naming_the_problem(
    lines: list[str] | None, problem: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # no valid header, or not one valid event after it: nothing to draw
    path = tmp_path / "recording.jsonl"
    if lines is not None:
        path.write_text("".join(line + "\n" for line in lines))
    assert replay_main([str(path), "--out", str(tmp_path / "out")]) == 2
    out, err = capsys.readouterr()
    assert err.startswith(f"replay: {path}: ") and problem in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err and out == ""
    assert not (tmp_path / "out").exists()  # nothing written


def test_a_recording_that_is_not_utf8_from_its_header_on_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "recording.jsonl"
    path.write_bytes(json.dumps({**HEADER, "note": "é"}, ensure_ascii=False).encode("latin-1") + b"\n")
    assert replay_main([str(path), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err == f"replay: {path}: line 1: not UTF-8\n"
    assert not (tmp_path / "out").exists()


WORLD_UP = json.dumps({"t": 0.05, "type": "world", "up": True})
POSE = {"t": 0.2, "type": "pose", "drone": 0, "seq": 1, "time": 1.0, "cell": [5, 5], "phase": "scan"}


@pytest.mark.parametrize(
    ("damage", "problem"),
    [
        ('{"t": 0.2, "type": "po', "not JSON"),  # the last line cut short
        ("garbage in the middle", "not JSON"),
        ("\udcff\udcfe{}", "not UTF-8"),
        ('"a string"', "not a JSON object"),
        ('{"type": "pose"}', "an event needs a time t (seconds), got None"),
        ('{"t": NaN, "type": "pose"}', "an event needs a time t (seconds), got nan"),
        (json.dumps({**POSE, "cell": [5, 10]}), "malformed 'pose' event: ValueError('cell [5, 10] is outside"),
        (json.dumps({**POSE, "time": "soon"}), "malformed 'pose' event: ValueError(\"time 'soon' is not a number"),
        (json.dumps({**EVIDENCE, "t": 0.2, "batches": [[1, 5, 5, 0, []]]}), "malformed 'evidence' event"),
        (
            json.dumps({"t": 0.2, "type": "report", "drone": 0, "time": 1.0, "done": 0, "counters": [1]}),
            "malformed 'report' event: TypeError(\"a report's counters [1] are not an object\")",
        ),
        (
            json.dumps({"t": 0.2, "type": "intent", "drone": 0, "time": 1.0, "cell": [1, 1], "scans": 1e308 * 10}),
            "malformed 'intent' event: ValueError('scans inf is not an integer')",
        ),
        ('{"t": 0.2, "type": "world", "up": ' + "[" * 100_000 + "]" * 100_000 + "}", "not JSON"),  # too deep
    ],
    ids=[
        "cut",
        "garbage",
        "not-utf8",
        "not-object",
        "no-time",
        "nan-time",
        "off-grid",
        "clock",
        "no-scans",
        "counters",
        "infinite-scans",
        "deep",
    ],
)
@pytest.mark.parametrize("after", [0, 2], ids=["last", "middle"])
def test_replay_of_a_damaged_recording_draws_up_to_the_bad_line_and_exits_1(
    damage: str,
    problem: str,
    after: int,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # a valid header and valid events, then a bad line (and, "middle", valid events after it): the
    # events before it are drawn, the figures written, and one line says where and why it stopped.
    # What is drawn is the same two events in every case: the drawing (a quarter of a second of matplotlib)
    # is recorded here, not made; the next test draws a damaged recording for real
    drawn: list[tuple[list[int], Path]] = []

    def draw(recording: Recording, out: Path, **options: object) -> list[Path]:
        drawn.append(([line for line, _ in recording.events], Path(out)))
        return [Path(out) / "final.png"]

    monkeypatch.setattr(comms.cli.replay, "replay", draw)
    lines = [json.dumps(HEADER), WORLD_UP, json.dumps(EVIDENCE), damage, *[json.dumps(POSE)] * after]
    path = tmp_path / "recording.jsonl"
    path.write_bytes("\n".join(lines).encode("utf-8", "surrogateescape"))  # "\udcff": the byte 0xff
    assert replay_main([str(path), "--out", str(tmp_path / "out")]) == 1
    out, err = capsys.readouterr()
    assert drawn == [([2, 3], tmp_path / "out")]  # the events before the bad line, nothing after it
    assert out == f"{tmp_path / 'out' / 'final.png'}\n"
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"replay: {path}: line 4: {problem}") and err.endswith(f": drew lines 1-3 of {4 + after}\n")
    recording = load_recording(path)
    assert [line for line, _ in recording.events] == [2, 3] and recording.lines == 4 + after
    assert recording.stopped_at is not None and recording.stopped_at.line == 4
    assert problem in recording.stopped_at.problem


@pytest.mark.slow
def test_a_recording_damaged_in_the_middle_draws_what_its_lines_before_the_damage_draw(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # valid events after the bad line are not drawn: the figure is, pixel for pixel, that of the lines before it
    before = [json.dumps(HEADER), WORLD_UP, json.dumps(EVIDENCE)]
    (tmp_path / "damaged.jsonl").write_text("\n".join([*before, "garbage in the middle", json.dumps(POSE)]) + "\n")
    (tmp_path / "before.jsonl").write_text("\n".join(before) + "\n")
    assert replay_main([str(tmp_path / "damaged.jsonl"), "--out", str(tmp_path / "damaged")]) == 1
    assert replay_main([str(tmp_path / "before.jsonl"), "--out", str(tmp_path / "before")]) == 0
    out, _ = capsys.readouterr()
    assert out == f"{tmp_path / 'damaged' / 'final.png'}\n{tmp_path / 'before' / 'final.png'}\n"
    assert _pixels(tmp_path / "damaged" / "final.png") == _pixels(tmp_path / "before" / "final.png")
    # and the pose after the damage would have shown: a recording that keeps it draws another figure
    kept = tmp_path / "kept.jsonl"
    kept.write_text("\n".join([*before, json.dumps(POSE)]) + "\n")
    assert replay_main([str(kept), "--out", str(tmp_path / "kept")]) == 0
    assert _pixels(tmp_path / "kept" / "final.png") != _pixels(tmp_path / "before" / "final.png")


def _mission_events() -> list[dict[str, object]]:
    """The events of a small mission of three drones as a monitor records them: tokens, poses, intents,
    evidence (batches of 0 to 4 detections, a log repeating what is held), reports, a declaration, the
    status and the end."""
    rng = np.random.default_rng(5)
    b = HEADER["params"]["b"]
    events: list[dict[str, object]] = [{"type": "world", "up": True}]
    events += [{"type": "alive", "drone": i, "up": True} for i in range(3)]
    for step in range(6):
        for i in range(3):
            cell = [int(v) for v in rng.integers(0, b, 2)]
            now = 1.0 + step + i / 10
            events.append({"type": "intent", "drone": i, "seq": step + 1, "time": now, "cell": cell, "scans": 4})
            events.append({"type": "pose", "drone": i, "seq": step + 1, "time": now, "cell": cell, "phase": "scan"})
            k = int(rng.integers(0, 5))
            cells = sorted((int(x), int(y)) for x, y in rng.integers(0, b, (k, 2)))
            cells.sort(key=lambda c: c[0] * b + c[1])
            flat = [v for c in cells for v in c]
            batches = [[100 * i + step, *cell, int(rng.integers(1, 20)), flat]]
            events.append(
                {"type": "evidence", "drone": i, "seq": 100 * i + step, "time": now + 0.5, "batches": batches}
            )
            counters = {"sent": step + 1, "received": 2 * step, "accepted": 2 * step, "rejected": 0}
            events.append({"type": "report", "drone": i, "time": now + 0.5, "done": False, "counters": counters})
    events.append({"type": "evidence", "drone": 1, "seq": 105, "time": 7.0, "batches": []})  # a log of what is held
    events.append({"type": "declare", "drone": 2, "time": 7.5, "cell": [4, 4]})
    status = {"found": True, "correct": True, "within_one": True, "declared_by": 2, "search_time": 7.5}
    events.append({"type": "status", "status": {**status, "declared_cell": [4, 4], "target": [4, 4]}})
    events.append({"type": "end", "reason": "status", "rejected": {}})
    return [{"t": round(0.01 * n, 3), **event} for n, event in enumerate(events, start=1)]


def _view_of(events: list[dict[str, object]]) -> MissionView:
    view = MissionView(HEADER["mission"], SearchParams(**HEADER["params"]))
    for event in events:
        view.apply(event)
    return view


def _pixels(path: Path) -> bytes:
    with Image.open(path) as image:
        return image.convert("RGB").tobytes()


@pytest.mark.slow
def test_a_recording_cut_in_its_last_line_replays_the_rest_bit_for_bit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a monitor killed while it wrote: the last line cut anywhere in it; what came before is the view,
    # map bit for bit, of the events before the cut, and the figures are those of the recording without it
    events = _mission_events()
    lines = [json.dumps(HEADER), *(json.dumps(event, separators=(",", ":")) for event in events)]
    whole = "".join(line + "\n" for line in lines)
    before = _view_of(events[:-1])
    assert before.status is not None and before.fusion.batches_of(0) == 6
    cut_at = len(whole) - len(lines[-1]) - 1  # where the last line starts
    for cut in range(cut_at + 1, len(whole) - 1):  # at least one byte of it, not the whole line
        path = tmp_path / "cut.jsonl"
        path.write_text(whole[:cut])
        recording = load_recording(path)
        assert recording.stopped_at is not None and recording.stopped_at.line == len(lines)
        assert recording.stopped_at.problem == "not JSON" and recording.lines == len(lines)
        assert [event for _, event in recording.events] == events[:-1]
        view = recording.view()
        for line, event in recording.events:
            recording.apply(view, line, event)
        assert_same_view(view, before)
    # the whole line and its newline: nothing is missing
    for end in (len(whole) - 1, len(whole)):
        (tmp_path / "whole.jsonl").write_text(whole[:end])
        assert load_recording(tmp_path / "whole.jsonl").stopped_at is None
    # the replay of the cut recording draws what the recording of the events before the cut draws
    (tmp_path / "cut.jsonl").write_text(whole[: cut_at + len(lines[-1]) // 2])
    (tmp_path / "before.jsonl").write_text(whole[:cut_at])
    figures = ["--gif", "--frames", "6", "--fps", "4"]
    assert replay_main([str(tmp_path / "cut.jsonl"), "--out", str(tmp_path / "cut"), *figures]) == 1
    err = capsys.readouterr().err
    m = len(lines)
    assert err == f"replay: {tmp_path / 'cut.jsonl'}: line {m}: not JSON: drew lines 1-{m - 1} of {m}\n"
    assert replay_main([str(tmp_path / "before.jsonl"), "--out", str(tmp_path / "before"), *figures]) == 0
    assert capsys.readouterr().err == ""
    for name in ("final.png", "replay.gif"):
        assert _pixels(tmp_path / "cut" / name) == _pixels(tmp_path / "before" / name), name


def test_a_recording_cut_in_any_line_keeps_the_lines_before(tmp_path: Path) -> None:
    events = _mission_events()
    lines = [json.dumps(HEADER), *(json.dumps(event) for event in events)]
    path = tmp_path / "cut.jsonl"
    for n in range(2, len(lines)):
        path.write_text("".join(line + "\n" for line in lines[: n - 1]) + lines[n - 1][: len(lines[n - 1]) // 2])
        if n == 2:  # the first event cut: not one valid event
            with pytest.raises(RecordingError, match="line 2: not JSON"):
                load_recording(path)
            continue
        recording = load_recording(path)
        assert recording.stopped_at == Stop(n, "not JSON") and recording.lines == n
        assert [event for _, event in recording.events] == events[: n - 2]


@pytest.mark.parametrize(
    "bad",
    [
        {"type": "pose", "drone": 1, "time": 9.0, "cell": [5, 99], "phase": "scan"},
        {"type": "pose", "drone": 7, "time": 9.0, "cell": [5, 5]},  # a new drone, no phase
        {"type": "intent", "drone": 0, "time": 9.0, "cell": [5, 5], "scans": float("inf")},
        {"type": "evidence", "drone": 0, "seq": 9, "time": 9.0, "batches": [[9, 5, 5, 3, []], [10, 5, 5, 0, []]]},
        {"type": "evidence", "drone": 0, "seq": 2**64, "time": 9.0, "batches": [[9, 5, 5, 3, []]]},
        {"type": "evidence", "drone": 0, "seq": 9, "time": 10**400, "batches": [[9, 5, 5, 3, []]]},
        {"type": "report", "drone": 1, "time": 9.0, "done": True, "counters": {"sent": float("nan")}},
        {"type": "report", "drone": 1, "time": 9.0, "done": True, "counters": "sent"},
        {"type": "declare", "drone": 2, "time": float("nan"), "cell": [4, 4]},
        {"type": "alive", "drone": -1, "up": False},
        {"type": "status", "status": [1]},
        {"type": ["pose"]},
    ],
)
def test_an_event_that_does_not_apply_changes_nothing(bad: dict[str, object]) -> None:
    events = _mission_events()
    view, reference = _view_of(events[:-3]), _view_of(events[:-3])
    with pytest.raises((ValueError, KeyError, TypeError)):
        view.apply({"t": 99.0, **bad})
    assert_same_view(view, reference)
    view.apply(events[-3])  # and it goes on


def test_a_monitor_that_sees_no_world_says_so_once(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import comms.processes.monitor as monitor_module

    monkeypatch.setattr(monitor_module, "NOT_SEEN_AFTER", 0.05)

    class Silent:
        """A monitor of a mission nobody runs (a wrong --mission): it never hears a world."""

        mission = 4242
        view = MissionView(4242, PARAMS)
        record = None

        def poll(self) -> bool:
            return False

        def rejections(self) -> dict[str, int]:
            return {}

        def neighbourhood(self) -> tuple[int, list[int]]:
            return 1, [17]  # linked to one peer, which runs mission 17

        def end(self, reason: str) -> None:
            pass

    assert monitor_module.watch(Silent(), interval=0.05, duration=0.4, out=io.StringIO()) == 1  # type: ignore[arg-type]
    err = capsys.readouterr().err
    assert err.count("monitor: no world of mission 4242 seen in 0 s") == 1 and "check --mission" in err
    assert "worlds seen of missions: 17" in err
