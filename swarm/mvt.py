"""The marginal-value phase length: ``phase_length="mvt"``, a closed form for the scans of a diffusion phase.

Charnov's marginal-value theorem: a forager that moves between patches of equal worth, at travel time ``T`` a
move, maximises its long-run rate of gain by leaving a patch once its gain rate has fallen to the long-run
rate itself, i.e. by staying the ``n`` that maximises ``G(n) / (T + n τ0)``. Here a patch is the cell a drone
scans from, ``G(n)`` the expected information of ``n`` scans from it (eq. 4's quantity over ``n`` scans), and
``T`` the mean ballistic flight ``τ_b = γa/V0`` (section III.C). Applied once, to a fresh map (the prior, a cell
far from the edges), it gives a fixed phase of ``n*`` scans, equivalent to ``p* = (1 - exp(-γ))^{n*}`` in the
paper's rule ``n = ln p* / ln(1 - exp(-L0/a))``, with no parameter tuned per ``a``.

``G(n)`` is the filter's own expectation:

- a per-cell filter (eqs. 2-3): the cells are independent, each scan's report of cell ``j`` is Bernoulli
  (``Pd_j`` with a target, ``Pfa_j`` without), so ``n`` scans tell what the count ``K_j`` of reports tells:
  ``G(n) = Σ_j I(o_j; K_j) = Σ_j [H(K_j) - P_0 H(Bin(n, Pd_j)) - (1 - P_0) H(Bin(n, Pfa_j))]`` over the update
  window, ``H(K_j)`` the entropy of the mixture ``P_0 Bin(n, Pd_j) + (1 - P_0) Bin(n, Pfa_j)``;
- one target's posterior: ``I(C; D_1..n)`` (:func:`swarm.posterior.target_information` with ``scans=n``).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from swarm.arrays import FloatArray
from swarm.params import SearchParams
from swarm.posterior import TargetPosterior, binomial_pmf, target_information
from swarm.scanmodel import filter_probabilities
from swarm.sensor import disc_offsets

MAX_SCANS = 64
"""The longest phase the rule considers (a phase of the paper's defaults is 15 scans)."""


def _entropy(pmf: FloatArray) -> FloatArray:
    """Shannon entropy in nats along the last axis."""
    positive = np.where(pmf > 0.0, pmf, 1.0)
    result: FloatArray = -(pmf * np.log(positive)).sum(axis=-1)
    return result


def fresh_information(params: SearchParams, scans: int) -> float:
    """``G(n)``, in nats: the expected information of ``scans`` scans from a cell of a fresh map far from the edges
    (the module's docstring)."""
    if isinstance(scans, bool) or not isinstance(scans, int) or scans < 0:
        raise ValueError(f"scans={scans!r} is out of range: scans must be an integer >= 0")
    if scans == 0:
        return 0.0
    if params.one_target_posterior:
        centre = params.b // 2
        return float(target_information(TargetPosterior(params, keep_own=False), [(centre, centre)], scans)[0])
    offsets = disc_offsets(params.update_window * params.a / params.R0)
    pd, pfa = filter_probabilities(params, offsets)
    prior = 1.0 / (1.0 + math.exp(-params.prior_logodds))
    with_target, without = binomial_pmf(scans, pd), binomial_pmf(scans, pfa)
    mixture = prior * with_target + (1.0 - prior) * without
    per_cell = _entropy(mixture) - prior * _entropy(with_target) - (1.0 - prior) * _entropy(without)
    return float(per_cell.sum())


@lru_cache(maxsize=64)
def mvt_scans(params: SearchParams) -> int:
    """``n* = argmax_n G(n) / (τ_b + n τ0)`` over ``1 .. MAX_SCANS`` (the first of ties): the scans of a phase
    under ``phase_length="mvt"``. ``G`` is concave (information of more scans grows by less each time), so the
    rate has one peak and the search stops past it."""
    best, best_rate = 1, -math.inf
    for n in range(1, MAX_SCANS + 1):
        rate = fresh_information(params, n) / (params.tau_b + n * params.tau0)
        if rate > best_rate:
            best, best_rate = n, rate
        elif rate < best_rate:
            break
    return best


def phase_scans(params: SearchParams) -> int:
    """The scans of one fixed diffusion phase: :func:`mvt_scans` under ``phase_length="mvt"`` (at most the scans
    that fit in ``t_max``), :attr:`~swarm.params.SearchParams.phase_scans` otherwise."""
    if params.phase_length == "mvt":
        return min(mvt_scans(params), max(1, math.ceil(params.t_max / params.tau0)))
    return params.phase_scans


def mvt_p_star(params: SearchParams) -> float:
    """The ``p*`` of the paper's rule that gives :func:`mvt_scans` at ``L0 = γa``: ``(1 - exp(-L0/a))^{n*}``."""
    return (1.0 - math.exp(-params.L0 / params.a)) ** mvt_scans(params)
