"""``monitor`` and ``replay``: watch a running mission live, record it, and draw the recording.

``monitor`` joins mission ``M`` as a listener: it declares no token and publishes nothing, so the drones
and the world neither see it nor wait for it. On joining it asks the drones up then for a keyframe of
their evidence (:meth:`Monitor.catch_up`; a drone answers in its own loop, and what it sends its peers
next is unaffected), so that a monitor started mid-mission shows the whole map at once. One Zenoh
session holds ring-channel subscriptions, drained by the monitor's own loop, to:

| key                                                    | taken as                                             |
|--------------------------------------------------------|------------------------------------------------------|
| ``swarm/<M>/drone/*/evidence``, ``/pose``, ``/intent`` | codec messages (:class:`comms.codec.Decoder`)        |
| ``swarm/<M>/drone/*/report``, ``/declare``             | sealed objects (:func:`comms.processes.unseal_from`) |
| ``swarm/<M>/alive/*``, ``swarm/<M>/world/alive``       | liveliness (with history: the tokens already up)     |
| ``swarm/<M>/world/status``                             | the sealed outcome: the monitor then stops           |

Everything is checked as the agents and the world check it, with the mission's key: a message must
decode (tag included, replays rejected) and name mission ``M``; a control object must carry a valid tag
and name ``M`` and the drone of its key. Whatever fails is dropped and counted by reason (the codec's
:data:`~comms.codec.REASONS`, plus ``bad_key``, ``not_put``, ``other_mission``, ``bad_control``,
``bad_status`` and ``unexpected``); nothing a sender puts on the wire can stop the monitor.

The view (:class:`MissionView`) is the fused map ``prior + Σ_j E_j`` over every drone ``j``, each scan
batch applied once as in :class:`swarm.fusion.Fusion`, with each drone's last pose (cell, phase,
clock), intent, declaration, counters and liveliness. Every ``--interval`` seconds it prints a status
block (redrawn in place on a terminal, appended otherwise)::

    mission 7  t 412.0  world up  drones 2 (2 alive)  max P 0.9731 at (35, 21)  rejected 0
       id  cell       phase     clock  alive   msgs  intent
        0  (35, 20)   scan      412.0  yes      131  (35, 21) x 8
        1  (12, 30)   fly       398.0  yes      117  -

``--plot`` adds a matplotlib window when there is a display (a warning otherwise, and the terminal view
goes on).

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

``replay FILE --out DIR`` draws ``DIR/final.png`` (the final fused map with the drones' tracks, last
intents, the declared cell and the target when the status told them, and the maximum probability over
time) and, with ``--gif``, ``DIR/replay.gif`` (the map and tracks as the monitor saw them, ``--frames``
frames at ``--fps``). A missing or malformed file exits with status 2 and names the line at fault.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import datetime
import json
import math
import operator
import os
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final

import numpy as np
import zenoh

from comms.codec import Decoder
from comms.message import Kind, Message, Phase
from comms.processes import (
    add_key_arguments,
    control_key,
    key_from_args,
    unseal_from,
    world_key,
)
from comms.zenoh_bus import (
    ALIVE,
    CHANNELS,
    KEYFRAME,
    ParsedKey,
    add_network_arguments,
    alive_key,
    config_from_args,
    drone_key,
    parse_key,
)
from swarm.fusion import EvidenceUpdate, Fusion, ScanBatch
from swarm.options import add_param_options, params_from_args
from swarm.params import SearchParams
from swarm.sensor import Cell
from swarm.threatmap import ThreatMap

FORMAT: Final = "swarm-search-recording"
"""The header's ``format``."""
VERSION: Final = 2
"""The header's ``version``: the one this module writes and reads."""
SETTLE: Final = 0.5
"""Wall seconds the monitor keeps draining after the status (or the world's token going), for the
messages still on their way: the status travels from the world, the last evidence from the drones."""
PHASES: Final = {Phase.SCAN: "scan", Phase.FLY: "fly", Phase.MOVE: "move"}
"""Names of the pose messages' phase codes."""
NO_OBSERVER: Final = -1
"""The monitor's :class:`~swarm.fusion.Fusion` id: no drone's, so that no origin's evidence is its own."""
_DRONE_MESSAGES: Final = frozenset({"pose", "intent", "evidence"})
_RING: Final = 4096
"""Capacity of each subscription's ring, and the most samples :meth:`Monitor.poll` takes from one."""


