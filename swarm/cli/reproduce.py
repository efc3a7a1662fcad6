"""``swarm-search reproduce``: the paper's figures and numbers, and what the paper leaves open.

Writes into one folder: ``fig1_threat_map.png`` … ``fig5_policies.png``, ``fig6_phase_length.png``
(the ``p*`` sweep against the flux rule), ``REPORT.md`` (the tables) and ``results.json`` (every number
in the tables, with its runs and intervals).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from swarm.cli.plots import plot_comparison, plot_histogram, plot_phase_length, plot_run, plot_sweep, plot_threat_maps
from swarm.montecarlo import Executor, JSONObject, MonteCarloResult, Scenario, executor_session, monte_carlo
from swarm.params import PRESETS, ParamValue, SearchParams
from swarm.sensor import ScanReport
from swarm.stats import fit_ig_mixture, paired_difference_ci
from swarm.threatmap import ThreatMap
from swarm.world import PAPER_TARGET, World

PAPER = {"single_run": 555.0, "mean_search_time": 526.4, "declared_rate": 0.997, "runs": 1000}
"""The paper's numbers (section IV)."""

A_VALUES = (2.0, 3.0, 4.0, 5.0, 6.0)

OPEN_CHOICES: list[tuple[str, str, dict[str, ParamValue]]] = [
    ("filter Pfa", "λ/N_disc everywhere (`literal`)", PRESETS["literal"]),
    (
        "filter Pfa",
        "λ/N_disc, a detection's evidence capped at 3.4 nats (`--preset calibrated`)",
        PRESETS["calibrated"],
    ),
    ("filter Pfa", "λ inside the disc, λ/N_disc outside (`disc_tail`)", {"pfa_model": "disc_tail"}),
    ("filter Pfa", "3λ/N_disc inside, 0 outside (`disc_scaled`)", {"pfa_model": "disc_scaled"}),
    ("diffusion phase length", "geometric with mean n (`exponential`, eq. 6)", {"phase_length": "exponential"}),
    ("L0 in n = ln p*/ln(1-exp(-L0/a))", "the last flight's length (`last_flight`)", {"L0_rule": "last_flight"}),
]
"""Alternatives to the defaults of docs/design.md: (choice, alternative, parameter changes)."""

P_STAR_VALUES = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3)
"""``p*`` of the phase-length sweep (``n = ln p* / ln(1 - exp(-L0/a))``, eq. 13), at each ``a`` of
:data:`PHASE_A_VALUES`."""
P_STAR_SHORT = (0.4, 0.5, 0.6, 0.7, 0.8)
"""Larger ``p*`` swept beside them: phases of ``round(n)`` = 5 down to 1 scan (a = 3), where the sweep's
best lies (its mean falls towards the shortest phases)."""
PHASE_A_VALUES = (3.0, 4.0)
"""``a`` of the phase-length sweep and of the flux rule (``phase_length="flux"``, swarm/flux.py)."""


def figure1(params: SearchParams, path: Path) -> dict[str, float]:
    """Fig. 1: a static searcher at (70,12); a false detection at (70,11) in Z_2; Z_k empty otherwise."""
    searcher = (70, 12)
    tm = ThreatMap(params)
    empty = ScanReport(scan=np.zeros(0, dtype=np.int64), cells=np.zeros((0, 2), dtype=np.int64))
    false_alarm = ScanReport(scan=np.array([0]), cells=np.array([[70, 11]]))
    maps = [tm.p.copy()]
    tm.integrate(searcher, 1, empty)
    maps.append(tm.p.copy())
    after_k1 = float(tm.p[70, 11])
    tm.integrate(searcher, 1, false_alarm)
    maps.append(tm.p.copy())
    after_k2 = float(tm.p[70, 11])
    tm.integrate(searcher, 6, empty)
    maps.append(tm.p.copy())
    titles = ["(a) k = 0", "(b) k = 1, Z1 empty", "(c) k = 2, false alarm at (70,11)", "(d) k = 8"]
    plot_threat_maps(maps, titles, searcher, path)
    return {
        "P(70,11) k=1": after_k1,
        "P(70,11) k=2": after_k2,
        "P(70,11) k=8": float(tm.p[70, 11]),
        "P(searcher cell) k=1": float(maps[1][searcher]),
        "H k=8": tm.entropy(),
    }


def figure2(params: SearchParams, seed: int, path: Path) -> dict[str, float]:
    """Fig. 2: one run, target (35,60), random start (seed ``seed``)."""
    result = World(params, seed=seed, target=PAPER_TARGET, keep_maps=True).run()
    plot_run(result, params, path)
    return {"seed": seed, **result.row()}


