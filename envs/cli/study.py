"""``swarm-search study``: the experiments beyond the paper of a moving target and of several targets.

- **moving**: the true target diffuses with ``D`` (cells²/a.u.); the search with the paper's static filter
  (``filter_D = 0``), with the prediction step at the true ``D`` (``matched``), and with a mismatched one
  (``half``: ``D/2``, ``double``: ``2D``). Run ``i`` of every filter at one ``D`` has seed ``base + i``: the
  same start, walk of the target and sensor streams (common random numbers), so that the filters are
  compared pair by pair.
- **targets**: ``K`` static targets, for one drone and for a team of fused drones (mode ``fusion`` of
  :mod:`envs.cli.experiments`): the time to the k-th target found, all found and correct, false declarations.

Search times are reported over the runs that declared (the paper's measure) and, since a filter that fails
more often leaves out its hardest runs from that mean, also over every run with a failure counted as
``t_max`` (the *censored* mean), paired against the static filter's on the same seeds.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from envs.cli.experiments import DECLARING_KEYS, SwarmScenario, declaring_caption, declaring_cell, declaring_header
from swarm.montecarlo import Executor, JSONObject, MonteCarloResult, RunSpec, Scenario, executor_session, monte_carlo
from swarm.params import SearchParams
from swarm.stats import mean_ci, paired_difference_ci, wilson

D_VALUES: tuple[float, ...] = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2)
"""The target's diffusion coefficients of the moving study (cells²/a.u.)."""
FILTERS: dict[str, float] = {"static": 0.0, "matched": 1.0, "half": 0.5, "double": 2.0}
"""The moving study's filters: ``filter_D`` as a multiple of the target's ``D``."""
TARGET_COUNTS: tuple[int, ...] = (1, 2, 3, 5)
"""The numbers of targets of the targets study."""
TEAM: int = 8
"""The fused team of the targets study."""
EXPERIMENTS: tuple[str, ...] = ("moving", "targets")


@dataclass(frozen=True)
class StudySettings:
    """What every Monte Carlo of a study shares."""

    runs: int = 200
    params: SearchParams = field(default_factory=SearchParams)
    base_seed: int = 0
    workers: int | None = None
    progress: bool = True


def _outcome(result: MonteCarloResult) -> JSONObject:
    """The numbers of one Monte Carlo a study's rows carry."""
    s = result.summary()
    censored = mean_ci(result.times(declared_only=False))
    return {
        "runs": s["runs"],
        "declared_rate": s["declared_rate"],
        "declared_ci95": s["declared_ci95"],
        "correct_rate": s["correct_rate"],
        "correct_ci95": s["correct_ci95"],
        "mean_search_time": s["mean_search_time"],
        "mean_search_time_ci95": s["mean_search_time_ci95"],
        "median_search_time": s["median_search_time"],
        "censored_mean_time": censored.mean,
        "censored_mean_time_ci95": [censored.low, censored.high],
        **{key: s[key] for key in DECLARING_KEYS},
        "runs_per_second": s["runs_per_second"],
    }


def _run(spec: RunSpec, settings: StudySettings, label: str, executor: Executor) -> MonteCarloResult:
    return monte_carlo(
        spec,
        settings.runs,
        settings.base_seed,
        settings.workers,
        label if settings.progress else False,
        executor=executor,
    )


