"""Fuzz of every input path that takes bytes or objects from outside: no input may raise what the receiver
does not catch, and no accepted input may leave a map that is not finite.

    python benchmarks/bench_fuzz.py                          # 10^6 inputs, human-readable
    python benchmarks/bench_fuzz.py --inputs 20000 --seed 3  # smaller, another seed
    python benchmarks/bench_fuzz.py --json                   # one JSON line

The inputs are split over six paths (:data:`SHARES`), each a mutation of valid inputs made by the code
that makes them in a mission, plus hand-made nasty cases:

| path                 | inputs                                     | through                                          |
|----------------------|--------------------------------------------|--------------------------------------------------|
| ``codec``            | PHASE, LOG, POSE, INTENT of two            | :class:`comms.wire.codec.Decoder` (no key),      |
|                      | :class:`~comms.wire.peer.DronePeer` (and a | then :class:`~swarm.fusion.Fusion` (``receive``, |
|                      | relay's LOG), mutated: bit flips,          | ``relay``) for the accepted evidence             |
|                      | truncation, extension, overwrites, cell    |                                                  |
|                      | swaps, splices, random bytes, header and   |                                                  |
|                      | payload field edits                        |                                                  |
| ``codec_tagged``     | the same messages tagged under the         | :class:`~comms.wire.codec.Decoder` with the key, |
|                      | mission's key, mutated whole (the tag      | then Fusion                                      |
|                      | breaks) or mutated and tagged again (an    |                                                  |
|                      | insider's bytes)                           |                                                  |
| ``control``          | start, scan, sync queries, declarations,   | :func:`comms.wire.protocol.unseal` and           |
|                      | reports, run queries as the agents seal    | :func:`~comms.wire.protocol.unseal_from` (a dict |
|                      | them, mutated as objects (then sealed      | or None, never an exception), then the           |
|                      | under the right key: an insider's) or as   | :class:`comms.processes.world.WorldService`      |
|                      | bytes; nasty bodies (deep nesting,         | methods the world's loop calls on them           |
|                      | ``1e400``, ``NaN``, huge integers and      | (``request``, ``start``, ``check_step``,         |
|                      | strings, non-UTF-8, UTF-16)                | ``step``, ``declare``, ``report``,               |
|                      |                                            | ``run_reply``) and now and then ``outcome``      |
|                      |                                            | and its ``seal``                                 |
| ``recording_events`` | a mission's recording events, mutated      | :meth:`comms.wire.recording.MissionView.apply`   |
|                      | field by field, in their batches, cells,   |                                                  |
|                      | types; not objects at all                  |                                                  |
| ``recording_files``  | a small recording file, cut, lines         | :func:`comms.wire.recording.parse_recording`     |
|                      | dropped, swapped, doubled, replaced by     | (what ``load_recording`` reads)                  |
|                      | mutated events or garbage, bytes flipped   |                                                  |

What counts as a failure, per path:

- ``codec*``: an exception out of ``Decoder.decode``; an ``unexpected`` rejection (an exception inside
  ``decode`` the decoder swallowed); accepted bytes that do not re-encode to themselves; Fusion raising on
  an accepted message; a map with a value that is not finite.
- ``control``: ``unseal``/``unseal_from`` raising or returning anything but a dict or None; a
  ``WorldService`` method raising anything but the ValueError, KeyError or TypeError the world's loop
  catches (``start``, ``step``, ``run_reply``, ``outcome`` and ``seal`` are not guarded there: any
  exception); a sealed status the world publishes is not a failure when it cannot be unsealed, but is
  counted (``status_unreadable``).
- ``recording_events``: ``apply`` raising anything but ValueError, KeyError or TypeError, or changing the
  view when it raises; a map that is not finite.
- ``recording_files``: ``parse_recording`` raising anything but :class:`~comms.wire.recording.RecordingError`;
  a recording whose events do not apply, or whose stop is not after them.

Each path prints its inputs, how many were rejected and accepted, its failures (must be 0, the exit
status is 1 otherwise, and the first failing inputs are printed) and inputs/s.
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import time
import traceback
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comms.processes.world import WorldService
from comms.wire.codec import FLAG_TAGGED, HEADER_SIZE, REASONS, TAG_SIZE, Decoder, encode, tag
from comms.wire.message import Kind, Message, Phase
from comms.wire.peer import DronePeer
from comms.wire.protocol import run_key, seal, unseal, unseal_from
from comms.wire.recording import MissionView, Recording, RecordingError, format_outcome, format_view, parse_recording
from swarm.fusion import Fusion
from swarm.params import SearchParams
from swarm.threatmap import ThreatMap

PARAMS = SearchParams(b=12, a=2.0, update_window=1.5)
"""A small grid whose update window (3 cells) is smaller than the grid: some detections fall beyond it."""
B = PARAMS.b
FP = PARAMS.fingerprint()
MISSION = 42
KEY = bytes(range(32))
"""The mission's key."""
RECEIVER = 0
"""The fuzzed receiver's drone id."""
DRONES = 3
"""Drones of the fuzzed world's mission."""
SHARES: dict[str, float] = {
    "codec": 0.30,
    "codec_tagged": 0.20,
    "control": 0.28,
    "recording_events": 0.19,
    "recording_files": 0.03,
}
"""The share of the inputs each path gets."""
SHOWN_FAILURES = 5
"""Failing inputs kept per path (for the report)."""
GUARDED = (ValueError, KeyError, TypeError)
"""What the world's loop and the recording's readers catch."""
CURRENT: list[object] = [None]
"""The input being fed (for the warnings it emits)."""


