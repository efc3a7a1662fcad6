"""The command-line options of the mission's processes (``world``, ``agent``, ``launch``, ``monitor``,
``router``), and the configurations they are read into.

The model and policy options are :mod:`swarm.cli.options`' (one definition for every command); these add
the mission, the team, the key, the publishing cadence, the world's pacing and zenoh-python's network
flags. Each reader checks its flags and builds the typed configuration the processes take
(:class:`~comms.processes.config.MissionConfig`, :class:`~comms.processes.config.KeySource`,
:class:`~comms.net.zenoh_bus.NetworkConfig`): their ValueError names the flag at fault.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Final, Literal

from comms.net.endpoints import check_endpoints
from comms.net.zenoh_bus import MAX_CONFIG_BYTES, MODES, NetworkConfig, make_config
from comms.processes.config import MAX_KEY_BYTES, MAX_TEAM, KeySource, MissionConfig
from comms.wire.bus import CommModel
from comms.wire.identity import Identity, Roster, read_identity, read_roster
from comms.wire.protocol import MAX_DRONE, MAX_MISSION, TeamConfig
from swarm.cli.options import (
    PROCESS_BYTES,
    SEED,
    CommandParser,
    add_param_options,
    add_policy_options,
    cell,
    check_memory,
    check_policy,
    check_targets,
    estimate_memory,
    integer,
    params_from_args,
    policy_kwargs_from_args,
    real,
    team_declarers,
)
from swarm.files import check_input_file, read_small_file
from swarm.params import SearchParams
from swarm.policies import team_policy_kwargs
from swarm.sensor import Cell

Role = Literal["world", "agent", "launch"]
"""The process a mission's flags are read for: its memory, and whether the target and the key are its to check."""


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
    :func:`read_key`)."""
    try:
        check_input_file("", text, MAX_KEY_BYTES)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return Path(text)


def add_key_arguments(parser: argparse.ArgumentParser) -> None:
    """``--key-file F | --key-env VAR | --insecure``, read by :func:`key_source`."""
    keys = parser.add_mutually_exclusive_group()
    keys.add_argument(
        "--key-file", type=_key_file, help=f"file holding the mission's key (its bytes, at most {MAX_KEY_BYTES})"
    )
    keys.add_argument("--key-env", metavar="VAR", help="environment variable holding the mission's key (UTF-8)")
    keys.add_argument("--insecure", action="store_true", help="run without a key: messages are not authenticated")


def key_source(args: argparse.Namespace) -> KeySource:
    """Where the flags of :func:`add_key_arguments` say the mission's key is."""
    return KeySource(file=args.key_file, env=args.key_env, insecure=args.insecure)


def read_key(source: KeySource) -> bytes | None:
    """The mission's key, or None with ``--insecure``; ValueError naming the option when none is given or
    the key cannot be read, is empty or longer than :data:`MAX_KEY_BYTES`.

    A key file must be a regular file: it is opened without blocking and read at most
    ``MAX_KEY_BYTES + 1`` bytes, so that a FIFO or ``/dev/zero`` cannot hold the process.
    """
    if source.file is not None:
        option = f"--key-file={source.file}"
        key = read_small_file("--key-file", source.file, MAX_KEY_BYTES)
    elif source.env is not None:
        option = f"--key-env={source.env}"
        text = os.environ.get(source.env)
        if text is None:
            raise ValueError(f"{option}: the environment variable is not set")
        try:
            key = text.encode()
        except UnicodeEncodeError:
            raise ValueError(f"{option}: the variable's value is not UTF-8") from None
        if len(key) > MAX_KEY_BYTES:
            raise ValueError(f"{option}: the key is {len(key)} bytes: longer than {MAX_KEY_BYTES} bytes")
    elif source.insecure:
        return None
    else:
        raise ValueError("a mission needs a key: give --key-file FILE or --key-env VAR (or --insecure)")
    if not key:
        raise ValueError(f"{option}: the mission's key is empty")
    return key


def key_from_args(args: argparse.Namespace) -> bytes | None:
    """The mission's key the flags of :func:`add_key_arguments` give (:func:`read_key`)."""
    return read_key(key_source(args))