def _stats(summary: JSONObject) -> JSONObject:
    keys = (
        "runs",
        "mean_search_time",
        "mean_search_time_ci95",
        "median_search_time",
        "p90_search_time",
        "declared_rate",
        "declared_ci95",
        "correct_rate",
        "correct_ci95",
        "within_one_rate",
        "failures",
        "mean_scans",
        "mean_flights",
        "mean_surface_moves",
        "runs_per_second",
    )
    return {k: summary[k] for k in keys}


def _row(label: str, s: JSONObject, *prefix: str) -> str:
    lo, hi = s["mean_search_time_ci95"]
    sl, sh = s["declared_ci95"]
    cl, ch = s["correct_ci95"]
    cells = [
        *prefix,
        label,
        f"{s['mean_search_time']:.1f} [{lo:.1f}, {hi:.1f}]",
        f"{s['median_search_time']:.1f}",
        f"{100 * s['declared_rate']:.1f} [{100 * sl:.1f}, {100 * sh:.1f}]",
        f"{100 * s['correct_rate']:.1f} [{100 * cl:.1f}, {100 * ch:.1f}]",
        str(s["runs"]),
    ]
    return "| " + " | ".join(cells) + " |"


_HEADER = "mean search time [95% CI] | median | declared % [Wilson 95%] | correct cell % [Wilson 95%] | runs |"


def reproduce(
    out: str | Path,
    runs: int = 1000,
    sweep_runs: int = 1000,
    infotaxis_runs: int = 300,
    base_seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
    params: SearchParams | None = None,
    phase_runs: int = 300,
    *,
    executor: str | Executor = "pool",
    address: str | None = None,
) -> Path:
    """Run the whole reproduction into ``out``; returns the path of ``REPORT.md``.

    ``phase_runs``: missions per point of the phase-length study (the p* sweep and the flux rule at two
    values of ``a``: 26 points, the flux rule's the slowest). ``executor`` and ``address``: where the runs
    run (:func:`~swarm.montecarlo.executor_session`; Ray starts or is connected to once for the whole study).
    """
    with executor_session(executor, address) as session:
        return _reproduce(
            out, runs, sweep_runs, infotaxis_runs, base_seed, workers, progress, params, phase_runs, session
        )


