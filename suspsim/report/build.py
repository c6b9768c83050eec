"""DIR/report/: the paper's figures (docs/model.md §7) from a campaign's results, and a
summary page report.md with its HTML twin report.html (figures, the table of steady values
against the Boyer law, and the reason for every figure the data cannot support).

Reads DIR/steady.nc (collected first when it is missing or older than a finished run) and
DIR/runs/*.nc; writes only under DIR/report/ (or the folder given as output, then
nothing into DIR: a steady.nc collected again goes there too), each file to a temporary name first and then
renamed, so that a reader never sees half a picture. Figures are drawn on matplotlib
Figure objects with the Agg canvas, not through pyplot: nothing changes the caller's
backend and no figure stays registered after it is saved.

What report.md describes: the figures written by this invocation (a figure that cannot be
drawn is listed with the reason). Nothing is deleted: figure files of earlier invocations
(another --figures or --format selection, or a figure the data no longer supports) stay
on disk and are listed apart, under "Other figures in this folder", with their dates, so
that the page never presents an old picture as a result of the current data.
"""

from __future__ import annotations

import datetime as _dt
import json
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import numpy as np
import xarray as xr
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .. import collect, files, io, provenance, vtk
from ..analysis.boyer import I0, MU1, MU2, PHI_M, boyer_mu, boyer_phi
from ..analysis.fit import fit_campaign, fit_table
from ..layout import RunPaths, runs_dir, steady_path
from ..uncertainty import pm
from . import figures as F
from . import html, network, overlay
from .html import escape as md

FIGURES = ("fig7", "fig8", "fig9", "fig10", "fig11", "fig12", "fig13", "fig13polar",
           "profiles", "network")
FORMATS = ("png", "pdf", "svg")
TITLES = {
    "fig7": "Fig. 7: start of shear with and without the pore-pressure coupling",
    "fig8": "Fig. 8: shear stress and its shares versus strain",
    "fig9": "Fig. 9: mu and phi versus I_v for the control series",
    "fig10": "Fig. 10: mu and phi versus I_v per combination of hydrodynamic terms",
    "fig11": "Fig. 11: decomposition of mu versus I_v",
    "fig12": "Fig. 12: mu and phi versus I_v per roughness",
    "fig13": "Fig. 13: angular microstructure",
    "fig13polar": "Fig. 13 as roses: contact fabric and stress densities",
    "profiles": "Profiles across the gap: velocity, solid fraction, stress shares",
    "network": "Force network",
}
TARGET_IV = 0.21  # the paper's stress partition and transient are at I_v ≈ 0.2
NETWORK_SLAB = 0.25  # fraction of the z period drawn in the force-network picture
MAX_MICRO_RUNS = 5  # lines per microstructure panel before they become unreadable
DPI = 300  # of the PNG files
# the journal style of every figure: 8-pt text (7-pt ticks and legends) at the printed
# width, TrueType (Type 42) fonts embedded in PDF and PostScript, not Type 3
STYLE = {
    "font.size": 8, "axes.labelsize": 8, "axes.titlesize": 8, "legend.fontsize": 7,
    "legend.title_fontsize": 7, "xtick.labelsize": 7, "ytick.labelsize": 7,
    "axes.linewidth": 0.6, "xtick.major.width": 0.6, "ytick.major.width": 0.6,
    "lines.linewidth": 1.0, "lines.markersize": 3.5, "pdf.fonttype": 42, "ps.fonttype": 42,
    "savefig.dpi": DPI,
}


@dataclass
class RunInfo:
    """A per-run dataset's attributes (its data is read only when a figure needs it)."""

    path: Path
    attrs: dict

    @property
    def run_id(self) -> str:
        return str(self.attrs.get("run_id", self.path.stem))

    @property
    def done(self) -> bool:
        return self.attrs.get("status") in collect.FINISHED

    @property
    def labels(self) -> dict:
        return json.loads(self.attrs.get("labels", "{}") or "{}")

    @property
    def hydrodynamics(self) -> dict:
        return json.loads(self.attrs.get("config", "{}")).get("hydrodynamics", {})

    @property
    def viscosity(self) -> float:
        """η [Pa s] (0 for a dry run)."""
        return float(self.attrs.get("viscosity", 0.0))

    @property
    def viscous_number(self) -> float:
        """Nominal I_v: the campaign's label, else η γ̇ / P of the configuration."""
        if "I_v" in self.labels:
            return float(self.labels["I_v"])
        p = float(self.attrs.get("pressure", 0.0))
        return self.viscosity * float(self.attrs.get("imposed_shear_rate", 0.0)) / p if p else 0.0

    @property
    def wet(self) -> bool:
        """A fluid acts in the run (lubrication or pore pressure)."""
        return bool(int(self.attrs.get("wet", self.viscosity > 0)))

    @property
    def coupled(self) -> bool:
        return bool(self.hydrodynamics.get("pore_pressure", False))

    def name(self) -> str:
        """The run's variant label, else its run id."""
        return str(self.labels.get("variant") or self.run_id)

    def load(self) -> xr.Dataset:
        return io.read_run(self.path)


