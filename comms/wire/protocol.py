"""The mission's control protocol: its keys, and the sealed JSON of queries, replies and control messages.

Keys (every one in ``docs/wire.md``):

| key                                  | what                                                          |
|--------------------------------------|---------------------------------------------------------------|
| ``swarm/<M>/world/start/<id>``       | queryable: drone ``id``'s start cell (and the team check)     |
| ``swarm/<M>/world/scan/<id>``        | queryable: the report of ``n`` scans of drone ``id``'s sensor |
| ``swarm/<M>/world/sync/<id>``        | queryable (lockstep): drone ``id`` may go past ``time``       |
| ``swarm/<M>/world/status``           | the outcome (put once, when the mission is over)              |
| ``swarm/<M>/world/declared``         | a declaration the world judged, not the last (several targets) |
| ``swarm/<M>/world/alive``            | liveliness token: present while the world runs                |
| ``swarm/<M>/drone/<id>/declare``     | a drone's declaration (cell, time)                            |
| ``swarm/<M>/drone/<id>/report``      | a drone's clock and counters (with each pose; ``done`` at end) |
| ``swarm/<M>/drone/<id>/evidence``, ``/pose``, ``/intent`` | a drone's codec messages (:mod:`comms.wire.codec`) |
| ``swarm/<M>/drone/<id>/keyframe``    | queryable: the drone's LOG; with ``?origin=K`` its copy of K's |
| ``swarm/<M>/alive/<id>``             | liveliness token: present while the drone's bus is open       |

``<M>`` and ``<id>`` are decimal integers without leading zeros, in the ranges of the wire header (u32
and u16): :func:`parse_key` refuses any other spelling, so that a drone cannot appear under two ids.

These control payloads, and the queries and their replies, are JSON objects naming their mission and
drone, followed by an HMAC-SHA256 tag under the mission's key when there is one (:func:`seal`), so that a
drone without the key can neither declare nor stop the others, nor replay one drone's message as
another's or an old mission's as this one's. A query also carries the drone's request number ``req``,
which must grow (the world drops a replayed query) and which the reply repeats (the drone drops a reply
that answers another request): nobody without the key can feed a drone false sensor reports. A drone's
start query carries its ``team`` (:func:`team_of`: parameters, policy, lockstep): the world refuses a
drone whose team is not the mission's.

With several targets the world tells the team of each declaration it has judged while the mission goes on
(:class:`Notice`, sealed under the run's key): each drone clears that cell, and takes each notice's number
once, so that a replayed notice changes nothing.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any, Final, Literal, NamedTuple, TypeGuard, get_args

import numpy as np

from comms.wire.identity import SIGNATURE_SIZE, WORLD, Identity, Roster
from comms.wire.peer import Channel
from swarm.params import SearchParams
from swarm.sensor import Cell, ScanReport

CHANNELS: Final[tuple[Channel, ...]] = get_args(Channel)
KEYFRAME: Final = "keyframe"
"""Last chunk of a drone's keyframe queryable."""
ALIVE: Final = "alive"
"""Chunk of the liveliness keys (and the channel :func:`parse_key` reports for them)."""
CONTROLS: Final = ("declare", "report")
"""A drone's control channels: its declaration and its clock and counters (sealed JSON, :func:`seal`)."""
_DRONE_CHANNELS: Final = (*CHANNELS, KEYFRAME, *CONTROLS)

MAX_MISSION: Final = 2**32 - 1
"""Largest mission id (u32 in the wire header)."""
MAX_DRONE: Final = 2**16 - 1
"""Largest drone id (u16 in the wire header)."""
# Decimal without sign or leading zeros: "07" and "7" are different Zenoh chunks, so only one
# spelling of a number may be valid or a drone could appear twice under one id.
_NUMBER: Final = r"(0|[1-9][0-9]{0,9})"
_DRONE_KEY: Final = re.compile(
    rf"swarm/{_NUMBER}/drone/{_NUMBER}/(evidence|pose|intent|{KEYFRAME}|declare|report)", re.ASCII
)
_ALIVE_KEY: Final = re.compile(rf"swarm/{_NUMBER}/{ALIVE}/{_NUMBER}", re.ASCII)


class ParsedKey(NamedTuple):
    """The parts of one of this module's keys."""

    mission: int
    drone: int
    channel: str
    """One of :data:`CHANNELS`, :data:`KEYFRAME`, :data:`CONTROLS` or :data:`ALIVE`."""


