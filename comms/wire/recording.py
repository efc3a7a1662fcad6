"""Recordings of a mission: the view a monitor keeps and its JSON-lines recording, written and read here
(no Zenoh, no matplotlib: a recording can be read anywhere; ``replay``, which draws one, is
:mod:`comms.cli.replay`).

Recording (``--record FILE``): JSON lines. The first line is the header, then one event per line, each
with ``t``, the monitor's wall seconds since it started (to the millisecond), in the order the monitor
took them in; replaying the events through :meth:`MissionView.apply` rebuilds the monitor's view exactly,
bit for bit. Evidence events carry only the scan batches new to the monitor (a log that repeats what
is held is an event without batches).

| line / ``type`` | fields                                                                              |
|-----------------|-------------------------------------------------------------------------------------|
| header          | ``format`` (``"swarm-search-recording"``), ``version`` (2), ``mission``, ``params`` |
|                 | (the mission's SearchParams as an object), ``secure`` (a key checked the messages), |
|                 | ``started`` (ISO 8601, UTC)                                                         |
| ``alive``       | ``drone``, ``up``: a drone's liveliness token appeared or went                      |
| ``world``       | ``up``: the world's token appeared or went                                          |
| ``pose``        | ``drone``, ``seq``, ``time``, ``cell`` ``[x, y]``, ``phase`` (scan, fly, move)      |
| ``intent``      | ``drone``, ``seq``, ``time``, ``cell``, ``scans``                                   |
| ``evidence``    | ``drone``, ``seq``, ``time``, ``batches``: ``[seq, x, y, scans, [x1, y1, ...]]``    |
|                 | per batch (the scans' cell, count and detections; receivers recompute the evidence) |
| ``report``      | ``drone``, ``time``, ``done``, ``counters`` (sent, received, accepted, rejected)    |
| ``declare``     | ``drone``, ``time``, ``cell``                                                       |
| ``status``      | ``status``: the world's outcome as it published it                                  |
| ``end``         | ``reason`` (status, world gone, duration, signal), ``rejected`` (counts by reason)  |

A damaged recording is read as far as it is valid: :func:`load_recording` raises :class:`RecordingError`
(naming the line at fault) for a missing file, a missing or malformed header, or a recording whose first
event is already malformed; past a valid header and at least one valid event, the first malformed line (a
last line cut short by a monitor killed while writing, garbage in the middle, an event that does not
apply) ends the recording, and :func:`load_recording` gives the valid prefix and where it stopped
(:attr:`Recording.stopped_at`).
"""

from __future__ import annotations

import contextlib
import json
import math
import operator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from comms.wire.message import Phase
from swarm.fusion import EvidenceUpdate, Fusion, ScanBatch
from swarm.params import SearchParams
from swarm.posterior import new_threat_map
from swarm.sensor import Cell

FORMAT: Final = "swarm-search-recording"
"""The header's ``format``."""

VERSION: Final = 2
"""The header's ``version``: the one this module writes and reads."""

PHASES: Final = {Phase.SCAN: "scan", Phase.FLY: "fly", Phase.MOVE: "move"}
"""Names of the pose messages' phase codes."""

NO_OBSERVER: Final = -1
"""The monitor's :class:`~swarm.fusion.Fusion` id: no drone's, so that no origin's evidence is its own."""


class RecordingError(ValueError):
    """A recording that cannot be read: the message names the file and the line at fault."""


