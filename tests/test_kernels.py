"""The compiled kernels (swarm/_kernels.c) against their NumPy specification, and the tie rule that makes
the choice of a candidate independent of either."""

from __future__ import annotations

import math
import os
import shutil

import numpy as np
import pytest

import swarm.gain
import swarm.policies
import swarm.threatmap
from swarm import kernels
from swarm.gain import _window_sums, best_candidate, best_gain_candidate, expected_gain, gain_resolution
from swarm.params import SearchParams
from swarm.scanmodel import TANGENT_POINTS, scan_model
from swarm.threatmap import BeliefMap, ThreatMap, entropy_from, probability
from swarm.world import PAPER_TARGET, World

compiled = kernels.compiled
needs_kernels = pytest.mark.skipif(compiled is None, reason="swarm._kernels is not built here")


def _numpy_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(swarm.gain, "compiled", None)
    monkeypatch.setattr(swarm.policies, "compiled", None)
    monkeypatch.setattr(swarm.threatmap, "compiled", None)


def test_the_kernels_are_built_where_there_is_a_c_compiler():
    if kernels.compiled is None and (shutil.which("cc") or shutil.which("gcc")):
        assert os.environ.get("SWARM_SEARCH_KERNELS", "").lower() == "numpy", "pip built no swarm._kernels"


def _random_map(params: SearchParams, seed: int) -> ThreatMap:
    tm = ThreatMap(params)
    rng = np.random.default_rng(seed)
    # every regime at once: cleared cells (P ~ 1e-40), the prior, suspects near 1, and P exactly 0 and 1
    tm.logodds[:] = rng.choice([-90.0, 0.0, 25.0], size=tm.logodds.shape) + rng.normal(0.0, 4.0, tm.logodds.shape)
    probability(tm.logodds, out=tm.p)
    tm.p[0, :5] = 0.0
    tm.p[-1, -5:] = 1.0
    return tm


