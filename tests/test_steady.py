"""Tests of suspsim.steady against processes whose answers are known independently."""

import dataclasses

import numpy as np
import pytest
from scipy.signal import lfilter

from suspsim.steady import (
    SteadyWindow,
    batch_means,
    detect_window,
    mser_truncation,
    steady_stats,
)

PHI = 0.9
VAR_INF = 1.0 / (1.0 - PHI**2)  # stationary variance of AR(1) with unit noise


def ar1(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Stationary AR(1) y_t = PHI y_{t-1} + e_t, e_t ~ N(0, 1), along the last axis."""
    e = rng.standard_normal(shape)
    # Start from the stationary distribution so there is no transient at all.
    y_prev = rng.normal(0.0, np.sqrt(VAR_INF), shape[:-1] + (1,))
    y, _ = lfilter([1.0], [1.0, -PHI], e, axis=-1, zi=PHI * y_prev)
    return y


def sigma_mean_theory(n: int) -> float:
    """Std of the mean of n AR(1) samples for large n: var_inf * (1 + phi) / (1 - phi) / n."""
    return float(np.sqrt(VAR_INF * (1 + PHI) / (1 - PHI) / n))


def mser_brute(y: np.ndarray, m: int, max_fraction: float = 0.5) -> int:
    """Direct O(n^2) MSER-m, written from the definition, to check the cumsum version."""
    k = len(y) // m
    z = [np.mean(y[j * m : (j + 1) * m]) for j in range(k)]
    best, best_d = np.inf, 0
    for d in range(int(max_fraction * k) + 1):
        tail = np.array(z[d:])
        value = np.sum((tail - tail.mean()) ** 2) / (k - d) ** 2
        if value < best:
            best, best_d = value, d
    return best_d * m


# 1. batch-means errors on a correlated process ------------------------------------------


def test_batch_means_error_matches_spread_of_independent_ar1_means():
    rng = np.random.default_rng(12345)
    n = 2000
    y = ar1(rng, (200, n))
    empirical = y.mean(axis=1).std(ddof=1)  # spread over 200 independent realisations
    errors = np.array([batch_means(row)[1] for row in y])
    estimate = np.sqrt(np.mean(errors**2))
    naive = np.mean(y.std(axis=1) / np.sqrt(n))
    theory = sigma_mean_theory(n)

    assert empirical == pytest.approx(theory, rel=0.15)  # the generator itself is right
    assert estimate == pytest.approx(empirical, rel=0.25)
    assert estimate == pytest.approx(theory, rel=0.25)
    assert estimate >= 3 * naive  # naive std/sqrt(n) ignores the correlation (~4.4x here)


def test_batch_means_adapts_the_batches_to_a_slow_correlation():
    """A correlation time of ~400 samples in a window of 4000 (as φ(γ) of a sheared packing
    over a few strains): 20 fixed batches underestimate the error by ~40 %; halving the
    batches while their means stay correlated recovers most of it (5 batches of two
    correlation times still leave ~20 % too little: the window is only ten times the
    correlation time)."""
    rng = np.random.default_rng(2)
    phi, n = 0.995, 4000
    e = rng.standard_normal((300, n))
    y0 = rng.normal(0.0, np.sqrt(1.0 / (1.0 - phi**2)), (300, 1))
    y, _ = lfilter([1.0], [1.0, -phi], e, axis=-1, zi=phi * y0)
    theory = np.sqrt((1 + phi) / (1 - phi) / (1 - phi**2) / n)
    empirical = y.mean(axis=1).std(ddof=1)  # 300 realisations: ~4 % scatter
    assert empirical == pytest.approx(theory, rel=0.12)
    fixed = np.sqrt(np.mean([batch_means(r, max_lag1=None)[1] ** 2 for r in y]))
    adaptive = np.sqrt(np.mean([batch_means(r)[1] ** 2 for r in y]))
    assert fixed < 0.7 * theory  # what the fixed 20 batches gave
    assert 0.72 * theory < adaptive < 1.1 * theory
    assert adaptive > 1.2 * fixed


def test_batch_means_error_of_one_long_ar1_series():
    y = ar1(np.random.default_rng(7), (20000,))
    mean, error = batch_means(y, n_batches=100, max_lag1=None)  # ~7 % scatter of the error
    assert error == pytest.approx(sigma_mean_theory(y.size), rel=0.25)
    assert error >= 3 * y.std() / np.sqrt(y.size)
    assert abs(mean) < 4 * sigma_mean_theory(y.size)


def test_batch_means_layout_keeps_the_end_and_handles_short_series():
    y = np.arange(45.0)  # 20 batches of 2; the 5 leading samples are dropped
    z = np.array([y[5 + 2 * j : 7 + 2 * j].mean() for j in range(20)])
    mean, error = batch_means(y, max_lag1=None)  # a ramp: its batch means are correlated
    assert mean == pytest.approx(z.mean())
    assert error == pytest.approx(np.std(z, ddof=1) / np.sqrt(20))

    y = np.array([1.0, 2.0, 4.0, 8.0, 16.0])  # < 2 * n_batches: 2 batches of >= 2 samples
    mean, error = batch_means(y, min_batch=2, max_lag1=None)
    assert mean == pytest.approx(np.mean([3.0, 12.0]))
    assert error == pytest.approx(np.std([3.0, 12.0], ddof=1) / np.sqrt(2))

    mean, error = batch_means(np.array([3.0]))
    assert mean == 3.0 and np.isnan(error)


# 2. truncation of an initial transient ---------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_exponential_transient_is_cut_after_it_decays(seed):
    rng = np.random.default_rng(seed)
    sigma, tau = 0.1, 0.3
    strain = np.linspace(0.0, 10.0, 2001)
    y = 2.0 + 3.0 * np.exp(-strain / tau) + sigma * rng.standard_normal(strain.size)
    window = detect_window(strain, {"mu": y}, min_strain=0.0)

    assert 0.8 <= window.strain_start <= 3.0
    # the remaining transient is at most of the order of the noise level
    assert 3.0 * np.exp(-window.strain_start / tau) < 1.5 * sigma
    assert window.stop == strain.size and window.strain_end == strain[-1]
    mean, error = steady_stats({"mu": y}, window)["mu"]
    assert abs(mean - 2.0) < 3 * error


def test_mser_matches_brute_force_definition():
    rng = np.random.default_rng(3)
    for n, m in [(37, 1), (200, 5), (503, 5), (1000, 10)]:
        y = np.exp(-np.arange(n) / (n / 8)) + 0.3 * rng.standard_normal(n)
        assert mser_truncation(y, m) == mser_brute(y, m)
        assert mser_truncation(y, m, max_fraction=0.2) == mser_brute(y, m, 0.2)


# 3. stationary and degenerate series -----------------------------------------------------


def test_white_noise_truncation_is_small():
    rng = np.random.default_rng(11)
    cuts = [mser_truncation(rng.standard_normal(2000)) for _ in range(20)]
    assert max(cuts) <= 0.1 * 2000


def test_constant_and_short_series():
    y = np.full(500, 0.7)
    assert mser_truncation(y) == 0
    mean, error = batch_means(y)
    assert mean == pytest.approx(0.7) and error == 0.0
    window = detect_window(np.linspace(0, 5, 500), {"phi": y}, min_strain=1.0)
    assert steady_stats({"phi": y}, window)["phi"][1] == 0.0
    assert mser_truncation(np.arange(9.0), batch_size=5) == 0  # fewer than 2 batches


# 4. detect_window ---------------------------------------------------------------------------


def test_detect_window_rejects_too_little_data():
    strain = np.linspace(0.0, 2.0, 50)
    with pytest.raises(ValueError, match="min_strain"):
        detect_window(strain, {"mu": np.ones(50)}, min_strain=5.0)
    with pytest.raises(ValueError, match="need 10"):
        detect_window(strain, {"mu": np.ones(50)}, min_strain=1.85)  # only 4 samples
    with pytest.raises(ValueError):
        detect_window(strain, {})


def test_detect_window_takes_the_latest_truncation_and_maps_indices():
    rng = np.random.default_rng(5)
    strain = np.linspace(0.0, 20.0, 4001)
    noise = 0.05 * rng.standard_normal((2, strain.size))
    fast = 0.6 + 2.0 * np.exp(-strain / 0.5) + noise[0]  # settled by strain ~ 2
    slow = 0.55 - 1.0 * np.exp(-strain / 1.5) + noise[1]  # settled by strain ~ 5
    min_strain = 1.0
    first = int(np.argmax(strain >= min_strain))
    own = [first + mser_truncation(y[first:]) for y in (fast, slow)]
    assert own[1] > own[0]

    window = detect_window(strain, {"mu": fast, "phi": slow}, min_strain=min_strain)
    assert window.start == max(own)
    assert window.strain_start == strain[window.start]
    assert window.strain_start > 3.0
    assert "MSER-5" in window.method
    assert detect_window(strain, {"phi": slow, "mu": fast}, min_strain).start == window.start
    with pytest.raises(dataclasses.FrozenInstanceError):
        window.start = 0  # type: ignore[misc]


# 5. steady_stats ------------------------------------------------------------------------------


def test_steady_stats_ignores_nans():
    rng = np.random.default_rng(9)
    y = 1.5 + 0.1 * rng.standard_normal(1000)
    holed = y.copy()
    holed[::7] = np.nan
    window = SteadyWindow(100, 1000, 1.0, 10.0, "test")

    stats = steady_stats({"mu": holed, "empty": np.full(1000, np.nan)}, window)
    kept = y[100:][~np.isnan(holed[100:])]
    assert stats["mu"] == pytest.approx(batch_means(kept))
    assert stats["mu"][0] == pytest.approx(1.5, abs=0.05) and stats["mu"][1] > 0
    assert all(np.isnan(stats["empty"]))


def test_detect_window_skips_nans_in_a_series():
    rng = np.random.default_rng(21)
    strain = np.linspace(0.0, 10.0, 2001)
    y = 2.0 + 3.0 * np.exp(-strain / 0.3) + 0.1 * rng.standard_normal(strain.size)
    holed = y.copy()
    holed[::50] = np.nan  # e.g. samples where an observable was undefined
    window = detect_window(strain, {"mu": holed}, min_strain=0.0)
    assert np.isfinite(holed[window.start])  # the cut is mapped onto a finite sample
    assert 0.8 <= window.strain_start <= 3.0
    assert 3.0 * np.exp(-window.strain_start / 0.3) < 0.15


def test_detect_window_only_looks_beyond_min_strain():
    # A step in shear rate at strain 6 restarts the transient; earlier data are irrelevant.
    rng = np.random.default_rng(17)
    strain = np.linspace(0.0, 10.0, 2001)
    y = 1.0 + 0.1 * rng.standard_normal(strain.size)
    after = strain >= 6.0
    y[after] += 1.0 + 3.0 * np.exp(-(strain[after] - 6.0) / 0.3)
    window = detect_window(strain, {"mu": y}, min_strain=6.0)
    assert 6.8 <= window.strain_start <= 8.0
    assert 3.0 * np.exp(-(window.strain_start - 6.0) / 0.3) < 0.15
