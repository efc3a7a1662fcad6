"""The HMAC-SHA256 tag and the replay check of the wire format (version 2)."""

from __future__ import annotations

import hashlib
import hmac

import numpy as np
import pytest
from test_codec import (
    FUZZ_B,
    FUZZ_FP,
    HEADER,
    FusionCheck,
    fuzz_messages,
    intent,
    log,
    mutate,
    phase,
    pose,
)

from comms.wire.codec import FLAG_TAGGED, HEADER_SIZE, REASONS, TAG_SIZE, DecodeError, Decoder, decode, encode, tag
from comms.wire.message import Kind, Message, Phase
from swarm.fusion import ScanBatch

KEY = b"mission-42-secret-key-0123456789"
OTHER_KEY = b"not the mission's key, 32 bytes!"
B = 9


def _phase(seq: int = 5, origin: int = 3, sender: int | None = None, mission: int = 42) -> Message:
    return phase(
        seq=seq,
        origin=origin,
        sender=origin if sender is None else sender,
        mission=mission,
        detections=[(1, 4), (1, 4), (8, 0)],
    )


def test_tagged_round_trip_and_tag_layout() -> None:
    message = _phase()
    plain, tagged = encode(message), encode(message, KEY)
    assert len(tagged) == len(plain) + TAG_SIZE
    assert tagged[1] == FLAG_TAGGED == 0x01 and plain[1] == 0
    body = tagged[:-TAG_SIZE]
    assert body == plain[:1] + b"\x01" + plain[2:]  # the same bytes, flag set
    assert tagged[-TAG_SIZE:] == hmac.new(KEY, body, hashlib.sha256).digest()[:16] == tag(KEY, body)
    assert decode(tagged, b=B, key=KEY) == message
    assert decode(tagged, b=B, key=KEY, params=message.params) == message
    for other in (log(ScanBatch(1, (0, 0), 1, np.zeros((0, 2), np.int64))), pose(value=Phase.SCAN), intent()):
        assert decode(encode(other, KEY), b=B, key=KEY) == other


@pytest.mark.parametrize(
    ("data", "key", "reason"),
    [
        (encode(_phase(), OTHER_KEY), KEY, "bad_tag"),
        (encode(_phase()), KEY, "untagged"),
        (encode(_phase(), KEY), None, "bad_flags"),  # a receiver without a key cannot check a tag
        (encode(_phase(), KEY)[:-1], KEY, "bad_tag"),  # the tag is the last 16 bytes, whatever the length
        (encode(_phase(), KEY) + b"\0", KEY, "bad_tag"),
        (encode(_phase(), KEY)[: HEADER_SIZE + TAG_SIZE - 1], KEY, "length_mismatch"),
        (encode(pose(), KEY)[:-TAG_SIZE] + encode(intent(), KEY)[-TAG_SIZE:], KEY, "bad_tag"),  # another's tag
        # the tag of the untagged bytes, with the flag set afterwards: the flags byte is covered
        (encode(_phase())[:1] + b"\x01" + encode(_phase())[2:] + tag(KEY, encode(_phase())), KEY, "bad_tag"),
        (encode(_phase(), b""), KEY, "bad_tag"),  # an empty key is a key, and not this one
    ],
    ids=[
        "other_key",
        "untagged",
        "no_key",
        "cut",
        "extended",
        "no_room_for_a_tag",
        "spliced_tag",
        "flag_after",
        "empty_key",
    ],
)
def test_rejections(data: bytes, key: bytes | None, reason: str) -> None:
    with pytest.raises(DecodeError) as error:
        decode(data, b=B, key=key)
    assert error.value.reason == reason
    decoder = Decoder(B, key=key)
    assert decoder.decode(data) is None and decoder.rejected == {reason: 1}


