"""Search policies: the paper's intermittent information-driven strategy and baselines.

A policy maps an :class:`~swarm.actions.Observation` (the drone's own map and state) to the
next macro-action. Every policy owns a ``numpy.random.Generator`` given by its caller.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable
from typing import Any, Final, Protocol, TypeAlias

import numpy as np

from swarm.actions import Action, Fly, Observation, Scan, SurfaceMove
from swarm.arrays import FloatArray, IntArray
from swarm.flux import flux_decision
from swarm.gain import best_gain_candidate, expected_gain
from swarm.kernels import compiled
from swarm.mvt import phase_scans
from swarm.params import SearchParams
from swarm.sensor import Cell
from swarm.threatmap import BeliefMap, ProbabilityMap


def _number(name: str, value: float) -> float:
    """``value`` as a finite float, or ValueError naming ``name`` (``--policy-arg`` values may be of any type)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not a number") from None
    if not math.isfinite(number):
        raise ValueError(f"{name}={value!r} is out of range: {name} must be finite")
    return number


class Policy(Protocol):
    """Chooses a drone's next macro-action from what the drone knows."""

    def act(self, obs: Observation) -> Action:
        """The next macro-action of the drone."""
        ...


JumpLengths = Callable[[np.random.Generator, int], FloatArray]
"""``lengths(rng, k)``: ``k`` jump lengths in a.u. drawn from ``rng``."""


def jump_candidates(
    rng: np.random.Generator, params: SearchParams, position: Cell, lengths: JumpLengths, count: int
) -> IntArray:
    """``count`` on-grid cells reached by jumps of random length and uniform direction.

    ``lengths(rng, k)`` draws ``k`` jump lengths in a.u.; jumps that leave the grid are drawn
    again (section III.C). Returns ``(count, 2)`` integer cells.

    The compiled kernel (``jump_cells``) takes the same draws and gives the same cells as the NumPy code here,
    which is the specification: both use the C library's cos and sin (NumPy's complex exp does).
    """
    cells = np.empty((count, 2), dtype=np.int64)
    x, y = position
    if compiled is not None:
        rows = np.arange(count)
        left = count
        while left:
            drawn = np.asarray(lengths(rng, left), dtype=np.float64)  # the kernel reads float64, as draws are
            angles = rng.uniform(0.0, 2.0 * math.pi, size=left)
            left = compiled.jump_cells(drawn, angles, cells, rows[:left], x, y, params.R0, params.b)
        return cells
    todo = np.arange(count)
    while todo.size:
        step = lengths(rng, todo.size) / params.R0 * np.exp(1j * rng.uniform(0.0, 2.0 * math.pi, size=todo.size))
        ex, ey = np.rint(x + step.real), np.rint(y + step.imag)
        cells[todo, 0], cells[todo, 1] = ex, ey
        todo = todo[(ex < 0) | (ex >= params.b) | (ey < 0) | (ey >= params.b)]
    return cells


def exponential_lengths(params: SearchParams) -> JumpLengths:
    """Jump lengths ``L = t V0`` with ``t ~ Exp(τ_b)`` (eq. 6)."""
    scale = params.tau_b * params.V0

    def lengths(rng: np.random.Generator, k: int) -> FloatArray:
        return rng.exponential(scale, size=k)

    return lengths


def _distance(name: str, value: float | None) -> float | None:
    """``value`` as a distance in a.u. (None stays None), or ValueError naming ``name``."""
    if value is None:
        return None
    distance = _number(name, value)
    if distance < 0:
        raise ValueError(f"{name}={value!r} is out of range: it must be >= 0")
    return distance


