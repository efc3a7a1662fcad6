"""``launch``: a world and N agents as separate OS processes on loopback, one mission, always cleaned up.

It picks free loopback ports, starts ``swarm-search world`` and ``swarm-search agent --id K`` for each
drone (every agent connects to the world and to the agents started before it), watches the mission
through a passive :class:`~comms.monitor.Monitor` to show progress on stderr, waits for the world's
outcome, prints the outcome table (or, with ``--json``, one JSON object as its last line) and stops
every child still running: on the outcome, on a timeout, when a child dies early, on Ctrl-C or SIGTERM.
Fault injection for the tests: ``--kill-drone``, ``--late-drone``, ``--wrong-key-drone``.

A launched mission can be joined. ``--listen ENDPOINT`` (repeatable, ``tcp/HOST:PORT`` or
``udp/HOST:PORT``) sets the world's endpoints, ``--base-port P`` puts the world on ``tcp/127.0.0.1:P``
(besides any ``--listen``) and drone ``K`` on ``P + 1 + K``; without them the ports are free ones picked
at start. Every port is checked (in range, free now) before anything starts. As soon as the world is
started, one line on stderr gives its endpoints and a ``monitor`` command that joins; the JSON report
holds them as ``endpoints`` (``world``: [...], ``agents``: {id: [...]}), with the children's command
lines as ``argv``.

Keys: ``--key-file``, ``--key-env`` and ``--insecure`` work as for ``world`` and ``agent``. With none of
them, launch makes a fresh random key for the mission (32 random bytes, hex-encoded: the key is that
64-character ASCII text) and hands it to its children in their environment (``SWARM_SEARCH_KEY``, read
with ``--key-env``), never on a command line. ``--key-out FILE`` writes the mission's key (the bytes
the children use, for ``monitor --key-file FILE``) with mode 0600 before any child starts. The report
says where the key came from (``key_source``: generated, file, env or insecure), never the key.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Final

from comms.auth import admitted
from comms.monitor import Monitor
from comms.options import (
    add_max_lead_argument,
    add_mission_arguments,
    add_peer_arguments,
    exit_on_sigterm,
    key_from_args,
    mission_from_args,
    parse_command,
    peer_flags,
)
from comms.options import probe_endpoint as _probe
from comms.options import split_endpoint as _split_endpoint
from comms.protocol import MAX_MISSION
from comms.zenoh_bus import make_config
from swarm.options import param_flags, params_from_args, real

PROGRESS_EVERY: Final = 0.5
"""Seconds between two progress lines on a terminal (ten times that otherwise)."""
KEY_ENV: Final = "SWARM_SEARCH_KEY"
"""Environment variable that hands a generated key to the children (they get ``--key-env`` with it)."""
WRONG_KEY_ENV: Final = "SWARM_SEARCH_WRONG_KEY"
"""Environment variable holding ``--wrong-key-drone``'s key."""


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


def free_ports(count: int) -> list[int]:
    """``count`` distinct loopback ports free now (a race with other programs is possible, not likely)."""
    with contextlib.ExitStack() as stack:
        probes = [stack.enter_context(socket.socket()) for _ in range(count)]
        for probe in probes:
            probe.bind(("127.0.0.1", 0))
        return [probe.getsockname()[1] for probe in probes]


def _shared_flags(args: argparse.Namespace) -> list[str]:
    flags = ["--mission", str(args.mission), "--drones", str(args.drones), "--seed", str(args.seed)]
    flags += [*param_flags(params_from_args(args)), "--time-scale", str(args.time_scale), "--policy", args.policy]
    for item in args.policy_arg:
        flags += ["--policy-arg", item]
    if args.lockstep:
        flags.append("--lockstep")
    if args.target is not None:
        flags += ["--target", ";".join(f"{x},{y}" for x, y in args.target)]
    return flags


def loopback(port: int) -> str:
    """``tcp/127.0.0.1:<port>``."""
    return f"tcp/127.0.0.1:{port}"


def _net_flags(listen: Sequence[str], connect: Sequence[str]) -> list[str]:
    flags = ["--mode", "peer", "--no-multicast-scouting"]
    for endpoint in listen:
        flags += ["--listen", endpoint]
    for endpoint in connect:
        flags += ["--connect", endpoint]
    return flags


