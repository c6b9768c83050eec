"""The fluid drag-rate estimate of the time step, warm against cold (run by hand; prints a
table).

    python benchmarks/drag_rate.py [--n 1000] [--remeshes 6] [--interval 100]

Set-up of bench_vs_yade.py's coupled row (defaults, pore pressure at α = 100, I_v = 0.2).
Along a run, every `--interval` steps: PoreFlow.drag_rate as the run makes it (from the
last estimate's dominant mode, stopping on DRAG_STOP), then the same from the random start
with all DRAG_ITERATIONS iterations (the estimate of a run's first mesh, and of every mesh
before 16 Dec). Prints both rates, their ratio, the iterations and CPU ms of each, the time
step and 1/λ. A growth ratio approaches the dominant rate from below, so the larger of two
estimates is the closer one.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from bench_vs_yade import CACHE, config

from suspsim import packings
from suspsim.physics import pore_flow
from suspsim.spec import build_simulation, resolve


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--remeshes", type=int, default=6)
    parser.add_argument("--interval", type=int, default=100)
    args = parser.parse_args()
    spec = resolve(config(args.n, "pfv", "defaults", args.interval))
    sim = build_simulation(spec, packings.prepare(spec, CACHE).state(spec.density))
    term = next(t for t in sim.terms if isinstance(t, pore_flow.PoreFlow))
    print(f"N = {args.n}, pore pressure α = 100, re-mesh every {args.interval} steps")
    print("| step | warm λ [1/s] | iterations | CPU ms | cold λ [1/s] | iterations | CPU ms "
          "| warm / cold | dt [s] | 1/λ [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for _ in range(args.remeshes):
        for _ in range(args.interval):
            sim.step()
        mode, before = term._drag_mode.copy(), term.drag_iterations
        t0 = time.process_time()
        warm = term.drag_rate(sim)
        t1 = time.process_time()
        its = term.drag_iterations - before
        t2 = time.process_time()
        cold = term.drag_rate(sim, cold=True)
        t3 = time.process_time()
        term._drag_mode = mode  # the run goes on from its own estimate
        print(f"| {sim.n_steps} | {warm:.5g} | {its} | {1e3 * (t1 - t0):.0f} | {cold:.5g} | "
              f"{pore_flow.DRAG_ITERATIONS} | {1e3 * (t3 - t2):.0f} | {warm / cold:.4f} | "
              f"{sim.dt:.3g} | {1 / warm:.3g} |")


if __name__ == "__main__":
    main()
