"""The env's options for learning agents (envs.learning): spaces, masks, strict actions, checkers, rewards."""

from __future__ import annotations

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import envs
from comms.wire.bus import CommModel
from envs import ThreatSearchEnv
from envs.evaluation import baseline_results, comparison, learned_results
from envs.learning import CANDIDATE_FEATURES, CHANNELS, DIRECTIONS, FEATURES, reference_gain, scripted_choice
from swarm.actions import Fly, Scan, SurfaceMove
from swarm.gain import expected_gain
from swarm.params import SearchParams
from swarm.policies import exponential_lengths, jump_candidates
from swarm.world import World

SMALL = SearchParams(b=30, a=2.0, t_max=1500.0)
OPTIONS = [
    (observation, actions)
    for observation in ("dict", "egocentric", "flat")
    for actions in ("absolute", "relative", "candidates")
]


@pytest.mark.parametrize(
    ("n_drones", "observation", "actions"),
    [
        # every option for one drone and one for three in the quick tier, the team's others (0.2 to 0.4 s each)
        # in the slow tier
        pytest.param(n, observation, actions, marks=pytest.mark.slow)
        if n == 3 and (observation, actions) != ("dict", "candidates")
        else (n, observation, actions)
        for n in (1, 3)
        for observation, actions in OPTIONS
    ],
)
def test_parallel_api_on_every_option(observation, actions, n_drones):
    comm = CommModel(radius=15.0, latency=0.5) if n_drones > 1 else None
    env = ThreatSearchEnv(
        n_drones, SMALL, comm=comm, intents=comm is not None, observation=observation, actions=actions
    )
    parallel_api_test(env, num_cycles=300)


@pytest.mark.parametrize(("observation", "actions"), OPTIONS)
def test_gymnasium_and_sb3_checkers_on_every_option(observation, actions):
    sb3_check_env = pytest.importorskip("stable_baselines3.common.env_checker", reason="the extra 'rl'").check_env

    env = gymnasium.make("swarm/ThreatSearch-v0", params=SMALL, observation=observation, actions=actions)
    check_env(env.unwrapped)
    sb3_check_env(env.unwrapped, warn=False)


def test_aec_id_is_registered_and_passes_api_test():
    env = pettingzoo.make("aec", "swarm/threat_search-v0", n_drones=2, params=SMALL, actions="candidates")
    api_test(env, num_cycles=200)
    assert isinstance(env.unwrapped, ThreatSearchEnv)


def test_seeded_runs_repeat_with_candidates():
    parallel_seed_test(lambda: ThreatSearchEnv(3, SMALL, comm=CommModel(), observation="flat", actions="candidates"))


def test_egocentric_crop_is_centred_and_marks_the_edge():
    env = ThreatSearchEnv(params=SMALL, observation="egocentric", view_radius=4)
    obs, _ = env.reset(seed=3)
    crop = obs["drone_0"]["observation"]
    assert crop.shape == (len(CHANNELS), 9, 9) and crop.dtype == np.float32
    x, y = env.mission.drones[0].position
    on_grid = crop[CHANNELS.index("on_grid")]
    rows = [x + d for d in range(-4, 5)]
    cols = [y + d for d in range(-4, 5)]
    expected = np.array([[0 <= r < SMALL.b and 0 <= c < SMALL.b for c in cols] for r in rows], dtype=np.float32)
    assert np.array_equal(on_grid, expected)
    belief = crop[CHANNELS.index("belief")]
    assert belief[4, 4] == np.float32(env.mission.drones[0].threat_map.p[x, y])
    assert np.all(belief[on_grid == 0] == 0)


