"""Report: the figure functions on small synthetic datasets (lines, error bars, points,
labels, legends clear of the data, log I_v axes, the dry reference, roses, gap profiles,
missing optional variables), build_report on a synthetic campaign folder (report.md and
report.html, figures of earlier invocations kept and listed apart), and `suspsim report`
on a tiny real campaign."""

import json
import os
import re
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr
from matplotlib.container import ErrorbarContainer
from matplotlib.legend import Legend
from typer.testing import CliRunner

from suspsim import campaign as camp
from suspsim import io
from suspsim.analysis import boyer
from suspsim.campaign_file import load_campaign
from suspsim.cli import app
from suspsim.report import build
from suspsim.report import figures as F
from suspsim.uncertainty import seed_mean

cli = CliRunner()
SHARES = ("contact", "lub_normal", "lub_shear", "fluid", "inertial")


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


# -- synthetic data --------------------------------------------------------------------
def steady_dataset(rows: list[dict], n_theta: int = 0, micro=tuple(F.MICROSTRUCTURE),
                   zero_shares=("fluid",), errors: bool = True) -> xr.Dataset:
    """A collected dataset (dimension run) with the coordinates and variables of
    campaign.collect; rows: coordinates of each run (I_v, series, variant, roughness, ...).
    mu, phi follow the Boyer law; shares tau_* split T_x, those in zero_shares are 0."""
    n = len(rows)
    iv = np.array([r["I_v"] for r in rows], float)
    coords = {
        "I_v": iv,
        "series": [r.get("series", "") for r in rows],
        "variant": [r.get("variant", "") for r in rows],
        "roughness": [r.get("roughness", 0.035) for r in rows],
        "viscosity": [0.0 if r["I_v"] == 0 else 10.0 for r in rows],
        "seed": [1] * n,
        "run_id": [f"run{i:03d}" for i in range(n)],
        "task": list(range(n)),
    }
    t_y = np.full(n, 750.0)
    mu = boyer.boyer_mu(iv) * 1.05
    data = {"mu": mu, "phi": boyer.boyer_phi(iv) * 0.98, "phi_bulk": boyer.boyer_phi(iv) * 0.99,
            "T_y": t_y, "T_x": mu * t_y,
            "I_v_measured": iv * 1.01}
    weights = {"contact": 0.5, "lub_normal": 0.3, "lub_shear": 0.2, "fluid": 0.0,
               "inertial": 0.01}
    for s in SHARES:
        data[f"tau_{s}"] = 0.0 * iv if s in zero_shares else weights[s] * mu * t_y
    ds = xr.Dataset({k: ("run", np.asarray(v, float)) for k, v in data.items()},
                    coords={k: ("run", np.asarray(v)) for k, v in coords.items()})
    if errors:
        for k in list(data):
            ds[f"{k}_err"] = ("run", 0.01 * np.abs(np.asarray(data[k], float)) + 1e-4)
    if n_theta:
        theta = (np.arange(n_theta) + 0.5) * np.pi / n_theta
        ds = ds.assign_coords(theta=("theta", theta, {"units": "rad"}))
        for k, name in enumerate(micro):
            values = np.sin(2 * theta[None, :] + k) * (1 + iv[:, None])
            ds[name] = (("run", "theta"), values, {"units": "1/rad"})
    ds.attrs["campaign"] = "synthetic"
    return ds


def run_dataset(n: int = 50, pore: bool = True, zero=("fluid",), missing=()) -> xr.Dataset:
    """A per-run dataset: time series on dimension strain and the steady window."""
    strain = np.linspace(0.0, 2.0, n)
    data = {"time": strain / 2.0, "T_x": 300 + 50 * np.exp(-strain),
            "phi": 0.57 - 0.01 * strain,
            "pore_pressure": (-20 * np.exp(-3 * strain)) if pore else 0 * strain}
    for k, s in enumerate(SHARES):
        data[f"tau_{s}"] = 0 * strain if s in zero else (k + 1) * 10 + strain
    ds = xr.Dataset({k: ("strain", v) for k, v in data.items() if k not in missing},
                    coords={"strain": strain})
    ds["steady_strain_start"] = 1.0
    ds["steady_strain_end"] = 2.0
    return ds


def iv_rows(series=("viscosity", "shear_rate", "pressure"), ivs=(0.05, 0.1, 0.2, 0.3),
            **extra) -> list[dict]:
    return [{"I_v": iv, "series": s, **extra} for s in series for iv in ivs]


def containers(ax) -> list[ErrorbarContainer]:
    return [c for c in ax.containers if isinstance(c, ErrorbarContainer)]


def plain_lines(ax) -> list:
    """Lines that are not part of an errorbar container (e.g. the Boyer law)."""
    parts = {id(a) for c in containers(ax) for a in (c.lines[0], *c.lines[1]) if a is not None}
    return [line for line in ax.lines if id(line) not in parts]


def n_points(container: ErrorbarContainer) -> int:
    return len(container.lines[0].get_xdata())


def assert_labelled(*axes):
    for ax in axes:
        assert ax.get_xlabel() and ax.get_ylabel()


def legend_of(ax) -> Legend:
    """The legend that holds the entries of ax: the figure's (one legend below the panels)
    or the Axes' own."""
    legends = [*ax.figure.legends, *(a.get_legend() for a in ax.figure.axes if a.get_legend())]
    assert len(legends) == 1, legends
    return legends[0]


def legend_texts(ax) -> list[str]:
    return [t.get_text() for t in legend_of(ax).get_texts()]


def assert_legend_outside(ax):
    """After a draw, the legend's box meets no Axes' area (the data area of every panel)."""
    fig = ax.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = legend_of(ax).get_window_extent(renderer)
    assert box.width > 0 and box.height > 0
    for a in fig.axes:
        area = a.get_window_extent(renderer)
        assert not box.overlaps(area), (box, area)


def dry_lines(ax) -> list:
    return [line for line in ax.lines if line.get_label().startswith("dry")]


# -- Boyer law -------------------------------------------------------------------------
def test_boyer_law_limits_and_formula():
    assert boyer.boyer_mu(0.0) == pytest.approx(boyer.MU1)
    assert boyer.boyer_phi(0.0) == pytest.approx(boyer.PHI_M)
    assert boyer.boyer_mu_contact(1e6) == pytest.approx(boyer.MU2, rel=1e-6)
    iv = 0.1
    expected = 0.32 + (0.7 - 0.32) / (1 + 0.005 / iv) + iv + 2.5 * 0.585 * np.sqrt(iv)
    assert boyer.boyer_mu(iv) == pytest.approx(expected)
    assert boyer.boyer_phi(iv) == pytest.approx(0.585 / (1 + np.sqrt(iv)))
    assert boyer.boyer_mu(np.array([0.0, 0.1])).shape == (2,)
    with pytest.raises(ValueError):
        boyer.boyer_mu(-0.1)


# -- figures ---------------------------------------------------------------------------
def test_fig7_transient_three_panels_one_line_per_run():
    runs = [("coupled", run_dataset(40)), ("uncoupled", run_dataset(40, pore=False))]
    axes = F.fig7_transient(runs)
    assert len(axes) == 3
    for ax in axes:
        assert len(ax.lines) == 2 and all(len(line.get_xdata()) == 40 for line in ax.lines)
    assert_labelled(*axes)
    assert "[Pa]" in axes[0].get_ylabel() and axes[0].get_xlabel() == r"$\gamma$"
    assert legend_texts(axes[0]) == ["coupled", "uncoupled"]
    # one colour per run in every panel
    assert [line.get_color() for line in axes[1].lines] == [
        line.get_color() for line in axes[2].lines]
    assert_legend_outside(axes[0])


