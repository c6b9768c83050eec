"""Run datasets: their assembly from a run's samples and steady-state statistics (names,
units and long names from schema.py, CF attributes, provenance), their identity check, and
writing and reading them whole (atomically, through suspsim.files).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from . import microstructure as micro
from . import observables as obs
from . import schema
from .analysis import bulk
from .files import ForeignFile, atomic_file, reading
from .provenance import provenance
from .schema import (
    CONVENTIONS,
    LABEL_COORDS,
    MICRO_PROFILES,
    PROFILE_ERRORS,
    PROFILES,
    REFERENCES,
    STRESS_SIGN_CONVENTION,
    steady_names,
)
from .steady import SeriesStats, SteadyWindow

_NAN_STATS = {"mean": np.nan, "error": np.nan, "n_eff": np.nan, "g": np.nan}


# format version of run datasets (attribute format_version; absent: written before it was
# recorded); raise it when a dataset's content changes meaning
RUN_FORMAT = 1


def check_run_dataset(attrs: dict, path: Path) -> None:
    """ForeignFile if the run dataset at `path` (its attributes `attrs`) is not the run its
    file name says: its run id, or the id its configuration has now (a dataset adopted
    from an earlier id of the same configuration), must be the file's stem; and its format
    must not be newer than this version's."""
    path = Path(path)
    version = attrs.get("format_version", 0)
    try:
        version = int(version)
    except (TypeError, ValueError):
        raise ForeignFile(path, f"has format_version {version!r}, not a number") from None
    if version > RUN_FORMAT:
        raise ForeignFile(path, f"has format {version}, newer than this suspsim reads "
                          f"({RUN_FORMAT}): written by a newer version")
    stored = str(attrs.get("run_id", ""))
    if stored == path.stem:
        return
    from .config import RunConfig  # pydantic only

    try:
        now = RunConfig.model_validate_json(attrs["config"]).run_id
    except (KeyError, ValueError):
        now = None
    if now != path.stem:
        raise ForeignFile(path, f"holds run {stored or '(no run id)'}, not run {path.stem} "
                          "(a copy or a renamed file?)")


def cf_attributes(title: str, prov: dict) -> dict[str, str]:
    """The CF global attributes Conventions, title, history, source, references."""
    return {"Conventions": CONVENTIONS, "title": title,
            "history": f"{prov['created']}: {prov['command_line']}",
            "source": f"suspsim {prov['suspsim_version']}", "references": REFERENCES}


def _var(name: str, dims, values) -> tuple:
    return (dims, values, schema.variable(name).attrs)


def label_coords(labels: dict, attrs: dict) -> dict[str, tuple]:
    """Scalar coordinates of a run: run (the run id), campaign, task, status, and the
    campaign labels (schema.LABEL_COORDS, with the run's own values where the campaign
    gives none, so that every run of a campaign has the same coordinates; any other label,
    a sweep, under its field path)."""
    pressure = float(attrs.get("pressure", np.nan))
    nominal_iv = (float(attrs.get("viscosity", np.nan))
                  * float(attrs.get("imposed_shear_rate", np.nan)) / pressure)
    values = {
        "run": str(attrs.get("run_id", "")), "campaign": str(attrs.get("campaign", "")),
        "task": int(attrs.get("task", -1)), "status": str(attrs.get("status", "")),
        "series": str(labels.get("series", "")), "variant": str(labels.get("variant", "")),
        "I_v_nominal": float(labels.get("I_v", nominal_iv)),
        "roughness": float(labels.get("roughness", attrs.get("roughness", np.nan))),
        "seed": int(labels.get("seed", attrs.get("seed", -1))),
    }
    coords = {name: _var(name, (), value) for name, value in values.items()}
    for key, value in labels.items():
        if key not in LABEL_COORDS:
            coords[key] = ((), _netcdf_value(value), schema.label_variable(key).attrs)
    return coords


def _netcdf_value(value):
    """A label value netCDF can store (no booleans, no None)."""
    if isinstance(value, bool):
        return int(value)
    return "" if value is None else value