def test_own_belief_leaves_out_what_was_heard():
    comm = CommModel(radius=100.0)
    env = ThreatSearchEnv(2, SMALL, comm=comm, observation="egocentric", view_radius=29)
    obs, _ = env.reset(seed=5)
    starts = [d.position for d in env.mission.drones]
    for _ in range(40):
        obs, *_ = env.step({})  # every drone scans where it starts
    obs, *_ = env.step({"drone_0": Fly((14, 14)), "drone_1": Fly((15, 15))})  # leaving, each sends its scans
    while env.mission.drones[0].position != (14, 14) or env.mission.drones[1].position != (15, 15):
        obs, *_ = env.step({})
    crops = {agent: o["observation"] for agent, o in obs.items()}
    for i, agent in enumerate(env.possible_agents):
        tm = env.mission.drones[i].threat_map
        x, y = env.mission.drones[i].position
        own = 0.5 * (1.0 + np.tanh((tm.prior + tm.own) / 2.0))
        r = 29
        window = own[max(x - r, 0) : x + r + 1, max(y - r, 0) : y + r + 1]
        crop_own = crops[agent][CHANNELS.index("own_belief")]
        inside = crop_own[crops[agent][CHANNELS.index("on_grid")] == 1].reshape(window.shape)
        np.testing.assert_allclose(inside, window, rtol=1e-6, atol=1e-12)
        teammates = crops[agent][CHANNELS.index("teammates")]
        other = starts[1 - i]  # where its newest batch was scanned
        assert teammates[other[0] - x + r, other[1] - y + r] == 1.0 and teammates.sum() == 1.0
        assert not np.allclose(crop_own, crops[agent][CHANNELS.index("belief")])  # the other's scans are fused


def test_candidate_features_are_the_paper_strategys_candidates_and_gains():
    params = SearchParams(b=30, a=3.0)
    env = ThreatSearchEnv(params=params, observation="egocentric", actions="candidates")
    obs, _ = env.reset(seed=11)
    drone = env.mission.drones[0]
    expected = jump_candidates(
        np.random.default_rng(env.mission.sea.policy_seeds[0]),
        params,
        drone.position,
        exponential_lengths(params),
        params.A,
    )
    gains = expected_gain(drone.threat_map, expected) / reference_gain(params)
    order = np.argsort(-gains, kind="stable")
    held = env._candidates[0][1]
    assert np.array_equal(held, expected[order])  # the same draws, best first
    features = obs["drone_0"]["features"]
    per = features[len(FEATURES) :].reshape(params.A, len(CANDIDATE_FEATURES))
    np.testing.assert_allclose(per[:, 0], np.clip(gains[order], 0, 8), rtol=1e-5)
    assert np.all(np.diff(per[:, 0]) <= 0)
    np.testing.assert_allclose(per[:, 1:3], (expected[order] - np.asarray(drone.position)) / params.b, rtol=1e-6)
    # action 3 is the paper's greedy choice: the best candidate by eq. (4)
    best = expected[int(np.argmax(gains))]
    env.step({"drone_0": 3})
    assert env.mission.drones[0].last_action == Fly((int(best[0]), int(best[1])))


def test_candidates_are_held_while_the_drone_stays_and_redrawn_after_it_moves():
    env = ThreatSearchEnv(params=SMALL, actions="candidates", observation="flat")
    env.reset(seed=2)
    first = env._candidates[0][1].copy()
    env.step({"drone_0": 0})
    held = env._candidates[0][1].copy()
    assert sorted(map(tuple, held)) == sorted(map(tuple, first))  # the same draws, reordered by gain
    env.step({"drone_0": 3})
    assert env.mission.drones[0].position == tuple(int(v) for v in held[0])
    assert env._candidates[0][0] == env.mission.drones[0].position


@pytest.mark.slow  # 80 missions: about 0.4 s
def test_the_papers_strategy_through_the_candidate_actions_is_worlds():
    """A phase after a flight or a move, then the best candidate (action 3) or the suspect: the paper's rule in
    the candidate actions. Until a drone first moves to a suspect (where the env draws candidates and the
    paper's strategy does not), the mission is World's, draw for draw; over all 40 seeds the mean search
    time is World's within 25 %."""
    params = SearchParams(b=30, a=3.0)
    env = ThreatSearchEnv(params=params, observation="egocentric", actions="candidates")
    ours, papers, exact = [], [], 0
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            obs, *_ = env.step({"drone_0": scripted_choice(obs["drone_0"]["features"], params.zeta)})
        result = env.result()
        world = World(params, seed=result.seed, record=False).run()
        assert result.declared
        if world.drones[0].surface_moves == 0:
            exact += 1
            assert result.search_time == world.search_time and result.declared_cell == world.declared_cell
            assert result.drones[0].flights == world.drones[0].flights
        ours.append(result.search_time)
        papers.append(world.search_time)
    assert exact >= 10
    assert 0.8 < np.mean(ours) / np.mean(papers) < 1.25