def run_infos(out_dir: Path) -> list[RunInfo]:
    """Attributes of every dataset in DIR/runs, in task order."""
    infos = []
    for path in sorted(runs_dir(out_dir).glob("*.nc")):
        try:
            attrs = io.read_attrs(path)
            io.check_run_dataset(attrs, path)
        except PermissionError:  # another user's: named, left out
            warnings.warn(f"{files.not_permitted(path)}, skipped", collect.CollectWarning,
                          stacklevel=2)
            continue
        except files.CorruptFile as exc:  # another run's, or unreadable: named, left out
            warnings.warn(f"{exc}: skipped", collect.CollectWarning, stacklevel=2)
            continue
        infos.append(RunInfo(path, attrs))
    return sorted(infos, key=lambda r: int(r.attrs.get("task", 0)))


def load_steady(out_dir: Path, infos: list[RunInfo] | None = None,
                output: Path | None = None) -> xr.Dataset:
    """DIR/steady.nc, collected first if it is missing or older than a finished run (a
    report of stale numbers would mislead), with the datasets it had included; collected
    into `output` (a file) instead when given, DIR being left as it is. Raises
    FileNotFoundError without results."""
    out_dir = Path(out_dir)
    infos = run_infos(out_dir) if infos is None else infos
    path = steady_path(out_dir)
    finished = [r.path.stat().st_mtime for r in infos if r.done]
    if finished and collect.stale(path, max(finished)):
        collect.collect_again(out_dir, output)
        path = path if output is None else Path(output)
    if not path.exists():
        raise FileNotFoundError(
            f"no results in {out_dir}: neither steady.nc nor a finished run in "
            f"{runs_dir(out_dir)}")
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()


# -- what each figure shows (or why it cannot) -----------------------------------------
@dataclass
class Plan:
    """A figure the data supports: its panels, how to draw them, and which runs it shows."""

    panels: int
    draw: Callable[[list], object]
    caption: str
    ncols: int | None = None
    projection: str | None = None  # e.g. "polar"


@dataclass
class Skip:
    reason: str


@dataclass
class Outcome:
    name: str
    files: list[Path] = field(default_factory=list)
    caption: str = ""
    reason: str = ""


def _is_text(values: np.ndarray) -> bool:
    return values.dtype.kind in "USO"


def _fix(steady: xr.Dataset, coord: str, keep_empty: bool = False) -> tuple[xr.Dataset, str]:
    """Runs at the most common value of `coord` (ties: first in task order) when it takes
    several, so that a figure over one parameter does not mix runs differing in another;
    keep_empty also keeps runs without a value (e.g. the dry run outside any series).
    Returns the subset and a note for the caption ('' when nothing was dropped)."""
    if coord not in steady.coords:
        return steady, ""
    values = steady[coord].values
    text = _is_text(values)
    vals = [v for v in values.tolist() if not (text and v == "")]
    distinct = list(dict.fromkeys(vals))
    if len(distinct) <= 1:
        return steady, ""
    best = max(distinct, key=vals.count)
    mask = values == best
    if keep_empty and text:
        mask |= values == ""
    return steady.isel(run=np.flatnonzero(mask)), f"{coord} = {md(best)}"


def _distinct(steady: xr.Dataset, coord: str) -> list:
    if coord not in steady.coords:
        return []
    values = steady[coord].values
    text = _is_text(values)
    return list(dict.fromkeys(v for v in values.tolist() if not (text and v == "")))


def _caption(subset: xr.Dataset, notes: Sequence[str]) -> str:
    notes = [n for n in notes if n]
    n = subset.sizes["run"]
    text = f"{n} run" + ("s" if n != 1 else "")
    return text + (" (" + "; ".join(notes) + ")" if notes else "")


def fig7_partner(coupled: RunInfo, uncoupled: Sequence[RunInfo]) -> RunInfo:
    """The uncoupled run to compare a coupled one with: the same I_v, then the same
    hydrodynamic terms apart from the pore pressure (a campaign may hold several lubrication
    variants), then the same roughness and seed, as far as the campaign has them."""
    def other_terms(r: RunInfo) -> int:
        a, b = r.hydrodynamics, coupled.hydrodynamics
        return sum(a.get(k) != b.get(k) for k in set(a) | set(b) if k != "pore_pressure")

    return min(uncoupled, key=lambda r: (
        abs(r.viscous_number - coupled.viscous_number), other_terms(r),
        r.labels.get("roughness") != coupled.labels.get("roughness"),
        r.attrs.get("seed") != coupled.attrs.get("seed")))


