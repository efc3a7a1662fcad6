"""The process commands of ``swarm-search``: ``identities``, ``world``, ``agent``, ``launch``, ``monitor``,
``replay`` and ``router``.

Contributed to the dispatcher (:mod:`swarm.cli.dispatch`) by the entry points
``world = "comms.cli.commands:WORLD"`` and the like. Each command is its module's own pieces
(:mod:`comms.cli.world`, :mod:`comms.cli.agent`, ...): the flags (``add_*_arguments``) and the command on
the parsed flags (``*_command``, which checks every flag itself, builds the process's configuration and
runs it: status 2 and one line ``<command>: <flag>: <why>`` for a bad flag). The modules are imported
only when their command is asked for: listing the commands, or running a model's, loads no Zenoh.
"""

from __future__ import annotations

import argparse
from typing import Final

from swarm.cli.dispatch import Command


def _world_arguments(parser: argparse.ArgumentParser) -> None:
    from comms.cli.world import add_world_arguments

    add_world_arguments(parser)


def _world(args: argparse.Namespace) -> int:
    from comms.cli.world import world_command

    return world_command(args)


def _agent_arguments(parser: argparse.ArgumentParser) -> None:
    from comms.cli.agent import add_agent_arguments

    add_agent_arguments(parser)


def _agent(args: argparse.Namespace) -> int:
    from comms.cli.agent import agent_command

    return agent_command(args)


def _launch_arguments(parser: argparse.ArgumentParser) -> None:
    from comms.cli.launch import add_launch_arguments

    add_launch_arguments(parser)


def _launch(args: argparse.Namespace) -> int:
    from comms.cli.launch import launch_command

    return launch_command(args)


def _monitor_arguments(parser: argparse.ArgumentParser) -> None:
    from comms.cli.monitor import add_monitor_arguments

    add_monitor_arguments(parser)


def _monitor(args: argparse.Namespace) -> int:
    from comms.cli.monitor import monitor_command

    return monitor_command(args)


def _replay_arguments(parser: argparse.ArgumentParser) -> None:
    from comms.cli.replay import add_replay_arguments

    add_replay_arguments(parser)


def _replay(args: argparse.Namespace) -> int:
    from comms.cli.replay import replay_command

    return replay_command(args)


def _router_arguments(parser: argparse.ArgumentParser) -> None:
    from comms.cli.router import add_router_arguments

    add_router_arguments(parser)


def _router(args: argparse.Namespace) -> int:
    from comms.cli.router import router_command

    return router_command(args)


def _identities_arguments(parser: argparse.ArgumentParser) -> None:
    from comms.cli.identities import add_identities_arguments

    add_identities_arguments(parser)


def _identities(args: argparse.Namespace) -> int:
    from comms.cli.identities import identities_command

    return identities_command(args)


WORLD: Final = Command(
    "world",
    "the simulated sea and sensors of a mission over Zenoh",
    _world_arguments,
    _world,
    order=60,
    error_prefix="world",
)
AGENT: Final = Command(
    "agent",
    "one drone as its own process over Zenoh",
    _agent_arguments,
    _agent,
    order=70,
    error_prefix="agent",
)
LAUNCH: Final = Command(
    "launch",
    "a world and N agents as separate processes on loopback",
    _launch_arguments,
    _launch,
    order=80,
    error_prefix="launch",
)
MONITOR: Final = Command(
    "monitor",
    "watch a running mission live over Zenoh, optionally recording it",
    _monitor_arguments,
    _monitor,
    order=90,
    error_prefix="monitor",
)
REPLAY: Final = Command(
    "replay",
    "draw a recording of monitor --record as figures and a GIF",
    _replay_arguments,
    _replay,
    order=100,
    error_prefix="replay",
)
IDENTITIES: Final = Command(
    "identities",
    "a mission's per-process keys (roster.json and one private key each), for processes started by hand",
    _identities_arguments,
    _identities,
    order=58,
    error_prefix="identities",
)
ROUTER: Final = Command(
    "router",
    "a Zenoh router that admits only one mission's processes (for networks where they cannot reach each other)",
    _router_arguments,
    _router,
    order=110,
    error_prefix="router",
)
