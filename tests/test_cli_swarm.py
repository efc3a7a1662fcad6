"""The environment's commands (envs/cli/commands.py): `swarm-search swarm-mc` and `swarm-search scaling`, with tiny
budgets."""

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
    assert 0.0 <= summary["success_rate"] <= 1.0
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
        assert {"mode", "n_drones", "runs", "mean_search_time", "success_rate", "correct_rate"} <= set(row)
        assert row["runs"] == 4
        if row["mode"] != "independent":
            low, high = row["over_independent_ci95"]
            assert low <= row["over_independent"] <= high
    assert (tmp_path / "scaling.png").stat().st_size > 10_000
    assert "T(1)/T(N)" in (tmp_path / "scaling.md").read_text()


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


def test_the_scaling_table_names_what_differs_from_the_paper_as_options_to_rerun_it():
    from envs.cli.experiments import _table
    from swarm.params import preset

    default = _table([], SearchParams(), None, 0).splitlines()[0]
    assert "with `" not in default
    changed = _table([], preset("calibrated"), (35, 60), 0, None, {"suspect_radius": 9.0}).splitlines()[0]
    assert "with `--pfa-model literal --hit-cap 3.4 --policy-arg suspect_radius=9.0`" in changed