def _plan_fig7(steady, infos):
    done = [r for r in infos if r.done]
    coupled = [r for r in done if r.coupled]
    uncoupled = [r for r in done if not r.coupled and r.wet]
    if not coupled:
        return Skip("no finished run with the pore-pressure coupling "
                    "(hydrodynamics.pore_pressure = true)")
    if not uncoupled:
        return Skip("no finished lubricated run without the pore-pressure coupling to "
                    "compare with")
    c = min(coupled, key=lambda r: abs(r.viscous_number - TARGET_IV))
    u = fig7_partner(c, uncoupled)
    runs = [(c.name() if c.name() != u.name() else "coupled", c.load()),
            (u.name() if c.name() != u.name() else "uncoupled", u.load())]
    return Plan(3, lambda axes: F.fig7_transient(runs, ax=axes),
                f"runs {md(c.run_id)} (coupled) and {md(u.run_id)} (uncoupled), I_v = "
                f"{c.viscous_number:.3g} and {u.viscous_number:.3g}")


def _plan_fig8(steady, infos):
    done = [r for r in infos if r.done]
    if not done:
        return Skip("no finished run")
    wet = [r for r in done if r.wet] or done
    # nearest to the paper's I_v; among equals the coupled run, which has every share
    run = min(wet, key=lambda r: (abs(r.viscous_number - TARGET_IV), not r.coupled))
    ds = run.load()
    which = f"run {run.run_id} ({run.name()}, $I_v$ = {run.viscous_number:.3g})"
    return Plan(1, lambda axes: F.fig8_stress_decomposition(ds, ax=axes[0], label=which),
                f"run {md(run.run_id)} ({md(run.name())}, I_v = {run.viscous_number:.3g})")


def _with_dry(steady: xr.Dataset, subset: xr.Dataset) -> xr.Dataset:
    """subset plus the dry runs of steady that it lacks, of the roughness values it holds:
    the I_v figures draw them as the I_v → 0 reference."""
    dry = F.dry_runs(steady)
    if "roughness" in steady.coords and "roughness" in subset.coords:
        dry &= np.isin(steady["roughness"].values, subset["roughness"].values)
    if "run_id" in steady.coords and "run_id" in subset.coords:
        dry &= ~np.isin(steady["run_id"].values, subset["run_id"].values)
    if not dry.any():
        return subset
    return xr.concat([subset, steady.isel(run=np.flatnonzero(dry))], dim="run",
                     data_vars="all", coords="different", compat="equals", join="outer")


def _with_dry_note(caption: str, subset: xr.Dataset) -> str:
    """The caption and, when the figure has a dry reference, a sentence on it."""
    i = F.dry_reference(subset, "mu")
    if i is None:
        return caption
    run_id = subset["run_id"].values[i] if "run_id" in subset.coords else i
    return (f"{caption}. The dry run {md(run_id)} is the I_v → 0 reference (dotted line; grey "
            "band: ± its standard error), not a point at I_v = 0: the Boyer law's I_v → 0 "
            f"limit is mu1 = {MU1} and phi_m = {PHI_M}, which a dry run approaches only as "
            "its inertial number I → 0")


def _plan_fig9(steady, infos, log_iv=False, reference=None):
    series = _distinct(steady, "series")
    if len(series) < 2:
        return Skip("the campaign has " + ("no control series" if not series else
                    f"only one control series ({md(series[0])})"))
    subset = steady.isel(run=np.flatnonzero(steady["series"].values != ""))
    # one variant: the one realised by the most series
    if len(_distinct(subset, "variant")) > 1:
        best = max(_distinct(subset, "variant"), key=lambda v: len(set(
            subset["series"].values[subset["variant"].values == v].tolist())))
        subset = subset.isel(run=np.flatnonzero(subset["variant"].values == best))
        note = f"variant = {md(best)}"
    else:
        note = ""
    subset, note_eps = _fix(subset, "roughness")
    subset = _with_dry(steady, subset)
    return Plan(2, lambda axes: F.fig9_iv_scaling(
        subset, ax=axes, log_iv=log_iv, reference=reference),
                _with_dry_note(_caption(subset, [note, note_eps]), subset))


def _plan_fig10(steady, infos, log_iv=False, reference=None):
    variants = _distinct(steady, "variant")
    if len(variants) < 2:
        return Skip("the campaign has " + ("no variants" if not variants else
                    f"only one combination of hydrodynamic terms ({md(variants[0])})"))
    subset, note_series = _fix(steady, "series", keep_empty=True)
    subset, note_eps = _fix(subset, "roughness")
    return Plan(2, lambda axes: F.fig10_lubrication_terms(
        subset, ax=axes, log_iv=log_iv, reference=reference),
                _with_dry_note(_caption(subset, [note_series, note_eps]), subset))


def _plan_fig11(steady, infos, log_iv=False, reference=None):
    if not any(n.startswith("tau_") for n in steady.data_vars):
        return Skip("steady.nc has no stress shares tau_*")
    wet = steady.isel(run=np.flatnonzero(~F.dry_runs(steady)))
    if wet.sizes["run"] == 0:
        return Skip("no lubricated run (I_v > 0): the decomposition is all contacts")
    variants = _distinct(wet, "variant")
    note = ""
    if len(variants) > 1:
        # the model with every term on, as in the paper, else the most common one
        counts = wet["variant"].values.tolist()
        best = "all" if "all" in variants else max(variants, key=counts.count)
        wet = wet.isel(run=np.flatnonzero(wet["variant"].values == best))
        note = f"variant = {md(best)}"
    wet, note_series = _fix(wet, "series")
    wet, note_eps = _fix(wet, "roughness")
    subset = _with_dry(steady, wet)
    return Plan(1, lambda axes: F.fig11_mu_decomposition(
        subset, ax=axes[0], log_iv=log_iv, reference=reference),
                _with_dry_note(_caption(subset, [note, note_series, note_eps]), subset))


