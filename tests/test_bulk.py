"""Bulk values (suspsim/analysis/bulk.py): the central shear rate of a profile with a known
slope and noise, the window that keeps the glued layers out, the bulk values of a real
tiny run's dataset, and their computation by `collect` for datasets written without them.
"""

import warnings

import numpy as np
import pytest
import xarray as xr
from test_faults import ran_once

from suspsim import collect as coll
from suspsim import io, schema
from suspsim.analysis import bulk
from suspsim.config import RunConfig

BINS = 20
Y = (np.arange(BINS) + 0.5) / BINS  # bin centres y/H
SLOPE = 1.2  # γ̇_bulk / (V/H) of the synthetic profiles


def profile(rng, sigma):
    """A scaled velocity profile that is linear (slope SLOPE) in the centre, with the
    plate velocity ±1/2 in the two outer bins on each side (the glued layers and the
    layering: nothing like the central line), plus Gaussian noise of the bins' sigma."""
    u = SLOPE * (Y - 0.5)
    u[:4], u[-4:] = -0.5, 0.5
    return u + rng.normal(0.0, 1.0, BINS) * sigma


def test_window_keeps_the_bins_inside_the_band():
    inside = bulk.window_bins(Y, bulk.band_window(0.6))
    np.testing.assert_allclose(Y[inside], np.arange(0.225, 0.8, 0.05))
    # 14 bins of 1/14: the bins [2/14, 3/14] and [11/14, 12/14] straddle 0.2 and 0.8 and
    # stay out; [3/14, 11/14] is in
    y14 = (np.arange(14) + 0.5) / 14
    inside = bulk.window_bins(y14, (0.2, 0.8))
    np.testing.assert_array_equal(np.flatnonzero(inside), np.arange(3, 11))


def test_weighted_slope_and_its_error_match_the_scatter_of_draws():
    rng = np.random.default_rng(7)
    sigma = 0.004 * (1.0 + Y)  # unequal errors: the weights matter
    fits = [bulk.central_slope(Y, profile(rng, sigma), sigma) for _ in range(4000)]
    slopes = np.array([f.value for f in fits])
    error = fits[0].error  # the weighted error depends on sigma only
    assert all(f.weighted and f.n_bins == 12 for f in fits)
    # unbiased: the mean of 4000 draws is within 4 of its standard errors of the slope
    assert abs(slopes.mean() - SLOPE) < 4 * error / np.sqrt(slopes.size)
    # the stated error is the scatter of the draws (std of 4000 draws: ±1.1 %)
    assert slopes.std(ddof=1) == pytest.approx(error, rel=0.05)
    # the reduced chi-square of a linear profile with the right errors is about 1
    assert np.mean([f.reduced_chi2 for f in fits]) == pytest.approx(1.0, abs=0.03)


def test_unweighted_slope_error_from_the_residuals_matches_the_scatter():
    rng = np.random.default_rng(8)
    fits = [bulk.central_slope(Y, profile(rng, 0.005)) for _ in range(4000)]
    slopes = np.array([f.value for f in fits])
    assert not fits[0].weighted
    assert abs(slopes.mean() - SLOPE) < 4 * slopes.std() / np.sqrt(slopes.size)
    # the residual-based error is random; its mean square is the slope's variance
    rms = np.sqrt(np.mean([f.error**2 for f in fits]))
    assert slopes.std(ddof=1) == pytest.approx(rms, rel=0.05)


def test_bins_outside_the_window_do_not_enter():
    rng = np.random.default_rng(9)
    sigma = np.full(BINS, 0.003)
    u = profile(rng, sigma)
    base = bulk.central_slope(Y, u, sigma)
    changed = u.copy()
    outside = ~bulk.window_bins(Y, bulk.band_window())
    changed[outside] = rng.normal(0.0, 10.0, outside.sum())  # glued layers: anything
    errors = sigma.copy()
    errors[outside] = np.nan  # and their errors unusable: still a weighted fit
    again = bulk.central_slope(Y, changed, errors)
    assert again.weighted
    assert (again.value, again.error) == (base.value, base.error)
    # a whole-gap fit of the same profile is far from the central slope
    whole = bulk.central_slope(Y, u, sigma, window=(0.0, 1.0))
    assert abs(whole.value - SLOPE) > 5 * whole.error


