"""Swarm experiments over the environment: Monte Carlo of N drones and the scaling study.

Four ways of flying N drones with the paper's strategy:

| mode            | links                                   | intents |
|-----------------|-----------------------------------------|---------|
| `independent`   | none: each drone searches alone; the mission ends at the first declaration | no |
| `fusion`        | every drone hears every other, no loss  | no      |
| `fusion+intent` | the same                                | yes     |
| `limited`       | `R_comm = 25`, 20 % of messages lost    | no      |

A link preset of :data:`comms.wire.bus.LINKS` (``acoustic``, ``lora``, ``wifi``, ``ideal``) gives the
links of the modes that have them a rate, frames, a duty cycle and a propagation delay (their radius
and loss stay); ``independent`` has no links, so a preset changes nothing there.

Run ``i`` of every configuration uses seed ``base + i``: the same targets and starts, and each
drone the same sensor and policy streams, whatever the mode (common random numbers).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypedDict

import numpy as np

from comms.wire.bus import LINKS, CommModel, with_link
from envs.policies import rollout
from envs.threat_search import ThreatSearchEnv
from swarm.arrays import FloatArray
from swarm.cli.options import param_flags
from swarm.montecarlo import Executor, JSONObject, MonteCarloResult, Row, executor_session, monte_carlo
from swarm.params import SearchParams
from swarm.policies import PolicyKwargs, team_policy_kwargs
from swarm.sensor import Cell
from swarm.stats import paired_ratio_ci

MODES: dict[str, tuple[CommModel | None, bool]] = {
    "independent": (None, False),
    "fusion": (CommModel(), False),
    "fusion+intent": (CommModel(), True),
    "limited": (CommModel(radius=25.0, loss=0.2), False),
}
"""Mode name: (comm model, intents)."""


SIMULATION_KEY = b"swarm-search simulation"
"""The key of simulated missions: their messages are tagged as a keyed mission of processes tags them, so
that links with a rate carry their real size (the tag changes nothing else)."""


@dataclass(frozen=True)
class SwarmScenario:
    """``n_drones`` drones under ``mode`` running ``policy`` through :class:`ThreatSearchEnv`."""

    params: SearchParams = field(default_factory=SearchParams)
    n_drones: int = 1
    mode: str = "fusion"
    policy: str = "intermittent"
    policy_kwargs: PolicyKwargs = field(default_factory=dict)
    target: Cell | None = None
    comm: CommModel | None = None
    """Overrides the mode's comm model (e.g. another radius or loss), link preset included."""
    link: str | None = None
    """A link preset of :data:`comms.wire.bus.LINKS` for the mode's comm model (None: the mode's own);
    ignored by modes without links and when ``comm`` is given (``comm`` is then the whole model)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode={self.mode!r} is unknown: mode must be one of {', '.join(MODES)}")
        if self.link is not None and self.link not in LINKS:
            raise ValueError(f"link={self.link!r} is unknown: link must be one of {', '.join(LINKS)}")

    def kwargs(self) -> PolicyKwargs:
        """The policy's keyword arguments: :func:`swarm.policies.team_policy_kwargs` by default."""
        return {**team_policy_kwargs(self.params, self.policy), **self.policy_kwargs}

    def links(self) -> tuple[CommModel | None, bool]:
        comm, intents = MODES[self.mode]
        if self.comm is not None and comm is not None:
            comm = self.comm
        elif self.link is not None and comm is not None:
            comm = with_link(comm, self.link)
        return comm, intents

    def run(self, seed: int) -> Row:
        comm, intents = self.links()
        env = ThreatSearchEnv(
            n_drones=self.n_drones,
            params=self.params,
            comm=comm,
            key=SIMULATION_KEY,
            intents=intents and self.n_drones > 1,
            target=self.target,
        )
        row = rollout(env, seed=seed, policy=self.policy, **self.kwargs()).row()
        if comm is not None:
            row["messages_sent"] = sum(c.messages_sent for c in env.bus.counters)
            row["messages_received"] = sum(c.messages_received for c in env.bus.counters)
            row["messages_lost"] = sum(c.messages_lost for c in env.bus.counters)
            row["bytes_sent"] = sum(c.bytes_sent for c in env.bus.counters)
            row["frames_sent"] = sum(c.frames_sent for c in env.bus.counters)
            row["messages_refused"] = sum(c.messages_refused for c in env.bus.counters)
            row["queue_delay"] = sum(c.queue_delay for c in env.bus.counters)
            row["max_queue_delay"] = max(c.max_queue_delay for c in env.bus.counters)
            row["messages_rejected"] = sum(p.decoder.total_rejected for p in env.peers)
        return row

    def describe(self) -> JSONObject:
        comm, intents = self.links()
        return {
            "mode": self.mode,
            "policy": self.policy,
            "policy_kwargs": self.kwargs(),
            "n_drones": self.n_drones,
            "target": list(self.target) if self.target else "random",
            "comm": None if comm is None else comm.__dict__,
            "link": self.link,
            "intents": intents,
        }