def test_fig7_skips_a_missing_variable():
    runs = [("a", run_dataset(missing=("pore_pressure",))), ("b", run_dataset())]
    axes = F.fig7_transient(runs)
    assert [len(ax.lines) for ax in axes] == [2, 1, 2]
    with pytest.raises(F.NotEnoughData):
        F.fig7_transient([])


def test_fig8_draws_T_x_and_the_non_zero_shares():
    ax = F.fig8_stress_decomposition(run_dataset(30, zero=("fluid",)))
    assert len(ax.lines) == 1 + 4  # T_x and four shares; tau_fluid is zero throughout
    assert all(len(line.get_xdata()) == 30 for line in ax.lines)
    assert_labelled(ax)
    assert "[Pa]" in ax.get_ylabel()
    ax = F.fig8_stress_decomposition(run_dataset(zero=("fluid", "lub_shear"),
                                                 missing=("tau_inertial",)))
    assert len(ax.lines) == 1 + 2
    with pytest.raises(F.NotEnoughData):
        F.fig8_stress_decomposition(run_dataset(missing=("T_x",)))


def test_fig9_one_errorbar_series_per_control_and_the_boyer_line():
    ds = steady_dataset(iv_rows())
    ax_mu, ax_phi = F.fig9_iv_scaling(ds)
    for ax in (ax_mu, ax_phi):
        cs = containers(ax)
        assert len(cs) == 3 and all(n_points(c) == 4 for c in cs)
        assert all(c.has_yerr and c.has_xerr for c in cs)
        assert len(plain_lines(ax)) == 1  # the Boyer law
    assert_labelled(ax_mu, ax_phi)
    assert ax_mu.get_xlabel() == r"$I_v$" and r"\mu" in ax_mu.get_ylabel()
    assert r"\phi" in ax_phi.get_ylabel()
    legend = legend_texts(ax_mu)
    assert len(legend) == 4 and r"$\eta$ varied" in legend
    assert_legend_outside(ax_mu)
    assert ax_mu.get_xscale() == "linear"
    # the plotted x values are the measured I_v, sorted
    x = containers(ax_mu)[0].lines[0].get_xdata()
    assert np.allclose(x, np.array([0.05, 0.1, 0.2, 0.3]) * 1.01)


def test_fig9_without_errors_or_measured_iv():
    ds = steady_dataset(iv_rows(), errors=False).drop_vars("I_v_measured")
    ax_mu, _ = F.fig9_iv_scaling(ds, boyer=False)
    assert len(containers(ax_mu)) == 3 and not plain_lines(ax_mu)
    assert np.allclose(containers(ax_mu)[0].lines[0].get_xdata(), [0.05, 0.1, 0.2, 0.3])


def test_fig10_one_series_per_variant_and_the_dry_run_as_reference():
    rows = [{"I_v": 0.0, "variant": "dry"}] + [
        {"I_v": iv, "series": "viscosity", "variant": v}
        for v in ("normal", "normal+shear", "all") for iv in (0.01, 0.1, 0.3)]
    ds = steady_dataset(rows)
    _, axes = plt.subplots(1, 2)  # no constrained layout: the legend goes beside
    returned = F.fig10_lubrication_terms(ds, ax=axes)
    assert list(returned) == list(axes)
    # the dry run is no point of a hydrodynamic-term series (nor at I_v = 0)
    counts = [n_points(c) for c in containers(axes[0])]
    assert counts == [3, 3, 3]
    for ax, name in zip(axes, ("mu", "phi")):
        x = np.concatenate([c.lines[0].get_xdata() for c in containers(ax)])
        assert np.all(x > 0)
        (dry,) = dry_lines(ax)
        assert dry not in [c.lines[0] for c in containers(ax)]
        np.testing.assert_allclose(dry.get_ydata(), float(ds[name][0]))  # horizontal
        assert dry.get_xdata()[0] == 0 and dry.get_xdata()[-1] == 1  # across the axes
        (band,) = ax.patches  # ± the standard error
        err = float(ds[f"{name}_err"][0])
        assert band.get_y() == pytest.approx(float(ds[name][0]) - err)
        assert band.get_height() == pytest.approx(2 * err)
        assert [t.get_text() for t in ax.texts] == ["dry"]
        assert len(plain_lines(ax)) == 2  # the Boyer law and the dry reference
    legend = legend_texts(axes[0])
    assert sorted(legend) == sorted(["normal", "normal+shear", "all", r"dry ($I_v \to 0$)",
                                     "Boyer et al. 2011"])
    assert_legend_outside(axes[0])
    assert_labelled(*axes)
    with pytest.raises(ValueError, match="2 panels"):
        F.fig10_lubrication_terms(steady_dataset(rows), ax=axes[0])


def test_the_dry_reference_is_the_dry_run_nearest_the_quasi_static_limit():
    rows = [{"I_v": 0.0, "variant": "dry"}, {"I_v": 0.0, "variant": "dry"},
            {"I_v": 0.1, "variant": "all"}]
    ds = steady_dataset(rows)
    ds["I"] = ("run", [0.02, 0.005, 0.14])
    ds["mu"][:2] = [0.40, 0.35]
    assert F.dry_reference(ds) == 1
    ax_mu, _ = F.fig10_lubrication_terms(ds)
    (dry,) = dry_lines(ax_mu)
    np.testing.assert_allclose(dry.get_ydata(), 0.35)
    assert "$I$ = 0.005" in dry.get_label()
    # a dataset of dry runs only has no I_v series to draw
    with pytest.raises(F.NotEnoughData, match="fluid"):
        F.fig10_lubrication_terms(ds.isel(run=[0, 1]))
    # the wet coordinate, when collected, says which runs are dry
    ds = steady_dataset([{"I_v": 0.0, "variant": "dry"}, {"I_v": 0.1, "variant": "all"}])
    ds = ds.assign_coords(wet=("run", [1, 1]))
    assert F.dry_reference(ds) is None


@pytest.mark.parametrize("figure", [F.fig9_iv_scaling, F.fig10_lubrication_terms,
                                    F.fig11_mu_decomposition, F.fig12_roughness])
def test_log_iv_axes(figure):
    ds = steady_dataset([{"I_v": 0.0, "variant": "dry"}, *iv_rows(ivs=(0.005, 0.05, 0.3))])
    axes = figure(ds, log_iv=True)
    axes = [axes] if not isinstance(axes, tuple) else list(axes)
    for ax in axes:
        assert ax.get_xscale() == "log" and ax.get_xlabel() == r"$I_v$"
        x = np.concatenate([c.lines[0].get_xdata() for c in containers(ax)])
        assert x.size and np.all(x > 0)
        boyer_lines = [line for line in plain_lines(ax) if line not in dry_lines(ax)]
        assert boyer_lines and all(np.min(line.get_xdata()) > 0 for line in boyer_lines)
        assert np.min(boyer_lines[0].get_xdata()) < 0.005 * 1.01  # reaches the data
        assert len(dry_lines(ax)) == 1
    assert_legend_outside(axes[0])
    linear = figure(ds)
    linear = [linear] if not isinstance(linear, tuple) else list(linear)
    assert all(ax.get_xscale() == "linear" for ax in linear)


def test_fig10_leaves_out_runs_without_a_steady_state():
    ds = steady_dataset([{"I_v": 0.1, "variant": "a"}, {"I_v": 0.2, "variant": "b"}])
    ds["mu"][1] = np.nan
    ax_mu, _ = F.fig10_lubrication_terms(ds)
    assert len(containers(ax_mu)) == 1
    ds["mu"][0] = np.nan
    with pytest.raises(F.NotEnoughData):
        F.fig10_lubrication_terms(ds)


