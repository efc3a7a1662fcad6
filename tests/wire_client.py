"""An outside client of a swarm-search mission, built from docs/wire.md alone.

The Zenoh admission, the session's configuration and the run query are the code of the document's recipe
("Joining a mission: a client's recipe"), executed from the document itself; the rest follows the document's
sections: the header and payloads of §2, the tag of §2.7, the fingerprint of §3 (from the text of the
default parameters §3 gives), the sealed JSON of §6 and the verification table of the recipe's step 5.

Only ``zenoh`` and the standard library (``struct``, ``hmac``, ``hashlib``, ``json``, ...) are used: nothing
of the project's ``comms`` or ``swarm`` packages (``tests/test_wire_client.py`` compares what this client
computes with them, and starts the missions it joins).
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import json
import math
import re
import secrets
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

import zenoh

DOC = Path(__file__).resolve().parent.parent / "docs" / "wire.md"
TEXT = DOC.read_text(encoding="utf-8")


def section(heading: str) -> str:
    """The text under the heading that starts with ``heading``, to the next heading of its level or higher."""
    match = re.search(rf"^{re.escape(heading)}.*$", TEXT, re.MULTILINE)
    if match is None:
        raise LookupError(f"no heading {heading!r} in docs/wire.md")
    level = len(heading) - len(heading.lstrip("#"))
    rest = TEXT[match.end() :]
    end = re.search(rf"^#{{1,{level}}} ", rest, re.MULTILINE)
    return rest if end is None else rest[: end.start()]


RECIPE = section("## Joining a mission: a client's recipe")


def _recipe_code() -> dict[str, Any]:
    """The recipe's Python blocks, run in order in one namespace: its functions, as the document writes them."""
    namespace: dict[str, Any] = {"__name__": "wire_recipe"}
    blocks = re.findall(r"```python\n(.*?)```", RECIPE, re.DOTALL)
    if not blocks:
        raise LookupError("no Python block in the recipe")
    for block in blocks:
        exec(compile(block, f"{DOC} (recipe)", "exec"), namespace)
    return namespace


_CODE = _recipe_code()
credentials: Callable[[bytes, int], tuple[str, str]] = _CODE["credentials"]
zenoh_config: Callable[[bytes, int, list[str], str], zenoh.Config] = _CODE["zenoh_config"]
run_key: Callable[[bytes, str], bytes] = _CODE["run_key"]
ask_run: Callable[..., bytes | None] = _CODE["ask_run"]

DEFAULT_PARAMS: dict[str, Any] = json.loads(re.findall(r"```json\n(.+?)\n```", section("## 3."), re.DOTALL)[0])
"""The default parameters, from the text §3 gives for them."""

JOIN_LINE = re.compile(r"launch: world listening on (\S+)(?: \S+)* \(join with: swarm-search monitor --mission (\d+) ")
"""launch's first line on stderr (recipe step 1): the world's first endpoint and the mission id."""

# ---- §2: the binary messages

HEADER = struct.Struct("<BBIIHHQd")  # §2.2: head, flags, mission, params, sender, origin, seq, time
VERSION = 2
TAGGED = 0x01
TAG_SIZE = 16
SEAL_SIZE = 32
PHASE, LOG, POSE, INTENT = 1, 2, 3, 4
KIND_NAMES = {PHASE: "PHASE", LOG: "LOG", POSE: "POSE", INTENT: "INTENT"}
CHANNEL_KINDS = {"evidence": {"PHASE", "LOG"}, "pose": {"POSE"}, "intent": {"INTENT"}, "keyframe": {"LOG"}}
"""What each drone key may carry (§1)."""
SEALED_CHANNELS = ("report", "declare")
NUMBER = r"(0|[1-9][0-9]{0,9})"
KEY = re.compile(
    rf"swarm/{NUMBER}/(?:drone/{NUMBER}/(evidence|pose|intent|keyframe|report|declare)|world/(status|declared))"
)


