"""The constitutive law fitted to a campaign: Boyer et al.'s μ(I_v) and φ(I_v) forms with
their four parameters (μ1, μ2, I0, φ_m) and confidence intervals from the runs' errors.

    μ(I_v) = μ1 + (μ2 − μ1)/(1 + I0/I_v) + I_v + (5/2) φ_m I_v^½,   φ(I_v) = φ_m/(1 + I_v^½)

Both series are fitted together (φ_m enters both) by weighted least squares, each residual
divided by the standard error of its steady value. The parameter covariance is
(Jᵀ J)⁻¹ scaled by the reduced χ² when that exceeds 1 (the errors of steady values from
a few seeds are themselves uncertain; an underestimate must widen the intervals, an
overestimate must not narrow them), and the intervals are Student-t at 95 % with
n − 4 degrees of freedom. Dry runs (I_v = 0) take part: the law gives μ1 and φ_m there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from .boyer import I0, MU1, MU2, PHI_M, boyer_mu, boyer_phi

NAMES = ("mu1", "mu2", "I0", "phi_m")
BOYER = dict(zip(NAMES, (MU1, MU2, I0, PHI_M)))


@dataclass(frozen=True)
class BoyerFit:
    """Fitted parameters (NAMES order) with standard errors and 95 % intervals [2],
    χ² per degree of freedom and the number of (μ, φ) points used."""

    values: dict[str, float]
    errors: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    reduced_chi2: float
    n_points: int

    def attributes(self) -> dict[str, float]:
        """Flat attributes for a netCDF file: fit_<name>, fit_<name>_err, ..."""
        out: dict[str, float] = {"fit_reduced_chi2": self.reduced_chi2,
                                 "fit_n_points": self.n_points}
        for k in NAMES:
            out[f"fit_{k}"] = self.values[k]
            out[f"fit_{k}_err"] = self.errors[k]
            out[f"fit_{k}_ci95_low"], out[f"fit_{k}_ci95_high"] = self.intervals[k]
        return out


def _levels(iv: np.ndarray, spread: float = 0.05) -> int:
    """Number of distinct I_v levels among the values iv [k]: measured values of one
    nominal I_v (the seeds of a run) differ by a fraction of a per cent, so values within
    `spread` relative of the previous one count as one level; 0 (the dry runs) is a level
    of its own."""
    x = np.sort(iv)
    return int(np.count_nonzero(x[1:] > x[:-1] * (1.0 + spread)) + 1) if len(x) else 0


def fit_boyer(iv, mu, mu_err, phi, phi_err) -> BoyerFit:
    """Fit the law to steady values [k] (I_v ≥ 0, μ, φ with their standard errors > 0).

    Points with a non-finite value or error are left out; an error of 0 is replaced by the
    smallest positive error of its series (a single sample has no spread). Raises
    ValueError with fewer than 3 distinct I_v values or fewer than 5 points in all (four
    parameters)."""
    iv, mu, mu_err, phi, phi_err = (np.asarray(a, dtype=float)
                                    for a in (iv, mu, mu_err, phi, phi_err))
    ok = np.isfinite(iv) & (iv >= 0) & np.isfinite(mu) & np.isfinite(phi)
    ok &= np.isfinite(mu_err) & np.isfinite(phi_err)
    iv, mu, phi = iv[ok], mu[ok], phi[ok]
    mu_err, phi_err = _positive(mu_err[ok]), _positive(phi_err[ok])
    levels = _levels(iv)
    if levels < 3 or 2 * len(iv) < 5:
        raise ValueError(f"a Boyer fit needs at least 3 distinct I_v values (got {levels}) "
                         f"and 5 values in all (got {2 * len(iv)})")

    def residuals(p):
        mu1, mu2, log_i0, phi_m = p
        return np.concatenate([
            (boyer_mu(iv, mu1, mu2, np.exp(log_i0), phi_m) - mu) / mu_err,
            (boyer_phi(iv, phi_m) - phi) / phi_err,
        ])

    # I0 spans decades and must stay positive: fitted as log I0
    start = np.array([MU1, MU2, np.log(I0), PHI_M])
    sol = optimize.least_squares(residuals, start, method="lm")
    dof = 2 * len(iv) - 4
    chi2 = float(np.sum(sol.fun**2) / dof) if dof > 0 else float("nan")
    jac = sol.jac
    cov = np.linalg.pinv(jac.T @ jac) * (max(chi2, 1.0) if np.isfinite(chi2) else 1.0)
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    t = stats.t.ppf(0.975, dof) if dof > 0 else float("nan")
    mu1, mu2, log_i0, phi_m = sol.x
    i0 = float(np.exp(log_i0))
    values = {"mu1": float(mu1), "mu2": float(mu2), "I0": i0, "phi_m": float(phi_m)}
    # I0 by the delta method from log I0; its interval is the exponential of log I0's
    errors = {"mu1": float(sigma[0]), "mu2": float(sigma[1]), "I0": i0 * float(sigma[2]),
              "phi_m": float(sigma[3])}
    intervals = {k: (values[k] - t * errors[k], values[k] + t * errors[k])
                 for k in ("mu1", "mu2", "phi_m")}
    intervals["I0"] = (float(np.exp(log_i0 - t * sigma[2])), float(np.exp(log_i0 + t * sigma[2])))
    return BoyerFit(values, errors, intervals, chi2, len(iv))


def _positive(err: np.ndarray) -> np.ndarray:
    pos = err[err > 0]
    floor = pos.min() if pos.size else 1.0
    return np.where(err > 0, err, floor)


def fit_table(fit: BoyerFit) -> str:
    """Markdown table: fitted parameters with 95 % intervals beside Boyer et al.'s."""
    lines = ["| parameter | fitted | 95 % interval | Boyer et al. 2011 |", "|---|---|---|---|"]
    for k in NAMES:
        lo, hi = fit.intervals[k]
        lines.append(f"| {k} | {fit.values[k]:.4g} ± {fit.errors[k]:.2g} | "
                     f"[{lo:.4g}, {hi:.4g}] | {BOYER[k]:g} |")
    lines.append(f"\n{fit.n_points} runs; reduced χ² = {fit.reduced_chi2:.3g} (intervals "
                 "widened by it when it exceeds 1).")
    return "\n".join(lines)


