"""``phase_length="flux"``: a diffusion phase ended by the information-gain flux (swarm/flux.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comms.wire.bus import CommModel
from envs import ThreatSearchEnv, rollout
from swarm.actions import Fly, Observation, Scan, travel_time
from swarm.flux import best_phase, flux_decision, phase_gains
from swarm.gain import expected_gain, gain_resolution
from swarm.params import PHASE_LENGTHS, SearchParams
from swarm.policies import exponential_lengths, jump_candidates, make_policy
from swarm.reference import literal_gain, literal_update
from swarm.stats import mean_ci, paired_difference_ci
from swarm.threatmap import BeliefMap
from swarm.world import PAPER_TARGET, World

# windows that cover the 16 x 16 grid: eq. (4) over every cell, as swarm.reference computes it by hand
TINY = SearchParams(b=16, a=1.5, update_window=20.0, gain_window=20.0, phase_length="flux")
SMALL = SearchParams(b=30, a=2.0, t_max=1500.0, phase_length="flux")
NO_DETECTION = np.zeros((TINY.b, TINY.b), dtype=bool)


def hand_curve(p: np.ndarray, cell: tuple[int, int], scans: int) -> list[float]:
    """Eq. (4) over the whole grid for successive scans from ``cell``, each after the misses before it (eq. 2)."""
    gains = []
    for _ in range(scans):
        gains.append(literal_gain(TINY, p, cell))
        p = literal_update(TINY, p, cell, NO_DETECTION)
    return gains


def hand_rule(p: np.ndarray, position: tuple[int, int], destination: tuple[int, int], now: float) -> tuple[bool, float]:
    """The flux rule by hand: ``(stay, F_go)``; ``F_go`` maximised over every phase length that fits."""
    flight = math.dist(position, destination) * TINY.R0 / TINY.V0
    fit = math.floor((TINY.t_max - now - flight) / TINY.tau0 + 1e-9)
    curve = hand_curve(p, destination, min(fit, 400))
    go = max(sum(curve[:k]) / (flight + k * TINY.tau0) for k in range(1, len(curve) + 1))
    stay = literal_gain(TINY, p, position) / TINY.tau0
    return stay >= go, go


def cleared(where: tuple[int, int], radius: float, level: float = 1e-3, elsewhere: float = 0.5) -> np.ndarray:
    """A map at ``elsewhere`` but for a disc of ``radius`` cells around ``where`` at ``level``."""
    x, y = np.meshgrid(np.arange(TINY.b), np.arange(TINY.b), indexing="ij")
    return np.where(np.hypot(x - where[0], y - where[1]) <= radius, level, elsewhere)


def test_flux_is_a_phase_length():
    assert "flux" in PHASE_LENGTHS
    with pytest.raises(ValueError, match="phase_length"):
        SearchParams(phase_length="fluxx")


def test_the_gain_curve_is_eq4_after_successive_misses_by_hand():
    p = cleared((4, 4), 3.0, level=0.02, elsewhere=0.4)
    belief = BeliefMap(TINY, p)
    curve = phase_gains(belief, (9, 7), 12)
    np.testing.assert_allclose(curve, hand_curve(p, (9, 7), 12), rtol=1e-10)
    assert curve[0] == pytest.approx(float(expected_gain(belief, [(9, 7)])[0]), rel=1e-12)
    np.testing.assert_array_equal(belief.p, p)  # the map is read, not changed
    assert np.all(np.diff(curve) < 0)  # every miss leaves less to learn


def test_the_best_phase_maximises_gain_over_time():
    belief = BeliefMap(TINY, np.full((TINY.b, TINY.b), 0.5))
    curve = phase_gains(belief, (8, 8), 40)
    for travel in (0.0, 0.3, 1.0, 5.0):
        k, gain = best_phase(belief, (8, 8), travel, TINY.tau0, 40)
        rates = np.cumsum(curve) / (travel + np.arange(1, 41) * TINY.tau0)
        assert k == int(np.argmax(rates)) + 1 and gain == pytest.approx(float(np.cumsum(curve)[k - 1]), rel=1e-12)
    # longer flights make longer phases worth it (the marginal value theorem)
    lengths = [best_phase(belief, (8, 8), t, TINY.tau0, 40)[0] for t in (0.0, 1.0, 5.0, 20.0)]
    assert lengths == sorted(lengths) and lengths[0] == 1 and lengths[-1] > lengths[0]
    assert best_phase(belief, (8, 8), 1.0, TINY.tau0, 2)[0] <= 2  # bounded by the scans that fit
    assert best_phase(belief, (8, 8), 1.0, TINY.tau0, 0) == (0, 0.0)


@pytest.mark.parametrize(
    ("p", "stays"),
    [
        # fresh sea here, the destination's region already cleared: the next scan here is worth more
        (cleared((12, 12), 6.0), True),
        # cleared here, fresh sea at the destination: relocate
        (cleared((4, 4), 6.0), False),
    ],
)
def test_the_decision_is_the_hand_computation(p, stays):
    position, destination, now = (4, 4), (12, 12), 100.0
    decision = flux_decision(BeliefMap(TINY, p), position, destination, now, TINY)
    stay, go = hand_rule(p, position, destination, now)
    assert decision.stay is stay is stays
    assert decision.go_rate == pytest.approx(go, rel=1e-9)
    assert decision.stay_rate == pytest.approx(literal_gain(TINY, p, position) / TINY.tau0, rel=1e-9)
    assert decision.flight_time == travel_time(TINY, position, Fly(destination))
    assert decision.go_gain / (decision.flight_time + decision.go_scans * TINY.tau0) == pytest.approx(decision.go_rate)


@pytest.mark.parametrize("seed", range(6))
def test_the_policy_continues_above_the_relocation_rate_and_leaves_below(seed):
    # maps with a cleared patch somewhere: the policy's choice is the hand rule on the candidate it draws
    rng = np.random.default_rng(100 + seed)
    position = (int(rng.integers(3, 13)), int(rng.integers(3, 13)))
    p = cleared(
        (int(rng.integers(16)), int(rng.integers(16))), float(rng.uniform(2, 8)), elsewhere=rng.uniform(0.2, 0.5)
    )
    belief = BeliefMap(TINY, p)
    obs = Observation(position, 50.0, belief, Scan(1), None)
    action = make_policy("intermittent", TINY, np.random.default_rng(seed)).act(obs)
    options = jump_candidates(np.random.default_rng(seed), TINY, position, exponential_lengths(TINY), TINY.A)
    gains = [literal_gain(TINY, p, (int(c[0]), int(c[1]))) for c in options]
    best = options[int(np.argmax(gains))]
    destination = (int(best[0]), int(best[1]))
    stay, _ = hand_rule(p, position, destination, 50.0)
    assert action == (Scan(1) if stay else Fly(destination))


def test_a_stay_of_several_scans_draws_its_options_once():
    # slow flights (V0 = 0.5): relocating costs more than a scan, so the drone stays a few scans
    params = TINY.with_(V0=0.5)
    p = cleared((12, 12), 5.0)
    policy = make_policy("intermittent", params, np.random.default_rng(3))
    belief = BeliefMap(TINY, p)
    position, time, actions = (3, 3), 0.0, []
    state_before = policy.rng.bit_generator.state
    for _ in range(30):
        action = policy.act(Observation(position, time, belief, Scan(1), None))
        actions.append(action)
        if not isinstance(action, Scan):
            break
        belief.set_probabilities(literal_update(TINY, belief.p.copy(), position, NO_DETECTION))
        time += TINY.tau0
    assert isinstance(actions[0], Scan) and isinstance(actions[-1], Fly) and len(actions) > 2
    # one draw of candidates for the whole stay: the generator moved as one relocation moves it
    replay = np.random.default_rng(3)
    replay.bit_generator.state = state_before
    jump_candidates(replay, params, position, exponential_lengths(params), params.A)
    assert replay.bit_generator.state == policy.rng.bit_generator.state


def test_no_information_anywhere_relocates_rather_than_scans_forever():
    p = np.full((TINY.b, TINY.b), 0.0)
    decision = flux_decision(BeliefMap(TINY, p), (4, 4), (10, 10), 0.0, TINY)
    assert not decision.stay and abs(decision.stay_rate) < gain_resolution(BeliefMap(TINY, p))


def test_a_relocation_that_cannot_end_before_t_max_delivers_nothing():
    p = cleared((4, 4), 4.0)
    flight = travel_time(TINY, (4, 4), Fly((12, 12)))
    late = flux_decision(BeliefMap(TINY, p), (4, 4), (12, 12), TINY.t_max - flight / 2, TINY)
    assert late.go_scans == 0 and late.go_rate == 0.0 and late.stay
    early = flux_decision(BeliefMap(TINY, p), (4, 4), (12, 12), 10.0, TINY)
    assert early.go_scans >= 1 and not early.stay


@pytest.mark.parametrize("policy", ["intermittent", "random", "levy", "sweep"])
@pytest.mark.parametrize("t_max", [15.0, 60.0])
def test_flux_phases_are_single_scans_within_the_budget(policy, t_max):
    params = SMALL.with_(t_max=t_max)
    for seed in range(3):
        result = World(params, seed=seed, policy=policy, target=(25, 25)).run()
        log = result.drones[0]
        assert log.time_scanning + log.time_flying + log.time_surface <= t_max + 1e-9
        assert result.search_time <= t_max
        times = [t for t, *_ in log.path]
        assert max(times) <= t_max + 1e-9
        # one path point per scan: every Scan was Scan(1)
        assert sum(kind == "scan" for *_, kind in log.path) == log.scans


@pytest.mark.parametrize("policy", ["intermittent", "random", "levy", "sweep"])
@pytest.mark.slow
def test_flux_runs_find_the_target_and_are_seeded(policy):
    first = World(SMALL, seed=4, policy=policy).run()
    again = World(SMALL, seed=4, policy=policy).run()
    assert first.row() == again.row() and first.drones[0].path == again.drones[0].path
    assert first.declared or policy == "random"  # Bénichou's blind search may run out of time
    assert World(SMALL, seed=5, policy=policy).run().row() != first.row()


def test_flux_phases_are_several_scans_at_fresh_cells():
    result = World(SearchParams(phase_length="flux"), seed=2, target=PAPER_TARGET).run()
    log = result.drones[0]
    assert result.declared and log.flights > 3
    assert 1.0 < log.scans / (log.flights + log.surface_moves + 1) < 10.0


def test_fixed_and_exponential_phases_are_unchanged():
    # the draws and missions of the p* phases: one relocation draw per phase, Scan(round(n))
    for length in ("fixed", "exponential"):
        params = SMALL.with_(phase_length=length)
        result = World(params, seed=1).run()
        scans = [t for t, *_, kind in result.drones[0].path if kind == "scan"]
        assert len(scans) < result.drones[0].scans  # batched phases: fewer path points than scans
    assert make_policy("intermittent", SMALL.with_(phase_length="fixed"), np.random.default_rng(0)).act(
        Observation((5, 5), 0.0, BeliefMap(SMALL), None, None)
    ) == Scan(round(SMALL.n))


@pytest.mark.parametrize("seed", range(4))
def test_one_flux_drone_through_the_env_is_world(seed):
    params = SearchParams(phase_length="flux")
    env = ThreatSearchEnv(params=params, target=PAPER_TARGET)
    world = World(params, seed=seed, target=PAPER_TARGET, record=False).run()
    for whole_phases in (True, False):
        ours = rollout(env, seed=seed, whole_phases=whole_phases)
        assert ours.search_time == world.search_time
        assert ours.declared_cell == world.declared_cell
        assert ours.drones[0].scans == world.drones[0].scans
        assert ours.drones[0].flights == world.drones[0].flights


def test_flux_drones_without_links_through_the_env_are_world():
    for seed in range(2):
        world = World(SMALL, seed=seed, n_drones=3, record=False).run()
        ours = rollout(ThreatSearchEnv(n_drones=3, params=SMALL), seed=seed)
        assert ours.search_time == world.search_time and ours.declared_cell == world.declared_cell
        assert [d.scans for d in ours.drones] == [d.scans for d in world.drones]
        assert [d.flights for d in ours.drones] == [d.flights for d in world.drones]


@pytest.mark.parametrize(
    ("comm", "intents"),
    # the lossy links' missions (about 0.35 s) in the slow tier
    [(CommModel(), True), pytest.param(CommModel(radius=15.0, loss=0.2), False, marks=pytest.mark.slow)],
)
def test_flux_teams_whole_phases_and_scan_by_scan_are_the_same_missions(comm, intents):
    env = ThreatSearchEnv(n_drones=3, params=SMALL, comm=comm, intents=intents)
    for seed in range(2):
        whole = rollout(env, seed=seed, whole_phases=True)
        by_scan = rollout(env, seed=seed, whole_phases=False)
        assert whole.search_time == by_scan.search_time and whole.declared_cell == by_scan.declared_cell
        assert [d.scans for d in whole.drones] == [d.scans for d in by_scan.drones]


def test_paired_difference_ci_is_the_interval_of_the_differences():
    rng = np.random.default_rng(0)
    difficulty = rng.exponential(100.0, size=400)
    slow = difficulty * 1.2 + rng.normal(0.0, 5.0, 400)
    fast = difficulty + rng.normal(0.0, 5.0, 400)
    ci = paired_difference_ci(slow, fast)
    assert ci == mean_ci(slow - fast) and ci.n == 400
    assert ci.low < float(np.mean(slow) - np.mean(fast)) < ci.high and ci.low > 0
    unpaired = paired_difference_ci(slow, rng.permutation(fast))
    assert unpaired.half_width > 3 * ci.half_width  # pairing removes what both share
    with pytest.raises(ValueError, match="paired"):
        paired_difference_ci(slow, fast[:-1])
