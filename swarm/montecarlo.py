"""Monte Carlo evaluation over a process pool or a Ray cluster, with common random numbers.

Run ``i`` uses seed ``base_seed + i`` whatever the policy or the parameters, so two
configurations evaluated with the same seeds see the same targets, starts and sensor noise
streams: their difference is measured on paired runs.

Two executors run the seeds (:func:`executor_session`): ``pool``, a process pool on this machine (the
default), and ``ray``, tasks of :data:`MIN_CHUNK_RUNS`-:data:`MAX_CHUNK_RUNS` runs each on a Ray cluster
(:class:`RayExecutor`; ``pip install 'swarm-search[ray]'``). Both give the same rows in run order: a run
depends on its seed alone. Ray is imported only when the ``ray`` executor is asked for.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import json
import logging
import math
import os
import sys
import threading
import time
from collections.abc import Generator, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Final, Protocol, TypeAlias, cast

import numpy as np

from swarm.arrays import FloatArray
from swarm.params import SearchParams
from swarm.policies import PolicyKwargs
from swarm.sensor import Cell
from swarm.stats import mean_ci, wilson
from swarm.world import SearchResult, World

if TYPE_CHECKING:
    import multiprocessing.context

Row: TypeAlias = dict[str, float]
"""One run's flat result record (a line of ``runs.csv``): numbers by column, counts and flags as ints."""
JSONObject: TypeAlias = dict[str, Any]
"""A JSON object (a summary, a configuration's description): values of any JSON type."""


class RunSpec(Protocol):
    """What a Monte Carlo runs: one mission per seed, described for the summary."""

    # Read-only, so that frozen dataclasses (Scenario, envs' SwarmScenario) satisfy the protocol.
    @property
    def params(self) -> SearchParams:
        """The missions' parameters (the summary records them)."""
        ...

    def run(self, seed: int) -> Row:
        """One mission with ``seed``; its flat result row."""
        ...

    def describe(self) -> JSONObject:
        """What the summary says about the configuration (policy, drones, target, ...)."""
        ...


@dataclass(frozen=True)
class Scenario:
    """What a Monte Carlo evaluates: parameters, policy, number of drones and target."""

    params: SearchParams = field(default_factory=SearchParams)
    policy: str = "intermittent"
    policy_kwargs: PolicyKwargs = field(default_factory=dict)
    n_drones: int = 1
    target: Cell | tuple[Cell, ...] | None = None
    """Fixed target cell (``params.targets`` cells with several), or ``None`` for uniformly random ones per run."""

    def run(self, seed: int) -> Row:
        """One mission with ``seed``; its flat result row."""
        world = World(
            self.params,
            seed=seed,
            n_drones=self.n_drones,
            policy=self.policy,
            policy_kwargs=self.policy_kwargs,
            target=self.target,
            record=False,
        )
        return mission_row(world.run())

    def describe(self) -> JSONObject:
        return {
            "policy": self.policy,
            "policy_kwargs": self.policy_kwargs,
            "n_drones": self.n_drones,
            "target": _listed(self.target) if self.target else "random",
        }


def mission_row(result: SearchResult) -> Row:
    """A Monte Carlo's row of one mission: :meth:`SearchResult.row <swarm.world.SearchResult.row>` and the
    ``declaring_distance`` (a.u.) of the declaration that ended it (the ``K``-th; NaN when none:
    :attr:`SearchResult.declaring_distance <swarm.world.SearchResult.declaring_distance>`)."""
    return {**result.row(), "declaring_distance": result.declaring_distance}


def _listed(cells: Cell | tuple[Cell, ...]) -> list[Any]:
    """A target cell, or several, as JSON lists."""
    return [list(cell) for cell in cells] if isinstance(cells[0], tuple) else list(cells)


def _run_chunk(args: tuple[RunSpec, list[int]]) -> list[Row]:
    scenario, seeds = args
    return [scenario.run(seed) for seed in seeds]


def _run_seeds(scenario: RunSpec, first: int, stop: int) -> list[Row]:
    """One Ray task: the rows of seeds ``first .. stop - 1`` (a module function: workers import it by name)."""
    return [scenario.run(seed) for seed in range(first, stop)]