def _plan_fig12(steady, infos, log_iv=False, reference=None):
    eps = _distinct(steady, "roughness")
    if len(eps) < 2:
        return Skip("the campaign has only one roughness value"
                    + (f" (eps_r = {eps[0]:g})" if eps else ""))
    subset, note_var = _fix(steady, "variant")
    subset, note_series = _fix(subset, "series", keep_empty=True)
    subset = _with_dry(steady, subset)
    return Plan(2, lambda axes: F.fig12_roughness(
        subset, ax=axes, log_iv=log_iv, reference=reference),
                _with_dry_note(_caption(subset, [note_var, note_series]), subset))


def _micro_runs(steady: xr.Dataset, names: Sequence[str]) -> list[int]:
    """Runs with finite microstructure data, in order of I_v, at most MAX_MICRO_RUNS evenly
    spread over the I_v range."""
    has_data = [i for i in range(steady.sizes["run"])
                if any(np.any(np.isfinite(steady[n].transpose("run", "theta").values[i]))
                       for n in names)]
    iv = steady["I_v"].values
    runs = sorted(has_data, key=lambda i: iv[i])
    if len(runs) > MAX_MICRO_RUNS:  # evenly spread over the I_v range
        keep = np.unique(np.round(np.linspace(0, len(runs) - 1, MAX_MICRO_RUNS)).astype(int))
        runs = [runs[k] for k in keep]
    return runs


def _plan_fig13(steady, infos):
    names = F.microstructure_variables(steady)
    if not names:
        return Skip("steady.nc has no microstructure variables ("
                    + ", ".join(F.MICROSTRUCTURE) + " on dimensions run, theta)")
    runs = _micro_runs(steady, names)
    if not runs:
        return Skip("the microstructure variables are NaN in every run")
    ids = ", ".join(md(steady["run_id"].values[i]) for i in runs)
    return Plan(len(names), lambda axes: F.fig13_microstructure(steady, runs=runs, ax=axes),
                f"runs {ids}", ncols=4)


def _plan_fig13polar(steady, infos):
    names = [n for n in F.POLAR if n in steady and "theta" in steady[n].dims]
    if not names:
        return Skip("steady.nc has no contact or stress densities ("
                    + ", ".join(F.POLAR) + " on dimensions run, theta)")
    runs = _micro_runs(steady, names)
    names = F.polar_variables(steady, runs)
    if not runs or not names:
        return Skip("the contact and stress densities are NaN or zero in every run")
    ids = ", ".join(md(steady["run_id"].values[i]) for i in runs)
    return Plan(len(names), lambda axes: F.fig13_polar(steady, runs=runs, ax=axes),
                f"runs {ids}; theta from the flow direction x, counter-clockwise; the bins "
                "on [0, π) mirrored onto [π, 2π) (a pair direction and its reverse are the "
                "same); for a signed stress density the dashed circle is zero and the curve "
                "lies inside it where the density is negative", ncols=2, projection="polar")


def _most_common(values: Sequence) -> object:
    values = list(values)
    return max(dict.fromkeys(values), key=values.count)


def _has_profiles(info: RunInfo) -> bool:
    with xr.open_dataset(info.path, engine="netcdf4") as ds:
        return any(n in ds and "y" in ds[n].dims for n in F.PROFILES)


