"""``swarm-search phase-study``: how long a diffusion phase should be, under the paper's filter and the exact one.

Per filter and per ``a``: fixed phases of ``round(n(p*))`` scans for ``p*`` from 0.005 to 0.95 (points giving
the same number of scans are one mission set, run once), the marginal-value rule (``phase_length="mvt"``,
swarm/mvt.py) and the flux rule (``phase_length="flux"``, swarm/flux.py; the paper's per-cell filters only),
all on the same seeds. Each rule is compared with the best fixed phase, run by run: the ratio of the mean search
times with the 95 % interval of the paired difference over the best's mean. Writes ``study.json``, ``STUDY.md``
and ``phase_study.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from swarm.cli.commands import Targets, add_study_options, checked_command, target, worker_processes
from swarm.cli.options import check_output_dir, check_targets, params_from_args
from swarm.mvt import phase_scans
from swarm.params import FILTERS, SearchParams, with_filter
from swarm.world import PAPER_TARGET

if TYPE_CHECKING:
    from swarm.montecarlo import JSONObject

P_STARS: Final = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)
"""The ``p*`` of the sweep."""
A_VALUES: Final = (2.0, 3.0, 4.0, 5.0, 6.0)


def _stats(summary: JSONObject) -> JSONObject:
    keys = ("mean_search_time", "mean_search_time_ci95", "median_search_time", "declared_rate", "declared_ci95")
    return {k: summary[k] for k in keys}


def _against(rule: Any, best: Any) -> JSONObject:
    """``rule``'s mean search time over ``best``'s, with the 95 % interval of their paired difference over the
    best's mean (the runs both declared)."""
    from swarm.cli.reproduce import paired_difference

    difference = paired_difference(rule, best)
    mean = float(best.summary()["mean_search_time"])
    low, high = difference["ci95"]
    return {
        "ratio": 1.0 + difference["mean"] / mean,
        "ratio_ci95": [1.0 + low / mean, 1.0 + high / mean],
        "paired_difference": difference,
    }


def phase_study(
    base: SearchParams,
    filters: tuple[str, ...],
    a_values: tuple[float, ...],
    runs: int,
    seed: int,
    workers: int,
    progress: bool,
    where: Targets = PAPER_TARGET,
) -> JSONObject:
    """The study's numbers (the module's docstring), as JSON; ``where`` is the target (None: drawn per run)."""
    from swarm.cli.reproduce import mean_or_inf
    from swarm.montecarlo import Scenario, monte_carlo

    def mc(label: str, params: SearchParams) -> Any:
        scenario = Scenario(params=params, target=where)
        return monte_carlo(scenario, runs, base_seed=seed, workers=workers, progress=label if progress else False)

    study: JSONObject = {"runs": runs, "seed": seed, "target": "random" if where is None else where, "filters": {}}
    for name in filters:
        by_a: JSONObject = {}
        for a in a_values:
            params = with_filter(base, name, a=a)
            by_scans: dict[int, Any] = {}
            fixed: JSONObject = {}
            for p_star in P_STARS:
                point = params.with_(p_star=p_star, phase_length="fixed")
                scans = phase_scans(point)
                if scans not in by_scans:
                    by_scans[scans] = mc(f"{name} a={a:g} p*={p_star:g} ({scans} scans)", point)
                fixed[f"{p_star:g}"] = {"scans": scans, **_stats(by_scans[scans].summary())}
            best_scans = min(by_scans, key=lambda k: mean_or_inf(by_scans[k]))
            best = by_scans[best_scans]
            rules: JSONObject = {}
            mvt_params = params.with_(phase_length="mvt")
            mvt = mc(f"{name} a={a:g} mvt", mvt_params)
            rules["mvt"] = {"scans": phase_scans(mvt_params), **_stats(mvt.summary()), **_against(mvt, best)}
            if not params.one_target_posterior:
                flux = mc(f"{name} a={a:g} flux", params.with_(phase_length="flux"))
                rules["flux"] = {**_stats(flux.summary()), **_against(flux, best)}
            by_a[f"{a:g}"] = {
                "fixed": fixed,
                "best_scans": best_scans,
                "best_p_stars": [k for k, v in fixed.items() if v["scans"] == best_scans],
                "best": _stats(best.summary()),
                "rules": rules,
            }
        study["filters"][name] = by_a
    return study


