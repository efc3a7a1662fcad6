"""``swarm-search world``: the flags of a mission's world, read into a
:class:`~comms.processes.world.WorldConfig`, and the command that serves it (:mod:`comms.processes.world`)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from comms.cli.options import (
    add_identity_arguments,
    add_late_drone_argument,
    add_max_lead_argument,
    add_mission_arguments,
    add_network_arguments,
    exit_on_sigterm,
    identity_from_args,
    mission_from_args,
    network_from_args,
    parse_command,
)
from comms.net.auth import admitted
from comms.processes.world import WorldConfig, WorldService, run_world
from comms.wire.identity import WORLD
from swarm.cli.options import real


def add_world_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``world``."""
    add_mission_arguments(parser)
    add_max_lead_argument(parser)
    parser.add_argument(
        "--silence",
        type=real(0, lo_open=True, inf=True),
        default=10.0,
        help="wall seconds without a message the key authenticates after which a drone is treated as gone, "
        "whatever liveliness tokens say (default: 10; inf: never)",
    )
    add_late_drone_argument(parser)
    add_identity_arguments(parser)
    add_network_arguments(parser)


def world_config(args: argparse.Namespace) -> WorldConfig:
    """The world's configuration of flags parsed by :func:`add_world_arguments` (ValueError naming the flag)."""
    mission, key = mission_from_args(args, "world")
    identity = identity_from_args(args, WORLD)
    return WorldConfig(mission, key, max_lead=args.max_lead, silence=args.silence, identity=identity)


def world_main(argv: Sequence[str] | None = None) -> int:
    """``world``: serve the scenario, judge the mission, publish and print its status (0: decided, 2: bad flags)."""
    return world_command(parse_command(add_world_arguments, argv, "swarm-search world"))


def world_command(args: argparse.Namespace) -> int:
    """``world`` on arguments parsed by a parser set up with :func:`add_world_arguments` (e.g. a subcommand's)."""
    exit_on_sigterm()
    try:
        config = world_config(args)
        service = WorldService.from_config(config)
        conf = network_from_args(args).zenoh_config()
    except ValueError as error:
        print(f"world: {error}", file=sys.stderr)
        return 2
    mission = config.mission.id
    with admitted(config.key, mission, conf):  # nobody without the key opens a session with the world
        status = run_world(service, conf, mission, config.key)
    print(json.dumps(status), flush=True)
    return 0
