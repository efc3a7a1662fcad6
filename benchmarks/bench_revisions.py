"""This checkout against an earlier revision, side by side: Monte Carlo throughput and the env's cost.

    python benchmarks/bench_revisions.py --base b27d561 [--rounds 3] [--runs 1000] [--json]

The base revision is checked out into a temporary git worktree and installed from it into a temporary folder
(``pip install --no-deps --target``, with its own build requirements), which ``PYTHONPATH`` points to; this
checkout runs as installed, with its compiled kernels if it has them (``swarm.kernels``). Each round
runs, alternately in the two, ``swarm-search mc --runs N --json`` (2 workers at the defaults) and
``benchmarks/bench_env.py --json`` (this checkout's script, the env and ``World`` of each revision). It
prints the medians over the rounds, their ratios, and whether both revisions gave the same Monte Carlo
summary in every round, key for key but its timings (the same missions; keys only one revision reports are
not compared). The output says whether the base has compiled kernels and whether they were
built (without a C compiler both sides run NumPy).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
MC = """
try:
    from swarm.cli.dispatch import main
except ImportError:  # a revision from before swarm/cli/ (a22bd95 and earlier)
    from swarm.commands import main
main()
"""


def _run(args: list[str], pythonpath: str | None, cwd: str) -> dict[str, object]:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    # cwd: not the checkout, whose ./swarm `python -c` would import ahead of PYTHONPATH
    out = subprocess.run([sys.executable, *args], env=env, cwd=cwd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--base", required=True, help="the revision to compare with (e.g. a commit)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--runs", type=int, default=1000, help="Monte Carlo runs per measurement")
    parser.add_argument("--env-seeds", type=int, default=10, help="bench_env.py --seeds")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.rounds < 1 or args.runs < 1 or args.env_seeds < 1:
        parser.error("--rounds, --runs and --env-seeds must be >= 1")
    repo = HERE.parent
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "base"
        added = subprocess.run(
            ["git", "-C", str(repo), "worktree", "add", "--detach", str(tree), args.base],
            capture_output=True,
            text=True,
        )
        if added.returncode != 0:
            parser.error(f"--base {args.base!r}: git worktree add failed: {added.stderr.strip()}")
        try:
            site = Path(tmp) / "base-site"
            base_kernels = _install(tree, site)
            measured, same = _rounds(args, str(site), tmp)
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(tree)], check=False)
    _report(args, measured, same, base_kernels)


def _install(tree: Path, site: Path) -> str:
    """Install the base from its worktree into ``site``: its compiled kernels "built", "none" (it has none) or
    "build failed" (then it runs NumPy). Exits if the install fails."""
    installed = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site), str(tree)],
        capture_output=True,
        text=True,
    )
    if installed.returncode != 0:
        sys.exit(f"bench_revisions: the base did not install: {installed.stderr.strip()[-500:]}")
    if not (tree / "swarm" / "_kernels.c").exists():
        return "none"
    return "built" if any((site / "swarm").glob("_kernels*.so")) else "build failed"


TIMINGS = ("wall_seconds", "runs_per_second")
"""The keys of the Monte Carlo summary that time it: every other key is a result of its missions."""


def _rounds(args: argparse.Namespace, base_site: str, cwd: str) -> tuple[dict[str, dict[str, list[float]]], bool]:
    """Per revision, each measure's values over the rounds; and whether every round's Monte Carlo summary was
    the same in both, key for key but the timings (over the keys both revisions report)."""
    mc = ["-c", MC, "mc", "--runs", str(args.runs), "--json"]
    env = [str(HERE / "bench_env.py"), "--json", "--seeds", str(args.env_seeds), "--rounds", "1"]
    measured: dict[str, dict[str, list[float]]] = {"base": {}, "head": {}}
    same = True
    for _ in range(args.rounds):
        summaries = {}
        for name, path in (("base", base_site), ("head", None)):
            summary = summaries[name] = _run(mc, path, cwd)
            bench = _run(env, path, cwd)
            values = measured[name]
            values.setdefault("mc_runs_per_second", []).append(float(summary["runs_per_second"]))  # type: ignore[arg-type]
            for key in ("world_ms_per_episode", "env_ms_per_episode", "env_per_scan_ms_per_episode"):
                values.setdefault(key, []).append(float(bench[key]))  # type: ignore[arg-type]
        shared = (summaries["base"].keys() & summaries["head"].keys()) - set(TIMINGS)
        same = same and all(summaries["base"][key] == summaries["head"][key] for key in shared)
    return measured, same


def _report(
    args: argparse.Namespace, measured: dict[str, dict[str, list[float]]], same: bool, base_kernels: str
) -> None:
    out: dict[str, object] = {
        "benchmark": "revisions",
        "base": args.base,
        "base_kernels": base_kernels,
        "rounds": args.rounds,
        "runs": args.runs,
    }
    for key in measured["head"]:
        base, head = statistics.median(measured["base"][key]), statistics.median(measured["head"][key])
        # a ratio > 1 is this checkout's gain: more runs per second, or fewer milliseconds
        ratio = head / base if key.endswith("per_second") else base / head
        out[key] = {"base": base, "head": head, "speedup": ratio}
    out["same_missions"] = same
    if args.json:
        print(json.dumps(out))
        return
    print(f"{args.base} (compiled kernels: {base_kernels}) against this checkout, medians of {args.rounds} rounds:")
    for key, value in out.items():
        if isinstance(value, dict):
            print(f"  {key}: {value['base']:.2f} -> {value['head']:.2f} ({value['speedup']:.2f}x)")
    print(f"  same Monte Carlo summary: {out['same_missions']}")


if __name__ == "__main__":
    main()
