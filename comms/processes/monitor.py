"""``monitor``: watch a running mission live, and record it.

``monitor`` joins mission ``M`` as a listener: it declares no token and publishes nothing, so the drones
and the world neither see it nor wait for it. On joining it asks the drones up then for a keyframe of
their evidence (:meth:`Monitor.catch_up`; a drone answers in its own loop, and what it sends its peers
next is unaffected), so that a monitor started mid-mission shows the whole map at once. One Zenoh
session holds ring-channel subscriptions, drained by the monitor's own loop, to:

| key                                                    | taken as                                             |
|--------------------------------------------------------|------------------------------------------------------|
| ``swarm/<M>/drone/*/evidence``, ``/pose``, ``/intent`` | codec messages (:class:`comms.wire.codec.Decoder`)   |
| ``swarm/<M>/drone/*/report``, ``/declare``             | sealed objects (:func:`comms.wire.protocol.unseal_from`) |
| ``swarm/<M>/alive/*``, ``swarm/<M>/world/alive``       | liveliness (with history: the tokens already up)     |
| ``swarm/<M>/world/status``                             | the sealed outcome: the monitor then stops           |

Everything is checked as the agents and the world check it, with the mission's key: a message must
decode (tag included, replays rejected) and name mission ``M``; a control object must carry a valid tag
and name ``M`` and the drone of its key. Whatever fails is dropped and counted by reason (the codec's
:data:`~comms.wire.codec.REASONS`, plus ``bad_key``, ``not_put``, ``other_mission``, ``bad_control``,
``bad_status`` and ``unexpected``); nothing a sender puts on the wire can stop the monitor.

The view (:class:`MissionView`) is the fused map ``prior + Σ_j E_j`` over every drone ``j``, each scan
batch applied once as in :class:`swarm.fusion.Fusion`, with each drone's last pose (cell, phase,
clock), intent, declaration, counters and liveliness. Every ``--interval`` seconds it prints a status
block (redrawn in place on a terminal, appended otherwise)::

    mission 7  t 412.0  world up  drones 2 (2 alive)  max P 0.9731 at (35, 21)  rejected 0
       id  cell       phase     clock  alive   msgs  intent
        0  (35, 20)   scan      412.0  yes      131  (35, 21) x 8
        1  (12, 30)   fly       398.0  yes      117  -

``--plot`` adds a matplotlib window when there is a display (:mod:`comms.cli.monitor`; a warning otherwise,
and the terminal view goes on).

The view and the recording are :mod:`comms.wire.recording`'s.
"""

from __future__ import annotations

import collections
import contextlib
import datetime
import json
import math
import secrets
import signal
import sys
import time
from collections.abc import Callable, Iterator
from types import TracebackType
from typing import IO, Any, Final, Protocol

import zenoh

from comms.wire.codec import Decoder
from comms.wire.identity import WORLD, Roster
from comms.wire.message import Kind, Message, Phase
from comms.wire.protocol import (
    ALIVE,
    CHANNELS,
    KEYFRAME,
    ParsedKey,
    alive_key,
    control_key,
    drone_key,
    parse_key,
    parse_world_alive_key,
    run_key,
    seal,
    unseal_from,
    world_key,
)
from comms.wire.recording import (
    FORMAT,
    PHASES,
    VERSION,
    MissionView,
    batch_json,
    cell_of,
    format_outcome,
    format_view,
)
from swarm.params import SearchParams

NOT_SEEN_AFTER: Final = 60.0
"""Wall seconds after which a monitor that has seen no world says so on stderr (once): a wrong ``--mission``
(launch draws its id at random), endpoint or key looks the same as a mission not started yet."""
SETTLE: Final = 0.5
"""Wall seconds the monitor keeps draining after the status (or the world's token going), for the
messages still on their way: the status travels from the world, the last evidence from the drones."""

TOKENS: Final = (ALIVE, "world")
"""The liveliness sources of :meth:`Monitor.poll`: taken also while the run's key is not known."""
EVERY_WORLD_ALIVE: Final = "swarm/*/world/alive"
"""The liveliness tokens of every mission's world, which :meth:`Monitor.neighbourhood` lists."""

RUN_WAIT: Final = 5.0
"""Wall seconds a monitor waits on entering for the world to give the run's nonce."""
RUN_RETRY: Final = 0.5
"""Wall seconds between two asks for the run's nonce while the world is not up."""
_RING: Final = 4096
"""Capacity of each subscription's ring, and the most samples :meth:`Monitor.poll` takes from one."""


