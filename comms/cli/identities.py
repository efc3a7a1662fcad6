"""``swarm-search identities``: a mission's identities for processes started by hand (:mod:`comms.wire.identity`).

Writes ``roster.json`` (every process gets it) and one private key per process, ``world.pem`` and
``drone-K.pem`` (mode 0600; each goes to its own process alone), into ``--out DIR``; then the world runs with
``--identity DIR/world.pem --roster DIR/roster.json`` and drone K with ``--identity DIR/drone-K.pem``. ``launch
--identities DIR`` takes the same directory.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from comms.cli.options import parse_command
from comms.processes.config import MAX_TEAM
from comms.wire.identity import ROSTER_FILE, WORLD, identity_file, issue, write_identities
from swarm.cli.options import integer


def add_identities_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``identities``."""
    parser.add_argument(
        "--drones", type=integer(1, MAX_TEAM, what="a team size"), required=True, help="drones in the team"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="directory to write them into")
    parser.add_argument("--force", action="store_true", help="replace identities already in DIR")


def identities_main(argv: Sequence[str] | None = None) -> int:
    """``identities``: write a mission's identities (0), or say why not (2)."""
    return identities_command(parse_command(add_identities_arguments, argv, "swarm-search identities"))


def identities_command(args: argparse.Namespace) -> int:
    """``identities`` on arguments parsed by a parser set up with :func:`add_identities_arguments`."""
    out: Path = args.out
    names = [ROSTER_FILE, identity_file(WORLD), *(identity_file(i) for i in range(args.drones))]
    if out.exists() and not out.is_dir():
        print(f"identities: --out={out}: not a directory", file=sys.stderr)
        return 2
    there = [name for name in names if (out / name).exists()]
    if there and not args.force:
        print(f"identities: --out={out}: {there[0]} exists (give --force to replace it)", file=sys.stderr)
        return 2
    roster, world, team = issue(args.drones)
    try:
        path = write_identities(out, roster, [world, *team])
    except OSError as error:
        print(f"identities: --out={out}: cannot write it: {error.strerror or error}", file=sys.stderr)
        return 2
    print(json.dumps({"roster": str(path), "drones": args.drones, "digest": roster.digest()}))
    return 0
