"""The true sensor: what a scan from a cell reports (paper section II).

A scan reports a Poisson(``λ``) number of false alarms, each in a cell drawn uniformly from the
cells of the sensing disc of radius ``3a``, plus, with probability ``Pd(r) = exp(-r/a)``
(eq. 1), a detection of the target whose range and azimuth carry zero-mean Gaussian noise,
reported in the grid cell nearest to the noisy point. Reports that fall off the grid are lost.
This is the world's model; the drone's filter (:mod:`swarm.scanmodel`) only knows ``Pd`` and
its own ``Pfa``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from swarm.params import SearchParams

Cell = tuple[int, int]


def detection_probability(r: np.ndarray | float, a: float) -> np.ndarray | float:
    """``Pd(r) = exp(-r/a)`` (eq. 1)."""
    return np.exp(-np.asarray(r, dtype=float) / a)


def disc_offsets(radius_cells: float) -> np.ndarray:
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

    scan: np.ndarray
    cells: np.ndarray

    @property
    def empty(self) -> bool:
        return self.scan.size == 0


@dataclass(frozen=True)
class SensorStreams:
    """The random streams of one drone's sensor: one per kind of draw.

    With a stream per kind, ``n`` scans drawn at once consume exactly the numbers that ``n``
    scans drawn one by one do (numpy draws ``size=k`` as ``k`` successive single draws), so a
    simulator may batch scans, or not, without changing what the drone senses.
    """

    counts: np.random.Generator
    """Number of false alarms per scan (Poisson)."""
    cells: np.random.Generator
    """Which cell of the sensing disc each false alarm falls in."""
    hits: np.random.Generator
    """Whether the target is detected, one uniform per scan."""
    noise: np.random.Generator
    """Range and azimuth noise of each true detection."""

    @classmethod
    def from_seed(cls, seed: int | np.random.SeedSequence) -> SensorStreams:
        """Four independent streams spawned from ``seed``."""
        root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        return cls(*(np.random.default_rng(child) for child in root.spawn(4)))


class Sensor:
    """Samples scan reports from the true target location (static, single target)."""

    def __init__(self, params: SearchParams) -> None:
        self.params = params

    @cached_property
    def _disc(self) -> np.ndarray:
        return disc_offsets(self.params.sensing_radius / self.params.R0)

    def sample(
        self, rng: np.random.Generator | SensorStreams, position: Cell, target: Cell | None, n_scans: int
    ) -> ScanReport:
        """Reports of ``n_scans`` consecutive scans from ``position``.

        ``rng`` is a drone's :class:`SensorStreams` (a single ``Generator`` serves all four
        streams, at the price of batch invariance). ``target=None`` samples a sea without a
        target (false alarms only).
        """
        streams = rng if isinstance(rng, SensorStreams) else SensorStreams(rng, rng, rng, rng)
        p = self.params
        x, y = position
        n_false = streams.counts.poisson(p.lam, size=n_scans)
        scan = np.repeat(np.arange(n_scans), n_false)
        cells = self._disc[streams.cells.integers(len(self._disc), size=scan.size)] + (x, y) if scan.size else _NO_CELLS
        if target is not None:
            dx, dy = (target[0] - x) * p.R0, (target[1] - y) * p.R0
            r = math.hypot(dx, dy)
            true_scan = np.flatnonzero(streams.hits.random(n_scans) < math.exp(-r / p.a))
            if true_scan.size:
                noise = streams.noise.standard_normal((true_scan.size, 2))
                reported_range = r + p.sigma_r * noise[:, 0]
                azimuth = math.atan2(dy, dx) + p.sigma_phi * noise[:, 1]
                true_cells = np.empty((true_scan.size, 2), dtype=np.int64)
                true_cells[:, 0] = np.rint(x + reported_range * np.cos(azimuth) / p.R0)
                true_cells[:, 1] = np.rint(y + reported_range * np.sin(azimuth) / p.R0)
                scan = np.concatenate([scan, true_scan])
                cells = np.concatenate([cells, true_cells])
        if scan.size == 0:
            return ScanReport(scan=scan, cells=_NO_CELLS)
        on_grid = np.all((cells >= 0) & (cells < p.b), axis=1)
        scan, cells = scan[on_grid], cells[on_grid]
        if scan.size > 1:
            key = (scan * p.b + cells[:, 0]) * p.b + cells[:, 1]
            _, first = np.unique(key, return_index=True)
            scan, cells = scan[first], cells[first]
        return ScanReport(scan=scan, cells=cells)


_NO_CELLS = np.zeros((0, 2), dtype=np.int64)
_NO_CELLS.setflags(write=False)