class _ScalingPoint(TypedDict):
    mode: str
    link: str | None
    n_drones: int
    runs: int
    mean_search_time: float
    mean_search_time_ci95: list[float]
    median_search_time: float
    success_rate: float
    success_ci95: list[float]
    correct_rate: float
    correct_ci95: list[float]
    runs_per_second: float


class ScalingRow(_ScalingPoint, total=False):
    """One point of the scaling study (a row of ``scaling.json``): a mode at ``n_drones`` drones.

    ``speedup`` is ``T(1)/T(N)`` within the mode (None without a one-drone point); the modes other
    than ``independent`` also have ``over_independent``, ``T_independent(N)/T(N)`` on paired runs, with
    its 95 % interval.
    """

    speedup: float | None
    over_independent: float
    over_independent_ci95: list[float]


def scaling(
    out: str | Path,
    runs: int = 300,
    drones: tuple[int, ...] = (1, 2, 4, 8),
    modes: tuple[str, ...] = tuple(MODES),
    params: SearchParams | None = None,
    target: Cell | None = None,
    base_seed: int = 0,
    workers: int | None = None,
    progress: bool = True,
    link: str | None = None,
    *,
    policy_kwargs: PolicyKwargs | None = None,
    executor: str | Executor = "pool",
    address: str | None = None,
) -> list[ScalingRow]:
    """Mean search time and success versus N for each mode; writes scaling.json/.md/.png in ``out``.

    ``link``: a preset of :data:`comms.wire.bus.LINKS` for the modes with links (None: their own), recorded
    in every row and in the table's caption. ``policy_kwargs`` go to the team's policy on top of
    :func:`~swarm.policies.team_policy_kwargs`, in every mode. ``executor`` and ``address``: see
    :func:`swarm.montecarlo.monte_carlo`; Ray is started or connected to once for every point.
    """
    if link is not None and link not in LINKS:
        raise ValueError(f"link={link!r} is unknown: link must be one of {', '.join(LINKS)}")
    with executor_session(executor, address) as session:
        return _scaling(
            out, runs, drones, modes, params, target, base_seed, workers, progress, link, policy_kwargs or {}, session
        )


