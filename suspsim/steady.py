"""Steady state of series sampled at equal strain steps: where it starts, the means and
their errors, and whether there is a steady state at all.

Entry point: :func:`assess` -> :class:`SteadyResult` (window, per-series
:class:`SeriesStats`, ``steady``, ``reason``). The older pieces stay usable on their own:
:func:`detect_window` (MSER-m truncation, White 1997, MSER-5 Franklin & White 2008, or
Chodera's maximum-n_eff start), :func:`steady_stats` and :func:`batch_means` (adaptive
non-overlapping batch means, Schmeiser 1982).

Wiring into a run (what ``runner.steady_state`` returns today, plus the verdict)::

    res = assess(samples["strain"], {k: samples[k] for k in names},
                 cfg.output.steady_min_strain, tested=("mu", "phi"))
    window, steady = res.window, res.values()  # None / NaNs when the run is too short
    status = "done" if res.steady else "unsteady"  # res.reason says why, for the user

Statistical inefficiency g (:func:`statistical_inefficiency`): g = 1 + 2 Σ ρ_k, from the
FFT autocovariance summed by Geyer's initial monotone sequence, with the bias of the
subtracted mean added back; n_eff = n/g. Even so, for n/g ≈ 7–15 the estimate is ~2–3
effective samples high and scatters by a factor ~2 (5–95 %: 7.5–32 for a true 15).

Criteria (:func:`assess`): a run is not steady if it has fewer than ``MIN_SAMPLES`` = 10
samples after ``min_strain``; if a tested series has fewer than ``MIN_N_EFF`` = 10
effective samples in the window; or if it still drifts: :func:`trend_test`, the
least-squares slope over the window against its standard error from the residuals' g,
two-sided at ``DRIFT_LEVEL`` = 0.03.

Measured on stationary AR(1) of 300–1500 samples with g = 1–99, 400 series each
(benchmarks/steady_methods.py): the trend test rejects 1.5–6 % of the series whose
estimated n_eff >= 10 (at a nominal 0.05 it would be 4–7 %, because g is estimated).
assess() calls 2–5 % of the series with a true n_eff >= 30 unsteady, and 9–15 % of those
with a true n_eff of 15–18, mostly because their estimated n_eff scatters below 10 (rates
per tested series: two independent series double them). Detection of a linear drift by k
standard errors of the window mean: k = 4: 15–23 %, k = 6: 34–39 %, k = 8: 49–57 %,
k = 12: 85–88 % — a drift below ~8 standard errors is not reliably seen by any test of
this level. The reported case (μ from 3.17 to 2.71 over a 700-sample window, μ = 2.99 ±
0.10 by batch means, i.e. noise with a stationary error of the mean ≈ 0.08, g = 39) is
flagged in 30 % of realisations (40 % if that error is 0.06; 65 % if g = 99, then mostly
for too few effective samples).

Window: MSER-5 (the default) or Chodera's maximum n_eff. Chodera (2016; pymbar's
``timeseries.detect_equilibration``) is reimplemented in :func:`equilibration_start`
(its "first-zero" g equals pymbar's to 1e-15 and the start agrees within one sample:
pymbar counts n - t0 + 1 samples), so pymbar is no dependency (it is only needed by one
test). Exponential relaxation 3·exp(-i/τ) + AR(1) of unit variance (true mean 0), 200
seeds; window: mean ± spread of its length in samples; cov: fraction of seeds with
|mean| <= error (nominal 0.68); steady: fraction that assess() calls steady:

=====================  =======  ========  =====  =====  ====  ======
case (n, τ, g)         method   window    bias   rmse   cov   steady
=====================  =======  ========  =====  =====  ====  ======
A 900, τ 50, g 19      MSER     839±45    .035   .154   .67   .94
                       Chodera  803±103   .019   .170   .62   .96
B 900, τ 50, g 99      MSER     797±111   .066   .382   .51   .68
                       Chodera  604±314   .076   .545   .33   .88
C 900, τ 200, g 19     MSER     732±84    .294   .362   .28   .70
                       Chodera  617±160   .179   .312   .34   .93
D 1400, τ 200, g 99    MSER     1181±180  .130   .372   .48   .76
                       Chodera  918±412   .100   .473   .34   .92
=====================  =======  ========  =====  =====  ====  ======

(pymbar's own detect_equilibration gives the Chodera rows within the seed scatter.)
Chodera's start has less bias after a slow transient (C), but when the correlation is
long (B, D: g ≈ 1 strain at 100 samples per strain, the case of φ in sheared packings) it
jumps to late starts where a short tail happens to look uncorrelated: windows 22–24 %
shorter and erratic (spread ±314 instead of ±111 samples), a 27–43 % larger rmse, errors
that cover the truth in a third of the seeds, and it hides drifts: by cutting into them
it flags the reported case in 8 % of realisations instead of 30 %.
MSER (at most half cut) keeps the longer window, so it is the default. Neither removes a
slow transient (C) reliably; the trend test flags 30 % of the MSER windows there (in a
side experiment a Geweke-type early-against-late comparison flagged more, but also 6–10 %
of stationary series).

Errors (:class:`SeriesStats`): ``error`` is sqrt(var·g/n) (``error_acf``); the batch-means
error is kept as ``error_batch``. With the few effective samples of these windows, batch
means has few batches and comes out 8–18 % smaller than sqrt(var·g/n), which is itself
still small when n_eff is: coverage 0.67/0.51/0.48 (A/B/D, MSER windows) against
0.61/0.42/0.41 by batch means.
"""

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