class RecordingError(ValueError):
    """A recording that cannot be read: the message names the file and the line at fault."""


# ------------------------------------------------------------------------------------------- view


@dataclass
class DroneState:
    """What the monitor knows of one drone."""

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
    cells = np.array(flat, dtype=np.int64).reshape(-1, 2)
    if cells.size and (cells.min() < 0 or cells.max() >= b):
        raise ValueError(f"batch detections {flat!r} are not cells of the {b} x {b} grid")
    return ScanBatch(seq, _cell((x, y), b), scans, cells)


def _cell(value: Any, b: int) -> Cell:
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
        self.threat_map = ThreatMap(params)
        """The fused map: the prior (``P_0 = 1/2``) plus the evidence of every drone's batches held."""
        self.fusion = Fusion(NO_OBSERVER, self.threat_map)
        self.drones: dict[int, DroneState] = {}
        self.world_alive: bool | None = None
        """Whether the world's token is up (None: never seen)."""
        self.status: dict[str, Any] | None = None
        """The world's outcome, once it arrived."""
        self.t = 0.0
        """Wall time of the latest event."""

    def drone(self, drone: int) -> DroneState:
        """The state of drone ``drone`` (created when first named)."""
        if isinstance(drone, bool) or not isinstance(drone, int) or drone < 0:
            raise ValueError(f"drone {drone!r} is not a drone id")
        return self.drones.setdefault(drone, DroneState())

    def apply(self, event: dict[str, Any]) -> None:
        """Take in one event (its ``type`` and fields as in the module docstring's table)."""
        self.t = float(event["t"])
        kind = event["type"]
        if kind == "world":
            self.world_alive = bool(event["up"])
        elif kind == "status":
            if not isinstance(event["status"], dict):
                raise ValueError("a status event's status must be an object")
            self.status = event["status"]
        elif kind == "end":
            pass
        elif kind in ("alive", "pose", "intent", "evidence", "report", "declare"):
            self._apply_drone(kind, self.drone(event["drone"]), event)
        else:
            raise ValueError(f"unknown event type {kind!r}")

    def _apply_drone(self, kind: str, state: DroneState, event: dict[str, Any]) -> None:
        if kind == "alive":
            state.alive = bool(event["up"])
            return
        clock = float(event["time"])
        if kind == "declare":
            state.declared = (_cell(event["cell"], self.b), clock)
        elif kind == "report":
            state.done = bool(event["done"])
            state.counters = {str(k): int(v) for k, v in event["counters"].items()}
        elif kind == "pose":
            state.messages += 1
            state.cell = _cell(event["cell"], self.b)
            state.phase = str(event["phase"])
            state.track.append((self.t, state.cell))
        elif kind == "intent":
            state.messages += 1
            state.intent = (_cell(event["cell"], self.b), int(event["scans"]))
        else:
            state.messages += 1
            batches = tuple(batch_from_json(batch, self.b) for batch in event["batches"])
            if batches:
                self.fusion.receive(EvidenceUpdate(int(event["drone"]), int(event["seq"]), clock, batches, False))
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
    when = f"{when:.1f}" if isinstance(when, (int, float)) else when
    if not status.get("found"):
        return f"outcome: not found by t = {when}; target {status.get('target')}"
    verdict = "correct" if status.get("correct") else ("within one cell" if status.get("within_one") else "wrong")
    return (
        f"outcome: found at t = {when}: drone {status.get('declared_by')} declared "
        f"{status.get('declared_cell')}, target {status.get('target')} ({verdict})"
    )


