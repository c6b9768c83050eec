"""Run dataset assembly (names and units from schema.py), atomic writes of netCDF, JSON and
checkpoint files, reading.

Every failure to write raises WriteError and every unreadable file CorruptFile, both naming
the file, so that a full disk or a truncated file is reported as such and never as a
traceback from the netCDF or zip layers; quarantine() moves an unreadable file aside.
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import os
import tempfile
import zipfile
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import xarray as xr

from . import microstructure as micro
from .schema import (
    LONG_NAMES,
    MICRO_LONG_NAMES,
    MICRO_UNITS,
    STRESS_SIGN_CONVENTION,
    unit,
)
from .steady import SeriesStats, SteadyWindow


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


def _nearly_full(folder: Path, margin: int = 1 << 20) -> bool:
    """Whether the file system of `folder` has less than `margin` bytes left for us."""
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):
        return False
    return st.f_bavail * st.f_frsize < margin


def quarantine(path: Path) -> Path:
    """Move an unreadable file aside to <name>.corrupt (replacing an older one), so that
    it is recomputed and can still be inspected; returns the new path."""
    path = Path(path)
    target = corrupt_path(path)
    os.replace(path, target)
    return target


def corrupt_path(path: Path) -> Path:
    """Where quarantine() puts `path`."""
    return Path(path).with_name(Path(path).name + ".corrupt")


def suspsim_version() -> str:
    try:
        return version("suspsim")
    except PackageNotFoundError:
        return "unknown"


def run_dataset(
    samples: dict[str, np.ndarray],
    steady: dict[str, SeriesStats],
    window: SteadyWindow | None,
    attrs: dict[str, str | int | float],
    microstructure: dict[str, np.ndarray] | None = None,
) -> xr.Dataset:
    """The per-run dataset: time series on dimension `time`, steady means and errors as
    scalars `<name>_steady`, `<name>_steady_err`, the steady-window microstructure
    profiles (microstructure.PROFILES [bins]) on dimension `theta` (bin centres [rad]),
    and the attributes of INTERFACE.md."""
    data = {}
    for name, values in samples.items():
        if name == "time":
            continue
        dims = ("time", "row", "col") if np.ndim(values) == 3 else "time"
        data[name] = (dims, values, {"units": unit(name),
                                     "long_name": LONG_NAMES.get(name, name)})
    for name, st in steady.items():
        units = data[name][2]["units"] if name in data else "1"
        data[f"{name}_steady"] = ((), st.mean, {
            "units": units, "long_name": f"steady-state mean of {name}"})
        data[f"{name}_steady_err"] = ((), st.error, {
            "units": units, "long_name": f"standard error of {name}_steady, sqrt(var g / n)"})
        data[f"{name}_steady_n_eff"] = ((), st.n_eff, {
            "units": "1", "long_name": f"effective number of independent samples of {name} "
            "in the steady window, n / g"})
        data[f"{name}_steady_inefficiency"] = ((), st.g, {
            "units": "1", "long_name": f"statistical inefficiency g of {name} (samples per "
            "independent sample)"})
    if window is not None:
        data["steady_strain_start"] = ((), window.strain_start, {
            "units": "1", "long_name": "strain at the start of the steady window"})
        data["steady_strain_end"] = ((), window.strain_end, {
            "units": "1", "long_name": "strain at the end of the steady window"})
    coords = {"time": ("time", samples["time"], {"units": "s"})}
    if microstructure:
        bins = len(next(iter(microstructure.values())))
        coords["theta"] = ("theta", micro.bin_centres(bins), {
            "units": "rad", "long_name": "angle of the pair direction in the xy-plane, from x"})
        for name, values in microstructure.items():
            data[name] = ("theta", values, {"units": MICRO_UNITS.get(name, "1"),
                                             "long_name": MICRO_LONG_NAMES[name]})
    if any(np.ndim(v) == 3 for v in samples.values()):
        coords.update(row=["x", "y", "z"], col=["x", "y", "z"])
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(
        {
            "suspsim_version": suspsim_version(),
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "stress_sign_convention": STRESS_SIGN_CONVENTION,
            "steady_method": "" if window is None else window.method
            + "; errors sqrt(var g / n), g the statistical inefficiency",
            **attrs,
        }
    )
    return ds


@contextmanager
def atomic_file(path: Path):
    """Yield a temporary path beside `path`; on success make it readable like a normal new
    file (mkstemp creates mode 0600, which would hide results from the other users of a
    shared machine) and rename it to `path`; on any error remove it. Readers never see a
    partial file and a crash never corrupts an existing one. Any failure of the write
    (of the block's body too: the netCDF and zip layers report a full disk in their own
    words) is raised as WriteError naming `path`."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
    except OSError as exc:
        raise WriteError(path, exc) from exc
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, Exception) and not isinstance(exc, WriteError):
            raise WriteError(path, exc) from exc
        raise


def _umask() -> int:
    mask = os.umask(0o022)  # reading the umask means setting it: put it straight back
    os.umask(mask)
    return mask


def write_atomic(ds: xr.Dataset, path: Path) -> None:
    """Write netCDF atomically (see atomic_file)."""
    with atomic_file(path) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4")


def read_run(path: Path) -> xr.Dataset:
    """Open a run dataset fully into memory (the file is closed on return); CorruptFile if
    it cannot be read."""
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            return ds.load()
    except FileNotFoundError:
        raise
    except Exception as exc:  # noqa: BLE001 - netCDF4 and HDF5 raise OSError, RuntimeError, ...
        raise CorruptFile(path, exc) from None


def read_attrs(path: Path) -> dict:
    """The attributes of a run dataset, without its data; CorruptFile if it cannot be read."""
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            return dict(ds.attrs)
    except FileNotFoundError:
        raise
    except Exception as exc:  # noqa: BLE001 - as read_run
        raise CorruptFile(path, exc) from None


def write_checkpoint(arrays: dict[str, np.ndarray], path: Path) -> None:
    """Write a run's snapshot as .npz atomically (see atomic_file), flushed to disk: a kill
    during the write leaves the previous checkpoint intact."""
    with atomic_file(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())


def read_checkpoint(path: Path) -> dict[str, np.ndarray]:
    """All arrays of a checkpoint (or any .npz); CorruptFile if it cannot be read whole."""
    try:
        with np.load(path) as f:
            return {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile, zlib and numpy's own errors
        raise CorruptFile(path, exc) from None


def check_npz(path: Path) -> None:
    """Cheap check that an .npz is a complete zip archive (its directory, at the end of the
    file, is there: a truncated file fails); CorruptFile if not. read_checkpoint checks
    everything."""
    try:
        with zipfile.ZipFile(path) as z:
            if not z.namelist():
                raise CorruptFile(path, "no arrays")
    except FileNotFoundError:
        raise
    except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
        raise CorruptFile(path, exc) from None


def write_json_atomic(data: dict, path: Path) -> None:
    """Write a small JSON file atomically (see atomic_file)."""
    with atomic_file(path) as tmp, open(tmp, "w") as fh:
        json.dump(data, fh)
