"""The constitutive law fitted to a campaign: Boyer et al.'s μ(I_v) and φ(I_v) forms with
their four parameters (μ1, μ2, I0, φ_m) and confidence intervals from the runs' errors.

    μ(I_v) = μ1 + (μ2 − μ1)/(1 + I0/I_v) + I_v + (5/2) φ_m I_v^½,   φ(I_v) = φ_m/(1 + I_v^½)

Both series are fitted together (φ_m enters both) by weighted least squares, each residual
divided by the standard error of its steady value. The parameter covariance is
(Jᵀ J)⁻¹ scaled by the reduced χ² when that exceeds 1 (the errors of steady values from
a few seeds are themselves uncertain; an underestimate must widen the intervals, an
overestimate must not narrow them), and the intervals are Student-t at 95 % with
n − 4 degrees of freedom. Dry runs (I_v = 0) take part: the law gives μ1 and φ_m there.

A fit that the runs cannot determine is refused (BoyerFit.refusal says why, and no number
is reported): fewer than two values per parameter (a μ and a φ per distinct I_v), a
near-singular normal matrix (condition number of the column-scaled Jᵀ J above
MAX_CONDITION), two parameters correlated beyond MAX_CORRELATION, or a 95 % interval
spanning more than a decade (or reaching zero: the four parameters are positive). A large
reduced χ² is not a refusal: it widens the intervals and is reported.

Kept by hand rather than through lmfit: the model is two lines, scipy's least_squares
gives the Jacobian, and the checks above (which lmfit does not make) need only it; lmfit
would add four dependencies, and its default covariance scaling also narrows the intervals
when χ² < 1, which must not happen here.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize, stats

from ..uncertainty import decimals, pm
from .boyer import I0, MU1, MU2, PHI_M, boyer_mu, boyer_phi

NAMES = ("mu1", "mu2", "I0", "phi_m")
BOYER = dict(zip(NAMES, (MU1, MU2, I0, PHI_M)))
MIN_VALUES_PER_PARAMETER = 2
MAX_CONDITION = 1e6  # of Jᵀ J with unit columns; the reference fits are at 10-20
MAX_CORRELATION = 0.99
MAX_DECADES = 1.0  # of a 95 % interval (high / low)
LARGE_CHI2 = 3.0  # a reduced χ² above it is pointed out (the law misses the runs)


@dataclass(frozen=True)
class BoyerFit:
    """Fitted parameters (NAMES order) with standard errors and 95 % intervals [2],
    χ² per degree of freedom and the number of (μ, φ) points used."""

    values: dict[str, float]
    errors: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    reduced_chi2: float
    n_points: int
    refusal: str = ""  # why the runs do not determine the parameters ("" = they do)
    max_correlation: float = float("nan")  # largest |correlation| of two parameters
    condition: float = float("nan")  # of Jᵀ J with unit columns
    runs: tuple[str, ...] = ()  # the run ids fitted (fit_campaign)

    @property
    def identifiable(self) -> bool:
        return not self.refusal

    def verdict(self) -> str:
        """'identifiable', or 'refused: <reason>'."""
        return "identifiable" if self.identifiable else f"refused: {self.refusal}"

    def attributes(self) -> dict[str, float | str]:
        """Flat attributes for a netCDF file: fit_verdict, fit_n_points, fit_runs, and for
        an identifiable fit fit_<name>, fit_<name>_err, fit_<name>_ci95_low/high, ..."""
        out: dict[str, float | str] = {"fit_verdict": self.verdict(),
                                       "fit_n_points": self.n_points,
                                       "fit_runs": " ".join(self.runs)}
        if not self.identifiable:
            return out
        out.update(fit_reduced_chi2=self.reduced_chi2,
                   fit_max_correlation=self.max_correlation, fit_condition=self.condition)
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
    smallest positive error of its series (a single sample has no spread). A fit the
    points do not determine comes back refused (BoyerFit.refusal, module docstring)."""
    iv, mu, mu_err, phi, phi_err = (np.asarray(a, dtype=float)
                                    for a in (iv, mu, mu_err, phi, phi_err))
    ok = _usable(iv, mu, mu_err, phi, phi_err)
    iv, mu, phi = iv[ok], mu[ok], phi[ok]
    mu_err, phi_err = _positive(mu_err[ok]), _positive(phi_err[ok])
    levels = _levels(iv)
    # seeds at one I_v repeat a measurement: they do not constrain the law's shape
    if 2 * levels < MIN_VALUES_PER_PARAMETER * len(NAMES):
        nan = float("nan")
        return BoyerFit({k: nan for k in NAMES}, {k: nan for k in NAMES},
                        {k: (nan, nan) for k in NAMES}, nan, len(iv), refusal=(
                            f"fewer than {MIN_VALUES_PER_PARAMETER} values per parameter: "
                            f"{levels} distinct I_v, so {2 * levels} values (a mu and a phi "
                            f"each) for {len(NAMES)} parameters; at least "
                            f"{MIN_VALUES_PER_PARAMETER * len(NAMES) // 2} distinct I_v "
                            "are needed"))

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
    corr, cond = _correlation(jac, cov)
    refusal = _refusal(intervals, corr, cond)
    off = np.abs(corr - np.eye(len(NAMES)))  # all NaN when a parameter is undetermined
    return BoyerFit(values, errors, intervals, chi2, len(iv), refusal,
                    float(np.nanmax(off)) if np.isfinite(off).any() else float("nan"), cond)