def _rows(rng, samples, bins, slope_noise, bin_noise, memory=0.0):
    """Per-sample profile rows (schema.PROFILE_SUMS layout [samples, sums, bins]) of a
    linear profile of slope 1 whose whole central part fluctuates together from sample to
    sample (slope noise, AR(1) in time with `memory`) plus independent noise per bin."""
    y = bulk.profile_centres(bins)
    k = {name: j for j, name in enumerate(schema.PROFILE_SUMS)}
    rows = np.zeros((samples, len(schema.PROFILE_SUMS), bins))
    common = np.empty(samples)
    state = 0.0
    for t in range(samples):
        state = memory * state + np.sqrt(1 - memory**2) * rng.standard_normal()
        common[t] = state
    u = ((1.0 + slope_noise * common)[:, None] * (y - 0.5)
         + bin_noise * rng.standard_normal((samples, bins)))
    rows[:, k["mass"]] = 2.0
    rows[:, k["momentum_x_scaled"]] = 2.0 * u
    return rows


def test_the_dataset_error_of_the_bulk_slope_holds_when_the_bins_move_together():
    """A run's bulk slope and its error come from the time series of each sample's own
    slope: where one sample's whole profile moves together (and samples are correlated in
    time) that error matches the scatter of the slope over independent repetitions, while
    the weighted fit of the mean profile, taking the bins as independent, is far too small."""
    from suspsim.runner import _bulk_slope, profile_errors

    rng = np.random.default_rng(5)
    means, errors, independent = [], [], []
    for _ in range(300):
        rows = _rows(rng, samples=200, bins=20, slope_noise=0.3, bin_noise=0.01, memory=0.5)
        mean, error = _bulk_slope(rows, 0.6)
        means.append(mean)
        errors.append(error)
        u = rows[:, 2].mean(axis=0) / 2.0
        err = profile_errors(rows)["profile_velocity_scaled_err"]
        independent.append(bulk.central_slope(bulk.profile_centres(20), u, err).error)
    scatter = np.std(means, ddof=1)
    assert np.mean(means) == pytest.approx(1.0, abs=3 * scatter / np.sqrt(len(means)))
    assert np.mean(errors) == pytest.approx(scatter, rel=0.15)
    assert np.mean(independent) < 0.5 * scatter


def test_bulk_values_and_window():
    rng = np.random.default_rng(10)
    sigma = np.full(BINS, 0.002)
    u = profile(rng, sigma)
    eta, rate, p = 0.3, 2.0, 750.0
    got = bulk.bulk_values(Y, u, sigma, eta, p, rate)
    slope = bulk.central_slope(Y, u, sigma)
    assert got["shear_rate_ratio_bulk"] == slope.value
    assert got["I_v_bulk"] == pytest.approx(eta * slope.value * rate / p, rel=1e-12)
    assert got["I_v_bulk_err"] == pytest.approx(eta * slope.error * rate / p, rel=1e-12)
    assert bulk.window_bins(Y, bulk.band_window()).sum() == 12  # y/H in [0.2, 0.8]
    # a narrower band (output.bulk_band) narrows the window
    assert bulk.window_bins(Y, bulk.band_window(0.4)).sum() == 8


def test_names_and_default_band_agree_with_schema_and_config():
    assert set(bulk.BULK_NAMES) == set(schema.BULK_LONG_NAMES)
    assert bulk.DEFAULT_BAND == RunConfig().output.bulk_band
    assert bulk.band_of(None) == bulk.DEFAULT_BAND
    cfg = RunConfig.model_validate({"output": {"bulk_band": 0.5}})
    assert bulk.band_of(cfg.model_dump_json()) == 0.5
    for name in bulk.BULK_NAMES:
        assert schema.variable(name).dims == ()
        assert schema.steady_variable(name).dims == ("run",)