def check_id(name: str, value: int, maximum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= maximum:
        raise ValueError(f"{name}: must be an integer in [0, {maximum}], got {value!r}")
    return value


def drone_key(mission: int, drone: int | Literal["*"], channel: str) -> str:
    """The key of ``drone``'s ``channel`` (one of :data:`CHANNELS`, :data:`KEYFRAME` or :data:`CONTROLS`);
    ``"*"`` for every drone."""
    if channel not in _DRONE_CHANNELS:
        raise ValueError(f"channel: must be one of {_DRONE_CHANNELS}, got {channel!r}")
    if drone != "*":
        check_id("drone", drone, MAX_DRONE)
    return f"swarm/{check_id('mission', mission, MAX_MISSION)}/drone/{drone}/{channel}"


def alive_key(mission: int, drone: int | Literal["*"]) -> str:
    """The key of ``drone``'s liveliness token; ``"*"`` for every drone."""
    if drone != "*":
        check_id("drone", drone, MAX_DRONE)
    return f"swarm/{check_id('mission', mission, MAX_MISSION)}/{ALIVE}/{drone}"


def parse_key(key: object) -> ParsedKey:
    """``(mission, drone, channel)`` of a key made by :func:`drone_key` or :func:`alive_key`.

    Raises :class:`ValueError` for any other key, including wildcards, numbers out of range and
    numbers with leading zeros.
    """
    text = str(key)
    if match := _DRONE_KEY.fullmatch(text):
        mission, drone, channel = int(match[1]), int(match[2]), match[3]
    elif match := _ALIVE_KEY.fullmatch(text):
        mission, drone, channel = int(match[1]), int(match[2]), ALIVE
    else:
        raise ValueError(f"not a swarm key: {text!r}")
    if mission > MAX_MISSION or drone > MAX_DRONE:
        raise ValueError(f"id out of range in {text!r}")
    return ParsedKey(mission, drone, channel)


def _parse_id(text: str, maximum: int) -> int | None:
    """The id ``text`` spells as a key chunk does (decimal, no sign or leading zeros) up to ``maximum``, or None."""
    if not re.fullmatch(_NUMBER, text, re.ASCII):
        return None
    number = int(text)
    return number if number <= maximum else None


def parse_drone_id(text: str) -> int | None:
    """The drone id ``text`` spells as a key chunk does, or None."""
    return _parse_id(text, MAX_DRONE)


def parse_mission_id(text: str) -> int | None:
    """The mission id ``text`` spells as a key chunk does, or None."""
    return _parse_id(text, MAX_MISSION)


def parse_world_alive_key(key: object) -> int | None:
    """The mission of a world's liveliness token's key (``swarm/<M>/world/alive``), or None for any other key."""
    chunks = str(key).split("/")
    if len(chunks) != 4 or chunks[0] != "swarm" or chunks[2:] != ["world", "alive"]:
        return None
    return parse_mission_id(chunks[1])


SEAL_TAG_SIZE: Final = 32
"""Bytes of HMAC-SHA256 after a sealed control object (not link-limited: the whole digest)."""


def world_key(mission: int, *chunks: object) -> str:
    """``swarm/<mission>/world/<chunks...>``."""
    return "/".join(("swarm", str(mission), "world", *map(str, chunks)))


def control_key(mission: int, drone: int | Literal["*"], what: str) -> str:
    """A drone's control key: ``swarm/<mission>/drone/<drone>/<what>`` (one of :data:`CONTROLS`)."""
    if what not in CONTROLS:
        raise ValueError(f"what: must be one of {CONTROLS}, got {what!r}")
    return drone_key(mission, drone, what)


SEAL_DOMAIN: Final = b"swarm-search sealed v1"
"""What a sealed object's signature covers first (:func:`sealed_bytes`): no codec message starts so."""


def sealed_bytes(key: bytes | None, body: bytes) -> bytes:
    """What a sealed object's signature covers: :data:`SEAL_DOMAIN`, the key's length (one byte) and the key it is
    tagged under (the run's, or the mission's for the start exchange), then the JSON."""
    key = key or b""
    return SEAL_DOMAIN + bytes([len(key)]) + key + body


def seal(obj: dict[str, Any], key: bytes | None, signer: Identity | None = None) -> bytes:
    """JSON of ``obj``, then ``signer``'s signature of it (:func:`sealed_bytes`; with identities), then the
    HMAC-SHA256 tag of both under ``key`` (none without a key)."""
    body = json.dumps(obj, separators=(",", ":")).encode()
    if signer is not None:
        body += signer.sign(sealed_bytes(key, body))
    return body if key is None else body + hmac.new(key, body, hashlib.sha256).digest()


def unseal(
    data: bytes,
    key: bytes | None,
    roster: Roster | None = None,
    signer: int | str | None = None,
    signed: bool = False,
) -> dict[str, Any] | None:
    """The object :func:`seal` made, or None if the tag is wrong or the bytes are not one: total on any bytes.

    With a ``roster`` the object must carry the signature of ``signer`` (a drone id, or
    :data:`~comms.wire.identity.WORLD`); with ``signed`` and no roster it carries one that is not checked (a
    receiver that does not know the roster yet: the key's tag alone authenticates). Longer than
    :data:`MAX_SEALED` bytes, nested deeper than :data:`MAX_DEPTH`, or holding a number that is not finite
    (``1e400``, ``NaN``) is not a control object: none can raise in the receiver.
    """
    if not isinstance(data, (bytes, bytearray)) or len(data) > MAX_SEALED + SEAL_TAG_SIZE + SIGNATURE_SIZE:
        return None
    body = bytes(data)
    if key is not None:
        body, tag = body[:-SEAL_TAG_SIZE], body[-SEAL_TAG_SIZE:]
        if len(data) < SEAL_TAG_SIZE or not hmac.compare_digest(hmac.new(key, body, hashlib.sha256).digest(), tag):
            return None
    if roster is not None:
        body, signature = body[:-SIGNATURE_SIZE], body[-SIGNATURE_SIZE:]
        if signer is None or not roster.verify(signer, signature, sealed_bytes(key, body)):
            return None
    elif signed:
        body = body[:-SIGNATURE_SIZE]
    if _too_deep(body):
        return None
    try:
        obj = json.loads(body, parse_constant=_no_constant, parse_float=_finite_float, parse_int=_bounded_int)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    return obj if isinstance(obj, dict) else None


MAX_SEALED: Final = 1 << 20
"""Largest sealed control object accepted, in bytes (a world's status of 1000 drones is about 200 kB)."""
MAX_DEPTH: Final = 16
"""Deepest nesting of arrays and objects in a control object (the protocol's need 4)."""


def _too_deep(body: bytes) -> bool:
    depth = 0
    for byte in body.translate(None, _NOT_BRACKETS):
        depth += 1 if byte in b"[{" else -1
        if depth > MAX_DEPTH:
            return True
    return False


_NOT_BRACKETS: Final = bytes(i for i in range(256) if i not in b"[]{}")


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number of the protocol")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text} is not a finite number")
    return value


