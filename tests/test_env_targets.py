"""The environments with several and moving targets (issue 11, part 3): arguments, API, state, rewards, infos."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

from comms.wire.bus import CommModel
from envs import ThreatSearchEnv, make_policies, rollout
from envs.learning import CHANNELS, FEATURES
from swarm.params import SearchParams

SMALL = SearchParams(b=30, a=3.0, t_max=2000.0)
TINY = SearchParams(b=10, a=2.0, t_max=2000.0)
"""A sea small enough that random actions declare within a few hundred steps: the API tests then run through
the declarations of some of the targets, with the search going on."""
MOVING = {"target_D": 0.05, "filter_D": 0.05}
SCENARIOS = [{"targets": 3}, MOVING, {"targets": 3, **MOVING}]
LEARNER = {"observation": "flat", "actions": "candidates", "reward": "time"}
VIEW_RADIUS = 15


def _env(n_drones: int, params: SearchParams = SMALL, **kwargs) -> ThreatSearchEnv:
    return ThreatSearchEnv(n_drones, params, comm=CommModel() if n_drones > 1 else None, **kwargs)


def _cases(slow: tuple[str, ...]) -> list:
    """``(scenario, n_drones, options)`` of every scenario, team and options, named as pytest names the cases of
    three stacked ``parametrize`` (``options1-3-scenario2``: the learner's options, 3 drones, the third
    scenario); the cases ``slow`` names are marked ``slow``."""
    cases = [
        pytest.param(scenario, n, options, id=f"options{o}-{n}-scenario{s}")
        for o, options in enumerate([{}, LEARNER])
        for n in (1, 3)
        for s, scenario in enumerate(SCENARIOS)
    ]
    assert set(slow) <= {case.id for case in cases}, slow
    return [
        pytest.param(*case.values, id=case.id, marks=pytest.mark.slow) if case.id in slow else case for case in cases
    ]


# the learner's team with a moving target (about 0.4 s each) in the slow tier
@pytest.mark.parametrize(("scenario", "n_drones", "options"), _cases(("options1-3-scenario1", "options1-3-scenario2")))
def test_parallel_api(scenario, n_drones, options):
    env = _env(n_drones, TINY, **scenario, **options)
    env.action_space(env.possible_agents[0]).seed(0)  # one space for every agent: the random actions repeat
    parallel_api_test(env, num_cycles=300)


# the heaviest moving targets' (0.25 to 0.35 s each) in the slow tier; each scenario keeps quick cases
@pytest.mark.parametrize(
    ("scenario", "n_drones", "options"),
    _cases(("options0-3-scenario1", "options0-3-scenario2", "options1-1-scenario2", "options1-3-scenario2")),
)
def test_parallel_seed(scenario, n_drones, options):
    parallel_seed_test(lambda: _env(n_drones, TINY, **scenario, **options))


def test_aec_api_with_several_moving_targets():
    env = pettingzoo.make(
        "aec", "swarm/threat_search-v0", n_drones=2, params=TINY, targets=2, actions="candidates", **MOVING
    )
    api_test(env, num_cycles=200)
    assert env.unwrapped.params.targets == 2 and env.unwrapped.params.target_D == 0.05


@pytest.mark.parametrize("scenario", [{"targets": 2}, {"targets": 2, **MOVING}])
@pytest.mark.parametrize("options", [{}, {"observation": "flat", "actions": "candidates"}])
def test_gymnasium_check_env(scenario, options):
    env = gymnasium.make("swarm/ThreatSearch-v0", params=TINY, **scenario, **options)
    check_env(env.unwrapped)
    assert env.unwrapped.params.targets == 2


# --- arguments --------------------------------------------------------------------------------------


def test_the_arguments_override_params_and_none_keeps_them():
    base = SMALL.with_(targets=3, target_D=0.1, filter_D=0.2)
    assert ThreatSearchEnv(params=base).params is base
    env = ThreatSearchEnv(params=base, targets=2, target_D=0.0)
    assert (env.params.targets, env.params.target_D, env.params.filter_D) == (2, 0.0, 0.2)
    truth_only = ThreatSearchEnv(params=SMALL, target_D=0.05).params
    assert truth_only.target_moves and not truth_only.filter_moves
    assert ThreatSearchEnv(params=SMALL, target_D=0.05, filter_D=0.05).params.filter_moves
    assert ThreatSearchEnv(targets=4).params == SearchParams(targets=4)
    gym_env = gymnasium.make("swarm/ThreatSearch-v0", params=SMALL, targets=3, **MOVING).unwrapped
    assert gym_env.params == SMALL.with_(targets=3, **MOVING)
    parallel = pettingzoo.make("parallel", "swarm/threat_search-v0", params=SMALL, targets=3, target_D=0.05)
    assert parallel.params == SMALL.with_(targets=3, target_D=0.05)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"targets": 0}, r"targets=0 is out of range: targets must be an integer in \[1, b\*b = 900\]"),
        ({"targets": 901}, r"targets=901 is out of range"),
        ({"targets": 2.0}, r"targets=2.0 is not an integer"),
        ({"targets": True}, r"targets=True is not an integer"),
        ({"target_D": -0.1}, r"target_D=-0.1 is out of range: target_D must be >= 0"),
        ({"target_D": float("inf")}, r"target_D=inf is out of range: target_D must be finite"),
        ({"target_D": "0.1"}, r"target_D='0.1' is not a number"),
        ({"filter_D": -1}, r"filter_D=-1.0 is out of range: filter_D must be >= 0"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ThreatSearchEnv(params=SMALL, **kwargs)
    with pytest.raises(ValueError, match=match):
        gymnasium.make("swarm/ThreatSearch-v0", params=SMALL, **kwargs)


def test_target_takes_one_cell_per_target():
    cells = [(3, 4), (20, 21), (29, 0)]
    env = ThreatSearchEnv(params=SMALL, targets=3, target=cells)
    env.reset(seed=0)
    assert env.mission.targets == cells
    assert {tuple(int(v) for v in cell) for cell in np.argwhere(env.state()[0])} == set(cells)
    with pytest.raises(ValueError, match="target"):
        ThreatSearchEnv(params=SMALL, targets=2, target=(3, 4)).reset(seed=0)


# --- episodes -----------------------------------------------------------------------------------------


@dataclass
class Step:
    rewards: dict[str, float]
    terminated: bool
    truncated: bool
    found: int
    """``infos[agent]["found"]``."""
    false_declarations: int
    time: float
    state: np.ndarray
    unfound: set[tuple[int, int]]
    """The cells of the targets the mission has not found after the step."""


def _drive(env: ThreatSearchEnv, seed: int) -> tuple[set[tuple[int, int]], list[Step]]:
    """Run the paper's strategy (:func:`envs.make_policies`) from ``reset(seed)`` to the end: the marked cells
    of the reset's state, and every step."""
    observations, infos = env.reset(seed=seed)
    start = _marked(env.state())
    policies = make_policies(env, live_maps=True)
    steps = []
    while env.agents:
        actions = {a: policies[a].act(observations[a], infos[a]) for a in env.agents if infos[a]["ready"]}
        observations, rewards, terminations, truncations, infos = env.step(actions)
        steps.append(_step(env, rewards, terminations, truncations, infos))
    return start, steps


