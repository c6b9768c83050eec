"""Steady-state windows and errors for series sampled at equal strain steps: MSER-m truncation
(White 1997; MSER-5: Franklin & White 2008) and non-overlapping batch means (Schmeiser 1982),
which, unlike std/sqrt(n), account for the serial correlation of the samples."""

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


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
                  batch_size: int = 5) -> SteadyWindow:
    """Steady window: latest MSER truncation over all series, up to the last sample.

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

    Returns
    -------
    SteadyWindow
        Indices into the full arrays (non-finite samples are skipped by MSER).
    """
    strain = np.asarray(strain, dtype=float)
    if not series:
        raise ValueError("no series given")
    above = np.flatnonzero(strain >= min_strain)
    if above.size == 0:
        raise ValueError(f"no sample has strain >= min_strain={min_strain:g}")
    first = int(above[0])
    if strain.size - first < 10:
        raise ValueError(f"only {strain.size - first} samples at strain >= {min_strain:g}; need 10")
    start = first
    for name, y in series.items():
        y = np.asarray(y, dtype=float)
        if y.shape != strain.shape:
            raise ValueError(f"series {name!r} has shape {y.shape}, strain {strain.shape}")
        # MSER on the finite samples only, mapped back to indices of the full array.
        ok = first + np.flatnonzero(np.isfinite(y[first:]))
        if ok.size:
            start = max(start, int(ok[mser_truncation(y[ok], batch_size)]))
    method = f"MSER-{batch_size} truncation on {', '.join(series)}, max over series"
    return SteadyWindow(start, strain.size, float(strain[start]), float(strain[-1]), method)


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
