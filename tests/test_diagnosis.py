"""The fusion-tail study (:mod:`envs.cli.diagnosis`): its passes by hand, and missions unchanged by watching them."""

from __future__ import annotations

import math

import pytest

from envs.cli.diagnosis import PASS_GAP, TailScenario, _passes
from envs.cli.experiments import SwarmScenario
from swarm.params import SearchParams


def test_passes_by_hand() -> None:
    a = 3.0
    # (time, drone, distance, detections on the target, p_target after)
    near = [
        (5.0, 0, 6.0, 0, 0.45),
        (6.0, 1, 3.0, 1, 0.60),
        (7.0, 0, 6.0, 0, 0.40),
        (7.0 + PASS_GAP + 1.0, 2, 1.0, 1, 0.90),
    ]
    row = _passes(near, found=20.0, a=a)
    assert row["approach"] == 5.0 and row["approach_to_find"] == 15.0
    assert row["failed_passes"] == 1.0  # the gap of more than PASS_GAP ended the first pass
    assert row["first_pass_drones"] == 2.0 and row["first_pass_detections"] == 1.0
    assert row["first_pass_expected"] == pytest.approx(2 * math.exp(-2.0) + math.exp(-1.0))
    assert row["first_pass_min_distance"] == 3.0 and row["p_after_first_pass"] == 0.40


def test_a_mission_nobody_approached() -> None:
    row = _passes([], found=10.0, a=3.0)
    assert math.isnan(row["approach"]) and row["failed_passes"] == 0.0


@pytest.mark.parametrize("mode", ["fusion", "independent"])
def test_watching_does_not_change_the_mission(mode: str) -> None:
    params = SearchParams(b=40, a=3.0, t_max=2000.0)
    for seed in (0, 1):
        watched = TailScenario(params, n_drones=3, mode=mode, target=(12, 25)).run(seed)
        plain = SwarmScenario(params, n_drones=3, mode=mode, target=(12, 25)).run(seed)
        assert watched["search_time"] == plain["search_time"] and watched["correct"] == plain["correct"]
        assert (watched["target_x"], watched["target_y"]) == (12.0, 25.0)