def _drive_candidates(env: ThreatSearchEnv, seed: int) -> tuple[set[tuple[int, int]], list[Step]]:
    """The paper's strategy through the candidate actions, read off the flat observation: a phase after a
    move, then the best candidate, or the most likely cell once it holds ``ζ``."""
    crop = len(CHANNELS) * (2 * VIEW_RADIUS + 1) ** 2
    names = [name for name, _, _ in FEATURES]
    scans_here, max_p = crop + names.index("scans_here"), crop + names.index("max_p")
    observations, infos = env.reset(seed=seed)
    start = _marked(env.state())
    steps = []
    while env.agents:
        actions = {}
        for agent in env.agents:
            if infos[agent]["ready"]:
                obs = observations[agent]
                actions[agent] = 2 if obs[max_p] >= env.params.zeta else (1 if obs[scans_here] == 0 else 3)
        observations, rewards, terminations, truncations, infos = env.step(actions)
        steps.append(_step(env, rewards, terminations, truncations, infos))
    return start, steps


def _step(env, rewards, terminations, truncations, infos) -> Step:
    mission = env.mission
    # the mission's counters and its end, the same for every drone
    (found,) = {info["found"] for info in infos.values()}
    (false_declarations,) = {info["false_declarations"] for info in infos.values()}
    (terminated,) = set(terminations.values())
    (truncated,) = set(truncations.values())
    return Step(
        rewards=dict(rewards),
        terminated=terminated,
        truncated=truncated,
        found=found,
        false_declarations=false_declarations,
        time=mission.time,
        state=env.state(),
        unfound={cell for cell, found in zip(mission.targets, mission.found) if found is None},
    )


