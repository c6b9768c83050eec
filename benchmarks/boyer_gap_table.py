"""The gap to Boyer's law at small I_v, model by model: the table of docs/validation.md
("The gap to Boyer's law, model by model").

    python benchmarks/boyer_gap_table.py validation/lubrication_terms.nc:variant=all \
        validation/pair_law.nc validation/roughness_limit.nc:roughness=0.0003 \
        validation/roughness_limit_stiffness.nc --iv 0.01 0.02 0.05

Each argument is a collected steady.nc, optionally with filters KEY=VALUE (a coordinate on
`run`: variant, roughness, seed ...) after a colon, comma-separated. Its finished runs
(`done`, `unsteady`) at the chosen I_v are grouped by (I_v, campaign, variant, ε_r, κ/P),
one row per group: the seeds' mean of μ, φ, φ_bulk and I_v_bulk, each with the error of
suspsim.uncertainty.seed_mean (the larger of the runs' largest standard error and half the
spread of the seeds, as the report and the other tables), and Boyer's μ and φ
at the nominal and at the bulk I_v beside them (suspsim.analysis.boyer); with --wide, μ and
φ alone, a row per I_v and a column per model. The bulk values
are the central band's (output.bulk_band, y/H in 0.2-0.8 by default; computed from the
profiles where a file was collected without them: collect.with_bulk). With --shares it
prints instead μ, φ and μ's parts (contacts, normal and shear lubrication) and the shear's
wall time per run.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import xarray as xr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from roughness_limit_table import combined  # noqa: E402  (the same error rule)

from suspsim.analysis.boyer import boyer_mu, boyer_phi  # noqa: E402
from suspsim.campaign import FINISHED  # noqa: E402  (done, unsteady)
from suspsim.collect import with_bulk  # noqa: E402
from suspsim.config import Material, RunConfig  # noqa: E402

VALUES = ("mu", "phi", "phi_bulk", "I_v_bulk")
# the stress shares of --shares: tau_<name>/T_y
SHARES = ("contact", "lub_normal", "lub_shear")


def parse_source(text: str) -> tuple[Path, dict[str, str]]:
    """'FILE' or 'FILE:KEY=VALUE,KEY=VALUE' -> (path, filters)."""
    path, _, spec = text.partition(":")
    filters = dict(item.split("=", 1) for item in spec.split(",") if item)
    return Path(path), filters


def matches(value, wanted: str) -> bool:
    """A coordinate value against a filter's text: numbers compare as numbers."""
    try:
        return math.isclose(float(value), float(wanted), rel_tol=1e-9)
    except ValueError:
        return str(value) == wanted


def group_rows(path: Path, filters: dict[str, str], ivs: list[float]) -> dict:
    """{(I_v, campaign, variant, ε_r, κ/P): [run values]} of one collected file."""
    rows = defaultdict(list)
    with xr.open_dataset(path) as raw:
        steady = with_bulk(raw.load())
    for k in range(steady.sizes["run"]):
        run = steady.isel(run=k)
        if str(run.status.values) not in FINISHED:
            continue
        if not all(matches(run[key].values, v) for key, v in filters.items()):
            continue
        iv = float(run.I_v)
        if not any(math.isclose(iv, w, rel_tol=1e-9) for w in ivs):
            continue
        # files collected before the configuration was kept ran the default material
        material = (RunConfig.model_validate_json(str(run.config.values)).material
                    if "config" in run else Material())
        pressure = float(run.pressure)
        key = (iv, steady.attrs.get("campaign", path.stem), str(run.variant.values) or "–",
               float(run.roughness), round(material.kappa(pressure) / pressure))
        ty = float(run.T_y)
        rows[key].append({
            **{name: (float(run[name]), float(run[f"{name}_err"])) for name in VALUES},
            **{f"mu_{name}": (float(run[f"tau_{name}"]) / ty, float(run[f"tau_{name}_err"]) / ty)
               for name in SHARES},
            "minutes": float(run.wall_time_shear) / 60.0,
            "unsteady": str(run.status.values) == "unsteady",
        })
    return rows


def ordered(rows: dict) -> list:
    """The groups' keys by I_v, campaign, variant, falling ε_r, κ/P."""
    return sorted(rows, key=lambda k: (k[0], k[1], k[2], -k[3], k[4]))


def row_start(key: tuple, runs: list[dict]) -> str:
    """A table row's first cells: I_v, campaign, variant, ε_r, κ/P and the runs (how many
    of them unsteady)."""
    iv, campaign, variant, eps, kappa_p = key
    unsteady = sum(r["unsteady"] for r in runs)
    count = f"{len(runs)}" + (f" ({unsteady} unsteady)" if unsteady else "")
    return f"| {iv:g} | {campaign} | {variant} | {eps:g} | {kappa_p} | {count} | "