class Monitor:
    """A passive listener on mission ``mission``: its :class:`MissionView`, fed by :meth:`poll`.

    Use it as a context manager (entering opens the session with ``config`` and subscribes; leaving
    closes it). ``key`` is the mission's key (None: insecure). ``record``, if given, is a text file
    that receives the recording's header now and every event as it is taken in. ``roster``: the mission's
    identities (:mod:`comms.wire.identity`), if it has them: then the monitor takes only what its sender signed,
    the world's replies and status only if the world did, and evidence only from its origin.
    """

    def __init__(
        self,
        config: zenoh.Config,
        mission: int,
        params: SearchParams,
        key: bytes | None,
        record: IO[str] | None = None,
        roster: Roster | None = None,
    ) -> None:
        self.config = config
        self.roster = roster
        self.mission = mission
        self.base_key = key
        """The mission's key: the run query and its answer are sealed under it."""
        self.key: bytes | None = None if key is None else b""
        """This run's key once :meth:`learn_run` has it (None: insecure; empty: not yet, nothing checks)."""
        self.view = MissionView(mission, params)
        self.decoder = Decoder(params.b, params=params.fingerprint(), key=self.key, reject_replays=True, roster=roster)
        self._next_ask = 0.0
        self.rejected: collections.Counter[str] = collections.Counter()
        """Samples dropped by the monitor's own checks, by reason (the decoder counts its own)."""
        self.record = record
        self.began = time.monotonic()
        self._stack: contextlib.ExitStack | None = None
        self._session: zenoh.Session | None = None
        self._sources: list[tuple[str, zenoh.Subscriber[zenoh.Handler[zenoh.Sample]]]] = []
        """What :meth:`poll` drains: (source, subscriber), the source a channel, ``declare``, ``report``,
        ``status``, :data:`~comms.net.zenoh_bus.ALIVE` or ``world``."""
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
        self.learn_run(timeout=RUN_WAIT)
        return self

    def learn_run(self, timeout: float = 1.0) -> bool:
        """Ask the world for this run's nonce (with a fresh challenge); whether the run's key is known.

        Every message of a keyed mission but the start exchange is tagged under the run's key: until it
        is known, everything is rejected (``bad_tag``). Anyone may answer the query: the first answer the
        mission's key authenticates, repeating the challenge, is kept. Asked again by :meth:`poll` while
        the world is not up. In a mission with identities the reply is the world's, signed: checked against the
        roster if the monitor has one; without, it takes the roster the reply carries, on the key's word (as a
        monitor of a mission without identities takes everything), and checks every signature from then on.
        """
        if self.base_key is None or self.key:
            return True
        if self._session is None:
            raise RuntimeError("Monitor is not open: use it as a context manager")
        challenge = secrets.token_hex(16)
        replies = self._session.get(
            world_key(self.mission, "run"),
            payload=seal({"kind": "run", "mission": self.mission, "challenge": challenge}, None),
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=timeout,
        )
        for reply in replies:
            answer = None if reply.ok is None else self._run_reply(reply.ok.payload.to_bytes())
            run = None if answer is None or answer.get("challenge") != challenge else answer.get("run")
            if answer is not None and isinstance(run, str) and len(run) == 32:
                if self.roster is None and "roster" in answer:
                    try:
                        self.roster = Roster.from_dict(answer["roster"])
                    except ValueError:
                        self.rejected["bad_run_reply"] += 1
                        continue
                    self.decoder.roster = self.roster
                self.key = run_key(self.base_key, bytes.fromhex(run))
                self.decoder.key = self.key
                return True
            self.rejected["bad_run_reply"] += 1
        return False

    def _run_reply(self, data: bytes) -> dict[str, Any] | None:
        """The world's run reply in ``data``: signed by the world if this monitor has the roster; else as a
        mission without identities seals it, or with a signature it cannot check yet."""
        assert self.base_key is not None
        if self.roster is not None:
            return unseal_from(data, self.base_key, self.mission, None, "run-reply", self.roster, WORLD)
        plain = unseal_from(data, self.base_key, self.mission, None, "run-reply")
        if plain is not None and "roster" not in plain:
            return plain
        return unseal_from(data, self.base_key, self.mission, None, "run-reply", signed=True)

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

    def neighbourhood(self, timeout: float = 1.0) -> tuple[int, list[int]]:
        """What this monitor's session reaches: the number of Zenoh peers and routers it is linked to, and the
        missions whose world's liveliness token it sees (ascending), its own among them if its world is up.

        A monitor that sees no world of its mission says so with these (:func:`watch`): no link at all means the
        endpoints are down or refused its credentials (which are the mission's: another ``--mission`` or another
        key is refused at the handshake, and Zenoh's ``open`` still succeeds), worlds of other missions mean
        a wrong ``--mission`` among links that admit it (missions without a key)."""
        if self._session is None:
            raise RuntimeError("Monitor is not open: use it as a context manager")
        info = self._session.info
        links = len(list(info.peers_zid())) + len(list(info.routers_zid()))
        missions = set()
        for reply in self._session.liveliness().get(EVERY_WORLD_ALIVE, timeout=timeout):
            mission = None if reply.ok is None else parse_world_alive_key(reply.ok.key_expr)
            if mission is not None:
                missions.add(mission)
        return links, sorted(missions)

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
        if self.key == b"" and time.monotonic() >= self._next_ask:
            self._next_ask = time.monotonic() + RUN_RETRY
            self.learn_run(timeout=RUN_RETRY / 2)
        # Until the run's key is known, the mission's messages stay in their rings (bounded: a flood costs only the
        # oldest), to be checked once it is: a monitor started before the world then misses none of them.
        waiting = self.key == b""
        handled = 0
        for source, subscriber in self._sources:
            if waiting and source not in TOKENS:
                continue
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
            if put and self.key == b"":
                self._next_ask = 0.0  # the world is up: ask it for the run now rather than at the next retry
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
            status = unseal_from(sample.payload.to_bytes(), self.key, self.mission, None, "status", self.roster, WORLD)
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
        if self.roster is not None and message.sender != message.origin:
            self.rejected["not_from_origin"] += 1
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
        obj = unseal_from(data, self.key, self.mission, drone, what, self.roster, drone)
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
                    "cell": list(cell_of((obj["x"], obj["y"]), self.view.b)),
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