def moving_study(
    out: str | Path,
    settings: StudySettings,
    d_values: Sequence[float] = D_VALUES,
    filters: Sequence[str] = tuple(FILTERS),
    *,
    executor: str | Executor = "pool",
) -> list[JSONObject]:
    """Success and search time against the target's ``D`` for each filter; writes moving.json/.md/.png.

    Each row also has the paired difference of its censored times minus the static filter's (seconds of
    search saved when negative), with its 95 % interval. ``breakdown_D`` in moving.json is the least ``D``
    at which the static filter's declared rate is below the matched filter's with disjoint Wilson intervals.
    """
    unknown = [name for name in filters if name not in FILTERS]
    if unknown:
        raise ValueError(f"filters={unknown!r} are unknown: use {', '.join(FILTERS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[JSONObject] = []
    with executor_session(executor) as session:
        for d in d_values:
            static_times: np.ndarray | None = None
            done: dict[float, MonteCarloResult] = {}
            for name in ("static", *[f for f in filters if f != "static"]):
                filter_d = FILTERS[name] * d
                params = settings.params.with_(target_D=d, filter_D=filter_d)
                # at D = 0 every filter is the static one: the same missions
                result = done.get(filter_d) or _run(Scenario(params=params), settings, f"D={d:g} {name}", session)
                done[filter_d] = result
                times = result.times(declared_only=False)
                if name == "static":
                    static_times = times
                if name not in filters or (d == 0 and name != "static"):  # at D = 0 all are the static filter
                    continue
                row: JSONObject = {"target_D": d, "filter": name, "filter_D": filter_d, **_outcome(result)}
                if name != "static" and static_times is not None:
                    diff = paired_difference_ci(times, static_times)
                    row["censored_minus_static"] = diff.mean
                    row["censored_minus_static_ci95"] = [diff.low, diff.high]
                rows.append(row)
    breakdown = _breakdown(rows)
    summary = {"rows": rows, "breakdown_D": breakdown, "params": settings.params.to_dict()}
    (out / "moving.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "moving.md").write_text(_moving_table(rows, settings, breakdown))
    _plot_moving(rows, out / "moving.png")
    return rows


def _breakdown(rows: list[JSONObject]) -> float | None:
    """The least ``D`` at which the static filter's Wilson interval of the declared rate lies below the matched
    one's."""
    for d in sorted({row["target_D"] for row in rows}):
        at = {row["filter"]: row for row in rows if row["target_D"] == d}
        if "static" in at and "matched" in at and at["static"]["declared_ci95"][1] < at["matched"]["declared_ci95"][0]:
            return float(d)
    return None


def targets_study(
    out: str | Path,
    settings: StudySettings,
    counts: Sequence[int] = TARGET_COUNTS,
    teams: Sequence[int] = (1, TEAM),
    *,
    executor: str | Executor = "pool",
) -> list[JSONObject]:
    """``K`` targets for one drone and fused teams; writes targets.json/.md/.png."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[JSONObject] = []
    with executor_session(executor) as session:
        for n in teams:
            for k in counts:
                params = settings.params.with_(targets=k)
                spec: RunSpec = Scenario(params=params) if n == 1 else SwarmScenario(params=params, n_drones=n)
                result = _run(spec, settings, f"K={k} N={n}", session)
                summary = result.summary()
                per_target = summary.get("time_to_kth_target") or [
                    {
                        "k": 1,
                        "found_rate": summary["correct_rate"],
                        "mean_time": summary["mean_search_time"],
                        "mean_time_ci95": summary["mean_search_time_ci95"],
                    }
                ]
                false = mean_ci(np.array([r.get("false_declarations", 0) for r in result.rows], dtype=np.float64))
                all_found = sum(int(r["correct"]) for r in result.rows)
                rows.append(
                    {
                        "targets": k,
                        "n_drones": n,
                        "mode": "single" if n == 1 else "fusion",
                        **_outcome(result),
                        "all_found_rate": all_found / len(result.rows),
                        "all_found_ci95": list(wilson(all_found, len(result.rows))),
                        "time_to_kth_target": per_target,
                        "false_declarations_per_run": false.mean,
                        "false_declarations_per_run_ci95": [false.low, false.high],
                    }
                )
    (out / "targets.json").write_text(json.dumps({"rows": rows, "params": settings.params.to_dict()}, indent=2) + "\n")
    (out / "targets.md").write_text(_targets_table(rows, settings))
    _plot_targets(rows, out / "targets.png")
    return rows


def _ci(values: Sequence[float], digits: int = 1, scale: float = 1.0) -> str:
    low, high = values
    return f"[{scale * low:.{digits}f}, {scale * high:.{digits}f}]"


def _moving_table(rows: list[JSONObject], settings: StudySettings, breakdown: float | None) -> str:
    p = settings.params
    lines = [
        f"A diffusing target at a = {p.a:g}, b = {p.b}, t_max = {p.t_max:g}, random targets and starts, "
        f"{settings.runs} runs per point (seeds {settings.base_seed}..{settings.base_seed + settings.runs - 1}, "
        "the same for every filter). Mean search time over the runs that declared; censored: over every run, "
        "a failure counted as t_max; Δ censored: this filter's minus the static filter's, paired by seed. "
        f"Static filter's breakdown (declared rate below the matched filter's, Wilson intervals disjoint): "
        f"{'none in the sweep' if breakdown is None else f'D = {breakdown:g}'}. {declaring_caption(p)}",
        "",
        "| D | filter | filter D | declared % [95%] | correct % | mean time [95%] | median | censored mean [95%] "
        f"| Δ censored vs static [95%] | {declaring_header(p)} |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        delta = "–"
        if "censored_minus_static" in r:
            delta = f"{r['censored_minus_static']:.0f} {_ci(r['censored_minus_static_ci95'], 0)}"
        lines.append(
            f"| {r['target_D']:g} | {r['filter']} | {r['filter_D']:g} | {100 * r['declared_rate']:.1f} "
            f"{_ci(r['declared_ci95'], 1, 100)} | {100 * r['correct_rate']:.1f} | {r['mean_search_time']:.0f} "
            f"{_ci(r['mean_search_time_ci95'], 0)} | {r['median_search_time']:.0f} | {r['censored_mean_time']:.0f} "
            f"{_ci(r['censored_mean_time_ci95'], 0)} | {delta} | {declaring_cell(r)} |"
        )
    return "\n".join(lines) + "\n"


def _targets_table(rows: list[JSONObject], settings: StudySettings) -> str:
    p = settings.params
    lines = [
        f"K static targets at a = {p.a:g}, b = {p.b}, t_max = {p.t_max:g}, random targets and starts, "
        f"{settings.runs} runs per point. The mission ends at the K-th declaration; all found: every declaration "
        "found a target; time to the k-th target over the runs that found k. "
        f"{declaring_caption(p)}",
        "",
        "| K | drones | all found % [95%] | declared % | time to all K [95%] | time to each k | "
        f"false declarations / run | {declaring_header(p)} |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        each = ", ".join(f"{t['mean_time']:.0f}" for t in r["time_to_kth_target"])
        lines.append(
            f"| {r['targets']} | {r['n_drones']} ({r['mode']}) | {100 * r['all_found_rate']:.1f} "
            f"{_ci(r['all_found_ci95'], 1, 100)} | {100 * r['declared_rate']:.1f} | {r['mean_search_time']:.0f} "
            f"{_ci(r['mean_search_time_ci95'], 0)} | {each} | {r['false_declarations_per_run']:.3f} "
            f"| {declaring_cell(r)} |"
        )
    return "\n".join(lines) + "\n"


def _errorbar(ax: Any, x: np.ndarray, rows: list[JSONObject], key: str, scale: float = 1.0, **style: Any) -> None:
    y = scale * np.array([r[key] for r in rows], dtype=np.float64)
    ci = scale * np.array([r[f"{key.removesuffix('_rate')}_ci95"] for r in rows], dtype=np.float64)
    ax.errorbar(x, y, yerr=[y - ci[:, 0], ci[:, 1] - y], marker="o", capsize=3, **style)


def _plot_moving(rows: list[JSONObject], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4.2), layout="constrained")
    ax_s, ax_t, ax_c = fig.subplots(1, 3)
    for name in dict.fromkeys(r["filter"] for r in rows):
        mine = [r for r in rows if r["filter"] == name]
        # D = 0 on a log axis: drawn at a tenth of the least positive D
        positive = [r["target_D"] for r in rows if r["target_D"] > 0]
        floor = min(positive) / 10 if positive else 1e-3
        x = np.array([r["target_D"] or floor for r in mine])
        _errorbar(ax_s, x, mine, "declared_rate", 100.0, label=name)
        _errorbar(ax_t, x, mine, "mean_search_time", label=name)
        _errorbar(ax_c, x, mine, "censored_mean_time", label=name)
    for ax, label in (
        (ax_s, "declared % (Wilson 95%)"),
        (ax_t, "mean search time, declared runs (95% CI)"),
        (ax_c, "censored mean time, failures at t_max (95% CI)"),
    ):
        ax.set_xscale("log")
        ax.set_xlabel("target D (cells²/a.u.; D = 0 drawn at the left)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def _plot_targets(rows: list[JSONObject], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14, 4.2), layout="constrained")
    ax_t, ax_k, ax_s = fig.subplots(1, 3)
    most = max(r["targets"] for r in rows)
    for n in dict.fromkeys(r["n_drones"] for r in rows):
        mine = [r for r in rows if r["n_drones"] == n]
        k = np.array([r["targets"] for r in mine], dtype=np.float64)
        label = "1 drone" if n == 1 else f"{n} fused drones"
        _errorbar(ax_t, k, mine, "mean_search_time", label=label)
        _errorbar(ax_s, k, mine, "all_found_rate", 100.0, label=label)
        (widest,) = [r for r in mine if r["targets"] == most]
        each = widest["time_to_kth_target"]
        _errorbar(ax_k, np.array([t["k"] for t in each], dtype=np.float64), each, "mean_time", label=label)
    ax_t.set_ylabel("time to all K targets (95% CI)")
    ax_k.set_ylabel(f"time to the k-th of K = {most} targets (95% CI)")
    ax_s.set_ylabel("all K found % (Wilson 95%)")
    ax_s.set_ylim(0, 101)
    for ax, label in ((ax_t, "targets K"), (ax_k, "k"), (ax_s, "targets K")):
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax_t.set_xticks(sorted({r["targets"] for r in rows}))
    ax_s.set_xticks(sorted({r["targets"] for r in rows}))
    ax_k.set_xticks(range(1, most + 1))
    fig.savefig(path, dpi=110)
