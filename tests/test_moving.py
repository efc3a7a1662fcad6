"""Moving targets (issue 11, the model layer): the parameters, the true walk, the filter's prediction."""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from dataclasses import fields

import numpy as np
import pytest

from swarm.actions import Fly
from swarm.cli.options import add_param_options, param_flags, params_from_args
from swarm.gain import expected_gain
from swarm.params import MOTION_FIELDS, SearchParams
from swarm.sea import TargetWalk, _reflect, walk_seed
from swarm.sensor import Sensor, SensorStreams
from swarm.threatmap import BeliefMap, ThreatMap, _stencil, axis_motion, entropy_nats, probability
from swarm.world import Mission, World

MOVING = SearchParams(b=40, t_max=1500.0, target_D=0.05)
"""A small sea with a diffusing target (the static filter's setting; with_(filter_D=...) for the others)."""

# search_time, declared_cell of World(SearchParams(), seed=s).run() (random target and start), computed
# with the code before moving targets existed: a static mission must draw and decide exactly the same.
PINNED = {
    0: (211.77985372738732, (80, 94)),
    1: (340.56863511912303, (1, 69)),
    2: (660.6448485154989, (24, 93)),
    3: (292.79720844209686, (63, 54)),
    4: (753.7260010334911, (24, 90)),
    5: (459.1651141931809, (22, 40)),
    6: (130.4958615807203, (18, 80)),
    7: (160.7365222445559, (30, 79)),
}
DEFAULT_FINGERPRINT = 459031901
"""SearchParams().fingerprint() before the motion fields existed (the wire and recordings carry it)."""


# --- parameters ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"target_D": -0.01}, "target_D"),
        ({"filter_D": -1.0}, "filter_D"),
        ({"target_D": math.inf}, "target_D"),
        ({"filter_D": math.nan}, "filter_D"),
        ({"target_drift_x": math.nan}, "target_drift_x"),
        ({"target_drift_y": -math.inf}, "target_drift_y"),
        ({"filter_drift_x": math.inf}, "filter_drift_x"),
        ({"filter_drift_y": "0.1"}, "filter_drift_y"),
        ({"target_D": True}, "target_D"),
    ],
)
def test_motion_fields_are_validated(changes, field):
    with pytest.raises(ValueError, match=rf"^{field}="):
        SearchParams(**changes)


def test_negative_drifts_and_zero_are_valid():
    p = SearchParams(target_drift_x=-0.3, filter_drift_y=2, target_D=0)
    assert p.filter_drift_y == 2.0 and isinstance(p.filter_drift_y, float)
    assert p.target_moves and p.filter_moves
    assert not SearchParams().target_moves and not SearchParams().filter_moves


def test_fingerprint_and_dict_unchanged_at_defaults():
    default = SearchParams()
    assert default.fingerprint() == DEFAULT_FINGERPRINT
    assert not set(MOTION_FIELDS) & set(default.to_dict())
    # the documented recipe (docs/wire.md): SHA-256 of the compact sorted JSON of to_dict()
    text = json.dumps(default.to_dict(), sort_keys=True, separators=(",", ":"))
    assert int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little") == DEFAULT_FINGERPRINT
    assert SearchParams(filter_drift_x=-0.0).fingerprint() == DEFAULT_FINGERPRINT


@pytest.mark.parametrize("name", MOTION_FIELDS)
def test_a_motion_field_enters_the_fingerprint_when_set(name):
    moved = SearchParams(**{name: 0.05})
    assert moved.fingerprint() != DEFAULT_FINGERPRINT
    assert moved.to_dict()[name] == 0.05
    assert SearchParams(**json.loads(json.dumps(moved.to_dict()))) == moved
    others = {SearchParams(**{other: 0.05}).fingerprint() for other in MOTION_FIELDS}
    assert len(others) == len(MOTION_FIELDS)


def _parse(*argv: str) -> SearchParams:
    parser = argparse.ArgumentParser()
    add_param_options(parser)
    return params_from_args(parser.parse_args(list(argv)))


