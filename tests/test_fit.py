"""The Boyer-law fit: known parameters are recovered within their intervals."""

import numpy as np
import pytest

from suspsim.report.boyer import boyer_mu, boyer_phi
from suspsim.report.fit import BOYER, NAMES, fit_boyer

IV = np.array([0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.45])
TRUE = {"mu1": 0.36, "mu2": 0.8, "I0": 0.01, "phi_m": 0.6}


def synthetic(seed: int, mu_sd: float = 0.02, phi_sd: float = 0.003):
    rng = np.random.default_rng(seed)
    mu = boyer_mu(IV, TRUE["mu1"], TRUE["mu2"], TRUE["I0"], TRUE["phi_m"])
    phi = boyer_phi(IV, TRUE["phi_m"])
    return (IV, mu + rng.normal(0, mu_sd, IV.size), np.full(IV.size, mu_sd),
            phi + rng.normal(0, phi_sd, IV.size), np.full(IV.size, phi_sd))


def test_noise_free_data_give_the_parameters():
    iv, mu, _, phi, _ = synthetic(0, 0.0, 0.0)
    fit = fit_boyer(iv, boyer_mu(iv, **{k: TRUE[k] for k in ("mu1", "mu2")}, i0=TRUE["I0"],
                                 phi_m=TRUE["phi_m"]), np.full(iv.size, 0.01),
                    boyer_phi(iv, TRUE["phi_m"]), np.full(iv.size, 0.001))
    for k in NAMES:
        assert fit.values[k] == pytest.approx(TRUE[k], rel=1e-6)


def test_intervals_cover_the_truth_about_95_percent():
    hits = {k: 0 for k in NAMES}
    n = 200
    for seed in range(n):
        fit = fit_boyer(*synthetic(seed))
        for k in NAMES:
            lo, hi = fit.intervals[k]
            hits[k] += lo <= TRUE[k] <= hi
    for k in NAMES:
        assert 0.88 <= hits[k] / n <= 0.995, (k, hits[k] / n)


def test_boyer_values_are_not_what_the_fit_returns_for_other_data():
    fit = fit_boyer(*synthetic(1))
    lo, hi = fit.intervals["phi_m"]
    assert not lo <= BOYER["phi_m"] <= hi  # 0.585 is 5 sigma from 0.6 with 9 points


def test_too_few_points_are_refused():
    with pytest.raises(ValueError, match="3 distinct"):
        fit_boyer([0.1, 0.2], [1.2, 1.5], [0.02, 0.02], [0.44, 0.40], [0.003, 0.003])
    # two dry runs and two seeds at one I_v, whose measured I_v differ slightly: two
    # levels, not three (such a fit came out degenerate, with I0 = 0)
    with pytest.raises(ValueError, match=r"3 distinct I_v values \(got 2\)"):
        fit_boyer([0.0, 0.0, 0.2003, 0.1998], [0.36, 0.37, 1.50, 1.52],
                  [0.01] * 4, [0.576, 0.577, 0.389, 0.390], [0.001] * 4)


def test_campaign_fits_per_variant_with_the_dry_runs():
    import xarray as xr

    from suspsim.report.fit import fit_attributes, fit_campaign

    iv, mu, mu_err, phi, phi_err = synthetic(3)
    wet = iv > 0
    n = int(wet.sum())
    # two variants with the same law, and the dry run (I_v = 0) shared by both fits
    ds = xr.Dataset(
        {"mu": ("run", np.r_[mu[wet], mu[wet] + 0.5, mu[~wet]]),
         "mu_err": ("run", np.r_[mu_err[wet], mu_err[wet], mu_err[~wet]]),
         "phi": ("run", np.r_[phi[wet], phi[wet], phi[~wet]]),
         "phi_err": ("run", np.r_[phi_err[wet], phi_err[wet], phi_err[~wet]]),
         "I_v_measured": ("run", np.r_[iv[wet], iv[wet], [0.0]])},
        coords={"variant": ("run", ["all"] * n + ["shifted"] * n + ["dry"]),
                "wet": ("run", [1] * (2 * n) + [0])})
    fits = fit_campaign(ds)
    assert set(fits) == {"all", "shifted"} and fits["all"].n_points == n + 1
    lo, hi = fits["all"].intervals["phi_m"]
    assert lo <= TRUE["phi_m"] <= hi
    assert fits["shifted"].values["mu2"] > fits["all"].values["mu2"] + 0.3  # its own data
    attrs = fit_attributes(fits)
    assert "fit_all_mu1" in attrs and "fit_shifted_phi_m_ci95_low" in attrs
