"""The forged batches of a drone that holds the mission's key and lies: one place for the simulator's liars
(:mod:`envs.byzantine`) and the processes' (:mod:`comms.processes.liar`), so that both put the same lies.

Each function gives what a strategy forges; the liar puts it through a :func:`forger` (a
:class:`~comms.wire.peer.DronePeer` that sends batches only) in its own name or another drone's.
"""

from __future__ import annotations

from typing import Final

import numpy as np

from comms.wire.identity import Identity
from comms.wire.peer import DronePeer
from swarm.fusion import MAX_DETECTIONS, MAX_SCANS
from swarm.params import SearchParams
from swarm.sensor import Cell, disc_offsets

STRATEGIES: Final = ("decoy", "impersonate", "false-misses", "false-declaration", "replay", "extreme")
"""The strategies of both kinds of liar (the processes' have four more against their protocol)."""
DECOY_SCANS: Final = 1000
"""Scans (each detecting the decoy) of one decoy batch."""
SWEEP_EVERY: Final = 4
"""The false misses come from every ``SWEEP_EVERY``-th cell of the sea in both axes."""
FORGER_KEYFRAMES: Final = 2**31
"""A forger's ``keyframe_every``: it sends batches, never its whole log."""
FORGED_SEQ: Final = 2**40
"""The first sequence number of a batch forged in another drone's name: above any the drone itself reaches, so
that a receiver does not take the forgery for one of the drone's batches it has already."""
Batch = tuple[Cell, int, np.ndarray]
"""What a liar forges: a cell, its scans, their detections."""


def forger(
    params: SearchParams,
    origin: int,
    mission: int,
    key: bytes | None,
    first_seq: int,
    identity: Identity | None = None,
) -> DronePeer:
    """The peer that forges batches in ``origin``'s name (tagged under ``key``, signed by ``identity`` if given)."""
    return DronePeer(
        params,
        origin,
        mission=mission,
        key=key,
        keyframe_every=FORGER_KEYFRAMES,
        first_seq=first_seq,
        identity=identity,
    )


def decoy(cell: Cell) -> Batch:
    """``DECOY_SCANS`` scans from ``cell``, each detecting it."""
    return cell, DECOY_SCANS, np.tile(np.asarray(cell, dtype=np.int64), (DECOY_SCANS, 1))


def false_misses(b: int, turn: int) -> list[Batch]:
    """65535 scans without a detection from every ``SWEEP_EVERY``-th cell of a ``b x b`` sea: the whole sweep at
    turn 0, then one column of it a turn, in turn."""
    columns = range(SWEEP_EVERY // 2, b, SWEEP_EVERY)
    none = np.zeros((0, 2), dtype=np.int64)
    return [
        ((x, y), MAX_SCANS, none) for x in (columns if turn == 0 else (columns[turn % len(columns)],)) for y in columns
    ]


def extreme(params: SearchParams, rng: np.random.Generator) -> Batch:
    """A batch at the wire's limits from a random cell: 65535 scans, 65535 detections spread over its disc."""
    b = params.b
    cell = (int(rng.integers(0, b)), int(rng.integers(0, b)))
    around = np.asarray(cell, dtype=np.int64) + disc_offsets(params.sensing_radius / params.R0)
    around = around[((around >= 0) & (around < b)).all(axis=1)]
    return cell, MAX_SCANS, around[rng.integers(0, len(around), size=MAX_DETECTIONS)]
