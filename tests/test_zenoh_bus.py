"""The Zenoh transport over real sessions on loopback.

Every session is a peer with multicast scouting off, listening on its own ``tcp/127.0.0.1`` port
and connected to every session opened before it, so the mesh never depends on discovery; each test
uses its own mission id, and every wait has a deadline of a few seconds.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import random
import socket
import subprocess
import sys
import textwrap
import threading
import time
import zlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest
import zenoh

from comms.cli.options import add_network_arguments, network_from_args
from comms.net.zenoh_bus import ZenohBus, make_config
from comms.wire.intake import Refused
from comms.wire.protocol import (
    CHANNELS,
    CONTROLS,
    MAX_DRONE,
    MAX_MISSION,
    ParsedKey,
    alive_key,
    control_key,
    drone_key,
    parse_drone_id,
    parse_key,
)

pytestmark = pytest.mark.zenoh
"""Every test here opens real Zenoh sessions (or starts processes that do) on 127.0.0.1."""

DEADLINE = 5.0
"""Seconds any wait may take; on loopback everything takes milliseconds."""
ROOT = Path(__file__).resolve().parent.parent


def wait_until(predicate: Callable[[], bool], timeout: float = DEADLINE) -> bool:
    """Poll ``predicate`` until it holds (True) or ``timeout`` seconds have passed (False)."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class Mesh:
    """Opens buses of one mission, each listening on a fresh port and connected to all earlier ones."""

    def __init__(self, stack: contextlib.ExitStack, mission: int) -> None:
        self.stack = stack
        self.mission = mission
        self.ports: list[int] = []

    def config(self, port: int = 0) -> zenoh.Config:
        """Listening on ``port`` (0: one the system picks, for a session that no later one connects to)."""
        return make_config(
            listen=[f"tcp/127.0.0.1:{port}"],
            connect=[f"tcp/127.0.0.1:{p}" for p in self.ports],
            multicast_scouting=False,
        )

    def open(self, drone_id: int | None, stack: contextlib.ExitStack | None = None, **kwargs: object) -> ZenohBus:
        """An entered bus (exited with ``stack``, the mesh's by default)."""
        for _ in range(5):
            # the port is free when probed, but an outgoing connection may take it before Zenoh
            # binds it: try another one then
            port = free_port()
            bus = ZenohBus(self.config(port), self.mission, drone_id, **kwargs)
            try:
                (stack or self.stack).enter_context(bus)
            except zenoh.ZError as error:
                if "Address already in use" in str(error):
                    continue
                raise
            self.ports.append(port)
            return bus
        raise RuntimeError("no free port in 5 tries")


@pytest.fixture
def mission(request: pytest.FixtureRequest) -> int:
    """A mission id of this test's own, so that no other test's messages can reach it."""
    return zlib.crc32(request.node.nodeid.encode()) % MAX_MISSION


@pytest.fixture
def mesh(mission: int) -> Iterator[Mesh]:
    with contextlib.ExitStack() as stack:
        yield Mesh(stack, mission)


def all_see_each_other(buses: dict[int, ZenohBus]) -> bool:
    return all(bus.peers() == set(buses) - {drone} for drone, bus in buses.items())


def drain_batches(bus: ZenohBus, n: int, max_items: int | None = None) -> list[list[tuple[str, int, bytes]]]:
    """The drains of ``bus`` until ``n`` items have arrived in all (or the deadline has passed)."""
    batches: list[list[tuple[str, int, bytes]]] = []
    deadline = time.monotonic() + DEADLINE
    while sum(map(len, batches)) < n and time.monotonic() < deadline:
        batches.append(bus.drain(max_items))
        time.sleep(0.005)
    return batches


def collect(bus: ZenohBus, n: int) -> list[tuple[str, int, bytes]]:
    """What ``bus`` drains until ``n`` items have arrived (or the deadline has passed)."""
    return [item for batch in drain_batches(bus, n) for item in batch]


