"""Ending a diffusion phase by information-gain flux: ``phase_length="flux"`` (the paper's second future work).

The paper ends a diffusion phase after ``n = ln(p*) / ln(1 - exp(-L0/a))`` scans (eq. 13), ``p*`` given
by the user, and closes: "determine the optimal value of parameter p* (which at present is
user-specified) using the concept of information gain flux". This module ends a phase by the flux
itself, with no ``p*``.

**Flux.** A scan from cell ``c`` is expected to deliver eq. (4)'s reward ``R(c) = H - E[H⁺]`` (bits per
cell, the entropy of eq. 5; :func:`swarm.gain.expected_gain`). Divided by the time it takes it is a flux,
bits per unit time: ``R(c)/τ0`` for one more scan where the drone is, ``G/(T_f + kτ0)`` for a flight of
``T_f`` followed by ``k`` scans delivering ``G``.

**The rule: the marginal value theorem on the flux.** After a scan at ``x`` (and no suspect cell,
section III.C) the drone either scans once more at ``x`` or relocates to ``c``, the cell its policy flies
to (for the paper's strategy: the one of the ``A`` candidate jumps with the largest eq. (4) reward).
Charnov's marginal value theorem (patch leaving): a searcher that maximises its long-run rate of intake
stays in a patch while the patch's marginal rate is at least the rate it gets by moving on, travel time
included, and leaves as soon as it falls below. Here the marginal rate is the next scan's flux
``R(x)/τ0`` and the rate of moving on is that of the relocation with its own best phase,

    F_go = max_k G_c(k) / (T_f + k τ0),    G_c(k) = R_1(c) + ... + R_k(c),

with ``T_f = |x - c| R0 / V0`` the flight time (:func:`swarm.actions.travel_time`) and ``R_j(c)`` eq. (4)
at ``c`` on the map that the ``j - 1`` scans before it leave when they detect nothing (eq. 2 applied
``j - 1`` times: the expected course when the target is not there, which is the course of almost every
phase). The drone keeps scanning at ``x`` while

    R(x) / τ0  >=  F_go

and relocates otherwise; a gain within the rounding of eq. (4) (:func:`gain_resolution`) counts as none,
so that a drone where nothing is left to learn moves on. The ``k`` of ``F_go`` follows from the same
theorem: scan ``k + 1`` raises ``G_c(k)/(T_f + kτ0)`` exactly when its own flux ``R_{k+1}(c)/τ0``
exceeds that ratio, so scans are added while that holds (:func:`best_phase`: the first maximum, which
is the maximum when every miss leaves less to learn, as it does but for rare maps). ``k`` is bounded
by the scans that fit between the end of the flight and ``t_max``; a relocation that cannot end before
``t_max`` delivers nothing (``F_go = 0``).

In the paper's terms: ``n`` (eq. 13) makes the probability ``P_n`` of missing a target at ``L0`` reach
``p*`` after every phase alike. The flux rule instead stops where the information still to be had
*here* flows more slowly than the information a jump would bring, which depends on the map: a phase
is long where the drone's neighbourhood is fresh and its options are poor, and short in the opposite
case. Every quantity is the model's own (eqs. 1-5, ``τ0``, ``V0``, ``t_max``): no ``p*`` and no
constant set per ``a``.

A phase of this rule is made of single scans, each decided after the one before (``Scan(1)``), so that
the decision sees every detection as it happens. Cost per decision: the ``A + 1`` eq. (4) windows of the
current cell and the candidates (the relocation's own decision, made after every scan) and one window
per scan of the chosen candidate's curve, whose maximum comes after a few scans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.actions import Fly, scans_that_fit, travel_time
from swarm.arrays import FloatArray
from swarm.gain import gain_resolution
from swarm.kernels import compiled
from swarm.params import SearchParams
from swarm.sensor import Cell
from swarm.threatmap import ProbabilityMap

_LN2 = math.log(2.0)
_ORIGIN = np.zeros(1, dtype=np.int64)
_ORIGIN.setflags(write=False)


@dataclass(frozen=True)
class FluxDecision:
    """One decision of the flux rule after a scan at ``position``: stay and scan, or relocate to ``destination``."""

    stay: bool
    """Scan once more where the drone is (``R(x)/τ0 >= F_go`` and ``R(x)`` above the rounding of eq. 4)."""
    stay_rate: float
    """``R(x)/τ0``: the flux of the next scan at the current cell (bits per cell per unit time)."""
    go_rate: float
    """``F_go = G_c(k) / (T_f + k τ0)``: the flux of relocating to the destination with its best phase."""
    go_gain: float
    """``G_c(k)``: the expected gain of that phase (bits per cell)."""
    go_scans: int
    """``k``: the scans of that phase (0 when the flight cannot end before ``t_max``)."""
    flight_time: float
    """``T_f``: the flight's duration."""


