"""``swarm-search``'s dispatcher and the model's commands (run, mc, reproduce), and their error handling.

The environment's commands are tested in test_cli_swarm.py; the process commands in test_processes.py,
test_launch.py, test_monitor.py and test_router.py.
"""

from __future__ import annotations

import argparse
import importlib
import json
import re
import subprocess
import sys
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

import pytest

from swarm.cli import dispatch
from swarm.cli.dispatch import GROUP, Command, build_parser, load_commands, main
from swarm.cli.reproduce import OPEN_CHOICES

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(sys.executable).parent / "swarm-search"
PNG = b"\x89PNG\r\n\x1a\n"
SUMMARY_KEYS = {
    "runs",
    "declared_rate",
    "correct_rate",
    "mean_search_time",
    "median_search_time",
    "runs_per_second",
    "params",
}
COMMANDS = [
    "reproduce",
    "run",
    "mc",
    "reliability",
    "phase-study",
    "swarm-mc",
    "scaling",
    "study",
    "team-study",
    "identities",
    "world",
    "agent",
    "launch",
    "monitor",
    "replay",
    "router",
]
"""Every command, in the order of ``swarm-search --help``."""


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout)


def declared() -> dict[str, str]:
    """The entry points of pyproject.toml's ``[project.entry-points."swarm_search.commands"]``: name -> value."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    section = text.split(f'[project.entry-points."{GROUP}"]', 1)[1].split("\n[", 1)[0]
    found = re.findall(r'^([\w-]+) = "([\w.]+:\w+)"$', section, flags=re.MULTILINE)
    return dict(found)


# --- the dispatcher ------------------------------------------------------------------------------------


def test_every_command_is_an_entry_point_of_a_cli_module():
    names = declared()
    assert sorted(names) == sorted(COMMANDS)
    for name, value in names.items():
        module = value.partition(":")[0]
        assert "cli" in module.split("."), f"{value}: a command lives in a cli package (the application layer)"
        command = EntryPoint(name, value, GROUP).load()
        assert isinstance(command, Command) and command.name == name
    # and every Command a module of a cli package defines is declared
    cli_modules = [
        ".".join(path.relative_to(ROOT).with_suffix("").parts)
        for package in ("swarm", "envs", "comms")
        for path in sorted((ROOT / package).rglob("*.py"))
        if "cli" in path.relative_to(ROOT).parts[:-1] and path.stem not in ("__init__", "__main__")
    ]
    defined = {
        f"{name}:{k}"
        for name in cli_modules
        for k, v in vars(importlib.import_module(name)).items()
        if isinstance(v, Command)
    }
    assert defined == set(names.values())


def test_the_installed_entry_points_are_pyprojects():
    # stale metadata (pyproject.toml changed, `pip install -e .` not run again) would hide or keep commands
    installed = {e.name: e.value for e in entry_points(group=GROUP)}
    assert installed == declared(), "run `pip install -e .` again to refresh the entry points"


def test_help_lists_every_command_in_order():
    proc = cli("--help")
    assert proc.returncode == 0, proc.stderr
    listed = re.findall(r"^    (\S+)\s", proc.stdout, flags=re.MULTILINE)
    assert listed == COMMANDS
    assert list(load_commands()) == COMMANDS


def test_every_command_is_a_subparser_of_the_one_parser(capsys):
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == COMMANDS
    for name in COMMANDS:
        with pytest.raises(SystemExit) as done:
            parser.parse_args([name, "--help"])
        assert done.value.code == 0
        assert capsys.readouterr().out.startswith(f"usage: swarm-search {name} ")


@pytest.mark.slow  # a bad command line as a process
def test_unknown_command_exits_2_with_one_line():
    proc = cli("teleport")
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("swarm-search: error: command: invalid choice: 'teleport'")
    assert all(repr(name) in proc.stderr for name in COMMANDS)


def test_unrecognized_arguments_are_the_commands_one_line(capsys):
    for argv, line in (
        (["run", "--bogus", "1"], "swarm-search run: error: unrecognized arguments: --bogus 1\n"),
        (["world", "--bogus"], "world: unrecognized arguments: --bogus\n"),
        (["replay", "x.jsonl"], "replay: the following arguments are required: --out\n"),
    ):
        with pytest.raises(SystemExit) as done:
            main(argv)
        assert done.value.code == 2
        assert capsys.readouterr().err == line


def test_no_installed_command_says_to_install(monkeypatch, capsys):
    monkeypatch.setattr(dispatch, "entry_points", lambda group: [])
    assert main(["run"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install -e ." in err and GROUP in err


def test_a_command_that_cannot_be_loaded_leaves_the_others(monkeypatch, capsys):
    found = [
        EntryPoint("run", "swarm.cli.commands:RUN", GROUP),
        EntryPoint("broken", "no_such_module_here:THING", GROUP),
        EntryPoint("wrong", "swarm.cli.commands:MC", GROUP),  # a Command named otherwise
        EntryPoint("twice", "swarm.cli.commands:RUN", GROUP),
        EntryPoint("twice", "swarm.cli.commands:MC", GROUP),
    ]
    monkeypatch.setattr(dispatch, "entry_points", lambda group: found)
    assert list(load_commands()) == ["run", "broken", "twice", "wrong"]
    assert "(unavailable: cannot load no_such_module_here:THING" in build_parser().format_help()
    argv = ["run", "--seed", "1", "--b", "30", "--a", "2", "--target", "20,9", "--policy", "random", "--json"]
    assert main(argv) == 0
    capsys.readouterr()
    for name, why in (("broken", "No module named"), ("wrong", "is command 'mc'"), ("twice", "declared twice")):
        with pytest.raises(SystemExit) as done:
            main([name])
        assert done.value.code == 1
        err = capsys.readouterr().err
        assert err.startswith(f"swarm-search {name}: error: ") and why in err and err.count("\n") == 1, err


@pytest.mark.slow
def test_python_m_swarm_cli_is_the_dispatcher():
    proc = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "mc", "--runs", "0"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert proc.stderr == "swarm-search mc: error: --runs: must be an integer >= 1, got '0'\n"


# --- run, mc, reproduce --------------------------------------------------------------------------------


def test_console_script_is_installed():
    assert SCRIPT.exists()


@pytest.mark.slow
def test_mc_writes_summary(tmp_path):
    out = tmp_path / "mc"
    proc = cli("mc", "--runs", "20", "--out", str(out), "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    printed = json.loads(proc.stdout)
    written = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS.issubset(written)
    assert written["runs"] == printed["runs"] == 20
    assert written["mean_search_time"] == printed["mean_search_time"]
    assert 0.0 <= written["declared_rate"] <= 1.0
    assert written["params"]["a"] == 3.0
    assert written["target"] == [35, 60]
    lines = (out / "runs.csv").read_text().splitlines()
    assert len(lines) == 21 and lines[0].startswith("seed,search_time")


@pytest.mark.slow
def test_mc_parameters_reach_the_scenario(tmp_path):
    proc = cli("mc", "--runs", "4", "--json", "--no-progress", "--a", "4", "--b", "60", "--target", "10,20")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["params"]["a"] == 4.0 and summary["params"]["b"] == 60
    assert summary["target"] == [10, 20]


@pytest.mark.slow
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


@pytest.mark.slow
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
def test_bad_values_exit_with_a_message(args, field, capsys):
    # in-process (the console script itself is run by the tests around): exit 2, one line naming the option
    with pytest.raises(SystemExit) as exited:
        main(args)
    err = capsys.readouterr().err
    assert exited.value.code == 2
    assert field in err and err.startswith(f"swarm-search {args[0]}: error: ") and err.count("\n") == 1


@pytest.mark.slow
def test_bad_policy_argument_exits_with_a_message():
    proc = cli("run", "--policy", "infotaxis", "--policy-arg", "foo=1")
    assert proc.returncode != 0
    assert "foo" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("command", [[], ["run"], ["mc"], ["reproduce"]])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exited:
        main([*command, "--help"])
    out = capsys.readouterr().out
    assert exited.value.code == 0
    assert out.startswith("usage: swarm-search")
    if command in (["run"], ["mc"]):
        assert "--pfa-model" in out and "--a A" in out


@pytest.mark.slow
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
        "--phase-runs",
        "5",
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
    assert [(c["choice"], c["alternative"]) for c in results["open_choices"]] == [
        (choice, label) for choice, label, _ in OPEN_CHOICES
    ]
    calibrated = next(c for c in results["open_choices"] if "calibrated" in c["alternative"])
    assert calibrated["changes"] == {"pfa_model": "literal", "hit_cap": 3.4}
    infotaxis = next(v for k, v in results["policies"].items() if "infotaxis" in k)
    assert infotaxis["runs"] == 3