def test_options_of_the_motion_fields():
    p = _parse("--target-D", "0.05", "--filter-D", "0.04", "--target-drift", "0.01,0", "--filter-drift", "0.02,-0.03")
    assert (p.target_D, p.filter_D, p.target_drift_x, p.target_drift_y) == (0.05, 0.04, 0.01, 0.0)
    assert (p.filter_drift_x, p.filter_drift_y) == (0.02, -0.03)
    assert _parse("--target-drift", "1e-3,2").target_drift_y == 2.0
    # another process is given the same parameters (launch, monitor), a drift as its one option
    flags = param_flags(p)
    assert _parse(*flags) == p
    assert "--target-drift=0.01,0.0" in flags and "--filter-drift=0.02,-0.03" in flags
    backwards = SearchParams(target_drift_x=-0.25, target_drift_y=1e-3)
    assert param_flags(backwards) == ["--target-drift=-0.25,0.001"]
    assert _parse(*param_flags(backwards)) == backwards
    # a drift has one spelling: VX,VY
    for gone in ("--target-drift-x", "--target-drift-y", "--filter-drift-x", "--filter-drift-y"):
        with pytest.raises(SystemExit):
            _parse(gone, "0.2")
    with pytest.raises(ValueError, match=r"^--filter-D: filter_D=-0.1 is out of range"):
        _parse("--filter-D", "-0.1")


# --- a static mission is what it was ------------------------------------------------------------


@pytest.mark.parametrize("seed", sorted(PINNED))
def test_static_missions_are_bit_for_bit_unchanged(seed):
    result = World(SearchParams(), seed=seed).run()
    assert (result.search_time, result.declared_cell) == PINNED[seed]
    assert result.correct and result.target == result.declared_cell
    assert result.target_track is None


def test_the_walk_seed_is_new_and_independent_of_the_team():
    root = np.random.SeedSequence(5)
    scenario, *drones = root.spawn(3)
    seed = walk_seed(5)
    assert seed.spawn_key == (0, 0)
    existing = {tuple(s.generate_state(4)) for s in (scenario, *drones, *drones[0].spawn(2))}
    assert tuple(seed.generate_state(4)) not in existing


# --- the true walk --------------------------------------------------------------------------------


def _walks(params: SearchParams, start: tuple[int, int], times: np.ndarray, n: int) -> np.ndarray:
    """Positions ``(n, len(times), 2)`` of ``n`` independent walks."""
    out = np.empty((n, times.size, 2))
    for i in range(n):
        walk = TargetWalk(params, start, np.random.default_rng(1000 + i))
        walk.advance(times)
        out[i] = [point[1:] for point in walk.track[1:]]
    return out


@pytest.mark.slow  # 2000 walks of 20 steps and 2000 of one: about 0.5 s
def test_the_walks_variance_is_2Dt_and_its_mean_the_drift():
    params = SearchParams(b=400, target_D=0.5, target_drift_x=0.3, target_drift_y=-0.2)
    t = 20.0
    end = _walks(params, (200, 200), np.arange(1.0, t + 1.0), 2000)[:, -1]  # 20 steps of 1: far from the edges
    assert end.var(axis=0) == pytest.approx([2 * 0.5 * t, 2 * 0.5 * t], rel=0.12)
    assert end.mean(axis=0) - 200 == pytest.approx([0.3 * t, -0.2 * t], abs=0.5)
    # one step of 20 has the same law
    single = _walks(params, (200, 200), np.array([t]), 2000)[:, -1]
    assert single.var(axis=0) == pytest.approx([2 * 0.5 * t, 2 * 0.5 * t], rel=0.12)


