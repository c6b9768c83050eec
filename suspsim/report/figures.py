"""The paper's figures (docs/model.md §7, "what the paper found") as pure functions:
dataset(s) in, matplotlib Axes out.

Each function takes its data and an optional `ax`: one Axes, or a sequence of Axes for the
figures with several panels; without it a new pyplot figure is made. Nothing is read or
written here (build.py does that). The steady-state figures take the collected dataset
DIR/steady.nc (dimension `run`); the strain and gap-profile figures take per-run datasets
DIR/runs/<run_id>.nc (dimensions `strain`, `y`). Missing data (an optional variable, a stress
share that is identically zero because its term is not in the model) leaves out its line
or panel; a figure left with nothing to draw raises NotEnoughData.

On the I_v axis every figure uses the measured steady viscous number (`I_v_measured`,
with its error as horizontal bars) where it is finite, else the campaign's nominal I_v:
the law is a function of the I_v the sample actually experienced, which differs from the
nominal one by the fluctuations of T_y. `log_iv=True` draws that axis logarithmic.

Dry runs (no fluid: coordinate `wet` = 0, else viscosity 0) have no viscous number: on the
I_v figures they are the I_v → 0 reference, a dotted horizontal line (mean) over a grey
band (± standard error) marked "dry" at the left edge, never a point at I_v = 0 of a series.
The Boyer law's own I_v → 0 limit is mu1 and phi_m.

Runs that finished without a steady state (status `unsteady`: their averages are over a
window too short or still drifting) are drawn with open markers, with a legend entry
saying so, on every steady-state figure.

Colours mean one thing throughout: a variant (combination of hydrodynamic terms) has its
own colour in every figure (variant_colour), a control series, a roughness and a stress
share theirs, and a run drawn as a line of its own (microstructure, roses, gap profiles)
takes the colour of its I_v on one fixed scale (iv_colour; dry runs black), so that the
same I_v is the same colour in every figure and every report.

Legends are kept off the data: one legend per figure below the panels when the figure
uses matplotlib's constrained layout (which makes room for it), else to the right of the
last panel (see legend_outside).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.container import ErrorbarContainer
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.legend import Legend
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from .. import outputs
from ..analysis.boyer import boyer_mu, boyer_mu_contact, boyer_phi
from ..analysis.fit import unsteady_mask
from ..schema import STRESS_TERMS


class NotEnoughData(ValueError):
    """The data holds nothing this figure can draw; the message says what is missing."""


# shares of the shear stress, tau_<share> [Pa], as the terms declare them (outputs.py)
STRESS_SHARES = STRESS_TERMS
SHARE_LABELS = {share.name: f"{share.label} ${share.symbol}$" for share in outputs.shares()}
SERIES_LABELS = {  # the quantity a series varies to realise its I_v values
    "viscosity": r"$\eta$ varied",
    "shear_rate": r"$\dot\gamma$ varied",
    "pressure": r"$P$ varied",
}
# angular microstructure on (run, theta), normalised as in docs/model.md §7 (the variables'
# `units` attribute, e.g. 1/rad for densities per radian, is appended to the label)
MICROSTRUCTURE = {
    "contact_density": r"$P(\theta) = N_c / (N_s\,d\theta)$",
    "gap_mean": r"$\langle h \rangle / (a_i + a_j)$",
    "vn_mean": r"$\langle v_n \rangle / ((a_i + a_j)\dot\gamma)$",
    "vs_mean": r"$\langle v_s \rangle / ((a_i + a_j)\dot\gamma)$",
    "tau_lub_density": r"$\tau_{lub}(\theta) / P$",
    "tau_lub_normal_density": r"$\tau_{lub,n}(\theta) / P$",
    "tau_lub_shear_density": r"$\tau_{lub,s}(\theta) / P$",
    "tau_contact_density": r"$\tau_c(\theta) / P$",
}
# the roses of fig13_polar: the contact fabric and the stress densities (tau_lub_density,
# the sum of the lubrication parts, only when both parts are absent)
POLAR = ("contact_density", "tau_contact_density", "tau_lub_normal_density",
         "tau_lub_shear_density", "tau_lub_density")
# gap profiles of a run dataset on dimension `y` (bin centres, y/H); the stresses [Pa] are
# drawn over the run's imposed pressure P
PROFILES = {
    "profile_velocity_scaled": r"$v_x / (\dot\gamma H)$",
    "profile_phi": r"$\phi$",
    "profile_tau_contact": r"$\tau_c(y)$",
    "profile_tau_lub_normal": r"$\tau_{lub,n}(y)$",
    "profile_tau_lub_shear": r"$\tau_{lub,s}(y)$",
}
BOYER_LABEL = "Boyer et al. 2011"
DRY_TEXT = "dry"

# -- one colour per thing, in every figure ------------------------------------------------
# the variants of the shipped campaigns (colour-blind-safe Okabe-Ito hues); another name
# gets one of the rest of the palette, chosen by the name itself (not by its order in a
# campaign, which differs between figures and campaigns)
VARIANT_COLOURS = {
    "normal": "#E69F00", "normal+shear": "#56B4E9", "normal+shear+rolling": "#009E73",
    "all": "#0072B2", "all+pore_pressure": "#D55E00", "lubricated": "#0072B2",
    "coupled": "#D55E00", "uncoupled": "#0072B2", "dry": "#000000",
}
SPARE_COLOURS = ("#CC79A7", "#F0E442", "#882255", "#44AA99", "#999933", "#AA4499",
                 "#6699CC", "#117733")
SERIES_COLOURS = {"viscosity": "#0072B2", "shear_rate": "#D55E00", "pressure": "#009E73"}
SHARE_COLOURS = {"contact": "#0072B2", "lub_normal": "#E69F00", "lub_shear": "#56B4E9",
                 "fluid": "#D55E00", "inertial": "#CC79A7"}
IV_RANGE = (1e-3, 1.0)  # the I_v colour scale (log), fixed so that it is the same everywhere
DRY_COLOUR = "#000000"


def _spare(name: str) -> str:
    """A colour of SPARE_COLOURS fixed by the text of `name` (crc32: the same in every
    process, unlike hash())."""
    import zlib

    return SPARE_COLOURS[zlib.crc32(name.encode()) % len(SPARE_COLOURS)]


def variant_colour(name: object) -> str:
    """The colour of a variant (or series, or label) in every figure."""
    name = str(name)
    return VARIANT_COLOURS.get(name) or SERIES_COLOURS.get(name) or _spare(name)


def iv_colour(iv: float) -> tuple:
    """The colour of a run at viscous number iv on the fixed log scale IV_RANGE (viridis,
    its light yellow end left out); dry (iv ≤ 0 or not finite) is black."""
    if not np.isfinite(iv) or iv <= 0:
        return DRY_COLOUR
    lo, hi = np.log10(IV_RANGE)
    t = float(np.clip((np.log10(iv) - lo) / (hi - lo), 0.0, 1.0))
    return plt.get_cmap("viridis")(0.9 * t)


def roughness_colour(eps: float) -> str:
    """The colour of a roughness value: the campaign's three values have their own."""
    fixed = {0.01: "#56B4E9", 0.035: "#0072B2", 0.1: "#D55E00"}
    return fixed.get(round(float(eps), 6)) or _spare(f"{float(eps):g}")


