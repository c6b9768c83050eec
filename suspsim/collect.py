"""Collection of a campaign's finished runs into one dataset on dimension `run`.

Which runs: `collect(DIR)` takes every finished run in DIR/runs (and warns when they come
from several campaigns, or some from none); `collect(DIR, "NAME")` only those whose
dataset attribute `campaign` is NAME; `collect(DIR, campaign)` with a loaded Campaign
exactly the runs of its expansion (by run id; warns about those it does not find or that
have not finished, and about the runs in DIR it does not expand to). Warnings go through
the `warnings` module as CollectWarning (the command line prints them).

Kept apart from the simulator: importing it (as the report does) imports neither the
engine nor numba.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from . import files, io, provenance, schema
from .analysis import bulk
from .analysis.fit import fit_attributes, fit_campaign
from .campaign_file import Campaign
from .config import RunConfig
from .layout import runs_dir, steady_path
from .schema import MICRO_PROFILES, PROFILE_ERRORS, PROFILES, STRESS_SIGN_CONVENTION

COORDINATES = tuple(c.name for c in schema.STEADY_COORDS)
FINISHED = ("done", "unsteady")  # runs that ended with samples to average


class CollectWarning(UserWarning):
    """Runs were left out, missing or mixed from several campaigns."""


def _warn(message: str) -> None:
    warnings.warn(message, CollectWarning, stacklevel=3)


def _short(ids: list[str], limit: int = 8) -> str:
    shown = ", ".join(ids[:limit])
    return shown + (f" and {len(ids) - limit} more" if len(ids) > limit else "")


def _runs(n: int) -> str:
    return f"{n} run" + ("" if n == 1 else "s")


def _read_all(out_dir: Path) -> list[xr.Dataset]:
    """The run datasets of DIR/runs; one that cannot be read, or that is not the run its
    file name says (io.check_run_dataset), is named in a warning and skipped."""
    runs = []
    for path in sorted(runs_dir(out_dir).glob("*.nc")):
        try:
            ds = io.read_run(path)
            io.check_run_dataset(ds.attrs, path)
            RunConfig.model_validate_json(ds.attrs["config"])
        except (KeyError, ValueError) as exc:  # no configuration, or one this version lacks
            what = (f"{exc.error_count()} unknown or invalid configuration field(s), e.g. "
                    f"{'.'.join(map(str, exc.errors()[0]['loc']))}"
                    if hasattr(exc, "errors") else f"no configuration ({exc})")
            _warn(f"{path}: its configuration cannot be read by this suspsim ({what}: "
                  "written by another version?): skipped")
            continue
        except files.ForeignFile as exc:
            _warn(f"{exc}: skipped (`suspsim run` moves it aside and recomputes the run)")
            continue
        except files.CorruptFile as exc:
            _warn(f"{exc}: skipped")
            continue
        except PermissionError:
            _warn(f"{files.not_permitted(path)}, skipped")
            continue
        runs.append(ds)
    return runs


def select_runs(out_dir: Path, campaign: str | Campaign | None = None,
                elsewhere: frozenset[str] = frozenset()) -> list[tuple[xr.Dataset, dict, int]]:
    """The finished runs to collect, as (dataset, labels, task), in task order (by
    campaign, then task, when several campaigns are merged); warns as the module says.
    elsewhere: run ids collected from other files (collect's include), not missing and
    not expected in DIR. Raises FileNotFoundError when none is left and elsewhere is
    empty."""
    out_dir = Path(out_dir)
    runs = _read_all(out_dir)
    where = runs_dir(out_dir)
    if isinstance(campaign, Campaign):
        planned = {p.config.run_id: (task, p.labels) for task, p in
                   enumerate(campaign.expand())}
        found = {str(ds.attrs.get("run_id")): ds for ds in runs}
        missing = [rid for rid in planned if rid not in found and rid not in elsewhere]
        unfinished = [rid for rid in planned if rid in found
                      and found[rid].attrs.get("status") not in FINISHED]
        orphans = [rid for rid in found if rid not in planned]
        if missing:
            tasks = ", ".join(str(planned[r][0]) for r in missing[:8])
            _warn(f"{len(missing)} of the {len(planned)} runs of campaign {campaign.name} "
                  f"are not in {where} (tasks {tasks}{' ...' if len(missing) > 8 else ''}; "
                  f"run ids {_short(missing)})")
        if unfinished:
            _warn(f"{_runs(len(unfinished))} of campaign {campaign.name} did not finish "
                  f"(failed): {_short(unfinished)}; left out")
        if orphans:
            _warn(f"{_runs(len(orphans))} in {where} outside the expansion of the campaign "
                  f"file {campaign.name} (another campaign, or an edited file): "
                  f"{_short(orphans)}; left out")
        rows = [(found[rid], labels, task) for rid, (task, labels) in planned.items()
                if rid in found and found[rid].attrs.get("status") in FINISHED]
        if not rows and not elsewhere:
            raise FileNotFoundError(f"no finished run of campaign {campaign.name} in {where}")
        return rows
    finished = [ds for ds in runs if ds.attrs.get("status") in FINISHED]
    if isinstance(campaign, str):
        finished = [ds for ds in finished if str(ds.attrs.get("campaign", "")) == campaign]
        if not finished and not elsewhere:
            names = sorted({str(ds.attrs.get("campaign", "")) for ds in runs} - {""})
            raise FileNotFoundError(
                f"no finished run of campaign {campaign} in {where} (campaigns there: "
                f"{', '.join(names) or 'none'})")
    elif finished:
        names = sorted({str(ds.attrs.get("campaign", "")) for ds in finished})
        named = [n for n in names if n]
        orphans = [str(ds.attrs.get("run_id")) for ds in finished
                   if not ds.attrs.get("campaign")]
        if len(named) > 1:
            _warn(f"{where} holds runs of {len(named)} campaigns ({', '.join(named)}): "
                  "collected together, with a coordinate campaign; give --campaign NAME or "
                  "the campaign file to collect one")
        if orphans:
            _warn(f"{_runs(len(orphans))} in {where} of no campaign (attribute campaign "
                  f"empty): {_short(orphans)}")
    if not finished and not elsewhere:
        raise FileNotFoundError(f"no finished run in {where}")
    _warn_reused_tasks(finished, where)
    rows = [(ds, json.loads(ds.attrs.get("labels", "{}") or "{}"),
             int(ds.attrs.get("task", -1))) for ds in finished]
    rows.sort(key=lambda r: (str(r[0].attrs.get("campaign", "")), r[2]))
    return rows


def _warn_reused_tasks(runs: list[xr.Dataset], where: Path) -> None:
    """Warn, per campaign, when runs of one campaign name carry the same task number under
    different run ids: a campaign never numbers two of its runs alike, so these are the
    runs of an earlier version of its file (edited since: another value, another base)
    beside those of the current one, collected together; the campaign file selects the
    current ones (`collect FILE`)."""
    ids: dict[tuple[str, int], list[str]] = {}
    for ds in runs:
        name, task = str(ds.attrs.get("campaign", "")), int(ds.attrs.get("task", -1))
        if name and task >= 0:  # runs of no campaign have no numbering to compare
            ids.setdefault((name, task), []).append(str(ds.attrs.get("run_id")))
    shared: dict[str, list[str]] = {}
    for (name, task), run_ids in sorted(ids.items()):
        if len(set(run_ids)) > 1:
            shared.setdefault(name, []).append(f"task {task}: {', '.join(sorted(run_ids))}")
    for name, clashes in shared.items():
        listed = "; ".join(clashes[:8]) + (f"; and {len(clashes) - 8} more tasks"
                                           if len(clashes) > 8 else "")
        _warn(f"{where}: runs of campaign {name} share task numbers under different run "
              f"ids ({listed}): its campaign file was probably edited after the older of "
              "them ran, and both versions' runs are collected together; `suspsim collect "
              "FILE` (the campaign file) takes the current file's runs only")


CLOCK_SLACK = 60.0  # s: a steady.nc modified further in the future is not trusted


def stale(path: Path, newest_run: float) -> bool:
    """Whether the collected dataset at `path` must be made again: missing, older than
    the newest finished run (its mtime `newest_run`) or than the campaign file or an
    included file it was collected from (an edited file: a renamed variant, a changed
    include), or modified in the future (a wrong clock: its age says nothing; warned)."""
    if not path.exists():
        return True
    mtime = path.stat().st_mtime
    if mtime > time.time() + CLOCK_SLACK:
        _warn(f"{path} was modified in the future ({mtime - time.time():.0f} s ahead of this "
              "clock): its age says nothing, collected again")
        return True
    return mtime < max([newest_run, *_sources_mtimes(path)])


def _sources_mtimes(path: Path) -> list[float]:
    """Modification times of the files a collected dataset was made from and that still
    exist: its campaign file (attribute collected_as) and its included files."""
    try:
        how = _how_collected(path)
    except (OSError, ValueError):
        return []  # unreadable: collect_again says so and collects the whole folder
    sources = [how["campaign_file"], *how["included"]]
    return [Path(p).stat().st_mtime for p in sources if p and Path(p).is_file()]


def _how_collected(path: Path) -> dict:
    """How the collected dataset at `path` was made, from its attributes: campaign (name,
    or ""), campaign_file ("" when none), included (paths), fit_bulk, fit_unsteady;
    OSError or ValueError when it cannot be read."""
    with xr.open_dataset(path, engine="netcdf4") as ds:
        how = json.loads(ds.attrs.get("collected_as", "{}") or "{}")
        return {"campaign": how.get("campaign") or "",
                "campaign_file": str(how.get("campaign_file") or ""),
                "included": json.loads(ds.attrs.get("included", "[]") or "[]"),
                "fit_bulk": ds.attrs.get("fit_basis") == "bulk",
                "fit_unsteady": bool(int(ds.attrs.get("fit_with_unsteady", 0)))}


def collect_again(out_dir: Path, output: Path | None = None) -> xr.Dataset:
    """Collect DIR/steady.nc again the way it was made (collected_as: the campaign file
    or name it was restricted to, and its includes; its fit's basis and whether it took
    the unsteady runs), saying what cannot be done again (a
    campaign file or an include that is gone); written to `output` instead of
    DIR/steady.nc when given (a read-only DIR)."""
    out_dir = Path(out_dir)
    path = steady_path(out_dir)
    how = {"campaign": "", "campaign_file": "", "included": [], "fit_bulk": False,
           "fit_unsteady": False}
    if path.exists():
        try:
            how = _how_collected(path)
        except (OSError, ValueError) as exc:
            _warn(f"{path} cannot be read ({exc}): the whole folder is collected again")
    selection: str | Campaign | None = how["campaign"] or None
    source, included = how["campaign_file"], how["included"]
    if source:
        from .campaign_file import load_campaign
        from .config import ConfigError

        try:
            selection = load_campaign(source)
        except ConfigError as exc:
            _warn(f"{path} was collected from the campaign file {source}, which cannot be "
                  f"read now ({exc}): its runs are selected by campaign name instead")
            source = ""
    gone = [p for p in included if not Path(p).is_file()]
    if gone:
        _warn(f"{path} included {', '.join(gone)}, which {'is' if len(gone) == 1 else 'are'}"
              " gone: their runs are left out now")
    return collect(out_dir, selection, [p for p in included if p not in gone], source=source,
                   output=output, fit_bulk=how["fit_bulk"], fit_unsteady=how["fit_unsteady"])


def collect(out_dir: Path, campaign: str | Campaign | None = None,
            include: Sequence[Path] = (), fit_unsteady: bool = False,
            output: Path | None = None, source: str = "",
            fit_bulk: bool = False) -> xr.Dataset:
    """Merge the finished runs' steady-state results into one dataset on dimension `run`
    (indexed by the run ids; which runs: see the module docstring), with coordinates for
    what the campaign varies (I_v: the nominal value; the measured one is I_v_measured;
    any sweep label under its field path; campaign when several are merged) and each
    run's status ('unsteady' runs are kept, marked: their averages are over a window that
    is too short or still drifting), the steady-window microstructure on (run, theta) and
    gap profiles on (run, y); written to DIR/steady.nc atomically.

    include: collected datasets (steady.nc files) made elsewhere, say on another machine
    or from an earlier copy of DIR, whose runs are added to those of DIR: a run in both is
    taken from DIR, and the campaign selection applies to them too (with a campaign file,
    its labels and task numbers). The fit is made again over all the runs, the unsteady
    ones only with fit_unsteady. output: where to write it instead of DIR/steady.nc
    (files.WriteError if it cannot be written). source: the campaign file `campaign` was read
    from, recorded (attribute collected_as, with the campaign name) so that collect_again
    selects the same runs. fit_bulk: the law is fitted at the bulk values (I_v_bulk,
    phi_bulk: at_bulk) instead of the nominal ones (attribute fit_basis says which)."""
    out_dir = Path(out_dir)
    included = [_read_collected(Path(p)) for p in include]
    elsewhere = frozenset(str(r) for ds in included for r in ds.run.values)
    rows = select_runs(out_dir, campaign, elsewhere)
    parts = [_from_runs(rows)] if rows else []
    sources = [str(runs_dir(out_dir))] if rows else []
    have = {str(r) for part in parts for r in part.run.values}
    for path, ds in zip(include, included):
        part = _select_included(ds, campaign, have, Path(path))
        if part.sizes["run"]:
            parts.append(part)
            sources.append(str(path))
            have |= {str(r) for r in part.run.values}
    if not parts:
        raise FileNotFoundError(f"no finished run in {runs_dir(out_dir)} or in "
                                f"{', '.join(map(str, include))}")
    _check_same_bins(parts, sources)
    try:  # join "exact": the microstructure and profile bins are the same (checked above)
        out = parts[0] if len(parts) == 1 else xr.concat(
            parts, "run", join="exact", fill_value=np.nan, data_vars="all",
            coords="different", compat="equals", combine_attrs="drop")
    except ValueError as exc:
        raise ValueError(f"the included datasets cannot be merged with the runs of "
                         f"{sources[0]}: {exc}") from None
    order = sorted(range(out.sizes["run"]),
                   key=lambda k: (str(out.campaign.values[k]), int(out.task.values[k])))
    out = out.isel(run=order)
    names_seen = sorted({str(c) for c in out.campaign.values})
    if len(names_seen) == 1:
        out = out.drop_vars("campaign")
    prov = provenance.provenance()
    label = ", ".join(n for n in names_seen if n) or "(no campaign)"
    out.attrs = io.cf_attributes(f"suspsim steady states of campaign {label}", prov)
    out.attrs.update(prov)
    first = rows[0][0].attrs if rows else included[0].attrs
    out.attrs.update(campaign=", ".join(n for n in names_seen if n),
                     stress_sign_convention=str(first.get(
                         "stress_sign_convention", STRESS_SIGN_CONVENTION)),
                     n_runs=out.sizes["run"])
    if include:  # for the report, which collects again when a run finishes later, maybe
        # from another working directory: the paths resolved
        out.attrs["included"] = json.dumps([str(Path(p).resolve()) for p in include])
    # a campaign file is recorded when its path is known (source); without it the
    # selection cannot be made again (collect_again takes the whole folder)
    name = campaign if isinstance(campaign, str) else (
        campaign.name if isinstance(campaign, Campaign) and source else "")
    out.attrs["collected_as"] = json.dumps(
        {"campaign": name or "", "campaign_file": str(Path(source).resolve()) if source
         else ""})
    # the constitutive law fitted to the campaign, per model (variant), beside Boyer's
    fitted = at_bulk(out) if fit_bulk else out
    out.attrs.update(fit_attributes(fit_campaign(fitted, unsteady=fit_unsteady)),
                     fit_with_unsteady=int(fit_unsteady),
                     fit_basis="bulk" if fit_bulk else "nominal")
    io.write_atomic(out, steady_path(out_dir) if output is None else Path(output))
    return out


def _from_runs(rows: list[tuple[xr.Dataset, dict, int]]) -> xr.Dataset:
    """The selected runs as one dataset on `run`, with a coordinate campaign (collect drops
    it when all runs share one) and no attributes."""
    coords: dict[str, list] = {k: [] for k in COORDINATES}
    extra: dict[str, list] = {}  # sweep labels
    campaigns: list[str] = []
    configs: list[str] = []
    data: dict[str, list] = {}
    names = sorted({v[: -len("_steady")] for ds, _, _ in rows for v in ds.data_vars
                    if v.endswith("_steady")})
    for k, (ds, labels, task) in enumerate(rows):
        a = ds.attrs
        cfg = RunConfig.model_validate_json(a["config"])
        pressure, eta = float(a["pressure"]), float(a["viscosity"])
        rate = float(a["imposed_shear_rate"])
        values = {
            "run": str(a["run_id"]), "run_id": str(a["run_id"]), "task": task,
            "status": str(a["status"]), "I_v": float(labels.get("I_v", eta * rate / pressure)),
            "pressure": pressure, "viscosity": eta, "shear_rate": rate,
            "roughness": cfg.material.roughness, "variant": str(labels.get("variant", "")),
            "series": str(labels.get("series", "")), "seed": cfg.seed,
            "wet": int(a.get("wet", eta > 0)),
            "git_commit": str(a.get("git_commit", "")) + ("-dirty" if int(a.get(
                "git_dirty", 0)) else ""),
        }
        for key in COORDINATES:
            coords[key].append(values[key])
        for key, value in labels.items():
            if key not in schema.LABEL_COORDS:
                extra.setdefault(key, [None] * len(rows))[k] = io._netcdf_value(value)
        campaigns.append(str(a.get("campaign", "")))
        for name in names:
            out_name = schema.steady_out_name(name)
            for suffix in ("", "_err", "_n_eff"):
                var = f"{name}_steady{suffix}"
                data.setdefault(out_name + suffix, []).append(
                    float(ds[var]) if var in ds else np.nan)
        for var in ("steady_strain_start", "steady_strain_end"):
            data.setdefault(var, []).append(float(ds[var]) if var in ds else np.nan)
        for var in schema.RUN_COST:
            data.setdefault(var.name, []).append(float(a.get(var.name, np.nan)))
        for name, value in run_bulk(ds).items():
            data.setdefault(name, []).append(value)
        configs.append(str(a["config"]))
    out = xr.Dataset(
        {k: ("run", np.asarray(v), _steady_attrs(k)) for k, v in data.items()},
        coords={k: ("run", np.asarray(v), schema.steady_variable(k).attrs)
                for k, v in coords.items()},
    )
    for key, values in extra.items():
        values = [np.nan if v is None else v for v in values]
        out = out.assign_coords({key: ("run", np.asarray(values),
                                       schema.label_variable(key, ("run",)).attrs)})
    out = out.assign_coords(campaign=("run", np.asarray(campaigns),
                                      schema.CAMPAIGN_COORD.attrs))
    out[schema.RUN_CONFIG.name] = ("run", np.asarray(configs, dtype=object),
                                   schema.RUN_CONFIG.attrs)
    datasets = [ds for ds, _, _ in rows]
    out = out.merge(_binned(datasets, "theta", MICRO_PROFILES))
    return out.merge(_binned(datasets, "y", (*PROFILES, *PROFILE_ERRORS)))


def _check_same_bins(parts: list[xr.Dataset], sources: list[str]) -> None:
    """ValueError naming the files and their bin counts when the parts to merge have
    different microstructure (theta) or profile (y) bins: one steady.nc holds one binning
    (collect the runs of each binning apart, or make them again with the same
    output.microstructure_bins / output.profile_bins)."""
    for dim, field in (("theta", "output.microstructure_bins"), ("y", "output.profile_bins")):
        sizes = {src: part.sizes[dim] for src, part in zip(sources, parts) if dim in part.dims}
        if len(set(sizes.values())) > 1:
            found = "; ".join(f"{src}: {n}" for src, n in sizes.items())
            raise ValueError(f"the included datasets have other {dim} bins than the runs "
                             f"({field}): {found}; one collected dataset holds one binning: "
                             "collect them apart")


def _read_collected(path: Path) -> xr.Dataset:
    """A steady.nc given to collect's include, with a coordinate campaign on `run`."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such collected dataset")
    try:
        ds = xr.load_dataset(path, engine="netcdf4")
    except Exception as exc:  # noqa: BLE001 - truncated, not netCDF, ...: say which file
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        raise ValueError(f"{path}: not a readable collected dataset (steady.nc): "
                         f"{reason}") from None
    if "run" not in ds.dims or "task" not in ds.coords:
        raise FileNotFoundError(f"{path}: not a collected dataset (steady.nc) of suspsim")
    # the campaign of a single-campaign file is its attribute; a file collected before the
    # runs' code and cost were kept: not recorded
    for var, value in ((schema.CAMPAIGN_COORD, str(ds.attrs.get("campaign", ""))),
                       (schema.steady_variable("git_commit"), "")):
        if var.name not in ds.coords:
            ds = ds.assign_coords({var.name: ("run", np.full(ds.sizes["run"], value),
                                              var.attrs)})
    for var in schema.RUN_COST:
        if var.name not in ds:
            ds[var.name] = ("run", np.full(ds.sizes["run"], np.nan), var.attrs)
    if schema.RUN_CONFIG.name not in ds:
        ds[schema.RUN_CONFIG.name] = ("run", np.full(ds.sizes["run"], "", dtype=object),
                                      schema.RUN_CONFIG.attrs)
    return with_bulk(ds)


