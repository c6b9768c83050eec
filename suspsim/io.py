"""Run dataset assembly (names, units and long names from schema.py), provenance and CF
attributes, atomic writes of netCDF, JSON and checkpoint files, reading.

Every failure to write raises WriteError and every unreadable file CorruptFile, both naming
the file, so that a full disk or a truncated file is reported as such and never as a
traceback from the netCDF or zip layers; quarantine() moves an unreadable file aside.
"""

from __future__ import annotations

import contextvars
import datetime as _dt
import errno
import functools
import json
import os
import platform
import shlex
import socket
import subprocess
import sys
import tempfile
import zipfile
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import xarray as xr

from . import microstructure as micro
from . import observables as obs
from . import schema
from .analysis import bulk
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


class WriteError(OSError):
    """A file could not be written (full disk, read-only folder, ...): the message names
    the file and the reason; errno is the system's when there is one."""

    def __init__(self, path: Path, cause: BaseException):
        reason = getattr(cause, "strerror", None) or str(cause) or type(cause).__name__
        code = getattr(cause, "errno", None)
        if not isinstance(cause, OSError) and _nearly_full(Path(path).parent):
            # the netCDF / HDF5 layers say "HDF error" for a full disk
            reason, code = f"{reason}: {os.strerror(errno.ENOSPC)}", errno.ENOSPC
        super().__init__(code, f"cannot write {path}: {reason}")
        self.path = Path(path)

    def __str__(self) -> str:
        return self.strerror


class CorruptFile(Exception):
    """A result, checkpoint or packing file that cannot be read back (truncated, empty, not
    the right format): the message names it."""

    def __init__(self, path: Path, cause: BaseException | str):
        reason = cause if isinstance(cause, str) else (
            getattr(cause, "strerror", None) or str(cause) or type(cause).__name__)
        super().__init__(f"{path} is unreadable ({reason})")
        self.path = Path(path)


class ForeignFile(CorruptFile):
    """A readable file that is not the one its name promises: the dataset, checkpoint,
    final state or packing of another run or packing, or of a format this version does not
    know. Moved aside (by `run`) to <name>.foreign, not .corrupt: it may be worth keeping."""

    suffix = ".foreign"

    def __init__(self, path: Path, reason: str):
        Exception.__init__(self, f"{path} {reason}")
        self.path = Path(path)


# format versions of the files a run writes (raise one when its content changes meaning):
# run datasets (attribute format_version; absent: written before it was recorded), and the
# checkpoints, final states and packings (entry FORMAT_KEY; 1: before they carried their
# identity)
RUN_FORMAT = 1
CHECKPOINT_FORMAT = 2  # 2: identity and the accumulated shear wall time
PACKING_FORMAT = 2  # 2: identity
OWNER_KEY = "id/owner"  # .npz entry: the run id (checkpoint, final state) or packing id
FORMAT_KEY = "id/format"  # .npz entry: the format version


def identity_entries(owner: str, fmt: int) -> dict[str, np.ndarray]:
    """The entries that say whose an .npz file is (OWNER_KEY, FORMAT_KEY)."""
    return {OWNER_KEY: np.asarray(owner), FORMAT_KEY: np.asarray(fmt)}


def check_identity(arrays, path: Path, owner: str, fmt: int, what: str) -> bool:
    """Check the identity entries of an .npz file read as `arrays` (a dict or an open
    NpzFile): ForeignFile naming the file if it belongs to another `what` (run, packing)
    than `owner` or has a newer format than `fmt`. Returns False for a file written before
    files carried their identity (the caller checks what it can), True otherwise."""
    keys = arrays.files if hasattr(arrays, "files") else arrays
    if OWNER_KEY not in keys:
        return False
    try:
        stored, version = str(arrays[OWNER_KEY][()]), int(arrays[FORMAT_KEY][()])
    except (KeyError, ValueError, TypeError) as exc:
        raise CorruptFile(path, f"damaged identity entries: {exc}") from None
    if version > fmt:
        raise ForeignFile(path, f"has format {version}, newer than this suspsim reads "
                          f"({fmt}): written by a newer version")
    if stored != owner:
        raise ForeignFile(path, f"belongs to {what} {stored}, not to {what} {owner}")
    return True


