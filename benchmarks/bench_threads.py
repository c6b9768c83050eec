"""Speed-up of the threaded kernels, 1 thread against 2 (run by hand; prints a table).

    python benchmarks/bench_threads.py [--sizes 1000 8000] [--rounds 6] [--threads 2]

Set-up of the reference campaigns at I_v = 0.2 (η from I = 0.14): normal + shear
lubrication on the periodic regular triangulation's pairs, rolling and twist off, dashpots
by backward Euler (the default). One Simulation per N; its steps are timed in blocks that
alternate between 1 and `--threads` threads (suspsim.threads.set_threads) within one run,
so that both see the same state and, block by block, the same load of a shared machine.
Per phase (contacts: the sphere and plate contact forces; lubrication: the pair
forces; implicit solve: blocks, preconditioner, conjugate gradients, per-pair dashpot
forces; CG kernel: the conjugate gradients alone, part of the solve; leapfrog: plate and
spheres; other: the rest, i.e. re-meshes, neighbour list checks and rebuilds, time step)
it prints the median ms/step and the median of the block-by-block ratios, with the load
average before and after. Two gauges of what the machine gives at the moment: before each
block, an embarrassingly parallel compute-bound loop (its speed-up is the most threads can
gain then), and each block's process CPU time over its wall time (the cores it got).
Packings are prepared once and cached in results/bench/packings/.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict

import numba
import numpy as np
from numba import njit, prange

from suspsim import packings, threads
from suspsim._kernels import backward_euler as kbe
from suspsim.config import RunConfig
from suspsim.engine import Simulation
from suspsim.spec import build_simulation, resolve

CACHE = "results/bench/packings"
PHASES = ("contacts", "lubrication", "implicit solve", "CG kernel", "leapfrog", "other")


def config(n: int) -> RunConfig:
    return RunConfig.model_validate({
        "geometry": {"n_particles": n},
        "loading": {"viscous_number": 0.2, "strain": 5.0},
        "hydrodynamics": {"rolling": False, "twist": False},
        "numerics": {"lubrication_integration": "implicit"},
    })


class Timers:
    """Wall time per phase, accumulated by wrappers around the Simulation's methods."""

    def __init__(self):
        self.t = defaultdict(float)

    def wrap(self, name, fn):
        def timed(*args, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                self.t[name] += time.perf_counter() - t0
        return timed


def instrument(sim: Simulation, timers: Timers) -> None:
    contacts, lub = sim.terms[0], sim.terms[1]
    contacts.add_forces = timers.wrap("contacts", contacts.add_forces)
    lub.add_forces = timers.wrap("lubrication", lub.add_forces)
    sim.integrator.solve = timers.wrap("implicit solve", sim.integrator.solve)
    sim.advance = timers.wrap("leapfrog", sim.advance)
    # the CG kernels are looked up in their module at each call
    kbe.solve_backward_euler = timers.wrap("CG kernel", kbe.solve_backward_euler)
    kbe.solve_backward_euler_threaded = timers.wrap("CG kernel",
                                                   kbe.solve_backward_euler_threaded)


@njit(cache=True, parallel=True)
def _calibration(chunks, n):
    """An embarrassingly parallel, compute-bound loop: what 2 threads can gain at most on
    the machine as loaded at the moment."""
    part = np.zeros(chunks)
    for c in prange(chunks):
        acc = 0.0
        for k in range(c * n // chunks, (c + 1) * n // chunks):
            acc += np.sin(k * 1e-3)
        part[c] = acc
    return part.sum()


def calibration(chunks: int) -> float:
    """Wall time [ms] of _calibration over 4e6 terms."""
    t0 = time.perf_counter()
    _calibration(chunks, 4_000_000)
    return 1e3 * (time.perf_counter() - t0)


def block(sim: Simulation, timers: Timers, steps: int) -> dict[str, float]:
    """ms/step of each phase over `steps` steps, the process's CPU time over the wall time
    (the cores it actually got) and the calibration loop's time just before."""
    cal = calibration(threads.kernel_threads())
    timers.t.clear()
    t0 = time.perf_counter()
    c0 = time.process_time()
    for _ in range(steps):
        sim.step()
    total = time.perf_counter() - t0
    out = {k: 1e3 * timers.t[k] / steps for k in PHASES if k != "other"}
    out["total"] = 1e3 * total / steps
    out["cores"] = (time.process_time() - c0) / total
    out["calibration"] = cal
    out["other"] = out["total"] - sum(out[k] for k in ("contacts", "lubrication",
                                                        "implicit solve", "leapfrog"))
    return out


def measure(n: int, rounds: int, steps: int, many: int) -> None:
    spec = resolve(config(n))
    sim = build_simulation(spec, packings.prepare(spec, CACHE).state(spec.density))
    timers = Timers()
    instrument(sim, timers)
    for t in (1, many):  # compile or load the kernels, leave the start-up
        threads.set_threads(t)
        calibration(t)
        block(sim, timers, 50)
    times = {1: [], many: []}
    for r in range(rounds):
        order = (1, many) if r % 2 == 0 else (many, 1)  # neither always first
        for t in order:
            threads.set_threads(t)
            times[t].append(block(sim, timers, steps))
    threads.set_threads(1)
    lub = sim.terms[1]
    print(f"\nN = {n}: {len(lub.li)} lubrication pairs, {len(sim.contacts.pi)} in the "
          f"contact list, {rounds} rounds of {steps} steps per thread count")
    print(f"| phase | ms/step, 1 thread | ms/step, {many} threads | speed-up |")
    print("|---|---|---|---|")
    for k in (*PHASES, "total", "calibration"):
        one = np.median([b[k] for b in times[1]])
        two = np.median([b[k] for b in times[many]])
        ratio = np.median([a[k] / b[k] for a, b in zip(times[1], times[many])])
        what = "calibration loop [ms]" if k == "calibration" else k
        print(f"| {what} | {one:.3f} | {two:.3f} | {ratio:.2f} |")
    cores = {t: np.median([b["cores"] for b in times[t]]) for t in times}
    print(f"CPU time / wall time of the process: {cores[1]:.2f} on 1 thread, "
          f"{cores[many]:.2f} on {many} (the cores it got); block ratios of the total: "
          + ", ".join(f"{a['total'] / b['total']:.2f}" for a, b in zip(times[1], times[many])))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=None,
                        help="steps per block (default: the re-mesh interval, so that every "
                        "block holds the same number of scheduled re-meshes)")
    args = parser.parse_args()
    steps = args.steps or RunConfig().hydrodynamics.remesh_interval
    load0 = os.getloadavg()
    t0 = time.time()
    threads.set_threads(args.threads)  # starts numba's threading layer
    print(f"threading layer {numba.threading_layer()}; {os.cpu_count()} cores; load average "
          "(1, 5, 15 min) "
          f"{load0[0]:.2f}, {load0[1]:.2f}, {load0[2]:.2f}")
    threads.set_threads(1)
    for n in args.sizes:
        measure(n, args.rounds, steps, args.threads)
    load1 = os.getloadavg()
    print(f"\nload average after ({time.time() - t0:.0f} s): {load1[0]:.2f}, {load1[1]:.2f}, "
          f"{load1[2]:.2f}")


if __name__ == "__main__":
    main()
