"""The Bayesian threat map of one drone, kept in log-odds (eqs. 2-3, 5).

The log-odds of cell ``m`` is ``ℓ_m = prior_m + own_m + others_m``: the prior (0, i.e.
``P_0 = 1/2``; the exact filter's ``logit(K/C)``), the sum of the log-likelihood ratios of the drone's own
scans, and whatever evidence of other drones a fusion layer adds through :meth:`ThreatMap.add_scans`. Only the
window a scan can change is touched by an update; probabilities and per-cell entropies are kept
up to date in that window so that the expected gain and the entropy never need a full pass.

For a moving target the filter predicts (:meth:`ThreatMap.predict`): before an update, every cell's
probability diffuses and drifts over the time elapsed since the last prediction ("a diffusion process
applied to every cell in the threat map just before the update time", Ristic & Skvortsov, section II),
with the filter's own ``filter_D`` and ``filter_drift_*``. A static filter (``filter_D = 0``, no drift)
skips the prediction entirely.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from swarm.arrays import FloatArray, IntArray, span
from swarm.kernels import compiled
from swarm.params import SearchParams
from swarm.scanmodel import ScanModel, scan_model
from swarm.sensor import NO_CELLS, Cell, ScanReport

_LN2 = math.log(2.0)
_MAX_STALE = 64
_REACH_MARGIN = 1e-9
"""How far below ``logit(threshold)``, times ``threshold (1 - threshold)``, a map's log-odds bound must be for
:meth:`ThreatMap.probability_reaches` to answer without a pass: in probability, far above the disagreement of a
cell's probability with its log-odds (a few ulps)."""
_NO_VALUES = np.zeros(0)
_NO_VALUES.setflags(write=False)
# A prediction keeps P within these so that its logit is finite (probability() never goes below 1e-304).
_P_FLOOR = 1e-300
_P_CEILING = 1.0 - 2.0**-53
_DENSE_PER_SUBSTEP = 60
"""A ``(b, b)`` matrix product along an axis costs about ``b / 60`` stencil sub-steps (5 passes over the
grid each; measured at b = 40-200): beyond that many sub-steps the matrix is cheaper."""