def _bounded_int(text: str) -> int:
    if len(text) > 20:  # past u64 and below Python's own digit limit: no huge integer is built
        raise ValueError("an integer of more than 20 digits")
    return int(text)


def run_key(key: bytes, run: bytes) -> bytes:
    """The key of one run of a mission: every message but the start exchange is tagged under it.

    The world draws ``run`` (16 random bytes) when it starts and gives it to each drone in its sealed reply
    to the drone's start query, which carries the drone's own fresh ``challenge`` (the reply must repeat
    it): a recorded exchange cannot be replayed into another run, and no message of another run — a
    declaration, a report, a status, a drone's evidence — has a valid tag in this one.
    """
    return hmac.new(key, b"swarm-search run v1" + run, hashlib.sha256).digest()


def unseal_from(
    data: bytes,
    key: bytes | None,
    mission: int,
    drone: int | None,
    kind: str | None = None,
    roster: Roster | None = None,
    signer: int | str | None = None,
    signed: bool = False,
) -> dict[str, Any] | None:
    """:func:`unseal` (with a ``roster``, signed by ``signer``; ``signed``: see there), and None unless the object
    names ``mission``, ``drone`` (None: any drone or none) and is of ``kind`` (its ``kind`` field: ``start``,
    ``scan-reply``, ``declare``, ``status``...).

    Every sealed object says what it is, so that an authentic object cannot stand for another: a drone's
    own query echoed back as the world's reply, or its report put on the status key.
    """
    obj = unseal(data, key, roster, signer, signed)
    if obj is None or obj.get("mission") != mission or (drone is not None and obj.get("drone") != drone):
        return None
    if kind is not None and obj.get("kind") != kind:
        return None
    return obj


