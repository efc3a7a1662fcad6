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
from swarm.threatmap import ProbabilityMap

_LN2 = math.log(2.0)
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

    ``cells`` is an integer array ``(k, 2)`` of on-grid cells; returns ``(k,)``.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    model = threat_map.model
    pad = threat_map.pad
    padded = threat_map.padded_probabilities
    centres = (cells[:, 0] + pad) * padded.shape[1] + (cells[:, 1] + pad)
    index, p, q, not_q, log = _workspace(len(cells), model.gain_flat_offsets.size)
    np.add(centres[:, None], model.gain_flat_offsets[None, :], out=index)
    np.take(padded.ravel(), index, out=p)
    np.multiply(p, model.gain_pd_minus_pfa, out=q)
    q += model.gain_pfa
    np.subtract(1.0, q, out=not_q)
    # log(1-q) rather than log1p(-q): 3x faster, and its absolute error (1e-16) is what counts
    # in a sum of per-cell entropies.
    np.log(q, out=log)
    neg_gain: FloatArray = np.vecdot(q, log)  # a generalised ufunc: numpy's stubs leave its result untyped
    np.log(not_q, out=log)
    neg_gain += np.vecdot(not_q, log)
    neg_gain += np.vecdot(p, model.gain_h_pd_minus_pfa)
    neg_gain += model.gain_h_pfa_sum
    return neg_gain / (-_LN2 * threat_map.params.C)
