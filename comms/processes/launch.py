"""``launch``: a world and N agents as separate OS processes on loopback, one mission, always cleaned up.

It picks free loopback ports, starts ``swarm-search world`` and ``swarm-search agent --id K`` for each
drone (every agent connects to the world and to the agents started before it), watches the mission
through a passive :class:`~comms.processes.monitor.Monitor` to show progress on stderr, waits for the world's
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

Identities (:mod:`comms.wire.identity`): in a keyed mission each child also gets its own private key and the
mission's roster, so that none can speak for another, nor for the world. Launch issues fresh ones into a
private directory it removes at the end, or takes those of ``--identities DIR`` (``swarm-search identities``
writes them). ``--external-drone K`` starts no process for drone ``K``: someone runs it from ``DIR``'s
``drone-K.pem`` (a real drone, or an attack test's liar), and the world does not wait for it to start.
The report says where the identities came from (``identities``: generated, given or none).
"""

from __future__ import annotations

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Final

from comms.net.auth import admitted
from comms.net.endpoints import probe_endpoint as _probe
from comms.net.endpoints import split_endpoint as _split_endpoint
from comms.net.zenoh_bus import make_config
from comms.processes.config import KeySource, MissionConfig
from comms.processes.monitor import Monitor
from comms.wire.bus import CommModel
from comms.wire.identity import ROSTER_FILE, WORLD, Roster, identity_file, issue, read_roster, write_identities

PROGRESS_EVERY: Final = 0.5
"""Seconds between two progress lines on a terminal (ten times that otherwise)."""
KEY_ENV: Final = "SWARM_SEARCH_KEY"
"""Environment variable that hands a generated key to the children (they get ``--key-env`` with it)."""
WRONG_KEY_ENV: Final = "SWARM_SEARCH_WRONG_KEY"
"""Environment variable holding ``--wrong-key-drone``'s key."""


@dataclass(frozen=True)
class LaunchFaults:
    """The faults a launch injects (for the tests): a drone with the wrong key, a drone killed (and perhaps
    restarted), a drone started late (the mission's :attr:`~MissionConfig.late_drone`)."""

    wrong_key_drone: int | None = None
    """``--wrong-key-drone``: this drone is given a different key."""
    kill_drone: int | None = None
    """``--kill-drone``: this drone's process is killed (SIGKILL)."""
    kill_after: float = 1.0
    """``--kill-after``: wall seconds after all children started."""
    kill_at_clock: float | None = None
    """``--kill-at-clock``: instead, once the drone's mission clock has reached this, as launch's monitor sees it."""
    restart: bool = False
    """``--restart``: the killed drone's process is started again right after."""
    late_after: float = 2.0
    """``--late-after``: the late drone starts this many wall seconds after the others."""
    late_at_clock: float | None = None
    """``--late-at-clock``: instead, once the others' mission time has reached this."""

    def check(self, drones: int, late_drone: int | None) -> None:
        """ValueError naming the flag unless the faults fit a team of ``drones``."""
        for option, drone in (("--kill-drone", self.kill_drone), ("--wrong-key-drone", self.wrong_key_drone)):
            if drone is not None and not 0 <= drone < drones:
                raise ValueError(f"{option}={drone}: must be in [0, {drones})")
        if not math.isfinite(self.kill_after) or self.kill_after < 0:
            raise ValueError(f"--kill-after={self.kill_after}: must be a finite number of seconds >= 0")
        if not math.isfinite(self.late_after) or self.late_after < 0:
            raise ValueError(f"--late-after={self.late_after}: must be a finite number of seconds >= 0")
        for option, clock, needs in (
            ("--kill-at-clock", self.kill_at_clock, ("--kill-drone", self.kill_drone)),
            ("--late-at-clock", self.late_at_clock, ("--late-drone", late_drone)),
        ):
            if clock is None:
                continue
            if not math.isfinite(clock) or clock < 0:
                raise ValueError(f"{option}={clock}: must be a finite mission time >= 0")
            if needs[1] is None:
                raise ValueError(f"{option}={clock}: needs {needs[0]}")


