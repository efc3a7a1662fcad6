"""Parameters of the search model and strategy (paper sections II-III, docs/design.md).

Every number of the paper and every choice the paper leaves open is a field of
:class:`SearchParams`; derived quantities (``gamma``, ``tau_b``, ``n``, the sensing
radius, the filter's per-cell false-alarm probability) are properties.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, fields, replace
from functools import cached_property
from typing import Any, Literal, TypeAlias

PfaModel = Literal["disc", "literal", "disc_tail", "disc_scaled", "exact"]
SensorModel = Literal["paper", "ranged"]
PhaseLength = Literal["fixed", "exponential", "flux", "mvt"]
L0Rule = Literal["mean", "last_flight"]

PFA_MODELS: tuple[str, ...] = ("disc", "literal", "disc_tail", "disc_scaled", "exact")
SENSOR_MODELS: tuple[str, ...] = ("paper", "ranged")
PHASE_LENGTHS: tuple[str, ...] = ("fixed", "exponential", "flux", "mvt")
L0_RULES: tuple[str, ...] = ("mean", "last_flight")

MOTION_FIELDS: tuple[str, ...] = (
    "target_D",
    "target_drift_x",
    "target_drift_y",
    "filter_D",
    "filter_drift_x",
    "filter_drift_y",
    "filter_step",
)
"""The fields of a moving target and of the filter's motion model."""

SCENARIO_FIELDS: tuple[str, ...] = (*MOTION_FIELDS, "targets", "hit_cap", "sensor", "declarers")
"""The fields added after the paper's model (motion, several targets, the cap on a detection's evidence, the
sensor, the drones a declaration needs): in
:meth:`SearchParams.to_dict` and the fingerprint only when they differ from their default, so that the paper's
missions keep theirs."""

MAX_DECLARERS: int = 2**16
"""The most drones a declaration may need (a team has at most 2^16 drones: their ids are u16 on the wire)."""

ParamValue: TypeAlias = int | float | str
"""The value of a :class:`SearchParams` field (``b`` and ``A`` are ints, the choices strings)."""