def test_fig11_mu_and_its_shares_with_the_boyer_law_and_contact_part():
    ds = steady_dataset(iv_rows(series=("viscosity",)), zero_shares=("fluid",))
    ax = F.fig11_mu_decomposition(ds)
    cs = containers(ax)
    assert len(cs) == 1 + 4  # mu and the shares except the all-zero tau_fluid
    assert all(n_points(c) == 4 for c in cs)
    assert len(plain_lines(ax)) == 2  # Boyer mu and mu_c
    assert_labelled(ax)
    assert_legend_outside(ax)
    # the contact share is tau_contact / T_y
    contact = cs[1].lines[0].get_ydata()
    assert np.allclose(contact, (ds.tau_contact / ds.T_y).values)
    # the contact part of the Boyer law is its own line
    assert any(np.allclose(line.get_ydata(), boyer.boyer_mu_contact(line.get_xdata()))
               for line in plain_lines(ax))
    ax = F.fig11_mu_decomposition(ds.drop_vars(["tau_lub_shear", "tau_lub_shear_err"]))
    assert len(containers(ax)) == 1 + 3


def test_fig12_one_series_per_roughness():
    rows = [r for eps in (0.01, 0.035, 0.1) for r in iv_rows(("viscosity",), (0.02, 0.1, 0.3),
                                                            roughness=eps)]
    ax_mu, ax_phi = F.fig12_roughness(steady_dataset(rows))
    for ax in (ax_mu, ax_phi):
        assert [n_points(c) for c in containers(ax)] == [3, 3, 3]
    assert_labelled(ax_mu, ax_phi)
    assert r"$\varepsilon_r$ = 0.035" in legend_texts(ax_mu)
    assert_legend_outside(ax_mu)


def test_fig13_one_panel_per_variable_one_line_per_run():
    ds = steady_dataset(iv_rows(("viscosity",), (0.0, 0.025, 0.2)), n_theta=18)
    axes = F.fig13_microstructure(ds)
    assert len(axes) == 8
    for ax in axes:
        assert len(ax.lines) == 3 and all(len(line.get_xdata()) == 18 for line in ax.lines)
        assert ax.get_xlabel() == r"$\theta$ [rad]" and ax.get_ylabel()
        assert ax.get_xlim() == (0.0, np.pi)
    assert "[1/rad]" in axes[0].get_ylabel()
    assert len(legend_texts(axes[0])) == 3
    assert_legend_outside(axes[0])
    axes = F.fig13_microstructure(ds, runs=["run002", 0])
    assert all(len(ax.lines) == 2 for ax in axes)


def test_fig13_skips_missing_variables_and_nan_runs():
    ds = steady_dataset(iv_rows(("viscosity",), (0.0, 0.2)), n_theta=12,
                        micro=("contact_density", "gap_mean", "vn_mean"))
    ds["gap_mean"][0] = np.nan
    axes = F.fig13_microstructure(ds.drop_vars("theta"))  # uniform bins without the coord
    assert len(axes) == 3
    assert [len(ax.lines) for ax in axes] == [2, 1, 2]
    assert np.allclose(axes[0].lines[0].get_xdata(), (np.arange(12) + 0.5) * np.pi / 12)
    with pytest.raises(F.NotEnoughData):
        F.fig13_microstructure(steady_dataset(iv_rows()))


def test_fig13_polar_roses_mirrored_over_the_full_circle():
    ds = steady_dataset(iv_rows(("viscosity",), (0.025, 0.2)), n_theta=18)
    ds["contact_density"] = np.abs(ds["contact_density"]) + 0.1  # a fabric is >= 0
    ds["tau_lub_shear_density"][0] = 0.0  # e.g. a run without shear lubrication
    names = F.polar_variables(ds)
    # the sum tau_lub_density is left out next to its two parts
    assert names == ["contact_density", "tau_contact_density", "tau_lub_normal_density",
                     "tau_lub_shear_density"]
    axes = F.fig13_polar(ds)
    assert len(axes) == 4 and all(a.name == "polar" for a in axes)
    theta = F.theta_centres(ds)
    for a, name in zip(axes, names):
        runs = [line for line in a.lines if not line.get_label().startswith("$r = 0$")]
        assert len(runs) == (1 if name == "tau_lub_shear_density" else 2)
        t, r = runs[-1].get_xdata(), runs[-1].get_ydata()
        assert len(t) == 2 * 18 + 1
        np.testing.assert_allclose(t[:18], theta)
        np.testing.assert_allclose(t[18:36], theta + np.pi)  # θ + π: the same direction
        assert t[-1] == pytest.approx(t[0] + 2 * np.pi)  # closed
        np.testing.assert_allclose(r[:18], ds[name].values[1])
        np.testing.assert_allclose(r[18:36], r[:18])
        assert r[-1] == r[0]
        assert a.get_title()
    # the fabric is positive: radial axis from 0, no zero circle; the signed stress
    # densities start below zero with r = 0 drawn as a circle
    assert axes[0].get_rmin() == 0 and len(axes[0].lines) == 2
    for a in axes[1:]:
        assert a.get_rmin() < 0
        (zero,) = [line for line in a.lines if line.get_label().startswith("$r = 0$")]
        assert np.all(zero.get_ydata() == 0) and np.ptp(zero.get_xdata()) == pytest.approx(
            2 * np.pi)
    assert len(legend_texts(axes[0])) == 3  # two runs and the zero circle
    assert_legend_outside(axes[0])
    _, flat = plt.subplots(1, 4)
    with pytest.raises(ValueError, match="polar"):
        F.fig13_polar(ds, ax=flat)
    with pytest.raises(F.NotEnoughData):
        F.fig13_polar(steady_dataset(iv_rows()))
    # only normal lubrication: the sum would repeat the normal part; with no part, the sum
    zero = {"tau_lub_shear_density": 0.0 * ds["tau_lub_shear_density"]}
    assert "tau_lub_density" not in F.polar_variables(ds.assign(zero))
    assert F.polar_variables(ds.drop_vars(["tau_lub_normal_density",
                                           "tau_lub_shear_density"]))[-1] == "tau_lub_density"


def profile_run(iv: float, n: int = 10, lubricated: bool = True, pressure=750.0,
                missing=()) -> xr.Dataset:
    """A per-run dataset with gap profiles on dimension y (bin centres, y/H)."""
    y = (np.arange(n) + 0.5) / n
    lub = 1.0 if lubricated else 0.0
    data = {"profile_velocity_scaled": (y - 0.5) * (1 - iv),
            "profile_phi": 0.55 - 0.1 * iv - 0.05 * np.abs(y - 0.5),
            "profile_tau_contact": 150.0 + 10 * y,
            "profile_tau_lub_normal": lub * (80.0 + 0 * y),
            "profile_tau_lub_shear": lub * (40.0 + 5 * y)}
    ds = xr.Dataset({k: ("y", v) for k, v in data.items() if k not in missing},
                    coords={"y": y})
    if pressure is not None:
        ds.attrs["pressure"] = pressure
    return ds


