"""Byzantine drones in simulation (envs/byzantine.py): liars that hold the key, beside an honest team."""

from __future__ import annotations

import pytest

from comms.wire.bus import CommModel
from envs.byzantine import STRATEGIES, Byzantine
from envs.cli.experiments import SIMULATION_KEY, SwarmScenario
from envs.team import Team
from swarm.params import SearchParams
from swarm.world import SearchResult

SMALL = SearchParams(b=30, a=2.0, t_max=400.0)


def scenario(strategy: str | None, n: int = 3, count: int = 1, **kwargs: object) -> SwarmScenario:
    byzantine = Byzantine() if strategy is None else Byzantine(count, strategy)
    return SwarmScenario(params=SMALL, n_drones=n, byzantine=byzantine, **kwargs)  # type: ignore[arg-type]


def mission(strategy: str | None, seed: int) -> tuple[SearchResult, dict[str, float]]:
    """Mission ``seed`` of 3 honest drones in fusion, with one liar of ``strategy`` (None: none)."""
    byzantine = Byzantine() if strategy is None else Byzantine(1, strategy)
    team = Team(SMALL, seed, n_drones=3, comm=CommModel(), key=SIMULATION_KEY, byzantine=byzantine)
    return team.run(), team.counters()


@pytest.mark.parametrize("seed", range(3))
def test_a_liar_that_replays_what_it_heard_changes_nothing(seed: int) -> None:
    """The liar flies beside the team and puts again every authentic message it heard: the honest drones
    keep their streams (a liar is one more drone, after them) and drop the copies, so the mission is the
    honest team's."""
    honest, _ = mission(None, seed)
    replayed, counters = mission("replay", seed)
    # the row's totals count the liar's own scans and flights too: the mission and each honest drone are equal
    assert replayed.search_time == honest.search_time and replayed.correct == honest.correct
    assert replayed.declarations == honest.declarations
    assert replayed.drones[:3] == honest.drones
    assert counters["messages_rejected"] == 0 and counters["messages_received"] > 0


@pytest.mark.parametrize(
    "strategy",
    [
        pytest.param(s, marks=pytest.mark.slow) if s == "false-misses" else s  # its six missions: about 0.6 s
        for s in STRATEGIES
        if s not in ("false-declaration", "replay")
    ],
)
def test_the_liars_forgeries_are_authentic_and_reach_the_honest_maps(strategy: str) -> None:
    """What the liar forges checks under the key (nothing rejected) and is fused: the honest drones' maps are
    not the honest team's (their missions differ), and the liar never declares what its own map finds."""
    honest = [mission(None, seed)[0] for seed in range(3)]
    lied = [mission(strategy, seed) for seed in range(3)]
    assert all(counters["messages_rejected"] == 0 for _, counters in lied)
    assert [result.search_time for result, _ in lied] != [result.search_time for result in honest]
    assert all(d.drone in (0, 1, 2) for result, _ in lied for d in result.declarations)


def test_a_false_declaration_is_the_liars_at_time_0() -> None:
    result, _ = mission("false-declaration", 0)
    assert [(d.time, d.drone) for d in result.declarations] == [(0.0, 3)]


def test_the_liars_lie_on_their_own_stream_and_a_seed_reproduces_a_mission() -> None:
    team = Team(SMALL, 5, n_drones=2, comm=scenario(None).links()[0], byzantine=Byzantine(2, "decoy"))
    assert [liar.index for liar in team.liars] == [2, 3]
    assert team.liars[0].decoy != team.liars[1].decoy or team.liars[0].rng is not team.liars[1].rng
    assert scenario("extreme").run(7) == scenario("extreme").run(7)


def test_byzantine_drones_are_checked() -> None:
    with pytest.raises(ValueError, match="byzantine=-1 is out of range"):
        Byzantine(-1)
    with pytest.raises(ValueError, match="byzantine_strategy='lie' is unknown"):
        Byzantine(1, "lie")
    with pytest.raises(ValueError, match="period=0 is out of range"):
        Byzantine(1, "decoy", period=0)
    with pytest.raises(ValueError, match="mode 'independent' has none"):
        scenario("decoy", mode="independent")
    with pytest.raises(ValueError, match="byzantine drones need a comm model"):
        Team(SMALL, 0, n_drones=2, byzantine=Byzantine(1))