@dataclass(frozen=True)
class SearchParams:
    """All parameters of one search; defaults are the paper's (section IV.A).

    Distances are in arbitrary units (a.u.) with the grid period ``R0``; times in a.u. of
    time. Invalid values raise :class:`ValueError` naming the field and its allowed range.
    """

    b: int = 100
    """Grid size: the search area has ``b x b`` cells."""
    R0: float = 1.0
    """Grid period (distance between neighbouring cell centres)."""
    a: float = 3.0
    """Sensor range constant of ``Pd(r) = exp(-r/a)`` (eq. 1)."""
    V0: float = 20.0
    """Speed of the ballistic flight."""
    v0: float = 1.0
    """Speed of a surface move."""
    p_star: float = 0.05
    """Miss probability ``p*`` that ends a diffusion phase (sets ``n``; unused by ``phase_length=flux``)."""
    lam: float = 0.05
    """Mean number of false alarms per scan in the sensing disc (Poisson rate ``λ``)."""
    zeta: float = 0.7
    """Threshold ``ζ`` on ``max P`` above which the drone moves on the surface instead of flying."""
    eps: float = 1e-3
    """The search is declared when ``max P >= 1 - eps``."""
    A: int = 16
    """Number of candidate ballistic jumps per decision."""
    tau0: float = 1.0
    """Duration of one scan."""
    t_max: float = 5000.0
    """Time budget; the run is truncated (a failure) when it is exhausted."""
    sensing_radius_factor: float = 3.0
    """Radius of the sensing disc (false-alarm support) in units of ``a``."""
    sigma_r: float = 0.1
    """Standard deviation of the range noise of a true detection, in a.u."""
    sigma_phi: float = 0.002
    """Standard deviation of the azimuth noise of a true detection, in radians."""
    pfa_model: PfaModel = "disc"
    """Filter false-alarm model: ``disc`` = ``λ`` inside the sensing disc, 0 outside;
    ``literal`` = ``λ/N_disc`` everywhere; ``disc_tail`` = ``λ`` inside, ``λ/N_disc`` outside;
    ``disc_scaled`` = ``3λ/N_disc`` inside, 0 outside; ``exact`` = the posterior of the ``ranged`` sensor
    (:attr:`sensor`), no clamp and no cap (:mod:`swarm.posterior`)."""
    clamp: float = 1e-12
    """The filter clamps ``Pd`` and ``Pfa`` into ``[clamp, 1 - clamp]`` so log-odds stay finite."""
    hit_cap: float = 0.0
    """Largest log-likelihood ratio a detection adds to its cell, in nats (0: no cap, the paper's filter). With
    the true sensor's false-alarm rate (``pfa_model="literal"``) one detection adds up to 8.5 nats, more than
    the declaration's ``logit(1 - eps)`` (6.9 at the defaults), so a single false alarm declares; with a cap
    ``c`` a declaration from the prior needs at least ``ceil(logit(1 - eps) / c)`` detections of the cell
    (preset ``calibrated``: 3.4, three)."""
    update_window: float = 10.0
    """Radius, in units of ``a``, of the disc of cells a scan updates."""
    gain_window: float = 8.0
    """Radius, in units of ``a``, of the disc of cells summed in the expected gain (eq. 4)."""
    phase_length: PhaseLength = "fixed"
    """Diffusion phase of ``round(n)`` scans (``fixed``), of a geometric number of scans with
    mean ``n`` (``exponential``, eq. 6 read literally), or of single scans while the next scan's
    information-gain flux is at least a relocation's (``flux``: no ``p*``, see swarm/flux.py), or of the
    marginal-value theorem's ``n*`` scans, the ``n`` maximising a fresh map's information of ``n`` scans per
    ``τ_b + n τ0`` (``mvt``: no ``p*``, see swarm/mvt.py)."""
    L0_rule: L0Rule = "mean"
    """``L0`` used for ``n``: the mean flight ``γa`` (``mean``) or the last flight's length."""
    target_D: float = 0.0
    """Diffusion coefficient of the true target's random walk, in cells²/a.u. of time: each axis of its
    position gains variance ``2 D Δt`` over ``Δt`` (0: no random motion)."""
    target_drift_x: float = 0.0
    """Drift (a current) of the true target along x, in cells/a.u. of time."""
    target_drift_y: float = 0.0
    """Drift (a current) of the true target along y, in cells/a.u. of time."""
    filter_D: float = 0.0
    """The filter's model of the target's diffusion coefficient, in cells²/a.u. of time (0 with no
    drift: a static filter, the paper's); it may differ from ``target_D`` to study a mismatch."""
    filter_drift_x: float = 0.0
    """The filter's model of the target's drift along x, in cells/a.u. of time."""
    filter_drift_y: float = 0.0
    """The filter's model of the target's drift along y, in cells/a.u. of time."""
    filter_step: float = 0.0
    """Time step of a moving filter's predictions, in a.u. of time: the map is predicted in whole steps, a scan
    ending less than a step after the last prediction is integrated without one. 0 (the default): the longest
    interval one 3-point sub-step of the kernel predicts (:attr:`prediction_step`); ``tau0`` or less: a
    prediction before every scan."""
    sensor: SensorModel = "paper"
    """The true sensor's field of view. ``paper`` (the paper's reading, the reproduction's): a true detection
    with ``Pd(r) = exp(-r/a)`` at any range ``r`` (eq. 1), false alarms only in the sensing disc ``r <= R``
    (``R`` = :attr:`sensing_radius`). ``ranged``: both over the same disc, ``Pd(r) = exp(-r/a)`` for ``r <= R``
    and 0 beyond, so that a detection from beyond ``R`` cannot happen and every report has a likelihood the
    filter can state exactly (``pfa_model="exact"``)."""
    targets: int = 1
    """Number of targets ``K`` in the sea: the search ends at the ``K``-th declaration (each judged by the
    world, the declared cell then cleared in every drone's map), or at ``t_max``."""
    declarers: int = 1
    """Distinct drones that must declare a cell before the world judges it (:meth:`swarm.sea.Sea.declare`): with
    2, one drone's declaration makes the cell a suspect, which a second drone confirms by declaring it from its
    own map, so that no one drone (broken, or a liar holding the key) decides a mission alone. 1: the paper's."""

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, allowed: str) -> None:
            if not ok:
                value = getattr(self, name)
                raise ValueError(f"{name}={value!r} is out of range: {name} must be {allowed}")

        def real(name: str) -> float:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name}={value!r} is not a number")
            if not math.isfinite(value):
                raise ValueError(f"{name}={value!r} is out of range: {name} must be finite")
            # a = 3 and a = 3.0 are one mission: stored as floats, their fingerprints agree too
            object.__setattr__(self, name, float(value))
            return float(value)

        for name in ("b", "A", "targets", "declarers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name}={value!r} is not an integer")
        need(self.b >= 2, "b", "an integer >= 2")
        need(self.A >= 1, "A", "an integer >= 1")
        need(1 <= self.targets <= self.b * self.b, "targets", f"an integer in [1, b*b = {self.b * self.b}]")
        need(1 <= self.declarers <= MAX_DECLARERS, "declarers", f"an integer in [1, {MAX_DECLARERS}]")
        need(real("R0") > 0, "R0", "> 0")
        need(real("a") > 0, "a", "> 0")
        need(
            math.log(self.b * self.R0 / self.a) > 0.5,
            "a",
            f"< b*R0/e^0.5 = {self.b * self.R0 / math.exp(0.5):.4g} so that "
            "gamma = sqrt(ln(b/a) - 1/2) is defined (ln(b/a) > 1/2)",
        )
        need(real("V0") > 0, "V0", "> 0")
        need(real("v0") > 0, "v0", "> 0")
        need(0 < real("p_star") < 1, "p_star", "in (0, 1)")
        need(real("lam") >= 0, "lam", ">= 0")
        need(0.5 < real("zeta") < 1, "zeta", "in (0.5, 1)")
        need(0 < real("eps") < 0.5, "eps", "in (0, 0.5)")
        need(real("tau0") > 0, "tau0", "> 0")
        need(real("t_max") > 0, "t_max", "> 0")
        need(real("sensing_radius_factor") > 0, "sensing_radius_factor", "> 0")
        need(real("sigma_r") >= 0, "sigma_r", ">= 0")
        need(real("sigma_phi") >= 0, "sigma_phi", ">= 0")
        # below ~1.1e-16, 1 - clamp rounds to 1 and a log-likelihood of a clamped Pd or Pfa is infinite
        need(1e-15 <= real("clamp") < 0.5, "clamp", "in [1e-15, 0.5)")
        need(real("hit_cap") >= 0, "hit_cap", ">= 0 (0: no cap)")
        need(real("update_window") > 0, "update_window", "> 0")
        need(real("gain_window") > 0, "gain_window", "> 0")
        need(self.pfa_model in PFA_MODELS, "pfa_model", f"one of {', '.join(PFA_MODELS)}")
        need(self.phase_length in PHASE_LENGTHS, "phase_length", f"one of {', '.join(PHASE_LENGTHS)}")
        need(self.L0_rule in L0_RULES, "L0_rule", f"one of {', '.join(L0_RULES)}")
        need(self.sensor in SENSOR_MODELS, "sensor", f"one of {', '.join(SENSOR_MODELS)}")
        if self.pfa_model == "exact":
            exact = "the posterior of the ranged sensor without position noise (preset exact)"
            need(self.sensor == "ranged", "sensor", f"'ranged' with pfa_model='exact', {exact}")
            need(self.sigma_r == 0, "sigma_r", f"0 with pfa_model='exact', {exact}")
            need(self.sigma_phi == 0, "sigma_phi", f"0 with pfa_model='exact', {exact}")
            need(self.hit_cap == 0, "hit_cap", f"0 with pfa_model='exact' (no cap), {exact}")
            need(
                self.phase_length != "flux" or self.targets > 1,
                "phase_length",
                "'fixed', 'exponential' or 'mvt' with pfa_model='exact' and one target (the flux rule scores the "
                "paper's per-cell map, not one target's posterior)",
            )
        need(real("target_D") >= 0, "target_D", ">= 0")
        need(real("filter_D") >= 0, "filter_D", ">= 0")
        need(real("filter_step") >= 0, "filter_step", ">= 0")
        for name in ("target_drift_x", "target_drift_y", "filter_drift_x", "filter_drift_y"):
            real(name)

    @property
    def C(self) -> int:
        """Number of cells ``b²``."""
        return self.b * self.b

    @property
    def gamma(self) -> float:
        """Geometry factor ``γ = sqrt(ln(b/a) - 1/2)`` (section III.C), with ``b`` in a.u."""
        return math.sqrt(math.log(self.b * self.R0 / self.a) - 0.5)

    @property
    def tau_b(self) -> float:
        """Mean ballistic flight time ``τ_b = γ a / V0``."""
        return self.gamma * self.a / self.V0

    @property
    def L0(self) -> float:
        """Mean ballistic flight length ``τ_b V0 = γ a``."""
        return self.gamma * self.a

    def n_for(self, L0: float) -> float:
        """Scans per diffusion phase ``n = ln(p*) / ln(1 - exp(-L0/a))`` (section III.C)."""
        p_detect = math.exp(-L0 / self.a)
        if p_detect == 0.0:
            return math.inf
        return math.log(self.p_star) / math.log1p(-p_detect)

    @property
    def n(self) -> float:
        """Scans per diffusion phase at ``L0 = γa`` (15.4 at the paper's defaults)."""
        return self.n_for(self.L0)

    @property
    def phase_scans(self) -> int:
        """The scans of one fixed diffusion phase at ``L0 = γa``: ``round(n)``, at least one and at most the
        scans that fit in ``t_max`` (all of those when ``n`` is infinite). Under ``phase_length="mvt"`` a phase
        is :func:`swarm.mvt.phase_scans`'s."""
        most = max(1, math.ceil(self.t_max / self.tau0))
        return min(max(round(self.n), 1), most) if math.isfinite(self.n) else most

    @property
    def tau_d(self) -> float:
        """Mean diffusion phase duration ``τ_d = n τ0``."""
        return self.n * self.tau0

    @property
    def stop_logodds(self) -> float:
        """Log-odds ``logit(1 - ε)`` at which a cell's probability reaches ``1 - ε``: the declaration."""
        p = 1.0 - self.eps
        return math.log(p) - math.log1p(-p)

    @property
    def sensing_radius(self) -> float:
        """Radius of the sensing disc ``3a`` (false alarms are uniform over its cells)."""
        return self.sensing_radius_factor * self.a

    @cached_property
    def n_disc(self) -> int:
        """Number of grid cells whose centre lies in the sensing disc around a cell centre (counted once: the exact
        filter's ``q`` reads it at every decision)."""
        reach = math.floor(self.sensing_radius / self.R0)
        span = range(-reach, reach + 1)
        radius2 = (self.sensing_radius / self.R0) ** 2
        return sum(1 for i in span for j in span if i * i + j * j <= radius2 + 1e-9)

    @property
    def pfa_literal(self) -> float:
        """Per-cell false-alarm probability ``λ / N_disc`` implied by the sensor model."""
        return self.lam / self.n_disc

    @property
    def false_alarm_probability(self) -> float:
        """The true sensor's chance that a given cell of the sensing disc holds a false alarm in one scan:
        ``q = 1 - exp(-λ/N_disc)`` (a Poisson(λ) number of false alarms, each in a uniform cell of the disc, is
        an independent Poisson(λ/N_disc) number per cell; a cell is reported once however many fall in it)."""
        return -math.expm1(-self.lam / self.n_disc)

    @property
    def exact(self) -> bool:
        """The filter is the exact posterior of the ranged sensor (``pfa_model="exact"``)."""
        return self.pfa_model == "exact"

    @property
    def one_target_posterior(self) -> bool:
        """The map is one target's normalised posterior over the cells (the exact filter with ``targets=1``:
        :class:`swarm.posterior.TargetPosterior`), not the per-cell map of eqs. (2)-(3)."""
        return self.pfa_model == "exact" and self.targets == 1

    @property
    def prior_logodds(self) -> float:
        """Every cell's prior log-odds: 0 (``P_0 = 1/2``, the paper's) but for the exact filter, whose per-cell
        prior is ``K/C`` (``K`` = :attr:`targets`: each cell holds a target independently with that chance, the
        prior under which the per-cell map is the exact posterior)."""
        if self.pfa_model != "exact":
            return 0.0
        rho = self.targets / self.C
        return math.log(rho) - math.log1p(-rho) if rho < 1.0 else math.inf

    @property
    def pfa_inside(self) -> float:
        """The filter's ``Pfa`` for cells inside the sensing disc (before clamping)."""
        if self.pfa_model == "exact":
            return self.false_alarm_probability
        if self.pfa_model == "disc" or self.pfa_model == "disc_tail":
            return self.lam
        if self.pfa_model == "disc_scaled":
            return 3.0 * self.pfa_literal
        return self.pfa_literal

    @property
    def pfa_outside(self) -> float:
        """The filter's ``Pfa`` for cells outside the sensing disc (before clamping)."""
        if self.pfa_model == "disc" or self.pfa_model == "disc_scaled" or self.pfa_model == "exact":
            return 0.0
        return self.pfa_literal

    @property
    def target_moves(self) -> bool:
        """The true target moves: ``target_D > 0`` or a drift."""
        return self.target_D > 0 or self.target_drift_x != 0 or self.target_drift_y != 0

    @property
    def filter_moves(self) -> bool:
        """The filter predicts motion between its updates: ``filter_D > 0`` or a drift."""
        return self.filter_D > 0 or self.filter_drift_x != 0 or self.filter_drift_y != 0

    @property
    def prediction_step(self) -> float:
        """The moving filter's time step: ``filter_step``, or when it is 0 the longest ``Δt`` with
        ``2·filter_D·Δt + (v·Δt)² ≤ 1/2`` and ``|v|·Δt ≤ 1/2`` for the drift ``v`` of both axes: one 3-point
        sub-step of :func:`~swarm.threatmap.axis_motion` (its cost is one pass per axis), ``1/(4·filter_D)``
        without drift. Infinite for a static filter."""
        if self.filter_step > 0:
            return self.filter_step
        if not self.filter_moves:
            return math.inf
        step, d = math.inf, self.filter_D
        for v in (abs(self.filter_drift_x), abs(self.filter_drift_y)):
            if d == 0 and v == 0:  # this axis does not move
                continue
            # the positive root of v²Δt² + 2DΔt - 1/2, in the form that stays exact as v → 0
            step = min(step, 0.5 / (d + math.sqrt(d * d + 0.5 * v * v)), 0.5 / v if v else math.inf)
        return step

    def with_(self, **changes: Any) -> SearchParams:
        """A copy with some fields changed (validated again: a value of the wrong type raises ValueError)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, ParamValue]:
        """The fields as a plain dict (JSON-serialisable); ``SearchParams(**d)`` rebuilds them.

        The fields of :data:`SCENARIO_FIELDS` appear only when they differ from their default, so that
        the dict of a mission with one static target and a static filter, and its :meth:`fingerprint`, are
        what they were before those fields existed.
        """
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name not in SCENARIO_FIELDS or getattr(self, f.name) != f.default
        }

    def fingerprint(self) -> int:
        """A 32-bit digest of every field: two drones whose maps could disagree on the same scans differ.

        Receivers compare it to their own before they apply another drone's scans (the wire carries it),
        since a scan's evidence is computed from the parameters, not sent. It is the SHA-256 of
        :meth:`to_dict` as compact JSON with sorted keys: the fields of :data:`SCENARIO_FIELDS` enter the
        digest only when they differ from their default, so every mission of the paper's model keeps the
        fingerprint it had before they were added (recordings and the wire depend on it). ``declarers`` does
        not enter it: it is what a team does with its declarations, not what a scan's evidence is (a team's
        processes compare it in their team check), so that a monitor of a team need not know it.
        """
        fields_ = {name: value for name, value in self.to_dict().items() if name != "declarers"}
        text = json.dumps(fields_, sort_keys=True, separators=(",", ":"))
        return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


PRESETS: dict[str, dict[str, ParamValue]] = {
    "paper": {},
    "literal": {"pfa_model": "literal"},
    "calibrated": {"pfa_model": "literal", "hit_cap": 3.4},
    "exact": {"sensor": "ranged", "pfa_model": "exact", "sigma_r": 0.0, "sigma_phi": 0.0},
}
"""Named parameter sets: ``paper`` is the default filter, ``literal`` uses ``Pfa = λ/N_disc``, ``calibrated``
that ``Pfa`` with a detection's evidence capped at 3.4 nats, just below half the declaration threshold at the
defaults (``logit(0.999) = 6.91``): a declaration needs three detections of the cell or more; ``exact`` the
ranged sensor (no detection beyond the sensing disc) without position noise and its exact posterior (one target's
distribution over the cells, :mod:`swarm.posterior`)."""


FILTERS: dict[str, dict[str, ParamValue]] = {
    "paper": {"sensor": "paper", "pfa_model": "disc", "sigma_r": 0.1, "sigma_phi": 0.002, "hit_cap": 0.0},
    "exact": PRESETS["exact"],
}
"""The filters the studies compare, each with its sensor: the paper's (its defaults) and the exact preset."""


def with_filter(params: SearchParams, name: str, **changes: Any) -> SearchParams:
    """``params`` with filter ``name`` of :data:`FILTERS` (and its sensor), whatever filter ``params`` had, and
    ``changes``."""
    if name not in FILTERS:
        raise ValueError(f"filter={name!r} is unknown: filter must be one of {', '.join(FILTERS)}")
    return SearchParams(**{**params.to_dict(), **FILTERS[name], **changes})


def preset(name: str, **changes: Any) -> SearchParams:
    """Parameters of a named preset (see :data:`PRESETS`), with optional changes."""
    if name not in PRESETS:
        raise ValueError(f"preset={name!r} is unknown: preset must be one of {', '.join(PRESETS)}")
    return SearchParams(**{**PRESETS[name], **changes})
