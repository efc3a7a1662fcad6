"""Monte Carlo evaluation (declared rate and mean search time at a = 4) and the statistics."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from swarm.montecarlo import Scenario, iterate_runs, monte_carlo
from swarm.params import SearchParams
from swarm.stats import fit_ig_mixture, inverse_gaussian_pdf, mean_ci, paired_ratio_ci, wilson
from swarm.world import PAPER_TARGET

# Reference at a = 4, target (35, 60), random start, seeds 0..399, measured once with
#   swarm-search mc --a 4 --runs 400 --json --no-progress --workers 2
# -> declared 400/400, mean search time 315.56, 95% CI [281.49, 349.63] (half-width 34.07).
REF_MEAN = 315.56
REF_HALF_WIDTH = 34.07
REF_RUNS = 400

SUMMARY_KEYS = {"runs", "declared_rate", "correct_rate", "mean_search_time", "median_search_time", "runs_per_second"}


@pytest.fixture(scope="module")
def mc_a4():
    # seeds 10000..10099: independent of the reference's seeds 0..399
    scenario = Scenario(params=SearchParams(a=4.0), target=PAPER_TARGET)
    return monte_carlo(scenario, 100, base_seed=10_000, workers=2)


@pytest.mark.slow
def test_declared_rate_and_mean_search_time_at_a4(mc_a4):
    s = mc_a4.summary()
    assert s["runs"] == 100
    assert s["declared_rate"] >= 0.97
    assert s["correct_rate"] >= 0.97
    # Standard deviation of one run's search time from the reference CI: sd = hw / 1.96 * sqrt(400)
    # = 348. The difference of a 100-run mean and the 400-run reference has standard error
    # sqrt(sd^2/100 + sd^2/400) = 39; allow 3.5 of them (about 136 a.u.).
    sd = REF_HALF_WIDTH / 1.959964 * math.sqrt(REF_RUNS)
    tolerance = 3.5 * math.sqrt(sd**2 / 100 + sd**2 / REF_RUNS)
    assert abs(s["mean_search_time"] - REF_MEAN) < tolerance
    assert s["median_search_time"] < s["mean_search_time"]  # heavy right tail (Fig. 3)
    # the interval is the normal one, mean +- 1.96 s / sqrt(n), over the search times of the runs that declared
    times = mc_a4.times()
    half = 1.959964 * times.std(ddof=1) / math.sqrt(times.size)
    assert s["mean_search_time_ci95"] == pytest.approx([times.mean() - half, times.mean() + half], rel=1e-6)


def test_summary_keys_and_consistency(mc_a4):
    s = mc_a4.summary()
    assert (SUMMARY_KEYS | {"params"}).issubset(s)
    assert s["params"] == SearchParams(a=4.0).to_dict()
    assert s["runs_per_second"] > 0
    rows = mc_a4.rows
    assert [r["seed"] for r in rows] == list(range(10_000, 10_100))
    assert s["declared_rate"] == sum(r["declared"] for r in rows) / 100
    times = [r["search_time"] for r in rows if r["declared"]]
    assert s["mean_search_time"] == pytest.approx(np.mean(times))
    assert s["median_search_time"] == pytest.approx(np.median(times))
    assert s["target"] == list(PAPER_TARGET)
    json.dumps(s)  # serialisable


def test_write_creates_runs_csv_and_summary_json(mc_a4, tmp_path):
    out = mc_a4.write(tmp_path / "mc")
    with (out / "runs.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 100
    assert int(rows[0]["seed"]) == 10_000
    assert float(rows[5]["search_time"]) == mc_a4.rows[5]["search_time"]
    summary = json.loads((out / "summary.json").read_text())
    assert (SUMMARY_KEYS | {"params"}).issubset(summary)
    assert summary["runs"] == 100


def test_workers_do_not_change_the_rows():
    scenario = Scenario(params=SearchParams(b=40, a=2.0), target=(30, 10))
    one = monte_carlo(scenario, 24, base_seed=3, workers=1)
    two = monte_carlo(scenario, 24, base_seed=3, workers=2)
    assert one.rows == two.rows
    assert len({r["search_time"] for r in one.rows}) > 20
    # common random numbers: the same seeds give the same targets and starts for another policy
    other = monte_carlo(Scenario(params=scenario.params, policy="random", target=(30, 10)), 24, base_seed=3, workers=1)
    assert [(r["start_x"], r["start_y"]) for r in other.rows] == [(r["start_x"], r["start_y"]) for r in one.rows]


def test_bad_run_counts_raise():
    with pytest.raises(ValueError, match="runs"):
        list(iterate_runs(Scenario(), 0))
    with pytest.raises(ValueError, match="workers"):
        list(iterate_runs(Scenario(), 3, workers=0))


# --- stats ---------------------------------------------------------------------------------------


def test_wilson_against_hand_computation():
    # 8 successes in 10, z = 1.96: centre (0.8 + z^2/20) / (1 + z^2/10) = 0.71674,
    # half-width z sqrt(0.016 + z^2/400) / (1 + z^2/10) = 0.22658 -> [0.49016, 0.94332]
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.49016, abs=1e-4)
    assert hi == pytest.approx(0.94332, abs=1e-4)
    lo, hi = wilson(0, 50)
    assert lo == pytest.approx(0.0, abs=1e-15) and hi == pytest.approx(1.959964**2 / (50 + 1.959964**2), rel=1e-6)
    # 997 in 1000: centre (0.997 + z^2/2000) / (1 + z^2/1000) = 0.995098, half-width
    # z sqrt(0.997 * 0.003 / 1000 + z^2/4e6) / (1 + z^2/1000) = 0.003881 -> [0.991217, 0.998979], not clipped at 1
    lo, hi = wilson(997, 1000)
    assert lo == pytest.approx(0.991217, abs=1e-6)
    assert hi == pytest.approx(0.998979, abs=1e-6)
    assert all(math.isnan(v) for v in wilson(0, 0))


def test_mean_ci():
    ci = mean_ci(np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    half = 1.959964 * math.sqrt(2.5) / math.sqrt(5)  # sample sd sqrt(2.5)
    assert ci.mean == 3.0 and ci.n == 5
    assert ci.low == pytest.approx(3.0 - half, rel=1e-6)
    assert ci.high == pytest.approx(3.0 + half, rel=1e-6)
    assert ci.half_width == pytest.approx(half, rel=1e-6)
    assert math.isnan(mean_ci(np.array([])).mean)
    assert mean_ci(np.array([2.0])).half_width == math.inf


def test_paired_ratio_ci_covers_the_ratio_and_pairing_narrows_it():
    rng = np.random.default_rng(4)
    difficulty = rng.exponential(100.0, size=300)  # what both modes share per seed (target, starts)
    slow = difficulty * 1.5 + rng.normal(0, 5, size=300)
    fast = difficulty + rng.normal(0, 5, size=300)
    ratio, low, high = paired_ratio_ci(slow, fast)
    assert ratio == pytest.approx(slow.mean() / fast.mean())
    assert 1.4 < low < ratio < high < 1.6
    # the same samples unpaired (one of them shuffled) give a much wider interval
    _, low_u, high_u = paired_ratio_ci(slow, rng.permutation(fast))
    assert high_u - low_u > 3 * (high - low)
    assert paired_ratio_ci(slow, fast) == (ratio, low, high)  # seeded
    with pytest.raises(ValueError, match="paired"):
        paired_ratio_ci(slow, fast[:-1])


def test_inverse_gaussian_pdf_is_a_density_with_mean_mu():
    x = np.linspace(1e-3, 60.0, 200_001)
    f = inverse_gaussian_pdf(x, 5.0, 12.0)
    dx = x[1] - x[0]
    assert np.sum(f) * dx == pytest.approx(1.0, abs=1e-4)
    assert np.sum(x * f) * dx == pytest.approx(5.0, rel=1e-3)


def test_fit_ig_mixture_recovers_two_components():
    rng = np.random.default_rng(42)
    n = 6000
    fast = rng.wald(150.0, 600.0, size=int(0.7 * n))  # IG(mu=150, lambda=600)
    slow = rng.wald(900.0, 4000.0, size=n - fast.size)  # IG(mu=900, lambda=4000)
    fit = fit_ig_mixture(rng.permutation(np.concatenate([fast, slow])))
    assert fit.weights == pytest.approx((0.7, 0.3), abs=0.03)
    assert fit.mus[0] == pytest.approx(150.0, rel=0.05)
    assert fit.mus[1] == pytest.approx(900.0, rel=0.05)
    assert fit.lams[0] == pytest.approx(600.0, rel=0.15)
    assert fit.lams[1] == pytest.approx(4000.0, rel=0.15)
    assert sum(fit.weights) == pytest.approx(1.0)
    assert np.isfinite(fit.log_likelihood) and fit.iterations >= 1
    with pytest.raises(ValueError):
        fit_ig_mixture(np.array([1.0, 2.0, -3.0, 4.0]))