def test_profiles_one_line_per_run_across_the_gap():
    runs = [("I_v = 0.05", profile_run(0.05)), ("I_v = 0.2", profile_run(0.2, pressure=500.0)),
            ("dry", profile_run(0.0, lubricated=False))]
    axes = F.profiles(runs)
    assert len(axes) == 5
    y = (np.arange(10) + 0.5) / 10
    for ax, name in zip(axes, F.PROFILES):
        data = [line for line in ax.lines if not line.get_label().startswith("affine")]
        # the dry run has no lubrication shares: no line rather than zeros
        assert len(data) == (2 if "lub" in name else 3), name
        for line in data:
            np.testing.assert_allclose(line.get_ydata(), y)  # y/H on the vertical axis
        assert ax.get_ylabel() == "$y / H$" and ax.get_ylim() == (0.0, 1.0)
    (affine,) = [line for line in axes[0].lines if line.get_label().startswith("affine")]
    np.testing.assert_allclose(affine.get_xdata(), [-0.5, 0.5])
    np.testing.assert_allclose(axes[0].lines[1].get_xdata(), (y - 0.5) * 0.8)
    # stresses over each run's own pressure
    np.testing.assert_allclose(axes[2].lines[1].get_xdata(), (150.0 + 10 * y) / 500.0)
    assert axes[2].get_xlabel().endswith("/ $P$")
    assert legend_texts(axes[0]) == ["I_v = 0.05", "I_v = 0.2", "dry",
                                     r"affine shear $y/H - 1/2$"]
    assert_legend_outside(axes[0])
    # without the pressure of every run the stresses stay in Pa
    axes = F.profiles([("a", profile_run(0.1, pressure=None, missing=("profile_phi",)))])
    assert len(axes) == 4 and axes[1].get_xlabel().endswith("[Pa]")


def test_profiles_need_the_profile_variables():
    with pytest.raises(F.NotEnoughData, match="profile_velocity_scaled"):
        F.profiles([("a", run_dataset())])
    with pytest.raises(F.NotEnoughData):
        F.profiles([])


# -- build_report on a synthetic campaign folder ----------------------------------------
def write_run(out: Path, run_id: str, task: int, labels: dict, pore: bool,
              viscosity: float = 10.0, profiles: bool = False) -> Path:
    ds = run_dataset(20, pore=pore, zero=() if pore else ("fluid",))
    if profiles:
        ds = ds.merge(profile_run(labels.get("I_v", 0.0), lubricated=viscosity > 0))
    ds.attrs.update(run_id=run_id, status="done", task=task, labels=json.dumps(labels),
                    config=json.dumps({"hydrodynamics": {"pore_pressure": pore}}),
                    viscosity=viscosity, pressure=750.0,
                    imposed_shear_rate=labels.get("I_v", 0.0) * 750.0 / max(viscosity, 1e-9))
    path = out / "runs" / f"{run_id}.nc"
    io.write_atomic(ds, path)
    return path


@pytest.fixture
def synthetic_dir(tmp_path):
    """A folder with per-run datasets (a coupled / uncoupled pair) and a steady.nc with
    three roughness values and microstructure, written after the runs."""
    out = tmp_path / "out"
    write_run(out, "run000", 0, {"variant": "coupled", "I_v": 0.2, "series": "viscosity"}, True)
    write_run(out, "run001", 1, {"variant": "uncoupled", "I_v": 0.2, "series": "viscosity"},
              False)
    old = 1_000_000_000
    for p in (out / "runs").glob("*.nc"):
        os.utime(p, (old, old))
    rows = [r for eps in (0.01, 0.035, 0.1) for r in iv_rows(("viscosity",), (0.02, 0.2),
                                                            roughness=eps)]
    io.write_atomic(steady_dataset(rows, n_theta=10), out / "steady.nc")
    return out


def runs_state(out: Path) -> dict:
    return {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}


def images(markdown: str) -> list[str]:
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", markdown)


def section(markdown: str, title: str) -> str:
    """The text of the '## title' section ('' when absent)."""
    parts = markdown.split(f"\n## {title}\n")
    return parts[1].split("\n## ")[0] if len(parts) > 1 else ""


def assert_html_matches(md_path: Path):
    """report.html beside report.md shows the same figures (inline <img>), links, headings
    and table rows."""
    text = md_path.read_text()
    page = md_path.with_suffix(".html").read_text()
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert re.findall(r'<img src="([^"]+)"', page) == images(text)
    # a link's text holds no bracket (a caption's "[0, π)" is no link text)
    md_links = re.findall(r"(?<!!)(?<!\\)\[[^\[\]]+\]\(([^)\s]+)\)", text)
    assert re.findall(r'<a href="([^"]+)"', page) == md_links
    assert len(re.findall(r"<h[1-3]>", page)) == len(re.findall(r"^#{1,3} ", text, re.MULTILINE))
    assert page.count("<tr>") == text.count("\n| ")  # header and rows; the |---| rule is none
    for name in images(text):
        assert (md_path.parent / name).exists()


def test_build_report_renders_what_the_data_supports(synthetic_dir):
    out = synthetic_dir
    before = runs_state(out)
    messages = []
    path = build.build_report(out, formats=("png", "svg"), log=messages.append)
    assert path == out / "report" / "report.md"
    drawn = ("fig7", "fig8", "fig11", "fig12", "fig13", "fig13polar")
    for name in drawn:
        for fmt in ("png", "svg"):
            assert (out / "report" / f"{name}.{fmt}").stat().st_size > 0
    text = path.read_text()
    assert images(text) == [f"{name}.png" for name in drawn]
    assert "Fig. 9 skipped: the campaign has only one control series (viscosity)" in text
    assert "Fig. 10 skipped:" in text and "Force network skipped:" in text
    assert "Profiles across the gap skipped: no run dataset has gap profiles" in text
    assert "## Other figures in this folder" not in text  # nothing from earlier
    assert_html_matches(path)
    for i in range(6):
        assert f"run{i:03d}" in text
    assert "run000 (coupled) and run001 (uncoupled)" in text
    assert any(m.startswith("fig9 skipped") for m in messages)
    assert runs_state(out) == before  # the runs are only read
    assert not list((out / "report").glob(".*tmp"))  # no temporary file left behind
    umask = os.umask(0o022)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's private 0600


def test_steady_table_compares_with_boyer():
    ds = steady_dataset([{"I_v": 0.1, "series": "viscosity", "variant": "all"},
                         {"I_v": 0.0, "variant": "dry"}])
    table = build.steady_table(ds).splitlines()
    assert len(table) == 2 + 2
    assert "mu Boyer" in table[0] and "Δmu [%]" in table[0]
    row = table[2]
    assert f"{boyer.boyer_mu(0.101):.4g}" in row and "±" in row
    dev = 100 * (1.05 * boyer.boyer_mu(0.1) / boyer.boyer_mu(0.101) - 1)  # at measured I_v
    assert f"{dev:+.1f}" in row
    dry = table[3].split(" | ")
    # a dry run has no I_v: it is not compared with the law at I_v = 0
    assert dry[5:7] == ["dry", "dry"] and dry[10:15] == ["dry", "dry", "n/a", "n/a", "n/a"]
    # its own mu is reported, to its error's decimal: 0.336 ± (0.01 * 0.336 + 1e-4)
    assert dry[7] == "0.3360 ± 0.0035"
    assert "0.585" not in table[3] and "+5.0" not in table[3]
    assert "mu1 = 0.32 and phi_m = 0.585" in build.DRY_TABLE_NOTE


def test_figures_option_deletes_nothing_and_lists_earlier_figures_apart(synthetic_dir):
    out = synthetic_dir
    report = out / "report"
    build.build_report(out, formats=("png",))
    first = sorted(p.name for p in report.glob("*.png"))
    assert first == sorted(f"{n}.png" for n in ("fig7", "fig8", "fig11", "fig12", "fig13",
                                                 "fig13polar"))
    old = 1_500_000_000  # 2017-07-14 02:40 UTC
    os.utime(report / "fig12.png", (old, old))
    (report / "notes.png").write_text("the user's own file")
    messages = []
    path = build.build_report(out, figures=["fig8", "fig9"], formats=("svg", "png"),
                              log=messages.append)
    text = path.read_text()
    # nothing removed, the user's file untouched and not listed
    assert sorted(p.name for p in report.glob("*.png")) == sorted([*first, "notes.png"])
    assert (report / "notes.png").read_text() == "the user's own file"
    assert "notes.png" not in text
    # the figures of this invocation: fig8 (fig9 is skipped), inline as PNG
    assert images(text) == ["fig8.png"]
    figures = section(text, "Figures")
    assert "[SVG](fig8.svg), [PNG](fig8.png)" in figures and "fig12" not in figures
    assert "Fig. 9 skipped" in section(text, "Skipped figures")
    others = section(text, "Other figures in this folder")
    assert re.findall(r"^- \[([^\]]+)\]", others, re.MULTILINE) == [
        "fig7.png", "fig11.png", "fig12.png", "fig13.png", "fig13polar.png"]
    assert "- [fig12.png](fig12.png) (Fig. 12), 2017-07-14 02:40 UTC" in others
    assert_html_matches(path)
    assert not [m for m in messages if "remov" in m]


