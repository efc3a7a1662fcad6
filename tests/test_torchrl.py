"""torchrl's PettingZoo wrapper takes every documented option of the env: observations × actions, intents on and
off (issue 26). ``use_mask=True`` (drones finish together, but a library must not assume it), torchrl's own
``check_env_specs``, and a rollout whose masks are the env's."""

from __future__ import annotations

import numpy as np
import pytest

from comms.wire.bus import CommModel
from envs.learning import ACTIONS, OBSERVATIONS, intents_array
from envs.threat_search import ThreatSearchEnv
from swarm.params import SearchParams

torchrl = pytest.importorskip("torchrl", reason="torchrl is in the [rl] extra")
import torch  # noqa: E402  # torchrl's own dependency
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

SMALL = SearchParams(b=12, a=2.0, t_max=200.0)
pytestmark = pytest.mark.filterwarnings(
    # torchrl warns that its wrapper is tested with PettingZoo 1.24.3 only; these tests are what tries 1.28
    "ignore:PettingZoo in TorchRL is tested using version:UserWarning"
)
DRONES = 2


def wrapped(observation: str, actions: str, intents: bool) -> PettingZooWrapper:
    env = ThreatSearchEnv(
        DRONES,
        SMALL,
        comm=CommModel() if intents else None,
        intents=intents,
        observation=observation,
        actions=actions,
        view_radius=3,
    )
    return PettingZooWrapper(env, use_mask=True, seed=0)


@pytest.mark.parametrize("intents", [False, True], ids=["no-intents", "intents"])
@pytest.mark.parametrize("actions", ACTIONS)
@pytest.mark.parametrize("observation", OBSERVATIONS)
def test_torchrl_checks_and_rolls_out_every_option(observation: str, actions: str, intents: bool) -> None:
    env = wrapped(observation, actions, intents)
    try:
        check_env_specs(env, seed=0)
        rollout = env.rollout(12, break_when_any_done=False)
        group = next(iter(env.group_map))
        if actions == "absolute":
            # every absolute action is valid (a busy drone's is ignored): no mask to carry
            assert "action_mask" not in rollout[group]
        else:
            mask = rollout[group, "action_mask"]
            assert mask.dtype == torch.bool and mask.shape[-2:] == (
                DRONES,
                env.full_action_spec[group, "action"].space.n,
            )
            assert bool(mask.any(dim=-1).all())  # every drone may always do something (a busy one: wait)
            # torchrl samples a discrete action within the env's mask: the mask reached it
            taken = rollout[group, "action"].unsqueeze(-1)
            assert bool(mask.gather(-1, taken).all())
        if intents:
            held = rollout["next", group, "info", "intents"]
            assert held.shape[-2:] == (DRONES, 3)
    finally:
        env.close()


def test_intents_are_a_fixed_array_a_scripted_policy_reads_back() -> None:
    from envs.learning import announced_intents

    array = intents_array({1: (7, (3, 4), 15), 3: (2, (0, 9), 5)}, 4)
    assert array.dtype == np.int64 and array.tolist() == [[-1, -1, 0], [3, 4, 15], [-1, -1, 0], [0, 9, 5]]
    assert announced_intents(array) == (((3, 4), 15), ((0, 9), 5))
    assert announced_intents(None) == ()


@pytest.mark.parametrize("actions", ["relative", "candidates"])
def test_torchrl_takes_the_decisions_env(actions: str) -> None:
    from envs.decisions import DecisionEnv

    env = PettingZooWrapper(
        DecisionEnv(
            n_drones=DRONES, params=SMALL, comm=CommModel(), observation="flat", actions=actions, view_radius=3
        ),
        use_mask=True,
        seed=0,
    )
    try:
        check_env_specs(env, seed=0)
        rollout = env.rollout(30, break_when_any_done=False)
        group = next(iter(env.group_map))
        # one drone chooses at a time: torchrl's "mask" marks it, and its action keeps within its action mask
        acting = rollout[group, "mask"]
        assert bool((acting.sum(-1) <= 1).all()) and bool(acting.any())
    finally:
        env.close()
