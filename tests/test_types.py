"""The module structure that the type annotations rely on (mypy itself runs in CI: see .ci/run)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from envs.rendering import render_ansi, render_rgb
from swarm.params import SearchParams
from swarm.world import Mission

ROOT = Path(__file__).resolve().parents[1]


def _imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, at any level (inside functions and ``if TYPE_CHECKING:`` too)."""
    modules: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            modules.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module is not None:
            modules.add(node.module)
    return modules


def test_rendering_does_not_import_the_environment() -> None:
    # the environment imports rendering; the other way round would be a cycle
    imported = _imported_modules(ROOT / "envs" / "rendering.py")
    assert not {m for m in imported if m == "envs.threat_search" or m.startswith("envs.threat_search.")}


def test_rendering_draws_a_mission_without_an_environment() -> None:
    params = SearchParams(b=20, a=2.0)
    mission = Mission(params, seed=1, n_drones=2, target=(5, 7))
    frame = render_rgb(mission, drone=1, pixels=40, comm_radius=100.0)
    assert frame.shape == (40, 40, 3) and frame.dtype == np.uint8
    text = render_ansi(mission, drone=1, width=20)
    assert text.splitlines()[0].startswith("t = 0.0  target (5, 7)")
    assert "drone_1 at" in text