@dataclass
class LaunchPlan:
    """What :func:`plan_launch` checked and decided before any child starts."""

    world_listen: list[str]
    """The world's endpoints."""
    world_connect: str
    """The endpoint of the world that the agents and launch's monitor connect to."""
    agent_ports: list[int]
    """Drone ``K`` listens on ``tcp/127.0.0.1:agent_ports[K]``."""
    key: bytes | None
    """The mission's key, exactly as the children read it (None: ``--insecure``)."""
    key_source: str
    """``generated``, ``file``, ``env`` or ``insecure``."""
    key_flags: list[str]
    """The children's key flags: they never hold the key itself."""
    env: dict[str, str]
    """Variables added to the children's environment (a generated key's)."""


def _connectable(endpoint: str) -> str:
    """``endpoint`` with a wildcard host (``0.0.0.0``, ``[::]``) replaced by loopback, to connect to."""
    protocol, _, rest = endpoint.partition("/")
    for wildcard, local in (("0.0.0.0:", "127.0.0.1:"), ("[::]:", "[::1]:")):
        if rest.startswith(wildcard):
            return f"{protocol}/{local}{rest[len(wildcard) :]}"
    return endpoint


def _plan_ports(args: argparse.Namespace) -> tuple[list[str], str, list[int]]:
    """The world's endpoints, the one to connect to, the agents' ports: checked in range and free now."""
    base = args.base_port
    if base is not None and not 1 <= base <= 65535 - args.drones:
        raise ValueError(f"--base-port={base}: must be in [1, {65535 - args.drones}] (drone K is on P+1+K <= 65535)")
    listen = list(dict.fromkeys(args.listen))  # one listener per endpoint given
    split = [_split_endpoint("--listen", endpoint) for endpoint in listen]
    with contextlib.ExitStack() as probes:
        for endpoint, (protocol, host, port) in zip(listen, split):
            _probe(probes, "--listen", protocol, host, port, endpoint)
        if base is None:
            ports = free_ports(args.drones + (0 if listen else 1))
            world = [] if listen else [loopback(ports.pop(0))]
            return world + listen, _connectable(world[0] if world else listen[0]), ports
        _probe(probes, f"--base-port={base}", "tcp", "127.0.0.1", base, "the world")
        for k in range(args.drones):
            _probe(probes, f"--base-port={base}", "tcp", "127.0.0.1", base + 1 + k, f"drone {k}")
    world = list(dict.fromkeys([loopback(base), *listen]))
    return world, _connectable(world[0]), [base + 1 + k for k in range(args.drones)]


def _plan_key(args: argparse.Namespace) -> tuple[bytes | None, str, list[str], dict[str, str]]:
    """The mission's key, its source, the children's key flags and environment (no key option: a fresh key)."""
    if args.insecure:
        return None, "insecure", ["--insecure"], {}
    if args.key_file is not None or args.key_env is not None:
        key = key_from_args(args)  # ValueError naming the option
        assert key is not None
        if args.key_file is not None:
            return key, "file", ["--key-file", str(args.key_file.resolve())], {}
        return key, "env", ["--key-env", args.key_env], {}
    # hex text: --key-env reads the variable as UTF-8, so the key is exactly these 64 ASCII bytes
    text = secrets.token_bytes(32).hex()
    return text.encode(), "generated", ["--key-env", KEY_ENV], {KEY_ENV: text}


def _write_key(path: Path, key: bytes) -> None:
    """``key`` into ``path``, mode 0600 (also when it existed: truncated first, then narrowed, then written)."""
    if path.exists() and not path.is_file():
        raise ValueError(f"--key-out={path}: not a regular file")
    # without blocking: a FIFO put there meanwhile cannot hold launch
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags, 0o600)
    except OSError as error:
        raise ValueError(f"--key-out={path}: cannot write it: {error.strerror}") from None
    with os.fdopen(fd, "wb") as out:
        os.fchmod(fd, 0o600)
        out.write(key)