class _Intermittent(abc.ABC):
    """Alternates diffusion phases of ``n`` scans with relocations (section III.C).

    After a phase: if ``max P >= ζ`` move on the surface to the arg-max cell (or stay there and
    scan again), otherwise relocate to the cell :meth:`_relocate` chooses.

    With ``phase_length="flux"`` a phase is made of single scans: after each one without a suspect
    the drone scans again while the next scan's information-gain flux is at least that of relocating
    (:func:`swarm.flux.flux_decision`), the relocation being to the cell :meth:`_relocate` would choose
    among the options :meth:`_options` draws once per cell (the same draws, made when first needed).

    ``suspect_radius`` (a.u.) limits the suspects a drone investigates to those within that
    distance, and ``flight_beyond`` (a.u.) makes a drone fly (blind, at ``V0``) to a suspect
    farther than that rather than move there on the surface (at ``v0``). A lone drone's suspects
    come from its own scans and lie in its sensing disc, so the paper needs neither (``None``); in
    a swarm whose maps are fused a suspect may be a far drone's, and crossing the sea at surface
    speed towards it costs more than the fused evidence saves.
    """

    def __init__(
        self,
        params: SearchParams,
        rng: np.random.Generator,
        suspect_radius: float | None = None,
        flight_beyond: float | None = None,
    ) -> None:
        self.params = params
        self.rng = rng
        self._max_scans = max(1, math.ceil(params.t_max / params.tau0))
        self.suspect_radius = _distance("suspect_radius", suspect_radius)
        self.flight_beyond = _distance("flight_beyond", flight_beyond)
        self._flux = params.phase_length == "flux"
        self._fixed_n = params.n
        """:attr:`SearchParams.n`, read once (a property computed anew on every read)."""
        self._mvt_scans = phase_scans(params) if params.phase_length == "mvt" else 0
        """The marginal-value phase (:func:`swarm.mvt.mvt_scans`) under ``phase_length="mvt"``."""
        self._held: tuple[Cell, IntArray] | None = None
        """The flux rule's relocation options from a cell: ``(cell, options)``, drawn once per stay there."""

    def act(self, obs: Observation) -> Action:
        if not isinstance(obs.last_action, Scan):
            self._held = None
            return Scan(self._phase_scans(obs))
        suspect = self._suspect(obs)
        if suspect is not None:
            if suspect == obs.position:
                return Scan(self._phase_scans(obs))
            distance = self.params.R0 * math.dist(suspect, obs.position)
            far = self.flight_beyond is not None and distance > self.flight_beyond
            return Fly(suspect) if far else SurfaceMove(suspect)
        if self._flux:
            return self._flux_step(obs)
        return self._relocate(obs)

    def _flux_step(self, obs: Observation) -> Action:
        """Scan once more, or relocate: the flux rule (:mod:`swarm.flux`) after a scan without a suspect."""
        if self._held is None or self._held[0] != obs.position:
            self._held = (obs.position, self._options(obs))
        options = self._held[1]
        belief = self._scoring_map(obs)
        best = options[best_gain_candidate(belief, options)]
        destination = (int(best[0]), int(best[1]))
        stay_gain = float(expected_gain(belief, [obs.position])[0])
        decision = flux_decision(belief, obs.position, destination, obs.time, self.params, stay_gain=stay_gain)
        if decision.stay:
            return Scan(1)
        self._held = None
        return self._leave(obs, destination)

    @abc.abstractmethod
    def _options(self, obs: Observation) -> IntArray:
        """The cells :meth:`_relocate` chooses among from ``obs.position`` (``(k, 2)``), drawn as it draws them."""

    def _scoring_map(self, obs: Observation) -> ProbabilityMap:
        """The map the relocation options are scored on (eq. 4)."""
        return obs.threat_map

    def _leave(self, obs: Observation, cell: Cell) -> Action:
        """The relocation to ``cell``, the best of :meth:`_options` by eq. (4)."""
        return Fly(cell)

    def _suspect(self, obs: Observation) -> Cell | None:
        """The cell to investigate: the most likely one if it reaches ζ (within the radius)."""
        tm = obs.threat_map
        zeta = self.params.zeta
        if self.suspect_radius is None:
            return tm.argmax() if tm.probability_reaches(zeta) else None
        cell, p = _most_likely_within(obs, self.suspect_radius)
        return cell if p >= zeta else None

    @abc.abstractmethod
    def _relocate(self, obs: Observation) -> Action:
        """Where to go when the map holds no suspect cell."""

    def _phase_scans(self, obs: Observation) -> int:
        p = self.params
        if self._flux:
            return 1  # a phase of the flux rule is decided scan by scan (_flux_step)
        if p.phase_length == "mvt":
            return self._mvt_scans
        n = self._fixed_n
        if p.L0_rule == "last_flight" and obs.last_flight_length is not None:
            n = p.n_for(obs.last_flight_length)
        if p.phase_length == "exponential":
            scans = int(self.rng.geometric(1.0 / n)) if n > 1 else 1
        else:
            scans = round(n) if math.isfinite(n) else self._max_scans
        return int(min(max(scans, 1), self._max_scans))


