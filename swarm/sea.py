"""The sea a drone's sensor sees: the targets, where they are at each time, and the judge of declarations.

A :class:`Sea` is the world's side of a mission, for the simulator (:class:`swarm.world.Mission`) and a world
process (``swarm-search world``) alike: it draws the scenario from the mission's seed tree (the target cells
and the drones' start cells; :func:`mission_seeds`), walks moving targets (:class:`TargetWalk`), answers a
drone's scans with its own sensor noise streams (:meth:`Sea.scan`: it is a :class:`swarm.drone.Sensor`), and
judges each declaration (:meth:`Sea.judge`) at its time against the targets not found yet.

A scan reports every target not found yet, a moving one where its walk is at the scan's end; the numbers
drawn do not depend on when targets are found (every target is drawn, a found one is not reported).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm.arrays import FloatArray, IntArray
from swarm.drone import on_grid
from swarm.params import SearchParams
from swarm.sensor import Cell, Draws, ScanReport, Sensor, SensorStreams


def mission_seeds(
    seed: int, n_drones: int
) -> tuple[np.random.SeedSequence, list[tuple[np.random.SeedSequence, np.random.SeedSequence]]]:
    """The seed tree of a mission: the scenario's seed (target, starts) and each drone's (sensor, policy) seeds.

    Every driver of a mission (:class:`Mission`, the environment, a drone process) takes its seeds from here,
    so that the same ``seed`` gives the same mission wherever it runs.
    """
    scenario, *streams = np.random.SeedSequence(int(seed)).spawn(1 + n_drones)
    return scenario, [(sensor, policy) for sensor, policy in (stream.spawn(2) for stream in streams)]


def walk_seed(seed: int, target: int = 0) -> np.random.SeedSequence:
    """The seed of target ``target``'s walk: child ``target`` of the scenario's seed (:func:`mission_seeds`).

    The scenario draws its cells from its own generator, which children leave as it is, and a child is
    the same whatever the number of drones or of targets: a static mission draws exactly what it did
    before, and target 0 walks as the single target of a mission with the same seed would.
    """
    scenario = np.random.SeedSequence(int(seed)).spawn(1)[0]
    child: np.random.SeedSequence = scenario.spawn(target + 1)[target]
    return child


TrackPoint = tuple[float, float, float]
"""``(time, x, y)``: where a moving target was, in continuous cell coordinates (cell ``(i, j)`` is
the square of side 1 centred on ``(i, j)``)."""


class TargetWalk:
    """The true target's motion: a Brownian motion with drift, reflected at the grid's edges.

    Each axis is a Brownian motion of drift ``u`` (``target_drift_*``) and diffusion ``D`` (``target_D``: variance
    ``2·D·Δt`` over ``Δt``) reflected at the outer edges of the edge cells, so that it stays in
    ``[-1/2, b - 1/2]``: where a path would cross a wall it is pushed back, no further than the wall (Skorokhod's
    reflection; the current still carries it after the bounce). Its density ``p(x, t)`` solves
    ``∂p/∂t = D ∂²p/∂x² - u ∂p/∂x`` with no flux ``J = u p - D ∂p/∂x`` through either wall, so the chance of cell
    ``i`` (``p`` over ``[i - 1/2, i + 1/2]``) changes only by the fluxes through its faces; the stationary law is
    ``p ∝ exp(u x / D)``, a share ``exp(u / D)`` more in each cell downstream. The filter's lattice version of it
    is :func:`swarm.threatmap.axis_motion`.

    The walk is sampled at the times asked for (the scans), lazily, from its own generator, and its law does not
    depend on those times. Without drift, an axis moves by ``sqrt(2·D·Δt)·N(0, 1)`` and is folded back by mirrors
    at the walls (:func:`_reflect`, as often as needed): the exact law of the reflected motion, whatever ``Δt``,
    one normal per axis and step. With a drift the fold would not be (a folded path drifts against the current),
    so the step is cut into sub-steps of at most :attr:`_WALL_SHARE` of the grid each (``sqrt(2·D·h) + |u|·h``),
    each the exact free step ``u·h + sqrt(2·D·h)·N(0, 1)`` and, where the path may have reached a wall (a chance
    above 1e-17), that wall's reflection: the path pushed back by how far beyond the wall its minimum (maximum)
    over the sub-step went, drawn exactly from the Brownian bridge between its ends (one more normal, made
    uniform). This is exact but for a path reaching both walls within one sub-step (a move of most of the grid:
    beyond 8 of its standard deviations). The numbers drawn depend only on the times, not on how the scans are
    batched; a step of a drifting axis that moves less than an eighth of the grid and reaches no wall is the one
    free step it was before the walls were drawn so.
    """

    _BLOCK = 256
    """Normals drawn at a time (numpy draws ``size=k`` as ``k`` successive single draws)."""
    _WALL_SHARE = 1.0 / 8.0
    """The most a drifting sub-step moves (``sqrt(2·D·h) + |u|·h``), as a share of the grid's side."""
    _WALL_CHANCE = 1e-17
    """Below this chance that a sub-step's path reached a wall, its reflection there is not drawn."""

    def __init__(self, params: SearchParams, start: Cell, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        self.track: list[TrackPoint] = [(0.0, float(start[0]), float(start[1]))]
        """Every sampled ``(time, x, y)``, in time order, from the start."""
        self.cell: Cell = start
        """The cell of the latest sample."""
        self._normals: list[float] = []

    @property
    def time(self) -> float:
        """The time of the latest sample."""
        return self.track[-1][0]

    def advance(self, times: FloatArray) -> IntArray:
        """Move on to each of ``times`` (ascending, not before :attr:`time`); the cells there, ``(k, 2)``.

        A few steps per call (a scan, a phase's scans): plain Python beats numpy calls on values this few.
        """
        p = self.params
        now, x, y = self.track[-1]
        cells = np.empty((len(times), 2), dtype=np.int64)
        for k, time in enumerate(times.tolist()):
            dt = time - now
            x = self._step(x, p.target_drift_x, dt)
            y = self._step(y, p.target_drift_y, dt)
            now = time
            self.track.append((time, x, y))
            cells[k] = _cell_of(x, p.b), _cell_of(y, p.b)
        self.cell = (int(cells[-1, 0]), int(cells[-1, 1]))
        return cells

    def _normal(self) -> float:
        if not self._normals:
            self._normals = self.rng.standard_normal(self._BLOCK).tolist()[::-1]
        return self._normals.pop()

    def _step(self, x: float, drift: float, dt: float) -> float:
        """One axis's position ``dt`` after it was at ``x`` (see the class)."""
        b, D = self.params.b, self.params.target_D
        if drift == 0:
            return _reflect(x + drift * dt + math.sqrt(2.0 * D * dt) * self._normal(), b)
        low, high = -0.5, b - 0.5
        substeps = max(1, math.ceil((math.sqrt(2.0 * D * dt) + abs(drift) * dt) / (self._WALL_SHARE * b)))
        h = dt / substeps
        variance = 2.0 * D * h
        scale = math.sqrt(variance)
        # a bridge from x to z goes below a wall at w <= min(x, z) with chance exp(-2 (x - w)(z - w) / variance)
        reach = -0.5 * math.log(self._WALL_CHANCE) * variance
        for _ in range(substeps):
            z = x + drift * h + scale * self._normal()
            push = 0.0
            if (x - low) * max(z - low, 0.0) <= reach:
                push = max(low - self._extreme(x, z, variance, -1.0), 0.0)
            elif (high - x) * max(high - z, 0.0) <= reach:
                push = min(high - self._extreme(x, z, variance, 1.0), 0.0)
            x = min(max(z + push, low), high)
        return x

    def _extreme(self, x: float, z: float, variance: float, side: float) -> float:
        """The minimum (``side = -1``) or maximum (``side = 1``) of a Brownian bridge from ``x`` to ``z`` of
        ``variance``, drawn by inversion: ``P(min < m) = exp(-2 (x - m)(z - m) / variance)``."""
        if variance == 0.0:
            return max(x, z) if side > 0 else min(x, z)
        # a uniform in (0, 1) from a normal; its log without underflow for the largest normals
        log_u = math.log(0.5 * math.erfc(self._normal() / math.sqrt(2.0)) or 5e-324)
        return 0.5 * (x + z + side * math.sqrt((z - x) ** 2 - 2.0 * variance * log_u))

    def cell_at(self, time: float) -> Cell:
        """The target's cell at ``time``: advanced to it if it is later than :attr:`time`, else that of the
        latest sample not after it (what the sensor last saw)."""
        if time > self.time:
            self.advance(np.array([time]))
            return self.cell
        _, x, y = self.track[bisect.bisect_right(self.track, time, key=lambda point: point[0]) - 1]
        return _cell_of(x, self.params.b), _cell_of(y, self.params.b)


def _reflect(x: float, b: int) -> float:
    """``x`` folded into ``[-0.5, b - 0.5]`` by mirrors at both ends (as many times as needed)."""
    if -0.5 <= x <= b - 0.5:
        return x
    folded = (x + 0.5) % (2.0 * b)
    return (2.0 * b - folded if folded > b else folded) - 0.5


def _cell_of(x: float, b: int) -> int:
    """The cell whose square holds coordinate ``x`` (the edges' outer boundaries belong to the edge cells)."""
    return min(max(math.floor(x + 0.5), 0), b - 1)


def verdict(declared: Cell, target: Cell) -> tuple[bool, bool]:
    """``(correct, within_one)``: the declared cell is the target's, or one of its 8 neighbours at most."""
    miss = max(abs(declared[0] - target[0]), abs(declared[1] - target[1]))
    return miss == 0, miss <= 1


@dataclass(frozen=True)
class Declaration:
    """One declaration of a mission, as the world judged it."""

    time: float
    drone: int
    cell: Cell
    target: int | None
    """The index of the target found in :attr:`cell` (one not found before), or None: a false declaration."""
    within_one: bool
    """:attr:`cell` is a target's cell not found before, or one of its 8 neighbours."""
    distance: float = math.nan
    """The declaring drone's distance (a.u., ``R0`` times the Euclidean distance in cells), from where it was at
    the declaration to the target found (its cell then, :attr:`cell`) or, for a false declaration, to the
    nearest target not found yet; NaN when the judge was not told where the drone was (:meth:`Sea.judge`)."""


def declaring_distance(params: SearchParams, position: Cell, found: int | None, targets: dict[int, Cell]) -> float:
    """:attr:`Declaration.distance`: ``R0`` times the distance from ``position`` to target ``found`` of the
    targets not found yet (``{index: cell}``), or to the nearest of them when ``found`` is None (NaN: none)."""
    if found is not None:
        return params.R0 * math.dist(position, targets[found])
    return params.R0 * min((math.dist(position, cell) for cell in targets.values()), default=math.nan)


def judge(declared: Cell, targets: dict[int, Cell]) -> tuple[int | None, bool]:
    """``(target found, within_one)`` of a declaration of ``declared`` among the targets not yet found
    (``{index: cell}``): the first of them in that cell, or None; and whether one is within one cell."""
    found, near = None, False
    for k, cell in targets.items():
        correct, within_one = verdict(declared, cell)
        if correct and found is None:
            found = k
        near = near or within_one
    return found, near


def _random_cell(rng: np.random.Generator, params: SearchParams) -> Cell:
    x, y = rng.integers(0, params.b, size=2)
    return int(x), int(y)


def random_targets(rng: np.random.Generator, params: SearchParams) -> list[Cell]:
    """``targets`` distinct cells drawn uniformly (the first as the single target's: the same draws)."""
    cells = [_random_cell(rng, params)]
    while len(cells) < params.targets:
        cell = _random_cell(rng, params)
        if cell not in cells:
            cells.append(cell)
    return cells


def _target_cells(params: SearchParams, target: Cell | Sequence[Cell]) -> list[Cell]:
    """The fixed target cells a user gave: one cell, or ``targets`` distinct cells; ValueError otherwise."""
    try:
        single = np.ndim(target) == 1
    except (TypeError, ValueError):
        raise ValueError(f"target={target!r} is not a cell nor a list of cells") from None
    cells = [on_grid(params, "target", target)] if single else [on_grid(params, "target", c) for c in target]  # type: ignore[arg-type]
    if len(cells) != params.targets or len(set(cells)) != len(cells):
        raise ValueError(f"target={target!r} gives {len(cells)} cells: give targets={params.targets} distinct cells")
    return cells


class SeaReading:
    """The detections of one batch of scans (:class:`swarm.drone.Reading`), the targets found meanwhile not
    reported from the scan at which they were found."""

    def __init__(self, draws: Draws, count: int, found: Sequence[tuple[float, int] | None]) -> None:
        self._draws = draws
        self._count = count
        self._found = found
        """The sea's record of the targets found, as it changes."""
        # None while no target is found: the paper's one-target scans take the shortest path
        self._hidden: list[int] | None = (
            None if all(f is None for f in found) else [count if f is None else 0 for f in found]
        )

    def report(self) -> ScanReport:
        return self._draws.report(self._hidden)

    def after_declaration(self, scans: int) -> ScanReport:
        shown = self._hidden or [self._count] * len(self._found)
        self._hidden = [hide if f is None else min(hide, scans) for hide, f in zip(shown, self._found, strict=True)]
        return self._draws.report(self._hidden)


class Sea:
    """The targets and the drones' sensors of a mission of ``n_drones`` (see the module).

    ``target`` is one cell, or ``targets`` distinct cells; None draws them uniformly. ``starts=None`` draws each
    drone's start cell uniformly. ValueError for cells off the grid or a wrong number of them.
    """

    def __init__(
        self,
        params: SearchParams,
        seed: int,
        n_drones: int,
        target: Cell | Sequence[Cell] | None = None,
        starts: Sequence[Cell] | None = None,
    ) -> None:
        self.params = params
        self.seed = int(seed)
        self.sensor = Sensor(params)
        scenario, streams = mission_seeds(self.seed, n_drones)
        scenario_rng = np.random.default_rng(scenario)
        self._cells = _target_cells(params, target) if target is not None else random_targets(scenario_rng, params)
        self.walks = (
            [
                TargetWalk(params, cell, np.random.default_rng(walk_seed(self.seed, k)))
                for k, cell in enumerate(self._cells)
            ]
            if params.target_moves
            else None
        )
        """Each target's walk when the targets move (``target_D > 0`` or a drift), else None."""
        if starts is None:
            starts = [_random_cell(scenario_rng, params) for _ in range(n_drones)]
        self.starts: list[Cell] = [on_grid(params, f"starts[{i}]", cell) for i, cell in enumerate(starts)]
        """Each drone's start cell."""
        self.streams = [SensorStreams.from_seed(sensor_seed) for sensor_seed, _ in streams]
        """Each drone's sensor noise streams."""
        self.policy_seeds = [policy_seed for _, policy_seed in streams]
        """Each drone's policy seed (so that any driver builds the same policy)."""
        self.declarations: list[Declaration] = []
        """Every declaration judged, in the order judged."""
        self.found: list[tuple[float, int] | None] = [None] * len(self._cells)
        """``(time, drone)`` at which each target was found, or None."""
        self.declared_cells: set[Cell] = set()
        """The cells declared (each judged once)."""
        self.repeated = 0
        """Declarations of a cell declared before: not judged again (their drone had not heard of it yet)."""
        self.suspects: dict[Cell, list[int]] = {}
        """Cells declared by fewer than ``params.declarers`` distinct drones, each with its declarers in order
        (:meth:`declare`); a cell leaves once judged."""

    @property
    def targets(self) -> list[Cell]:
        """Every target's cell, found or not (a moving one's at its latest sample)."""
        return list(self._cells) if self.walks is None else [walk.cell for walk in self.walks]

    def targets_at(self, time: float) -> list[Cell]:
        """Every target's cell at ``time`` (:meth:`TargetWalk.cell_at` for a moving target)."""
        return list(self._cells) if self.walks is None else [walk.cell_at(time) for walk in self.walks]

    @property
    def decided(self) -> bool:
        """As many declarations judged as there are targets: the mission is over."""
        return len(self.declarations) == len(self._cells)

    @property
    def correct(self) -> bool:
        """Every declaration judged found a target (one target: the declared cell is its cell then)."""
        return all(d.target is not None for d in self.declarations)

    @property
    def within_one(self) -> bool:
        """Every declaration judged is a target's cell or one of its 8 neighbours."""
        return all(d.within_one for d in self.declarations)

    def scan(self, drone: int, position: Cell, start: float, count: int) -> SeaReading:
        """``count`` scans of ``drone``'s sensor at ``position`` from ``start`` (:class:`swarm.drone.Sensor`).

        Moving targets are walked to each scan's end; a scan earlier than a walk's latest sample (a world
        process serves its drones' scans as they come, not in time order) sees the latest sample before it.
        """
        targets: list[Cell] | list[IntArray] = self._cells
        if self.walks is not None:
            times = start + self.params.tau0 * np.arange(1, count + 1, dtype=np.float64)
            targets = [walk_cells(walk, times) for walk in self.walks]
        draws = self.sensor.draw(self.streams[drone], position, targets, count)
        return SeaReading(draws, count, self.found)

    def declare(self, time: float, drone: int, cell: Cell, position: Cell | None = None) -> Declaration | None:
        """``drone``'s declaration of ``cell`` at ``time``: judged (:meth:`judge`) once ``params.declarers``
        distinct drones have declared ``cell``, as the last of them's; until then the cell is a suspect
        (:attr:`suspects`) and None is returned. With one declarer (the paper's) every declaration is judged.

        Why two: a declaration is one drone's say-so. A broken drone or a liar that holds the key can make one
        at any time, of any cell; a second drone declares a cell only once its own map (its own scans and what
        it fused) reaches ``1 - ε`` there, so one drone alone can no longer end a mission on a wrong cell."""
        if self.params.declarers > 1 and cell not in self.declared_cells:
            declarers = self.suspects.setdefault(cell, [])
            if drone not in declarers:
                declarers.append(drone)
            if len(declarers) < self.params.declarers:
                return None
            del self.suspects[cell]
        return self.judge(time, drone, cell, position)

    def judge(self, time: float, drone: int, cell: Cell, position: Cell | None = None) -> Declaration | None:
        """Judge ``drone``'s declaration of ``cell`` at ``time`` against the targets not found yet then; None
        (counted in :attr:`repeated`) if ``cell`` was declared before. ``position``: where the drone was when
        it declared, for :attr:`Declaration.distance` (None: NaN)."""
        if cell in self.declared_cells:
            self.repeated += 1
            return None
        unfound = {k: at for k, at in enumerate(self.targets_at(time)) if self.found[k] is None}
        found, within_one = judge(cell, unfound)
        distance = math.nan if position is None else declaring_distance(self.params, position, found, unfound)
        declaration = Declaration(time, drone, cell, found, within_one, distance)
        self.declarations.append(declaration)
        if found is not None:
            self.found[found] = (time, drone)
        self.declared_cells.add(cell)
        return declaration


def walk_cells(walk: TargetWalk, times: FloatArray) -> IntArray:
    """``walk``'s cells at ``times`` (ascending), ``(len(times), 2)``: it is advanced to those not before its
    latest sample; one before it sees the latest sample not after it."""
    later = int(np.searchsorted(times, walk.time))
    if later == 0:
        return walk.advance(times)
    cells = np.array([walk.cell_at(t) for t in times[:later].tolist()], dtype=np.int64).reshape(-1, 2)
    return np.concatenate([cells, walk.advance(times[later:])]) if later < times.size else cells