class Rejected(Exception):
    """Bytes the document says to drop; ``reason`` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def fingerprint(params: dict[str, Any]) -> int:
    """§3: the first 4 bytes (little-endian) of the SHA-256 of the compact, key-sorted JSON, without ``declarers``."""
    fields = {name: value for name, value in params.items() if name != "declarers"}
    text = json.dumps(fields, sort_keys=True, separators=(",", ":"))
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def tag(key: bytes, data: bytes) -> bytes:
    """§2.7: the first 16 bytes of HMAC-SHA256 of every byte before the tag."""
    return hmac.new(key, data, hashlib.sha256).digest()[:TAG_SIZE]


def _cells(payload: bytes, offset: int, k: int, b: int) -> list[tuple[int, int]]:
    cells = [struct.unpack_from("<HH", payload, offset + 4 * i) for i in range(k)]
    if any(not (x < b and y < b) for x, y in cells):
        raise Rejected("off_grid")
    if cells != sorted(cells):
        raise Rejected("unsorted")
    return cells


def _batch(seq: int, x: int, y: int, scans: int, detections: list[tuple[int, int]], b: int) -> dict[str, Any]:
    if not (x < b and y < b):
        raise Rejected("off_grid")
    if scans == 0:
        raise Rejected("bad_scans")
    return {"seq": seq, "cell": (x, y), "scans": scans, "detections": detections}


def decode(data: bytes, key: bytes, b: int, params: int, mission: int) -> dict[str, Any]:
    """The fields of a tagged binary message (§2), checked as §2.7 and §5 say; Rejected otherwise."""
    fields = _header(data, key, params, mission)
    fields.update(_payload(fields["kind"], data[HEADER.size : -TAG_SIZE], fields["seq"], b))
    return fields


def _header(data: bytes, key: bytes, params: int, mission: int) -> dict[str, Any]:
    """§2.2 and §2.7: the header's fields, once the tag checks."""
    if len(data) < HEADER.size:
        raise Rejected("too_short")
    head, flags, their_mission, their_params, sender, origin, seq, when = HEADER.unpack_from(data)
    if head >> 4 != VERSION:
        raise Rejected("bad_version")
    kind = KIND_NAMES.get(head & 0x0F)
    if kind is None:
        raise Rejected("bad_kind")
    if flags != TAGGED:  # a receiver with a key and no identities: bit 0 set, every other bit clear
        raise Rejected("bad_flags")
    if len(data) < HEADER.size + TAG_SIZE:
        raise Rejected("length_mismatch")
    if not hmac.compare_digest(tag(key, data[:-TAG_SIZE]), data[-TAG_SIZE:]):
        raise Rejected("bad_tag")
    if not math.isfinite(when):
        raise Rejected("bad_time")
    if seq >= 2**63:
        raise Rejected("bad_seq")
    if their_params != params:
        raise Rejected("params_mismatch")
    if their_mission != mission:
        raise Rejected("other_mission")
    return {"kind": kind, "mission": their_mission, "sender": sender, "origin": origin, "seq": seq, "time": when}