def _select_included(ds: xr.Dataset, campaign: str | Campaign | None, have: set[str],
                     path: Path) -> xr.Dataset:
    """The runs of an included dataset that collect adds: not already collected, and of
    the selected campaign (a campaign file: by run id, with its task numbers); warns about
    the runs left out for not belonging."""
    ids = [str(r) for r in ds.run.values]
    keep = [r for r in ids if r not in have]
    if isinstance(campaign, Campaign):
        planned = {p.config.run_id: (task, p.labels) for task, p in
                   enumerate(campaign.expand())}
        outside = [r for r in keep if r not in planned]
        keep = [r for r in keep if r in planned]
        if outside:
            _warn(f"{_runs(len(outside))} in {path} outside the expansion of the campaign "
                  f"file {campaign.name}: {_short(outside)}; left out")
        part = ds.sel(run=keep)
        part = part.assign_coords(task=("run", np.asarray([planned[r][0] for r in keep], int),
                                        ds.task.attrs))
        return _relabel(part, {r: planned[r][1] for r in keep})
    if isinstance(campaign, str):
        keep = [r for r in keep if str(ds.campaign.sel(run=r).values) == campaign]
    return ds.sel(run=keep)


def _relabel(part: xr.Dataset, labels: dict[str, dict]) -> xr.Dataset:
    """The runs of `part` (an included dataset's) labelled as the campaign file labels them
    now, `labels` by run id (the run id identifies the run: its configuration), as
    _from_runs labels the folder's runs: variant, series, the nominal I_v and the sweep
    labels. A variant renamed since `part` was collected takes its new name."""
    ids = [str(r) for r in part.run.values]
    if not ids:
        return part
    new = {}
    for key in ("variant", "series"):
        new[key] = [str(labels[r].get(key, "")) for r in ids]
    new["I_v"] = [float(labels[r]["I_v"]) if "I_v" in labels[r] else float(
        part.I_v.sel(run=r)) for r in ids]
    for key in dict.fromkeys(k for r in ids for k in labels[r]):
        if key not in schema.LABEL_COORDS:  # a sweep label
            new[key] = [io._netcdf_value(labels[r][key]) if key in labels[r] else np.nan
                        for r in ids]
    return part.assign_coords({
        key: ("run", np.asarray(values), part[key].attrs if key in part.coords else
              schema.label_variable(key, ("run",)).attrs) for key, values in new.items()})


