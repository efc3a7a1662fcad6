"""The filter's model of one scan: log-likelihood ratios and information kernels.

Eqs. (2)-(3) in log-odds form are ``ℓ ← ℓ + log((1-Pd)/(1-Pfa))`` for a cell without a
detection and ``ℓ ← ℓ + log(Pd/Pfa)`` for a cell with one. Both terms depend only on the offset
between the cell and the scanning drone, so they are precomputed once as kernels over a disc of
offsets (radius ``update_window * a``); the expected-gain kernels (``Pd``, ``Pfa`` and their
binary entropies) over a disc of radius ``gain_window * a``.

The exact filter (``pfa_model="exact"``, the ranged sensor's posterior) has the same form with the sensor's own
probabilities: a cell holding a target is reported with ``π = 1 - (1-Pd)(1-q)`` (its detection or a false alarm
in it), an empty one with ``q = 1 - exp(-λ/N_disc)`` (:attr:`~swarm.params.SearchParams.false_alarm_probability`),
within the sensing disc; beyond it nothing is ever reported. Given which cells hold targets, the cells' reports
are independent (Poisson thinning of the false alarms), so a scan multiplies each cell's likelihood ratio by
``(1-π)/(1-q) = 1-Pd`` when it is not reported and by ``π/q`` when it is, and by 1 beyond the disc: no clamp,
no cap. A miss at ``r = 0`` (``Pd = 1``) proves the cell empty; its log-likelihood ratio ``-inf`` is held at
:data:`EXCLUDED` so that sums stay finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from swarm.arrays import BoolArray, FloatArray, IntArray, span
from swarm.params import SearchParams
from swarm.sensor import disc_offsets

EXCLUDED = -700.0
"""The exact filter's log-likelihood ratio of a miss at ``Pd = 1`` (``-inf``: the cell is empty), in nats: a
cell's probability below ``e^-700 < 1e-304``, which no sum of the map's terms can undo or overflow."""


def binary_entropy_nats(p: FloatArray) -> FloatArray:
    """``-p ln p - (1-p) ln(1-p)`` for ``p`` in ``[0, 1]`` (0 at both ends)."""
    p = np.asarray(p, dtype=float)
    inner = (p > 0.0) & (p < 1.0)
    safe = np.where(inner, p, 0.5)
    return np.where(inner, -(safe * np.log(safe) + (1.0 - safe) * np.log1p(-safe)), 0.0)


def _detection(params: SearchParams, offsets: IntArray) -> tuple[FloatArray, BoolArray]:
    """``Pd(r) = exp(-r/a)`` (eq. 1) at integer ``offsets`` ``(k, 2)`` from the drone, and whether each lies in the
    sensing disc."""
    r = params.R0 * np.hypot(offsets[..., 0], offsets[..., 1])
    inside: BoolArray = r <= params.sensing_radius + 1e-9
    return np.exp(-r / params.a), inside


def filter_probabilities(params: SearchParams, offsets: IntArray) -> tuple[FloatArray, FloatArray]:
    """The filter's ``(Pd, Pfa)``, the chances that a cell at integer ``offsets`` ``(k, 2)`` from the drone is
    reported when it holds a target and when it does not: clamped, for the paper's filter; for the exact one
    ``(π, q)`` in the sensing disc and ``(0, 0)`` beyond (see the module's docstring)."""
    pd, inside = _detection(params, offsets)
    if params.exact:
        q = params.false_alarm_probability
        return np.where(inside, 1.0 - (1.0 - pd) * (1.0 - q), 0.0), np.where(inside, q, 0.0)
    pfa = np.where(inside, params.pfa_inside, params.pfa_outside)
    lo, hi = params.clamp, 1.0 - params.clamp
    return np.clip(pd, lo, hi), np.clip(pfa, lo, hi)


def log_likelihood_ratios(params: SearchParams, offsets: IntArray) -> tuple[FloatArray, FloatArray]:
    """``(miss, hit)`` log-likelihood ratios of eqs. (2)-(3) at ``offsets``.

    ``miss = log((1-Pd)/(1-Pfa))`` is added to a cell without a detection, ``hit = log(Pd/Pfa)``
    to a cell with one, at most :attr:`~swarm.params.SearchParams.hit_cap` when that is set. The exact filter's
    are ``log(1-Pd)`` (at least :data:`EXCLUDED`) and ``log(π/q) = log1p(Pd (1-q)/q)`` in the sensing disc, 0
    beyond it (where the ranged sensor reports nothing: a report there, which no honest sensor makes, changes
    nothing).
    """
    if params.exact:
        pd, inside = _detection(params, offsets)
        pd = np.where(inside, pd, 0.0)
        q = params.false_alarm_probability
        with np.errstate(divide="ignore"):
            miss = np.maximum(np.log1p(-pd), EXCLUDED)
        return miss, np.log1p(pd * ((1.0 - q) / q))
    pd, pfa = filter_probabilities(params, offsets)
    hit = np.log(pd) - np.log(pfa)
    if params.hit_cap > 0:
        hit = np.minimum(hit, params.hit_cap)
    return np.log1p(-pd) - np.log1p(-pfa), hit


@dataclass(frozen=True, eq=False)
class GainRuns:
    """The gain window as runs of consecutive cells of the padded map, for the compiled kernel.

    Run ``r`` starts at flat offset ``start[r]`` from the candidate and holds ``length[r]`` cells; its
    coefficients start at ``lane[r]`` in :attr:`pfa`, :attr:`slope` and :attr:`h_slope`, padded to a
    multiple of four lanes with ``(1, 0, 0)``, which add exactly nothing to eq. (4)'s sum.
    """

    start: IntArray
    lane: IntArray
    length: IntArray
    first: IntArray
    """Where run ``r``'s cells begin among the window's cells in offset order (for a window's own copy)."""
    pfa: FloatArray
    slope: FloatArray
    h_slope: FloatArray
    tangent_slopes: FloatArray
    """``(T, lanes)``: ``f'(P_t)`` at each cell for the tangent points :data:`TANGENT_POINTS` (0 in padding)."""
    tangent_intercepts: FloatArray
    """``(T,)``: ``Σ f(P_t) - P_t f'(P_t)`` over the window, in nats."""
    bound_margin: float
    """An upper bound, in nats, on the rounding of a tangent bound and of an exact sum together."""


TANGENT_POINTS = (0.02, 0.15, 0.6)
"""Where the upper bounds of eq. (4) touch each cell's gain (:func:`swarm.gain.best_gain_candidate`). Chosen
by measurement: on 726 decisions of 20 missions these leave 3.3 of 16 candidates to compute on average,
against 4.3 for (0.1, 0.9) and 16 for 0.5 alone (most cells are near 0 or near the prior's 1/2)."""


def gain_runs(flat_offsets: IntArray, pfa: FloatArray, slope: FloatArray, h_slope: FloatArray) -> GainRuns:
    """Split ``flat_offsets`` (ascending) into runs of consecutive cells and pad each run's coefficients.

    A cell's gain ``f(P) = h(Pfa + P (Pd - Pfa)) - h(Pfa) - P (h(Pd) - h(Pfa))`` (nats) is concave in ``P``
    (the mutual information of a fixed channel in its input), so each of its tangents bounds it from above:
    ``f(P) <= f(P_t) + f'(P_t) (P - P_t)`` with ``f'(P) = (Pd - Pfa) ln((1-q)/q) - (h(Pd) - h(Pfa))``. Summed
    over the window, ``min_t (intercept_t + Σ slope_t P)`` bounds eq. (4) at the price of a dot product.
    """
    breaks = np.flatnonzero(np.diff(flat_offsets) != 1) + 1
    first = np.concatenate([[0], breaks])
    length = np.diff(np.concatenate([first, [flat_offsets.size]]))
    padded_length = -(-length // 4) * 4
    lane = np.concatenate([[0], np.cumsum(padded_length)[:-1]])
    # where each window cell's coefficients go among the padded lanes
    slot = np.repeat(lane - first, length) + np.arange(flat_offsets.size)
    lanes = int(padded_length.sum())

    def pack(values: FloatArray, pad: float) -> FloatArray:
        out = np.full(lanes, pad)
        out[slot] = values
        return out

    tangent_slopes = np.zeros((len(TANGENT_POINTS), lanes))
    intercepts = np.empty(len(TANGENT_POINTS))
    for t, p0 in enumerate(TANGENT_POINTS):
        q0 = pfa + p0 * slope
        value = binary_entropy_nats(q0) - binary_entropy_nats(pfa) - p0 * h_slope
        derivative = slope * (np.log1p(-q0) - np.log(q0)) - h_slope
        tangent_slopes[t] = pack(derivative, 0.0)
        intercepts[t] = float((value - p0 * derivative).sum())
    # A sum of K terms rounds by at most K ε Σ|terms|: the bound's terms are at most max|slope| each, the
    # exact sum's at most 2 ln 2 + max|h_slope| (nats); twice the worst case of both, about 1e-8 nats here,
    # against gains of ~10 nats.
    k, eps = flat_offsets.size, float(np.finfo(np.float64).eps)
    bound_terms = k * float(np.abs(tangent_slopes).max()) + float(np.abs(intercepts).max())
    exact_terms = k * (2.0 * math.log(2.0) + float(np.abs(h_slope).max()))
    margin = 2.0 * k * eps * (bound_terms + exact_terms)
    return GainRuns(
        flat_offsets[first], lane, length, first, pack(pfa, 1.0), pack(slope, 0.0), pack(h_slope, 0.0),
        tangent_slopes, intercepts, margin,
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class ScanModel:
    """Precomputed kernels of one scan for a parameter set; build with :func:`scan_model`."""

    params: SearchParams
    update_reach: int
    """Half-width, in cells, of the square that holds the update disc."""
    miss_kernel: FloatArray
    """``(2w+1, 2w+1)`` miss log-likelihood ratio, 0 outside the update disc."""
    hit_kernel: FloatArray
    """``(2w+1, 2w+1)`` hit minus miss log-likelihood ratio (what a detection adds on top)."""
    gain_reach: int
    """Half-width, in cells, of the square that holds the gain disc."""
    gain_offsets: IntArray
    """``(K, 2)`` offsets of the cells summed in the expected gain."""
    gain_flat_offsets: IntArray
    """The same offsets into a map padded by ``gain_reach`` cells, flattened row-major."""
    gain_pfa: FloatArray
    """Filter ``Pfa`` at each gain offset."""
    gain_pd_minus_pfa: FloatArray
    """``Pd - Pfa`` at each gain offset (the slope of ``q`` in ``P``)."""
    gain_h_pd_minus_pfa: FloatArray
    """``h(Pd) - h(Pfa)`` in nats at each gain offset."""
    gain_h_pfa_sum: float
    """``Σ h(Pfa)`` over the gain offsets, in nats."""
    gain_runs: GainRuns
    """The gain offsets and coefficients as the compiled kernel reads them."""

    def detection_llr(self, offsets: IntArray) -> FloatArray:
        """What a detection at each of ``offsets`` adds beyond the window's miss term."""
        if not offsets.size:
            return _NO_VALUES
        w = self.update_reach
        ix = offsets + w
        # the common case: every detection in the window (false alarms always are: the sensing disc is smaller)
        low, high = span(ix)
        if low >= 0 and high <= 2 * w:
            return self.hit_kernel[ix[:, 0], ix[:, 1]]
        inside = np.all(np.abs(offsets) <= w, axis=1)
        out = np.empty(len(offsets))
        ix = offsets[inside] + w
        out[inside] = self.hit_kernel[ix[:, 0], ix[:, 1]]
        far = offsets[~inside]
        if far.size:
            out[~inside] = log_likelihood_ratios(self.params, far)[1]
        return out


_NO_VALUES = np.zeros(0)
_NO_VALUES.setflags(write=False)


@lru_cache(maxsize=64)
def scan_model(params: SearchParams) -> ScanModel:
    """The (cached) :class:`ScanModel` of ``params``."""
    radius = params.update_window * params.a / params.R0
    w = math.floor(radius)
    d = np.arange(-w, w + 1)
    grid = np.stack(np.meshgrid(d, d, indexing="ij"), axis=-1)
    miss, hit = log_likelihood_ratios(params, grid)
    in_disc = grid[..., 0] ** 2 + grid[..., 1] ** 2 <= radius * radius + 1e-9
    miss = np.where(in_disc, miss, 0.0)

    # the exact filter's scan tells nothing beyond the sensing disc
    gain_radius = (
        min(params.gain_window * params.a, params.sensing_radius) if params.exact else params.gain_window * params.a
    )
    g_offsets = disc_offsets(gain_radius / params.R0)
    g_reach = int(np.abs(g_offsets).max())
    g_pd, g_pfa = filter_probabilities(params, g_offsets)
    h_pd, h_pfa = binary_entropy_nats(g_pd), binary_entropy_nats(g_pfa)
    stride = params.b + 2 * g_reach
    flat = g_offsets[:, 0] * stride + g_offsets[:, 1]
    model = ScanModel(
        params=params,
        update_reach=w,
        miss_kernel=miss,
        hit_kernel=hit - miss,
        gain_reach=g_reach,
        gain_offsets=g_offsets,
        gain_flat_offsets=flat,
        gain_pfa=g_pfa,
        gain_pd_minus_pfa=g_pd - g_pfa,
        gain_h_pd_minus_pfa=h_pd - h_pfa,
        gain_h_pfa_sum=float(h_pfa.sum()),
        gain_runs=gain_runs(flat, g_pfa, g_pd - g_pfa, h_pd - h_pfa),
    )
    # every map of these parameters shares the (cached) model: its kernels are read-only
    for value in [*vars(model).values(), *vars(model.gain_runs).values()]:
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return model