def mser_truncation(y: np.ndarray, batch_size: int = 5, max_fraction: float = 0.5) -> int:
    """MSER-m truncation point of a series.

    Parameters
    ----------
    y : np.ndarray, shape (n,)
        Finite samples at equal strain (or time) intervals.
    batch_size : int
        m, samples averaged into one batch before the MSER statistic.
    max_fraction : float
        Only the first ``max_fraction`` of the batches may be cut (MSER is erratic
        when few batches remain).

    Returns
    -------
    int
        Leading samples to discard (a multiple of m; 0 if n < 2m or y is constant).
    """
    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or not np.isfinite(y).all() or batch_size < 1 or not 0 <= max_fraction < 1:
        raise ValueError("need finite 1-d y, batch_size >= 1 and 0 <= max_fraction < 1")
    k = y.size // batch_size
    if k < 2:
        return 0
    # The trailing remainder is dropped: MSER truncates from the start.
    z = y[: k * batch_size].reshape(k, batch_size).mean(axis=1)
    if np.ptp(z) == 0.0:
        return 0  # constant: every d ties, and round-off must not pick one
    z = z - z.mean()  # centring limits cancellation in sum(z^2) - sum(z)^2 / count
    d = np.arange(int(max_fraction * k) + 1)
    tail1 = np.cumsum(z[::-1])[::-1][d]  # tail1[d] = sum_{j >= d} z_j
    tail2 = np.cumsum((z * z)[::-1])[::-1][d]
    mser = np.maximum(tail2 - tail1**2 / (k - d), 0.0) / (k - d) ** 2  # d < k, no 0-division
    return int(np.argmin(mser)) * batch_size


