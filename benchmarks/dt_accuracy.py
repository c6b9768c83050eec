"""Does the time step change the steady state? (run by hand; prints a table)

    NUMBA_NUM_THREADS=1 python benchmarks/dt_accuracy.py [--n 300] [--strain 6]
        [--seeds 1 2 3] [--steps per_sphere:0.2 spectral:0.2 per_sphere:0.4]

For each time-step choice (numerics.time_step : numerics.dt_factor) and seed, a lubricated
shear run at I_v = 0.2 with every other setting at its default; steady μ and φ averaged
from strain 2 on. Prints each choice's mean over the seeds and its difference from the
first choice with the standard error of that difference (from the spread of the seeds).
About one minute per run at N = 300.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from suspsim.testing import seed_difference, steady_mu_phi


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=300)
    parser.add_argument("--strain", type=float, default=6.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--steps", nargs="+",
                        default=["per_sphere:0.2", "spectral:0.2", "per_sphere:0.4"])
    args = parser.parse_args()
    choices = [(s.split(":")[0], float(s.split(":")[1])) for s in args.steps]
    folder = tempfile.mkdtemp()
    runs = {c: np.array([steady_mu_phi({"time_step": c[0], "dt_factor": c[1]}, seed, folder,
                                       args.n, args.strain) for seed in args.seeds])
            for c in choices}
    first = runs[choices[0]]
    print(f"N = {args.n}, I_v = 0.2, strain {args.strain}, seeds {args.seeds}")
    print("| time_step | dt_factor | dt [s] | μ | Δμ | φ | Δφ |")
    print("|---|---|---|---|---|---|---|")
    for c in choices:
        r = runs[c]
        cells = []
        for col in (0, 1):
            diff, err = seed_difference(r[:, col], first[:, col])
            cells.append(f"{r[:, col].mean():.4f} | {diff:+.4f} ± {err:.4f}")
        print(f"| {c[0]} | {c[1]} | {r[:, 2].mean():.3g} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
