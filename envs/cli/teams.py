"""``swarm-search team-study``: team policies by target location, under the paper's filter and the exact one.

Per filter (``paper``: the paper's sensor and filter; ``exact``: ``--preset exact``), team size ``N`` and target
(the seven of docs/fusion_tail: six cells from the centre to a corner, and a target drawn per run), each team mode
of :data:`envs.cli.experiments.MODES` asked for (``independent``, ``fusion``, ``fusion+intent``, ``hybrid``,
``portfolio``) flies the same seeds (run ``i`` of every mode has seed ``base + i``: the same starts, target and
sensor streams). Each mode is compared with the independent team run by run: ``T_indep / T_mode``, the ratio of
the mean search times (every run, a failure counted at ``t_max``) with its paired bootstrap 95 % interval. Writes
``teams.json``, ``TEAMS.md`` and ``frontier.png`` (each mode's mean time at the paper's target (35, 60) against
its mean time at random targets) to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Final

import numpy as np

from envs.cli.experiments import DECLARING_KEYS, MODES, SwarmScenario
from swarm.cli.commands import add_study_options, checked_command, worker_processes
from swarm.cli.options import COUNT, check_output_dir, params_from_args
from swarm.params import FILTERS, SearchParams, with_filter
from swarm.stats import mean_ci, paired_ratio_ci

TARGETS: Final[tuple[tuple[int, int] | None, ...]] = ((50, 50), (35, 60), (70, 30), (85, 20), (50, 95), (10, 10), None)
"""The targets of docs/fusion_tail (None: drawn per run), for a 100 x 100 sea."""
TEAM_MODES: Final = ("independent", "fusion", "fusion+intent", "hybrid", "portfolio")


def _label(target: tuple[int, int] | None) -> str:
    return "random" if target is None else f"({target[0]}, {target[1]})"


def team_study(
    base: SearchParams,
    filters: tuple[str, ...],
    sizes: tuple[int, ...],
    modes: tuple[str, ...],
    runs: int,
    seed: int,
    workers: int,
    progress: bool,
) -> dict[str, Any]:
    """The study's rows (the module's docstring)."""
    from swarm.montecarlo import monte_carlo

    rows: list[dict[str, Any]] = []
    for name in filters:
        params = with_filter(base, name)
        for n in sizes:
            for target in TARGETS:
                times: dict[str, np.ndarray] = {}
                for mode in modes:
                    scenario = SwarmScenario(params=params, n_drones=n, mode=mode, target=target)
                    label = f"{name} N={n} {_label(target)} {mode}"
                    result = monte_carlo(
                        scenario, runs, base_seed=seed, workers=workers, progress=label if progress else False
                    )
                    s = result.summary()
                    times[mode] = result.times(declared_only=False)
                    censored = mean_ci(times[mode])
                    rows.append(
                        {
                            "filter": name,
                            "n_drones": n,
                            "target": _label(target),
                            "mode": mode,
                            "runs": s["runs"],
                            "mean_search_time": censored.mean,
                            "mean_search_time_ci95": [censored.low, censored.high],
                            "median_search_time": float(np.median(times[mode])),
                            "declared_rate": s["declared_rate"],
                            "declared_ci95": s["declared_ci95"],
                            "correct_rate": s["correct_rate"],
                            "correct_ci95": s["correct_ci95"],
                            **{key: s[key] for key in DECLARING_KEYS},
                        }
                    )
                if "independent" in times:
                    for row in rows[-len(modes) :]:
                        if row["mode"] != "independent":
                            ratio, low, high = paired_ratio_ci(times["independent"], times[row["mode"]])
                            row["over_independent"] = ratio
                            row["over_independent_ci95"] = [low, high]
    return {"runs": runs, "seed": seed, "params": base.to_dict(), "rows": rows}


def write_report(study: dict[str, Any], out: Path) -> None:
    """``teams.json``, ``TEAMS.md`` and ``frontier.png`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "teams.json").write_text(json.dumps(study, indent=1))
    rows = study["rows"]
    lines = [
        "# Team policies by target location",
        "",
        f"{study['runs']} runs per point, seeds {study['seed']} .. (the same in every mode); `swarm-search team-study` "
        "(envs/cli/teams.py). Mean search time over every run (a failure at t_max) with its 95 % interval; "
        "T_indep/T_mode with its paired bootstrap 95 % interval.",
        "",
    ]
    for name in dict.fromkeys(r["filter"] for r in rows):
        for n in dict.fromkeys(r["n_drones"] for r in rows if r["filter"] == name):
            part = [r for r in rows if r["filter"] == name and r["n_drones"] == n]
            lines += [
                f"## {name} filter, N = {n}",
                "",
                "| target | mode | mean T [95% CI] | median | T_indep/T_mode [95% CI] | declared % | correct % "
                "| declared from beyond 3a |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for r in part:
                lo, hi = r["mean_search_time_ci95"]
                ratio = "–"
                if "over_independent" in r:
                    low, high = r["over_independent_ci95"]
                    ratio = f"{r['over_independent']:.2f} [{low:.2f}, {high:.2f}]"
                beyond = r["declaring_distance_beyond_3a"]
                share = "–" if beyond is None or not math.isfinite(beyond) else f"{100 * beyond:.0f} %"
                lines.append(
                    f"| {r['target']} | {r['mode']} | {r['mean_search_time']:.1f} [{lo:.1f}, {hi:.1f}] | "
                    f"{r['median_search_time']:.1f} | {ratio} | {100 * r['declared_rate']:.1f} | "
                    f"{100 * r['correct_rate']:.1f} | {share} |"
                )
            worst = {
                mode: max((r for r in part if r["mode"] == mode), key=lambda r: r["mean_search_time"])
                for mode in dict.fromkeys(r["mode"] for r in part)
            }
            lines += [
                "",
                "Worst target per mode: "
                + "; ".join(f"{mode} {r['target']} {r['mean_search_time']:.1f}" for mode, r in worst.items())
                + ".",
                "",
            ]
    lines += ["![frontier](frontier.png)", ""]
    (out / "TEAMS.md").write_text("\n".join(lines))
    _plot(rows, out / "frontier.png")


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    from matplotlib.figure import Figure

    names = list(dict.fromkeys(r["filter"] for r in rows))
    fig = Figure(figsize=(5.2 * len(names), 4.6), layout="constrained")
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    by = {(r["filter"], r["mode"], r["n_drones"], r["target"]): r for r in rows}
    markers = {"independent": "o", "fusion": "s", "hybrid": "^", "portfolio": "D", "fusion+intent": "v", "limited": "x"}
    for ax, name in zip(axes, names, strict=True):
        for mode in dict.fromkeys(r["mode"] for r in rows):
            xs, ys, sizes = [], [], []
            for n in sorted({r["n_drones"] for r in rows}):
                central, drawn = by.get((name, mode, n, "(35, 60)")), by.get((name, mode, n, "random"))
                if central and drawn:
                    xs.append(central["mean_search_time"])
                    ys.append(drawn["mean_search_time"])
                    sizes.append(n)
            if xs:
                ax.plot(xs, ys, marker=markers.get(mode, "o"), label=mode)
                for x, y, n in zip(xs, ys, sizes, strict=True):
                    ax.annotate(f"N={n}", (x, y), fontsize=7, textcoords="offset points", xytext=(3, 3))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("mean search time, target (35, 60) (a.u.)")
        ax.set_ylabel("mean search time, random targets (a.u.)")
        ax.set_title(f"{name} filter: central against random targets (lower left is better)", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--filters", nargs="+", choices=tuple(FILTERS), default=list(FILTERS), help="(default: both)")
    parser.add_argument("--drones", nargs="+", type=COUNT, default=[2, 4, 8], help="team sizes (default: 2 4 8)")
    parser.add_argument("--modes", nargs="+", default=list(TEAM_MODES), help=f"(default: {' '.join(TEAM_MODES)})")
    add_study_options(parser, runs=300, out="team_study")


def check(args: argparse.Namespace) -> None:
    base = params_from_args(args)
    if base.b != 100:
        raise ValueError(f"--b={base.b}: the study's targets are docs/fusion_tail's, on the paper's 100 x 100 sea")
    for mode in args.modes:
        if mode not in MODES:
            raise ValueError(f"--modes: {mode!r} is unknown: use {', '.join(MODES)}")
    if base.declarers > min(args.drones):
        raise ValueError(f"--declarers={base.declarers}: must be at most the drones of a team ({min(args.drones)})")
    for name in args.filters:
        with_filter(base, name)
    check_output_dir("--out", args.out)


def run(args: argparse.Namespace) -> int:
    study = team_study(
        params_from_args(args),
        tuple(args.filters),
        tuple(args.drones),
        tuple(args.modes),
        args.runs,
        args.seed,
        worker_processes(args, args.runs),
        not args.no_progress,
    )
    write_report(study, Path(args.out))
    print((Path(args.out) / "TEAMS.md").read_text())
    return 0


TEAM_STUDY: Final = checked_command(
    "team-study",
    "team policies (independent, fusion, fusion+intent, hybrid, portfolio) by target location, under both filters",
    add_arguments,
    check,
    run,
    order=56,
)
