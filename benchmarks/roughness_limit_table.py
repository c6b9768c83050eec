"""The roughness limit ε_r → 0: the table of docs/validation.md from a roughness_limit folder.

    python benchmarks/roughness_limit_table.py results/roughness_limit
        [results/roughness_limit_stiffness ...]

Reads each folder's run datasets (runs/*.nc, finished runs only) and prints one row per
(I_v, ε_r, κ/P), the seeds' mean: μ, φ, the contact and lubrication parts of μ
(τ_contact/T_y and (τ_lub,normal + τ_lub,shear)/T_y), each with the error that combines
the seeds' spread with the runs' own statistical errors (suspsim.uncertainty.seed_mean:
the larger of the runs' largest standard error and half the spread of the seeds); then
the two numbers that say which limit a row describes:

- De = γ̇ ν_n(2ε) / k_n = (3π/4) I_v (P/κ) / ε_r, the Maxwell Deborah number of a pair at
  the roughness floor (offset roughness: h_e = 2 ε_r a there; ν_n = (3/2) π η a² / h_e,
  k_n = κ a): above about 1 the films near contact act as springs, not dashpots;
- δ/ε = (P/κ)/ε_r, the typical elastic overlap over the roughness (δ/a ~ P/κ), and the
  measured one: the mean overlap of the touching pairs (h < 0, of the Verlet pairs) of the
  run's final state over ε = ε_r ā of each pair (final/<run id>.npz, seeds' mean), with the
  share of the lubricated pairs that touch: above 1 the spheres interpenetrate by more
  than their asperities;

and the cost: dt [s], CG iterations a step, the shear's wall time [min] (seeds' mean).
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import xarray as xr

from suspsim.config import RunConfig
from suspsim.state import branch_vectors
from suspsim.uncertainty import seed_mean

FINISHED = ("done", "unsteady")


def run_row(path: Path) -> tuple[tuple, dict] | None:
    """(I_v, ε_r, κ/P) and the values of one finished run dataset; None if unfinished."""
    with xr.open_dataset(path) as d:
        if d.attrs.get("status") not in FINISHED:
            return None
        cfg = RunConfig.model_validate_json(d.attrs["config"])
        pressure = float(d.attrs["pressure"])
        kappa_p = cfg.material.kappa(pressure) / pressure
        roughness = float(d.attrs["roughness"])
        ty = float(d.T_y_steady)
        window = (d.strain >= float(d.steady_strain_start)) & (
            d.strain <= float(d.steady_strain_end))
        lub = float(d.tau_lub_normal_steady + d.tau_lub_shear_steady)
        lub_err = math.hypot(float(d.tau_lub_normal_steady_err),
                             float(d.tau_lub_shear_steady_err))
        values = {
            "mu": (float(d.mu_steady), float(d.mu_steady_err)),
            "phi": (float(d.phi_steady), float(d.phi_steady_err)),
            "mu_contact": (float(d.tau_contact_steady) / ty,
                           float(d.tau_contact_steady_err) / ty),
            "mu_lub": (lub / ty, lub_err / ty),
            **final_overlap(path.parent.parent / "final" / f"{d.attrs['run_id']}.npz",
                            roughness),
            "dt": float(d.dt.where(window).mean()),
            "iterations": float(d.attrs.get("solver_iterations_per_step", np.nan)),
            "minutes": float(d.attrs["wall_time_shear"]) / 60.0,
            "status": d.attrs["status"],
        }
        key = (round(float(cfg.loading.viscous_number), 6), roughness, round(kappa_p))
    return key, values


def final_overlap(path: Path, roughness: float) -> dict[str, float]:
    """The mean overlap over ε of the touching pairs of a final state, and the share of its
    lubricated pairs that touch (NaN without the file)."""
    if not path.exists():
        return {"overlap": float("nan"), "touching": float("nan")}
    with np.load(path, allow_pickle=False) as f:
        x, radius = f["state/x"], f["state/radius"]
        length, width = float(f["state/length"]), float(f["state/width"])
        pairs = {k: (f[f"term/{k}/{a}"], f[f"term/{k}/{b}"])
                 for k, a, b in (("contact", "pi", "pj"), ("lubrication", "li", "lj"))}

    def gaps(i, j):
        d = np.linalg.norm(branch_vectors(x, i, j, length, width), axis=1)
        return d - radius[i] - radius[j], 0.5 * (radius[i] + radius[j])

    h, a = gaps(*pairs["contact"])
    touching = h < 0
    h_lub, _ = gaps(*pairs["lubrication"])
    return {"overlap": float(np.mean(-h[touching] / (roughness * a[touching]))),
            "touching": float(np.mean(h_lub < 0))}


def combined(pairs: list[tuple[float, float]]) -> tuple[float, float]:
    """The seeds' mean and its error from (value, error) per run, by the rule of the
    report and the other tables of docs/validation.md (uncertainty.seed_mean)."""
    return seed_mean([p[0] for p in pairs], [p[1] for p in pairs])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folders", nargs="+", type=Path)
    args = parser.parse_args()
    rows = defaultdict(list)
    for folder in args.folders:
        for path in sorted((folder / "runs").glob("*.nc")):
            got = run_row(path)
            if got is not None:
                rows[got[0]].append(got[1])
    print("| I_v | ε_r | κ/P | seeds | μ | φ | μ_contact | μ_lub | De | δ/ε expected "
          "| δ/ε measured | touching | dt [s] | CG it. | shear [min] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for (iv, eps, kappa_p), runs in sorted(rows.items()):
        cells = []
        for name, digits in (("mu", 3), ("phi", 4), ("mu_contact", 3), ("mu_lub", 3)):
            m, e = combined([r[name] for r in runs])
            cells.append(f"{m:.{digits}f} ± {e:.{digits}f}")
        de = 0.75 * math.pi * iv / (kappa_p * eps)
        overlap = 1.0 / (kappa_p * eps)
        unsteady = sum(r["status"] == "unsteady" for r in runs)
        seeds = f"{len(runs)}" + (f" ({unsteady} unsteady)" if unsteady else "")
        mean = {k: np.mean([r[k] for r in runs]) for k in ("overlap", "touching", "dt",
                                                          "iterations", "minutes")}
        print(f"| {iv:g} | {eps:g} | {kappa_p} | {seeds} | " + " | ".join(cells)
              + f" | {de:.2g} | {overlap:.2g} | {mean['overlap']:.2g} "
              f"| {100 * mean['touching']:.0f} % | {mean['dt']:.3g} "
              f"| {mean['iterations']:.2f} | {mean['minutes']:.1f} |")


if __name__ == "__main__":
    main()
