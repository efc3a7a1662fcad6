"""The environment's commands (envs/cli/commands.py): `swarm-search swarm-mc` and `swarm-search scaling` (strong
and weak), with tiny budgets."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.cli.dispatch import main
from swarm.params import SearchParams

SCRIPT = Path(sys.executable).parent / "swarm-search"
SMALL = ["--b", "30", "--a", "2", "--t-max", "2000", "--target", "11,19"]


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_swarm_mc_summary(tmp_path):
    done = cli(
        "swarm-mc",
        "--drones",
        "3",
        "--mode",
        "limited",
        "--runs",
        "6",
        "--workers",
        "1",
        "--json",
        "--no-progress",
        "--out",
        str(tmp_path),
        *SMALL,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["mode"] == "limited" and summary["n_drones"] == 3 and summary["runs"] == 6
    assert summary["comm"]["radius"] == 25.0 and summary["comm"]["loss"] == 0.2
    assert 0.0 <= summary["declared_rate"] <= 1.0
    assert (tmp_path / "runs.csv").read_text().splitlines()[0].count("messages_sent") == 1


@pytest.mark.slow
def test_scaling_writes_rows(tmp_path):
    done = cli(
        "scaling",
        "--runs",
        "4",
        "--drones",
        "1",
        "2",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(tmp_path),
        *SMALL,
    )
    assert done.returncode == 0, done.stderr
    rows = json.loads((tmp_path / "scaling.json").read_text())
    assert {(r["mode"], r["n_drones"]) for r in rows} == {
        (m, n) for m in ("independent", "fusion", "fusion+intent", "limited") for n in (1, 2)
    }
    for row in rows:
        assert {"mode", "n_drones", "runs", "mean_search_time", "declared_rate", "correct_rate"} <= set(row)
        assert row["runs"] == 4
        if row["mode"] != "independent":
            low, high = row["over_independent_ci95"]
            assert low <= row["over_independent"] <= high
    assert (tmp_path / "scaling.png").stat().st_size > 10_000
    assert "T(1)/T(N)" in (tmp_path / "scaling.md").read_text()


@pytest.mark.slow
def test_weak_scaling_writes_its_table_and_figure(tmp_path):
    done = cli(
        "scaling",
        "--weak",
        "--drones",
        "1",
        "4",
        "--runs",
        "4",
        "3",
        "--cells-per-drone",
        "400",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(tmp_path),
        "--a",
        "2",
        "--t-max",
        "2000",
    )
    assert done.returncode == 0, done.stderr
    study = json.loads((tmp_path / "weak_scaling.json").read_text())
    rows = study["rows"]
    assert [(r["mode"], r["n_drones"], r["b"], r["runs"]) for r in rows] == [("fusion", 1, 20, 4), ("fusion", 4, 40, 3)]
    for row in rows:
        assert row["cells_per_drone"] == 400
        assert row["mean_search_time_ci95"][0] <= row["mean_search_time"] <= row["mean_search_time_ci95"][1]
        for rate in ("declared", "correct"):
            low, high = row[f"{rate}_ci95"]
            assert 0.0 <= low <= row[f"{rate}_rate"] <= high <= 1.0
        assert 0.0 < row["core_seconds"] < 60.0 and row["wall_seconds_per_mission"] > 0.0
        assert row["peak_rss"] >= row["start_rss"] > 10 * 2**20  # an interpreter with numpy: tens of MiB at least
        assert row["bytes_per_cell_per_drone"] >= 0.0
    assert rows[0]["over_one"] == 1.0 and rows[1]["over_one"] > 0.0
    assert set(study["measures"]) == {"core_seconds", "peak_rss", "bytes_per_cell_per_drone"}
    table = (tmp_path / "weak_scaling.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| mode"))
    for column in ("T(N)/T(1)", "declared %", "correct %", "core-s / mission", "peak RSS MiB", "B / cell / drone"):
        assert column in header
    assert table.count("| fusion |") == 2 and "ru_maxrss" in table
    assert (tmp_path / "weak_scaling.png").stat().st_size > 10_000
    assert done.stdout.startswith("Weak scaling")


@pytest.mark.slow  # a bad command line as a process (the in-process ones below are quick)
def test_bad_mode_exits_with_a_message():
    done = cli("swarm-mc", "--mode", "telepathy", "--runs", "2", "--no-progress")
    assert done.returncode == 2 and "telepathy" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["scaling", "--modes", "fusion", "nope"], "swarm-search scaling: error: --modes: 'nope' is unknown: use "),
        (["swarm-mc", "--mode", "independent", "--loss", "0.1"], "swarm-search swarm-mc: error: --mode independent "),
        (["swarm-mc", "--link", "telegraph"], "swarm-search swarm-mc: error: --link: invalid choice: 'telegraph'"),
        (["scaling", "--policy-arg", "bogus=1"], "swarm-search scaling: error: --policy-arg bogus=1: policy "),
        (
            ["scaling", "--policy-arg", "nonsense"],
            "swarm-search scaling: error: --policy-arg: 'nonsense': give KEY=VALUE",
        ),
        (
            ["scaling", "--runs", "3", "4"],
            "swarm-search scaling: error: --runs: give one count (one per N is --weak's)",
        ),
        (
            ["scaling", "--cells-per-drone", "400"],
            "swarm-search scaling: error: --cells-per-drone: an option of --weak",
        ),
        (["scaling", "--weak", "--b", "50"], "swarm-search scaling: error: --b: --weak sets the sea's size from "),
        (
            ["scaling", "--weak", "--drones", "1", "4", "--runs", "1", "2", "3"],
            "swarm-search scaling: error: --runs: give one count, or one per N (2 with --drones)",
        ),
        (["scaling", "--weak", "--modes", "nope"], "swarm-search scaling: error: --modes: 'nope' is unknown: use "),
    ],
)
def test_bad_options_are_one_line_in_process(argv, line, capsys):
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(line) and err.count("\n") == 1, err


def test_scaling_passes_policy_arguments_to_every_mode(tmp_path, monkeypatch):
    from envs.cli import commands as envs_cli

    seen: list[dict[str, object]] = []
    monkeypatch.setattr(envs_cli, "scaling", lambda out, **kwargs: seen.append(kwargs["policy_kwargs"]))
    (tmp_path / "scaling.md").write_text("table\n")
    argv = ["scaling", "--runs", "2", "--drones", "2", "--policy-arg", "nearby_suspects=0.5", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert seen == [{"nearby_suspects": 0.5}]


def test_weak_scaling_defaults_to_the_issues_teams_with_fewer_runs_for_the_large_ones():
    import argparse

    from envs.cli.commands import _scaling_modes, _scaling_points, add_scaling_arguments

    parser = argparse.ArgumentParser()
    add_scaling_arguments(parser)
    weak = parser.parse_args(["--weak"])
    assert _scaling_points(weak) == [(1, 200), (4, 100), (16, 20), (64, 4), (256, 2)]
    assert _scaling_modes(weak) == ("fusion",)
    assert _scaling_points(parser.parse_args(["--weak", "--drones", "1", "9", "--runs", "5"])) == [(1, 5), (9, 5)]
    assert _scaling_points(parser.parse_args(["--weak", "--drones", "2", "16", "100", "1000"])) == [
        (2, 200),
        (16, 20),
        (100, 4),
        (1000, 2),
    ]
    assert _scaling_points(parser.parse_args([])) == [(1, 300), (2, 300), (4, 300), (8, 300)]


def test_weak_scaling_passes_one_count_per_team_and_its_sea(tmp_path, monkeypatch):
    from envs.cli import commands as envs_cli

    seen: list[dict[str, object]] = []
    monkeypatch.setattr(envs_cli, "weak_scaling", lambda out, **kwargs: seen.append(kwargs))
    (tmp_path / "weak_scaling.md").write_text("table\n")
    argv = ["scaling", "--weak", "--drones", "1", "9", "--runs", "5", "--cells-per-drone", "400"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    assert seen[0]["drones"] == (1, 9) and seen[0]["runs"] == [5, 5] and seen[0]["cells_per_drone"] == 400
    assert seen[0]["modes"] == ("fusion",)


def test_the_weak_sea_has_the_cells_per_drone():
    from envs.cli.experiments import weak_b

    assert [weak_b(n) for n in (1, 4, 16, 64, 256)] == [100, 200, 400, 800, 1600]
    assert [weak_b(n, 400) for n in (1, 2, 4)] == [20, 28, 40]


def test_the_scaling_table_names_what_differs_from_the_paper_as_options_to_rerun_it():
    from envs.cli.experiments import _table
    from swarm.params import preset

    default = _table([], SearchParams(), None, 0).splitlines()[0]
    assert "with `" not in default
    changed = _table([], preset("calibrated"), (35, 60), 0, None, {"suspect_radius": 9.0}).splitlines()[0]
    assert "with `--pfa-model literal --hit-cap 3.4 --policy-arg suspect_radius=9.0`" in changed