def _most_likely_within(obs: Observation, radius: float) -> tuple[Cell, float]:
    """The most probable cell within ``radius`` (a.u.) of the drone, and its probability."""
    p = obs.threat_map.p
    R0 = obs.threat_map.params.R0
    reach = int(radius / R0)
    x, y = obs.position
    b = p.shape[0]
    x0, y0 = max(x - reach, 0), max(y - reach, 0)
    window = p[x0 : x + reach + 1, y0 : min(y + reach + 1, b)]
    dx = np.arange(x0, x0 + window.shape[0])[:, None] - x
    dy = np.arange(y0, y0 + window.shape[1])[None, :] - y
    near = np.where(R0 * np.hypot(dx, dy) <= radius, window, -1.0)
    i = int(np.argmax(near))
    cx, cy = divmod(i, near.shape[1])
    return (x0 + cx, y0 + cy), float(near.flat[i])


class IntermittentInfotaxis(_Intermittent):
    """The paper's strategy: fly to the best of ``A`` random jumps by expected gain (eq. 4).

    With other drones' intents in the observation, the candidates are scored on the map as it
    will be once those drones have scanned where they announced (no detection expected), so
    that two drones do not pick the same region.

    ``global_candidates`` adds that many candidates drawn uniformly over the whole grid to the ``A``
    jumps (the paper: 0). A drone of a team whose maps are fused knows where the others have
    searched; its neighbourhood is soon cleared, and a flight at ``V0`` across the sea costs a
    fraction of a diffusion phase, so the unexplored region may be far away.

    ``nearby_suspects`` (the paper: None): a cell within the sensing radius whose probability is at least
    this is investigated as a suspect is (when no cell reaches ``ζ``). A pass at 4–8 cells from the target
    (``Pd`` 0.07–0.26 a scan) often detects it and yet, its misses outweighing the detections, leaves it
    below the prior; in a fused team those misses are the team's, and nobody comes back for a long time
    (``docs/fusion_tail``). With 0.5, the prior, a net detection nearby makes the drone go and look close
    up, where one scan settles it.
    """

    def __init__(
        self,
        params: SearchParams,
        rng: np.random.Generator,
        suspect_radius: float | None = None,
        flight_beyond: float | None = None,
        global_candidates: int = 0,
        nearby_suspects: float | None = None,
    ) -> None:
        super().__init__(params, rng, suspect_radius, flight_beyond)
        if isinstance(global_candidates, bool) or not isinstance(global_candidates, int) or global_candidates < 0:
            raise ValueError(f"global_candidates={global_candidates!r} is out of range: it must be an integer >= 0")
        self.global_candidates = global_candidates
        if nearby_suspects is not None and not 0.0 < _number("nearby_suspects", nearby_suspects) < 1.0:
            raise ValueError(f"nearby_suspects={nearby_suspects!r} is out of range: it must be in (0, 1) or None")
        self.nearby_suspects = nearby_suspects

    def _suspect(self, obs: Observation) -> Cell | None:
        suspect = super()._suspect(obs)
        if suspect is not None or self.nearby_suspects is None:
            return suspect
        cell, p = _most_likely_within(obs, self.params.sensing_radius)
        return cell if p >= self.nearby_suspects else None

    def _relocate(self, obs: Observation) -> Action:
        cands = self._options(obs)
        best = cands[best_gain_candidate(self._scoring_map(obs), cands)]
        return Fly((int(best[0]), int(best[1])))

    def _options(self, obs: Observation) -> IntArray:
        p = self.params
        cands = jump_candidates(self.rng, p, obs.position, exponential_lengths(p), p.A)
        if self.global_candidates:
            cands = np.concatenate([cands, self.rng.integers(0, p.b, size=(self.global_candidates, 2))])
        return cands

    def _scoring_map(self, obs: Observation) -> ProbabilityMap:
        return scoring_map(self.params, obs.threat_map, obs.intents)


