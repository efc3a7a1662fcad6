"""Observation, action and reward options of :class:`~envs.threat_search.ThreatSearchEnv` for learning agents.

The default spaces (a whole-grid ``belief`` in a ``Dict``, ``MultiDiscrete([3, b, b])`` absolute actions, the
entropy reward) are the paper's view of a drone. A learner does better with:

- an **egocentric** crop of ``C x H x W`` channels around the drone (:data:`CHANNELS`) and a vector of
  normalised scalars (:data:`FEATURES`), either in a ``Dict`` with PettingZoo's ``action_mask``
  (``observation="egocentric"``) or concatenated into one flat ``Box`` (``observation="flat"``, for MLP
  policies and SuperSuit; the mask is then in ``infos[agent]["action_mask"]``, as it is with the default
  observation: one place for it, PettingZoo's convention);
- **relative** actions (:class:`RelativeActions`: scan, a surface step to a neighbour, a flight in one of 8
  directions over one of a few lengths) or the **candidate choice** (:class:`CandidateActions`: scan, go to
  the most likely cell, or fly to one of the ``A`` random jumps the paper's strategy scores, whose expected
  gains and flight times are in the features);
- the **time** reward: ``-Δt / t_max`` a step and ``+1 / K`` for each of the ``K`` targets found (its cell
  declared), so that an episode's return is ``found / K - T / t_max`` (``1[correct] - T / t_max`` with one
  target), the paper's two measures in one.

Index 0 of the relative and candidate actions is a scan for a ready drone and the no-op of a busy one (the
only action its mask allows: a busy drone's action is ignored, and is not counted as a decision).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from swarm.actions import Action, Fly, Scan, SurfaceMove
from swarm.arrays import FloatArray, IntArray
from swarm.gain import expected_gain
from swarm.mvt import phase_scans
from swarm.params import SearchParams
from swarm.policies import exponential_lengths, jump_candidates, scoring_map
from swarm.posterior import new_threat_map
from swarm.sensor import Cell
from swarm.threatmap import ThreatMap, probability

OBSERVATIONS: Final = ("dict", "egocentric", "flat")
"""Values of the env's ``observation`` argument."""
ACTIONS: Final = ("absolute", "relative", "candidates")
"""Values of the env's ``actions`` argument."""
REWARDS: Final = ("entropy", "time")
"""Values of the env's ``reward`` argument."""

CHANNELS: Final = ("belief", "own_belief", "teammates", "intents", "on_grid")
"""Channels of the egocentric crop, centred on the drone (row ``x``, column ``y`` as in the map):
``belief`` the drone's map ``P`` (with a comm model: fused with what it heard; with several targets, a
declared cell cleared), ``own_belief`` the map of its own scans alone (a declared cell keeps their
evidence), ``teammates`` 1 where the drone last knew another drone to be (the cell of the newest evidence it
holds of it; nothing without a comm model), ``intents`` 1 at the other drones' announced destinations (with
``intents=True``), ``on_grid`` 1 on the sea, 0 beyond its edge (where the other channels are 0)."""

FEATURES: Final = (
    ("time", 0.0, 1.0),
    ("x", 0.0, 1.0),
    ("y", 0.0, 1.0),
    ("ready", 0.0, 1.0),
    ("last_none", 0.0, 1.0),
    ("last_scan", 0.0, 1.0),
    ("last_fly", 0.0, 1.0),
    ("last_move", 0.0, 1.0),
    ("scans_here", 0.0, 4.0),
    ("max_p", 0.0, 1.0),
    ("p_here", 0.0, 1.0),
    ("argmax_dx", -1.0, 1.0),
    ("argmax_dy", -1.0, 1.0),
    ("argmax_distance", 0.0, 1.0),
    ("gain_here", 0.0, 8.0),
)
"""The scalar features ``(name, low, high)``: ``time`` as a fraction of ``t_max``; the cell over ``b - 1``;
whether the drone is ready; its last completed action one-hot (none, scan, fly, surface move); the scans made
in its current cell over the paper's phase length ``n`` (at most 4); the largest ``P`` of its map and ``P`` of
its own cell; the offset of the most likely cell over ``b`` and its distance over the grid's diagonal; the
expected gain of a scan where the drone is (eq. 4) over :func:`reference_gain`. With ``actions="candidates"``
each candidate adds :data:`CANDIDATE_FEATURES`. The gains are those of the drone's latest decision point: a
busy drone, whose only action is the no-op, keeps them (the rest is current)."""

