"""The true sensor: what a scan from a cell reports (paper section II).

A scan reports a Poisson(``λ``) number of false alarms, each in a cell drawn uniformly from the
cells of the sensing disc of radius ``3a``, plus, with probability ``Pd(r) = exp(-r/a)``
(eq. 1), a detection of the target whose range and azimuth carry zero-mean Gaussian noise,
reported in the grid cell nearest to the noisy point. Reports that fall off the grid are lost. The ``ranged``
sensor (:attr:`~swarm.params.SearchParams.sensor`) detects the target only within the sensing disc
(``Pd(r) = exp(-r/a)`` for ``r <= 3a``, 0 beyond): true detections and false alarms share one field of view.
This is the world's model; the drone's filter (:mod:`swarm.scanmodel`) only knows ``Pd`` and
its own ``Pfa``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Generic, TypeVar

import numpy as np
import numpy.typing as npt

from swarm.arrays import FloatArray, IntArray, span
from swarm.params import SearchParams

Cell = tuple[int, int]


def detection_probability(r: FloatArray | float, a: float) -> FloatArray | float:
    """``Pd(r) = exp(-r/a)`` (eq. 1)."""
    pd: FloatArray | float = np.exp(-np.asarray(r, dtype=float) / a)
    return pd


def disc_offsets(radius_cells: float) -> IntArray:
    """Integer offsets ``(dx, dy)`` of the cells whose centre lies within ``radius_cells``."""
    reach = math.floor(radius_cells)
    d = np.arange(-reach, reach + 1)
    dx, dy = np.meshgrid(d, d, indexing="ij")
    inside = dx * dx + dy * dy <= radius_cells * radius_cells + 1e-9
    return np.stack([dx[inside], dy[inside]], axis=1)


@dataclass(frozen=True)
class ScanReport:
    """Detections of a batch of scans from one cell.

    ``scan`` holds the index (0-based, within the batch) of the scan that produced each
    detection, ascending; ``cells`` the reported cells ``(k, 2)``. A cell appears at most
    once per scan (the filter treats a cell as detected or not).
    """

    scan: IntArray
    cells: IntArray

    @property
    def empty(self) -> bool:
        return self.scan.size == 0


_Scalar = TypeVar("_Scalar", bound=np.generic)


class _Prefetch(Generic[_Scalar]):
    """Draws of one distribution from one generator, fetched in blocks.

    numpy draws ``size=k`` as ``k`` successive single draws, so taking values from a block
    yields exactly what drawing them one call at a time would, at a fraction of the calls.
    """

    def __init__(self, draw: Callable[[int], npt.NDArray[_Scalar]], block: int) -> None:
        self._draw = draw
        self._block = block
        self._values = draw(0)
        self._next = 0

    def take(self, k: int) -> npt.NDArray[_Scalar]:
        if self._next + k > self._values.size:
            rest = self._values[self._next :]
            self._values = np.concatenate([rest, self._draw(max(k, self._block))])
            self._next = 0
        out = self._values[self._next : self._next + k]
        self._next += k
        return out


class SensorStreams:
    """The random streams of one drone's sensor: one per kind of draw.

    With a stream per kind, ``n`` scans drawn at once consume exactly the numbers that ``n``
    scans drawn one by one do (numpy draws ``size=k`` as ``k`` successive single draws), so a
    simulator may batch scans, or not, without changing what the drone senses. The streams
    serve one sensor (one ``λ``, one disc). Draws are fetched ahead in blocks of ``block``
    (1: none, as needed when kinds share one generator, whose interleaving prefetch changes).
    """

    def __init__(
        self,
        counts: np.random.Generator,
        cells: np.random.Generator,
        hits: np.random.Generator,
        noise: np.random.Generator,
        block: int = 256,
    ) -> None:
        self.counts = counts
        """Number of false alarms per scan (Poisson)."""
        self.cells = cells
        """Which cell of the sensing disc each false alarm falls in."""
        self.hits = hits
        """Whether the target is detected, one uniform per scan."""
        self.noise = noise
        """Range and azimuth noise of each true detection."""
        self._block = block
        # streams of both integer and float draws, told apart by their key
        self._prefetched: dict[tuple[str, float], _Prefetch[Any]] = {}

    @classmethod
    def from_seed(cls, seed: int | np.random.SeedSequence) -> SensorStreams:
        """Four independent streams spawned from ``seed``."""
        root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        counts, cells, hits, noise = (np.random.default_rng(child) for child in root.spawn(4))
        return cls(counts, cells, hits, noise)

    def _stream(self, key: tuple[str, float], draw: Callable[[int], npt.NDArray[_Scalar]]) -> _Prefetch[_Scalar]:
        stream = self._prefetched.get(key)
        if stream is None:
            stream = self._prefetched[key] = _Prefetch(draw, self._block)
        return stream

    def false_alarm_counts(self, lam: float, n: int) -> IntArray:
        return self._stream(("counts", lam), lambda k: self.counts.poisson(lam, size=k)).take(n)

    def disc_cells(self, n_disc: int, k: int) -> IntArray:
        return self._stream(("cells", n_disc), lambda m: self.cells.integers(n_disc, size=m)).take(k)

    def uniforms(self, n: int) -> FloatArray:
        return self._stream(("hits", 0.0), lambda k: self.hits.random(k)).take(n)

    def normals(self, k: int) -> FloatArray:
        return self._stream(("noise", 0.0), lambda m: self.noise.standard_normal(m)).take(k)


class Sensor:
    """Samples scan reports from the true targets' locations (one or several, static or moving)."""

    def __init__(self, params: SearchParams) -> None:
        self.params = params

    @cached_property
    def _disc(self) -> IntArray:
        return disc_offsets(self.params.sensing_radius / self.params.R0)

    @cached_property
    def _view(self) -> float:
        """The ranged sensor's reach: the sensing radius, with the disc's own tolerance for cells on its rim."""
        return self.params.sensing_radius + 1e-9 * self.params.R0

    def _in_view(self, r: float) -> bool:
        return self.params.sensor == "paper" or r <= self._view

    def sample(
        self,
        rng: np.random.Generator | SensorStreams,
        position: Cell,
        target: Cell | IntArray | None,
        n_scans: int,
    ) -> ScanReport:
        """Reports of ``n_scans`` consecutive scans from ``position``.

        ``rng`` is a drone's :class:`SensorStreams` (a single ``Generator`` serves all four
        streams, at the price of batch invariance). ``target`` is the target's cell, or an
        ``(n_scans, 2)`` array of its cell at each scan (a moving target: the scans draw the same
        numbers as one scan at a time would); ``target=None`` samples a sea without a target (false
        alarms only).
        """
        return self.draw(rng, position, [] if target is None else [target], n_scans).report()

    def draw(
        self,
        rng: np.random.Generator | SensorStreams,
        position: Cell,
        targets: Sequence[Cell | IntArray],
        n_scans: int,
    ) -> Draws:
        """What ``n_scans`` scans from ``position`` in a sea with ``targets`` (each a cell or an ``(n_scans, 2)``
        array, as in :meth:`sample`) detect, by source: false alarms and each target's detections
        (:class:`Draws`; its :meth:`~Draws.report` is what the drone receives).

        Each target is detected independently with its own ``Pd(r)`` (eq. 1) and noise. The uniforms and
        normals are drawn scan by scan, target by target within a scan, so that a batch draws what its
        scans one at a time would, whatever the number of targets; one target draws what :meth:`sample`
        always drew.
        """
        streams = rng if isinstance(rng, SensorStreams) else SensorStreams(rng, rng, rng, rng, block=1)
        p = self.params
        x, y = position
        n_false = streams.false_alarm_counts(p.lam, n_scans)
        # one scan (how an RL trainer steps the env) skips repeat's and nonzero's work
        scan = np.zeros(int(n_false[0]), np.int64) if n_scans == 1 else np.repeat(np.arange(n_scans), n_false)
        cells = self._disc[streams.disc_cells(len(self._disc), scan.size)] + (x, y) if scan.size else NO_CELLS
        if not targets:
            return Draws(scan, cells, _NO_INTS, _NO_INTS, NO_CELLS, p.b)
        r_seen: float | FloatArray
        bearing_seen: float | FloatArray
        if len(targets) == 1 and not isinstance(targets[0], np.ndarray):
            # the paper's one static target: scalars, and its Pd by math.exp as it always was
            dx, dy = (targets[0][0] - x) * p.R0, (targets[0][1] - y) * p.R0
            r_seen, bearing_seen = math.hypot(dx, dy), math.atan2(dy, dx)
            pd = math.exp(-r_seen / p.a) if self._in_view(r_seen) else 0.0
            if n_scans == 1:
                true_scan = _FIRST if float(streams.uniforms(1)[0]) < pd else _NO_INTS
            else:
                true_scan = np.flatnonzero(streams.uniforms(n_scans) < pd)
            source = np.zeros(true_scan.size, dtype=np.int64)
        else:
            r = np.empty((n_scans, len(targets)))
            bearing = np.empty((n_scans, len(targets)))
            for k, target in enumerate(targets):
                if isinstance(target, np.ndarray):
                    dxs, dys = (target[:, 0] - x) * p.R0, (target[:, 1] - y) * p.R0
                    r[:, k], bearing[:, k] = np.hypot(dxs, dys), np.arctan2(dys, dxs)
                else:
                    dx, dy = (target[0] - x) * p.R0, (target[1] - y) * p.R0
                    r[:, k], bearing[:, k] = math.hypot(dx, dy), math.atan2(dy, dx)
            # scan-major: row s holds scan s's uniforms, one per target
            pd_all = np.exp(-r / p.a)
            if p.sensor == "ranged":
                pd_all[r > self._view] = 0.0
            true_scan, source = np.nonzero(streams.uniforms(r.size).reshape(r.shape) < pd_all)
            r_seen, bearing_seen = r[true_scan, source], bearing[true_scan, source]
        if not true_scan.size:
            return Draws(scan, cells, _NO_INTS, _NO_INTS, NO_CELLS, p.b)
        noise = streams.normals(2 * true_scan.size).reshape(-1, 2)
        reported_range = r_seen + p.sigma_r * noise[:, 0]
        azimuth = bearing_seen + p.sigma_phi * noise[:, 1]
        true_cells = np.empty((true_scan.size, 2), dtype=np.int64)
        true_cells[:, 0] = np.rint(x + reported_range * np.cos(azimuth) / p.R0)
        true_cells[:, 1] = np.rint(y + reported_range * np.sin(azimuth) / p.R0)
        return Draws(scan, cells, true_scan, source, true_cells, p.b)