@dataclass(frozen=True)
class LaunchConfig:
    """A launch's configuration: the mission its children run, their key and cadence, where the world
    listens, the faults to inject (``launch``'s flags but ``--json``)."""

    mission: MissionConfig
    key_source: KeySource = field(default_factory=KeySource)
    """Where the mission's key comes from; neither a file nor a variable (nor ``--insecure``): a fresh key."""
    key: bytes | None = None
    """The key read from ``key_source``'s file or variable (None: ``--insecure``, or a fresh key to make)."""
    policy_args: tuple[str, ...] = ()
    """The ``--policy-arg`` options as given (the children get them so)."""
    param_flags: tuple[str, ...] = ()
    """The mission's model parameters as the children's command line spells them (the command line's
    :func:`swarm.cli.options.param_flags`: every one that differs from the default)."""
    max_lead: float = 1.0
    """The world's ``--max-lead``."""
    period: float = CommModel.period
    """The agents' ``--period``."""
    keyframe_every: int = CommModel.keyframe_every
    """The agents' ``--keyframe-every``."""
    timeout: float = 120.0
    """``--timeout``: wall seconds before the mission is stopped."""
    quiet: bool = False
    """``--quiet``: no progress line on stderr."""
    listen: tuple[str, ...] = ()
    """``--listen``: the world's endpoints (none: a free loopback port, or ``--base-port``'s)."""
    base_port: int | None = None
    """``--base-port P``: the world on ``tcp/127.0.0.1:P``, drone K on ``P+1+K``."""
    key_out: Path | None = None
    """``--key-out``: where the mission's key is written (mode 0600) before any child starts."""
    identities: Path | None = None
    """``--identities``: the directory of the mission's identities (None: fresh ones, in a keyed mission)."""
    external_drone: int | None = None
    """``--external-drone``: the drone launch starts no process for (it is the mission's late drone)."""
    identities_off: bool = False
    """``--no-identities``: the children get no identities (the mission's key alone authenticates)."""
    liars: int = 0
    """``--byzantine``: the last this many drones of the mission are liar processes (:mod:`comms.processes.liar`)."""
    liar_strategy: str = "decoy"
    """``--byzantine-strategy``: how they lie."""
    faults: LaunchFaults = field(default_factory=LaunchFaults)

    def __post_init__(self) -> None:
        object.__setattr__(self, "listen", tuple(self.listen))
        object.__setattr__(self, "policy_args", tuple(self.policy_args))
        object.__setattr__(self, "param_flags", tuple(self.param_flags))
        self.faults.check(self.mission.drones, self.mission.late_drone)
        if self.key_source.given and not self.key:
            raise ValueError("--key-file, --key-env: the key named was not read")
        if not 0 <= self.liars < self.mission.drones:
            raise ValueError(f"--byzantine={self.liars}: must leave at least one honest drone")
        external = self.external_drone
        if external is not None and external != self.mission.late_drone:
            raise ValueError(f"--external-drone={external}: it must be the mission's late drone (launch makes it so)")
        if self.identities_off and self.identities is not None:
            raise ValueError("--no-identities, --identities: give one of them")
        if self.key_source.insecure and self.identities is not None:
            raise ValueError("--identities: identities sign under the mission's key, and --insecure has none")
        unsigned = self.key_source.insecure or self.identities_off  # no process of the mission has an identity
        if external is not None and self.identities is None and not unsigned:
            raise ValueError(
                f"--external-drone={external}: needs --identities DIR (its process needs its own key), "
                "or --no-identities"
            )


def free_ports(count: int) -> list[int]:
    """``count`` distinct loopback ports free now (a race with other programs is possible, not likely)."""
    with contextlib.ExitStack() as stack:
        probes = [stack.enter_context(socket.socket()) for _ in range(count)]
        for probe in probes:
            probe.bind(("127.0.0.1", 0))
        return [probe.getsockname()[1] for probe in probes]


