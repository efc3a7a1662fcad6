"""Summary statistics with their uncertainty, and the inverse-Gaussian mixture of search times."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from swarm.arrays import FloatArray

Z95 = 1.959963984540054
"""Two-sided 95 % quantile of the standard normal."""


@dataclass(frozen=True)
class MeanCI:
    """Sample mean with a 95 % confidence interval (normal approximation, ``n`` samples)."""

    mean: float
    low: float
    high: float
    n: int

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2.0


def mean_ci(values: npt.ArrayLike) -> MeanCI:
    """Mean of ``values`` with its 95 % interval ``mean ± 1.96 s/√n`` (NaN when empty)."""
    x = np.asarray(values, dtype=float)
    n = x.size
    if n == 0:
        return MeanCI(math.nan, math.nan, math.nan, 0)
    m = float(x.mean())
    half = Z95 * float(x.std(ddof=1)) / math.sqrt(n) if n > 1 else math.inf
    return MeanCI(m, m - half, m + half, n)


def paired_difference_ci(x: npt.ArrayLike, y: npt.ArrayLike) -> MeanCI:
    """Mean of the paired differences ``x_i - y_i`` with its 95 % interval (normal, as :func:`mean_ci`).

    Run ``i`` of both samples shares its seed (common random numbers): the interval is that of the mean of
    the ``n`` differences, narrower than the two samples' intervals when the runs are correlated.
    """
    a = np.asarray(x, dtype=float)
    b = np.asarray(y, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"x and y must be paired 1-D samples of the same length, got {a.shape}, {b.shape}")
    return mean_ci(a - b)


def paired_ratio_ci(
    numerator: npt.ArrayLike, denominator: npt.ArrayLike, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float, float]:
    """``mean(numerator) / mean(denominator)`` with its 95 % percentile-bootstrap interval.

    Run ``i`` of both samples is drawn together (paired: the same seed, as with common random
    numbers), which the interval's width reflects. The resampling is seeded: the same inputs give
    the same interval. Returns ``(ratio, low, high)``.
    """
    x = np.asarray(numerator, dtype=float)
    y = np.asarray(denominator, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError(f"numerator and denominator must be paired 1-D samples of >= 2 runs, got {x.shape}, {y.shape}")
    picks = np.random.default_rng(seed).integers(x.size, size=(resamples, x.size))
    ratios = x[picks].mean(axis=1) / y[picks].mean(axis=1)
    low, high = np.quantile(ratios, [0.025, 0.975])
    return float(x.mean() / y.mean()), float(low), float(high)


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (``(nan, nan)`` when ``n = 0``)."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def inverse_gaussian_pdf(x: npt.ArrayLike, mu: float, lam: float) -> FloatArray:
    """Density of the inverse Gaussian ``IG(μ, λ)``."""
    x = np.asarray(x, dtype=float)
    density: FloatArray = np.sqrt(lam / (2 * math.pi * x**3)) * np.exp(-lam * (x - mu) ** 2 / (2 * mu * mu * x))
    return density


@dataclass(frozen=True)
class IGMixture:
    """A mixture of inverse Gaussians ``Σ w_i IG(μ_i, λ_i)``, components sorted by ``μ``."""

    weights: tuple[float, ...]
    mus: tuple[float, ...]
    lams: tuple[float, ...]
    log_likelihood: float
    iterations: int

    def pdf(self, x: npt.ArrayLike) -> FloatArray:
        terms = (w * inverse_gaussian_pdf(x, m, s) for w, m, s in zip(self.weights, self.mus, self.lams))
        # zeros rather than sum's default 0: the same values (0 + the first term), typed as an array
        return sum(terms, np.zeros(np.shape(x)))


def fit_ig_mixture(samples: npt.ArrayLike, components: int = 2, iterations: int = 2000, tol: float = 1e-9) -> IGMixture:
    """Maximum-likelihood mixture of inverse Gaussians by EM (closed-form M-step).

    Components start from equal-count slices of the sorted samples.
    """
    x = np.sort(np.asarray(samples, dtype=float))
    if x.size < 2 * components or np.any(x <= 0):
        raise ValueError(f"samples must hold at least {2 * components} positive values")
    parts = np.array_split(x, components)
    w = np.full(components, 1.0 / components)
    mu = np.array([part.mean() for part in parts])
    lam = np.array([1.0 / max(np.mean(1.0 / part - 1.0 / part.mean()), 1e-12) for part in parts])
    previous = -math.inf
    iteration = 0
    while iteration < iterations:
        iteration += 1
        dens = w[:, None] * np.stack([inverse_gaussian_pdf(x, m, s) for m, s in zip(mu, lam)])
        total = dens.sum(axis=0) + 1e-300
        loglik = float(np.log(total).sum())
        resp = dens / total
        nk = resp.sum(axis=1) + 1e-300
        w = nk / x.size
        mu = (resp @ x) / nk
        lam = nk / np.maximum((resp * (1.0 / x[None, :] - 1.0 / mu[:, None])).sum(axis=1), 1e-300)
        if abs(loglik - previous) <= tol * abs(loglik):
            break
        previous = loglik
    order = np.argsort(mu)
    return IGMixture(
        weights=tuple(float(v) for v in w[order]),
        mus=tuple(float(v) for v in mu[order]),
        lams=tuple(float(v) for v in lam[order]),
        log_likelihood=loglik,
        iterations=iteration,
    )