def batch_means(y: np.ndarray, n_batches: int = 20, min_batch: int = 1, min_batches: int = 5,
                max_lag1: float | None = 0.2) -> tuple[float, float]:
    """Mean and its standard error by non-overlapping batch means.

    Batch means are independent only if a batch is much longer than the correlation of the
    samples. Sheared packings fluctuate slowly (over about a unit of strain): 20 batches of
    a window of a few strains gave batch means with lag-1 autocorrelations of 0.4–0.9 and
    errors 1.5–2.5 times too small. So the number of batches is halved (20, 10, 5) while
    the lag-1 autocorrelation of the batch means exceeds ``max_lag1`` (the batch-size test
    of Law & Carson 1979, in its simplest form).

    Parameters
    ----------
    y : np.ndarray, shape (n,)
        Finite, (approximately) stationary samples.
    n_batches : int
        Starting number of batches b (>= 2) if ``n >= 2 * n_batches``; shorter series use
        as many batches of at least ``min_batch`` samples as fit, but at least 2.
    min_batch : int
        Minimum batch length for short series.
    min_batches : int
        The halving stops at this many batches (fewer make the error itself too uncertain).
    max_lag1 : float or None
        Largest accepted lag-1 autocorrelation of the batch means; None: keep b.

    Returns
    -------
    mean, error : float, float
        Mean of the last ``b * (n // b)`` samples (the leading remainder is dropped to
        keep the end of the window) and ``std(batch means, ddof=1) / sqrt(b)`` (nan if n < 2).
    """
    if n_batches < 2:
        raise ValueError("n_batches must be >= 2")
    y = np.asarray(y, dtype=float)
    n = y.size
    if n < 2:
        return (float(y[0]) if n == 1 else float("nan")), float("nan")
    b = n_batches if n >= 2 * n_batches else max(2, n // max(min_batch, 1))
    while True:
        z = y[n - b * (n // b) :].reshape(b, -1).mean(axis=1)
        dz = z - z[0]  # shifted: exact (mean, 0) for constant series, less cancellation
        if max_lag1 is None or b <= min_batches or _lag1(dz) <= max_lag1:
            break
        b = max(min_batches, b // 2)
    return float(z[0] + dz.mean()), float(dz.std(ddof=1) / np.sqrt(b))


def _lag1(z: np.ndarray) -> float:
    """Lag-1 autocorrelation of a short series (0 for a constant one)."""
    d = z - z.mean()
    norm = float(np.dot(d, d))
    return float(np.dot(d[1:], d[:-1]) / norm) if norm > 0 else 0.0


@dataclass(frozen=True)
class SteadyWindow:
    """Steady-state window ``series[start:stop]`` and how it was chosen."""
    start: int
    stop: int
    strain_start: float
    strain_end: float
    method: str


def detect_window(strain: np.ndarray, series: Mapping[str, np.ndarray], min_strain: float = 1.0,
                  batch_size: int = 5, method: str = "mser",
                  min_samples: int = 10) -> SteadyWindow:
    """Steady window: latest truncation over all series, up to the last sample.

    Parameters
    ----------
    strain : np.ndarray, shape (n,)
        Increasing accumulated strain of each sample.
    series : Mapping[str, np.ndarray], each of shape (n,)
        Observables (e.g. ``mu``, ``phi``); the window must be steady for all.
    min_strain : float
        MSER only looks at samples with ``strain >= min_strain``.
    batch_size : int
        Batch size m of MSER-m.
    method : {"mser", "chodera"}
        Truncation of each series: MSER-m (:func:`mser_truncation`, at most half of the
        samples) or the start that maximises n_eff (:func:`equilibration_start`).
    min_samples : int
        Fewest samples with ``strain >= min_strain``.

    Returns
    -------
    SteadyWindow
        Indices into the full arrays (non-finite samples are skipped by the truncation).

    Raises
    ------
    ValueError
        Fewer than ``min_samples`` samples at ``strain >= min_strain``, no series, a series
        of another shape, or an unknown method.
    """
    if method not in ("mser", "chodera"):
        raise ValueError(f"unknown method {method!r}")
    strain = np.asarray(strain, dtype=float)
    if not series:
        raise ValueError("no series given")
    above = np.flatnonzero(strain >= min_strain)
    if above.size == 0:
        raise ValueError(f"no sample has strain >= min_strain={min_strain:g}")
    first = int(above[0])
    if strain.size - first < min_samples:
        raise ValueError(f"only {strain.size - first} samples at strain >= {min_strain:g}; "
                         f"need {min_samples}")
    start = first
    for name, y in series.items():
        y = np.asarray(y, dtype=float)
        if y.shape != strain.shape:
            raise ValueError(f"series {name!r} has shape {y.shape}, strain {strain.shape}")
        # truncation of the finite samples only, mapped back to indices of the full array
        ok = first + np.flatnonzero(np.isfinite(y[first:]))
        if ok.size:
            cut = (mser_truncation(y[ok], batch_size) if method == "mser"
                   else equilibration_start(y[ok])[0])
            start = max(start, int(ok[cut]))
    how = (f"MSER-{batch_size} truncation" if method == "mser"
           else "start maximising n_eff (Chodera 2016)")
    return SteadyWindow(start, strain.size, float(strain[start]), float(strain[-1]),
                        f"{how} on {', '.join(series)}, max over series")


def steady_stats(series: Mapping[str, np.ndarray], window: SteadyWindow,
                 n_batches: int = 20) -> dict[str, tuple[float, float]]:
    """Batch-means mean and standard error of each series over ``window``.

    Parameters
    ----------
    series : Mapping[str, np.ndarray], each of shape (n,)
        Observables sampled like the strain used for ``window``.
    window : SteadyWindow
        Window from :func:`detect_window`.
    n_batches : int
        Number of batches (see :func:`batch_means`).

    Returns
    -------
    dict[str, tuple[float, float]]
        ``name -> (mean, error)``; NaNs are dropped first, all-NaN gives (nan, nan).
    """
    cut = {k: np.asarray(v, dtype=float)[window.start : window.stop] for k, v in series.items()}
    return {k: batch_means(v[~np.isnan(v)], n_batches) for k, v in cut.items()}


# ---------------------------------------------------------------------------------------------
# Statistical inefficiency (integrated autocorrelation)
# ---------------------------------------------------------------------------------------------


def autocovariance(y: np.ndarray) -> np.ndarray:
    """Biased sample autocovariance c_t = (1/n) Σ_{i<n-t} d_i d_{i+t}, d = y - mean(y).

    Parameters
    ----------
    y : np.ndarray, shape (n,)
        Finite samples at equal steps.

    Returns
    -------
    np.ndarray, shape (n,)
        c_0 … c_{n-1} (units of y squared), by FFT (zero-padded to 2n: no wrap-around).
    """
    y = np.asarray(y, dtype=float)
    n = y.size
    d = y - y.mean()
    f = np.fft.rfft(d, 2 * n)
    return np.fft.irfft(f * np.conj(f), 2 * n)[:n] / n


def _geyer(c: np.ndarray) -> tuple[float, int]:
    """g from autocovariances c by Geyer's (1992) initial monotone sequence estimator, and
    the number K of lag pairs summed. The sums of adjacent pairs Γ_m = c_2m + c_2m+1 of a
    stationary process are positive and decreasing, so the sum is cut at the first
    Γ_m <= 0 and Γ is made non-increasing. This needs no window parameter and, unlike a cut
    at the first negative c_t, does not stop early on a noisy dip of one lag."""
    m = c.size // 2
    pairs = c[0 : 2 * m : 2] + c[1 : 2 * m : 2]
    bad = np.flatnonzero(pairs <= 0.0)
    pairs = np.minimum.accumulate(pairs[: bad[0] if bad.size else pairs.size])
    return max(1.0, float((2.0 * pairs.sum() - c[0]) / c[0])), pairs.size


def statistical_inefficiency(y: np.ndarray, fitted: int = 1, estimator: str = "geyer") -> float:
    """Statistical inefficiency g = 1 + 2 Σ_{k>=1} ρ_k of a stationary series, so that the
    variance of its mean is var·g/n and n/g samples are effectively independent.

    Parameters
    ----------
    y : np.ndarray, shape (n,)
        Finite samples at equal steps (residuals, if ``fitted`` > 1).
    fitted : int
        Parameters p already fitted to ``y`` (1: its mean; 2: mean and slope). Fitting them
        takes about δ = p·var·g/n out of every autocovariance, which makes g too small when
        n/g is small (~5 effective samples too many for n/g ≈ 10 on AR(1)). δ is added back
        to the lags that Geyer's sum kept (2K of them: the cut is not moved, which would
        feed back), so g solves g (1 + p g/n) = g_0 + (4K - 1) p g/n, g_0 the uncorrected
        value. 0: no correction.
    estimator : {"geyer", "first-zero"}
        "geyer": initial monotone sequence (robust, the default). "first-zero": sum up to
        the first lag > 3 where ρ_k <= 0, with weights 1 - k/n, uncorrected (pymbar's
        ``statistical_inefficiency(fast=False)``; kept to check :func:`equilibration_start`
        against pymbar).

    Returns
    -------
    float
        1 <= g <= n (dimensionless); 1 for a constant or single-sample series.
    """
    y = np.asarray(y, dtype=float)
    n = y.size
    if n < 2:
        return 1.0
    c = autocovariance(y)
    if not c[0] > 0.0:
        return 1.0
    if estimator == "first-zero":
        rho = c / c[0]
        stop = np.flatnonzero((rho <= 0.0) & (np.arange(n) > 3))
        last = int(stop[0]) if stop.size else n - 1
        return max(1.0, float(1.0 + 2.0 * rho[1:last].sum()))
    if estimator != "geyer":
        raise ValueError(f"unknown estimator {estimator!r}")
    g0, k = _geyer(c)
    if fitted > 0:
        a, b = fitted / n, 1.0 - (4 * k - 1) * fitted / n  # a g^2 + b g - g0 = 0
        root = np.sqrt(b * b + 4.0 * a * g0)
        # the positive root, in the form without cancellation for either sign of b
        g0 = 2.0 * g0 / (b + root) if b > 0 else (root - b) / (2.0 * a)
    return float(min(max(g0, 1.0), n))


def _error_acf(y: np.ndarray, g: float) -> float:
    """sqrt(var·g/n), var corrected like g for the subtracted mean (nan if n < 2)."""
    n = y.size
    if n < 2:
        return float("nan")
    return float(np.sqrt(y.var() * (1.0 + g / n) * g / n))


# ---------------------------------------------------------------------------------------------
# Chodera's (2016) equilibration detection: the start that maximises n_eff
# ---------------------------------------------------------------------------------------------


def equilibration_start(y: np.ndarray, estimator: str = "geyer", max_candidates: int = 200,
                        min_tail: int = 10) -> tuple[int, float, float]:
    """Start t0 that maximises the effective samples (n - t0)/g(y[t0:]) (Chodera 2016).

    A transient inflates the variance and the correlation of the tail that contains it, so
    n_eff(t0) rises while t0 cuts into the transient and falls once it cuts stationary data.

    Parameters
    ----------
    y : np.ndarray, shape (n,)
        Finite samples at equal steps.
    estimator : str
        g estimator (see :func:`statistical_inefficiency`; "geyer" here with ``fitted=1``,
        "first-zero" uncorrected, as pymbar).
    max_candidates : int
        t0 is scanned in steps of max(1, n // max_candidates) (cost: one FFT per candidate).
    min_tail : int
        Candidates leave at least this many samples.

    Returns
    -------
    t0, g, n_eff : int, float, float
        Samples to discard, g of y[t0:] and (n - t0)/g. A constant series gives (0, 1, n).
    """
    y = np.asarray(y, dtype=float)
    n = y.size
    if n <= min_tail or np.ptp(y) == 0.0:
        return 0, 1.0, float(n)
    fitted = 1 if estimator == "geyer" else 0
    best = (0, 1.0, -1.0)
    for t0 in range(0, n - min_tail + 1, max(1, n // max_candidates)):
        g = statistical_inefficiency(y[t0:], fitted=fitted, estimator=estimator)
        n_eff = (n - t0) / g
        if n_eff > best[2]:
            best = (t0, g, n_eff)
    return best


# ---------------------------------------------------------------------------------------------
# Drift test
# ---------------------------------------------------------------------------------------------


def trend_test(y: np.ndarray) -> tuple[float, float, float, float]:
    """Linear-trend test of a correlated series: least-squares slope b, and its standard
    error from the residuals' variance and statistical inefficiency (with the two fitted
    parameters corrected for), compared with Student's t with n_eff - 2 degrees of freedom.

    Parameters
    ----------
    y : np.ndarray, shape (n,)
        Finite samples at equal steps, n >= 3.

    Returns
    -------
    change, t, p, n_eff : float, float, float, float
        Fitted change over the window b·(n - 1) (units of y), t = b / se(b), two-sided p
        value, effective samples of the residuals. (0, 0, 1, n) for a constant series.
    """
    y = np.asarray(y, dtype=float)
    n = y.size
    if n < 3:
        raise ValueError("the trend test needs at least 3 samples")
    x = np.arange(n) - 0.5 * (n - 1)
    sxx = float(x @ x)
    slope = float(x @ (y - y.mean())) / sxx
    res = y - y.mean() - slope * x
    ss = float(res @ res)
    if ss == 0.0:
        return slope * (n - 1), (0.0 if slope == 0.0 else np.inf), float(slope == 0.0), float(n)
    g = statistical_inefficiency(res, fitted=2)
    n_eff = n / g
    se = np.sqrt(ss / (n - 2) * g / sxx)
    t = slope / se
    p = float(2.0 * stats.t.sf(abs(t), max(n_eff - 2.0, 1.0)))
    return slope * (n - 1), float(t), p, float(n_eff)


# ---------------------------------------------------------------------------------------------
# One entry point: window, statistics, and whether there is a steady state at all
# ---------------------------------------------------------------------------------------------

MIN_SAMPLES = 10
"""Fewest samples after ``min_strain`` for any window at all (campaign_file.MIN_STEADY_SAMPLES,
which campaign files are checked against, is the same number)."""
MIN_N_EFF = 10.0
"""Fewest effective samples n/g of a tested series in the window (its g is itself
uncertain below this, and the error of the mean with it)."""
DRIFT_LEVEL = 0.03
"""Two-sided significance level of the trend test. Its g is estimated, so the test rejects
stationary series a little more often than the nominal level: 0.03 keeps the measured
false-alarm rate at 1.5–6 % (see the module docstring)."""


@dataclass(frozen=True)
class SeriesStats:
    """Statistics of one series over the steady window (NaN where undefined).

    mean : window mean (finite samples only).
    error : standard error of ``mean`` that is reported (= ``error_acf``, see the module
        docstring for why).
    error_acf : sqrt(var·g/n).
    error_batch : adaptive batch means (:func:`batch_means`).
    n : finite samples in the window.
    g : statistical inefficiency (samples per independent sample).
    n_eff : n / g.
    drift : change over the window of the least-squares line (units of the series).
    drift_t : drift / its standard error (t statistic of the slope).
    drift_p : two-sided p value of ``drift_t`` (small: the series still drifts).
    drift_n_eff : effective samples of the residuals of the line (n_eff counts a drift as
        correlation: a drifting series has few effective samples about its mean, but may
        have many about its trend).
    """
    mean: float
    error: float
    error_acf: float
    error_batch: float
    n: int
    g: float
    n_eff: float
    drift: float
    drift_t: float
    drift_p: float
    drift_n_eff: float


_NAN_STATS = SeriesStats(*(float("nan"),) * 4, 0, *(float("nan"),) * 6)


@dataclass(frozen=True)
class SteadyResult:
    """Outcome of :func:`assess`.

    window : the steady window, None if there are too few samples for one.
    stats : ``name -> SeriesStats`` for every series given (NaN fields without a window).
    steady : True if every tested series passed every criterion.
    reason : "" if steady; otherwise sentences (joined by "; ") saying which criterion
        failed for which series, for a user.
    tested : the series that chose the window and were tested.
    strain_needed : for a run short of effective samples (or of samples), the strain to
        which it must shear for its window to hold them: the window's start plus
        ``min_n_eff`` times the measured statistical inefficiency g of each short series,
        in sample spacings (the largest over the tested series; a lower bound when there
        was no window). NaN when steady, or when only a drift stands in the way. g
        measured on a short window tends to be low, so this is a lower bound: on AR(1)
        series short of samples by a factor ~2, half of those sheared to it are steady.
    """
    window: SteadyWindow | None
    stats: dict[str, SeriesStats]
    steady: bool
    reason: str
    tested: tuple[str, ...]
    strain_needed: float = float("nan")

    def values(self) -> dict[str, tuple[float, float]]:
        """``name -> (mean, error)``, the form that :func:`steady_stats` returns."""
        return {k: (s.mean, s.error) for k, s in self.stats.items()}


def series_stats(y: np.ndarray) -> SeriesStats:
    """:class:`SeriesStats` of one window of samples (NaNs dropped first).

    Parameters
    ----------
    y : np.ndarray, shape (n,)
        Samples of the window.
    """
    y = np.asarray(y, dtype=float)
    y = y[np.isfinite(y)]
    n = y.size
    if n == 0:
        return _NAN_STATS
    g = statistical_inefficiency(y)
    e_acf = _error_acf(y, g)
    _, e_batch = batch_means(y)
    drift, t, p, n_res = trend_test(y) if n >= 3 else (float("nan"),) * 4
    return SeriesStats(float(y.mean()), e_acf, e_acf, e_batch, n, g, n / g, drift, t, p, n_res)


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def strain_for_n_eff(window: SteadyWindow, n: int, g: float, min_n_eff: float) -> float:
    """Strain at which a window starting where `window` does would hold `min_n_eff`
    effective samples of a series with statistical inefficiency `g` (samples per
    independent sample, as measured over the window's `n` samples): min_n_eff·g samples
    at the window's sample spacing. NaN without a usable g or spacing."""
    if not (np.isfinite(g) and g > 0 and n >= 2):
        return float("nan")
    spacing = (window.strain_end - window.strain_start) / (n - 1)
    return float(window.strain_start + (math.ceil(min_n_eff * g) - 1) * spacing)


def _longer(needed: float, reached: float) -> str:
    """The advice of a run short of effective samples: the strain to reach."""
    if not np.isfinite(needed):
        return "shear longer"
    # g from a short window tends to be low (module docstring): a lower bound
    return f"shear to strain {needed:.3g} at least ({needed - reached:.2g} more)"


def assess(strain: np.ndarray, series: Mapping[str, np.ndarray], min_strain: float = 1.0, *,
           tested: Sequence[str] | None = None, method: str = "mser",
           min_samples: int = MIN_SAMPLES, min_n_eff: float = MIN_N_EFF,
           drift_level: float = DRIFT_LEVEL, batch_size: int = 5) -> SteadyResult:
    """Steady window, per-series means and errors, and whether the run reached a steady state.

    The window starts after the latest transient of the ``tested`` series (``method``) and
    ends at the last sample. The run is *not* steady if

    1. fewer than ``min_samples`` samples have strain >= ``min_strain`` (then no window);
    2. a tested series has no finite sample in the window;
    3. a tested series still drifts: the trend test (:func:`trend_test`) rejects a
       constant mean at level ``drift_level`` (if its residuals have at least
       ``min_n_eff`` effective samples, below which the test is not calibrated);
    4. a tested series has fewer than ``min_n_eff`` effective samples n/g in the window.

    Every failure is reported, one clause per series (the first that applies).

    Parameters
    ----------
    strain : np.ndarray, shape (n,)
        Increasing accumulated strain of each sample.
    series : Mapping[str, np.ndarray], each of shape (n,)
        Observables; all are averaged over the window.
    min_strain : float
        The window starts at the earliest at this strain.
    tested : sequence of str or None
        Series that choose the window and are tested (e.g. ``("mu", "phi")``); None: all.
    method : {"mser", "chodera"}
        Window start: "mser" is MSER-``batch_size`` truncation (:func:`mser_truncation`,
        cuts at most half; the default, see the module docstring for why); "chodera"
        maximises n_eff (:func:`equilibration_start`).
    min_samples, min_n_eff, drift_level : int, float, float
        The criteria above.
    batch_size : int
        m of MSER-m (``method="mser"`` only).

    Returns
    -------
    SteadyResult
        ``result.values()`` is the ``{name: (mean, error)}`` of :func:`steady_stats`;
        ``result.window`` is None and the values NaN if there is no window.

    Raises
    ------
    ValueError
        No series, a tested name not in ``series``, or a series of another shape than
        ``strain`` (programming errors, not properties of the run).
    """
    strain = np.asarray(strain, dtype=float)
    tested = tuple(series) if tested is None else tuple(tested)
    if not series or not tested:
        raise ValueError("no series given")
    for name in tested:
        if name not in series:
            raise ValueError(f"tested series {name!r} is not among {list(series)}")
    for name, y in series.items():
        if np.shape(y) != strain.shape:
            raise ValueError(f"series {name!r} has shape {np.shape(y)}, strain {strain.shape}")
    n_after = int(np.count_nonzero(strain >= min_strain))
    if n_after < min_samples:
        nan = {k: _NAN_STATS for k in series}
        # at least min_samples samples after min_strain, each of them independent at best
        spacing = float(np.median(np.diff(strain))) if strain.size >= 2 else float("nan")
        needed = min_strain + (max(min_samples, math.ceil(min_n_eff)) - 1) * spacing
        reached = float(strain[-1]) if strain.size else 0.0
        advice = (f": shear to strain {needed:.3g} at least" if np.isfinite(needed)
                  and needed > reached else "")
        reason = (f"only {n_after} samples after strain {min_strain:g} (need {min_samples}): "
                  f"the run is too short{advice}")
        return SteadyResult(None, nan, False, reason, tested,
                            needed if np.isfinite(needed) else float("nan"))
    window = detect_window(strain, {k: series[k] for k in tested}, min_strain,
                           batch_size=batch_size, method=method, min_samples=min_samples)
    stats_ = {k: series_stats(np.asarray(v, dtype=float)[window.start : window.stop])
              for k, v in series.items()}
    reasons = []
    span = f"strain {window.strain_start:.3g}–{window.strain_end:.3g}"
    short = {}  # the strain each series short of effective samples needs
    for name in tested:
        s = stats_[name]
        if s.n == 0:
            reasons.append(f"{name} has no finite sample in the window ({span})")
        elif s.drift_n_eff >= min_n_eff and s.drift_p < drift_level:
            # first: a drift also makes n_eff small, and "shear longer" is the advice for
            # both, but the drift is what the user has to know about
            reasons.append(
                f"{name} still drifts: it changes by {_fmt(s.drift)} over the window "
                f"({span}), {abs(s.drift_t):.1f} standard errors of that change "
                f"(p = {s.drift_p:.2g})")
        elif not s.n_eff >= min_n_eff:
            short[name] = strain_for_n_eff(window, s.n, s.g, min_n_eff)
            reasons.append(
                f"{name} has only {s.n_eff:.1f} effective samples in the window ({span}; "
                f"{s.n} samples, one independent per {s.g:.0f}): need {min_n_eff:g}, "
                + _longer(short[name], window.strain_end))
    needed = max((v for v in short.values() if np.isfinite(v)), default=float("nan"))
    return SteadyResult(window, stats_, not reasons, "; ".join(reasons), tested, needed)
