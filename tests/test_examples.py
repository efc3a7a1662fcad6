"""Every example runs to completion with a tiny budget (as a user would start it)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
"""Each example is a process of its own: about ten seconds in all."""

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(script: str, *args: str, cwd: Path) -> str:
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_single_search_example(tmp_path: Path) -> None:
    out = _run("single_search.py", "--seed", "3", "--out", "run.png", cwd=tmp_path)
    assert "declared" in out
    assert (tmp_path / "run.png").stat().st_size > 10_000


def test_compare_policies_example(tmp_path: Path) -> None:
    out = _run(
        "compare_policies.py", "--runs", "6", "--workers", "1", "--policies", "intermittent", "sweep", cwd=tmp_path
    )
    lines = out.strip().splitlines()
    assert lines[0].split()[0] == "policy"
    assert [line.split()[0] for line in lines[1:]] == ["intermittent", "sweep"]


def test_env_single_drone_example_matches_world(tmp_path: Path) -> None:
    out = _run("env_single_drone.py", "--seed", "1", cwd=tmp_path)
    assert out.strip().splitlines()[-1] == "identical"


def test_swarm_mission_example_writes_a_gif(tmp_path: Path) -> None:
    out = _run("swarm_mission.py", "--max-steps", "60", "--every", "20", "--out", "m.gif", cwd=tmp_path)
    assert "frames" in out
    assert (tmp_path / "m.gif").read_bytes()[:6] in (b"GIF87a", b"GIF89a")


@pytest.mark.zenoh
def test_custom_sensor_example_runs_a_real_mission_to_a_correct_declaration(tmp_path: Path) -> None:
    """A drone process whose scans come from user code (the runtime's sensor port), against a real world
    process on 127.0.0.1: the world judges its declaration."""
    verdict = json.loads(_run("custom_sensor_agent.py", "--target", "12,30", "--seed", "4", cwd=tmp_path))
    assert verdict["found"] is True and verdict["correct"] is True
    assert verdict["declared_cell"] == [12, 30] and verdict["scans"] > 0 and verdict["world_exit"] == 0


def test_random_policy_loop_example(tmp_path: Path) -> None:
    out = _run("random_policy_loop.py", "--steps", "40", cwd=tmp_path)
    assert "drone_2" in out


def test_gymnasium_example(tmp_path: Path) -> None:
    out = _run("gymnasium_single_drone.py", "--seed", "2", cwd=tmp_path)
    assert "declared" in out


def test_diagnose_fusion_example_writes_its_tables(tmp_path: Path) -> None:
    _run(
        "diagnose_fusion.py",
        "--runs",
        "3",
        "--drones",
        "2",
        "--targets",
        "2",
        "--workers",
        "1",
        "--out",
        "ft",
        cwd=tmp_path,
    )
    report = (tmp_path / "ft" / "REPORT.md").read_text()
    # two targets, two modes each, and the slow missions of the paper's target
    assert report.count("| (50, 50) |") == 2 and report.count("| (35, 60) |") == 2
    assert "ten slowest fused missions" in report
    assert (tmp_path / "ft" / "targets.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("script", "envs"), [("train_ppo.py", "2"), ("train_ppo_team.py", "1")], ids=["train_ppo.py", "train_ppo_team.py"]
)
def test_ppo_examples_smoke_train_and_evaluate(tmp_path: Path, script: str, envs: str) -> None:
    """A few hundred PPO steps, then the held-out evaluation beside both baselines on the same missions.

    PPO collects one whole rollout (``n_steps`` = 1024 per entry of the vector env) whatever ``--timesteps``:
    the single drone runs two missions side by side (a vector env of 2 entries); the team runs one, which is
    already a vector env of one entry per drone (4), so its rollout is 4096 steps, not 8192 (about 30 s on
    2 cores with two)."""
    for extra in ("stable_baselines3", "supersuit"):
        pytest.importorskip(extra, reason="the extra 'rl'")
    flags = ("--timesteps", "400", "--eval-seeds", "3", "--envs", envs, "--out", "out", "--json")
    out = _run(script, *flags, cwd=tmp_path)
    report = json.loads(out)
    assert report["timesteps"] == 400 and report["eval_seeds"][1] - report["eval_seeds"][0] == 3
    for name in ("learned", "intermittent", "random"):
        assert report[name]["runs"] == 3 and 0.0 <= report[name]["correct_rate"] <= 1.0
        assert 0.0 < report[name]["mean_search_time"] <= report["params"]["t_max"]
    assert (
        report["intermittent"]["learned_minus_baseline_ci95"][0]
        <= report["intermittent"]["learned_minus_baseline_search_time"]
    )
    assert (tmp_path / "out" / "learning_curve.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "policy.zip").is_file()
    assert json.loads((tmp_path / "out" / "evaluation.json").read_text()) == report


def test_team_example_trains_with_torchrl_and_evaluates(tmp_path: Path) -> None:
    """Cloning from 10 scripted missions, two MAPPO iterations of 500 env steps, then the held-out evaluation
    beside both baselines."""
    pytest.importorskip("torchrl", reason="the extra 'rl'")
    flags = ("--frames", "1000", "--frames-per-batch", "500", "--epochs", "1", "--minibatch", "250")
    flags += ("--bc-missions", "10", "--bc-epochs", "1", "--critic-warmup", "1")
    out = _run("train_team.py", *flags, "--eval-seeds", "3", "--out", "out", "--json", cwd=tmp_path)
    report = json.loads(out.strip().splitlines()[-1])
    for name in ("trained_mean", "random_mean", "scripted_mean"):
        assert 0.0 < report[name] <= 200.0
    low, high = report["paired_vs_random_ci95"]
    assert low <= report["paired_vs_random"] <= high and report["comparison"]["learned"]["runs"] == 3
    assert report["cloning"]["decisions"] > 0 and 0.0 <= report["cloning"]["agreement"] <= 1.0
    assert (tmp_path / "out" / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "out" / "policy.pt").is_file()
    assert json.loads((tmp_path / "out" / "learning_curve.json").read_text())[-1]["frames"] == 1000