def _shared_flags(config: LaunchConfig) -> list[str]:
    mission = config.mission
    flags = ["--mission", str(mission.id), "--drones", str(mission.drones), "--seed", str(mission.seed)]
    flags += [*config.param_flags, "--time-scale", str(mission.time_scale), "--policy", mission.team.policy]
    if "--declarers" not in config.param_flags:
        # always said: a child's default depends on the team (comms.cli.options.mission_from_args)
        flags += ["--declarers", str(mission.params.declarers)]
    for item in config.policy_args:
        flags += ["--policy-arg", item]
    if mission.lockstep:
        flags.append("--lockstep")
    if mission.target is not None:
        flags += ["--target", ";".join(f"{x},{y}" for x, y in mission.target)]
    return flags


def _peer_flags(config: LaunchConfig) -> list[str]:
    """The agents' publishing cadence, for their command lines."""
    return ["--period", repr(config.period), "--keyframe-every", str(config.keyframe_every)]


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
    identities: Path | None = None
    """The directory of the identities the children get (None: ``--insecure``, no identities)."""
    identity_source: str = "none"
    """``generated``, ``given`` or ``none``."""
    roster: Roster | None = None


def _connectable(endpoint: str) -> str:
    """``endpoint`` with a wildcard host (``0.0.0.0``, ``[::]``) replaced by loopback, to connect to."""
    protocol, _, rest = endpoint.partition("/")
    for wildcard, local in (("0.0.0.0:", "127.0.0.1:"), ("[::]:", "[::1]:")):
        if rest.startswith(wildcard):
            return f"{protocol}/{local}{rest[len(wildcard) :]}"
    return endpoint


def _plan_ports(config: LaunchConfig) -> tuple[list[str], str, list[int]]:
    """The world's endpoints, the one to connect to, the agents' ports: checked in range and free now."""
    base, drones = config.base_port, config.mission.drones
    if base is not None and not 1 <= base <= 65535 - drones:
        raise ValueError(f"--base-port={base}: must be in [1, {65535 - drones}] (drone K is on P+1+K <= 65535)")
    listen = list(dict.fromkeys(config.listen))  # one listener per endpoint given
    split = [_split_endpoint("--listen", endpoint) for endpoint in listen]
    with contextlib.ExitStack() as probes:
        for endpoint, (protocol, host, port) in zip(listen, split):
            _probe(probes, "--listen", protocol, host, port, endpoint)
        if base is None:
            ports = free_ports(drones + (0 if listen else 1))
            world = [] if listen else [loopback(ports.pop(0))]
            return world + listen, _connectable(world[0] if world else listen[0]), ports
        _probe(probes, f"--base-port={base}", "tcp", "127.0.0.1", base, "the world")
        for k in range(drones):
            _probe(probes, f"--base-port={base}", "tcp", "127.0.0.1", base + 1 + k, f"drone {k}")
    world = list(dict.fromkeys([loopback(base), *listen]))
    return world, _connectable(world[0]), [base + 1 + k for k in range(drones)]


def _plan_key(config: LaunchConfig) -> tuple[bytes | None, str, list[str], dict[str, str]]:
    """The mission's key, its source, the children's key flags and environment (no key option: a fresh key)."""
    source, key = config.key_source, config.key
    if source.insecure:
        return None, "insecure", ["--insecure"], {}
    if key is not None:
        if source.file is not None:
            return key, "file", ["--key-file", str(source.file.resolve())], {}
        return key, "env", ["--key-env", str(source.env)], {}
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


