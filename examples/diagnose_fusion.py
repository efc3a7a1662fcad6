"""Why eight fused drones are slower than eight independent ones at the paper's target, and not elsewhere.

Runs :class:`envs.cli.diagnosis.TailScenario` for the fused and the independent team at several fixed targets
(the paper's (35, 60) among them, from the grid's centre to its corner) and at random targets, on the same
seeds, and writes into ``--out``: ``REPORT.md`` (the tables), ``targets.png`` (mean search time against the
target's distance from the centre) and ``rows.json`` (every mission's row)::

    python examples/diagnose_fusion.py --runs 200 --out docs/fusion_tail
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from envs.cli.diagnosis import TailScenario
from swarm.montecarlo import monte_carlo
from swarm.params import SearchParams
from swarm.stats import MeanCI, mean_ci, paired_ratio_ci

TARGETS: list[tuple[int, int] | None] = [(50, 50), (35, 60), (70, 30), (85, 20), (50, 95), (10, 10), None]
"""The paper's target is (35, 60); None: a random target per mission."""
MODES = ("fusion", "independent")


def label(target: tuple[int, int] | None) -> str:
    return "random" if target is None else f"({target[0]}, {target[1]})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=200, help="missions per target and mode (default: 200)")
    parser.add_argument("--drones", type=int, default=8, help="drones per team (default: 8)")
    parser.add_argument("--seed", type=int, default=0, help="base seed (default: 0)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--targets", type=int, default=len(TARGETS), help="how many of the targets to run")
    parser.add_argument("--out", type=Path, default=Path("fusion_tail"), help="output folder")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    params = SearchParams()
    centre = (params.b - 1) / 2
    rows: dict[str, dict[str, list[dict[str, float]]]] = {}
    for target in TARGETS[: args.targets]:
        rows[label(target)] = {
            mode: monte_carlo(TailScenario(params, args.drones, mode, target), args.runs, args.seed, args.workers).rows
            for mode in MODES
        }
        print(f"{label(target)}: done", flush=True)

    def column(name: str, mode: str, where: str) -> np.ndarray:
        return np.array([row[name] for row in rows[where][mode]], dtype=float)

    lines = [
        f"# Fused and independent teams of {args.drones} by target location",
        "",
        f"`python examples/diagnose_fusion.py --runs {args.runs} --drones {args.drones} --seed {args.seed} "
        f"--out {args.out}`: {args.runs} missions per target and mode, run i of both modes with seed "
        f"{args.seed} + i; the paper's parameters (a = 3, b = 100). *approach*: first scan within the sensing "
        "radius 3a of the target; *approach → find*: from there to the declaration; a *pass* ends when nobody "
        f"has scanned within 3a for 10 a.u.; *p after 1st pass*: the target cell's probability (prior 0.5) in "
        "the map of the drone that scanned last in the first pass (median).",
        "",
        "| target | from centre | mode | mean search time [95% CI] | median | T_indep/T_fused [95% CI] | approach "
        "| approach → find | failed passes | 1st pass: drones, detections / expected | p after 1st pass | correct |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    figure: list[tuple[str, float, MeanCI, MeanCI]] = []
    for where in rows:
        target_x = column("target_x", "fusion", where)
        target_y = column("target_y", "fusion", where)
        distance = float(np.mean(np.hypot(target_x - centre, target_y - centre)))
        fused, independent = column("search_time", "fusion", where), column("search_time", "independent", where)
        ratio, low, high = paired_ratio_ci(independent, fused)
        figure.append((where, distance, mean_ci(fused), mean_ci(independent)))
        for mode in MODES:
            times = column("search_time", mode, where)
            ci = mean_ci(times)
            shown = f"{ratio:.2f} [{low:.2f}, {high:.2f}]" if mode == "fusion" else "–"
            lines.append(
                f"| {where} | {distance:.0f} | {mode} | {ci.mean:.1f} [{ci.low:.1f}, {ci.high:.1f}] "
                f"| {np.median(times):.1f} | {shown} | {np.nanmean(column('approach', mode, where)):.1f} "
                f"| {np.nanmean(column('approach_to_find', mode, where)):.1f} "
                f"| {np.mean(column('failed_passes', mode, where)):.2f} "
                f"| {np.mean(column('first_pass_drones', mode, where)):.1f}, "
                f"{np.mean(column('first_pass_detections', mode, where)):.2f} / "
                f"{np.mean(column('first_pass_expected', mode, where)):.2f} "
                f"| {np.nanmedian(column('p_after_first_pass', mode, where)):.3f} "
                f"| {100 * np.mean(column('correct', mode, where)):.1f} % |"
            )
    paper = label((35, 60))
    if paper in rows:
        fused_rows = sorted(rows[paper]["fusion"], key=lambda row: -row["search_time"])[:10]
        by_seed = {row["seed"]: row for row in rows[paper]["independent"]}
        lines += [
            "",
            f"The ten slowest fused missions at the paper's target {paper}, beside the same seeds run independently:",
            "",
            "| seed | fused | independent | approach | failed passes | 1st pass: drones, closest (cells), detections "
            "/ expected | p after 1st pass |",
            "|---|---|---|---|---|---|---|",
        ]
        for row in fused_rows:
            lines.append(
                f"| {int(row['seed'])} | {row['search_time']:.1f} | {by_seed[row['seed']]['search_time']:.1f} "
                f"| {row['approach']:.1f} | {int(row['failed_passes'])} | {int(row['first_pass_drones'])}, "
                f"{row['first_pass_min_distance']:.1f}, {int(row['first_pass_detections'])} / "
                f"{row['first_pass_expected']:.2f} | {row['p_after_first_pass']:.3f} |"
            )
    (args.out / "REPORT.md").write_text("\n".join(lines) + "\n")
    (args.out / "rows.json").write_text(json.dumps(rows) + "\n")
    _plot(figure, args.out / "targets.png")
    print("\n".join(lines))


def _plot(points: list[tuple[str, float, MeanCI, MeanCI]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    fixed = [point for point in points if point[0] != "random"]
    for index, mode in enumerate(MODES):
        xs = [point[1] for point in fixed]
        cis = [point[2] if index == 0 else point[3] for point in fixed]
        means = [ci.mean for ci in cis]
        errors = [ci.half_width for ci in cis]
        ax.errorbar(xs, means, yerr=errors, marker="o", capsize=3, label=mode)
        for point, mean in zip(fixed, means):
            if index == 0:
                ax.annotate(point[0], (point[1], mean), textcoords="offset points", xytext=(4, 6), fontsize=8)
    random_points = [point for point in points if point[0] == "random"]
    for index, mode in enumerate(MODES):
        for point in random_points:
            ci = point[2] if index == 0 else point[3]
            ax.axhline(ci.mean, linestyle=":", color=f"C{index}", label=f"{mode}, random targets")
    ax.set_xlabel("target's distance from the grid's centre (cells)")
    ax.set_ylabel("mean search time (a.u.)")
    ax.set_title("8 drones: fused against independent, by where the target is")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
