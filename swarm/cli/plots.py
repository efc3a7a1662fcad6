"""Figures (matplotlib, drawn off-screen through ``matplotlib.figure.Figure``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.patches import Circle

from swarm.arrays import FloatArray
from swarm.params import SearchParams
from swarm.stats import IGMixture, inverse_gaussian_pdf
from swarm.world import SearchResult


def map_axes(ax: Axes, probabilities: FloatArray, title: str) -> AxesImage:
    """Draw a ``(b, b)`` map indexed ``[x, y]`` on ``ax`` (x along the horizontal axis); the image."""
    b = probabilities.shape[0]
    image = ax.imshow(
        probabilities.T,
        origin="lower",
        cmap="gray_r",
        vmin=0.0,
        vmax=1.0,
        extent=(-0.5, b - 0.5, -0.5, b - 0.5),
        interpolation="nearest",
    )
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (cells)")
    ax.set_ylabel("y (cells)")
    return image


def plot_threat_maps(
    maps: Sequence[FloatArray], titles: Sequence[str], searcher: tuple[int, int], path: Path | str, zoom: int = 15
) -> None:
    """Fig. 1: threat maps side by side (top: the whole grid; bottom: ``±zoom`` cells around the searcher)."""
    fig = Figure(figsize=(3.2 * len(maps), 6.4), layout="constrained")
    axes = fig.subplots(2, len(maps))
    for column, (probabilities, title) in enumerate(zip(maps, titles)):
        for row in range(2):
            ax = axes[row, column]
            image = map_axes(ax, probabilities, title if row == 0 else f"zoom on {searcher}")
            ax.plot(*searcher, marker="+", color="tab:red", markersize=8)
            if row == 1:
                ax.set_xlim(searcher[0] - zoom - 0.5, searcher[0] + zoom + 0.5)
                ax.set_ylim(max(searcher[1] - zoom, 0) - 0.5, searcher[1] + zoom + 0.5)
    fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.6, label="P (target present)")
    fig.savefig(path, dpi=110)


def plot_run(result: SearchResult, params: SearchParams, path: Path | str) -> None:
    """Fig. 2: a run's path with the sensing circle, the final map, entropy vs time (drone 0)."""
    log = result.drones[0]
    track = np.array([(x, y) for _, x, y, _ in log.path])
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    ax_path, ax_map, ax_h = fig.subplots(1, 3)
    b = params.b
    ax_path.plot(track[:, 0], track[:, 1], "-", color="0.4", lw=0.8)
    scans = np.array([(x, y) for _, x, y, kind in log.path if kind == "scan"])
    if scans.size:
        ax_path.plot(scans[:, 0], scans[:, 1], ".", color="tab:blue", ms=4, label="diffusion phases")
    ax_path.plot(*track[0], "o", color="tab:green", label="start")
    ax_path.plot(*result.target, "*", color="tab:red", ms=12, label="target")
    ax_path.add_patch(Circle(tuple(track[-1]), params.sensing_radius / params.R0, fill=False, color="c", lw=1.5))
    ax_path.set_xlim(-0.5, b - 0.5)
    ax_path.set_ylim(-0.5, b - 0.5)
    ax_path.set_aspect("equal")
    ax_path.set_title(f"(a) search path, t = {result.search_time:.0f} a.u.", fontsize=9)
    ax_path.legend(fontsize=7, loc="best", framealpha=0.6)
    if result.maps is not None:
        image = map_axes(ax_map, result.maps[0].p, "(b) threat map at the end")
        fig.colorbar(image, ax=ax_map, shrink=0.8)
    times, entropy = zip(*log.entropy)
    ax_h.plot(times, entropy, "-", color="tab:blue")
    ax_h.set_xlabel("time (a.u.)")
    ax_h.set_ylabel("H (bits per cell)")
    ax_h.set_title("(c) entropy of the threat map", fontsize=9)
    ax_h.grid(alpha=0.3)
    fig.savefig(path, dpi=110)


