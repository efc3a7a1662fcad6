"""Helpers of ``tests/test_attacks.py``: keyed missions run by ``launch`` in a subprocess, and attackers.

An :class:`Attacker` is a real Zenoh session on 127.0.0.1 that connects to every port of a mission (the
world's and each drone's, ``launch --base-port``): an *outsider* has no credentials; a *password holder*
gets :func:`comms.net.auth.apply`'s credentials of the mission (Zenoh admits it) but not the key, so it can
hear, declare and put, never tag. Its attacks run in threads of the test's process while the mission runs;
every wait is bounded and every session is closed (an unclosed session can hang the interpreter).
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import zenoh

from comms.net.auth import apply
from comms.net.zenoh_bus import make_config
from swarm.params import SearchParams
from swarm.world import Mission

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = "import sys; from comms.cli.launch import launch_main; sys.exit(launch_main(sys.argv[1:]))"
WORLD = "import sys; from comms.cli.world import world_main; sys.exit(world_main(sys.argv[1:]))"
AGENT = "import sys; from comms.cli.agent import agent_main; sys.exit(agent_main(sys.argv[1:]))"
SMALL = ["--b", "40", "--a", "3", "--t-max", "2000"]
PARAMS = SearchParams(b=40, a=3.0, t_max=2000.0)
"""The parameters :data:`SMALL` gives the mission."""
DRONES = 4
FAST_RETRY = {"period_init_ms": 20, "period_max_ms": 100, "period_increase_factor": 1.5}
"""The attacker retries its connections quickly: it is connected as soon as each process listens."""


def target_of(seed: int, drones: int = DRONES) -> list[int]:
    """The target cell of the mission of ``seed`` (the world draws it with the simulator's seed layout)."""
    return list(Mission(PARAMS, seed=seed, n_drones=drones, record=False).target)


def mission_id() -> int:
    """A fresh mission id: it marks the mission's processes in the process table too (``--mission M``)."""
    return random.randrange(10**6, 10**7)


def summary(report: dict[str, Any]) -> str:
    """The fields of a launch report that say what went wrong."""
    fields = ("ok", "error", "found", "correct", "declared_cell", "target", "declared_by", "forced", "rejected")
    brief = {name: report.get(name) for name in fields}
    brief["exit_codes"] = report.get("exit_codes")
    brief["stderr"] = {name: text[-600:] for name, text in (report.get("stderr") or {}).items()}
    return json.dumps(brief)


def port_block(n: int) -> int:
    """A port P with P .. P+n-1 all free on 127.0.0.1 now (below Linux's ephemeral range)."""
    for _ in range(200):
        base = random.randrange(20000, 32000)
        with contextlib.ExitStack() as stack:
            try:
                for port in range(base, base + n):
                    stack.enter_context(socket.socket()).bind(("127.0.0.1", port))
            except OSError:
                continue
            return base
    raise RuntimeError("no free block of ports")


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def net(port: int, *connect: int) -> list[str]:
    """Network flags of a process listening on 127.0.0.1:``port`` and connecting to the ``connect`` ports."""
    flags = ["--mode", "peer", "--no-multicast-scouting", "--listen", endpoint(port)]
    for other in connect:
        flags += ["--connect", endpoint(other)]
    return flags


def last_json(text: str) -> dict[str, Any] | None:
    for line in reversed(text.strip().splitlines()):
        with contextlib.suppress(ValueError):
            obj = json.loads(line)
            if isinstance(obj, dict):
                return obj
    return None


def processes_with(marker: str) -> list[int]:
    """Pids of the processes whose command line holds ``marker`` (read from /proc)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                line = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue  # the process ended while we looked
            if marker in line:
                pids.append(int(entry.name))
    return pids


class Child:
    """A subprocess whose stdout and stderr go to files (nobody has to read a pipe while it runs)."""

    def __init__(self, argv: Sequence[str], env: dict[str, str] | None = None) -> None:
        self.out: IO[bytes] = tempfile.TemporaryFile()  # noqa: SIM115  # closed by close()
        self.err: IO[bytes] = tempfile.TemporaryFile()  # noqa: SIM115
        self.process = subprocess.Popen(
            list(argv), stdout=self.out, stderr=self.err, cwd=ROOT, env=env, start_new_session=True
        )

    def wait(self, timeout: float) -> int:
        """The exit code; the child is killed if it has not exited within ``timeout`` seconds."""
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise

    def kill(self) -> None:
        """Stop the child if it still runs: SIGTERM first (launch then stops its own children, which run in
        sessions of their own), SIGKILL to its process group if it has not exited 10 s later."""
        if self.process.poll() is not None:
            return
        self.process.terminate()
        try:
            self.process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()

    def stdout(self) -> str:
        self.out.seek(0)
        return self.out.read().decode(errors="replace")

    def stderr(self) -> str:
        self.err.seek(0)
        return self.err.read().decode(errors="replace")

    def close(self) -> None:
        self.kill()
        self.out.close()
        self.err.close()


class Launch:
    """``launch --json --quiet`` of a keyed mission on ports known in advance, in a subprocess.

    The world is on ``tcp/127.0.0.1:base`` and drone K on ``base + 1 + K`` (:attr:`ports`): an attacker
    can connect to them before they listen.
    """

    def __init__(
        self,
        key_file: Path,
        mission: int,
        seed: int = 0,
        *flags: str,
        drones: int = DRONES,
        base: int | None = None,
        timeout: float = 45.0,
    ) -> None:
        self.base = port_block(drones + 1) if base is None else base
        self.ports = [self.base + k for k in range(drones + 1)]
        self.mission = mission
        self.argv = [sys.executable, "-c", LAUNCH, *SMALL, "--json", "--quiet", "--timeout", str(timeout)]
        self.argv += ["--drones", str(drones), "--seed", str(seed), "--mission", str(mission)]
        self.argv += ["--key-file", str(key_file), "--base-port", str(self.base), *flags]
        self.timeout = timeout
        self.child: Child | None = None
        self.began = 0.0

    def start(self) -> Launch:
        self.began = time.monotonic()
        self.child = Child(self.argv)
        return self

    def running(self) -> bool:
        return self.child is not None and self.child.process.poll() is None

    def wait(self, expect: int | None = 0) -> dict[str, Any]:
        """Launch's report (the last line of its output), once it exited (with ``expect``, unless None)."""
        assert self.child is not None
        try:
            code = self.child.wait(self.timeout + 30)
            out, err = self.child.stdout(), self.child.stderr()
        finally:
            self.child.close()
        report = last_json(out)
        assert report is not None, err[-3000:]
        if expect is not None:
            assert code == expect, f"launch exited {code}: {report.get('error')}; stderr: {err[-3000:]}"
        report["launch_stderr"] = err
        return report

    def __enter__(self) -> Launch:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self.child is not None:
            self.child.close()


def run_launch(key_file: Path, mission: int, seed: int = 0, *flags: str, **kwargs: Any) -> dict[str, Any]:
    """A mission without attacker: its report."""
    with Launch(key_file, mission, seed, *flags, **kwargs) as run:
        return run.wait()


class Attacker:
    """An attacker's Zenoh session connected to ``ports`` on 127.0.0.1, and the threads of its attacks.

    ``key`` (with ``directory``) makes it a password holder of ``mission`` (:func:`comms.net.auth.apply`); None,
    an outsider. It always watches the mission's liveliness tokens (:attr:`tokens`) and, with ``record``,
    every sample on ``swarm/<mission>/**`` (:attr:`samples`, with the liveliness tokens in :attr:`tokens`).
    """

    def __init__(
        self,
        ports: Sequence[int],
        mission: int,
        key: bytes | None = None,
        directory: Path | None = None,
        record: bool = False,
    ) -> None:
        self.mission = mission
        self.conf = make_config(
            connect=[endpoint(port) for port in ports], listen=["tcp/127.0.0.1:0"], multicast_scouting=False
        )
        self.conf.insert_json5("connect/retry", json.dumps(FAST_RETRY))
        if key is not None:
            assert directory is not None
            directory.mkdir(parents=True, exist_ok=True)
            apply(self.conf, key, mission, directory)
        self.record = record
        self.tokens: list[tuple[str, bool]] = []
        """Every liveliness sample seen on ``swarm/<mission>/**``: (key, whether the token appeared); those of
        the attacker's own tokens (:meth:`token`) included."""
        self.samples: list[tuple[str, bytes]] = []
        """With ``record``: every sample put on ``swarm/<mission>/**`` (key, payload), in arrival order."""
        self.queries: list[tuple[str, bytes]] = []
        """Queries its queryables received: (the queryable's key, payload)."""
        self.sent = 0
        """Puts, replies and queries it made."""
        self.errors: list[BaseException] = []
        self.stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._stack = contextlib.ExitStack()
        self._lock = threading.Lock()

    def __enter__(self) -> Attacker:
        try:
            self.session = self._stack.enter_context(zenoh.open(self.conf))
            pattern = f"swarm/{self.mission}/**"
            self._stack.enter_context(self.session.liveliness().declare_subscriber(pattern, self._token, history=True))
            if self.record:
                self._stack.enter_context(
                    self.session.declare_subscriber(pattern, self._sample, allowed_origin=zenoh.Locality.REMOTE)
                )
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        for thread in self._threads:
            thread.join(timeout=10.0)
        alive = [thread.name for thread in self._threads if thread.is_alive()]
        self._stack.close()
        assert not alive, f"attacker threads did not stop: {alive}"

    def _token(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.tokens.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    def _sample(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes()))

    def peers(self) -> set[str]:
        """Zenoh ids of the sessions this one has a transport with."""
        return {str(zid) for zid in self.session.info.peers_zid()}

    def token(self, key: str) -> None:
        """Declare a liveliness token on ``key`` for as long as the attacker's session lives."""
        self._stack.enter_context(self.session.liveliness().declare_token(key))

    def queryable(self, key: str, answer: Callable[[str, zenoh.Query], Sequence[bytes]]) -> None:
        """Answer every query on ``key`` at once with ``answer(key, query)``, each item a reply on ``key``
        (none: the query is finalized without a reply). The query's own key expression may be a wildcard."""

        def serve(query: zenoh.Query) -> None:
            try:
                payload = b"" if query.payload is None else query.payload.to_bytes()
                with self._lock:
                    self.queries.append((key, payload))
                with query:
                    for data in answer(key, query):
                        query.reply(key, data)
                        self.sent += 1
            except Exception as error:  # reported by the test
                self.errors.append(error)

        self._stack.enter_context(self.session.declare_queryable(key, serve))

    def watch(self, key: str, callback: Callable[[zenoh.Sample], None]) -> None:
        """Call ``callback`` (on a Zenoh thread) with every sample put on ``key``."""
        self._stack.enter_context(self.session.declare_subscriber(key, callback))

    def put(self, key: str, data: bytes) -> None:
        self.session.put(key, data)
        self.sent += 1

    def ask(self, key: str, data: bytes, timeout: float = 1.0) -> None:
        """Query ``key`` (every queryable) with ``data``; the replies are dropped."""
        self.session.get(
            key,
            lambda reply: None,
            payload=data,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=timeout,
        )
        self.sent += 1

    def spawn(self, attack: Callable[[Attacker], None], name: str = "attack") -> None:
        """Run ``attack(self)`` in a thread; it must return soon after :attr:`stop` is set."""

        def run() -> None:
            try:
                attack(self)
            except Exception as error:  # reported by the test
                self.errors.append(error)

        thread = threading.Thread(target=run, name=name, daemon=True)
        self._threads.append(thread)
        thread.start()

    def until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Whether ``done()`` held within ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True


@contextlib.contextmanager
def attacking(run: Launch, attacker: Attacker, *attacks: Callable[[Attacker], None]) -> Iterator[Attacker]:
    """The attacker's session opened, its ``attacks`` started, then the mission launched; all stopped after."""
    with attacker:
        for attack in attacks:
            attacker.spawn(attack)
        with run:
            yield attacker
        attacker.stop.set()


class Team:
    """A world and its agents started by hand, as launch starts them (every agent connects to the world and
    to the agents started before it), but without launch's supervision: each process runs to its own end.

    ``connect`` ports are added to every process's connections (another mission's, to join the two).
    """

    def __init__(
        self,
        key_file: Path,
        mission: int,
        seed: int,
        *flags: str,
        drones: int = DRONES,
        connect: Sequence[int] = (),
    ) -> None:
        self.base = port_block(drones + 1)
        self.ports = [self.base + k for k in range(drones + 1)]
        self.mission = mission
        self.drones = drones
        self.shared = ["--mission", str(mission), "--drones", str(drones), "--seed", str(seed), *SMALL]
        self.shared += ["--key-file", str(key_file), *flags]
        self.connect = list(connect)
        self.world: Child | None = None
        self.agents: list[Child] = []

    def __enter__(self) -> Team:
        try:
            self.world = Child([sys.executable, "-c", WORLD, *self.shared, *net(self.base, *self.connect)])
            for k in range(self.drones):
                links = net(self.ports[1 + k], self.base, *self.ports[1 : 1 + k], *self.connect)
                self.agents.append(Child([sys.executable, "-c", AGENT, "--id", str(k), *self.shared, *links]))
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for child in [self.world, *self.agents]:
            if child is not None:
                child.close()

    def wait(self, timeout: float) -> tuple[list[int], list[str], list[dict[str, Any] | None]]:
        """Every process's exit code, stderr and last JSON line (the world first), each within ``timeout`` s
        (from now); a process still running then is killed (and the wait raises)."""
        deadline = time.monotonic() + timeout
        children = [child for child in [self.world, *self.agents] if child is not None]
        codes = [child.wait(max(0.1, deadline - time.monotonic())) for child in children]
        return codes, [child.stderr() for child in children], [last_json(child.stdout()) for child in children]
