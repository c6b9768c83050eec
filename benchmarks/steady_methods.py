"""Measurements behind suspsim.steady's choices (the numbers in its module docstring).

1. Window methods on exponential relaxation + AR(1) noise: MSER-5, Chodera's maximum-n_eff
   start (own, with the Geyer g and with pymbar's first-zero g) and pymbar's
   detect_equilibration if pymbar is installed: window length, bias and rmse of the mean,
   coverage of the ±1σ errors (sqrt(var g/n) and batch means), fraction called steady.
2. False alarms of the steadiness criteria on stationary AR(1).
3. Detection of linear drifts, and of a drift like the one reported in a coupled run.

    PYTHONPATH=. python benchmarks/steady_methods.py [SEEDS] [REPS]   # defaults 200 400

Takes ~5 min on one core with pymbar installed (pymbar is the slowest part).
"""

import logging
import sys
import time

import numpy as np
from scipy.signal import lfilter

from suspsim.steady import (
    DRIFT_LEVEL,
    MIN_N_EFF,
    assess,
    equilibration_start,
    mser_truncation,
    series_stats,
    trend_test,
)

try:
    logging.disable(logging.WARNING)  # pymbar's import warnings
    from pymbar import timeseries
except ImportError:
    timeseries = None


def ar1(rng: np.random.Generator, phi: float, n: int, reps: int | None = None) -> np.ndarray:
    """Stationary AR(1) of unit variance, shape (n,) or (reps, n); g = (1 + phi)/(1 - phi)."""
    shape = (n,) if reps is None else (reps, n)
    e = rng.standard_normal(shape) * np.sqrt(1 - phi**2)
    y, _ = lfilter([1.0], [1.0, -phi], e, axis=-1, zi=phi * rng.standard_normal(shape[:-1] + (1,)))
    return y


def window_starts(y: np.ndarray) -> dict[str, int]:
    out = {"mser": mser_truncation(y, 5), "chodera": equilibration_start(y)[0],
           "chodera-fz": equilibration_start(y, estimator="first-zero")[0]}
    if timeseries is not None:
        out["pymbar"] = int(timeseries.detect_equilibration(y)[0])
    return out


def compare_windows(seeds: int) -> None:
    print("1. Window methods: amp·exp(-i/tau) + AR(1) of unit variance, true mean 0; "
          f"{seeds} seeds. steady: n_eff >= {MIN_N_EFF:g} and trend p >= {DRIFT_LEVEL}; "
          "|st: among those")
    cases = [("A", 900, 3.0, 50, 0.9), ("B", 900, 3.0, 50, 0.98), ("C", 900, 3.0, 200, 0.9),
             ("D", 1400, 3.0, 200, 0.98)]
    for case, (label, n, amp, tau, phi) in enumerate(cases):
        rng = np.random.default_rng(1000 + case)
        rows: dict[str, list] = {}
        t0 = time.time()
        for _ in range(seeds):
            y = amp * np.exp(-np.arange(n) / tau) + ar1(rng, phi, n)
            for method, start in window_starts(y).items():
                r = series_stats(y[start:])
                ok = r.n_eff >= MIN_N_EFF and r.drift_p >= DRIFT_LEVEL
                rows.setdefault(method, []).append((r.n, r.mean, r.error_acf, r.error_batch, ok))
        print(f"\n{label}: n={n}, {amp}·exp(-i/{tau}), AR(1) phi={phi} "
              f"(g={(1 + phi) / (1 - phi):.0f}), {time.time() - t0:.0f} s")
        print(f"{'method':11s} {'window':>12s} {'bias':>7s} {'rmse':>6s} {'cov acf':>7s} "
              f"{'cov bm':>7s} {'err acf':>7s} {'err bm':>7s} {'sd(mean)':>8s} {'steady':>6s} "
              f"{'bias|st':>7s} {'cov|st':>6s}")
        for method, v in rows.items():
            a = np.array(v, dtype=float)
            length, mean, ea, eb, st = a.T
            st = st == 1
            print(f"{method:11s} {length.mean():6.0f}±{length.std():<5.0f} {mean.mean():7.3f} "
                  f"{np.sqrt((mean**2).mean()):6.3f} {np.mean(np.abs(mean) <= ea):7.2f} "
                  f"{np.mean(np.abs(mean) <= eb):7.2f} {np.sqrt((ea**2).mean()):7.3f} "
                  f"{np.sqrt((eb**2).mean()):7.3f} {mean.std():8.3f} {st.mean():6.2f} "
                  f"{mean[st].mean():7.3f} {np.mean(np.abs(mean[st]) <= ea[st]):6.2f}")


