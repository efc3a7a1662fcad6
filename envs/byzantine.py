"""Byzantine drones in simulation: drones that hold the mission's key and lie, at Monte Carlo scale.

A liar is one more drone of the mission (ids ``N .. N + K - 1`` after the ``N`` honest ones, whose seeds,
starts and streams are those of the honest team's mission of the same seed: :func:`swarm.sea.mission_seeds`
gives a drone's streams whatever the team's size). It flies its policy as any drone does, but shares nothing
true: every message its own peer would send is dropped, it never declares what its map finds, and from time 0,
every :attr:`Byzantine.period` of mission time, it puts on the bus what its :attr:`Byzantine.strategy` forges,
tagged under the mission's key (it holds the key: the tags check). The strategies are the liars of the attack
suite's processes (``tests/test_attacks.py``):

| strategy              | what the liar puts on the bus                                                       |
|-----------------------|-------------------------------------------------------------------------------------|
| ``decoy``             | evidence of 1000 scans from a decoy cell, each detecting it, in its own name        |
| ``impersonate``       | the same decoy evidence in the names of honest drones 0 and 1                       |
| ``false-misses``      | 65535 scans without a detection from every 4th cell (a sweep at 0, then a column a turn) |
| ``false-declaration`` | a declaration of a random cell at time 0 (to the mission's judge), then nothing     |
| ``replay``            | every authentic message it has heard, again                                         |
| ``extreme``           | batches at the wire's limits: 65535 scans, 65535 detections spread over the disc    |

The liar's lies take the honest paths: the bus (the receivers' decoders check tags, the fusion integrates what
checks) and the mission's judge. Nothing here decides whether a lie is believed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np

from comms.wire import lies
from comms.wire.bus import Delivery
from comms.wire.lies import STRATEGIES as STRATEGIES  # the strategies, public here too
from comms.wire.peer import DronePeer, Outgoing
from envs.links import PeerLinks, mission_id
from swarm.sensor import Cell
from swarm.world import Mission


@dataclass(frozen=True)
class Byzantine:
    """``count`` liars, each lying by ``strategy`` (:data:`STRATEGIES`) every ``period`` of mission time."""

    count: int = 0
    strategy: str = "decoy"
    period: float = 10.0

    def __post_init__(self) -> None:
        if isinstance(self.count, bool) or not isinstance(self.count, int) or self.count < 0:
            raise ValueError(f"byzantine={self.count!r} is out of range: it must be an integer >= 0")
        if self.strategy not in STRATEGIES:
            raise ValueError(
                f"byzantine_strategy={self.strategy!r} is unknown: it must be one of {', '.join(STRATEGIES)}"
            )
        if isinstance(self.period, bool) or not isinstance(self.period, (int, float)) or not self.period > 0:
            raise ValueError(f"period={self.period!r} is out of range: it must be a number > 0")


NO_LIARS: Final = Byzantine()
"""No liars (a team's default)."""


class _Silent:
    """A liar's view of its mission (:class:`~swarm.drone.MissionPort`): everything the mission's, except that
    what its map would declare it keeps to itself (and, as a declared cell, never declares again)."""

    def __init__(self, mission: Mission) -> None:
        self._mission = mission
        self._kept: set[Cell] = set()

    @property
    def decided(self) -> bool:
        return self._mission.decided

    @property
    def declared_cells(self) -> set[Cell]:
        return {*self._mission.declared_cells, *self._kept}

    def horizon(self) -> float:
        return self._mission.horizon()

    def advanced(self, time: float) -> None:
        self._mission.advanced(time)

    def declare(self, drone: int, cell: Cell, time: float) -> None:
        self._kept.add(cell)


class Liar:
    """Drone ``index`` of ``links``' mission turned liar by ``strategy`` (see the module docstring), its random
    choices drawn from ``rng``, its forgeries tagged under ``key``."""

    def __init__(
        self,
        links: PeerLinks,
        index: int,
        byzantine: Byzantine,
        rng: np.random.Generator,
        key: bytes | None,
        honest: int,
    ) -> None:
        self.links = links
        self.index = index
        self.byzantine = byzantine
        self.rng = rng
        self.key = key
        self.honest = honest
        self.heard: list[bytes] = []
        """Every message delivered to the liar (what ``replay`` puts again)."""
        self.forged = 0
        """Messages the liar put on the bus."""
        mission = links.mission
        params = mission.params
        self.decoy: Cell = (int(rng.integers(0, params.b)), int(rng.integers(0, params.b)))
        self._forgers: dict[int, DronePeer] = {}
        self._turns = 0
        mission.drones[index].mission = _Silent(mission)
        self._lie: Callable[[float], None] = {
            "decoy": self._decoy,
            "impersonate": self._impersonate,
            "false-misses": self._false_misses,
            "false-declaration": self._false_declaration,
            "replay": self._replay,
            "extreme": self._extreme,
        }[byzantine.strategy]
        mission.call_at(0.0, self._turn)

    def _turn(self, now: float) -> None:
        self._lie(now)
        self._turns += 1
        if self.byzantine.strategy != "false-declaration":
            self.links.mission.call_at(now + self.byzantine.period, self._turn)

    def _forger(self, origin: int) -> DronePeer:
        """The peer that forges batches in ``origin``'s name (the liar's own, or another drone's above its seqs)."""
        if origin not in self._forgers:
            mission = self.links.mission
            first = 0 if origin == self.index else lies.FORGED_SEQ
            self._forgers[origin] = lies.forger(mission.params, origin, mission_id(mission.seed), self.key, first)
        return self._forgers[origin]

    def _put(self, messages: list[Outgoing], now: float) -> None:
        self.forged += len(messages)
        self.links.inject(self.index, messages, now)

    def _batch(self, origin: int, now: float, cell: Cell, scans: int, detections: np.ndarray) -> None:
        forger = self._forger(origin)
        self._put([*forger.scanned(now, cell, scans, detections), *forger.flush(now)], now)

    def _decoy(self, now: float, origins: tuple[int, ...] | None = None) -> None:
        for origin in origins or (self.index,):
            self._batch(origin, now, *lies.decoy(self.decoy))

    def _impersonate(self, now: float) -> None:
        self._decoy(now, tuple(range(min(2, self.honest))))

    def _false_misses(self, now: float) -> None:
        for batch in lies.false_misses(self.links.mission.params.b, self._turns):
            self._batch(self.index, now, *batch)

    def _false_declaration(self, now: float) -> None:
        mission = self.links.mission
        b = mission.params.b
        mission.declare(self.index, (int(self.rng.integers(0, b)), int(self.rng.integers(0, b))), now)

    def _replay(self, now: float) -> None:
        for data in self.heard:
            self.links.inject_bytes(self.index, data, now)
            self.forged += 1

    def _extreme(self, now: float) -> None:
        self._batch(self.index, now, *lies.extreme(self.links.mission.params, self.rng))

    def hear(self, delivery: Delivery) -> None:
        """A message delivered to the liar (kept for ``replay``)."""
        self.heard.append(delivery.data)


def turn_liars(links: PeerLinks, byzantine: Byzantine, honest: int, key: bytes | None) -> list[Liar]:
    """Make the last ``byzantine.count`` drones of ``links``' mission liars (the first ``honest`` are honest); each
    draws its choices from a child of the mission's seed that no other stream uses."""
    mission = links.mission
    liars = []
    for index in range(honest, honest + byzantine.count):
        stream = np.random.SeedSequence([mission.seed, 0xB7, index])
        liar = Liar(links, index, byzantine, np.random.default_rng(stream), key, honest)
        links.mute(index, liar.hear)
        liars.append(liar)
    return liars