# ---------------------------------------------------------------------------------------- monitor


class Monitor:
    """A passive listener on mission ``mission``: its :class:`MissionView`, fed by :meth:`poll`.

    Use it as a context manager (entering opens the session with ``config`` and subscribes; leaving
    closes it). ``key`` is the mission's key (None: insecure). ``record``, if given, is a text file
    that receives the recording's header now and every event as it is taken in.
    """

    def __init__(
        self, config: zenoh.Config, mission: int, params: SearchParams, key: bytes | None, record: IO[str] | None = None
    ) -> None:
        self.config = config
        self.mission = mission
        self.key = key
        self.view = MissionView(mission, params)
        self.decoder = Decoder(params.b, params=params.fingerprint(), key=key, reject_replays=True)
        self.rejected: collections.Counter[str] = collections.Counter()
        """Samples dropped by the monitor's own checks, by reason (the decoder counts its own)."""
        self.record = record
        self.began = time.monotonic()
        self._stack: contextlib.ExitStack | None = None
        self._session: zenoh.Session | None = None
        self._sources: list[tuple[str, zenoh.Subscriber]] = []
        """What :meth:`poll` drains: (source, subscriber), the source a channel, ``declare``, ``report``,
        ``status``, :data:`~comms.zenoh_bus.ALIVE` or ``world``."""
        if record is not None:
            started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
            header = {"format": FORMAT, "version": VERSION, "mission": mission, "params": params.to_dict()}
            header.update(secure=key is not None, started=started)
            record.write(json.dumps(header) + "\n")

    def __enter__(self) -> Monitor:
        if self._stack is not None:
            raise RuntimeError("Monitor is already open")
        stack = contextlib.ExitStack()
        try:
            session = stack.enter_context(zenoh.open(self.config))
            self._session = session
            ring = zenoh.handlers.RingChannel
            m = self.mission

            def subscribe(source: str, key: str) -> None:
                subscriber = session.declare_subscriber(key, ring(_RING))
                self._sources.append((source, stack.enter_context(subscriber)))

            def watch_tokens(source: str, key: str) -> None:
                # with history: the tokens already up are seen as they are at once
                subscriber = session.liveliness().declare_subscriber(key, ring(_RING), history=True)
                self._sources.append((source, stack.enter_context(subscriber)))

            for channel in CHANNELS:
                subscribe(channel, drone_key(m, "*", channel))
            for what in ("declare", "report"):
                subscribe(what, control_key(m, "*", what))
            subscribe("status", world_key(m, "status"))
            watch_tokens(ALIVE, alive_key(m, "*"))
            watch_tokens("world", world_key(m, "alive"))
        except BaseException:
            self._sources = []
            stack.close()
            raise
        self._stack = stack
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> None:
        stack, self._stack = self._stack, None
        self._sources = []
        self._session = None
        if stack is not None:
            stack.close()

    def catch_up(self, timeout: float = 2.0) -> int:
        """Ask every drone up now for a keyframe of its evidence and take the replies in; how many came.

        Blocks until each drone reached has answered (in its own loop) or ``timeout`` seconds. A reply
        is checked as any evidence message is (key, tag, mission, replay).
        """
        if self._session is None:
            raise RuntimeError("Monitor is not open: use it as a context manager")
        replies = self._session.get(
            drone_key(self.mission, "*", KEYFRAME),
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=timeout,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        answered = 0
        for reply in replies:
            if reply.ok is None:
                continue
            answered += 1
            try:
                self._take_message(KEYFRAME, str(reply.ok.key_expr), reply.ok.payload.to_bytes())
            except Exception:
                self.rejected["unexpected"] += 1
        return answered

    def rejections(self) -> dict[str, int]:
        """Everything dropped so far, by reason (the decoder's and the monitor's own)."""
        total = self.decoder.rejected + self.rejected
        return dict(sorted(total.items()))

    def poll(self) -> int:
        """Take in what arrived since the last poll; the number of samples looked at.

        At most one ring's worth (:data:`_RING`) per subscription, so that a flood cannot hold the loop.
        """
        if self._stack is None:
            raise RuntimeError("Monitor is not open: use it as a context manager")
        handled = 0
        for source, subscriber in self._sources:
            for _ in range(_RING):
                sample = subscriber.try_recv()
                if sample is None:
                    break
                handled += 1
                try:
                    self._take(source, sample)
                except Exception:
                    # a sample the checks let through and the view cannot take: it costs the sample only
                    self.rejected["unexpected"] += 1
        return handled

    def _emit(self, event: dict[str, Any]) -> None:
        event = {"t": round(time.monotonic() - self.began, 3), **event}
        self.view.apply(event)
        if self.record is not None:
            self.record.write(json.dumps(event, separators=(",", ":")) + "\n")

    def _take(self, source: str, sample: zenoh.Sample) -> None:
        put = sample.kind == zenoh.SampleKind.PUT
        key = str(sample.key_expr)
        if source == "world":
            self._emit({"type": "world", "up": put})
        elif source == ALIVE:
            parsed = self._parsed(key, ALIVE)
            if parsed is not None:
                self._emit({"type": "alive", "drone": parsed.drone, "up": put})
        elif not put:
            self.rejected["not_put"] += 1
        elif source in CHANNELS:
            self._take_message(source, key, sample.payload.to_bytes())
        elif source == "status":
            status = unseal_from(sample.payload.to_bytes(), self.key, self.mission, None)
            if status is None:
                self.rejected["bad_status"] += 1
            else:
                self._emit({"type": "status", "status": status})
        else:
            self._take_control(source, key, sample.payload.to_bytes())

    def _parsed(self, key: str, channel: str) -> ParsedKey | None:
        """The parsed key if it is this mission's ``channel``; otherwise counted as ``bad_key``."""
        try:
            parsed = parse_key(key)
        except ValueError:
            parsed = None
        if parsed is None or parsed.mission != self.mission or parsed.channel != channel:
            self.rejected["bad_key"] += 1
            return None
        return parsed

    def _take_message(self, channel: str, key: str, data: bytes) -> None:
        if self._parsed(key, channel) is None:
            return
        message = self.decoder.decode(data)
        if message is None:
            return
        if message.mission != self.mission:
            self.rejected["other_mission"] += 1
            return
        self._emit(self._message_event(message))

    def _message_event(self, message: Message) -> dict[str, Any]:
        head = {"drone": message.origin, "seq": message.seq, "time": message.time}
        if message.kind is Kind.POSE:
            return {"type": "pose", **head, "cell": list(message.cell or ()), "phase": PHASES[Phase(message.value)]}
        if message.kind is Kind.INTENT:
            return {"type": "intent", **head, "cell": list(message.cell or ()), "scans": message.value}
        # the batches that are news to the view (a log repeats what is held)
        fresh = [batch for batch in message.batches if not self.view.fusion.holds(message.origin, batch.seq)]
        return {"type": "evidence", **head, "batches": [batch_json(batch) for batch in fresh]}

    def _take_control(self, what: str, key: str, data: bytes) -> None:
        parsed = self._parsed(key, what)
        if parsed is None:
            return
        drone = parsed.drone
        obj = unseal_from(data, self.key, self.mission, drone)
        if obj is None:
            self.rejected["bad_control"] += 1
            return
        try:
            clock = float(obj["time"])
            if not math.isfinite(clock):
                raise ValueError(clock)
            if what == "declare":
                event = {
                    "type": "declare",
                    "drone": drone,
                    "time": clock,
                    "cell": list(_cell((obj["x"], obj["y"]), self.view.b)),
                }
            else:
                counters = {k: int(obj[k]) for k in ("sent", "received", "accepted", "rejected") if k in obj}
                event = {
                    "type": "report",
                    "drone": drone,
                    "time": clock,
                    "done": bool(obj.get("done")),
                    "counters": counters,
                }
        except (KeyError, TypeError, ValueError):
            self.rejected["bad_control"] += 1
            return
        self._emit(event)

    def end(self, reason: str) -> None:
        """Record the end (``reason``, the rejection counts) and flush the recording."""
        self._emit({"type": "end", "reason": reason, "rejected": self.rejections()})
        if self.record is not None:
            self.record.flush()


# --------------------------------------------------------------------------------------- drawing


def _has_display() -> bool:
    """Whether a window can open: on X11/Wayland systems a display must be named; elsewhere there is one."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


_NON_INTERACTIVE: Final = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})


class _MapDrawing:
    """The fused map with every drone's track, position and intent on ``ax``; :meth:`update` redraws them."""

    def __init__(self, ax: Any, b: int) -> None:
        from swarm.plots import map_axes

        self.ax = ax
        # the title is set on every update
        self.image = map_axes(ax, np.full((b, b), 0.5), "")
        self.drones: dict[int, tuple[Any, Any, Any]] = {}
        self.marks: list[Any] = []

    def _legend(self) -> None:
        # below the map, where it hides no cell
        self.ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=4, frameon=False)

    def update(self, view: MissionView) -> None:
        # the map is indexed [x, y]: transposed, x runs along the horizontal axis
        self.image.set_data(view.threat_map.p.T)
        for drone, state in sorted(view.drones.items()):
            if drone not in self.drones:
                color = f"C{drone % 10}"
                (track,) = self.ax.plot([], [], "-", color=color, lw=1.0, alpha=0.8, label=f"drone {drone}")
                (here,) = self.ax.plot([], [], "o", color=color, ms=6, mec="white")
                (goal,) = self.ax.plot([], [], "x", color=color, ms=7, mew=2)
                self.drones[drone] = (track, here, goal)
                self._legend()
            track, here, goal = self.drones[drone]
            cells = [cell for _, cell in state.track]
            track.set_data([c[0] for c in cells], [c[1] for c in cells])
            here.set_data([cells[-1][0]] if cells else [], [cells[-1][1]] if cells else [])
            goal.set_data(*(([state.intent[0][0]], [state.intent[0][1]]) if state.intent else ([], [])))
        if view.status is not None and not self.marks:
            target, declared = view.status.get("target"), view.status.get("declared_cell")
            if target is not None:
                self.marks += self.ax.plot(*target, "*", color="tab:red", ms=14, mec="white", label="target")
            if declared is not None:
                self.marks += self.ax.plot(*declared, "s", mfc="none", mec="tab:orange", ms=12, mew=2, label="declared")
            self._legend()
        cell, p = view.max_probability()
        self.ax.set_title(f"t = {view.mission_time():.1f}   max P {p:.3f} at {cell}", fontsize=9)


