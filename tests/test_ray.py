"""Monte Carlo on Ray (``--executor ray``; :class:`swarm.montecarlo.RayExecutor`): the same rows, in run
order, as the process pool, whatever the order the tasks end in.

The chunking, the addresses, the TCP check of an address and the one-line errors need no Ray and always run.
The rest runs on a local Ray instance: skipped when Ray is not installed (CI installs ``.[test]`` only;
``pip install '.[ray]'`` adds it), and marked ``slow`` (an instance takes seconds to start).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from envs.cli.experiments import SwarmScenario, scaling
from swarm.cli.dispatch import main
from swarm.montecarlo import (
    LOCAL_WORKER_NICENESS,
    MAX_CHUNK_RUNS,
    MIN_CHUNK_RUNS,
    RAY_NOT_INSTALLED,
    REACH_SECONDS,
    TASKS_PER_CPU,
    ExecutorError,
    RayExecutor,
    Scenario,
    local_system_config,
    monte_carlo,
    parse_ray_address,
    ray_chunks,
    unreachable,
)
from swarm.params import SearchParams

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(sys.executable).parent / "swarm-search"
SMALL = SearchParams(b=40, a=3.0)
TIMING = {"wall_seconds", "runs_per_second", "workers", "executor", "startup_seconds", "ray"}
"""The fields of a summary that say how the runs ran, not what they gave."""


def outcome(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary without :data:`TIMING`."""
    return {key: value for key, value in summary.items() if key not in TIMING}


# --- chunking ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("runs", "cpus", "size", "tasks"),
    [
        (1, 1, 1, 1),
        (7, 64, 1, 7),  # fewer runs than CPUs: one run a task
        (40, 2, 20, 2),  # 50 a task would leave a CPU idle
        (400, 2, 50, 8),  # the measured command: TASKS_PER_CPU tasks per CPU of MIN_CHUNK_RUNS
        (1000, 2, 125, 8),
        (1000, 64, 16, 63),  # a cluster: every CPU busy rather than 50 a task
        (401, 3, 50, 9),
        (100_000, 2, MAX_CHUNK_RUNS, 500),
    ],
)
def test_chunks_cover_every_run_once_in_order(runs: int, cpus: int, size: int, tasks: int) -> None:
    chunks = ray_chunks(runs, cpus)
    assert [i for chunk in chunks for i in chunk] == list(range(runs))  # every run once, in order
    assert all(chunk.step == 1 for chunk in chunks)
    sizes = [len(chunk) for chunk in chunks]
    assert (sizes[0], len(chunks)) == (size, tasks)
    assert all(s == size for s in sizes[:-1]) and 0 < sizes[-1] <= size <= MAX_CHUNK_RUNS
    # at least MIN_CHUNK_RUNS a task unless that leaves CPUs idle; then the fewest a task that keeps them busy
    assert size >= min(MIN_CHUNK_RUNS, math.ceil(runs / cpus))
    if math.ceil(runs / cpus) <= MIN_CHUNK_RUNS:
        assert size == math.ceil(runs / cpus)
    if size < MAX_CHUNK_RUNS:
        assert len(chunks) <= TASKS_PER_CPU * cpus


def test_chunks_refuse_no_runs_or_no_cpus() -> None:
    with pytest.raises(ValueError, match="runs"):
        ray_chunks(0, 2)
    with pytest.raises(ValueError, match="cpus"):
        ray_chunks(10, 0)


# --- addresses and their TCP check (no Ray) ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "parsed"),
    [
        ("10.0.0.5:6379", ("10.0.0.5", 6379)),
        ("head.example:6380", ("head.example", 6380)),
        ("[::1]:6379", ("::1", 6379)),
        ("ray://head:10001", ("head", 10001)),
        ("auto", None),
        ("local", None),
    ],
)
def test_good_addresses(text: str, parsed: tuple[str, int] | None) -> None:
    assert parse_ray_address(text) == parsed


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("nonsense", "give HOST:PORT"),
        ("head", "give HOST:PORT"),
        (":6379", "give HOST:PORT"),
        ("head:port", "the port must be an integer"),
        ("head:0", "the port must be an integer in [1, 65535]"),
        ("head:70000", "the port must be an integer in [1, 65535]"),
        ("http://head:8265", "http:// is the dashboard's"),
        ("head name:6379", "give HOST:PORT"),
    ],
)
def test_bad_addresses(text: str, why: str) -> None:
    with pytest.raises(ValueError) as error:
        parse_ray_address(text)
    assert str(error.value).startswith(repr(text)) and why in str(error.value)