def run_dataset(
    samples: dict[str, np.ndarray],
    steady: dict[str, SeriesStats],
    window: SteadyWindow | None,
    attrs: dict[str, str | int | float],
    microstructure: dict[str, np.ndarray] | None = None,
    profiles: dict[str, np.ndarray] | None = None,
    *,
    labels: dict | None = None,
    record_interval: float | None = None,
    micro_bins: int | None = None,
    profile_bins: int | None = None,
    bulk_slope: tuple[float, float] | None = None,
) -> xr.Dataset:
    """The per-run dataset (every name, unit and long name from schema.run_variables()).

    Time series on dimension `strain`, whose coordinate is the sample mark k ×
    record_interval (the strain at which sample k was due: the same numbers in every run
    of a campaign, so that runs align when concatenated; the strain actually reached is
    `strain_measured`, at most one step later; without record_interval the coordinate is
    the measured strain). Steady means and errors as scalars `<name>_steady`,
    `<name>_steady_err`, ... for every schema.steady_names series (NaN where `steady` has
    none: a failed run keeps the same variables as a finished one), the steady-window
    microstructure on dimension `theta` (microstructure.bin_centres) and gap profiles
    on dimension `y` (bin centres y/H), NaN-filled with micro_bins / profile_bins bins
    when not given; scalar coordinates from the labels (label_coords); the attributes
    `attrs` with the CF and provenance attributes."""
    data = {}
    strain = np.asarray(samples["strain"], dtype=float)
    for name, values in samples.items():
        if name == "strain":
            data["strain_measured"] = _var("strain_measured", "strain", strain)
            continue
        dims = ("strain", "row", "col") if np.ndim(values) == 3 else "strain"
        data[name] = _var(name, dims, values)
    for name in steady_names(samples):
        st = steady.get(name)
        stats = _NAN_STATS if st is None else {"mean": st.mean, "error": st.error,
                                               "n_eff": st.n_eff, "g": st.g}
        for suffix, key in (("", "mean"), ("_err", "error"), ("_n_eff", "n_eff"),
                            ("_inefficiency", "g")):
            data[f"{name}_steady{suffix}"] = _var(f"{name}_steady{suffix}", (), stats[key])
    data["steady_strain_start"] = _var("steady_strain_start", (),
                                       np.nan if window is None else window.strain_start)
    data["steady_strain_end"] = _var("steady_strain_end", (),
                                     np.nan if window is None else window.strain_end)
    if record_interval is not None:
        marks = np.round(np.arange(strain.size) * record_interval, 12)
    else:
        marks = strain
    coords = {"strain": _var("strain", "strain", marks)}
    for dim, names, values, bins, centres in (
            ("theta", MICRO_PROFILES, microstructure, micro_bins, micro.bin_centres),
            ("y", (*PROFILES, *PROFILE_ERRORS), profiles, profile_bins,
             obs.profile_centres)):
        if values:
            bins = len(next(iter(values.values())))
        if bins is None:
            continue
        coords[dim] = _var(dim, dim, centres(bins))
        for name in names:
            given = values.get(name) if values else None
            data[name] = _var(name, dim, np.full(bins, np.nan) if given is None else given)
    # the bulk shear rate and viscous number from the gap profiles (analysis/bulk.py)
    rates = None if window is None else np.asarray(samples["shear_rate"])[window.start:window.stop]
    for name, value in bulk.run_values(profiles, rates, attrs, bulk_slope).items():
        data[name] = _var(name, (), value)
    if any(np.ndim(v) == 3 for v in samples.values()):
        coords["row"] = _var("row", "row", ["x", "y", "z"])
        coords["col"] = _var("col", "col", ["x", "y", "z"])
    coords.update(label_coords(labels or {}, attrs))
    ds = xr.Dataset(data, coords=coords)
    prov = provenance()
    run_id, campaign = attrs.get("run_id", ""), attrs.get("campaign", "")
    title = (f"suspsim run {run_id}" + (f" of campaign {campaign}" if campaign else "")
             + (f" (task {attrs['task']})" if int(attrs.get("task", -1)) >= 0 else ""))
    ds.attrs.update(
        {
            **cf_attributes(title, prov), **prov,
            "stress_sign_convention": STRESS_SIGN_CONVENTION,
            "steady_method": "" if window is None else window.method
            + "; errors sqrt(var g / n), g the statistical inefficiency",
            **attrs,
        }
    )
    return ds


def open_runs(paths) -> xr.Dataset:
    """Run datasets concatenated along a new dimension `run` (indexed by the run ids),
    loaded into memory, without dask: the time series aligned on the sample marks of
    `strain` (NaN past the end of the shorter runs), the labels as coordinates along
    `run` (all of them, even those equal in every run). The same as
    xr.open_mfdataset(paths, combine="nested", concat_dim="run", join="outer",
    data_vars="all", coords="all", compat="equals") without dask; the attributes are the
    first run's."""
    runs = [read_run(Path(p)) for p in paths]
    if not runs:
        raise FileNotFoundError("no run dataset given")
    return xr.concat(runs, dim="run", join="outer", data_vars="all", coords="all",
                     compat="equals", combine_attrs="override")


def cf_encoding(ds: xr.Dataset) -> tuple[xr.Dataset, dict]:
    """The dataset as CF 1.10 wants it on disk, and its encoding: no _FillValue on a
    coordinate variable (a coordinate has no missing values; xarray adds one to floats by
    default), and no units on a text variable (a label has none: "1" would claim a
    dimensionless number)."""
    text = [n for n, v in ds.variables.items() if v.dtype.kind in "OSU"]
    if any("units" in ds[n].attrs for n in text):
        ds = ds.copy()
        for n in text:
            ds[n].attrs.pop("units", None)
    encoding = {n: {"_FillValue": None} for n in ds.coords
                if n in ds.dims and ds[n].dtype.kind == "f"}
    return ds, encoding


def write_atomic(ds: xr.Dataset, path: Path) -> None:
    """Write netCDF atomically (see atomic_file), CF-clean (cf_encoding)."""
    ds, encoding = cf_encoding(ds)
    with atomic_file(path) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)


def read_run(path: Path) -> xr.Dataset:
    """Open a run dataset fully into memory (the file is closed on return); CorruptFile if
    it cannot be read, PermissionError if this user may not read it."""
    with reading(path), xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()


def read_attrs(path: Path) -> dict:
    """The attributes of a run dataset, without its data; CorruptFile if it cannot be read."""
    with reading(path), xr.open_dataset(path, engine="netcdf4") as ds:
        return dict(ds.attrs)


def stored_strain(attrs: dict) -> float | None:
    """The loading.strain of the configuration a run dataset's attributes record (None when
    there is none or it cannot be read); plain JSON, no validation: `list` reads it per run."""
    try:
        return float(json.loads(attrs["config"])["loading"]["strain"])
    except (KeyError, ValueError, TypeError):
        return None