class LivePlot:
    """A matplotlib window of a :class:`MissionView`; open one with :func:`open_live_plot`."""

    def __init__(self, plt: Any, view: MissionView) -> None:
        self.plt = plt
        self.figure = plt.figure(f"swarm-search mission {view.mission}", figsize=(6, 6))
        self.drawing = _MapDrawing(self.figure.add_subplot(), view.b)
        plt.show(block=False)

    @property
    def open(self) -> bool:
        """Whether the window is still open (the user may close it; the monitor then goes on without it)."""
        return bool(self.plt.fignum_exists(self.figure.number))

    def draw(self, view: MissionView) -> None:
        """Redraw the window from ``view``."""
        self.drawing.update(view)
        self.figure.canvas.draw_idle()
        self.pump()

    def pump(self) -> None:
        """Let the window handle its events (resizing, closing) without blocking."""
        self.figure.canvas.flush_events()


def open_live_plot(view: MissionView, err: IO[str]) -> LivePlot | None:
    """A window of ``view``, or None, with a warning on ``err``, when no window can open here."""
    if not _has_display():
        print("monitor: --plot: no display (DISPLAY is not set): showing the terminal view only", file=err)
        return None
    try:
        import matplotlib.pyplot as plt

        backend = str(plt.get_backend()).lower()
        if backend in _NON_INTERACTIVE:
            print(f"monitor: --plot: matplotlib's backend {backend!r} cannot open a window: terminal only", file=err)
            return None
        return LivePlot(plt, view)
    except Exception as error:  # a broken GUI toolkit must not cost the monitor
        print(f"monitor: --plot: no window ({error}): showing the terminal view only", file=err)
        return None