def false_alarms(reps: int) -> None:
    rng = np.random.default_rng(2001)
    print(f"\n2. Stationary AR(1), {reps} series each. trend: trend-test rejections "
          f"(all; among estimated n_eff >= {MIN_N_EFF:g}); assess: called unsteady (any "
          "reason; drift only)")
    print(f"{'phi':>5s} {'n':>5s} {'g':>4s} {'n_eff':>6s} {'median est':>10s} {'trend':>6s} "
          f"{'|ok':>6s} {'n_eff<min':>9s} {'assess':>6s} {'drift':>6s}")
    for phi in (0.0, 0.8, 0.9, 0.95, 0.98):
        for n in (300, 700, 1500):
            g = (1 + phi) / (1 - phi)
            ys = ar1(rng, phi, n, reps)
            st = [series_stats(y) for y in ys]
            rej = np.array([s.drift_p < DRIFT_LEVEL for s in st])
            ok = np.array([s.n_eff >= MIN_N_EFF for s in st])
            res = [assess(np.arange(n) * 0.01, {"mu": y}, 0.0) for y in ys]
            print(f"{phi:5.2f} {n:5d} {g:4.0f} {n / g:6.1f} "
                  f"{np.median([s.n_eff for s in st]):10.1f} {rej.mean():6.3f} "
                  f"{rej[ok].mean() if ok.any() else np.nan:6.3f} {1 - ok.mean():9.2f} "
                  f"{np.mean([not r.steady for r in res]):6.3f} "
                  f"{np.mean(['drifts' in r.reason for r in res]):6.3f}")


def detection(reps: int) -> None:
    rng = np.random.default_rng(3001)
    ks = (2, 4, 6, 8, 12)
    print("\n3a. Trend-test detection of a linear drift by k stationary standard errors of "
          "the window mean")
    print(f"{'phi':>5s} {'n':>5s} {'n_eff':>6s} " + " ".join(f"{'k=' + str(k):>6s}" for k in ks))
    for phi, n in ((0.0, 700), (0.9, 700), (0.95, 700), (0.95, 1500), (0.98, 1500)):
        g = (1 + phi) / (1 - phi)
        se = np.sqrt(g / n)
        row = [np.mean([trend_test(y)[2] < DRIFT_LEVEL
                        for y in ar1(rng, phi, n, reps) + k * se * np.linspace(0.5, -0.5, n)])
               for k in ks]
        print(f"{phi:5.2f} {n:5d} {n / g:6.1f} " + " ".join(f"{p:6.2f}" for p in row))
    print("\n3b. The reported case: mu falls linearly from 3.17 to 2.71 over a 700-sample window")
    n = 700
    strain = 8.0 + np.arange(n) * 0.01
    for phi, sd_mean in ((0.95, 0.08), (0.95, 0.06), (0.9, 0.08), (0.98, 0.08)):
        g = (1 + phi) / (1 - phi)
        sigma = sd_mean * np.sqrt(n / g)
        ys = 3.17 - 0.46 * np.linspace(0, 1, n) + sigma * ar1(rng, phi, n, reps)
        st = [series_stats(y) for y in ys]
        flagged = {m: np.mean([not assess(strain, {"mu": y}, 8.0, method=m).steady for y in ys])
                   for m in ("mser", "chodera")}
        print(f"phi={phi} (g={g:.0f}, n_eff={n / g:.0f}), noise sd {sigma:.2f} (error of the "
              f"stationary mean {sd_mean}): batch-means error "
              f"{np.mean([s.error_batch for s in st]):.3f}, acf error "
              f"{np.mean([s.error_acf for s in st]):.3f}; trend test on the whole window "
              f"detects {np.mean([s.drift_p < DRIFT_LEVEL for s in st]):.2f}; assess flags "
              f"{flagged['mser']:.2f} (mser) / {flagged['chodera']:.2f} (chodera)")


if __name__ == "__main__":
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    reps = int(sys.argv[2]) if len(sys.argv) > 2 else 400
    compare_windows(seeds)
    false_alarms(reps)
    detection(reps)
