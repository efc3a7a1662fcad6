"""The layers of docs/design.md, read in the source: every ``import`` of every module of ``swarm``, ``envs``
and ``comms`` (at the top, in function bodies, under ``if TYPE_CHECKING:``), then checked at import time.

The rules (:func:`violations`):

- ``swarm`` (the model) imports nothing of ``envs``, ``comms``, ``zenoh``, ``pettingzoo``, ``gymnasium``;
- ``comms`` imports nothing of ``envs``, ``pettingzoo``, ``gymnasium``;
- ``envs`` imports no ``zenoh`` and no comms module but the wire (:data:`WIRE`);
- the wire modules of ``comms`` (:data:`WIRE`) and every module of ``envs`` reach no ``zenoh``, through any
  chain of the three packages' modules they import (a package's ``__init__`` included);
- the command-line modules (:data:`CLI`) and the dispatcher (:data:`DISPATCHER`) are imported only by the
  command-line modules (they alone import across to build commands); the dispatcher imports none of them,
  nor anything of ``envs`` or ``comms`` (it loads the commands' entry points by name).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("swarm", "envs", "comms")
MODEL_MUST_NOT = ("envs", "comms", "zenoh", "pettingzoo", "gymnasium")
COMMS_MUST_NOT = ("envs", "pettingzoo", "gymnasium")
WIRE = frozenset(
    {
        "comms",
        "comms.message",
        "comms.codec",
        "comms.bus",
        "comms.peer",
        "comms.protocol",
        "comms.recording",
        "comms.intake",
    }
)
"""The comms modules that need no Zenoh: a drone's message rules, its bytes, the simulated links, the keys and
sealing, the checks of what arrives, the recordings. The rest of comms (``auth``, ``options``, ``zenoh_bus``,
``world``, ``agent``, ``launch``, ``monitor``, ``router``, ``cli``) are the processes and their transport."""
CLI = frozenset({"swarm.cli", "envs.cli", "comms.cli"})
"""The modules that build the commands of ``swarm-search`` (the entry points of pyproject.toml name them)."""
DISPATCHER = "swarm.commands"


@dataclass(frozen=True)
class Import:
    importer: str
    name: str
    """The module imported (``from a.b import c``: ``a.b.c``, which may name ``a.b``'s attribute ``c``)."""
    line: int


def _within(name: str, roots: tuple[str, ...] | frozenset[str]) -> bool:
    return any(name == root or name.startswith(root + ".") for root in roots)


def _resolve(importer: str, is_package: bool, level: int, module: str | None) -> str:
    """The absolute name of a relative import ``from <level dots><module> import ...`` in ``importer``."""
    base = importer.split(".") if is_package else importer.split(".")[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join([*base, *([module] if module else [])])


def imports_of(importer: str, source: str, is_package: bool = False) -> Iterator[Import]:
    """Every import of a module's source, wherever it stands, and ``importlib.import_module("...")`` or
    ``__import__("...")`` of a literal name."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(importer, alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(importer, is_package, node.level, node.module) if node.level else (node.module or "")
            yield Import(importer, base, node.lineno)
            for alias in node.names:
                if alias.name != "*":
                    yield Import(importer, f"{base}.{alias.name}", node.lineno)
        elif (
            isinstance(node, ast.Call)
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and (
                (isinstance(node.func, ast.Name) and node.func.id in ("import_module", "__import__"))
                or (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
            )
        ):
            yield Import(importer, node.args[0].value, node.lineno)


def _local(name: str, modules: Mapping[str, str]) -> str | None:
    """The module of the packages that ``name`` imports (the longest prefix that is one), if any."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in modules:
            return candidate
    return None


def _with_parents(module: str) -> list[str]:
    """``a.b.c`` and the packages its import runs first: ``a``, ``a.b``."""
    parts = module.split(".")
    return [".".join(parts[:end]) for end in range(1, len(parts) + 1)]


def violations(modules: Mapping[str, str], packages: frozenset[str] = frozenset()) -> list[str]:
    """Every break of the layering rules in ``modules`` (dotted name -> source), one line each:
    ``<file>:<line>: <module> imports <name>: <rule>``. ``packages``: the names that are packages
    (``__init__``), for relative imports."""
    found: dict[tuple[str, int, str], str] = {}  # one line per import statement and rule
    edges: dict[str, list[Import]] = {}
    for module, source in modules.items():
        edges[module] = list(imports_of(module, source, module in packages or module in PACKAGES))

    def report(imp: Import, rule: str) -> None:
        path = imp.importer.replace(".", "/") + ("/__init__.py" if imp.importer in packages else ".py")
        found.setdefault((path, imp.line, rule), f"{path}:{imp.line}: {imp.importer} imports {imp.name}: {rule}")

    for module, imports in edges.items():
        for imp in imports:
            name, local = imp.name, _local(imp.name, modules)
            if _within(module, ("swarm",)) and _within(name, MODEL_MUST_NOT):
                report(imp, "the model (swarm) imports nothing of envs, comms, zenoh, pettingzoo, gymnasium")
            if _within(module, ("comms",)) and _within(name, COMMS_MUST_NOT):
                report(imp, "comms imports nothing of envs, pettingzoo, gymnasium")
            if _within(module, ("envs",)) and _within(name, ("zenoh",)):
                report(imp, "envs imports no zenoh")
            if _within(module, ("envs",)) and _within(name, ("comms",)) and (local or "comms") not in WIRE:
                report(imp, f"envs imports no comms process module (only the wire: {', '.join(sorted(WIRE))})")
            if local in CLI | {DISPATCHER} and local != module and module not in CLI:
                report(imp, f"only the command-line modules ({', '.join(sorted(CLI))}) import {local}")
            if module == DISPATCHER and (local in CLI or _within(name, ("envs", "comms"))):
                report(imp, "the dispatcher imports no command (it loads their entry points by name)")

    # reach: the modules an import of `start` runs (their parent packages included) and how
    for start in sorted(m for m in modules if m in WIRE or _within(m, ("envs",))):
        via: dict[str, list[str]] = {start: [start]}
        todo = [start]
        while todo:
            current = todo.pop()
            for imp in edges.get(current, ()):
                if _within(imp.name, ("zenoh",)):
                    chain = " -> ".join(via[current])
                    report(
                        imp,
                        f"{start} reaches zenoh through {chain}: the wire and envs run where Zenoh is not installed",
                    )
                local = _local(imp.name, modules)
                for reached in _with_parents(local) if local else ():
                    if reached in modules and reached not in via:
                        via[reached] = [*via[current], reached]
                        todo.append(reached)
    return sorted(found.values())


def _package_sources() -> tuple[dict[str, str], frozenset[str]]:
    modules: dict[str, str] = {}
    packages: set[str] = set()
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
                packages.add(".".join(parts))
            modules[".".join(parts)] = path.read_text(encoding="utf-8")
    return modules, frozenset(packages)


# --- the packages as they are ------------------------------------------------------------------------


def test_the_packages_keep_their_layers():
    modules, packages = _package_sources()
    assert {"swarm.commands", "swarm.cli", "envs.cli", "comms.cli", *WIRE} <= set(modules)
    assert violations(modules, packages) == []


@pytest.mark.slow
def test_every_comms_module_is_wire_or_process_and_the_wire_list_is_exact():
    # a comms module outside WIRE must need Zenoh (directly or through the modules it imports): otherwise it
    # belongs in WIRE, where the check above keeps it free of Zenoh
    modules, packages = _package_sources()
    processes = sorted(m for m in modules if _within(m, ("comms",)) and m not in WIRE)
    assert processes, "comms has no process module"
    for module in processes:
        probe = dict(modules)
        probe["envs.probe"] = f"import {module}\n"
        assert any("reaches zenoh" in v for v in violations(probe, packages)), f"{module} needs no Zenoh: add to WIRE"


# --- the checker fails on purpose ----------------------------------------------------------------------


def _minimal() -> dict[str, str]:
    return {"swarm": "", "envs": "", "comms": "", "comms.bus": "", "comms.world": "import zenoh\n"}


def test_the_checker_sees_an_import_inside_a_function():
    modules = {**_minimal(), "swarm.x": "def f():\n    import comms\n\n\ndef g():\n    from comms.bus import X\n"}
    found = violations(modules)
    assert any(v.startswith("swarm/x.py:2: swarm.x imports comms: the model") for v in found), found
    assert any(v.startswith("swarm/x.py:6: swarm.x imports comms.bus: the model") for v in found), found
    assert violations(_minimal()) == []


def test_the_checker_sees_type_checking_relative_and_dynamic_imports():
    modules = {
        **_minimal(),
        "swarm.y": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from envs import threat_search\n",
        "comms.codec": "from . import world\n",
        "envs.z": "import importlib\n\ndef f():\n    return importlib.import_module('pettingzoo.zenoh_free')\n",
        "envs.w": "def f():\n    from comms.world import run_world\n",
    }
    found = "\n".join(violations(modules))
    assert "swarm/y.py:3: swarm.y imports envs: the model" in found
    # `from . import world` in comms/codec.py, resolved: reported at the import of zenoh it leads to
    assert (
        "comms/world.py:1: comms.world imports zenoh: comms.codec reaches zenoh through comms.codec -> comms.world"
        in (found)
    )
    assert "envs/w.py:2: envs.w imports comms.world: envs imports no comms process module" in found
    assert "envs.w reaches zenoh" in found
    assert "envs/z.py" not in found  # pettingzoo is envs' own
    dynamic = violations({**_minimal(), "swarm.d": "import importlib\nimportlib.import_module('zenoh')\n"})
    assert any(v.startswith("swarm/d.py:2: swarm.d imports zenoh") for v in dynamic), dynamic


def test_the_checker_follows_chains_and_guards_the_commands():
    modules = {
        **_minimal(),
        "comms.peer": "import comms.helper\n",
        "comms.helper": "def f():\n    import zenoh.handlers\n",
        "swarm.cli": "",
        "swarm.commands": "def f():\n    import comms.cli\n",
        "comms.cli": "from swarm.commands import Command\n",
        "envs.cli": "from swarm.cli import checked\n",
        "envs.threat_search": "from swarm import cli\n",
    }
    found = "\n".join(violations(modules))
    # the wire's peer reaches zenoh through a helper, only inside a function of it
    assert "comms/helper.py:2: comms.helper imports zenoh.handlers: comms.peer reaches zenoh through comms.peer ->" in (
        found
    )
    assert "swarm/commands.py:2: swarm.commands imports comms.cli: the model" in found
    assert "swarm/commands.py:2: swarm.commands imports comms.cli: the dispatcher imports no command" in found
    assert "envs/threat_search.py:1: envs.threat_search imports swarm.cli: only the command-line modules" in found
    assert "comms/cli.py" not in found and "envs/cli.py" not in found  # the CLI modules import across


# --- at import time ------------------------------------------------------------------------------------


def test_swarm_imports_neither_pettingzoo_nor_zenoh():
    code = (
        "import sys, swarm, swarm.cli, swarm.commands, swarm.reproduce, swarm.fusion, swarm.world;"
        "bad = [m for m in ('pettingzoo', 'gymnasium', 'zenoh', 'envs', 'comms') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_wire_the_peer_and_recordings_need_no_zenoh():
    # a drone's logic, its bytes and a recording's replay run where Zenoh is not installed
    code = (
        "import sys, comms.message, comms.codec, comms.peer, comms.bus, comms.protocol, comms.recording,"
        " comms.intake;"
        "bad = [m for m in ('zenoh', 'pettingzoo', 'gymnasium', 'envs') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_commands_load_no_zenoh_until_a_process_command_is_asked_for():
    # every command is listed (the CLI modules loaded), the model's parsed: Zenoh's modules are not loaded
    code = (
        "import sys; from swarm.commands import build_parser; p = build_parser();"
        "p.format_help(); p.parse_args(['run', '--a', '2']); p.parse_args(['swarm-mc']);"
        "bad = [m for m in sys.modules if m.split('.')[0] == 'zenoh' or m in ('comms.options', 'comms.world')];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