# -------------------------------------------------------------------------------------- commands


def add_monitor_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``monitor``: the mission, its parameters and its key as the other processes have them, the
    network flags."""
    parser.add_argument("--mission", type=int, default=1, help="mission id (u32; default: 1)")
    add_param_options(parser)
    add_key_arguments(parser)
    parser.add_argument("--record", type=Path, metavar="FILE", help="record the mission to FILE (JSON lines)")
    parser.add_argument("--plot", action="store_true", help="also show the map in a matplotlib window")
    parser.add_argument("--interval", type=float, default=1.0, help="seconds between status blocks (default: 1)")
    parser.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds (default: at the status)"
    )
    add_network_arguments(parser)


def monitor_main(argv: Sequence[str] | None = None) -> int:
    """``monitor``: 0 when the world's status was seen, 1 when it ended otherwise, 2 for bad flags,
    128 + the signal's number when stopped by SIGINT or SIGTERM."""
    parser = argparse.ArgumentParser(prog="swarm-search monitor", description="Watch (and record) a running mission.")
    add_monitor_arguments(parser)
    return monitor_command(parser.parse_args(argv))


def monitor_command(args: argparse.Namespace) -> int:
    """``monitor`` on arguments parsed by a parser set up with :func:`add_monitor_arguments`."""
    try:
        key = key_from_args(args)
        params = params_from_args(args)
        if not (math.isfinite(args.interval) and args.interval > 0):
            raise ValueError(f"--interval={args.interval}: must be a finite number of seconds > 0")
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration={args.duration}: must be a number of seconds > 0")
        conf = config_from_args(args)
    except (ValueError, OSError) as error:
        print(f"monitor: {error}", file=sys.stderr)
        return 2
    with contextlib.ExitStack() as stack:
        try:
            record = None if args.record is None else stack.enter_context(args.record.open("w", encoding="utf-8"))
        except OSError as error:
            print(f"monitor: --record: {error}", file=sys.stderr)
            return 2
        monitor = stack.enter_context(Monitor(conf, args.mission, params, key, record))
        monitor.catch_up()
        return watch(monitor, args.interval, args.duration, args.plot)