CANDIDATE_FEATURES: Final = (("gain", 0.0, 8.0), ("dx", -1.0, 1.0), ("dy", -1.0, 1.0), ("flight_time", 0.0, 1.0))
"""Per candidate jump: its expected gain (eq. 4, on the map the paper's strategy scores, intents applied) over
:func:`reference_gain`, its offset over ``b``, and its flight time over ``t_max``."""

DIRECTIONS: Final = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
"""The 8 directions of relative moves and flights, as ``(dx, dy)`` steps, counter-clockwise from ``+x``."""


def reference_gain(params: SearchParams) -> float:
    """The expected gain (eq. 4) of one scan from the grid's centre on the prior map: the unit of the
    features' gains, so that a scan where nothing has been searched scores about 1."""
    centre = params.b // 2
    return float(expected_gain(new_threat_map(params), [(centre, centre)])[0])


class IntegerSpace:
    """A ``Discrete`` or ``MultiDiscrete`` action space with its shape and bounds read once: Gymnasium's
    ``space.contains`` checks the type and shape again on every step, a tenth of a scan's time in the env."""

    def __init__(self, space: spaces.Discrete | spaces.MultiDiscrete) -> None:
        self.space = space
        if isinstance(space, spaces.Discrete):
            self.shape: tuple[int, ...] = ()
            self._low, self._high = [int(space.start)], [int(space.start + space.n)]
        else:
            self.shape = tuple(space.shape)
            self._low = space.start.ravel().tolist()
            self._high = (space.start + space.nvec).ravel().tolist()

    def action(self, agent: str, value: Any) -> IntArray:
        """``value`` as an int64 array of :attr:`shape` in the space, or ValueError naming ``agent``.

        Integers and integer-valued floats are taken (SB3 and SuperSuit hand over float arrays for some
        spaces); anything else — fractions, NaN, booleans, the wrong shape, values outside the space — is an
        error rather than a truncated or clipped action. An int64 array comes back as a view of itself (the
        codings only read it).
        """
        space, shape = self.space, self.shape
        array = np.asarray(value)
        if array.dtype.kind not in "iuf" or array.size != math.prod(shape):
            raise ValueError(f"action of {agent}: {value!r} is not an action of {space} (integers, shape {shape})")
        if array.dtype.kind == "f" and not (np.all(np.isfinite(array)) and np.all(array == np.rint(array))):
            raise ValueError(f"action of {agent}: {value!r} is not an integer action of {space}")
        # a trainer's int64 actions, every step: no copy, no reshape
        integers = array if array.dtype is _INT64 else array.astype(np.int64)
        if integers.shape != shape:
            integers = integers.reshape(shape)
        values = integers.ravel().tolist()
        if not (all(map(operator.le, self._low, values)) and all(map(operator.lt, values, self._high))):
            raise ValueError(f"action of {agent}: {value!r} is outside the action space {space}")
        return integers


_INT64 = np.dtype(np.int64)


NO_INTENT: Final = (-1, -1, 0)
"""A row of :func:`intents_array` for a drone of which nothing is announced (or the drone itself)."""


def scripted_choice(features: npt.ArrayLike, zeta: float, jumps: npt.ArrayLike | None = None) -> int:
    """The paper's rule in the candidate actions, read from a ready drone's features (:data:`FEATURES` first, in
    their order): a diffusion phase (action 1) after anything but a scan; then the most likely cell (2, or a phase
    when the drone is on it) if the map's largest ``P`` reaches ``zeta``; else the best candidate by expected gain
    (3, the paper's greedy jump), or with ``jumps`` (the action mask's entries from 3 on) the first allowed one,
    and a phase if none is. With the candidate actions the mission is ``World``'s, draw for draw, until the
    drone first moves to a suspect (``tests/test_learning.py``)."""
    values = np.asarray(features)
    last_scan, max_p, argmax_distance = (values[_FEATURE_INDEX[name]] for name in _SCRIPT_FEATURES)
    if last_scan != 1.0:
        return 1
    if max_p >= zeta:
        return 1 if argmax_distance == 0.0 else 2
    if jumps is None:
        return 3
    allowed = np.flatnonzero(np.asarray(jumps, dtype=bool))
    return 3 + int(allowed[0]) if allowed.size else 1