@dataclass
class PathResult:
    """The outcome of one path."""

    name: str
    inputs: int = 0
    accepted: int = 0
    rejected: int = 0
    failures: int = 0
    seconds: float = 0.0
    failing: list[str] = field(default_factory=list)
    """The first failing inputs, each with what went wrong."""
    counts: Counter[str] = field(default_factory=Counter)
    """Path-specific tallies (rejection reasons, findings, warnings)."""
    warned: list[str] = field(default_factory=list)
    """Each warning emitted, with the first input behind it."""

    def fail(self, what: str, data: object, error: BaseException | None = None) -> None:
        self.failures += 1
        if len(self.failing) < SHOWN_FAILURES:
            shown = repr(data)
            shown = shown if len(shown) <= 600 else shown[:600] + "..."
            detail = "" if error is None else f": {''.join(traceback.format_exception_only(error)).strip()}"
            self.failing.append(f"{what}{detail}; input {shown}")

    @property
    def rate(self) -> float:
        return self.inputs / self.seconds if self.seconds > 0 else 0.0

    def as_json(self) -> dict[str, Any]:
        return {
            "inputs": self.inputs,
            "accepted": self.accepted,
            "rejected": self.rejected,
            "failures": self.failures,
            "seconds": round(self.seconds, 3),
            "inputs_per_s": round(self.rate, 1),
            "failing": self.failing,
            "warned": self.warned,
            "counts": dict(sorted(self.counts.items())),
        }


# ------------------------------------------------------------------------------------------------- codec


def valid_messages(key: bytes | None) -> list[bytes]:
    """What drones 1 and 2 (:class:`DronePeer`, a LOG every 3rd evidence message) and a relaying drone 5
    put on the wire in a short mission, tagged under ``key`` if given: PHASEs of 0 to many detections
    (duplicates among them), LOGs of several batches, poses and intents."""
    rng = np.random.default_rng(7)
    peers = {
        origin: DronePeer(PARAMS, origin, mission=MISSION, key=key, keyframe_every=3, first_seq=first)
        for origin, first in ((1, 1), (2, 1000))
    }
    out: list[bytes] = []
    now = 0.0
    for step in range(7):
        for peer in peers.values():
            position = (int(rng.integers(B)), int(rng.integers(B)))
            out.append(peer.intent(now, position).data)
            for _ in range(int(rng.integers(1, 4))):
                k = int(rng.integers(0, 4)) if step else 0
                detections = rng.integers(0, B, size=(k, 2))
                if k and rng.random() < 0.5:
                    detections = np.concatenate([detections, detections[:1]])
                now += 1.0
                out += [sent.data for sent in peer.scanned(now, position, int(rng.integers(1, 20)), detections)]
            out += [sent.data for sent in peer.leaving(now)]
            out.append(peer.pose(now, position, Phase(step % 3)).data)
    copy = peers[1].copy_of(2, now)  # drone 1's copy of drone 2's batches (none: drone 1 heard nothing)
    if copy is not None:
        out.append(copy)
    update = peers[2].fusion.keyframe(now)
    assert update is not None
    out.append(encode(Message.evidence(update, mission=MISSION, params=FP, b=B, sender=5), key))
    kinds = Counter(data[0] & 0x0F for data in out)
    assert kinds[Kind.LOG] >= 4 and kinds[Kind.PHASE] >= 8 and kinds[Kind.POSE] and kinds[Kind.INTENT]
    return out


def _fields(data: bytes) -> list[tuple[int, str]]:
    """(offset, struct format) of every field of a valid message, header and payload."""
    out = [(0, "<B"), (1, "<B"), (2, "<I"), (6, "<I"), (10, "<H"), (12, "<H"), (14, "<Q"), (22, "<d")]
    kind = data[0] & 0x0F
    end = len(data) - (TAG_SIZE if data[1] & FLAG_TAGGED else 0)
    if kind == Kind.PHASE:
        out += [(30, "<H"), (32, "<H"), (34, "<H")]
        out += [(offset, "<H") for offset in range(36, end, 2)]
    elif kind == Kind.LOG:
        out.append((30, "<H"))
        offset = 32
        while offset < end:
            (k,) = struct.unpack_from("<H", data, offset + 14)
            out += [(offset, "<Q"), (offset + 8, "<H"), (offset + 10, "<H"), (offset + 12, "<H"), (offset + 14, "<H")]
            out += [(offset + 16 + 2 * i, "<H") for i in range(2 * k)]
            offset += 16 + 4 * k
    elif kind == Kind.POSE:
        out += [(30, "<H"), (32, "<H"), (34, "<B")]
    else:
        out += [(30, "<H"), (32, "<H"), (34, "<H")]
    return out


_EDGES: dict[str, list[Any]] = {
    "<B": [0, 1, 2, 3, 4, 0x20, 0x21, 0x22, 0x23, 0x24, 0x25, 0x12, 0x31, 255],
    "<H": [0, 1, 2, B - 1, B, B + 1, 0x7FFF, 0x8000, 0xFFFF],
    "<I": [0, 1, FP, MISSION, 2**31, 2**32 - 1],
    "<Q": [0, 1, 2**63 - 1, 2**63, 2**64 - 1],
    "<d": [0.0, -0.0, 5e-324, 1e308, -1e308, math.nan, math.inf, -math.inf],
}


