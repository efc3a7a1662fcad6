"""The ``swarm-search`` dispatcher: one parser whose subcommands the installed packages contribute.

A package contributes a command by an entry point of group :data:`GROUP` naming a :class:`Command`, as
pytest and flake8 find their plugins; this project's are declared in ``pyproject.toml``::

    [project.entry-points."swarm_search.commands"]
    run = "swarm.cli.commands:RUN"            # the model's: run, mc, reproduce
    swarm-mc = "envs.cli.commands:SWARM_MC"   # the environment's: swarm-mc, scaling, study
    world = "comms.cli.commands:WORLD"        # the processes': world, agent, launch, monitor, replay, router

The dispatcher imports no package above the model (it loads the entry points by name) and adds a command's
options only when that command is asked for (or its help), so that ``swarm-search run`` never builds the
Zenoh commands' options. Every command is a subparser of the one ``swarm-search`` parser.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Final

from swarm.cli.options import CommandParser, one_line

GROUP: Final = "swarm_search.commands"
"""The entry-point group of the commands."""
PROG: Final = "swarm-search"
NOT_INSTALLED: Final = (
    f"no commands found: the entry points of group {GROUP!r} are not installed; install the package "
    "(`pip install -e .` in the repository) so that its metadata declares them"
)


@dataclass(frozen=True)
class Command:
    """One subcommand of ``swarm-search``, as a package contributes it (an entry point naming it)."""

    name: str
    """The subcommand (``run``, ``swarm-mc``, ``world``); the entry point's name."""
    help: str
    """Its line in ``swarm-search --help``."""
    add_arguments: Callable[[argparse.ArgumentParser], None]
    """Adds its options to its subparser (called only when the command or its help is asked for)."""
    run: Callable[[argparse.Namespace], int]
    """Runs it on the parsed arguments: the exit status. It reports its own errors (one line, status 2 for a
    bad option: see :func:`swarm.cli.commands.checked`)."""
    order: int = 1000
    """Its place in the list of commands (smallest first; then by name)."""
    error_prefix: str | None = None
    """The prefix of its parser's one-line errors (None: ``swarm-search <name>: error``)."""


class CommandError(Exception):
    """No command is installed (the package's metadata is missing: an installation problem)."""


class _Subparser(CommandParser):
    """A command's subparser: its options are added the first time it parses or formats its help."""

    def __init__(self, *args: Any, command: Command | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._pending = command

    def _complete(self) -> None:
        command, self._pending = self._pending, None
        if command is not None:
            command.add_arguments(self)

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        self._complete()
        return super().parse_known_args(args, namespace)

    def format_usage(self) -> str:
        self._complete()
        return super().format_usage()

    def format_help(self) -> str:
        self._complete()
        return super().format_help()


UNAVAILABLE_ORDER: Final = 10**6
"""The place of the commands that cannot be loaded: last."""


def unavailable(name: str, why: str) -> Command:
    """A stand-in for a command that cannot be loaded: listed with ``why``; asked for, it exits with status 1
    and one line saying ``why`` (the other commands still run)."""
    why = one_line(why)

    def fail(parser: argparse.ArgumentParser) -> None:
        parser.exit(1, f"{PROG} {name}: error: {why}\n")

    return Command(name, f"(unavailable: {why})", fail, lambda args: 1, UNAVAILABLE_ORDER)


def _load(entry: EntryPoint) -> Command:
    try:
        command = entry.load()
    except Exception as error:
        return unavailable(entry.name, f"cannot load {entry.value}: {type(error).__name__}: {error}")
    if not isinstance(command, Command):
        return unavailable(entry.name, f"{entry.value} is not a swarm.cli.dispatch.Command")
    if command.name != entry.name:
        return unavailable(entry.name, f"{entry.value} is command {command.name!r}, not {entry.name!r}")
    return command


def load_commands() -> dict[str, Command]:
    """Every installed command, in order (:attr:`Command.order`, then name); :class:`CommandError` when none
    is. A command that cannot be loaded, or that two distributions declare differently, is
    :func:`unavailable`."""
    found: dict[str, EntryPoint] = {}
    clashes: dict[str, str] = {}
    for entry in entry_points(group=GROUP):
        other = found.setdefault(entry.name, entry)
        if other.value != entry.value:
            clashes[entry.name] = f"declared twice: {other.value} and {entry.value}"
    if not found:
        raise CommandError(NOT_INSTALLED)
    commands = [unavailable(name, clashes[name]) if name in clashes else _load(e) for name, e in found.items()]
    return {c.name: c for c in sorted(commands, key=lambda c: (c.order, c.name))}


def build_parser(commands: dict[str, Command] | None = None) -> CommandParser:
    """The ``swarm-search`` parser, one subparser per command (default: :func:`load_commands`)."""
    commands = load_commands() if commands is None else commands
    parser = CommandParser(
        prog=PROG,
        description="Intermittent information-driven search (Ristic & Skvortsov) and its baselines.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Subparser)
    for command in commands.values():
        sub.add_parser(command.name, help=command.help, command=command, error_prefix=command.error_prefix)
    return parser


def subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    """Command ``name``'s subparser in ``parser`` (one :func:`build_parser` made)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            chosen: argparse.ArgumentParser = action.choices[name]
            return chosen
    raise AssertionError("the parser has no subcommands")  # pragma: no cover


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm-search``: parse ``argv`` (default: the process's) and run the command asked for; its status.

    A bad command line exits with status 2 and one line (``swarm-search <command>: error: <option>: <why>``,
    or the process commands' ``<command>: <option>: <why>``); commands not installed, status 1.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        commands = load_commands()
    except CommandError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    parser = build_parser(commands)
    args, extras = parser.parse_known_args(argv)
    if extras:  # the command's parser says it, with its prefix
        subparser(parser, args.command).error(f"unrecognized arguments: {' '.join(extras)}")
    return commands[args.command].run(args)
