"""The command-line options of the mission's processes (``world``, ``agent``, ``launch``, ``monitor``).

The model and policy options are :mod:`swarm.options`' (one definition for every command); these add
the mission, the team, the key, the publishing cadence and the world's pacing.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Final

from comms.bus import CommModel
from comms.protocol import MAX_DRONE, MAX_MISSION
from comms.zenoh_bus import (
    add_network_arguments,
)
from swarm.options import (
    MAX_KEY_BYTES,
    PROCESS_BYTES,
    SEED,
    CommandParser,
    add_param_options,
    add_policy_options,
    cell,
    check_input_file,
    check_memory,
    check_policy,
    check_targets,
    estimate_memory,
    integer,
    params_from_args,
    policy_kwargs_from_args,
    read_small_file,
    real,
)
from swarm.params import SearchParams
from swarm.policies import team_policy_kwargs
from swarm.sensor import Cell

MAX_TEAM: Final = 1000
"""Most drones of a mission of processes."""


def _target_cells(text: str) -> tuple[Cell, ...]:
    """``--target``'s converter: ``X,Y``, or ``--targets`` cells ``X,Y;X,Y;...``."""
    return tuple(cell(part) for part in text.split(";"))


def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags every process shares: mission, team, seed, model parameters, time scale and key."""
    add_mission_id_argument(parser)
    parser.add_argument(
        "--drones", type=integer(1, MAX_TEAM), default=2, help="number of drones in the team (default: 2)"
    )
    parser.add_argument("--seed", type=SEED, default=0, help="mission seed (default: 0)")
    parser.add_argument(
        "--target",
        type=_target_cells,
        default=None,
        help="target cell X,Y, or --targets cells X,Y;X,Y;... (default: drawn)",
    )
    add_policy_options(parser)
    add_param_options(parser)
    parser.add_argument(
        "--time-scale",
        type=real(0),
        default=0.0,
        help="wall seconds per unit of simulated time (0: as fast as possible)",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="the world grants each drone's steps so that no drone acts at mission time t before it holds every "
        "message sent before t: the mission is then the simulator's, bit for bit (default: free-running)",
    )
    add_key_arguments(parser)


def add_mission_id_argument(parser: argparse.ArgumentParser) -> None:
    """``--mission``: the mission id, a u32."""
    parser.add_argument(
        "--mission",
        type=integer(0, MAX_MISSION, what="a mission id (u32)"),
        default=1,
        help="mission id (u32; default: 1)",
    )


def _key_file(text: str) -> Path:
    """``--key-file``'s converter: a regular file of at most :data:`MAX_KEY_BYTES` (read later, by
    :func:`key_from_args`)."""
    try:
        check_input_file("", text, MAX_KEY_BYTES)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return Path(text)


def add_key_arguments(parser: argparse.ArgumentParser) -> None:
    """``--key-file F | --key-env VAR | --insecure``, read by :func:`key_from_args`."""
    keys = parser.add_mutually_exclusive_group()
    keys.add_argument(
        "--key-file", type=_key_file, help=f"file holding the mission's key (its bytes, at most {MAX_KEY_BYTES})"
    )
    keys.add_argument("--key-env", metavar="VAR", help="environment variable holding the mission's key (UTF-8)")
    keys.add_argument("--insecure", action="store_true", help="run without a key: messages are not authenticated")


def key_from_args(args: argparse.Namespace) -> bytes | None:
    """The mission's key, or None with ``--insecure``; ValueError naming the option when none is given or
    the key cannot be read, is empty or longer than :data:`MAX_KEY_BYTES`.

    A key file must be a regular file: it is opened without blocking and read at most
    ``MAX_KEY_BYTES + 1`` bytes, so that a FIFO or ``/dev/zero`` cannot hold the process.
    """
    if args.key_file is not None:
        option = f"--key-file={args.key_file}"
        key = read_small_file("--key-file", args.key_file, MAX_KEY_BYTES)
    elif args.key_env is not None:
        option = f"--key-env={args.key_env}"
        text = os.environ.get(args.key_env)
        if text is None:
            raise ValueError(f"{option}: the environment variable is not set")
        try:
            key = text.encode()
        except UnicodeEncodeError:
            raise ValueError(f"{option}: the variable's value is not UTF-8") from None
        if len(key) > MAX_KEY_BYTES:
            raise ValueError(f"{option}: the key is {len(key)} bytes: longer than {MAX_KEY_BYTES} bytes")
    elif args.insecure:
        return None
    else:
        raise ValueError("a mission needs a key: give --key-file FILE or --key-env VAR (or --insecure)")
    if not key:
        raise ValueError(f"{option}: the mission's key is empty")
    return key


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
    _add_late_drone(parser)
    add_network_arguments(parser)


def add_max_lead_argument(parser: argparse.ArgumentParser) -> None:
    """``--max-lead``: how far a drone's clock may run ahead of the slowest drone's."""
    parser.add_argument(
        "--max-lead",
        type=real(0, inf=True),
        default=1.0,
        help="hold a drone's scans while its clock is more than this much simulated time ahead of the slowest "
        "drone's (default: 1; inf: never), so that drones interleave as in the simulator whatever their CPU",
    )


def _add_late_drone(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--late-drone",
        type=integer(0, MAX_DRONE),
        default=None,
        metavar="K",
        help="drone K may join after the mission started: the others start without it (default: none)",
    )


def add_peer_arguments(parser: argparse.ArgumentParser) -> None:
    """``--period`` and ``--keyframe-every``: a drone's publishing cadence (:class:`~comms.peer.DronePeer`),
    with :class:`~comms.bus.CommModel`'s defaults, so that processes publish as the simulator's drones do."""
    parser.add_argument(
        "--period",
        type=real(0, inf=True),
        default=CommModel.period,
        help="publish scans made at one cell once the oldest is this old (default: %(default)s; they go out "
        "anyway when the drone leaves the cell or declares)",
    )
    parser.add_argument(
        "--keyframe-every",
        type=integer(1, 2**31 - 1),
        default=CommModel.keyframe_every,
        help="every this many evidence messages is the drone's whole log (default: %(default)s)",
    )


def peer_flags(args: argparse.Namespace) -> list[str]:
    """The options of :func:`add_peer_arguments` as given, for a child process."""
    return ["--period", repr(args.period), "--keyframe-every", str(args.keyframe_every)]


def add_agent_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``agent``."""
    parser.add_argument(
        "--id", type=integer(0, MAX_DRONE, what="a drone id"), required=True, help="this drone's id, in [0, drones)"
    )
    add_peer_arguments(parser)
    _add_late_drone(parser)
    add_mission_arguments(parser)
    add_network_arguments(parser)