@dataclass(frozen=True)
class Draws:
    """The detections of a batch of scans by source, before they become a :class:`ScanReport`: false alarms
    (scan, cell) and true detections (scan, target, cell), each in scan order."""

    false_scan: IntArray
    false_cells: IntArray
    true_scan: IntArray
    source: IntArray
    """The index (in the sensor's ``targets``) of the target each true detection is of."""
    true_cells: IntArray
    b: int
    """The grid's size: reports off the grid are dropped."""

    def report(self, hidden_from: Sequence[int] | None = None) -> ScanReport:
        """The report: off-grid cells dropped, a cell at most once per scan. ``hidden_from[k]`` is the first
        scan at which target ``k`` is no longer reported (a target found during the batch); None: all are."""
        scan, cells = self.false_scan, self.false_cells
        true_scan, true_cells = self.true_scan, self.true_cells
        if hidden_from is not None and true_scan.size:
            shown = true_scan < np.asarray(hidden_from, dtype=np.int64)[self.source]
            true_scan, true_cells = true_scan[shown], true_cells[shown]
        if true_scan.size:
            scan = np.concatenate([scan, true_scan])
            cells = np.concatenate([cells, true_cells])
        if scan.size == 0:
            return ScanReport(scan=scan, cells=NO_CELLS)
        low, high = span(cells)
        if low < 0 or high >= self.b:
            on_grid = np.all((cells >= 0) & (cells < self.b), axis=1)
            scan, cells = scan[on_grid], cells[on_grid]
        if scan.size > 1:
            key = (scan * self.b + cells[:, 0]) * self.b + cells[:, 1]
            _, first = np.unique(key, return_index=True)
            scan, cells = scan[first], cells[first]
        return ScanReport(scan=scan, cells=cells)


_NO_INTS = np.zeros(0, dtype=np.int64)
_NO_INTS.setflags(write=False)
_FIRST = np.zeros(1, dtype=np.int64)
"""A detection in scan 0 (read-only)."""
_FIRST.setflags(write=False)


NO_CELLS = np.zeros((0, 2), dtype=np.int64)
"""A report without detections: no cells (read-only)."""
NO_CELLS.setflags(write=False)