def plan_launch(config: LaunchConfig) -> LaunchPlan:
    """Check the ports and ``--key-out``, make the mission's key if none was given, and write ``--key-out``,
    before any child starts (the other flags are checked as ``config`` is made).

    Raises ValueError naming the option at fault.
    """
    key, source, flags, env = _plan_key(config)
    if config.key_out is not None and key is None:
        raise ValueError(f"--key-out={config.key_out}: there is no key to write with --insecure")
    world_listen, world_connect, agent_ports = _plan_ports(config)
    roster = None
    if config.identities is not None:
        try:
            roster = read_roster(config.identities / ROSTER_FILE)
        except ValueError as error:
            raise ValueError(f"--identities={config.identities}: {error}") from None
        if len(roster.drones) != config.mission.drones:
            raise ValueError(
                f"--identities={config.identities}: its roster names {len(roster.drones)} drones, the mission has "
                f"--drones={config.mission.drones}"
            )
        started: list[int | str] = [WORLD, *(i for i in range(config.mission.drones) if i != config.external_drone)]
        missing = [identity_file(who) for who in started if not (config.identities / identity_file(who)).is_file()]
        if missing:
            raise ValueError(f"--identities={config.identities}: {missing[0]} is missing")
    if config.key_out is not None:
        assert key is not None
        _write_key(config.key_out, key)
    plan = LaunchPlan(world_listen, world_connect, agent_ports, key, source, flags, env)
    if roster is not None:
        plan.identities, plan.identity_source, plan.roster = config.identities, "given", roster
    return plan


def issue_identities(config: LaunchConfig, plan: LaunchPlan, directory: Path) -> None:
    """Fresh identities for a keyed mission without ``--identities``, written into ``directory`` (launch's own,
    private, removed when it ends)."""
    if plan.key is None or plan.identities is not None or config.identities_off:
        return
    roster, world, team = issue(config.mission.drones)
    write_identities(directory, roster, [world, *team])
    plan.identities, plan.identity_source, plan.roster = directory, "generated", roster


def _identity_flags(plan: LaunchPlan, who: int | str) -> list[str]:
    if plan.identities is None:
        return []
    return ["--identity", str(plan.identities / identity_file(who)), "--roster", str(plan.identities / ROSTER_FILE)]


def join_hint(config: LaunchConfig, plan: LaunchPlan) -> str:
    """The stderr line that gives the world's endpoints and a ``monitor`` command joining the mission."""
    mission = config.mission
    command = ["swarm-search", "monitor", "--mission", str(mission.id), *config.param_flags]
    command += ["-e", _connectable(plan.world_listen[0])]
    note = ""
    if plan.key_source == "insecure":
        command.append("--insecure")
    elif config.key_out is not None:
        command += ["--key-file", str(config.key_out)]
    elif plan.key_source == "file":
        command += ["--key-file", str(config.key_source.file)]
    elif plan.key_source == "env":
        command += ["--key-env", str(config.key_source.env)]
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
    code = f"import sys; from comms.cli.{module} import {entry}; sys.exit({entry}(sys.argv[1:]))"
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


def run_launch(config: LaunchConfig, plan: LaunchPlan | None = None) -> dict[str, Any]:
    """Start a world and the mission's agents on loopback, wait for the outcome; the launch's report.

    ``plan`` is :func:`plan_launch`'s (made here when None: ValueError for bad flags, before any child).
    """
    if plan is None:
        plan = plan_launch(config)
    with contextlib.ExitStack() as files:
        issue_identities(config, plan, Path(files.enter_context(tempfile.TemporaryDirectory())))
        launch = _Launch(config, plan)
        with _children() as children:
            launch.start(children, files)
            error = launch.wait()
            launch.settle(error)
        return launch.finish(error)