class LiveView(Protocol):
    """A window that shows a :class:`MissionView` as :func:`watch` goes (``monitor --plot``'s:
    :class:`comms.cli.monitor.LivePlot`)."""

    @property
    def open(self) -> bool:
        """Whether the window is still open (the user may close it; the monitor then goes on without it)."""
        ...

    def draw(self, view: MissionView) -> None:
        """Redraw the window from ``view``."""
        ...

    def pump(self) -> None:
        """Let the window handle its events without blocking."""
        ...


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


def not_seen(mission: int, links: int, missions: list[int]) -> str:
    """The monitor's line when it has seen no world of ``mission`` for :data:`NOT_SEEN_AFTER` seconds, from what
    its session reaches (:meth:`Monitor.neighbourhood`)."""
    head = f"monitor: no world of mission {mission} seen in {NOT_SEEN_AFTER:.0f} s"
    if links == 0:
        return (
            f"{head}; this session is linked to no Zenoh peer: the endpoints (-e) are down, or they refused its "
            "credentials, which are the mission's and the key's (check --mission: launch draws one at random unless "
            "given --mission, and its join line on stderr names it; and the key)"
        )
    seen = ", ".join(map(str, missions)) if missions else "none"
    return (
        f"{head}; linked to {links} Zenoh peer(s), worlds seen of missions: {seen} (check --mission: launch draws "
        "one at random unless given --mission, and its join line on stderr names it)"
    )


def watch(
    monitor: Monitor,
    interval: float,
    duration: float | None,
    plot: Callable[[MissionView], LiveView | None] | None = None,
    out: IO[str] | None = None,
) -> int:
    """Drive an entered :class:`Monitor` until the status (then :data:`SETTLE`), the world's token going,
    ``duration`` seconds or SIGINT/SIGTERM; prints the view every ``interval`` seconds on ``out``
    (stdout by default), and draws it with ``plot``'s window if it opens one. Returns ``monitor``'s exit
    status: 0 when the world's status was seen, 1 when it ended otherwise, 128 + the signal's number when
    stopped by SIGINT or SIGTERM."""
    out = sys.stdout if out is None else out
    view = monitor.view
    began = time.monotonic()
    warned = False
    live = plot(view) if plot is not None else None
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
            if not warned and view.world_alive is None and now - began >= NOT_SEEN_AFTER:
                warned = True
                print(not_seen(monitor.mission, *monitor.neighbourhood()), file=sys.stderr, flush=True)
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