def _closed_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
    return port


class Server:
    """A loopback TCP server, not Ray's: it accepts every connection and sends ``answer`` at once (None: stays
    silent)."""

    def __init__(self, answer: bytes | None) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.port: int = self.sock.getsockname()[1]
        self.answer = answer
        self.connections: list[socket.socket] = []
        # a connection accepted while close() runs is closed by whichever of the two comes second
        self._lock = threading.Lock()
        self._closed = False
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with self._lock:
                if self._closed:
                    conn.close()
                    return
                self.connections.append(conn)
            if self.answer is not None:
                with contextlib.suppress(OSError):  # the client may have gone
                    conn.sendall(self.answer)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self.sock.close()
            for conn in self.connections:
                conn.close()


@pytest.fixture
def server() -> Iterator[Callable[[bytes | None], Server]]:
    opened: list[Server] = []

    def make(answer: bytes | None) -> Server:
        opened.append(Server(answer))
        return opened[-1]

    yield make
    for each in opened:
        each.close()


def test_the_tcp_check_tells_a_listener_from_nothing(server: Callable[[bytes | None], Server]) -> None:
    assert unreachable("127.0.0.1", server(None).port) is None  # something listens: ray.init is to tell what
    assert unreachable("127.0.0.1", server(b"HTTP/1.1 400 Bad Request\r\n\r\n").port) is None
    assert unreachable("127.0.0.1", _closed_port()) == "connection refused: no Ray head listens there"
    assert unreachable("no-such-host.invalid", 6379) == "unknown host 'no-such-host.invalid'"


def test_the_tcp_check_is_bounded_by_its_timeout(monkeypatch: pytest.MonkeyPatch) -> None:
    # a host that never answers (a firewall, a host that is off), as the socket module reports it
    asked: list[tuple[tuple[str, int], float]] = []

    def silent(address: tuple[str, int], timeout: float) -> socket.socket:
        asked.append((address, timeout))
        raise TimeoutError

    monkeypatch.setattr(socket, "create_connection", silent)
    assert unreachable("head", 6379, timeout=0.3) == "no answer within 0.3 s"
    assert unreachable("head", 6379) == "no answer within 3 s"
    assert asked == [(("head", 6379), 0.3), (("head", 6379), REACH_SECONDS)] and REACH_SECONDS == 3.0


def test_an_unreachable_address_is_one_line_naming_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    port = _closed_port()
    with pytest.raises(ExecutorError, match=rf"^--address=127.0.0.1:{port}: cannot reach a Ray cluster: connection"):
        RayExecutor(f"127.0.0.1:{port}", label="--address").check()
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    with pytest.raises(ExecutorError, match=rf"^RAY_ADDRESS=127.0.0.1:{port}: cannot reach"):
        RayExecutor().check()
    monkeypatch.setenv("RAY_ADDRESS", "nonsense")
    with pytest.raises(ExecutorError, match=r"^RAY_ADDRESS=nonsense: 'nonsense': give HOST:PORT"):
        RayExecutor().check()