@lru_cache(maxsize=4)
def _work_arrays(b: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Scratch grids of a prediction (:meth:`ThreatMap.predict`), shared by every map of side ``b`` in the process:
    a prediction uses them within one call and keeps nothing in them."""
    return np.empty((b, b)), np.empty((b, b)), np.empty((b, b))


def logit(p: float) -> float:
    """``log(p / (1-p))``."""
    return math.log(p) - math.log1p(-p)


def probability(logodds: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """``P = 1/(1+exp(-ℓ))``, written to ``out`` if given.

    ``-ℓ`` is capped at 700 so that ``exp`` cannot overflow (``P`` is then below 1e-304
    anyway); ``exp`` of large positive arguments, unlike ``exp(ℓ)`` of large negative ones,
    never lands in numpy's slow denormal path. A 2D ``out`` is written by the compiled kernel when there
    is one (:mod:`swarm.kernels`).
    """
    if out is not None and compiled is not None and out.ndim == 2:
        compiled.logistic(logodds, out)
        return out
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

    def probability_reaches(self, threshold: float) -> bool:
        """Whether a cell's probability is at least ``threshold`` (``max_probability() >= threshold``)."""
        return self.max_probability() >= threshold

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
        if self.params.one_target_posterior:  # one target's posterior: Bayes' rule, then normalised
            self.p[region] *= np.exp(n_scans * miss)
            self.p /= self.p.sum()
            return
        p = np.clip(self.p[region], 1e-300, 1.0 - 1e-16)
        logodds = np.log(p) - np.log1p(-p)
        logodds += n_scans * miss
        probability(logodds, out=self.p[region])


class ThreatMap(ProbabilityMap):
    """Per-cell probability of target presence of one drone, over a ``b x b`` grid.

    Its memory is two ``b x b`` float64 grids (the log-odds and the probabilities), a third for :attr:`own`
    (``keep_own=False`` keeps none: a drone that never reports its own scans' map, as the team simulations'),
    and one for the cells' entropies once :meth:`entropy` is first asked for; a uniform prior (None) takes no
    grid. The map keeps an upper bound of its largest log-odds (each update's own window top raises it), so
    that the declaration check and the policy's suspect look at the whole grid only once the bound has reached
    their threshold (:meth:`reaches`, :meth:`max_probability`).
    """

    def __init__(self, params: SearchParams, prior: npt.ArrayLike | None = None, keep_own: bool = True) -> None:
        super().__init__(params)
        b = params.b
        if prior is None:
            self.prior: FloatArray = np.broadcast_to(np.full((), params.prior_logodds), (b, b))
            self.logodds = np.full((b, b), params.prior_logodds)
        else:
            given = np.asarray(prior, dtype=float)
            if given.shape != (b, b) or not np.all(np.isfinite(given)):
                raise ValueError(f"prior must be a finite ({b}, {b}) array of log-odds")
            self.prior = given.copy()
            self.prior.setflags(write=False)
            self.logodds = self.prior.copy()
        """``prior + own + others``, the map the drone acts on (then predicted, with a moving filter)."""
        self._own = np.zeros((b, b)) if keep_own else None
        self.time = 0.0
        """The time the map describes: that of its last prediction (:meth:`predict_to`)."""
        self._h: FloatArray | None = None
        probability(self.logodds, out=self.p)
        # Cell entropies are only needed when someone asks for H: regions changed since then
        # are refreshed on demand.
        self._stale: list[tuple[slice, slice]] = [(slice(0, b), slice(0, b))]
        self._bound = float(self.logodds.max())
        """At least the largest log-odds: the exact maximum once looked at, raised by every update since."""

    @property
    def keeps_own(self) -> bool:
        """The map keeps the record of its own scans' evidence (:attr:`own`)."""
        return self._own is not None

    @property
    def own(self) -> FloatArray:
        """Sum of the log-likelihood ratios of this drone's own scans (what it can tell others). A prediction
        (:meth:`predict`) moves :attr:`logodds` but not this record of evidence: with a moving filter
        ``logodds = prior + own + others`` holds only until the first prediction. ValueError for a map made
        with ``keep_own=False``."""
        if self._own is None:
            raise ValueError("this map keeps no record of its own scans' evidence (it was made with keep_own=False)")
        return self._own

    def _changed(self, region: tuple[slice, slice], top: float) -> None:
        """``region``'s log-odds and probabilities changed, the largest of its log-odds now ``top``: its entropies
        are stale, and the bound of the map's maximum rises to ``top``."""
        if self._h is not None:
            if len(self._stale) < _MAX_STALE:
                self._stale.append(region)
            else:
                self._stale = [(slice(None), slice(None))]
        if top > self._bound:
            self._bound = top

    def reaches(self, logodds: float) -> bool:
        """Whether a cell's log-odds is at least ``logodds`` (one pass over the grid only once the map's bound
        has reached it: most checks, far below the declaration threshold, take none)."""
        if self._bound < logodds:
            return False
        return self.max_logodds() >= logodds

    def probability_reaches(self, threshold: float) -> bool:
        """Whether a cell's probability is at least ``threshold`` (``max_probability() >= threshold``), looking at
        the grid only once the log-odds bound is within a margin of ``logit(threshold)`` (probabilities and
        log-odds agree to far better than the margin, after a prediction too)."""
        # in log-odds, a probability's rounding grows as 1 / (p (1 - p)): the margin with it
        if 0.0 < threshold < 1.0 and self._bound < logit(threshold) - _REACH_MARGIN / (threshold * (1.0 - threshold)):
            return False
        return self.max_probability() >= threshold

    def predict_to(self, time: float) -> None:
        """Predict the map from :attr:`time` towards ``time`` (:meth:`predict`) in whole steps of the filter's
        :attr:`~swarm.params.SearchParams.prediction_step`; :attr:`time` moves on by as much.

        A time not after :attr:`time` changes nothing; a static filter only moves :attr:`time`. Whole steps
        keep the intervals predicted few and alike (their kernels are cached), and the map at most one step
        behind.
        """
        elapsed = self._predictable(time)
        if elapsed > 0:
            self.predict(elapsed)
            self.time += elapsed

    def prediction_due(self, time: float) -> bool:
        """:meth:`predict_to` ``time`` would predict (a moving filter at least a step after :attr:`time`)."""
        return self.params.filter_moves and self._predictable(time) > 0

    def _predictable(self, time: float) -> float:
        elapsed = time - self.time
        if elapsed <= 0 or not self.params.filter_moves:
            return elapsed
        step = self.params.prediction_step
        # a step's worth of float error in the scans' times (k * tau0) must not cost a whole step
        return math.floor(elapsed / step + 1e-9) * step

    def predict(self, dt: float) -> None:
        """The prediction step over ``dt``: ``P ← K_dt P``, the filter's motion model, then ``ℓ = logit P``.

        ``K_dt`` is separable: along each axis, :func:`axis_motion` with ``filter_D`` and that axis's drift, the
        lattice version of the true walk's reflected Brownian motion (:class:`~swarm.sea.TargetWalk`): a chain on
        the cells of mean ``drift·dt`` and variance ``2·filter_D·dt`` away from the edges, whose moves across the
        outer edge of an edge cell come back into it (the walk's mirrors), applied as a 3-point stencil per
        sub-step over the whole grid, or as one ``(b, b)`` matrix product per axis when that costs less.

        It is a transport of each cell's ``P``: every column of ``K_dt`` sums to 1 (a cell's mass goes somewhere
        on the grid), so ``Σ P`` is kept to rounding for any drift and ``dt`` (unless a cell would rise above
        ``1 - 2⁻⁵³``: ``P`` is clipped to ``[1e-300, 1 - 2⁻⁵³]`` so that its logit is finite). Without drift
        ``K_dt`` is also symmetric, hence row-stochastic: a cell's new ``P`` is a weighted mean of the old ones, no
        cell rises above the map's maximum (a prediction alone never declares) and a uniform map stays uniform.
        With a drift that no longer holds, as it does not for the true walk: mass drifts downstream and gathers at
        the downstream edge (the walk's stationary law ``∝ exp(drift·x/D)``), where a cell may rise above the
        map's maximum. A map that sums to 1 (one target's posterior) keeps every ``P ≤ 1``; the per-cell filter's
        ``P`` (a uniform ``1/2``: ``Σ P = C/2``) may reach the clip there, and a prediction alone may then declare.
        :attr:`own` is left as it is (see there). Nothing happens for a static filter (``filter_D = 0``, no
        drift): its numbers are the paper's.
        """
        p = self.params
        if dt <= 0 or not p.filter_moves:
            return
        b = p.b
        work = _work_arrays(b)
        moved = work[0]
        np.copyto(moved, self.p)  # the stencils are faster on a contiguous grid (and need one along y)
        for axis, drift in enumerate((p.filter_drift_x, p.filter_drift_y)):
            if p.filter_D > 0 or drift != 0:
                moved = self._move(axis_motion(b, p.filter_D, drift, dt), moved, axis, work)
        # the clip keeps logit finite where P rounded to 0, or (a drift's downstream edge) rose to 1
        np.clip(moved, _P_FLOOR, _P_CEILING, out=self.p)
        odds = work[2]
        np.subtract(1.0, self.p, out=odds)
        np.divide(self.p, odds, out=odds)
        np.log(odds, out=self.logodds)
        self._stale = [(slice(None), slice(None))]
        self._bound = math.inf  # unknown until looked at

    def _move(
        self, motion: AxisMotion, source: FloatArray, axis: int, work: tuple[FloatArray, FloatArray, FloatArray]
    ) -> FloatArray:
        """``motion`` applied along ``axis`` to ``source`` (one of ``work``); returns the one holding the result."""
        first, second, spare = work
        if motion.matrix is not None:
            out = second if source is first else first
            if axis == 0:
                np.matmul(motion.matrix, source, out=out)
            else:
                np.matmul(source, motion.matrix.T, out=out)
            return out
        for _ in range(motion.substeps):
            out = second if source is first else first
            _stencil(source, out, spare, motion.weights, axis)
            source = out
        return source

    def entropy(self) -> float:
        """Mean binary entropy of the map in bits, eq. (5); ``H_0 = 1``."""
        if self._h is None:
            b = self.params.b
            self._h = np.empty((b, b))
            self._stale = [(slice(0, b), slice(0, b))]
        for region in self._stale:
            # Bits per cell before summing: a fresh map then sums C exact ones, H_0 = 1 exactly.
            if compiled is not None:
                compiled.entropy_bits(self.logodds[region], self.p[region], self._h[region])
            else:
                self._h[region] = entropy_from(self.logodds[region], self.p[region]) / _LN2
        self._stale.clear()
        return float(self._h.sum()) / self.params.C

    def argmax(self) -> Cell:
        """The cell of highest probability (first in row-major order on ties; read from the
        log-odds, which stay distinct where probabilities round to 1)."""
        return divmod(int(np.argmax(self.logodds)), self.params.b)

    def max_logodds(self) -> float:
        """The largest log-odds of the map (one pass over the grid; the map's bound becomes it)."""
        self._bound = float(self.logodds.max())
        return self._bound

    def cell_to_declare(self, declared: Collection[Cell], stop_logodds: float) -> tuple[Cell | None, int]:
        """The cell a drone declares now: the most likely one once the map has reached ``stop_logodds``
        (``logit(1 - ε)``), or None below it; and how many cells of ``declared`` were on top first.

        A cell already declared that tops the map again holds the found target's evidence, still coming in
        (several targets): it is cleared again (to ``-stop_logodds``), never declared twice, and the map
        looked at anew. The simulator's :class:`~swarm.world.Mission` and a drone process apply this rule.
        """
        cleared = 0
        while self.reaches(stop_logodds):
            cell = self.argmax()
            if cell not in declared:
                return cell, cleared
            self.clear(cell, -stop_logodds)
            cleared += 1
        return None, cleared

    def add_evidence(self, region: tuple[slice, slice], delta: FloatArray, own: bool = False) -> None:
        """Add log-likelihood ratios ``delta`` to the cells of ``region``.

        ``own=True`` records them as this drone's own evidence as well.
        """
        self._add_window(region, delta, own)

    def _add_window(self, region: tuple[slice, slice], delta: FloatArray, own: bool) -> float:
        """:meth:`add_evidence`; returns the region's largest log-odds after it."""
        logodds = self.logodds[region]
        own_window = self._own[region] if own and self._own is not None else None
        if compiled is not None and _rows_of(delta, logodds.shape):
            top = compiled.window_add(logodds, own_window, delta, self.p[region])
        else:
            if own_window is not None:
                own_window += delta
            logodds += delta
            probability(logodds, out=self.p[region])
            top = float(logodds.max())
        self._changed(region, top)
        return top

    def clear(self, cell: Cell, logodds: float) -> None:
        """Set ``cell``'s log-odds to ``logodds``: a declared cell once the world has marked it (several
        targets: :class:`~swarm.world.Mission`), which the drone's scans no longer need to confirm.

        Only :attr:`logodds` changes (not :attr:`own`: this is no scan's evidence).
        """
        region = (slice(cell[0], cell[0] + 1), slice(cell[1], cell[1] + 1))
        self.logodds[region] = logodds
        probability(self.logodds[region], out=self.p[region])
        self._changed(region, logodds)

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
        if n_scans == 1:
            return 1, self._integrate_one(position, region, miss, report, stop_logodds)
        x0, y0 = region[0].start, region[1].start
        window = self.logodds[region]
        extra = self.model.detection_llr(report.cells - position)
        delta, far, far_extra = _add_detections(
            self.model, self.params.b, position, (x0, y0), n_scans * miss, report.cells, extra
        )
        if _max_sum(window, delta) < stop_logodds and not self._may_cross_at_detections(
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

    def _integrate_one(
        self, position: Cell, region: tuple[slice, slice], miss: FloatArray, report: ScanReport, stop_logodds: float
    ) -> bool:
        """:meth:`integrate` of one scan: whether it stopped. A single scan is made whether or not it reaches
        the threshold, so the check reads the map after the update, in the update's own pass."""
        if report.empty:  # the miss kernel itself (read-only: nothing is added into it)
            return self._add_window(region, miss, own=True) >= stop_logodds
        extra = self.model.detection_llr(report.cells - position)
        corner = (region[0].start, region[1].start)
        delta, far, far_extra = _add_detections(
            self.model, self.params.b, position, corner, miss.copy(), report.cells, extra
        )
        reached = self._add_window(region, delta, own=True) >= stop_logodds
        if far.size:
            self.add_cell_evidence(far, far_extra, own=True)
            reached = reached or float(self.logodds[far[:, 0], far[:, 1]].max()) >= stop_logodds
        return reached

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
        if own and self._own is not None:
            self._own.reshape(-1)[flat_cells] += delta
        logodds = self.logodds.reshape(-1)
        logodds[flat_cells] += delta
        values = logodds[flat_cells]
        p = probability(values)
        rows, columns = np.divmod(flat_cells, self.params.b)
        stride = self._p_padded.shape[1]
        self._p_padded.reshape(-1)[(rows + self.pad) * stride + (columns + self.pad)] = p
        if self._h is not None:
            self._h.reshape(-1)[flat_cells] = entropy_from(values, p) / _LN2
        top = float(values.max())
        if top > self._bound:
            self._bound = top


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
    offsets = cells - position
    reach = model.update_reach
    low, high = span(offsets)
    if low >= -reach and high <= reach:  # all in the window, the common case
        local = cells - corner
        np.add.at(delta, (local[:, 0], local[:, 1]), extra)
        return delta, NO_CELLS, _NO_VALUES
    near = np.all(np.abs(offsets) <= reach, axis=1)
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


def _rows_of(values: FloatArray, shape: tuple[int, ...]) -> bool:
    """Whether ``values`` is a float64 array of ``shape`` with contiguous rows, as the kernels read windows."""
    return values.shape == shape and values.dtype == np.float64 and values.ndim == 2 and values.strides[1] == 8


def _max_sum(window: FloatArray, delta: FloatArray) -> float:
    """``max(window + delta)``, without the temporary when the compiled kernel is there."""
    if compiled is not None and _rows_of(delta, window.shape):
        return compiled.window_max(window, delta)
    return float((window + delta).max())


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


@dataclass(frozen=True, eq=False)
class AxisMotion:
    """The filter's motion along one axis over one interval: ``substeps`` applications of a 3-point stencil.

    A sub-step moves each cell's mass by one cell forward (+1) with chance ``forward``, back (-1) with chance
    ``back``, and keeps it with chance ``stay``; a move across the outer edge of an edge cell comes back into
    it (the true walk's mirror there, :class:`~swarm.sea.TargetWalk`, folds a move by one cell from the edge
    cell's centre back onto that centre). Cell ``i`` then holds

        P'[i] = forward·P[i-1] + stay·P[i] + back·P[i+1],   P'[0] += back·P[0],   P'[b-1] += forward·P[b-1]

    (no ``P[-1]``, ``P[b]`` term): the flux from ``i`` to ``i+1`` is ``forward·P[i] - back·P[i+1]``, and none
    crosses the walls. Every column of the sub-step's matrix sums to 1: ``Σ P`` is kept exactly (to rounding).
    Without drift (``forward = back``) the matrix is symmetric, so its rows sum to 1 as well.
    """

    weights: tuple[float, float, float]
    """``(back, stay, forward)``, which sum to 1."""
    substeps: int
    matrix: FloatArray | None
    """All the sub-steps as one ``(b, b)`` column-stochastic matrix (read-only; ``matrix[i, j]`` the chance of
    a move from cell ``j`` to cell ``i``), when applying it costs less than the stencils; None otherwise."""


@lru_cache(maxsize=64)
def axis_motion(b: int, D: float, drift: float, dt: float) -> AxisMotion:
    """The prediction along one axis of a ``b``-cell grid over ``dt``: mean ``drift·dt``, variance ``2·D·dt``.

    The true walk (:class:`~swarm.sea.TargetWalk`) is a Brownian motion with drift ``u`` and diffusion ``D``
    reflected at the outer edges ``-1/2`` and ``b - 1/2`` of the edge cells. Its density ``p(x, t)`` solves
    ``∂p/∂t = D ∂²p/∂x² - u ∂p/∂x`` with no flux ``J = u p - D ∂p/∂x`` through either wall; the chance
    ``n_i`` of cell ``i`` (the integral of ``p`` over ``[i - 1/2, i + 1/2]``) changes only by the fluxes
    through its faces, ``dn_i/dt = J(i - 1/2) - J(i + 1/2)`` with ``J = 0`` at the walls, so ``Σ n_i = 1``
    always, and the stationary law is ``p ∝ exp(u x / D)``: ``n_{i+1} / n_i = exp(u / D)``. (The cells' law
    is not itself a Markov chain: a cell's future depends on where in it the target is.) The filter's lattice
    version is the nearest-neighbour chain of :class:`AxisMotion`, with the same walls.

    The interval is cut into ``m`` sub-steps of mean ``μ`` and variance ``v``, each the 3-point
    kernel ``forward, back = (v + μ² ± μ)/2``, ``stay = 1 - v - μ²``: the lattice kernel of exactly that
    mean and variance, so that ``m`` of them have the mean ``drift·dt`` and variance ``2·D·dt`` of the
    Gaussian of a random walk with drift (and tend to it, by the central limit theorem) away from the walls.
    ``m`` is the least with ``v + μ² ≤ 1/2`` and ``|μ| ≤ 1/2``, so that ``stay ≥ 1/2``. Where the drift outruns
    the diffusion (``|drift| > 2D`` over a sub-step), ``back`` would be negative: the variance is raised to
    ``|μ|(1 - |μ|)``, the linear interpolation of a shift by a fraction of a cell, the least spread a
    map of cells can move with (``|drift|·dt`` per axis rather than ``2·D·dt``).

    At a wall the chain's stationary law is geometric, ``n_{i+1} / n_i = forward / back = (2D + u + u²dt/m) /
    (2D - u + u²dt/m)``: as the sub-steps shrink, ``(2D + u) / (2D - u)``, the walk's ``exp(u / D)`` to within a
    relative ``(u/D)³ / 12`` in the cell's Péclet number ``u/D`` (3 rather than ``e`` at ``u = D``); beyond
    ``|u| = 2D`` (``back = 0``) the whole stationary mass sits in the downstream edge cell, where the walk's
    leaves a share ``exp(-|u|/D)`` of it to the next cell.
    """
    variance, shift = 2.0 * D * dt, drift * dt
    substeps = max(1, math.ceil(2.0 * max(variance + shift * shift, abs(shift))))
    mu = shift / substeps
    spread = max(variance / substeps, abs(mu) - mu * mu)
    back, forward = (spread + mu * mu - mu) / 2.0, (spread + mu * mu + mu) / 2.0
    weights = (back, 1.0 - back - forward, forward)
    matrix = None
    if substeps * _DENSE_PER_SUBSTEP > b:
        cells = np.arange(b)
        step = np.zeros((b, b))  # step[i, j]: the chance of a move from j to i
        # the moves across a wall stay in the edge cell (forward = back without drift: the same numbers)
        into, out_of = np.full(b, forward), np.full(b, back)
        into[0], out_of[-1] = back, forward
        np.add.at(step, (cells, np.maximum(cells - 1, 0)), into)
        np.add.at(step, (cells, cells), weights[1])
        np.add.at(step, (cells, np.minimum(cells + 1, b - 1)), out_of)
        matrix = np.linalg.matrix_power(step, substeps)
        matrix.setflags(write=False)
    return AxisMotion(weights, substeps, matrix)


def _stencil(
    source: FloatArray, out: FloatArray, spare: FloatArray, weights: tuple[float, float, float], axis: int
) -> None:
    """One sub-step of :class:`AxisMotion` along ``axis``: ``out`` from ``source`` (``spare``: scratch).

    Each move is a whole-array operation: along x a shift of the rows; along y a shift of the flattened
    grid (``source`` and ``out`` C-contiguous) by one cell, which carries a row's last cell onto the next
    row's first: that entry of the shifted copy is replaced by the move that stays in the edge cell (the row's
    own edge cell's back move at its first cell, its forward move at its last).
    """
    back, stay, forward = weights
    if axis:
        source, out, spare = source.reshape(-1), out.reshape(-1), spare.reshape(-1)
    np.multiply(source, stay, out=out)
    np.multiply(source[:-1], forward, out=spare[:-1])
    if axis:
        b = round(math.sqrt(source.size))
        np.multiply(source[b::b], back, out=spare[b - 1 : -1 : b])
    out[1:] += spare[:-1]
    np.multiply(source[1:], back, out=spare[1:])
    if axis:
        np.multiply(source[b - 1 : -1 : b], forward, out=spare[b::b])
    out[:-1] += spare[1:]
    # the first and last cells (rows along x) keep their moves across the wall, which no shift brings
    out[:1] += back * source[:1]
    out[-1:] += forward * source[-1:]