def default_workers() -> int:
    """Worker processes by default: every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _check_counts(runs: int, workers: int | None) -> None:
    if runs < 1:
        raise ValueError(f"runs={runs!r} is out of range: runs must be >= 1")
    if workers is not None and workers < 1:
        raise ValueError(f"workers={workers!r} is out of range: workers must be >= 1")


# --- executors ------------------------------------------------------------------------------------------


EXECUTORS: Final = ("pool", "ray")
"""The executors of a Monte Carlo: a process pool on this machine, or tasks on a Ray cluster."""
RAY_NOT_INSTALLED: Final = "ray is not installed: pip install 'swarm-search[ray]'"
TASKS_PER_CPU: Final = 4
"""Ray tasks per CPU a Monte Carlo aims at: runs have heavy tails, so a CPU done early takes another task."""
MIN_CHUNK_RUNS: Final = 50
"""Fewest runs of a Ray task, unless that would leave CPUs idle. A run takes 5-25 ms (a 40 x 40 grid, the
paper's 100 x 100), and Ray's guidance is that tasks under about 10 ms do not pay for their scheduling:
50 runs make its cost (about a millisecond a task) well under 1 %."""
MAX_CHUNK_RUNS: Final = 200
"""Most runs of a Ray task: the progress bar moves, and a task lost with its node is cheap to run again."""
REACH_SECONDS: Final = 3.0
"""Time a Ray address has to accept a TCP connection (:func:`unreachable`)."""
CONNECT_SECONDS: Final = 60.0
"""Time ``ray.init`` has by default to connect to a cluster whose address accepts connections (it retries an
address that does not serve for many minutes)."""


class Executor(Protocol):
    """What runs the seeds of a Monte Carlo: :class:`PoolExecutor` or :class:`RayExecutor`."""

    @property
    def name(self) -> str:
        """``pool`` or ``ray`` (the summary's ``executor``)."""
        ...

    @property
    def startup_seconds(self) -> float:
        """Seconds it took to start (or connect to) the executor's workers before the first run."""
        ...

    def rows(self, scenario: RunSpec, runs: int, base_seed: int, workers: int | None) -> Generator[Row, None, None]:
        """The rows of seeds ``base_seed .. base_seed + runs - 1``, in seed order (closing it stops the runs)."""
        ...

    def workers(self, workers: int | None) -> int:
        """The processes (CPUs) ``workers`` (None: the default) means: the summary's ``workers``."""
        ...

    def describe(self) -> JSONObject:
        """What the summary says of the executor (nothing for the pool)."""
        ...


class ExecutorError(ValueError):
    """The Ray executor cannot be used: its address is malformed, nothing answers there, or ``ray.init``
    failed. A ValueError, like every bad argument: the commands report it as one line (status 2)."""


class PoolExecutor:
    """Runs over a :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` processes (default: every
    core), in chunks of at most 16 runs; with one worker, in this process."""

    name: Final = "pool"
    startup_seconds: Final = 0.0
    """The pool is started by :meth:`rows`: its start is inside a Monte Carlo's ``wall_seconds``."""

    def rows(self, scenario: RunSpec, runs: int, base_seed: int, workers: int | None) -> Generator[Row, None, None]:
        _check_counts(runs, workers)
        workers = self.workers(workers)
        seeds = list(range(base_seed, base_seed + runs))
        if workers == 1:
            for seed in seeds:
                yield scenario.run(seed)
            return
        # Small chunks keep the progress bar live and the two cores evenly loaded with heavy tails.
        size = max(1, min(16, runs // (8 * workers)))
        chunks = [(scenario, seeds[i : i + size]) for i in range(0, runs, size)]
        from concurrent.futures import ProcessPoolExecutor  # here: `import swarm` loads no multiprocessing

        with ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context()) as pool:
            for rows in pool.map(_run_chunk, chunks):
                yield from rows

    def workers(self, workers: int | None) -> int:
        return default_workers() if workers is None else workers

    def describe(self) -> JSONObject:
        return {}


def _pool_context() -> multiprocessing.context.BaseContext | None:
    """The pool's way of starting its workers: the platform's default (``fork`` on Linux) unless Ray has
    been imported in this process. Then a fork server: a process forked from one running Ray's threads (gRPC)
    crashes when it frees Ray's objects."""
    if sys.modules.get("ray") is not None:
        import multiprocessing

        return multiprocessing.get_context("forkserver" if os.name == "posix" else "spawn")
    return None


def ray_chunks(runs: int, cpus: int) -> list[range]:
    """Runs ``0 .. runs - 1`` cut into consecutive ranges, one per Ray task, for a cluster of ``cpus`` CPUs.

    About :data:`TASKS_PER_CPU` tasks per CPU, of at least :data:`MIN_CHUNK_RUNS` runs unless that would
    leave CPUs idle (then ``ceil(runs / cpus)``), and of at most :data:`MAX_CHUNK_RUNS`. Every range but the
    last has the same size.
    """
    if runs < 1:
        raise ValueError(f"runs={runs!r} is out of range: runs must be >= 1")
    if cpus < 1:
        raise ValueError(f"cpus={cpus!r} is out of range: cpus must be >= 1")
    size = math.ceil(runs / (TASKS_PER_CPU * cpus))
    size = max(size, min(MIN_CHUNK_RUNS, math.ceil(runs / cpus)))
    size = min(size, MAX_CHUNK_RUNS)
    return [range(first, min(first + size, runs)) for first in range(0, runs, size)]


def import_ray() -> None:
    """Import Ray: :class:`ImportError` with the line to install it when it is not installed."""
    try:
        import ray  # noqa: F401
    except ModuleNotFoundError as error:
        if error.name != "ray":
            raise
        raise ImportError(RAY_NOT_INSTALLED) from None


def parse_ray_address(text: str) -> tuple[str, int] | None:
    """The host and port of a Ray address (``HOST:PORT``, ``[IPv6]:PORT``, ``ray://HOST:PORT``); None for
    ``auto`` and ``local`` (Ray's discovery, a new local instance). ValueError saying what to give otherwise."""
    give = "give HOST:PORT (the head's GCS port, 6379 by default), ray://HOST:PORT (Ray Client), auto or local"
    if text in ("auto", "local"):
        return None
    rest = text
    scheme, sep, after = text.partition("://")
    if sep:
        if scheme != "ray":
            hint = " (http:// is the dashboard's or the jobs' address, not the cluster's)" if "http" in scheme else ""
            raise ValueError(f"{text!r}: unknown scheme {scheme}://{hint}: {give}")
        rest = after
    host, colon, port_text = rest.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not colon or not host or any(c.isspace() or c in "/[]" for c in host):
        raise ValueError(f"{text!r}: {give}")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"{text!r}: the port must be an integer in [1, 65535]: {give}") from None
    if not 1 <= port <= 65535:
        raise ValueError(f"{text!r}: the port must be an integer in [1, 65535], got {port}")
    return host, port


def unreachable(host: str, port: int, timeout: float = REACH_SECONDS) -> str | None:
    """Why nothing accepts a TCP connection at ``host:port`` within ``timeout`` seconds, or None when something
    does.

    The first check of a Ray address, in bounded time, before ``ray.init`` (which retries an address for
    minutes, logging as it goes): an unknown host, a port where nothing listens, a firewall or a host that is
    off. Whether what listens there is a Ray head is ``ray.init``'s to say, within :data:`CONNECT_SECONDS`
    (:meth:`RayExecutor.open`).
    """
    import socket

    try:
        with socket.create_connection((host, port), timeout=timeout):
            return None
    except socket.gaierror:
        return f"unknown host {host!r}"
    except ConnectionRefusedError:
        return "connection refused: no Ray head listens there"
    except TimeoutError:
        return f"no answer within {timeout:g} s"
    except OSError as error:
        return _one_line(error.strerror or error)


def _one_line(message: object) -> str:
    """``message`` as one line (newlines and runs of blanks become one space): an error of Ray's, quoted."""
    return " ".join(str(message).split())


class _NoThreadWarning(logging.Filter):
    """Drops ``ray.init``'s warning that it sets no SIGTERM handler off the main thread (:meth:`RayExecutor._init`)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "SIGTERM handler is not set" not in record.getMessage()


LOCAL_WORKER_NICENESS: Final = 0
"""The niceness of the workers of a local Ray instance a command starts (:func:`local_system_config`)."""


def local_system_config(environ: Mapping[str, str]) -> dict[str, int]:
    """The ``_system_config`` of a local Ray instance a command starts: its workers at normal priority.

    Ray starts its workers at niceness 15 (its ``worker_niceness``), so that a cluster's workers yield to the
    node's own processes. On a machine with any other load, a local Monte Carlo then waits for everything else:
    measured 8–21× slower than the process pool. A run the user started is the node's own work, so its workers run
    at :data:`LOCAL_WORKER_NICENESS`, as the pool's do. ``RAY_worker_niceness`` in ``environ`` is the user's
    choice and is left to Ray. A cluster (``ray start``) keeps its own setting.
    """
    if "RAY_worker_niceness" in environ:
        return {}
    return {"worker_niceness": LOCAL_WORKER_NICENESS}


class RayExecutor:
    """Runs on a Ray cluster: tasks of :func:`ray_chunks` runs, the scenario sent once (``ray.put``).

    ``address`` is ``ray.init``'s: ``HOST:PORT`` of a running cluster's head, ``ray://HOST:PORT`` (Ray
    Client), ``auto``, ``local`` (a new local instance), or None: Ray's own discovery (``RAY_ADDRESS``, else
    the cluster ``ray start`` started on this machine, else a new local instance). ``label`` names the
    address in errors (the commands pass ``--address``). ``connect_seconds``: how long ``ray.init`` may take
    to connect to a cluster whose address accepts TCP connections (a server there that is not a Ray head
    makes it retry for minutes): then :class:`ExecutorError`.

    Use it as a context manager (or :meth:`open` and :meth:`close`): it connects when opened and, if it
    called ``ray.init``, calls ``ray.shutdown`` when closed, which stops a local instance it started and only
    disconnects from a cluster. When Ray is already initialised in this process (a notebook, a test), it uses
    that connection and leaves it open.

    ``workers`` of :meth:`rows`: at most that many tasks at once (None: every task is submitted at once, and
    the cluster's CPUs run them).
    """

    name: Final = "ray"

    def __init__(
        self, address: str | None = None, *, label: str = "address", connect_seconds: float = CONNECT_SECONDS
    ) -> None:
        if not connect_seconds > 0:
            raise ValueError(f"connect_seconds={connect_seconds!r} is out of range: connect_seconds must be > 0")
        if address is not None:
            try:
                parse_ray_address(address)
            except ValueError as error:
                raise ExecutorError(f"{label}={address}: {error}") from None
        self.address = address
        self.label = label
        self.connect_seconds = connect_seconds
        self.startup_seconds = 0.0
        """Seconds :meth:`open` took: importing Ray if not yet imported, :meth:`check`, ``ray.init`` (about 0
        when Ray was initialised already)."""
        self.cpus = 0
        """The cluster's CPUs when it connected (at least 1)."""
        self.started_local_instance = False
        self.connected_to: str | None = None
        self._owned = False
        self._remote: Any = None
        self._last: JSONObject = {}

    # -- connection

    def check(self) -> tuple[str, str]:
        """The checks before any work, in bounded time (:data:`REACH_SECONDS` per address): the address (or
        ``RAY_ADDRESS``) is well formed and accepts a TCP connection (:func:`unreachable`); Ray is installed;
        the cluster Ray's discovery finds, if any, accepts one too. Whether a Ray head serves there is
        ``ray.init``'s to tell (:meth:`open`). :class:`ExecutorError` naming the address at fault, or
        :class:`ImportError`. Returns what ``ray.init`` is to be given (``local``: start a local instance)
        and how errors name it."""
        address, label = self.address, self.label
        env = os.environ.get("RAY_ADDRESS") or None  # Ray ignores an empty one
        if env is not None and address in (None, "auto"):
            address, label = env, "RAY_ADDRESS"
            try:
                parse_ray_address(env)
            except ValueError as error:
                raise ExecutorError(f"RAY_ADDRESS={env}: {error}") from None
        if address is not None and address not in ("auto", "local"):
            self._reach(address, f"{label}={address}")
            if address.startswith("ray://") and importlib.util.find_spec("grpc") is None:
                raise ExecutorError(f"{label}={address}: the Ray Client (ray://) needs pip install 'ray[client]'")
        import_ray()
        if address is None or address == "auto":
            found = self._discover(address, label)
            if found is None:
                return "local", f"{label}=local"
            shown = f"{label}={address}" if address else f"{label} not given"
            where = f"{shown}: Ray's discovery found {found} (the cluster `ray start` started on this machine)"
            self._reach(found, where, hint=f"; give {label}=local for a new local instance")
            return found, where
        return address, f"{label}={address}"

    @staticmethod
    def _reach(address: str, shown: str, hint: str = "") -> None:
        where = parse_ray_address(address)
        if where is not None:
            why = unreachable(*where)
            if why is not None:
                raise ExecutorError(f"{shown}: cannot reach a Ray cluster: {why}{hint}")

    @staticmethod
    def _discover(address: str | None, label: str) -> str | None:
        """The cluster Ray's discovery finds for ``address`` (None or ``auto``), or None (start one)."""
        try:
            from ray._private.services import canonicalize_bootstrap_address
        except ImportError:  # pragma: no cover - Ray moved its internals: let ray.init discover
            return address
        try:
            # typed `str`, but None is the documented "no address given" (Ray's own ray.init passes it)
            found: str | None = canonicalize_bootstrap_address(cast(str, address))
        except Exception as error:
            raise ExecutorError(f"{label}={address or 'auto'}: {_one_line(error)}") from None
        return found

    def open(self) -> RayExecutor:
        """Connect (or start a local instance) after :meth:`check`: :class:`ExecutorError` in one line, in
        bounded time, when the cluster cannot be reached; :class:`ImportError` when Ray is not installed."""
        began = time.perf_counter()
        import_ray()
        import ray

        if not ray.is_initialized():
            address, shown = self.check()
            self.started_local_instance = self._init(address, shown)
            self._owned = True
        resources = ray.cluster_resources()
        self.cpus = max(1, int(resources.get("CPU", 1)))
        self.connected_to = self._gcs_address()
        self.startup_seconds = time.perf_counter() - began
        return self

    def _init(self, address: str, shown: str) -> bool:
        """``ray.init`` for ``address`` (``shown`` in errors): whether it started a local instance."""
        import ray

        if address == "local":
            # a new local instance: Ray bounds its own start; no dashboard (it is slow to start, and optional)
            ray.init(
                address="local",
                include_dashboard=False,
                logging_level=logging.WARNING,
                _system_config=local_system_config(os.environ),
            )
            return True
        # A cluster: ray.init retries an address that accepts connections but never serves for many minutes.
        # It runs in a thread waited on for connect_seconds (ray.init sets no SIGTERM handler there: a
        # driver killed by SIGTERM is then not shut down cleanly, and the cluster drops its job).
        outcome: dict[str, BaseException] = {}

        def connect() -> None:
            try:
                ray.init(address=address, logging_level=logging.WARNING)
            except BaseException as error:  # reported by the caller's thread
                outcome["error"] = error

        logger = logging.getLogger("ray._private.worker")
        hush = _NoThreadWarning()
        logger.addFilter(hush)
        try:
            thread = threading.Thread(target=connect, name="ray.init", daemon=True)
            thread.start()
            thread.join(self.connect_seconds)
        finally:
            logger.removeFilter(hush)
        if thread.is_alive():
            raise ExecutorError(
                f"{shown}: no Ray cluster answered within {self.connect_seconds:g} s (something accepts connections "
                "there, but not as a Ray head: a head's port is 6379 by default)"
            )
        if "error" in outcome:
            error = outcome["error"]
            if isinstance(error, KeyboardInterrupt):
                raise error
            cause = _one_line(error.__cause__ or error)
            raise ExecutorError(f"{shown}: cannot connect: {type(error).__name__}: {cause}") from None
        return False

    @staticmethod
    def _gcs_address() -> str | None:
        import ray

        with contextlib.suppress(Exception):
            return str(ray.get_runtime_context().gcs_address)
        return None  # pragma: no cover - a Ray Client connection: no GCS address

    def close(self) -> None:
        """``ray.shutdown()`` if :meth:`open` called ``ray.init``: a local instance it started stops, a
        cluster it connected to stays up (this driver disconnects)."""
        if self._owned:
            import ray

            self._owned = False
            self._remote = None
            ray.shutdown()

    def __enter__(self) -> RayExecutor:
        return self.open()

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # -- runs

    def workers(self, workers: int | None) -> int:
        return self.cpus if workers is None else workers

    def describe(self) -> JSONObject:
        return {
            "address": self.connected_to,
            "started_local_instance": self.started_local_instance,
            "cluster_cpus": self.cpus,
            **self._last,
        }

    def rows(self, scenario: RunSpec, runs: int, base_seed: int, workers: int | None) -> Generator[Row, None, None]:
        _check_counts(runs, workers)
        import_ray()
        import ray

        if not ray.is_initialized():
            raise RuntimeError("RayExecutor.rows: open the executor first (with RayExecutor(...) as executor)")
        chunks = ray_chunks(runs, self.workers(workers))
        self._last = {"chunk_runs": len(chunks[0]), "tasks": len(chunks)}
        if self._remote is None:
            self._remote = ray.remote(num_cpus=1)(_run_seeds)
        spec = ray.put(scenario)  # once: every task gets a reference to the same object
        limit = len(chunks) if workers is None else workers
        pending: dict[ray.ObjectRef[list[Row]], int] = {}
        done: dict[int, list[Row]] = {}
        submitted = delivered = 0
        try:
            while delivered < len(chunks):
                while submitted < len(chunks) and len(pending) < limit:
                    chunk = chunks[submitted]
                    ref = self._remote.remote(spec, base_seed + chunk.start, base_seed + chunk.stop)
                    pending[ref] = submitted
                    submitted += 1
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    index = pending.pop(ref)
                    try:
                        done[index] = ray.get(ref)
                    except ray.exceptions.RayTaskError as error:
                        # the run's own exception, as the pool raises it (Ray's wraps the remote traceback)
                        if isinstance(error.cause, Exception):
                            raise error.cause from error
                        raise
                while delivered in done:  # in run order, whatever the order the tasks end in
                    yield from done.pop(delivered)
                    delivered += 1
        finally:
            for ref in pending:  # interrupted, or a task failed: the others stop
                with contextlib.suppress(Exception):
                    ray.cancel(ref)


def check_executor(executor: str, address: str | None = None) -> None:
    """ValueError unless ``executor`` is one of :data:`EXECUTORS` and ``address`` is only given to ``ray``."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor={executor!r} is unknown: executor must be one of {', '.join(EXECUTORS)}")
    if address is not None and executor != "ray":
        raise ValueError(f"address={address!r}: an address is for executor='ray' (the pool runs on this machine)")


@contextlib.contextmanager
def executor_session(
    executor: str | Executor = "pool", address: str | None = None, *, label: str = "address"
) -> Iterator[Executor]:
    """An open executor: ``executor`` itself when it is one (left open), else a new :class:`PoolExecutor` or
    :class:`RayExecutor` (``address``, ``label``: see there) closed on exit. Open one session for many Monte
    Carlos (a study), so that Ray starts or connects once."""
    if not isinstance(executor, str):
        if address is not None:
            raise ValueError("address: give it to the executor, which is already open")
        yield executor
        return
    check_executor(executor, address)
    if executor == "pool":
        yield PoolExecutor()
        return
    with RayExecutor(address, label=label) as session:
        yield session


def iterate_runs(
    scenario: RunSpec,
    runs: int,
    base_seed: int = 0,
    workers: int | None = None,
    *,
    executor: str | Executor = "pool",
    address: str | None = None,
) -> Iterator[Row]:
    """Result rows of runs ``base_seed .. base_seed + runs - 1``, in seed order (see :func:`executor_session`
    for ``executor`` and ``address``)."""
    _check_counts(runs, workers)
    with executor_session(executor, address) as session:
        yield from session.rows(scenario, runs, base_seed, workers)


@dataclass(frozen=True)
class MonteCarloResult:
    """Rows of all runs and their summary."""

    scenario: RunSpec
    rows: list[Row]
    wall_seconds: float
    """From the first run submitted to the last row: the pool's start is inside it, Ray's start or connection
    is not (:attr:`startup_seconds`)."""
    workers: int
    base_seed: int
    executor: str = "pool"
    startup_seconds: float = 0.0
    """Seconds the Ray session of these runs took to start or connect (importing Ray if it was not yet, the
    check of the address, ``ray.init``), once per session, before the first task: outside
    :attr:`wall_seconds` and ``runs_per_second`` (0 for the pool, whose start is inside :attr:`wall_seconds`)."""
    execution: JSONObject = field(default_factory=dict)
    """What the executor says of itself (Ray: the cluster's address and CPUs, the runs per task)."""

    def times(self, declared_only: bool = True) -> FloatArray:
        """Search times (of the runs that declared, by default)."""
        return np.array([r["search_time"] for r in self.rows if r["declared"] or not declared_only], dtype=np.float64)

    def summary(self) -> JSONObject:
        """Statistics with uncertainty: mean ± 95 % CI, median, p90, Wilson intervals."""
        n = len(self.rows)
        declared = sum(int(r["declared"]) for r in self.rows)
        correct = sum(int(r["correct"]) for r in self.rows)
        within = sum(int(r["within_one"]) for r in self.rows)
        times = self.times()
        ci = mean_ci(times)
        return {
            "runs": n,
            **self.scenario.describe(),
            "base_seed": self.base_seed,
            "declared_rate": declared / n,
            "declared_ci95": list(wilson(declared, n)),
            "correct_rate": correct / n,
            "correct_ci95": list(wilson(correct, n)),
            "within_one_rate": within / n,
            "within_one_ci95": list(wilson(within, n)),
            "mean_search_time": ci.mean,
            "mean_search_time_ci95": [ci.low, ci.high],
            "median_search_time": float(np.median(times)) if times.size else math.nan,
            "p90_search_time": float(np.percentile(times, 90)) if times.size else math.nan,
            "failures": {"timeout": n - declared, "wrong_cell": declared - correct},
            "mean_scans": float(np.mean([r["scans"] for r in self.rows])),
            "mean_flights": float(np.mean([r["flights"] for r in self.rows])),
            "mean_surface_moves": float(np.mean([r["surface_moves"] for r in self.rows])),
            **self._targets_summary(),
            **self.declaring_summary(),
            "wall_seconds": self.wall_seconds,
            "workers": self.workers,
            "runs_per_second": n / self.wall_seconds if self.wall_seconds > 0 else math.inf,
            "executor": self.executor,
            **({"startup_seconds": self.startup_seconds, "ray": self.execution} if self.executor == "ray" else {}),
            "params": self.scenario.params.to_dict(),
        }

    def declaring_distances(self) -> FloatArray:
        """The ``declaring_distance`` of each run that declared, in run order (rows without one, or NaN, left
        out: a spec whose rows do not carry it, a judge not told where the drone was)."""
        values = [r.get("declaring_distance", math.nan) for r in self.rows if r["declared"]]
        distances = np.array(values, dtype=np.float64)
        return distances[~np.isnan(distances)]

    def declaring_summary(self) -> JSONObject:
        """Where the drones declared from: the median declaring distance (a.u.) over the runs that declared,
        and the share of them declared from beyond the sensing disc (``> params.sensing_radius``, ``3a`` by
        default) with its Wilson 95 % interval and its count (NaN when no run declared)."""
        distances = self.declaring_distances()
        radius = self.scenario.params.sensing_radius
        beyond = int(np.count_nonzero(distances > radius))
        return {
            "declaring_distance_median": float(np.median(distances)) if distances.size else math.nan,
            "declaring_distance_beyond_3a": beyond / distances.size if distances.size else math.nan,
            "declaring_distance_beyond_3a_ci95": list(wilson(beyond, distances.size)),
            "declaring_distance_beyond_3a_count": beyond,
            "declaring_distance_runs": int(distances.size),
            "declaring_distance_radius": radius,
        }

    def _targets_summary(self) -> JSONObject:
        """With several targets: the time to the ``k``-th target found (over the runs that found ``k``, with
        the rate of those runs), targets found and false declarations per run. Nothing with one target (its
        summary is the paper's)."""
        if not self.rows or "targets" not in self.rows[0]:
            return {}
        n = len(self.rows)
        k_targets = int(self.rows[0]["targets"])
        per_target = []
        for k in range(1, k_targets + 1):
            times = np.array([r[f"time_to_{k}"] for r in self.rows if r["found"] >= k], dtype=np.float64)
            ci = mean_ci(times)
            per_target.append(
                {
                    "k": k,
                    "found_rate": times.size / n,
                    "found_ci95": list(wilson(times.size, n)),
                    "mean_time": ci.mean,
                    "mean_time_ci95": [ci.low, ci.high],
                    "median_time": float(np.median(times)) if times.size else math.nan,
                }
            )
        found = mean_ci(np.array([r["found"] for r in self.rows], dtype=np.float64))
        false = mean_ci(np.array([r["false_declarations"] for r in self.rows], dtype=np.float64))
        return {
            "targets": k_targets,
            "time_to_kth_target": per_target,
            "mean_found": found.mean,
            "mean_found_ci95": [found.low, found.high],
            "false_declarations": int(sum(r["false_declarations"] for r in self.rows)),
            "false_declarations_per_run": false.mean,
            "false_declarations_per_run_ci95": [false.low, false.high],
        }

    def write(self, out: str | Path) -> Path:
        """Write ``runs.csv`` (one row per run) and ``summary.json`` into ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        with (out / "runs.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(self.rows[0]))
            writer.writeheader()
            writer.writerows(self.rows)
        (out / "summary.json").write_text(json.dumps(self.summary(), indent=2) + "\n")
        return out


def monte_carlo(
    scenario: RunSpec,
    runs: int,
    base_seed: int = 0,
    workers: int | None = None,
    progress: bool | str = False,
    *,
    executor: str | Executor = "pool",
    address: str | None = None,
) -> MonteCarloResult:
    """Run ``runs`` missions of ``scenario`` (seeds ``base_seed + i``) over ``workers`` processes.

    ``progress`` shows a tqdm bar (a string is used as its label). ``executor``: ``pool`` (a process pool
    here), ``ray`` (a Ray cluster at ``address``: see :class:`RayExecutor`), or a session of
    :func:`executor_session` to share between Monte Carlos. The rows are the same, in run order, whatever
    the executor; ``wall_seconds`` and ``runs_per_second`` leave out Ray's start (``startup_seconds``).
    """
    _check_counts(runs, workers)
    with executor_session(executor, address) as session:
        startup = session.startup_seconds
        start = time.perf_counter()
        # closed before the session is: an interrupted Ray Monte Carlo cancels its tasks while connected
        with contextlib.closing(session.rows(scenario, runs, base_seed, workers)) as generated:
            rows: Iterable[Row] = generated
            if progress:
                from tqdm import tqdm

                label = progress if isinstance(progress, str) else str(scenario.describe().get("policy", "runs"))
                rows = tqdm(rows, total=runs, desc=label, unit="run", leave=False, dynamic_ncols=True)
            collected = list(rows)
        wall = time.perf_counter() - start
        used = session.workers(workers)
        described = session.describe()
    return MonteCarloResult(scenario, collected, wall, used, base_seed, session.name, startup, described)
