"""``monitor`` and ``replay``: a real mission watched and recorded, forged traffic dropped, bad recordings refused.

Sessions are peers on ``tcp/127.0.0.1`` with multicast scouting off; each test has its own mission id and
every wait a deadline.
"""

from __future__ import annotations

import base64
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

from comms.codec import encode
from comms.launch import free_ports
from comms.message import Message
from comms.monitor import Monitor, load_recording, open_live_plot, replay_main, watch
from comms.processes import control_key, seal, world_key
from comms.zenoh_bus import MAX_MISSION, ZenohBus, drone_key, make_config

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(sys.executable).parent / "swarm-search"
SMALL = ["--b", "40", "--a", "3", "--t-max", "2000"]
KEY = b"0123456789abcdef0123456789abcdef"
DEADLINE = 5.0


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


def test_monitor_watches_and_records_a_mission_that_replay_draws(mission: int, tmp_path: Path) -> None:
    key_file = tmp_path / "mission.key"
    key_file.write_bytes(KEY)
    record, out, err = tmp_path / "mission.jsonl", tmp_path / "monitor.out", tmp_path / "monitor.err"
    shared = ["--mission", str(mission), "--drones", "2", "--seed", "0", *SMALL, "--key-file", str(key_file)]
    ports = free_ports(4)  # monitor, world, agent 0, agent 1
    began = time.monotonic()
    with processes() as started, out.open("wb") as stdout, err.open("wb") as stderr:
        monitor = [str(SCRIPT), "monitor", "--mission", str(mission), "--b", "40", "--key-file", str(key_file)]
        monitor += ["--record", str(record), "--interval", "0.2", "--duration", "60", *net(ports[0])]
        started.append(subprocess.Popen(monitor, stdout=stdout, stderr=stderr, cwd=ROOT))
        # the monitor prints its first block once subscribed: the mission starts after it
        up = wait_until(lambda: out.stat().st_size > 0 or started[0].poll() is not None, timeout=15.0)
        assert up and started[0].poll() is None, f"the monitor did not start: {err.read_text()}"
        world = "import sys; from comms.processes import world_main; sys.exit(world_main(sys.argv[1:]))"
        agent = "import sys; from comms.processes import agent_main; sys.exit(agent_main(sys.argv[1:]))"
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
    assert recording.header["mission"] == mission and recording.header["shape"] == [40, 40]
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
    # compact: evidence events carry only the cells that changed, never a whole 1600-cell map
    evidence = [event for _, event in recording.events if event["type"] == "evidence"]
    assert evidence and max(len(base64.b64decode(event["cells"])) // 4 for event in evidence) < 1600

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


def test_monitor_drops_forged_and_garbage_messages(mission: int) -> None:
    (port,) = free_ports(1)
    shape = (40, 40)

    def evidence(seq: int, key: bytes | None, mission_id: int = mission) -> bytes:
        message = Message.evidence(
            mission=mission_id, origin=0, seq=seq, time=1.0, shape=shape, cells=[5], values=[2.0]
        )
        return encode(message, key)

    conf = make_config(listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    peer_conf = make_config(connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    with Monitor(conf, mission, 40, KEY) as monitor, zenoh.open(peer_conf) as session:
        seq = iter(range(10**6))

        def pose() -> None:
            message = Message.pose(
                mission=mission, origin=0, seq=next(seq), time=0.0, shape=shape, cell=(3, 4), phase=0
            )
            session.put(drone_key(mission, 0, "pose"), encode(message, KEY))
            monitor.poll()

        # valid poses until one arrives: the subscriptions match from then on
        assert wait_until(lambda: 0 in monitor.view.drones, step=pose)
        before = monitor.view.threat_map.logodds.copy()
        forged = {
            drone_key(mission, 0, "evidence"): [
                b"junk",  # too_short
                evidence(1, b"not the mission's key" * 2),  # bad_tag
                evidence(2, None),  # untagged
                evidence(3, KEY, mission_id=mission + 1),  # other_mission: well signed, wrong mission
            ],
            f"swarm/{mission}/drone/007/evidence": [evidence(4, KEY)],  # bad_key: a second spelling of drone 7
            control_key(mission, 0, "declare"): [seal({"mission": mission, "drone": 0, "x": 1, "y": 1}, b"x" * 32)],
            world_key(mission, "status"): [seal({"mission": mission, "found": True}, None)],  # bad_status
        }
        for key_expr, payloads in forged.items():
            for payload in payloads:
                session.put(key_expr, payload)
        expected = {"too_short": 1, "bad_tag": 1, "untagged": 1, "other_mission": 1, "bad_key": 1}
        expected.update(bad_control=1, bad_status=1)
        assert wait_until(lambda: monitor.rejections() == expected, step=monitor.poll), monitor.rejections()
        assert np.array_equal(monitor.view.threat_map.logodds, before)  # nothing forged reached the map
        assert monitor.view.status is None and monitor.view.drones[0].declared is None

        # a genuine message is taken in; the same bytes again are a replay, and change nothing
        genuine = evidence(10, KEY)
        session.put(drone_key(mission, 0, "evidence"), genuine)
        assert wait_until(lambda: monitor.view.threat_map.logodds[0, 5] == 2.0, step=monitor.poll)
        after = monitor.view.threat_map.logodds.copy()
        session.put(drone_key(mission, 0, "evidence"), genuine)
        assert wait_until(lambda: monitor.rejections().get("replay") == 1, step=monitor.poll)
        assert np.array_equal(monitor.view.threat_map.logodds, after)
        assert np.count_nonzero(after) == 1

        # the forged status did not end the watch: only the duration does, and the view says what was dropped
        shown = io.StringIO()
        assert watch(monitor, interval=0.1, duration=0.3, out=shown) == 1
        assert "rejected 8" in shown.getvalue() and "replay 1" in shown.getvalue()
        assert "ended (duration) without the world's status" in shown.getvalue()


def test_a_monitor_joining_mid_mission_catches_up_on_the_drones_keyframes(mission: int) -> None:
    port, peer = free_ports(2)
    grid = np.zeros((40, 40))
    grid[3, 4], grid[20, 30] = 1.5, -0.25
    keyframe = encode(Message.keyframe(mission=mission, origin=1, seq=7, time=50.0, evidence=grid), KEY)
    conf = make_config(listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    drone_conf = make_config(
        listen=[f"tcp/127.0.0.1:{peer}"], connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False
    )
    with Monitor(conf, mission, 40, KEY) as monitor, ZenohBus(drone_conf, mission, 1) as drone:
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
        np.testing.assert_array_equal(monitor.view.threat_map.logodds, grid)


def test_plot_without_a_display_warns_and_goes_on(monkeypatch: pytest.MonkeyPatch) -> None:
    from comms.monitor import MissionView

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    err = io.StringIO()
    assert open_live_plot(MissionView(1, 10), err) is None
    assert "no display" in err.getvalue()


HEADER = {"format": "swarm-search-recording", "version": 1, "mission": 3, "shape": [10, 10], "secure": True}
EVIDENCE = {"t": 0.1, "type": "evidence", "drone": 0, "seq": 0, "time": 1.0, "values": "AAAAAAAA8D8="}  # [1.0]


@pytest.mark.parametrize(
    ("lines", "problem"),
    [
        (None, "no such file"),
        ([], "empty: no header"),
        (["{not json"], "line 1: not JSON"),
        (['{"format": "something else"}'], "line 1: not a swarm-search-recording header"),
        ([json.dumps({**HEADER, "version": 9})], "line 1: version 9"),
        ([json.dumps({**HEADER, "shape": [10, 12]})], "line 1: shape [10, 12] is not [b, b]"),
        ([json.dumps(HEADER), "[1, 2]"], "line 2: not a JSON object"),
        ([json.dumps(HEADER), '{"type": "pose", "t": "soon"}'], "line 2: an event needs a time t"),
        ([json.dumps(HEADER), '{"t": 0.1, "type": "pose", "drone": 0}'], "line 2: malformed 'pose' event"),
        (
            [json.dumps(HEADER), json.dumps({**EVIDENCE, "cells": base64.b64encode(np.int32(100).tobytes()).decode()})],
            "line 2: malformed 'evidence' event",
        ),
        ([json.dumps(HEADER), json.dumps({**EVIDENCE, "cells": "not base64!"})], "line 2: malformed 'evidence' event"),
        ([json.dumps(HEADER), '{"t": 0.1, "type": "teleport"}'], "line 2: malformed 'teleport' event"),
    ],
    ids=[
        "missing",
        "empty",
        "not-json",
        "foreign",
        "version",
        "shape",
        "not-object",
        "time",
        "pose",
        "cell",
        "base64",
        "type",
    ],
)
def test_replay_of_a_bad_recording_exits_2_naming_the_problem(
    lines: list[str] | None, problem: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "recording.jsonl"
    if lines is not None:
        path.write_text("".join(line + "\n" for line in lines))
    assert replay_main([str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"replay: {path}: ") and problem in err
    assert not (tmp_path / "out").exists()  # nothing written