def test_build_report_profiles_of_one_model_and_the_dry_run(tmp_path):
    out = tmp_path / "out"
    task = 0
    for variant in ("normal", "all"):
        for iv in (0.3, 0.02, 0.1):
            write_run(out, f"{variant}{iv}", task, {"variant": variant, "I_v": iv,
                                                    "series": "viscosity"}, False,
                      profiles=True)
            task += 1
    write_run(out, "dry", task, {"variant": "dry"}, False, viscosity=0.0, profiles=True)
    write_run(out, "old", task + 1, {"variant": "all", "I_v": 0.2}, False)  # no profiles
    for p in (out / "runs").glob("*.nc"):  # steady.nc is newer: not collected again
        os.utime(p, (1_000_000_000, 1_000_000_000))
    io.write_atomic(steady_dataset(iv_rows(("viscosity",))), out / "steady.nc")
    path = build.build_report(out, figures=["profiles"], formats=("png",))
    text = path.read_text()
    assert images(text) == ["profiles.png"]
    caption = section(text, "Figures").split("profiles.png)")[1]
    # the model with every term, in order of I_v, then the dry run as reference
    assert ("runs all0.02 (I_v = 0.02), all0.1 (I_v = 0.1), all0.3 (I_v = 0.3), dry (dry) "
            "(variant = all)") in caption
    assert "normal0.1" not in caption and "old" not in caption
    assert_html_matches(path)


def test_build_report_rejects_unknown_names(synthetic_dir):
    with pytest.raises(ValueError, match="fig99"):
        build.build_report(synthetic_dir, figures=["fig99"])
    with pytest.raises(ValueError, match="gif"):
        build.build_report(synthetic_dir, formats=["gif"])


def test_network_hook_draws_the_last_snapshot_of_the_wettest_run(synthetic_dir, monkeypatch):
    from suspsim import vtk
    from suspsim.report import network

    for run_id in ("run000", "run001"):
        folder = synthetic_dir / "snapshots" / run_id
        folder.mkdir(parents=True)
        for k in (2, 10):  # 10 is the last one, though it sorts first as text
            (folder / f"network_{k}.vtu").write_text("")
    read, drawn = [], []
    monkeypatch.setattr(vtk, "read_network", lambda path: read.append(path) or "net")
    monkeypatch.setattr(network, "force_network",
                        lambda ax, net, **kw: drawn.append(net) or ax.plot([0, 1], [0, 1]))
    build.build_report(synthetic_dir, figures=["network"], formats=("png",))
    assert read == [synthetic_dir / "snapshots" / "run000" / "network_10.vtu"]
    assert drawn == ["net"] and (synthetic_dir / "report" / "network.png").exists()


# -- the command on a tiny real campaign -------------------------------------------------
TINY = """
name = "tiny"
[base]
seed = 2
[base.geometry]
n_particles = 200
[base.loading]
strain = 0.2
[base.output]
steady_min_strain = 0.05
[[series]]
control = "viscosity"
viscous_number = [0.1]
[[series]]
name = "shear_rate"
control = "shear_rate"
viscous_number = [0.1]
hydrodynamics = { viscosity = 50.0 }
[[variants]]
name = "normal"
hydrodynamics = { shear = false, rolling = false, twist = false }
[[variants]]
name = "dry"
cross_series = false
loading = { inertial_number = 0.1 }
"""


@pytest.fixture(scope="module")
def tiny_campaign(tmp_path_factory):
    """Three runs of 200 spheres to strain 0.2 (a few seconds): two control series of
    one wet variant, and a dry run. Far too short for a steady state, they end 'unsteady'
    and are still collected and reported (marked)."""
    root = tmp_path_factory.mktemp("tiny")
    path = root / "tiny.toml"
    path.write_text(TINY)
    out = root / "out"
    outcomes = camp.run_campaign(load_campaign(path), out)
    assert [o.status for o in outcomes] == ["unsteady"] * 3  # finished, far too short
    return out


def test_report_command_on_a_tiny_campaign(tiny_campaign):
    out = tiny_campaign
    before = runs_state(out)
    result = cli.invoke(app, ["report", str(out)])
    assert result.exit_code == 0, result.output
    assert (out / "steady.nc").exists()  # collected on the way
    for name in ("fig8", "fig9", "fig10", "fig11"):
        for fmt in ("png", "pdf"):
            assert (out / "report" / f"{name}.{fmt}").stat().st_size > 0, name
    text = (out / "report" / "report.md").read_text()
    with xr.open_dataset(out / "steady.nc") as ds:
        run_ids = ds.run_id.values.tolist()
    assert len(run_ids) == 3
    for run_id in run_ids:
        assert f"| {run_id} |" in text
    assert "Fig. 7 skipped:" in text and "Fig. 12 skipped:" in text
    # too few I_v for four parameters: the fit is refused, with its reason, everywhere
    law = section(text, "The constitutive law fitted to this campaign")
    assert "Not identifiable" in law and "fewer than 2 values per parameter" in law, law
    assert "| mu1 |" not in law
    page = (out / "report" / "report.html").read_text()
    assert "Not identifiable" in page and "fewer than 2 values per parameter" in page
    with xr.open_dataset(out / "steady.nc") as ds:
        verdicts = {k: v for k, v in ds.attrs.items() if k.endswith("_verdict")}
        assert verdicts and all(v.startswith("refused: fewer than 2 values per parameter")
                                for v in verdicts.values()), verdicts
        assert not [k for k in ds.attrs if k.endswith("_mu1")]
    for name in ("fig9", "fig10", "fig11"):  # the dry run, outside any series, is added
        caption = section(text, "Figures").split(f"({name}.png)")[1].split("###")[0]
        assert "is the I_v → 0 reference" in caption, name
        assert "mu1 = 0.32 and phi_m = 0.585" in caption
    assert runs_state(out) == before
    assert_html_matches(out / "report" / "report.md")
    assert "report.html" in result.output
    # a subset in one format, log I_v axes: the earlier files stay, listed apart
    result = cli.invoke(app, ["report", str(out), "--figures", "fig9", "--format", "svg",
                              "--log-iv"])
    assert result.exit_code == 0, result.output
    assert (out / "report" / "fig9.svg").exists() and (out / "report" / "fig9.png").exists()
    text = (out / "report" / "report.md").read_text()
    assert images(text) == ["fig9.svg"] and "I_v axes are logarithmic" in text
    others = section(text, "Other figures in this folder")
    assert "[fig9.png](fig9.png)" in others and "[fig10.pdf](fig10.pdf)" in others
    assert "fig9.svg" not in others


@pytest.mark.parametrize("args,words", [
    (["--figures", "fig9,fig99"], ["--figures", "fig99", "fig7", "network"]),
    (["--figures", ""], ["--figures"]),
    (["--format", "png,gif"], ["--format", "gif", "png, pdf, svg"]),
])
def test_report_command_bad_options_exit_2(tmp_path, args, words):
    result = cli.invoke(app, ["report", str(tmp_path), *args])
    assert result.exit_code == 2
    for w in words:
        assert w in result.output


