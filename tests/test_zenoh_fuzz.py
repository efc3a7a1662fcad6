"""Mutated messages over a real Zenoh link: the receiving loop survives them and fuses only the valid ones.

Two peer sessions on ``tcp/127.0.0.1`` with multicast scouting off (the mesh of
``tests/test_zenoh_bus.py``): drone 1 puts the valid tagged messages of a short mission
(``test_codec.fuzz_messages``: PHASEs and LOGs of :class:`~comms.wire.peer.DronePeer` drones, poses, intents)
interleaved with more than 10^3 mutations of them (``test_codec.mutate``: bit flips, truncations,
extensions, overwrites, swaps, splices, header and payload edits, copies under another key, untagged
copies) on its evidence key; drone 0 drains them through a :class:`~comms.net.zenoh_bus.ZenohBus` into a
keyed :class:`~comms.wire.peer.DronePeer` (``hear``, then ``take_in``), as an agent does.
"""

from __future__ import annotations

import contextlib
import math
import time
import zlib
from collections.abc import Iterator

import numpy as np
import pytest
from test_codec import FUZZ_PARAMS, MISSION, fuzz_messages, mutate
from test_zenoh_bus import DEADLINE, Mesh, wait_until

from comms.wire.codec import REASONS, encode
from comms.wire.message import Kind
from comms.wire.peer import DronePeer
from comms.wire.protocol import MAX_MISSION

pytestmark = pytest.mark.zenoh
"""Every test here opens real Zenoh sessions (or starts processes that do) on 127.0.0.1."""

KEY = b"zenoh-fuzz-mission-key-012345678"
MUTATED = 3000
"""Mutated messages put on the wire (at least 10^3 are asked for)."""
VALID_EVERY = 4
"""One valid message after every this many mutated ones."""


@pytest.fixture
def mesh(request: pytest.FixtureRequest) -> Iterator[Mesh]:
    with contextlib.ExitStack() as stack:
        yield Mesh(stack, zlib.crc32(request.node.nodeid.encode()) % MAX_MISSION)


def receiver_peer() -> DronePeer:
    """Drone 0 of the fuzz mission, with the mission's key."""
    return DronePeer(FUZZ_PARAMS, 0, mission=MISSION, key=KEY)


def test_mutated_messages_over_zenoh_are_rejected_and_counted_and_the_map_is_the_valid_ones(mesh: Mesh) -> None:
    started = time.monotonic()
    messages = fuzz_messages()
    valid = [encode(m, KEY) for m in messages]
    valid_set = set(valid)
    pool = valid + [encode(m, b"another key, also of 32 bytes!!!") for m in messages] + [encode(m) for m in messages]
    rng = np.random.default_rng(4242)
    sent: list[bytes] = []
    for i in range(MUTATED):
        if i % VALID_EVERY == 0:
            sent.append(valid[(i // VALID_EVERY) % len(valid)])
        sent.append(mutate(rng, pool[rng.integers(len(pool))], pool))
    assert sum(data not in valid_set for data in sent) >= 1000
    assert valid_set <= set(sent)  # every valid message goes at least once

    # the map of the valid messages alone, each once
    reference = receiver_peer()
    for data in valid:
        assert reference.hear(data) is not None
    reference.take_in(math.inf)
    assert reference.fusion.applied > 0

    receiver = mesh.open(0, channels=("evidence",), queue=2 * len(sent))
    sender = mesh.open(1)
    assert wait_until(lambda: receiver.peers() == {1} and sender.peers() == {0})
    for data in sent:
        sender.publish("evidence", data)  # evidence blocks rather than drops: every message arrives

    peer = receiver_peer()
    logodds = peer.threat_map.logodds
    received: list[bytes] = []
    accepted_kinds: list[Kind] = []
    deadline = time.monotonic() + DEADLINE
    # the receiving loop of an agent: nothing in it may raise, whatever arrives
    while len(received) < len(sent) and time.monotonic() < deadline:
        for channel, origin_id, data in receiver.drain():
            assert (channel, origin_id) == ("evidence", 1)
            received.append(data)
            before = logodds.tobytes()
            message = peer.hear(data)
            if message is None:
                assert logodds.tobytes() == before and peer.held == 0
                continue
            assert data in valid_set
            accepted_kinds.append(message.kind)
            peer.take_in(math.inf)  # the drone's clock is past every message: apply what is held now
        time.sleep(0.002)

    assert received == sent  # one session's puts arrive complete and in order, the empty ones too
    n_valid = sum(data in valid_set for data in sent)
    decoder = peer.decoder
    assert decoder.accepted == n_valid == len(accepted_kinds)
    assert decoder.total_rejected == len(sent) - n_valid >= 1000
    assert set(decoder.rejected) <= set(REASONS) and decoder.rejected["unexpected"] == 0
    assert {"bad_tag", "untagged", "bad_flags", "length_mismatch", "too_short", "bad_version"} <= set(decoder.rejected)
    assert {Kind.PHASE, Kind.LOG, Kind.POSE, Kind.INTENT} <= set(accepted_kinds)
    assert not receiver.rejected and receiver.counters.messages_received == len(sent)
    assert peer.other_mission == 0 and peer.held == 0
    assert np.allclose(logodds, reference.threat_map.logodds, rtol=0, atol=1e-12)
    assert np.array_equal(peer.fusion.others(), reference.fusion.others())
    assert peer.intents == reference.intents
    for origin in (1, 2):
        assert peer.fusion.batches_of(origin) == reference.fusion.batches_of(origin) > 0
    assert time.monotonic() - started < 2 * DEADLINE