def phase_gains(threat_map: ProbabilityMap, cell: Cell, scans: int) -> FloatArray:
    """Eq. (4) of each of ``scans`` successive scans from ``cell``, each on the map the scans before it
    leave when they detect nothing (eq. 2): ``R_1(c), ..., R_scans(c)`` in bits per cell.

    ``R_1`` is :func:`swarm.gain.expected_gain` at ``cell``. Cells beyond the gain window are left out, as
    there. Returns ``(scans,)``.
    """
    gains = np.empty(max(scans, 0))
    curve = _Curve(threat_map, cell)
    for j in range(gains.size):
        gains[j] = curve.next_gain()
    return gains


class _Curve:
    """The gains of successive detection-free scans from one cell, one at a time."""

    def __init__(self, threat_map: ProbabilityMap, cell: Cell) -> None:
        model = threat_map.model
        padded = threat_map.padded_probabilities
        centre = (cell[0] + threat_map.pad) * padded.shape[1] + (cell[1] + threat_map.pad)
        self._p = padded.ravel()[centre + model.gain_flat_offsets]  # a copy: the map is not changed
        self._pfa = model.gain_pfa
        self._slope = model.gain_pd_minus_pfa
        pd = model.gain_pd_minus_pfa + model.gain_pfa
        self._miss_pd = 1.0 - pd
        self._miss_pfa = 1.0 - model.gain_pfa
        self._h_slope = model.gain_h_pd_minus_pfa
        self._h_pfa_sum = model.gain_h_pfa_sum
        self._scale = -_LN2 * threat_map.params.C
        self._runs = model.gain_runs
        self._sum = np.empty(1)
        self._first = True

    def next_gain(self) -> float:
        """The gain of the next scan, then the map moves on by that scan's miss (eq. 2)."""
        p = self._p
        if not self._first:
            kept = self._miss_pd * p
            p = self._p = kept / (kept + self._miss_pfa * (1.0 - p))
        self._first = False
        # Σ h(q) - P h(Pd) - (1-P) h(Pfa) in nats, as swarm.gain.expected_gain (mutual information); the
        # window's copy is its own map, its cells the runs' cells one after another, from a centre at 0
        if compiled is not None:
            runs = self._runs
            compiled.gain_sums(
                p, _ORIGIN, runs.first, runs.lane, runs.length, runs.pfa, runs.slope, runs.h_slope, self._sum
            )
            neg = float(self._sum[0])
        else:
            q = self._pfa + self._slope * p
            not_q = 1.0 - q
            neg = float(q @ np.log(q) + not_q @ np.log(not_q) + p @ self._h_slope)
        return (neg + self._h_pfa_sum) / self._scale


def best_phase(threat_map: ProbabilityMap, cell: Cell, travel: float, tau0: float, max_scans: int) -> tuple[int, float]:
    """``(k, G_c(k))`` of the phase at ``cell`` that maximises ``G_c(k) / (travel + k τ0)`` (its first maximum),
    with ``k <= max_scans``; ``(0, 0.0)`` when no scan fits."""
    if max_scans < 1:
        return 0, 0.0
    curve = _Curve(threat_map, cell)
    k, total = 1, curve.next_gain()
    while k < max_scans:
        gain = curve.next_gain()
        # scan k + 1 raises the ratio iff its own flux gain/τ0 exceeds total/(travel + k τ0)
        if not gain * (travel + k * tau0) > total * tau0:
            break
        k, total = k + 1, total + gain
    return k, total


def flux_decision(
    threat_map: ProbabilityMap,
    position: Cell,
    destination: Cell,
    now: float,
    params: SearchParams,
    stay_gain: float | None = None,
) -> FluxDecision:
    """The flux rule (see the module) after a scan at ``position`` at time ``now``, the relocation going to
    ``destination``. ``stay_gain`` is eq. (4) at ``position`` if already computed."""
    if stay_gain is None:
        stay_gain = float(phase_gains(threat_map, position, 1)[0])
    tau0 = params.tau0
    flight = travel_time(params, position, Fly(destination))
    fit = scans_that_fit(params, now + flight, params.t_max)
    scans, gain = best_phase(threat_map, destination, flight, tau0, fit)
    go_rate = gain / (flight + scans * tau0) if scans else 0.0
    stay_rate = stay_gain / tau0
    return FluxDecision(
        stay=stay_gain > gain_resolution(threat_map) and stay_rate >= go_rate,
        stay_rate=stay_rate,
        go_rate=go_rate,
        go_gain=gain,
        go_scans=scans,
        flight_time=flight,
    )