def test_a_listener_passes_the_tcp_check_then_ray_is_asked(
    server: Callable[[bytes | None], Server], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ModuleNotFoundError
    with pytest.raises(ImportError, match=r"pip install 'swarm-search\[ray\]'"):
        RayExecutor(f"127.0.0.1:{server(None).port}").check()


NOT_RAY_CONNECT_SECONDS = 2.0
"""``ray.init``'s time to connect in :func:`test_a_listener_that_is_not_ray_is_one_line_within_the_timeout`: the
bound under test, waited in full (nothing there ever answers as a Ray head), so it is short; a machine too
loaded for ``ray.init`` to fail first still ends in the bound's line. Ray is imported before it starts."""


@pytest.mark.slow
@pytest.mark.parametrize("answer", [None, b"HTTP/1.1 400 Bad Request\r\n\r\n"], ids=["silent", "http"])
def test_a_listener_that_is_not_ray_is_one_line_within_the_timeout(
    answer: bytes | None, server: Callable[[bytes | None], Server]
) -> None:
    """Something listens at the address, but not a Ray head: ``ray.init`` (which would retry for minutes) is
    given ``connect_seconds``, then one line naming the address. In a process of its own: the ``ray.init``
    left running there must not meet this process's Ray."""
    if importlib.util.find_spec("ray") is None:
        pytest.skip("Ray is not installed (pip install '.[ray]')")
    address = f"127.0.0.1:{server(answer).port}"
    code = (
        "import sys; from swarm.montecarlo import ExecutorError, RayExecutor\n"
        "try:\n"
        f"    RayExecutor({address!r}, label='--address', connect_seconds={NOT_RAY_CONNECT_SECONDS}).open()\n"
        "except ExecutorError as error:\n"
        "    print(error); sys.exit(2)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    began = time.monotonic()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    took = time.monotonic() - began
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"--address={address}: "), done.stdout
    assert f"no Ray cluster answered within {NOT_RAY_CONNECT_SECONDS:g} s" in lines[0] or "cannot connect" in lines[0]
    assert took < NOT_RAY_CONNECT_SECONDS + 60  # the bound, plus importing Ray in a new interpreter


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    return lines[0]


SMALL_ARGS = ["--runs", "4", "--b", "40", "--target", "random"]


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["mc", "--executor", "dask"], "swarm-search mc: error: --executor: invalid choice: 'dask'"),
        (["mc", "--address", "127.0.0.1:6379"], "swarm-search mc: error: --address=127.0.0.1:6379: only with"),
        (["mc", "--executor", "ray", "--address", "h:0"], "swarm-search mc: error: --address: 'h:0': the port"),
        (["swarm-mc", "--address", "h:6379"], "swarm-search swarm-mc: error: --address=h:6379: only with"),
        (["scaling", "--executor", "ray", "--address", "x"], "swarm-search scaling: error: --address: 'x': give"),
    ],
)
def test_bad_executor_options_exit_2_with_one_line(
    argv: list[str], line: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _fails(argv, capsys).startswith(line)


@pytest.mark.parametrize("command", ["mc", "swarm-mc", "scaling"])
def test_an_unreachable_address_fails_every_command_before_work(
    command: str, capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    port = _closed_port()
    line = _fails([command, *SMALL_ARGS, "--executor", "ray", "--address", f"127.0.0.1:{port}"], capsys)
    assert line.startswith(f"swarm-search {command}: error: --address=127.0.0.1:{port}: cannot reach a Ray cluster")
    assert list(tmp_path.iterdir()) == []  # scaling's --out was not made


def test_without_ray_the_ray_executor_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ModuleNotFoundError
    line = _fails(["mc", *SMALL_ARGS, "--executor", "ray"], capsys)
    assert line == f"swarm-search mc: error: --executor ray: {RAY_NOT_INSTALLED}"
    assert RAY_NOT_INSTALLED == "ray is not installed: pip install 'swarm-search[ray]'"
    with pytest.raises(ImportError, match=r"pip install 'swarm-search\[ray\]'"):
        monte_carlo(Scenario(params=SMALL), 2, executor="ray")
    # and the model runs without it
    assert len(monte_carlo(Scenario(params=SMALL), 2, workers=1).rows) == 2


def test_the_model_imports_no_ray() -> None:
    code = (
        "import sys, swarm.cli.dispatch, swarm.cli.commands, swarm.montecarlo, envs.cli.commands, envs.cli.experiments;"
        "sys.exit(1 if 'ray' in sys.modules else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT, timeout=60).returncode == 0


def test_a_local_instance_runs_its_workers_at_normal_priority_unless_the_user_says() -> None:
    assert local_system_config({}) == {"worker_niceness": LOCAL_WORKER_NICENESS} == {"worker_niceness": 0}
    # the user's own setting is Ray's to read from the environment
    assert local_system_config({"RAY_worker_niceness": "15"}) == {}
    assert local_system_config({"RAY_worker_niceness": "0", "PATH": "/bin"}) == {}


# --- on a local Ray instance ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray() -> Any:
    return pytest.importorskip("ray")


@pytest.fixture(scope="module")
def ray_session(ray: Any) -> Iterator[Any]:
    """A local Ray instance this module starts (the executor then uses it, and leaves it up)."""
    if ray.is_initialized():  # pragma: no cover - another module's
        yield ray
        return
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_monte_carlo_on_its_own_ray_instance_equals_the_pool_row_for_row(
    ray: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    if ray.is_initialized():  # pragma: no cover - tests run out of order
        pytest.skip("Ray is initialised in this process already: this test starts and stops its own instance")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    scenario = Scenario(params=SMALL)  # random targets
    pool = monte_carlo(scenario, 40, base_seed=5, workers=2)
    on_ray = monte_carlo(scenario, 40, base_seed=5, executor="ray", address="local")
    assert on_ray.rows == pool.rows
    assert [r["seed"] for r in on_ray.rows] == list(range(5, 45))
    summary = on_ray.summary()
    assert outcome(summary) == outcome(pool.summary())
    assert summary["executor"] == "ray" and pool.summary()["executor"] == "pool"
    assert summary["ray"]["started_local_instance"] is True
    cpus = summary["ray"]["cluster_cpus"]
    chunks = ray_chunks(40, cpus)
    assert (summary["ray"]["tasks"], summary["ray"]["chunk_runs"]) == (len(chunks), len(chunks[0]))
    assert summary["startup_seconds"] > 0 and summary["wall_seconds"] > 0
    assert not ray.is_initialized()  # the instance it started is shut down


@pytest.mark.slow
@pytest.mark.parametrize(("environ", "niceness"), [({}, 0), ({"RAY_worker_niceness": "15"}, 15)], ids=["ours", "user"])
def test_the_workers_of_a_local_instance_the_executor_starts_run_at_its_niceness(
    ray: Any, monkeypatch: pytest.MonkeyPatch, environ: dict[str, str], niceness: int
) -> None:
    """Ray's default (15) makes a local Monte Carlo wait for every other job of the machine: 0.16x the pool's speed
    beside two busy loops (docs/performance.md); the executor's own instance runs them as the pool's run."""
    if ray.is_initialized():  # pragma: no cover - tests run out of order
        pytest.skip("Ray is initialised in this process already: this test starts and stops its own instance")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.delenv("RAY_worker_niceness", raising=False)
    for name, value in environ.items():
        monkeypatch.setenv(name, value)
    with RayExecutor("local") as executor:
        assert executor.started_local_instance
        seen = ray.get([ray.remote(lambda: os.nice(0)).remote() for _ in range(2)])
    assert seen == [niceness, niceness]
    assert not ray.is_initialized()


@pytest.mark.slow
def test_at_most_workers_tasks_at_once_gives_the_same_rows(ray_session: Any) -> None:
    scenario = Scenario(params=SMALL)
    pool = monte_carlo(scenario, 60, base_seed=11, workers=2)
    on_ray = monte_carlo(scenario, 60, base_seed=11, workers=1, executor="ray")
    assert on_ray.rows == pool.rows
    summary = on_ray.summary()
    assert (summary["ray"]["tasks"], summary["ray"]["chunk_runs"], summary["workers"]) == (2, 50, 1)
    assert summary["ray"]["started_local_instance"] is False  # the module's instance
    assert ray_session.is_initialized()  # and left up


@pytest.mark.slow
def test_swarm_monte_carlo_on_ray_equals_the_pool_row_for_row(ray_session: Any) -> None:
    scenario = SwarmScenario(params=SMALL, n_drones=2, mode="limited")  # lossy links: more of the streams
    pool = monte_carlo(scenario, 12, base_seed=3, workers=2)
    on_ray = monte_carlo(scenario, 12, base_seed=3, executor="ray")
    assert on_ray.rows == pool.rows
    assert on_ray.rows[0]["messages_sent"] > 0
    assert outcome(on_ray.summary()) == outcome(pool.summary())
    assert ray_session.is_initialized()


@pytest.mark.slow
def test_scaling_on_ray_equals_the_pool(ray_session: Any, tmp_path: Path) -> None:
    def study(out: Path, executor: str) -> list[dict[str, Any]]:
        rows = scaling(
            out,
            runs=6,
            drones=(1, 2),
            modes=("independent", "fusion"),
            params=SMALL,
            progress=False,
            workers=2,
            executor=executor,
        )
        return [{k: v for k, v in row.items() if k != "runs_per_second"} for row in rows]

    assert study(tmp_path / "ray", "ray") == study(tmp_path / "pool", "pool")
    assert (tmp_path / "ray" / "scaling.md").read_text() == (tmp_path / "pool" / "scaling.md").read_text()


@pytest.mark.slow
def test_mc_command_on_ray_prints_the_pools_summary(ray: Any, tmp_path: Path) -> None:
    common = [str(SCRIPT), "mc", "--runs", "40", "--b", "40", "--target", "random", "--json", "--no-progress"]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}

    def run(*extra: str) -> dict[str, Any]:
        done = subprocess.run([*common, *extra], capture_output=True, text=True, timeout=180, cwd=tmp_path, env=env)
        assert done.returncode == 0, done.stderr
        lines = done.stdout.strip().splitlines()
        assert len(lines) == 1, done.stdout
        summary: dict[str, Any] = json.loads(lines[0])
        return summary

    on_ray, pool = run("--executor", "ray"), run("--workers", "2")
    assert outcome(on_ray) == outcome(pool)
    assert on_ray["executor"] == "ray" and on_ray["ray"]["started_local_instance"] is True
    assert on_ray["startup_seconds"] > 0
