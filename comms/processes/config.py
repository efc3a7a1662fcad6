"""What every process of a mission is given: the mission (:class:`MissionConfig`) and where its key comes from
(:class:`KeySource`).

The command line (:mod:`comms.cli.options`) builds them from the flags; nothing below it sees the flags.
Each check's :class:`ValueError` names the flag it stands for (``--late-drone=3: must be in [0, 2)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from comms.wire.identity import Identity
from comms.wire.protocol import MAX_MISSION, TeamConfig
from swarm.params import SearchParams
from swarm.sensor import Cell

MAX_TEAM: Final = 1000
"""Most drones of a mission of processes."""

MAX_KEY_BYTES: Final = 4096
"""Longest key (a key is a few dozen bytes; a bigger file is not a key)."""


@dataclass(frozen=True)
class MissionConfig:
    """One mission as each of its processes (world, agents, launch) is given it: its id, its team, its
    targets and its pacing."""

    id: int
    """The mission id (``--mission``, a u32): the second chunk of every key."""
    drones: int
    """Drones in the team (``--drones``)."""
    team: TeamConfig
    """What every drone must share: seed, parameters, policy, lockstep."""
    target: tuple[Cell, ...] | None = None
    """The target cells (``--target``; None: drawn from the seed)."""
    time_scale: float = 0.0
    """Wall seconds per unit of simulated time (``--time-scale``; 0: as fast as possible)."""
    late_drone: int | None = None
    """The drone that may join after the mission started (``--late-drone``; None: none)."""

    def __post_init__(self) -> None:
        if isinstance(self.id, bool) or not isinstance(self.id, int) or not 0 <= self.id <= MAX_MISSION:
            raise ValueError(f"--mission={self.id!r}: must be an integer in [0, {MAX_MISSION}]")
        if not 1 <= self.drones <= MAX_TEAM:
            raise ValueError(f"--drones={self.drones}: must be in [1, {MAX_TEAM}]")
        if self.params.declarers > self.drones:
            raise ValueError(f"--declarers={self.params.declarers}: must be at most --drones ({self.drones})")
        if not (math.isfinite(self.time_scale) and self.time_scale >= 0):
            raise ValueError(f"--time-scale={self.time_scale}: must be a finite number >= 0")
        late = self.late_drone
        if late is not None and not 0 <= late < self.drones:
            raise ValueError(f"--late-drone={late}: must be in [0, {self.drones})")
        if late is not None and self.lockstep:
            raise ValueError("--late-drone: a late drone cannot join a mission in --lockstep (it would miss its steps)")

    @property
    def params(self) -> SearchParams:
        return self.team.params

    @property
    def seed(self) -> int:
        return self.team.seed

    @property
    def lockstep(self) -> bool:
        return self.team.lockstep


@dataclass(frozen=True)
class KeySource:
    """Where a mission's key comes from: a file (``--key-file``), an environment variable (``--key-env``), or
    nowhere (``--insecure``: messages are not authenticated). The command line reads it
    (:func:`comms.cli.options.read_key`)."""

    file: Path | None = None
    env: str | None = None
    insecure: bool = False

    def __post_init__(self) -> None:
        if (self.file is not None) + (self.env is not None) + self.insecure > 1:
            raise ValueError("--key-file, --key-env, --insecure: give one of them")

    @property
    def given(self) -> bool:
        """Whether a file or a variable is named."""
        return self.file is not None or self.env is not None


def check_identity(identity: Identity, who: int | str, drones: int, key: bytes | None) -> None:
    """ValueError naming the flag unless ``identity`` is ``who``'s in a roster of exactly ``drones`` drones, in a
    mission with a key (identities sign under the run's key)."""
    if key is None:
        raise ValueError("--identity: needs the mission's key (--key-file or --key-env), not --insecure")
    if identity.who != who:
        raise ValueError(f"--identity: it is {identity.who}'s, not {who}'s")
    if len(identity.roster.drones) != drones:
        raise ValueError(f"--roster: it names {len(identity.roster.drones)} drones, the mission has --drones={drones}")
