"""The documentation: a short README, the top-level files, and a site that builds strictly with a page for
every public module."""

from __future__ import annotations

import importlib.util
import pkgutil
import re
import shlex
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("swarm", "envs", "comms")
README_MAX_LINES = 250


@pytest.fixture(scope="module")
def gen_pages() -> ModuleType:
    """``docs/gen_pages.py``, the site's generator, imported without running it (it runs under mkdocs-gen-files)."""
    pytest.importorskip("mkdocs_gen_files")
    spec = importlib.util.spec_from_file_location("gen_pages", ROOT / "docs" / "gen_pages.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[spec.name]
    return module


def test_the_generator_documents_every_public_module(gen_pages: ModuleType) -> None:
    """Its list of public modules is every module Python's own walk of the packages finds whose dotted name has no
    part starting with ``_``."""
    walked = set(PACKAGES)
    for package in PACKAGES:
        found = pkgutil.walk_packages([str(ROOT / package)], prefix=f"{package}.")
        walked |= {info.name for info in found if not any(p.startswith("_") for p in info.name.split("."))}
    assert set(gen_pages.public_modules()) == walked


def test_the_readme_is_short_and_has_a_contents_list() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= README_MAX_LINES
    assert "**Contents:**" in text
    headings = {re.sub(r"[^a-z0-9 -]", "", h.lower()).replace(" ", "-") for h in re.findall(r"^## (.+)$", text, re.M)}
    for anchor in re.findall(r"\]\(#([^)]+)\)", text):
        assert anchor in headings, anchor


def test_the_readme_links_to_files_that_exist() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text):
        assert (ROOT / target).exists(), target


def test_licence_changelog_and_contributing_exist() -> None:
    assert "MIT License" in (ROOT / "LICENSE").read_text(encoding="utf-8")
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert "keepachangelog.com" in changelog and "## [Unreleased]" in changelog
    contributing = (ROOT / "CONTRIBUTING.md").read_text(encoding="utf-8")
    for topic in ("## Set-up", "## Tests: tiers and markers", "## Measuring and quoting a number", "layers"):
        assert topic in contributing


@pytest.mark.slow
def test_the_site_builds_strictly_with_an_api_page_for_every_public_module(
    tmp_path: Path, gen_pages: ModuleType
) -> None:
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    pytest.importorskip("mkdocs_gen_files")
    pytest.importorskip("mkdocs_literate_nav")
    pytest.importorskip("material")
    site = tmp_path / "site"
    built = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert built.returncode == 0, built.stderr[-3000:]
    for module in gen_pages.public_modules():
        page = site / "reference" / "api" / Path(*module.split(".")) / "index.html"
        assert page.is_file(), module
        # mkdocstrings rendered the module (its docstring's object), not an empty page
        assert f'id="{module}"' in page.read_text(encoding="utf-8"), module
    cli = (site / "reference" / "cli" / "index.html").read_text(encoding="utf-8")
    for command in ("reproduce", "mc", "swarm-mc", "scaling", "launch", "world", "agent", "monitor"):
        assert f'id="swarm-search-{command}"' in cli, command
    results = (site / "results" / "index.html").read_text(encoding="utf-8")
    assert "swarm-search reproduce --out docs/reproduction" in results


def test_ci_runs_the_readmes_two_set_up_commands_verbatim() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Set-up on a fresh machine", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"```bash\n(.+?)\n```", section, re.S)
    assert len(commands) == 2
    reproduce, tests = (c.strip() for c in commands)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert reproduce.startswith("python3 -m venv .venv && ") and reproduce.endswith("swarm-search reproduce")
    in_copy = reproduce.replace("python3 -m venv", 'cd "$copy" && python3 -m venv', 1)
    assert f"({in_copy})" in ci
    assert tests.split(" && ", 2)[2] + " || exit 1" in ci


def test_every_results_page_names_a_command_that_exists(gen_pages: ModuleType) -> None:
    """The results pages' commands (docs/gen_pages.py) are real: each ``swarm-search`` line parses with the command's
    own parser, each script exists, and each report the page shows is there."""
    from swarm.cli.dispatch import build_parser

    parser = build_parser()
    for result in gen_pages.RESULTS:
        directory = ROOT / "docs" / result.directory
        assert directory.is_dir(), result.directory
        if result.report is not None:
            assert (directory / result.report).is_file(), (result.directory, result.report)
        for line in result.command.splitlines():
            words = shlex.split(line.split(" > ")[0])
            if words[0] == "swarm-search":
                _, extras = parser.parse_known_args(words[1:])
                assert extras == [], (line, extras)
            elif words[0] == "python":
                assert (ROOT / words[1]).is_file(), line
            else:
                assert words[0] == "cp", line
