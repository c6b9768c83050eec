"""The paper's figures (MODEL.md §8) as pure functions: dataset(s) in, matplotlib Axes out.

Each function takes its data and an optional `ax`: one Axes, or a sequence of Axes for the
figures with several panels; without it a new pyplot figure is made. Nothing is read or
written here (build.py does that). The steady-state figures take the collected dataset
DIR/steady.nc (dimension `run`); the strain figures take per-run datasets
DIR/runs/<run_id>.nc (dimension `strain`). Missing data (an optional variable, a stress
share that is identically zero because its term is not in the model) leaves out its line
or panel; a figure left with nothing to draw raises NotEnoughData.

On the I_v axis every figure uses the measured steady viscous number (`I_v_measured`,
with its error as horizontal bars) where it is finite, else the campaign's nominal I_v:
the law is a function of the I_v the sample actually experienced, which differs from the
nominal one by the fluctuations of T_y.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib.axes import Axes

from .boyer import boyer_mu, boyer_mu_contact, boyer_phi


class NotEnoughData(ValueError):
    """The data holds nothing this figure can draw; the message says what is missing."""


# shares of the shear stress, tau_<term> [Pa], in the order of the runner's STRESS_TERMS
STRESS_SHARES = ("contact", "lub_normal", "lub_shear", "fluid", "inertial")
SHARE_LABELS = {
    "contact": r"contacts $\tau_c$",
    "lub_normal": r"normal lubrication $\tau_{lub,n}$",
    "lub_shear": r"shear lubrication $\tau_{lub,s}$",
    "fluid": r"pore pressure $\tau_f$",
    "inertial": r"inertia $\tau_i$",
}
SERIES_LABELS = {  # the quantity a series varies to realise its I_v values
    "viscosity": r"$\eta$ varied",
    "shear_rate": r"$\dot\gamma$ varied",
    "pressure": r"$P$ varied",
}
# angular microstructure on (run, theta), normalised as in MODEL.md §8 (the variables'
# `units` attribute, e.g. 1/rad for densities per radian, is appended to the label)
MICROSTRUCTURE = {
    "contact_density": r"$P(\theta) = N_c / (N_s\,d\theta)$",
    "gap_mean": r"$\langle h \rangle / (a_i + a_j)$",
    "vn_mean": r"$\langle v_n \rangle / (a_i + a_j)\dot\gamma$",
    "vs_mean": r"$\langle v_s \rangle / (a_i + a_j)\dot\gamma$",
    "tau_lub_density": r"$\tau_{lub}(\theta) / P$",
    "tau_lub_normal_density": r"$\tau_{lub,n}(\theta) / P$",
    "tau_lub_shear_density": r"$\tau_{lub,s}(\theta) / P$",
    "tau_contact_density": r"$\tau_c(\theta) / P$",
}
BOYER_LABEL = "Boyer et al. 2011"


# -- helpers ---------------------------------------------------------------------------
def _panels(ax, n: int, ncols: int | None = None) -> list[Axes]:
    """The n Axes to draw into: `ax` (one Axes, or a sequence of at least n), or the
    panels of a new pyplot figure (ncols per row, default all in one row)."""
    if ax is None:
        ncols = min(ncols or n, n)
        nrows = -(-n // ncols)
        fig, grid = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.4 * nrows),
                                 squeeze=False, layout="constrained")
        axes = list(grid.ravel())
        for extra in axes[n:]:  # a last row that is not full
            fig.delaxes(extra)
        return axes[:n]
    axes = [ax] if isinstance(ax, Axes) else list(ax)
    if len(axes) < n:
        raise ValueError(f"this figure has {n} panels: pass {n} Axes, not {len(axes)}")
    return axes[:n]


def _values(ds: xr.Dataset, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(values, standard errors) of a variable; errors NaN where `<name>_err` is absent."""
    v = np.asarray(ds[name].values, dtype=float)
    err_name = f"{name}_err"
    err = np.asarray(ds[err_name].values, dtype=float) if err_name in ds else np.full_like(v, np.nan)
    return v, err


