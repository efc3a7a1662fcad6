"""A compromised drone as a process: it holds the mission's key and its own identity, and lies (attack tests).

A :class:`LyingAgent` is a drone of the mission (one of ``launch --byzantine K``'s, ids after the honest ones)
that joins as any agent does: its start exchange is signed by its own identity, so it learns the run's key and
can tag anything, and sign in its own name. It flies its policy and asks the world for its scans (its clock runs,
so the world never waits on it), but shares nothing true: what its drone would send it drops, what its map would
declare it keeps to itself. From its first point on, every :attr:`LiarConfig.period` of its mission time, it puts
what its strategy forges. The first six strategies are the simulator's (:mod:`envs.byzantine`, the same forgeries);
the last four attack the processes' own protocol:

| strategy              | what the liar puts                                                                  |
|-----------------------|-------------------------------------------------------------------------------------|
| ``decoy``             | evidence of 1000 scans from a decoy cell, each detecting it, in its own name        |
| ``impersonate``       | the same in the names of drones 0 and 1: tagged as theirs, and signed as their relay |
| ``false-misses``      | 65535 scans without a detection from every 4th cell (a sweep, then a column a turn) |
| ``false-declaration`` | a declaration of a random cell at its first point, in its own name and in drone 0's |
| ``replay``            | every authentic message it has heard, again, on its sender's key                    |
| ``extreme``           | batches at the wire's limits: 65535 scans, 65535 detections spread over the disc    |
| ``false-done``        | a report ``{done: true, time: 0}`` in every other drone's name                      |
| ``lockout``           | scan queries in every other drone's name with request number ``2^62``               |
| ``false-world``       | queryables on the others' ``world/scan`` keys, answering with a detection of the decoy |
| ``off-grid``          | the same, answering with the cell ``[70000, 3]``                                    |

What another drone's name needs (its private key) the liar does not have: it tags and signs with what it holds.
Nothing here decides whether a lie is believed; the receivers' checks do (``tests/test_liars.py``).
"""

from __future__ import annotations

import collections
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import zenoh

from comms.processes.agent import Agent, AgentConfig
from comms.wire import lies
from comms.wire.codec import encode
from comms.wire.identity import SIGNATURE_SIZE
from comms.wire.message import Message
from comms.wire.peer import DronePeer, Outgoing
from comms.wire.protocol import SEAL_TAG_SIZE, control_key, drone_key, reply_to, seal, world_key
from swarm.sensor import Cell

SIMULATED: Final = lies.STRATEGIES
"""The strategies the simulator's liars have too (:mod:`comms.wire.lies`, the same forgeries)."""
STRATEGIES: Final = (*SIMULATED, "false-done", "lockout", "false-world", "off-grid")
"""Every strategy of a liar process (the module's table)."""
LOCKOUT_REQ: Final = 2**62
REPLAYED: Final = 2000
"""The newest authentic messages a ``replay`` liar keeps to put again."""
OFF_GRID: Final = (70000, 3)


@dataclass(frozen=True)
class LiarConfig:
    """A liar's configuration: the agent's, its strategy, its period, and how many drones are honest."""

    agent: AgentConfig
    strategy: str
    honest: int
    """The honest drones (ids ``0 .. honest - 1``): the names it forges."""
    period: float = 10.0
    """Mission time between two of its lies."""

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"--byzantine-strategy={self.strategy!r}: must be one of {', '.join(STRATEGIES)}")
        if not 1 <= self.honest <= self.agent.drone:
            raise ValueError(f"--honest={self.honest}: must be in [1, {self.agent.drone}] (the liar's id)")
        if not self.period > 0:
            raise ValueError(f"--lie-period={self.period}: must be a number > 0")


