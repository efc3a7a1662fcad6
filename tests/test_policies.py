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