def viscous_number(steady: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """I_v of each run (dimensionless) and its standard error: the measured steady value
    `I_v_measured` where finite, else the nominal coordinate `I_v` (error NaN)."""
    nominal = np.asarray(steady["I_v"].values, dtype=float)
    if "I_v_measured" not in steady:
        return nominal, np.full_like(nominal, np.nan)
    measured, err = _values(steady, "I_v_measured")
    use = np.isfinite(measured)
    return np.where(use, measured, nominal), np.where(use, err, np.nan)


def _errorbar(ax: Axes, x, y, yerr=None, xerr=None, label: str | None = None):
    """Markers with error bars, joined by a thin line (NaN errors draw no bar)."""
    return ax.errorbar(x, y, yerr=yerr, xerr=xerr, fmt="o-", ms=4, lw=1, capsize=2,
                       label=label)


def _groups(ds: xr.Dataset, key: str) -> list[tuple[object, np.ndarray]]:
    """(value, run indices) for each value of the coordinate `key`, in order of first
    appearance."""
    values = ds[key].values
    seen: list = []
    for v in values.tolist():
        if v not in seen:
            seen.append(v)
    return [(v, np.flatnonzero(values == v)) for v in seen]


def _iv_grid(iv: np.ndarray) -> np.ndarray:
    """I_v values on which to draw the Boyer law: 0 to a little beyond the data."""
    top = np.nanmax(iv) if np.any(np.isfinite(iv)) else 0.0
    return np.linspace(0.0, max(1.05 * top, 0.05), 300)


def _iv_axes(ax_mu: Axes, ax_phi: Axes | None = None) -> None:
    ax_mu.set_xlabel(r"$I_v$")
    ax_mu.set_ylabel(r"$\mu = T_x / T_y$")
    if ax_phi is not None:
        ax_phi.set_xlabel(r"$I_v$")
        ax_phi.set_ylabel(r"$\phi$")


def _mu_phi_by(steady: xr.Dataset, key: str, label: Callable[[object], str], ax,
               boyer: bool) -> tuple[Axes, Axes]:
    """mu and phi versus I_v, one errorbar series per value of the coordinate `key`."""
    ax_mu, ax_phi = _panels(ax, 2)
    iv, iv_err = viscous_number(steady)
    mu, mu_err = _values(steady, "mu")
    phi, phi_err = _values(steady, "phi")
    drawn = 0
    for value, idx in _groups(steady, key):
        idx = idx[np.isfinite(mu[idx]) & np.isfinite(iv[idx])]
        if idx.size == 0:  # runs too short for a steady state
            continue
        idx = idx[np.argsort(iv[idx], kind="stable")]
        _errorbar(ax_mu, iv[idx], mu[idx], mu_err[idx], iv_err[idx], label(value))
        _errorbar(ax_phi, iv[idx], phi[idx], phi_err[idx], iv_err[idx], label(value))
        drawn += 1
    if drawn == 0:
        raise NotEnoughData("no run with a finite steady-state mu")
    if boyer:
        grid = _iv_grid(iv)
        ax_mu.plot(grid, boyer_mu(grid), "k-", lw=1, label=BOYER_LABEL)
        ax_phi.plot(grid, boyer_phi(grid), "k-", lw=1, label=BOYER_LABEL)
    _iv_axes(ax_mu, ax_phi)
    ax_mu.legend(fontsize="small")
    return ax_mu, ax_phi


def _varies(steady: xr.Dataset, coord: str) -> bool:
    return coord in steady.coords and np.unique(steady[coord].values).size > 1


def _run_label(steady: xr.Dataset, i: int) -> str:
    """A short name of run i: its variant and series (if any), nominal I_v and, when the
    dataset varies them, roughness and seed."""
    parts = []
    for coord in ("variant", "series"):
        if coord in steady.coords and str(steady[coord].values[i]) and (
                coord == "variant" or _varies(steady, coord)):
            parts.append(str(steady[coord].values[i]))
    if "I_v" in steady.coords:
        parts.append(rf"$I_v$ = {float(steady['I_v'].values[i]):.3g}")
    if _varies(steady, "roughness"):
        parts.append(rf"$\varepsilon_r$ = {float(steady['roughness'].values[i]):g}")
    if _varies(steady, "seed"):
        parts.append(f"seed {int(steady['seed'].values[i])}")
    return ", ".join(parts) or str(steady["run_id"].values[i] if "run_id" in steady.coords else i)


def _nonzero(values) -> bool:
    """True if the values hold a finite non-zero entry (terms that are not in the model
    are recorded as exact zeros)."""
    v = np.asarray(values, dtype=float)
    return bool(np.any(np.isfinite(v) & (v != 0.0)))


# -- figures ---------------------------------------------------------------------------
def fig7_transient(runs: Sequence[tuple[str, xr.Dataset]], ax=None) -> tuple[Axes, Axes, Axes]:
    """Paper Fig. 7: the start of shear with and without the pore-pressure coupling.

    Three panels versus shear strain gamma: shear stress on the top plate T_x [Pa], mean
    pore pressure [Pa] and solid fraction phi; one line per run.
    runs: (label, per-run dataset) pairs, e.g. [("coupled", ds1), ("uncoupled", ds2)].
    ax: three Axes or None. Returns the three Axes."""
    panels = (("T_x", r"$T_x$ [Pa]"), ("pore_pressure", r"$\langle p \rangle$ [Pa]"),
              ("phi", r"$\phi$"))
    if not runs:
        raise NotEnoughData("no run given")
    axes = _panels(ax, 3)
    drawn = 0
    for a, (name, ylabel) in zip(axes, panels):
        for label, run in runs:
            if name in run and "strain" in run:
                a.plot(run["strain"].values, run[name].values, lw=1, label=label)
                drawn += 1
        a.set_xlabel(r"$\gamma$")
        a.set_ylabel(ylabel)
    if drawn == 0:
        raise NotEnoughData("the runs have no strain series of T_x, pore_pressure or phi")
    axes[0].legend(fontsize="small")
    return tuple(axes)


def fig8_stress_decomposition(run: xr.Dataset, ax=None) -> Axes:
    """Paper Fig. 8: the shear stress T_x [Pa] on the top plate and its shares (contacts,
    normal and shear lubrication, pore pressure, inertia; tau_<term> [Pa]) versus shear
    strain gamma, for one per-run dataset. Shares that are zero throughout (their term is
    not in the model) are left out; the steady window, if known, is shaded."""
    if "strain" not in run or "T_x" not in run:
        raise NotEnoughData("the run has no strain series of T_x")
    (ax,) = _panels(ax, 1)
    strain = run["strain"].values
    ax.plot(strain, run["T_x"].values, "k-", lw=1.5, label=r"$T_x$ (top plate)")
    for share in STRESS_SHARES:
        name = f"tau_{share}"
        if name in run and _nonzero(run[name].values):
            ax.plot(strain, run[name].values, lw=1, label=SHARE_LABELS[share])
    if "steady_strain_start" in run and np.isfinite(float(run["steady_strain_start"])):
        end = float(run["steady_strain_end"]) if "steady_strain_end" in run else strain[-1]
        ax.axvspan(float(run["steady_strain_start"]), end, color="0.92", zorder=0,
                   label="steady window")
    ax.set_xlabel(r"$\gamma$")
    ax.set_ylabel(r"shear stress [Pa]")
    ax.legend(fontsize="small")
    return ax


def fig9_iv_scaling(steady: xr.Dataset, ax=None, boyer: bool = True) -> tuple[Axes, Axes]:
    """Paper Fig. 9: mu and phi (dimensionless) versus I_v for the series that realise I_v
    by the viscosity, the shear rate or the pressure (coordinate `series`); one errorbar
    series per control, the Boyer law as a line. ax: two Axes or None."""
    return _mu_phi_by(steady, "series", lambda v: SERIES_LABELS.get(str(v), str(v)), ax,
                      boyer)


def fig10_lubrication_terms(steady: xr.Dataset, ax=None,
                            boyer: bool = True) -> tuple[Axes, Axes]:
    """Paper Fig. 10: mu and phi (dimensionless) versus I_v for each combination of
    hydrodynamic terms (coordinate `variant`), with the Boyer law as a line.
    ax: two Axes or None."""
    return _mu_phi_by(steady, "variant", lambda v: str(v) or "(no variant)", ax, boyer)


def fig11_mu_decomposition(steady: xr.Dataset, ax=None, boyer: bool = True) -> Axes:
    """Paper Fig. 11: the friction coefficient mu and the share of each stress term in it,
    tau_<term> / T_y (dimensionless, steady values), versus I_v; the Boyer law mu and its
    contact part mu_c = mu1 + (mu2 - mu1) / (1 + I0 / I_v) as lines. Shares that are zero
    in every run are left out. Pass the runs of one combination of terms."""
    if "T_y" not in steady:
        raise NotEnoughData("steady.nc has no T_y")
    (ax,) = _panels(ax, 1)
    iv, iv_err = viscous_number(steady)
    t_y, t_y_err = _values(steady, "T_y")
    ok = np.isfinite(iv) & np.isfinite(t_y) & (t_y > 0)
    order = np.flatnonzero(ok)[np.argsort(iv[ok], kind="stable")]
    if order.size == 0:
        raise NotEnoughData("no run with a finite steady-state T_y")
    x, xerr = iv[order], iv_err[order]
    if "mu" in steady:
        mu, mu_err = _values(steady, "mu")
        _errorbar(ax, x, mu[order], mu_err[order], xerr, r"$\mu = T_x / T_y$")
    for share in STRESS_SHARES:
        name = f"tau_{share}"
        if name not in steady or not _nonzero(steady[name].values[order]):
            continue
        tau, tau_err = _values(steady, name)
        tau, tau_err, ty, ty_err = tau[order], tau_err[order], t_y[order], t_y_err[order]
        # error of a ratio, the two errors taken as independent (they are not quite: an
        # upper bound is not worth the complication at this precision)
        err = np.sqrt((tau_err / ty) ** 2 + (tau * ty_err / ty**2) ** 2)
        _errorbar(ax, x, tau / ty, err, xerr, SHARE_LABELS[share] + r"$/T_y$")
    if boyer:
        grid = _iv_grid(iv)
        ax.plot(grid, boyer_mu(grid), "k-", lw=1, label=rf"{BOYER_LABEL}: $\mu$")
        ax.plot(grid, boyer_mu_contact(grid), "k--", lw=1,
                label=rf"{BOYER_LABEL}: contact part $\mu_c$")
    ax.set_xlabel(r"$I_v$")
    ax.set_ylabel(r"$\mu$, $\tau_k / T_y$")
    ax.legend(fontsize="small")
    return ax


def fig12_roughness(steady: xr.Dataset, ax=None, boyer: bool = True) -> tuple[Axes, Axes]:
    """Paper Fig. 12: mu and phi (dimensionless) versus I_v for each roughness eps_r
    (coordinate `roughness`, in units of the sphere radius). ax: two Axes or None."""
    return _mu_phi_by(steady, "roughness", lambda v: rf"$\varepsilon_r$ = {float(v):g}", ax,
                      boyer)


def microstructure_variables(steady: xr.Dataset) -> list[str]:
    """The microstructure variables on dimension `theta` that the dataset holds, in the
    order of the panels of fig13_microstructure."""
    return [n for n in MICROSTRUCTURE if n in steady and "theta" in steady[n].dims]


def theta_centres(steady: xr.Dataset) -> np.ndarray:
    """Angle bin centres [rad] on [0, pi): the `theta` coordinate, or uniform bins."""
    if "theta" in steady.coords:
        return np.asarray(steady["theta"].values, dtype=float)
    n = steady.sizes["theta"]
    return (np.arange(n) + 0.5) * np.pi / n


def fig13_microstructure(steady: xr.Dataset, runs: Sequence[int | str] | None = None,
                         ax=None) -> tuple[Axes, ...]:
    """Paper Fig. 13: angular microstructure in the xy-plane versus theta [rad] (from the x
    axis, bins on [0, pi)): one panel per variable of MICROSTRUCTURE present on
    (run, theta) (contact density, mean gap, normal and tangential relative velocity,
    lubrication and contact stress densities), one line per selected run.
    runs: indices along `run` or run ids (None: all). ax: one Axes per present variable
    (see microstructure_variables) or None. Returns the Axes."""
    names = microstructure_variables(steady)
    if not names:
        raise NotEnoughData("no microstructure variable (" + ", ".join(MICROSTRUCTURE)
                            + ") on dimension theta")
    if runs is None:
        selected = list(range(steady.sizes["run"]))
    else:
        ids = steady["run_id"].values.tolist() if "run_id" in steady.coords else []
        selected = [r if isinstance(r, (int, np.integer)) else ids.index(r) for r in runs]
    theta = theta_centres(steady)
    axes = _panels(ax, len(names), ncols=4)
    for a, name in zip(axes, names):
        var = steady[name].transpose("run", "theta")
        for i in selected:
            y = np.asarray(var.values[i], dtype=float)
            if np.any(np.isfinite(y)):
                a.plot(theta, y, ".-", lw=1, ms=3, label=_run_label(steady, i))
        units = str(var.attrs.get("units", "1"))
        a.set_ylabel(MICROSTRUCTURE[name] + ("" if units in ("", "1") else f" [{units}]"))
        a.set_xlabel(r"$\theta$ [rad]")
        a.set_xlim(0.0, np.pi)
        a.set_xticks([0, np.pi / 4, np.pi / 2, 3 * np.pi / 4, np.pi],
                     ["0", r"$\pi/4$", r"$\pi/2$", r"$3\pi/4$", r"$\pi$"])
    if axes[0].lines:
        axes[0].legend(fontsize="small")
    return tuple(axes)
