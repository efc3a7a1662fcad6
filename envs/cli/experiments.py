"""Swarm experiments on the environment's missions: Monte Carlo of N drones, the scaling study, and the weak-scaling
study (a sea of ``cells_per_drone`` cells a drone, with the core-seconds and the peak memory of each mission).

Four ways of flying N drones with the paper's strategy:

| mode            | links                                   | intents |
|-----------------|-----------------------------------------|---------|
| `independent`   | none: each drone searches alone; the mission ends at the first declaration | no |
| `fusion`        | every drone hears every other, no loss  | no      |
| `fusion+intent` | the same                                | yes     |
| `limited`       | `R_comm = 25`, 20 % of messages lost    | no      |

A link preset of :data:`comms.wire.bus.LINKS` (``acoustic``, ``lora``, ``wifi``, ``ideal``) gives the
links of the modes that have them a rate, frames, a duty cycle and a propagation delay (their radius
and loss stay); ``independent`` has no links, so a preset changes nothing there.

Run ``i`` of every configuration uses seed ``base + i``: the same targets and starts, and each
drone the same sensor and policy streams, whatever the mode (common random numbers).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict

import numpy as np

from comms.wire.bus import LINKS, CommModel, with_link
from envs.byzantine import NO_LIARS, Byzantine
from envs.team import Team
from swarm.arrays import FloatArray
from swarm.cli.options import param_flags
from swarm.montecarlo import (
    Executor,
    JSONObject,
    MonteCarloResult,
    Row,
    executor_session,
    mission_row,
    monte_carlo,
)
from swarm.params import SearchParams
from swarm.policies import PolicyKwargs, team_policy_kwargs
from swarm.sensor import Cell
from swarm.stats import mean_ci, paired_ratio_ci

if TYPE_CHECKING:
    from multiprocessing.connection import Connection

MODES: dict[str, tuple[CommModel | None, bool]] = {
    "independent": (None, False),
    "fusion": (CommModel(), False),
    "fusion+intent": (CommModel(), True),
    "limited": (CommModel(radius=25.0, loss=0.2), False),
    "hybrid": (CommModel(), False),
    "portfolio": (CommModel(), False),
}
"""Mode name: (comm model, intents). ``hybrid`` and ``portfolio`` share every scan as ``fusion`` does, but some
drones navigate on their own scans alone (:func:`navigators`)."""


SCALING_MODES: tuple[str, ...] = ("independent", "fusion", "fusion+intent", "limited")
"""The modes a scaling study runs unless told (those of its published tables)."""


def navigators(mode: str, n_drones: int) -> tuple[int, ...]:
    """The drones of a ``mode`` team that decide on their own scans' map (and declare on the fused one): all of a
    ``hybrid`` team, the second half of a ``portfolio`` (``n // 2`` of ``n``), none otherwise."""
    if mode == "hybrid":
        return tuple(range(n_drones))
    if mode == "portfolio":
        return tuple(range(n_drones - n_drones // 2, n_drones))
    return ()


SIMULATION_KEY = b"swarm-search simulation"
"""The key of simulated missions: their messages are tagged as a keyed mission of processes tags them, so
that links with a rate carry their real size (the tag changes nothing else)."""


@dataclass(frozen=True)
class SwarmScenario:
    """``n_drones`` drones under ``mode`` running ``policy``: the missions of
    :class:`~envs.threat_search.ThreatSearchEnv`, flown by :class:`envs.team.Team`."""

    params: SearchParams = field(default_factory=SearchParams)
    n_drones: int = 1
    mode: str = "fusion"
    policy: str = "intermittent"
    policy_kwargs: PolicyKwargs = field(default_factory=dict)
    target: Cell | None = None
    comm: CommModel | None = None
    """Overrides the mode's comm model (e.g. another radius or loss), link preset included."""
    link: str | None = None
    """A link preset of :data:`comms.wire.bus.LINKS` for the mode's comm model (None: the mode's own);
    ignored by modes without links and when ``comm`` is given (``comm`` is then the whole model)."""
    byzantine: Byzantine = NO_LIARS
    """Liars beside the ``n_drones`` honest drones (:mod:`envs.byzantine`; none by default)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode={self.mode!r} is unknown: mode must be one of {', '.join(MODES)}")
        if self.byzantine.count and MODES[self.mode][0] is None:
            raise ValueError(f"byzantine drones lie over links: mode {self.mode!r} has none")
        if self.link is not None and self.link not in LINKS:
            raise ValueError(f"link={self.link!r} is unknown: link must be one of {', '.join(LINKS)}")

    def kwargs(self) -> PolicyKwargs:
        """The policy's keyword arguments: :func:`swarm.policies.team_policy_kwargs` by default."""
        return {**team_policy_kwargs(self.params, self.policy), **self.policy_kwargs}

    def links(self) -> tuple[CommModel | None, bool]:
        comm, intents = MODES[self.mode]
        if self.comm is not None and comm is not None:
            comm = self.comm
        elif self.link is not None and comm is not None:
            comm = with_link(comm, self.link)
        return comm, intents

    def run(self, seed: int) -> Row:
        """Mission ``seed`` by :class:`envs.team.Team` (the environment's missions, without its observations):
        its row, with the team's message counters when it has links."""
        comm, intents = self.links()
        team = Team(
            self.params,
            seed,
            n_drones=self.n_drones,
            comm=comm,
            intents=intents and self.n_drones > 1,
            target=self.target,
            policy=self.policy,
            policy_kwargs=self.kwargs(),
            key=SIMULATION_KEY,
            navigators=navigators(self.mode, self.n_drones),
            byzantine=self.byzantine,
        )
        return {**mission_row(team.run()), **team.counters()}

    def describe(self) -> JSONObject:
        comm, intents = self.links()
        return {
            "mode": self.mode,
            "policy": self.policy,
            "policy_kwargs": self.kwargs(),
            "n_drones": self.n_drones,
            "target": list(self.target) if self.target else "random",
            "comm": None if comm is None else comm.__dict__,
            "link": self.link,
            "intents": intents,
            "navigators": list(navigators(self.mode, self.n_drones)),
            "byzantine": self.byzantine.count,
            "byzantine_strategy": self.byzantine.strategy if self.byzantine.count else None,
        }


class _ScalingPoint(TypedDict):
    mode: str
    link: str | None
    n_drones: int
    runs: int
    mean_search_time: float
    mean_search_time_ci95: list[float]
    median_search_time: float
    declared_rate: float
    declared_ci95: list[float]
    correct_rate: float
    correct_ci95: list[float]
    declaring_distance_median: float
    declaring_distance_beyond_3a: float
    declaring_distance_beyond_3a_ci95: list[float]
    declaring_distance_beyond_3a_count: int
    declaring_distance_runs: int
    runs_per_second: float


DECLARING_KEYS = (
    "declaring_distance_median",
    "declaring_distance_beyond_3a",
    "declaring_distance_beyond_3a_ci95",
    "declaring_distance_beyond_3a_count",
    "declaring_distance_runs",
)
"""The keys of a Monte Carlo summary on the declaring distance that the studies' rows carry
(:meth:`MonteCarloResult.declaring_summary <swarm.montecarlo.MonteCarloResult.declaring_summary>`)."""


class ScalingRow(_ScalingPoint, total=False):
    """One point of the scaling study (a row of ``scaling.json``): a mode at ``n_drones`` drones.

    ``speedup`` is ``T(1)/T(N)`` within the mode (None without a one-drone point); the modes other
    than ``independent`` also have ``over_independent``, ``T_independent(N)/T(N)`` on paired runs, with
    its 95 % interval.
    """

    speedup: float | None
    over_independent: float
    over_independent_ci95: list[float]


def scaling(
    out: str | Path,
    runs: int = 300,
    drones: tuple[int, ...] = (1, 2, 4, 8),
    modes: tuple[str, ...] = SCALING_MODES,
    params: SearchParams | None = None,
    target: Cell | None = None,
    base_seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
    link: str | None = None,
    *,
    policy_kwargs: PolicyKwargs | None = None,
    executor: str | Executor = "pool",
    address: str | None = None,
) -> list[ScalingRow]:
    """Mean search time and the declared and correct rates versus N for each mode; writes scaling.json, .md and
    .png in ``out``.

    ``link``: a preset of :data:`comms.wire.bus.LINKS` for the modes with links (None: their own), recorded
    in every row and in the table's caption. ``policy_kwargs`` go to the team's policy on top of
    :func:`~swarm.policies.team_policy_kwargs`, in every mode. ``executor`` and ``address``: see
    :func:`swarm.montecarlo.monte_carlo`; Ray is started or connected to once for every point.
    """
    if link is not None and link not in LINKS:
        raise ValueError(f"link={link!r} is unknown: link must be one of {', '.join(LINKS)}")
    with executor_session(executor, address) as session:
        return _scaling(
            out, runs, drones, modes, params, target, base_seed, workers, progress, link, policy_kwargs or {}, session
        )


def _scaling(
    out: str | Path,
    runs: int,
    drones: tuple[int, ...],
    modes: tuple[str, ...],
    params: SearchParams | None,
    target: Cell | None,
    base_seed: int,
    workers: int | None,
    progress: bool,
    link: str | None,
    policy_kwargs: PolicyKwargs,
    executor: Executor,
) -> list[ScalingRow]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = params or SearchParams()
    one: MonteCarloResult | None = None
    rows: list[ScalingRow] = []
    times: dict[tuple[str, int], FloatArray] = {}
    for mode in modes:
        for n in drones:
            if n == 1 and one is not None:
                result = one  # one drone has nobody to talk to: every mode is the same mission
            else:
                scenario = SwarmScenario(
                    params=params, n_drones=n, mode=mode, target=target, link=link, policy_kwargs=policy_kwargs
                )
                label = f"{mode} N={n}" if progress else False
                result = monte_carlo(scenario, runs, base_seed, workers, label, executor=executor)
                if n == 1:
                    one = result
            summary = result.summary()
            # every run, in seed order: run i of every mode has the same target and starts
            times[mode, n] = result.times(declared_only=False)
            rows.append(
                {
                    "mode": mode,
                    "link": link,
                    "n_drones": n,
                    "runs": summary["runs"],
                    "mean_search_time": summary["mean_search_time"],
                    "mean_search_time_ci95": summary["mean_search_time_ci95"],
                    "median_search_time": summary["median_search_time"],
                    "declared_rate": summary["declared_rate"],
                    "declared_ci95": summary["declared_ci95"],
                    "correct_rate": summary["correct_rate"],
                    "correct_ci95": summary["correct_ci95"],
                    "declaring_distance_median": summary["declaring_distance_median"],
                    "declaring_distance_beyond_3a": summary["declaring_distance_beyond_3a"],
                    "declaring_distance_beyond_3a_ci95": summary["declaring_distance_beyond_3a_ci95"],
                    "declaring_distance_beyond_3a_count": summary["declaring_distance_beyond_3a_count"],
                    "declaring_distance_runs": summary["declaring_distance_runs"],
                    "runs_per_second": summary["runs_per_second"],
                }
            )
    for row in rows:
        base = next((r for r in rows if r["mode"] == row["mode"] and r["n_drones"] == 1), None)
        row["speedup"] = base["mean_search_time"] / row["mean_search_time"] if base else None
        alone = times.get(("independent", row["n_drones"]))
        if row["mode"] != "independent" and alone is not None:
            ratio, low, high = paired_ratio_ci(alone, times[row["mode"], row["n_drones"]])
            row["over_independent"] = ratio
            row["over_independent_ci95"] = [low, high]
    (out / "scaling.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "scaling.md").write_text(_table(rows, params, target, base_seed, link, policy_kwargs))
    _plot(rows, out / "scaling.png")
    return rows


def _table(
    rows: list[ScalingRow],
    params: SearchParams,
    target: Cell | None,
    base_seed: int,
    link: str | None = None,
    policy_kwargs: PolicyKwargs | None = None,
) -> str:
    links = "the modes' own links" if link is None else f"link preset {link}"
    # what makes the table something other than the paper's model under the team's policy, as options to rerun it
    flags = " ".join(param_flags(params))
    arguments = " ".join(f"--policy-arg {key}={value}" for key, value in (policy_kwargs or {}).items())
    changed = " ".join(part for part in (flags, arguments) if part)
    lines = [
        f"Scaling at a = {params.a:g}, b = {params.b}, target {target or 'random'}, base seed {base_seed}, "
        f"{links}{f', with `{changed}`' if changed else ''}; "
        "T(1)/T(N) beside the ideal N and the √N reference for independent searchers; "
        "T_independent(N)/T(N), the mean search time of independent drones over this mode's at the same N, "
        "with its paired-bootstrap 95% interval (run i of every mode has the same seed). "
        f"{declaring_caption(params)}",
        "",
        "| mode | N | mean search time [95% CI] | median | declared % [Wilson 95%] | correct % "
        f"| T(1)/T(N) | N | √N | T_indep(N)/T(N) [95% CI] | {declaring_header(params)} | runs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = r["mean_search_time_ci95"]
        sl, sh = r["declared_ci95"]
        speedup = "–" if r["speedup"] is None else f"{r['speedup']:.2f}"
        versus = "–"
        if "over_independent" in r:
            vl, vh = r["over_independent_ci95"]
            versus = f"{r['over_independent']:.2f} [{vl:.2f}, {vh:.2f}]"
        lines.append(
            f"| {r['mode']} | {r['n_drones']} | {r['mean_search_time']:.1f} [{lo:.1f}, {hi:.1f}] | "
            f"{r['median_search_time']:.1f} | {100 * r['declared_rate']:.1f} [{100 * sl:.1f}, {100 * sh:.1f}] | "
            f"{100 * r['correct_rate']:.1f} | {speedup} | {r['n_drones']} | {math.sqrt(r['n_drones']):.2f} | "
            f"{versus} | {declaring_cell(r)} | {r['runs']} |"
        )
    return "\n".join(lines) + "\n"


def declaring_caption(params: SearchParams) -> str:
    """What a table's column of :func:`declaring_cell` means (the sensing disc's radius as ``3a = 9``)."""
    return (
        "Declared from: the median distance (a.u.) from the declaring drone to its target at the declaration that "
        "ended the mission (the K-th of K targets), over the runs that declared, and the share of those runs "
        "declared from beyond the sensing disc "
        f"({params.sensing_radius_factor:g}a = {params.sensing_radius:g}), with its Wilson 95% interval."
    )


def declaring_header(params: SearchParams) -> str:
    """The header of a table's column of :func:`declaring_cell`."""
    return f"declared from: median a.u., % beyond {params.sensing_radius_factor:g}a [Wilson 95%]"


def declaring_cell(row: ScalingRow | JSONObject) -> str:
    """A table's cell of a row's declaring distance: ``9.9, 60.0 [54.4, 65.4]`` (``–`` when no run declared)."""
    if not row["declaring_distance_runs"]:
        return "–"
    share = 100 * row["declaring_distance_beyond_3a"]
    interval = _interval(row["declaring_distance_beyond_3a_ci95"], 1, 100)
    return f"{row['declaring_distance_median']:.1f}, {share:.1f} {interval}"


def _plot(rows: list[ScalingRow], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax_t, ax_s = fig.subplots(1, 2)
    modes = list(dict.fromkeys(r["mode"] for r in rows))
    for mode in modes:
        mine = [r for r in rows if r["mode"] == mode]
        n = np.array([r["n_drones"] for r in mine])
        t = np.array([r["mean_search_time"] for r in mine])
        ci = np.array([r["mean_search_time_ci95"] for r in mine])
        ax_t.errorbar(n, t, yerr=[t - ci[:, 0], ci[:, 1] - t], marker="o", capsize=3, label=mode)
        ax_s.plot(n, [math.nan if r["speedup"] is None else r["speedup"] for r in mine], marker="o", label=mode)
    n_all = np.array(sorted({r["n_drones"] for r in rows}))
    ax_s.plot(n_all, n_all, "k--", lw=1, label="ideal N")
    ax_s.plot(n_all, np.sqrt(n_all), "k:", lw=1, label="√N")
    for ax in (ax_t, ax_s):
        ax.set_xscale("log", base=2)
        ax.set_xticks(n_all, [str(v) for v in n_all])
        ax.set_xlabel("drones N")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax_t.set_ylabel("mean search time (a.u., 95% CI)")
    ax_s.set_ylabel("T(1) / T(N)")
    fig.savefig(path, dpi=110)


# --- weak scaling --------------------------------------------------------------------------------------

WEAK_DRONES: tuple[int, ...] = (1, 4, 16, 64, 256)
"""The teams of the weak-scaling study."""
WEAK_RUNS: tuple[int, ...] = (200, 100, 20, 4, 2)
"""Runs per team of the weak-scaling study by default (one per :data:`WEAK_DRONES`): fewer for the large teams,
whose missions take longest (see the README for their times)."""
CELLS_PER_DRONE = 10_000
"""Cells of the sea per drone in the weak-scaling study: the paper's 100 x 100 for each."""
MEASURES: JSONObject = {
    "core_seconds": "CPU time (user + system) of the process that flew the mission, time.process_time()",
    "peak_rss": "peak resident set of the process that flew the mission, resource.getrusage(RUSAGE_SELF)"
    ".ru_maxrss: each mission in a process of its own, forked from the Monte Carlo's worker, so that its peak is "
    "its own; the interpreter and the modules at the fork (start_rss) included, as /usr/bin/time -v counts them",
    "bytes_per_cell_per_drone": "(peak_rss - start_rss) / (N b^2), the largest over the runs",
}
"""How the weak-scaling study measures a mission's cost (recorded in ``weak_scaling.json``)."""


def weak_runs(n_drones: int) -> int:
    """The weak-scaling study's runs for a team of ``n_drones`` by default: :data:`WEAK_RUNS`' count for the
    largest team of :data:`WEAK_DRONES` not above it."""
    return next(runs for n, runs in zip(WEAK_DRONES[::-1], WEAK_RUNS[::-1], strict=True) if n <= n_drones)


def weak_b(n_drones: int, cells_per_drone: int = CELLS_PER_DRONE) -> int:
    """The side of a sea of ``cells_per_drone`` cells a drone for ``n_drones`` drones: ``round(√(N·cells))``
    (``100·√N`` at the paper's 10 000)."""
    return max(1, round(math.sqrt(n_drones * cells_per_drone)))


@dataclass(frozen=True)
class Measured:
    """The missions of ``scenario``, each flown in a process of its own (forked), its row with what it cost:
    ``core_seconds``, ``wall_seconds``, ``peak_rss`` and ``start_rss`` (bytes; see :data:`MEASURES`)."""

    scenario: SwarmScenario

    @property
    def params(self) -> SearchParams:
        return self.scenario.params

    def describe(self) -> JSONObject:
        return self.scenario.describe()

    def run(self, seed: int) -> Row:
        import multiprocessing

        # a fork of a process running Ray's threads crashes (as swarm.montecarlo's pool knows): spawn there
        forks = "fork" in multiprocessing.get_all_start_methods() and "ray" not in sys.modules
        context = multiprocessing.get_context("fork") if forks else multiprocessing.get_context("spawn")
        receiver, sender = context.Pipe(duplex=False)
        process = context.Process(target=_measured_mission, args=(self.scenario, seed, sender), daemon=True)
        process.start()
        sender.close()
        try:
            outcome: Row | BaseException = receiver.recv()
        except EOFError:
            process.join()
            outcome = RuntimeError(f"the process of mission {seed} died (exit code {process.exitcode})")
        finally:
            receiver.close()
            process.join()
        if isinstance(outcome, BaseException):
            raise outcome
        return outcome


def _measured_mission(scenario: SwarmScenario, seed: int, sender: Connection) -> None:
    """Fly mission ``seed`` of ``scenario`` in this (new) process and send its row, or its error, by ``sender``."""
    import resource  # POSIX only: here, not at the module's import

    unit = 1 if sys.platform == "darwin" else 1024  # ru_maxrss is in bytes on macOS, KiB on Linux
    start_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * unit
    cpu, wall = time.process_time(), time.perf_counter()
    try:
        row = scenario.run(seed)
        row["core_seconds"] = time.process_time() - cpu
        row["wall_seconds"] = time.perf_counter() - wall
        row["peak_rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * unit
        row["start_rss"] = start_rss
        sender.send(row)
    except BaseException as error:  # the parent raises it
        sender.send(error)


def weak_scaling(
    out: str | Path,
    runs: int | Sequence[int] = WEAK_RUNS,
    drones: Sequence[int] = WEAK_DRONES,
    modes: Sequence[str] = ("fusion",),
    cells_per_drone: int = CELLS_PER_DRONE,
    params: SearchParams | None = None,
    target: Cell | None = None,
    base_seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
    link: str | None = None,
    *,
    policy_kwargs: PolicyKwargs | None = None,
    executor: str | Executor = "pool",
    address: str | None = None,
) -> list[JSONObject]:
    """Weak scaling: ``N`` drones on a sea of ``cells_per_drone`` cells a drone (``b = round(√(N·cells))``, the
    other parameters ``params``'), for each mode; writes weak_scaling.json/.md/.png in ``out``.

    ``runs``: one count for every ``N``, or one per ``N``. Each row has the mean search time (declared runs)
    with its 95 % interval and ``T(N)/T(1)`` within the mode (1 under ideal coordination: each drone's share of
    the sea is the same) with its bootstrap interval, the declared and correct rates with Wilson intervals, and per
    mission the core-seconds and the peak resident memory of the process that flew it (:class:`Measured`,
    :data:`MEASURES`). ``executor`` and ``address``: see :func:`swarm.montecarlo.monte_carlo`.
    """
    counts = [runs] * len(drones) if isinstance(runs, int) else list(runs)
    if len(counts) != len(drones):
        raise ValueError(f"runs={runs!r}: give one count, or one per team ({len(drones)})")
    if link is not None and link not in LINKS:
        raise ValueError(f"link={link!r} is unknown: link must be one of {', '.join(LINKS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = params or SearchParams()
    rows: list[JSONObject] = []
    times: dict[tuple[str, int], FloatArray] = {}
    with executor_session(executor, address) as session:
        for mode in modes:
            for n, count in zip(drones, counts, strict=True):
                b = weak_b(n, cells_per_drone)
                scenario = SwarmScenario(
                    params=params.with_(b=b),
                    n_drones=n,
                    mode=mode,
                    target=target,
                    link=link,
                    policy_kwargs=policy_kwargs or {},
                )
                label = f"{mode} N={n} b={b}" if progress else False
                result = monte_carlo(Measured(scenario), count, base_seed, workers, label, executor=session)
                rows.append(_weak_row(mode, link, n, b, result))
                times[mode, n] = result.times()
    _relative_times(rows, times)
    summary = {
        "rows": rows,
        "cells_per_drone": cells_per_drone,
        "base_seed": base_seed,
        "target": list(target) if target else "random",
        "link": link,
        "policy_kwargs": policy_kwargs or {},
        "measures": MEASURES,
        "params": params.to_dict(),
    }
    (out / "weak_scaling.json").write_text(json.dumps(summary, indent=2) + "\n")
    table = _weak_table(rows, params, cells_per_drone, target, base_seed, link, policy_kwargs)
    (out / "weak_scaling.md").write_text(table)
    _plot_weak(rows, out / "weak_scaling.png", cells_per_drone)
    return rows


def _weak_row(mode: str, link: str | None, n: int, b: int, result: MonteCarloResult) -> JSONObject:
    """One point of the weak-scaling study: the Monte Carlo's outcome and what its missions cost."""
    s = result.summary()
    cpu = mean_ci([r["core_seconds"] for r in result.rows])
    wall = mean_ci([r["wall_seconds"] for r in result.rows])
    peak = max(result.rows, key=lambda r: r["peak_rss"])
    return {
        "mode": mode,
        "link": link,
        "n_drones": n,
        "b": b,
        "cells": b * b,
        "cells_per_drone": b * b / n,
        "runs": s["runs"],
        "mean_search_time": s["mean_search_time"],
        "mean_search_time_ci95": s["mean_search_time_ci95"],
        "median_search_time": s["median_search_time"],
        "declared_rate": s["declared_rate"],
        "declared_ci95": s["declared_ci95"],
        "correct_rate": s["correct_rate"],
        "correct_ci95": s["correct_ci95"],
        **{key: s[key] for key in DECLARING_KEYS},
        "core_seconds": cpu.mean,
        "core_seconds_ci95": [cpu.low, cpu.high],
        "wall_seconds_per_mission": wall.mean,
        "peak_rss": peak["peak_rss"],
        "mean_peak_rss": float(np.mean([r["peak_rss"] for r in result.rows])),
        "start_rss": peak["start_rss"],
        "bytes_per_cell_per_drone": max((r["peak_rss"] - r["start_rss"]) / (n * b * b) for r in result.rows),
        "wall_seconds": result.wall_seconds,
        "workers": result.workers,
    }


def _relative_times(rows: list[JSONObject], times: dict[tuple[str, int], FloatArray]) -> None:
    """``over_one``: ``T(N)/T(1)`` within each mode (declared runs), with its 95 % bootstrap interval
    (``times``: the declared runs' times by mode and N; the teams' runs are not paired, their seas differ);
    None without a one-drone point or without declared runs."""
    for row in rows:
        mine, one = times[row["mode"], row["n_drones"]], times.get((row["mode"], 1))
        row["over_one"], row["over_one_ci95"] = None, None
        if one is not None and mine.size and one.size:
            ratio, low, high = _ratio_ci(mine, one)
            row["over_one"], row["over_one_ci95"] = ratio, [low, high]


def _ratio_ci(
    numerator: FloatArray, denominator: FloatArray, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float, float]:
    """``mean(numerator) / mean(denominator)`` with its 95 % percentile-bootstrap interval, the two samples
    resampled independently (seeded: the same inputs give the same interval; NaN bounds under two runs each)."""
    ratio = float(numerator.mean() / denominator.mean())
    if numerator.size < 2 or denominator.size < 2:
        return ratio, math.nan, math.nan
    rng = np.random.default_rng(seed)
    top = numerator[rng.integers(numerator.size, size=(resamples, numerator.size))].mean(axis=1)
    bottom = denominator[rng.integers(denominator.size, size=(resamples, denominator.size))].mean(axis=1)
    low, high = np.quantile(top / bottom, [0.025, 0.975])
    return ratio, float(low), float(high)


def _weak_table(
    rows: list[JSONObject],
    params: SearchParams,
    cells_per_drone: int,
    target: Cell | None,
    base_seed: int,
    link: str | None = None,
    policy_kwargs: PolicyKwargs | None = None,
) -> str:
    links = "the modes' own links" if link is None else f"link preset {link}"
    flags = " ".join(param_flags(params.with_(b=SearchParams().b)))
    arguments = " ".join(f"--policy-arg {key}={value}" for key, value in (policy_kwargs or {}).items())
    changed = " ".join(part for part in (flags, arguments) if part)
    lines = [
        f"Weak scaling: N drones on a sea of b = round(√({cells_per_drone}·N)) cells a side ({cells_per_drone} cells "
        f"a drone), a = {params.a:g}, t_max = {params.t_max:g}, target {target or 'random'}, base seed {base_seed}, "
        f"{links}{f', with `{changed}`' if changed else ''}. "
        "T(N)/T(1): 1 under ideal coordination (each drone's share of the sea is the same), with its bootstrap 95% "
        "interval; mean search time over the runs that declared. Per mission, each in a process of its own (forked): "
        "core-seconds, its CPU time (time.process_time); peak RSS, its peak resident memory (getrusage ru_maxrss, "
        "the interpreter and modules at the fork included, as /usr/bin/time -v counts them; the largest over the "
        "runs); B/cell/drone, (peak RSS − RSS at the fork) / (N b²); s/mission, its wall time. "
        f"{declaring_caption(params)}",
        "",
        "| mode | N | b | runs | mean search time [95% CI] | T(N)/T(1) [95% CI] | declared % [Wilson 95%] "
        f"| correct % [Wilson 95%] | {declaring_header(params)} "
        "| core-s / mission [95% CI] | peak RSS MiB | B / cell / drone | s / mission |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = "–"
        if r["over_one"] is not None:
            ratio = f"{r['over_one']:.2f} {_interval(r['over_one_ci95'], 2)}"
        lines.append(
            f"| {r['mode']} | {r['n_drones']} | {r['b']} | {r['runs']} | {r['mean_search_time']:.1f} "
            f"{_interval(r['mean_search_time_ci95'], 1)} | {ratio} | {100 * r['declared_rate']:.1f} "
            f"{_interval(r['declared_ci95'], 1, 100)} | {100 * r['correct_rate']:.1f} "
            f"{_interval(r['correct_ci95'], 1, 100)} | {declaring_cell(r)} "
            f"| {r['core_seconds']:.2f} {_interval(r['core_seconds_ci95'], 2)} "
            f"| {r['peak_rss'] / 2**20:.0f} | {r['bytes_per_cell_per_drone']:.0f} "
            f"| {r['wall_seconds_per_mission']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def _interval(bounds: Sequence[float] | None, digits: int, scale: float = 1.0) -> str:
    """``[low, high]``; ``[–]`` when there is none (one run, or one declared)."""
    if bounds is None or not all(math.isfinite(bound) for bound in bounds):
        return "[–]"
    low, high = bounds
    return f"[{scale * low:.{digits}f}, {scale * high:.{digits}f}]"


def _plot_weak(rows: list[JSONObject], path: Path, cells_per_drone: int) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15, 4.2), layout="constrained")
    ax_t, ax_s, ax_c, ax_m = fig.subplots(1, 4)
    for mode in dict.fromkeys(r["mode"] for r in rows):
        mine = [r for r in rows if r["mode"] == mode]
        n = np.array([r["n_drones"] for r in mine], dtype=np.float64)
        for ax, key, scale in ((ax_t, "mean_search_time", 1.0), (ax_s, "declared", 100.0)):
            y = scale * np.array([r[f"{key}_rate" if key == "declared" else key] for r in mine], dtype=np.float64)
            ci = scale * np.array([r[f"{key}_ci95"] for r in mine], dtype=np.float64)
            ax.errorbar(n, y, yerr=[y - ci[:, 0], ci[:, 1] - y], marker="o", capsize=3, label=mode)
        one = next((r for r in mine if r["n_drones"] == 1), None)
        if one is not None:
            ax_t.axhline(one["mean_search_time"], color="k", ls="--", lw=1, label=f"{mode}: T(1), ideal")
        cpu = np.array([r["core_seconds"] for r in mine])
        ax_c.plot(n, cpu, marker="o", label=mode)
        ax_m.plot(n, [r["peak_rss"] / 2**30 for r in mine], marker="o", label=f"{mode}: peak RSS")
    n_all = np.array(sorted({r["n_drones"] for r in rows}), dtype=np.float64)
    for ax in (ax_t, ax_s, ax_c, ax_m):
        ax.set_xscale("log", base=2)
        ax.set_xticks(n_all, [str(int(v)) for v in n_all])
        ax.set_xlabel(f"drones N (b = round(√({cells_per_drone}·N)))")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax_c.set_yscale("log")
    ax_m.set_yscale("log")
    ax_t.set_ylabel("mean search time (a.u., 95% CI)")
    ax_s.set_ylabel("declared % (Wilson 95%)")
    ax_c.set_ylabel("core-seconds per mission")
    ax_m.set_ylabel("peak resident memory per mission (GiB)")
    fig.savefig(path, dpi=110)