def _steady_attrs(name: str) -> dict[str, str]:
    try:
        return schema.steady_variable(name).attrs
    except KeyError:  # a series of a newer or older recorder: still collected, unit-less
        return {"units": "1", "long_name": name}


_BINNED = {"theta": "microstructure", "y": "gap profiles"}  # what each binned dimension is


def _binned(rows: list[xr.Dataset], dim: str, names: tuple[str, ...]) -> xr.Dataset:
    """The runs' steady-window variables on dimension `dim` (theta: microstructure, y:
    gap profiles) as (run, dim); NaN rows for runs without them. Empty when no run has
    them. When the runs' bins differ (output.microstructure_bins, output.profile_bins),
    those of the most runs are kept and the others' rows are NaN, with a warning naming
    them."""
    with_dim = [ds for ds in rows if dim in ds.dims]
    if not with_dim:
        return xr.Dataset()
    sizes = [ds.sizes[dim] for ds in with_dim]
    size = max(sorted(set(sizes)), key=sizes.count)  # the most common; the fewest on a tie
    if len(set(sizes)) > 1:
        others = [str(ds.attrs.get("run_id", "?")) for ds in with_dim if ds.sizes[dim] != size]
        counts = ", ".join(f"{n} bins: {sizes.count(n)}" for n in sorted(set(sizes)))
        _warn(f"the runs' {dim} bins differ ({counts} runs): kept those of the runs with "
              f"{size} bins; no {_BINNED.get(dim, dim)} for {_runs(len(others))}: "
              f"{_short(others)}")
        with_dim = [ds for ds in with_dim if ds.sizes[dim] == size]
    centres = with_dim[0][dim]
    out = {}
    for name in names:
        if name not in with_dim[0]:
            continue
        values = np.full((len(rows), centres.size), np.nan)
        for k, ds in enumerate(rows):
            if name in ds and ds.sizes.get(dim) == centres.size:
                values[k] = ds[name].values
        out[name] = (("run", dim), values, schema.steady_variable(name).attrs)
    return xr.Dataset(out, coords={dim: (dim, centres.values, schema.steady_variable(dim).attrs)})