def test_relative_actions_reach_their_cells():
    env = ThreatSearchEnv(params=SMALL, actions="relative")
    env.reset(seed=0)
    env.mission.drones[0].position = (10, 10)
    coding = env.coding
    assert coding.space.n == 1 + 8 + 8 * 3
    assert env.coding.decode("drone_0", 1 + DIRECTIONS.index((0, 1)), env._view(0, True)) == SurfaceMove((10, 11))
    far = 9 + 8 * 2 + DIRECTIONS.index((-1, 0))
    cell = env.coding.decode("drone_0", far, env._view(0, True)).cell
    assert cell == (10 - round(2 * SMALL.L0), 10)
    env.mission.drones[0].position = (0, 0)
    mask = env._infos({0})["drone_0"]["action_mask"]
    assert mask[0] == 1 and mask[1 + DIRECTIONS.index((-1, 0))] == 0 and mask[1 + DIRECTIONS.index((1, 1))] == 1
    assert env.coding.decode("drone_0", 1 + DIRECTIONS.index((-1, 0)), env._view(0, True)) == Scan(1)


def test_a_busy_drone_may_only_wait_and_its_actions_are_not_decisions():
    env = ThreatSearchEnv(4, SMALL, comm=CommModel(), observation="egocentric", actions="candidates")
    obs, infos = env.reset(seed=1)
    rng = np.random.default_rng(0)
    busy_seen = 0
    for _ in range(200):
        if not env.agents:
            break
        for agent in env.agents:
            mask = obs[agent]["action_mask"]
            assert "action_mask" not in infos[agent]  # one place for the mask: the observation's
            if infos[agent]["ready"]:
                i = env.agent_index[agent]
                moves = np.any(env._candidates[i][1] != np.asarray(env.mission.drones[i].position), axis=1)
                assert mask[:3].all() and np.array_equal(mask[3:], moves)
            else:
                busy_seen += 1
                assert mask[0] == 1 and mask[1:].sum() == 0
        ready_before = {a for a in env.agents if infos[a]["ready"]}
        decisions_before = {a: infos[a]["decisions"] for a in env.agents}
        actions = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, _, _, _, infos = env.step(actions)
        for agent in infos:
            assert infos[agent]["decisions"] == decisions_before[agent] + (agent in ready_before)
    assert busy_seen > 100


@pytest.mark.parametrize(
    ("actions", "bad", "match"),
    [
        ("absolute", np.array([0.7, 5, 5]), "not an integer action"),
        ("absolute", np.array([1.9, 5, 5]), "not an integer action"),
        ("absolute", np.array([3, 5, 5]), "outside the action space"),
        ("absolute", np.array([0, 5, 30]), "outside the action space"),
        ("absolute", np.array([0, 5]), "shape"),
        ("absolute", "scan", "not an action"),
        ("relative", 33, "outside the action space"),
        ("relative", -1, "outside the action space"),
        ("relative", 2.5, "not an integer action"),
        ("candidates", np.nan, "not an integer action"),
        ("candidates", True, "not an action"),
        ("candidates", 3 + SMALL.A, "outside the action space"),
    ],
)
def test_bad_actions_raise(actions, bad, match):
    env = ThreatSearchEnv(params=SMALL, actions=actions)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step({"drone_0": bad})


def test_integer_valued_floats_and_numpy_scalars_are_actions():
    env = ThreatSearchEnv(params=SMALL, actions="candidates")
    env.reset(seed=0)
    env.step({"drone_0": np.float32(0.0)})
    env.step({"drone_0": np.int64(0)})
    env.step({"drone_0": np.array([0])})
    assert env.mission.drones[0].log.scans == 3


def test_unknown_agents_raise():
    env = ThreatSearchEnv(2, SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="unknown agents"):
        env.step({"drone_0": np.array([0, 0, 0]), "drone_7": np.array([0, 0, 0])})