# a lubricated run of 200 spheres to strain 0.3 (unsteady, but with a window and profiles)
WET = """
name = "wet"
[base]
seed = 3
[base.geometry]
n_particles = 200
[base.loading]
strain = 0.3
[base.hydrodynamics]
rolling = false
twist = false
[base.output]
steady_min_strain = 0.05
snapshots = false
profile_bins = 10
[[series]]
control = "viscosity"
viscous_number = [0.1]
"""


@pytest.fixture(scope="module")
def wet(tmp_path_factory):
    """The output folder of the wet tiny campaign run once, and its run dataset."""
    out = ran_once(tmp_path_factory, WET, "bulk")
    (path,) = sorted((out / "runs").glob("*.nc"))
    return out, path


def test_a_run_dataset_carries_the_bulk_values(wet):
    _, path = wet
    ds = io.read_run(path)
    assert ds.attrs["status"] in ("done", "unsteady")
    for name in bulk.BULK_NAMES:
        assert name in ds and np.isfinite(float(ds[name])), name
        assert ds[name].attrs["long_name"] == schema.variable(name).long_name
    ratio, err = float(ds.shear_rate_ratio_bulk), float(ds.shear_rate_ratio_bulk_err)
    assert 0.5 < ratio < 2.0 and 0 < err < 0.5
    # the slope of the dataset's own steady profile (what collect computes for an older
    # dataset) agrees within the error
    again = bulk.bulk_values(ds.y.values, ds.profile_velocity_scaled.values,
                             ds.profile_velocity_scaled_err.values, ds.attrs["viscosity"],
                             ds.attrs["pressure"], ds.attrs["imposed_shear_rate"])
    assert abs(ratio - again["shear_rate_ratio_bulk"]) < 2 * err
    nominal = ds.attrs["viscosity"] * ds.attrs["imposed_shear_rate"] / ds.attrs["pressure"]
    assert float(ds.I_v_bulk) == pytest.approx(ratio * nominal, rel=1e-9)


def _from_profiles(ds: xr.Dataset) -> dict[str, float]:
    """The bulk values of a run dataset's own steady profile (central_slope)."""
    return bulk.bulk_values(ds.y.values, ds.profile_velocity_scaled.values,
                            ds.profile_velocity_scaled_err.values, ds.attrs["viscosity"],
                            ds.attrs["pressure"], ds.attrs["imposed_shear_rate"])


def _without_bulk(ds: xr.Dataset) -> xr.Dataset:
    return ds.drop_vars([n for n in bulk.BULK_NAMES if n in ds])


