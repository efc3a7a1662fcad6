"""``swarm-search launch``: the flags of a launch, read into a :class:`~comms.processes.launch.LaunchConfig`,
and the command that runs it (:mod:`comms.processes.launch`) and prints its report."""

from __future__ import annotations

import argparse
import json
import secrets
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from comms.cli.options import (
    add_max_lead_argument,
    add_mission_arguments,
    add_peer_arguments,
    exit_on_sigterm,
    key_source,
    mission_from_args,
    parse_command,
    read_key,
)
from comms.processes.config import MAX_TEAM
from comms.processes.launch import LaunchConfig, LaunchFaults, plan_launch, run_launch
from comms.processes.liar import STRATEGIES
from comms.wire.protocol import MAX_MISSION
from swarm.cli.options import integer, param_flags, real


def add_launch_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``launch``."""
    add_mission_arguments(parser)
    # two launches on one network must not share an id (they would answer each other's drones)
    parser.set_defaults(mission=None)
    for action in parser._actions:
        if action.dest == "mission":
            action.help = "mission id (u32; default: drawn at random, given in the JSON and the join line)"
    add_max_lead_argument(parser)
    add_peer_arguments(parser)
    parser.add_argument(
        "--timeout",
        type=real(0, lo_open=True, inf=True),
        default=120.0,
        help="wall seconds before the mission is stopped (default: 120; inf: never)",
    )
    parser.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    parser.add_argument(
        "--quiet", action="store_true", help="no progress line on stderr (the world's endpoints are still printed)"
    )
    net = parser.add_argument_group("joining the mission")
    net.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="an endpoint the world listens on, tcp/HOST:PORT or udp/HOST:PORT (repeatable; default: a free "
        "loopback port, or --base-port's)",
    )
    net.add_argument(
        "--base-port",
        type=int,
        default=None,
        metavar="P",
        help="the world on tcp/127.0.0.1:P, drone K on P+1+K (default: free ports)",
    )
    net.add_argument(
        "--key-out",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the mission's key to FILE (mode 0600) before the children start, for monitor --key-file",
    )
    net.add_argument(
        "--identities",
        type=Path,
        default=None,
        metavar="DIR",
        help="the mission's identities (roster.json, world.pem, drone-K.pem: swarm-search identities writes them; "
        "default: fresh ones, in a private directory removed at the end)",
    )
    net.add_argument(
        "--no-identities",
        action="store_true",
        help="give the processes no identities: any holder of the mission's key can then speak for any drone and "
        "for the world (saves 48 bytes a codec message)",
    )
    net.add_argument(
        "--external-drone",
        type=int,
        default=None,
        metavar="K",
        help="start no process for drone K: it is run elsewhere (from --identities DIR's drone-K.pem, or with the "
        "mission's key alone under --no-identities) and may join late (default: none)",
    )
    liars = parser.add_argument_group("byzantine drones (comms/processes/liar.py)")
    liars.add_argument(
        "--byzantine",
        type=integer(0, MAX_TEAM),
        default=0,
        metavar="K",
        help="K liar processes that hold the key beside the --drones honest ones, ids after theirs (default: 0)",
    )
    liars.add_argument(
        "--byzantine-strategy",
        choices=list(STRATEGIES),
        default="decoy",
        metavar="S",
        help=f"how they lie: {', '.join(STRATEGIES)} (default: decoy)",
    )
    faults = parser.add_argument_group("fault injection (tests)")
    faults.add_argument(
        "--wrong-key-drone", type=int, default=None, metavar="K", help="give drone K a different key (default: none)"
    )
    faults.add_argument(
        "--kill-drone", type=int, default=None, metavar="K", help="SIGKILL drone K's process (default: none)"
    )
    faults.add_argument(
        "--kill-after",
        type=float,
        default=1.0,
        metavar="S",
        help="with --kill-drone: kill it S wall seconds after all children started (default: 1)",
    )
    faults.add_argument(
        "--kill-at-clock",
        type=float,
        default=None,
        metavar="T",
        help="with --kill-drone: kill it once its mission clock has reached T a.u., as launch's monitor sees it "
        "(instead of --kill-after: a state of the mission, not a wall time)",
    )
    faults.add_argument(
        "--restart",
        action="store_true",
        help="with --kill-drone: start drone K's process again right after killing it (it resumes the mission)",
    )
    faults.add_argument(
        "--late-drone",
        type=int,
        default=None,
        metavar="K",
        help="start drone K's process late; the others start the mission without it (default: none)",
    )
    faults.add_argument(
        "--late-after",
        type=float,
        default=2.0,
        metavar="S",
        help="with --late-drone: start it S wall seconds after the others (default: 2)",
    )
    faults.add_argument(
        "--late-at-clock",
        type=float,
        default=None,
        metavar="T",
        help="with --late-drone: start it once the others' mission time has reached T a.u., as launch's monitor "
        "sees it (instead of --late-after)",
    )


def launch_config(args: argparse.Namespace) -> LaunchConfig:
    """The launch's configuration of flags parsed by :func:`add_launch_arguments` (ValueError naming the flag;
    the ports and the key are :func:`~comms.processes.launch.plan_launch`'s to check). Without ``--mission``,
    the mission id is drawn at random here."""
    if args.mission is None:
        args = argparse.Namespace(**{**vars(args), "mission": secrets.randbelow(MAX_MISSION + 1)})
    honest = args.drones
    if args.byzantine:
        if honest + args.byzantine > MAX_TEAM:
            raise ValueError(f"--drones + --byzantine = {honest + args.byzantine}: at most {MAX_TEAM} drones")
        args = argparse.Namespace(**{**vars(args), "drones": honest + args.byzantine})
    if args.external_drone is not None:
        if not 0 <= args.external_drone < args.drones:
            raise ValueError(f"--external-drone={args.external_drone}: must be in [0, {args.drones})")
        if args.late_drone not in (None, args.external_drone):
            raise ValueError(
                f"--late-drone={args.late_drone}: the late drone is --external-drone's ({args.external_drone})"
            )
        args = argparse.Namespace(**{**vars(args), "late_drone": args.external_drone})
    mission, _ = mission_from_args(args, "launch")  # the mission's checks; the key is launch's own business
    faults = LaunchFaults(
        wrong_key_drone=args.wrong_key_drone,
        kill_drone=args.kill_drone,
        kill_after=args.kill_after,
        kill_at_clock=args.kill_at_clock,
        restart=args.restart,
        late_after=args.late_after,
        late_at_clock=args.late_at_clock,
    )
    faults.check(mission.drones, mission.late_drone)  # before the key is read: the flags in their order
    source = key_source(args)
    return LaunchConfig(
        mission,
        key_source=source,
        key=read_key(source) if source.given else None,
        policy_args=tuple(args.policy_arg),
        param_flags=tuple(param_flags(mission.params)),
        max_lead=args.max_lead,
        period=args.period,
        keyframe_every=args.keyframe_every,
        timeout=args.timeout,
        quiet=args.quiet,
        listen=tuple(args.listen),
        base_port=args.base_port,
        key_out=args.key_out,
        identities=args.identities,
        identities_off=args.no_identities,
        external_drone=args.external_drone,
        liars=args.byzantine,
        liar_strategy=args.byzantine_strategy,
        faults=faults,
    )


def launch_main(argv: Sequence[str] | None = None) -> int:
    """``launch``: one mission on loopback; 0 when it ran to a status, 1 otherwise, 2 for bad flags, 130 on
    Ctrl-C."""
    return launch_command(parse_command(add_launch_arguments, argv, "swarm-search launch"))


def launch_command(args: argparse.Namespace) -> int:
    """``launch`` on arguments parsed by a parser set up with :func:`add_launch_arguments` (e.g. a subcommand's)."""
    exit_on_sigterm()
    try:
        config = launch_config(args)
        plan = plan_launch(config)
    except ValueError as error:
        print(f"launch: {error}", file=sys.stderr)
        return 2
    try:
        report = run_launch(config, plan)
    except KeyboardInterrupt:
        # the children are already stopped (run_launch's finally): a plain message, not a traceback
        print("launch: interrupted, mission stopped", file=sys.stderr)
        return 130
    print(json.dumps(report) if args.json else format_report(report), flush=True)
    return 0 if report["ok"] else 1


def format_report(report: dict[str, Any]) -> str:
    """A human-readable table of :func:`run_launch`'s report."""
    lines = [
        f"found: {report['found']}  correct: {report['correct']}  search time: {report['search_time']}",
        f"declared: {report.get('declared_cell')}  target: {report.get('target')}  "
        f"wall: {report['wall_seconds']:.2f} s",
        f"{'drone':>5} {'clock':>9} {'scans':>6} {'sent':>6} {'received':>9} {'accepted':>9} {'rejected':>9}",
    ]
    for i, drone in enumerate(report["drones"]):
        cells = [drone.get(k, "-") for k in ("clock", "scans", "sent", "received", "accepted", "rejected")]
        clock = f"{cells[0]:9.2f}" if isinstance(cells[0], float) else f"{cells[0]:>9}"
        lines.append(f"{i:>5} {clock} " + " ".join(f"{v:>{w}}" for v, w in zip(cells[1:], (6, 6, 9, 9, 9))))
    for k, target in enumerate(report.get("targets") or ()):
        found = (
            "not found"
            if target["found_time"] is None
            else f"found at {target['found_time']:.1f} by {target['found_by']}"
        )
        lines.append(f"target {k}: {target['cell']} {found}")
    if "false_declarations" in report:
        lines.append(f"false declarations: {report['false_declarations']}")
    if report.get("killed"):
        killed = report["killed"]
        lines.append(f"killed: drone {killed['drone']} at {killed['after']:.2f} s (running: {killed['running']})")
    if report.get("late"):
        late = report["late"]
        lines.append(f"late: drone {late['drone']} started at {late['after']:.2f} s")
    if report.get("error"):
        lines.append(f"error: {report['error']}")
    return "\n".join(lines)