def _reproduce(
    out: str | Path,
    runs: int,
    sweep_runs: int,
    infotaxis_runs: int,
    base_seed: int,
    workers: int | None,
    progress: bool,
    params: SearchParams | None,
    phase_runs: int,
    executor: Executor,
) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = params or SearchParams()
    started = time.perf_counter()
    timings: dict[str, float] = {}
    done: dict[tuple[SearchParams, str, str, int], MonteCarloResult] = {}

    def mc(
        label: str, n: int, params: SearchParams = base, policy: str = "intermittent", **kw: Any
    ) -> MonteCarloResult:
        # a configuration asked for twice (e.g. p* = 0.05 at a = 3 is the main run) runs once
        key = (params, policy, json.dumps(kw, sort_keys=True), n)
        if key in done:
            return done[key]
        t0 = time.perf_counter()
        scenario = Scenario(params=params, policy=policy, policy_kwargs=kw, target=PAPER_TARGET)
        result = monte_carlo(
            scenario, n, base_seed=base_seed, workers=workers, progress=label if progress else False, executor=executor
        )
        timings[label] = time.perf_counter() - t0
        done[key] = result
        return result

    results: JSONObject = {"paper": PAPER, "params": base.to_dict(), "base_seed": base_seed}
    results["figure1"] = figure1(base, out / "fig1_threat_map.png")
    results["figure2"] = figure2(base, base_seed, out / "fig2_single_run.png")

    main = mc("a=3", runs)
    main_summary = main.summary()
    times = main.times()
    mixture = fit_ig_mixture(times)
    results["figure3"] = {**_stats(main_summary), "ig_mixture": mixture.__dict__}
    caption = (
        f"{main_summary['runs']} runs, a = 3: mean {main_summary['mean_search_time']:.1f}, "
        f"declared {100 * main_summary['declared_rate']:.1f}%, "
        f"{main_summary['failures']['timeout']} timeouts, {main_summary['failures']['wrong_cell']} wrong cells"
    )
    plot_histogram(times, mixture, caption, out / "fig3_histogram.png")

    sweep: dict[float, JSONObject] = {}
    for a in A_VALUES:
        sweep[a] = main_summary if a == base.a else mc(f"a={a:g}", sweep_runs, base.with_(a=a)).summary()
    results["figure4"] = {f"{a:g}": _stats(s) for a, s in sweep.items()}
    plot_sweep(
        A_VALUES,
        [(s["mean_search_time"], *s["mean_search_time_ci95"]) for s in sweep.values()],
        [s["declared_rate"] for s in sweep.values()],
        out / "fig4_search_time_vs_a.png",
    )

    baselines: dict[str, tuple[str, Callable[[], MonteCarloResult] | None]] = {
        "intermittent information-driven (paper)": ("intermittent", None),
        "pure infotaxis (8 neighbours)": ("infotaxis", lambda: mc("infotaxis", infotaxis_runs, policy="infotaxis")),
        "random intermittent (Bénichou)": ("random", lambda: mc("random", sweep_runs, policy="random")),
        "Lévy walk (μ = 2)": ("levy", lambda: mc("levy", sweep_runs, policy="levy")),
        "parallel sweep (lanes 2γa)": ("sweep", lambda: mc("sweep", sweep_runs, policy="sweep")),
    }
    policy_summaries = {
        name: main_summary if make is None else make().summary() for name, (_, make) in baselines.items()
    }
    results["policies"] = {name: _stats(s) for name, s in policy_summaries.items()}
    plot_comparison(
        [baselines[name][0] for name in policy_summaries],
        [(s["mean_search_time"], *s["mean_search_time_ci95"]) for s in policy_summaries.values()],
        [s["declared_rate"] for s in policy_summaries.values()],
        out / "fig5_policies.png",
    )

    alternatives = []
    for choice, label, changes in OPEN_CHOICES:
        s = mc(label, sweep_runs, base.with_(**changes)).summary()
        alternatives.append((choice, label, changes, s))
    results["open_choices"] = [
        {"choice": c, "alternative": label, "changes": ch, **_stats(s)} for c, label, ch, s in alternatives
    ]
    phases = phase_length_study(mc, base, phase_runs)
    results["phase_length"] = phases
    p_values = [*P_STAR_VALUES, *P_STAR_SHORT]
    plot_phase_length(
        p_values,
        [
            (
                float(a),
                [(s["mean_search_time"], *s["mean_search_time_ci95"]) for s in study["fixed"].values()],
                [s["declared_rate"] for s in study["fixed"].values()],
                (study["flux"]["mean_search_time"], *study["flux"]["mean_search_time_ci95"]),
                study["flux"]["declared_rate"],
            )
            for a, study in phases.items()
        ],
        out / "fig6_phase_length.png",
    )
    results["timings_seconds"] = {**timings, "total": time.perf_counter() - started}
    (out / "results.json").write_text(json.dumps(results, indent=2, default=float) + "\n")
    report = out / "REPORT.md"
    report.write_text(_report(results, main_summary, sweep, policy_summaries, alternatives, base))
    return report