def write_report(study: JSONObject, out: Path) -> None:
    """``study.json``, ``STUDY.md`` and ``phase_study.png`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "study.json").write_text(json.dumps(study, indent=1))
    lines = [
        "# Phase length: fixed p*, the marginal-value rule and the flux rule",
        "",
        f"{study['runs']} runs per point, seeds {study['seed']} .., target {study['target']}; "
        "`swarm-search phase-study` (swarm/cli/phase.py). Ratio: the rule's mean search time over the best "
        "fixed phase's, with the 95 % interval of the paired difference over the best's mean.",
        "",
        "| filter | a | best fixed (scans; p*) | its mean [95% CI] | rule | scans | rule's mean [95% CI] "
        "| ratio [95% CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, by_a in study["filters"].items():
        for a, row in by_a.items():
            best = row["best"]
            lo, hi = best["mean_search_time_ci95"]
            best_text = f"{row['best_scans']}; {', '.join(row['best_p_stars'])}"
            for rule, r in row["rules"].items():
                rlo, rhi = r["mean_search_time_ci95"]
                qlo, qhi = r["ratio_ci95"]
                lines.append(
                    f"| {name} | {a} | {best_text} | {best['mean_search_time']:.1f} [{lo:.1f}, {hi:.1f}] | {rule} | "
                    f"{r.get('scans', 'per scan')} | {r['mean_search_time']:.1f} [{rlo:.1f}, {rhi:.1f}] | "
                    f"{r['ratio']:.3f} [{qlo:.3f}, {qhi:.3f}] |"
                )
    lines += ["", "![phase study](phase_study.png)", ""]
    (out / "STUDY.md").write_text("\n".join(lines))
    _plot(study, out / "phase_study.png")


def _plot(study: JSONObject, path: Path) -> None:
    from matplotlib.figure import Figure

    names = list(study["filters"])
    fig = Figure(figsize=(5.2 * len(names), 4.4), layout="constrained")
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names, strict=True):
        for a, row in study["filters"][name].items():
            points = sorted((float(p), v) for p, v in row["fixed"].items())
            x = [p for p, _ in points]
            mean = [v["mean_search_time"] for _, v in points]
            line = ax.plot(x, mean, "o-", ms=3, label=f"a = {a}")[0]
            mvt = row["rules"]["mvt"]
            ax.axhline(mvt["mean_search_time"], color=line.get_color(), ls="--", lw=1)
            if "flux" in row["rules"]:
                ax.axhline(row["rules"]["flux"]["mean_search_time"], color=line.get_color(), ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("p* (log scale)")
        ax.set_ylabel("mean search time of the runs that declared (a.u.)")
        ax.set_title(f"{name} filter: fixed p* (points), mvt (dashed), flux (dotted)", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--filters", nargs="+", choices=tuple(FILTERS), default=list(FILTERS), help="(default: both)")
    parser.add_argument(
        "--a-values", nargs="+", type=float, default=list(A_VALUES), help="the a of the sweep (default: 2 3 4 5 6)"
    )
    parser.add_argument(
        "--target", type=target, default=PAPER_TARGET, help="target cell X,Y or 'random' (default: the paper's 35,60)"
    )
    add_study_options(parser, runs=300, out="phase_study")


def check(args: argparse.Namespace) -> None:
    base = params_from_args(args)
    for a in args.a_values:
        if not math.isfinite(a) or a <= 0:
            raise ValueError(f"--a-values: {a:g} is out of range: every a must be a finite number > 0")
        for name in args.filters:
            try:
                params = with_filter(base, name, a=a)
            except ValueError as error:
                raise ValueError(f"--a-values: {a:g}: {error}") from None
            check_targets(args.target, params)
    check_output_dir("--out", args.out)


def run(args: argparse.Namespace) -> int:
    study = phase_study(
        params_from_args(args),
        tuple(args.filters),
        tuple(args.a_values),
        args.runs,
        args.seed,
        worker_processes(args, args.runs),
        not args.no_progress,
        args.target,
    )
    write_report(study, Path(args.out))
    print((Path(args.out) / "STUDY.md").read_text())
    return 0


PHASE_STUDY: Final = checked_command(
    "phase-study",
    "phase length: a p* sweep, the marginal-value and flux rules, under the paper's filter and the exact one",
    add_arguments,
    check,
    run,
    order=38,
)
