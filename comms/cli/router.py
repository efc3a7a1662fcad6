"""``swarm-search router``: the flags of a mission's Zenoh router and the command that serves it
(:func:`comms.net.router.serve_router`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import zenoh

from comms.cli.options import (
    add_key_arguments,
    add_mission_id_argument,
    add_network_arguments,
    exit_on_sigterm,
    key_from_args,
    network_from_args,
    parse_command,
)
from comms.net.router import DEFAULT_LISTEN, serve_router
from comms.net.zenoh_bus import zenoh_message
from swarm.cli.options import real


def add_router_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``router``: the mission id, its key, and zenoh-python's network flags (mode: router)."""
    add_mission_id_argument(parser)
    add_key_arguments(parser)
    parser.add_argument(
        "--duration",
        type=real(0, lo_open=True),
        default=None,
        metavar="SECONDS",
        help="stop after this many seconds (default: run until SIGINT or SIGTERM)",
    )
    add_network_arguments(parser)


def router_command(args: argparse.Namespace) -> int:
    """``router`` on parsed flags: 0 when ``--duration`` ends, 128 + 15 on SIGTERM, 130 on Ctrl-C, 2 for bad
    flags (one line naming the flag)."""
    prefix = "swarm-search router: error"
    try:
        if args.mode not in (None, "router"):
            raise ValueError(f"-m/--mode={args.mode}: a router's mode is router")
        key = key_from_args(args)
        if key is None:
            raise ValueError("--insecure: a router without the key admits anyone; give --key-file or --key-env")
        network = network_from_args(args, mode="router", listen=args.listen or [DEFAULT_LISTEN])
        conf = network.zenoh_config()
    except ValueError as error:
        print(f"{prefix}: {error}", file=sys.stderr)
        return 2
    exit_on_sigterm()
    try:
        serve_router(conf, args.mission, key, network.listen, args.duration)
    except zenoh.ZError as error:
        print(f"{prefix}: {zenoh_message(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


def router_main(argv: Sequence[str] | None = None) -> int:
    """``router``: serve as the mission's Zenoh router until stopped."""
    return router_command(parse_command(add_router_arguments, argv, "swarm-search router"))