def test_the_tag_is_checked_before_the_payload_and_the_fingerprint() -> None:
    # a forger learns nothing from the reasons: every payload, fingerprint and time error under a bad tag is bad_tag
    for message in (phase(position=(B - 1, 0)), phase(params=1), phase(time=1e300)):
        data = bytearray(encode(message, OTHER_KEY))
        assert Decoder(B, params=0, key=KEY).decode(bytes(data)) is None
        with pytest.raises(DecodeError, match="bad_tag"):
            decode(bytes(data), b=1, params=0, key=KEY)


def test_any_changed_bit_breaks_the_tag() -> None:
    data = encode(_phase(), KEY)
    decoder = Decoder(B, key=KEY)
    for bit in range(8 * len(data)):
        forged = bytearray(data)
        forged[bit // 8] ^= 1 << (bit % 8)
        assert decoder.decode(bytes(forged)) is None
    assert decoder.accepted == 0 and decoder.total_rejected == 8 * len(data)
    # the head byte's flips are bad versions or kinds (or PHASE made POSE: a bad tag), the flags byte's bad
    # flags or untagged, all others bad tags
    assert decoder.rejected["bad_tag"] == 8 * (len(data) - 2) + 1
    assert decoder.rejected["bad_version"] == 4 and decoder.rejected["bad_kind"] == 3
    assert decoder.rejected["untagged"] == 1 and decoder.rejected["bad_flags"] == 7
    assert set(decoder.rejected) == {"bad_version", "bad_kind", "bad_flags", "untagged", "bad_tag"}


@pytest.mark.slow  # a fuzz
def test_fuzz_mutated_tagged_bytes_are_never_accepted() -> None:
    rng = np.random.default_rng(2)
    original = encode(_phase(), KEY)
    decoder = Decoder(B, key=KEY)
    accepted_other = 0
    for _ in range(20_000):
        data = bytearray(original)
        for _ in range(rng.integers(1, 4)):
            data[rng.integers(len(data))] = rng.integers(256)
        result = decoder.decode(bytes(data))
        accepted_other += result is not None and bytes(data) != original
    assert accepted_other == 0
    assert decoder.rejected["unexpected"] == 0 and decoder.rejected["bad_tag"] > 15_000


def test_replays_are_rejected_per_mission_origin_and_channel() -> None:
    decoder = Decoder(B, key=KEY, reject_replays=True)
    accept = lambda message: decoder.decode(encode(message, KEY)) is not None  # noqa: E731
    first = encode(_phase(seq=5), KEY)
    assert decoder.decode(first) is not None
    assert decoder.decode(first) is None  # the same bytes again
    assert not accept(_phase(seq=4))  # an older one
    assert not accept(_phase(seq=5, sender=7))  # a relayed copy of a known one: the origin's number counts
    assert decoder.rejected == {"replay": 3}
    assert accept(_phase(seq=6))
    assert accept(_phase(seq=1, origin=4))  # another origin counts apart
    assert accept(_phase(seq=1, mission=43))  # another mission counts apart
    # PHASE, LOG, POSE and INTENT count apart: a LOG of seq 6 after the PHASE of seq 6
    assert accept(log(ScanBatch(6, (0, 0), 1, np.zeros((0, 2), np.int64))))
    assert not accept(log(ScanBatch(6, (0, 0), 1, np.zeros((0, 2), np.int64))))
    assert accept(pose(seq=1, origin=3)) and not accept(pose(seq=1, origin=3, value=Phase.FLY))
    assert accept(intent(seq=1, origin=3)) and accept(intent(seq=2, origin=3)) and not accept(intent(seq=1, origin=3))
    assert accept(pose(seq=2**63 - 1, origin=3)) and not accept(pose(seq=2**63 - 1, origin=3))
    assert decoder.rejected == {"replay": 7}
    assert decoder.accepted == 9


def test_a_rejected_message_does_not_advance_the_replay_check() -> None:
    decoder = Decoder(B, key=KEY, reject_replays=True)
    assert decoder.decode(encode(_phase(seq=100), OTHER_KEY)) is None  # forged, far ahead
    assert decoder.decode(encode(_phase(seq=100), KEY)[:-1]) is None
    assert decoder.decode(encode(_phase(seq=7), KEY)) is not None  # not held back by the forgery
    assert decoder.rejected == {"bad_tag": 2}


def test_without_replay_check_duplicates_and_old_ones_pass() -> None:
    decoder = Decoder(B, key=KEY)
    data = encode(_phase(seq=5), KEY)
    assert decoder.decode(data) is not None and decoder.decode(data) is not None
    assert decoder.decode(encode(_phase(seq=4), KEY)) is not None
    assert decoder.accepted == 3 and not decoder.rejected


def test_the_tag_header_is_the_plain_header() -> None:
    message = _phase(seq=9)
    head, flags, mission, params, sender, origin, seq, time = HEADER.unpack_from(encode(message, KEY))
    assert (head, flags, mission, params, sender, origin, seq, time) == (0x21, 1, 42, message.params, 3, 3, 9, 12.5)
    assert Kind(head & 0x0F) is Kind.PHASE


@pytest.mark.slow
def test_fuzz_100k_tagged_mutations_are_never_accepted_and_leave_the_map_to_the_valid_ones() -> None:
    # valid messages interleaved with copies under another key, untagged copies and mutations of all of
    # them (bit flips, truncations, extensions, overwrites, swaps, splices, header and payload edits)
    rng = np.random.default_rng(1_000_033)
    messages = fuzz_messages()
    valid = [encode(m, KEY) for m in messages]
    valid_set = set(valid)
    forged = [encode(m, OTHER_KEY) for m in messages]
    pool = valid + forged + [encode(m) for m in messages]
    decoder = Decoder(FUZZ_B, params=FUZZ_FP, key=KEY)
    replays = Decoder(FUZZ_B, params=FUZZ_FP, key=KEY, reject_replays=True)
    check, reference = FusionCheck(), FusionCheck()
    for message in messages:
        reference.apply(message)
    n, sent_valid = 100_000, 0
    newest: dict[tuple[int, int, str], int] = {}
    fresh = 0  # accepted messages newer than the last of their origin and channel: what reject_replays keeps
    for i in range(n):
        if i % 10 == 0:
            data = valid[(i // 10) % len(valid)]
            sent_valid += 1
        elif i % 10 == 1:
            data = forged[rng.integers(len(forged))]
        else:
            data = mutate(rng, pool[rng.integers(len(pool))], pool)
        before = check.logodds.tobytes()
        message = decoder.decode(data)
        replays.decode(data)
        if message is None:
            assert check.logodds.tobytes() == before
            continue
        assert data in valid_set  # accepted: byte for byte one of the valid messages
        check.apply(message)
        channel = (message.mission, message.origin, message.kind.name)
        if message.seq > newest.get(channel, -1):
            newest[channel] = message.seq
            fresh += 1
    assert decoder.accepted + decoder.total_rejected == n
    assert decoder.rejected["unexpected"] == replays.rejected["unexpected"] == 0
    assert set(decoder.rejected) <= set(REASONS)
    assert decoder.rejected["bad_tag"] >= n // 10 and decoder.rejected["untagged"] > 0
    assert decoder.accepted >= sent_valid
    assert np.allclose(check.logodds, reference.logodds, rtol=0, atol=1e-12)
    assert check.held == reference.held
    # with reject_replays, an accepted copy passes only if it is newer than every earlier one of its origin
    # and channel (a mutation that restores a valid message can bring a newer one early): each valid message
    # passes at most once, the newest of each channel once, and every other accepted copy is a replay
    assert replays.accepted == fresh <= len(valid)
    assert replays.rejected["replay"] == decoder.accepted - fresh
    last: dict[tuple[int, int, str], int] = {}
    for message in messages:
        channel = (message.mission, message.origin, message.kind.name)
        last[channel] = max(last.get(channel, -1), message.seq)
    assert newest == last