class _Launch:
    """One launched mission: its children's environment and flags, the children started, the monitor
    watching them, the faults injected, and the report."""

    def __init__(self, config: LaunchConfig, plan: LaunchPlan) -> None:
        self.config, self.plan, self.faults = config, plan, config.faults
        self.began = time.monotonic()
        self.ports = list(plan.agent_ports)
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(filter(None, (root, env.get("PYTHONPATH"))))
        env[WRONG_KEY_ENV] = secrets.token_hex(16)
        env.update(plan.env)
        self.env = env
        self.shared = _shared_flags(config)
        late = config.mission.late_drone
        self.late_flags = [] if late is None else ["--late-drone", str(late)]
        report: dict[str, Any] = {"ok": False, "found": False, "correct": False, "search_time": None}
        report["key_source"] = plan.key_source
        report["identities"] = plan.identity_source
        report["external_drone"] = config.external_drone
        report["byzantine"] = {"count": config.liars, "strategy": config.liar_strategy} if config.liars else None
        report["key_out"] = None if config.key_out is None else str(config.key_out)
        agent_endpoints = {str(i): [loopback(port)] for i, port in enumerate(self.ports)}
        report["endpoints"] = {"world": list(plan.world_listen), "agents": agent_endpoints}
        report["argv"] = {"world": None, "agents": {}}
        self.report = report
        self.children: list[_Child] = []
        self.files = contextlib.ExitStack()
        self.agents: dict[int, _Child] = {}
        self.monitor: Monitor | None = None
        self.progress: _Progress | None = None
        # --kill-drone: the victim, and once launch has killed it, its non-zero exit is no failure
        self.killed: _Child | None = None
        self.deadline = self.kill_at = self.late_at = math.inf

    def start(self, children: list[_Child], files: contextlib.ExitStack) -> None:
        """Start the world, launch's monitor and every agent but a late one."""
        config, plan = self.config, self.plan
        self.children, self.files = children, files
        world_flags = [*self.shared, "--max-lead", str(config.max_lead), *plan.key_flags, *self.late_flags]
        world_flags += _identity_flags(plan, WORLD)
        world_argv = [*world_flags, *_net_flags(plan.world_listen, [])]
        _spawn(children, files, "world", "world_main", world_argv, self.env)
        self.report["argv"]["world"] = world_argv
        print(join_hint(config, plan), file=sys.stderr, flush=True)
        # the clock triggers are states of the mission: launch's monitor sees the drones' clocks
        if not config.quiet or self.faults.kill_at_clock is not None or self.faults.late_at_clock is not None:
            watch_conf = make_config(connect=[plan.world_connect], multicast_scouting=False)
            files.enter_context(admitted(plan.key, config.mission.id, watch_conf))
            self.monitor = files.enter_context(
                Monitor(watch_conf, config.mission.id, config.mission.params, plan.key, roster=plan.roster)
            )
            self.progress = None if config.quiet else _Progress(self.monitor, config.mission.drones, sys.stderr)
        for i in range(config.mission.drones):
            if i != config.mission.late_drone:
                self.spawn_agent(i)
        self.deadline = self.began + config.timeout
        self.kill_at = time.monotonic() + self.faults.kill_after
        self.late_at = time.monotonic() + self.faults.late_after

    def spawn_agent(self, i: int, restart: bool = False) -> None:
        ports, late = self.ports, self.config.mission.late_drone
        keys = ["--key-env", WRONG_KEY_ENV] if i == self.faults.wrong_key_drone else self.plan.key_flags
        # every agent connects to the world; the late or restarted one to every other agent, which
        # are all up (a restarted one listens on a new port: the dead process's may still be held)
        if i == late or restart:
            others = [p for j, p in enumerate(ports) if j != i]
        else:
            others = [p for j, p in enumerate(ports[:i]) if j != late]
        if restart:
            (ports[i],) = free_ports(1)
            self.report["endpoints"]["agents"][str(i)] = [loopback(ports[i])]
        net = _net_flags([loopback(ports[i])], [self.plan.world_connect, *map(loopback, others)])
        argv = ["--id", str(i), *_peer_flags(self.config), *self.late_flags, *self.shared, *keys]
        argv += _identity_flags(self.plan, i)
        honest = self.config.mission.drones - self.config.liars
        if i >= honest:
            argv += ["--byzantine-strategy", self.config.liar_strategy, "--honest", str(honest)]
        argv += net
        entry = "liar_main" if i >= honest else "agent_main"
        _spawn(self.children, self.files, f"{'liar' if i >= honest else 'agent'} {i}", entry, argv, self.env)
        self.agents[i] = self.children[-1]
        self.report["argv"]["agents"][str(i)] = argv

    def wait(self) -> str | None:
        """Watch the mission, injecting the faults, until the world exits; what went wrong, if anything (a
        child that died early, the timeout)."""
        world = self.children[0]
        error = None
        while world.process.poll() is None:
            if self.monitor is not None and self.progress is None:
                self.monitor.poll()
            clocks = {} if self.monitor is None else {i: s.clock for i, s in self.monitor.view.drones.items()}
            self._start_late_drone(clocks)
            self._kill_drone(clocks)
            error = self._failure()
            if error is not None:
                break
            if self.progress is not None:
                self.progress.update()
            time.sleep(0.02)
        if self.progress is not None:
            self.progress.update(final=True)
        return error

    def _start_late_drone(self, clocks: dict[int, float]) -> None:
        late, report = self.config.mission.late_drone, self.report
        others = [clock for i, clock in clocks.items() if i != late]
        others = others if len(others) == self.config.mission.drones - 1 else []  # every other drone seen
        if late == self.config.external_drone:
            return
        if late is not None and "late" not in report and _due(self.late_at, self.faults.late_at_clock, others):
            self.spawn_agent(late)
            report["late"] = {"drone": late, "after": time.monotonic() - self.began}
            report["late"]["clock"] = min(others) if others else None

    def _kill_drone(self, clocks: dict[int, float]) -> None:
        drone, report = self.faults.kill_drone, self.report
        victim = None if drone is None else self.agents.get(drone)
        victim_clock = [clocks[drone]] if drone in clocks else []
        if victim is None or drone is None or "killed" in report:
            return
        if not _due(self.kill_at, self.faults.kill_at_clock, victim_clock):
            return
        running = victim.process.poll() is None
        if running:
            victim.process.send_signal(signal.SIGKILL)
            self.killed = victim
        report["killed"] = {"drone": drone, "after": time.monotonic() - self.began, "running": running}
        report["killed"]["clock"] = victim_clock[0] if victim_clock else None
        if self.faults.restart:
            victim.process.wait()
            self.spawn_agent(drone, restart=True)
            report["restarted"] = {"drone": drone, "after": time.monotonic() - self.began}

    def _failure(self) -> str | None:
        """A child dead before its time, or the timeout, if either."""
        # a drone given the wrong key may give up on the start it never gets: that is the fault injected
        wrong = self.faults.wrong_key_drone
        intruder = self.agents.get(wrong) if wrong is not None else None
        spared = (self.killed, intruder)
        dead = [c for c in self.agents.values() if c not in spared and c.process.poll() not in (None, 0)]
        if dead:
            return f"{dead[0].name} exited early with {dead[0].process.returncode}: {dead[0].stderr_tail()}"
        if time.monotonic() > self.deadline:
            return f"timeout after {self.config.timeout} s"
        return None

    def settle(self, error: str | None) -> None:
        """The agents stop on the world's status or when its token goes: give them a moment to."""
        world = self.children[0]
        settled = error is None and world.process.returncode == 0
        grace = min(self.deadline, time.monotonic() + 5.0) if settled else time.monotonic()
        while any(c.process.poll() is None for c in self.children[1:]) and time.monotonic() < grace:
            time.sleep(0.02)

    def finish(self, error: str | None) -> dict[str, Any]:
        """The report, once every child has stopped: the world's status, each drone's counters, the exit codes."""
        world, agents, report, drones = self.children[0], self.agents, self.report, self.config.mission.drones
        status = world.last_json() if world.process.returncode == 0 else None
        if status is None and error is None:
            error = f"world exited with {world.process.returncode}: {world.stderr_tail()}"
        if status is not None:
            report.update(status)
            report["world_drones"] = status["drones"]
        # by drone id (a late drone's process is started last, or never if the mission ended first)
        report["drones"] = [(agents[i].last_json() if i in agents else None) or {"drone": i} for i in range(drones)]
        report["exit_codes"] = [world.process.returncode] + [
            agents[i].process.returncode if i in agents else None for i in range(drones)
        ]
        report["stderr"] = {c.name: c.stderr_tail() for c in self.children if c.process.returncode}
        report.setdefault("killed", None)
        report.setdefault("restarted", None)
        report.setdefault("late", None)
        report["ok"] = error is None
        report["error"] = error
        report["wall_seconds"] = time.monotonic() - self.began
        return report
