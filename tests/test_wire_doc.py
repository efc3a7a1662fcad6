"""docs/wire.md is enough to write a client: real messages decode by it alone, and its examples are true.

The decoder here uses nothing but :mod:`struct`, :mod:`hmac` and :mod:`hashlib`, and takes the byte
layout from the document's own tables (offsets, sizes, types), its kind and phase codes from its text;
:mod:`comms.wire.codec` is not used to decode (only, in one place, to get the reference ``Message`` of bytes a
:class:`~comms.wire.peer.DronePeer` made). The worked example's hex, its field table and its map increments,
the fingerprint recipe and the sealed-JSON example are checked against the implementation.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import re
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from comms.wire.message import Kind, Message, Phase
from comms.wire.peer import DronePeer
from swarm.fusion import ScanBatch
from swarm.params import SearchParams
from swarm.threatmap import ThreatMap, scan_evidence

DOC = (Path(__file__).resolve().parent.parent / "docs" / "wire.md").read_text(encoding="utf-8")
TYPES = {"u8": "B", "u16": "H", "u32": "I", "u64": "Q", "f64": "d"}
KEY = b"wire-doc-test-key"

# ------------------------------------------------------------------------------------- reading the document


def section(heading: str) -> str:
    """The text under the heading that starts with ``heading`` (``#`` marks included), to the next heading
    of the same or a higher level."""
    match = re.search(rf"^{re.escape(heading)}.*$", DOC, re.MULTILINE)
    assert match is not None, f"no heading {heading!r} in docs/wire.md"
    level = len(heading) - len(heading.lstrip("#"))
    rest = DOC[match.end() :]
    end = re.search(rf"^#{{1,{level}}} ", rest, re.MULTILINE)
    return rest if end is None else rest[: end.start()]


def table(text: str) -> list[dict[str, str]]:
    """The first markdown table of ``text``: one dict per row, by column header, backticks stripped."""
    all_lines = text.splitlines()
    first = next(i for i, line in enumerate(all_lines) if line.startswith("|"))
    lines = []
    for line in all_lines[first:]:
        if not line.startswith("|"):
            break
        lines.append(line)
    assert len(lines) >= 3, "no table"

    def cells(line: str) -> list[str]:
        parts = re.split(r"(?<!\\)\|", line.strip())[1:-1]
        return [part.strip().replace("`", "").replace("\\|", "|") for part in parts]

    names = cells(lines[0])
    return [dict(zip(names, cells(line))) for line in lines[2:]]


class Layout:
    """A layout table of the document: the fixed fields as a struct, and the repeated cell if any."""

    def __init__(self, rows: list[dict[str, str]]) -> None:
        self.fields: list[str] = []
        form = "<"
        expected = 0
        self.repeat: tuple[int, int] | None = None
        for row in rows:
            offset, size, kind = row["offset"], int(row["size"]), TYPES[row["type"]]
            assert struct.calcsize("<" + kind) == size, row
            repeated = re.fullmatch(r"(\d+) \+ (\d+)i", offset)
            if repeated:
                base, stride = int(repeated[1]), int(repeated[2])
                if self.repeat is None:
                    assert base == expected and stride == 4, row  # a cell: x then y, u16 each
                    self.repeat = (base, stride)
                else:
                    assert base == self.repeat[0] + 2 and kind == "H", row
                continue
            assert self.repeat is None and int(offset) == expected, f"offsets are not contiguous at {row}"
            self.fields.append(row["field"])
            form += kind
            expected += size
        self.struct = struct.Struct(form)

    def unpack(self, data: bytes, offset: int = 0) -> dict[str, Any]:
        return dict(zip(self.fields, self.struct.unpack_from(data, offset)))


HEADER = Layout(table(section("### 2.2 Header")))
PHASE = Layout(table(section("### 2.3 PHASE payload")))
LOG = Layout(table(section("### 2.4 LOG payload")))
LOG_BATCH = Layout(table(section("#### LOG batch")))
POSE = Layout(table(section("### 2.5 POSE payload")))
INTENT = Layout(table(section("### 2.6 INTENT payload")))
KINDS = {name: int(code) for name, code in re.findall(r"\*\*(PHASE|LOG|POSE|INTENT) (\d+)\*\*", section("### 2.2"))}
PHASES = {name: int(code) for name, code in re.findall(r"\*\*(SCAN|FLY|MOVE) (\d+)\*\*", section("### 2.5"))}
TAG_SIZE = 16
VERSION = 2


def test_the_layout_tables_are_the_ones_a_client_needs() -> None:
    assert HEADER.struct.format == "<BBIIHHQd" and HEADER.struct.size == 30
    assert HEADER.fields == ["head", "flags", "mission", "params", "sender", "origin", "seq", "time"]
    assert (PHASE.struct.format, PHASE.fields, PHASE.repeat) == ("<HHH", ["x", "y", "scans"], (6, 4))
    assert (LOG.struct.format, LOG.fields, LOG.repeat) == ("<H", ["count"], None)
    assert (LOG_BATCH.struct.format, LOG_BATCH.fields, LOG_BATCH.repeat) == (
        "<QHHHH",
        ["seq", "x", "y", "scans", "k"],
        (16, 4),
    )
    assert (POSE.struct.format, POSE.fields) == ("<HHB", ["x", "y", "phase"])
    assert (INTENT.struct.format, INTENT.fields) == ("<HHH", ["x", "y", "scans"])
    assert {kind.name: kind.value for kind in Kind} == KINDS
    assert {phase.name: phase.value for phase in Phase} == PHASES


# ----------------------------------------------------------------------------------- a decoder from the doc


class Rejected(Exception):
    pass


def doc_decode(data: bytes, key: bytes | None) -> dict[str, Any]:
    """The fields of ``data`` as docs/wire.md describes them (raises Rejected for what it says to reject)."""
    out, end = doc_header(data, key)
    out.update(doc_payload(out["kind"], data[HEADER.struct.size : end], out["seq"]))
    return out


def doc_header(data: bytes, key: bytes | None) -> tuple[dict[str, Any], int]:
    """The header's fields of ``data``, its kind's name and whether it is tagged, checked (the tag too); and
    where the payload ends."""
    if len(data) < HEADER.struct.size:
        raise Rejected("too_short")
    out = HEADER.unpack(data)
    version, kind = out["head"] >> 4, out["head"] & 0x0F
    if version != VERSION or kind not in KINDS.values():
        raise Rejected("bad_version or bad_kind")
    tagged = bool(out["flags"] & 1)
    if out["flags"] & ~1 or (tagged and key is None):
        raise Rejected("bad_flags")
    if key is not None and not tagged:
        raise Rejected("untagged")
    end = len(data) - (TAG_SIZE if tagged else 0)
    if tagged:
        assert key is not None
        if end < HEADER.struct.size:
            raise Rejected("length_mismatch")
        if not hmac.compare_digest(hmac.new(key, data[:end], hashlib.sha256).digest()[:TAG_SIZE], data[end:]):
            raise Rejected("bad_tag")
    if not math.isfinite(out["time"]) or out["seq"] >= 2**63:
        raise Rejected("bad_time or bad_seq")
    out["kind"] = next(name for name, code in KINDS.items() if code == kind)
    out["tagged"] = tagged
    return out, end


def _detections(payload: bytes, offset: int, k: int) -> list[tuple[int, int]]:
    return [struct.unpack_from("<HH", payload, offset + 4 * i) for i in range(k)]


def doc_payload(kind: str, payload: bytes, seq: int) -> dict[str, Any]:
    """The payload's fields of a message of ``kind`` and sequence number ``seq``, checked."""
    if kind == "PHASE":
        base, stride = PHASE.repeat  # type: ignore[misc]
        if len(payload) < base or (len(payload) - base) % stride:
            raise Rejected("length_mismatch")
        batch = PHASE.unpack(payload)
        batch["seq"] = seq
        batch["detections"] = _detections(payload, base, (len(payload) - base) // stride)
        return {"batches": [batch]}
    if kind == "LOG":
        return {"batches": doc_log_batches(payload, seq)}
    layout = POSE if kind == "POSE" else INTENT
    if len(payload) != layout.struct.size:
        raise Rejected("length_mismatch")
    return layout.unpack(payload)


def doc_log_batches(payload: bytes, seq: int) -> list[dict[str, Any]]:
    """The batches of a LOG payload, checked (the last one's seq is the message's ``seq``)."""
    if len(payload) < LOG.struct.size:
        raise Rejected("length_mismatch")
    offset, batches = LOG.struct.size, []
    for _ in range(LOG.unpack(payload)["count"]):
        if offset + LOG_BATCH.struct.size > len(payload):
            raise Rejected("length_mismatch")
        batch = LOG_BATCH.unpack(payload, offset)
        offset += LOG_BATCH.struct.size
        if offset + 4 * batch["k"] > len(payload):
            raise Rejected("length_mismatch")
        batch["detections"] = _detections(payload, offset, batch["k"])
        offset += 4 * batch["k"]
        batches.append(batch)
    if offset != len(payload) or not batches or batches[-1]["seq"] != seq:
        raise Rejected("length_mismatch or bad_layout")
    return batches


def check_against(fields: dict[str, Any], message: Message) -> None:
    """Every field the document's decoder read is the Message's."""
    assert fields["kind"] == message.kind.name
    for name in ("mission", "params", "sender", "origin", "seq"):
        assert fields[name] == getattr(message, name), name
    assert struct.pack("<d", fields["time"]) == struct.pack("<d", message.time)
    if message.kind in (Kind.PHASE, Kind.LOG):
        assert len(fields["batches"]) == len(message.batches)
        for got, batch in zip(fields["batches"], message.batches):
            assert (got["seq"], (got["x"], got["y"]), got["scans"]) == (batch.seq, batch.position, batch.scans)
            assert [list(cell) for cell in got["detections"]] == batch.detections.tolist()
            assert got["detections"] == sorted(got["detections"])  # ascending (x, y): x*b + y on the grid
    elif message.kind is Kind.POSE:
        assert ((fields["x"], fields["y"]), fields["phase"]) == (message.cell, message.value)
        assert fields["phase"] in PHASES.values()
    else:
        assert ((fields["x"], fields["y"]), fields["scans"]) == (message.cell, message.value)


def reference(data: bytes, params: SearchParams, key: bytes | None) -> Message:
    """The implementation's Message of ``data`` (the only use of comms.wire.codec here)."""
    from comms.wire.codec import decode

    return decode(data, b=params.b, params=params.fingerprint(), key=key)


def _mission(params: SearchParams, key: bytes | None) -> list[tuple[bytes, Message]]:
    """Bytes drones put on the wire in a short mission, with what they must decode to."""
    rng = np.random.default_rng(11)
    b = params.b
    one = DronePeer(params, 1, mission=9, key=key, keyframe_every=3, first_seq=1_000)
    two = DronePeer(params, 2, mission=9, key=key, relay=True, first_seq=2**62 - 10**6)
    out: list[bytes] = []
    now = 0.0
    for step in range(6):
        for peer in (one, two):
            position = (int(rng.integers(b)), int(rng.integers(b)))
            out.append(peer.intent(now, position).data)
            for _ in range(2):
                now += 1.5
                detections = rng.integers(0, b, size=(int(rng.integers(0, 3)), 2))
                out += [sent.data for sent in peer.scanned(now, position, int(rng.integers(1, 30)), detections)]
            out += [sent.data for sent in peer.leaving(now)]
            out.append(peer.pose(now, position, list(Phase)[step % 3]).data)
    # drone 2 hears drone 1's evidence and relays it; drone 1's keyframe; drone 2's copy of drone 1's batches
    for data in list(out):
        two.hear(data)
    _, relays = two.take_in(math.inf)
    assert relays
    out += [sent.data for sent in relays]
    keyframe, copy = one.keyframe(now), two.copy_of(1, now)
    assert keyframe is not None and copy is not None
    out += [keyframe, copy]
    return [(data, reference(data, params, key)) for data in out]


@pytest.mark.parametrize("key", [KEY, None], ids=["tagged", "untagged"])
def test_real_messages_decode_by_the_document_alone(key: bytes | None) -> None:
    params = SearchParams(b=40, a=2.0)
    seen = set()
    for data, message in _mission(params, key):
        fields = doc_decode(data, key)
        check_against(fields, message)
        assert fields["tagged"] == (key is not None)
        assert fields["flags"] == (1 if key is not None else 0) and fields["head"] == 0x20 | message.kind
        assert fields["params"] == params.fingerprint()
        seen.add((message.kind, message.sender == message.origin))
    assert seen == {
        (Kind.PHASE, True),
        (Kind.LOG, True),
        (Kind.POSE, True),
        (Kind.INTENT, True),
        (Kind.PHASE, False),
        (Kind.LOG, False),
    }  # relays and copies carry another's origin


def _encoded(key: bytes | None) -> list[tuple[bytes, Message]]:
    from comms.wire.codec import encode

    b = 2**16 - 1
    messages = [
        Message(
            Kind.PHASE,
            2**32 - 1,
            2**32 - 1,
            2**16 - 1,
            0,
            2**63 - 1,
            -0.0,
            b,
            (ScanBatch(2**63 - 1, (b - 1, 0), 2**16 - 1, np.array([[0, b - 1], [b - 1, 0], [b - 1, 0]])),),
        ),
        Message(
            Kind.LOG,
            1,
            2,
            3,
            4,
            90,
            5e-324,
            b,
            (ScanBatch(7, (1, 2), 3, np.zeros((0, 2), np.int64)), ScanBatch(90, (3, 4), 5, np.array([[6, 7]]))),
        ),
        Message.pose(mission=0, params=0, origin=5, seq=0, time=1e300, b=b, cell=(b - 1, b - 1), phase=Phase.MOVE),
        Message.intent(mission=3, params=4, origin=5, seq=6, time=-7.25, b=b, cell=(8, 9), scans=2**16 - 1),
    ]
    return [(encode(message, key), message) for message in messages]


@pytest.mark.parametrize("key", [KEY, b"", None], ids=["tagged", "empty_key", "untagged"])
def test_encoded_messages_at_the_edges_of_their_ranges_decode_by_the_document(key: bytes | None) -> None:
    for data, message in _encoded(key):
        check_against(doc_decode(data, key), message)


def test_what_the_document_rejects() -> None:
    data, _ = _encoded(KEY)[0]
    with pytest.raises(Rejected, match="bad_tag"):
        doc_decode(data, b"another key")
    with pytest.raises(Rejected, match="bad_flags"):
        doc_decode(data, None)
    with pytest.raises(Rejected, match="untagged"):
        doc_decode(_encoded(None)[0][0], KEY)
    forged = bytearray(data)
    forged[40] ^= 1
    with pytest.raises(Rejected, match="bad_tag"):
        doc_decode(bytes(forged), KEY)


# ----------------------------------------------------------------------------------------- the worked example

EXAMPLE = section("## 7. Worked example")


def _example() -> tuple[bytes, bytes, list[dict[str, str]]]:
    hexes = re.findall(r"```hex\n([0-9a-f\s]+?)\n```", EXAMPLE)
    assert len(hexes) == 1
    key = re.search(r"the key\s+`([^`]+)`", EXAMPLE)
    assert key is not None
    return bytes.fromhex(hexes[0]), key[1].encode(), table(EXAMPLE)


def _value(text: str) -> object:
    """The value a row of the example's table states: its first token (an int, a float or a cell)."""
    if match := re.match(r"\((\d+), (\d+)\)", text):
        return (int(match[1]), int(match[2]))
    token = re.match(r"[^\s:,(]+", text)
    assert token is not None
    word = token[0]
    if word.startswith("0x"):
        return int(word, 16)
    return float(word) if "." in word else int(word)


def test_the_worked_example_decodes_to_what_the_document_says() -> None:
    data, key, rows = _example()
    fields = doc_decode(data, key)
    batch = fields["batches"][0]
    stated = {
        "head": fields["head"],
        "flags": fields["flags"],
        "mission": fields["mission"],
        "params": fields["params"],
        "sender": fields["sender"],
        "origin": fields["origin"],
        "seq": fields["seq"],
        "time": fields["time"],
        "x": batch["x"],
        "y": batch["y"],
        "scans": batch["scans"],
        **{f"detection {i}": tuple(cell) for i, cell in enumerate(batch["detections"])},
    }
    assert len(data) == 64 and [row["field"] for row in rows][-1] == "tag"
    for row in rows:
        offset, size = int(row["offset"]), int(row["size"])
        assert bytes.fromhex(row["hex"]) == data[offset : offset + size], row
        if row["field"] == "tag":
            assert data[offset:] == hmac.new(key, data[:offset], hashlib.sha256).digest()[:16]
            continue
        assert _value(row["value"]) == stated.pop(row["field"]), row
    assert not stated  # every field has its row
    assert offset + size == len(data)
    assert fields["kind"] == "PHASE" and (fields["head"] >> 4, fields["head"] & 15) == (2, 1)
    assert "swarm/7/drone/2/evidence" in EXAMPLE
    assert f"fingerprint {SearchParams().fingerprint()}" in EXAMPLE


def test_the_worked_example_is_what_a_drone_peer_sends_today() -> None:
    # the scenario of the example's first paragraph
    data, key, _ = _example()
    peer = DronePeer(SearchParams(), 2, mission=7, key=key, first_seq=5)
    sent = peer.scanned(12.0, (40, 61), 10, np.array([[41, 61], [39, 60]]))
    sent += peer.scanned(17.0, (40, 61), 5, np.array([[41, 61]]))
    sent += peer.leaving(17.0)
    assert [(s.channel, s.kind) for s in sent] == [("evidence", Kind.PHASE)]
    assert sent[0].data == data
    check_against(doc_decode(data, key), reference(data, SearchParams(), key))


def evidence_by_the_document(
    params: SearchParams, position: tuple[int, int], n: int, detections: list[tuple[int, int]]
) -> np.ndarray:
    """ΔL of a batch over the whole grid, computed as §4 of docs/wire.md says (numpy and math only)."""
    b = params.b
    x, y = np.meshgrid(np.arange(b), np.arange(b), indexing="ij")
    dx, dy = x - position[0], y - position[1]
    r = params.R0 * np.sqrt(dx * dx + dy * dy)
    clamp = params.clamp
    pd = np.clip(np.exp(-r / params.a), clamp, 1 - clamp)
    cells_in_disc = sum(
        1
        for i in range(-200, 201)
        for j in range(-200, 201)
        if i * i + j * j <= (params.sensing_radius_factor * params.a / params.R0) ** 2 + 1e-9
    )
    pfa_in, pfa_out = {
        "disc": (params.lam, 0.0),
        "literal": (params.lam / cells_in_disc, params.lam / cells_in_disc),
        "disc_tail": (params.lam, params.lam / cells_in_disc),
        "disc_scaled": (3 * params.lam / cells_in_disc, 0.0),
    }[params.pfa_model]
    pfa = np.clip(np.where(r <= params.sensing_radius_factor * params.a + 1e-9, pfa_in, pfa_out), clamp, 1 - clamp)
    miss = np.log(1 - pd) - np.log(1 - pfa)
    hit = np.log(pd) - np.log(pfa)
    if params.hit_cap > 0:
        hit = np.minimum(hit, params.hit_cap)
    window = (dx * dx + dy * dy <= (params.update_window * params.a / params.R0) ** 2 + 1e-9).astype(float)
    delta = n * miss * window
    for cx, cy in detections:
        delta[cx, cy] += hit[cx, cy] - miss[cx, cy] * window[cx, cy]
    return delta


def test_the_worked_examples_map_increments_are_what_the_document_says() -> None:
    data, key, _ = _example()
    fields = doc_decode(data, key)
    batch = fields["batches"][0]
    params = SearchParams()
    delta = evidence_by_the_document(params, (batch["x"], batch["y"]), batch["scans"], batch["detections"])
    rows = table(EXAMPLE[EXAMPLE.index("| cell") :])
    assert len(rows) >= 5
    receiver = DronePeer(params, 0, mission=7, key=key)
    assert receiver.hear(data) is not None
    receiver.take_in(math.inf)
    fused = receiver.threat_map.logodds
    for row in rows:
        cell = _value(row["cell"])
        stated = float(row["ΔL"])
        assert delta[cell] == pytest.approx(stated, rel=1e-12, abs=1e-15), row
        assert fused[cell] == pytest.approx(stated, rel=1e-12, abs=1e-15), row
    window = int(re.search(r"the (\d+) cells within", EXAMPLE)[1])  # type: ignore[index]
    assert np.count_nonzero(delta) == np.count_nonzero(fused) == window
    assert np.allclose(fused, delta, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("model", "hit_cap"), [("disc", 0.0), ("literal", 0.0), ("disc_tail", 0.0), ("disc_scaled", 0.0), ("literal", 3.4)]
)
def test_the_documented_evidence_of_a_batch_is_the_implementations(model: str, hit_cap: float) -> None:
    # a small update window, so that detections fall beyond it too
    params = SearchParams(b=30, a=2.5, update_window=2.0, pfa_model=model, lam=0.3, hit_cap=hit_cap)
    rng = np.random.default_rng(5)
    for _ in range(10):
        position = (int(rng.integers(30)), int(rng.integers(30)))
        cells = sorted(map(tuple, rng.integers(0, 30, size=(int(rng.integers(0, 6)), 2)).tolist()))
        cells += cells[:1]  # a duplicate
        cells.sort()
        n = int(rng.integers(1, 40))
        evidence = scan_evidence(ThreatMap(params).model, position, n, np.array(cells, dtype=np.int64).reshape(-1, 2))
        implemented = np.zeros((30, 30))
        implemented[evidence.region] += evidence.window
        if evidence.far_cells.size:
            implemented[evidence.far_cells[:, 0], evidence.far_cells[:, 1]] += evidence.far_values
        documented = evidence_by_the_document(params, position, n, cells)
        assert np.allclose(implemented, documented, rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------------------ fingerprint, JSON, keys


def test_the_documented_fingerprint_recipe_is_search_params_fingerprint() -> None:
    text = section("## 3.")
    (block,) = re.findall(r"```json\n(.+?)\n```", text, re.DOTALL)
    stated = int(re.search(r"fingerprint \*\*(\d+)\*\*", text)[1])  # type: ignore[index]
    default = SearchParams()
    assert block == json.dumps(default.to_dict(), sort_keys=True, separators=(",", ":"))
    assert int.from_bytes(hashlib.sha256(block.encode()).digest()[:4], "little") == stated == default.fingerprint()
    assert stated.to_bytes(4, "little").hex(" ") in text
    for params in (
        SearchParams(b=12, a=2.0, update_window=1.5),
        SearchParams(pfa_model="literal", clamp=1e-9),
        SearchParams(pfa_model="literal", hit_cap=3.4),
    ):
        recipe = json.dumps(params.to_dict(), sort_keys=True, separators=(",", ":"))
        assert int.from_bytes(hashlib.sha256(recipe.encode()).digest()[:4], "little") == params.fingerprint()
    assert SearchParams(a=3).fingerprint() == default.fingerprint()  # float fields are stored as floats


def test_the_sealed_json_example() -> None:
    from comms.wire.protocol import SEAL_TAG_SIZE, seal, unseal_from

    text = section("## 6.")
    example = text[text.index("Example: drone 2") :]
    body = re.search(r"`(\{.+?\})`", example)[1].encode()  # type: ignore[index]
    tag = bytes.fromhex(re.search(r"tag\s+`([0-9a-f]{64})`", example)[1])  # type: ignore[index]
    key = re.search(r"key\s+`([^`]+)`", example)[1].encode()  # type: ignore[index]
    assert SEAL_TAG_SIZE == len(tag) == 32
    assert hmac.new(key, body, hashlib.sha256).digest() == tag
    obj = json.loads(body)
    assert seal(obj, key) == body + tag and len(body + tag) == int(re.search(r"the (\d+)-byte", example)[1])  # type: ignore[index]
    assert unseal_from(body + tag, key, 7, 2, "declare") == obj
    assert obj == {"kind": "declare", "mission": 7, "drone": 2, "x": 41, "y": 61, "time": 17.0}
    assert unseal_from(body + tag, key, 7, 2, "report") is None  # an authentic object of another kind


def test_every_documented_key_is_the_implementations() -> None:
    from comms.wire.protocol import (
        CHANNELS,
        CONTROLS,
        KEYFRAME,
        alive_key,
        control_key,
        drone_key,
        parse_key,
        world_key,
    )

    keys = [row["key"] for row in table(section("## 1."))]
    made = {drone_key(7, 2, channel) for channel in (*CHANNELS, KEYFRAME)}
    made |= {control_key(7, 2, what) for what in CONTROLS} | {alive_key(7, 2)}
    made |= {world_key(7, what, 2) for what in ("start", "scan", "sync")}
    made |= {world_key(7, "status"), world_key(7, "alive"), world_key(7, "run"), world_key(7, "declared")}
    assert {key.replace("<M>", "7").replace("<id>", "2") for key in keys} == made
    for key in made:
        if "/world/" not in key:
            assert parse_key(key)[:2] == (7, 2)
    with pytest.raises(ValueError):
        parse_key("swarm/07/drone/2/evidence")  # no leading zeros, as documented


def test_every_rejection_reason_is_documented() -> None:
    from comms.wire.codec import REASONS

    documented = set(re.findall(r"[a-z_]+", " ".join(row["reason"] for row in table(section("## 5.")))))
    assert documented == set(REASONS)


@pytest.mark.parametrize(
    ("reason", "data", "options"),
    [
        # row 9 before row 12: a PHASE whose payload is 7 bytes and whose time is NaN
        ("bad_time", bytes.fromhex("21 00") + bytes(20) + struct.pack("<d", math.nan) + bytes(7), {}),
        # row 11 before row 12: a LOG batch of seq 2**63 under another fingerprint
        (
            "params_mismatch",
            bytes.fromhex("22 00") + bytes(28) + struct.pack("<HQ4H", 1, 2**63, 0, 0, 1, 0),
            {"params": 1},
        ),
        # row 14 before row 15: a LOG of seq 0 whose one batch (seq 5) is off the grid
        ("off_grid", bytes.fromhex("22 00") + bytes(28) + struct.pack("<HQ4H", 1, 5, 9, 0, 1, 0), {}),
        # row 14, within a batch: scans before detections
        ("bad_scans", bytes.fromhex("21 00") + bytes(28) + struct.pack("<5H", 0, 0, 0, 0, 9), {}),
    ],
    ids=["time_before_length", "params_before_batch_seq", "batches_before_log_seq", "scans_before_detections"],
)
def test_the_reference_decoder_checks_in_the_documented_order(reason: str, data: bytes, options: dict) -> None:
    from comms.wire.codec import DecodeError, decode

    with pytest.raises(DecodeError) as raised:
        decode(data, b=9, **options)
    assert raised.value.reason == reason
