"""The environment's commands of ``swarm-search``: ``swarm-mc`` and ``scaling`` (N drones on the environment's
missions, flown by :class:`envs.team.Team` over the simulated links of :mod:`comms.wire.bus`; ``scaling --weak``,
a sea that grows with the team), and ``study`` (a moving target and several targets, :mod:`envs.cli.study`).

Contributed to the dispatcher (:mod:`swarm.cli.dispatch`) by the entry points
``swarm-mc = "envs.cli.commands:SWARM_MC"``, ``scaling = "envs.cli.commands:SCALING"`` and
``study = "envs.cli.commands:STUDY"``. Their options, checks and errors are the model commands' (see
:mod:`swarm.cli.commands`), plus the mode and the links.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Final

from comms.wire.bus import LINKS, CommModel, with_link
from envs.byzantine import STRATEGIES, Byzantine
from envs.cli.experiments import (
    CELLS_PER_DRONE,
    MODES,
    SCALING_MODES,
    WEAK_DRONES,
    WEAK_RUNS,
    SwarmScenario,
    scaling,
    weak_b,
    weak_runs,
    weak_scaling,
)
from envs.cli.study import (
    D_VALUES,
    EXPERIMENTS,
    FILTERS,
    TARGET_COUNTS,
    TEAM,
    StudySettings,
    moving_study,
    targets_study,
)
from swarm.cli.commands import (
    add_executor_options,
    add_monte_carlo_options,
    check_executor_options,
    check_search,
    checked_command,
    open_executor,
    report_monte_carlo,
    target,
    worker_processes,
)
from swarm.cli.options import (
    COUNT,
    SEED,
    add_param_options,
    add_policy_options,
    integer,
    params_from_args,
    policy_arg,
    policy_kwargs_from_args,
    real,
    team_declarers,
)
from swarm.montecarlo import monte_carlo
from swarm.params import SearchParams

MAX_TEAM: Final = 2**16
"""Most drones of a swarm through the environment: their ids are u16 on the wire."""
TEAM_MAPS: Final = 0.4
"""b x b maps per drone of a swarm flown by :class:`envs.team.Team` (in :func:`swarm.cli.options.estimate_memory`'s
unit, a map with every grid it may hold): its log-odds and padded probabilities alone (no record of its own
evidence, no entropies, no observation); what its peer holds of the others is their batches."""
STRONG_RUNS: Final = 300
"""``scaling``'s runs per point by default (strong scaling)."""
STRONG_DRONES: Final = (1, 2, 4, 8)
"""``scaling``'s teams by default (strong scaling: the paper's sea for every team)."""


