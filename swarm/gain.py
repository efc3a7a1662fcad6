"""Expected entropy reduction of one scan from each of many candidate cells (eqs. 4-5).

Under the filter's per-cell model a scan from ``c`` detects cell ``m`` with probability
``q = Pd·P + Pfa·(1-P)``, after which ``P`` becomes ``P⁺ = Pd·P/q`` (eq. 3), and otherwise
``P⁻ = (1-Pd)·P/(1-q)`` (eq. 2). The expected entropy of the cell after the scan is
``q·h(P⁺) + (1-q)·h(P⁻)``, so its expected reduction is the mutual information between the
cell's state and its detection indicator::

    h(P) - q·h(P⁺) - (1-q)·h(P⁻) = h(q) - P·h(Pd) - (1-P)·h(Pfa)

an identity that needs one logarithm pair per cell instead of three. Eq. (4) is that sum over
the cells, divided by ``C`` as in eq. (5). Cells beyond ``gain_window * a`` from the candidate
(where ``Pd`` is negligible) are left out; cells off the grid hold ``P = 0`` and add nothing.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import numpy.typing as npt

from swarm.arrays import FloatArray, IntArray
from swarm.kernels import compiled
from swarm.posterior import information_resolution, target_information
from swarm.threatmap import ProbabilityMap

_LN2 = math.log(2.0)
_EPS = float(np.finfo(np.float64).eps)
_workspaces = threading.local()


_Workspace = tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]
"""The gather index and the four float temporaries of :func:`expected_gain`."""


def _workspace(k: int, n_offsets: int) -> _Workspace:
    # Reused per thread: fresh temporaries of this size come from newly mapped pages, whose
    # faults cost more than the arithmetic on them.
    cache: dict[tuple[int, int], _Workspace] = _workspaces.__dict__.setdefault("by_shape", {})
    key = (k, n_offsets)
    if key not in cache:
        index = np.empty((k, n_offsets), dtype=np.int64)
        p, q, not_q, log = (np.empty((k, n_offsets)) for _ in range(4))
        cache[key] = (index, p, q, not_q, log)
    return cache[key]


def expected_gain(threat_map: ProbabilityMap, cells: npt.ArrayLike) -> FloatArray:
    """Expected entropy reduction ``R(α) = H - E[H⁺]`` in bits (eq. 4) of a scan from each cell.

    ``cells`` is an integer array ``(k, 2)`` of on-grid cells; returns ``(k,)``. For one target's exact
    posterior (:attr:`~swarm.params.SearchParams.one_target_posterior`) the posterior's own expected entropy
    reduction, :func:`swarm.posterior.target_information`, in the same unit (bits, divided by ``C``).
    """
    if threat_map.params.one_target_posterior:
        gains: FloatArray = target_information(threat_map, cells) / (_LN2 * threat_map.params.C)
        return gains
    return _gains_at(threat_map, _centres(threat_map, cells))


def _gains_at(threat_map: ProbabilityMap, centres: IntArray) -> FloatArray:
    """:func:`expected_gain` at flat indices into the padded map (:func:`_centres`)."""
    model = threat_map.model
    padded = threat_map.padded_probabilities
    if compiled is not None:
        runs = model.gain_runs
        neg_gain = np.empty(len(centres))
        compiled.gain_sums(
            padded.ravel(), centres, runs.start, runs.lane, runs.length, runs.pfa, runs.slope, runs.h_slope, neg_gain
        )
    else:
        neg_gain = _window_sums(threat_map, centres)
    neg_gain += model.gain_h_pfa_sum
    return neg_gain / (-_LN2 * threat_map.params.C)


def _centres(threat_map: ProbabilityMap, cells: npt.ArrayLike) -> IntArray:
    """Flat indices of ``cells`` (``(k, 2)`` on the grid) into the map's padded probabilities."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    pad, stride = threat_map.pad, threat_map.padded_probabilities.shape[1]
    centres: IntArray = (cells[:, 0] + pad) * stride + (cells[:, 1] + pad)
    return centres


def gain_resolution(threat_map: ProbabilityMap) -> float:
    """The rounding of eq. (4) (bits per cell): below it a scan's gain is indistinguishable from none.

    Eq. (4) sums ``K`` cell terms of at most a few nats each (the gain window's offsets) in double
    precision; ``8 K ε / C`` bounds the error of that sum with room to spare. A scan that cannot deliver
    more than this is no reason to stay (a sea with nothing left to learn would otherwise hold the drone).
    """
    return 8.0 * threat_map.model.gain_flat_offsets.size * _EPS / threat_map.params.C


