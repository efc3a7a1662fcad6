"""Drift (issue 24, item 6): the filter's prediction keeps the mass and has the true walk's walls.

The filter's prediction (:meth:`swarm.threatmap.ThreatMap.predict`) is a transport of each cell's ``P`` by a
column-stochastic lattice chain whose moves across the outer edge of an edge cell stay in it; the true target
(:class:`swarm.sea.TargetWalk`) is a Brownian motion with drift reflected at those edges, whose law does not
depend on when it is sampled. Monte Carlo comparisons use seeded generators: every number here is deterministic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.params import SearchParams, preset
from swarm.posterior import TargetPosterior
from swarm.sea import TargetWalk, _reflect
from swarm.threatmap import _DENSE_PER_SUBSTEP, ThreatMap, _stencil, axis_motion


def _map(params: SearchParams, p: np.ndarray) -> ThreatMap:
    """A per-cell map holding the probabilities ``p`` (as its prior)."""
    return ThreatMap(params, prior=np.log(p) - np.log1p(-p))


def _sub_step(b: int, weights: tuple[float, float, float]) -> np.ndarray:
    """One sub-step's matrix by hand: ``[i, j]`` the chance of a move from ``j`` to ``i``, the moves across a
    wall kept in the edge cell."""
    back, stay, forward = weights
    step = np.diag(np.full(b, stay))
    for j in range(b):
        step[min(j + 1, b - 1), j] += forward
        step[max(j - 1, 0), j] += back
    return step


def _axis_kernel(b: int, D: float, drift: float, dt: float) -> np.ndarray:
    motion = axis_motion(b, D, drift, dt)
    return np.linalg.matrix_power(_sub_step(b, motion.weights), motion.substeps)


def _tv(p: np.ndarray, q: np.ndarray) -> float:
    return 0.5 * float(np.abs(p - q).sum())


def _null_tv(q: np.ndarray, n: int, rng: np.random.Generator, draws: int = 400) -> tuple[float, float]:
    """Mean and standard deviation of the total-variation distance from ``q`` of the histogram of ``n`` draws
    from ``q``: the Monte Carlo error of a histogram of ``n`` walks whose law is ``q``."""
    flat = q.reshape(-1) / q.sum()
    tvs = [_tv(rng.multinomial(n, flat) / n, flat) for _ in range(draws)]
    return float(np.mean(tvs)), float(np.std(tvs))


# --- the operator -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("b", [5, 40, 130])
@pytest.mark.parametrize(
    ("D", "drift", "dt"), [(0.05, 0.0, 1.0), (0.05, 0.3, 1.0), (0.2, -0.1, 6.0), (0.0, 0.7, 3.0), (0.3, 0.2, 0.5)]
)
def test_a_sub_step_is_column_stochastic_with_the_walls_of_the_walk(b, D, drift, dt):
    motion = axis_motion(b, D, drift, dt)
    step = _sub_step(b, motion.weights)
    assert np.allclose(step.sum(axis=0), 1.0, rtol=0, atol=1e-15)  # every cell's mass goes somewhere on the grid
    if drift == 0:
        assert np.array_equal(step, step.T)  # and without drift, a weighted mean of the cells as well
    # the stencil is that matrix along either axis (applied to the identity it writes the matrix out)
    for axis in (0, 1):
        out, spare = np.empty((b, b)), np.empty((b, b))
        _stencil(np.eye(b), out, spare, motion.weights, axis)
        assert np.allclose(out, step if axis == 0 else step.T, rtol=0, atol=1e-16)
    if motion.matrix is not None:
        assert np.allclose(motion.matrix, np.linalg.matrix_power(step, motion.substeps), rtol=1e-12, atol=1e-15)
        assert np.allclose(motion.matrix.sum(axis=0), 1.0, rtol=0, atol=1e-13)


# --- (a) the sum of P ----------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ["stencil", "dense"])
@pytest.mark.parametrize("D", [0.0, 0.3])
@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("axis", [0, 1])
def test_a_drift_keeps_the_sum_of_the_map(axis, sign, D, path):
    b, drift = 121, 0.4 * sign
    dt = 1.0 if path == "stencil" else 10.0
    motion = axis_motion(b, D, drift, dt)
    # the stencils up to b / _DENSE_PER_SUBSTEP sub-steps, one matrix product beyond
    assert (motion.matrix is None) == (path == "stencil")
    assert (motion.substeps * _DENSE_PER_SUBSTEP <= b) == (path == "stencil")
    drifts = {"filter_drift_x": drift} if axis == 0 else {"filter_drift_y": drift}
    params = SearchParams(b=b, a=1.0, filter_D=D, **drifts)
    p = np.random.default_rng(7).uniform(1e-6, 1e-2, (b, b))
    edges = (slice(None), [0, -1]) if axis else ([0, -1], slice(None))
    p[edges] = 0.2  # mass at both walls, upstream and downstream
    tm = _map(params, p)
    before = math.fsum(tm.p.ravel())
    tm.predict(dt)
    assert math.fsum(tm.p.ravel()) == pytest.approx(before, rel=1e-12, abs=0)
    for _ in range(3):
        tm.predict(dt)
    assert math.fsum(tm.p.ravel()) == pytest.approx(before, rel=1e-12, abs=0)
    assert tm.p.max() < 0.99  # no cell near the clip: this is the transport's sum
    # the map moved downstream: it is the separable kernel (filter_D along both axes), the log-odds those of P
    moving = np.linalg.matrix_power(_axis_kernel(b, D, drift, dt), 4)
    still = np.linalg.matrix_power(_axis_kernel(b, D, 0.0, dt), 4) if D > 0 else np.eye(b)
    kx, ky = (moving, still) if axis == 0 else (still, moving)
    expected = kx @ p @ ky.T
    assert np.allclose(tm.p, expected, rtol=1e-10, atol=1e-18)
    assert np.allclose(1.0 / (1.0 + np.exp(-tm.logodds)), tm.p, rtol=1e-12, atol=0)


def test_the_previous_worst_case_a_drift_away_from_a_wall_no_longer_makes_mass():
    # all the mass at the upstream wall, a drift of 0.4 away from it over 40: the sum was multiplied by 17
    b = 30
    params = SearchParams(b=b, a=1.0, filter_drift_x=0.4)
    p = np.full((b, b), 1e-12)
    p[0, 15] = 0.5
    tm = _map(params, p)
    before = math.fsum(tm.p.ravel())
    tm.predict(40.0)
    assert math.fsum(tm.p.ravel()) == pytest.approx(before, rel=1e-12, abs=0)
    kernel = _axis_kernel(b, 0.0, 0.4, 40.0)
    assert np.allclose(tm.p[:, 15], kernel @ p[:, 15], rtol=1e-10, atol=0)
    assert float(kernel[:, 0] @ np.arange(b)) == pytest.approx(16.0, abs=0.01)  # moved by 0.4 · 40 (a little less
    # at the far wall, which the spread of 3.9 cells reaches)


def test_a_normalised_map_stays_normalised_and_below_one():
    # one target's posterior: the prediction is the transport, renormalised (a no-op to rounding)
    params = preset("exact", b=20, filter_D=0.1, filter_drift_x=0.3, filter_drift_y=-0.45)
    posterior = TargetPosterior(params)
    before = posterior.p.copy()
    assert math.fsum(before.ravel()) == pytest.approx(1.0, abs=1e-14)
    posterior.predict(25.0)
    kx, ky = _axis_kernel(20, 0.1, 0.3, 25.0), _axis_kernel(20, 0.1, -0.45, 25.0)
    assert np.allclose(posterior.p, kx @ before @ ky.T, rtol=1e-11, atol=1e-300)
    assert math.fsum(posterior.p.ravel()) == pytest.approx(1.0, abs=1e-14)
    assert posterior.p.max() < 1.0 and posterior.p[-1, 0] > posterior.p[0, -1]


# --- (b) the filter's transition and the true walk's -----------------------------------------------------

B, D_WALK, SPEED, T_WALK, WALKS = 10, 0.5, 0.25, 6.0, 4000
"""A small sea, a cell Péclet number ``SPEED / D = 1/2``, a spread of ``sqrt(2 D t) ≈ 2.4`` cells."""


def _walk_histogram(params: SearchParams, start: tuple[int, int], times: np.ndarray, n: int, seed: int) -> np.ndarray:
    """The cells of ``n`` walks at the last of ``times``, ``(b, b)`` shares."""
    rng = np.random.default_rng(seed)
    counts = np.zeros((params.b, params.b))
    for _ in range(n):
        cell = TargetWalk(params, start, rng).advance(times)[-1]
        counts[cell[0], cell[1]] += 1
    return counts / n


def _gather_kernel(b: int, D: float, drift: float, dt: float) -> np.ndarray:
    """The rule before this fix: a cell gathered from its neighbours, a departure off the grid reflected onto
    it (``P[-1] = P[0]``): row-stochastic, not column-stochastic with a drift."""
    motion = axis_motion(b, D, drift, dt)
    return np.linalg.matrix_power(_sub_step(b, motion.weights[::-1]).T, motion.substeps)


@pytest.mark.parametrize(
    ("axis", "drift", "start"),
    [
        (0, -SPEED, (1, 0)),  # into the wall x = -1/2, from the cell next to the edge cell
        (0, SPEED, (1, 0)),  # away from it
        (1, SPEED, (0, B - 2)),  # into the wall y = b - 1/2
        (1, -SPEED, (0, B - 2)),  # away from it
    ],
)
def test_the_filters_transition_is_the_walks(axis, drift, start):
    drifts = {"drift_x": drift} if axis == 0 else {"drift_y": drift}
    walk_params = SearchParams(b=B, a=1.0, target_D=D_WALK, **{"target_" + k: v for k, v in drifts.items()})
    filter_params = SearchParams(b=B, a=1.0, filter_D=D_WALK, **{"filter_" + k: v for k, v in drifts.items()})
    delta = np.full((B, B), 1e-200)
    delta[start] = 0.5
    tm = _map(filter_params, delta)
    tm.predict(T_WALK)
    predicted = (tm.p - 1e-200) / 0.5
    assert math.fsum(predicted.ravel()) == pytest.approx(1.0, abs=1e-12)
    walks = _walk_histogram(walk_params, start, np.array([T_WALK]), WALKS, seed=11 + axis)
    mean, sd = _null_tv(predicted, WALKS, np.random.default_rng(5))
    distance = _tv(walks, predicted)
    assert distance < mean + 4.0 * sd, (distance, mean, sd)
    # the comparison has the power to see the rule this replaces (its wall makes or loses mass)
    ux, uy = (drift, 0.0) if axis == 0 else (0.0, drift)
    kx, ky = _gather_kernel(B, D_WALK, ux, T_WALK), _gather_kernel(B, D_WALK, uy, T_WALK)
    before = np.outer(kx[:, start[0]], ky[:, start[1]])
    assert _tv(walks, before) > mean + 10.0 * sd


def test_a_drift_without_diffusion_holds_the_target_and_the_map_at_the_wall():
    walk_params = SearchParams(b=B, a=1.0, target_drift_x=-0.3)
    walk = TargetWalk(walk_params, (3, 4), np.random.default_rng(0))
    cells = walk.advance(np.arange(1.0, 101.0))
    assert [x for _, x, _ in walk.track[-80:]] == [-0.5] * 80  # pushed against the wall, not bounced off it
    assert cells[-1].tolist() == [0, 4]
    p = np.full((B, B), 1e-12)
    p[3, 4] = 0.5
    tm = _map(SearchParams(b=B, a=1.0, filter_drift_x=-0.3), p)
    tm.predict(100.0)
    assert tm.p[0, 4] == pytest.approx(0.5, rel=1e-9)  # the whole mass in the edge cell, as the walk's


@pytest.mark.slow  # two histograms of 4000 walks and the null law of their distance: about 0.5 s
def test_the_walks_law_does_not_depend_on_when_it_is_sampled():
    # a drift into the wall over a step of 9 (a flight): one step or nine of the exact reflected motion
    params = SearchParams(b=B, a=1.0, target_D=0.5, target_drift_x=-0.5)
    one = _walk_histogram(params, (1, 5), np.array([9.0]), WALKS, seed=1).sum(axis=1)
    nine = _walk_histogram(params, (1, 5), np.arange(1.0, 10.0), WALKS, seed=2).sum(axis=1)
    pooled = (one + nine) / 2
    mean, sd = _null_tv(pooled, WALKS, np.random.default_rng(3))
    # two histograms of the same law differ by about twice one's error from it
    assert _tv(one, nine) < 2.0 * (mean + 4.0 * sd)
    # nearly the stationary law exp(u x / D) by t = 9: the edge cell holds about 1 - exp(-1) of the mass
    assert one[0] == pytest.approx(1.0 - math.exp(-1.0), abs=0.05)


def test_a_walk_without_drift_is_the_folded_motion_draw_for_draw():
    params = SearchParams(b=B, a=1.0, target_D=0.7)
    times = np.cumsum(np.random.default_rng(1).uniform(0.1, 5.0, 600))
    walk = TargetWalk(params, (0, B - 1), np.random.default_rng(4))
    walk.advance(times)
    normals = np.random.default_rng(4).standard_normal(2 * times.size)  # blocks of 256: the same stream
    x, y, now = 0.0, float(B - 1), 0.0
    for k, time in enumerate(times.tolist()):
        scale = math.sqrt(2.0 * 0.7 * (time - now))
        x, y, now = _reflect(x + scale * normals[2 * k], B), _reflect(y + scale * normals[2 * k + 1], B), time
        assert walk.track[k + 1] == (time, x, y)


# --- (c) a uniform map ----------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [1.0, 30.0])
def test_a_uniform_map_stays_uniform_without_drift(dt):
    b = 121
    params = SearchParams(b=b, a=1.0, filter_D=0.3)
    assert (axis_motion(b, 0.3, 0.0, dt).matrix is None) == (dt == 1.0)  # the stencil, then the matrix
    tm = _map(params, np.full((b, b), 0.5))
    tm.predict(dt)
    assert np.allclose(tm.p, 0.5, rtol=1e-13, atol=0)
    # a weighted mean of the cells: no cell above the maximum nor below the minimum
    tm = _map(params, np.random.default_rng(2).uniform(0.01, 0.98, (b, b)))
    top, bottom = tm.p.max(), tm.p.min()
    tm.predict(dt)
    assert tm.p.max() <= top * (1 + 1e-12) and tm.p.min() >= bottom * (1 - 1e-12)


@pytest.mark.parametrize("drift", [0.02, -0.15, 0.8])
def test_with_a_drift_a_uniform_map_keeps_its_mass_at_the_walls_and_gathers_downstream(drift):
    b, D = 30, 0.1
    params = SearchParams(b=b, a=1.0, filter_D=D, filter_drift_y=drift)
    tm = _map(params, np.full((b, b), 1e-3))
    total = math.fsum(tm.p.ravel())
    tm.predict(5.0)
    assert math.fsum(tm.p.ravel()) == pytest.approx(total, rel=1e-12, abs=0)
    row = tm.p[7]
    upstream, downstream = (row[0], row[-1]) if drift > 0 else (row[-1], row[0])
    assert upstream < 1e-3 < downstream  # the upstream wall empties, the downstream one fills
    assert np.allclose(tm.p, row[None, :], rtol=1e-13, atol=0)  # x has no motion: every row alike
    # long after, the lattice's stationary law at the walls: a ratio forward / back from each cell to the next
    for _ in range(400):
        tm.predict(50.0)
    assert math.fsum(tm.p.ravel()) == pytest.approx(total, rel=1e-11, abs=0)
    back, _, forward = axis_motion(b, D, drift, 50.0).weights
    row = tm.p[7]
    if back > 1e-12:
        seen = row[:-1] > 1e-10 * row.max()
        assert np.allclose((row[1:] / row[:-1])[seen], forward / back, rtol=1e-6)
    else:  # the drift outruns the diffusion: everything in the downstream edge cell
        assert tm.p[7, -1] == pytest.approx(b * 1e-3, rel=1e-9)