# --- keys ----------------------------------------------------------------------------------------


def test_keys_round_trip() -> None:
    assert drone_key(7, 3, "evidence") == "swarm/7/drone/3/evidence"
    assert drone_key(7, "*", "keyframe") == "swarm/7/drone/*/keyframe"
    assert alive_key(7, 3) == "swarm/7/alive/3"
    for channel in (*CHANNELS, "keyframe", *CONTROLS):
        assert parse_key(drone_key(MAX_MISSION, MAX_DRONE, channel)) == ParsedKey(MAX_MISSION, MAX_DRONE, channel)
    assert parse_key(zenoh.KeyExpr(alive_key(0, 0))) == ParsedKey(0, 0, "alive")
    assert control_key(7, "*", "declare") == "swarm/7/drone/*/declare"


@pytest.mark.parametrize(("text", "drone"), [("0", 0), ("7", 7), ("65535", MAX_DRONE)])
def test_parse_drone_id_reads_one_spelling_of_each_id(text: str, drone: int) -> None:
    assert parse_drone_id(text) == drone


@pytest.mark.parametrize("text", ["", "07", "-1", "+1", "1.0", "٣", "65536", "x", "1 "])
def test_parse_drone_id_refuses_every_other_spelling(text: str) -> None:
    assert parse_drone_id(text) is None


@pytest.mark.parametrize(
    "key",
    [
        "",
        "swarm/1/drone/2",
        "swarm/1/drone/2/status",
        "swarm/1/drone/2/evidence/extra",
        "prefix/swarm/1/drone/2/evidence",
        "other/1/drone/2/pose",
        "swarm/1/drone/*/pose",
        "swarm/1/drone/**",
        "swarm/01/drone/2/pose",
        "swarm/1/drone/02/pose",
        "swarm/1/drone/-2/pose",
        "swarm/1/drone/+2/pose",
        "swarm/1/drone/٣/pose",
        "swarm/1/drone/65536/pose",
        "swarm/4294967296/drone/1/pose",
        "swarm/1/alive/x",
        "swarm/1/alive/2/x",
        "swarm/1/world/status",
    ],
)
def test_parse_key_rejects_foreign_keys(key: str) -> None:
    with pytest.raises(ValueError):
        parse_key(key)


def test_key_builders_reject_bad_arguments() -> None:
    with pytest.raises(ValueError, match="channel"):
        drone_key(1, 2, "status")
    with pytest.raises(ValueError, match="what"):
        control_key(1, 2, "pose")
    with pytest.raises(ValueError, match="drone"):
        drone_key(1, MAX_DRONE + 1, "pose")
    with pytest.raises(ValueError, match="mission"):
        alive_key(-1, 2)
    with pytest.raises(ValueError, match="drone"):
        alive_key(1, True)  # type: ignore[arg-type]


# --- configuration -------------------------------------------------------------------------------