AGENT_MAPS: Final = 2.5
"""b x b maps of an agent: its drone's threat map, the policy's view of it, the copies it serves."""


def mission_memory(args: argparse.Namespace, params: SearchParams, kwargs: dict[str, Any]) -> None:
    """ValueError naming the option when the process ``args`` are for cannot fit in the memory available: a
    world holds every drone's map, an agent its own drone's; launch starts a world, N agents and a monitor,
    each an interpreter of its own, on this machine."""
    drones = args.drones
    common: dict[str, Any] = {"policy": args.policy, "policy_kwargs": kwargs, "process_bytes": PROCESS_BYTES}
    agent = estimate_memory(params, maps_per_drone=AGENT_MAPS, **common)
    world = estimate_memory(params, drones=drones, **common)
    if hasattr(args, "kill_drone"):  # launch
        estimate = world + estimate_memory(params, drones=drones, maps_per_drone=AGENT_MAPS + 1, **common)
        estimate.parts["--A"] += drones * agent.parts["--A"]
        estimate.parts["--workers"] = float(PROCESS_BYTES) * (drones + 1)
        estimate.blame["--workers"] = f"--drones={drones} (a process each)"
    elif hasattr(args, "id"):
        estimate = agent
    else:
        estimate = world
    check_memory(estimate)


