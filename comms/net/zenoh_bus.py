"""The Zenoh transport: one drone's (or the world's) endpoint on the swarm's network.

The bytes are the codec's (:func:`comms.wire.codec.encode`), the same ones the in-process bus
(:mod:`comms.wire.bus`) carries; this module moves them and never looks inside. Its keys are
:mod:`comms.wire.protocol`'s: a drone's ``evidence``, ``pose`` and ``intent`` puts, its ``keyframe``
queryable and its liveliness token. Anything else that arrives is counted in :attr:`ZenohBus.rejected`
and dropped.

A :class:`ZenohBus` is driven by its owner's loop: what arrives is checked on zenoh-python's callback
thread (the key, and the owner's ``admit``, e.g. the message's tag) and queued per origin
(:class:`comms.wire.intake.Intake`), and :meth:`ZenohBus.drain` takes it out (and answers keyframe queries) on
the owner's thread, so a step sees a well-defined batch and the owner's state is never touched
concurrently::

    conf = make_config(listen=["tcp/127.0.0.1:7447"], multicast_scouting=False)
    with ZenohBus(conf, mission=7, drone_id=0) as bus:
        bus.set_keyframe_provider(lambda: encode(keyframe_message()))
        while running:
            bus.publish("pose", encode(pose_message()))
            for channel, sender, data in bus.drain():
                message = decoder.decode(data)  # None (and counted) if the bytes are not a message
"""

from __future__ import annotations

import collections
import contextlib
import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Final

import zenoh

from comms.wire.bus import LinkCounters
from comms.wire.intake import Intake, Refused
from comms.wire.peer import Channel
from comms.wire.protocol import (
    ALIVE,
    CHANNELS,
    KEYFRAME,
    MAX_DRONE,
    MAX_MISSION,
    ParsedKey,
    alive_key,
    check_id,
    drone_key,
    parse_drone_id,
    parse_key,
)
from swarm.files import check_input_file

MODES: Final = ("peer", "client", "router")
"""Zenoh session modes."""

# An evidence message carries scans the receivers have nowhere else until the next log, and an intent
# changes their decisions (and in lockstep each is counted and waited for): their puts wait while the
# link's queue is full (Zenoh closes a link that stays full, after 5 s by default). A pose is superseded
# by the next one and only a monitor reads it: dropping it is cheaper than stalling the owner's loop.
CONTROL_CONGESTION: Final = zenoh.CongestionControl.BLOCK
"""Congestion control of the control messages (declarations, reports, the status): few and small, and a
lost one would stall the mission."""

_CONGESTION: Final = {
    "evidence": zenoh.CongestionControl.BLOCK,
    "pose": zenoh.CongestionControl.DROP,
    "intent": zenoh.CongestionControl.BLOCK,
}


def make_config(
    mode: str | None = "peer",
    connect: Iterable[str] = (),
    listen: Iterable[str] = (),
    config_file: str | Path | None = None,
    multicast_scouting: bool = True,
    extra: Iterable[str] = (),
) -> zenoh.Config:
    """A Zenoh configuration: ``config_file`` (if any) with these settings on top.

    ``mode`` is one of :data:`MODES` (None keeps the file's, or Zenoh's default, peer);
    ``connect`` and ``listen`` are endpoints such as ``"tcp/127.0.0.1:7447"`` (empty keeps the
    file's); ``extra`` items are ``KEY:VALUE`` strings as in zenoh-python's ``--cfg``, where VALUE is
    JSON5 text (``"transport/unicast/max_links:2"``), applied last. Raises :class:`ValueError` for a
    setting Zenoh refuses, and for a configuration file that is not a readable regular file of at most
    :data:`MAX_CONFIG_BYTES` (a FIFO or ``/dev/zero`` would hold Zenoh's reader) or that Zenoh cannot read.
    """
    for name, value in (("connect", connect), ("listen", listen), ("extra", extra)):
        # a lone string would otherwise be taken for a list of one-character endpoints
        if isinstance(value, str):
            raise TypeError(f"{name}: must be a list of strings, not a string: [{value!r}]")
    if config_file is not None:
        check_input_file("config_file", config_file, MAX_CONFIG_BYTES)
        try:
            conf: zenoh.Config = zenoh.Config.from_file(str(config_file))
        except zenoh.ZError as error:
            raise ValueError(f"config_file={config_file}: {zenoh_message(error)}") from None
    else:
        conf = zenoh.Config()
    settings: list[tuple[str, str]] = []
    if mode is not None:
        if mode not in MODES:
            raise ValueError(f"mode: must be one of {MODES}, got {mode!r}")
        settings.append(("mode", json.dumps(mode)))
    for key, endpoints in (("connect/endpoints", list(connect)), ("listen/endpoints", list(listen))):
        if endpoints:
            settings.append((key, json.dumps(endpoints)))
    if not multicast_scouting:
        settings.append(("scouting/multicast/enabled", json.dumps(False)))
    for item in extra:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ValueError(f"extra: expected KEY:VALUE, got {item!r}")
        settings.append((key, value))
    for key, value in settings:
        try:
            conf.insert_json5(key, value)
        except zenoh.ZError as error:
            raise ValueError(f"zenoh config {key}={value}: {zenoh_message(error)}") from None
    return conf


