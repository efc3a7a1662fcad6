"""The team runner without observations (envs/team.py): the environment's missions, rows and message counters."""

from __future__ import annotations

import dataclasses

import pytest

from comms.wire.bus import CommModel, with_link
from envs import ThreatSearchEnv, rollout
from envs.cli.experiments import SIMULATION_KEY, SwarmScenario
from envs.team import Team
from swarm.montecarlo import mission_row
from swarm.params import SearchParams
from swarm.policies import team_policy_kwargs
from swarm.world import SearchResult

SMALL = SearchParams(b=30, a=2.0, t_max=2000.0)
SEEDS = range(6)
LIMITED = CommModel(radius=12.0, loss=0.2)


def _both(
    params: SearchParams,
    seed: int,
    n_drones: int,
    comm: CommModel | None,
    intents: bool,
    policy: str = "intermittent",
    **kwargs: object,
) -> tuple[tuple[SearchResult, dict[str, float]], tuple[SearchResult, dict[str, float]]]:
    """Mission ``seed`` through the environment's rollout and through the team runner: (result, counters) each."""
    policy_kwargs = {**team_policy_kwargs(params, policy), **kwargs}
    env = ThreatSearchEnv(n_drones, params, comm=comm, intents=intents, key=SIMULATION_KEY)
    by_env = rollout(env, seed=seed, policy=policy, **policy_kwargs)
    team = Team(
        params,
        seed,
        n_drones=n_drones,
        comm=comm,
        intents=intents,
        policy=policy,
        policy_kwargs=policy_kwargs,
        key=SIMULATION_KEY,
    )
    by_team = team.run()
    env_counters = {} if env.links is None else env.links.counters()
    return (by_env, env_counters), (by_team, team.counters())


def _same(params: SearchParams, seed: int, n_drones: int, comm: CommModel | None, intents: bool, **kw: object) -> None:
    (env_result, env_counters), (team_result, team_counters) = _both(params, seed, n_drones, comm, intents, **kw)
    assert team_result.row() == env_result.row()
    assert team_result.declarations == env_result.declarations
    assert team_result.drones == env_result.drones  # every drone's counters and times
    assert team_counters == env_counters
    if comm is not None:
        assert team_counters["messages_sent"] > 0


@pytest.mark.parametrize(
    ("n_drones", "comm", "intents"),
    [
        (1, None, False),
        (1, CommModel(), False),
        (3, None, False),
        (3, CommModel(), False),
        (4, CommModel(), True),
        (4, LIMITED, False),
        (3, with_link(CommModel(), "acoustic"), True),
    ],
    ids=["alone", "alone-linked", "independent", "fusion", "fusion+intent", "limited", "acoustic+intent"],
)
@pytest.mark.parametrize("seed", SEEDS)
def test_the_runner_flies_the_environments_missions(n_drones, comm, intents, seed):
    _same(SMALL, seed, n_drones, comm, intents)


@pytest.mark.parametrize(
    ("seed", "changes"),
    [
        # seed 1 of two moving targets (about 0.3 s) in the slow tier
        pytest.param(
            seed, changes, id=f"{seed}-{name}", marks=pytest.mark.slow if (seed, name) == (1, "two-moving") else ()
        )
        for seed in range(4)
        for name, changes in [
            ("three-targets", {"targets": 3}),
            ("moving", {"target_D": 0.05, "filter_D": 0.05}),
            ("two-moving", {"targets": 2, "target_D": 0.05, "filter_D": 0.05}),
        ]
    ],
)
def test_the_runner_flies_the_environments_missions_with_several_or_moving_targets(changes, seed):
    _same(SMALL.with_(**changes), seed, 3, CommModel(), True)


# seeds 0 to 2 (0.3 to 0.5 s each) in the slow tier, seed 3 in the quick one
@pytest.mark.parametrize("seed", [*(pytest.param(s, marks=pytest.mark.slow) for s in range(3)), 3])
def test_the_runner_flies_the_environments_missions_with_the_flux_rule_and_other_policies(seed):
    _same(SMALL.with_(phase_length="flux"), seed, 3, CommModel(), True)
    _same(SMALL, seed, 3, CommModel(), False, policy="infotaxis")


def test_a_scenario_row_is_the_environments_with_its_message_counters():
    scenario = SwarmScenario(params=SMALL, n_drones=3, mode="limited")
    comm, _ = scenario.links()
    for seed in range(3):
        row = scenario.run(seed)
        (env_result, counters), _ = _both(SMALL, seed, 3, comm, False)
        assert row == {**mission_row(env_result), **counters}
        assert list(row)[-9:] == [
            "messages_sent",
            "messages_received",
            "messages_lost",
            "bytes_sent",
            "frames_sent",
            "messages_refused",
            "queue_delay",
            "max_queue_delay",
            "messages_rejected",
        ]
    assert "messages_sent" not in dataclasses.replace(scenario, mode="independent").run(0)


def test_intents_need_links():
    with pytest.raises(ValueError, match="intents=True needs a comm model"):
        Team(SMALL, 0, n_drones=2, intents=True)