def mission_from_args(args: argparse.Namespace) -> tuple[SearchParams, bytes | None]:
    """The parameters and the key of the mission flags, checked (ValueError names the flag at fault): the
    parameters, the memory their arrays need, the policy's arguments, the target on the grid, the key."""
    if not 1 <= args.drones <= MAX_TEAM:
        raise ValueError(f"--drones={args.drones}: must be in [1, {MAX_TEAM}]")
    params = params_from_args(args)
    kwargs = {**team_policy_kwargs(params, args.policy), **policy_kwargs_from_args(args)}
    mission_memory(args, params, kwargs)
    check_policy(args.policy, params, kwargs, args.policy_arg)
    if not hasattr(args, "kill_drone"):
        # launch leaves the target to its world, which refuses it before anything starts (2): the tests
        # use an off-grid target as a world that dies at once (tests/test_processes.py)
        check_targets(args.target, params)
    key = key_from_args(args)
    late = getattr(args, "late_drone", None)
    if late is not None and not 0 <= late < args.drones:
        raise ValueError(f"--late-drone={late}: must be in [0, {args.drones})")
    if late is not None and args.lockstep:
        raise ValueError("--late-drone: a late drone cannot join a mission in --lockstep (it would miss its steps)")
    return params, key


LISTEN_PROTOCOLS: Final = ("tcp", "udp")
"""Protocols whose endpoints are checked (syntax, port in range; a listener's port free) before a session opens."""


def split_endpoint(
    option: str, endpoint: str, protocols: Sequence[str] = LISTEN_PROTOCOLS, any_port: bool = False
) -> tuple[str, str, int]:
    """``(protocol, host, port)`` of ``PROTO/HOST:PORT`` (IPv6 hosts in brackets; ``any_port``: port 0
    allowed, the system's pick); ValueError names ``option``."""
    protocol, slash, rest = endpoint.partition("/")
    address = rest.split("#", 1)[0].split("?", 1)[0]  # Zenoh's metadata and config suffixes
    host, colon, port_text = address.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not slash or protocol not in protocols or not colon or not host or not port_text.isdigit():
        forms = " or ".join(f"{p}/HOST:PORT" for p in protocols)
        raise ValueError(f"{option}={endpoint}: expected {forms} (e.g. tcp/127.0.0.1:7447)")
    port = int(port_text)
    if not (0 if any_port else 1) <= port <= 65535:
        raise ValueError(f"{option}={endpoint}: the port must be in [{0 if any_port else 1}, 65535]")
    return protocol, host, port


def probe_endpoint(stack: contextlib.ExitStack, option: str, protocol: str, host: str, port: int, what: str) -> None:
    """Bind ``host:port`` (kept bound on ``stack``, so that two of ours cannot collide); ValueError names ``option``."""
    kind = socket.SOCK_STREAM if protocol == "tcp" else socket.SOCK_DGRAM
    try:
        family, _, _, _, address = socket.getaddrinfo(host, port, type=kind)[0]
    except (OSError, UnicodeError) as error:
        raise ValueError(f"{option}: {what}: cannot resolve {host!r}: {error}") from None
    probe = stack.enter_context(socket.socket(family, kind))
    # as Zenoh's listener does: a port held only by connections in TIME_WAIT is free
    probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        probe.bind(address)
    except OSError as error:
        raise ValueError(f"{option}: {what}: {protocol} port {port} on {host} is not free ({error.strerror})") from None


def check_endpoints(listen: Sequence[str], connect: Sequence[str]) -> None:
    """The network flags' endpoints checked before a session opens: a TCP or UDP one well formed with its
    port in range, a listener's port free now (other protocols are Zenoh's to check). ValueError names
    ``-l/--listen`` or ``-e/--connect``."""
    with contextlib.ExitStack() as probes:
        for endpoint in dict.fromkeys(listen):
            if endpoint.partition("/")[0] in LISTEN_PROTOCOLS:
                protocol, host, port = split_endpoint("-l/--listen", endpoint, any_port=True)
                if port:
                    probe_endpoint(probes, f"-l/--listen={endpoint}", protocol, host, port, "cannot listen")
    for endpoint in connect:
        if endpoint.partition("/")[0] in LISTEN_PROTOCOLS:
            split_endpoint("-e/--connect", endpoint)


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
    parser = CommandParser(prog=prog, error_prefix=prog.split()[-1])
    add(parser)
    return parser.parse_args(argv)
