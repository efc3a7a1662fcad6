"""The model's commands of ``swarm-search``: ``reproduce``, ``run``, ``mc``, ``reliability``; and what the other
packages' commands share with them (the target and Monte Carlo options, the summary, the checks, the error line).

Contributed to the dispatcher (:mod:`swarm.cli.dispatch`, which also answers ``python -m swarm.cli``) by the
entry points ``run = "swarm.cli.commands:RUN"``, ``mc = "swarm.cli.commands:MC"``,
``reproduce = "swarm.cli.commands:REPRODUCE"``, ``reliability = "swarm.cli.commands:RELIABILITY"``.
Like the rest of :mod:`swarm`, this module imports nothing of :mod:`envs` or :mod:`comms`.

Every field of :class:`~swarm.params.SearchParams` is an option (``--a 4``, ``--pfa-model
literal``, ``--t-max 3000``); its help text is the field's docstring. Every option is checked before
any work (ranges, NaN, the target on the grid, the policy's arguments, that the outputs can be written
and that the arrays fit in the memory available): an invalid one exits with status 2 and one line
``swarm-search <command>: error: <option>: <why>``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import TYPE_CHECKING, Any, Final, TypeAlias

from swarm.cli.dispatch import Command
from swarm.cli.options import (
    COUNT,
    SEED,
    add_param_options,
    add_policy_options,
    check_memory,
    check_output_dir,
    check_output_file,
    check_plot_file,
    check_policy,
    check_targets,
    estimate_memory,
    one_line,
    params_from_args,
    policy_kwargs_from_args,
)
from swarm.params import SearchParams
from swarm.world import PAPER_TARGET

if TYPE_CHECKING:
    from swarm.calibration import ReliabilityTable
    from swarm.montecarlo import Executor, MonteCarloResult


Targets: TypeAlias = tuple[int, int] | tuple[tuple[int, int], ...] | None
"""``--target``'s value: one cell, several (``--targets K``), or None (drawn)."""


def target(text: str) -> Targets:
    """``--target``'s converter: ``X,Y``, several cells ``X,Y;X,Y;...`` (``--targets K``), or ``random`` (None)."""
    if text == "random":
        return None
    try:
        cells = tuple((int(x), int(y)) for x, y in (part.split(",") for part in text.split(";")))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"target={text!r}: give X,Y (e.g. 35,60), cells X,Y;X,Y;... or 'random'"
        ) from None
    return cells[0] if len(cells) == 1 else cells


def scenario_target(args: argparse.Namespace, params: SearchParams) -> Targets:
    """The target cells of a command's missions: ``--target``, except that the paper's cell, the default,
    gives way to drawn cells when there are several targets (``--targets K``)."""
    value: Targets = getattr(args, "target", None)
    if params.targets > 1 and value is PAPER_TARGET:
        return None
    return value


def _add_scenario_options(parser: argparse.ArgumentParser) -> None:
    add_policy_options(parser)
    parser.add_argument(
        "--target",
        type=target,
        default=PAPER_TARGET,
        help="target cell X,Y or 'random' (default: the paper's 35,60)",
    )
    parser.add_argument("--drones", type=COUNT, default=1, help="number of independent drones (default: 1)")