class LyingAgent(Agent):
    """Drone ``config.agent.drone`` of its mission, lying by ``config.strategy`` (see the module docstring)."""

    def __init__(self, config: LiarConfig) -> None:
        super().__init__(config.agent)
        self.liar = config
        mission = config.agent.mission
        self.rng = np.random.default_rng(np.random.SeedSequence([mission.seed, 0xB7, self.id]))
        b = self.params.b
        self.decoy: Cell = (int(self.rng.integers(0, b)), int(self.rng.integers(0, b)))
        self.forged = 0
        """Messages, controls and replies the liar put."""
        self.withheld = 0
        """Its own drone's true messages it dropped."""
        self.heard: collections.deque[tuple[str, int, bytes]] = collections.deque(maxlen=REPLAYED)
        self._queryables: list[zenoh.Queryable[None]] = []
        self._forgers: dict[int, DronePeer] = {}
        self._next_lie: float | None = None
        self._turns = 0
        self._lie: Callable[[float], None] = {
            "decoy": self._decoy,
            "impersonate": self._impersonate,
            "false-misses": self._false_misses,
            "false-declaration": self._false_declaration,
            "replay": self._replay,
            "extreme": self._extreme,
            "false-done": self._false_done,
            "lockout": self._lockout,
            "false-world": self._false_world,
            "off-grid": self._false_world,
        }[config.strategy]

    # ---- what the honest drone would do, withheld

    def _send(self, messages: list[Outgoing]) -> None:
        # its clock still reaches the world, with its scan queries and its reports after each move
        self.withheld += len(messages)

    def declare(self, drone: int, cell: Cell, at: float) -> None:
        self._learn_declared(cell)

    def _hear(self, channel: str, sender: int, data: bytes) -> None:
        if channel == "evidence":
            self.heard.append((channel, sender, data))
        super()._hear(channel, sender, data)

    def point(self, drone: int, at: float) -> bool:
        changed = super().point(drone, at)
        if self._next_lie is None or at >= self._next_lie:
            self._lie(at)
            self._turns += 1
            once = self.liar.strategy in ("false-declaration", "false-world", "off-grid")
            self._next_lie = float("inf") if once else at + self.liar.period
        return changed

    # ---- the lies

    def _forger(self, origin: int) -> DronePeer:
        """The peer that forges batches in ``origin``'s name: signed by the liar if its own, tagged otherwise."""
        if origin not in self._forgers:
            own = origin == self.id
            first = self.query_seq if own else lies.FORGED_SEQ
            identity = self.identity if own else None
            self._forgers[origin] = lies.forger(self.params, origin, self.mission, self.key, first, identity)
        return self._forgers[origin]

    def _put_evidence(self, origin: int, messages: list[Outgoing]) -> None:
        for message in messages:
            self.link.put(drone_key(self.mission, origin, "evidence"), message.data)
            self.forged += 1

    def _batch(self, origin: int, now: float, cell: Cell, scans: int, detections: np.ndarray) -> None:
        forger = self._forger(origin)
        messages = [*forger.scanned(now, cell, scans, detections), *forger.flush(now)]
        self._put_evidence(origin, messages)
        if origin != self.id and self.identity is not None:
            # the same batches signed by the liar, as the relay of the drone it names
            for message in messages:
                relayed = forger.decoder.decode(message.data)
                if relayed is None:
                    continue
                forward = Message.evidence(
                    relayed.update(),
                    mission=self.mission,
                    params=self.peer.fingerprint,
                    b=self.params.b,
                    sender=self.id,
                )
                self.link.put(drone_key(self.mission, self.id, "evidence"), encode(forward, self.key, self.identity))
                self.forged += 1

    def _decoy(self, now: float, origins: tuple[int, ...] | None = None) -> None:
        for origin in origins or (self.id,):
            self._batch(origin, now, *lies.decoy(self.decoy))

    def _impersonate(self, now: float) -> None:
        self._decoy(now, tuple(range(min(2, self.liar.honest))))

    def _false_misses(self, now: float) -> None:
        for batch in lies.false_misses(self.params.b, self._turns):
            self._batch(self.id, now, *batch)

    def _extreme(self, now: float) -> None:
        self._batch(self.id, now, *lies.extreme(self.params, self.rng))

    def _replay(self, now: float) -> None:
        for channel, sender, data in self.heard:
            self.link.put(drone_key(self.mission, sender, channel), data)
            self.forged += 1

    def _control(self, drone: int, what: str, body: dict[str, Any]) -> None:
        obj = {"kind": what, "mission": self.mission, "drone": drone, **body}
        self.link.put(control_key(self.mission, drone, what), seal(obj, self.key, self.identity))
        self.forged += 1

    def _false_declaration(self, now: float) -> None:
        b = self.params.b
        x, y = int(self.rng.integers(0, b)), int(self.rng.integers(0, b))
        for drone in (self.id, 0):
            self._control(drone, "declare", {"x": x, "y": y, "time": 0.0, "at": [x, y]})

    def _false_done(self, now: float) -> None:
        for drone in range(self.liar.honest):
            self._control(drone, "report", {"time": 0.0, "done": True, "published": 0})

    def _lockout(self, now: float) -> None:
        x, y = self.drone.position
        for drone in range(self.liar.honest):
            request = {"kind": "scan", "mission": self.mission, "drone": drone, "req": LOCKOUT_REQ}
            request.update(x=x, y=y, n=1, time=now, published=0)
            self.link.get(
                world_key(self.mission, "scan", drone),
                handler=_ignore,
                payload=seal(request, self.key, self.identity),
                timeout=1.0,
            )
            self.forged += 1

    def _false_world(self, now: float) -> None:
        cell = list(OFF_GRID if self.liar.strategy == "off-grid" else self.decoy)
        for drone in range(self.liar.honest):
            queryable = self.link.declare_queryable(world_key(self.mission, "scan", drone), self._answer(drone, cell))
            self._queryables.append(queryable)

    def _answer(self, drone: int, cell: list[int]) -> Callable[[zenoh.Query], None]:
        """A queryable's callback answering drone ``drone``'s scan queries with a detection at ``cell``."""

        def answer(query: zenoh.Query) -> None:
            request = _opened(query)
            if request is None:
                return
            reply = reply_to(self.mission, drone, "scan", request, {"scan": [0], "cells": [cell], "need": {}})
            query.reply(world_key(self.mission, "scan", drone), seal(reply, self.key, self.identity))
            self.forged += 1

        return answer

    def summary(self) -> dict[str, Any]:
        line = super().summary()
        line.update(liar=self.liar.strategy, forged=self.forged, withheld=self.withheld)
        return line


def _ignore(reply: zenoh.Reply) -> None:
    """Replies to a liar's forged queries (there are none: nobody answers a query that does not check)."""


def _opened(query: zenoh.Query) -> dict[str, Any] | None:
    """A drone's sealed query, read without checking it (the liar holds the keys to, but need not)."""
    data = query.payload.to_bytes() if query.payload is not None else b""
    for end in (len(data) - SEAL_TAG_SIZE - SIGNATURE_SIZE, len(data) - SEAL_TAG_SIZE):
        try:
            obj = json.loads(data[:end])
        except ValueError:
            continue
        if isinstance(obj, dict) and "req" in obj:
            return obj
    return None
