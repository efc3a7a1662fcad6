"""The ``swarm-search`` console script: run, mc, reproduce, and its error handling."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.cli import main

SCRIPT = Path(sys.executable).parent / "swarm-search"
PNG = b"\x89PNG\r\n\x1a\n"
SUMMARY_KEYS = {
    "runs",
    "success_rate",
    "correct_rate",
    "mean_search_time",
    "median_search_time",
    "runs_per_second",
    "params",
}


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout)


def test_console_script_is_installed():
    assert SCRIPT.exists()


def test_mc_writes_summary(tmp_path):
    out = tmp_path / "mc"
    proc = cli("mc", "--runs", "20", "--out", str(out), "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    printed = json.loads(proc.stdout)
    written = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS.issubset(written)
    assert written["runs"] == printed["runs"] == 20
    assert written["mean_search_time"] == printed["mean_search_time"]
    assert 0.0 <= written["success_rate"] <= 1.0
    assert written["params"]["a"] == 3.0
    assert written["target"] == [35, 60]
    lines = (out / "runs.csv").read_text().splitlines()
    assert len(lines) == 21 and lines[0].startswith("seed,search_time")


def test_mc_parameters_reach_the_scenario(tmp_path):
    proc = cli("mc", "--runs", "4", "--json", "--no-progress", "--a", "4", "--b", "60", "--target", "10,20")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["params"]["a"] == 4.0 and summary["params"]["b"] == 60
    assert summary["target"] == [10, 20]


def test_run_prints_a_json_row():
    proc = cli("run", "--seed", "3", "--json")
    assert proc.returncode == 0, proc.stderr
    row = json.loads(proc.stdout)
    assert row["seed"] == 3
    assert (row["target_x"], row["target_y"]) == (35, 60)
    assert {"search_time", "declared", "correct", "scans", "flights"} <= set(row)
    # the same run in this process gives the same row
    from swarm.params import SearchParams
    from swarm.world import PAPER_TARGET, World

    assert row == json.loads(json.dumps(World(SearchParams(), seed=3, target=PAPER_TARGET).run().row()))


def test_run_plot_creates_a_png(tmp_path):
    path = tmp_path / "run.png"
    proc = cli("run", "--seed", "3", "--b", "40", "--a", "2", "--target", "30,10", "--plot", str(path))
    assert proc.returncode == 0, proc.stderr
    assert path.read_bytes()[:8] == PNG
    assert path.stat().st_size > 5000
    assert "declared" in proc.stdout or "timed out" in proc.stdout


def test_main_in_process(capsys):
    assert (
        main(["run", "--seed", "1", "--b", "30", "--a", "2", "--target", "20,9", "--policy", "random", "--json"]) == 0
    )
    row = json.loads(capsys.readouterr().out)
    assert row["seed"] == 1 and (row["target_x"], row["target_y"]) == (20, 9)


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["run", "--a", "-1"], "a="),
        (["run", "--zeta", "0.4"], "zeta"),
        (["mc", "--zeta", "0.4", "--runs", "2", "--no-progress"], "zeta"),
        (["run", "--pfa-model", "nope"], "pfa-model"),
        (["run", "--eps", "0.7"], "eps"),
        (["run", "--b", "50.5"], "--b"),
        (["run", "--target", "200,5"], "target"),
        (["run", "--target", "x"], "target"),
        (["mc", "--runs", "0", "--no-progress"], "runs"),
    ],
)
def test_bad_values_exit_with_a_message(args, field):
    proc = cli(*args)
    assert proc.returncode != 0
    assert field in proc.stderr
    assert "error" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_bad_policy_argument_exits_with_a_message():
    proc = cli("run", "--policy", "infotaxis", "--policy-arg", "foo=1")
    assert proc.returncode != 0
    assert "foo" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("command", [[], ["run"], ["mc"], ["reproduce"]])
def test_help(command):
    proc = cli(*command, "--help")
    assert proc.returncode == 0
    assert proc.stdout.startswith("usage: swarm-search")
    if command in (["run"], ["mc"]):
        assert "--pfa-model" in proc.stdout and "--a A" in proc.stdout


def test_no_command_is_an_error():
    proc = cli()
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_reproduce_writes_figures_report_and_results(tmp_path):
    out = tmp_path / "rep"
    proc = cli(
        "reproduce",
        "--out",
        str(out),
        "--runs",
        "30",
        "--sweep-runs",
        "10",
        "--infotaxis-runs",
        "3",
        "--no-progress",
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    figures = [
        "fig1_threat_map.png",
        "fig2_single_run.png",
        "fig3_histogram.png",
        "fig4_search_time_vs_a.png",
        "fig5_policies.png",
    ]
    for name in figures:
        assert (out / name).read_bytes()[:8] == PNG, name
    report = (out / "REPORT.md").read_text()
    assert report.startswith("# Reproduction")
    for name in figures:
        assert name in report
    assert report.strip() in proc.stdout
    results = json.loads((out / "results.json").read_text())
    assert {"paper", "params", "figure1", "figure2", "figure3", "figure4", "policies", "open_choices"} <= set(results)
    assert results["figure3"]["runs"] == 30
    assert set(results["figure4"]) == {"2", "3", "4", "5", "6"}
    assert results["figure4"]["2"]["runs"] == 10
    assert len(results["open_choices"]) == 5
    infotaxis = next(v for k, v in results["policies"].items() if "infotaxis" in k)
    assert infotaxis["runs"] == 3