_FEATURE_INDEX: Final = {name: i for i, (name, _, _) in enumerate(FEATURES)}
_SCRIPT_FEATURES: Final = ("last_scan", "max_p", "argmax_distance")


def intents_array(intents: dict[int, tuple[int, Cell, int]], drones: int) -> IntArray:
    """The other drones' announced intents as ``infos[agent]["intents"]`` holds them: an ``(drones, 3)`` int64
    array, row ``j`` drone ``j``'s newest ``(x, y, scans)``, :data:`NO_INTENT` where none is held. A fixed shape
    and dtype, so that any library can make a tensor of it (a tuple of a varying length cannot be one).

    ``intents``: :attr:`comms.wire.peer.DronePeer.intents` (per drone, its newest ``(seq, cell, scans)``)."""
    out = np.tile(np.asarray(NO_INTENT, dtype=np.int64), (drones, 1))
    for drone, (_, cell, scans) in intents.items():
        out[drone] = (*cell, scans)
    return out


def announced_intents(intents: Any) -> tuple[tuple[Cell, int], ...]:
    """The ``((x, y), scans)`` pairs of :func:`intents_array`'s rows that hold an intent, in drone order (what a
    scripted policy's observation takes); ``()`` for None."""
    if intents is None:
        return ()
    rows = np.asarray(intents, dtype=np.int64).reshape(-1, 3)
    return tuple(((int(x), int(y)), int(scans)) for x, y, scans in rows if scans > 0)


@dataclass(frozen=True)
class DroneView:
    """What the action and observation codings read of one drone at one step."""

    position: Cell
    threat_map: ThreatMap
    time: float
    ready: bool
    last_mode: int
    """0 before the first action, else 1 + the mode of the last completed action (scan, fly, move)."""
    scans_here: int
    """Scans made since the drone came to its cell."""
    teammates: tuple[Cell, ...] = ()
    intents: tuple[tuple[Cell, int], ...] = ()
    candidates: IntArray | None = None
    """The held candidate jumps ``(A, 2)`` (``actions="candidates"``)."""


class AbsoluteActions:
    """``MultiDiscrete([3, b, b])``: ``(mode, x, y)``, mode 0 a scan (the cell is ignored), 1 a flight to
    ``(x, y)``, 2 a surface move there. Every action is valid (the env gives no mask: a busy drone's action is
    ignored); :meth:`mask` is the three per-dimension masks concatenated (``3 + b + b``) that say so, a busy
    drone's allowing ``(0, 0, 0)`` only, for a learner that wants one."""

    def __init__(self, params: SearchParams) -> None:
        b = params.b
        self.b = b
        self.space = spaces.MultiDiscrete([3, b, b])
        self._actions = IntegerSpace(self.space)
        self.mask_size = 3 + 2 * b

    def decode(self, agent: str, value: Any, view: DroneView) -> Action:
        mode, x, y = self._actions.action(agent, value).tolist()
        if mode == 0:
            return Scan(1)
        return Fly((x, y)) if mode == 1 else SurfaceMove((x, y))

    def mask(self, view: DroneView) -> npt.NDArray[np.int8]:
        if view.ready:
            return np.ones(self.mask_size, np.int8)
        mask = np.zeros(self.mask_size, np.int8)
        mask[[0, 3, 3 + self.b]] = 1
        return mask