@dataclass(frozen=True)
class TeamConfig:
    """What every drone of a mission must share: the mission's seed, the parameters, the policy and its
    options, and whether the world grants steps in lockstep (:func:`team_of` gives it as JSON)."""

    seed: int
    """The mission's seed (``--seed``): the seed tree of the scenario and of every drone's policy."""
    params: SearchParams
    policy: str = "intermittent"
    """The search policy's name (``--policy``)."""
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    """The policy's options given (``--policy-arg``), over :func:`swarm.policies.team_policy_kwargs`' defaults."""
    lockstep: bool = False
    """Whether the world grants each drone's steps by conservative synchronisation (``--lockstep``)."""

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"--seed={self.seed!r}: must be an integer >= 0")


def team_of(team: TeamConfig) -> dict[str, Any]:
    """What every drone of the mission must share (:class:`TeamConfig`), as JSON.

    The world compares an agent's with its own in the (authenticated) start exchange and refuses an
    agent that differs; the world's status echoes it. An agent of another seed is of another mission
    (:func:`other_mission`), which may share this one's id and key on the network.
    """
    return {
        "seed": team.seed,
        "params": team.params.to_dict(),
        "policy": team.policy,
        "policy_kwargs": dict(team.policy_kwargs),
        "lockstep": bool(team.lockstep),
    }


def other_mission(mine: dict[str, Any], theirs: Any) -> str | None:
    """None if the drone of :func:`team_of` ``theirs`` may be of the mission of ``mine``; else why not (its seed
    differs: it is a drone of another mission run under the same id and key)."""
    if "seed" not in mine or not isinstance(theirs, dict) or theirs.get("seed") == mine["seed"]:
        return None
    return f"it is of another mission (seed: mission {mine['seed']!r}, this drone {theirs.get('seed')!r})"


def team_difference(mine: dict[str, Any], theirs: Any) -> str | None:
    """None if two :func:`team_of` agree, else what differs, the mission's (``mine``) first (``a: mission 4.0,
    this drone 3.0``)."""
    if not isinstance(theirs, dict):
        return "no parameters given"
    differ = []
    for name in ("policy", "policy_kwargs", "lockstep"):
        if mine.get(name) != theirs.get(name):
            differ.append(f"{name}: mission {mine.get(name)!r}, this drone {theirs.get(name)!r}")
    ours, others = mine.get("params", {}), theirs.get("params")
    if not isinstance(others, dict):
        differ.append("params: missing")
    else:
        differ += [
            f"{name}: mission {ours.get(name)!r}, this drone {others.get(name)!r}"
            for name in sorted(set(ours) | set(others))
            if ours.get(name) != others.get(name)
        ]
    return "; ".join(differ) or None


NOTICE: Final = "declared"
"""The ``kind`` of the world's notice of a judged declaration, and the last chunk of its key."""


class Notice(NamedTuple):
    """A declaration the world has judged while the mission goes on (several targets): every drone clears
    :attr:`cell` in its map and never declares it again."""

    number: int
    """Its number among the mission's declarations, from 0: a drone takes each number once."""
    by: int
    """The drone that declared it."""
    cell: Cell
    time: float
    """The declaration's mission time."""

    def sealed(self, mission: int, key: bytes | None, signer: Identity | None = None) -> bytes:
        """The notice as the world puts it on ``swarm/<mission>/world/declared``, sealed under ``key`` (the run's)
        and signed by ``signer`` (the world's identity, in a mission with identities)."""
        x, y = self.cell
        body = {"kind": NOTICE, "mission": mission, "number": self.number, "by": self.by, "x": x, "y": y}
        return seal({**body, "time": self.time}, key, signer)


def read_notice(
    data: bytes, key: bytes | None, mission: int, b: int, drones: int, roster: Roster | None = None
) -> Notice | None:
    """The :class:`Notice` :meth:`Notice.sealed` made for ``mission`` under ``key`` (signed by the world, with a
    ``roster``), or None: bytes that do not check, or a notice whose numbers are not a declaration of this
    ``b x b`` grid and team of ``drones``."""
    obj = unseal_from(data, key, mission, None, NOTICE, roster, WORLD)
    if obj is None:
        return None
    fields: list[Any] = [obj.get(name) for name in ("number", "by", "x", "y")]
    highest = (math.inf, drones - 1, b - 1, b - 1)
    if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= hi for v, hi in zip(fields, highest)):
        return None
    when = obj.get("time")
    if isinstance(when, bool) or not isinstance(when, (int, float)) or not math.isfinite(when) or when < 0:
        return None
    number, by, x, y = fields
    return Notice(number, by, (x, y), float(when))