def test_reflection_keeps_the_walk_on_the_grid():
    params = SearchParams(b=5, a=1.0, target_D=3.0, target_drift_x=2.0, target_drift_y=-7.0)
    walk = TargetWalk(params, (2, 2), np.random.default_rng(3))
    cells = walk.advance(np.arange(1.0, 2001.0))
    xy = np.array([point[1:] for point in walk.track])
    assert xy.min() >= -0.5 and xy.max() <= 4.5
    assert cells.min() == 0 and cells.max() == 4
    # mirrors at the outer edges of the edge cells, folded as often as needed
    assert _reflect(-0.7, 5) == pytest.approx(-0.3)
    assert _reflect(5.0, 5) == pytest.approx(4.0)
    assert _reflect(4.5 + 10.25, 5) == pytest.approx(4.25)  # off by 10.25: mirrored at 4.5, -0.5, 4.5
    assert _reflect(1.25, 5) == 1.25


def test_the_walk_does_not_depend_on_how_it_is_advanced():
    params = MOVING.with_(target_drift_x=0.1)
    times = np.arange(1.0, 31.0)
    at_once = TargetWalk(params, (20, 20), np.random.default_rng(9))
    at_once.advance(times)
    in_steps = TargetWalk(params, (20, 20), np.random.default_rng(9))
    for chunk in np.split(times, [1, 7, 8, 20]):
        in_steps.advance(chunk)
    assert at_once.track == in_steps.track
    # the cell at an earlier time is the one the sensor saw then
    time, x, y = at_once.track[10]
    assert at_once.cell_at(time + 0.5) == (math.floor(x + 0.5), math.floor(y + 0.5))


def test_the_sensor_sees_each_scans_target_cell():
    params = SearchParams(b=40, a=2.0)
    cells = np.array([[20, 20], [21, 20], [25, 30], [20, 19], [3, 3]])
    together = Sensor(params).sample(SensorStreams.from_seed(4), (20, 20), cells, len(cells))
    streams = SensorStreams.from_seed(4)
    one_by_one = [Sensor(params).sample(streams, (20, 20), cells[k : k + 1], 1) for k in range(len(cells))]
    assert np.array_equal(together.cells, np.concatenate([r.cells for r in one_by_one]))
    assert together.scan.tolist() == [k for k, r in enumerate(one_by_one) for _ in r.scan]


# --- the filter's prediction ------------------------------------------------------------------------


def _map_of(params: SearchParams, p: np.ndarray) -> ThreatMap:
    tm = ThreatMap(params)
    tm.add_evidence((slice(None), slice(None)), np.log(p) - np.log1p(-p))
    return tm


def _blob(b: int, centre: tuple[int, int], mass: float = 0.4, floor: float = 1e-9) -> np.ndarray:
    p = np.full((b, b), floor)
    p[centre] = mass
    return p


def test_prediction_by_hand_on_a_small_map():
    params = SearchParams(b=7, a=1.0, filter_D=0.05)
    tm = _map_of(params, _blob(7, (3, 3), floor=1e-12))
    tm.predict(1.0)
    # per axis: variance 2 D dt = 0.1 over the neighbours, 0.05 each way, 0.9 staying
    assert tm.p[3, 3] == pytest.approx(0.4 * 0.9 * 0.9, rel=1e-9)
    assert [tm.p[2, 3], tm.p[4, 3], tm.p[3, 2]] == pytest.approx([0.4 * 0.9 * 0.05] * 3, rel=1e-9)
    assert tm.p[2, 2] == pytest.approx(0.4 * 0.05 * 0.05, rel=1e-9)
    assert tm.p[1, 3] == pytest.approx(1e-12, rel=1e-6)
    # the map's invariants: log-odds of the predicted P, the zero border of the gain, the entropy
    assert np.allclose(probability(tm.logodds), tm.p, rtol=1e-12, atol=0)
    assert tm.padded_probabilities.sum() == pytest.approx(tm.p.sum(), rel=1e-15)
    assert tm.entropy() == pytest.approx(float(entropy_nats(tm.logodds).mean()) / math.log(2), rel=1e-12)


def _moments(p: np.ndarray, floor: float) -> tuple[float, np.ndarray, np.ndarray]:
    w = p - floor
    x = np.indices(p.shape).reshape(2, -1).astype(float)
    total = w.sum()
    mean = (x * w.reshape(-1)).sum(axis=1) / total
    var = ((x - mean[:, None]) ** 2 * w.reshape(-1)).sum(axis=1) / total
    return total, mean, var