def test_a_busy_drones_action_is_checked_too():
    env = ThreatSearchEnv(2, SMALL, actions="relative")
    env.reset(seed=0)
    env.step({"drone_0": 9 + 8 * 2, "drone_1": 0})  # drone_0 flies, drone_1 scans and is ready first
    _, _, _, _, infos = env.step({"drone_1": 0})
    assert not infos["drone_0"]["ready"]
    with pytest.raises(ValueError, match="drone_0"):
        env.step({"drone_0": 99, "drone_1": 0})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"observation": "image"}, "observation"),
        ({"actions": "joystick"}, "actions"),
        ({"reward": "bits"}, "reward"),
        ({"view_radius": 0}, "view_radius"),
        ({"view_radius": 2.5}, "view_radius"),
        ({"flight_lengths": (5.0,)}, "flight_lengths"),
        ({"actions": "relative", "flight_lengths": (0.1,)}, "flight_lengths"),
        ({"actions": "relative", "flight_lengths": ()}, "flight_lengths"),
    ],
)
def test_bad_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ThreatSearchEnv(params=SMALL, **kwargs)


def test_time_reward_sums_to_correct_minus_search_time():
    params = SearchParams(b=30, a=3.0)
    env = ThreatSearchEnv(params=params, actions="candidates", reward="time")
    env.reset(seed=4)
    total = 0.0
    while env.agents:
        scans = env._scans_here[0]
        action = 2 if env.mission.drones[0].threat_map.max_probability() >= params.zeta else (1 if not scans else 3)
        _, rewards, *_ = env.step({"drone_0": action})
        total += rewards["drone_0"]
    result = env.result()
    assert result.declared
    assert total == pytest.approx(float(result.correct) - result.search_time / params.t_max, abs=1e-9)


def test_flat_observation_works_with_supersuit_and_sb3_vector_envs():
    ss = pytest.importorskip("supersuit", reason="the extra 'rl'")
    pytest.importorskip("stable_baselines3", reason="the extra 'rl'")

    env = ThreatSearchEnv(2, SMALL, comm=CommModel(), observation="flat", actions="candidates", reward="time")
    env = ss.pad_observations_v0(env)
    env = ss.flatten_v0(env)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    obs = vec.reset()
    assert obs.shape == (
        4,
        ThreatSearchEnv(1, SMALL, observation="flat", actions="candidates").observation_space("drone_0").shape[0],
    )
    for _ in range(50):
        obs, rewards, _, _ = vec.step(np.zeros(4, dtype=np.int64))
    assert obs.dtype == np.float32 and rewards.shape == (4,)
    vec.close()


def test_envs_registers_both_apis():
    assert "swarm/threat_search-v0" in pettingzoo.aec_registry
    assert "swarm/threat_search-v0" in pettingzoo.parallel_registry
    assert envs.ThreatSearchGymEnv is type(gymnasium.make("swarm/ThreatSearch-v0", actions="relative").unwrapped)


@pytest.mark.slow  # 60 missions: about 0.5 s
def test_evaluation_counts_failures_at_t_max_and_pairs_by_seed():
    params = SearchParams(b=30, a=3.0, t_max=40.0)
    seeds = range(30)
    env = ThreatSearchEnv(1, params, observation="flat", actions="candidates")

    def always_scan(observations, infos):
        return dict.fromkeys(observations, 0)

    scanning = learned_results(env, always_scan, seeds)
    paper = baseline_results(params, seeds, "intermittent")
    assert [r.seed for r in paper] == list(seeds)
    report = comparison(scanning, {"intermittent": paper}, params.t_max)
    found = [r.declared and r.correct for r in scanning]
    times = [r.search_time if ok else params.t_max for r, ok in zip(scanning, found)]
    assert report["learned"]["correct_rate"] == pytest.approx(np.mean(found))
    assert report["learned"]["mean_search_time"] == pytest.approx(np.mean(times))
    low, high = report["learned"]["correct_ci95"]
    assert low <= report["learned"]["correct_rate"] <= high
    paper_times = [r.search_time if r.declared and r.correct else params.t_max for r in paper]
    diff = report["intermittent"]["learned_minus_baseline_search_time"]
    assert diff == pytest.approx(np.mean(times) - np.mean(paper_times))
    assert diff > 0  # scanning where it starts is slower than the paper's strategy
    with pytest.raises(ValueError, match="other missions"):
        comparison(scanning, {"intermittent": paper[::-1]}, params.t_max)
