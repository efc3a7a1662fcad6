"""Which implementation runs the hot paths: the compiled kernels of ``swarm/_kernels.c`` or NumPy.

The compiled kernels compute eq. (4)'s sum over each candidate's gain window
(:func:`swarm.gain.expected_gain`), and the window update of a scan: ``ℓ += Δ``, the probabilities and
the entropy of the cells it changed (:class:`swarm.threatmap.ThreatMap`). NumPy's float64 ``log`` and
``exp`` are the C library's scalar ones on machines without AVX-512; the kernels' are branch-free
polynomials over four lanes. They agree with the NumPy code, which stays the specification, to a few
ulp per cell (tests/test_kernels.py), and a mission chooses the same actions with either.

The install builds them when a C compiler is present and falls back to NumPy otherwise; setting the
environment variable ``SWARM_SEARCH_KERNELS=numpy`` before the import forces NumPy (to compare the
two, or to rule the kernels out).
"""

from __future__ import annotations

import importlib
import os
from typing import Protocol, cast

from swarm.arrays import FloatArray, IntArray


class Kernels(Protocol):
    """The functions of ``swarm._kernels``. Arrays are float64 (int64 where named so) with contiguous rows;
    each function checks types, shapes and bounds, and raises ValueError naming the argument."""

    def gain_sums(
        self,
        padded: FloatArray,
        centres: IntArray,
        run_start: IntArray,
        run_lane: IntArray,
        run_length: IntArray,
        pfa: FloatArray,
        slope: FloatArray,
        h_slope: FloatArray,
        out: FloatArray,
    ) -> None:
        """``out[c] = Σ q ln q + (1-q) ln(1-q) + P (h(Pd) - h(Pfa))`` over centre ``c``'s gain window
        (:class:`swarm.scanmodel.GainRuns`); ``swarm.gain._window_sums`` is the specification."""

    def gain_bounds(
        self,
        padded: FloatArray,
        centres: IntArray,
        run_start: IntArray,
        run_lane: IntArray,
        run_length: IntArray,
        slopes: FloatArray,
        intercepts: FloatArray,
        out: FloatArray,
    ) -> None:
        """``out[c] = min_t intercepts[t] + Σ slopes[t] P`` over centre ``c``'s gain window: upper bounds of
        eq. (4) in nats (:func:`swarm.scanmodel.gain_runs`)."""

    def best_gain(
        self,
        padded: FloatArray,
        centres: IntArray,
        run_start: IntArray,
        run_lane: IntArray,
        run_length: IntArray,
        pfa: FloatArray,
        slope: FloatArray,
        h_slope: FloatArray,
        slopes: FloatArray,
        intercepts: FloatArray,
        h_pfa_sum: float,
        scale: float,
        resolution: float,
        margin: float,
    ) -> int:
        """The index :func:`swarm.gain.best_gain_candidate` returns, by its bounded search."""

    def logistic(self, logodds: FloatArray, out: FloatArray) -> None:
        """``out = 1 / (1 + exp(min(-logodds, 700)))`` (:func:`swarm.threatmap.probability`)."""

    def window_max(self, logodds: FloatArray, delta: FloatArray) -> float:
        """``max(logodds + delta)``."""

    def window_add(self, logodds: FloatArray, own: FloatArray | None, delta: FloatArray, p: FloatArray) -> float:
        """``logodds += delta``, ``own += delta`` (unless None), ``p = logistic(logodds)``; returns
        ``max(logodds)`` after the update."""

    def entropy_bits(self, logodds: FloatArray, p: FloatArray, out: FloatArray) -> None:
        """``out`` = binary entropy in bits of the cells (:func:`swarm.threatmap.entropy_from` / ln 2)."""

    def jump_cells(
        self,
        lengths: FloatArray,
        angles: FloatArray,
        cells: IntArray,
        rows: IntArray,
        x: float,
        y: float,
        R0: float,
        b: int,
    ) -> int:
        """``cells[rows[j]]`` = the cell a jump of ``lengths[j]`` a.u. at angle ``angles[j]`` from ``(x, y)``
        reaches; ``rows`` compacted in place to the rows off the grid, and their number returned
        (:func:`swarm.policies.jump_candidates`)."""


def _load() -> Kernels | None:
    if os.environ.get("SWARM_SEARCH_KERNELS", "").strip().lower() == "numpy":
        return None
    try:
        return cast(Kernels, importlib.import_module("swarm._kernels"))
    except ImportError:  # built without a C compiler: the NumPy path serves
        return None


compiled: Kernels | None = _load()
"""The compiled kernels, or None where NumPy serves."""

COMPILED: bool = compiled is not None
"""Whether the compiled kernels serve this process."""