def test_report_command_without_results_exits_2(tmp_path):
    (tmp_path / "runs").mkdir()
    result = cli.invoke(app, ["report", str(tmp_path)])
    assert result.exit_code == 2
    assert "no results" in result.output and str(tmp_path) in result.output


def test_fig7_pairs_the_coupled_run_with_the_same_lubrication_terms():
    """A campaign with several lubrication variants: the partner of the coupled run is the
    uncoupled run with the same terms, not the first one at the same I_v."""
    def info(name, iv, **hydro):
        config = {"hydrodynamics": {"normal": True, "shear": True, "rolling": True,
                                    "twist": True, "pore_pressure": False, **hydro}}
        attrs = {"run_id": name, "status": "done", "seed": 1, "viscosity": 10.0,
                 "labels": json.dumps({"I_v": iv, "variant": name}),
                 "config": json.dumps(config)}
        return build.RunInfo(Path(f"{name}.nc"), attrs)

    coupled = info("all+pore_pressure", 0.2, pore_pressure=True)
    normal = info("normal", 0.2, shear=False, rolling=False, twist=False)
    everything = info("all", 0.2)
    elsewhere = info("all at 0.1", 0.1)
    assert build.fig7_partner(coupled, [normal, elsewhere, everything]) is everything
    assert build.fig7_partner(coupled, [normal, elsewhere]) is normal  # I_v first


