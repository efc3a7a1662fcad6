"""The command-line options of the mission's processes (``world``, ``agent``, ``launch``, ``monitor``).

The model and policy options are :mod:`swarm.options`' (one definition for every command); these add
the mission, the team, the key, the publishing cadence and the world's pacing.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from comms.bus import CommModel
from comms.zenoh_bus import (
    add_network_arguments,
)
from swarm.options import add_param_options, add_policy_options, params_from_args, policy_kwargs_from_args
from swarm.params import SearchParams
from swarm.policies import make_policy
from swarm.sensor import Cell


def _cell_arg(text: str) -> Cell:
    try:
        x, y = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a cell as X,Y (e.g. 35,60)") from None
    return x, y


def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags every process shares: mission, team, seed, model parameters, time scale and key."""
    parser.add_argument("--mission", type=int, default=1, help="mission id (u32; default: 1)")
    parser.add_argument("--drones", type=int, default=2, help="number of drones in the team (default: 2)")
    parser.add_argument("--seed", type=int, default=0, help="mission seed (default: 0)")
    parser.add_argument("--target", type=_cell_arg, default=None, help="target cell X,Y (default: drawn)")
    add_policy_options(parser)
    add_param_options(parser)
    parser.add_argument(
        "--time-scale", type=float, default=0.0, help="wall seconds per unit of simulated time (0: as fast as possible)"
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="the world grants each drone's steps so that no drone acts at mission time t before it holds every "
        "message sent before t: the mission is then the simulator's, bit for bit (default: free-running)",
    )
    add_key_arguments(parser)


def add_key_arguments(parser: argparse.ArgumentParser) -> None:
    """``--key-file F | --key-env VAR | --insecure``, read by :func:`key_from_args`."""
    keys = parser.add_mutually_exclusive_group()
    keys.add_argument("--key-file", type=Path, help="file holding the mission's key (its bytes)")
    keys.add_argument("--key-env", metavar="VAR", help="environment variable holding the mission's key (UTF-8)")
    keys.add_argument("--insecure", action="store_true", help="run without a key: messages are not authenticated")


def key_from_args(args: argparse.Namespace) -> bytes | None:
    """The mission's key, or None with ``--insecure``; ValueError when neither is given or the key is empty."""
    if args.key_file is not None:
        key = args.key_file.read_bytes()
    elif args.key_env is not None:
        key = os.environ.get(args.key_env, "").encode()
    elif args.insecure:
        return None
    else:
        raise ValueError("a mission needs a key: give --key-file FILE or --key-env VAR (or --insecure)")
    if not key:
        raise ValueError("the mission's key is empty")
    return key


def add_world_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``world``."""
    add_mission_arguments(parser)
    add_max_lead_argument(parser)
    _add_late_drone(parser)
    add_network_arguments(parser)


def add_max_lead_argument(parser: argparse.ArgumentParser) -> None:
    """``--max-lead``: how far a drone's clock may run ahead of the slowest drone's."""
    parser.add_argument(
        "--max-lead",
        type=float,
        default=1.0,
        help="hold a drone's scans while its clock is more than this much simulated time ahead of the slowest "
        "drone's (default: 1; inf: never), so that drones interleave as in the simulator whatever their CPU",
    )


def _add_late_drone(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--late-drone",
        type=int,
        default=None,
        metavar="K",
        help="drone K may join after the mission started: the others start without it (default: none)",
    )


def add_peer_arguments(parser: argparse.ArgumentParser) -> None:
    """``--period`` and ``--keyframe-every``: a drone's publishing cadence (:class:`~comms.peer.DronePeer`),
    with :class:`~comms.bus.CommModel`'s defaults, so that processes publish as the simulator's drones do."""
    parser.add_argument(
        "--period",
        type=float,
        default=CommModel.period,
        help="publish scans made at one cell once the oldest is this old (default: %(default)s; they go out "
        "anyway when the drone leaves the cell or declares)",
    )
    parser.add_argument(
        "--keyframe-every",
        type=int,
        default=CommModel.keyframe_every,
        help="every this many evidence messages is the drone's whole log (default: %(default)s)",
    )


def peer_flags(args: argparse.Namespace) -> list[str]:
    """The options of :func:`add_peer_arguments` as given, for a child process."""
    return ["--period", repr(args.period), "--keyframe-every", str(args.keyframe_every)]


def add_agent_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``agent``."""
    parser.add_argument("--id", type=int, required=True, help="this drone's id, in [0, drones)")
    add_peer_arguments(parser)
    _add_late_drone(parser)
    add_mission_arguments(parser)
    add_network_arguments(parser)


def mission_from_args(args: argparse.Namespace) -> tuple[SearchParams, bytes | None]:
    """The parameters and the key of the mission flags, checked (ValueError names the flag at fault)."""
    params = params_from_args(args)
    make_policy(args.policy, params, np.random.default_rng(0), **policy_kwargs_from_args(args))
    key = key_from_args(args)
    if not 1 <= args.drones <= 1000:
        raise ValueError(f"--drones={args.drones}: must be in [1, 1000]")
    late = getattr(args, "late_drone", None)
    if late is not None and not 0 <= late < args.drones:
        raise ValueError(f"--late-drone={late}: must be in [0, {args.drones})")
    if late is not None and args.lockstep:
        raise ValueError("--late-drone: a late drone cannot join a mission in --lockstep (it would miss its steps)")
    return params, key


def exit_on_sigterm() -> None:
    """Turn SIGTERM into ``SystemExit(128 + 15)`` in the main thread, so that with-blocks unwind."""

    # SIGTERM (launch stopping a child) must unwind the with-blocks: an unclosed Zenoh session can hang
    # the interpreter at exit, and the agent's counters are printed on the way out.
    def stop(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    with contextlib.suppress(ValueError):  # not in the main thread: leave the handler alone
        signal.signal(signal.SIGTERM, stop)


def parse_command(
    add: Callable[[argparse.ArgumentParser], None], argv: Sequence[str] | None, prog: str
) -> argparse.Namespace:
    """``argv`` parsed by a parser named ``prog`` that ``add`` set up."""
    parser = argparse.ArgumentParser(prog=prog)
    add(parser)
    return parser.parse_args(argv)