@contextlib.contextmanager
def _stop_signals() -> Iterator[list[int]]:
    """While inside: SIGINT and SIGTERM append their number to the list instead of stopping the process."""
    caught: list[int] = []
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread: the signals stay as they are
            previous[sig] = signal.signal(sig, lambda signum, frame: caught.append(signum))
    try:
        yield caught
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def watch(
    monitor: Monitor,
    interval: float,
    duration: float | None,
    plot: bool = False,
    out: IO[str] | None = None,
) -> int:
    """Drive an entered :class:`Monitor` until the status (then :data:`SETTLE`), the world's token going,
    ``duration`` seconds or SIGINT/SIGTERM; prints the view every ``interval`` seconds on ``out``
    (stdout by default). Returns :func:`monitor_main`'s exit status."""
    out = sys.stdout if out is None else out
    view = monitor.view
    live = open_live_plot(view, sys.stderr) if plot else None
    tty = out.isatty()
    shown = 0
    now = time.monotonic()
    deadline = math.inf if duration is None else now + duration
    next_draw = now
    settle_until = math.inf
    reason = None
    with _stop_signals() as caught:
        while reason is None:
            busy = monitor.poll()
            now = time.monotonic()
            if settle_until == math.inf and (view.status is not None or view.world_alive is False):
                settle_until = now + SETTLE
            if now >= settle_until:
                reason = "status" if view.status is not None else "world gone"
            elif now >= deadline:
                reason = "duration"
            elif caught:
                reason = "signal"
            if now >= next_draw or reason is not None:
                block = format_view(view, monitor.rejections())
                # on a terminal, go back to the previous block's first line and clear down from there
                out.write((f"\x1b[{shown}F\x1b[J" if tty and shown else "") + block + "\n" + ("" if tty else "\n"))
                out.flush()
                shown = block.count("\n") + 1
                next_draw = now + interval
                if monitor.record is not None:
                    monitor.record.flush()
                if live is not None and live.open:
                    live.draw(view)
            elif live is not None and live.open:
                live.pump()
            if not busy:
                time.sleep(0.005)
    monitor.end(reason)
    if view.status is not None:
        print(format_outcome(view.status), file=out)
    else:
        print(f"monitor: ended ({reason}) without the world's status", file=out)
    out.flush()
    if reason == "signal":
        return 128 + caught[0]
    return 0 if view.status is not None else 1


