"""The layers, by folder, read in the source: every ``import`` of every module of ``swarm``, ``envs`` and
``comms`` (at the top, in function bodies, under ``if TYPE_CHECKING:``, a package's ``__init__`` too), then
checked at import time.

The folders (:func:`violations` checks them):

- ``swarm/`` but ``swarm/cli/``: the model. It imports nothing of ``envs``, ``comms``, ``zenoh``,
  ``pettingzoo``, ``gymnasium``, nor of ``swarm.cli``; and ``import swarm`` loads none of ``argparse``,
  ``socket``, ``multiprocessing``, ``zenoh``, ``ray``.
- ``swarm/cli/``, ``envs/cli/``, ``comms/cli/``: the application (the command line, its options, studies,
  reports, plots). No module outside a ``cli`` package (or a ``cli.py``) imports one: only the entry points
  of ``pyproject.toml`` name them. The dispatcher (``swarm.cli.dispatch``) imports no command module and
  nothing of ``envs`` or ``comms`` (it loads the commands' entry points by name).
- ``comms/wire/``: bytes, messages, the simulated links, a drone's message rules. No Zenoh: it reaches no
  ``zenoh`` through any chain of imports, and imports nothing of ``comms.net`` or ``comms.processes``.
- ``comms/net/``: the Zenoh transport, admission, the router. It may import ``zenoh`` and ``comms.wire``,
  not ``comms.processes``, nor ``argparse``.
- ``comms/processes/``: the world, the agent, the launcher, the monitor: ``comms.wire``, ``comms.net`` and
  ``swarm``.
- ``comms`` imports nothing of ``envs``, ``pettingzoo``, ``gymnasium``; every module of ``comms`` is in one
  of its folders (``wire``, ``net``, ``processes``, ``cli``) or is its ``__init__``.
- ``envs/``: no ``zenoh`` (reached through any chain of imports either), and nothing of ``comms`` but
  ``comms.wire``.
- ``argparse`` is imported only by command-line modules (a file named ``cli.py`` or inside a package named
  ``cli``), and no function outside them has a parameter annotated ``argparse.Namespace``.
- No import circle between the modules of the three packages (:func:`import_cycles`).
"""

from __future__ import annotations

import ast
import itertools
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("swarm", "envs", "comms")
MODEL_MUST_NOT = ("envs", "comms", "zenoh", "pettingzoo", "gymnasium", "swarm.cli")
COMMS_MUST_NOT = ("envs", "pettingzoo", "gymnasium")
COMMS_FOLDERS = ("comms.wire", "comms.net", "comms.processes", "comms.cli")
"""The layers of comms, bottom up; a module of comms is its ``__init__`` or in one of them."""
WIRE_MUST_NOT = ("comms.net", "comms.processes")
NET_MUST_NOT = ("comms.processes", "argparse")
DISPATCHER = "swarm.cli.dispatch"
IMPORT_SWARM_LOADS_NONE = ("argparse", "socket", "multiprocessing", "zenoh", "ray")
"""What ``import swarm`` must not load (besides envs, comms, PettingZoo, Gymnasium and ``swarm.cli``)."""


@dataclass(frozen=True)
class Import:
    importer: str
    name: str
    """The module imported (``from a.b import c``: ``a.b.c``, which may name ``a.b``'s attribute ``c``)."""
    line: int


def _within(name: str, roots: tuple[str, ...] | frozenset[str]) -> bool:
    return any(name == root or name.startswith(root + ".") for root in roots)


def is_model(module: str) -> bool:
    """A module of the model: in ``swarm/`` but not in ``swarm/cli/``."""
    return _within(module, ("swarm",)) and not _within(module, ("swarm.cli",))


def is_cli(module: str) -> bool:
    """A command-line module: a file named ``cli.py``, or a module of a package named ``cli``."""
    return "cli" in module.split(".")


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