def test_make_config_sets_every_option(tmp_path: Path) -> None:
    conf = make_config(
        mode="client",
        connect=["tcp/127.0.0.1:7447"],
        listen=["tcp/127.0.0.1:7448", "tcp/127.0.0.1:7449"],
        multicast_scouting=False,
        extra=["transport/unicast/max_links:2", "scouting/gossip/enabled:false"],
    )
    assert json.loads(conf.get_json("mode")) == "client"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7448", "tcp/127.0.0.1:7449"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/unicast/max_links")) == 2
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False

    file = tmp_path / "zenoh.json5"
    file.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] } }')
    from_file = make_config(mode=None, config_file=file)
    assert json.loads(from_file.get_json("mode")) == "client"
    assert json.loads(from_file.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    assert json.loads(make_config(config_file=file).get_json("mode")) == "peer"


def test_make_config_rejects_bad_settings() -> None:
    with pytest.raises(ValueError, match="mode"):
        make_config(mode="bogus")
    with pytest.raises(ValueError, match="KEY:VALUE"):
        make_config(extra=["no-colon"])
    with pytest.raises(ValueError, match="no/such/key"):
        make_config(extra=["no/such/key:1"])
    with pytest.raises(ValueError, match="scouting/multicast/enabled"):
        make_config(extra=["scouting/multicast/enabled:{not json5"])
    with pytest.raises(TypeError, match="connect"):
        make_config(connect="tcp/127.0.0.1:7447")


def test_network_arguments_follow_zenoh_examples() -> None:
    parser = argparse.ArgumentParser()
    add_network_arguments(parser)
    args = parser.parse_args(
        [
            "-m",
            "peer",
            "-e",
            "tcp/127.0.0.1:7447",
            "--connect",
            "tcp/127.0.0.1:7448",
            "-l",
            "tcp/127.0.0.1:7449",
            "--no-multicast-scouting",
            "--cfg",
            'connect/endpoints:["tcp/127.0.0.1:1234"]',
            "--cfg",
            "transport/unicast/max_links:3",
        ]
    )
    conf = network_from_args(args).zenoh_config()
    assert json.loads(conf.get_json("mode")) == "peer"
    # --cfg is applied last and may override the dedicated flags; VALUE may itself contain ':'
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1234"]
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7449"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/unicast/max_links")) == 3

    defaults = parser.parse_args([])
    assert (defaults.mode, defaults.connect, defaults.listen, defaults.config, defaults.cfg) == (None, [], [], None, [])
    assert json.loads(network_from_args(defaults).zenoh_config().get_json("scouting/multicast/enabled")) is None
    with pytest.raises(SystemExit):
        parser.parse_args(["-m", "bogus"])


# --- the bus -------------------------------------------------------------------------------------


