"""One target's exact posterior over the cells, and the exact expected information of a scan for it.

With the ranged sensor (:attr:`~swarm.params.SearchParams.sensor`) and no position noise, a scan from ``x``
reports cell ``j`` (within the sensing disc ``W`` of ``x``) with chance ``π_j = 1 - (1-Pd_j)(1-q)`` when the
target is in ``j`` and ``q`` otherwise, independently across cells given where the target is
(:mod:`swarm.scanmodel`). For one target ``C`` in a uniform prior, Bayes' rule over the cells (Stone's search
density, the infotaxis posterior) is

    p'(c) ∝ p(c) · r_c(d_c),   r_c(0) = 1 - Pd_c,   r_c(1) = π_c / q                         (eqs. 2-3)

for the report ``D`` (``d_c`` = whether ``c`` is reported; ``r_c = 1`` beyond the disc). The map keeps
``w_c = log p(c) + const`` (the prior plus the scans' log-likelihood ratios, exactly those of the exact
per-cell filter) and its probabilities ``p = softmax(w)``. Its entropy is the posterior's Shannon entropy
``H = -Σ p log2 p``, divided by ``C`` as eq. (5) divides its sum, so that gains and entropy changes share a
unit.

The expected entropy reduction of one scan (eq. 4's role) is the mutual information ``I(C; D)``. With
``B = 1 - Σ_W p_j Pd_j`` and ``v_j = p_j Pd_j / q``, the report's probability is ``P(D) = P_0(D) m(D)`` where
``P_0`` is the target-free law (each disc cell reported with chance ``q``) and ``m(D) = B + Σ_{j∈D} v_j``,
so that

    I(C; D) = -(1-q) logit(q) Σ_W p_j Pd_j - Σ_W p_j (h(π_j) - h(q)) - E_0[X ln X],   X = B + Σ_j b_j v_j

with ``b_j`` independent Bernoulli(``q``) (``E_0[X] = 1``). The last term is one-dimensional through the
Laplace transform ``φ(t) = E_0 e^{-tX} = e^{-tB} Π_j (1 - q + q e^{-t v_j})`` and Frullani's integral
``x ln x = ∫_0^∞ x (e^{-t} - e^{-tx}) dt / t``:

    E_0[X ln X] = ∫_{-∞}^{∞} (e^{-t} - E_0[X e^{-tX}]) ds,   t = e^s,
    E_0[X e^{-tX}] = φ(t) (B + Σ_j q v_j e^{-t v_j} / (1 - q + q e^{-t v_j})),

an analytic integrand that vanishes at both ends, summed by the trapezoidal rule in ``s`` (exponentially
accurate for such integrands). Tested against the expectation over every report of small grids
(tests/test_posterior.py).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from swarm.arrays import FloatArray, IntArray
from swarm.params import SearchParams
from swarm.scanmodel import EXCLUDED
from swarm.sensor import NO_CELLS, Cell, ScanReport
from swarm.threatmap import _NO_VALUES, ProbabilityMap, ThreatMap, _add_detections, _update_window

_LN2 = math.log(2.0)
_STEP = 0.35
"""The quadrature's step in ``s = ln t`` (the integrand is analytic in a strip about the real axis: the
trapezoidal rule's error falls as ``exp(-π²/step)``): 0.5 agrees with the enumeration of every report to 3e-9
nats, 0.35 to 1e-12, 0.3 to 1e-14."""
_LOW = 1e-16
"""Below ``t = _LOW / max v`` the integrand (at most ``t max v``) adds nothing the sum can see."""
_HIGH = 40.0
"""Beyond ``t = _HIGH / min X`` (the least positive value of ``X``) the integrand is below ``e^-40``."""


def target_information(threat_map: ProbabilityMap, cells: npt.ArrayLike, scans: int = 1) -> FloatArray:
    """The expected entropy reduction, in nats, of one target's posterior ``threat_map.p`` (summing to 1) by
    ``scans`` scans from each of ``cells`` (``(k, 2)`` on the grid): ``I(C; D)`` of the module's docstring.

    For ``n`` scans from one cell the counts ``K_j`` of reports of each disc cell are what the posterior keeps
    (``Bin(n, π_j)`` if the target is in ``j``, ``Bin(n, q)`` otherwise): ``m(D) = 1 - Σ_W p_j + Σ_W p_j r_j(K_j)``
    with ``r_j(k) = (π_j/q)^k (1 - Pd_j)^{n-k}``, and ``I = -n (1-q) logit(q) Σ p_j Pd_j - n Σ p_j (h(π_j) - h(q))
    - E_0[X ln X]``, ``X = m(D)`` under the target-free law (``K_j ~ Bin(n, q)``)."""
    params = threat_map.params
    model = threat_map.model
    q = params.false_alarm_probability
    n = scans
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    pad, stride = threat_map.pad, threat_map.padded_probabilities.shape[1]
    centres = (cells[:, 0] + pad) * stride + (cells[:, 1] + pad)
    p = threat_map.padded_probabilities.ravel()[centres[:, None] + model.gain_flat_offsets[None, :]]
    pd = model.gain_pd_minus_pfa / (1.0 - q)
    found = p @ pd
    mixed = p @ model.gain_h_pd_minus_pfa  # h(π) - h(q): the exact filter's (Pd, Pfa) are (π, q)
    counts = np.arange(1, n + 1)
    with np.errstate(divide="ignore"):
        # a miss at Pd = 1 (the target in the drone's cell) is impossible: held at EXCLUDED, as the map holds it
        log_miss = np.maximum(np.log1p(-pd), EXCLUDED)
    log_ratio = counts[None, :] * np.log1p(pd * ((1.0 - q) / q))[:, None] + (n - counts)[None, :] * log_miss[:, None]
    all_miss = np.exp(n * log_miss)
    # X = m(D) with each cell's least value (K_j = 0) in the base: X = base + Σ_j y_j(K_j), y_j(0) = 0
    base = np.maximum(1.0 - p @ (1.0 - all_miss), 0.0)
    steps = p[:, :, None] * (np.exp(np.minimum(log_ratio, 700.0)) - all_miss[:, None])[None, :, :]
    weights = binomial_pmf(n, np.array([q]))[0, 1:]
    expected = _expected_x_log_x(base, steps, weights)
    logit_q = math.log(q) - math.log1p(-q)
    information: FloatArray = -n * (1.0 - q) * logit_q * found - n * mixed - expected
    return information


def binomial_pmf(n: int, p: FloatArray) -> FloatArray:
    """``P(K = k)``, ``K ~ Bin(n, p)``, ``k = 0 .. n``, for each ``p`` (``(m,)`` → ``(m, n+1)``); exact at
    ``p = 0`` and ``p = 1``."""
    k = np.arange(n + 1)
    log_choose = np.array([math.lgamma(n + 1) - math.lgamma(j + 1) - math.lgamma(n - j + 1) for j in k])
    with np.errstate(divide="ignore", invalid="ignore"):
        log_pmf = log_choose + k * np.log(p)[:, None] + (n - k) * np.log1p(-p)[:, None]
    pmf: FloatArray = np.nan_to_num(np.exp(log_pmf), nan=0.0)
    pmf[p == 0.0] = np.eye(n + 1)[0]
    pmf[p == 1.0] = np.eye(n + 1)[n]
    return pmf


def _expected_x_log_x(base: FloatArray, steps: FloatArray, weights: FloatArray) -> FloatArray:
    """``E_0[X ln X]`` for ``X = base_c + Σ_j y[c, j, K_j]``, ``K_j`` independent with ``P(K_j = k) = weights[k-1]``
    for ``k >= 1`` (and ``y = 0`` for ``K_j = 0``), ``steps = y``: the integral of the module's docstring, for each
    row ``c``. Per cell, ``E e^{-t y} = 1 + Σ_k w_k (e^{-t y_k} - 1)``."""
    y_max = steps.max(axis=(1, 2))
    # X >= base: its least positive value is base, or the least step once base is 0
    x_min = np.where(base > 0.0, base, np.where(steps > 0.0, steps, np.inf).min(axis=(1, 2)))
    if not np.any(np.isfinite(x_min)):  # nothing in any window: X = base everywhere
        return np.where(base > 0.0, base * np.log(np.where(base > 0.0, base, 1.0)), 0.0)
    low = math.log(_LOW / max(float(y_max.max()), 1.0))
    high = math.log(_HIGH / float(x_min[np.isfinite(x_min)].min()))
    s = np.arange(low, high + _STEP, _STEP)
    t = np.exp(s)
    ty = t[None, :, None, None] * steps[:, None, :, :]
    with np.errstate(divide="ignore", over="ignore"):
        shrink = np.expm1(-ty)  # e^{-t y} - 1
        mean = np.log1p(shrink @ weights).sum(axis=2)
        weighted = (((steps[:, None, :, :] * (1.0 + shrink)) @ weights) / (1.0 + shrink @ weights)).sum(axis=2)
        log_phi = -t[None, :] * base[:, None] + mean
        log_mean = log_phi + np.log(base[:, None] + weighted)
        integrand = np.expm1(-t)[None, :] - np.expm1(log_mean)
    result: FloatArray = integrand.sum(axis=1) * _STEP
    return result


def information_resolution(params: SearchParams) -> float:
    """The rounding of :func:`target_information` in the gains' unit (bits, divided by ``C``): below it two
    candidates tie (the quadrature and its sums round at a few 1e-15 nats; tested to 1e-12)."""
    return 1e-12 / (_LN2 * params.C)


class TargetPosterior(ThreatMap):
    """One target's posterior over the ``b x b`` cells (the exact filter with one target): ``p = softmax(w)``.

    :attr:`logodds` holds ``w`` (the prior and the sum of the scans' log-likelihood ratios, which the drone and a
    fusion layer add exactly as to a :class:`~swarm.threatmap.ThreatMap`); :attr:`p` the normalised
    probabilities. Every update renormalises the whole grid (one pass of ``exp`` over ``b²`` cells: the exact
    posterior is for the paper's seas, not the millions of cells of the per-cell map's swarms). What reaches a
    threshold is the posterior's own log-odds ``logit(max p)`` (:meth:`max_logodds`).
    """

    def __init__(self, params: SearchParams, keep_own: bool = True) -> None:
        if not params.one_target_posterior:
            raise ValueError("a TargetPosterior needs pfa_model='exact' and targets=1 (preset exact)")
        super().__init__(params, None, keep_own)
        self._normalise()

    def _normalise(self) -> float:
        """``p = softmax(w)``; the bound becomes ``logit(max p)``, which is returned."""
        w = self.logodds
        top_index = int(np.argmax(w))
        top = float(w.reshape(-1)[top_index])
        np.subtract(w, top, out=self.p)
        np.exp(self.p, out=self.p)
        # the mass beyond the top cell, summed on its own: total - 1 would lose it once it is below 1e-16
        cell = divmod(top_index, self.params.b)
        self.p[cell] = 0.0
        others = float(self.p.sum())
        self.p[cell] = 1.0
        self.p /= 1.0 + others
        self._bound = -math.log(others) if others > 0.0 else math.inf
        self._stale = [(slice(None), slice(None))]
        return self._bound

    def _add_window(self, region: tuple[slice, slice], delta: FloatArray, own: bool) -> float:
        self.logodds[region] += delta
        if own and self._own is not None:
            self._own[region] += delta
        return self._normalise()

    def add_flat_evidence(self, flat_cells: IntArray, delta: FloatArray, own: bool = False) -> None:
        if not flat_cells.size:
            return
        if own and self._own is not None:
            self._own.reshape(-1)[flat_cells] += delta
        self.logodds.reshape(-1)[flat_cells] += delta
        self._normalise()

    def clear(self, cell: Cell, logodds: float) -> None:
        """Hold ``cell`` as empty (its probability to ``e^-700`` of the rest's): a declared cell (``logodds`` is
        the per-cell map's and has no meaning here)."""
        self.logodds[cell] = -np.inf
        self.logodds[cell] = float(self.logodds.max()) + EXCLUDED
        self._normalise()

    def reaches(self, logodds: float) -> bool:
        return self._bound >= logodds

    def probability_reaches(self, threshold: float) -> bool:
        return self.max_probability() >= threshold

    def max_logodds(self) -> float:
        """``logit(max p)``, the posterior's largest log-odds (kept by every update)."""
        return self._bound

    def entropy(self) -> float:
        """The posterior's Shannon entropy in bits, divided by ``C`` (eq. 5's normaliser); ``log2(C) / C`` for the
        uniform prior."""
        p = self.p
        positive = p[p > 0.0]
        return float(-(positive * np.log2(positive)).sum()) / self.params.C

    def integrate(
        self, position: Cell, n_scans: int, report: ScanReport, stop_logodds: float = math.inf
    ) -> tuple[int, bool]:
        """Bayes' rule for ``n_scans`` scans from ``position``, scan by scan (the normaliser couples every cell:
        a miss raises the cells it does not reach), stopping after the scan at which ``logit(max p)`` reaches
        ``stop_logodds``. Returns ``(scans integrated, stopped)``."""
        region, miss = _update_window(self.model, self.params.b, position)
        corner = (region[0].start, region[1].start)
        for scan in range(n_scans):
            cells = report.cells[report.scan == scan] if not report.empty else report.cells
            delta = miss.copy()
            far: IntArray = NO_CELLS
            far_extra: FloatArray = _NO_VALUES
            if cells.size:
                extra = self.model.detection_llr(cells - position)
                delta, far, far_extra = _add_detections(
                    self.model, self.params.b, position, corner, delta, cells, extra
                )
            if far.size:  # beyond the window: the exact filter's ratios there are 1, but keep the record whole
                self.logodds[far[:, 0], far[:, 1]] += far_extra
                if self._own is not None:
                    self._own[far[:, 0], far[:, 1]] += far_extra
            if self._add_window(region, delta, own=True) >= stop_logodds and math.isfinite(stop_logodds):
                return scan + 1, True
        return n_scans, False

    def predict(self, dt: float) -> None:
        """The prediction of :meth:`ThreatMap.predict` on ``p``, then ``w = log p``, renormalised."""
        if dt <= 0 or not self.params.filter_moves:
            return
        super().predict(dt)
        np.log(self.p, out=self.logodds)
        self._normalise()


def new_threat_map(params: SearchParams, keep_own: bool = True) -> ThreatMap:
    """The filter ``params`` name: one target's :class:`TargetPosterior` for the exact filter with one target,
    the per-cell :class:`~swarm.threatmap.ThreatMap` of eqs. (2)-(3) otherwise."""
    if params.one_target_posterior:
        return TargetPosterior(params, keep_own)
    return ThreatMap(params, keep_own=keep_own)