def _marked(state: np.ndarray) -> set[tuple[int, int]]:
    return {(int(x), int(y)) for x, y in np.argwhere(state[0] == 1.0)}


@pytest.mark.parametrize("n_drones", [1, 3])
@pytest.mark.parametrize("scenario", [{}, MOVING])
def test_the_papers_strategy_finds_both_targets(n_drones, scenario):
    env = _env(n_drones, targets=2, **scenario)
    for seed in range(4):
        result = rollout(env, seed=seed)
        assert result.found == 2 and result.correct and result.declared, seed
        assert len(result.declarations) == 2 and result.false_declarations == 0
        assert result.search_time == max(result.found_times) < SMALL.t_max


@pytest.mark.parametrize("n_drones", [1, 3])
@pytest.mark.parametrize("targets", [2, 3])
def test_the_episode_ends_at_the_last_declaration_and_infos_count_the_targets_found(n_drones, targets):
    env = _env(n_drones, targets=targets)
    went_on = False
    for seed in range(3):
        _, steps = _drive(env, seed)
        *going, last = steps
        assert last.terminated and not last.truncated
        assert not any(step.terminated or step.truncated for step in going)
        counts = [step.found for step in steps]
        assert counts == sorted(counts) and counts[-1] == targets
        assert env.result().found == targets and env.result().false_declarations == 0
        assert {step.false_declarations for step in steps} == {0}
        went_on |= any(0 < step.found < targets for step in going)
    assert went_on  # a target found, and the search went on (the K finds can also fall in one step)


@pytest.mark.parametrize("n_drones", [1, 3])
@pytest.mark.parametrize("targets", [2, 3])
def test_the_state_marks_exactly_the_targets_not_found(n_drones, targets):
    cells = [(4, 5), (22, 9), (15, 26)][:targets]
    env = _env(n_drones, targets=targets, target=cells)
    went_on = False
    for seed in range(3):
        start, steps = _drive(env, seed)
        assert start == set(cells)
        *going, last = steps
        for step in going:
            assert _marked(step.state) == step.unfound and step.state[0].sum() == len(step.unfound)
            assert step.state[1].sum() == n_drones
        went_on |= any(0 < len(step.unfound) < targets for step in going)
        # the declaration that ends the mission leaves the state as it was: the target it found stays marked
        ending = cells[env.mission.declarations[-1].target]
        assert last.unfound == set() and _marked(last.state) == {ending}
    assert went_on


def test_a_found_moving_target_leaves_the_state():
    env = _env(1, targets=2, **MOVING)
    for seed in range(3):
        start, steps = _drive(env, seed)
        assert len(start) == 2
        after_first = [step for step in steps[:-1] if step.found == 1]
        assert after_first
        for step in after_first:
            assert _marked(step.state) == step.unfound and len(step.unfound) == 1


@pytest.mark.parametrize(
    ("scenario", "targets", "n_drones"),
    [
        # the moving targets' team of 3 (0.25 to 0.4 s each) in the slow tier
        pytest.param(
            scenario,
            targets,
            n,
            id=f"scenario{s}-{targets}-{n}",
            marks=pytest.mark.slow if scenario is MOVING and n == 3 else (),
        )
        for s, scenario in enumerate([{}, MOVING])
        for targets in (2, 3)
        for n in (1, 3)
    ],
)
def test_the_time_reward_returns_the_fraction_found_minus_the_time_taken(n_drones, targets, scenario):
    """``found / K - T / t_max`` over whole missions and ones truncated between two finds; ``+1 / K`` comes
    at the step of each find."""
    complete = 0
    for seed in range(3):
        whole = _time_reward_run(n_drones, targets, scenario, SMALL.t_max, seed)
        assert whole >= 1
        if whole < targets:  # a moving target may outrun the search, or a declaration be false
            continue
        complete += 1
        times = sorted(_found_times(n_drones, targets, scenario, seed))
        # truncated between the first find and the last: some targets found, not all
        partial = _time_reward_run(n_drones, targets, scenario, (times[0] + times[-1]) / 2, seed)
        assert 0 < partial < targets
    assert complete >= 2