def best_candidate(gains: npt.ArrayLike, resolution: float) -> int:
    """The index of the highest gain, where gains within ``resolution`` (:func:`gain_resolution`) of it
    are a tie that the first candidate wins.

    Ties are real: two candidates whose windows mirror each other on an untouched map have the same gain,
    and which of them a sum's rounding favours depends on the order it adds the cells in (NumPy's and the
    compiled kernel's differ). Taking the first of the tied keeps the choice the same in every
    implementation, as ``argmax`` does for exact ties.
    """
    values = np.asarray(gains, dtype=np.float64).tolist()  # a few candidates: Python beats NumPy's calls
    floor = max(values) - resolution
    return next(i for i, value in enumerate(values) if value >= floor)


def best_gain_candidate(threat_map: ProbabilityMap, cells: npt.ArrayLike) -> int:
    """``best_candidate(expected_gain(threat_map, cells), gain_resolution(threat_map))``, computing eq. (4)
    only for the candidates that can win.

    Each cell's gain is concave in its ``P``, so tangents bound a window's gain from above at the price of a
    dot product (:func:`swarm.scanmodel.gain_runs`). The candidates are computed in the order of their
    bounds until the next bound is below the best gain so far by more than the tie's resolution and the
    roundings' margin: no candidate left can then win or tie, and the choice is the full computation's, bit
    for bit (tested). On the paper's missions 3.3 of 16 candidates are computed on average. The compiled
    kernel's ``best_gain`` runs this; without it every candidate is computed.
    """
    if threat_map.params.one_target_posterior:
        return _best_target_candidate(threat_map, cells)
    resolution = gain_resolution(threat_map)
    centres = _centres(threat_map, cells)
    if compiled is None or len(centres) < 3:
        return best_candidate(_gains_at(threat_map, centres), resolution)
    model = threat_map.model
    runs = model.gain_runs
    return compiled.best_gain(
        threat_map.padded_probabilities.ravel(), centres, runs.start, runs.lane, runs.length,
        runs.pfa, runs.slope, runs.h_slope,
        runs.tangent_slopes, runs.tangent_intercepts, model.gain_h_pfa_sum, -_LN2 * threat_map.params.C,
        resolution, runs.bound_margin,
    )  # fmt: skip


def _best_target_candidate(threat_map: ProbabilityMap, cells: npt.ArrayLike) -> int:
    """:func:`best_gain_candidate` for one target's posterior, computing its information only where it can win.

    The per-cell sum of eq. (4) over the posterior's probabilities bounds the information from above (``H(D) <=
    Σ_j H(d_j)`` and the cells' reports are independent given the target: ``I(C; D) <= Σ_j I(d_j; [C = j])``),
    about 1e-5 above it on the paper's missions. Candidates are computed in the order of their bounds until the
    next bound, less its rounding, is below the best information so far by more than the tie's resolution: the
    choice is the full computation's (tested), after one or two candidates instead of all.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    resolution = information_resolution(threat_map.params)
    bounds = _gains_at(threat_map, _centres(threat_map, cells))
    margin = gain_resolution(threat_map)
    gains = np.full(len(cells), -np.inf)
    best = -np.inf
    for k in np.argsort(-bounds, kind="stable").tolist():
        if bounds[k] + margin < best - resolution:
            break
        gains[k] = target_information(threat_map, cells[k : k + 1])[0] / (_LN2 * threat_map.params.C)
        best = max(best, float(gains[k]))
    return best_candidate(gains, resolution)


def _window_sums(threat_map: ProbabilityMap, centres: IntArray) -> FloatArray:
    """``Σ q ln q + (1-q) ln(1-q) + P (h(Pd) - h(Pfa))`` over each centre's gain window, in NumPy (the
    specification of ``swarm/_kernels.c``'s ``gain_sums``)."""
    model = threat_map.model
    index, p, q, not_q, log = _workspace(len(centres), model.gain_flat_offsets.size)
    np.add(centres[:, None], model.gain_flat_offsets[None, :], out=index)
    np.take(threat_map.padded_probabilities.ravel(), index, out=p)
    np.multiply(p, model.gain_pd_minus_pfa, out=q)
    q += model.gain_pfa
    np.subtract(1.0, q, out=not_q)
    # log(1-q) rather than log1p(-q): 3x faster, and its absolute error (1e-16) is what counts
    # in a sum of per-cell entropies.
    np.log(q, out=log)
    sums: FloatArray = np.vecdot(q, log)  # a generalised ufunc: numpy's stubs leave its result untyped
    np.log(not_q, out=log)
    sums += np.vecdot(not_q, log)
    sums += np.vecdot(p, model.gain_h_pd_minus_pfa)
    return sums