def _flip(rng: np.random.Generator, data: bytes, lo: int, hi: int, count: int) -> bytes:
    if hi <= lo:
        return data
    buffer = bytearray(data)
    for position in rng.integers(lo * 8, hi * 8, size=count):
        buffer[position // 8] ^= 1 << (position % 8)
    return bytes(buffer)


class CodecMutator:
    """Mutations of valid messages (those of ``tests/test_codec.py``'s fuzz helpers)."""

    def __init__(self, pool: list[bytes]) -> None:
        self.pool = pool
        self._fields = {data: _fields(data) for data in pool}

    def __call__(self, rng: np.random.Generator, data: bytes) -> bytes:
        """One of: 1-3 bit flips anywhere or in the header; truncation; extension by random bytes or whole
        cells; a run of bytes overwritten; two aligned words swapped; a splice onto another message's tail;
        random bytes; 1-2 fields (header or payload) set to an edge of their range or a neighbour."""
        choice = int(rng.integers(16))
        size = len(data)
        if choice == 0:
            return _flip(rng, data, 0, size, int(rng.integers(1, 4)))
        if choice == 1:
            return _flip(rng, data, 0, HEADER_SIZE, 1)
        if choice == 2:
            return data[: rng.integers(0, size)]
        if choice == 3:
            return data + rng.bytes(int(rng.integers(1, 24)))
        if choice == 4:
            extra = (
                data[-4 * int(rng.integers(1, 3)) :] if rng.integers(2) else struct.pack("<2H", *rng.integers(0, 13, 2))
            )
            return data + extra
        if choice == 5:
            start = int(rng.integers(0, size))
            return data[:start] + rng.bytes(int(rng.integers(1, 12))) + data[start + int(rng.integers(1, 12)) :]
        if choice == 6 and size >= HEADER_SIZE + 14:
            i, j = sorted(HEADER_SIZE + 2 + 4 * rng.integers(0, (size - HEADER_SIZE - 2) // 4, 2))
            buffer = bytearray(data)
            buffer[i : i + 4], buffer[j : j + 4] = data[j : j + 4], data[i : i + 4]
            return bytes(buffer)
        if choice == 7:
            other = self.pool[rng.integers(len(self.pool))]
            return data[: rng.integers(0, size + 1)] + other[rng.integers(0, len(other) + 1) :]
        if choice == 8:
            return rng.bytes(int(rng.integers(0, 80)))
        fields = self._fields.get(data) or _fields(data)
        buffer = bytearray(data)
        for _ in range(int(rng.integers(1, 3))):
            index = int(rng.integers(8)) if rng.integers(2) or len(fields) == 8 else int(rng.integers(8, len(fields)))
            offset, form = fields[index]
            (current,) = struct.unpack_from(form, buffer, offset)
            if form == "<d" or rng.integers(2):
                value = _EDGES[form][rng.integers(len(_EDGES[form]))]
            else:
                value = (current + (1 if rng.integers(2) else -1)) % (1 << (8 * struct.calcsize(form)))
            struct.pack_into(form, buffer, offset, value)
        return bytes(buffer)


def fuzz_codec(n: int, rng: np.random.Generator, tagged: bool) -> PathResult:
    """``n`` mutated messages through a receiver's decoder (with the key if ``tagged``) and its fusion."""
    result = PathResult("codec_tagged" if tagged else "codec")
    key = KEY if tagged else None
    valid = valid_messages(key)
    bodies = [data[:-TAG_SIZE] for data in valid] if tagged else valid
    mutate_whole, mutate_body = CodecMutator(valid), CodecMutator(bodies)
    longest = max(map(len, valid))
    decoder = Decoder(B, params=FP, key=key, max_bytes=longest + 16)  # some extensions are too long
    fusion = Fusion(RECEIVER, ThreatMap(PARAMS))
    began = time.perf_counter()
    for i in range(n):
        original = i % len(valid)
        if tagged and rng.integers(2):
            # an insider: any bytes, validly tagged (the decoder's checks past the tag are reached)
            body = mutate_body(rng, bodies[original])
            data = body + tag(KEY, body)
        else:
            data = mutate_whole(rng, valid[original])
        CURRENT[0] = data
        unexpected = decoder.rejected["unexpected"]
        try:
            message = decoder.decode(data)
        except Exception as error:
            result.fail("Decoder.decode raised", data, error)
            continue
        if decoder.rejected["unexpected"] != unexpected:
            result.fail("Decoder.decode swallowed an exception (unexpected)", data)
            continue
        if message is None:
            result.rejected += 1
            continue
        result.accepted += 1
        if encode(message, key) != data:
            result.fail("accepted bytes do not re-encode to themselves", data)
        if message.kind not in (Kind.PHASE, Kind.LOG):
            continue
        try:
            update = message.update()
            fusion.receive(update)
            fusion.relay(update)
        except Exception as error:
            result.fail("Fusion raised on an accepted message", data, error)
            continue
        if not np.isfinite(fusion.threat_map.logodds).all():
            result.fail("the fused map is not finite", data)
    result.seconds = time.perf_counter() - began
    result.inputs = n
    result.counts.update({f"rejected_{reason}": count for reason, count in decoder.rejected.items()})
    result.counts["fusion_applied"] = fusion.applied
    assert set(decoder.rejected) <= set(REASONS)
    return result


# ----------------------------------------------------------------------------------------------- control

CHALLENGE = "0123456789abcdef0123456789abcdef"
TEAM = {"params": PARAMS.to_dict(), "policy": "infotaxis", "policy_kwargs": {}, "lockstep": False}


def _deep(depth: int, inner: Any = 1) -> Any:
    value = inner
    for _ in range(depth):
        value = [value]
    return value


NASTY_VALUES: list[Callable[[np.random.Generator], Any]] = [
    lambda rng: None,
    lambda rng: True,
    lambda rng: False,
    lambda rng: -1,
    lambda rng: 0,
    lambda rng: 1,
    lambda rng: int(rng.integers(0, B)),
    lambda rng: B,
    lambda rng: 2**16,
    lambda rng: 2**31,
    lambda rng: 2**63,
    lambda rng: 2**64 - 1,
    lambda rng: 10**19,
    lambda rng: -(10**19),
    lambda rng: 99999999999999999999,  # 20 digits: the longest integer the protocol parses
    lambda rng: 0.5,
    lambda rng: -0.0,
    lambda rng: 1e308,
    lambda rng: -1e308,
    lambda rng: 5e-324,
    lambda rng: float(rng.normal() * 100),
    lambda rng: "",
    lambda rng: "5",
    lambda rng: "nan",
    lambda rng: "1e400",
    lambda rng: "\ud800",  # a lone surrogate
    lambda rng: "x" * int(rng.integers(1, 5000)),
    lambda rng: CHALLENGE,
    lambda rng: CHALLENGE.upper(),
    lambda rng: [],
    lambda rng: {},
    lambda rng: [1, 2],
    lambda rng: [1, 2, 3],
    lambda rng: {"x": 1, "y": 2},
    lambda rng: {"params": {}},
    lambda rng: _deep(int(rng.integers(1, 20))),
    lambda rng: list(range(int(rng.integers(0, 2000)))),
]
"""Values a mutation puts in a field (JSON-representable: they are sealed)."""


def _nasty(rng: np.random.Generator) -> Any:
    return NASTY_VALUES[int(rng.integers(len(NASTY_VALUES)))](rng)


NASTY_BODIES: list[bytes] = [
    b"",
    b" ",
    b"null",
    b"[]",
    b'"a string"',
    b"1",
    b"{}",
    b"{",
    b"}",
    b'{"mission": 42',
    b'{"mission": 1e400, "drone": 0}',
    b'{"mission": 42, "drone": 0, "time": 1e400}',
    b'{"mission": 42, "drone": 0, "time": NaN}',
    b'{"mission": 42, "drone": 0, "time": Infinity}',
    b'{"mission": 42, "drone": 0, "time": -Infinity, "x": 1, "y": 1}',
    b'{"mission": 42, "drone": 0, "req": ' + b"9" * 5000 + b"}",
    b'{"mission": 42, "drone": 0, "req": ' + b"9" * 21 + b"}",
    b'{"mission": 42, "drone": 0, "req": -' + b"9" * 20 + b"}",
    b'{"mission": 42, "drone": 0, "req": 1' + b"0" * 19 + b"}",
    b'{"mission": 42, "drone": 0, "time": 1' + b"0" * 400 + b".5}",
    b'{"mission": 42, "drone": 0, "time": 0.' + b"0" * 5000 + b"1}",
    b'{"mission": 42, "mission": 43, "drone": 0}',  # a duplicate key: the last wins
    b'{"mission": 42, "drone": 0, "x": "\xff\xfe"}',  # not UTF-8
    b"\xef\xbb\xbf{}",  # a UTF-8 byte order mark
    b'{"mission": 42, "drone": 0, "s": "\\ud800\\udfff\\udc00"}',
    b'{"mission": 42, "drone": 0, "s": "\xc0\xaf"}',  # an overlong UTF-8 sequence
    b'{"mission": 42, "drone": 0, "s": "\x00"}',  # a raw control character
    b'{"mission": 42, "drone": 0, "s": "\\u0000"}',
    '{"mission": 42, "drone": 0, "req": 9, "time": 1.0, "x": 1, "y": 1, "n": 1}'.encode("utf-16"),
    '{"mission": 42, "drone": 0, "req": 9, "time": 1.0, "x": 1, "y": 1, "n": 1}'.encode("utf-16-le"),
    '{"mission": 42, "drone": 0, "req": 9, "time": 1.0, "x": 1, "y": 1, "n": 1}'.encode("utf-32"),
    b"[" * 16 + b"]" * 16,
    b"[" * 17 + b"]" * 17,
    b'{"mission": 42, "drone": 0, "a": ' + b"[" * 15 + b"]" * 15 + b"}",
    b'{"mission": 42, "drone": 0, "a": ' + b"[" * 16 + b"]" * 16 + b"}",
    b'{"mission": 42, "drone": 0, "a": "' + b"[" * 40 + b'"}',  # brackets in a string
    b"[" * 100_000,
    b"[" * 100_000 + b"]" * 100_000,
    b'{"a": ' * 50_000 + b"1" + b"}" * 50_000,
    b'{"mission": 42, "drone": 0, "s": "' + b"a" * 900_000 + b'"}',
    b'{"mission": 42, "drone": 0, "s": "' + b"a" * (1 << 20) + b'"}',  # past the limit
    b'{"mission": 42, "drone": 0, "a": [' + b"1," * 20_000 + b"1]}",
    b"\x00" * 64,
    bytes(range(256)),
]
"""Bodies (sealed under the key, or not) that no control object is, or only just is."""


def _valid_control(kind: str, drone: int, req: int, rng: np.random.Generator) -> dict[str, Any]:
    """A control object of ``kind`` as an agent (or a monitor, for ``run``) seals it."""
    signature = {"kind": kind, "mission": MISSION, "drone": drone}
    clock = float(rng.integers(0, 200)) + 0.25 * int(rng.integers(4))
    cell = {"x": int(rng.integers(B)), "y": int(rng.integers(B))}
    if kind == "start":
        return {"team": TEAM, "challenge": CHALLENGE, **signature, "req": req}
    if kind == "scan":
        return {**cell, "n": 1, "time": clock, "published": int(rng.integers(0, 50)), **signature, "req": req}
    if kind == "sync":
        return {"time": clock, "published": int(rng.integers(0, 50)), **signature, "req": req}
    if kind == "declare":
        return {**signature, **cell, "time": clock}
    if kind == "report":
        body: dict[str, Any] = {**signature, "time": clock, "done": bool(rng.integers(2)), "published": 3}
        if rng.integers(2):
            body["declared"] = {**cell, "time": clock}
        return {**body, "sent": 10, "received": 20, "accepted": 18, "rejected": 2, "overflowed": 0}
    return {"kind": "run", "mission": MISSION, "challenge": CHALLENGE}  # run


CONTROL_KINDS = ("start", "scan", "sync", "declare", "report", "run")
_FIELD_NAMES = (
    "mission",
    "drone",
    "req",
    "time",
    "x",
    "y",
    "n",
    "published",
    "done",
    "declared",
    "team",
    "challenge",
    "sent",
    "received",
    "accepted",
    "rejected",
    "overflowed",
    "extra",
)


def _mutate_object(rng: np.random.Generator, obj: dict[str, Any]) -> dict[str, Any]:
    """1-3 edits: a field set to a nasty value, removed or added; a nested field (team, declared) edited."""
    obj = dict(obj)
    for _ in range(int(rng.integers(1, 4))):
        choice = int(rng.integers(6))
        names = list(obj)
        if choice <= 2 and names:
            obj[names[int(rng.integers(len(names)))]] = _nasty(rng)
        elif choice == 3 and names:
            del obj[names[int(rng.integers(len(names)))]]
        elif choice == 4:
            obj[_FIELD_NAMES[int(rng.integers(len(_FIELD_NAMES)))]] = _nasty(rng)
        else:
            inner = dict(obj.get("team") if isinstance(obj.get("team"), dict) else TEAM)
            if rng.integers(2):
                params = dict(inner["params"]) if isinstance(inner.get("params"), dict) else {}
                name = list(PARAMS.to_dict())[int(rng.integers(len(PARAMS.to_dict())))]
                params[name] = _nasty(rng)
                inner["params"] = params
            else:
                inner[("policy", "policy_kwargs", "lockstep", "params")[int(rng.integers(4))]] = _nasty(rng)
            obj["team"] = inner
            if "declared" in obj or rng.integers(2):
                declared = {"x": 1, "y": 1, "time": 1.0}
                declared[("x", "y", "time")[int(rng.integers(3))]] = _nasty(rng)
                obj["declared"] = declared
    return obj


def _mutate_bytes(rng: np.random.Generator, data: bytes, pool: list[bytes]) -> bytes:
    choice = int(rng.integers(7))
    size = len(data)
    if choice == 0:
        return _flip(rng, data, 0, size, int(rng.integers(1, 4)))
    if choice == 1:
        return data[: rng.integers(0, size + 1)]
    if choice == 2:
        return data + rng.bytes(int(rng.integers(1, 40)))
    if choice == 3:
        start = int(rng.integers(0, size + 1))
        return data[:start] + rng.bytes(int(rng.integers(1, 8))) + data[start + int(rng.integers(0, 8)) :]
    if choice == 4:
        other = pool[int(rng.integers(len(pool)))]
        return data[: rng.integers(0, size + 1)] + other[rng.integers(0, len(other) + 1) :]
    if choice == 5:  # a JSON-significant character put somewhere
        start = int(rng.integers(0, size + 1))
        insert = [b"{", b"}", b"[", b"]", b'"', b",", b":", b"\\", b"-", b"e9", b"NaN", b"\xff"][int(rng.integers(12))]
        return data[:start] + insert + data[start:]
    return rng.bytes(int(rng.integers(0, 120)))


class WorldUnderFuzz:
    """A :class:`WorldService` fed as the world's loop (:func:`comms.processes.world.run_world`) feeds it."""

    def __init__(self, rng: np.random.Generator, secure: bool, lockstep: bool) -> None:
        self.key = KEY if secure else None
        self.service = WorldService(
            PARAMS,
            int(rng.integers(2**31)),
            DRONES,
            None,
            max_lead=5.0,
            late=(2,),
            team=TEAM,
            lockstep=lockstep,
            key=self.key,
        )
        # a run of its own, drawn from the fuzz's seed: the same inputs every time
        self.service.run = rng.bytes(16)
        self.service.run_key = None if self.key is None else run_key(self.key, self.service.run)

    def key_for(self, kind: str) -> bytes | None:
        return self.key if kind in ("start", "run") else self.service.run_key


def fuzz_control(n: int, rng: np.random.Generator) -> PathResult:
    """``n`` sealed control messages through ``unseal``/``unseal_from`` and the world's methods."""
    result = PathResult("control")
    worlds: list[WorldUnderFuzz] = []
    sealed_pool: list[bytes] = []
    began = time.perf_counter()
    for i in range(n):
        if i % 2000 == 0:
            # fresh worlds now and then: their declarations and state stay small (secure, insecure, lockstep)
            worlds = [WorldUnderFuzz(rng, secure, lockstep) for secure in (True, False) for lockstep in (False, True)]
        world = worlds[i % len(worlds)]
        service = world.service
        kind = CONTROL_KINDS[int(rng.integers(len(CONTROL_KINDS)))]
        drone = int(rng.integers(DRONES))
        key = world.key_for(kind)
        obj = _valid_control(kind, drone, i + 1, rng)
        choice = int(rng.integers(10))
        if choice <= 4:  # an insider's object: mutated, then sealed under the right key
            data = seal(_mutate_object(rng, obj), key)
        elif choice <= 7:  # bytes mutated after sealing (under a key, mostly a bad tag)
            data = _mutate_bytes(rng, seal(obj, key), sealed_pool or [seal(obj, None)])
        elif choice == 8:  # a nasty body, tagged under the right key
            body = NASTY_BODIES[int(rng.integers(len(NASTY_BODIES)))]
            data = body if key is None else seal_bytes(body, key)
        else:  # valid
            data = seal(obj, key)
        CURRENT[0] = data
        if len(sealed_pool) < 64 and len(data) < 4096:
            sealed_pool.append(data)
        accepted = _control_one(result, service, kind, drone, key, data)
        result.accepted += accepted
        result.rejected += not accepted
        if i % 200 == 199:
            _publish_status(result, service, data)
    result.seconds = time.perf_counter() - began
    result.inputs = n
    return result


def seal_bytes(body: bytes, key: bytes) -> bytes:
    """``body`` followed by its HMAC-SHA256 tag under ``key``, as :func:`comms.wire.protocol.seal` tags JSON."""
    import hashlib
    import hmac

    return body + hmac.new(key, body, hashlib.sha256).digest()


def _control_one(
    result: PathResult, service: WorldService, kind: str, drone: int, key: bytes | None, data: bytes
) -> bool:
    """Feed ``data`` as the world's loop does; whether the world took it (failures are recorded)."""
    where = f"{kind} of drone {drone}, key {'yes' if key else 'none'}"
    for name, call in (
        ("unseal", lambda: unseal(data, key)),
        ("unseal_from", lambda: unseal_from(data, key, MISSION, drone)),
    ):
        try:
            out = call()
        except Exception as error:
            result.fail(f"{name} raised ({where})", data, error)
            return False
        if out is not None and not isinstance(out, dict):
            result.fail(f"{name} returned a {type(out).__name__} ({where})", data)
            return False
    step = ""
    try:
        step = "request"
        if kind == "run":
            asked = unseal_from(data, None, MISSION, None, "run")
            answer = None if asked is None else service.run_reply(asked)
            if answer is not None:
                seal({**answer, "mission": MISSION}, key)
            return answer is not None
        if kind in ("start", "scan", "sync"):
            service.last_request[drone] = -1  # the fuzz's reqs do not grow: every query is news
            request = service.request(drone, kind, data, MISSION)
            if request is None:
                return False
            if kind == "start":
                step = "start"
                reply = {**service.start(drone, request), "mission": MISSION, "drone": drone, "req": request["req"]}
                seal(reply, key)
                return True
            step = "check_step"
            try:
                service.check_step(drone, kind, request)
            except GUARDED:
                result.counts[f"{kind}_refused"] += 1
                return False
            step = "step"
            reply = {**service.step(drone, kind, request), "mission": MISSION, "drone": drone, "req": request["req"]}
            seal(reply, service.run_key)
            return True
        obj = unseal_from(data, service.run_key, MISSION, drone, kind)
        if obj is None:
            return False
        step = kind
        service.heard(drone)
        try:
            (service.declare if kind == "declare" else service.report)(drone, obj)
        except GUARDED:
            result.counts[f"{kind}_refused"] += 1
            return False
        return True
    except Exception as error:
        result.fail(f"WorldService.{step} raised ({where})", data, error)
        return False


def _publish_status(result: PathResult, service: WorldService, last: bytes) -> None:
    """The world's outcome now, sealed as it publishes it; a monitor's unseal of it."""
    everyone = set(range(DRONES))
    try:
        status = service.outcome(everyone, everyone, True)
        assert status is not None
        sealed = seal({**status, "forced": True, "mission": MISSION}, service.run_key)
    except Exception as error:
        result.fail("WorldService.outcome or its seal raised (after the input)", last, error)
        return
    if unseal_from(sealed, service.run_key, MISSION, None) is None:
        # an insider's report values (nested 15 deep, or a megabyte) make the world's status too deep or too
        # long for the drones and monitors that read it
        result.counts["status_unreadable"] += 1
        if result.counts["status_unreadable"] == 1:
            result.counts["status_unreadable_bytes"] = len(sealed)
    else:
        result.counts["status_published"] += 1


# --------------------------------------------------------------------------------------------- recording


def mission_events(rng: np.random.Generator, drones: int = 3, steps: int = 6) -> list[dict[str, Any]]:
    """The events of a small mission as a monitor records them (``comms.wire.recording``'s table)."""
    events: list[dict[str, Any]] = [{"type": "world", "up": True}]
    events += [{"type": "alive", "drone": i, "up": True} for i in range(drones)]
    for step in range(steps):
        for i in range(drones):
            cell = [int(v) for v in rng.integers(0, B, 2)]
            now = 1.0 + step + i / 10
            events.append({"type": "intent", "drone": i, "seq": step + 1, "time": now, "cell": cell, "scans": 4})
            phase = ("scan", "fly", "move")[step % 3]
            events.append({"type": "pose", "drone": i, "seq": step + 1, "time": now, "cell": cell, "phase": phase})
            k = int(rng.integers(0, 5))
            cells = sorted(((int(x), int(y)) for x, y in rng.integers(0, B, (k, 2))), key=lambda c: c[0] * B + c[1])
            batch = [100 * i + step, *cell, int(rng.integers(1, 20)), [v for c in cells for v in c]]
            events.append(
                {"type": "evidence", "drone": i, "seq": 100 * i + step, "time": now + 0.5, "batches": [batch]}
            )
            counters = {"sent": step + 1, "received": 2 * step, "accepted": 2 * step, "rejected": 0}
            events.append({"type": "report", "drone": i, "time": now + 0.5, "done": False, "counters": counters})
    events.append({"type": "evidence", "drone": 1, "seq": 105, "time": 7.0, "batches": []})
    events.append({"type": "declare", "drone": 2, "time": 7.5, "cell": [4, 4]})
    status = {"found": True, "correct": True, "within_one": True, "declared_by": 2, "search_time": 7.5}
    events.append({"type": "status", "status": {**status, "declared_cell": [4, 4], "target": [4, 4]}})
    events.append({"type": "end", "reason": "status", "rejected": {}})
    return [{"t": round(0.01 * n, 3), **event} for n, event in enumerate(events, start=1)]


EVENT_VALUES: list[Callable[[np.random.Generator], Any]] = [
    *NASTY_VALUES,
    lambda rng: 10**400,  # past a float (a recording's JSON may hold one of up to 4300 digits)
    lambda rng: -(10**30),
    lambda rng: math.nan,
    lambda rng: math.inf,
    lambda rng: -math.inf,
    lambda rng: [int(rng.integers(-2, B + 2)), int(rng.integers(-2, B + 2))],
    lambda rng: [math.nan, 1],
    lambda rng: [1.5, 2],
    lambda rng: ["1", "2"],
    lambda rng: [2**70, 1],
    lambda rng: [[0, 5, 5, 2, [5, 6]]],
    lambda rng: [[0, 5, 5, 2, [5, 2**70]]],
    lambda rng: [[0, 5, 5, 2**70, []]],
    lambda rng: [[2**70, 5, 5, 2, []]],
    lambda rng: [[0, 5, 5, 2, [5, 6, 7]]],
    lambda rng: [[0, 5, 5, 2, "56"]],
    lambda rng: [[0, 5, 5, 2, {"5": 6}]],
    lambda rng: [[0, 5, 5]],
    lambda rng: ["abcde"],
    lambda rng: [{"a": 1, "b": 2, "c": 3, "d": 4, "e": 5}],
    lambda rng: {"sent": math.inf},
    lambda rng: {"sent": math.nan},
    lambda rng: {"sent": "12"},
    lambda rng: {"sent": [1]},
    lambda rng: {"target": "xyz", "declared_cell": [99, 99], "search_time": 10**400},
    lambda rng: _deep(int(rng.integers(20, 200))),
]
"""Values a mutation puts in an event's field (Python objects: ``apply`` takes what any parser gave)."""

_EVENT_FIELDS = (
    "t",
    "type",
    "drone",
    "up",
    "seq",
    "time",
    "cell",
    "phase",
    "scans",
    "batches",
    "done",
    "counters",
    "status",
    "reason",
    "rejected",
)
_TYPES = (
    "world",
    "alive",
    "pose",
    "intent",
    "evidence",
    "report",
    "declare",
    "status",
    "end",
    "teleport",
    "",
    None,
    3,
    ["pose"],
)


def _event_value(rng: np.random.Generator) -> Any:
    return EVENT_VALUES[int(rng.integers(len(EVENT_VALUES)))](rng)


def mutate_event(rng: np.random.Generator, event: dict[str, Any], pool: list[dict[str, Any]]) -> Any:
    """A mutation of ``event``: 1-3 fields set to nasty values, removed or added; its type changed;
    inside its batches, cell or counters; fields of another event; or no object at all."""
    choice = int(rng.integers(12))
    if choice == 0:
        return [None, [], "event", 5, 5.5, True, [event], (event,)][int(rng.integers(8))]
    out = dict(event)
    if choice == 1:
        out["type"] = _TYPES[int(rng.integers(len(_TYPES)))]
        return out
    if choice == 2:
        return {**out, **pool[int(rng.integers(len(pool)))], "type": out["type"]}
    if choice == 3 and isinstance(out.get("batches"), list) and out["batches"]:
        batches = [list(batch) for batch in out["batches"]]
        batch = batches[int(rng.integers(len(batches)))]
        where = int(rng.integers(len(batch) + 1))
        if where == len(batch):
            batch.append(_event_value(rng))
        elif where == 4 and batch[4] and rng.integers(2):
            flat = list(batch[4])
            flat[int(rng.integers(len(flat)))] = _event_value(rng)
            batch[4] = flat
        else:
            batch[where] = _event_value(rng)
        if rng.integers(4) == 0:
            batches.append(batches[0])  # a batch twice
        out["batches"] = batches
        return out
    if choice == 4 and isinstance(out.get("cell"), list):
        cell = list(out["cell"])
        cell[int(rng.integers(2))] = _event_value(rng)
        out["cell"] = cell
        return out
    for _ in range(int(rng.integers(1, 4))):
        names = list(out)
        what = int(rng.integers(4))
        if what <= 1:
            out[names[int(rng.integers(len(names)))]] = _event_value(rng)
        elif what == 2:
            del out[names[int(rng.integers(len(names)))]]
            if not out:
                break
        else:
            out[_EVENT_FIELDS[int(rng.integers(len(_EVENT_FIELDS)))]] = _event_value(rng)
    return out


def _snapshot(view: MissionView, event: Any) -> tuple[Any, ...]:
    """What an event that raises must leave as it was."""
    drone = event.get("drone") if isinstance(event, dict) else None
    state = view.drones.get(drone) if isinstance(drone, int) and not isinstance(drone, bool) else None
    mine = None
    if state is not None:
        mine = (
            state.cell,
            state.phase,
            state.clock,
            state.alive,
            state.messages,
            state.intent,
            state.declared,
            state.done,
            dict(state.counters),
            len(state.track),
        )
    held = tuple(view.fusion.batches_of(i) for i in range(DRONES))
    return (view.t, view.world_alive, id(view.status), len(view.drones), view.threat_map.logodds.tobytes(), held, mine)


def fuzz_recording_events(n: int, rng: np.random.Generator) -> PathResult:
    """``n`` events, most mutated, through :meth:`MissionView.apply` of a view the valid ones build."""
    result = PathResult("recording_events")
    events = mission_events(rng)
    view = MissionView(MISSION, PARAMS)
    valid_next = 0
    began = time.perf_counter()
    for i in range(n):
        if i % 1000 == 0:
            view, valid_next = MissionView(MISSION, PARAMS), 0  # the tracks stay short
        if rng.integers(4) == 0:  # a valid event: the mission goes on
            event: Any = events[valid_next % len(events)]
            valid_next += 1
        else:
            event = mutate_event(rng, events[int(rng.integers(len(events)))], events)
        CURRENT[0] = event
        before = _snapshot(view, event)
        try:
            view.apply(event)
        except GUARDED:
            result.rejected += 1
            if _snapshot(view, event) != before:
                result.fail("MissionView.apply raised but changed the view", event)
            continue
        except Exception as error:
            result.fail("MissionView.apply raised what a replay does not catch", event, error)
            continue
        result.accepted += 1
        if not np.isfinite(view.threat_map.logodds).all():
            result.fail("the fused map is not finite", event)
        if i % 97 == 0:
            try:
                format_view(view, {"bad_tag": 1})
                if view.status is not None:
                    format_outcome(view.status)
            except Exception as error:
                result.fail("format_view / format_outcome raised", event, error)
    result.seconds = time.perf_counter() - began
    result.inputs = n
    return result


def _recording_lines(rng: np.random.Generator) -> list[bytes]:
    header = {
        "format": "swarm-search-recording",
        "version": 2,
        "mission": MISSION,
        "params": PARAMS.to_dict(),
        "secure": True,
        "started": "2024-01-01T00:00:00Z",
    }
    events = mission_events(rng, drones=2, steps=2)
    return [json.dumps(header).encode(), *(json.dumps(event, separators=(",", ":")).encode() for event in events)]


HEADER_VALUES: list[Any] = [
    None,
    True,
    0,
    1,
    2,
    3,
    B,
    -1,
    1.5,
    2.0,
    "12",
    [],
    {},
    math.nan,
    math.inf,
    1e308,
    10**400,
    "disc",
    "nope",
]
"""Values a header's params are set to (never a huge grid: its maps would not fit)."""


def mutate_recording(rng: np.random.Generator, lines: list[bytes]) -> bytes:
    """A damaged recording: cut anywhere; a line dropped, doubled, swapped, replaced by a mutated event or
    garbage; a header field or parameter edited; bytes flipped; CRLF or blank lines."""
    lines = list(lines)
    choice = int(rng.integers(10))
    if choice == 0:
        data = b"\n".join(lines) + b"\n"
        return data[: rng.integers(0, len(data) + 1)]
    if choice == 1:
        del lines[int(rng.integers(len(lines)))]
    elif choice == 2:
        where = int(rng.integers(len(lines)))
        lines.insert(where, lines[where])
    elif choice == 3:
        i, j = rng.integers(len(lines), size=2)
        lines[i], lines[j] = lines[j], lines[i]
    elif choice == 4:
        where = int(rng.integers(1, len(lines)))
        event = mutate_event(rng, json.loads(lines[where]), [json.loads(line) for line in lines[1:]])
        try:
            lines[where] = json.dumps(event).encode()
        except (TypeError, ValueError, RecursionError):
            lines[where] = b"{}"
    elif choice == 5:
        where = int(rng.integers(len(lines)))
        lines[where] = [
            rng.bytes(int(rng.integers(0, 40))),
            b"\xff\xfe",
            b"[" * 100_000,
            b"{" + lines[where],
            lines[where][:-1],
            b"   ",
            b"null",
            b'"\xc3\x28"',
        ][int(rng.integers(8))]
    elif choice == 6:
        header = json.loads(lines[0])
        if rng.integers(2):
            params = dict(header["params"])
            params[list(params)[int(rng.integers(len(params)))]] = HEADER_VALUES[int(rng.integers(len(HEADER_VALUES)))]
            header["params"] = params
        else:
            header[("format", "version", "mission", "params", "extra")[int(rng.integers(5))]] = HEADER_VALUES[
                int(rng.integers(len(HEADER_VALUES)))
            ]
        lines[0] = json.dumps(header).encode()
    elif choice == 7:
        data = b"\n".join(lines)
        return _flip(rng, data, 0, len(data), int(rng.integers(1, 4)))
    elif choice == 8:
        return b"\r\n".join(lines) if rng.integers(2) else b"\n\n".join(lines) + b"\n\n"
    return b"\n".join(lines) + (b"\n" if rng.integers(2) else b"")


def fuzz_recording_files(n: int, rng: np.random.Generator) -> PathResult:
    """``n`` damaged recordings through :func:`parse_recording`."""
    result = PathResult("recording_files")
    lines = _recording_lines(rng)
    path = Path("fuzz.jsonl")
    began = time.perf_counter()
    for _ in range(n):
        data = mutate_recording(rng, lines)
        CURRENT[0] = data
        try:
            recording = parse_recording(path, data)
        except RecordingError:
            result.rejected += 1
            continue
        except Exception as error:
            result.fail("parse_recording raised what replay does not catch", data, error)
            continue
        result.accepted += 1
        result.counts["partial" if recording.stopped_at is not None else "whole"] += 1
        _check_recording(result, recording, data)
    result.seconds = time.perf_counter() - began
    result.inputs = n
    return result


def _check_recording(result: PathResult, recording: Recording, data: bytes) -> None:
    numbers = [line for line, _ in recording.events]
    stop = recording.stopped_at
    if not numbers and stop is not None:
        result.fail("a recording of no valid event before a bad line was not refused", data)
    if numbers != sorted(set(numbers)) or (stop is not None and numbers and stop.line <= numbers[-1]):
        result.fail(f"lines out of order: events {numbers}, stop {stop}", data)
    if stop is not None and not 1 <= stop.line <= recording.lines:
        result.fail(f"stopped at line {stop.line} of {recording.lines}", data)
    try:
        view = recording.view()
        for line, event in recording.events:
            recording.apply(view, line, event)
    except Exception as error:
        result.fail("an event load_recording gave does not apply", data, error)
        return
    if not np.isfinite(view.threat_map.logodds).all():
        result.fail("the recording's fused map is not finite", data)


# -------------------------------------------------------------------------------------------------- main


def _watched(fn: Callable[..., PathResult], *args: Any) -> PathResult:
    """``fn(*args)``, the warnings it emits counted in its result (``warning <category>: <message>``) with
    the first input behind each, instead of shown (or raised, under ``-W error`` or pytest's settings):
    a warning is not an exception in a receiver, but it is worth knowing."""
    counts: Counter[str] = Counter()
    first: dict[str, object] = {}

    def show(message: Any, category: type[Warning], *_: Any, **__: Any) -> None:
        what = f"warning {category.__name__}: {message}"
        counts[what] += 1
        first.setdefault(what, CURRENT[0])

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        result = fn(*args)
    result.counts.update(counts)
    for what, data in first.items():
        shown = repr(data)
        result.warned.append(f"{what}; first input {shown if len(shown) <= 600 else shown[:600] + '...'}")
    return result


def fuzz(inputs: int, seed: int = 0) -> dict[str, PathResult]:
    """Every path's result for ``inputs`` inputs in all, split by :data:`SHARES`, from ``seed``."""
    counts = {name: max(1, round(inputs * share)) for name, share in SHARES.items()}
    counts["codec"] += inputs - sum(counts.values())  # the total is exactly ``inputs``
    rngs = dict(zip(SHARES, np.random.default_rng(seed).spawn(len(SHARES))))
    return {
        "codec": _watched(fuzz_codec, counts["codec"], rngs["codec"], False),
        "codec_tagged": _watched(fuzz_codec, counts["codec_tagged"], rngs["codec_tagged"], True),
        "control": _watched(fuzz_control, counts["control"], rngs["control"]),
        "recording_events": _watched(fuzz_recording_events, counts["recording_events"], rngs["recording_events"]),
        "recording_files": _watched(fuzz_recording_files, counts["recording_files"], rngs["recording_files"]),
    }


def total(results: dict[str, PathResult]) -> PathResult:
    out = PathResult("total")
    for result in results.values():
        out.inputs += result.inputs
        out.accepted += result.accepted
        out.rejected += result.rejected
        out.failures += result.failures
        out.seconds += result.seconds
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--inputs", type=int, default=1_000_000, help="inputs in all (default: 10^6)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the mutations (default: 0)")
    parser.add_argument("--json", action="store_true", help="one JSON line")
    args = parser.parse_args(argv)
    if args.inputs < len(SHARES):
        parser.error(f"--inputs: at least {len(SHARES)}, one per path")
    results = fuzz(args.inputs, args.seed)
    everything = total(results)
    if args.json:
        line = {name: result.as_json() for name, result in results.items()}
        line["total"] = everything.as_json()
        print(json.dumps({"inputs": args.inputs, "seed": args.seed, "paths": line}))
    else:
        print(f"fuzz of {args.inputs} inputs, seed {args.seed}")
        print(f"{'path':<18} {'inputs':>9} {'rejected':>9} {'accepted':>9} {'failures':>8} {'inputs/s':>10}")
        for result in [*results.values(), everything]:
            print(
                f"{result.name:<18} {result.inputs:>9} {result.rejected:>9} {result.accepted:>9} "
                f"{result.failures:>8} {result.rate:>10.0f}"
            )
        for result in results.values():
            for failing in result.failing:
                print(f"FAIL {result.name}: {failing}")
            for warned in result.warned:
                print(f"WARN {result.name}: {warned}")
            if result.counts:
                shown = ", ".join(f"{k} {v}" for k, v in sorted(result.counts.items()))
                print(f"{result.name}: {shown}")
    return 1 if everything.failures else 0


if __name__ == "__main__":
    sys.exit(main())