def _found_times(n_drones: int, targets: int, scenario: dict, seed: int) -> tuple[float, ...]:
    result = rollout(_env(n_drones, targets=targets, **scenario), seed=seed)
    assert all(time is not None for time in result.found_times)
    return result.found_times


def _time_reward_run(n_drones: int, targets: int, scenario: dict, t_max: float, seed: int) -> int:
    """Drive a time-reward mission of ``t_max`` and check its rewards step by step; the targets found."""
    env = _env(n_drones, SMALL.with_(t_max=t_max), targets=targets, reward="time", **scenario)
    _, steps = _drive(env, seed)
    found = env.result().found
    for agent in env.possible_agents:
        total = sum(step.rewards[agent] for step in steps)
        assert total == pytest.approx(found / targets - steps[-1].time / t_max, abs=1e-9)
        assert total <= 1.0
    found_before, time_before = 0, 0.0
    for step in steps:
        expected = (time_before - step.time) / t_max + (step.found - found_before) / targets
        assert all(r == pytest.approx(expected, abs=1e-12) for r in step.rewards.values())
        found_before, time_before = step.found, step.time
    assert found_before == found
    return found


def test_the_time_reward_through_the_learners_options():
    env = _env(1, targets=2, view_radius=VIEW_RADIUS, **LEARNER)
    assert (
        env.observation_space("drone_0").shape
        == ThreatSearchEnv(params=SMALL, **LEARNER).observation_space("drone_0").shape
    )  # the spaces do not depend on the number of targets
    returns = []
    for seed in range(4):
        _, steps = _drive_candidates(env, seed)
        result = env.result()
        total = sum(step.rewards["drone_0"] for step in steps)
        assert total == pytest.approx(result.found / 2 - steps[-1].time / SMALL.t_max, abs=1e-9)
        returns.append((result.found, total))
    assert any(found == 2 for found, _ in returns) and all(total <= 1.0 for _, total in returns)


@pytest.mark.parametrize("scenario", [{}, MOVING])
def test_one_target_keeps_its_whole_bonus_and_stays_in_the_state(scenario):
    env = _env(1, reward="time", **scenario)
    for seed in range(3):
        _, steps = _drive(env, seed)
        result = env.result()
        assert result.correct and [step.found for step in steps] == [0] * (len(steps) - 1) + [1]
        time_before = steps[-2].time if len(steps) > 1 else 0.0
        assert steps[-1].rewards["drone_0"] == (time_before - result.search_time) / SMALL.t_max + 1.0
        assert all(_marked(step.state) == step.unfound for step in steps[:-1])
        assert _marked(steps[-1].state) == {env.mission.target}  # found, and still marked in the final state


def test_frames_draw_every_target_and_the_found_ones_apart():
    env = _env(1, targets=3, render_mode="rgb_array")
    observations, infos = env.reset(seed=1)
    policies = make_policies(env, live_maps=True)
    red, green = np.array([220, 20, 20]), np.array([20, 160, 60])

    def has(frame, colour):
        return bool(np.any(np.all(frame == colour, axis=-1)))

    frame = env.render()
    assert has(frame, red) and not has(frame, green)
    while env.agents and infos["drone_0"]["found"] == 0:
        actions = {a: policies[a].act(observations[a], infos[a]) for a in env.agents if infos[a]["ready"]}
        observations, _, _, _, infos = env.step(actions)
    assert env.agents  # a target found with the search going on
    frame = env.render()
    assert has(frame, red) and has(frame, green)
    text = ThreatSearchEnv(params=SMALL, targets=3, render_mode="ansi")
    text.reset(seed=1)
    assert "targets [" in text.render() and "found 0" in text.render()
