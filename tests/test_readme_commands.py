"""Every command of the README runs as written.

Each code block of the README outside its set-up section (whose two commands CI runs verbatim, `.ci/run`) is run
here as the reader would: a ``bash`` block line by line in a fresh directory, a ``python`` block as a script. The
commands of a block meant for separate shells (a world and its agents started by hand) are started together. A
block passes when every command exits 0.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")
SEPARATE_SHELLS = re.compile(r"^swarm-search (world|agent) ")
"""Commands the README starts one per shell: they run at once here."""
BLOCK_TIMEOUT = 300.0


@dataclass(frozen=True)
class Block:
    section: str
    language: str
    text: str

    @property
    def processes(self) -> bool:
        return any(word in self.text for word in ("launch", "world", "agent", "monitor"))


def readme_blocks() -> list[Block]:
    blocks = []
    for section in re.split(r"^## ", README, flags=re.M)[1:]:
        title = section.splitlines()[0]
        if title.startswith("Set-up"):
            continue
        for language, text in re.findall(r"```(bash|python)\n(.*?)\n```", section, re.S):
            blocks.append(Block(title, language, text))
    return blocks


def bash_script(block: Block) -> str:
    """The block as one script: continuation lines joined, separate shells' commands started at once and waited
    for (each must exit 0)."""
    lines = re.sub(r"\\\n\s*", "", block.text).splitlines()
    script = ["set -e", "pids=()"]
    for line in lines:
        if SEPARATE_SHELLS.match(line):
            script.append(f"{line} & pids+=($!)")
        elif line.rstrip().endswith("&"):
            script.append(f"{line} background=$!")
        else:
            script.append(line)
    script.append('for pid in "${pids[@]}"; do wait "$pid"; done')
    script.append('if [ -n "${background:-}" ]; then wait "$background"; fi')
    return "\n".join(script)


def _params(blocks: list[Block]) -> list[object]:
    params = []
    for i, block in enumerate(blocks):
        marks = [pytest.mark.slow] + ([pytest.mark.zenoh] if block.processes else [])
        params.append(pytest.param(block, id=f"{i}-{block.section.split()[0].lower()}-{block.language}", marks=marks))
    return params


def test_the_readme_has_a_block_for_each_quick_start() -> None:
    sections = {b.section for b in readme_blocks()}
    assert {"Reproduce the paper", "Multi-drone experiments", "Drones as Zenoh processes"} <= sections


@pytest.mark.parametrize("block", _params(readme_blocks()))
def test_the_readmes_commands_run_as_written(block: Block, tmp_path: Path) -> None:
    env = dict(os.environ)
    # the commands of this interpreter's environment (the venv the README's set-up made), first on PATH
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    python = block.language == "python"
    command = [sys.executable, "-c", block.text] if python else ["bash", "-c", bash_script(block)]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=BLOCK_TIMEOUT)
    assert done.returncode == 0, f"{block.text}\n--- stdout\n{done.stdout[-2000:]}\n--- stderr\n{done.stderr[-3000:]}"
    assert "Traceback" not in done.stderr