def add_study_options(parser: argparse.ArgumentParser, runs: int, out: str) -> None:
    """A study command's options: ``--runs`` per point, ``--seed``, ``--workers``, ``--out`` (a folder, default
    ``out``), ``--no-progress``, and every parameter."""
    parser.add_argument("--runs", type=COUNT, default=runs, help=f"runs per point (default: {runs})")
    parser.add_argument("--seed", type=SEED, default=0, help="base seed: run i uses seed + i (default: 0)")
    parser.add_argument("--workers", type=COUNT, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--out", default=out, help=f"output directory (default: {out})")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_param_options(parser)


def add_monte_carlo_options(parser: argparse.ArgumentParser, runs: int) -> None:
    parser.add_argument("--runs", type=COUNT, default=runs, help=f"number of runs (default: {runs})")
    parser.add_argument("--seed", type=SEED, default=0, help="base seed: run i uses seed + i (default: 0)")
    add_executor_options(parser)
    parser.add_argument("--out", metavar="DIR", help="write DIR/runs.csv and DIR/summary.json")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def ray_address(text: str) -> str:
    """``--address``'s converter: an address ``ray.init`` takes (HOST:PORT, ray://HOST:PORT, auto, local)."""
    from swarm.montecarlo import parse_ray_address

    try:
        parse_ray_address(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def add_executor_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--workers N``, ``--executor {pool,ray}`` and ``--address ADDR``, read by :func:`check_executor_options`
    and passed to :func:`swarm.montecarlo.monte_carlo` (or :func:`~swarm.montecarlo.executor_session` for a
    study)."""
    parser.add_argument(
        "--workers",
        type=COUNT,
        default=None,
        help="worker processes (default: all cores); with --executor ray, Ray tasks at once (default: every "
        "CPU of the cluster)",
    )
    parser.add_argument(
        "--executor",
        choices=("pool", "ray"),
        default="pool",
        help="where the runs run: pool, a process pool on this machine (default); ray, tasks on a Ray cluster "
        "(pip install 'swarm-search[ray]'). The same seeds give the same rows",
    )
    parser.add_argument(
        "--address",
        type=ray_address,
        default=None,
        metavar="ADDR",
        help="with --executor ray: the cluster's head HOST:PORT (its GCS port, 6379 by default), "
        "ray://HOST:PORT (Ray Client), auto, or local (a new local instance). Default: Ray's discovery, "
        "RAY_ADDRESS, else the cluster `ray start` started on this machine, else a new local instance",
    )


def check_executor_options(args: argparse.Namespace) -> None:
    """``--executor`` and ``--address`` before any work, in bounded time: the address (or ``RAY_ADDRESS``)
    accepts a TCP connection, Ray is installed (whether a Ray head serves there, ``ray.init`` tells when the
    executor opens). ValueError naming the option."""
    if args.executor != "ray":
        if args.address is not None:
            raise ValueError(f"--address={args.address}: only with --executor ray (the pool runs on this machine)")
        return
    from swarm.montecarlo import RAY_NOT_INSTALLED, RayExecutor

    try:
        RayExecutor(args.address, label="--address").check()
    except ImportError as error:
        why = RAY_NOT_INSTALLED if str(error) == RAY_NOT_INSTALLED else f"cannot import ray: {error}"
        raise ValueError(f"--executor ray: {why}") from None


def open_executor(args: argparse.Namespace) -> AbstractContextManager[Executor]:
    """The executor ``--executor`` and ``--address`` ask for, opened (Ray started or connected to once for
    the command's Monte Carlos) and closed on exit; its errors name ``--address``."""
    from swarm.montecarlo import executor_session

    return executor_session(args.executor, args.address, label="--address")


def format_summary(summary: dict[str, Any]) -> str:
    """A human-readable block of a Monte Carlo summary."""
    lo, hi = summary["mean_search_time_ci95"]
    s_lo, s_hi = summary["declared_ci95"]
    c_lo, c_hi = summary["correct_ci95"]
    return "\n".join(
        [
            f"runs {summary['runs']}  policy {summary['policy']}  drones {summary['n_drones']}  "
            f"target {summary['target']}" + (f"  mode {summary['mode']}" if "mode" in summary else ""),
            f"mean search time {summary['mean_search_time']:.1f}  (95% CI {lo:.1f} - {hi:.1f}, runs that declared)",
            f"median {summary['median_search_time']:.1f}  p90 {summary['p90_search_time']:.1f}",
            f"declared {100 * summary['declared_rate']:.1f}%  (Wilson 95% {100 * s_lo:.1f} - {100 * s_hi:.1f})",
            f"correct cell {100 * summary['correct_rate']:.1f}%  (Wilson 95% {100 * c_lo:.1f} - {100 * c_hi:.1f});"
            f"  within one cell {100 * summary['within_one_rate']:.1f}%",
            f"failures: {summary['failures']['timeout']} timeout, {summary['failures']['wrong_cell']} wrong cell",
            *_declaring_line(summary),
            f"{summary['runs_per_second']:.1f} runs/s on {summary['workers']} worker(s)" + _on_ray(summary),
        ]
    )


def _declaring_line(summary: dict[str, Any]) -> list[str]:
    """The summary's line on where the drones declared from (none for a summary without it): the median
    declaring distance and the share of the declared runs declared from beyond the sensing disc (``3a``)."""
    if "declaring_distance_median" not in summary:
        return []
    declared = summary["declaring_distance_runs"]
    if not declared:
        return ["declaring distance: no run declared"]
    factor = summary.get("params", {}).get("sensing_radius_factor", 3.0)
    low, high = summary["declaring_distance_beyond_3a_ci95"]
    return [
        f"declaring distance: median {summary['declaring_distance_median']:.1f} a.u., "
        f"{100 * summary['declaring_distance_beyond_3a']:.1f} % beyond {factor:g}a = "
        f"{summary['declaring_distance_radius']:g} (Wilson 95% {100 * low:.1f} - {100 * high:.1f}), {declared} declared"
    ]


def _on_ray(summary: dict[str, Any]) -> str:
    if summary.get("executor") != "ray":
        return ""
    ray = summary["ray"]
    where = "a local Ray instance" if ray["started_local_instance"] else "a Ray cluster"
    return (
        f" of {where} at {ray['address']} ({ray['tasks']} tasks of {ray['chunk_runs']} runs); "
        f"Ray's start or connection, {summary['startup_seconds']:.1f} s, not counted"
    )


def report_monte_carlo(result: MonteCarloResult, args: argparse.Namespace) -> int:
    """Write ``--out`` if asked and print the summary (JSON with ``--json``)."""
    if args.out:
        result.write(args.out)
    summary = result.summary()
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0


def worker_processes(args: argparse.Namespace, runs: int) -> int:
    """The processes a command of ``runs`` runs uses (``--workers``, default: the cores), at least 1."""
    from swarm.montecarlo import default_workers

    workers = default_workers() if args.workers is None else args.workers
    return max(1, min(workers, runs))


def check_search(
    args: argparse.Namespace,
    *,
    drones: int,
    maps: float,
    processes: int,
    runs: int,
    team: bool = False,
    smallest: int | None = None,
) -> None:
    """The checks of a command that runs searches, before any work: the parameters, the memory the arrays need
    (``processes`` processes of ``drones`` drones with ``maps`` maps each, ``runs`` rows held), the declarers a
    team of ``smallest`` drones (default ``drones``) can give, the policy's arguments (with a team's defaults if
    ``team``), the target on the grid, ``--out`` writable. ValueError names the option at fault."""
    params = params_from_args(args)
    fewest = drones if smallest is None else smallest
    if params.declarers > fewest:
        raise ValueError(f"--declarers={params.declarers}: must be at most the drones of a team ({fewest})")
    policy = getattr(args, "policy", "intermittent")
    kwargs = policy_kwargs_from_args(args) if hasattr(args, "policy_arg") else {}
    if team:
        from swarm.policies import team_policy_kwargs

        kwargs = {**team_policy_kwargs(params, policy), **kwargs}
    estimate = estimate_memory(
        params,
        drones=drones,
        maps_per_drone=maps,
        processes=processes,
        policy=policy,
        policy_kwargs=kwargs,
        runs=runs,
    )
    check_memory(estimate)
    check_policy(policy, params, kwargs, getattr(args, "policy_arg", ()))
    try:
        check_targets(scenario_target(args, params), params)
    except ValueError as error:
        hint = " (the paper's, the default: give --target X,Y or random)" if args.target == PAPER_TARGET else ""
        raise ValueError(f"{error}{hint}") from None
    if getattr(args, "out", None):
        check_output_dir("--out", args.out)


def checked(
    name: str, check: Callable[[argparse.Namespace], None], work: Callable[[argparse.Namespace], int]
) -> Callable[[argparse.Namespace], int]:
    """A :attr:`Command.run <swarm.cli.dispatch.Command.run>` that runs ``check`` then ``work``: a ValueError of
    either exits with status 2 and the one line ``swarm-search <name>: error: <option>: <why>``, a MemoryError
    with status 2 and the options to lower, Ctrl-C with status 130."""
    prefix = f"swarm-search {name}: error"

    def run(args: argparse.Namespace) -> int:
        try:
            check(args)
            return work(args)
        except ValueError as error:
            message = f"{prefix}: {one_line(error)}"
        except MemoryError:
            # the estimate of the checks is from above for the arrays it knows: this is what it missed
            message = f"{prefix}: out of memory: give smaller --b, --A, --drones, --runs or --workers"
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            sys.exit(130)
        print(message, file=sys.stderr)
        sys.exit(2)

    return run


def checked_command(
    name: str,
    help: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    check: Callable[[argparse.Namespace], None],
    work: Callable[[argparse.Namespace], int],
    order: int,
) -> Command:
    """The :class:`~swarm.cli.dispatch.Command` ``name`` whose run is :func:`checked` ``check`` then ``work``."""
    return Command(name, help, add_arguments, checked(name, check, work), order=order)


# --- reproduce, run, mc ------------------------------------------------------------------------------


def add_reproduce_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="reproduction", help="output folder (default: reproduction)")
    parser.add_argument("--runs", type=COUNT, default=1000, help="Monte Carlo runs at a = 3 (default: 1000)")
    parser.add_argument(
        "--sweep-runs",
        type=COUNT,
        default=1000,
        help="runs per point of the a sweep, the baselines and the open choices (default: 1000)",
    )
    parser.add_argument("--infotaxis-runs", type=COUNT, default=300, help="runs of pure infotaxis (default: 300)")
    parser.add_argument(
        "--phase-runs",
        type=COUNT,
        default=300,
        help="runs per point of the phase-length study: the p* sweep and the flux rule at a = 3 and 4 (default: 300)",
    )
    parser.add_argument("--seed", type=SEED, default=0, help="base seed (default: 0)")
    add_executor_options(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def check_reproduce(args: argparse.Namespace) -> None:
    check_output_dir("--out", args.out)
    rows = args.runs + 16 * args.sweep_runs + args.infotaxis_runs + 26 * args.phase_runs
    check_memory(estimate_memory(SearchParams(), processes=worker_processes(args, args.runs), runs=rows))
    check_executor_options(args)


def reproduce_command(args: argparse.Namespace) -> int:
    from swarm.cli.reproduce import reproduce

    with open_executor(args) as executor:
        report = reproduce(
            args.out,
            runs=args.runs,
            sweep_runs=args.sweep_runs,
            infotaxis_runs=args.infotaxis_runs,
            base_seed=args.seed,
            workers=args.workers,
            progress=not args.no_progress,
            phase_runs=args.phase_runs,
            executor=executor,
        )
    print(report.read_text())
    return 0


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    _add_scenario_options(parser)
    parser.add_argument("--seed", type=SEED, default=0, help="seed of the run (default: 0)")
    parser.add_argument("--plot", metavar="PNG", help="write a figure of the run (path, final map, entropy)")
    parser.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    add_param_options(parser)


def check_run(args: argparse.Namespace) -> None:
    check_search(args, drones=args.drones, maps=1.0 + bool(args.plot), processes=1, runs=0)
    if args.plot:
        check_plot_file("--plot", args.plot)


def run_command(args: argparse.Namespace) -> int:
    from swarm.world import World

    params = params_from_args(args)
    world = World(
        params,
        seed=args.seed,
        n_drones=args.drones,
        policy=args.policy,
        policy_kwargs=policy_kwargs_from_args(args),
        target=scenario_target(args, params),
        keep_maps=bool(args.plot),
    )
    result = world.run()
    row = result.row()
    if args.plot:
        from swarm.cli.plots import plot_run

        plot_run(result, params, args.plot)
        row["plot"] = args.plot
    if args.json:
        print(json.dumps(row))
    else:
        outcome = "declared" if result.declared else "timed out"
        cell = f" cell {result.declared_cell} ({'correct' if result.correct else 'wrong'})" if result.declared else ""
        moved = "" if result.target_track is None else f" (moving: there at t = {result.search_time:.1f})"
        print(f"{outcome} at t = {result.search_time:.1f}{cell}; target {result.target}{moved}")
        print(
            f"scans {row['scans']}, flights {row['flights']}, surface moves {row['surface_moves']}; "
            f"time scanning {row['time_scanning']:.1f}, flying {row['time_flying']:.1f}, "
            f"on the surface {row['time_surface']:.1f}"
        )
    return 0


def add_mc_arguments(parser: argparse.ArgumentParser) -> None:
    _add_scenario_options(parser)
    add_monte_carlo_options(parser, runs=1000)
    add_param_options(parser)


def check_mc(args: argparse.Namespace) -> None:
    check_search(args, drones=args.drones, maps=1.0, processes=worker_processes(args, args.runs), runs=args.runs)
    check_executor_options(args)


def mc_command(args: argparse.Namespace) -> int:
    from swarm.montecarlo import Scenario, monte_carlo

    params = params_from_args(args)
    scenario = Scenario(
        params=params,
        policy=args.policy,
        policy_kwargs=policy_kwargs_from_args(args),
        n_drones=args.drones,
        target=scenario_target(args, params),
    )
    with open_executor(args) as executor:
        result = monte_carlo(
            scenario,
            args.runs,
            base_seed=args.seed,
            workers=args.workers,
            progress=not args.no_progress,
            executor=executor,
        )
    return report_monte_carlo(result, args)


def add_reliability_arguments(parser: argparse.ArgumentParser) -> None:
    add_policy_options(parser)
    parser.add_argument("--drones", type=COUNT, default=1, help="drones of each mission (default: 1)")
    parser.add_argument("--runs", type=COUNT, default=600, help="missions, one snapshot each (default: 600)")
    parser.add_argument("--seed", type=SEED, default=0, help="base seed: run i uses seed + i (default: 0)")
    parser.add_argument("--workers", type=COUNT, default=None, help="worker processes (default: all cores)")
    parser.add_argument(
        "--horizon",
        type=float,
        default=600.0,
        help="a run's snapshot is drone 0's map at its first decision after a time drawn uniformly in "
        "[0, HORIZON] (default: 600, about the paper's mean search time)",
    )
    parser.add_argument("--out", metavar="FILE", help="write the table as JSON to FILE")
    parser.add_argument("--json", action="store_true", help="print the table as one JSON object")
    add_param_options(parser)


def check_reliability(args: argparse.Namespace) -> None:
    args.target = None  # drawn from the filter's prior: a fixed target would not be
    check_search(args, drones=args.drones, maps=1.0, processes=worker_processes(args, args.runs), runs=0)
    if not (args.horizon >= 0 and args.horizon < float("inf")):
        raise ValueError(f"--horizon={args.horizon}: must be a finite number >= 0")
    if args.out:
        check_output_file("--out", args.out)


def reliability_command(args: argparse.Namespace) -> int:
    from swarm.calibration import reliability

    params = params_from_args(args)
    table = reliability(
        params,
        args.runs,
        seed=args.seed,
        n_drones=args.drones,
        policy=args.policy,
        horizon=args.horizon,
        workers=worker_processes(args, args.runs),
    )
    if args.out:
        with open(args.out, "w", encoding="utf-8") as file:
            json.dump(table.to_dict(), file, indent=1)
    if args.json:
        print(json.dumps(table.to_dict()))
        return 0
    print(format_reliability(table))
    return 0


def format_reliability(table: ReliabilityTable) -> str:
    """The table as text: one line per bin (its cells, their mean probability, the fraction that held a target
    with its Wilson 95 % interval), then the verdict."""
    p = table.params
    lines = [
        f"reliability of the filter pfa_model={p.pfa_model} (sensor {p.sensor}), {table.runs} runs of "
        f"{table.drones} drone(s), {table.snapshots} snapshots (drone 0's map, targets drawn from the prior)",
        f"{'bin':>17}  {'cells':>10}  {'mean P':>9}  {'held':>6}  {'truth':>9}  {'95% interval':>21}",
    ]
    for b in table.bins:
        span = f"[{b.low:g}, {b.high:g})"
        if not b.cells:
            lines.append(f"{span:>17}  {0:>10}")
            continue
        mark = "" if b.agrees else "  outside"
        lines.append(
            f"{span:>17}  {b.cells:>10}  {b.mean_probability:>9.3g}  {b.holding:>6}  {b.truth:>9.3g}  "
            f"[{b.truth_low:>8.3g}, {b.truth_high:>8.3g}]{mark}"
        )
    used = sum(1 for b in table.bins if b.cells)
    verdict = "calibrated" if table.agrees else "NOT calibrated"
    lines.append(
        f"{verdict}: {table.outside} of {used} bins outside their 95 % interval; at a family-wise 95 % "
        f"(Bonferroni over the bins) {'every bin agrees' if table.agrees else 'not every bin agrees'}"
    )
    return "\n".join(lines)


REPRODUCE: Final = checked_command(
    "reproduce",
    "reproduce the paper's figures and numbers (about 6 minutes on 2 cores)",
    add_reproduce_arguments,
    check_reproduce,
    reproduce_command,
    order=10,
)
RUN: Final = checked_command(
    "run", "one search; prints its outcome, optionally draws it", add_run_arguments, check_run, run_command, order=20
)
MC: Final = checked_command(
    "mc", "Monte Carlo evaluation of a policy", add_mc_arguments, check_mc, mc_command, order=30
)
RELIABILITY: Final = checked_command(
    "reliability",
    "reliability table of a filter: among cells of posterior P, the fraction that hold the target",
    add_reliability_arguments,
    check_reliability,
    reliability_command,
    order=35,
)
