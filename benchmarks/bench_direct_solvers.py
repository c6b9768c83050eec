"""The two factorisations of the direct pore-pressure path (run by hand; prints a table).

    python benchmarks/bench_direct_solvers.py [--sizes 1000 3000 8000] [--rounds 3]

For each N, the mesh of benchmarks/bench_pfv.py's coupled run (docs/model.md §7, I_v = 0.2,
α = 100) after 5 steps; then, alternately for --rounds rounds, SuperLU on a METIS ordering
(method "splu") and CHOLMOD through cholespy (method "cholmod"): CPU ms (process time: the
machine may be shared) of building and factorising the pressure system, and of one solve
(mean of 100). Prints the medians and the cost of one re-mesh interval of 100 steps,
CHOLMOD's over SuperLU's: what sets solver.CHOLMOD_MAX_PORES.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
from bench_pfv import coupled_after

from suspsim.physics.pfv import solver as ps

BOUNDARY = {"top": ("pressure", 0.0), "bottom": ("no_flux", None)}
METHODS = ("splu", "cholmod")


def measure(n: int, rounds: int) -> tuple[int, dict[str, tuple[float, float]]]:
    """Free pores, and per method the median CPU ms of the set-up and of one solve."""
    sim, pfv = coupled_after(n)
    xdot = np.zeros((len(pfv.tri.plate), 3))
    xdot[: sim.state.n] = sim.state.v
    rates = pfv.volume_rates(xdot)
    times: dict[str, list[tuple[float, float]]] = {m: [] for m in METHODS}
    for _ in range(rounds):
        for method in METHODS:
            t0 = time.process_time()
            s = ps.PressureSolver(pfv.tri, pfv.geom, pfv.solver.K, BOUNDARY, method=method)
            t1 = time.process_time()
            for _ in range(100):
                s.solve(rates)
            times[method].append((1e3 * (t1 - t0), 1e3 * (time.process_time() - t1) / 100))
    return len(s.free), {m: tuple(np.median(np.array(v), axis=0)) for m, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 3000, 8000])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    print("| N | free pores | set-up SuperLU [ms] | CHOLMOD | solve SuperLU [ms] | CHOLMOD "
          "| 100 steps, CHOLMOD / SuperLU |")
    print("|---|---|---|---|---|---|---|")
    for n in args.sizes:
        pores, t = measure(n, args.rounds)
        (fs, ss), (fc, sc) = t["splu"], t["cholmod"]
        print(f"| {n} | {pores} | {fs:.0f} | {fc:.0f} | {ss:.2f} | {sc:.2f} | "
              f"{(fc + 100 * sc) / (fs + 100 * ss):.2f} |", flush=True)


if __name__ == "__main__":
    main()
