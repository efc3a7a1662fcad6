"""``router``: a Zenoh router that admits only one mission's processes.

Where the mission's processes cannot reach each other (other networks, a NAT), they connect as clients to a
router (``-m client -e tcp/<router>:7447``) which forwards between them. A router opened without
authentication admits anyone, and forwards what anyone puts to every client: the tags would still make
forged messages harmless (nothing unauthenticated changes any state), but the outsider could read, flood
and declare tokens and queryables in the mission. This router requires the mission's Zenoh credentials
(:func:`comms.auth.credentials`, derived from the key and the mission id) on every link, as every keyed
process of the mission does, so that an outsider's session is refused at the handshake::

    swarm-search router --mission 7 --key-file mission.key -l tcp/0.0.0.0:7447
    swarm-search world  --mission 7 --key-file mission.key -m client -e tcp/<router>:7447 ...
    swarm-search agent  --mission 7 --key-file mission.key -m client -e tcp/<router>:7447 --id 0 ...

The router holds the derived password, never the key: it cannot tag, so a compromised router can drop or
delay the mission's messages but not forge or change one. It runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from typing import Final

import zenoh

from comms.auth import admitted
from comms.options import add_key_arguments, add_mission_id_argument, exit_on_sigterm, key_from_args, parse_command
from comms.zenoh_bus import add_network_arguments, config_from_args, zenoh_message
from swarm.options import real

DEFAULT_LISTEN: Final = "tcp/0.0.0.0:7447"
"""Where the router listens unless ``-l`` says otherwise (Zenoh's default port)."""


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
        args.mode = "router"
        if not args.listen:
            args.listen = [DEFAULT_LISTEN]
        conf = config_from_args(args)
    except ValueError as error:
        print(f"{prefix}: {error}", file=sys.stderr)
        return 2
    exit_on_sigterm()
    stop = threading.Event()
    try:
        with admitted(key, args.mission, conf), zenoh.open(conf):
            print(
                f"router: mission {args.mission}: listening on {', '.join(args.listen)}; "
                "admits only the mission's processes",
                file=sys.stderr,
                flush=True,
            )
            stop.wait(args.duration)
    except zenoh.ZError as error:
        print(f"{prefix}: {zenoh_message(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


def router_main(argv: Sequence[str] | None = None) -> int:
    """``router``: serve as the mission's Zenoh router until stopped."""
    return router_command(parse_command(add_router_arguments, argv, "swarm-search router"))
