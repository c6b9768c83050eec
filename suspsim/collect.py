"""Collection of a campaign's finished runs into one dataset on dimension `run`.

Kept apart from the simulator: importing it (as the report does) imports neither the
engine nor numba.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from . import io
from .config import RunConfig
from .layout import runs_dir, steady_path
from .schema import MICRO_PROFILES

COORDINATES = ("I_v", "pressure", "viscosity", "shear_rate", "roughness", "variant",
               "series", "seed", "run_id", "task", "wet", "status")
FINISHED = ("done", "unsteady")  # runs that ended with samples to average


def collect(out_dir: Path) -> xr.Dataset:
    """Merge the finished runs' steady-state results into one dataset on dimension `run`,
    with coordinates for what the campaign varies (I_v: the nominal value; the measured
    one is I_v_measured) and each run's status ('unsteady' runs are kept, marked: their
    averages are over a window that is too short or still drifting), written to
    DIR/steady.nc atomically."""
    out_dir = Path(out_dir)
    rows = []
    for path in sorted(runs_dir(out_dir).glob("*.nc")):
        ds = io.read_run(path)
        if ds.attrs.get("status") not in FINISHED:
            continue
        rows.append(ds)
    if not rows:
        raise FileNotFoundError(f"no finished run in {runs_dir(out_dir)}")
    rows.sort(key=lambda ds: int(ds.attrs.get("task", 0)))
    coords: dict[str, list] = {k: [] for k in COORDINATES}
    data: dict[str, list] = {}
    names = sorted({v[: -len("_steady")] for ds in rows for v in ds.data_vars
                    if v.endswith("_steady")})
    for ds in rows:
        a = ds.attrs
        labels = json.loads(a.get("labels", "{}"))
        cfg = RunConfig.model_validate_json(a["config"])
        pressure, eta = float(a["pressure"]), float(a["viscosity"])
        rate = float(a["imposed_shear_rate"])
        values = {
            "I_v": labels.get("I_v", eta * rate / pressure), "pressure": pressure,
            "viscosity": eta, "shear_rate": rate,
            "roughness": cfg.material.roughness, "variant": labels.get("variant", ""),
            "series": labels.get("series", ""), "seed": cfg.seed, "run_id": a["run_id"],
            "task": int(a.get("task", -1)), "wet": int(a.get("wet", eta > 0)),
            "status": str(a["status"]),
        }
        for k in COORDINATES:
            coords[k].append(values[k])
        for name in names:
            # the coordinate I_v is the campaign's nominal value; the measured one is a
            # variable of its own
            out_name = f"{name}_measured" if name in COORDINATES else name
            for suffix in ("", "_err", "_n_eff"):
                var = f"{name}_steady{suffix}"
                data.setdefault(out_name + suffix, []).append(
                    float(ds[var]) if var in ds else np.nan)
        data.setdefault("steady_strain_start", []).append(float(ds.get("steady_strain_start", np.nan)))
    out = xr.Dataset(
        {k: ("run", np.asarray(v), {"units": _unit(rows[0], k)}) for k, v in data.items()},
        coords={k: ("run", np.asarray(v)) for k, v in coords.items()},
    )
    out = out.merge(_microstructure(rows))
    out.attrs.update(campaign=str(rows[0].attrs.get("campaign", "")),
                     stress_sign_convention=str(rows[0].attrs["stress_sign_convention"]),
                     suspsim_version=io.suspsim_version(), n_runs=len(rows))
    io.write_atomic(out, steady_path(out_dir))
    return out


def _microstructure(rows: list[xr.Dataset]) -> xr.Dataset:
    """The runs' microstructure profiles on (run, theta); NaN rows for runs without them
    (too short for a steady window). Empty when no run has them or the bins differ."""
    with_theta = [ds for ds in rows if "theta" in ds.dims]
    if not with_theta or any(ds.sizes["theta"] != with_theta[0].sizes["theta"]
                             for ds in with_theta):
        return xr.Dataset()
    theta = with_theta[0]["theta"]
    out = {}
    for name in MICRO_PROFILES:
        if name not in with_theta[0]:
            continue
        values = np.full((len(rows), theta.size), np.nan)
        for k, ds in enumerate(rows):
            if name in ds:
                values[k] = ds[name].values
        out[name] = (("run", "theta"), values, dict(with_theta[0][name].attrs))
    return xr.Dataset(out, coords={"theta": theta})


def _unit(ds: xr.Dataset, name: str) -> str:
    base = name.removesuffix("_err")
    base = base.removesuffix("_measured")
    var = ds.get(f"{base}_steady")
    return str(var.attrs.get("units", "1")) if var is not None else "1"
