"""Every example runs to completion with a tiny budget (as a user would start it)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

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