def _report(
    results: JSONObject,
    main: JSONObject,
    sweep: dict[float, JSONObject],
    policies: dict[str, JSONObject],
    alternatives: list[tuple[str, str, dict[str, ParamValue], JSONObject]],
    params: SearchParams,
) -> str:
    f1, f2, phases = results["figure1"], results["figure2"], results["phase_length"]
    lo, hi = main["mean_search_time_ci95"]
    sl, sh = main["declared_ci95"]
    mix = results["figure3"]["ig_mixture"]
    lines = [
        "# Reproduction of Ristic & Skvortsov, *Intermittent Information-Driven Search*",
        "",
        f"Base seed {results['base_seed']}; run i uses seed base + i for every configuration (common random "
        f"numbers). Target (35,60), random start, a = {params.a:g}, b = {params.b}, the paper's parameters "
        "elsewhere. Intervals: 95 % (normal for means, Wilson for rates).",
        "",
        "## The paper's numbers beside ours",
        "",
        "| quantity | paper | this reproduction |",
        "|---|---|---|",
        f"| single run, target (35,60), random start (Fig. 2) | 555 | {f2['search_time']:.1f} "
        f"(seed {f2['seed']}, {'correct' if f2['correct'] else 'wrong'} cell) |",
        f"| mean search time of the runs that declared (Fig. 3) | 526.4 | "
        f"{main['mean_search_time']:.1f} [{lo:.1f}, {hi:.1f}] |",
        f"| declared rate (the paper's success rate) | 99.7 % (997 / 1000) | {100 * main['declared_rate']:.1f} % "
        f"[{100 * sl:.1f}, {100 * sh:.1f}] ({round(main['declared_rate'] * main['runs'])} / {main['runs']}) |",
        f"| correct cell | (not given) | {100 * main['correct_rate']:.1f} % |",
        f"| declared rate for every a in 2..6 (Fig. 4) | above 99.5 % | lowest "
        f"{100 * min(s['declared_rate'] for s in sweep.values()):.1f} % |",
        f"| pure infotaxis | trapped, never ends | {_infotaxis_verdict(policies)} |",
        "",
        "## Fig. 1: threat map of a static searcher at (70,12)",
        "",
        "![Fig. 1](fig1_threat_map.png)",
        "",
        f"P at the false-alarm cell (70,11): {f1['P(70,11) k=1']:.4f} after Z1 (empty), "
        f"{f1['P(70,11) k=2']:.4f} after Z2 (the false alarm), {f1['P(70,11) k=8']:.2e} after Z8. "
        f"P at the searcher's cell after Z1: {f1['P(searcher cell) k=1']:.2e}.",
        "",
        "## Fig. 2: one run",
        "",
        "![Fig. 2](fig2_single_run.png)",
        "",
        f"Search time {f2['search_time']:.1f} a.u. ({f2['scans']} scans, {f2['flights']} flights, "
        f"{f2['surface_moves']} surface moves); the paper's run took 555 a.u.",
        "",
        "## Fig. 3: search times at a = 3",
        "",
        "![Fig. 3](fig3_histogram.png)",
        "",
        f"Two-component inverse-Gaussian mixture (EM): weights {mix['weights'][0]:.2f} / {mix['weights'][1]:.2f}, "
        f"means {mix['mus'][0]:.0f} / {mix['mus'][1]:.0f} a.u., shapes λ {mix['lams'][0]:.0f} / {mix['lams'][1]:.0f}. "
        f"Median {main['median_search_time']:.1f}, p90 {main['p90_search_time']:.1f}.",
        "",
        "## Fig. 4: search time versus a",
        "",
        "![Fig. 4](fig4_search_time_vs_a.png)",
        "",
        "| a | " + _HEADER,
        "|---|---|---|---|---|---|",
        *(_row(f"{a:g}", s) for a, s in sweep.items()),
        "",
        "## Policies at a = 3",
        "",
        "![Policies](fig5_policies.png)",
        "",
        "| policy | " + _HEADER,
        "|---|---|---|---|---|---|",
        *(_row(name, s) for name, s in policies.items()),
        "",
        "## What the paper leaves open",
        "",
        "The first row is our default (docs/design.md §3.4); each other row changes one choice.",
        "",
        "| choice | setting | " + _HEADER,
        "|---|---|---|---|---|---|---|",
        _row("default: λ inside the 3a disc, 0 outside; fixed n = round(15.4); L0 = γa", main, "(all)"),
        *(_row(label, s, choice) for choice, label, _, s in alternatives),
        "",
        "Fixed by docs/design.md and not varied here: true-detection noise σ_r = 0.1 cell, σ_φ = 0.002 rad; "
        "filter clamp 1e-12; update window 10a, gain window 8a; candidates off the grid are redrawn.",
        "",
        *_phase_length_report(phases),
        "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in results["timings_seconds"].items()),
        "",
    ]
    return "\n".join(lines)


def _infotaxis_verdict(policies: dict[str, JSONObject]) -> str:
    s = next(v for k, v in policies.items() if "infotaxis" in k)
    trapped = s["failures"]["timeout"]
    return (
        f"{trapped} of {s['runs']} runs time out at t_max; declared {100 * s['declared_rate']:.1f} %, "
        f"mean of the runs that declared {s['mean_search_time']:.1f}"
    )


MonteCarlo = Callable[..., MonteCarloResult]
"""``mc(label, runs, params)``: :func:`reproduce`'s Monte Carlo of the paper's strategy (seeds base .. base+runs-1)."""


def _scans_per_stay(result: MonteCarloResult) -> float:
    """Scans per stay at a cell: all scans over all arrivals (flights, surface moves, and the start)."""
    scans = sum(r["scans"] for r in result.rows)
    stays = sum(r["flights"] + r["surface_moves"] + 1 for r in result.rows)
    return scans / stays


def mean_or_inf(result: MonteCarloResult) -> float:
    """Mean search time of the runs that declared; infinite without one (never the best)."""
    value = float(result.summary()["mean_search_time"])
    return value if math.isfinite(value) else math.inf