def fit_campaign(steady) -> dict[str, BoyerFit]:
    """The law fitted to each variant of a collected campaign (xarray Dataset on `run`
    with I_v_measured (or I_v), mu, phi_contact (or phi) and their _err), dry runs (wet
    = 0, or viscosity 0) taking part in every fit as its I_v = 0 point. Keys: the variant
    labels ('' for a campaign without variants); variants with too few points are left
    out."""
    n = steady.sizes["run"]

    def col(name, default=np.nan):
        return np.asarray(steady[name].values, dtype=float) if name in steady else np.full(
            n, default)

    iv = col("I_v_measured") if "I_v_measured" in steady else col("I_v")
    phi_name = "phi_contact" if "phi_contact" in steady else "phi"
    mu, mu_err, phi, phi_err = col("mu"), col("mu_err"), col(phi_name), col(f"{phi_name}_err")
    wet = (col("wet", 1.0) > 0) if "wet" in steady else col("viscosity", 1.0) > 0
    variant = (np.asarray(steady["variant"].values).astype(str) if "variant" in steady
               else np.full(n, ""))
    dry = ~wet
    fits = {}
    for name in dict.fromkeys(variant[wet]):
        sel = (wet & (variant == name)) | dry
        x = np.where(dry, 0.0, iv)[sel]
        try:
            fits[name] = fit_boyer(x, mu[sel], mu_err[sel], phi[sel], phi_err[sel])
        except ValueError:
            continue
    return fits


def fit_attributes(fits: dict[str, BoyerFit]) -> dict[str, float]:
    """netCDF attributes of fit_campaign's fits: fit_<name>... for a single unnamed model,
    fit_<variant>_<name>... per variant (characters other than letters, digits and _
    replaced by _)."""
    out = {}
    for variant, fit in fits.items():
        prefix = "fit_" + "".join(c if c.isalnum() else "_" for c in variant) + "_" if (
            variant) else "fit_"
        out.update({prefix + k[4:]: v for k, v in fit.attributes().items()})
    return out
