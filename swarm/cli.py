"""``swarm-search`` command line: ``reproduce``, ``run``, ``mc``, ``swarm-mc``, ``scaling`` (and the
process commands of :mod:`comms`).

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
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from swarm.options import (
    COUNT,
    SEED,
    CommandParser,
    add_param_options,
    add_policy_options,
    check_cell,
    check_memory,
    check_output_dir,
    check_plot_file,
    check_policy,
    estimate_memory,
    integer,
    one_line,
    params_from_args,
    policy_kwargs_from_args,
    real,
)
from swarm.params import SearchParams
from swarm.world import PAPER_TARGET

if TYPE_CHECKING:
    from swarm.montecarlo import MonteCarloResult


MAX_TEAM: Final = 2**16
"""Most drones of a swarm through the environment: their ids are u16 on the wire."""


def _target(text: str) -> tuple[int, int] | None:
    if text == "random":
        return None
    try:
        x, y = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"target={text!r}: give X,Y (e.g. 35,60) or 'random'") from None
    return x, y


def _add_scenario_options(parser: argparse.ArgumentParser) -> None:
    add_policy_options(parser)
    parser.add_argument(
        "--target",
        type=_target,
        default=PAPER_TARGET,
        help="target cell X,Y or 'random' (default: the paper's 35,60)",
    )
    parser.add_argument("--drones", type=COUNT, default=1, help="number of independent drones (default: 1)")


def build_parser() -> argparse.ArgumentParser:
    parser = CommandParser(
        prog="swarm-search",
        description="Intermittent information-driven search (Ristic & Skvortsov) and its baselines.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    rep = sub.add_parser("reproduce", help="reproduce the paper's figures and numbers (about 3 minutes on 2 cores)")
    rep.add_argument("--out", default="reproduction", help="output folder (default: reproduction)")
    rep.add_argument("--runs", type=COUNT, default=1000, help="Monte Carlo runs at a = 3 (default: 1000)")
    rep.add_argument(
        "--sweep-runs",
        type=COUNT,
        default=1000,
        help="runs per point of the a sweep, the baselines and the open choices (default: 1000)",
    )
    rep.add_argument("--infotaxis-runs", type=COUNT, default=300, help="runs of pure infotaxis (default: 300)")
    rep.add_argument("--seed", type=SEED, default=0, help="base seed (default: 0)")
    rep.add_argument("--workers", type=COUNT, default=None, help="worker processes (default: all cores)")
    rep.add_argument("--no-progress", action="store_true", help="no progress bars")

    run = sub.add_parser("run", help="one search; prints its outcome, optionally draws it")
    _add_scenario_options(run)
    run.add_argument("--seed", type=SEED, default=0, help="seed of the run (default: 0)")
    run.add_argument("--plot", metavar="PNG", help="write a figure of the run (path, final map, entropy)")
    run.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    add_param_options(run)

    mc = sub.add_parser("mc", help="Monte Carlo evaluation of a policy")
    _add_scenario_options(mc)
    _add_monte_carlo_options(mc, runs=1000)
    add_param_options(mc)

    smc = sub.add_parser("swarm-mc", help="Monte Carlo of N drones through the PettingZoo environment")
    smc.add_argument("--drones", type=integer(1, MAX_TEAM), default=4, help="number of drones (default: 4)")
    smc.add_argument("--mode", default="fusion", help="independent, fusion, fusion+intent or limited (default: fusion)")
    _add_comm_options(smc)
    add_policy_options(smc)
    smc.add_argument("--target", type=_target, default=None, help="target X,Y or 'random' (default: random)")
    _add_monte_carlo_options(smc, runs=300)
    add_param_options(smc)

    sc = sub.add_parser("scaling", help="mean search time and success versus the number of drones, per mode")
    sc.add_argument("--out", default="scaling", help="output folder (default: scaling)")
    sc.add_argument("--runs", type=COUNT, default=300, help="runs per point (default: 300)")
    sc.add_argument(
        "--drones", type=integer(1, MAX_TEAM), nargs="+", default=[1, 2, 4, 8], help="values of N (default: 1 2 4 8)"
    )
    sc.add_argument("--modes", nargs="+", default=None, help="modes (default: all four)")
    _add_link_option(sc)
    sc.add_argument("--target", type=_target, default=None, help="target X,Y or 'random' (default: random)")
    sc.add_argument("--seed", type=SEED, default=0, help="base seed (default: 0)")
    sc.add_argument("--workers", type=COUNT, default=None, help="worker processes (default: all cores)")
    sc.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_param_options(sc)

    # The process commands live in comms (they need Zenoh): imported only when one is asked for.
    for name, text in PROCESS_COMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)
    return parser


PROCESS_COMMANDS = {
    "world": "the simulated sea and sensors of a mission over Zenoh (its own --help)",
    "agent": "one drone as its own process over Zenoh (its own --help)",
    "launch": "a world and N agents as separate processes on loopback (its own --help)",
    "monitor": "watch a running mission live over Zenoh, optionally recording it (its own --help)",
    "replay": "draw a recording of monitor --record as figures and a GIF (its own --help)",
}


def _add_monte_carlo_options(parser: argparse.ArgumentParser, runs: int) -> None:
    parser.add_argument("--runs", type=COUNT, default=runs, help=f"number of runs (default: {runs})")
    parser.add_argument("--seed", type=SEED, default=0, help="base seed: run i uses seed + i (default: 0)")
    parser.add_argument("--workers", type=COUNT, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--out", metavar="DIR", help="write DIR/runs.csv and DIR/summary.json")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_link_option(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    from comms.bus import LINKS

    parser.add_argument(
        "--link",
        choices=list(LINKS),
        default=None,
        metavar="PRESET",
        help=f"link preset ({', '.join(LINKS)}): its bit rate, frame size and overhead, duty cycle and "
        "propagation replace those of the mode's links (radius and loss stay the mode's); "
        "irrelevant in mode independent, which has no links (default: the mode's own links)",
    )


def _add_comm_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("links (override the mode's comm model)")
    _add_link_option(group)
    group.add_argument(
        "--comm-radius", type=real(0, lo_open=True, inf=True), default=None, help="comm radius R_comm in a.u."
    )
    group.add_argument(
        "--loss",
        type=real(0, 1, hi_open=True),
        default=None,
        help="probability that one frame of a message copy is lost",
    )
    group.add_argument("--latency", type=real(0), default=None, help="delivery delay in simulated time")
    group.add_argument("--relay", action="store_true", help="drones forward evidence (multi-hop)")
    group.add_argument(
        "--period", type=real(0, inf=True), default=None, help="simulated time between evidence messages"
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from swarm.world import World

    params = params_from_args(args)
    world = World(
        params,
        seed=args.seed,
        n_drones=args.drones,
        policy=args.policy,
        policy_kwargs=policy_kwargs_from_args(args),
        target=args.target,
        keep_maps=bool(args.plot),
    )
    result = world.run()
    row = result.row()
    if args.plot:
        from swarm.plots import plot_run

        plot_run(result, params, args.plot)
        row["plot"] = args.plot
    if args.json:
        print(json.dumps(row))
    else:
        outcome = "declared" if result.declared else "timed out"
        cell = f" cell {result.declared_cell} ({'correct' if result.correct else 'wrong'})" if result.declared else ""
        print(f"{outcome} at t = {result.search_time:.1f}{cell}; target {result.target}")
        print(
            f"scans {row['scans']}, flights {row['flights']}, surface moves {row['surface_moves']}; "
            f"time scanning {row['time_scanning']:.1f}, flying {row['time_flying']:.1f}, "
            f"on the surface {row['time_surface']:.1f}"
        )
    return 0


def format_summary(summary: dict[str, Any]) -> str:
    """A human-readable block of a Monte Carlo summary."""
    lo, hi = summary["mean_search_time_ci95"]
    s_lo, s_hi = summary["success_ci95"]
    c_lo, c_hi = summary["correct_ci95"]
    return "\n".join(
        [
            f"runs {summary['runs']}  policy {summary['policy']}  drones {summary['n_drones']}  "
            f"target {summary['target']}" + (f"  mode {summary['mode']}" if "mode" in summary else ""),
            f"mean search time {summary['mean_search_time']:.1f}  (95% CI {lo:.1f} - {hi:.1f}, successful runs)",
            f"median {summary['median_search_time']:.1f}  p90 {summary['p90_search_time']:.1f}",
            f"success {100 * summary['success_rate']:.1f}%  (Wilson 95% {100 * s_lo:.1f} - {100 * s_hi:.1f})",
            f"correct cell {100 * summary['correct_rate']:.1f}%  (Wilson 95% {100 * c_lo:.1f} - {100 * c_hi:.1f});"
            f"  within one cell {100 * summary['within_one_rate']:.1f}%",
            f"failures: {summary['failures']['timeout']} timeout, {summary['failures']['wrong_cell']} wrong cell",
            f"{summary['runs_per_second']:.1f} runs/s on {summary['workers']} worker(s)",
        ]
    )


def _cmd_mc(args: argparse.Namespace) -> int:
    from swarm.montecarlo import Scenario, monte_carlo

    scenario = Scenario(
        params=params_from_args(args),
        policy=args.policy,
        policy_kwargs=policy_kwargs_from_args(args),
        n_drones=args.drones,
        target=args.target,
    )
    result = monte_carlo(scenario, args.runs, base_seed=args.seed, workers=args.workers, progress=not args.no_progress)
    return _report_monte_carlo(result, args)


def _report_monte_carlo(result: MonteCarloResult, args: argparse.Namespace) -> int:
    """Write ``--out`` if asked and print the summary (JSON with ``--json``)."""
    if args.out:
        result.write(args.out)
    summary = result.summary()
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 0


def _swarm_comm(args: argparse.Namespace) -> Any:
    """The comm model ``swarm-mc``'s link options ask for (None: the mode's own); ValueError naming the option."""
    from comms.bus import CommModel, with_link
    from envs.experiments import MODES

    if args.mode not in MODES:
        raise ValueError(f"--mode {args.mode!r} is unknown: use one of {', '.join(MODES)}")
    base, _ = MODES[args.mode]
    if base is not None and args.link is not None:
        base = with_link(base, args.link)  # then the explicit options below win
    overrides = {
        key: value
        for key, value in (
            ("radius", args.comm_radius),
            ("loss", args.loss),
            ("latency", args.latency),
            ("period", args.period),
        )
        if value is not None
    }
    if args.relay:
        overrides["relay"] = True
    if not overrides:
        return None
    if base is None:
        raise ValueError(f"--mode {args.mode} has no links: link options need another mode")
    return CommModel(**{**base.__dict__, **overrides})


def _cmd_swarm_mc(args: argparse.Namespace) -> int:
    # The environment layer is imported only by the commands that drive it: `import swarm`
    # stays free of PettingZoo and Zenoh.
    from envs.experiments import SwarmScenario, swarm_monte_carlo

    comm = _swarm_comm(args)
    scenario = SwarmScenario(
        params=params_from_args(args),
        n_drones=args.drones,
        mode=args.mode,
        policy=args.policy,
        policy_kwargs=policy_kwargs_from_args(args),
        target=args.target,
        comm=comm,
        link=args.link,
    )
    label = False if args.no_progress else f"{args.mode} N={args.drones}"
    result = swarm_monte_carlo(scenario, args.runs, base_seed=args.seed, workers=args.workers, progress=label)
    return _report_monte_carlo(result, args)


def _cmd_scaling(args: argparse.Namespace) -> int:
    from envs.experiments import MODES, scaling

    modes = tuple(args.modes or MODES)
    for mode in modes:
        if mode not in MODES:
            raise ValueError(f"--modes: {mode!r} is unknown: use {', '.join(MODES)}")
    scaling(
        args.out,
        runs=args.runs,
        drones=tuple(args.drones),
        modes=modes,
        params=params_from_args(args),
        target=args.target,
        base_seed=args.seed,
        workers=args.workers,
        progress=not args.no_progress,
        link=args.link,
    )
    print((Path(args.out) / "scaling.md").read_text())
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from swarm.reproduce import reproduce

    report = reproduce(
        args.out,
        runs=args.runs,
        sweep_runs=args.sweep_runs,
        infotaxis_runs=args.infotaxis_runs,
        base_seed=args.seed,
        workers=args.workers,
        progress=not args.no_progress,
    )
    print(report.read_text())
    return 0


ENVIRONMENT_MAPS: Final = 2.5
"""b x b maps per drone of a swarm through the environment: its threat map, the policy's belief, the observations."""