MAX_CONFIG_BYTES: Final = 1 << 20
"""Largest Zenoh configuration file read (``-c``)."""


@dataclass(frozen=True)
class NetworkConfig:
    """Where and how a process's Zenoh sessions connect: :func:`make_config`'s settings, as zenoh-python's
    standard flags give them (``-m``, ``-e``, ``-l``, ``-c``, ``--no-multicast-scouting``, ``--cfg``;
    :func:`comms.cli.options.network_from_args` checks each flag and builds one)."""

    mode: str | None = None
    """One of :data:`MODES`, or None: the configuration file's, else Zenoh's default (peer)."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to (``tcp/127.0.0.1:7447``)."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on."""
    config_file: str | None = None
    """A Zenoh configuration file (JSON5 or YAML) the settings go on top of."""
    multicast_scouting: bool = True
    extra: tuple[str, ...] = ()
    """``KEY:VALUE`` settings applied last (``--cfg``)."""

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"-m/--mode={self.mode}: must be one of {MODES}")
        for name in ("connect", "listen", "extra"):
            value = getattr(self, name)
            if isinstance(value, str) or not all(isinstance(item, str) for item in value):
                raise TypeError(f"{name}: must be a sequence of strings, got {value!r}")
            object.__setattr__(self, name, tuple(value))

    def zenoh_config(self) -> zenoh.Config:
        """A fresh Zenoh configuration of these settings (:func:`make_config`; ValueError for one Zenoh refuses)."""
        return make_config(
            mode=self.mode,
            connect=self.connect,
            listen=self.listen,
            config_file=self.config_file,
            multicast_scouting=self.multicast_scouting,
            extra=self.extra,
        )


def zenoh_message(error: BaseException) -> str:
    """A Zenoh error as one line, without the Rust source locations it names (``at /root/.cargo/...rs:86.``)."""
    import re

    text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(error))
    return " ".join(text.split())