@dataclass
class MonitoredDrone:
    """The monitor's record of one drone, as its messages, reports and token showed it (a :class:`MissionView`
    holds one per drone)."""

    cell: Cell | None = None
    """Last reported cell ``(x, y)``."""
    phase: str | None = None
    """Phase of the last pose (:data:`PHASES`)."""
    clock: float = 0.0
    """Latest simulated time of its poses and reports."""
    alive: bool = False
    """Whether its liveliness token is up."""
    messages: int = 0
    """Messages accepted from it (evidence, poses, intents)."""
    intent: tuple[Cell, int] | None = None
    """Last intended cell and number of scans planned there."""
    declared: tuple[Cell, float] | None = None
    """Cell it declared and when."""
    done: bool = False
    """Its last report said it has finished."""
    counters: dict[str, int] = field(default_factory=dict)
    """Its own counters, from its last report."""
    track: list[tuple[float, Cell]] = field(default_factory=list)
    """``(t, cell)`` of every pose, ``t`` the recording's wall time."""


def batch_json(batch: ScanBatch) -> list[Any]:
    """A scan batch as a recording holds it: ``[seq, x, y, scans, [x1, y1, x2, y2, ...]]``."""
    return [batch.seq, *batch.position, batch.scans, batch.detections.reshape(-1).tolist()]


def batch_from_json(value: Any, b: int) -> ScanBatch:
    """The batch :func:`batch_json` wrote (ValueError, KeyError or TypeError if it is not one)."""
    seq, x, y, scans, flat = value
    for name, number in (("seq", seq), ("scans", scans)):
        if isinstance(number, bool) or not isinstance(number, int) or number < 0:
            raise ValueError(f"batch {name} {number!r} is not a non-negative integer")
    if not isinstance(flat, list) or any(isinstance(v, bool) or not isinstance(v, int) for v in flat):
        raise ValueError(f"batch detections {flat!r} are not a list of integers")
    if any(v < 0 or v >= b for v in flat):  # checked before numpy, which raises OverflowError past int64
        raise ValueError(f"batch detections {flat!r} are not cells of the {b} x {b} grid")
    cells = np.array(flat, dtype=np.int64).reshape(-1, 2)
    return ScanBatch(seq, cell_of((x, y), b), scans, cells)


def finite_number(value: Any, name: str) -> float:
    """``value`` as a float if it is a finite JSON number, else ValueError (a time of ``1e400``, ``NaN``,
    ``"soon"`` or an integer too large for a float is no time)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} {value!r} is not a number")
    try:
        number = float(value)
    except OverflowError:
        raise ValueError(f"{name} is an integer too large for a float") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} {value!r} is not finite")
    return number


def _integer(value: Any, name: str) -> int:
    """``int(value)``, ValueError (TypeError) if that fails: also for ``inf``, which ``int`` refuses with
    an OverflowError."""
    try:
        return int(value)
    except OverflowError:
        raise ValueError(f"{name} {value!r} is not an integer") from None


def cell_of(value: Any, b: int) -> Cell:
    """``(x, y)`` of a recording's cell ``value``, or ValueError (TypeError) if it is not one of the grid."""
    x, y = (operator.index(v) for v in value)  # a damaged recording's 5.5 or "5" is not a cell
    if not (0 <= x < b and 0 <= y < b):
        raise ValueError(f"cell {value!r} is outside the {b} x {b} grid")
    return x, y