def test_collect_computes_them_for_an_old_run_dataset(wet, tmp_path):
    out, path = wet
    original = io.read_run(path)
    old = tmp_path / "old"
    (old / "runs").mkdir(parents=True)
    io.write_atomic(_without_bulk(original), old / "runs" / path.name)
    assert "I_v_bulk" not in io.read_run(old / "runs" / path.name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", coll.CollectWarning)
        steady = coll.collect(old)
        fresh = coll.collect(out, output=tmp_path / "fresh.nc")
    expected = _from_profiles(original)
    for name in bulk.BULK_NAMES:
        assert steady[name].attrs["long_name"] == schema.steady_variable(name).long_name
        # the older dataset: from its profiles and the steady window's V/H (the default
        # control keeps V/H at the imposed rate); the current one: its stored values
        np.testing.assert_allclose(steady[name].values, expected[name], rtol=1e-9)
        np.testing.assert_allclose(fresh[name].values, float(original[name]), rtol=1e-9)
    assert steady.attrs["fit_basis"] == "nominal"


def test_collect_computes_them_for_an_included_steady_file(wet, tmp_path):
    out, path = wet
    original = io.read_run(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", coll.CollectWarning)
        collected = coll.collect(out, output=tmp_path / "with.nc")
        io.write_atomic(_without_bulk(collected), tmp_path / "older.nc")
        steady = coll.collect(tmp_path / "empty", include=[tmp_path / "older.nc"],
                              output=tmp_path / "again.nc", fit_bulk=True)
    expected = _from_profiles(original)  # its profiles are the run's
    for name in bulk.BULK_NAMES:
        np.testing.assert_allclose(steady[name].values, expected[name], rtol=1e-9)
    assert steady.attrs["fit_basis"] == "bulk"
    with xr.open_dataset(tmp_path / "again.nc") as ds:
        assert ds.attrs["fit_basis"] == "bulk" and "I_v_bulk" in ds


def test_at_bulk_swaps_the_values_the_fit_and_figures_take(wet, tmp_path):
    out, _ = wet
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", coll.CollectWarning)
        steady = coll.collect(out, output=tmp_path / "s.nc")
    view = coll.at_bulk(steady)
    np.testing.assert_array_equal(view.I_v_measured.values, steady.I_v_bulk.values)
    np.testing.assert_array_equal(view.I_v_measured_err.values, steady.I_v_bulk_err.values)
    for name in ("phi", "phi_contact"):
        np.testing.assert_array_equal(view[name].values, steady.phi_bulk.values)
        np.testing.assert_array_equal(view[f"{name}_err"].values, steady.phi_bulk_err.values)
    np.testing.assert_array_equal(view.mu.values, steady.mu.values)
    assert not np.array_equal(view.phi.values, steady.phi.values)


def test_the_committed_reference_file_gets_its_central_shear_rates():
    """validation/lubrication_terms.nc has profiles without errors: the unweighted slope
    over y/H in [0.2, 0.8] of its first "all" run at I_v = 0.005 is the central shear
    rate read off its profile by hand, (u(0.775) - u(0.225)) / 0.55 within its noise."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "validation" / "lubrication_terms.nc"
    steady = coll.with_bulk(xr.load_dataset(path))
    first = np.flatnonzero((steady.variant.values == "all") & (steady.I_v.values == 0.005))[0]
    u = steady.profile_velocity_scaled.values[first]
    y = steady.y.values
    by_hand = (u[y == 0.775][0] - u[y == 0.225][0]) / 0.55
    got = float(steady.shear_rate_ratio_bulk[first])
    assert got == pytest.approx(by_hand, abs=0.05)
    assert 1.1 < got < 1.3  # the centre shears faster than V/H at small I_v


def test_report_bulk_draws_fits_and_tabulates_at_the_bulk_values(tmp_path):
    import shutil
    from pathlib import Path

    from suspsim.report import build, overlay

    source = Path(__file__).resolve().parents[1] / "validation" / "lubrication_terms.nc"
    ref = overlay.load_reference(source, "all", bulk=True)
    steady = coll.with_bulk(xr.load_dataset(source))
    (series,) = ref.series
    k = np.flatnonzero((steady.variant.values == "all") & (steady.I_v.values == 0.01))
    j = int(np.flatnonzero(series.iv == 0.01)[0])
    assert series.x[j] == pytest.approx(steady.I_v_bulk.values[k].mean())
    assert series.phi[j] == pytest.approx(steady.phi_bulk.values[k].mean())
    assert overlay.load_reference(source, "all").series[0].x is None
    pages = {}
    for flag in (False, True):
        out = tmp_path / str(flag)
        out.mkdir()
        shutil.copy(source, out / "steady.nc")
        page = build.build_report(out, figures=["fig10"], formats=["png"], reference=source,
                                  reference_variant="all", bulk=flag)
        pages[flag] = page.read_text()
    assert "I_v_bulk (runs / reference)" in pages[True]
    assert "I_v_bulk (runs / reference)" not in pages[False]
    assert "Δmu bulk [%]" in pages[False] and "Δmu bulk [%]" in pages[True]
    # the fit at the bulk values is another fit
    fitted = [[line for line in pages[f].splitlines() if line.startswith("| phi_m |")]
              for f in (False, True)]
    assert fitted[0] and fitted[1] and fitted[0] != fitted[1]
