"""Time step and cost of the implicit lubrication dashpots (run by hand; prints tables).

    python benchmarks/bench_implicit.py steps [--n 1000] [--steps 300] [--mode threshold]
    python benchmarks/bench_implicit.py shear [--n 300] [--strain 2] [--rolling]

`steps`: set-up of the reference campaigns at I_v = 0.2 (η from I = 0.14), normal + shear
lubrication with rolling off, then rolling on with lead 3/5 (twist off), pairs from the
periodic regular triangulation. For each lubrication_integration it prints dt, ms/step
(the schemes are timed in turns, twice, and the lower time kept: the machine is shared),
the conjugate-gradient iterations per step and the cost of a unit strain, ms/step/(γ̇ dt).

`shear`: a short run (runner.shear, samples every 0.01 of strain) per scheme from the same
packing; prints μ and φ averaged over strain bins, the means over the second half with
their batch-means errors, and Σ τ_shares / T_x.
"""

from __future__ import annotations

import argparse
import itertools
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from suspsim import packings, runner
from suspsim.config import RunConfig
from suspsim.engine import Simulation
from suspsim.schema import STRESS_TERMS
from suspsim.spec import build_simulation, resolve
from suspsim.steady import batch_means

CACHE = "results/bench/packings"
SCHEMES = ("explicit", "implicit", "implicit_block")


def config(n: int, scheme: str, rolling: bool, mode: str, strain: float = 5.0,
           iv: float = 0.2) -> RunConfig:
    return RunConfig.model_validate({
        "geometry": {"n_particles": n},
        "material": {"roughness_mode": mode},
        "loading": {"viscous_number": iv, "strain": strain},
        "hydrodynamics": {"rolling": rolling, "twist": False, "rolling_coefficient": 0.6},
        "numerics": {"lubrication_integration": scheme},
    })


def build(cfg: RunConfig) -> Simulation:
    spec = resolve(cfg)
    return build_simulation(spec, packings.prepare(spec, CACHE).state(spec.density))


def time_steps(sim: Simulation, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    return (time.perf_counter() - t0) / steps


def steps_table(args) -> None:
    print("| terms | integration | dt [s] | ms/step | CG iterations/step | s per unit strain "
          "| gain |")
    print("|---|---|---|---|---|---|---|")
    for rolling in (False, True):
        sims = {}
        for scheme in SCHEMES:
            sims[scheme] = build(config(args.n, scheme, rolling, args.mode))
            time_steps(sims[scheme], 100)  # compile, settle
        best = {k: np.inf for k in SCHEMES}
        for _ in range(2):  # in turns, the lower time kept
            for scheme, sim in sims.items():
                solver = sim.integrator
                solver.solver_calls = solver.solver_iterations = 0
                best[scheme] = min(best[scheme], time_steps(sim, args.steps))
        rate = config(args.n, "explicit", rolling, args.mode).rates().shear_rate
        ref = None
        for scheme, sim in sims.items():
            solver = sim.integrator
            cost = best[scheme] / (rate * sim.dt)
            ref = ref or cost
            its = (solver.solver_iterations / solver.solver_calls
                   if getattr(solver, "solver_calls", 0) else 0.0)
            terms = "normal + shear" + (" + rolling 3/5" if rolling else "")
            print(f"| {terms} | {scheme} | {sim.dt:.3g} | {1e3 * best[scheme]:.2f} | {its:.1f} "
                  f"| {cost:.1f} | {ref / cost:.2f} |")


def shear_table(args) -> None:
    runs = {}
    for scheme in args.schemes:
        cfg = config(args.n, scheme, args.rolling, args.mode, strain=args.strain)
        packing = packings.prepare(resolve(cfg), CACHE)
        t0 = time.perf_counter()
        samples, sim = runner.shear(resolve(cfg), packing)
        runs[scheme] = (samples, time.perf_counter() - t0, sim)
    edges = np.arange(0.0, args.strain + 1e-9, args.bin)
    print(f"N = {args.n}, I_v = 0.2, rolling {'on (3/5)' if args.rolling else 'off'}, "
          f"{args.mode} mode; wall time: " + ", ".join(
              f"{k} {w:.0f} s ({sim.n_steps} steps, dt {sim.dt:.3g} s)"
              for k, (_, w, sim) in runs.items()))
    print("| strain | " + " | ".join(f"μ {k}" for k in runs) + " | "
          + " | ".join(f"φ {k}" for k in runs) + " |")
    print("|---" * (1 + 2 * len(runs)) + "|")
    for lo, hi in itertools.pairwise(edges):
        row = []
        for name in ("mu", "phi"):
            for samples, _, _ in runs.values():
                sel = (samples["strain"] >= lo) & (samples["strain"] < hi)
                row.append(f"{samples[name][sel].mean():.4f}")
        print(f"| {lo:.2f}–{hi:.2f} | " + " | ".join(row) + " |")
    print("\nsecond half of the run (mean ± batch-means error), Σ τ_shares / T_x:")
    for scheme, (samples, _, _) in runs.items():
        sel = samples["strain"] >= 0.5 * args.strain
        out = []
        for name in ("mu", "phi", "T_y"):
            mean, err = batch_means(samples[name][sel])
            out.append(f"{name} {mean:.4f} ± {err:.4f}")
        tau = sum(samples[f"tau_{t}"][sel] for t in STRESS_TERMS).mean()
        shares = ", ".join(f"{t} {samples[f'tau_{t}'][sel].mean() / samples['T_x'][sel].mean():.3f}"
                           for t in STRESS_TERMS)
        print(f"{scheme}: " + ", ".join(out) + f", Σ τ / T_x {tau / samples['T_x'][sel].mean():.3f}"
              f" ({shares})")


def main() -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="what", required=True)
    a = sub.add_parser("steps")
    a.add_argument("--n", type=int, default=1000)
    a.add_argument("--steps", type=int, default=300)
    a.add_argument("--mode", default="threshold", choices=["threshold", "offset"])
    b = sub.add_parser("shear")
    b.add_argument("--n", type=int, default=300)
    b.add_argument("--strain", type=float, default=2.0)
    b.add_argument("--bin", type=float, default=0.25)
    b.add_argument("--rolling", action="store_true")
    b.add_argument("--mode", default="threshold", choices=["threshold", "offset"])
    b.add_argument("--schemes", nargs="+", default=list(SCHEMES), choices=SCHEMES)
    args = parser.parse_args()
    steps_table(args) if args.what == "steps" else shear_table(args)


if __name__ == "__main__":
    main()