def test_constructor_and_closed_bus_reject_misuse(mission: int) -> None:
    conf = make_config(multicast_scouting=False)
    with pytest.raises(ValueError, match="channels"):
        ZenohBus(conf, mission, 0, channels=("evidence", "status"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="channels"):
        ZenohBus(conf, mission, 0, channels=("pose", "pose"))
    with pytest.raises(ValueError, match="queue"):
        ZenohBus(conf, mission, 0, queue=0)
    with pytest.raises(ValueError, match="drone_id"):
        ZenohBus(conf, mission, MAX_DRONE + 1)
    with pytest.raises(ValueError, match="mission"):
        ZenohBus(conf, MAX_MISSION + 1, 0)
    bus = ZenohBus(conf, mission, 0)
    for call in (bus.drain, bus.peers, lambda: bus.publish("pose", b"x"), lambda: bus.request_keyframes(1.0)):
        with pytest.raises(RuntimeError, match="not open"):
            call()


def test_two_buses_exchange_every_channel_both_ways(mesh: Mesh) -> None:
    buses = {0: mesh.open(0), 1: mesh.open(1)}
    assert wait_until(lambda: all_see_each_other(buses))
    sent: dict[int, list[tuple[str, int, bytes]]] = {}
    for drone, bus in buses.items():
        sent[drone] = [(channel, drone, f"{channel} from {drone}".encode()) for channel in CHANNELS]
        for channel, _, data in sent[drone]:
            bus.publish(channel, data)
    for drone, bus in buses.items():
        other = 1 - drone
        assert sorted(collect(bus, 3)) == sorted(sent[other])
        expected_bytes = sum(len(data) for _, _, data in sent[drone])
        assert bus.counters.messages_sent == 3 and bus.counters.bytes_sent == expected_bytes
        assert bus.counters.messages_received == 3 and bus.counters.bytes_received == expected_bytes
        assert not bus.rejected


def test_own_messages_are_not_drained(mesh: Mesh) -> None:
    a, b = mesh.open(0), mesh.open(1)
    assert wait_until(lambda: a.peers() == {1} and b.peers() == {0})
    for channel in CHANNELS:
        a.publish(channel, b"mine")
    # b's reply is published after b received a's messages, so by the time it reaches a, any copy
    # of a's own messages (local delivery is immediate) would have reached a too
    assert len(collect(b, 3)) == 3
    b.publish("intent", b"yours")
    assert collect(a, 1) == [("intent", 1, b"yours")]
    assert a.drain() == []

    # another session putting on a's id (a misconfigured twin) is dropped and counted
    with zenoh.open(mesh.config()) as twin:
        publisher = twin.declare_publisher(drone_key(mesh.mission, 0, "pose"))
        sentinel = twin.declare_publisher(drone_key(mesh.mission, 9, "pose"))
        assert wait_until(lambda: publisher.matching_status.matching and sentinel.matching_status.matching)
        publisher.put(b"twin")
        sentinel.put(b"after the twin")
        assert collect(a, 1) == [("pose", 9, b"after the twin")]
    assert a.rejected == {"own_id": 1}


def test_a_full_queue_keeps_the_oldest_samples_and_counts_the_rest(mesh: Mesh) -> None:
    a, b = mesh.open(0), mesh.open(1, channels=("evidence",), queue=8)
    assert wait_until(lambda: a.peers() == {1} and b.peers() == {0})
    for i in range(20):
        a.publish("evidence", b"e%02d" % i)
    # the queue holds 8: the 12 that came after were dropped as they arrived, and each is counted
    assert wait_until(lambda: b.overflowed == 12)
    assert [data for _, _, data in b.drain()] == [b"e%02d" % i for i in range(8)]
    a.publish("evidence", b"one more")
    assert collect(b, 1) == [("evidence", 0, b"one more")] and b.overflowed == 12


def test_a_flood_under_one_senders_id_leaves_the_others_queues_alone(mesh: Mesh) -> None:
    a, c, b = mesh.open(0), mesh.open(2), mesh.open(1, channels=("evidence",), queue=8)
    assert wait_until(lambda: 1 in a.peers() and 1 in c.peers() and b.peers() == {0, 2})
    for i in range(50):
        a.publish("evidence", b"flood %d" % i)
    assert wait_until(lambda: b.overflowed == 42)
    c.publish("evidence", b"from 2")
    items = collect(b, 9)
    assert ("evidence", 2, b"from 2") in items and len(items) == 9


def test_admit_refuses_samples_before_they_are_queued(mesh: Mesh) -> None:
    def admit(data: bytes) -> None:
        if not data.startswith(b"ok"):
            raise Refused("bad_tag")

    a, b = mesh.open(0), mesh.open(1, channels=("evidence",), queue=4, admit=admit)
    assert wait_until(lambda: a.peers() == {1} and b.peers() == {0})
    for i in range(100):
        a.publish("evidence", b"forged %d" % i)
    a.publish("evidence", b"ok, authentic")
    # a hundred refusals took no room in the queue of 4
    assert collect(b, 1) == [("evidence", 0, b"ok, authentic")]
    assert b.rejected == {"bad_tag": 100} and b.overflowed == 0


def test_drain_takes_at_most_max_items_in_turn_per_channel(mesh: Mesh) -> None:
    a, b = mesh.open(0), mesh.open(1, channels=("evidence", "pose"))
    assert wait_until(lambda: a.peers() == {1} and b.peers() == {0})
    for i in range(3):
        a.publish("evidence", b"e%d" % i)
        a.publish("pose", b"p%d" % i)
        a.publish("intent", b"not subscribed")
    batches = drain_batches(b, 6, max_items=2)
    assert all(len(batch) <= 2 for batch in batches)
    items = [item for batch in batches for item in batch]
    assert [data for channel, _, data in items if channel == "evidence"] == [b"e0", b"e1", b"e2"]
    assert [data for channel, _, data in items if channel == "pose"] == [b"p0", b"p1", b"p2"]
    assert len(items) == 6
    with pytest.raises(ValueError, match="max_items"):
        b.drain(max_items=-1)


def test_liveliness_join_and_leave(mesh: Mesh) -> None:
    world = mesh.open(None)
    a, b = mesh.open(0), mesh.open(1)
    assert wait_until(lambda: all_see_each_other({0: a, 1: b}) and world.peers() == {0, 1})

    # a late joiner sees the tokens declared before it (history), the others see its token appear
    leaving = contextlib.ExitStack()
    c = mesh.open(2, stack=leaving)
    assert wait_until(lambda: all_see_each_other({0: a, 1: b, 2: c}) and world.peers() == {0, 1, 2})

    # leaving the context undeclares the token at once; a killed process on a silent link would
    # only disappear after Zenoh's lease (10 s by default), which this test does not wait for
    with pytest.raises(KeyError), leaving:
        raise KeyError("the owner's loop failed")
    assert wait_until(lambda: a.peers() == {1} and b.peers() == {0} and world.peers() == {0, 1}, timeout=2.0)
    with pytest.raises(RuntimeError, match="not open"):
        c.peers()
    assert not (a.rejected or b.rejected or world.rejected)


def test_world_endpoint_listens_but_cannot_publish(mesh: Mesh) -> None:
    world, a = mesh.open(None), mesh.open(0)
    assert wait_until(lambda: world.peers() == {0} and a.peers() == set())
    a.publish("pose", b"here")
    assert collect(world, 1) == [("pose", 0, b"here")]
    with pytest.raises(ValueError, match="drone_id"):
        world.publish("pose", b"x")
    with pytest.raises(ValueError, match="channel"):
        a.publish("status", b"x")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="bytes"):
        a.publish("pose", memoryview(b"x"))  # type: ignore[arg-type]