class RelativeActions:
    """``Discrete(1 + 8 + 8 L)``: 0 a scan; ``1 + d`` a surface step to the neighbour in direction ``d`` of
    :data:`DIRECTIONS`; ``9 + 8 l + d`` a flight of ``lengths[l]`` a.u. in direction ``d`` (to the nearest
    cell, stopped at the grid's edge). A move that would end where the drone is (off the grid) is masked, and
    taken anyway is a scan."""

    def __init__(self, params: SearchParams, lengths: Sequence[float] | None = None) -> None:
        if lengths is None:
            lengths = tuple(f * params.L0 for f in (0.5, 1.0, 2.0))
        lengths = tuple(float(v) for v in lengths)
        if not lengths or not all(math.isfinite(v) and v >= params.R0 for v in lengths):
            raise ValueError(f"flight_lengths={lengths!r} is out of range: one or more lengths >= R0 = {params.R0}")
        self.params = params
        self.lengths = lengths
        unit = np.array(DIRECTIONS, dtype=float)
        unit /= np.hypot(unit[:, 0], unit[:, 1])[:, None]
        flights = np.concatenate([np.rint(unit * (length / params.R0)) for length in lengths])
        self.offsets = np.concatenate([np.zeros((1, 2)), np.array(DIRECTIONS, dtype=float), flights]).astype(np.int64)
        """Per action, the ``(dx, dy)`` it aims at (0 for the scan)."""
        self.space = spaces.Discrete(len(self.offsets))
        self._actions = IntegerSpace(self.space)
        self.mask_size = len(self.offsets)

    def destinations(self, position: Cell) -> IntArray:
        """Per action, the cell it ends in from ``position``."""
        cells: IntArray = np.clip(self.offsets + np.asarray(position), 0, self.params.b - 1)
        return cells

    def decode(self, agent: str, value: Any, view: DroneView) -> Action:
        k = int(self._actions.action(agent, value))
        cell = self.destinations(view.position)[k]
        destination = (int(cell[0]), int(cell[1]))
        if destination == view.position:
            return Scan(1)
        return SurfaceMove(destination) if k <= len(DIRECTIONS) else Fly(destination)

    def mask(self, view: DroneView) -> npt.NDArray[np.int8]:
        mask = np.zeros(self.mask_size, np.int8)
        mask[0] = 1
        if view.ready:
            moves = np.any(self.destinations(view.position) != np.asarray(view.position), axis=1)
            mask[1:] = moves[1:]
        return mask


class CandidateActions:
    """``Discrete(3 + A)``: 0 one scan; 1 a diffusion phase of the paper's ``round(n)`` scans (one action);
    2 the most likely cell (a surface move to it, a scan if the drone is there: what the paper's strategy does
    with a suspect); ``3 + k`` a flight to candidate jump ``k`` (a jump too short to leave the cell is masked,
    and taken anyway is a scan: no action takes no time).

    The candidates are the paper's (``A`` jumps of length ``Exp(τ_b) V0``, uniform direction, eq. 6), drawn
    from the drone's policy stream when it first decides in a cell and held while it stays there. At every
    decision they are listed best first by their expected gain (eq. 4), so the paper's strategy is: a phase
    after a flight, then action 3 (its greedy choice) or 2 when a cell has reached ``ζ``. A learner starts
    from these choices, and a policy that picks other slots or other phase lengths is one that learnt to.
    """

    def __init__(self, params: SearchParams) -> None:
        self.params = params
        self.count = params.A
        self.phase = phase_scans(params)
        self.space = spaces.Discrete(3 + self.count)
        self._actions = IntegerSpace(self.space)
        self.mask_size = 3 + self.count

    def draw(self, rng: np.random.Generator, position: Cell) -> IntArray:
        """Fresh candidates from ``position``, as the paper's strategy draws them."""
        return jump_candidates(rng, self.params, position, exponential_lengths(self.params), self.count)

    def decode(self, agent: str, value: Any, view: DroneView) -> Action:
        k = int(self._actions.action(agent, value))
        if k == 0:
            return Scan(1)
        if k == 1:
            return Scan(self.phase)
        if k == 2:
            cell = view.threat_map.argmax()
            return Scan(1) if cell == view.position else SurfaceMove(cell)
        assert view.candidates is not None
        cell = (int(view.candidates[k - 3][0]), int(view.candidates[k - 3][1]))
        return Scan(1) if cell == view.position else Fly(cell)

    def mask(self, view: DroneView) -> npt.NDArray[np.int8]:
        mask = np.zeros(self.mask_size, np.int8)
        mask[0] = 1
        if view.ready:
            mask[1:3] = 1
            assert view.candidates is not None
            mask[3:] = np.any(view.candidates != np.asarray(view.position), axis=1)
        return mask


ActionCoding = AbsoluteActions | RelativeActions | CandidateActions


def action_coding(name: str, params: SearchParams, flight_lengths: Sequence[float] | None) -> ActionCoding:
    """The coding of the env's ``actions`` option ``name``."""
    if name == "absolute":
        return AbsoluteActions(params)
    if name == "relative":
        return RelativeActions(params, flight_lengths)
    return CandidateActions(params)