def add_identity_arguments(parser: argparse.ArgumentParser, own: bool = True) -> None:
    """``--roster FILE`` (the mission's public keys) and, with ``own``, ``--identity FILE`` (this process's private
    key), read by :func:`identity_from_args` (:mod:`comms.wire.identity`; ``swarm-search identities`` writes them)."""
    group = parser.add_argument_group("identities (each process signs what it says; none can speak for another)")
    if own:
        group.add_argument(
            "--identity", type=Path, metavar="FILE", help="this process's private key (PEM), with --roster"
        )
    group.add_argument("--roster", type=Path, metavar="FILE", help="the mission's public keys (roster.json)")


def identity_from_args(args: argparse.Namespace, who: int | str) -> Identity | None:
    """``who``'s identity of ``--identity`` and ``--roster`` (None without either; ValueError naming the flag if one
    is missing or a file is not what it must be)."""
    if args.identity is None and args.roster is None:
        return None
    if args.identity is None or args.roster is None:
        raise ValueError("--identity and --roster: give both (or neither: the mission's key alone authenticates)")
    return read_identity(args.identity, who, read_roster(args.roster))


def roster_from_args(args: argparse.Namespace) -> Roster | None:
    """The roster of ``--roster`` (None without it; ValueError naming the flag)."""
    return None if args.roster is None else read_roster(args.roster)


def add_max_lead_argument(parser: argparse.ArgumentParser) -> None:
    """``--max-lead``: how far a drone's clock may run ahead of the slowest drone's."""
    parser.add_argument(
        "--max-lead",
        type=real(0, inf=True),
        default=1.0,
        help="hold a drone's scans while its clock is more than this much simulated time ahead of the slowest "
        "drone's (default: 1; inf: never), so that drones interleave as in the simulator whatever their CPU",
    )


def add_late_drone_argument(parser: argparse.ArgumentParser) -> None:
    """``--late-drone K``: the drone that may join after the mission started."""
    parser.add_argument(
        "--late-drone",
        type=integer(0, MAX_DRONE),
        default=None,
        metavar="K",
        help="drone K may join after the mission started: the others start without it (default: none)",
    )


def add_peer_arguments(parser: argparse.ArgumentParser) -> None:
    """``--period`` and ``--keyframe-every``: a drone's publishing cadence (:class:`~comms.wire.peer.DronePeer`),
    with :class:`~comms.wire.bus.CommModel`'s defaults, so that processes publish as the simulator's drones do."""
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


AGENT_MAPS: Final = 2.5
"""b x b maps of an agent: its drone's threat map, the policy's view of it, the copies it serves."""


def mission_memory(role: Role, drones: int, policy: str, params: SearchParams, kwargs: dict[str, Any]) -> None:
    """ValueError naming the option when the process of ``role`` cannot fit in the memory available: a world
    holds every drone's map, an agent its own drone's; launch starts a world, N agents and a monitor, each an
    interpreter of its own, on this machine."""
    common: dict[str, Any] = {"policy": policy, "policy_kwargs": kwargs, "process_bytes": PROCESS_BYTES}
    agent = estimate_memory(params, maps_per_drone=AGENT_MAPS, **common)
    world = estimate_memory(params, drones=drones, **common)
    if role == "launch":
        estimate = world + estimate_memory(params, drones=drones, maps_per_drone=AGENT_MAPS + 1, **common)
        estimate.parts["--A"] += drones * agent.parts["--A"]
        estimate.parts["--workers"] = float(PROCESS_BYTES) * (drones + 1)
        estimate.blame["--workers"] = f"--drones={drones} (a process each)"
    elif role == "agent":
        estimate = agent
    else:
        estimate = world
    check_memory(estimate)