def _add_link_option(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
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


# --- swarm-mc ----------------------------------------------------------------------------------------


def add_swarm_mc_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--drones", type=integer(1, MAX_TEAM), default=4, help="number of drones (default: 4)")
    parser.add_argument(
        "--mode",
        default="fusion",
        help=f"{', '.join(MODES)} (default: fusion); hybrid: every drone navigates on its own scans and declares "
        "on the fused map; portfolio: half of them do",
    )
    _add_comm_options(parser)
    group = parser.add_argument_group("byzantine drones (envs/byzantine.py)")
    group.add_argument(
        "--byzantine",
        type=integer(0, MAX_TEAM),
        default=0,
        metavar="K",
        help="K liars that hold the key beside the --drones honest ones (default: 0)",
    )
    group.add_argument(
        "--byzantine-strategy",
        choices=list(STRATEGIES),
        default="decoy",
        metavar="S",
        help=f"how they lie: {', '.join(STRATEGIES)} (default: decoy)",
    )
    add_policy_options(parser)
    parser.add_argument("--target", type=target, default=None, help="target X,Y or 'random' (default: random)")
    add_monte_carlo_options(parser, runs=300)
    add_param_options(parser)


def swarm_comm(args: argparse.Namespace) -> CommModel | None:
    """The comm model ``swarm-mc``'s link options ask for (None: the mode's own); ValueError naming the option."""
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


def _check_team_search(
    args: argparse.Namespace, drones: int, rows: int, runs: int | None = None, smallest: int | None = None
) -> None:
    """The checks every command that runs teams makes: :func:`swarm.cli.commands.check_search` for ``drones``
    drones with ``rows`` rows held, in as many processes as ``runs`` runs (default: ``--runs``) use, and the
    executor's options."""
    check_search(
        args,
        drones=drones,
        maps=TEAM_MAPS,
        processes=worker_processes(args, args.runs if runs is None else runs),
        runs=rows,
        team=True,
        smallest=smallest,
    )
    check_executor_options(args)


def check_swarm_mc(args: argparse.Namespace) -> None:
    """``swarm-mc``'s checks before any work (the mode and the links first); ValueError naming the option."""
    swarm_comm(args)
    if args.byzantine and MODES[args.mode][0] is None:
        raise ValueError(f"--byzantine: liars lie over links, and --mode {args.mode} has none")
    if args.drones + args.byzantine > MAX_TEAM:
        raise ValueError(f"--drones + --byzantine = {args.drones + args.byzantine}: at most {MAX_TEAM} drones")
    _check_team_search(args, args.drones + args.byzantine, args.runs, smallest=args.drones)


def swarm_mc_params(args: argparse.Namespace) -> SearchParams:
    """``swarm-mc``'s parameters: with liars (``--byzantine``), declarations confirmed by default
    (:func:`~swarm.cli.options.team_declarers`); an honest team's as given."""
    params = params_from_args(args)
    return team_declarers(args, params, args.drones + args.byzantine) if args.byzantine else params


def swarm_mc_command(args: argparse.Namespace) -> int:
    comm = swarm_comm(args)
    scenario = SwarmScenario(
        params=swarm_mc_params(args),
        n_drones=args.drones,
        mode=args.mode,
        policy=args.policy,
        policy_kwargs=policy_kwargs_from_args(args),
        target=args.target,
        comm=comm,
        link=args.link,
        byzantine=Byzantine(args.byzantine, args.byzantine_strategy),
    )
    label = False if args.no_progress else f"{args.mode} N={args.drones}"
    with open_executor(args) as executor:
        result = monte_carlo(
            scenario, args.runs, base_seed=args.seed, workers=args.workers, progress=label, executor=executor
        )
    return report_monte_carlo(result, args)


# --- scaling -----------------------------------------------------------------------------------------


def add_scaling_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="scaling", help="output folder (default: scaling)")
    parser.add_argument(
        "--weak",
        action="store_true",
        help="weak scaling: the sea grows with the team, --cells-per-drone cells a drone (b = 100·√N by default), "
        "mode fusion by default; writes weak_scaling.md/.json/.png with the core-seconds and the peak memory of "
        "each mission",
    )
    parser.add_argument(
        "--runs",
        type=COUNT,
        nargs="+",
        default=None,
        help=f"runs per point (default: {STRONG_RUNS}); with --weak one count for every N or one per N "
        f"(default: {', '.join(f'{r} at N = {n}' for n, r in zip(WEAK_DRONES, WEAK_RUNS))}, and for another N "
        "the count of the largest of these below it)",
    )
    parser.add_argument(
        "--drones",
        type=integer(1, MAX_TEAM),
        nargs="+",
        default=None,
        help=f"values of N (default: {' '.join(map(str, STRONG_DRONES))}; with --weak "
        f"{' '.join(map(str, WEAK_DRONES))})",
    )
    parser.add_argument(
        "--modes", nargs="+", default=None, help="modes (default: the four of SCALING_MODES; with --weak fusion)"
    )
    parser.add_argument(
        "--cells-per-drone",
        type=integer(1),
        default=None,
        help=f"with --weak: cells of the sea per drone, b = round(√(cells·N)) (default: {CELLS_PER_DRONE}, the "
        "paper's 100 x 100)",
    )
    _add_link_option(parser)
    parser.add_argument("--target", type=target, default=None, help="target X,Y or 'random' (default: random)")
    parser.add_argument("--seed", type=SEED, default=0, help="base seed (default: 0)")
    add_executor_options(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument(
        "--policy-arg",
        type=policy_arg,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a keyword argument of the team's paper strategy on top of the team's own, for every mode "
        "(e.g. nearby_suspects=0.5; repeatable)",
    )
    add_param_options(parser)


def _scaling_modes(args: argparse.Namespace) -> tuple[str, ...]:
    modes = tuple(args.modes or (("fusion",) if args.weak else SCALING_MODES))
    for mode in modes:
        if mode not in MODES:
            raise ValueError(f"--modes: {mode!r} is unknown: use {', '.join(MODES)}")
    return modes


def _scaling_points(args: argparse.Namespace) -> list[tuple[int, int]]:
    """``(N, runs)`` of every team of the study; ValueError naming the option."""
    drones = args.drones or (WEAK_DRONES if args.weak else STRONG_DRONES)
    runs = args.runs or ([weak_runs(n) for n in drones] if args.weak else [STRONG_RUNS])
    if not args.weak and len(runs) > 1:
        raise ValueError("--runs: give one count (one per N is --weak's)")
    if len(runs) not in (1, len(drones)):
        raise ValueError(f"--runs: give one count, or one per N ({len(drones)} with --drones)")
    return list(zip(drones, runs * len(drones) if len(runs) == 1 else runs, strict=True))


def _check_weak(args: argparse.Namespace, modes: tuple[str, ...], points: list[tuple[int, int]]) -> None:
    """``scaling --weak``'s checks: ``--b`` is the study's, and each team's memory on its own sea (one team at a
    time, every row held)."""
    if args.param_b is not None:
        raise ValueError("--b: --weak sets the sea's size from --cells-per-drone")
    cells = CELLS_PER_DRONE if args.cells_per_drone is None else args.cells_per_drone
    rows = len(modes) * sum(runs for _, runs in points)
    for n, runs in points:
        _check_team_search(argparse.Namespace(**{**vars(args), "param_b": weak_b(n, cells)}), n, rows, runs)


def check_scaling(args: argparse.Namespace) -> None:
    """``scaling``'s checks before any work (the modes first); ValueError naming the option."""
    modes = _scaling_modes(args)
    points = _scaling_points(args)
    if args.weak:
        _check_weak(args, modes, points)
        return
    if args.cells_per_drone is not None:
        raise ValueError("--cells-per-drone: an option of --weak")
    runs = points[0][1]
    # every point's rows are held
    _check_team_search(
        args, max(n for n, _ in points), runs * len(points) * len(modes), runs, smallest=min(n for n, _ in points)
    )


def scaling_command(args: argparse.Namespace) -> int:
    points = _scaling_points(args)
    common = {
        "drones": tuple(n for n, _ in points),
        "modes": _scaling_modes(args),
        "params": params_from_args(args),
        "target": args.target,
        "base_seed": args.seed,
        "workers": args.workers,
        "progress": not args.no_progress,
        "link": args.link,
        "policy_kwargs": policy_kwargs_from_args(args),
    }
    with open_executor(args) as executor:
        if args.weak:
            cells = CELLS_PER_DRONE if args.cells_per_drone is None else args.cells_per_drone
            runs = [runs for _, runs in points]
            weak_scaling(args.out, runs=runs, cells_per_drone=cells, executor=executor, **common)
        else:
            scaling(args.out, runs=points[0][1], executor=executor, **common)
    print((Path(args.out) / ("weak_scaling.md" if args.weak else "scaling.md")).read_text())
    return 0


# --- study -------------------------------------------------------------------------------------------


def add_study_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--experiments", nargs="+", choices=EXPERIMENTS, default=list(EXPERIMENTS), help="(default: both)"
    )
    parser.add_argument("--out", default="study", help="output folder (default: study)")
    parser.add_argument("--runs", type=COUNT, default=200, help="runs per point (default: 200)")
    parser.add_argument(
        "--D",
        dest="d_values",
        type=real(0.0),
        nargs="+",
        default=list(D_VALUES),
        help=f"the target's D values of the moving study (default: {' '.join(f'{d:g}' for d in D_VALUES)})",
    )
    parser.add_argument(
        "--filters", nargs="+", choices=tuple(FILTERS), default=list(FILTERS), help="the moving study's filters"
    )
    parser.add_argument(
        "--counts",
        type=integer(1),
        nargs="+",
        default=list(TARGET_COUNTS),
        help=f"numbers of targets K (default: {' '.join(map(str, TARGET_COUNTS))})",
    )
    parser.add_argument(
        "--team", type=integer(2, MAX_TEAM), default=TEAM, help=f"the fused team's drones (default: {TEAM})"
    )
    parser.add_argument("--seed", type=SEED, default=0, help="base seed (default: 0)")
    add_executor_options(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_param_options(parser)


def check_study(args: argparse.Namespace) -> None:
    """``study``'s checks before any work (``--D`` is checked by its converter): the numbers of targets, the
    team's memory; ValueError naming the option."""
    params = params_from_args(args)
    for k in args.counts:
        if k > params.C:
            raise ValueError(f"--counts: {k} targets do not fit in {params.C} cells")
    _check_team_search(args, args.team, args.runs)


def study_command(args: argparse.Namespace) -> int:
    settings = StudySettings(
        runs=args.runs,
        params=params_from_args(args),
        base_seed=args.seed,
        workers=args.workers,
        progress=not args.no_progress,
    )
    out = Path(args.out)
    with open_executor(args) as executor:
        if "moving" in args.experiments:
            moving_study(out, settings, tuple(args.d_values), tuple(args.filters), executor=executor)
            print((out / "moving.md").read_text())
        if "targets" in args.experiments:
            targets_study(out, settings, tuple(args.counts), (1, args.team), executor=executor)
            print((out / "targets.md").read_text())
    return 0


SWARM_MC: Final = checked_command(
    "swarm-mc",
    "Monte Carlo of N drones through the PettingZoo environment",
    add_swarm_mc_arguments,
    check_swarm_mc,
    swarm_mc_command,
    order=40,
)
SCALING: Final = checked_command(
    "scaling",
    "mean search time and the declared and correct rates versus the number of drones, per mode; --weak: the "
    "sea grows with the team",
    add_scaling_arguments,
    check_scaling,
    scaling_command,
    order=50,
)
STUDY: Final = checked_command(
    "study",
    "a moving target against the filter's motion model, and several targets for one drone and a team",
    add_study_arguments,
    check_study,
    study_command,
    order=55,
)