def plan_launch(args: argparse.Namespace) -> LaunchPlan:
    """Check the flags, the ports and the key, and write ``--key-out``, before any child starts.

    Raises ValueError naming the option at fault.
    """
    if args.mission is None:
        args.mission = secrets.randbelow(MAX_MISSION + 1)
    no_key = argparse.Namespace(**{**vars(args), "key_file": None, "key_env": None, "insecure": True})
    mission_from_args(no_key)  # the mission's checks; the key is launch's own business
    for option, drone in (("--kill-drone", args.kill_drone), ("--wrong-key-drone", args.wrong_key_drone)):
        if drone is not None and not 0 <= drone < args.drones:
            raise ValueError(f"{option}={drone}: must be in [0, {args.drones})")
    if not math.isfinite(args.kill_after) or args.kill_after < 0:
        raise ValueError(f"--kill-after={args.kill_after}: must be a finite number of seconds >= 0")
    if not math.isfinite(args.late_after) or args.late_after < 0:
        raise ValueError(f"--late-after={args.late_after}: must be a finite number of seconds >= 0")
    for option, clock, needs in (
        ("--kill-at-clock", args.kill_at_clock, ("--kill-drone", args.kill_drone)),
        ("--late-at-clock", args.late_at_clock, ("--late-drone", args.late_drone)),
    ):
        if clock is None:
            continue
        if not math.isfinite(clock) or clock < 0:
            raise ValueError(f"{option}={clock}: must be a finite mission time >= 0")
        if needs[1] is None:
            raise ValueError(f"{option}={clock}: needs {needs[0]}")
    key, source, flags, env = _plan_key(args)
    if args.key_out is not None and key is None:
        raise ValueError(f"--key-out={args.key_out}: there is no key to write with --insecure")
    world_listen, world_connect, agent_ports = _plan_ports(args)
    if args.key_out is not None:
        assert key is not None
        _write_key(args.key_out, key)
    return LaunchPlan(world_listen, world_connect, agent_ports, key, source, flags, env)


def join_hint(args: argparse.Namespace, plan: LaunchPlan) -> str:
    """The stderr line that gives the world's endpoints and a ``monitor`` command joining the mission."""
    command = ["swarm-search", "monitor", "--mission", str(args.mission), *param_flags(params_from_args(args))]
    command += ["-e", _connectable(plan.world_listen[0])]
    note = ""
    if plan.key_source == "insecure":
        command.append("--insecure")
    elif args.key_out is not None:
        command += ["--key-file", str(args.key_out)]
    elif plan.key_source == "file":
        command += ["--key-file", str(args.key_file)]
    elif plan.key_source == "env":
        command += ["--key-env", str(args.key_env)]
    else:
        command += ["--key-file", "FILE"]
        note = "; the generated key is not saved: give launch --key-out FILE to join"
    return f"launch: world listening on {' '.join(plan.world_listen)} (join with: {' '.join(command)}{note})"


@dataclass
class _Child:
    name: str
    process: subprocess.Popen[bytes]
    out: IO[bytes]
    err: IO[bytes]

    def last_json(self) -> dict[str, Any] | None:
        self.out.seek(0)
        for line in reversed(self.out.read().decode(errors="replace").splitlines()):
            with contextlib.suppress(ValueError):
                obj = json.loads(line)
                if isinstance(obj, dict):
                    return obj
        return None

    def stderr_tail(self) -> str:
        self.err.seek(0)
        return self.err.read().decode(errors="replace")[-2000:]


@contextlib.contextmanager
def _children() -> Iterator[list[_Child]]:
    """A list to start children into; on the way out every child still running is stopped."""
    children: list[_Child] = []
    try:
        yield children
    finally:
        for child in children:
            if child.process.poll() is None:
                child.process.terminate()
        for child in children:
            try:
                child.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                child.process.kill()
                child.process.wait()


def _spawn(
    children: list[_Child],
    files: contextlib.ExitStack,
    name: str,
    entry: str,
    argv: list[str],
    env: dict[str, str],
) -> None:
    module = entry.removesuffix("_main")
    code = f"import sys; from comms.{module} import {entry}; sys.exit({entry}(sys.argv[1:]))"
    # files, not pipes: a child never blocks on a full pipe that nobody reads until the end
    out = files.enter_context(tempfile.TemporaryFile())  # noqa: SIM115  # closed by the caller's stack
    err = files.enter_context(tempfile.TemporaryFile())  # noqa: SIM115
    # a session of its own: a Ctrl-C at the terminal reaches launch only, which stops the children in order
    process = subprocess.Popen(
        [sys.executable, "-c", code, *argv], stdout=out, stderr=err, env=env, start_new_session=True
    )
    children.append(_Child(name, process, out, err))