def _correlation(jac: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, float]:
    """Correlation matrix of the parameters [4, 4] (NaN where one is undetermined) and the
    condition number of Jᵀ J with unit columns (inf when a column is zero: a parameter
    that changes nothing)."""
    norms = np.linalg.norm(jac, axis=0)
    if not np.all(np.isfinite(jac)) or np.any(norms == 0):
        return np.full(cov.shape, np.nan), float("inf")
    scaled = jac / norms
    try:
        cond = float(np.linalg.cond(scaled.T @ scaled))
    except np.linalg.LinAlgError:
        cond = float("inf")
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    return corr, cond


def _refusal(intervals: dict[str, tuple[float, float]], corr: np.ndarray,
             cond: float) -> str:
    """Why the fit does not determine its parameters, or ''."""
    reasons = []
    if not cond <= MAX_CONDITION:
        reasons.append(f"near-singular normal matrix (condition number {cond:.2g} > "
                       f"{MAX_CONDITION:.0g})")
    k = len(NAMES)
    pairs = [(abs(corr[i, j]), NAMES[i], NAMES[j]) for i in range(k) for j in range(i + 1, k)]
    for r, a, b in pairs:
        if not r <= MAX_CORRELATION:
            reasons.append(f"{a} and {b} correlated at {r:.4f} (beyond ±{MAX_CORRELATION})")
    for name, (lo, hi) in intervals.items():
        if not (np.isfinite(lo) and np.isfinite(hi) and lo > 0):
            reasons.append(f"the 95 % interval of {name} reaches zero or is not finite "
                           f"([{lo:.3g}, {hi:.3g}])")
        elif hi / lo > 10.0**MAX_DECADES:
            reasons.append(f"the 95 % interval of {name} spans {np.log10(hi / lo):.1f} "
                           f"decades ([{lo:.3g}, {hi:.3g}])")
    return "; ".join(reasons)


def _usable(iv, mu, mu_err, phi, phi_err) -> np.ndarray:
    """The points [k] that enter a fit: finite values and errors, I_v ≥ 0."""
    ok = np.isfinite(iv) & (iv >= 0) & np.isfinite(mu) & np.isfinite(phi)
    return ok & np.isfinite(mu_err) & np.isfinite(phi_err)


def _positive(err: np.ndarray) -> np.ndarray:
    pos = err[err > 0]
    floor = pos.min() if pos.size else 1.0
    return np.where(err > 0, err, floor)


def _at(x: float, places: int) -> str:
    """x at the decimal of its parameter's error (an interval end is no more precise)."""
    return f"{x:.{max(places, 0)}f}"


def fit_table(fit: BoyerFit) -> str:
    """Markdown: fitted parameters with 95 % intervals beside Boyer et al.'s, or, for a fit
    the runs do not determine, the refusal and its reason (no numbers)."""
    if not fit.identifiable:
        return (f"**Not identifiable: no parameters reported.** {fit.n_points} runs; "
                f"{fit.refusal}. More distinct I_v (both sides of I0), or runs with "
                "smaller errors, are needed.")
    lines = ["| parameter | fitted | 95 % interval | Boyer et al. 2011 |", "|---|---|---|---|"]
    for k in NAMES:
        lo, hi = fit.intervals[k]
        places = decimals(fit.errors[k]) if fit.errors[k] > 0 else 4
        lines.append(f"| {k} | {pm(fit.values[k], fit.errors[k])} | "
                     f"[{_at(lo, places)}, {_at(hi, places)}] | {BOYER[k]:g} |")
    chi2 = fit.reduced_chi2
    note = f"\n{fit.n_points} runs; reduced χ² = {chi2:.3g}"
    if chi2 > LARGE_CHI2:
        note += (f": the law does not describe these runs within their errors; the "
                 f"intervals are widened by √χ² = {np.sqrt(chi2):.3g}.")
    else:
        note += " (intervals widened by √χ² when it exceeds 1)."
    lines.append(note + f" Largest parameter correlation {fit.max_correlation:.2f}.")
    return "\n".join(lines)


def unsteady_mask(steady) -> np.ndarray:
    """Boolean mask [run]: runs whose status coordinate is 'unsteady' (finished without a
    steady state; their averages are over a window too short or still drifting)."""
    n = steady.sizes["run"]
    if "status" not in steady.coords and "status" not in steady:
        return np.zeros(n, bool)
    return np.asarray(steady["status"].values).astype(str) == "unsteady"


def fit_campaign(steady, unsteady: bool = False) -> dict[str, BoyerFit]:
    """The law fitted to each variant of a collected campaign (xarray Dataset on `run`
    with I_v_measured (or I_v), mu, phi_contact (or phi) and their _err), dry runs (wet
    = 0, or viscosity 0) taking part in every fit as its I_v = 0 point. Runs with status
    'unsteady' take part only with unsteady=True. Keys: the variant labels ('' for a
    campaign without variants); a variant the runs do not determine has a refused fit
    (BoyerFit.refusal); BoyerFit.runs names the runs fitted."""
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
    id_name = next((c for c in ("run_id", "run") if c in steady.coords), None)
    run_ids = (np.asarray(steady[id_name].values).astype(str) if id_name
               else np.array([str(k) for k in range(n)]))
    dry = ~wet
    taken = np.ones(n, bool) if unsteady else ~unsteady_mask(steady)
    fits = {}
    for name in dict.fromkeys(variant[wet]):
        sel = ((wet & (variant == name)) | dry) & taken
        x = np.where(dry, 0.0, iv)[sel]
        fit = fit_boyer(x, mu[sel], mu_err[sel], phi[sel], phi_err[sel])
        used = sel & _usable(np.where(dry, 0.0, iv), mu, mu_err, phi, phi_err)
        fits[name] = replace(fit, runs=tuple(str(r) for r in run_ids[used]))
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