# ---------------------------------------------------------------------------------------- replay


@dataclass
class Recording:
    """A recording read by :func:`load_recording`: its header and events, with their line numbers."""

    path: Path
    header: dict[str, Any]
    events: list[tuple[int, dict[str, Any]]]
    """``(line number, event)``, in the file's order."""

    def view(self) -> MissionView:
        """A fresh view of the recording's mission and grid."""
        return MissionView(int(self.header["mission"]), SearchParams(**self.header["params"]))

    def apply(self, view: MissionView, line: int, event: dict[str, Any]) -> None:
        """``view.apply(event)``, a malformed event raising :class:`RecordingError` naming its line."""
        try:
            view.apply(event)
        except (KeyError, TypeError, ValueError) as error:
            raise RecordingError(
                f"{self.path}: line {line}: malformed {event.get('type')!r} event: {error!r}"
            ) from None


def load_recording(path: Path | str) -> Recording:
    """The recording in ``path``; :class:`RecordingError` if it is missing or not a recording of :data:`VERSION`.

    Only the lines' syntax and the header are checked here; a malformed event is found when it is applied.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise RecordingError(f"{path}: cannot be read: {error}") from None
    objects = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except ValueError:
            raise RecordingError(f"{path}: line {number}: not JSON") from None
        if not isinstance(obj, dict):
            raise RecordingError(f"{path}: line {number}: not a JSON object")
        objects.append((number, obj))
    if not objects:
        raise RecordingError(f"{path}: empty: no header")
    number, header = objects[0]
    if header.get("format") != FORMAT:
        raise RecordingError(f"{path}: line {number}: not a {FORMAT} header")
    if header.get("version") != VERSION:
        raise RecordingError(f"{path}: line {number}: version {header.get('version')!r}, this replay reads {VERSION}")
    params, mission = header.get("params"), header.get("mission")
    if not isinstance(params, dict):
        raise RecordingError(f"{path}: line {number}: params {params!r} is not an object of the mission's parameters")
    if isinstance(mission, bool) or not isinstance(mission, int):
        raise RecordingError(f"{path}: line {number}: mission {mission!r} is not an integer")
    for number, event in objects[1:]:
        t = event.get("t")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise RecordingError(f"{path}: line {number}: an event needs a time t (seconds), got {t!r}")
    recording = Recording(path, header, objects[1:])
    try:
        recording.view()
    except (TypeError, ValueError) as error:
        raise RecordingError(f"{path}: line {objects[0][0]}: {error}") from None
    return recording


def _frame(figure: Any) -> Any:
    from PIL import Image

    figure.canvas.draw()
    rgba = np.asarray(figure.canvas.buffer_rgba())
    return Image.fromarray(rgba[..., :3]).quantize(colors=128)


def replay(recording: Recording, out: Path | str, gif: bool = False, fps: float = 10.0, frames: int = 60) -> list[Path]:
    """Draw ``recording`` into folder ``out``: ``final.png``, and ``replay.gif`` with ``gif``; the paths written.

    The GIF has ``frames`` frames evenly spaced in wall time from the first drone message recorded to the
    last, ``fps`` a second (consecutive equal frames are merged into a longer one). Raises
    :class:`RecordingError` for a malformed event, before anything is written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if gif and not (frames >= 1 and fps > 0):
        raise ValueError(f"frames={frames}, fps={fps}: a GIF needs at least one frame and fps > 0")
    out = Path(out)
    view = recording.view()
    # the frames span the drones' messages: not the wait for the mission to start, nor the end's settling
    moments = [float(event["t"]) for _, event in recording.events if event.get("type") in _DRONE_MESSAGES]
    times = list(np.linspace(min(moments, default=0.0), max(moments, default=0.0), frames)) if gif else []
    movie = Figure(figsize=(5, 5), dpi=80, layout="constrained")
    FigureCanvasAgg(movie)  # the frames are read from its pixels
    drawing = _MapDrawing(movie.add_subplot(), view.b)
    images = []
    timeline: list[tuple[float, float]] = []
    for line, event in recording.events:
        while times and float(event["t"]) > times[0]:
            times.pop(0)
            drawing.update(view)
            images.append(_frame(movie))
        recording.apply(view, line, event)
        if event.get("type") == "evidence":
            timeline.append((view.t, view.max_probability()[1]))
    for _ in times:
        drawing.update(view)
        images.append(_frame(movie))
    figure = Figure(figsize=(11, 4.8), layout="constrained")
    ax_map, ax_p = figure.subplots(1, 2, width_ratios=(1.1, 1))
    final = _MapDrawing(ax_map, view.b)
    final.update(view)
    figure.colorbar(final.image, ax=ax_map, shrink=0.8, label="P (target present)")
    if timeline:
        ax_p.plot(*zip(*timeline), "-", color="tab:blue")
    ax_p.set_xlabel("monitor wall time (s)")
    ax_p.set_ylabel("max P of the fused map")
    ax_p.set_ylim(0.0, 1.02)
    ax_p.grid(alpha=0.3)
    outcome = format_outcome(view.status) if view.status is not None else "no status recorded"
    ax_p.set_title(outcome.removeprefix("outcome: "), fontsize=8, wrap=True)
    figure.suptitle(f"mission {view.mission}: {len(view.drones)} drone(s)", fontsize=10)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "final.png"]
    figure.savefig(written[0], dpi=100)
    if gif:
        written.append(out / "replay.gif")
        images[0].save(written[1], save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return written


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``replay``."""
    parser.add_argument("file", type=Path, help="a recording made by monitor --record")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the figures")
    parser.add_argument("--gif", action="store_true", help="also write an animated GIF (DIR/replay.gif)")
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second of the GIF (default: 10)")
    parser.add_argument("--frames", type=int, default=60, help="number of frames of the GIF (default: 60)")


def replay_main(argv: Sequence[str] | None = None) -> int:
    """``replay``: draw a recording; 0 when written, 2 for bad flags or a missing or malformed file."""
    parser = argparse.ArgumentParser(prog="swarm-search replay", description="Draw a recording of monitor --record.")
    add_replay_arguments(parser)
    args = parser.parse_args(argv)
    if not (math.isfinite(args.fps) and 0 < args.fps <= 100):
        parser.error(f"--fps={args.fps}: must be in (0, 100]")
    if not 1 <= args.frames <= 10_000:
        parser.error(f"--frames={args.frames}: must be in [1, 10000]")
    try:
        written = replay(load_recording(args.file), args.out, gif=args.gif, fps=args.fps, frames=args.frames)
    except RecordingError as error:
        print(f"replay: {error}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0