class ZenohBus:
    """One drone's endpoint (or, with ``drone_id=None``, the world's) on mission ``mission``.

    Use it as a context manager: entering opens the session and declares the subscribers to
    ``channels`` of every other drone, the liveliness subscriber, and for a drone its publishers,
    its keyframe queryable and, last, its liveliness token, so that a peer that sees the token also
    knows the subscriptions; leaving undeclares all of it and closes the session, also when an
    exception is raised. A peer sees the token go at once when the bus is left, or after Zenoh's
    lease (10 s by default) when the process dies on a silent link.

    Not thread-safe: one thread calls the methods. Each sample is checked as it arrives: its key must be
    one of this mission's data keys of another drone, and ``admit(data)``, if given, must not raise
    :class:`~comms.wire.intake.Refused` (the owner's check, e.g. the tag under the run's key: forged samples are
    then dropped before they take any room). What passes waits in a queue of ``queue`` samples per channel
    and sending drone; a sample arriving at a full queue is dropped and counted in :attr:`overflowed`.
    Samples from this drone's own session are not delivered; samples that other sessions put on
    this drone's id are dropped and counted as ``"own_id"``: another process uses the same id.
    """

    def __init__(
        self,
        config: zenoh.Config,
        mission: int,
        drone_id: int | None,
        channels: Sequence[Channel] = CHANNELS,
        queue: int = 4096,
        admit: Callable[[bytes], None] | None = None,
    ) -> None:
        if drone_id is not None:
            check_id("drone_id", drone_id, MAX_DRONE)
        channels = tuple(channels)
        if any(channel not in CHANNELS for channel in channels) or len(set(channels)) != len(channels):
            raise ValueError(f"channels: must be distinct items of {CHANNELS}, got {channels!r}")
        if isinstance(queue, bool) or not isinstance(queue, int) or queue < 1:
            raise ValueError(f"queue: must be an integer >= 1, got {queue!r}")
        self.config: zenoh.Config = config
        """Configuration the session is opened with."""
        self.mission: int = check_id("mission", mission, MAX_MISSION)
        """Mission id, the second chunk of every key."""
        self.drone_id: int | None = drone_id
        """This drone's id, or None for an endpoint that only listens (the world, a monitor)."""
        self.channels: tuple[Channel, ...] = channels
        """Channels received by :meth:`drain`."""
        self.queue: int = queue
        """Capacity of each channel's queue per sending drone."""
        self.admit: Callable[[bytes], None] | None = admit
        """The owner's check of each sample's payload, on the callback thread (raises ``Refused``)."""
        self.counters: LinkCounters = LinkCounters()
        """Messages and bytes sent (publications, keyframe replies) and received (drained, keyframes);
        ``messages_lost`` stays 0, as Zenoh does not report what it drops."""
        self._rejected: collections.Counter[str] = collections.Counter()
        self._intake: Intake[zenoh.Sample, tuple[Channel, int, bytes]] = Intake(self._check, queue)
        self._provider: Callable[[], bytes | None] | None = None
        self._copy_provider: Callable[[int], bytes | None] | None = None
        self._stack: contextlib.ExitStack | None = None
        self._session: zenoh.Session | None = None
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._liveliness: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]] | None = None
        self._queryable: zenoh.Queryable[zenoh.Handler[zenoh.Query]] | None = None
        self._peers: set[int] = set()

    @property
    def rejected(self) -> collections.Counter[str]:
        """What arrived and was dropped, by reason: ``bad_key`` (not one of this mission's keys),
        ``own_id`` (another session on this drone's id), ``not_put`` (a delete sample on a data key),
        ``reply_failed`` (Zenoh refused a keyframe reply), ``bad_query`` (a keyframe query naming no valid
        other drone), and the reasons of the owner's ``admit``."""
        return self._rejected + self._intake.rejected

    @property
    def overflowed(self) -> int:
        """Samples dropped because their channel's queue for their sender was full (``queue`` samples waiting):
        drain more often, or raise ``queue``."""
        return self._intake.overflowed

    @property
    def rejected_keys(self) -> int:
        """Number of samples, tokens and replies dropped because their key is not one of this mission's."""
        return self.rejected["bad_key"]

    def __enter__(self) -> ZenohBus:
        if self._stack is not None:
            raise RuntimeError("ZenohBus is already open")
        stack = contextlib.ExitStack()
        try:
            self._open(stack)
        except BaseException:
            stack.close()
            self._forget()
            raise
        self._stack = stack
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> None:
        stack, self._stack = self._stack, None
        self._forget()
        if stack is not None:
            stack.close()

    def _open(self, stack: contextlib.ExitStack) -> None:
        # ExitStack undoes in reverse, so the token declared last goes first: peers stop counting on
        # this drone before its queryable and subscriptions disappear, and the session closes last.
        session = stack.enter_context(zenoh.open(self.config))
        self._session = session
        ring = zenoh.handlers.RingChannel
        for channel in self.channels:
            subscriber = session.declare_subscriber(
                drone_key(self.mission, "*", channel), self._intake, allowed_origin=zenoh.Locality.REMOTE
            )
            self._subscribers.append(stack.enter_context(subscriber))
        self._liveliness = stack.enter_context(
            session.liveliness().declare_subscriber(alive_key(self.mission, "*"), ring(self.queue), history=True)
        )
        if self.drone_id is None:
            return
        for channel in CHANNELS:
            self._publishers[channel] = stack.enter_context(
                session.declare_publisher(
                    drone_key(self.mission, self.drone_id, channel), congestion_control=_CONGESTION[channel]
                )
            )
        self._queryable = stack.enter_context(
            session.declare_queryable(drone_key(self.mission, self.drone_id, KEYFRAME), ring(self.queue))
        )
        stack.enter_context(session.liveliness().declare_token(alive_key(self.mission, self.drone_id)))

    def _forget(self) -> None:
        self._session = None
        self._subscribers = []
        self._publishers = {}
        self._liveliness = None
        self._queryable = None
        self._peers = set()

    def _require_open(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("ZenohBus is not open: use it as a context manager (with ZenohBus(...) as bus:)")
        return self._session

    def publish(self, channel: Channel, data: bytes | bytearray) -> None:
        """Put ``data`` on this drone's ``channel``; it reaches the peers subscribed to it.

        Evidence waits while the link's send queue is full; a pose or intent is dropped then.
        """
        self._require_open()
        if self.drone_id is None:
            raise ValueError("publish: an endpoint without a drone_id has no channels to publish on")
        if channel not in CHANNELS:
            raise ValueError(f"channel: must be one of {CHANNELS}, got {channel!r}")
        if not isinstance(data, (bytes, bytearray)):
            raise TypeError(f"data: must be bytes or bytearray, got {type(data).__name__}")
        self._publishers[channel].put(data)
        self.counters.messages_sent += 1
        self.counters.bytes_sent += len(data)

    def set_keyframe_provider(self, provider: Callable[[], bytes | None] | None) -> None:
        """Answer keyframe queries with ``provider()`` (None: do not answer).

        It is called on the owner's thread, inside :meth:`drain`, at most once per drain however
        many queries are pending: a requester waits up to one step of the owner's loop.
        """
        self._provider = provider

    def set_copy_provider(self, provider: Callable[[int], bytes | None] | None) -> None:
        """Answer a keyframe query that names another drone (``?origin=K``) with ``provider(K)``: this
        drone's copy of ``K``'s evidence, for ``K`` restarted with an empty map (None: no answer).

        Called as :meth:`set_keyframe_provider`'s provider is, inside :meth:`drain`.
        """
        self._copy_provider = provider

    def drain(self, max_items: int | None = None) -> list[tuple[Channel, int, bytes]]:
        """``(channel, sender, payload)`` of what arrived since the last drain, oldest first per channel and
        sender.

        Takes at most ``max_items`` (None: all), in turn from each channel and sender so that none starves; the
        rest waits for the next drain. Also answers pending keyframe queries and updates :meth:`peers`.
        """
        self._require_open()
        if max_items is not None and (isinstance(max_items, bool) or not isinstance(max_items, int) or max_items < 0):
            raise ValueError(f"max_items: must be None or an integer >= 0, got {max_items!r}")
        self._answer_queries()
        self._update_peers()
        out: list[tuple[Channel, int, bytes]] = self._intake.drain(max_items)
        for _, _, data in out:
            self.counters.messages_received += 1
            self.counters.bytes_received += len(data)
        return out

    def _ours(self, key_expr: str | zenoh.KeyExpr, channel: str) -> ParsedKey | None:
        """The parsed key if it is this mission's ``channel``; otherwise counted as ``bad_key``."""
        try:
            key = parse_key(key_expr)
        except ValueError:
            key = None
        if key is None or key.mission != self.mission or key.channel != channel:
            self._rejected["bad_key"] += 1
            return None
        return key

    def _check(self, sample: zenoh.Sample) -> tuple[tuple[str, int], tuple[Channel, int, bytes]]:
        """On the callback thread: where ``sample`` waits (its channel and sender) and what, or ``Refused``."""
        try:
            key = parse_key(sample.key_expr)
        except ValueError:
            raise Refused("bad_key") from None
        if key.mission != self.mission or key.channel not in self.channels:
            raise Refused("bad_key")
        channel = key.channel
        if key.drone == self.drone_id:
            raise Refused("own_id")
        if sample.kind != zenoh.SampleKind.PUT:
            raise Refused("not_put")
        data = sample.payload.to_bytes()
        if self.admit is not None:
            self.admit(data)
        return (channel, key.drone), (channel, key.drone, data)

    def serve(self) -> None:
        """Answer the pending keyframe queries only, for an owner waiting on something else (e.g. a reply).

        :meth:`drain` does this too; samples stay queued for the next drain.
        """
        self._require_open()
        self._answer_queries()

    def _answer_queries(self) -> None:
        if self._queryable is None or self.drone_id is None:
            return
        keyframe: bytes | None = None
        while (query := self._queryable.try_recv()) is not None:
            # leaving the with-block finalizes the query, so the requester stops waiting for us
            with query:
                wanted = query.parameters.get("origin")
                if wanted is not None:
                    origin = parse_drone_id(wanted)
                    if origin is None or origin == self.drone_id:
                        self._rejected["bad_query"] += 1
                        continue
                    answer = None if self._copy_provider is None else self._copy_provider(origin)
                else:
                    if keyframe is None and self._provider is not None:
                        keyframe = self._provider()
                    answer = keyframe
                if answer is None:
                    continue
                try:
                    query.reply(drone_key(self.mission, self.drone_id, KEYFRAME), answer)
                except zenoh.ZError:
                    # the query is a remote's (its selector, its session): whatever Zenoh finds wrong
                    # with it must cost this reply, not the owner's loop; no case is known on 1.10
                    self._rejected["reply_failed"] += 1
                    continue
                self.counters.messages_sent += 1
                self.counters.bytes_sent += len(answer)

    def _update_peers(self) -> None:
        if self._liveliness is None:
            return
        while (sample := self._liveliness.try_recv()) is not None:
            key = self._ours(sample.key_expr, ALIVE)
            if key is None or key.drone == self.drone_id:
                continue
            if sample.kind == zenoh.SampleKind.PUT:
                self._peers.add(key.drone)
            else:
                self._peers.discard(key.drone)

    def peers(self) -> set[int]:
        """Ids of the other drones whose liveliness token is alive on this mission."""
        self._require_open()
        self._update_peers()
        return set(self._peers)

    def request_keyframes(self, timeout: float, origin: int | None = None) -> dict[int, list[bytes]]:
        """Every reply to a keyframe query within ``timeout`` seconds, by the drone id of its key.

        With ``origin``, each drone's copy of drone ``origin``'s evidence instead (see
        :meth:`set_copy_provider`). Blocks until every queryable reached has answered (a drone answers at
        its next :meth:`drain`) or until ``timeout``. Error replies, Zenoh's own timeout among them, are
        skipped. Anyone on the network may declare a queryable on a drone's key and answer: the caller
        keeps, per drone, the first reply it can check (the bytes are not looked at here).
        """
        session = self._require_open()
        if not (isinstance(timeout, (int, float)) and timeout > 0):
            raise ValueError(f"timeout: must be > 0 seconds, got {timeout!r}")
        selector = drone_key(self.mission, "*", KEYFRAME)
        if origin is not None:
            selector += f"?origin={check_id('origin', origin, MAX_DRONE)}"
        replies = session.get(
            selector,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=timeout,
            # the replies take the query's QoS, and a keyframe is too large to be dropped
            congestion_control=zenoh.CongestionControl.BLOCK,
            # our own queryable would only be served by our own drain, after this call: the query
            # would wait for it until the timeout
            allowed_destination=zenoh.Locality.REMOTE,
        )
        out: dict[int, list[bytes]] = {}
        # the stream ends when every queryable reached has finalized its query, or at the timeout
        for reply in replies:
            sample = reply.ok
            if sample is None:
                continue
            key = self._ours(sample.key_expr, KEYFRAME)
            if key is None:
                continue
            if key.drone == self.drone_id:
                self._rejected["own_id"] += 1
                continue
            data = sample.payload.to_bytes()
            out.setdefault(key.drone, []).append(data)
            self.counters.messages_received += 1
            self.counters.bytes_received += len(data)
        return out