@pytest.mark.parametrize(
    ("D", "vx", "vy", "dt"), [(0.05, 0.0, 0.0, 1.0), (0.05, 0.05, -0.08, 1.0), (0.3, 0.2, 0.1, 7.5)]
)
def test_prediction_conserves_spreads_and_shifts_a_blob(D, vx, vy, dt):
    # a floor far below the blob: with a drift the floor's own mass moves too (towards a wall), by 1e-30 here
    b, floor = 61, 1e-30
    params = SearchParams(b=b, filter_D=D, filter_drift_x=vx, filter_drift_y=vy)
    tm = _map_of(params, _blob(b, (30, 30), floor=floor))
    before, mean0, var0 = _moments(tm.p, floor)
    tm.predict(dt)
    after, mean1, var1 = _moments(tm.p, floor)
    assert after == pytest.approx(before, rel=1e-12)  # away from the edges the sum is kept
    assert mean1 - mean0 == pytest.approx([vx * dt, vy * dt], abs=1e-9)
    assert var1 - var0 == pytest.approx([2 * D * dt, 2 * D * dt], rel=1e-9)


def test_predictions_compose_in_mean_and_variance():
    b, floor = 61, 1e-12
    params = SearchParams(b=b, filter_D=0.05, filter_drift_x=0.02, filter_step=1.0)
    floor = 1e-30
    tm = _map_of(params, _blob(b, (30, 30), floor=floor))
    for k in range(1, 11):
        tm.predict_to(float(k))
    assert tm.time == 10.0
    _, mean, var = _moments(tm.p, floor)
    assert mean == pytest.approx([30.2, 30.0], abs=1e-9)
    assert var == pytest.approx([1.0, 1.0], rel=1e-9)


def test_a_drift_beyond_the_diffusion_spreads_the_least_a_cell_map_can():
    motion = axis_motion(50, 0.0, 0.25, 1.0)
    assert motion.weights == pytest.approx((0.0, 0.75, 0.25))  # a quarter-cell shift, interpolated
    assert axis_motion(50, 0.0, 1.0, 1.0).substeps == 2


def test_prediction_is_the_identity_for_a_static_filter():
    params = SearchParams(b=20, a=1.0)
    tm = _map_of(params, np.random.default_rng(0).uniform(0.01, 0.9, (20, 20)))
    p, logodds = tm.p.copy(), tm.logodds.copy()
    tm.predict(5.0)
    tm.predict_to(12.0)
    assert np.array_equal(tm.p, p) and np.array_equal(tm.logodds, logodds)
    assert tm.time == 12.0


def test_diffusion_never_raises_a_cell_above_the_maximum_and_a_drift_gathers_mass_downstream():
    # without drift a prediction is a weighted mean (symmetric transport); with one, the mass is carried to the
    # downstream walls and kept there, as the true walk's (tests/test_drift.py compares the two)
    rng = np.random.default_rng(2)
    diffusing = SearchParams(b=30, a=1.0, filter_D=0.3)
    tm = _map_of(diffusing, rng.uniform(0.01, 0.98, (30, 30)))
    top, bottom = tm.p.max(), tm.p.min()
    tm.predict(25.0)
    assert tm.p.max() <= top * (1 + 1e-12) and tm.p.min() >= bottom * (1 - 1e-12)
    drifting = SearchParams(b=30, a=1.0, filter_D=0.01, filter_drift_x=0.4, filter_drift_y=-0.3)
    tm = _map_of(drifting, np.full((30, 30), 1e-4))
    tm.predict(40.0)
    assert tm.p.sum() == pytest.approx(0.09, rel=1e-12)
    assert tm.argmax()[0] == 29 and tm.argmax()[1] == 0 and tm.p.max() > 1e-3


def test_pure_diffusion_conserves_the_sum_at_the_edges_too():
    params = SearchParams(b=12, a=1.0, filter_D=0.4)
    tm = _map_of(params, _blob(12, (0, 11), floor=1e-12))
    before = tm.p.sum()
    tm.predict(3.0)
    assert tm.p.sum() == pytest.approx(before, rel=1e-12)