class MissionView:
    """The fused view of mission ``mission`` on a ``b x b`` grid, built from events (see the module docstring).

    :meth:`apply` is the only way in, for the live monitor and the replay alike, so that both hold the
    same view. It raises :class:`ValueError`, :class:`KeyError` or :class:`TypeError` for an event that
    is not well formed (only a damaged recording has such events).
    """

    def __init__(self, mission: int, params: SearchParams) -> None:
        self.mission = mission
        self.params = params
        self.b = params.b
        self.threat_map = new_threat_map(params)
        """The fused map: the prior (``P_0 = 1/2``) plus the evidence of every drone's batches held."""
        self.fusion = Fusion(NO_OBSERVER, self.threat_map)
        self.drones: dict[int, MonitoredDrone] = {}
        self.world_alive: bool | None = None
        """Whether the world's token is up (None: never seen)."""
        self.status: dict[str, Any] | None = None
        """The world's outcome, once it arrived."""
        self.t = 0.0
        """Wall time of the latest event."""

    def drone(self, drone: int) -> MonitoredDrone:
        """The state of drone ``drone`` (created when first named)."""
        if isinstance(drone, bool) or not isinstance(drone, int) or drone < 0:
            raise ValueError(f"drone {drone!r} is not a drone id")
        return self.drones.setdefault(drone, MonitoredDrone())

    def apply(self, event: dict[str, Any]) -> None:
        """Take in one event (its ``type`` and fields as in the module docstring's table).

        An event that is not well formed raises :class:`ValueError`, :class:`KeyError` or :class:`TypeError`
        (nothing else) and changes nothing: every field is checked before the view is touched.
        """
        if not isinstance(event, dict):
            raise TypeError(f"an event is a JSON object, not {type(event).__name__}")
        t = finite_number(event["t"], "t")
        kind = event["type"]
        if kind == "world":
            self.world_alive = bool(event["up"])
        elif kind == "status":
            if not isinstance(event["status"], dict):
                raise ValueError("a status event's status must be an object")
            self.status = event["status"]
        elif kind == "end":
            pass
        elif isinstance(kind, str) and kind in ("alive", "pose", "intent", "evidence", "report", "declare"):
            self._apply_drone(kind, event, t)
        else:
            raise ValueError(f"unknown event type {kind!r}")
        self.t = t

    def _apply_drone(self, kind: str, event: dict[str, Any], t: float) -> None:
        drone = event["drone"]
        if isinstance(drone, bool) or not isinstance(drone, int) or drone < 0:
            raise ValueError(f"drone {drone!r} is not a drone id")
        if kind == "alive":
            self.drone(drone).alive = bool(event["up"])
            return
        clock = finite_number(event["time"], "time")
        # everything is read and checked first; the drone's state changes once nothing can fail any more
        if kind == "declare":
            declared = (cell_of(event["cell"], self.b), clock)
            state = self.drone(drone)
            state.declared = declared
        elif kind == "report":
            done = bool(event["done"])
            counters = event["counters"]
            if not isinstance(counters, dict):
                raise TypeError(f"a report's counters {counters!r} are not an object")
            counts = {str(k): _integer(v, f"counter {k!r}") for k, v in counters.items()}
            state = self.drone(drone)
            state.done, state.counters = done, counts
        elif kind == "pose":
            cell, phase = cell_of(event["cell"], self.b), str(event["phase"])
            state = self.drone(drone)
            state.messages += 1
            state.cell, state.phase = cell, phase
            state.track.append((t, cell))
        elif kind == "intent":
            intent = (cell_of(event["cell"], self.b), _integer(event["scans"], "scans"))
            state = self.drone(drone)
            state.messages += 1
            state.intent = intent
        else:
            batches = tuple(batch_from_json(batch, self.b) for batch in event["batches"])
            if batches:
                # Fusion checks the update (origin, seq, batches) before it changes anything
                self.fusion.receive(EvidenceUpdate(drone, _integer(event["seq"], "seq"), clock, batches, False))
            state = self.drone(drone)
            state.messages += 1
        state.clock = max(state.clock, clock)

    def mission_time(self) -> float:
        """The latest drone clock seen (simulated time)."""
        return max((state.clock for state in self.drones.values()), default=0.0)

    def max_probability(self) -> tuple[Cell, float]:
        """The fused map's most probable cell and its probability."""
        x, y = self.threat_map.argmax()
        return (x, y), float(self.threat_map.p[x, y])