class Egocentric:
    """The egocentric crop and the features of one drone (``observation="egocentric"`` or ``"flat"``)."""

    def __init__(self, params: SearchParams, view_radius: int, candidates: int) -> None:
        self.params = params
        self.radius = view_radius
        side = 2 * view_radius + 1
        self.crop_shape = (len(CHANNELS), side, side)
        bounds = FEATURES + CANDIDATE_FEATURES * candidates
        self.feature_low = np.array([low for _, low, _ in bounds], np.float32)
        self.feature_high = np.array([high for _, _, high in bounds], np.float32)
        self.candidates = candidates
        self.gain_unit = reference_gain(params)
        self.phase = phase_scans(params)
        self.diagonal = math.hypot(params.b - 1, params.b - 1) or 1.0

    def crop_space(self) -> spaces.Box:
        return spaces.Box(0.0, 1.0, self.crop_shape, np.float32)

    def feature_space(self) -> spaces.Box:
        return spaces.Box(self.feature_low, self.feature_high, dtype=np.float32)

    def flat_space(self) -> spaces.Box:
        crop = np.zeros(math.prod(self.crop_shape), np.float32)
        low = np.concatenate([crop, self.feature_low])
        high = np.concatenate([crop + 1.0, self.feature_high])
        return spaces.Box(low, high, dtype=np.float32)

    def crop(self, view: DroneView) -> npt.NDArray[np.float32]:
        """The ``C x H x W`` crop of :data:`CHANNELS` centred on the drone."""
        b, r = self.params.b, self.radius
        out = np.zeros(self.crop_shape, np.float32)
        x, y = view.position
        x0, x1, y0, y1 = max(x - r, 0), min(x + r + 1, b), max(y - r, 0), min(y + r + 1, b)
        inside = (slice(x0 - x + r, x1 - x + r), slice(y0 - y + r, y1 - y + r))
        tm = view.threat_map
        window = (slice(x0, x1), slice(y0, y1))
        out[0][inside] = tm.p[window]
        out[1][inside] = probability(tm.prior[window] + tm.own[window])
        for channel, cells in ((2, view.teammates), (3, tuple(cell for cell, _ in view.intents))):
            for cx, cy in cells:
                if abs(cx - x) <= r and abs(cy - y) <= r:
                    out[channel, cx - x + r, cy - y + r] = 1.0
        out[4][inside] = 1.0
        return out

    def gains(self, view: DroneView, intents_map: bool) -> FloatArray:
        """The expected gains (eq. 4) of a scan where the drone is and from each held candidate, over
        :func:`reference_gain`; with ``intents_map``, on the map the paper's strategy scores (intents applied)."""
        cells = [np.asarray(view.position, dtype=np.int64)[None, :]]
        if self.candidates:
            assert view.candidates is not None
            cells.append(view.candidates)
        scored = scoring_map(self.params, view.threat_map, view.intents) if intents_map else view.threat_map
        gains: FloatArray = expected_gain(scored, np.concatenate(cells)) / self.gain_unit
        return gains

    def features(self, view: DroneView, gains: FloatArray) -> npt.NDArray[np.float32]:
        """:data:`FEATURES` (and :data:`CANDIDATE_FEATURES` per held candidate) with ``gains`` (:meth:`gains`),
        clipped to their bounds."""
        p, tm = self.params, view.threat_map
        b = p.b
        x, y = view.position
        ax, ay = tm.argmax()
        last = np.zeros(4)
        last[view.last_mode] = 1.0
        head = [
            view.time / p.t_max,
            x / max(b - 1, 1),
            y / max(b - 1, 1),
            float(view.ready),
            *last,
            view.scans_here / self.phase,
            tm.max_probability(),
            float(tm.p[x, y]),
            (ax - x) / b,
            (ay - y) / b,
            math.hypot(ax - x, ay - y) / self.diagonal,
            gains[0],
        ]
        values = [np.array(head)]
        if self.candidates:
            assert view.candidates is not None
            offsets = view.candidates - np.asarray(view.position)
            flight = p.R0 * np.hypot(offsets[:, 0], offsets[:, 1]) / p.V0 / p.t_max
            values.append(np.column_stack([gains[1:], offsets / b, flight]).ravel())
        clipped: npt.NDArray[np.float32] = np.clip(np.concatenate(values), self.feature_low, self.feature_high)
        return clipped.astype(np.float32)