def _names_namespace(annotation: ast.expr | None) -> bool:
    """Whether an annotation mentions ``Namespace`` (``argparse.Namespace``, ``Namespace | None``, a string)."""
    if annotation is None:
        return False
    for node in ast.walk(annotation):
        if isinstance(node, ast.Name) and node.id == "Namespace":
            return True
        if isinstance(node, ast.Attribute) and node.attr == "Namespace":
            return True
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            try:
                inner = ast.parse(node.value, mode="eval").body
            except SyntaxError:
                continue
            if _names_namespace(inner):
                return True
    return False


def namespace_parameters(source: str) -> Iterator[tuple[int, str, str]]:
    """``(line, function, parameter)`` of every parameter annotated with a ``Namespace``."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            every = [*a.posonlyargs, *a.args, *a.kwonlyargs, *(x for x in (a.vararg, a.kwarg) if x is not None)]
            for arg in every:
                if _names_namespace(arg.annotation):
                    yield node.lineno, node.name, arg.arg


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


def _path(module: str, packages: frozenset[str]) -> str:
    return module.replace(".", "/") + ("/__init__.py" if module in packages or module in PACKAGES else ".py")


def _edges(modules: Mapping[str, str], packages: frozenset[str]) -> dict[str, list[Import]]:
    return {m: list(imports_of(m, source, m in packages or m in PACKAGES)) for m, source in modules.items()}


def _rules(module: str, imp: Import, local: str | None) -> Iterator[str]:
    """The rules ``imp`` (an import of ``module``, of the packages' module ``local`` if any) breaks."""
    name = imp.name
    if is_model(module) and _within(name, MODEL_MUST_NOT):
        yield "the model (swarm/ but swarm/cli/) imports nothing of " + ", ".join(MODEL_MUST_NOT)
    if local is not None and is_cli(local) and not is_cli(module):
        yield f"only a command-line module imports {local} (a module of a cli package; the entry points name them)"
    if _within(name, ("argparse",)) and not is_cli(module):
        yield "argparse is imported only by the command-line modules (cli.py, or a package named cli)"
    command_module = local is not None and is_cli(local) and local.rsplit(".", 1)[-1] == "commands"
    if module == DISPATCHER and (command_module or _within(name, ("envs", "comms"))):
        yield "the dispatcher imports no command module (it loads their entry points by name)"
    if _within(module, ("comms",)) and _within(name, COMMS_MUST_NOT):
        yield "comms imports nothing of " + ", ".join(COMMS_MUST_NOT)
    if _within(module, ("comms.wire",)) and _within(name, WIRE_MUST_NOT):
        yield "comms.wire imports nothing of " + ", ".join(WIRE_MUST_NOT)
    if _within(module, ("comms.net",)) and _within(name, NET_MUST_NOT):
        yield "comms.net imports nothing of " + ", ".join(NET_MUST_NOT)
    if _within(module, ("envs",)) and _within(name, ("zenoh",)):
        yield "envs imports no zenoh"
    if _within(module, ("envs",)) and _within(name, ("comms",)) and not _within(local or name, ("comms.wire",)):
        yield "envs imports nothing of comms but comms.wire"


def _module_rules(module: str, source: str, packages: frozenset[str]) -> Iterator[tuple[tuple[str, int, str], str]]:
    """The rules of a module's place and functions it breaks: (a key, the line)."""
    path = _path(module, packages)
    if _within(module, ("comms",)) and module != "comms" and not _within(module, COMMS_FOLDERS):
        yield (path, 0, "folder"), f"{path}: {module} is in no layer of comms ({', '.join(COMMS_FOLDERS)})"
    if not is_cli(module):
        for line, function, parameter in namespace_parameters(source):
            yield (
                (path, line, parameter),
                (
                    f"{path}:{line}: {module}.{function} takes a Namespace ({parameter}): only the command-line "
                    "modules read the command line's arguments; below them, typed values"
                ),
            )


def _zenoh_reached(
    start: str, modules: Mapping[str, str], edges: Mapping[str, list[Import]]
) -> Iterator[tuple[Import, str]]:
    """Each import of ``zenoh`` that importing ``start`` runs (its parent packages included), and the chain of
    modules that leads to it."""
    via: dict[str, list[str]] = {start: [start]}
    todo = [start, *(p for p in _with_parents(start)[:-1] if p in modules)]
    for parent in todo[1:]:
        via[parent] = [start, parent]
    while todo:
        current = todo.pop()
        for imp in edges.get(current, ()):
            if _within(imp.name, ("zenoh",)):
                yield imp, " -> ".join(via[current])
            local = _local(imp.name, modules)
            for reached in _with_parents(local) if local else ():
                if reached in modules and reached not in via:
                    via[reached] = [*via[current], reached]
                    todo.append(reached)


def violations(modules: Mapping[str, str], packages: frozenset[str] = frozenset()) -> list[str]:
    """Every break of the layering rules in ``modules`` (dotted name -> source), one line each:
    ``<file>:<line>: <module> imports <name>: <rule>``. ``packages``: the names that are packages
    (``__init__``), for relative imports and file names."""
    found: dict[tuple[str, int, str], str] = {}  # one line per import statement and rule
    edges = _edges(modules, packages)

    def report(imp: Import, rule: str) -> None:
        path = _path(imp.importer, packages)
        found.setdefault((path, imp.line, rule), f"{path}:{imp.line}: {imp.importer} imports {imp.name}: {rule}")

    for module, imports in edges.items():
        for imp in imports:
            for rule in _rules(module, imp, _local(imp.name, modules)):
                report(imp, rule)

    for module, source in modules.items():
        for key, line in _module_rules(module, source, packages):
            found[key] = line
    for start in sorted(m for m in modules if _within(m, ("comms.wire", "envs"))):
        for imp, chain in _zenoh_reached(start, modules, edges):
            report(imp, f"{start} reaches zenoh through {chain}: the wire and envs run where Zenoh is not installed")
    return sorted(found.values())


def import_graph(modules: Mapping[str, str], packages: frozenset[str] = frozenset()) -> dict[str, dict[str, int]]:
    """Module -> the modules it imports -> the line of the first such import. Every import counts, at the top,
    in a function or under ``if TYPE_CHECKING:``; a package's ``__init__`` is a module like the others."""
    graph: dict[str, dict[str, int]] = {m: {} for m in modules}
    for module, imports in _edges(modules, packages).items():
        for imp in imports:
            # the module named exactly (`from a import b`: `a`, and `a.b` when it is a module); `a.b` otherwise
            # names an attribute of `a`, already counted, or a module of no source (a compiled extension)
            if imp.name in modules and imp.name != module:
                graph[module].setdefault(imp.name, imp.line)
    return graph


def strongly_connected(graph: Mapping[str, Mapping[str, int]]) -> list[list[str]]:
    """The components of two modules or more that import one another (Tarjan's algorithm, without recursion)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            nxt = next(successors, None)
            if nxt is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = _pop_component(stack, on_stack, node)
                    if len(component) > 1:
                        components.append(sorted(component))
            elif nxt not in index:
                index[nxt] = low[nxt] = len(index)
                stack.append(nxt)
                on_stack.add(nxt)
                work.append((nxt, iter(sorted(graph[nxt]))))
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
    return components


def _pop_component(stack: list[str], on_stack: set[str], node: str) -> list[str]:
    component = []
    while True:
        top = stack.pop()
        on_stack.discard(top)
        component.append(top)
        if top == node:
            return component


def _shortest_circle(graph: Mapping[str, Mapping[str, int]], component: list[str]) -> list[str]:
    """The shortest circle through the first module of ``component`` (breadth first): ``[a, b, ..., a]``."""
    members, first = set(component), component[0]
    paths: dict[str, list[str]] = {first: [first]}
    todo = [first]
    while todo:
        current = todo.pop(0)
        for nxt in sorted(graph[current]):
            if nxt == first:
                return [*paths[current], first]
            if nxt in members and nxt not in paths:
                paths[nxt] = [*paths[current], nxt]
                todo.append(nxt)
    raise AssertionError(f"{component} is not a circle")  # pragma: no cover


def import_cycles(modules: Mapping[str, str], packages: frozenset[str] = frozenset()) -> list[str]:
    """The import circles between ``modules`` (:func:`import_graph`), one line each: ``a -> b -> a``, with the
    file and line of each import, then every module of the circle's component."""
    graph = import_graph(modules, packages)
    circles = []
    for component in strongly_connected(graph):
        circle = _shortest_circle(graph, component)
        where = ", ".join(f"{_path(a, packages)}:{graph[a][b]}" for a, b in itertools.pairwise(circle))
        circles.append(f"{' -> '.join(circle)} ({where}); the circle's modules: {', '.join(component)}")
    return sorted(circles)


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


def _of(found: Sequence[str], *roots: str) -> list[str]:
    """The lines of ``found`` about the modules of ``roots`` (a line starts with the module's file)."""
    return [line for line in found if any(line.startswith(root.replace(".", "/") + "/") for root in roots)]


# --- the packages as they are ------------------------------------------------------------------------


def test_the_application_folders_are_there() -> None:
    modules, packages = _package_sources()
    assert {"swarm.cli", "envs.cli"} <= packages  # comms.cli: test_comms_keeps_its_layers
    assert {"swarm.cli.dispatch", "swarm.cli.commands", "envs.cli.commands"} <= set(modules)


@pytest.fixture(scope="module")
def found() -> tuple[str, ...]:
    """:func:`violations` of the packages as they are: read and parsed once for the three layers' tests (about
    0.8 s), which only read it."""
    modules, packages = _package_sources()
    return tuple(violations(modules, packages))


def test_the_model_keeps_its_layer(found: tuple[str, ...]) -> None:
    assert [line for line in found if line.startswith("swarm/")] == []


def test_envs_keeps_its_layer(found: tuple[str, ...]) -> None:
    assert _of(found, "envs") == []


def test_comms_keeps_its_layers(found: tuple[str, ...]) -> None:
    _, packages = _package_sources()
    assert _of(found, "comms") == []
    for folder in COMMS_FOLDERS:
        assert folder in packages, f"{folder.replace('.', '/')}/ is not a package"


def test_no_import_circle() -> None:
    modules, packages = _package_sources()
    assert import_cycles(modules, packages) == []


# --- the checker fails on purpose ----------------------------------------------------------------------


def _minimal() -> dict[str, str]:
    return {
        "swarm": "",
        "envs": "",
        "comms": "",
        "comms.wire": "",
        "comms.wire.bus": "",
        "comms.net": "",
        "comms.net.zenoh_bus": "import zenoh\n",
        "comms.processes": "",
        "comms.processes.world": "from comms.net.zenoh_bus import Bus\n",
        "comms.cli": "",
    }


PACKAGE_NAMES = frozenset({"swarm", "envs", "comms", "comms.wire", "comms.net", "comms.processes", "comms.cli"})


def test_the_checker_sees_an_import_inside_a_function() -> None:
    modules = {**_minimal(), "swarm.x": "def f():\n    import comms\n\n\ndef g():\n    from comms.wire.bus import X\n"}
    found = violations(modules, PACKAGE_NAMES)
    assert any(v.startswith("swarm/x.py:2: swarm.x imports comms: the model") for v in found), found
    assert any(v.startswith("swarm/x.py:6: swarm.x imports comms.wire.bus: the model") for v in found), found
    assert violations(_minimal(), PACKAGE_NAMES) == []


def test_the_checker_sees_type_checking_relative_and_dynamic_imports() -> None:
    modules = {
        **_minimal(),
        "swarm.y": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from envs import threat_search\n",
        "comms.wire.codec": "from ..processes import world\n",
        "envs.z": "import importlib\n\ndef f():\n    return importlib.import_module('pettingzoo.zenoh_free')\n",
        "envs.w": "def f():\n    from comms.processes.world import run_world\n",
    }
    found = "\n".join(violations(modules, PACKAGE_NAMES))
    assert "swarm/y.py:3: swarm.y imports envs: the model" in found
    # `from ..processes import world` in comms/wire/codec.py, resolved: an upward import, and it reaches zenoh
    assert "comms/wire/codec.py:1: comms.wire.codec imports comms.processes: comms.wire imports nothing of" in found
    assert (
        "comms/net/zenoh_bus.py:1: comms.net.zenoh_bus imports zenoh: comms.wire.codec reaches zenoh through "
        "comms.wire.codec -> comms.processes.world -> comms.net.zenoh_bus"
    ) in found
    assert "envs/w.py:2: envs.w imports comms.processes.world: envs imports nothing of comms but comms.wire" in found
    assert "envs.w reaches zenoh" in found
    assert "envs/z.py" not in found  # pettingzoo is envs' own
    dynamic = violations({**_minimal(), "swarm.d": "import importlib\nimportlib.import_module('zenoh')\n"})
    assert any(v.startswith("swarm/d.py:2: swarm.d imports zenoh") for v in dynamic), dynamic


def test_the_checker_follows_chains_through_a_packages_init() -> None:
    modules = {
        **_minimal(),
        "comms.wire": "from comms.wire.helper import f\n",  # the wire's __init__, run by any wire import
        "comms.wire.helper": "def f():\n    import zenoh.handlers\n",
        "envs.threat_search": "from comms.wire.bus import InProcessBus\n",
    }
    found = "\n".join(violations(modules, PACKAGE_NAMES))
    assert (
        "comms/wire/helper.py:2: comms.wire.helper imports zenoh.handlers: comms.wire.bus reaches zenoh through "
        "comms.wire.bus -> comms.wire -> comms.wire.helper"
    ) in found
    assert "envs.threat_search reaches zenoh through envs.threat_search -> comms.wire -> comms.wire.helper" in found


def test_the_checker_guards_the_layers_of_comms() -> None:
    modules = {
        **_minimal(),
        "comms.net.router": "import argparse\nfrom comms.processes.world import World\n",
        "comms.processes.agent": "from envs.threat_search import ThreatSearchEnv\n",
        "comms.stray": "",
    }
    found = "\n".join(violations(modules, PACKAGE_NAMES))
    assert "comms/net/router.py:1: comms.net.router imports argparse: argparse is imported only" in found
    assert "comms/net/router.py:1: comms.net.router imports argparse: comms.net imports nothing of" in found
    assert "comms/net/router.py:2: comms.net.router imports comms.processes.world: comms.net imports nothing" in found
    assert "comms/processes/agent.py:1: comms.processes.agent imports envs.threat_search: comms imports nothing" in (
        found
    )
    assert "comms/stray.py: comms.stray is in no layer of comms" in found


def test_the_checker_guards_the_command_line() -> None:
    modules = {
        **_minimal(),
        "swarm.cli": "",
        "swarm.cli.commands": "import argparse\n",
        "swarm.cli.dispatch": "def f():\n    import comms.cli.commands\n",
        "swarm.cli.options": "import argparse\n\ndef f(args: argparse.Namespace) -> None: ...\n",
        "comms.cli.commands": "from swarm.cli.dispatch import Command\nfrom comms.processes.world import World\n",
        "envs.cli": "",
        "envs.cli.commands": "from swarm.cli.commands import checked\n",
        "envs.threat_search": "from swarm import cli\n",
        "envs.gym_env": "from argparse import Namespace\n\ndef make(args: 'Namespace | None' = None): ...\n",
        "swarm.world": "def run(*, options: Namespace) -> None: ...\n",
        "comms.net.zenoh_bus": "import zenoh\n\n\ndef open_bus(args: argparse.Namespace): ...\n",
    }
    packages = PACKAGE_NAMES | {"swarm.cli", "envs.cli", "comms.cli"}
    found = "\n".join(violations(modules, packages))
    assert "swarm/cli/dispatch.py:2: swarm.cli.dispatch imports comms.cli.commands: the dispatcher imports no" in found
    assert "envs/threat_search.py:1: envs.threat_search imports swarm.cli: only a command-line module" in found
    assert "envs/gym_env.py:1: envs.gym_env imports argparse: argparse is imported only" in found
    assert "envs/gym_env.py:3: envs.gym_env.make takes a Namespace (args)" in found
    assert "swarm/world.py:1: swarm.world.run takes a Namespace (options)" in found
    assert "comms/net/zenoh_bus.py:4: comms.net.zenoh_bus.open_bus takes a Namespace (args)" in found
    # the command-line modules import across, take a Namespace and import argparse
    assert "swarm/cli/" not in found.replace("swarm/cli/dispatch.py:2", "") and "envs/cli/" not in found
    assert "comms/cli/" not in found


def test_the_checker_finds_a_circle() -> None:
    modules = {
        **_minimal(),
        "swarm.a": "from swarm.b import f\n",
        "swarm.b": "def f():\n    from swarm.c import g\n",
        "swarm.c": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import swarm.a\n",
        "swarm.d": "from swarm import X\n",  # swarm/__init__.py below imports swarm.d
        "swarm.e": "import swarm.a\n",  # into a circle, not on it
    }
    modules["swarm"] = "from swarm.d import X\n"
    circles = import_cycles(modules, PACKAGE_NAMES)
    assert circles == [
        "swarm -> swarm.d -> swarm (swarm/__init__.py:1, swarm/d.py:1); the circle's modules: swarm, swarm.d",
        "swarm.a -> swarm.b -> swarm.c -> swarm.a (swarm/a.py:1, swarm/b.py:2, swarm/c.py:3); the circle's "
        "modules: swarm.a, swarm.b, swarm.c",
    ], circles
    assert import_cycles(_minimal(), PACKAGE_NAMES) == []


# --- at import time ------------------------------------------------------------------------------------


def _loaded(code: str) -> list[str]:
    """The modules of ``code``'s ``BAD`` list that running ``code`` then loaded, in a new interpreter."""
    done = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys\nprint([m for m in BAD if m in sys.modules])"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    loaded: list[str] = ast.literal_eval(done.stdout.strip().splitlines()[-1])
    return loaded


def test_import_swarm_loads_no_application_transport_or_system_module() -> None:
    bad = [*IMPORT_SWARM_LOADS_NONE, "pettingzoo", "gymnasium", "envs", "comms", "swarm.cli"]
    assert _loaded(f"BAD = {bad!r}\nimport swarm") == []


def test_swarms_commands_import_neither_pettingzoo_nor_zenoh() -> None:
    code = (
        "BAD = ['pettingzoo', 'gymnasium', 'zenoh', 'envs', 'comms']\n"
        "import swarm, swarm.cli.commands, swarm.cli.dispatch, swarm.cli.reproduce, swarm.fusion, swarm.world"
    )
    assert _loaded(code) == []


def test_the_wire_needs_no_zenoh() -> None:
    # a drone's logic, its bytes and the simulated links run where Zenoh is not installed
    wire = sorted(p.stem for p in (ROOT / "comms" / "wire").glob("*.py") if p.stem != "__init__")
    if not wire:
        pytest.fail("comms/wire/ has no module")
    code = "BAD = ['zenoh', 'pettingzoo', 'gymnasium', 'envs']\n" + "\n".join(f"import comms.wire.{m}" for m in wire)
    assert _loaded(code) == []


def test_the_commands_load_no_zenoh_until_a_process_command_is_asked_for() -> None:
    # every command is listed (the CLI modules loaded), the model's parsed: Zenoh's modules are not loaded
    code = (
        "from swarm.cli.dispatch import build_parser\n"
        "p = build_parser(); p.format_help(); p.parse_args(['run', '--a', '2']); p.parse_args(['swarm-mc'])\n"
        "import sys\n"
        "BAD = [m for m in sys.modules if m.split('.')[0] == 'zenoh' or m.startswith('comms.processes.')]"
    )
    assert _loaded(code) == []