@contextlib.contextmanager
def owners_looping(buses: Sequence[ZenohBus], step: Callable[[ZenohBus], object] = ZenohBus.drain) -> Iterator[None]:
    """Run the owners' loops (``step`` on each bus: a drain, or a serve while waiting) in a thread meanwhile.

    Keyframe queries are answered there, as in an agent's loop; the thread stops on the way out.
    """
    stop = threading.Event()

    def loop() -> None:
        deadline = time.monotonic() + 3 * DEADLINE
        while not stop.is_set() and time.monotonic() < deadline:
            for bus in buses:
                step(bus)
            time.sleep(0.002)

    thread = threading.Thread(target=loop)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def test_late_joiner_gets_keyframes(mesh: Mesh) -> None:
    owners = {0: mesh.open(0), 1: mesh.open(1), 2: mesh.open(2)}
    calls = {0: 0, 1: 0}

    def provider(drone: int) -> Callable[[], bytes]:
        def keyframe() -> bytes:
            calls[drone] += 1
            return f"keyframe of {drone}".encode() * 1000

        return keyframe

    owners[0].set_keyframe_provider(provider(0))
    owners[1].set_keyframe_provider(provider(1))  # drone 2 has no keyframe yet: it does not answer

    # queries are answered inside drain(), on the owners' loops, which run here in one thread
    with owners_looping(list(owners.values())):
        joiner = mesh.open(3)
        assert wait_until(lambda: joiner.peers() == {0, 1, 2})
        started = time.monotonic()
        keyframes = joiner.request_keyframes(timeout=DEADLINE)
        elapsed = time.monotonic() - started
    assert keyframes == {0: [b"keyframe of 0" * 1000], 1: [b"keyframe of 1" * 1000]}
    # every owner finalizes its query at its next drain, the provider-less one included: the
    # request ends long before its timeout
    assert elapsed < DEADLINE / 2
    assert calls == {0: 1, 1: 1}
    assert owners[0].counters.messages_sent == 1 and owners[0].counters.bytes_sent == 13_000
    assert joiner.counters.messages_received == 2 and joiner.counters.bytes_received == 26_000
    with pytest.raises(ValueError, match="timeout"):
        joiner.request_keyframes(timeout=0)