# -- helpers ---------------------------------------------------------------------------
COLUMN_WIDTH = 3.4  # in: a single-column figure of a journal
PAGE_WIDTH = 7.0  # in: a double-column (full-page-width) figure


def figure_width(panels: int) -> float:
    """Width [in] of a figure of `panels` panels: one column for one panel, else the
    page width."""
    return COLUMN_WIDTH if panels == 1 else PAGE_WIDTH


def panel_height(width: float, ncols: int, polar: bool = False) -> float:
    """Height [in] of one row of panels of a figure `width` wide with ncols columns."""
    side = width / ncols
    return side if polar else 0.78 * side


def panel_letters(axes: Sequence[Axes]) -> None:
    """(a), (b), ... at the top-left corner of each panel (nothing for a single one)."""
    if len(axes) < 2:
        return
    for k, a in enumerate(axes):
        a.annotate(f"({chr(ord('a') + k)})", xy=(0.0, 1.0), xycoords="axes fraction",
                   xytext=(-4, 4), textcoords="offset points", ha="right", va="bottom",
                   fontweight="bold")


def _panels(ax, n: int, ncols: int | None = None, projection: str | None = None) -> list[Axes]:
    """The n Axes to draw into: `ax` (one Axes, or a sequence of at least n), or the
    panels of a new pyplot figure (ncols per row, default all in one row). projection:
    e.g. "polar", which given Axes must then have."""
    if ax is None:
        ncols = min(ncols or n, n)
        nrows = -(-n // ncols)
        width = figure_width(n)
        fig, grid = plt.subplots(nrows, ncols, figsize=(width, panel_height(width, ncols) * nrows),
                                 squeeze=False, layout="constrained",
                                 subplot_kw={"projection": projection} if projection else None)
        axes = list(grid.ravel())
        for extra in axes[n:]:  # a last row that is not full
            fig.delaxes(extra)
        return axes[:n]
    axes = [ax] if isinstance(ax, Axes) else list(ax)
    if len(axes) < n:
        raise ValueError(f"this figure has {n} panels: pass {n} Axes, not {len(axes)}")
    if projection and any(a.name != projection for a in axes[:n]):
        raise ValueError(f"this figure needs {projection} Axes (projection='{projection}')")
    return axes[:n]


def _entry_width(labels: Sequence[str]) -> float:
    """Rough width [in] of the widest legend entry at 7-pt text: the handle and ~0.055 in
    per character (TeX markup counted by the characters it shows, roughly)."""
    shown = [re.sub(r"\\[a-zA-Z]+|[${}^_\\]", "", t) for t in labels]
    return 0.55 + 0.058 * max(len(t) for t in shown)


def legend_outside(axes: Sequence[Axes], ncols: int | None = None) -> Legend | None:
    """One legend for the labelled artists of all panels (each label once; the data
    series with error bars first, the references after), outside their data area: below
    the panels when the figure uses the constrained layout (it makes room for the legend),
    else to the right of the last panel. ncols: legend columns (default: as many as fit the
    figure's width). Returns the legend, None when nothing is labelled."""
    entries: dict[str, object] = {}
    for a in axes:
        for handle, label in zip(*a.get_legend_handles_labels()):
            entries.setdefault(label, handle)
    if not entries:
        return None
    order = sorted(entries, key=lambda k: not isinstance(entries[k], ErrorbarContainer))
    labels, handles = order, [entries[k] for k in order]
    fig = axes[0].figure
    if isinstance(fig.get_layout_engine(), ConstrainedLayoutEngine):
        if ncols is None:  # as many entries per row as fit the figure's width
            ncols = max(1, min(len(labels), int(fig.get_figwidth() // _entry_width(labels))))
        return fig.legend(handles, labels, loc="outside lower center", ncols=ncols,
                          fontsize="small", frameon=False)
    return axes[-1].legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                           borderaxespad=0.0, fontsize="small", ncols=ncols or 1)


def steady_values(ds: xr.Dataset, name: str) -> tuple[np.ndarray, np.ndarray]:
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
    measured, err = steady_values(steady, "I_v_measured")
    use = np.isfinite(measured)
    return np.where(use, measured, nominal), np.where(use, err, np.nan)


def dry_runs(steady: xr.Dataset) -> np.ndarray:
    """Boolean mask [run]: runs without fluid (`wet` = 0, else viscosity 0, else nominal
    I_v = 0). They have no viscous number and are drawn as the I_v → 0 reference."""
    if "wet" in steady:
        return np.asarray(steady["wet"].values).astype(int) == 0
    if "viscosity" in steady:
        return np.asarray(steady["viscosity"].values, dtype=float) == 0.0
    return np.asarray(steady["I_v"].values, dtype=float) == 0.0


def dry_reference(steady: xr.Dataset, name: str = "mu") -> int | None:
    """Index of the run drawn as the dry reference of variable `name`: among the dry runs
    with a finite value, the one with the smallest measured inertial number `I` (the
    closest to the quasi-static limit that Boyer's I_v → 0 describes), else the first one;
    None without such a run."""
    if name not in steady:
        return None
    values = np.asarray(steady[name].values, dtype=float)
    idx = np.flatnonzero(dry_runs(steady) & np.isfinite(values))
    if idx.size == 0:
        return None
    if "I" in steady:
        inertial = np.asarray(steady["I"].values, dtype=float)[idx]
        if np.any(np.isfinite(inertial)):
            return int(idx[np.nanargmin(inertial)])
    return int(idx[0])


def _dry_label(steady: xr.Dataset, i: int) -> str:
    label = r"dry ($I_v \to 0$"
    if "I" in steady and np.isfinite(float(steady["I"].values[i])):
        label += rf", $I$ = {float(steady['I'].values[i]):.2g}"
    if unsteady_mask(steady)[i]:
        label += ", unsteady"
    return label + ")"


def _draw_dry(ax: Axes, steady: xr.Dataset, i: int, name: str, scale: float = 1.0) -> None:
    """The dry run i's steady `name` (over `scale`) as a horizontal reference across the
    axes: a dotted line at the mean, a grey band of ± its standard error, and "dry" at
    the left edge (it has no I_v, so it is no point of an I_v series)."""
    value, err = (float(v[i]) / scale for v in steady_values(steady, name))
    if np.isfinite(err) and err > 0:
        ax.axhspan(value - err, value + err, color="0.85", lw=0, zorder=0)
    ax.axhline(value, color="0.3", ls=":", lw=1.2, zorder=1, label=_dry_label(steady, i))
    ax.annotate(DRY_TEXT, xy=(0.0, value), xycoords=ax.get_yaxis_transform(),
                xytext=(3, 2), textcoords="offset points", fontsize="small", color="0.3",
                va="bottom", ha="left",
                bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.8})


def _errorbar(ax: Axes, x, y, yerr=None, xerr=None, label: str | None = None,
              open_points=None, colour=None):
    """Markers with error bars, joined by a thin line (NaN errors draw no bar); the points
    where the mask open_points is True (unsteady runs) get open markers, and the axes a
    legend entry saying what they mean."""
    bars = ax.errorbar(x, y, yerr=yerr, xerr=xerr, fmt="o-", ms=3.5, lw=1, capsize=1.5,
                       elinewidth=0.7, label=label, color=colour)
    if open_points is not None and np.any(open_points):
        colour = bars[0].get_color()
        ax.plot(np.asarray(x)[open_points], np.asarray(y)[open_points], "o", ms=4, mfc="white",
                mec=colour, mew=1.0, ls="none", zorder=bars[0].get_zorder() + 0.1)
        if UNSTEADY_LABEL not in ax.get_legend_handles_labels()[1]:
            ax.plot([], [], "o", ms=4, mfc="white", mec="0.2", ls="none",
                    label=UNSTEADY_LABEL)
    return bars


UNSTEADY_LABEL = "open: unsteady (no steady state)"


unsteady_runs = unsteady_mask  # [run] True for the runs of status 'unsteady'


def _groups(ds: xr.Dataset, key: str) -> list[tuple[object, np.ndarray]]:
    """(value, run indices) for each value of the coordinate `key`, in order of first
    appearance."""
    values = ds[key].values
    seen: list = []
    for v in values.tolist():
        if v not in seen:
            seen.append(v)
    return [(v, np.flatnonzero(values == v)) for v in seen]


def _iv_grid(iv: np.ndarray, log_iv: bool = False) -> np.ndarray:
    """I_v values on which to draw the Boyer law: from 0 (log axis: from a little below
    the smallest positive value) to a little beyond the data."""
    positive = iv[np.isfinite(iv) & (iv > 0)]
    top = max(1.05 * positive.max(), 0.05) if positive.size else 0.05
    if log_iv:
        bottom = positive.min() / 1.5 if positive.size else 1e-3
        return np.geomspace(bottom, top, 300)
    return np.linspace(0.0, top, 300)


def _iv_points(steady: xr.Dataset, log_iv: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(I_v, its error, usable [run] mask): the runs that can be a point on the I_v axis
    (a fluid, a finite I_v, and I_v > 0 on a log axis)."""
    iv, iv_err = viscous_number(steady)
    usable = ~dry_runs(steady) & np.isfinite(iv)
    if log_iv:
        usable &= iv > 0
    return iv, iv_err, usable


def _iv_axis(ax: Axes, log_iv: bool) -> None:
    ax.set_xlabel(r"$I_v$")
    if log_iv:
        ax.set_xscale("log")
        # ticks at 1, 2 and 5 per decade, written plainly, and no minor labels: over less
        # than a decade matplotlib labels the minor ticks, on top of each other
        ax.xaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())


REFERENCE_COLOUR = "0.45"  # grey: reference points stand back from the campaign's own


def draw_reference(ax_mu: Axes, ax_phi: Axes | None, reference, steady: xr.Dataset,
                   log_iv: bool = False) -> None:
    """Reference points (overlay.Reference: open grey squares with error bars, one legend
    entry per series) on a mu panel and, if given, a phi panel versus I_v: the series that
    go with the variants of the runs drawn (steady)."""
    if reference is None:
        return
    variants = (steady["variant"].values.astype(str).tolist() if "variant" in steady.coords
                else [""])
    drawn = reference.for_variants(variants)
    for k, s in enumerate(drawn):
        # several series (one per variant or roughness) share one legend entry: each sits
        # beside the campaign's runs of its own variant
        label = s.label if len(drawn) == 1 else (
            f"reference: {reference.campaign}" if k == 0 else None)
        x = s.iv if s.x is None else s.x  # bulk: at the reference's I_v_bulk
        keep = x > 0 if log_iv else np.ones(x.size, bool)
        for ax, y, err in ((ax_mu, s.mu, s.mu_err), (ax_phi, s.phi, s.phi_err)):
            if ax is not None:
                ax.errorbar(x[keep], y[keep], yerr=err[keep], fmt="s", ms=5, mfc="none",
                            color=REFERENCE_COLOUR, capsize=2, ls="none", zorder=1,
                            label=label)


def _mu_phi_by(steady: xr.Dataset, key: str, label: Callable[[object], str], ax,
               boyer: bool, log_iv: bool, reference=None,
               colour: Callable[[object], object] = variant_colour) -> tuple[Axes, Axes]:
    """mu and phi versus I_v, one errorbar series per value of the coordinate `key` (the
    runs with a fluid), the dry run as the I_v → 0 reference, reference points if given
    (draw_reference)."""
    ax_mu, ax_phi = _panels(ax, 2)
    iv, iv_err, usable = _iv_points(steady, log_iv)
    mu, mu_err = steady_values(steady, "mu")
    phi, phi_err = steady_values(steady, "phi")
    unsteady = unsteady_runs(steady)
    drawn = 0
    for value, idx in _groups(steady, key):
        idx = idx[usable[idx] & np.isfinite(mu[idx])]
        if idx.size == 0:  # dry runs, or runs too short for a steady state
            continue
        idx = idx[np.argsort(iv[idx], kind="stable")]
        _errorbar(ax_mu, iv[idx], mu[idx], mu_err[idx], iv_err[idx], label(value),
                  unsteady[idx], colour(value))
        _errorbar(ax_phi, iv[idx], phi[idx], phi_err[idx], iv_err[idx], label(value),
                  unsteady[idx], colour(value))
        drawn += 1
    if drawn == 0:
        raise NotEnoughData("no run with a fluid and a finite steady-state mu"
                            + (" and I_v > 0" if log_iv else ""))
    for a, name in ((ax_mu, "mu"), (ax_phi, "phi")):
        ref = dry_reference(steady, name)
        if ref is not None:
            _draw_dry(a, steady, ref, name)
    if boyer:
        grid = _iv_grid(iv[usable], log_iv)
        ax_mu.plot(grid, boyer_mu(grid), "k-", lw=1, label=BOYER_LABEL)
        ax_phi.plot(grid, boyer_phi(grid), "k-", lw=1, label=BOYER_LABEL)
    draw_reference(ax_mu, ax_phi, reference, steady, log_iv)
    for a in (ax_mu, ax_phi):
        _iv_axis(a, log_iv)
    ax_mu.set_ylabel(r"$\mu = T_x / T_y$")
    ax_phi.set_ylabel(r"$\phi$")
    legend_outside([ax_mu, ax_phi])
    return ax_mu, ax_phi


def _varies(steady: xr.Dataset, coord: str) -> bool:
    return coord in steady.coords and np.unique(steady[coord].values).size > 1


def _run_label(steady: xr.Dataset, i: int) -> str:
    """A short name of run i: its variant and series (if any), nominal I_v ("dry" for a
    run without fluid) and, when the dataset varies them, roughness and seed."""
    parts = []
    for coord in ("variant", "series"):
        if coord in steady.coords and str(steady[coord].values[i]) and (
                coord == "variant" or _varies(steady, coord)):
            parts.append(str(steady[coord].values[i]))
    if dry_runs(steady)[i]:
        if DRY_TEXT not in parts:
            parts.append(DRY_TEXT)
    elif "I_v" in steady.coords:
        parts.append(rf"$I_v$ = {float(steady['I_v'].values[i]):.3g}")
    if _varies(steady, "roughness"):
        parts.append(rf"$\varepsilon_r$ = {float(steady['roughness'].values[i]):g}")
    if _varies(steady, "seed"):
        parts.append(f"seed {int(steady['seed'].values[i])}")
    return ", ".join(parts) or str(steady["run_id"].values[i] if "run_id" in steady.coords else i)


def _steady_colour(steady: xr.Dataset, i: int):
    """The colour of run i of a collected dataset: its nominal I_v's (dry: black)."""
    if dry_runs(steady)[i]:
        return DRY_COLOUR
    return iv_colour(float(steady["I_v"].values[i])) if "I_v" in steady.coords else "C0"


def _line_styles(steady: xr.Dataset, selected: Sequence[int]) -> dict[int, str]:
    """Line style of each selected run: solid, then dashed, dotted, ... for the runs that
    share a colour (the seeds of one I_v)."""
    seen: dict[str, int] = {}
    out = {}
    for i in selected:
        key = str(_steady_colour(steady, i))
        out[i] = ("-", "--", ":", "-.")[seen.get(key, 0) % 4]
        seen[key] = seen.get(key, 0) + 1
    return out


def run_viscous_number(run: xr.Dataset) -> float:
    """Nominal I_v of a per-run dataset: its campaign label, else eta gamma_dot / P from
    its attributes; 0 for a dry run."""
    import json

    attrs = run.attrs
    if not int(attrs.get("wet", float(attrs.get("viscosity", 0.0)) > 0)):
        return 0.0
    labels = json.loads(attrs.get("labels", "{}") or "{}")
    if "I_v" in labels:
        return float(labels["I_v"])
    p = float(attrs.get("pressure", 0.0))
    return (float(attrs.get("viscosity", 0.0)) * float(attrs.get("imposed_shear_rate", 0.0))
            / p if p else 0.0)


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
        for k, (label, run) in enumerate(runs):
            if name in run and "strain" in run:  # one colour per run in every panel
                a.plot(run["strain"].values, run[name].values, lw=1,
                       color=variant_colour(label), label=label)
                drawn += 1
        a.set_xlabel(r"$\gamma$")
        a.set_ylabel(ylabel)
    if drawn == 0:
        raise NotEnoughData("the runs have no strain series of T_x, pore_pressure or phi")
    legend_outside(axes)
    return tuple(axes)


def fig8_stress_decomposition(run: xr.Dataset, ax=None, label: str | None = None) -> Axes:
    """Paper Fig. 8: the shear stress T_x [Pa] on the top plate and its shares (contacts,
    normal and shear lubrication, pore pressure, inertia; tau_<term> [Pa]) versus shear
    strain gamma, for one per-run dataset. Shares that are zero throughout (their term is
    not in the model) are left out; the steady window, if known, is shaded. label: which
    run this is (the legend's title), e.g. its run id and variant."""
    if "strain" not in run or "T_x" not in run:
        raise NotEnoughData("the run has no strain series of T_x")
    (ax,) = _panels(ax, 1)
    strain = run["strain"].values
    ax.plot(strain, run["T_x"].values, "k-", lw=1.5, label=r"$T_x$ (top plate)")
    for share in STRESS_SHARES:
        name = f"tau_{share}"
        if name in run and _nonzero(run[name].values):
            ax.plot(strain, run[name].values, lw=1, color=SHARE_COLOURS[share],
                    label=SHARE_LABELS[share])
    if "steady_strain_start" in run and np.isfinite(float(run["steady_strain_start"])):
        end = float(run["steady_strain_end"]) if "steady_strain_end" in run else strain[-1]
        ax.axvspan(float(run["steady_strain_start"]), end, color="0.92", zorder=0,
                   label="steady window")
    ax.set_xlabel(r"$\gamma$")
    ax.set_ylabel(r"shear stress [Pa]")
    legend = legend_outside([ax])
    if legend is not None and label:
        legend.set_title(label, prop={"size": "small"})
    return ax


def fig9_iv_scaling(steady: xr.Dataset, ax=None, boyer: bool = True,
                    log_iv: bool = False, reference=None) -> tuple[Axes, Axes]:
    """Paper Fig. 9: mu and phi (dimensionless) versus I_v for the series that realise I_v
    by the viscosity, the shear rate or the pressure (coordinate `series`); one errorbar
    series per control, the Boyer law as a line, a dry run as the I_v → 0 reference.
    ax: two Axes or None; log_iv: logarithmic I_v axis; reference: points to draw beside
    (draw_reference)."""
    return _mu_phi_by(steady, "series", lambda v: SERIES_LABELS.get(str(v), str(v)), ax,
                      boyer, log_iv, reference)


def fig10_lubrication_terms(steady: xr.Dataset, ax=None, boyer: bool = True,
                            log_iv: bool = False, reference=None) -> tuple[Axes, Axes]:
    """Paper Fig. 10: mu and phi (dimensionless) versus I_v for each combination of
    hydrodynamic terms (coordinate `variant`) with a fluid, the Boyer law as a line and
    the dry run as the I_v → 0 reference (not a series). ax: two Axes or None;
    log_iv: logarithmic I_v axis; reference: points to draw beside (draw_reference)."""
    return _mu_phi_by(steady, "variant", lambda v: str(v) or "(no variant)", ax, boyer,
                      log_iv, reference)


def fig11_mu_decomposition(steady: xr.Dataset, ax=None, boyer: bool = True,
                           log_iv: bool = False, reference=None) -> Axes:
    """Paper Fig. 11: the friction coefficient mu and the share of each stress term in it,
    tau_<term> / T_y (dimensionless, steady values), versus I_v; the Boyer law mu and its
    contact part mu_c = mu1 + (mu2 - mu1) / (1 + I0 / I_v) as lines, the dry run's mu as
    the I_v → 0 reference. Shares that are zero in every run are left out. Pass the runs
    of one combination of terms (and the dry run of the same cell, if any); reference:
    mu points to draw beside (draw_reference)."""
    if "T_y" not in steady:
        raise NotEnoughData("steady.nc has no T_y")
    (ax,) = _panels(ax, 1)
    iv, iv_err, usable = _iv_points(steady, log_iv)
    t_y, t_y_err = steady_values(steady, "T_y")
    ok = usable & np.isfinite(t_y) & (t_y > 0)
    order = np.flatnonzero(ok)[np.argsort(iv[ok], kind="stable")]
    if order.size == 0:
        raise NotEnoughData("no run with a fluid and a finite steady-state T_y")
    x, xerr = iv[order], iv_err[order]
    unsteady = unsteady_runs(steady)[order]
    if "mu" in steady:
        mu, mu_err = steady_values(steady, "mu")
        _errorbar(ax, x, mu[order], mu_err[order], xerr, r"$\mu = T_x / T_y$", unsteady,
                  "#000000")
    for share in STRESS_SHARES:
        name = f"tau_{share}"
        if name not in steady or not _nonzero(steady[name].values[order]):
            continue
        tau, tau_err = steady_values(steady, name)
        tau, tau_err, ty, ty_err = tau[order], tau_err[order], t_y[order], t_y_err[order]
        # error of a ratio, the two errors taken as independent (they are not quite: an
        # upper bound is not worth the complication at this precision)
        err = np.sqrt((tau_err / ty) ** 2 + (tau * ty_err / ty**2) ** 2)
        _errorbar(ax, x, tau / ty, err, xerr, SHARE_LABELS[share] + r"$/T_y$", unsteady,
                  SHARE_COLOURS[share])
    ref = dry_reference(steady, "mu")
    if ref is not None:
        _draw_dry(ax, steady, ref, "mu")
    if boyer:
        grid = _iv_grid(x, log_iv)
        ax.plot(grid, boyer_mu(grid), "k-", lw=1, label=rf"{BOYER_LABEL}: $\mu$")
        ax.plot(grid, boyer_mu_contact(grid), "k--", lw=1,
                label=rf"{BOYER_LABEL}: contact part $\mu_c$")
    draw_reference(ax, None, reference, steady, log_iv)
    _iv_axis(ax, log_iv)
    ax.set_ylabel(r"$\mu$, $\tau_k / T_y$")
    legend_outside([ax])
    return ax


def fig12_roughness(steady: xr.Dataset, ax=None, boyer: bool = True,
                    log_iv: bool = False, reference=None) -> tuple[Axes, Axes]:
    """Paper Fig. 12: mu and phi (dimensionless) versus I_v for each roughness eps_r
    (coordinate `roughness`, in units of the sphere radius), a dry run as the I_v → 0
    reference. ax: two Axes or None; log_iv: logarithmic I_v axis; reference: points to
    draw beside (draw_reference)."""
    return _mu_phi_by(steady, "roughness", lambda v: rf"$\varepsilon_r$ = {float(v):g}", ax,
                      boyer, log_iv, reference, colour=roughness_colour)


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


def _select(steady: xr.Dataset, runs: Sequence[int | str] | None) -> list[int]:
    """Run indices from indices or run ids (None: all runs)."""
    if runs is None:
        return list(range(steady.sizes["run"]))
    ids = steady["run_id"].values.tolist() if "run_id" in steady.coords else []
    return [r if isinstance(r, (int, np.integer)) else ids.index(r) for r in runs]


def _angle_label(steady: xr.Dataset, name: str) -> str:
    units = str(steady[name].attrs.get("units", "1"))
    return MICROSTRUCTURE[name] + ("" if units in ("", "1") else f" [{units}]")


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
    selected = _select(steady, runs)
    styles = _line_styles(steady, selected)
    theta = theta_centres(steady)
    axes = _panels(ax, len(names), ncols=4)
    for a, name in zip(axes, names):
        var = steady[name].transpose("run", "theta")
        for k, i in enumerate(selected):
            y = np.asarray(var.values[i], dtype=float)
            if np.any(np.isfinite(y)):
                a.plot(theta, y, marker=".", lw=1, ms=3, color=_steady_colour(steady, i),
                       ls=styles[i], label=_run_label(steady, i))
        a.set_ylabel(_angle_label(steady, name))
        a.set_xlabel(r"$\theta$ [rad]")
        a.set_xlim(0.0, np.pi)
        a.set_xticks([0, np.pi / 4, np.pi / 2, 3 * np.pi / 4, np.pi],
                     ["0", r"$\pi/4$", r"$\pi/2$", r"$3\pi/4$", r"$\pi$"])
    legend_outside(axes)
    return tuple(axes)


def polar_variables(steady: xr.Dataset, runs: Sequence[int | str] | None = None) -> list[str]:
    """The variables of POLAR on dimension `theta` with a finite non-zero value in one of
    the selected runs, in the order of the roses of fig13_polar (tau_lub_density, their
    sum, only when neither its normal nor its shear part is there)."""
    selected = _select(steady, runs)
    names = [n for n in POLAR if n in steady and "theta" in steady[n].dims
             and _nonzero(steady[n].transpose("run", "theta").values[selected])]
    if {"tau_lub_normal_density", "tau_lub_shear_density"} & set(names):
        names = [n for n in names if n != "tau_lub_density"]
    return names


def fig13_polar(steady: xr.Dataset, runs: Sequence[int | str] | None = None,
                ax=None) -> tuple[Axes, ...]:
    """Paper Fig. 13 as roses: the contact fabric P(theta) and the stress densities
    tau_<term>(theta) / P on polar axes, theta from the x axis (the flow direction)
    counter-clockwise, one line per selected run. The bins cover [0, pi); a direction and
    its reverse are the same pair orientation, so each curve is mirrored onto
    [pi, 2 pi) (r(theta + pi) = r(theta)) and closed.

    A signed density (a stress density is negative where pairs resist the shear the
    other way) is drawn with the radial axis starting at its most negative value: the
    dashed circle is r = 0, the curve is inside it where the density is negative.
    runs: indices along `run` or run ids (None: all); lines that are zero throughout are
    left out. ax: one polar Axes per variable of polar_variables or None."""
    selected = _select(steady, runs)
    names = polar_variables(steady, selected)
    if not names:
        raise NotEnoughData("no contact density or stress density (" + ", ".join(POLAR)
                            + ") with non-zero values on dimension theta")
    styles = _line_styles(steady, selected)
    theta = theta_centres(steady)
    around = np.concatenate([theta, theta + np.pi, theta[:1] + 2 * np.pi])
    axes = _panels(ax, len(names), ncols=4, projection="polar")
    for a, name in zip(axes, names):
        var = steady[name].transpose("run", "theta")
        low, high = 0.0, 0.0
        for k, i in enumerate(selected):
            r = np.asarray(var.values[i], dtype=float)
            if not _nonzero(r):
                continue
            a.plot(around, np.concatenate([r, r, r[:1]]), lw=1.2,
                   color=_steady_colour(steady, i), ls=styles[i], label=_run_label(steady, i))
            low, high = min(low, np.nanmin(r)), max(high, np.nanmax(r))
        pad = 0.05 * (high - low) if high > low else 1.0
        if low < 0:
            a.set_rlim(low - pad, high + pad)
            circle = np.linspace(0.0, 2 * np.pi, 181)
            a.plot(circle, np.zeros_like(circle), color="k", ls="--", lw=0.8,
                   label=r"$r = 0$ (inside: negative)")
        else:
            a.set_rlim(0.0, high + pad)
        a.set_title(_angle_label(steady, name), fontsize="small")
        a.yaxis.set_major_locator(MaxNLocator(4))  # few radial labels: they cross the rose
        a.set_rlabel_position(100.0)  # along a radius out of the way of the shear axes
        a.set_thetagrids(np.arange(0, 360, 45),
                         ["0", r"$\pi/4$", r"$\pi/2$", r"$3\pi/4$", r"$\pi$", r"$5\pi/4$",
                          r"$3\pi/2$", r"$7\pi/4$"])
        a.tick_params(labelsize="small")
    legend_outside(axes)
    return tuple(axes)


def profile_variables(runs: Sequence[tuple[str, xr.Dataset]]) -> list[str]:
    """The variables of PROFILES on dimension `y` that one of the runs holds with a finite
    value (the stress shares: a non-zero one; a term that is not in the model is
    recorded as zeros), in the order of the panels of `profiles`."""
    def present(name: str) -> bool:
        for _, run in runs:
            if name in run and "y" in run[name].dims:
                v = np.asarray(run[name].values, dtype=float)
                if _nonzero(v) if name.startswith("profile_tau") else np.any(np.isfinite(v)):
                    return True
        return False

    return [n for n in PROFILES if present(n)]


def _gap_position(run: xr.Dataset, name: str) -> np.ndarray:
    """Bin centres y/H of a profile: the `y` coordinate, or uniform bins on [0, 1]."""
    if "y" in run.coords:
        return np.asarray(run["y"].values, dtype=float)
    n = run[name].sizes["y"]
    return (np.arange(n) + 0.5) / n


def profiles(runs: Sequence[tuple[str, xr.Dataset]], ax=None) -> tuple[Axes, ...]:
    """Profiles across the gap, y/H on the vertical axis: the mean x velocity
    v_x / (gamma_dot H) with the affine shear y/H - 1/2 (plates at -+ gamma_dot H / 2) as
    a dashed line, the solid fraction phi, and the shares of tau of contacts, normal and
    shear lubrication (profile_tau_* [Pa], over each run's imposed pressure P when every
    run has its `pressure` attribute); one line per run, with the standard error of each
    bin (<name>_err, when the dataset has it) as horizontal bars, one panel per variable
    of profile_variables. runs: (label, per-run dataset) pairs; ax: Axes or None."""
    if not runs:
        raise NotEnoughData("no run given")
    names = profile_variables(runs)
    if not names:
        raise NotEnoughData("the run datasets have no gap profile (" + ", ".join(PROFILES)
                            + " on dimension y)")
    over_p = all(float(run.attrs.get("pressure", 0.0)) > 0 for _, run in runs)
    axes = _panels(ax, len(names))
    for a, name in zip(axes, names):
        is_tau = name.startswith("profile_tau")
        for k, (label, run) in enumerate(runs):
            if name not in run or "y" not in run[name].dims:
                continue
            values = np.asarray(run[name].values, dtype=float)
            err = (np.asarray(run[f"{name}_err"].values, dtype=float) if f"{name}_err" in run
                   else None)
            if is_tau:
                if not _nonzero(values):
                    continue
                if over_p:
                    values = values / float(run.attrs["pressure"])
                    err = None if err is None else err / float(run.attrs["pressure"])
            # the standard error of each bin as horizontal bars (the value is on x)
            a.errorbar(values, _gap_position(run, name), xerr=err, fmt=".-", lw=1, ms=3,
                       elinewidth=0.6, capsize=1.0,
                       color=iv_colour(run_viscous_number(run)), label=label)
        if name == "profile_velocity_scaled":
            a.plot([-0.5, 0.5], [0.0, 1.0], "k--", lw=1, label=r"affine shear $y/H - 1/2$")
        xlabel = PROFILES[name]
        if is_tau:
            xlabel += r" / $P$" if over_p else " [Pa]"
        a.set_xlabel(xlabel)
        a.set_ylabel(r"$y / H$")
        a.set_ylim(0.0, 1.0)
    legend_outside(axes)
    return tuple(axes)