def _scaling(
    out: str | Path,
    runs: int,
    drones: tuple[int, ...],
    modes: tuple[str, ...],
    params: SearchParams | None,
    target: Cell | None,
    base_seed: int,
    workers: int | None,
    progress: bool,
    link: str | None,
    policy_kwargs: PolicyKwargs,
    executor: Executor,
) -> list[ScalingRow]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = params or SearchParams()
    one: MonteCarloResult | None = None
    rows: list[ScalingRow] = []
    times: dict[tuple[str, int], FloatArray] = {}
    for mode in modes:
        for n in drones:
            if n == 1 and one is not None:
                result = one  # one drone has nobody to talk to: every mode is the same mission
            else:
                scenario = SwarmScenario(
                    params=params, n_drones=n, mode=mode, target=target, link=link, policy_kwargs=policy_kwargs
                )
                label = f"{mode} N={n}" if progress else False
                result = monte_carlo(scenario, runs, base_seed, workers, label, executor=executor)
                if n == 1:
                    one = result
            summary = result.summary()
            # every run, in seed order: run i of every mode has the same target and starts
            times[mode, n] = result.times(successful_only=False)
            rows.append(
                {
                    "mode": mode,
                    "link": link,
                    "n_drones": n,
                    "runs": summary["runs"],
                    "mean_search_time": summary["mean_search_time"],
                    "mean_search_time_ci95": summary["mean_search_time_ci95"],
                    "median_search_time": summary["median_search_time"],
                    "success_rate": summary["success_rate"],
                    "success_ci95": summary["success_ci95"],
                    "correct_rate": summary["correct_rate"],
                    "correct_ci95": summary["correct_ci95"],
                    "runs_per_second": summary["runs_per_second"],
                }
            )
    for row in rows:
        base = next((r for r in rows if r["mode"] == row["mode"] and r["n_drones"] == 1), None)
        row["speedup"] = base["mean_search_time"] / row["mean_search_time"] if base else None
        alone = times.get(("independent", row["n_drones"]))
        if row["mode"] != "independent" and alone is not None:
            ratio, low, high = paired_ratio_ci(alone, times[row["mode"], row["n_drones"]])
            row["over_independent"] = ratio
            row["over_independent_ci95"] = [low, high]
    (out / "scaling.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "scaling.md").write_text(_table(rows, params, target, base_seed, link, policy_kwargs))
    _plot(rows, out / "scaling.png")
    return rows


def _table(
    rows: list[ScalingRow],
    params: SearchParams,
    target: Cell | None,
    base_seed: int,
    link: str | None = None,
    policy_kwargs: PolicyKwargs | None = None,
) -> str:
    links = "the modes' own links" if link is None else f"link preset {link}"
    # what makes the table something other than the paper's model under the team's policy, as options to rerun it
    flags = " ".join(param_flags(params))
    arguments = " ".join(f"--policy-arg {key}={value}" for key, value in (policy_kwargs or {}).items())
    changed = " ".join(part for part in (flags, arguments) if part)
    lines = [
        f"Scaling at a = {params.a:g}, b = {params.b}, target {target or 'random'}, base seed {base_seed}, "
        f"{links}{f', with `{changed}`' if changed else ''}; "
        "T(1)/T(N) beside the ideal N and the √N reference for independent searchers; "
        "T_independent(N)/T(N), the mean search time of independent drones over this mode's at the same N, "
        "with its paired-bootstrap 95% interval (run i of every mode has the same seed).",
        "",
        "| mode | N | mean search time [95% CI] | median | success % [Wilson 95%] | correct % "
        "| T(1)/T(N) | N | √N | T_indep(N)/T(N) [95% CI] | runs |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = r["mean_search_time_ci95"]
        sl, sh = r["success_ci95"]
        speedup = "–" if r["speedup"] is None else f"{r['speedup']:.2f}"
        versus = "–"
        if "over_independent" in r:
            vl, vh = r["over_independent_ci95"]
            versus = f"{r['over_independent']:.2f} [{vl:.2f}, {vh:.2f}]"
        lines.append(
            f"| {r['mode']} | {r['n_drones']} | {r['mean_search_time']:.1f} [{lo:.1f}, {hi:.1f}] | "
            f"{r['median_search_time']:.1f} | {100 * r['success_rate']:.1f} [{100 * sl:.1f}, {100 * sh:.1f}] | "
            f"{100 * r['correct_rate']:.1f} | {speedup} | {r['n_drones']} | {math.sqrt(r['n_drones']):.2f} | "
            f"{versus} | {r['runs']} |"
        )
    return "\n".join(lines) + "\n"


def _plot(rows: list[ScalingRow], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax_t, ax_s = fig.subplots(1, 2)
    modes = list(dict.fromkeys(r["mode"] for r in rows))
    for mode in modes:
        mine = [r for r in rows if r["mode"] == mode]
        n = np.array([r["n_drones"] for r in mine])
        t = np.array([r["mean_search_time"] for r in mine])
        ci = np.array([r["mean_search_time_ci95"] for r in mine])
        ax_t.errorbar(n, t, yerr=[t - ci[:, 0], ci[:, 1] - t], marker="o", capsize=3, label=mode)
        ax_s.plot(n, [math.nan if r["speedup"] is None else r["speedup"] for r in mine], marker="o", label=mode)
    n_all = np.array(sorted({r["n_drones"] for r in rows}))
    ax_s.plot(n_all, n_all, "k--", lw=1, label="ideal N")
    ax_s.plot(n_all, np.sqrt(n_all), "k:", lw=1, label="√N")
    for ax in (ax_t, ax_s):
        ax.set_xscale("log", base=2)
        ax.set_xticks(n_all, [str(v) for v in n_all])
        ax.set_xlabel("drones N")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax_t.set_ylabel("mean search time (a.u., 95% CI)")
    ax_s.set_ylabel("T(1) / T(N)")
    fig.savefig(path, dpi=110)