class _Progress:
    """One status line of the mission on ``out``: redrawn in place on a terminal, appended otherwise."""

    def __init__(self, monitor: Monitor, drones: int, out: IO[str]) -> None:
        self.monitor, self.drones, self.out = monitor, drones, out
        self.tty = out.isatty()
        self.every = PROGRESS_EVERY if self.tty else 10 * PROGRESS_EVERY
        self.next = time.monotonic() + self.every

    def update(self, final: bool = False) -> None:
        self.monitor.poll()
        now = time.monotonic()
        if now < self.next and not final:
            return
        self.next = now + self.every
        view = self.monitor.view
        up = sum(state.alive for state in view.drones.values())
        messages = sum(state.messages for state in view.drones.values())
        cell, p = view.max_probability()
        line = (
            f"launch: t {view.mission_time():8.1f}  drones up {up}/{self.drones}  messages {messages}  "
            f"max P {p:.3f} at {cell}"
        )
        self.out.write(f"\r\x1b[K{line}" + ("\n" if final else "") if self.tty else line + "\n")
        self.out.flush()


def _due(at: float, clock: float | None, clocks: list[float]) -> bool:
    """Whether a fault is due: at wall time ``at`` (monotonic), or, with ``clock``, once every drone it waits on
    is seen (``clocks``, their mission clocks as the monitor sees them) at ``clock`` or beyond."""
    if clock is None:
        return time.monotonic() >= at
    return bool(clocks) and min(clocks) >= clock