def _processes(args: argparse.Namespace, runs: int) -> int:
    from swarm.montecarlo import default_workers

    workers = default_workers() if args.workers is None else args.workers
    return max(1, min(workers, runs))


def check_args(args: argparse.Namespace) -> None:
    """Every check of ``args`` that needs more than one option, before any work: the parameters, the memory
    the arrays need, the policy's arguments, the target on the grid, the outputs writable. ValueError
    names the option at fault."""
    command = args.command
    if command == "reproduce":
        check_output_dir("--out", args.out)
        rows = args.runs + 16 * args.sweep_runs + args.infotaxis_runs
        check_memory(estimate_memory(SearchParams(), processes=_processes(args, args.runs), runs=rows))
        return
    if command == "swarm-mc":
        _swarm_comm(args)  # the mode and the link options
    if command == "scaling":
        from envs.experiments import MODES

        for mode in args.modes or ():
            if mode not in MODES:
                raise ValueError(f"--modes: {mode!r} is unknown: use {', '.join(MODES)}")
    params = params_from_args(args)
    policy = getattr(args, "policy", "intermittent")
    kwargs = policy_kwargs_from_args(args) if hasattr(args, "policy_arg") else {}
    runs = getattr(args, "runs", 1)
    drones = max(args.drones) if command == "scaling" else args.drones
    if command in ("swarm-mc", "scaling"):
        from swarm.policies import team_policy_kwargs

        kwargs = {**team_policy_kwargs(params, policy), **kwargs}
    maps = ENVIRONMENT_MAPS if command in ("swarm-mc", "scaling") else 1.0 + (command == "run" and bool(args.plot))
    if command == "scaling":
        runs *= len(args.drones) * len(args.modes or range(4))  # every point's rows are held
    processes = 1 if command == "run" else _processes(args, getattr(args, "runs", 1))
    estimate = estimate_memory(
        params,
        drones=drones,
        maps_per_drone=maps,
        processes=processes,
        policy=policy,
        policy_kwargs=kwargs,
        runs=0 if command == "run" else runs,
    )
    check_memory(estimate)
    check_policy(policy, params, kwargs, getattr(args, "policy_arg", ()))
    try:
        check_cell("--target", args.target, params)
    except ValueError as error:
        hint = " (the paper's, the default: give --target X,Y or random)" if args.target == PAPER_TARGET else ""
        raise ValueError(f"{error}{hint}") from None
    if command == "run" and args.plot:
        check_plot_file("--plot", args.plot)
    if getattr(args, "out", None):
        check_output_dir("--out", args.out)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PROCESS_COMMANDS:
        from comms import agent, launch, monitor, recording, world

        entry = {
            "world": world.world_main,
            "agent": agent.agent_main,
            "launch": launch.launch_main,
            "monitor": monitor.monitor_main,
            "replay": recording.replay_main,
        }
        return entry[argv[0]](argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {
        "run": _cmd_run,
        "mc": _cmd_mc,
        "reproduce": _cmd_reproduce,
        "swarm-mc": _cmd_swarm_mc,
        "scaling": _cmd_scaling,
    }
    prefix = f"swarm-search {args.command}: error"
    try:
        check_args(args)
        return commands[args.command](args)
    except ValueError as exc:
        parser.exit(2, f"{prefix}: {one_line(exc)}\n")
    except MemoryError:
        # the estimate of check_args is from above for the arrays it knows: this is what it missed
        parser.exit(2, f"{prefix}: out of memory: give smaller --b, --A, --drones, --runs or --workers\n")
    except KeyboardInterrupt:
        parser.exit(130, "interrupted\n")


if __name__ == "__main__":
    sys.exit(main())
