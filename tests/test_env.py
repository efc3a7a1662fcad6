"""The PettingZoo and Gymnasium environments: API conformance, determinism, fidelity to World."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import max_cycles_test, parallel_api_test, parallel_seed_test, render_test, state_test
from pettingzoo.utils.conversions import parallel_to_aec

import envs
from comms.wire.bus import CommModel
from envs import ThreatSearchEnv, rollout
from envs import threat_search as threat_search_module
from swarm.actions import Fly, Scan, SurfaceMove
from swarm.fusion import centralised_logodds
from swarm.params import SearchParams
from swarm.world import PAPER_TARGET, World

SMALL = SearchParams(b=30, a=2.0, t_max=1500.0)


@pytest.mark.parametrize("n_drones", [1, 4])
@pytest.mark.parametrize("comm", [None, CommModel(radius=15.0, loss=0.2, latency=0.5, relay=True)])
def test_parallel_api(n_drones, comm):
    parallel_api_test(ThreatSearchEnv(n_drones=n_drones, params=SMALL, comm=comm), num_cycles=1000)


@pytest.mark.parametrize("n_drones", [1, pytest.param(4, marks=pytest.mark.slow)])  # 4 drones: about 1 s
def test_parallel_seed(n_drones):
    parallel_seed_test(lambda: ThreatSearchEnv(n_drones=n_drones, params=SMALL, comm=CommModel()))


@pytest.mark.parametrize("n_drones", [1, 4])
def test_render_through_aec(n_drones):
    render_test(lambda render_mode=None: parallel_to_aec(ThreatSearchEnv(n_drones, SMALL, render_mode=render_mode)))


def test_rgb_frames_are_images():
    env = ThreatSearchEnv(n_drones=4, params=SMALL, comm=CommModel(radius=12.0), render_mode="rgb_array")
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] >= 300
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 4  # map, drones, circles, target


def test_max_cycles():
    max_cycles_test(threat_search_module)


@pytest.mark.parametrize("n_drones", [1, 4])
def test_state(n_drones):
    state_test(threat_search_module.env(n_drones=n_drones, params=SMALL), ThreatSearchEnv(n_drones, SMALL))


def _rollout_trace(seed, steps=50):
    env = ThreatSearchEnv(n_drones=3, params=SMALL, comm=CommModel(loss=0.3, latency=1.0))
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace = []
    for _ in range(steps):
        if not env.agents:
            break
        actions = {a: np.array([rng.integers(3), *rng.integers(SMALL.b, size=2)]) for a in env.agents}
        obs, rewards, term, trunc, infos = env.step(actions)
        trace.append(
            (
                {a: (o["belief"].tobytes(), tuple(o["position"]), float(o["time"][0])) for a, o in obs.items()},
                rewards,
                term,
                trunc,
                {a: i["ready"] for a, i in infos.items()},
            )
        )
    return trace


def test_seeded_rollouts_are_identical_over_50_steps():
    assert _rollout_trace(7) == _rollout_trace(7)
    assert _rollout_trace(7) != _rollout_trace(8)


def test_gymnasium_env_passes_check_env():
    env = gymnasium.make("swarm/ThreatSearch-v0", params=SMALL)
    check_env(env.unwrapped)


def test_registries():
    env = pettingzoo.make("parallel", "swarm/threat_search-v0", n_drones=2, params=SMALL)
    assert isinstance(env, ThreatSearchEnv) and env.max_cycles == 100_000
    assert envs.ThreatSearchGymEnv is type(gymnasium.make("swarm/ThreatSearch-v0").unwrapped)


def test_unknown_arguments_raise_type_error():
    with pytest.raises(TypeError):
        ThreatSearchEnv(n_drones=2, speed=3)


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match="n_drones"):
        ThreatSearchEnv(n_drones=0)
    with pytest.raises(ValueError, match="intents"):
        ThreatSearchEnv(n_drones=2, intents=True)
    env = ThreatSearchEnv(params=SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside the action space"):
        env.step({"drone_0": np.array([1, 40, 3])})


@pytest.mark.parametrize("seed", range(8))
def test_one_drone_through_the_env_is_world(seed):
    params = SearchParams()
    env = ThreatSearchEnv(params=params, target=PAPER_TARGET)
    ours = rollout(env, seed=seed)
    world = World(params, seed=seed, target=PAPER_TARGET, record=False).run()
    assert ours.search_time == world.search_time
    assert ours.declared_cell == world.declared_cell
    assert ours.drones[0].scans == world.drones[0].scans


@pytest.mark.parametrize(
    ("n_drones", "comm", "intents"),
    [
        (1, None, False),
        pytest.param(4, CommModel(), True, marks=pytest.mark.slow),  # full links and intents: about 0.3 s
        (4, CommModel(radius=15.0, loss=0.2, latency=0.5), False),
    ],
)
def test_whole_phases_and_scan_by_scan_are_the_same_missions(n_drones, comm, intents):
    env = ThreatSearchEnv(n_drones=n_drones, params=SMALL, comm=comm, intents=intents)
    for seed in range(3):
        whole = rollout(env, seed=seed, whole_phases=True)
        by_scan = rollout(env, seed=seed, whole_phases=False)
        assert whole.search_time == by_scan.search_time
        assert whole.declared_cell == by_scan.declared_cell
        assert [d.scans for d in whole.drones] == [d.scans for d in by_scan.drones]
        assert [d.flights for d in whole.drones] == [d.flights for d in by_scan.drones]


def test_a_scan_phase_is_one_step_and_its_reward_is_the_phase_entropy_reduction():
    env = ThreatSearchEnv(params=SMALL)
    env.reset(seed=5)
    h0 = env.mission.drones[0].threat_map.entropy()
    _, rewards, _, _, infos = env.step({"drone_0": Scan(7)})
    assert infos["drone_0"]["ready"] and infos["drone_0"]["scans"] == 7
    assert infos["drone_0"]["time"] == pytest.approx(7 * SMALL.tau0)
    assert rewards["drone_0"] == pytest.approx(h0 - env.mission.drones[0].threat_map.entropy(), abs=1e-12)
    _, _, _, _, infos = env.step({"drone_0": Fly((3, 4))})
    assert env.mission.drones[0].position == (3, 4) and infos["drone_0"]["flights"] == 1
    with pytest.raises(ValueError, match="count"):
        env.step({"drone_0": Scan(0)})
    with pytest.raises(ValueError, match="cell"):
        env.step({"drone_0": SurfaceMove((3, 99))})


def test_infos_mark_ready_drones_and_busy_actions_are_ignored():
    env = ThreatSearchEnv(n_drones=2, params=SMALL)
    obs, infos = env.reset(seed=3)
    assert all(i["ready"] for i in infos.values())
    start = tuple(obs["drone_0"]["position"])
    far = (29, 29) if start != (29, 29) else (0, 0)
    # drone_0 moves on the surface (slow, busy for many steps); drone_1 scans (ready after each scan)
    obs, _, _, _, infos = env.step({"drone_0": np.array([2, *far]), "drone_1": np.array([0, 0, 0])})
    assert infos["drone_1"]["ready"] and not infos["drone_0"]["ready"]
    for _ in range(3):
        obs, _, _, _, infos = env.step({"drone_0": np.array([1, *start]), "drone_1": np.array([0, 0, 0])})
        assert tuple(obs["drone_0"]["position"]) == start and not infos["drone_0"]["ready"]
    while not infos["drone_0"]["ready"]:
        obs, _, _, _, infos = env.step({"drone_0": np.array([1, *start]), "drone_1": np.array([0, 0, 0])})
    assert tuple(obs["drone_0"]["position"]) == far  # the orders given while it was busy were ignored


def test_full_fusion_matches_the_centralised_map():
    env = ThreatSearchEnv(n_drones=4, params=SMALL, comm=CommModel(period=0.0))
    obs, infos = env.reset(seed=11)
    policies = envs.make_policies(env)
    for _ in range(200):
        if not env.agents:
            break
        actions = {a: policies[a].act(obs[a], infos[a]) for a in env.agents if infos[a]["ready"]}
        obs, _, _, _, infos = env.step(actions)
    drones = env.mission.drones
    central = centralised_logodds(drones[0].threat_map.prior, [d.threat_map.own for d in drones])
    # a drone takes in what it heard at its own event points: the messages made at the mission's last
    # point are still held when it ends; once they are taken in, every drone holds every batch
    for peer in env.peers:
        peer.take_in(math.inf)
        assert peer.held == 0
    for d in drones:
        np.testing.assert_allclose(d.threat_map.logodds, central, rtol=0, atol=1e-9)
    assert all(d.log.scans > 0 for d in drones) and sum(d.log.scans for d in drones) > 20


def test_rewards_are_entropy_reductions():
    env = ThreatSearchEnv(params=SMALL)
    env.reset(seed=2)
    h0 = env.mission.drones[0].threat_map.entropy()
    total = 0.0
    for _ in range(10):
        _, rewards, _, _, _ = env.step({"drone_0": np.array([0, 0, 0])})
        total += rewards["drone_0"]
    assert total == pytest.approx(h0 - env.mission.drones[0].threat_map.entropy(), abs=1e-12)
    assert total > 0