@needs_kernels
@pytest.mark.parametrize(
    "params",
    [SearchParams(), SearchParams(a=4.0), SearchParams(b=37, a=2.0, gain_window=5.0), SearchParams(b=16, a=1.0)],
    ids=["paper", "a4", "b37", "b16"],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_the_kernel_sums_what_numpy_sums(params, seed):
    tm = _random_map(params, seed)
    b = params.b
    rng = np.random.default_rng(seed + 10)
    cells = np.concatenate([rng.integers(0, b, size=(40, 2)), [[0, 0], [0, b - 1], [b - 1, 0], [b - 1, b - 1]]])
    centres = (cells[:, 0] + tm.pad) * tm.padded_probabilities.shape[1] + (cells[:, 1] + tm.pad)
    expected = _window_sums(tm, centres)
    got = np.empty(len(cells))
    runs = tm.model.gain_runs
    compiled.gain_sums(
        tm.padded_probabilities.ravel(), centres, runs.start, runs.lane, runs.length, runs.pfa, runs.slope,
        runs.h_slope, got,
    )  # fmt: skip
    # the two add ~K terms of up to ~1 nat in different orders: agreement to a few ulp of the sum's scale
    scale = tm.model.gain_flat_offsets.size
    assert np.max(np.abs(got - expected)) < 64 * scale * np.finfo(np.float64).eps
    assert np.all(np.isfinite(got))


def test_the_gain_runs_cover_the_window_once():
    model = scan_model(SearchParams())
    runs = model.gain_runs
    cells = np.concatenate([np.arange(s, s + n) for s, n in zip(runs.start, runs.length)])
    assert np.array_equal(cells, model.gain_flat_offsets)
    lanes = np.concatenate([np.arange(lane, lane + n) for lane, n in zip(runs.lane, runs.length)])
    assert np.array_equal(runs.pfa[lanes], model.gain_pfa)
    assert np.array_equal(runs.slope[lanes], model.gain_pd_minus_pfa)
    padding = np.setdiff1d(np.arange(runs.pfa.size), lanes)
    # (Pfa, slope, h_slope) = (1, 0, 0): 1 ln 1 + 0 ln 0 + 0 P adds exactly nothing
    assert np.all(runs.pfa[padding] == 1.0) and not runs.slope[padding].any() and not runs.h_slope[padding].any()
    assert np.all(runs.lane % 4 == 0)


@needs_kernels
def test_the_kernel_logistic_is_numpys_to_a_few_ulp_on_views():
    rng = np.random.default_rng(3)
    logodds = np.concatenate([rng.uniform(-800, 800, 3000), rng.normal(0, 5, 3000), [0.0, 700.0, -700.0, 1e-300]])
    grid = np.resize(logodds, (97, 103))
    window = grid[5:90, 7:100]  # a view with a row stride: how the map's windows reach it
    out_base = np.full((120, 120), -1.0)
    out = out_base[10:95, 3:96]
    compiled.logistic(window, out)
    expected = 1.0 / (1.0 + np.exp(np.minimum(-window, 700.0)))
    assert np.all(np.abs(out - expected) <= 4 * np.spacing(expected))
    untouched = out_base.copy()
    untouched[10:95, 3:96] = -1.0
    assert np.all(untouched == -1.0), "the kernel wrote outside the view"
    assert np.all((out >= 0.0) & (out <= 1.0))


@needs_kernels
@pytest.mark.parametrize("with_own", [True, False])
def test_the_kernel_window_update_is_numpys_adds_and_logistic(with_own):
    rng = np.random.default_rng(5)
    logodds = rng.normal(0.0, 20.0, (70, 70))
    own = rng.normal(0.0, 5.0, (70, 70))
    p = np.zeros((80, 80))
    delta = rng.normal(-2.0, 3.0, (61, 61))
    region = (slice(4, 65), slice(9, 70))
    expected_logodds, expected_own = logodds.copy(), own.copy()
    expected_logodds[region] += delta
    if with_own:
        expected_own[region] += delta
    top = compiled.window_add(logodds[region], own[region] if with_own else None, delta, p[5:66, 5:66])
    assert top == expected_logodds[region].max()
    assert np.array_equal(logodds, expected_logodds)  # the same IEEE adds, bit for bit
    assert np.array_equal(own, expected_own)
    expected_p = 1.0 / (1.0 + np.exp(np.minimum(-expected_logodds[region], 700.0)))
    assert np.all(np.abs(p[5:66, 5:66] - expected_p) <= 4 * np.spacing(expected_p))
    assert not p[:5].any() and not p[66:].any()
    assert compiled.window_max(logodds[region], delta) == (logodds[region] + delta).max()
    delta[3, 3] = np.nan
    assert math.isnan(compiled.window_max(logodds[region], delta))


@needs_kernels
@pytest.mark.parametrize("shape", [(1, 1), (1, 3), (2, 5), (7, 4), (3, 61)])
def test_the_kernel_maxima_see_every_lane_of_odd_windows(shape):
    """The last, partial lanes of a row count: the largest value and a NaN are found wherever they are."""
    rng = np.random.default_rng(11)
    for cell in [(0, 0), (shape[0] - 1, shape[1] - 1), (shape[0] // 2, shape[1] - 1)]:
        logodds = rng.normal(-5.0, 1.0, shape)
        delta = rng.normal(-1.0, 1.0, shape)
        delta[cell] = 50.0
        assert compiled.window_max(logodds, delta) == (logodds + delta).max()
        p = np.zeros(shape)
        assert compiled.window_add(logodds, None, delta, p) == logodds.max() == logodds[cell]
        delta[cell] = np.nan
        assert math.isnan(compiled.window_max(logodds, delta))
        assert math.isnan(compiled.window_add(logodds, None, delta, p))


@needs_kernels
def test_the_kernel_entropy_is_numpys_to_a_few_ulp_and_one_at_the_prior():
    rng = np.random.default_rng(4)
    logodds = np.resize(np.concatenate([rng.uniform(-800, 800, 3000), rng.normal(0, 5, 3000), [0.0]]), (90, 77))
    p = probability(logodds)
    out = np.empty((95, 80))[2:92, 1:78]
    compiled.entropy_bits(logodds, p, out)
    expected = entropy_from(logodds, p) / math.log(2.0)
    assert np.all(np.abs(out - expected) <= 4 * np.spacing(np.maximum(expected, 1e-300)) + 1e-300)
    fresh = ThreatMap(SearchParams())
    assert fresh.entropy() == 1.0


def _jump(rows: np.ndarray | None = None, cells: np.ndarray | None = None, R0: float = 1.0, b: float = 10.0) -> int:
    """``jump_cells`` of two jumps from (5, 5) into 4 cells, with one argument replaced."""
    assert compiled is not None
    cells = np.zeros((4, 2), dtype=np.int64) if cells is None else cells
    rows = np.array([0, 1]) if rows is None else rows
    return compiled.jump_cells(np.ones(2), np.zeros(2), cells, rows, 5, 5, R0, b)


@needs_kernels
# the centre and an edge in the quick tier; a corner and another edge (0.3 to 0.5 s) in the slow tier
@pytest.mark.parametrize(
    "position",
    [(50, 50), pytest.param((0, 0), marks=pytest.mark.slow), pytest.param((99, 3), marks=pytest.mark.slow), (2, 97)],
)
def test_the_kernel_jumps_are_numpys_cells_from_the_same_draws(position, monkeypatch):
    """Jumps from the centre, a corner and the edges (where many are drawn again): the kernel's cells and
    the generator's state after them are the NumPy code's."""
    params = SearchParams()
    lengths = swarm.policies.exponential_lengths(params)
    fast_rng, slow_rng = np.random.default_rng(7), np.random.default_rng(7)
    fast = [swarm.policies.jump_candidates(fast_rng, params, position, lengths, 16) for _ in range(2000)]
    monkeypatch.setattr(swarm.policies, "compiled", None)
    slow = [swarm.policies.jump_candidates(slow_rng, params, position, lengths, 16) for _ in range(2000)]
    assert all(np.array_equal(f, s) for f, s in zip(fast, slow, strict=True))
    assert fast_rng.bit_generator.state == slow_rng.bit_generator.state
    cells = np.concatenate(fast)
    assert cells.min() >= 0 and cells.max() < params.b


@needs_kernels
def test_the_kernel_jump_compacts_the_rows_off_the_grid_in_order():
    cells = np.full((5, 2), -7, dtype=np.int64)
    rows = np.array([4, 0, 2, 3])
    # from (1, 1): east 2.4 cells, west 1.6 (off), north 3 (off at b = 4), south 0.4
    angles = np.array([0.0, math.pi, math.pi / 2, -math.pi / 2])
    left = compiled.jump_cells(np.array([2.4, 1.6, 3.0, 0.4]), angles, cells, rows, 1, 1, 1.0, 4)
    assert left == 2 and list(rows[:2]) == [0, 2]
    assert cells.tolist() == [[-1, 1], [-7, -7], [1, 4], [1, 1], [3, 1]]


@needs_kernels
@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: compiled.logistic(np.zeros((3, 3), dtype=np.float32), np.zeros((3, 3))),
            "logodds must be a 2D float64",
        ),
        (lambda: compiled.logistic(np.zeros((3, 3)), np.zeros((3, 4))), "differ in shape"),
        (lambda: compiled.logistic(np.zeros(3), np.zeros(3)), "logodds must be a 2D"),
        (lambda: compiled.logistic(np.zeros((3, 6))[:, ::2], np.zeros((3, 3))), "contiguous rows"),
        (lambda: compiled.logistic(np.zeros((3, 3))), "takes 2 arguments"),
        (lambda: compiled.entropy_bits(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((2, 3))), "differ in shape"),
        (lambda: compiled.window_max(np.zeros((3, 3)), np.zeros((3, 2))), "differ in shape"),
        (lambda: compiled.window_add(np.zeros((3, 3)), None, np.zeros((3, 3)), np.zeros((2, 3))), "p and logodds"),
        (lambda: compiled.window_add(np.zeros((3, 3)), np.zeros(3), np.zeros((3, 3)), np.zeros((3, 3))), "own must"),
        (lambda: compiled.entropy_bits(np.zeros((3, 3)), np.zeros((3, 3), dtype=np.int64), np.zeros((3, 3))), "p must"),
        (lambda: _jump(rows=np.array([0, 4])), "a row is outside cells"),
        (lambda: _jump(rows=np.array([0, -1])), "a row is outside cells"),
        (lambda: _jump(rows=np.array([0])), "differ in length"),
        (lambda: _jump(cells=np.zeros((4, 3), dtype=np.int64)), r"\(N, 2\) array"),
        (lambda: _jump(cells=np.zeros((4, 2))), "cells must be a 2D int64"),
        (lambda: _jump(rows=np.array([0.0, 1.0])), "rows must be a 1D int64"),
        (lambda: _jump(R0=0.0), "R0 must be > 0"),
        (lambda: _jump(b=float("nan")), "b >= 1"),
    ],
)
def test_the_kernel_refuses_bad_arrays(call, message):
    with pytest.raises((ValueError, TypeError), match=message):
        call()