def format_view(view: MissionView, rejected: dict[str, int]) -> str:
    """The status block the monitor prints (see the module docstring)."""
    cell, p = view.max_probability()
    world = {None: "not seen", True: "up", False: "gone"}[view.world_alive]
    alive = sum(state.alive for state in view.drones.values())
    lines = [
        f"mission {view.mission}  t {view.mission_time():.1f}  world {world}  drones {len(view.drones)} "
        f"({alive} alive)  max P {p:.4f} at {cell}  rejected {sum(rejected.values())}",
        f"{'id':>5}  {'cell':<10} {'phase':<6} {'clock':>8}  {'alive':<5} {'msgs':>6}  intent",
    ]
    for drone, state in sorted(view.drones.items()):
        where = "-" if state.cell is None else f"({state.cell[0]}, {state.cell[1]})"
        intent = "-" if state.intent is None else f"({state.intent[0][0]}, {state.intent[0][1]}) x {state.intent[1]}"
        flags = " declared" if state.declared else (" done" if state.done else "")
        lines.append(
            f"{drone:>5}  {where:<10} {state.phase or '-':<6} {state.clock:>8.1f}  "
            f"{'yes' if state.alive else 'no':<5} {state.messages:>6}  {intent}{flags}"
        )
    if rejected:
        lines.append("rejected: " + ", ".join(f"{reason} {n}" for reason, n in sorted(rejected.items())))
    return "\n".join(lines)


def format_outcome(status: dict[str, Any]) -> str:
    """One line of the world's outcome."""
    when = status.get("search_time")
    with contextlib.suppress(ValueError):  # a damaged recording's time may be no number
        when = f"{finite_number(when, 'search_time'):.1f}"
    targets = status.get("targets")
    if isinstance(targets, list):
        found = sum(1 for t in targets if isinstance(t, dict) and t.get("found_time") is not None)
        share = f"all {len(targets)}" if found == len(targets) else f"{found} of {len(targets)}"
        return f"outcome: {share} targets found by t = {when}; {status.get('false_declarations')} false declaration(s)"
    if not status.get("found"):
        return f"outcome: not found by t = {when}; target {status.get('target')}"
    verdict = "correct" if status.get("correct") else ("within one cell" if status.get("within_one") else "wrong")
    return (
        f"outcome: found at t = {when}: drone {status.get('declared_by')} declared "
        f"{status.get('declared_cell')}, target {status.get('target')} ({verdict})"
    )


@dataclass(frozen=True)
class Stop:
    """Where :func:`load_recording` stopped reading a damaged recording, and why."""

    line: int
    """The first line not taken (counted from 1, as every line of the file): the recording is the lines before."""
    problem: str
    """What is wrong with that line (``not JSON``, ``malformed 'pose' event: ...``)."""


@dataclass
class Recording:
    """A recording read by :func:`load_recording`: its header and events, with their line numbers.

    Every event of :attr:`events` applies to :meth:`view` in turn; if the file went on past them with a
    malformed line, :attr:`stopped_at` says which and why, and nothing after it was read.
    """

    path: Path
    header: dict[str, Any]
    events: list[tuple[int, dict[str, Any]]]
    """``(line number, event)``, in the file's order."""
    lines: int = 0
    """Lines in the file, the ones not read included."""
    stopped_at: Stop | None = None
    """The malformed line that ended the recording (None: the whole file was read)."""

    def view(self) -> MissionView:
        """A fresh view of the recording's mission and grid."""
        return MissionView(int(self.header["mission"]), SearchParams(**self.header["params"]))

    def apply(self, view: MissionView, line: int, event: dict[str, Any]) -> None:
        """``view.apply(event)``, a malformed event raising :class:`RecordingError` naming its line (the events
        :func:`load_recording` gives all apply in turn: this only happens to events from elsewhere)."""
        try:
            view.apply(event)
        except (KeyError, TypeError, ValueError) as error:
            raise RecordingError(f"{self.path}: line {line}: {_malformed(event, error)}") from None


