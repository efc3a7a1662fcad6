"""The Bayesian threat map of one drone, kept in log-odds (eqs. 2-3, 5).

The log-odds of cell ``m`` is ``ℓ_m = prior_m + own_m + others_m``: the prior (0, i.e.
``P_0 = 1/2``), the sum of the log-likelihood ratios of the drone's own scans, and whatever
evidence of other drones a fusion layer adds through :meth:`ThreatMap.add_scans`. Only the
window a scan can change is touched by an update; probabilities and per-cell entropies are kept
up to date in that window so that the expected gain and the entropy never need a full pass.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from swarm.arrays import FloatArray, IntArray
from swarm.params import SearchParams
from swarm.scanmodel import ScanModel, scan_model
from swarm.sensor import NO_CELLS, Cell, ScanReport

_LN2 = math.log(2.0)
_MAX_STALE = 64
_NO_VALUES = np.zeros(0)
_NO_VALUES.setflags(write=False)


def logit(p: float) -> float:
    """``log(p / (1-p))``."""
    return math.log(p) - math.log1p(-p)


def probability(logodds: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """``P = 1/(1+exp(-ℓ))``, written to ``out`` if given.

    ``-ℓ`` is capped at 700 so that ``exp`` cannot overflow (``P`` is then below 1e-304
    anyway); ``exp`` of large positive arguments, unlike ``exp(ℓ)`` of large negative ones,
    never lands in numpy's slow denormal path.
    """
    e = np.negative(logodds)
    np.minimum(e, 700.0, out=e)
    np.exp(e, out=e)
    e += 1.0
    np.reciprocal(e, out=e)
    if out is None:
        return e
    out[...] = e
    return out


def entropy_nats(logodds: FloatArray) -> FloatArray:
    """Binary entropy of ``P = 1/(1+exp(-ℓ))`` in nats, stable for any ``ℓ``.

    ``h = log(1+e) + |ℓ|·e/(1+e)`` with ``e = exp(-|ℓ|)``. ``log(1+e)`` rather than
    ``log1p(e)`` (three times slower in numpy) costs at most 1.2e-16 nats of absolute error
    per cell, far below anything the map or its entropy is compared at.
    """
    u = np.abs(logodds)
    e = np.exp(-u)
    one_plus_e = 1.0 + e
    h = np.log(one_plus_e)
    h += u * e / one_plus_e
    return h


def entropy_from(logodds: FloatArray, p: FloatArray) -> FloatArray:
    """Binary entropy in nats of cells whose probabilities ``p`` are already known.

    ``h = -log(max(P, 1-P)) + |ℓ|·min(P, 1-P)``: the form of :func:`entropy_nats` without its
    ``exp``; its absolute error is below 1e-15 per cell.
    """
    small = np.minimum(p, 1.0 - p)
    h = -np.log(1.0 - small)
    h += np.abs(logodds) * small
    return h


class ProbabilityMap:
    """Per-cell probabilities over the grid, laid out for the expected gain (what a policy reads).

    :class:`ThreatMap` is the filter that computes them from evidence; :class:`BeliefMap`
    holds probabilities given from outside (e.g. an environment's observation).
    """

    def __init__(self, params: SearchParams) -> None:
        self.params = params
        self.model: ScanModel = scan_model(params)
        b = params.b
        self.pad = self.model.gain_reach
        # Cells beyond the grid are known to hold no target (P = 0): they then add nothing to
        # the expected gain, so every candidate's gain window is a full slice of this array.
        self._p_padded = np.zeros((b + 2 * self.pad, b + 2 * self.pad))
        self.p = self._p_padded[self.pad : self.pad + b, self.pad : self.pad + b]
        """Probabilities ``P_m`` (a view; do not write)."""

    @property
    def padded_probabilities(self) -> FloatArray:
        """``P`` with a border of ``pad`` zero cells on every side."""
        return self._p_padded

    def max_probability(self) -> float:
        """``Π = max_m P_m``."""
        return float(self.p.max())

    def argmax(self) -> Cell:
        """The cell of highest probability (first in row-major order on ties)."""
        return divmod(int(np.argmax(self.p)), self.params.b)


class BeliefMap(ProbabilityMap):
    """Probabilities given from outside, e.g. rebuilt from an environment's observation."""

    def __init__(self, params: SearchParams, probabilities: npt.ArrayLike | None = None) -> None:
        super().__init__(params)
        if probabilities is not None:
            self.set_probabilities(probabilities)

    def set_probabilities(self, probabilities: npt.ArrayLike) -> None:
        """Replace the probabilities (``(b, b)``, values in ``[0, 1]``)."""
        probabilities = np.asarray(probabilities)
        if probabilities.shape != self.p.shape:
            raise ValueError(f"probabilities must have shape {self.p.shape}, not {probabilities.shape}")
        self.p[...] = probabilities

    def apply_expected_scans(self, position: Cell, n_scans: int) -> None:
        """Update as if ``n_scans`` scans from ``position`` reported nothing (eq. 2, ``n`` times).

        This is how a drone anticipates the scans another drone announced (its intent): the
        region that drone will clear stops attracting this one.
        """
        region, miss = _update_window(self.model, self.params.b, position)
        p = np.clip(self.p[region], 1e-300, 1.0 - 1e-16)
        logodds = np.log(p) - np.log1p(-p)
        logodds += n_scans * miss
        probability(logodds, out=self.p[region])


class ThreatMap(ProbabilityMap):
    """Per-cell probability of target presence of one drone, over a ``b x b`` grid."""

    def __init__(self, params: SearchParams, prior: npt.ArrayLike | None = None) -> None:
        super().__init__(params)
        b = params.b
        if prior is None:
            prior = np.zeros((b, b))
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (b, b) or not np.all(np.isfinite(prior)):
            raise ValueError(f"prior must be a finite ({b}, {b}) array of log-odds")
        self.prior = prior.copy()
        self.prior.setflags(write=False)
        self.own = np.zeros((b, b))
        """Sum of the log-likelihood ratios of this drone's own scans."""
        self.logodds = self.prior.copy()
        """``prior + own + others``, the map the drone acts on."""
        self._h = np.empty((b, b))
        whole = (slice(0, b), slice(0, b))
        probability(self.logodds, out=self.p)
        # Cell entropies are only needed when someone asks for H: regions changed since then
        # are refreshed on demand.
        self._stale: list[tuple[slice, slice]] = [whole]

    def entropy(self) -> float:
        """Mean binary entropy of the map in bits, eq. (5); ``H_0 = 1``."""
        for region in self._stale:
            # Bits per cell before summing: a fresh map then sums C exact ones, H_0 = 1 exactly.
            self._h[region] = entropy_from(self.logodds[region], self.p[region]) / _LN2
        self._stale.clear()
        return float(self._h.sum()) / self.params.C

    def argmax(self) -> Cell:
        """The cell of highest probability (first in row-major order on ties; read from the
        log-odds, which stay distinct where probabilities round to 1)."""
        return divmod(int(np.argmax(self.logodds)), self.params.b)

    def add_evidence(self, region: tuple[slice, slice], delta: FloatArray, own: bool = False) -> None:
        """Add log-likelihood ratios ``delta`` to the cells of ``region``.

        ``own=True`` records them as this drone's own evidence as well.
        """
        if own:
            self.own[region] += delta
        self.logodds[region] += delta
        probability(self.logodds[region], out=self.p[region])
        if len(self._stale) < _MAX_STALE:
            self._stale.append(region)
        else:
            self._stale = [(slice(None), slice(None))]

    def add_scans(self, evidence: ScanEvidence, own: bool = False) -> None:
        """Add the evidence of scans made elsewhere (:func:`scan_evidence`), e.g. another drone's."""
        self.add_evidence(evidence.region, evidence.window, own)
        if evidence.far_cells.size:
            self.add_cell_evidence(evidence.far_cells, evidence.far_values, own)

    def integrate(
        self, position: Cell, n_scans: int, report: ScanReport, stop_logodds: float = math.inf
    ) -> tuple[int, bool]:
        """Bayes-update the map with ``n_scans`` scans from ``position`` (eqs. 2-3).

        Scans are integrated in order; once a cell reaches ``stop_logodds`` (the declaration
        threshold) the update stops after that scan. Returns ``(scans integrated, stopped)``.
        Log-likelihood ratios of successive scans simply add, so unless some cell could reach
        the threshold within the batch, the whole batch is one window update.
        """
        region, miss = _update_window(self.model, self.params.b, position)
        x0, y0 = region[0].start, region[1].start
        window = self.logodds[region]
        extra = self.model.detection_llr(report.cells - position)
        delta, far, far_extra = _add_detections(
            self.model, self.params.b, position, (x0, y0), n_scans * miss, report.cells, extra
        )
        if (window + delta).max() < stop_logodds and not self._may_cross_at_detections(
            miss, (x0, y0), n_scans, report, extra, stop_logodds
        ):
            self.add_evidence(region, delta, own=True)
            if far.size:
                self.add_cell_evidence(far, far_extra, own=True)
            return n_scans, False
        done = 0
        for end, cells in _segments(n_scans, report):
            count = end - done
            window = self.logodds[region]
            extra = self.model.detection_llr(cells - position)
            delta, far, far_extra = _add_detections(
                self.model, self.params.b, position, (x0, y0), count * miss, cells, extra
            )
            reached = (window + delta).max() >= stop_logodds or (
                far.size > 0 and (self.logodds[far[:, 0], far[:, 1]] + far_extra).max() >= stop_logodds
            )
            if reached and count > 1:
                early = _first_rising_crossing(window, miss, stop_logodds)
                if early < count:
                    count, delta, far, far_extra = early, early * miss, far[:0], far_extra[:0]
            self.add_evidence(region, delta, own=True)
            if far.size:
                self.add_cell_evidence(far, far_extra, own=True)
            done += count
            if reached:
                return done, True
        return done, False

    def _may_cross_at_detections(
        self, miss: FloatArray, corner: Cell, n_scans: int, report: ScanReport, extra: FloatArray, stop_logodds: float
    ) -> bool:
        """Whether a detected cell reaches the threshold after some scan of the batch.

        A cell without detections moves monotonically, so its final value bounds it. A detected
        cell moves linearly between its detections, so its extremes are at the scans just
        before and after each of them, and at the first and last scan. Batches hold a few
        detections: plain Python beats numpy calls on arrays this small.
        """
        if report.empty or not math.isfinite(stop_logodds):
            return False
        events: dict[tuple[int, int], list[tuple[int, float]]] = {}
        for cell, scan, value in zip(map(tuple, report.cells.tolist()), report.scan.tolist(), extra.tolist()):
            events.setdefault(cell, []).append((scan, value))
        rows, columns = miss.shape
        for (cx, cy), hits in events.items():
            lx, ly = cx - corner[0], cy - corner[1]
            slope = float(miss[lx, ly]) if 0 <= lx < rows and 0 <= ly < columns else 0.0
            start = float(self.logodds[cx, cy])
            checkpoints = {0, n_scans - 1}.union(*({s - 1, s} for s, _ in hits))
            for j in checkpoints:
                if j >= 0 and start + (j + 1) * slope + sum(v for s, v in hits if s <= j) >= stop_logodds:
                    return True
        return False

    def add_cell_evidence(self, cells: npt.ArrayLike, delta: FloatArray, own: bool = False) -> None:
        """Add log-likelihood ratios ``delta`` to individual ``cells`` (``(k, 2)``, distinct).

        ``own=True`` records them as this drone's own evidence as well.
        """
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        self.add_flat_evidence(cells[:, 0] * self.params.b + cells[:, 1], delta, own)

    def add_flat_evidence(self, flat_cells: IntArray, delta: FloatArray, own: bool = False) -> None:
        """Add ``delta`` at distinct row-major cell indices: how a fusion layer adds what other
        drones observed (``own=False``)."""
        if not flat_cells.size:
            return
        if own:
            self.own.reshape(-1)[flat_cells] += delta
        logodds = self.logodds.reshape(-1)
        logodds[flat_cells] += delta
        values = logodds[flat_cells]
        p = probability(values)
        rows, columns = np.divmod(flat_cells, self.params.b)
        stride = self._p_padded.shape[1]
        self._p_padded.reshape(-1)[(rows + self.pad) * stride + (columns + self.pad)] = p
        self._h.reshape(-1)[flat_cells] = entropy_from(values, p) / _LN2


@dataclass(frozen=True, eq=False)
class ScanEvidence:
    """The log-likelihood ratios that some scans from one cell add to a map (eqs. 2-3 in log-odds)."""

    region: tuple[slice, slice]
    """The grid region of the update window."""
    window: FloatArray
    """What the scans add to each cell of ``region``."""
    far_cells: IntArray
    """Detected cells beyond the window ``(k, 2)``, distinct."""
    far_values: FloatArray
    """What the detections add at ``far_cells``."""


def scan_evidence(model: ScanModel, position: Cell, n_scans: int, detections: npt.ArrayLike) -> ScanEvidence:
    """The evidence of ``n_scans`` scans from ``position`` that detected at ``detections``.

    ``detections`` are ``(k, 2)`` cells, one row per detection (a cell detected in two scans appears
    twice): log-likelihood ratios of independent scans add, so this is all a receiver needs to rebuild
    what :meth:`ThreatMap.integrate` added to the scanning drone's own map, to rounding.
    """
    b = model.params.b
    region, miss = _update_window(model, b, position)
    cells = np.asarray(detections, dtype=np.int64).reshape(-1, 2)
    extra = model.detection_llr(cells - np.asarray(position))
    window, far, far_extra = _add_detections(
        model, b, position, (region[0].start, region[1].start), n_scans * miss, cells, extra
    )
    return ScanEvidence(region, window, far, far_extra)


def _add_detections(
    model: ScanModel, b: int, position: Cell, corner: Cell, delta: FloatArray, cells: IntArray, extra: FloatArray
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Add detections at ``cells`` (adding ``extra`` each) to the window's ``delta``; returns ``delta``
    and the detected cells beyond the window with their summed ``extra``."""
    if not cells.size:
        return delta, NO_CELLS, _NO_VALUES
    near = np.all(np.abs(cells - position) <= model.update_reach, axis=1)
    local = cells[near] - corner
    # The same cell may be detected in several scans of a batch: accumulate, not assign.
    np.add.at(delta, (local[:, 0], local[:, 1]), extra[near])
    far = ~near
    if not far.any():
        return delta, NO_CELLS, _NO_VALUES
    keys, row = np.unique(cells[far, 0] * b + cells[far, 1], return_inverse=True)
    far_extra = np.zeros(keys.size)
    np.add.at(far_extra, row, extra[far])
    return delta, np.stack(np.divmod(keys, b), axis=1), far_extra


def _update_window(model: ScanModel, b: int, position: Cell) -> tuple[tuple[slice, slice], FloatArray]:
    """The grid region a scan from ``position`` updates, and the miss kernel clipped to it."""
    w = model.update_reach
    x, y = position
    x0, x1, y0, y1 = max(x - w, 0), min(x + w + 1, b), max(y - w, 0), min(y + w + 1, b)
    return (slice(x0, x1), slice(y0, y1)), model.miss_kernel[x0 - x + w : x1 - x + w, y0 - y + w : y1 - y + w]


def _segments(n_scans: int, report: ScanReport) -> Iterator[tuple[int, IntArray]]:
    """Split a batch of scans into runs ending at each scan with detections.

    Yields ``(scans done at the end of the run, cells detected in its last scan)``.
    """
    if report.empty:
        yield n_scans, report.cells
        return
    scans, starts = np.unique(report.scan, return_index=True)
    stops = [*starts[1:], report.scan.size]
    for scan, lo, hi in zip(scans, starts, stops):
        yield int(scan) + 1, report.cells[lo:hi]
    if scans[-1] + 1 < n_scans:
        yield n_scans, report.cells[:0]


def _first_rising_crossing(window: FloatArray, miss: FloatArray, stop_logodds: float) -> int:
    """First number of detection-free scans after which a cell of ``window`` reaches the threshold.

    Only cells whose miss term is positive (``Pd < Pfa``, at the rim of the sensing disc)
    rise without a detection; a crossing inside a run of empty scans must be one of them.
    """
    rising = miss > 0
    if not rising.any():
        return np.iinfo(np.int64).max
    need = np.ceil((stop_logodds - window[rising]) / miss[rising])
    return int(max(need.min(), 1.0))
