"""``--preset exact`` (the ranged sensor without position noise and one target's exact posterior,
:class:`swarm.posterior.TargetPosterior`) on every command and entry point: ``run``, ``mc``, ``reliability``,
``swarm-mc``, ``scaling`` (strong and ``--weak``), ``study``, the PettingZoo and Gymnasium environments
(``params=preset("exact")`` or ``preset="exact"``), and the processes (``world``, ``agent``, ``launch``).

Each run is tiny (a 30 x 30 sea, a few runs, in this process with ``--workers 1``); every mission the model
makes here is recorded (:func:`missions`), so that each test sees the filter and the sensor its missions ran,
not only the parameters its output echoes. The launches open real Zenoh sessions on 127.0.0.1 (a few seconds
each).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

from comms.cli.agent import add_agent_arguments, agent_config
from comms.cli.launch import add_launch_arguments, launch_config
from comms.cli.options import parse_command
from comms.cli.world import add_world_arguments, world_config
from comms.processes.agent import Agent
from comms.processes.launch import _shared_flags
from comms.processes.world import WorldService
from comms.wire.bus import CommModel
from envs import ThreatSearchEnv, ThreatSearchGymEnv, make_policies
from envs.cli.experiments import SwarmScenario
from envs.learning import FEATURES
from swarm.cli.dispatch import main
from swarm.params import SearchParams, preset
from swarm.posterior import TargetPosterior
from swarm.threatmap import ThreatMap
from swarm.world import Mission

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = "import sys; from comms.cli.launch import launch_main; sys.exit(launch_main(sys.argv[1:]))"
TINY = ["--preset", "exact", "--b", "30", "--t-max", "2000"]
EXACT = preset("exact", b=30, t_max=2000.0)
TEAM = EXACT.with_(declarers=2)
"""What a team of processes runs under ``TINY``: a declaration confirmed by a second drone (their default)."""
"""The parameters :data:`TINY` gives."""
RUNS = ["--runs", "2", "--workers", "1", "--no-progress"]


@pytest.fixture
def missions(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Mission]]:
    """Every :class:`~swarm.world.Mission` made in this process while the test runs."""
    made: list[Mission] = []
    init = Mission.__init__

    def recording(self: Mission, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(Mission, "__init__", recording)
    yield made


def assert_exact(mission: Mission) -> None:
    """``mission`` ran the exact filter and the ranged sensor without noise: its drones' maps are one target's
    posterior (the exact per-cell filter with several targets) and its sea's sensor is the ranged one."""
    params = mission.params
    assert params.pfa_model == "exact" and params.sensor == "ranged"
    assert params.sigma_r == params.sigma_phi == 0.0
    assert mission.sea.sensor.params == params
    kind = TargetPosterior if params.targets == 1 else ThreatMap
    assert all(type(drone.threat_map) is kind for drone in mission.drones), [type(d.threat_map) for d in mission.drones]


def last_json(text: str) -> Any:
    return json.loads(text.strip().splitlines()[-1])


# --- the model's and the environment's commands -------------------------------------------------------------------