def _shown(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (a damaged line's value may be a megabyte)."""
    try:
        text = repr(value)
    except ValueError:  # an integer of more digits than Python converts
        return f"<{type(value).__name__}>"
    return _cut(text, limit)


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _malformed(event: Any, error: BaseException) -> str:
    kind = event.get("type") if isinstance(event, dict) else None
    return f"malformed {_shown(kind)} event: {_shown(error, 200)}"


class _BadLine(ValueError):
    """What is wrong with one line of a recording (the message, without the file and line)."""


def _line_object(raw: bytes) -> dict[str, Any]:
    """The JSON object of one line of a recording, or :class:`_BadLine`."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise _BadLine("not UTF-8") from None
    try:
        obj = json.loads(text)
    except (ValueError, RecursionError):  # RecursionError: nested too deep for the parser
        raise _BadLine("not JSON") from None
    if not isinstance(obj, dict):
        raise _BadLine("not a JSON object")
    return obj


def _check_header(path: Path, number: int, header: dict[str, Any]) -> MissionView:
    """The fresh view of a recording's ``header`` (line ``number``), or :class:`RecordingError`."""
    if header.get("format") != FORMAT:
        raise RecordingError(f"{path}: line {number}: not a {FORMAT} header")
    if header.get("version") != VERSION:
        version = _shown(header.get("version"))
        raise RecordingError(f"{path}: line {number}: version {version}, this replay reads {VERSION}")
    params, mission = header.get("params"), header.get("mission")
    if not isinstance(params, dict):
        raise RecordingError(
            f"{path}: line {number}: params {_shown(params)} is not an object of the mission's parameters"
        )
    if isinstance(mission, bool) or not isinstance(mission, int):
        raise RecordingError(f"{path}: line {number}: mission {_shown(mission)} is not an integer")
    try:
        return MissionView(mission, SearchParams(**params))
    except (TypeError, ValueError, ArithmeticError) as error:  # ArithmeticError: e.g. b = 1e400
        raise RecordingError(f"{path}: line {number}: {_cut(str(error), 300)}") from None


def parse_recording(path: Path | str, data: bytes) -> Recording:
    """The recording whose file ``path`` holds ``data`` (see :func:`load_recording`)."""
    path = Path(path)
    lines = data.splitlines()  # on "\n", "\r" and "\r\n" only: a line's JSON escapes every other break
    header: dict[str, Any] | None = None
    view: MissionView | None = None
    events: list[tuple[int, dict[str, Any]]] = []
    stop: Stop | None = None
    for number, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            obj = _line_object(raw)
        except _BadLine as bad:
            if view is None:
                raise RecordingError(f"{path}: line {number}: {bad}") from None
            stop = Stop(number, str(bad))
            break
        if view is None:
            header, view = obj, _check_header(path, number, obj)
            continue
        t = obj.get("t")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not _isfinite_number(t):
            stop = Stop(number, f"an event needs a time t (seconds), got {_shown(t)}")
            break
        try:
            view.apply(obj)  # the check that it applies: the replay applies it again to its own view
        except (KeyError, TypeError, ValueError) as error:
            stop = Stop(number, _malformed(obj, error))
            break
        events.append((number, obj))
    if header is None:
        raise RecordingError(f"{path}: empty: no header")
    if stop is not None and not events:
        # not one valid event: nothing to draw
        raise RecordingError(f"{path}: line {stop.line}: {stop.problem}")
    return Recording(path, header, events, len(lines), stop)


def _isfinite_number(number: float) -> bool:
    try:
        return math.isfinite(number)
    except OverflowError:  # an integer too large for a float
        return False


def load_recording(path: Path | str) -> Recording:
    """The recording in ``path``, as far as it is valid.

    :class:`RecordingError` naming the file (and the line) if it is missing, cannot be read, has no header
    or a header that is not one of a recording of :data:`VERSION`, or if its first event is already
    malformed. Otherwise every line is read until the first malformed one (not UTF-8, not a JSON object,
    an event without its time ``t`` or one that does not apply to the view of the events before it): the
    :class:`Recording` holds the events before it, and :attr:`Recording.stopped_at` names it.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except OSError as error:
        raise RecordingError(f"{path}: cannot be read: {error}") from None
    return parse_recording(path, data)