def npz_identity(path: Path, owner: str, fmt: int, what: str) -> bool:
    """check_identity on an .npz file, reading its identity entries only (cheap: for
    listings); CorruptFile if it cannot be read."""
    with _reading(path), np.load(path) as f:
        return check_identity(f, path, owner, fmt, what)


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


def _nearly_full(folder: Path, margin: int = 1 << 20) -> bool:
    """Whether the file system of `folder` has less than `margin` bytes left for us."""
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):
        return False
    return st.f_bavail * st.f_frsize < margin


def quarantine(path: Path, cause: BaseException | None = None) -> Path:
    """Move an unreadable file aside to <name>.corrupt, or a file of another run or format
    (cause a ForeignFile) to <name>.foreign (replacing an older one), so that it is
    recomputed and can still be inspected; returns the new path."""
    path = Path(path)
    target = corrupt_path(path, getattr(cause, "suffix", ".corrupt"))
    os.replace(path, target)
    return target


def corrupt_path(path: Path, suffix: str = ".corrupt") -> Path:
    """Where quarantine() puts `path`."""
    return Path(path).with_name(Path(path).name + suffix)


def aside_paths(path: Path) -> list[Path]:
    """The files quarantine() made of `path` that exist (.corrupt, .foreign)."""
    return [p for p in (corrupt_path(path), corrupt_path(path, ForeignFile.suffix))
            if p.exists()]


def suspsim_version() -> str:
    return _version("suspsim")


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"


def now() -> str:
    """The current time, UTC, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


@functools.cache
def git_state(package: Path | None = None) -> tuple[str, int]:
    """(commit, dirty) of the git checkout that holds the package folder `package` (default:
    the one suspsim was imported from): the full hash and 1 / 0 for uncommitted changes to
    tracked files under it; ("", -1) when it is not in a git checkout (an installed wheel,
    no git): never an error. A checkout that merely contains the folder somewhere deeper
    (a virtual environment inside some repository) does not count: the folder must sit at
    the checkout's top level."""
    package = (package or Path(__file__).parent).resolve()

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(package), *args], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()

    try:
        top = Path(git("rev-parse", "--show-toplevel")).resolve()
        if top / package.name != package:
            return "", -1
        commit = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".")
    except (OSError, subprocess.SubprocessError):
        return "", -1
    return commit, int(bool(dirty))


def provenance() -> dict[str, str | int]:
    """Attributes saying what wrote a file: package and library versions, git commit,
    host, command line and time (schema.PROVENANCE_ATTRIBUTES). No module is imported for
    its version: the collection must not load numba."""
    commit, dirty = git_state()
    return {
        "suspsim_version": suspsim_version(), "git_commit": commit, "git_dirty": dirty,
        "python_version": platform.python_version(),
        **{f"{p.lower()}_version": _version(p)
           for p in ("numpy", "numba", "scipy", "xarray", "netCDF4")},
        "host": socket.gethostname(), "command_line": command_line(), "created": now(),
    }


# the command line a run records when it is not this process's own: a Dask task records
# its client's (set per task, in the worker thread that runs it; see recorded_command_line)
_CLIENT_COMMAND_LINE: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "client_command_line", default=None)


def command_line() -> str:
    """The command line of this process (a pool worker inherits its parent's), or the
    client's one while a Dask task runs under recorded_command_line."""
    given = _CLIENT_COMMAND_LINE.get()
    if given is not None:
        return given
    return shlex.join([Path(sys.argv[0]).name if sys.argv else "python", *sys.argv[1:]])


@contextmanager
def recorded_command_line(line: str | None):
    """Within the block, files written by this thread record `line` as their command line
    (None: this process's own)."""
    token = _CLIENT_COMMAND_LINE.set(line)
    try:
        yield
    finally:
        _CLIENT_COMMAND_LINE.reset(token)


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
    for name, value in bulk.run_values(profiles, rates, attrs).items():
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


