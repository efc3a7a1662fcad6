"""How the intermittent policies treat a suspect cell: investigate it near, ignore it or fly to it far."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.actions import Fly, Observation, Scan, SurfaceMove
from swarm.params import SearchParams
from swarm.policies import TEAM_GLOBAL_CANDIDATES, make_policy, team_policy_kwargs
from swarm.threatmap import BeliefMap

PARAMS = SearchParams(b=60, a=2.0)
POSITION = (10, 10)


def after_a_phase(suspect: tuple[int, int]) -> Observation:
    """A drone at ``POSITION`` that has just scanned, with one cell of its map above ζ."""
    p = np.full((PARAMS.b, PARAMS.b), 1e-3)
    p[suspect] = min(0.999, PARAMS.zeta + 0.05)
    return Observation(POSITION, 100.0, BeliefMap(PARAMS, p), Scan(10), None)


def act(suspect: tuple[int, int], name: str = "intermittent", **kwargs: object):
    return make_policy(name, PARAMS, np.random.default_rng(0), **kwargs).act(after_a_phase(suspect))


def test_the_paper_moves_on_the_surface_to_any_suspect_and_scans_on_it():
    assert act((12, 11)) == SurfaceMove((12, 11))
    assert act((50, 50)) == SurfaceMove((50, 50))  # far: the paper's lone drone never has one
    assert act(POSITION) == Scan(round(PARAMS.n_for(PARAMS.L0)))


def test_suspect_radius_leaves_a_far_suspect_to_others():
    near, far = (12, 11), (10, 10 + int(PARAMS.sensing_radius / PARAMS.R0) + 2)
    radius = PARAMS.sensing_radius
    assert act(near, suspect_radius=radius) == SurfaceMove(near)
    relocation = act(far, suspect_radius=radius)
    assert isinstance(relocation, Fly) and relocation.cell != far


@pytest.mark.parametrize("name", ["intermittent", "random", "levy", "sweep"])
def test_flight_beyond_flies_to_a_far_suspect_and_still_moves_to_a_near_one(name):
    kwargs = team_policy_kwargs(PARAMS, name)
    assert kwargs["flight_beyond"] == PARAMS.sensing_radius
    far = (10, 10 + int(PARAMS.sensing_radius / PARAMS.R0) + 2)
    assert act(far, name, **kwargs) == Fly(far)
    assert act((12, 11), name, **kwargs) == SurfaceMove((12, 11))


def test_global_candidates_reach_the_unexplored_region_across_a_cleared_sea():
    # everything is cleared but the far quarter, which jumps of mean length L0 from (10, 10) do not reach
    p = np.full((PARAMS.b, PARAMS.b), 1e-4)
    p[30:, 30:] = 0.5
    after_a_phase = Observation(POSITION, 100.0, BeliefMap(PARAMS, p), Scan(10), None)
    assert team_policy_kwargs(PARAMS)["global_candidates"] == TEAM_GLOBAL_CANDIDATES
    assert "global_candidates" not in team_policy_kwargs(PARAMS, "levy")
    assert team_policy_kwargs(PARAMS, "infotaxis") == {}
    far = 0
    for seed in range(20):
        local = make_policy("intermittent", PARAMS, np.random.default_rng(seed))
        team = make_policy("intermittent", PARAMS, np.random.default_rng(seed), global_candidates=16)
        assert max(local.act(after_a_phase).cell) < 30
        far += min(team.act(after_a_phase).cell) >= 30
    assert far >= 18  # a draw holds a candidate there with probability 0.99, and its gain wins


@pytest.mark.parametrize(
    ("field", "value"), [("suspect_radius", -1.0), ("flight_beyond", -0.5), ("global_candidates", -1)]
)
def test_negative_distances_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        make_policy("intermittent", PARAMS, np.random.default_rng(0), **{field: value})


def after_a_phase_with(cell: tuple[int, int], probability: float) -> Observation:
    """A drone at ``POSITION`` that has just scanned; one cell at ``probability``, the rest cleared."""
    p = np.full((PARAMS.b, PARAMS.b), 1e-3)
    p[cell] = probability
    return Observation(POSITION, 100.0, BeliefMap(PARAMS, p), Scan(10), None)


def test_nearby_suspects_investigates_a_net_detection_within_the_sensing_radius():
    reach = int(PARAMS.sensing_radius / PARAMS.R0)
    near, beyond = (10, 10 + reach - 1), (10, 10 + reach + 2)
    below_zeta = (0.5 + PARAMS.zeta) / 2  # above the prior, below ζ: the paper's drone moves on
    assert below_zeta < PARAMS.zeta

    def policy(nearby: float | None) -> object:
        return make_policy("intermittent", PARAMS, np.random.default_rng(0), nearby_suspects=nearby)

    assert policy(0.5).act(after_a_phase_with(near, below_zeta)) == SurfaceMove(near)
    # the paper's rule (None) flies to a jump candidate; so does the option when the cell is beyond the radius,
    # or below its threshold; and the same draws give the same candidate
    paper = policy(None).act(after_a_phase_with(near, below_zeta))
    assert isinstance(paper, Fly) and paper.cell != near
    assert policy(0.5).act(after_a_phase_with(beyond, below_zeta)) == policy(None).act(
        after_a_phase_with(beyond, below_zeta)
    )
    assert policy(0.5).act(after_a_phase_with(near, 0.45)) == policy(None).act(after_a_phase_with(near, 0.45))


@pytest.mark.parametrize("value", [0.0, 1.0, -0.2, float("nan")])
def test_nearby_suspects_out_of_range_is_refused(value):
    with pytest.raises(ValueError, match="nearby_suspects"):
        make_policy("intermittent", PARAMS, np.random.default_rng(0), nearby_suspects=value)
