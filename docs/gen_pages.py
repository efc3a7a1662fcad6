"""The documentation site's generated pages, written at every ``mkdocs build`` by mkdocs-gen-files.

- ``reference/api/``: one page per public module of ``swarm``, ``envs`` and ``comms``, rendered by mkdocstrings
  from the module's docstrings;
- ``reference/cli.md``: every ``swarm-search`` command's help, from the command's own parser;
- ``results/``: each report a command wrote into ``docs/``, with the command that wrote it beside it, so that
  every number on a results page is the output of a command named on that page;
- ``index.md`` (the README), ``changelog.md``, ``contributing.md``, ``license.md``: the repository's top-level
  files.

Nothing this script writes is committed; the reports it reads are (they are the commands' own output).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import mkdocs_gen_files

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PACKAGES = ("swarm", "envs", "comms")
HELP_WIDTH = "100"


# ------------------------------------------------------------------------------------------------ API reference


def public_modules() -> list[str]:
    """Every module of the three packages whose dotted name has no part starting with ``_`` (``__init__`` stands
    for its package)."""
    names = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if any(part.startswith("_") for part in parts):
                continue
            names.append(".".join(parts))
    return sorted(set(names))


def write_api_reference() -> None:
    nav = mkdocs_gen_files.Nav()
    for module in public_modules():
        parts = module.split(".")
        page = Path("reference", "api", *parts[:-1], f"{parts[-1]}.md")
        if (ROOT / Path(*parts)).is_dir():
            page = Path("reference", "api", *parts, "index.md")
        nav[tuple(parts)] = page.relative_to("reference/api").as_posix()
        with mkdocs_gen_files.open(page, "w") as out:
            out.write(f"# `{module}`\n\n::: {module}\n")
    with mkdocs_gen_files.open("reference/api/SUMMARY.md", "w") as out:
        out.writelines(nav.build_literate_nav())


# ------------------------------------------------------------------------------------------------ CLI reference


def write_cli_reference() -> None:
    # argparse wraps help at $COLUMNS: fixed, so that the page does not depend on the terminal that builds it
    os.environ["COLUMNS"] = HELP_WIDTH
    from swarm.cli.dispatch import PROG, build_parser, load_commands, subparser

    commands = load_commands()
    parser = build_parser(commands)
    lines = [
        "# Command-line reference",
        "",
        f"Every command of `{PROG}`, as its own `--help` prints it (this page is generated from the parsers).",
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
        "",
    ]
    for name, command in commands.items():
        lines += [f"## `{PROG} {name}`", "", command.help, "", "```text"]
        lines += [subparser(parser, name).format_help().rstrip(), "```", ""]
    with mkdocs_gen_files.open("reference/cli.md", "w") as out:
        out.write("\n".join(lines))


# ---------------------------------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Result:
    """A report a command wrote into ``docs/``."""

    slug: str
    title: str
    directory: str
    """Under ``docs/``."""
    command: str
    """The command line that wrote it (run from the repository's top)."""
    report: str | None = None
    """Its Markdown (or ``.txt``) report in ``directory``; None: a table of its JSON summaries."""


RESULTS: tuple[Result, ...] = (
    Result(
        "reproduction",
        "Reproduction of the paper",
        "reproduction",
        "swarm-search reproduce --out docs/reproduction",
        "REPORT.md",
    ),
    Result(
        "one-drone-exact",
        "One drone, the paper's filter and the exact preset",
        "exact",
        "swarm-search mc --runs 300 --target 35,60 --json > docs/exact/one_drone_35_60_paper.json\n"
        "swarm-search mc --runs 300 --target 35,60 --preset exact --json > docs/exact/one_drone_35_60.json\n"
        "swarm-search mc --runs 300 --target random --json > docs/exact/one_drone_random_paper.json\n"
        "swarm-search mc --runs 300 --target random --preset exact --json > docs/exact/one_drone_random.json",
    ),
    Result(
        "calibration-paper",
        "Reliability of the paper's filter",
        "calibration",
        "swarm-search reliability --runs 300 --out docs/calibration/paper.json > docs/calibration/paper.txt",
        "paper.txt",
    ),
    Result(
        "calibration-exact",
        "Reliability of the exact filter",
        "calibration",
        "swarm-search reliability --preset exact --runs 600 --out docs/calibration/exact.json "
        "> docs/calibration/exact.txt",
        "exact.txt",
    ),
    Result(
        "phase-study",
        "Phase length at a = 3 and 4",
        "phase_study",
        "swarm-search phase-study --a-values 3 4 --runs 300 --out docs/phase_study",
        "STUDY.md",
    ),
    *(
        Result(
            f"phase-study-a{a}",
            f"Phase length at a = {a}",
            f"phase_study/more/a{a}",
            f"swarm-search phase-study --a-values {a} --runs 300 --out docs/phase_study/more/a{a}",
            "STUDY.md",
        )
        for a in (2, 5, 6)
    ),
    Result("moving", "Moving targets", "study", "swarm-search study --out docs/study", "moving.md"),
    Result("targets", "Several targets", "study", "swarm-search study --out docs/study", "targets.md"),
    Result(
        "scaling",
        "Scaling, random targets",
        "scaling",
        "swarm-search scaling --runs 300 --out docs/scaling",
        "scaling.md",
    ),
    Result(
        "scaling-fixed-target",
        "Scaling, the paper's target",
        "scaling_fixed_target",
        "swarm-search scaling --runs 300 --target 35,60 --out docs/scaling_fixed_target",
        "scaling.md",
    ),
    Result(
        "scaling-n8",
        "Eight drones, 1000 runs",
        "scaling_n8",
        "swarm-search scaling --runs 1000 --drones 8 --modes independent fusion --out docs/scaling_n8",
        "scaling.md",
    ),
    Result(
        "scaling-exact",
        "Scaling to 64 drones under the exact preset",
        "scaling_exact",
        "swarm-search scaling --preset exact --drones 1 2 4 8 16 32 64 --modes fusion fusion+intent --target random "
        "--runs 100 --out docs/scaling_exact",
        "scaling.md",
    ),
    Result(
        "scaling-calibrated",
        "A calibrated filter for teams, random targets",
        "scaling_calibrated",
        "swarm-search scaling --runs 300 --drones 2 4 8 --modes independent fusion --pfa-model literal --hit-cap 3.4 "
        "--policy-arg suspect_radius=9 --policy-arg flight_beyond=0 --out docs/scaling_calibrated",
        "scaling.md",
    ),
    Result(
        "scaling-calibrated-fixed-target",
        "A calibrated filter for teams, the paper's target",
        "scaling_calibrated_fixed_target",
        "swarm-search scaling --runs 300 --drones 2 4 8 --modes independent fusion --target 35,60 --pfa-model literal "
        "--hit-cap 3.4 --policy-arg suspect_radius=9 --policy-arg flight_beyond=0 "
        "--out docs/scaling_calibrated_fixed_target",
        "scaling.md",
    ),
    Result(
        "scaling-weak",
        "Weak scaling to 256 drones",
        "scaling_weak",
        "swarm-search scaling --weak --runs 200 100 20 4 1 --workers 1 --out docs/scaling_weak",
        "weak_scaling.md",
    ),
    Result(
        "acoustic",
        "Eight drones over acoustic modems",
        "scaling_acoustic",
        "swarm-search scaling --runs 300 --drones 8 --modes independent fusion --link acoustic "
        "--out docs/scaling_acoustic",
        "scaling.md",
    ),
    Result(
        "lora",
        "Eight drones over LoRa",
        "scaling_lora",
        "swarm-search scaling --runs 300 --drones 8 --modes independent fusion --link lora --out docs/scaling_lora",
        "scaling.md",
    ),
    Result(
        "fusion-tail",
        "Fused and independent teams by target location",
        "fusion_tail",
        "python examples/diagnose_fusion.py --runs 200 --drones 8 --seed 0 --out docs/fusion_tail",
        "REPORT.md",
    ),
    Result(
        "teams-n8",
        "Team policies by target, N = 8, both filters",
        "team_study_n8",
        "swarm-search team-study --drones 8 --runs 300 --out docs/team_study_n8",
        "TEAMS.md",
    ),
    Result(
        "teams-exact-n8",
        "Teams with intents under the exact preset, N = 8",
        "team_study_exact_n8",
        "swarm-search team-study --preset exact --filters exact --drones 8 --modes independent fusion fusion+intent "
        "--runs 300 --out docs/team_study_exact_n8",
        "TEAMS.md",
    ),
    Result(
        "teams-exact-n24",
        "Teams with intents under the exact preset, N = 4 and 2",
        "team_study_exact_n24",
        "swarm-search team-study --preset exact --filters exact --drones 4 2 --modes independent fusion fusion+intent "
        "--runs 300 --out docs/team_study_exact_n24",
        "TEAMS.md",
    ),
    Result(
        "ppo-single",
        "PPO (Stable-Baselines3), one drone and a team of four",
        "learning",
        "python examples/train_ppo.py --json --out ppo_single\n"
        "cp ppo_single/evaluation.json docs/learning/ppo_single.json\n"
        "cp ppo_single/learning_curve.png docs/learning/ppo_single.png\n"
        "python examples/train_ppo_team.py --json --out ppo_team\n"
        "cp ppo_team/evaluation.json docs/learning/ppo_team.json\n"
        "cp ppo_team/learning_curve.png docs/learning/ppo_team.png",
    ),
    Result(
        "team-mappo",
        "MAPPO, a team of four",
        "learning/team_mappo",
        "python examples/train_team.py --json --out docs/learning/team_mappo",
    ),
)
"""The reports on the site, in its order."""

_LINK = re.compile(r"(!?\[[^\]]*\]\()([^)#:]+)(\))")


def _relinked(markdown: str, directory: str) -> str:
    """``markdown`` with its relative links (figures, files) pointing into ``docs/<directory>`` from ``results/``."""
    return _LINK.sub(lambda m: f"{m[1]}../{directory}/{m[2]}{m[3]}", markdown)


def _demoted(markdown: str) -> str:
    """The report's headings one level down, under the page's own title."""
    return re.sub(r"^(#+) ", r"#\1 ", markdown, flags=re.MULTILINE)


def _summary_table(directory: Path) -> str:
    """A table of the JSON summaries in ``directory`` (the numbers as the command wrote them)."""
    rows = [
        "| file | runs | mean search time [95% CI] | median | declared [95%] | correct cell [95%] | "
        "declared from beyond 3a |",
        "|---|---|---|---|---|---|---|",
    ]
    for path in sorted(directory.glob("*.json")):
        s = json.loads(path.read_text(encoding="utf-8"))
        if "mean_search_time" not in s:
            continue
        lo, hi = s["mean_search_time_ci95"]
        beyond = s.get("declaring_distance_beyond_3a")
        rows.append(
            f"| [`{path.name}`](../{directory.relative_to(DOCS).as_posix()}/{path.name}) | {s['runs']} | "
            f"{s['mean_search_time']:.1f} [{lo:.1f}, {hi:.1f}] | {s['median_search_time']:.1f} | "
            f"{_rate(s, 'declared')} | {_rate(s, 'correct')} | "
            f"{'–' if beyond is None else f'{100 * beyond:.0f} %'} |"
        )
    return "\n".join(rows)


def _rate(summary: dict[str, object], name: str) -> str:
    rate, ci = summary.get(f"{name}_rate"), summary.get(f"{name}_ci95")
    if not isinstance(rate, float | int) or not isinstance(ci, list):
        return "–"
    return f"{100 * rate:.1f} % [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _learning_page(directory: Path) -> str:
    """The learning examples' evaluation: their JSON, and the curve."""
    parts = []
    for figure in sorted(directory.glob("*.png")):
        parts.append(f"![{figure.stem}](../{directory.relative_to(DOCS).as_posix()}/{figure.name})")
    for path in sorted(directory.glob("*.json")):
        if path.name == "learning_curve.json":
            continue
        text = json.dumps(json.loads(path.read_text(encoding="utf-8")), indent=2)
        parts.append(f"`{path.name}`:\n\n```json\n{text}\n```")
    return "\n\n".join(parts)


def _body(result: Result) -> str:
    directory = DOCS / result.directory
    if result.report is None:
        if result.directory.startswith("learning"):
            return _learning_page(directory)
        return _summary_table(directory)
    text = (directory / result.report).read_text(encoding="utf-8")
    if result.report.endswith(".txt"):
        return f"```text\n{text.rstrip()}\n```"
    text = re.sub(r"\A# [^\n]*\n", "", text)  # the page's title replaces the report's
    return _demoted(_relinked(text, result.directory))


def write_results() -> None:
    index = [
        "# Results",
        "",
        "Each page shows a report as the command beside it wrote it into `docs/` (run it from the repository's top to",
        "remake it; seeds are fixed, so the same command gives the same numbers, timings aside). The pages are",
        "generated from those files at every build; no number on them is typed by hand.",
        "",
        "| result | command |",
        "|---|---|",
    ]
    nav = ["* [Overview](index.md)"]
    for result in RESULTS:
        first, *more = result.command.splitlines()
        index.append(f"| [{result.title}]({result.slug}.md) | `{first}`{' …' if more else ''} |")
        nav.append(f"* [{result.title}]({result.slug}.md)")
        page = [
            f"# {result.title}",
            "",
            f"Made by (data in `docs/{result.directory}/`):",
            "",
            "```bash",
            result.command,
            "```",
            "",
            _body(result),
            "",
        ]
        with mkdocs_gen_files.open(f"results/{result.slug}.md", "w") as out:
            out.write("\n".join(page))
    with mkdocs_gen_files.open("results/index.md", "w") as out:
        out.write("\n".join(index) + "\n")
    with mkdocs_gen_files.open("results/SUMMARY.md", "w") as out:
        out.write("\n".join(nav) + "\n")


# ------------------------------------------------------------------------------------------- top-level files


TOP_LEVEL_PAGES = {"README.md": "index.md", "CHANGELOG.md": "changelog.md", "CONTRIBUTING.md": "contributing.md"}
"""The repository's top-level Markdown files and their pages: the README is the site's home page."""


def _site_links(markdown: str) -> str:
    """The links of a top-level file, made links of the site: ``docs/x`` is ``x``, a top-level file its page."""
    markdown = markdown.replace("](docs/", "](")
    for source, page in (*TOP_LEVEL_PAGES.items(), ("LICENSE", "license.md")):
        markdown = markdown.replace(f"]({source})", f"]({page})")
    return markdown


def write_top_level_files() -> None:
    for source, page in TOP_LEVEL_PAGES.items():
        text = _site_links((ROOT / source).read_text(encoding="utf-8"))
        with mkdocs_gen_files.open(page, "w") as out:
            out.write(text)
        mkdocs_gen_files.set_edit_path(page, Path("..", source))
    with mkdocs_gen_files.open("license.md", "w") as out:
        out.write("# License\n\n```text\n" + (ROOT / "LICENSE").read_text(encoding="utf-8") + "```\n")


def main() -> None:
    write_api_reference()
    write_cli_reference()
    write_results()
    write_top_level_files()


# mkdocs-gen-files runs this file with runpy.run_path, whose module is named "<run_path>"
if __name__ in ("__main__", "<run_path>"):
    main()
