"""Bulk values of a run from its steady gap profiles: the shear rate and viscous number of
the central part of the gap, away from the glued layers and the layering next to the
plates.

The nominal shear rate V/H counts the whole gap H, glued layers included, and the spheres
next to the plates are loosely packed (profile φ ≈ 0.44 in the first bin). In the centre
the sample shears at a different rate (1.2 V/H at I_v = 0.005, 1.0 V/H at 0.05 in the
reference runs), so the viscous number a sphere there feels is not the nominal one.

Window. The central band of the solid fraction φ_bulk, y/H in [(1 − b)/2, (1 + b)/2]
with b = output.bulk_band (DEFAULT_BAND = 0.6: y/H in [0.2, 0.8]). Only the profile bins
(equal heights on [0, 1]) lying entirely inside the window enter; the bins of the glued
layers and of the plates' layering are outside it.

Shear rate. γ̇_bulk / (V/H) is the slope of the scaled velocity profile
u(y/H) = ⟨v_x⟩ / ((V/H) H) against y/H over the window bins. When a run's dataset is
written, each sample's own profile gives a slope (sample_slopes, unweighted least squares)
and the bulk value is their mean over the steady window, with the error of that mean from
their time series (steady.series_stats): one sample's whole central profile moves
together, so the bins are correlated, and only the per-sample series sees it. For a
dataset written without the bulk values (collect), only the steady profile is at hand:
its slope by weighted least squares with weights 1/σ_k², σ_k the profile's standard errors,
with the weighted least-squares error (Σ_k (y_k − ȳ_w)² / σ_k²)^(−1/2), which treats the
bins as independent and is 2-3 times too small where they move together. Without usable
errors (datasets written before the profile errors were kept) the fit is unweighted and
its error is the ordinary least-squares one from the residual scatter,
s (Σ_k (y_k − ȳ)²)^(−1/2) with s² the residual variance on n − 2 degrees of freedom: a
curvature of the profile then counts as noise.

Viscous number. I_v,bulk = η γ̇_bulk / P with P the imposed normal stress. In steady
plane shear without gravity the momentum balance gives ∂σ_yy/∂y = 0 (and ∂σ_xy/∂y = 0):
σ_yy is the same at every height, and at the top plate it is T_y, whose steady mean is P
(the plate's equation of motion averages to m_p ⟨dv_y/dt⟩ = 0; the reference runs have
T_y = 750 ± 1 Pa at P = 750 Pa). P is that value without T_y's noise. Likewise σ_xy is
uniform, so the bulk μ is the boundary μ = T_x / T_y: it is kept as it is (the profiles'
shear stresses are the pair parts only and miss the plates' and the fluid's shares).

The solid fraction of the same window is φ_bulk, which every run already records per
sample (the exact sphere volume in the band); its steady error, from the band's own time
series, accounts for the bins' correlation.

Only numpy: the collection and the report use it without the simulator.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

DEFAULT_BAND = 0.6  # output.bulk_band's default (tests check that they agree)
EDGE_TOLERANCE = 1e-9  # in units of H: a bin edge on a window edge is inside
MIN_BINS = 3  # a slope and a residual need at least three bins


@dataclass(frozen=True)
class Slope:
    """A least-squares slope of a profile over the window bins.

    value : slope (profile units per unit of y/H).
    error : its standard error (NaN when undefined).
    reduced_chi2 : weighted residual sum over n − 2 (weighted fit; NaN otherwise).
    n_bins : bins that entered.
    weighted : True if weighted by the profile errors, False if unweighted.
    """

    value: float
    error: float
    reduced_chi2: float
    n_bins: int
    weighted: bool


NAN_SLOPE = Slope(np.nan, np.nan, np.nan, 0, False)


def band_window(band: float = DEFAULT_BAND) -> tuple[float, float]:
    """The window (lo, hi) in y/H of a central band of fraction `band` of H (0 < band <= 1)."""
    if not 0.0 < band <= 1.0:
        raise ValueError(f"bulk band {band!r} must be in (0, 1]")
    return 0.5 * (1.0 - band), 0.5 * (1.0 + band)


def band_of(config_json: str | None) -> float:
    """output.bulk_band of a run configuration given as JSON (a dataset's attribute
    config); DEFAULT_BAND when there is none (runs collected before it was kept)."""
    try:
        return float(json.loads(config_json)["output"]["bulk_band"])
    except (TypeError, ValueError, KeyError):
        return DEFAULT_BAND


def window_bins(y: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    """Boolean mask [bins] of the profile bins lying entirely inside `window` (y/H).

    y : bin centres y/H [bins] of equal-height bins on [0, 1] (width 1/bins).
    """
    y = np.asarray(y, dtype=float)
    half = 0.5 / y.size
    lo, hi = window
    return (y - half >= lo - EDGE_TOLERANCE) & (y + half <= hi + EDGE_TOLERANCE)


def central_slope(y: np.ndarray, u: np.ndarray, u_err: np.ndarray | None = None,
                  window: tuple[float, float] = band_window()) -> Slope:
    """Least-squares slope of a profile u(y/H) over the window bins (module docstring).

    y : bin centres y/H [bins]; u : profile [bins] (NaN bins are left out);
    u_err : its standard errors [bins], or None. The fit is weighted when every window bin
    has a finite, positive error, unweighted otherwise. NAN_SLOPE with fewer than
    MIN_BINS usable bins.
    """
    y, u = np.asarray(y, dtype=float), np.asarray(u, dtype=float)
    inside = window_bins(y, window) & np.isfinite(u)
    err = None if u_err is None else np.asarray(u_err, dtype=float)[inside]
    y, u = y[inside], u[inside]
    n = y.size
    if n < MIN_BINS:
        return NAN_SLOPE
    weighted = err is not None and bool(np.all(np.isfinite(err) & (err > 0)))
    w = 1.0 / err**2 if weighted else np.ones(n)
    y_mean = np.sum(w * y) / np.sum(w)
    dy = y - y_mean
    sxx = float(np.sum(w * dy**2))
    slope = float(np.sum(w * dy * u) / sxx)
    intercept = np.sum(w * u) / np.sum(w)
    residual = u - intercept - slope * dy
    ss = float(np.sum(w * residual**2))
    if weighted:
        return Slope(slope, float(np.sqrt(1.0 / sxx)), ss / (n - 2), n, True)
    return Slope(slope, float(np.sqrt(ss / (n - 2) / sxx)), np.nan, n, False)


# the bulk values each run dataset and steady.nc hold (schema.BULK_LONG_NAMES declares them)
BULK_NAMES = ("shear_rate_ratio_bulk", "shear_rate_ratio_bulk_err", "I_v_bulk",
              "I_v_bulk_err")


def sample_slopes(y: np.ndarray, u_samples: np.ndarray,
                  window: tuple[float, float] = band_window()) -> np.ndarray:
    """The unweighted central slope of each sample's own profile [samples] (NaN for a
    sample with fewer than MIN_BINS usable window bins).

    y : bin centres y/H [bins]; u_samples : per-sample profiles [samples, bins] (e.g. each
    sample's Σ m v_x / Σ m, scaled by (V/H) H). Their mean over the steady window is the
    bulk slope and the statistical error of that mean (steady.series_stats: the time
    correlation through the statistical inefficiency) the honest error: one sample's whole
    central profile moves together, so the bins are not independent (central_slope's
    weighted error, which treats them so, is 2-3 times smaller on the reference runs)."""
    return np.array([central_slope(y, row, None, window).value for row in u_samples])


def bulk_values(y: np.ndarray, u_scaled: np.ndarray, u_scaled_err: np.ndarray | None,
                viscosity: float, pressure: float, shear_rate: float,
                band: float = DEFAULT_BAND, slope: tuple[float, float] | None = None
                ) -> dict[str, float]:
    """The bulk values of one run (BULK_NAMES), NaN where they cannot be had.

    y : bin centres y/H [bins]; u_scaled, u_scaled_err : the steady scaled velocity
    profile ⟨v_x⟩ / ((V/H) H) and its standard errors [bins] (dimensionless; errors may be
    None); viscosity η [Pa s]; pressure: the imposed P [Pa]; shear_rate: the nominal
    shear rate V/H over the steady window [1/s]; band: output.bulk_band.

    shear_rate_ratio_bulk = γ̇_bulk / (V/H) and I_v_bulk = η γ̇_bulk / P, each with its
    standard error (P and V/H taken as exact). slope: (mean, error) of the per-sample
    slopes (sample_slopes) when the run's samples are at hand, as when its dataset is
    written; otherwise (an older dataset) the slope of the steady profile u_scaled over the
    window (central_slope), whose error takes the bins as independent.
    """
    if slope is None:
        fit = central_slope(y, u_scaled, u_scaled_err, band_window(band))
        slope = (fit.value, fit.error)
    value, error = slope
    nominal = viscosity * shear_rate / pressure if pressure > 0 else np.nan
    return {"shear_rate_ratio_bulk": value, "shear_rate_ratio_bulk_err": error,
            "I_v_bulk": value * nominal, "I_v_bulk_err": error * nominal}


def profile_centres(bins: int) -> np.ndarray:
    """Centres y/H [bins] of `bins` equal-height bins on [0, 1] (as the profiles')."""
    return (np.arange(bins) + 0.5) / bins


def run_values(profiles: dict | None, shear_rate: np.ndarray | None,
               attrs: dict, slope: tuple[float, float] | None = None) -> dict[str, float]:
    """The bulk values (BULK_NAMES) of a run dataset being assembled.

    profiles : the steady gap profiles (schema.PROFILES and PROFILE_ERRORS, each [bins]),
    or None (no steady window); shear_rate : the measured V/H [1/s] of the samples of the
    steady window [n], or None; attrs : the run's attributes (viscosity [Pa s], pressure
    [Pa], config JSON for output.bulk_band); slope: (mean, error) of the window's
    per-sample slopes (bulk_values). All NaN without profiles."""
    u = None if not profiles else profiles.get("profile_velocity_scaled")
    rates = np.asarray([] if shear_rate is None else shear_rate, dtype=float)
    rates = rates[np.isfinite(rates)]
    if u is None or rates.size == 0:
        return dict.fromkeys(BULK_NAMES, float("nan"))
    u = np.asarray(u, dtype=float)
    return bulk_values(profile_centres(u.size), u, profiles.get("profile_velocity_scaled_err"),
                       float(attrs.get("viscosity", np.nan)),
                       float(attrs.get("pressure", np.nan)), float(rates.mean()),
                       band_of(attrs.get("config")), slope)