def mission_from_args(args: argparse.Namespace, role: Role) -> tuple[MissionConfig, bytes | None]:
    """The mission and the key of the mission flags, checked for the process of ``role`` (ValueError names
    the flag at fault): the parameters, the memory their arrays need, the policy's arguments, the target on
    the grid, the key, the late drone.

    Launch leaves the target to its world and reads the key itself (its key is None here).
    """
    if not 1 <= args.drones <= MAX_TEAM:
        raise ValueError(f"--drones={args.drones}: must be in [1, {MAX_TEAM}]")
    # a mission of processes is a team any of whose drones may be compromised: declarations confirmed by default
    params = team_declarers(args, params_from_args(args), args.drones)
    given = policy_kwargs_from_args(args)
    kwargs = {**team_policy_kwargs(params, args.policy), **given}
    mission_memory(role, args.drones, args.policy, params, kwargs)
    check_policy(args.policy, params, kwargs, args.policy_arg)
    if role != "launch":
        # launch leaves the target to its world, which refuses it before anything starts (2): the tests
        # use an off-grid target as a world that dies at once (tests/test_processes.py)
        check_targets(args.target, params)
    key = None if role == "launch" else key_from_args(args)
    team = TeamConfig(args.seed, params, args.policy, given, lockstep=args.lockstep)
    mission = MissionConfig(
        args.mission,
        args.drones,
        team,
        target=args.target,
        time_scale=args.time_scale,
        late_drone=getattr(args, "late_drone", None),
    )
    return mission, key


def _config_file(text: str) -> str:
    """``-c``'s converter: a readable regular file of at most :data:`~comms.net.zenoh_bus.MAX_CONFIG_BYTES`,
    named ``.json``, ``.json5`` or ``.yaml`` (Zenoh reads it when the configuration is made)."""
    try:
        check_input_file("", text, MAX_CONFIG_BYTES)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    if Path(text).suffix.lower() not in (".json", ".json5", ".yaml", ".yml"):
        raise argparse.ArgumentTypeError(f"{text}: Zenoh reads .json, .json5 and .yaml files only")
    return text


def add_network_arguments(parser: argparse.ArgumentParser) -> None:
    """Add zenoh-python's standard network flags to ``parser`` (read them with :func:`network_from_args`)."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("-m", "--mode", choices=MODES, help="Zenoh session mode (default: peer)")
    group.add_argument(
        "-e", "--connect", metavar="ENDPOINT", action="append", default=[], help="endpoint to connect to (repeatable)"
    )
    group.add_argument(
        "-l", "--listen", metavar="ENDPOINT", action="append", default=[], help="endpoint to listen on (repeatable)"
    )
    group.add_argument(
        "-c", "--config", metavar="FILE", type=_config_file, help="Zenoh configuration file (JSON5 or YAML)"
    )
    group.add_argument("--no-multicast-scouting", action="store_true", help="disable multicast scouting")
    group.add_argument(
        "--cfg",
        metavar="KEY:VALUE",
        action="append",
        default=[],
        help="set a configuration KEY to a JSON5 VALUE, e.g. 'transport/unicast/max_links:2' (repeatable)",
    )


def network_from_args(
    args: argparse.Namespace, mode: str | None = None, listen: Sequence[str] | None = None
) -> NetworkConfig:
    """The :class:`NetworkConfig` of flags parsed by a parser set up by :func:`add_network_arguments` (``mode``
    and ``listen``, if given, in place of the flags').

    Each flag is checked on its own first, so that the ValueError names it (``-c/--config=FILE: ...``,
    ``-l/--listen=ENDPOINT: ...``, ``--cfg=KEY:VALUE: ...``); a TCP or UDP endpoint must be well formed
    with its port in range, and a listener's port must be free now.
    """
    listen = args.listen if listen is None else listen
    if args.config is not None:
        try:
            make_config(mode=None, config_file=args.config)
        except ValueError as error:
            raise ValueError(f"-c/--config={args.config}: {str(error).split(': ', 1)[-1]}") from None
    check_endpoints(listen, args.connect)
    for option, name, values in (("-l/--listen", "listen", listen), ("-e/--connect", "connect", args.connect)):
        for value in values:
            try:
                make_config(
                    mode=None, listen=[value] if name == "listen" else (), connect=[value] if name == "connect" else ()
                )
            except ValueError as error:
                raise ValueError(f"{option}={value}: {str(error).split(': ', 1)[-1]}") from None
    for item in args.cfg:
        try:
            make_config(mode=None, extra=[item])
        except ValueError as error:
            raise ValueError(f"--cfg={item}: {str(error).removeprefix('extra: ')}") from None
    return NetworkConfig(
        mode=args.mode if mode is None else mode,
        connect=tuple(args.connect),
        listen=tuple(listen),
        config_file=args.config,
        multicast_scouting=not args.no_multicast_scouting,
        extra=tuple(args.cfg),
    )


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