# -- bulk values (analysis/bulk.py) ------------------------------------------------------
def _window_rate(ds: xr.Dataset) -> float:
    """The mean measured V/H [1/s] of a run dataset over its steady window (the samples
    whose measured strain, which the window's ends are, lies in [steady_strain_start,
    steady_strain_end]); the imposed shear rate when the dataset has no such series."""
    start, end = (float(ds[v]) if v in ds else np.nan
                  for v in ("steady_strain_start", "steady_strain_end"))
    if "shear_rate" in ds and "strain_measured" in ds and np.isfinite(start):
        strain = np.asarray(ds["strain_measured"].values, dtype=float)
        inside = (strain >= start - 1e-12) & (strain <= end + 1e-12)
        if inside.any():
            return float(np.nanmean(ds["shear_rate"].values[inside]))
    return float(ds.attrs.get("imposed_shear_rate", np.nan))


def run_bulk(ds: xr.Dataset) -> dict[str, float]:
    """The bulk values (bulk.BULK_NAMES) of a run dataset: its own, or, for a dataset
    written before they were kept, computed from its steady profiles."""
    if all(name in ds for name in bulk.BULK_NAMES):
        return {name: float(ds[name]) for name in bulk.BULK_NAMES}
    if "profile_velocity_scaled" not in ds:
        return dict.fromkeys(bulk.BULK_NAMES, float("nan"))
    err = ds.get("profile_velocity_scaled_err")
    return bulk.bulk_values(
        np.asarray(ds["y"].values, dtype=float), ds["profile_velocity_scaled"].values,
        None if err is None else err.values, float(ds.attrs.get("viscosity", np.nan)),
        float(ds.attrs.get("pressure", np.nan)), _window_rate(ds),
        bulk.band_of(ds.attrs.get("config")))