def paired_difference(x: MonteCarloResult, y: MonteCarloResult) -> JSONObject:
    """Search time of ``x`` minus that of ``y``, run by run (the same seeds), over the runs both declared:
    mean with its 95 % interval."""
    if [r["seed"] for r in x.rows] != [r["seed"] for r in y.rows]:
        raise ValueError("paired_difference needs the same seeds in the same order")
    both = [(a["search_time"], b["search_time"]) for a, b in zip(x.rows, y.rows) if a["declared"] and b["declared"]]
    ci = paired_difference_ci([t for t, _ in both], [t for _, t in both])
    return {"mean": ci.mean, "ci95": [ci.low, ci.high], "pairs": ci.n, "runs": len(x.rows)}


def phase_length_study(mc: MonteCarlo, base: SearchParams, runs: int) -> JSONObject:
    """The ``p*`` sweep (fixed phases of ``round(n)`` scans) and the flux rule, on the same seeds, per ``a``.

    Per ``a`` of :data:`PHASE_A_VALUES`: the statistics of each ``p*`` (``fixed``), of the flux rule
    (``flux``), the best ``p*`` of :data:`P_STAR_VALUES` and of all the ``p*`` by mean search time, and the
    paired difference flux − best (``paired``, ``paired_all``).
    """
    study: JSONObject = {}
    for a in PHASE_A_VALUES:
        fixed = {
            p: mc(f"p*={p:g}, a={a:g}", runs, base.with_(a=a, p_star=p, phase_length="fixed"))
            for p in (*P_STAR_VALUES, *P_STAR_SHORT)
        }
        flux = mc(f"flux, a={a:g}", runs, base.with_(a=a, phase_length="flux"))

        means = {p: mean_or_inf(r) for p, r in fixed.items()}
        best = min(P_STAR_VALUES, key=means.__getitem__)
        best_all = min(means, key=means.__getitem__)
        study[f"{a:g}"] = {
            "fixed": {
                f"{p:g}": {
                    **_stats(r.summary()),
                    "n": base.with_(a=a, p_star=p).n,
                    "scans_per_stay": _scans_per_stay(r),
                }
                for p, r in fixed.items()
            },
            "flux": {**_stats(flux.summary()), "scans_per_stay": _scans_per_stay(flux)},
            "best_p_star": best,
            "paired": paired_difference(flux, fixed[best]),
            "best_p_star_all": best_all,
            "paired_all": paired_difference(flux, fixed[best_all]),
        }
    return study


def _phase_length_report(phases: JSONObject) -> list[str]:
    lines = [
        "## Ending a phase by information-gain flux",
        "",
        "![Phase length](fig6_phase_length.png)",
        "",
        "Fixed phases of round(n) scans, n = ln p*/ln(1-exp(-L0/a)) (eq. 13), against the flux rule "
        '(`phase_length="flux"`, swarm/flux.py: scan again while the next scan\'s eq. (4) gain per τ0 is at '
        "least the best rate G(k)/(T_f + kτ0) of relocating to the cell eq. (4) picks; no p*). Same seeds "
        "for every row. p* above 0.3 are beyond the issue's sweep: the mean keeps falling towards phases of "
        "one scan.",
        "",
        "| a | setting | n | scans per stay | " + _HEADER,
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for a, study in phases.items():
        for p, s in study["fixed"].items():
            lines.append(_row(f"{s['scans_per_stay']:.2f}", s, a, f"fixed, p* = {p}", f"{s['n']:.2f}"))
        flux = study["flux"]
        lines.append(_row(f"{flux['scans_per_stay']:.2f}", flux, a, "**flux** (no p*)", "–"))
    lines += [
        "",
        "Paired difference of the search times, flux − best fixed p* (the same seeds, runs both declared; "
        "mean [95 % CI]; negative: the flux rule is faster):",
        "",
        "| a | against | p* | flux − fixed [95% CI] | pairs |",
        "|---|---|---|---|---|",
    ]
    for a, study in phases.items():
        for which, p, d in (
            ("best p* of 0.005–0.3", study["best_p_star"], study["paired"]),
            ("best p* of all", study["best_p_star_all"], study["paired_all"]),
        ):
            lo, hi = d["ci95"]
            difference = f"{d['mean']:+.1f} [{lo:+.1f}, {hi:+.1f}]"
            lines.append(f"| {a} | {which} | {p:g} | {difference} | {d['pairs']} / {d['runs']} |")
    lines.append("")
    return lines