def test_a_restarted_drone_gets_the_others_copies_of_its_evidence(mesh: Mesh) -> None:
    owners = {0: mesh.open(0), 1: mesh.open(1)}
    owners[0].set_keyframe_provider(lambda: b"own keyframe of 0")
    owners[0].set_copy_provider(lambda origin: f"0's copy of {origin}".encode())
    owners[1].set_copy_provider(lambda origin: None)  # holds nothing of it: no answer
    with owners_looping(list(owners.values())):
        restarted = mesh.open(2)
        assert wait_until(lambda: restarted.peers() == {0, 1})
        started = time.monotonic()
        copies = restarted.request_keyframes(timeout=DEADLINE, origin=2)
        elapsed = time.monotonic() - started
        keyframes = restarted.request_keyframes(timeout=DEADLINE)
        # a query naming the owner itself, or no valid drone, is dropped and counted
        assert restarted.request_keyframes(timeout=DEADLINE, origin=0) == {}
        session = restarted._require_open()
        selector = drone_key(mesh.mission, "*", "keyframe") + "?origin=07"
        list(session.get(selector, timeout=DEADLINE, allowed_destination=zenoh.Locality.REMOTE))
    assert copies == {0: [b"0's copy of 2"]} and elapsed < DEADLINE / 2
    assert keyframes == {0: [b"own keyframe of 0"]}
    assert owners[0].rejected["bad_query"] == 2 and owners[1].rejected["bad_query"] == 1
    with pytest.raises(ValueError, match="origin"):
        restarted.request_keyframes(timeout=1.0, origin=-1)


def test_serve_answers_keyframe_queries_and_leaves_samples_for_the_next_drain(mesh: Mesh) -> None:
    owner, joiner = mesh.open(0), mesh.open(1)
    owner.set_keyframe_provider(lambda: b"keyframe of 0")
    assert wait_until(lambda: owner.peers() == {1} and joiner.peers() == {0})
    joiner.publish("pose", b"waiting in the ring")
    # what an agent does while the world holds its scan query: serve, not drain
    with owners_looping([owner], step=ZenohBus.serve):
        keyframes = joiner.request_keyframes(timeout=DEADLINE)
    assert keyframes == {0: [b"keyframe of 0"]}
    assert collect(owner, 1) == [("pose", 1, b"waiting in the ring")]


def test_keyframe_request_without_answers_ends_at_timeout(mesh: Mesh) -> None:
    a, b = mesh.open(0), mesh.open(1)
    a.set_keyframe_provider(lambda: b"never served: a does not drain")
    assert wait_until(lambda: b.peers() == {0})
    started = time.monotonic()
    assert b.request_keyframes(timeout=0.3) == {}
    assert 0.25 < time.monotonic() - started < 2.0


def test_large_payload_arrives_intact(mesh: Mesh) -> None:
    a, b = mesh.open(0), mesh.open(1)
    assert wait_until(lambda: a.peers() == {1} and b.peers() == {0})
    payload = random.Random(0).randbytes(100_000)
    a.publish("evidence", payload)
    a.publish("evidence", bytearray(payload[::-1]))
    received = collect(b, 2)
    assert received == [("evidence", 0, payload), ("evidence", 0, payload[::-1])]
    assert all(type(data) is bytes for _, _, data in received)
    assert b.counters.bytes_received == 200_000


def test_foreign_keys_are_counted_and_dropped(mesh: Mesh) -> None:
    a = mesh.open(0)
    m = mesh.mission
    bad_keys = [f"swarm/{m}/drone/abc/evidence", f"swarm/{m}/drone/07/pose", f"swarm/{m}/drone/70000/intent"]
    with zenoh.open(mesh.config()) as stranger:
        publishers = [stranger.declare_publisher(key) for key in [*bad_keys, f"swarm/{m}/drone/5/evidence"]]
        assert wait_until(lambda: all(publisher.matching_status.matching for publisher in publishers))
        with stranger.liveliness().declare_token(f"swarm/{m}/alive/x"):
            for publisher in publishers[:-1]:
                publisher.put(b"junk")
            stranger.delete(f"swarm/{m}/drone/5/pose")
            # one session's messages arrive in order: once the last one is drained, all were
            publishers[-1].put(b"good")
            received = collect(a, 1)
            assert wait_until(lambda: a.rejected_keys == len(bad_keys) + 1 and a.peers() == set())
    assert received == [("evidence", 5, b"good")]
    assert a.rejected == {"bad_key": len(bad_keys) + 1, "not_put": 1}
    assert a.counters.messages_received == 1


