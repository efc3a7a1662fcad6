"""``swarm-search study`` (issue 11's experiments) on a small sea: what it writes and how rows pair up."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from envs.cli.study import StudySettings, _breakdown, moving_study, targets_study
from swarm.montecarlo import Scenario, monte_carlo
from swarm.params import SearchParams

SMALL = SearchParams(b=24, a=3.0, t_max=1500.0)
SETTINGS = StudySettings(runs=4, params=SMALL, workers=1, progress=False)


@pytest.mark.slow  # its study and two Monte Carlo runs to check it against, a figure: about 0.9 s
def test_the_moving_study_pairs_every_filter_with_the_static_one(tmp_path):
    rows = moving_study(tmp_path, SETTINGS, d_values=(0.0, 0.1), filters=("static", "matched", "double"))
    assert [(r["target_D"], r["filter"]) for r in rows] == [
        (0.0, "static"),
        (0.1, "static"),
        (0.1, "matched"),
        (0.1, "double"),
    ]
    assert [r["filter_D"] for r in rows] == [0.0, 0.0, 0.1, pytest.approx(0.2)]
    # the matched row is the Monte Carlo of its parameters on the same seeds, and its difference is paired
    matched = monte_carlo(Scenario(params=SMALL.with_(target_D=0.1, filter_D=0.1)), runs=4, workers=1)
    static = monte_carlo(Scenario(params=SMALL.with_(target_D=0.1)), runs=4, workers=1)
    assert rows[2]["declared_rate"] == matched.summary()["declared_rate"]
    diff = matched.times(declared_only=False) - static.times(declared_only=False)
    assert rows[2]["censored_minus_static"] == pytest.approx(float(np.mean(diff)))
    assert rows[2]["censored_mean_time"] == pytest.approx(float(np.mean(matched.times(declared_only=False))))
    assert "censored_minus_static" not in rows[1]
    summary = json.loads((tmp_path / "moving.json").read_text())
    assert summary["rows"] == json.loads(json.dumps(rows)) and "breakdown_D" in summary
    assert (tmp_path / "moving.png").stat().st_size > 0
    assert "| 0.1 | matched | 0.1 |" in (tmp_path / "moving.md").read_text()


def test_the_breakdown_is_the_least_d_where_the_static_filter_is_significantly_worse():
    def row(d: float, name: str, ci: list[float]) -> dict[str, object]:
        return {"target_D": d, "filter": name, "declared_ci95": ci}

    rows = [
        row(0.01, "static", [0.9, 0.99]),
        row(0.01, "matched", [0.95, 1.0]),
        row(0.1, "static", [0.5, 0.7]),
        row(0.1, "matched", [0.8, 0.9]),
        row(0.2, "static", [0.1, 0.2]),
        row(0.2, "matched", [0.8, 0.9]),
    ]
    assert _breakdown(rows) == 0.1
    assert _breakdown(rows[:2]) is None


@pytest.mark.slow  # four Monte Carlo rows and one to check them against, a figure: about 0.5 s
def test_the_targets_study_reports_each_k_for_one_drone_and_a_team(tmp_path):
    rows = targets_study(tmp_path, SETTINGS, counts=(1, 2), teams=(1, 2))
    assert [(r["targets"], r["n_drones"], r["mode"]) for r in rows] == [
        (1, 1, "single"),
        (2, 1, "single"),
        (1, 2, "fusion"),
        (2, 2, "fusion"),
    ]
    for r in rows:
        assert len(r["time_to_kth_target"]) == r["targets"]
        assert 0.0 <= r["all_found_rate"] <= r["declared_rate"] <= 1.0
    two = monte_carlo(Scenario(params=SMALL.with_(targets=2)), runs=4, workers=1).summary()
    assert rows[1]["time_to_kth_target"] == json.loads(json.dumps(two["time_to_kth_target"]))
    assert (tmp_path / "targets.png").stat().st_size > 0
    assert (tmp_path / "targets.md").read_text().count("\n| ") == 5  # header and 4 rows


@pytest.mark.slow  # two bad command lines, each a process of its own: about 0.8 s
def test_the_study_command_checks_its_options_before_any_work(tmp_path):
    script = str(Path(sys.executable).parent / "swarm-search")
    done = subprocess.run(
        [script, "study", "--runs", "2", "--D", "-0.1", "--out", str(tmp_path / "s")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "--D" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "s").exists()
    done = subprocess.run(
        [script, "study", "--runs", "2", "--b", "3", "--a", "1", "--counts", "10", "--out", str(tmp_path / "s")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "--counts: 10 targets do not fit in 9 cells" in done.stderr