def run_launch(args: argparse.Namespace, plan: LaunchPlan | None = None) -> dict[str, Any]:
    """Start a world and ``args.drones`` agents on loopback, wait for the outcome; the launch's report.

    ``plan`` is :func:`plan_launch`'s (made here when None: ValueError for bad flags, before any child).
    """
    if plan is None:
        plan = plan_launch(args)
    params = params_from_args(args)
    began = time.monotonic()
    ports = list(plan.agent_ports)
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, (root, env.get("PYTHONPATH"))))
    env[WRONG_KEY_ENV] = secrets.token_hex(16)
    env.update(plan.env)
    shared = _shared_flags(args)
    late_flags = [] if args.late_drone is None else ["--late-drone", str(args.late_drone)]
    report: dict[str, Any] = {"ok": False, "found": False, "correct": False, "search_time": None}
    report["key_source"] = plan.key_source
    report["key_out"] = None if args.key_out is None else str(args.key_out)
    agent_endpoints = {str(i): [loopback(port)] for i, port in enumerate(ports)}
    report["endpoints"] = {"world": list(plan.world_listen), "agents": agent_endpoints}
    report["argv"] = {"world": None, "agents": {}}
    with contextlib.ExitStack() as files:
        with _children() as children:
            world_flags = [*shared, "--max-lead", str(args.max_lead), *plan.key_flags, *late_flags]
            world_argv = [*world_flags, *_net_flags(plan.world_listen, [])]
            _spawn(children, files, "world", "world_main", world_argv, env)
            report["argv"]["world"] = world_argv
            print(join_hint(args, plan), file=sys.stderr, flush=True)
            progress = None
            monitor: Monitor | None = None
            # the clock triggers are states of the mission: launch's monitor sees the drones' clocks
            if not args.quiet or args.kill_at_clock is not None or args.late_at_clock is not None:
                watch_conf = make_config(connect=[plan.world_connect], multicast_scouting=False)
                files.enter_context(admitted(plan.key, args.mission, watch_conf))
                monitor = files.enter_context(Monitor(watch_conf, args.mission, params, plan.key))
                progress = None if args.quiet else _Progress(monitor, args.drones, sys.stderr)
            agents: dict[int, _Child] = {}

            def spawn_agent(i: int, restart: bool = False) -> None:
                keys = ["--key-env", WRONG_KEY_ENV] if i == args.wrong_key_drone else plan.key_flags
                # every agent connects to the world; the late or restarted one to every other agent, which
                # are all up (a restarted one listens on a new port: the dead process's may still be held)
                if i == args.late_drone or restart:
                    others = [p for j, p in enumerate(ports) if j != i]
                else:
                    others = [p for j, p in enumerate(ports[:i]) if j != args.late_drone]
                if restart:
                    (ports[i],) = free_ports(1)
                    report["endpoints"]["agents"][str(i)] = [loopback(ports[i])]
                net = _net_flags([loopback(ports[i])], [plan.world_connect, *map(loopback, others)])
                argv = ["--id", str(i), *peer_flags(args), *late_flags, *shared, *keys, *net]
                _spawn(children, files, f"agent {i}", "agent_main", argv, env)
                agents[i] = children[-1]
                report["argv"]["agents"][str(i)] = argv

            for i in range(args.drones):
                if i != args.late_drone:
                    spawn_agent(i)
            deadline = began + args.timeout
            world = children[0]
            error = None
            # --kill-drone: the victim, and once launch has killed it, its non-zero exit is no failure
            killed: _Child | None = None
            kill_at = time.monotonic() + args.kill_after
            late_at = time.monotonic() + args.late_after
            while world.process.poll() is None:
                if monitor is not None and progress is None:
                    monitor.poll()
                clocks = {} if monitor is None else {i: s.clock for i, s in monitor.view.drones.items()}
                others = [clock for i, clock in clocks.items() if i != args.late_drone]
                others = others if len(others) == args.drones - 1 else []  # every other drone seen
                if args.late_drone is not None and "late" not in report and _due(late_at, args.late_at_clock, others):
                    spawn_agent(args.late_drone)
                    report["late"] = {"drone": args.late_drone, "after": time.monotonic() - began}
                    report["late"]["clock"] = min(others) if others else None
                victim = None if args.kill_drone is None else agents.get(args.kill_drone)
                victim_clock = [clocks[args.kill_drone]] if args.kill_drone in clocks else []
                if victim is not None and "killed" not in report and _due(kill_at, args.kill_at_clock, victim_clock):
                    running = victim.process.poll() is None
                    if running:
                        victim.process.send_signal(signal.SIGKILL)
                        killed = victim
                    report["killed"] = {"drone": args.kill_drone, "after": time.monotonic() - began, "running": running}
                    report["killed"]["clock"] = victim_clock[0] if victim_clock else None
                    if args.restart:
                        victim.process.wait()
                        spawn_agent(args.kill_drone, restart=True)
                        report["restarted"] = {"drone": args.kill_drone, "after": time.monotonic() - began}
                # a drone given the wrong key may give up on the start it never gets: that is the fault injected
                intruder = agents.get(args.wrong_key_drone) if args.wrong_key_drone is not None else None
                dead = [c for c in agents.values() if c not in (killed, intruder) and c.process.poll() not in (None, 0)]
                if dead:
                    error = f"{dead[0].name} exited early with {dead[0].process.returncode}: {dead[0].stderr_tail()}"
                    break
                if time.monotonic() > deadline:
                    error = f"timeout after {args.timeout} s"
                    break
                if progress is not None:
                    progress.update()
                time.sleep(0.02)
            if progress is not None:
                progress.update(final=True)
            # the agents stop on the world's status or when its token goes; give them a moment to
            settled = error is None and world.process.returncode == 0
            grace = min(deadline, time.monotonic() + 5.0) if settled else time.monotonic()
            while any(c.process.poll() is None for c in children[1:]) and time.monotonic() < grace:
                time.sleep(0.02)
        status = world.last_json() if world.process.returncode == 0 else None
        if status is None and error is None:
            error = f"world exited with {world.process.returncode}: {world.stderr_tail()}"
        if status is not None:
            report.update(status)
            report["world_drones"] = status["drones"]
        # by drone id (a late drone's process is started last, or never if the mission ended first)
        report["drones"] = [
            (agents[i].last_json() if i in agents else None) or {"drone": i} for i in range(args.drones)
        ]
        report["exit_codes"] = [world.process.returncode] + [
            agents[i].process.returncode if i in agents else None for i in range(args.drones)
        ]
        report["stderr"] = {c.name: c.stderr_tail() for c in children if c.process.returncode}
        report.setdefault("killed", None)
        report.setdefault("restarted", None)
        report.setdefault("late", None)
        report["ok"] = error is None
        report["error"] = error
        report["wall_seconds"] = time.monotonic() - began
    return report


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


def launch_main(argv: Sequence[str] | None = None) -> int:
    """``launch``: one mission on loopback; 0 when it ran to a status, 1 otherwise, 2 for bad flags, 130 on
    Ctrl-C."""
    return launch_command(parse_command(add_launch_arguments, argv, "swarm-search launch"))


def launch_command(args: argparse.Namespace) -> int:
    """``launch`` on arguments parsed by a parser set up with :func:`add_launch_arguments` (e.g. a subcommand's)."""
    exit_on_sigterm()
    try:
        plan = plan_launch(args)
    except ValueError as error:
        print(f"launch: {error}", file=sys.stderr)
        return 2
    try:
        report = run_launch(args, plan)
    except KeyboardInterrupt:
        # the children are already stopped (run_launch's finally): a plain message, not a traceback
        print("launch: interrupted, mission stopped", file=sys.stderr)
        return 130
    print(json.dumps(report) if args.json else format_report(report), flush=True)
    return 0 if report["ok"] else 1