def _payload(kind: str, payload: bytes, seq: int, b: int) -> dict[str, Any]:
    """§2.3 to §2.6: the fields of a ``kind`` payload on a ``b x b`` grid."""
    if kind == "PHASE":
        if len(payload) < 6 or (len(payload) - 6) % 4:
            raise Rejected("length_mismatch")
        x, y, scans = struct.unpack_from("<HHH", payload)
        detections = _cells(payload, 6, (len(payload) - 6) // 4, b)
        return {"batches": [_batch(seq, x, y, scans, detections, b)]}
    if kind == "LOG":
        return {"batches": _log_batches(payload, seq, b)}
    if len(payload) != (5 if kind == "POSE" else 6):
        raise Rejected("length_mismatch")
    x, y, value = struct.unpack("<HHB" if kind == "POSE" else "<HHH", payload)
    if not (x < b and y < b):
        raise Rejected("off_grid")
    if kind == "POSE" and value not in (0, 1, 2):
        raise Rejected("bad_phase")
    if kind == "INTENT" and value == 0:
        raise Rejected("bad_scans")
    return {"cell": (x, y), "phase" if kind == "POSE" else "scans": value}


def _log_batches(payload: bytes, seq: int, b: int) -> list[dict[str, Any]]:
    """§2.4: the batches of a LOG payload, which must fill it exactly, in ascending seq, the last one ``seq``."""
    if len(payload) < 2:
        raise Rejected("length_mismatch")
    (count,) = struct.unpack_from("<H", payload)
    offset, batches = 2, []
    for _ in range(count):
        if offset + 16 > len(payload):
            raise Rejected("length_mismatch")
        batch_seq, x, y, scans, k = struct.unpack_from("<QHHHH", payload, offset)
        if offset + 16 + 4 * k > len(payload):
            raise Rejected("length_mismatch")
        if batch_seq >= 2**63:
            raise Rejected("bad_seq")
        batches.append(_batch(batch_seq, x, y, scans, _cells(payload, offset + 16, k, b), b))
        offset += 16 + 4 * k
    if offset != len(payload):
        raise Rejected("length_mismatch")
    if not batches:
        raise Rejected("bad_layout")
    if [batch["seq"] for batch in batches] != sorted({batch["seq"] for batch in batches}):
        raise Rejected("unsorted")
    if batches[-1]["seq"] != seq:
        raise Rejected("bad_layout")
    return batches


def encode(
    kind: int, mission: int, params: int, sender: int, seq: int, when: float, payload: bytes, key: bytes
) -> bytes:
    """A tagged binary message of ``sender``'s own (origin = sender), as §2.2 and §2.7 lay it out."""
    header = HEADER.pack(VERSION << 4 | kind, TAGGED, mission, params, sender, sender, seq, when)
    return header + payload + tag(key, header + payload)


def phase_payload(cell: tuple[int, int], scans: int, detections: list[tuple[int, int]]) -> bytes:
    """§2.3: the cell, the scans, then every detection (one per detecting scan) in ascending ``(x, y)`` order."""
    cells = b"".join(struct.pack("<HH", x, y) for x, y in sorted(detections))
    return struct.pack("<HHH", *cell, scans) + cells


def pose_payload(cell: tuple[int, int], phase: int) -> bytes:
    """§2.5."""
    return struct.pack("<HHB", *cell, phase)


# ---- §6: sealed JSON


def seal(obj: dict[str, Any], key: bytes) -> bytes:
    """The compact JSON of ``obj`` and its full HMAC-SHA256 under ``key``."""
    body = json.dumps(obj, separators=(",", ":")).encode()
    return body + hmac.new(key, body, hashlib.sha256).digest()


def unseal(data: bytes, key: bytes, kind: str, mission: int, drone: int | None = None) -> dict[str, Any]:
    """The object of sealed ``data`` if its tag checks under ``key`` and it is a ``kind`` of ``mission`` (and of
    ``drone``, if given); Rejected otherwise."""
    body, their_tag = data[:-SEAL_SIZE], data[-SEAL_SIZE:]
    if len(data) < SEAL_SIZE or not hmac.compare_digest(hmac.new(key, body, hashlib.sha256).digest(), their_tag):
        raise Rejected("bad_tag")
    try:
        obj = json.loads(body)
    except ValueError:
        raise Rejected("not_json") from None
    if not isinstance(obj, dict) or obj.get("kind") != kind:
        raise Rejected("bad_kind")
    if obj.get("mission") != mission or (drone is not None and obj.get("drone") != drone):
        raise Rejected("not_ours")
    return obj


# ---- the client


class Client:
    """One Zenoh session on mission ``mission``: the subscriptions of the recipe's step 4 (held until the run's key
    is known), the checks of its step 5 (:meth:`verify`) and, for a drone, the exchanges of its step 6.

    ``connect`` are the world's endpoints, ``directory`` a private folder for the dictionary file, ``params`` the
    mission's parameters (for the fingerprint and the grid).
    """

    def __init__(self, key: bytes, mission: int, connect: list[str], directory: Path, params: dict[str, Any]) -> None:
        self.key, self.mission, self.params = key, mission, params
        self.b: int = params["b"]
        self.fingerprint = fingerprint(params)
        directory.mkdir(parents=True, exist_ok=True)
        self.conf = zenoh_config(key, mission, connect, str(directory / f"zenoh-usrpwd-{mission}.txt"))
        self.run_key: bytes | None = None
        self.start: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._samples: list[tuple[str, bool, bytes]] = []
        """(key, whether a PUT, payload) of every sample received, in arrival order."""
        self._checked = 0
        self.tokens: list[tuple[str, bool]] = []
        """(key, present) of every liveliness sample."""
        self.verified: list[dict[str, Any]] = []
        """Every message received and checked: ``key``, ``kind`` (a binary kind or a sealed ``kind``), ``data`` and
        the decoded ``fields`` (binary) or ``object`` (sealed)."""
        self.failed: list[tuple[str, str]] = []
        """(key, reason) of every message received that did not check."""
        self.replies_seen = 0
        """Replies received to this client's queries (each checked before use)."""
        self.req = time.time_ns() // 1000
        self._stack = contextlib.ExitStack()
        self.session: zenoh.Session | None = None

    # ---- the session

    def __enter__(self) -> Client:
        stack, m = self._stack, self.mission
        try:
            self.session = session = stack.enter_context(zenoh.open(self.conf))
            for channel in ("evidence", "pose", "intent", *SEALED_CHANNELS):
                subscriber = session.declare_subscriber(
                    f"swarm/{m}/drone/*/{channel}", self._sample, allowed_origin=zenoh.Locality.REMOTE
                )
                stack.enter_context(subscriber)
            for what in ("status", "declared"):
                stack.enter_context(session.declare_subscriber(f"swarm/{m}/world/{what}", self._sample))
            for key in (f"swarm/{m}/alive/*", f"swarm/{m}/world/alive"):
                stack.enter_context(session.liveliness().declare_subscriber(key, self._token, history=True))
        except BaseException:
            stack.close()
            raise
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.session = None
        self._stack.close()

    def _sample(self, sample: zenoh.Sample) -> None:
        # on Zenoh's thread: kept as it came, checked in the owner's loop
        with self._lock:
            self._samples.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, sample.payload.to_bytes()))

    def _token(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.tokens.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    def _open(self) -> zenoh.Session:
        if self.session is None:
            raise RuntimeError("the client is not open")
        return self.session

    def connected(self) -> bool:
        """Whether Zenoh admitted this session to anyone (a refused peer session opens, and reaches no one)."""
        return bool(self._open().info.peers_zid())

    def received(self) -> int:
        """Samples received so far (checked or not)."""
        with self._lock:
            return len(self._samples)

    def learn_run(self) -> bool:
        """One run query (the recipe's ``ask_run``); whether the run's key is known."""
        if self.run_key is None:
            self.run_key = ask_run(self._open(), self.key, self.mission, timeout=1.0)
        return self.run_key is not None

    # ---- step 5

    def verify(self) -> None:
        """Check every sample received since the last call (the run's key must be known)."""
        if self.run_key is None:
            raise RuntimeError("the run's key is not known yet: nothing can be checked")
        with self._lock:
            new, self._checked = self._samples[self._checked :], len(self._samples)
        for key, put, data in new:
            self.check(key, data, put)

    def check(self, key: str, data: bytes, put: bool = True) -> dict[str, Any] | None:
        """Check one message that arrived on ``key``: recorded in :attr:`verified` (and returned) or :attr:`failed`."""
        assert self.run_key is not None
        try:
            match = KEY.fullmatch(key)
            if not put:
                raise Rejected("not_put")
            if match is None or int(match[1]) != self.mission:
                raise Rejected("bad_key")
            drone, channel, world = match[2], match[3], match[4]
            if channel in CHANNEL_KINDS:
                fields = decode(data, self.run_key, self.b, self.fingerprint, self.mission)
                if fields["kind"] not in CHANNEL_KINDS[channel] or fields["sender"] != int(drone):
                    raise Rejected("bad_key")
                entry = {"key": key, "kind": fields["kind"], "data": data, "fields": fields}
            elif channel is not None:
                obj = unseal(data, self.run_key, channel, self.mission, int(drone))
                entry = {"key": key, "kind": channel, "data": data, "object": obj}
            else:
                obj = unseal(data, self.run_key, world, self.mission)
                entry = {"key": key, "kind": world, "data": data, "object": obj}
        except Rejected as error:
            self.failed.append((key, error.reason))
            return None
        self.verified.append(entry)
        return entry

    def of_kind(self, kind: str) -> list[dict[str, Any]]:
        return [entry for entry in self.verified if entry["kind"] == kind]

    @property
    def status(self) -> dict[str, Any] | None:
        """The outcome, once a status that checks has come."""
        statuses = self.of_kind("status")
        return statuses[0]["object"] if statuses else None

    # ---- queries

    def get(self, selector: str, payload: bytes | None = None, timeout: float = 2.0) -> list[tuple[str, bytes]]:
        """Every reply to a query of ``selector`` (to every queryable, no consolidation): (key, payload)."""
        replies = self._open().get(
            selector,
            payload=payload,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            timeout=timeout,
        )
        out = [(str(reply.ok.key_expr), reply.ok.payload.to_bytes()) for reply in replies if reply.ok is not None]
        self.replies_seen += len(out)
        return out

    def keyframes(self, origin: int | None = None, timeout: float = 2.0) -> list[dict[str, Any]]:
        """The LOGs the drones reply to a keyframe query (§1), each checked (kept in :attr:`verified`): their own, or
        with ``origin`` their copies of drone ``origin``'s batches."""
        selector = f"swarm/{self.mission}/drone/*/keyframe" + ("" if origin is None else f"?origin={origin}")
        checked = [self.check(key, data) for key, data in self.get(selector, timeout=timeout)]
        return [entry for entry in checked if entry is not None]

    # ---- step 6: a drone

    def _query(self, what: str, drone: int, body: dict[str, Any], key: bytes, timeout: float) -> dict[str, Any] | None:
        """The world's reply to the ``what`` query of ``drone`` (``body`` and its kind, mission, drone and request
        number, sealed under ``key``), if one checks; each reply received is checked (and counted)."""
        self.req += 1
        query = {**body, "kind": what, "mission": self.mission, "drone": drone, "req": self.req}
        selector = f"swarm/{self.mission}/world/{what}/{drone}"
        for reply_key, data in self.get(selector, seal(query, key), timeout=timeout):
            try:
                obj = unseal(data, key, f"{what}-reply", self.mission, drone)
            except Rejected as error:
                self.failed.append((reply_key, error.reason))
                continue
            if obj.get("req") == self.req and obj.get("challenge") == body.get("challenge"):
                self.verified.append({"key": reply_key, "kind": f"{what}-reply", "data": data, "object": obj})
                return obj
            self.failed.append((reply_key, "not_our_request"))
        return None

    def join(self, drone: int, team: dict[str, Any], deadline: float) -> dict[str, Any]:
        """Declare drone ``drone``'s liveliness token and take its start from the world (retried until
        ``deadline``, monotonic): the start reply, whose ``run`` gives the run's key."""
        self._stack.enter_context(self._open().liveliness().declare_token(f"swarm/{self.mission}/alive/{drone}"))
        while True:
            body = {"team": team, "challenge": secrets.token_hex(16)}
            start = self._query(
                "start", drone, body, self.key, timeout=max(0.1, min(10.0, deadline - time.monotonic()))
            )
            if start is not None:
                if "refused" in start:
                    raise RuntimeError(f"the world refused drone {drone}: {start['refused']}")
                self.start, self.run_key = start, run_key(self.key, start["run"])
                return start
            if time.monotonic() > deadline:
                raise TimeoutError("the world did not answer the start query")
            time.sleep(0.1)

    def scan(self, drone: int, cell: tuple[int, int], n: int, when: float, published: int) -> list[tuple[int, int]]:
        """The cells ``n`` scans from ``cell`` at mission time ``when`` detect, one per detecting scan."""
        assert self.run_key is not None
        body = {"x": cell[0], "y": cell[1], "n": n, "time": when, "published": published}
        reply = self._query("scan", drone, body, self.run_key, timeout=10.0)
        if reply is None:
            raise TimeoutError("the world did not answer a scan query")
        scans, cells = reply["scan"], reply["cells"]
        if len(scans) != len(cells) or any(not 0 <= k < n for k in scans):
            raise Rejected("bad_scan_reply")
        return [(x, y) for x, y in cells]

    def put(self, key: str, data: bytes) -> None:
        self._open().put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)
