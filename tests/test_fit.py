"""The Boyer-law fit: known parameters are recovered within their intervals."""

from pathlib import Path

import numpy as np
import pytest

from suspsim.analysis.boyer import boyer_mu, boyer_phi
from suspsim.analysis.fit import BOYER, NAMES, fit_boyer, fit_table

REFERENCE = Path(__file__).resolve().parents[1] / "validation" / "lubrication_terms.nc"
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
    fit = fit_boyer([0.1, 0.2], [1.2, 1.5], [0.02, 0.02], [0.44, 0.40], [0.003, 0.003])
    assert not fit.identifiable and "fewer than 2 values per parameter" in fit.refusal
    # two dry runs and two seeds at one I_v, whose measured I_v differ slightly: two
    # levels (such a fit came out degenerate, with I0 = 0)
    fit = fit_boyer([0.0, 0.0, 0.2003, 0.1998], [0.36, 0.37, 1.50, 1.52],
                    [0.01] * 4, [0.576, 0.577, 0.389, 0.390], [0.001] * 4)
    assert "2 distinct I_v" in fit.refusal
    # three levels, six values: still fewer than two per parameter
    fit = fit_boyer([0.0, 0.1, 0.2], [0.36, 1.2, 1.5], [0.01] * 3, [0.58, 0.44, 0.40],
                    [0.001] * 3)
    assert "3 distinct I_v" in fit.refusal
    assert "Not identifiable" in fit_table(fit) and "±" not in fit_table(fit)


def test_four_iv_four_parameters_is_refused_with_the_reason():
    """Four I_v (no dry run) and four parameters: I0 is not determined (its interval spans
    many decades); the fit is refused, with no number printed."""
    iv = np.array([0.05, 0.1, 0.2, 0.3])
    rng = np.random.default_rng(0)
    mu = boyer_mu(iv, TRUE["mu1"], TRUE["mu2"], TRUE["I0"], TRUE["phi_m"])
    phi = boyer_phi(iv, TRUE["phi_m"])
    fit = fit_boyer(iv, mu + rng.normal(0, 0.01, 4), np.full(4, 0.01),
                    phi + rng.normal(0, 0.002, 4), np.full(4, 0.002))
    assert not fit.identifiable
    assert "interval of I0 spans" in fit.refusal
    table = fit_table(fit)
    assert "Not identifiable" in table and fit.refusal in table
    assert "| mu2 |" not in table and "±" not in table.replace(fit.refusal, "")
    attrs = fit.attributes()
    assert attrs["fit_verdict"] == "refused: " + fit.refusal
    assert "fit_I0" not in attrs and "fit_mu2_ci95_low" not in attrs


def test_each_identifiability_rule_refuses_alone():
    from suspsim.analysis.fit import _refusal

    fine = {k: (0.5, 1.0) for k in NAMES}
    corr = np.eye(4)
    assert _refusal(fine, corr, 10.0) == ""
    assert "condition number" in _refusal(fine, corr, 1e7)
    strong = corr.copy()
    strong[0, 2] = strong[2, 0] = -0.995
    assert "mu1 and I0 correlated at 0.9950" in _refusal(fine, strong, 10.0)
    assert "spans 1.3 decades" in _refusal({**fine, "I0": (0.001, 0.02)}, corr, 10.0)
    assert "reaches zero" in _refusal({**fine, "mu1": (-0.1, 0.5)}, corr, 10.0)


def test_a_large_reduced_chi2_widens_the_intervals_and_is_said():
    """Errors ten times too small: χ² grows a hundredfold, the intervals stay (widened by
    √χ²), the fit is not refused and the table says the law misses the runs."""
    iv, mu, mu_err, phi, phi_err = synthetic(5)
    fair = fit_boyer(iv, mu, mu_err, phi, phi_err)
    tight = fit_boyer(iv, mu, mu_err / 10, phi, phi_err / 10)
    assert tight.identifiable and tight.reduced_chi2 > 50
    for k in NAMES:
        lo, hi = tight.intervals[k]
        assert hi - lo > 0.5 * (fair.intervals[k][1] - fair.intervals[k][0]), k
    assert "does not describe these runs within their errors" in fit_table(tight)


def test_the_reference_fit_is_reported_with_intervals():
    """validation/lubrication_terms.nc, with its unsteady runs (as its fit_* attributes
    were made): the 'all' model (every lubrication term) is identifiable, its intervals
    printed; 'normal' (mu2 in the thousands, I0 and mu2 traded off) is refused. Without
    the unsteady runs (the default) 'all' keeps 13 of its 18 runs and I0 is no longer
    determined to a decade; 'normal+shear' is determined both ways."""
    import xarray as xr

    from suspsim.analysis.fit import fit_campaign

    with xr.open_dataset(REFERENCE) as ds:
        both = fit_campaign(ds, unsteady=True)
        steady_only = fit_campaign(ds)
    good = both["all"]
    assert good.identifiable, good.refusal
    assert len(good.runs) == 18 and "95 % interval" in fit_table(good)
    for k in NAMES:
        lo, hi = good.intervals[k]
        assert 0 < lo < good.values[k] < hi
    assert not both["normal"].identifiable
    assert "mu2 and I0 correlated" in both["normal"].refusal
    assert len(steady_only["all"].runs) == 13
    assert "interval of I0 spans" in steady_only["all"].refusal
    assert steady_only["normal+shear"].identifiable and both["normal+shear"].identifiable