@pytest.mark.parametrize("b", [5, 40, 100])
def test_the_stencil_and_the_matrix_are_one_operator(b):
    rng = np.random.default_rng(b)
    source = rng.random((b, b))
    for D, v, dt in [(0.05, 0.0, 1.0), (0.05, 0.3, 1.0), (0.2, -0.1, 6.0), (0.0, 0.7, 3.0)]:
        motion = axis_motion(b, D, v, dt)
        back, stay, forward = motion.weights
        # cell i gathers forward from i-1, stay from itself, back from i+1; a move across a wall stays in its cell
        step = np.zeros((b, b))
        cells = np.arange(b)
        step[cells[1:], cells[:-1]] += forward
        step[cells, cells] += stay
        step[cells[:-1], cells[1:]] += back
        step[0, 0] += back
        step[b - 1, b - 1] += forward
        matrix = np.linalg.matrix_power(step, motion.substeps)
        if motion.matrix is not None:
            assert np.allclose(motion.matrix, matrix, rtol=1e-12, atol=1e-15)
        for axis in (0, 1):
            moved, out, spare = source.copy(), np.empty((b, b)), np.empty((b, b))
            for _ in range(motion.substeps):
                _stencil(moved, out, spare, motion.weights, axis)
                moved, out = out, moved
            expected = matrix @ source if axis == 0 else source @ matrix.T
            assert np.allclose(moved, expected, rtol=1e-12, atol=1e-15)


def test_the_expected_gain_reads_the_predicted_map():
    params = SearchParams(b=40, a=2.0, filter_D=0.2)
    tm = ThreatMap(params)
    tm.integrate((20, 20), 6, Sensor(params).sample(SensorStreams.from_seed(1), (20, 20), None, 6))
    cells = np.array([[20, 20], [24, 18], [5, 5]])
    before = expected_gain(tm, cells)
    tm.predict(10.0)
    after = expected_gain(tm, cells)
    assert after == pytest.approx(expected_gain(BeliefMap(params, tm.p.copy()), cells), rel=1e-12)
    assert after[0] > before[0]  # the cleared disc refills: scanning it again is worth more


# --- moving missions ----------------------------------------------------------------------------------


def test_moving_missions_are_reproducible():
    params = MOVING.with_(filter_D=0.05, target_drift_y=0.01)
    a, b = World(params, seed=3).run(), World(params, seed=3).run()
    assert a.row() == b.row()
    assert a.target_track == b.target_track and a.target_track is not None
    assert a.drones[0].path == b.drones[0].path
    assert World(params, seed=4).run().target_track != a.target_track


def test_the_target_moves_and_the_declaration_is_judged_where_it_is():
    params = MOVING.with_(filter_D=0.05)
    judged = 0
    for seed in range(6):
        result = World(params, seed=seed, record=False).run()
        track = result.target_track
        assert track is not None and track[0][0] == 0.0
        assert len({(round(x), round(y)) for _, x, y in track}) > 1
        if result.declared:
            _, x, y = max((point for point in track if point[0] <= result.search_time), key=lambda q: q[0])
            assert result.target == (math.floor(x + 0.5), math.floor(y + 0.5))
            assert result.correct == (result.declared_cell == result.target)
            judged += 1
    assert judged >= 4


def test_batched_and_single_scans_agree_for_a_moving_filter():
    params = MOVING.with_(filter_D=0.05)
    rows = []
    for batch in (True, False):
        world = World(params, seed=2, record=False)
        world.mission.batch_scans = batch
        rows.append(world.run().row())
    assert rows[0]["declared_x"] == rows[1]["declared_x"] and rows[0]["declared_y"] == rows[1]["declared_y"]
    assert rows[0]["scans"] == rows[1]["scans"]
    assert rows[0]["search_time"] == pytest.approx(rows[1]["search_time"], rel=1e-12)