def _plan_profiles(steady, infos):
    with_profiles = [r for r in infos if r.done and _has_profiles(r)]
    if not with_profiles:
        return Skip("no run dataset has gap profiles (" + ", ".join(F.PROFILES)
                    + " on dimension y)")
    wet = [r for r in with_profiles if r.wet]
    notes = []
    chosen = wet
    # one cell and one model, as the I_v figures: the variant with every term on, else the
    # most common one; the most common series and roughness
    for key in ("variant", "series", "roughness"):
        values = [r.labels.get(key, "") for r in chosen]
        if len(set(map(str, values))) > 1:
            best = ("all" if key == "variant" and "all" in values else _most_common(values))
            chosen = [r for r in chosen if r.labels.get(key, "") == best]
            notes.append(f"{key} = {md(best)}")
    chosen.sort(key=lambda r: r.viscous_number)
    if len(chosen) > MAX_MICRO_RUNS:
        keep = np.unique(np.round(np.linspace(0, len(chosen) - 1, MAX_MICRO_RUNS)).astype(int))
        chosen = [chosen[k] for k in keep]
    runs = [(rf"$I_v$ = {r.viscous_number:.3g} ({r.run_id})", r) for r in chosen]
    dry = [r for r in with_profiles if not r.wet]
    if dry:  # the dry run of the smallest steady inertial number, as a reference profile
        inertial = dict(zip(steady["run_id"].values.tolist(),
                            np.asarray(steady["I"].values, dtype=float).tolist())
                        ) if "I" in steady and "run_id" in steady.coords else {}
        ref = min(dry, key=lambda r: np.nan_to_num(inertial.get(r.run_id, np.inf), nan=np.inf))
        runs.append((f"dry ({ref.run_id})", ref))
    loaded = [(label, r.load()) for label, r in runs]
    names = F.profile_variables(loaded)
    if not names:
        return Skip("the gap profiles are NaN (or zero) in every run")
    ids = ", ".join(f"{md(r.run_id)} ({'dry' if not r.wet else f'I_v = {r.viscous_number:.3g}'})"
                    for _, r in runs)
    caption = (f"runs {ids}" + (f" ({'; '.join(notes)})" if notes else "")
               + "; averages over each run's steady window in bins of y/H from the bottom "
               "plate (y = 0) to the top plate (y = H); stresses over the imposed pressure P")
    return Plan(len(names), lambda axes: F.profiles(loaded, ax=axes), caption, ncols=3)


def _network_files(out_dir: Path, run_id: str) -> list[Path]:
    """DIR/snapshots/<run_id>/network_*.vtu in the order of the numbers in their names."""
    def key(p: Path):
        return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]

    return sorted(RunPaths(out_dir, run_id).vtk.glob("network_*.vtu"), key=key)


def _plan_network(steady, infos, out_dir: Path):
    with_files = [r for r in infos if r.done and _network_files(out_dir, r.run_id)]
    if not with_files:
        return Skip("no force-network snapshot (DIR/snapshots/<run_id>/network_*.vtu)")
    candidates = [r for r in with_files if r.wet] or with_files
    run = max(candidates, key=lambda r: r.viscous_number)
    path = _network_files(out_dir, run.run_id)[-1]
    try:  # another module's reader on a file of another module's writer
        net = vtk.read_network(path)
    except Exception as exc:  # noqa: BLE001 - one unreadable snapshot must not stop the report
        return Skip(f"{md(path.relative_to(out_dir))} could not be read "
                    f"({type(exc).__name__}: {md(exc)})")
    return Plan(1, lambda axes: network.force_network(axes[0], net, slab=NETWORK_SLAB),
                f"run {md(run.run_id)} ({md(run.name())}, I_v = {run.viscous_number:.3g}), "
                f"{md(path.relative_to(out_dir))}; interactions whose midpoint is in the central "
                f"{NETWORK_SLAB:.0%} of the z period, line width proportional to |force|")


# -- rendering -------------------------------------------------------------------------
def _render(name: str, plan: Plan, report_dir: Path, formats: Sequence[str]) -> list[Path]:
    """The figure of `plan` in each format: one column (3.4 in) wide for one panel, the
    page width (7 in) for several, lettered (a), (b), ...; no title (the caption in
    report.md has it); STYLE."""
    with matplotlib.rc_context(STYLE):
        return _render_styled(name, plan, report_dir, formats)


