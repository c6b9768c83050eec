"""Does the time step change the steady state? (run by hand; prints a table)

    NUMBA_NUM_THREADS=1 python benchmarks/dt_accuracy.py [--n 300] [--strain 6]
        [--seeds 1 2 3] [--iv 0.2] [--alpha A]
        [--steps per_sphere:0.2 spectral:0.2 per_sphere:0.4 per_sphere:0.2:0.5
                 per_sphere:0.2:lubrication_integration=explicit]

For each time-step choice (numerics.time_step : numerics.dt_factor, with an optional third
field numerics.maxwell_dt_factor and key=value fields for other numerics settings) and
seed, a lubricated shear run at I_v = --iv with every other setting at its default
(--alpha: with the pore pressure on, permeability factor A); steady μ and φ averaged from
strain 2 on. Prints each choice's mean over the seeds and its
difference from the first choice with the standard error of that difference from the
spread of the seeds. Choices with the first one's dt_factor start from the same packings
(dt_factor is part of the packing's identity, the rest is not), so for them the paired
error, from the spread of the per-seed differences, is printed too. About one minute per
lubricated run at N = 300 on a quiet machine, three with the pore pressure.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from suspsim.testing import paired_difference, seed_difference, steady_mu_phi


def parse_choice(text: str) -> dict:
    """'per_sphere:0.2[:0.5][:key=value ...]' → the numerics fields of one choice: a bare
    third field is maxwell_dt_factor, a key=value field any other numerics field (e.g.
    lubrication_integration=explicit; a value that reads as a number is one)."""
    fields = text.split(":")
    numerics = {"time_step": fields[0], "dt_factor": float(fields[1])}
    for field in fields[2:]:
        key, sep, value = field.partition("=")
        if not sep:
            numerics["maxwell_dt_factor"] = float(field)
            continue
        try:
            numerics[key] = float(value)
        except ValueError:
            numerics[key] = value
    return numerics


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=300)
    parser.add_argument("--strain", type=float, default=6.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--iv", type=float, default=0.2)
    parser.add_argument("--alpha", type=float, default=None,
                        help="pore pressure on, with this permeability factor")
    parser.add_argument("--steps", nargs="+",
                        default=["per_sphere:0.2", "spectral:0.2", "per_sphere:0.4"])
    args = parser.parse_args()
    hydro = None if args.alpha is None else {"pore_pressure": True,
                                             "permeability_factor": args.alpha}
    folder = tempfile.mkdtemp()
    runs = {c: np.array([steady_mu_phi(parse_choice(c), seed, folder, args.n, args.strain,
                                       args.iv, hydro) for seed in args.seeds])
            for c in args.steps}
    first = runs[args.steps[0]]
    same_packing = {c: parse_choice(c)["dt_factor"] == parse_choice(args.steps[0])["dt_factor"]
                    for c in args.steps}
    print(f"N = {args.n}, I_v = {args.iv}, pore pressure "
          f"{'off' if args.alpha is None else f'on, alpha = {args.alpha}'}, "
          f"strain {args.strain}, seeds {args.seeds}")
    print("| time step | dt [s] | μ | Δμ ± seeds' error | paired error | φ | Δφ ± seeds' error "
          "| paired error |")
    print("|---|---|---|---|---|---|---|---|")
    for c in args.steps:
        r = runs[c]
        cells = []
        for col in (0, 1):
            diff, err = seed_difference(r[:, col], first[:, col])
            _, paired = paired_difference(r[:, col], first[:, col])
            cells.append(f"{r[:, col].mean():.4f} | {diff:+.4f} ± {err:.4f} | "
                         + (f"{paired:.4f}" if same_packing[c] and c != args.steps[0] else "–"))
        print(f"| {c} | {r[:, 2].mean():.3g} | {cells[0]} | {cells[1]} |")
        print("  per seed μ:", " ".join(f"{v:.4f}" for v in r[:, 0]),
              " φ:", " ".join(f"{v:.4f}" for v in r[:, 1]), flush=True)


if __name__ == "__main__":
    main()
