"""SearchParams: the paper's derived quantities, the filter's Pfa models and validation."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from swarm.params import PFA_MODELS, SCENARIO_FIELDS, SearchParams, preset


def test_derived_values_at_defaults():
    p = SearchParams()
    # gamma = sqrt(ln(b/a) - 1/2) with b = 100, a = 3 (section III.C)
    assert p.gamma == pytest.approx(1.734, abs=1e-3)
    assert p.gamma == pytest.approx(math.sqrt(math.log(100 / 3) - 0.5), rel=1e-15)
    assert p.tau_b == pytest.approx(p.gamma * p.a / p.V0, rel=1e-15)
    assert math.isclose(p.L0, p.gamma * p.a, rel_tol=1e-15)
    # n = ln(p*) / ln(1 - exp(-L0/a)) = 15.418 at the defaults
    assert p.n == pytest.approx(15.418, abs=1e-3)
    assert round(p.n) == 15
    assert p.tau_d == pytest.approx(p.n * p.tau0)
    assert p.C == 100 * 100
    assert p.sensing_radius == pytest.approx(9.0)
    assert p.n_disc == 253


def test_n_for_last_flight_and_limits():
    p = SearchParams()
    assert p.n_for(p.L0) == p.n
    # docs/design.md: using the last flight's length for L0 makes n explode (2352 for a 20-cell jump)
    assert round(p.n_for(20.0)) == 2352
    assert p.n_for(10_000.0) == math.inf
    # n grows with L0
    assert p.n_for(3.0) < p.n_for(6.0) < p.n_for(12.0)


@pytest.mark.parametrize(("a", "expected"), [(1.0, 29), (2.0, 113), (3.0, 253), (4.0, 441)])
def test_n_disc_counts_cell_centres_in_the_disc(a, expected):
    p = SearchParams(a=a)
    radius = 3 * a
    reach = int(radius)
    hand = sum(1 for i in range(-reach, reach + 1) for j in range(-reach, reach + 1) if i * i + j * j <= radius**2)
    assert p.n_disc == hand == expected


@pytest.mark.parametrize(
    ("model", "inside", "outside"),
    [
        ("disc", 0.05, 0.0),
        ("literal", 0.05 / 253, 0.05 / 253),
        ("disc_tail", 0.05, 0.05 / 253),
        ("disc_scaled", 3 * 0.05 / 253, 0.0),
    ],
)
def test_pfa_models(model, inside, outside):
    p = SearchParams(pfa_model=model)
    assert p.pfa_literal == pytest.approx(0.05 / 253, rel=1e-15)
    assert p.pfa_inside == pytest.approx(inside, rel=1e-15)
    assert p.pfa_outside == pytest.approx(outside, rel=1e-15, abs=0.0)


def test_every_pfa_model_is_covered():
    assert set(PFA_MODELS) == {"disc", "literal", "disc_tail", "disc_scaled", "exact"}  # exact: test_posterior.py


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"a": 0.0}, "a"),
        ({"a": -1.0}, "a"),
        ({"b": 1}, "b"),
        ({"b": 0}, "b"),
        ({"b": 50.5}, "b"),
        ({"b": 50.0}, "b"),
        ({"b": True}, "b"),
        ({"zeta": 0.5}, "zeta"),
        ({"zeta": 0.4}, "zeta"),
        ({"zeta": 1.0}, "zeta"),
        ({"eps": 0.5}, "eps"),
        ({"eps": 0.0}, "eps"),
        ({"a": 70.0, "b": 100}, "a"),  # ln(100/70) = 0.357 <= 1/2: gamma undefined
        ({"pfa_model": "nope"}, "pfa_model"),
        ({"lam": -0.01}, "lam"),
        ({"lam": math.nan}, "lam"),
        ({"p_star": 1.0}, "p_star"),
        ({"A": 0}, "A"),
        ({"V0": 0.0}, "V0"),
        ({"t_max": -5.0}, "t_max"),
        ({"phase_length": "sometimes"}, "phase_length"),
        ({"L0_rule": "median"}, "L0_rule"),
        ({"clamp": 0.0}, "clamp"),
        ({"gain_window": 0.0}, "gain_window"),
        ({"target_D": -1.0}, "target_D"),
        ({"filter_D": -0.5}, "filter_D"),
        ({"filter_drift_x": math.inf}, "filter_drift_x"),
    ],
)
def test_validation_names_the_field(changes, field):
    with pytest.raises(ValueError, match=rf"^{field}="):
        SearchParams(**changes)


def test_gamma_boundary_is_exclusive():
    # ln(b/a) must exceed 1/2: just inside works, just outside fails
    limit = 100 / math.exp(0.5)
    # just inside: ln(b/a) - 1/2 = -ln(0.999), so gamma = sqrt(-ln 0.999) = 0.0316
    assert SearchParams(a=limit * 0.999).gamma == pytest.approx(math.sqrt(-math.log(0.999)), rel=1e-9)
    with pytest.raises(ValueError, match=r"^a="):
        SearchParams(a=limit * 1.001)


def test_frozen():
    p = SearchParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.a = 4.0  # type: ignore[misc]
    assert p.a == 3.0


def test_with_copies_and_validates_again():
    p = SearchParams()
    q = p.with_(a=4.0)
    assert q.a == 4.0 and p.a == 3.0
    assert q.gamma == pytest.approx(math.sqrt(math.log(25.0) - 0.5))
    with pytest.raises(ValueError, match=r"^zeta="):
        p.with_(zeta=0.3)


def test_to_dict_round_trips_through_json():
    p = SearchParams(a=4.0, pfa_model="literal", b=60)
    d = p.to_dict()
    # the motion and target-count fields only when set: the paper's mission's dict (and fingerprint) predates them
    assert set(d) == {f.name for f in dataclasses.fields(SearchParams)} - set(SCENARIO_FIELDS)
    assert SearchParams(**json.loads(json.dumps(d))) == p
    moving = p.with_(target_D=0.05, filter_drift_y=-0.01, targets=3)
    d = moving.to_dict()
    assert set(d) == {f.name for f in dataclasses.fields(SearchParams)} - set(SCENARIO_FIELDS) | {
        "target_D",
        "filter_drift_y",
        "targets",
    }
    assert SearchParams(**json.loads(json.dumps(d))) == moving
    assert moving.fingerprint() != p.with_(target_D=0.05, filter_drift_y=-0.01).fingerprint()


def test_presets():
    assert preset("paper") == SearchParams()
    lit = preset("literal", a=4.0)
    assert lit.pfa_model == "literal" and lit.a == 4.0
    with pytest.raises(ValueError, match="preset"):
        preset("nope")
    calibrated = preset("calibrated")
    assert (calibrated.pfa_model, calibrated.hit_cap) == ("literal", 3.4)
    # three capped detections are needed to declare from the prior at the defaults, two are not enough
    assert 2 * calibrated.hit_cap < calibrated.stop_logodds < 3 * calibrated.hit_cap


def test_the_detection_cap_is_validated_and_enters_the_fingerprint_only_when_set():
    with pytest.raises(ValueError, match=r"hit_cap=-1.0 is out of range: hit_cap must be >= 0"):
        SearchParams(hit_cap=-1.0)
    with pytest.raises(ValueError, match="hit_cap"):
        SearchParams(hit_cap=math.inf)
    assert "hit_cap" not in SearchParams().to_dict()
    assert SearchParams(hit_cap=3.4).to_dict()["hit_cap"] == 3.4
    assert SearchParams(hit_cap=3.4).fingerprint() != SearchParams().fingerprint()


def test_declarers_are_the_teams_business_not_the_fingerprints():
    # what a team does with its declarations changes no scan's evidence: a monitor need not know it, and the
    # team check (comms.wire.protocol.team_of, which carries the whole dict) compares it
    p = SearchParams()
    assert p.with_(declarers=2).fingerprint() == p.fingerprint()
    assert p.with_(declarers=2).to_dict() != p.to_dict()