@contextmanager
def atomic_file(path: Path):
    """Yield a temporary path beside `path`; on success flush it to disk, make it readable
    like a normal new file (mkstemp creates mode 0600, which would hide results from the
    other users of a shared machine), rename it to `path` and flush the folder (so that
    the rename survives a power cut); on any error remove it. Readers never see a partial
    file and a crash never corrupts an existing one (a kill leaves the temporary,
    .<name>.*.tmp, which remove_temporaries clears). Any failure of the write (of the
    block's body too: the netCDF and zip layers report a full disk in their own words) is
    raised as WriteError naming `path`."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    except OSError as exc:
        raise WriteError(path, exc) from exc
    try:
        yield Path(tmp)
        _fsync(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
        _fsync(path.parent)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, Exception) and not isinstance(exc, WriteError):
            raise WriteError(path, exc) from exc
        raise


def _fsync(path: Path) -> None:
    """Flush a file's data, or a folder's entries, to disk (whoever wrote them)."""
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if Path(path).is_dir() else 0)
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temporaries(path: Path) -> list[Path]:
    """The temporary files atomic_file left beside `path` (a write killed midway)."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    return sorted(path.parent.glob(f".{glob_escape(path.name)}.*.tmp"))


def glob_escape(text: str) -> str:
    """`text` with the glob wildcards quoted."""
    return "".join(f"[{c}]" if c in "*?[" else c for c in text)


def remove_temporaries(paths) -> int:
    """Remove the temporaries left beside each of `paths` by killed writes; the caller
    holds the claim on them (no live write of its own is under way). Returns how many."""
    removed = 0
    for path in paths:
        for tmp in temporaries(path):
            try:
                tmp.unlink()
                removed += 1
            except OSError:
                pass  # not ours to remove, or gone: harmless either way
    return removed


def _umask() -> int:
    mask = os.umask(0o022)  # reading the umask means setting it: put it straight back
    os.umask(mask)
    return mask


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


@contextmanager
def _reading(path: Path):
    """Any failure to read `path` but its absence or a lack of permission (PermissionError:
    the file may be fine, another user's) becomes CorruptFile naming it (netCDF4, HDF5,
    zipfile, zlib and numpy raise OSError, RuntimeError, ValueError, ...)."""
    try:
        yield
    except (FileNotFoundError, PermissionError, CorruptFile):
        raise
    except Exception as exc:  # noqa: BLE001 - see the docstring
        raise CorruptFile(path, exc) from None


def not_permitted(path: Path) -> str:
    """What to say of a file this user may not read: not corrupt, left alone."""
    return (f"{path} cannot be read by this user (permission denied): another user's file? "
            "Not corrupt: left as it is")


def read_run(path: Path) -> xr.Dataset:
    """Open a run dataset fully into memory (the file is closed on return); CorruptFile if
    it cannot be read, PermissionError if this user may not read it."""
    with _reading(path), xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()


def read_attrs(path: Path) -> dict:
    """The attributes of a run dataset, without its data; CorruptFile if it cannot be read."""
    with _reading(path), xr.open_dataset(path, engine="netcdf4") as ds:
        return dict(ds.attrs)


def stored_strain(attrs: dict) -> float | None:
    """The loading.strain of the configuration a run dataset's attributes record (None when
    there is none or it cannot be read); plain JSON, no validation: `list` reads it per run."""
    try:
        return float(json.loads(attrs["config"])["loading"]["strain"])
    except (KeyError, ValueError, TypeError):
        return None


def write_checkpoint(arrays: dict[str, np.ndarray], path: Path, compressed: bool = False,
                     ) -> None:
    """Write a run's checkpoint as .npz atomically (see atomic_file), flushed to disk: a
    kill during the write leaves the previous checkpoint intact. compressed: zlib (for
    the final states kept on disk)."""
    with atomic_file(path) as tmp, open(tmp, "wb") as fh:  # atomic_file flushes it
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)


def read_checkpoint(path: Path) -> dict[str, np.ndarray]:
    """All arrays of a checkpoint (or any .npz); CorruptFile if it cannot be read whole."""
    with _reading(path), np.load(path) as f:
        return {k: f[k] for k in f.files}


def check_npz(path: Path) -> None:
    """Cheap check that an .npz is a complete zip archive (its directory, at the end of the
    file, is there: a truncated file fails); CorruptFile if not (PermissionError if it
    cannot be opened for lack of permission). read_checkpoint checks everything."""
    try:
        with zipfile.ZipFile(path) as z:
            if not z.namelist():
                raise CorruptFile(path, "no arrays")
    except (FileNotFoundError, PermissionError):
        raise
    except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
        raise CorruptFile(path, exc) from None


def write_json_atomic(data: dict, path: Path) -> None:
    """Write a small JSON file atomically (see atomic_file)."""
    with atomic_file(path) as tmp, open(tmp, "w") as fh:
        json.dump(data, fh)