def scoring_map(
    params: SearchParams, threat_map: ProbabilityMap, intents: tuple[tuple[Cell, int], ...] = ()
) -> ProbabilityMap:
    """The map candidates are scored on (eq. 4): ``threat_map`` as it will be once the other drones have
    made the scans they announced (``intents``: ``(cell, scans)``), none detecting; ``threat_map`` itself
    without intents."""
    if not intents:
        return threat_map
    belief = BeliefMap(params, threat_map.p)
    for cell, scans in intents:
        belief.apply_expected_scans(cell, scans)
    return belief


class RandomIntermittent(_Intermittent):
    """Bénichou's intermittent search: the same phases, a random jump of length ``Exp(τ_b) V0``."""

    def _relocate(self, obs: Observation) -> Action:
        cell = self._options(obs)[0]
        return Fly((int(cell[0]), int(cell[1])))

    def _options(self, obs: Observation) -> IntArray:
        return jump_candidates(self.rng, self.params, obs.position, exponential_lengths(self.params), 1)


class LevyWalk(_Intermittent):
    """Lévy walk: the same phases, jumps with Pareto lengths ``p(L) ∝ L^-mu`` for ``L >= l_min``.

    ``l_min`` defaults to the mean ballistic length ``γa``; ``mu = 2`` is the classical optimum
    for sparse targets.
    """

    def __init__(
        self,
        params: SearchParams,
        rng: np.random.Generator,
        mu: float = 2.0,
        l_min: float | None = None,
        suspect_radius: float | None = None,
        flight_beyond: float | None = None,
    ) -> None:
        super().__init__(params, rng, suspect_radius, flight_beyond)
        self.mu = _number("mu", mu)
        if not self.mu > 1.0:
            raise ValueError(f"mu={mu!r} is out of range: mu must be > 1")
        self.l_min = params.L0 if l_min is None else _number("l_min", l_min)
        if not self.l_min > 0:
            raise ValueError(f"l_min={l_min!r} is out of range: l_min must be > 0")

    def _relocate(self, obs: Observation) -> Action:
        cell = self._options(obs)[0]
        return Fly((int(cell[0]), int(cell[1])))

    def _options(self, obs: Observation) -> IntArray:
        exponent = -1.0 / (self.mu - 1.0)

        def lengths(rng: np.random.Generator, k: int) -> FloatArray:
            return self.l_min * (1.0 - rng.random(k)) ** exponent

        return jump_candidates(self.rng, self.params, obs.position, lengths, 1)


class ParallelSweep(_Intermittent):
    """Lawnmower: diffusion phases at waypoints on lanes ``spacing`` apart, visited boustrophedon.

    The lattice starts ``spacing/2`` from the edges; each later pass is shifted by half a
    spacing so that it scans the gaps of the one before. The sweep starts at the waypoint
    nearest to the drone. ``spacing`` defaults to ``2γa``, twice the mean ballistic length.
    """

    def __init__(
        self,
        params: SearchParams,
        rng: np.random.Generator,
        spacing: float | None = None,
        suspect_radius: float | None = None,
        flight_beyond: float | None = None,
    ) -> None:
        super().__init__(params, rng, suspect_radius, flight_beyond)
        self.spacing = 2.0 * params.L0 if spacing is None else _number("spacing", spacing)
        if not self.spacing > 0:
            raise ValueError(f"spacing={spacing!r} is out of range: spacing must be > 0")
        self._passes = [self._lattice(0.5), self._lattice(1.0)]
        self._pass = 0
        self._next: int | None = None

    def _lattice(self, shift: float) -> IntArray:
        p = self.params
        step = self.spacing / p.R0
        lanes = np.arange(shift * step, p.b, step)
        if lanes.size == 0:
            lanes = np.array([(p.b - 1) / 2])
        points = [(x, y) for i, x in enumerate(lanes) for y in (lanes if i % 2 == 0 else lanes[::-1])]
        return np.rint(np.clip(np.array(points, dtype=np.float64), 0, p.b - 1)).astype(np.int64)

    def _waypoint(self, position: Cell) -> int:
        """Index of the next waypoint of the current pass (the nearest to ``position`` at the start)."""
        if self._next is not None:
            return self._next
        gaps = np.abs(self._passes[self._pass] - np.asarray(position)).sum(axis=1)
        return int(np.argmin(gaps))

    def _options(self, obs: Observation) -> IntArray:
        route = self._passes[self._pass]
        i = self._waypoint(obs.position)
        return route[i : i + 1]

    def _leave(self, obs: Observation, cell: Cell) -> Action:
        return self._relocate(obs)  # the waypoint of _options, now visited

    def _relocate(self, obs: Observation) -> Action:
        route = self._passes[self._pass]
        self._next = self._waypoint(obs.position)
        cell = route[self._next]
        self._next += 1
        if self._next == len(route):
            self._pass = 1 - self._pass
            self._next = 0
        return Fly((int(cell[0]), int(cell[1])))