def with_bulk(steady: xr.Dataset) -> xr.Dataset:
    """A collected dataset with the bulk values (schema.BULK_LONG_NAMES) on `run`: as they
    are when it has them, else computed from its profiles (profile_velocity_scaled and,
    where it has them, their errors), its coordinates viscosity, pressure and shear_rate
    (the imposed one: the steady window's V/H is not kept in steady.nc; under the default
    velocity control the two are equal) and each run's output.bulk_band from its config
    (the default for runs collected before it was kept). NaN without profiles."""
    if all(name in steady for name in bulk.BULK_NAMES):
        return steady
    n = steady.sizes["run"]
    values = {name: np.full(n, np.nan) for name in bulk.BULK_NAMES}
    if "profile_velocity_scaled" in steady and "y" in steady.dims:
        y = np.asarray(steady["y"].values, dtype=float)
        u = steady["profile_velocity_scaled"].values
        err = (steady["profile_velocity_scaled_err"].values
               if "profile_velocity_scaled_err" in steady else None)
        configs = (steady[schema.RUN_CONFIG.name].values if schema.RUN_CONFIG.name in steady
                   else [None] * n)
        for k in range(n):
            got = bulk.bulk_values(
                y, u[k], None if err is None else err[k],
                *(float(steady[c].values[k]) for c in ("viscosity", "pressure", "shear_rate")),
                bulk.band_of(str(configs[k]) if configs[k] else None))
            for name in bulk.BULK_NAMES:
                values[name][k] = got[name]
    out = steady.copy()
    for name, column in values.items():
        out[name] = ("run", column, schema.steady_variable(name).attrs)
    return out


def at_bulk(steady: xr.Dataset) -> xr.Dataset:
    """The collected dataset seen at its bulk values, for the fit and the report's
    --bulk: I_v_measured (which the fit and the figures take as I_v) is I_v_bulk, phi and
    phi_contact are phi_bulk (the solid fraction of the same central band), each with its
    error; mu stays (it is uniform across the gap). Runs without a bulk I_v (dry runs,
    runs without profiles) keep NaN there: the figures fall back to the nominal I_v."""
    steady = with_bulk(steady)
    out = steady.copy()
    out["I_v_measured"] = steady["I_v_bulk"]
    out["I_v_measured_err"] = steady["I_v_bulk_err"]
    if "phi_bulk" in steady:
        for name in ("phi", "phi_contact"):
            out[name] = steady["phi_bulk"]
            out[f"{name}_err"] = steady["phi_bulk_err"]
    return out