def test_the_map_is_predicted_over_a_flight_in_whole_steps():
    params = MOVING.with_(filter_D=0.05, filter_step=0.5)
    mission = Mission(params, seed=1, starts=[(5, 5)])
    mission.submit(0, Fly((30, 30)))
    mission.advance()
    tm = mission.drones[0].threat_map
    assert mission.time == pytest.approx(25 * math.sqrt(2) / params.V0)
    assert tm.time == 1.5  # three steps of 0.5 of the flight's 1.77
    assert np.allclose(tm.p, 0.5)  # nothing seen yet: the uniform map stays uniform


def test_the_default_step_is_one_stencil_sub_step_and_the_map_follows_in_whole_steps():
    params = SearchParams(b=40, filter_D=0.05)
    assert params.prediction_step == 5.0 == 1 / (4 * 0.05)
    assert axis_motion(40, 0.05, 0.0, params.prediction_step).substeps == 1
    assert axis_motion(40, 0.05, 0.0, 1.001 * params.prediction_step).substeps == 2
    drifting = params.with_(filter_drift_x=0.1, filter_drift_y=-0.02)
    step = drifting.prediction_step
    assert 2 * 0.05 * step + (0.1 * step) ** 2 == pytest.approx(0.5)
    assert [axis_motion(40, 0.05, v, step).substeps for v in (0.1, -0.02)] == [1, 1]
    assert SearchParams(filter_drift_y=0.25).prediction_step == 2.0  # a drift alone: half a cell a step
    assert SearchParams().prediction_step == math.inf
    tm = ThreatMap(params)
    for time, expected, due in ((4.9, 0.0, False), (5.0, 5.0, True), (12.0, 10.0, True), (14.99, 10.0, False)):
        assert tm.prediction_due(time) is due
        tm.predict_to(time)
        assert tm.time == expected
    # a step's worth of rounding in a phase's scan times (k * tau0) does not lose a step
    tm.predict_to(10.0 + 5 * (1.0 - 1e-12))
    assert tm.time == 15.0


@pytest.mark.slow
def test_the_predicting_filter_beats_the_static_one_on_a_moving_target():
    def successes(params: SearchParams) -> tuple[int, float]:
        results = [World(params, seed=seed, record=False).run() for seed in range(60)]
        return sum(r.correct for r in results), float(np.mean([r.search_time for r in results]))

    static, static_time = successes(MOVING)
    predicting, predicting_time = successes(MOVING.with_(filter_D=0.05))
    assert predicting > static
    assert predicting_time < static_time


def test_every_motion_field_has_an_option_and_help():
    parser = argparse.ArgumentParser()
    add_param_options(parser)
    text = parser.format_help()
    for f in fields(SearchParams):
        if f.name in MOTION_FIELDS and "drift" not in f.name:
            assert "--" + f.name.replace("_", "-") in text
    # a drift's two fields are one option
    assert "--target-drift VX,VY" in text and "--filter-drift VX,VY" in text
    assert "--target-drift-x" not in text and "--filter-drift-y" not in text


@pytest.mark.parametrize("n_drones", [1, pytest.param(3, marks=pytest.mark.slow)])  # 3 drones: about 0.4 s
def test_pettingzoo_api_with_a_moving_target_and_a_predicting_filter(n_drones):
    from pettingzoo.test import parallel_api_test

    from comms.wire.bus import CommModel
    from envs import ThreatSearchEnv

    params = SearchParams(b=30, a=2.0, t_max=300.0, target_D=0.2, filter_D=0.2, target_drift_x=0.05)
    env = ThreatSearchEnv(
        n_drones, params, comm=CommModel() if n_drones > 1 else None, observation="egocentric", actions="candidates"
    )
    parallel_api_test(env, num_cycles=300)
    env.reset(seed=3)
    start = env.state()[0].copy()
    while env.agents:
        env.step({a: 1 for a in env.agents})
    assert env.mission.walk is not None and len(env.mission.walk.track) > 10
    assert env.state()[0].sum() == 1.0 and not np.array_equal(env.state()[0], start)  # the target moved