def _render_styled(name, plan, report_dir, formats) -> list[Path]:
    ncols = min(plan.ncols or plan.panels, plan.panels)
    nrows = -(-plan.panels // ncols)
    width = F.figure_width(plan.panels)
    height = F.panel_height(width, ncols, polar=plan.projection == "polar") * nrows
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    kw = {"projection": plan.projection} if plan.projection else None
    axes = list(fig.subplots(nrows, ncols, squeeze=False, subplot_kw=kw).ravel())
    for extra in axes[plan.panels:]:
        fig.delaxes(extra)
    plan.draw(axes[: plan.panels])
    F.panel_letters(axes[: plan.panels])
    # a legend below the panels takes its height from the figure: add it, so that the
    # panels keep their size however many entries the legend has
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    extra = sum(leg.get_window_extent(renderer).height for leg in fig.legends) / fig.dpi
    if extra:
        fig.set_size_inches(fig.get_figwidth(), fig.get_figheight() + extra)
    written = []
    for fmt in formats:
        path = report_dir / f"{name}.{fmt}"
        with files.atomic_file(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=DPI)
        written.append(path)
    return written


def _fmt(value: float, err: float | None = None) -> str:
    return pm(float(value), None if err is None else float(err))


def _deviation(value: float, reference: float) -> str:
    if not (np.isfinite(value) and np.isfinite(reference)) or reference == 0:
        return "n/a"
    return f"{100.0 * (value - reference) / reference:+.1f}"


DRY_TABLE_NOTE = (
    f"Dry runs have no viscous number and are not compared with the law at I_v = 0 (their "
    f"Boyer columns read 'dry'): the law's I_v → 0 limit, mu1 = {MU1} and phi_m = {PHI_M}, "
    "is the quasi-static one, which a dry run approaches only as its inertial number I → 0.")


BULK_TABLE_NOTE = (
    "I_v_bulk is the viscous number of the central band (y/H in [0.2, 0.8] by default, the "
    "band of phi_bulk): eta times the slope of the steady velocity profile there over the "
    "imposed P, error from the slope's (suspsim/analysis/bulk.py); the bulk columns compare "
    "mu and phi_bulk with the law at it.")
BULK_NOTE = (
    "Figures 9 to 12, the reference comparison and the fit are at the bulk values "
    "(`--bulk`): I_v is I_v_bulk, phi is phi_bulk (both of the central band; mu is uniform "
    "across the gap and stays the boundary one); runs without profiles keep their nominal "
    "I_v.")


def steady_table(steady: xr.Dataset) -> str:
    """Markdown table, one row per run: labels, I_v, mu and phi with standard errors, the
    Boyer law at the run's I_v and the deviations from it in % (not for dry runs, which
    have no I_v: see DRY_TABLE_NOTE). phi is the whole cell's, with its loose layers at the
    plates; phi_bulk, of the central band, is the fairer comparison with a law for
    unbounded flow. The last columns compare mu and phi_bulk with the law at the bulk
    viscous number I_v_bulk (the central band's shear rate: collect.with_bulk)."""
    iv, iv_err = F.viscous_number(steady)
    mu, mu_err = F.steady_values(steady, "mu")
    phi, phi_err = F.steady_values(steady, "phi")
    bulk, bulk_err = (F.steady_values(steady, "phi_bulk") if "phi_bulk" in steady
                      else (np.full_like(phi, np.nan), np.full_like(phi, np.nan)))
    steady = collect.with_bulk(steady)
    iv_bulk, iv_bulk_err = F.steady_values(steady, "I_v_bulk")
    dry = F.dry_runs(steady)
    mu_b = boyer_mu(np.where(np.isfinite(iv) & (iv >= 0), iv, 0.0))
    phi_b = boyer_phi(np.where(np.isfinite(iv) & (iv >= 0), iv, 0.0))
    at_bulk = np.isfinite(iv_bulk) & (iv_bulk >= 0)
    mu_bb = boyer_mu(np.where(at_bulk, iv_bulk, 0.0))
    phi_bb = boyer_phi(np.where(at_bulk, iv_bulk, 0.0))
    header = ["task", "run_id", "series", "variant", "eps_r", "I_v (nominal)", "I_v",
              "mu", "phi", "phi_bulk", "mu Boyer", "phi Boyer", "Δmu [%]", "Δphi [%]",
              "Δphi_bulk [%]", "I_v_bulk", "Δmu bulk [%]", "Δphi_bulk bulk [%]", "status"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def coord(name, i, default=""):
        return steady[name].values[i] if name in steady.coords else default

    for i in range(steady.sizes["run"]):
        row = [md(coord("task", i)), md(coord("run_id", i)), md(coord("series", i)),
               md(coord("variant", i)), f"{float(coord('roughness', i, np.nan)):g}"]
        if dry[i]:
            row += ["dry", "dry", _fmt(mu[i], mu_err[i]), _fmt(phi[i], phi_err[i]),
                    _fmt(bulk[i], bulk_err[i]), "dry", "dry", "n/a", "n/a", "n/a", "dry",
                    "n/a", "n/a"]
        else:
            valid = np.isfinite(iv[i])
            row += [f"{float(coord('I_v', i, np.nan)):.4g}", _fmt(iv[i], iv_err[i]),
                    _fmt(mu[i], mu_err[i]), _fmt(phi[i], phi_err[i]),
                    _fmt(bulk[i], bulk_err[i]),
                    _fmt(mu_b[i]) if valid else "n/a", _fmt(phi_b[i]) if valid else "n/a",
                    _deviation(mu[i], mu_b[i]) if valid else "n/a",
                    _deviation(phi[i], phi_b[i]) if valid else "n/a",
                    _deviation(bulk[i], phi_b[i]) if valid else "n/a",
                    _fmt(iv_bulk[i], iv_bulk_err[i]),
                    _deviation(mu[i], mu_bb[i]) if at_bulk[i] else "n/a",
                    _deviation(bulk[i], phi_bb[i]) if at_bulk[i] else "n/a"]
        row.append(md(coord("status", i, "done")))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def figure_files(report_dir: Path) -> list[Path]:
    """The files of DIR/report that are figures of this module (<name>.<format> with a
    name of FIGURES and a format of FORMATS), in the order of FIGURES then FORMATS."""
    return [p for name in FIGURES for fmt in FORMATS
            if (p := Path(report_dir) / f"{name}.{fmt}").is_file()]


def _date(path: Path) -> str:
    stamp = _dt.datetime.fromtimestamp(path.stat().st_mtime, _dt.UTC)
    return stamp.strftime("%Y-%m-%d %H:%M UTC")


def _markdown(steady: xr.Dataset, outcomes: list[Outcome], infos: list[RunInfo],
              formats: Sequence[str], others: Sequence[Path], log_iv: bool,
              reference: overlay.Reference | None = None, fit_unsteady: bool = False,
              bulk: bool = False) -> str:
    title = steady.attrs.get("campaign", "") or "campaign"
    not_done = [r for r in infos if not r.done]
    written = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    intro = (f"{steady.sizes['run']} finished runs from `steady.nc`; suspsim "
             f"{provenance.suspsim_version()}, written {written}. What the paper found is summarised "
             "in the repository's docs/model.md (section 7, the targets); the black lines are "
             f"the Boyer et al. (2011) law (mu1 = {MU1}, mu2 = {MU2}, I0 = {I0}, "
             f"phi_m = {PHI_M}). I_v axes are {'logarithmic' if log_iv else 'linear'}."
             + (" " + BULK_NOTE if bulk else ""))
    out = [f"# Report: {md(title)}", "", intro, ""]
    if not_done:
        out += [f"{len(not_done)} run(s) in `runs/` did not finish and are not shown: "
                + ", ".join(f"{md(r.run_id)} ({md(r.attrs.get('status', '?'))})"
                            for r in not_done), ""]
    drawn = [o for o in outcomes if o.files]
    out += ["## Figures", ""]
    out += ["The figures written by this invocation of `suspsim report`"
            + ("." if drawn else ": none."), ""]
    image = next((f for f in ("png", "svg") if f in formats), None)
    for o in drawn:
        out += [f"### {TITLES[o.name]}", ""]
        if image:
            out += [f"![{TITLES[o.name]}]({o.name}.{image})", ""]
        links = ", ".join(f"[{p.suffix[1:].upper()}]({p.name})" for p in o.files)
        out += [f"{o.caption}. Files: {links}.", ""]
    skipped = [o for o in outcomes if o.reason]
    if skipped:
        out += ["## Skipped figures", ""]
        out += [f"- {TITLES[o.name].split(':')[0]} skipped: {o.reason}" for o in skipped]
        out += [""]
    if others:
        out += ["## Other figures in this folder", "",
                ("Written by earlier invocations, not by this one (another selection of "
                 "figures or formats, or data that no longer supports them): they may show "
                 "older results. Nothing is deleted; remove them by hand if they mislead."), ""]
        out += [f"- [{p.name}]({p.name}) ({TITLES[p.stem].split(':')[0]}), {_date(p)}"
                for p in others]
        out += [""]
    note = ("Standard errors from each series' statistical inefficiency g over the steady "
            "window, sqrt(var g / n), as in the datasets; I_v is the measured steady value (the "
            "nominal one where there is none); the Boyer law is evaluated at it. "
            + DRY_TABLE_NOTE + " " + BULK_TABLE_NOTE)
    out += ["## Steady state", "", note, "", steady_table(steady), ""]
    shown = collect.at_bulk(steady) if bulk else steady
    if reference is not None:
        names = ", ".join(md(v) for v in reference.variants if v)
        plural = "s" if len(reference.variants) > 1 else ""
        what = f"{md(reference.source)} (campaign {md(reference.campaign)}" + (
            f", variant{plural} {names}" if names else "") + (
            f", commit {md(reference.commit[:12])}" if reference.commit else "") + ")"
        if reference.by_name:
            what += ", each variant beside this campaign's runs of the same name"
        out += ["## Reference results", "",
                (f"Drawn as grey squares in figures 9 to 12: {what}, averaged over its seeds "
                 "at each I_v; a point's error is the larger of the runs' largest standard "
                 "error and half the spread of the seeds. This campaign's runs are averaged "
                 "the same way per variant, series and roughness (the number of runs in "
                 "brackets); Δ is this campaign minus the reference, with the combined "
                 "error in σ." + (" At the bulk values (`--bulk`): I_v_bulk and phi_bulk "
                                  "on both sides." if bulk else "")), "",
                overlay.table(reference, shown), ""]
    fits = fit_campaign(shown, unsteady=fit_unsteady)
    if fits:
        unsteady = F.unsteady_runs(steady)
        left_out = ([] if fit_unsteady or "run_id" not in steady.coords
                    else [md(r) for r in steady["run_id"].values[unsteady]])
        which = ("Runs of status `unsteady` take part (`--fit-unsteady`)." if fit_unsteady
                 else "Runs of status `unsteady` are left out"
                 + (f" ({len(left_out)}: {', '.join(left_out)}); `--fit-unsteady` takes "
                    "them in." if left_out else "."))
        out += ["## The constitutive law fitted to this campaign", "",
                ("Boyer et al.'s forms mu(I_v) = mu1 + (mu2 − mu1)/(1 + I0/I_v) + I_v + "
                 "(5/2) phi_m I_v^½ and phi(I_v) = phi_m/(1 + I_v^½), fitted together by "
                 "least squares weighted by the runs' standard errors ("
                 + ("at the bulk values, I_v_bulk and phi_bulk (`--bulk`)" if bulk else
                    "phi: phi_contact") + "); dry runs enter as I_v = 0. Also in steady.nc's "
                 "attributes (fit_*, at the values its fit_basis says). " + which),
                ""]
        for variant, fit in fits.items():
            if variant:
                out += [f"### {md(variant)}", ""]
            out += [fit_table(fit), "",
                    f"Runs fitted ({len(fit.runs)}): {', '.join(map(md, fit.runs)) or 'none'}.",
                    ""]
    return "\n".join(out)


def _check(values: Sequence[str], allowed: Sequence[str], what: str) -> list[str]:
    """The values without repeats; ValueError naming the bad ones and the allowed ones."""
    values = list(values)
    bad = [v for v in values if v not in allowed]
    if bad or not values:
        raise ValueError(f"{what}: {', '.join(map(repr, bad)) or 'nothing given'} not in "
                         f"the allowed values {', '.join(allowed)}")
    return list(dict.fromkeys(values))


def _make_folder(folder: Path) -> None:
    """Make `folder` (and its parents); files.WriteError naming it when it cannot be made (a
    read-only results folder), not an error of reading."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise files.WriteError(folder, exc) from exc


def build_report(out_dir: Path, figures: Sequence[str] | None = None,
                 formats: Sequence[str] = ("png", "pdf"), log_iv: bool = False,
                 log: Callable[[str], None] | None = None, reference: Path | None = None,
                 reference_variant: str | None = None, fit_unsteady: bool = False,
                 output: Path | None = None, bulk: bool = False) -> Path:
    """Render the figures the results support into DIR/report/<name>.<format> and write
    DIR/report/report.md and report.html (the same page, figures inline); returns the
    path of report.md. output: the folder to write them into instead of DIR/report (a
    read-only DIR: nothing is then written into DIR; a steady.nc that must be collected
    again goes to output/steady.nc).

    figures: names from FIGURES (default all); formats: from FORMATS; log_iv: logarithmic
    I_v axes (figures 9 to 12); reference: another campaign's steady.nc whose points are
    drawn beside this one's in figures 9 to 12 and compared in a table, of the variant
    reference_variant (overlay.load_reference); fit_unsteady: the law is fitted to the
    runs of status 'unsteady' too (default: to the others only); bulk: figures 9 to 12,
    the reference comparison and the fit at the bulk values (collect.at_bulk: I_v_bulk,
    phi_bulk) instead of the nominal ones. Deletes nothing: figure files of earlier
    invocations are listed on the page apart from this invocation's. Raises
    FileNotFoundError when DIR holds no results and ValueError for an unknown name or an
    unusable reference."""
    out_dir = Path(out_dir)
    names = _check(FIGURES if figures is None else figures, FIGURES, "figures")
    formats = _check(formats, FORMATS, "formats")
    log = log or (lambda msg: None)
    infos = run_infos(out_dir)
    report_dir = out_dir / "report" if output is None else Path(output)
    if output is not None:  # first: a steady.nc collected again goes there too
        _make_folder(report_dir)
    steady = load_steady(out_dir, infos,
                         None if output is None else report_dir / steady_path(out_dir).name)
    ref = None
    if reference is not None:
        variants = [str(v) for v in np.unique(steady["variant"].values)] if (
            "variant" in steady.coords) else []
        ref = overlay.load_reference(reference, reference_variant, variants, bulk=bulk)
    _make_folder(report_dir)
    planners = {"fig7": _plan_fig7, "fig8": _plan_fig8,
                "fig9": lambda s, i: _plan_fig9(s, i, log_iv, ref),
                "fig10": lambda s, i: _plan_fig10(s, i, log_iv, ref),
                "fig11": lambda s, i: _plan_fig11(s, i, log_iv, ref),
                "fig12": lambda s, i: _plan_fig12(s, i, log_iv, ref),
                "fig13": _plan_fig13, "fig13polar": _plan_fig13polar,
                "profiles": _plan_profiles,
                "network": lambda s, i: _plan_network(s, i, out_dir)}
    shown = collect.at_bulk(steady) if bulk else steady  # what figures 9 to 12 draw
    outcomes = []
    for name in names:
        plan = planners[name](shown, infos)
        try:
            if isinstance(plan, Skip):
                raise F.NotEnoughData(plan.reason)
            outcome = Outcome(name, _render(name, plan, report_dir, formats), plan.caption)
            log(f"{name}: {', '.join(p.name for p in outcome.files)}")
        except F.NotEnoughData as exc:
            outcome = Outcome(name, reason=str(exc))
            log(f"{name} skipped: {exc}")
        outcomes.append(outcome)
    written = {p for o in outcomes for p in o.files}
    others = [p for p in figure_files(report_dir) if p not in written]
    text = _markdown(steady, outcomes, infos, formats, others, log_iv, ref, fit_unsteady,
                     bulk)
    path = report_dir / "report.md"
    with files.atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    with files.atomic_file(report_dir / "report.html") as tmp:
        tmp.write_text(html.markdown_to_html(text, title=f"Report: "
                                             f"{steady.attrs.get('campaign', '') or 'campaign'}"),
                       encoding="utf-8")
    return path