def test_run_mc_and_reliability_take_the_exact_preset(
    missions: list[Mission], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main(["run", *TINY, "--target", "random", "--json"]) == 0
    assert last_json(capsys.readouterr().out)["correct"] == 1
    assert main(["mc", *TINY, "--target", "random", *RUNS, "--json", "--out", str(tmp_path / "mc")]) == 0
    summary = last_json(capsys.readouterr().out)
    assert summary["params"] == EXACT.to_dict() and summary["correct_rate"] == 1.0
    assert main(["reliability", *TINY, "--runs", "2", "--workers", "1", "--horizon", "30", "--json"]) == 0
    assert last_json(capsys.readouterr().out)["params"] == EXACT.to_dict()
    assert len(missions) == 5
    for mission in missions:
        assert_exact(mission)


def test_swarm_mc_takes_the_exact_preset(missions: list[Mission], capsys: pytest.CaptureFixture[str]) -> None:
    # fusion+intent: the drones score their candidates on the posterior with the others' intents applied
    assert main(["swarm-mc", *TINY, "--drones", "2", "--mode", "fusion+intent", *RUNS, "--json"]) == 0
    summary = last_json(capsys.readouterr().out)
    assert summary["params"] == EXACT.to_dict() and summary["correct_rate"] == 1.0
    assert summary["mode"] == "fusion+intent" and summary["comm"] is not None
    assert len(missions) == 2
    for mission in missions:
        assert len(mission.drones) == 2
        assert_exact(mission)


def test_scaling_takes_the_exact_preset(
    missions: list[Mission], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    argv = ["scaling", *TINY, *RUNS, "--drones", "1", "2", "--modes", "independent", "fusion", "--out", str(tmp_path)]
    assert main(argv) == 0
    # scaling.json holds the rows alone: the table's caption names the parameters (as options to rerun it)
    caption = (tmp_path / "scaling.md").read_text().splitlines()[0]
    assert "--pfa-model exact --sensor ranged" in caption and "--sigma-r 0.0 --sigma-phi 0.0" in caption
    rows = json.loads((tmp_path / "scaling.json").read_text())
    assert len(rows) == 4 and all(row["correct_rate"] == 1.0 for row in rows)
    # fusion at N = 1 is independent's mission, run once
    assert sorted(len(mission.drones) for mission in missions) == [1, 1, 2, 2, 2, 2]
    for mission in missions:
        assert_exact(mission)
    capsys.readouterr()


@pytest.mark.slow  # its missions in forked processes
def test_weak_scaling_takes_the_exact_preset(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # each mission runs in a forked process of its own: the summary's parameters are what this test sees
    argv = ["scaling", "--weak", "--preset", "exact", "--cells-per-drone", "400", "--drones", "1", "2"]
    assert main([*argv, "--runs", "2", "--no-progress", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "weak_scaling.json").read_text())
    assert summary["params"] == preset("exact").to_dict()
    assert [row["b"] for row in summary["rows"]] == [20, 28]
    assert all(row["correct_rate"] == 1.0 for row in summary["rows"])
    capsys.readouterr()


@pytest.mark.slow  # the moving and the targets studies, their tables and figures: about 1 s
def test_study_takes_the_exact_preset(
    missions: list[Mission], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    argv = ["study", *TINY, *RUNS, "--D", "0.05", "--filters", "static", "matched", "--counts", "1", "2"]
    assert main([*argv, "--team", "2", "--out", str(tmp_path)]) == 0
    for name in ("moving.json", "targets.json"):
        assert json.loads((tmp_path / name).read_text())["params"] == EXACT.to_dict()
    # moving: a target on a random walk, the static filter and the matched one (a predicting posterior);
    # targets: one and two for a drone and a team of two (two targets: the exact per-cell filter)
    seen = {(m.params.target_D, m.params.filter_D, m.params.targets, len(m.drones)) for m in missions}
    assert seen == {(0.05, 0.0, 1, 1), (0.05, 0.05, 1, 1)} | {(0.0, 0.0, k, n) for k in (1, 2) for n in (1, 2)}
    for mission in missions:
        assert_exact(mission)
    capsys.readouterr()


# --- the environments ----------------------------------------------------------------------------------------------


def test_the_env_takes_the_exact_preset_by_name_or_as_params() -> None:
    assert ThreatSearchEnv(preset="exact").params == preset("exact")
    assert ThreatSearchEnv(params=preset("exact", b=30)).params == preset("exact", b=30)
    assert ThreatSearchEnv(preset="exact", filter_D=0.1).params == preset("exact", filter_D=0.1)
    made = pettingzoo.make("parallel", "swarm/threat_search-v0", n_drones=2, preset="exact")
    assert made.params == preset("exact")
    assert gymnasium.make("swarm/ThreatSearch-v0", preset="exact").unwrapped.params == preset("exact")
    assert ThreatSearchGymEnv(params=EXACT).params == EXACT
    with pytest.raises(ValueError, match=r"^preset='nope' is unknown: use one of paper, "):
        ThreatSearchEnv(preset="nope")
    with pytest.raises(ValueError, match=r"^params, preset: give one of them"):
        ThreatSearchEnv(params=SearchParams(), preset="exact")


# one drone in the quick tier, the team of two in the slow one (each about 1.5 s)
@pytest.mark.parametrize("n_drones", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_the_env_passes_the_api_tests_with_the_exact_preset(n_drones: int) -> None:
    parallel_api_test(ThreatSearchEnv(n_drones=n_drones, params=EXACT), num_cycles=200)
    # the AEC API through pettingzoo.make, with the learner's candidate actions (their gains on the posterior)
    aec = pettingzoo.make("aec", "swarm/threat_search-v0", n_drones=n_drones, params=EXACT, actions="candidates")
    api_test(aec, num_cycles=100)
    check_env(gymnasium.make("swarm/ThreatSearch-v0", params=EXACT).unwrapped)


def assert_posterior(tm: object) -> TargetPosterior:
    """``tm`` is one target's posterior: its probabilities are ``softmax`` of its evidence ``w``."""
    assert isinstance(tm, TargetPosterior)
    w = tm.logodds - tm.logodds.max()
    assert np.allclose(tm.p, np.exp(w) / np.exp(w).sum(), rtol=1e-9, atol=1e-300)
    return tm


def test_the_envs_beliefs_are_the_posterior_and_its_scans_the_ranged_sensors() -> None:
    """Each drone's map is one target's posterior and ``belief`` is its probabilities (summing to 1); every
    detection is within the sensing disc of the drone that scanned (the ranged sensor); the team finds the
    target."""
    env = ThreatSearchEnv(n_drones=2, params=EXACT, comm=CommModel(), intents=True)
    observations, infos = env.reset(seed=1)  # both drones fly before the declaration
    assert env.mission is not None
    mission = env.mission
    assert_exact(mission)
    detected = 0
    far: list[float] = []

    def scanned(drone: int, time: float, scans: int, cells: np.ndarray) -> None:
        nonlocal detected
        x, y = mission.drones[drone].position
        detected += len(cells)
        far.extend(float(d) for d in np.hypot(cells[:, 0] - x, cells[:, 1] - y) if d > EXACT.sensing_radius + 1e-9)

    mission.on_scan(scanned)
    # the scripted policies read the observation's belief (live_maps=False): the posterior in float32
    policies = make_policies(env)
    while env.agents:
        for agent, seen in observations.items():
            tm = assert_posterior(mission.drones[env.agent_index[agent]].threat_map)
            belief = seen["belief"]
            assert belief.dtype == np.float32 and np.array_equal(belief, tm.p.astype(np.float32))
            assert math.isclose(float(belief.sum(dtype=np.float64)), 1.0, abs_tol=1e-5)
        actions = {agent: policies[agent].act(observations[agent], infos[agent]) for agent in env.agents}
        observations, _, _, _, infos = env.step({a: act for a, act in actions.items() if infos[a]["ready"]})
    result = env.result()
    assert result.declared and result.correct, result
    assert all(drone.log.flights > 0 for drone in mission.drones)
    assert detected > 0 and far == []


@pytest.mark.slow  # 40 steps of two drones' candidates on the posterior: about 0.7 s
def test_the_learners_crop_and_features_read_the_posterior() -> None:
    env = ThreatSearchEnv(n_drones=2, params=EXACT, observation="egocentric", actions="candidates")
    observations, _ = env.reset(seed=2)
    assert env.mission is not None
    r = env._egocentric.radius
    max_p = [name for name, _, _ in FEATURES].index("max_p")
    space = env.action_space(env.possible_agents[0])
    space.seed(0)
    for _ in range(40):
        for agent, seen in observations.items():
            drone = env.mission.drones[env.agent_index[agent]]
            tm = assert_posterior(drone.threat_map)
            x, y = drone.position
            assert seen["observation"][0, r, r] == np.float32(tm.p[x, y])  # the belief channel
            assert seen["features"][max_p] == np.float32(tm.max_probability())
        if not env.agents:
            break
        actions = {a: space.sample(observations[a]["action_mask"]) for a in env.agents}
        observations, _, _, _, _ = env.step(actions)


# --- the processes -------------------------------------------------------------------------------------------------


def test_the_world_and_the_agents_of_a_launch_run_the_exact_filter() -> None:
    """The flags launch gives its children spell the exact preset's parameters: the world's sea scans with the
    ranged sensor, each agent's map is one target's posterior, and the world takes the agents' team."""
    config = launch_config(parse_command(add_launch_arguments, [*TINY, "--drones", "2", "--insecure"], "launch"))
    assert config.mission.params == TEAM
    shared = [*_shared_flags(config), "--insecure"]
    world = WorldService.from_config(world_config(parse_command(add_world_arguments, shared, "world")))
    assert world.params == TEAM and world.sea.sensor.params == TEAM
    assert world.team["params"] == TEAM.to_dict()
    # and so does each process started on its own with --preset exact
    alone = parse_command(add_world_arguments, [*TINY, "--drones", "2", "--insecure"], "world")
    assert world_config(alone).mission.params == TEAM
    for i in range(2):
        for argv in ([*shared, "--id", str(i)], [*TINY, "--drones", "2", "--insecure", "--id", str(i)]):
            agent = Agent(agent_config(parse_command(add_agent_arguments, argv, "agent")))
            assert agent.params == TEAM and agent.params.fingerprint() == TEAM.fingerprint()
            assert type(agent.threat_map) is TargetPosterior and agent.drone.threat_map is agent.threat_map
            assert agent.peer.threat_map is agent.threat_map
            assert "refused" not in world.start(i, {"team": agent.team, "challenge": "c"})


def launch(*flags: str) -> dict[str, Any]:
    """``launch --json`` of a :data:`TINY` mission of 2 drones with ``flags``; its report."""
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            LAUNCH,
            *TINY,
            "--drones",
            "2",
            "--insecure",
            "--timeout",
            "45",
            "--json",
            "--quiet",
            *flags,
        ],
        capture_output=True,
        text=True,
        timeout=90,
        cwd=ROOT,
    )
    assert done.stdout.strip(), done.stderr
    report: dict[str, Any] = last_json(done.stdout)
    assert done.returncode == 0, f"error: {report.get('error')}; stderr: {done.stderr[-2000:]}"
    return report


def assert_found_with_the_exact_filter(report: dict[str, Any]) -> None:
    """The mission ended found and correct, every child exited 0, and the world's status echoes the exact
    preset's parameters (the team it ran), which every drone shared."""
    assert report["ok"] and report["found"] and report["correct"] and not report["forced"], report.get("error")
    assert report["exit_codes"] == [0, 0, 0]
    assert report["team"]["params"] == TEAM.to_dict()
    assert [drone["trusted"] for drone in report["world_drones"]] == [True, True]
    assert all(drone["rejected"] == 0 and drone["status_seen"] for drone in report["drones"])
    for argv in (report["argv"]["world"], *report["argv"]["agents"].values()):
        flags = " ".join(argv)
        assert "--pfa-model exact" in flags and "--sensor ranged" in flags and "--sigma-r 0.0" in flags


@pytest.mark.zenoh
def test_launch_of_two_drones_with_the_exact_preset_finds_the_target() -> None:
    report = launch("--seed", "0")
    assert_found_with_the_exact_filter(report)
    print(f"launch --preset exact: search time {report['search_time']:.1f}, wall {report['wall_seconds']:.2f} s")


@pytest.mark.zenoh
def test_launch_with_the_exact_preset_in_lockstep_is_the_simulators_mission() -> None:
    """In lockstep the processes' mission is the environment's (mode fusion+intent), bit for bit."""
    seed = 1
    report = launch("--seed", str(seed), "--lockstep")
    assert_found_with_the_exact_filter(report)
    env = SwarmScenario(params=TEAM, n_drones=2, mode="fusion+intent").run(seed)
    assert env["search_time"] == report["search_time"]
    assert [env["declared_x"], env["declared_y"]] == report["declared_cell"]
    # the world reports the declaring distance from where the declarer says it was: the simulator's
    assert report["declaring_distance"] == env["declaring_distance"] <= EXACT.sensing_radius
    assert sum(drone["published"] for drone in report["drones"]) == env["messages_sent"]
