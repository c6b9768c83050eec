"""Tests of suspsim.steady against processes whose answers are known independently."""

import dataclasses

import numpy as np
import pytest
from scipy.signal import lfilter

from suspsim.steady import (
    DRIFT_LEVEL,
    MIN_N_EFF,
    SteadyWindow,
    assess,
    batch_means,
    detect_window,
    equilibration_start,
    mser_truncation,
    series_stats,
    statistical_inefficiency,
    steady_stats,
    trend_test,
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


# 6. statistical inefficiency ------------------------------------------------------------------


def ar1_phi(rng: np.random.Generator, phi: float, shape: tuple[int, ...]) -> np.ndarray:
    """Stationary AR(1) of unit variance along the last axis; g = (1 + phi) / (1 - phi)."""
    e = rng.standard_normal(shape) * np.sqrt(1.0 - phi**2)
    y, _ = lfilter([1.0], [1.0, -phi], e, axis=-1, zi=phi * rng.standard_normal(shape[:-1] + (1,)))
    return y


def test_statistical_inefficiency_of_ar1():
    rng = np.random.default_rng(31)
    for phi in (0.0, 0.5, 0.9):
        g_true = (1 + phi) / (1 - phi)
        g = [statistical_inefficiency(y) for y in ar1_phi(rng, phi, (20, 20000))]
        assert np.mean(g) == pytest.approx(g_true, rel=0.08)
    assert statistical_inefficiency(np.full(100, 2.5)) == 1.0
    assert statistical_inefficiency(np.array([1.0])) == 1.0


def test_mean_removal_correction_reduces_the_bias_of_short_series():
    """n/g ~ 8: without the correction the effective samples come out ~5 too many."""
    rng = np.random.default_rng(32)
    phi, n = 0.95, 300
    g_true = (1 + phi) / (1 - phi)
    y = ar1_phi(rng, phi, (400, n))
    raw = np.mean([statistical_inefficiency(r, fitted=0) for r in y])
    corrected = np.mean([statistical_inefficiency(r) for r in y])
    assert raw < 0.8 * g_true  # the bias the correction is for
    assert abs(corrected - g_true) < 0.6 * abs(raw - g_true)


def test_error_acf_matches_spread_of_independent_means():
    rng = np.random.default_rng(33)
    phi, n = 0.9, 2000
    y = ar1_phi(rng, phi, (300, n))
    empirical = y.mean(axis=1).std(ddof=1)
    theory = np.sqrt((1 + phi) / (1 - phi) / n)
    assert empirical == pytest.approx(theory, rel=0.12)
    st = [series_stats(r) for r in y]
    assert np.sqrt(np.mean([s.error_acf**2 for s in st])) == pytest.approx(theory, rel=0.1)
    assert all(s.error == s.error_acf for s in st)  # the reported error
    assert np.median([s.n_eff for s in st]) == pytest.approx(n * (1 - phi) / (1 + phi), rel=0.15)


# 7. Chodera's equilibration detection -----------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_equilibration_start_cuts_an_exponential_transient(seed):
    rng = np.random.default_rng(40 + seed)
    sigma, tau = 0.1, 0.3
    strain = np.linspace(0.0, 10.0, 2001)
    y = 2.0 + 3.0 * np.exp(-strain / tau) + sigma * rng.standard_normal(strain.size)
    t0, g, n_eff = equilibration_start(y)
    assert 0.8 <= strain[t0] <= 4.0
    assert 3.0 * np.exp(-strain[t0] / tau) < 1.5 * sigma
    assert g == pytest.approx(1.0, abs=0.3)  # white noise after the transient
    assert n_eff == pytest.approx((y.size - t0) / g)
    window = detect_window(strain, {"mu": y}, 0.0, method="chodera")
    assert window.start == t0 and "Chodera" in window.method


def test_equilibration_start_agrees_with_pymbar():
    timeseries = pytest.importorskip("pymbar.timeseries")
    rng = np.random.default_rng(41)
    same = 0
    for _ in range(10):
        y = ar1_phi(rng, 0.9, (300,)) + 3.0 * np.exp(-np.arange(300) / 30)
        for t0 in (0, 60, 150):
            assert statistical_inefficiency(y[t0:], fitted=0, estimator="first-zero") == (
                pytest.approx(timeseries.statistical_inefficiency(y[t0:], fast=False), rel=1e-12))
        own = equilibration_start(y, estimator="first-zero", max_candidates=300, min_tail=2)[0]
        theirs = int(timeseries.detect_equilibration(y, fast=False)[0])
        # pymbar counts n_eff as (n - t0 + 1) / g, one sample more: the argmax may move by one
        assert abs(own - theirs) <= 1
        same += own == theirs
    assert same >= 8


# 8. trend test --------------------------------------------------------------------------------


def test_trend_test_false_alarms_on_stationary_correlated_series():
    """At DRIFT_LEVEL the measured rate is 2–5 % on AR(1) with n/g >= 10; ignoring the
    correlation (g = 1) would reject ~60 % of these series."""
    rng = np.random.default_rng(50)
    y = ar1_phi(rng, 0.9, (300, 700))  # n/g ~ 37
    p = np.array([trend_test(r)[2] for r in y])
    assert np.mean(p < DRIFT_LEVEL) < 0.06
    assert np.mean(p < 0.5) > 0.35  # p is not stuck near 1 (a test that never rejects)


def test_trend_test_detects_a_drift_and_measures_it():
    rng = np.random.default_rng(51)
    n, phi = 700, 0.9
    se = np.sqrt((1 + phi) / (1 - phi) / n)  # error of the window mean
    line = np.linspace(0.5, -0.5, n)
    y = ar1_phi(rng, phi, (200, n)) + 12 * se * line  # falls by 12 standard errors
    out = np.array([trend_test(r) for r in y])
    assert np.mean(out[:, 2] < DRIFT_LEVEL) > 0.8  # measured ~0.9
    assert np.mean(out[:, 0]) == pytest.approx(-12 * se, rel=0.1)
    assert np.all(out[:, 1] < 2.0)  # t has the sign of the fall
    change, t, p, _ = trend_test(np.full(50, 1.0))
    assert (change, t, p) == (0.0, 0.0, 1.0)


# 9. assess: window, statistics, and the reasons for "not steady" ----------------------------------


def test_assess_a_steady_run():
    """A typical steady run. (Two tested series each have a ~3–5 % chance of a false drift
    alarm, measured in test_trend_test_false_alarms_...; this seed is not one of them.)"""
    rng = np.random.default_rng(61)  # seed 60 is such a false alarm (mu, p = 0.006)
    strain = np.linspace(0.0, 10.0, 1001)
    mu = 0.4 + 0.3 * np.exp(-strain / 0.3) + 0.02 * ar1_phi(rng, 0.8, (1001,))
    phi = 0.58 - 0.02 * np.exp(-strain / 0.3) + 0.002 * ar1_phi(rng, 0.8, (1001,))
    other = np.full(1001, np.nan)
    res = assess(strain, {"mu": mu, "phi": phi, "T_x": 2 * mu, "undefined": other}, 1.0,
                 tested=("mu", "phi"))
    assert res.steady and res.reason == "" and res.tested == ("mu", "phi")
    window = detect_window(strain, {"mu": mu, "phi": phi}, 1.0)
    assert res.window == window  # MSER over the tested series only
    values = res.values()
    assert list(values) == ["mu", "phi", "T_x", "undefined"]
    assert values["mu"][0] == pytest.approx(0.4, abs=3 * values["mu"][1])
    assert values["T_x"][0] == pytest.approx(2 * values["mu"][0])
    assert all(np.isnan(values["undefined"]))
    s = res.stats["mu"]
    assert s.n == window.stop - window.start and s.n_eff == pytest.approx(s.n / s.g)
    assert 4 < s.g < 14  # AR(1) with phi = 0.8: g = 9
    assert s.error_batch > 0 and s.error == s.error_acf


def test_assess_too_short_a_run():
    strain = np.linspace(0.0, 1.06, 107)  # 7 samples at strain >= 1
    res = assess(strain, {"mu": np.ones(107), "phi": np.ones(107)}, 1.0)
    assert not res.steady and res.window is None
    assert "only 7 samples after strain 1 (need 10)" in res.reason
    assert all(np.isnan(v).all() for v in res.values().values())
    assert set(res.values()) == {"mu", "phi"}


def test_assess_too_few_effective_samples_names_the_series():
    """mu decorrelates quickly; phi only once per ~200 samples: 500 samples are ~2.5 of it."""
    rng = np.random.default_rng(61)
    strain = np.linspace(1.0, 6.0, 500)
    mu = 0.4 + 0.02 * rng.standard_normal(500)
    phi = 0.58 + 0.01 * ar1_phi(rng, 0.99, (500,))
    res = assess(strain, {"mu": mu, "phi": phi}, 1.0)
    assert not res.steady
    assert res.reason.startswith("phi has only ") and "effective samples" in res.reason
    assert "mu" not in res.reason
    assert res.stats["phi"].n_eff < MIN_N_EFF <= res.stats["mu"].n_eff


def test_assess_reports_a_drift_like_the_reported_one():
    """mu falls from 3.17 to 2.71 over the window, noise 0.05 (g = 19): not steady, and the
    reason is the drift (the drift also makes n_eff about the mean small, which must not
    hide it). Measured: 100 % flagged, 93 % with the drift as the reason."""
    n = 700
    strain = np.linspace(8.0, 15.0, n)
    line = np.linspace(3.17, 2.71, n)
    rng = np.random.default_rng(62)
    results = [assess(strain, {"mu": line + 0.05 * ar1_phi(rng, 0.9, (n,))}, 8.0)
               for _ in range(20)]
    assert not any(r.steady for r in results)
    drifts = [r for r in results if r.reason.startswith("mu still drifts: it changes by -0.")]
    assert len(drifts) >= 16
    assert all("standard errors of that change" in r.reason for r in drifts)
    s = drifts[0].stats["mu"]
    assert s.drift_p < DRIFT_LEVEL and s.drift < -0.2 and s.drift_n_eff >= MIN_N_EFF
    # the same noise without the drift is steady
    flat = [assess(strain, {"mu": 2.99 + 0.05 * ar1_phi(rng, 0.9, (n,))}, 8.0)
            for _ in range(20)]
    assert sum(r.steady for r in flat) >= 16  # ~4 % false alarms expected


def test_assess_methods_and_errors():
    rng = np.random.default_rng(63)
    strain = np.linspace(0.0, 10.0, 2001)
    y = 2.0 + 3.0 * np.exp(-strain / 0.3) + 0.1 * rng.standard_normal(strain.size)
    chod = assess(strain, {"mu": y}, 0.0, method="chodera")
    assert chod.window.start == equilibration_start(y)[0] and chod.steady
    assert assess(strain, {"mu": y}, 0.0).window == detect_window(strain, {"mu": y}, 0.0)
    with pytest.raises(ValueError, match="method"):
        assess(strain, {"mu": y}, 0.0, method="other")
    with pytest.raises(ValueError, match="tested"):
        assess(strain, {"mu": y}, 0.0, tested=("phi",))
    with pytest.raises(ValueError, match="shape"):
        assess(strain, {"mu": y[:-1]}, 0.0)
    with pytest.raises(ValueError):
        assess(strain, {})


def test_assess_a_tested_series_without_finite_samples():
    strain = np.linspace(0.0, 5.0, 501)
    res = assess(strain, {"mu": np.ones(501), "phi": np.full(501, np.nan)}, 1.0)
    assert not res.steady and "phi has no finite sample in the window" in res.reason
    assert res.stats["mu"].mean == 1.0 and res.stats["mu"].error == 0.0


def test_campaign_check_and_assess_agree_on_the_fewest_samples():
    from suspsim.campaign_file import MIN_STEADY_SAMPLES
    from suspsim.steady import MIN_SAMPLES

    assert MIN_STEADY_SAMPLES == MIN_SAMPLES


def test_assess_says_to_which_strain_a_short_run_must_shear():
    """The advised strain gives the window min_n_eff effective samples at the measured g,
    it is in the reason, and on AR(1) series (true g = 19) it is a fair lower bound: the
    median advised window is 0.5-1.1 of the true 190 samples, and about half of the runs
    sheared to it are steady."""
    rng = np.random.default_rng(3)
    spacing, min_strain, true_window = 0.01, 1.5, MIN_N_EFF * (1 + PHI) / (1 - PHI)
    strain = np.arange(2000) * spacing
    advised, steady_after = [], []
    for _ in range(60):
        y = ar1(rng, (2000,))
        res = assess(strain[:250], {"mu": y[:250]}, min_strain)
        if res.steady or not np.isfinite(res.strain_needed):
            continue  # steady already, or drifting: no strain to advise
        w, s = res.window, res.stats["mu"]
        # the definition: ceil(min_n_eff g) samples from the window's start
        samples = (res.strain_needed - w.strain_start) / spacing + 1
        assert samples == pytest.approx(np.ceil(MIN_N_EFF * s.g), abs=1e-6)
        assert res.strain_needed > w.strain_end
        assert f"shear to strain {res.strain_needed:.3g} at least" in res.reason
        advised.append(samples)
        stop = round(res.strain_needed / spacing) + 1
        steady_after.append(assess(strain[:stop], {"mu": y[:stop]}, min_strain).steady)
    assert len(advised) >= 20
    assert 0.5 * true_window <= np.median(advised) <= 1.1 * true_window
    assert 0.35 <= np.mean(steady_after) <= 0.9


def test_a_steady_or_drifting_run_has_no_strain_to_advise():
    rng = np.random.default_rng(5)
    strain = np.linspace(1.0, 11.0, 1000)
    assert np.isnan(assess(strain, {"mu": rng.standard_normal(1000)}, 1.0).strain_needed)
    res = assess(np.linspace(0.0, 1.06, 107), {"mu": np.ones(107)}, 1.0)
    assert res.strain_needed == pytest.approx(1.0 + 9 * 0.01)  # ten samples after 1
    assert "shear to strain 1.09 at least" in res.reason