class Infotaxis:
    """Pure infotaxis: after every scan stay or step to a 4- or 8-neighbour at ``v0``,
    whichever maximises the expected gain of the next scan (eq. 4); ties keep the drone still.
    """

    def __init__(self, params: SearchParams, rng: np.random.Generator, neighbours: int = 8) -> None:
        if neighbours not in (4, 8):
            raise ValueError(f"neighbours={neighbours!r} is out of range: neighbours must be 4 or 8")
        self.params = params
        self.rng = rng
        steps = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)]
        if neighbours == 8:
            steps += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
        self._steps = np.array(steps, dtype=np.int64)

    def act(self, obs: Observation) -> Action:
        if not isinstance(obs.last_action, Scan):
            return Scan(1)
        cands = self._steps + np.asarray(obs.position)
        cands = cands[np.all((cands >= 0) & (cands < self.params.b), axis=1)]
        best = cands[best_gain_candidate(obs.threat_map, cands)]
        cell = (int(best[0]), int(best[1]))
        return Scan(1) if cell == obs.position else SurfaceMove(cell)


POLICIES: dict[str, Callable[..., Policy]] = {
    "intermittent": IntermittentInfotaxis,
    "infotaxis": Infotaxis,
    "random": RandomIntermittent,
    "levy": LevyWalk,
    "sweep": ParallelSweep,
}
"""Policies by name, each a class called as ``(params, rng, **kwargs)``: the paper's strategy
(``intermittent``) and the baselines."""


PolicyKwargs: TypeAlias = dict[str, Any]
"""Keyword arguments of a policy class of :data:`POLICIES`: values of any type (``--policy-arg`` reads them
as JSON), which the class checks itself."""


TEAM_GLOBAL_CANDIDATES: Final = 8
"""Candidates drawn over the whole grid besides the ``A`` jumps, for a drone of a team (see
:class:`IntermittentInfotaxis`)."""


def team_policy_kwargs(params: SearchParams, policy: str = "intermittent") -> PolicyKwargs:
    """The keyword arguments of policy ``policy`` for a drone of a team whose maps are fused.

    A suspect beyond the sensing radius is reached by a flight, not a surface move (``flight_beyond``;
    at N = 8, random targets, 150 runs: fusion 86.6 [74.6, 98.6] against 92.6 [80.4, 104.7] for
    investigating only suspects within the sensing radius). The paper's strategy also scores
    :data:`TEAM_GLOBAL_CANDIDATES` candidates drawn over the whole grid (300 runs: fusion 84.9 [76.2,
    93.5] against 95.1 [86.0, 104.3] without them). Pure infotaxis takes neither.
    """
    if policy == "infotaxis":
        return {}
    kwargs: PolicyKwargs = {"flight_beyond": params.sensing_radius}
    if policy == "intermittent":
        kwargs["global_candidates"] = TEAM_GLOBAL_CANDIDATES
    return kwargs


def make_policy(name: str, params: SearchParams, rng: np.random.Generator, **kwargs: Any) -> Policy:
    """Build the policy called ``name`` (see :data:`POLICIES`)."""
    if name not in POLICIES:
        raise ValueError(f"policy={name!r} is unknown: policy must be one of {', '.join(POLICIES)}")
    try:
        return POLICIES[name](params, rng, **kwargs)
    except TypeError as exc:
        raise ValueError(f"policy {name!r} does not accept {kwargs}: {exc}") from None