def test_enter_failure_leaves_the_bus_closed(mesh: Mesh) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        bus = ZenohBus(make_config(listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False), mesh.mission, 0)
        with pytest.raises(zenoh.ZError, match="Address already in use"), bus:
            pass
    with pytest.raises(RuntimeError, match="not open"):
        bus.drain()


def test_sessions_are_closed_on_exit_and_on_failed_enter(mesh: Mesh, monkeypatch: pytest.MonkeyPatch) -> None:
    sessions: list[zenoh.Session] = []
    real_open = zenoh.open

    def recording_open(config: zenoh.Config) -> zenoh.Session:
        sessions.append(real_open(config))
        return sessions[-1]

    monkeypatch.setattr(zenoh, "open", recording_open)
    with contextlib.ExitStack() as stack:
        mesh.open(0, stack=stack)
        assert not sessions[-1].is_closed()
    assert sessions[-1].is_closed()
    with pytest.raises(ZeroDivisionError), contextlib.ExitStack() as stack:
        mesh.open(1, stack=stack)
        _ = 1 / 0
    assert sessions[-1].is_closed()

    # a declaration failing after the session is open must not leak the session
    real_ring = zenoh.handlers.RingChannel
    rings = 0

    def failing_ring(capacity: int) -> zenoh.handlers.RingChannel:
        nonlocal rings
        rings += 1
        if rings == 2:  # the keyframe queryable's, after the subscriptions and publishers
            raise MemoryError("no room for a second ring")
        return real_ring(capacity)

    monkeypatch.setattr(zenoh.handlers, "RingChannel", failing_ring)
    bus = ZenohBus(mesh.config(), mesh.mission, 2)
    with pytest.raises(MemoryError), bus:
        pass
    assert rings == 2 and sessions[-1].is_closed()
    with pytest.raises(RuntimeError, match="not open"):
        bus.peers()


def test_interpreter_exits_after_the_context(mission: int) -> None:
    # the child leaves one bus normally and one through an exception, then must exit by itself
    script = textwrap.dedent(
        """
        import contextlib, socket, sys, time
        from comms.net.zenoh_bus import ZenohBus, make_config

        def config(*connect):
            with socket.socket() as probe:
                probe.bind(("127.0.0.1", 0))
                port = probe.getsockname()[1]
            endpoints = [f"tcp/127.0.0.1:{p}" for p in connect]
            return port, make_config(listen=[f"tcp/127.0.0.1:{port}"], connect=endpoints, multicast_scouting=False)

        def wait(predicate):
            deadline = time.monotonic() + 5
            while not predicate():
                assert time.monotonic() < deadline, "deadline passed"
                time.sleep(0.005)

        mission = int(sys.argv[1])
        port_a, conf_a = config()
        with ZenohBus(conf_a, mission, 0) as a:
            with contextlib.suppress(KeyboardInterrupt), ZenohBus(config(port_a)[1], mission, 1) as b:
                wait(lambda: a.peers() == {1} and b.peers() == {0})
                a.publish("evidence", b"x" * 1000)
                deadline = time.monotonic() + 5
                while not (got := b.drain()):
                    assert time.monotonic() < deadline, "nothing received"
                    time.sleep(0.005)
                raise KeyboardInterrupt
            wait(lambda: a.peers() == set())
        print("done", got[0][:2])
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(mission)], cwd=ROOT, capture_output=True, text=True, timeout=30
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "done ('evidence', 0)"