@needs_kernels
def test_the_kernel_refuses_a_window_beyond_the_map_and_a_read_only_out():
    tm = ThreatMap(SearchParams())
    runs = tm.model.gain_runs
    padded = tm.padded_probabilities.ravel()

    def call(centres, out):
        compiled.gain_sums(padded, centres, runs.start, runs.lane, runs.length, runs.pfa, runs.slope, runs.h_slope, out)

    with pytest.raises(ValueError, match="outside the padded map"):
        call(np.array([padded.size - 1]), np.empty(1))
    for huge in (np.iinfo(np.int64).max - 5, np.iinfo(np.int64).min + 5):  # c + offset would overflow
        with pytest.raises(ValueError, match="outside the padded map"):
            call(np.array([huge]), np.empty(1))
    with pytest.raises(ValueError, match="outside the coefficient arrays or the map"):
        compiled.gain_sums(
            padded, np.array([padded.size // 2]), runs.start + padded.size * 2, runs.lane, runs.length, runs.pfa,
            runs.slope, runs.h_slope, np.empty(1),
        )  # fmt: skip

    middle = np.array([padded.size // 2])

    def bounds(slopes, intercepts, out, centres=middle):
        compiled.gain_bounds(padded, centres, runs.start, runs.lane, runs.length, slopes, intercepts, out)

    slopes = runs.tangent_slopes
    with pytest.raises(ValueError, match="1 to 8 tangents"):
        bounds(np.zeros((9, slopes.shape[1])), np.zeros(9), np.empty(1))
    with pytest.raises(ValueError, match="1 to 8 tangents"):
        bounds(slopes, np.zeros(2), np.empty(1))
    with pytest.raises(ValueError, match="C-contiguous"):
        bounds(np.zeros((3, 2 * slopes.shape[1]))[:, : slopes.shape[1]], np.zeros(3), np.empty(1))
    with pytest.raises(ValueError, match="outside the coefficient arrays"):
        bounds(slopes[:, :-4].copy(), runs.tangent_intercepts, np.empty(1))
    with pytest.raises(ValueError, match="outside the padded map"):
        bounds(slopes, runs.tangent_intercepts, np.empty(1), np.array([-5]))

    def best(centres, scale=-1.0, resolution=0.0):
        return compiled.best_gain(
            padded, centres, runs.start, runs.lane, runs.length, runs.pfa, runs.slope, runs.h_slope, slopes,
            runs.tangent_intercepts, 0.0, scale, resolution, 0.0,
        )  # fmt: skip

    with pytest.raises(ValueError, match="scale must be < 0"):
        best(middle, scale=1.0)
    with pytest.raises(ValueError, match="resolution and margin >= 0"):
        best(middle, resolution=float("nan"))
    with pytest.raises(ValueError, match="must not be empty"):
        best(middle[:0])
    with pytest.raises(ValueError, match="outside the padded map"):
        best(np.array([padded.size // 2, padded.size]))
    assert best(np.array([padded.size // 2, padded.size // 2])) == 0
    with pytest.raises(ValueError, match="disagree in length"):
        call(np.array([0, 1]), np.empty(1))
    read_only = np.empty(1)
    read_only.setflags(write=False)
    with pytest.raises((ValueError, BufferError, TypeError)):
        call(np.array([padded.size // 2]), read_only)


def test_mirrored_candidates_tie_and_the_first_wins_in_every_implementation(monkeypatch):
    params = SearchParams()
    p = np.random.default_rng(0).uniform(0.0, 1.0, (params.b, params.b))
    belief = BeliefMap(params, (p + p[:, ::-1]) / 2)  # mirrored about the column 49.5, as the windows of:
    cells = np.array([[70, 30], [70, 69]])
    resolution = gain_resolution(belief)
    raw = []
    for numpy_path in (False, True):
        if numpy_path:
            _numpy_only(monkeypatch)
        for order in (cells, cells[::-1]):
            gains = expected_gain(belief, order)
            raw.append(int(np.argmax(gains)))
            assert best_candidate(gains, resolution) == 0
    # the sums' rounding alone decides plain argmax, and not alike in the two implementations
    assert len(set(raw)) == 2


@needs_kernels
@pytest.mark.parametrize("seed", range(6))
def test_the_tangent_bounds_bound_the_gain_from_above(seed):
    params = SearchParams() if seed % 2 else SearchParams(a=4.0, b=70)
    tm = _random_map(params, seed)
    cells = np.random.default_rng(seed).integers(0, params.b, size=(64, 2))
    runs = tm.model.gain_runs
    padded = tm.padded_probabilities
    centres = (cells[:, 0] + tm.pad) * padded.shape[1] + (cells[:, 1] + tm.pad)
    bounds = np.empty(len(cells))
    compiled.gain_bounds(
        padded.ravel(), centres, runs.start, runs.lane, runs.length, runs.tangent_slopes, runs.tangent_intercepts,
        bounds,
    )  # fmt: skip
    gains_nats = expected_gain(tm, cells) * math.log(2.0) * params.C
    assert np.all(bounds >= gains_nats)
    # tight where it touches: on a map at a tangent point, the window inside the grid, it is the gain
    flat = BeliefMap(params, np.full((params.b, params.b), TANGENT_POINTS[1]))
    middle = params.b // 2
    centre = np.array([(middle + tm.pad) * padded.shape[1] + middle + tm.pad])
    compiled.gain_bounds(
        flat.padded_probabilities.ravel(), centre, runs.start, runs.lane, runs.length, runs.tangent_slopes,
        runs.tangent_intercepts, bounds[:1],
    )  # fmt: skip
    exact = expected_gain(flat, [[middle, middle]])[0] * math.log(2.0) * params.C
    assert bounds[0] == pytest.approx(exact, rel=1e-12)


def _scanned_maps():
    """Maps as missions leave them: the paper's mission stopped after 2, 8 and 20 phases."""
    from swarm.actions import Scan

    maps = []
    for phases in (2, 8, 20):
        world = World(SearchParams(), seed=phases, target=PAPER_TARGET, record=False)
        mission = world.mission
        for _ in range(phases):
            mission.submit(0, Scan(12))
            mission.advance()
        maps.append(mission.drones[0].threat_map)
    return maps


@needs_kernels
def test_the_bounded_search_chooses_what_the_full_computation_chooses():
    rng = np.random.default_rng(7)
    params = SearchParams()
    symmetric = rng.uniform(0.0, 1.0, (params.b, params.b))
    maps = [*_scanned_maps(), _random_map(params, 3), BeliefMap(params, (symmetric + symmetric[:, ::-1]) / 2)]
    for tm in maps:
        for _ in range(30):
            cells = rng.integers(0, params.b, size=(16, 2))
            full = best_candidate(expected_gain(tm, cells), gain_resolution(tm))
            assert best_gain_candidate(tm, cells) == full
    mirrored = np.array([[70, 30], [70, 69], [5, 5]])  # the tie of the test above, among others
    for order in (mirrored, mirrored[::-1]):
        assert best_gain_candidate(maps[-1], order) == best_candidate(
            expected_gain(maps[-1], order), gain_resolution(maps[-1])
        )


@needs_kernels
@pytest.mark.parametrize("cell", [(40, 50), (0, 0), (99, 3)])
def test_the_flux_curve_through_the_kernel_is_numpys(cell, monkeypatch):
    import swarm.flux

    tm = _random_map(SearchParams(), 9)
    fast = swarm.flux.phase_gains(tm, cell, 25)
    monkeypatch.setattr(swarm.flux, "compiled", None)
    slow = swarm.flux.phase_gains(tm, cell, 25)
    assert fast[0] == pytest.approx(float(expected_gain(tm, [cell])[0]), rel=1e-12)
    assert np.allclose(fast, slow, rtol=1e-12, atol=0.0)
    assert np.all(fast >= 0.0) and len(set(fast.tolist())) > 20  # 25 scans, each on the map the last left


def test_best_candidate_takes_a_real_difference_and_ignores_rounding():
    assert best_candidate([1.0, 2.0, 3.0], 1e-12) == 2
    assert best_candidate([3.0, 3.0 + 1e-15, 2.0], 1e-12) == 0
    assert best_candidate([3.0, 3.0 + 1e-9, 2.0], 1e-12) == 1


MISSIONS = {
    "paper": (SearchParams(), 1, PAPER_TARGET),
    "moving, predicting": (SearchParams(target_D=0.05, filter_D=0.05, b=60), 1, None),
    "three targets, three drones": (SearchParams(targets=3, b=60), 3, None),
}


@pytest.mark.parametrize(
    ("seed", "mission"),
    [
        # seed 0 of the three drones (about 0.5 s) in the slow tier
        pytest.param(seed, mission, marks=pytest.mark.slow)
        if (seed, mission) == (0, "three targets, three drones")
        else (seed, mission)
        for seed in (452, 0, 1)
        for mission in MISSIONS
    ],
)
def test_the_kernels_give_numpys_missions(mission, seed, monkeypatch):
    """Seed 452 of the paper's mission is the one whose first jump is a mirrored tie (test above): before
    the tie rule the two implementations sent it to different cells."""
    params, drones, target = MISSIONS[mission]

    def run():
        return World(params, seed=seed, n_drones=drones, target=target, record=True).run()

    fast = run()
    _numpy_only(monkeypatch)
    slow = run()
    assert fast.search_time == slow.search_time
    assert fast.declarations == slow.declarations
    assert fast.row() == slow.row()
    assert [log.path for log in fast.drones] == [log.path for log in slow.drones]
    assert math.isfinite(fast.search_time)
