"""Mutated messages over a real Zenoh link: the receiving loop survives them and fuses only the valid ones.

Two peer sessions on ``tcp/127.0.0.1`` with multicast scouting off (the mesh of
``tests/test_zenoh_bus.py``): drone 1 puts valid tagged evidence interleaved with more than 10^3
mutations of it (``test_codec.mutate``: bit flips, substitutions, truncations, extensions, splices,
header-field edits, copies under another key) on its evidence key; drone 0 drains them through a
:class:`~comms.zenoh_bus.ZenohBus`, a keyed :class:`~comms.codec.Decoder` and a
:class:`~swarm.fusion.Fusion`, as an agent does.
"""

from __future__ import annotations

import contextlib
import time
import zlib
from collections.abc import Iterator

import numpy as np
import pytest
from test_codec import FUZZ_SHAPE, fusion_receiver, fuzz_messages, mutate
from test_zenoh_bus import DEADLINE, Mesh, wait_until

from comms.codec import REASONS, Decoder, encode
from comms.evidence import message_to_update
from comms.message import Kind
from comms.zenoh_bus import MAX_MISSION

KEY = b"zenoh-fuzz-mission-key-012345678"
MUTATED = 3000
"""Mutated messages put on the wire (the issue asks for at least 10^3)."""
VALID_EVERY = 4
"""One valid message after every this many mutated ones."""


@pytest.fixture
def mesh(request: pytest.FixtureRequest) -> Iterator[Mesh]:
    with contextlib.ExitStack() as stack:
        yield Mesh(stack, zlib.crc32(request.node.nodeid.encode()) % MAX_MISSION)


def test_mutated_messages_over_zenoh_are_rejected_and_counted_and_the_map_is_the_valid_ones(mesh: Mesh) -> None:
    started = time.monotonic()
    messages = fuzz_messages()
    valid = [encode(m, KEY) for m in messages]
    pool = valid + [encode(m, b"another key, also of 32 bytes!!!") for m in messages] + [encode(m) for m in messages]
    rng = np.random.default_rng(4242)
    sent: list[bytes] = []
    for i in range(MUTATED):
        if i % VALID_EVERY == 0:
            sent.append(valid[(i // VALID_EVERY) % len(valid)])
        sent.append(mutate(rng, pool[rng.integers(len(pool))], pool))
    assert sum(data not in valid for data in sent) >= 1000

    reference = fusion_receiver()
    for message in messages:
        if message.kind in (Kind.EVIDENCE, Kind.KEYFRAME):
            reference.receive(message_to_update(message))

    receiver = mesh.open(0, channels=("evidence",), queue=2 * len(sent))
    sender = mesh.open(1)
    assert wait_until(lambda: receiver.peers() == {1} and sender.peers() == {0})
    for data in sent:
        sender.publish("evidence", data)  # evidence blocks rather than drops: every message arrives

    decoder = Decoder(FUZZ_SHAPE, key=KEY)
    fusion = fusion_receiver()
    logodds = fusion.threat_map.logodds
    received: list[bytes] = []
    deadline = time.monotonic() + DEADLINE
    # the receiving loop of an agent: nothing in it may raise, whatever arrives
    while len(received) < len(sent) and time.monotonic() < deadline:
        for channel, origin_id, data in receiver.drain():
            assert (channel, origin_id) == ("evidence", 1)
            received.append(data)
            before = logodds.tobytes()
            message = decoder.decode(data)
            if message is None:
                assert logodds.tobytes() == before
                continue
            assert data in valid
            if message.kind in (Kind.EVIDENCE, Kind.KEYFRAME):
                fusion.receive(message_to_update(message))
        time.sleep(0.002)

    assert received == sent  # one session's puts arrive complete and in order, the empty ones too
    n_valid = sum(data in valid for data in sent)
    assert decoder.accepted == n_valid
    assert decoder.total_rejected == len(sent) - n_valid >= 1000
    assert set(decoder.rejected) <= set(REASONS) and decoder.rejected["unexpected"] == 0
    assert {"bad_tag", "untagged", "length_mismatch", "too_short", "bad_magic"} <= set(decoder.rejected)
    assert not receiver.rejected and receiver.counters.messages_received == len(sent)
    assert np.allclose(logodds, reference.threat_map.logodds, rtol=0, atol=1e-12)
    assert np.array_equal(fusion.others(), reference.others())
    assert time.monotonic() - started < 2 * DEADLINE