def test_report_imports_neither_the_engine_nor_numba():
    """Drawing figures from results must not need the simulator (nor compile anything)."""
    import subprocess
    import sys

    code = ("import sys, suspsim.report.build, suspsim.collect; "
            "print(sorted(m for m in sys.modules if m in ('numba', 'suspsim.engine', "
            "'suspsim.runner', 'suspsim.campaign')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


# -- reference results beside a campaign (suspsim report --reference) ------------------
@pytest.mark.parametrize("values, errors, mean, err", [
    ([1.0, 1.2], [0.05, 0.02], 1.1, 0.1),       # the seeds differ more than the runs' errors
    ([1.0, 1.02], [0.03, 0.05], 1.01, 0.05),    # the larger run error wins
    ([1.0, 1.2, 1.1], [np.nan, 0.02, np.nan], 1.1, 0.1),  # NaN errors left out
    ([0.5], [np.nan], 0.5, 0.0),                # one seed without an error: no spread either
])
def test_seed_mean_is_the_larger_of_the_largest_run_error_and_half_the_spread(
        values, errors, mean, err):
    """The one rule of the reference overlay and of the tables in docs/validation.md."""
    m, e = seed_mean(values, errors)
    assert m == pytest.approx(mean) and e == pytest.approx(err)


def reference_file(tmp_path: Path, variants=("all",), ivs=(0.02, 0.2)) -> Path:
    """A collected reference: two seeds per (variant, I_v) at ε_r = 0.035, the second
    seed's mu 4 % above the first's, phi 0.004 below; one dry run."""
    rows = [{"I_v": iv, "variant": v, "series": "viscosity"} for v in variants for iv in ivs
            for _ in (1, 2)] + [{"I_v": 0.0, "variant": "dry"}]
    ds = steady_dataset(rows)
    second = np.arange(len(rows)) % 2 == 1
    second[-1] = False
    ds["mu"] = ds["mu"] * np.where(second, 1.04, 1.0)
    ds["phi"] = ds["phi"] - np.where(second, 0.004, 0.0)
    ds.attrs.update(campaign="reference_campaign", git_commit="0123456789abcdef")
    path = tmp_path / "reference.nc"
    io.write_atomic(ds, path)
    return path


def test_reference_points_are_seed_means_with_the_larger_error(tmp_path):
    from suspsim.report import overlay

    ref = overlay.load_reference(reference_file(tmp_path))
    assert ref.variants == ("all",) and not ref.by_name
    assert ref.campaign == "reference_campaign"
    (s,) = ref.series
    np.testing.assert_allclose(s.iv, [0.02, 0.2])
    mu1 = 1.05 * boyer.boyer_mu(s.iv)
    np.testing.assert_allclose(s.mu, 1.02 * mu1)
    # half the spread of the seeds (0.02 mu) beats their standard errors (0.01 mu + 1e-4)
    np.testing.assert_allclose(s.mu_err, 0.02 * mu1)
    np.testing.assert_allclose(s.phi, 0.98 * boyer.boyer_phi(s.iv) - 0.002)
    assert list(s.runs) == [2, 2]
    assert "reference_campaign, all" in s.label and "0.035" in s.label


def test_reference_drawn_beside_the_campaign_and_compared_in_the_report(synthetic_dir,
                                                                         tmp_path):
    from suspsim.report import overlay

    path = reference_file(tmp_path)
    steady = xr.open_dataset(synthetic_dir / "steady.nc").load()
    ax_mu, ax_phi = F.fig12_roughness(steady, reference=overlay.load_reference(path))
    for ax in (ax_mu, ax_phi):
        ref = [c for c in containers(ax) if c.get_label().startswith("reference:")]
        assert len(ref) == 1 and n_points(ref[0]) == 2
        assert any(t.startswith("reference: reference_campaign") for t in legend_texts(ax))
    report = build.build_report(synthetic_dir, figures=["fig12"], formats=("png",),
                                reference=path)
    text = section(report.read_text(), "Reference results")
    assert "campaign reference_campaign, variant all, commit 0123456789ab" in text
    rows = [r for r in text.splitlines() if r.startswith("| viscosity")]
    # only the runs at the reference's roughness are compared, at both of its I_v
    assert len(rows) == 2 and all("ε_r = 0.035" in r for r in rows)
    # campaign mu = 1.05 Boyer, reference = 1.02 × that: Δ = 1/1.02 − 1 = −2.0 %
    assert "-2.0 %" in rows[0] and "-2.0 %" in rows[1]
    assert_html_matches(report)


def test_reference_variant_must_be_chosen_when_ambiguous(synthetic_dir, tmp_path):
    from suspsim.report import overlay

    path = reference_file(tmp_path, variants=("normal", "all"))
    with pytest.raises(ValueError, match="normal, all, none of which this campaign has: "
                                         "choose one with --reference-variant"):
        build.build_report(synthetic_dir, figures=["fig12"], formats=("png",), reference=path)
    with pytest.raises(ValueError, match="'twist'.* of the variants normal, all"):
        overlay.load_reference(path, "twist")
    result = cli.invoke(app, ["report", str(synthetic_dir), "--figures", "fig12",
                              "--reference", str(tmp_path / "missing.nc")])
    assert result.exit_code == 2 and "--reference" in result.output
    assert "no such file" in result.output
    result = cli.invoke(app, ["report", str(synthetic_dir), "--figures", "fig12",
                              "--reference", str(path), "--reference-variant", "normal"])
    assert result.exit_code == 0, result.output


def test_reference_variants_go_with_the_campaign_variants_of_the_same_name(tmp_path):
    """A campaign with variants 'normal' and 'all' against a reference with both: each is
    compared with, and drawn beside, its namesake only."""
    from suspsim.report import overlay

    ref_path = reference_file(tmp_path, variants=("normal", "all", "twist"))
    with xr.open_dataset(ref_path) as ds:
        ref_ds = ds.load()
    ref_ds["mu"] = ref_ds["mu"] * np.where(ref_ds["variant"].values == "normal", 0.5, 1.0)
    io.write_atomic(ref_ds, ref_path)
    ref = overlay.load_reference(ref_path, None, ["normal", "all"])
    assert ref.variants == ("normal", "all") and ref.by_name
    campaign = steady_dataset([{"I_v": 0.2, "variant": v, "series": "viscosity"}
                               for v in ("normal", "all")])
    rows = [r for r in overlay.table(ref, campaign).splitlines()[2:]]
    assert len(rows) == 2
    normal = next(r for r in rows if r.startswith("| normal"))
    every = next(r for r in rows if r.startswith("| all"))
    assert "+96.1 %" in normal  # 1.05 against 0.5 × 1.02 × 1.05: 1/0.51 − 1
    assert "-2.0 %" in every
    ax_mu, _ = F.fig10_lubrication_terms(campaign, reference=ref)
    grey = [c for c in containers(ax_mu) if c.lines[0].get_color() == F.REFERENCE_COLOUR]
    assert len(grey) == 2  # normal and all, not twist
    assert [t for t in legend_texts(ax_mu) if t.startswith("reference")] == [
        "reference: reference_campaign"]  # one legend entry for both


def test_reference_table_for_a_campaign_without_roughness(tmp_path):
    """Runs with no roughness coordinate are averaged together, not dropped one by one
    (NaN keys never compare equal) and compared with the reference at their I_v."""
    from suspsim.report import overlay

    ref = overlay.load_reference(reference_file(tmp_path))
    campaign = steady_dataset([{"I_v": 0.2, "series": "viscosity"}] * 2).drop_vars("roughness")
    rows = overlay.table(ref, campaign).splitlines()[2:]
    assert len(rows) == 1 and rows[0].startswith("| viscosity (2) | 0.2 |")
    assert "-2.0 %" in rows[0]


# -- runs without a steady state --------------------------------------------------------
def with_status(ds: xr.Dataset, unsteady: list[int]) -> xr.Dataset:
    status = np.array(["done"] * ds.sizes["run"], dtype=object)
    status[unsteady] = "unsteady"
    return ds.assign_coords(status=("run", status.astype(str)))


def open_markers(ax) -> list:
    """Lines of markers only, with a white face: the unsteady points (and their legend
    proxy, which has no data)."""
    return [ln for ln in ax.lines if ln.get_linestyle() == "None"
            and ln.get_markerfacecolor() in ("white", (1.0, 1.0, 1.0, 1.0))]


@pytest.mark.parametrize("figure", [F.fig9_iv_scaling, F.fig10_lubrication_terms,
                                    F.fig12_roughness, F.fig11_mu_decomposition])
def test_unsteady_runs_have_open_markers_and_a_legend_entry(figure):
    rows = [{"I_v": 0.0, "variant": "dry"}] + [
        {"I_v": iv, "series": s, "variant": "all", "roughness": eps}
        for s, eps in (("viscosity", 0.01), ("pressure", 0.1)) for iv in (0.01, 0.1, 0.3)]
    ds = with_status(steady_dataset(rows), [2, 6])  # I_v = 0.1 of the first, 0.3 of the last
    axes = figure(ds)
    first = axes[0] if isinstance(axes, tuple) else axes
    points = [ln for ln in open_markers(first) if len(ln.get_xdata())]
    x = np.concatenate([ln.get_xdata() for ln in points])
    measured = ds["I_v_measured"].values
    assert set(np.round(x, 9)) == set(np.round(measured[[2, 6]], 9))
    assert F.UNSTEADY_LABEL in legend_texts(first)
    # a campaign with every run steady has neither
    plt.close("all")
    axes = figure(with_status(steady_dataset(rows), []))
    first = axes[0] if isinstance(axes, tuple) else axes
    assert not open_markers(first) and F.UNSTEADY_LABEL not in legend_texts(first)


def test_the_fit_leaves_unsteady_runs_out_unless_asked_and_says_which(tmp_path):
    from suspsim.analysis.fit import fit_campaign

    rows = [{"I_v": 0.0, "variant": "dry"}] + [
        {"I_v": iv, "series": "viscosity", "variant": "all"}
        for iv in (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3)]
    ds = with_status(steady_dataset(rows), [6, 7])
    default = fit_campaign(ds)["all"]
    assert default.runs == ("run000", "run001", "run002", "run003", "run004", "run005")
    both = fit_campaign(ds, unsteady=True)["all"]
    assert len(both.runs) == 8
    out = tmp_path / "out"
    io.write_atomic(ds, out / "steady.nc")
    text = section(build.build_report(out, figures=["fig10"], formats=("png",)).read_text(),
                   "The constitutive law fitted to this campaign")
    assert "left out (2: run006, run007)" in text and "--fit-unsteady" in text
    assert "Runs fitted (6): run000, run001, run002, run003, run004, run005." in text
    text = section(build.build_report(out, figures=["fig10"], formats=("png",),
                                      fit_unsteady=True).read_text(),
                   "The constitutive law fitted to this campaign")
    assert "Runs fitted (8)" in text and "take part" in text


def test_collect_fit_unsteady_option(tiny_campaign, tmp_path):
    """All three tiny runs are unsteady: by default no run is fitted, with the switch all
    three are (and steady.nc says which choice was made)."""
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(tiny_campaign / "runs", out / "runs")
    assert cli.invoke(app, ["collect", str(out)]).exit_code == 0
    with xr.open_dataset(out / "steady.nc") as ds:
        assert ds.attrs["fit_with_unsteady"] == 0
        runs = [v for k, v in ds.attrs.items() if k.startswith("fit_") and k.endswith("_runs")]
        assert runs == [""]
    result = cli.invoke(app, ["collect", str(out), "--fit-unsteady"])
    assert result.exit_code == 0, result.output
    with xr.open_dataset(out / "steady.nc") as ds:
        assert ds.attrs["fit_with_unsteady"] == 1
        (runs,) = [v for k, v in ds.attrs.items() if k.startswith("fit_") and k.endswith("_runs")]
        assert sorted(runs.split()) == sorted(ds.run_id.values.tolist())


def test_reference_table_counts_the_unsteady_runs(tmp_path):
    from suspsim.report import overlay

    path = reference_file(tmp_path)
    with xr.open_dataset(path) as ds:
        marked = with_status(ds.load(), [1])  # one seed at I_v = 0.02
    io.write_atomic(marked, path)
    ref = overlay.load_reference(path)
    assert list(ref.series[0].unsteady) == [1, 0]
    campaign = with_status(steady_dataset([{"I_v": 0.02, "variant": "all",
                                            "series": "viscosity"}]), [0])
    table = overlay.table(ref, campaign)
    assert "unsteady (runs / reference)" in table
    assert "| 1 of 1 / 1 of 2 |" in table


# -- report.md and report.html: a Markdown library, user strings escaped -----------------
INJECTIONS = {
    "image": "![x](http://evil.example/track.png)",
    "javascript": "[click](javascript:alert(1))",
    "script": "<script>alert(1)</script>",
    "onerror": "<img src=x onerror=alert(1)>",
    "table": "a | b\n| c",
}


def _tags(page: str) -> list[tuple[str, dict]]:
    from html.parser import HTMLParser

    found = []

    class Collect(HTMLParser):
        def handle_starttag(self, tag, attrs):
            found.append((tag, dict(attrs)))

    Collect().feed(page)
    return found


def _assert_nothing_injected(page: str, figures: set[str]):
    for tag, attrs in _tags(page):
        assert tag not in ("script", "iframe", "object", "embed", "style") or (
            tag == "style" and not attrs), tag
        assert not [a for a in attrs if a.startswith("on")], (tag, attrs)
        if tag == "img":
            assert attrs["src"] in figures, attrs
        if tag == "a":
            assert ":" not in attrs["href"], attrs  # only the folder's own files


@pytest.mark.parametrize("kind", sorted(INJECTIONS))
def test_user_strings_cannot_inject_markup(tmp_path, kind):
    """A variant, series and campaign name carrying Markdown or HTML shows as text in
    report.md (rendered here by a permissive renderer, raw HTML on, as a viewer may) and
    report.html; a table keeps its columns."""
    from markdown_it import MarkdownIt

    bad = INJECTIONS[kind]
    rows = [{"I_v": 0.0, "variant": "dry"}] + [
        {"I_v": iv, "series": s, "variant": v}
        for v, s in ((bad, "viscosity"), ("all", bad)) for iv in (0.02, 0.2)]
    ds = steady_dataset(rows)
    ds.attrs["campaign"] = bad
    out = tmp_path / "out"
    io.write_atomic(ds, out / "steady.nc")
    path = build.build_report(out, figures=["fig9", "fig10"], formats=("png",))
    text = path.read_text()
    figures = {p.name for p in (out / "report").glob("*.png")}
    page = path.with_suffix(".html").read_text()
    _assert_nothing_injected(page, figures)
    _assert_nothing_injected(MarkdownIt("commonmark", {"html": True}).enable("table")
                             .render(text), figures)
    # every row of the run table has the header's number of cells
    table = [ln for ln in section(text, "Steady state").splitlines() if ln.startswith("|")]
    cells = {len(re.split(r"(?<!\\)\|", ln)) for ln in table}
    assert len(cells) == 1, table
    assert page.count("<tr>") == len(table) - 1  # header and rows, not the |---| rule
    # and the string is there, as text
    assert html_text(page).count(bad.replace("\n", " ")) >= 3


def html_text(page: str) -> str:
    from html.parser import HTMLParser

    parts = []

    class Text(HTMLParser):
        def handle_data(self, data):
            parts.append(data)

    Text(convert_charrefs=True).feed(page)
    return "".join(parts)


def test_a_caption_with_brackets_keeps_its_one_link():
    """'[0, π) … [PNG](fig13polar.png)': the interval is text, the link is the PNG."""
    from suspsim.report import html

    page = html.markdown_to_html("the bins on [0, π) mirrored onto [π, 2π) (a pair). "
                                 "Files: [PNG](fig13polar.png).")
    links = [(a["href"]) for tag, a in _tags(page) if tag == "a"]
    assert links == ["fig13polar.png"]
    assert '<a href="fig13polar.png">PNG</a>' in page
    assert "the bins on [0, π) mirrored onto [π, 2π) (a pair)" in html_text(page)


# -- journal figures ------------------------------------------------------------------------
def test_figures_are_journal_sized_300_dpi_with_type42_fonts(synthetic_dir):
    """One panel: one column (3.4 in) wide; several: the page (7 in); PNG at 300 dpi; the
    PDF embeds TrueType (Type 42) fonts, not Type 3; no title baked in; panels lettered."""
    from PIL import Image

    build.build_report(synthetic_dir, figures=["fig8", "fig12"], formats=("png", "pdf"))
    report = synthetic_dir / "report"
    for name, inches in (("fig8", 3.4), ("fig12", 7.0)):
        with Image.open(report / f"{name}.png") as im:
            assert im.size[0] == round(inches * 300), (name, im.size)
            assert im.info["dpi"][0] == pytest.approx(300, abs=0.5)
        pdf = (report / f"{name}.pdf").read_bytes()
        # Type 42: TrueType outlines (FontFile2) under a CID font, no Type 3 font
        assert b"/Subtype /Type3" not in pdf, name
        assert b"/Subtype /CIDFontType2" in pdf and b"/FontFile2" in pdf, name
    plt.close("all")


def test_render_letters_the_panels_and_bakes_no_title(synthetic_dir, monkeypatch):
    seen = []
    real = build._render_styled

    def spy(name, plan, report_dir, formats):
        def draw(axes):
            plan_draw(axes)
            seen.append(axes)
        plan_draw = plan.draw
        plan.draw = draw
        return real(name, plan, report_dir, formats)

    monkeypatch.setattr(build, "_render_styled", spy)
    build.build_report(synthetic_dir, figures=["fig12"], formats=("png",))
    (axes,) = seen
    fig = axes[0].figure
    assert fig._suptitle is None
    letters = [t.get_text() for a in axes for t in a.texts if t.get_text().startswith("(")]
    assert letters == ["(a)", "(b)"]


def test_a_variant_has_one_colour_in_every_figure_and_campaign():
    """'all' is the same colour in fig10 whatever the other variants and their order (it
    followed the colour cycle by position), and in fig7's runs of that name."""
    def colour_of(ds, label):
        (ax_mu, _) = F.fig10_lubrication_terms(ds)
        (c,) = [c for c in containers(ax_mu) if c.get_label() == label]
        return c.lines[0].get_color()

    one = steady_dataset([{"I_v": iv, "variant": v} for v in ("normal", "all")
                          for iv in (0.05, 0.2)])
    other = steady_dataset([{"I_v": iv, "variant": v} for v in ("all", "normal+shear", "x")
                            for iv in (0.05, 0.2)])
    assert colour_of(one, "all") == colour_of(other, "all") == F.variant_colour("all")
    axes = F.fig7_transient([("all", run_dataset()), ("normal", run_dataset())])
    assert axes[0].lines[0].get_color() == F.variant_colour("all")


def test_an_iv_has_one_colour_in_the_microstructure_and_the_profiles():
    import matplotlib.colors as mcolors

    rows = [{"I_v": 0.0, "variant": "dry"}, {"I_v": 0.2, "variant": "all"},
            {"I_v": 0.02, "variant": "all"}]
    axes = F.fig13_microstructure(steady_dataset(rows, n_theta=10))
    colours = [mcolors.to_hex(ln.get_color()) for ln in axes[0].lines]
    assert colours == [mcolors.to_hex(F.iv_colour(iv)) for iv in (0.0, 0.2, 0.02)]
    assert colours[0] == "#000000"  # dry: black
    run = profile_run(0.2)
    run.attrs.update(labels=json.dumps({"I_v": 0.2}), wet=1)
    (a, *_) = F.profiles([("0.2", run)])
    assert mcolors.to_hex(a.lines[0].get_color()) == colours[1]


def test_log_iv_axis_over_less_than_a_decade_labels_no_minor_ticks():
    rows = [{"I_v": iv, "variant": v} for v in ("a", "b") for iv in (0.05, 0.1, 0.2)]
    ax_mu, _ = F.fig10_lubrication_terms(steady_dataset(rows), log_iv=True)
    ax_mu.figure.canvas.draw()
    minor = [t.get_text() for t in ax_mu.get_xticklabels(minor=True) if t.get_text()]
    assert minor == []
    major = [t.get_text() for t in ax_mu.get_xticklabels() if t.get_text()]
    assert {"0.05", "0.1", "0.2"} <= set(major)


def test_velocity_labels_bracket_the_denominator():
    assert F.MICROSTRUCTURE["vn_mean"] == r"$\langle v_n \rangle / ((a_i + a_j)\dot\gamma)$"
    assert F.MICROSTRUCTURE["vs_mean"] == r"$\langle v_s \rangle / ((a_i + a_j)\dot\gamma)$"


def test_profiles_draw_each_bins_standard_error():
    run = profile_run(0.2)
    err = np.linspace(0.001, 0.01, run.sizes["y"])
    run["profile_phi_err"] = ("y", err)
    axes = F.profiles([("0.2", run)])
    phi_panel = axes[F.profile_variables([("0.2", run)]).index("profile_phi")]
    (bars,) = containers(phi_panel)
    (segments,) = [c.get_segments() for c in bars.lines[2]]
    widths = np.array([s[1][0] - s[0][0] for s in segments])
    np.testing.assert_allclose(widths, 2 * err)  # ± err around each value
