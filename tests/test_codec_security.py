"""The HMAC-SHA256 tag and the replay check of the wire format."""

from __future__ import annotations

import numpy as np
import pytest
from test_codec import FUZZ_SHAPE, apply, fusion_receiver, fuzz_messages, mutate

from comms.codec import TAG_SIZE, DecodeError, Decoder, decode, encode
from comms.message import Message

KEY = b"mission-42-secret-key-0123456789"
SHAPE = (12, 10)


def _evidence(seq: int = 5, origin: int = 3, sender: int | None = None) -> Message:
    return Message.evidence(
        mission=42,
        origin=origin,
        sender=sender,
        seq=seq,
        time=7.5,
        shape=SHAPE,
        cells=[1, 4, 9],
        values=[0.5, -2.0, 3.25],
    )


def test_tagged_round_trip_and_tag_layout():
    message = _evidence()
    plain, tagged = encode(message), encode(message, KEY)
    assert len(tagged) == len(plain) + TAG_SIZE
    assert tagged[6:8] == b"\x01\x00"  # flags: TAGGED
    assert decode(tagged, key=KEY) == message


@pytest.mark.parametrize(
    ("data", "key", "reason"),
    [
        (encode(_evidence(), b"another key of the same length!!"), KEY, "bad_tag"),
        (encode(_evidence()), KEY, "untagged"),
        (encode(_evidence(), KEY), None, "bad_flags"),  # a receiver without a key cannot check a tag
        (encode(_evidence(), KEY)[:-1], KEY, "length_mismatch"),
    ],
)
def test_rejections(data, key, reason):
    with pytest.raises(DecodeError) as error:
        decode(data, key=key)
    assert error.value.reason == reason
    decoder = Decoder(SHAPE, key=key)
    assert decoder.decode(data) is None and decoder.rejected == {reason: 1}


def test_any_changed_byte_breaks_the_tag():
    data = bytearray(encode(_evidence(), KEY))
    decoder = Decoder(SHAPE, key=KEY)
    for i in range(len(data)):
        forged = bytearray(data)
        forged[i] ^= 0x01
        assert decoder.decode(bytes(forged)) is None
    assert decoder.accepted == 0 and decoder.total_rejected == len(data)
    assert decoder.rejected["bad_tag"] > len(data) // 2


def test_fuzz_mutated_tagged_messages_are_never_accepted():
    rng = np.random.default_rng(2)
    original = encode(_evidence(), KEY)
    decoder = Decoder(SHAPE, key=KEY)
    accepted_other = 0
    for _ in range(20_000):
        data = bytearray(original)
        for _ in range(rng.integers(1, 4)):
            data[rng.integers(len(data))] = rng.integers(256)
        result = decoder.decode(bytes(data))
        accepted_other += result is not None and bytes(data) != original
    assert accepted_other == 0
    assert decoder.rejected["unexpected"] == 0


def test_replays_are_rejected_per_origin_and_channel():
    decoder = Decoder(SHAPE, key=KEY, reject_replays=True)
    first = encode(_evidence(seq=5), KEY)
    assert decoder.decode(first) is not None
    assert decoder.decode(first) is None  # the same bytes again
    assert decoder.decode(encode(_evidence(seq=4), KEY)) is None  # an older one
    assert decoder.decode(encode(_evidence(seq=5, sender=7), KEY)) is None  # relayed copy of a known one
    assert decoder.rejected == {"replay": 3}
    assert decoder.decode(encode(_evidence(seq=6), KEY)) is not None
    assert decoder.decode(encode(_evidence(seq=1, origin=4), KEY)) is not None  # another origin counts apart
    pose = Message.pose(mission=42, origin=3, seq=1, time=8.0, shape=SHAPE, cell=(1, 1), phase=1)
    assert decoder.decode(encode(pose, KEY)) is not None  # poses count apart from evidence


def test_without_replay_check_duplicates_pass():
    decoder = Decoder(SHAPE, key=KEY)
    data = encode(_evidence(), KEY)
    assert decoder.decode(data) is not None and decoder.decode(data) is not None


def test_fuzz_100k_tagged_mutations_are_never_accepted_and_leave_the_map_to_the_valid_ones():
    # valid messages interleaved with copies under the wrong key, untagged copies and mutations of all
    # of them (bit flips, substitutions, truncations, extensions, splices, header-field edits)
    rng = np.random.default_rng(1_000_033)
    messages = fuzz_messages()
    valid = [encode(m, KEY) for m in messages]
    forged = [encode(m, b"not the mission's key, 32 bytes!") for m in messages]
    pool = valid + forged + [encode(m) for m in messages]
    decoder = Decoder(FUZZ_SHAPE, key=KEY)
    replays = Decoder(FUZZ_SHAPE, key=KEY, reject_replays=True)
    fusion, reference = fusion_receiver(), fusion_receiver()
    for message in messages:
        apply(reference, message)
    logodds = fusion.threat_map.logodds
    n, sent_valid = 100_000, 0
    for i in range(n):
        if i % 10 == 0:
            data = valid[(i // 10) % len(valid)]
            sent_valid += 1
        elif i % 10 == 1:
            data = forged[rng.integers(len(forged))]
        else:
            data = mutate(rng, pool[rng.integers(len(pool))], pool)
        before = logodds.tobytes()
        message = decoder.decode(data)
        replays.decode(data)
        if message is None:
            assert logodds.tobytes() == before
            continue
        assert data in valid  # accepted: byte for byte one of the valid messages
        apply(fusion, message)
    assert decoder.accepted + decoder.total_rejected == n
    assert decoder.rejected["unexpected"] == replays.rejected["unexpected"] == 0
    assert decoder.rejected["bad_tag"] >= n // 10 and decoder.rejected["untagged"] > 0
    assert decoder.accepted >= sent_valid
    assert np.allclose(logodds, reference.threat_map.logodds, rtol=0, atol=1e-12)
    # each valid message passes the replay check once, every later copy of it is a replay
    assert replays.accepted == len(valid)
    assert replays.rejected["replay"] == decoder.accepted - len(valid)