def plot_histogram(times: FloatArray, mixture: IGMixture | None, caption: str, path: Path | str) -> None:
    """Fig. 3: normalised histogram of search times with an inverse-Gaussian mixture fit."""
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.subplots()
    ax.hist(times, bins=60, density=True, color="tab:blue", alpha=0.55, label="search times")
    if mixture is not None:
        x = np.linspace(max(times.min() * 0.5, 1e-3), times.max(), 600)
        for i, (w, mu, lam) in enumerate(zip(mixture.weights, mixture.mus, mixture.lams), start=1):
            ax.plot(x, w * inverse_gaussian_pdf(x, mu, lam), "--", lw=1, label=f"IG {i}: w={w:.2f}, μ={mu:.0f}")
        ax.plot(x, mixture.pdf(x), "-", color="k", lw=1.2, label="IG mixture")
    ax.set_xlabel("search time (a.u.)")
    ax.set_ylabel("density")
    ax.set_title(caption, fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def plot_sweep(
    a_values: Sequence[float],
    means: Sequence[tuple[float, float, float]],
    declared: Sequence[float],
    path: Path | str,
) -> None:
    """Fig. 4: mean search time (95 % CI) and declared rate versus ``a``."""
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.subplots()
    m = np.array(means)
    ax.errorbar(a_values, m[:, 0], yerr=[m[:, 0] - m[:, 1], m[:, 2] - m[:, 0]], fmt="o-", capsize=3, label="mean")
    ax.set_xlabel("sensing parameter a (a.u.)")
    ax.set_ylabel("mean search time (a.u.)")
    ax.grid(alpha=0.3)
    twin = ax.twinx()
    twin.plot(a_values, 100 * np.asarray(declared), "s--", color="tab:green", label="declared")
    twin.set_ylabel("declared (%)", color="tab:green")
    twin.set_ylim(min(90.0, 100 * min(declared) - 2.0), 100.5)
    ax.set_title("Mean search time versus a (95% CI)", fontsize=9)
    fig.savefig(path, dpi=110)


def plot_comparison(
    names: Sequence[str], means: Sequence[tuple[float, float, float]], declared: Sequence[float], path: Path | str
) -> None:
    """Bar chart of mean search time (95 % CI) per policy, declared rates as labels."""
    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    ax = fig.subplots()
    m = np.array(means)
    x = np.arange(len(names))
    ax.bar(x, m[:, 0], yerr=[m[:, 0] - m[:, 1], m[:, 2] - m[:, 0]], capsize=4, color="tab:blue", alpha=0.7)
    for xi, mean, rate in zip(x, m[:, 0], declared):
        ax.annotate(
            f"{100 * rate:.0f}%", (xi, mean), xytext=(0, 4), textcoords="offset points", ha="center", fontsize=8
        )
    ax.set_xticks(x, names, rotation=15)
    ax.set_ylabel("mean search time of the runs that declared (a.u.)")
    ax.set_title("Policies at a = 3 (labels: declared rate)", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.savefig(path, dpi=110)


MeanWithCI = tuple[float, float, float]
"""``(mean, low, high)``: a mean with its 95 % interval."""
PhasePanel = tuple[float, Sequence[MeanWithCI], Sequence[float], MeanWithCI, float]
"""One panel of :func:`plot_phase_length`: ``(a, means, declared, flux_mean, flux_declared)``."""


def plot_phase_length(
    p_values: Sequence[float],
    panels: Sequence[PhasePanel],
    path: Path | str,
) -> None:
    """Mean search time (95 % CI) and declared rate versus ``p*`` (log x), one panel per ``a``; the flux rule,
    which has no ``p*``, as a horizontal line with its interval as a band.

    ``panels`` holds ``(a, means, declared, flux_mean, flux_declared)`` with ``means[i]`` and ``declared[i]``
    at ``p_values[i]`` and every mean a ``(mean, low, high)``.
    """
    fig = Figure(figsize=(5.2 * len(panels), 4.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    x = np.asarray(p_values, dtype=float)
    for ax, (a, means, declared, flux, flux_declared) in zip(axes, panels):
        m = np.array(means)
        ax.errorbar(x, m[:, 0], yerr=[m[:, 0] - m[:, 1], m[:, 2] - m[:, 0]], fmt="o-", capsize=3, label="fixed n(p*)")
        ax.axhline(flux[0], color="tab:red", lw=1.5, label="flux rule (no p*)")
        ax.axhspan(flux[1], flux[2], color="tab:red", alpha=0.15, lw=0, label="flux rule, 95% CI")
        ax.set_xscale("log")
        ax.set_xlabel("p* (log scale)")
        ax.set_ylabel("mean search time of the runs that declared (a.u.)")
        ax.grid(alpha=0.3, which="both")
        twin = ax.twinx()
        twin.plot(x, 100 * np.asarray(declared), "s--", color="tab:green", ms=4, label="declared, fixed n(p*)")
        twin.axhline(100 * flux_declared, color="tab:green", ls=":", lw=1.2, label="declared, flux rule")
        twin.set_ylabel("declared (%)", color="tab:green")
        twin.set_ylim(min(90.0, 100 * min(*declared, flux_declared) - 2.0), 100.5)
        ax.set_title(f"a = {a:g}: fixed phases of round(n(p*)) scans against the flux rule", fontsize=9)
    # one legend for the figure: the panels (and their declared-rate axes) share their entries
    handles, labels = axes[0].get_legend_handles_labels()
    more_handles, more_labels = twin.get_legend_handles_labels()
    entries = dict(zip([*labels, *more_labels], [*handles, *more_handles]))
    fig.legend(entries.values(), entries.keys(), loc="outside lower center", ncols=5, fontsize=8, frameon=False)
    fig.savefig(path, dpi=110)