def report_json(report: ScanReport) -> dict[str, Any]:
    return {"scan": report.scan.tolist(), "cells": report.cells.tolist()}


MAX_COUNT: Final = 2**53
"""The largest message or notice count a grant may name (an integer a JSON number holds exactly)."""


def _is_count(value: Any, highest: int = MAX_COUNT) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= highest


def _integers(values: Any, highest: int) -> np.ndarray | None:
    """``values``, a JSON list of integers in ``0 .. highest``, as an int64 array (None otherwise)."""
    if not isinstance(values, list) or not all(_is_count(v, highest) for v in values):
        return None
    return np.asarray(values, dtype=np.int64)


def read_report(obj: dict[str, Any], b: int, scans: int) -> ScanReport | None:
    """The :class:`~swarm.sensor.ScanReport` of ``scans`` scans on a ``b x b`` grid that :func:`report_json` made,
    or None: a report whose scan indices are not ascending in ``0 .. scans - 1``, whose cells are off the grid,
    that names a cell twice in one scan, or whose fields are not lists of integers."""
    scan = _integers(obj.get("scan"), scans - 1)
    pairs = obj.get("cells")
    if scan is None or not isinstance(pairs, list) or len(pairs) != scan.size:
        return None
    if not all(isinstance(pair, list) and len(pair) == 2 for pair in pairs):
        return None
    flat = _integers([v for pair in pairs for v in pair], b - 1)
    if flat is None:
        return None
    cells = flat.reshape(-1, 2)
    if np.any(np.diff(scan) < 0):
        return None
    keys = (scan * b + cells[:, 0]) * b + cells[:, 1]
    if np.unique(keys).size != keys.size:
        return None
    return ScanReport(scan=scan, cells=cells)


class Grant(NamedTuple):
    """The world's lockstep grant of a step (its reply to the step's query)."""

    need: dict[int, int]
    """Per other drone, how many messages it had published when the grant was made."""
    notices: int
    """How many declaration notices the world had put."""


NO_GRANT: Final = Grant({}, 0)
"""Nothing to wait for (a step without a lockstep grant)."""


def read_grant(obj: dict[str, Any], drones: int, drone: int) -> Grant | None:
    """The :class:`Grant` in the world's reply ``obj`` to drone ``drone`` of a team of ``drones`` (none named:
    nothing to wait for), or None: ``need`` naming a drone outside the team or the asker itself, or counts that
    are not integers in ``0 .. 2^53``."""
    need, notices = obj.get("need", {}), obj.get("notices", 0)
    if not isinstance(need, dict) or not _is_count(notices):
        return None
    wanted: dict[int, int] = {}
    for name, count in need.items():
        other = parse_drone_id(name) if isinstance(name, str) else None
        if other is None or other >= drones or other == drone or not _is_count(count):
            return None
        wanted[other] = count
    return Grant(wanted, notices)


class Start(NamedTuple):
    """The world's start reply: where and when the drone starts, and the run's nonce (:func:`run_key`)."""

    cell: Cell
    run: bytes
    time: float


def read_start(obj: dict[str, Any], b: int) -> Start | str | None:
    """The :class:`Start` in the world's start reply ``obj`` on a ``b x b`` grid, the reason it gives for refusing
    the drone (a ``str``), or None: a cell off the grid, a run that is not 16 bytes in hex, a time that is not a
    finite number >= 0."""
    if "refused" in obj:
        return str(obj["refused"])
    x, y, run, when = obj.get("x"), obj.get("y"), obj.get("run"), obj.get("time", 0.0)
    if not (_is_count(x, b - 1) and _is_count(y, b - 1)):
        return None
    if not (isinstance(run, str) and re.fullmatch("[0-9a-f]{32}", run)):
        return None
    if isinstance(when, bool) or not isinstance(when, (int, float)) or not math.isfinite(when) or when < 0:
        return None
    return Start((x, y), bytes.fromhex(run), float(when))


def reply_to(mission: int, drone: int, what: str, request: dict[str, Any], answer: dict[str, Any]) -> dict[str, Any]:
    """The reply to the ``what`` query ``request``: ``answer``, of kind ``<what>-reply``, naming mission, drone
    and the request's ``req``."""
    return {**answer, "kind": f"{what}-reply", "mission": mission, "drone": drone, "req": request["req"]}