def signed(x: float, fmt: str) -> str:
    """x with its sign, the minus as in the docs' tables (U+2212)."""
    return f"{x:+{fmt}}".replace("-", "\u2212")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("sources", nargs="+", help="FILE[:KEY=VALUE,...]")
    parser.add_argument("--iv", nargs="+", type=float, default=[0.01, 0.02, 0.05])
    parser.add_argument("--shares", action="store_true",
                        help="print the stress shares and the cost instead")
    parser.add_argument("--wide", action="store_true",
                        help="print μ and φ instead, a row per I_v, a column per model")
    args = parser.parse_args()
    rows = {}
    for text in args.sources:
        rows.update(group_rows(*parse_source(text), args.iv))
    if args.shares:
        print_shares(rows)
        return
    if args.wide:
        print_wide(rows)
        return
    print("| I_v | campaign | variant | ε_r | κ/P | seeds | μ | Δμ at I_v | φ | Δφ at I_v "
          "| I_v_bulk | Δμ at I_v_bulk | φ_bulk | Δφ_bulk at I_v_bulk |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key in ordered(rows):
        iv = key[0]
        m = {name: combined([r[name] for r in rows[key]]) for name in VALUES}
        iv_b = m["I_v_bulk"][0]
        cells = [
            f"{m['mu'][0]:.3f} ± {m['mu'][1]:.3f}",
            f"{signed(100 * (m['mu'][0] / boyer_mu(iv) - 1), '.1f')} % ({boyer_mu(iv):.3f})",
            f"{m['phi'][0]:.4f} ± {m['phi'][1]:.4f}",
            f"{signed(m['phi'][0] - boyer_phi(iv), '.3f')} ({boyer_phi(iv):.3f})",
            f"{iv_b:.4f} ± {m['I_v_bulk'][1]:.4f}",
            f"{signed(100 * (m['mu'][0] / boyer_mu(iv_b) - 1), '.1f')} % ({boyer_mu(iv_b):.3f})",
            f"{m['phi_bulk'][0]:.4f} ± {m['phi_bulk'][1]:.4f}",
            f"{signed(m['phi_bulk'][0] - boyer_phi(iv_b), '.3f')} ({boyer_phi(iv_b):.3f})",
        ]
        print(row_start(key, rows[key]) + " | ".join(cells) + " |")


def print_wide(rows: dict) -> None:
    """μ and φ (seeds' mean ± error) per I_v (rows) and model (columns: the groups without
    their I_v, named by variant, or by campaign where there is none), Boyer's law last; a
    group with an unsteady run is marked *."""
    models = sorted({key[1:] for key in rows}, key=lambda m: (m[0], m[1], -m[2], m[3]))
    names = [m[1] if m[1] != "–" else f"{m[0]} (ε_r {m[2]:g}, κ/P {m[3]})" for m in models]
    print("| I_v | quantity | " + " | ".join(names) + " | Boyer |")
    print("|---|---|" + "---|" * (len(models) + 1))
    for iv in sorted({key[0] for key in rows}):
        for name, digits, law in (("mu", 3, boyer_mu), ("phi", 4, boyer_phi)):
            cells = []
            for model in models:
                runs = rows.get((iv, *model))
                if not runs:
                    cells.append("–")
                    continue
                m, e = combined([r[name] for r in runs])
                star = "*" if any(r["unsteady"] for r in runs) else ""
                cells.append(f"{m:.{digits}f} ± {e:.{digits}f}{star}")
            print(f"| {iv:g} | {'μ' if name == 'mu' else 'φ'} | " + " | ".join(cells)
                  + f" | {law(iv):.{digits}f} |")


def print_shares(rows: dict) -> None:
    """μ, φ and μ's parts τ_contact/T_y, τ_lub,normal/T_y, τ_lub,shear/T_y per group, with
    the shear's wall time per run (seeds' mean; NaN where a file did not keep it)."""
    print("| I_v | campaign | variant | ε_r | κ/P | seeds | μ | φ | μ_contact | μ_lub,normal "
          "| μ_lub,shear | shear [min] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key in ordered(rows):
        cells = []
        for name in ("mu", "phi") + tuple(f"mu_{n}" for n in SHARES):
            m, e = combined([r[name] for r in rows[key]])
            digits = 4 if name == "phi" else 3
            cells.append(f"{m:.{digits}f} ± {e:.{digits}f}")
        minutes = np.mean([r["minutes"] for r in rows[key]])
        print(row_start(key, rows[key]) + " | ".join(cells) + f" | {minutes:.1f} |")


if __name__ == "__main__":
    main()
