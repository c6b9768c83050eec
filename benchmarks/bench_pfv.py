"""Cost of the DEM-PFV coupling (run by hand; prints a table).

    python benchmarks/bench_pfv.py [--sizes 1000 8000] [--steps 400] [--remesh 100 1000]

Set-up of docs/model.md §7 at I_v = 0.2, α = 100, normal + shear lubrication, re-mesh every
100 steps. For each N: the cost of one re-mesh of the coupled model (triangulation,
geometry, factorisation, force matrix, drag-rate estimate) and of one coupled step
(right-hand side, solve, forces), and ms per full step with and without the coupling,
whose ratio is the cost of the pore pressure.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from suspsim import packings, runner
from suspsim.config import RunConfig
from suspsim.physics.pore_flow import PoreFlow
from suspsim.spec import resolve

CACHE = "results/bench/packings"


def coupled_after(n: int, steps: int = 5):
    """(Simulation, its PoreFlow term) of the coupled run after `steps` steps: a sheared
    mesh for the benchmarks of the pore-pressure phases and solvers."""
    sim = shear_run(n, coupled=True).sim
    for _ in range(steps):
        sim.step()
    return sim, next(t for t in sim.terms if isinstance(t, PoreFlow))


def shear_run(n: int, coupled: bool, remesh: int = 100) -> runner.ShearRun:
    cfg = RunConfig.model_validate({
        "geometry": {"n_particles": n},
        "loading": {"viscous_number": 0.2},
        "hydrodynamics": {"rolling": False, "twist": False, "pore_pressure": coupled,
                          "permeability_factor": 100.0, "remesh_interval": remesh},
    })
    spec = resolve(cfg)
    return runner.ShearRun(spec, packings.prepare(spec, CACHE))


def per_step(sim, steps: int) -> float:
    for _ in range(20):
        sim.step()
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    return (time.perf_counter() - t0) / steps


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    parser.add_argument("--steps", type=int, default=400)
    # 100: the target's set-up; 1000: YADE's default rebuild interval (the remesh on a
    # displacement of 0.3 a_min still applies)
    parser.add_argument("--remesh", type=int, nargs="+", default=[100])
    args = parser.parse_args()
    print("| N | re-mesh interval | re-mesh with PFV [s] | coupled step: rhs + solve + forces "
          "[ms] | ms/step uncoupled | ms/step coupled | ratio | pores | dt [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n, remesh in ((n, r) for n in args.sizes for r in args.remesh):
        # at least two re-meshes inside the timed steps, so that their cost is averaged in
        steps = max(args.steps if n <= 2000 else max(100, args.steps // 4), 2 * remesh)
        plain = shear_run(n, coupled=False, remesh=remesh).sim
        t_plain = per_step(plain, steps)
        sim = shear_run(n, coupled=True, remesh=remesh).sim
        pfv = next(t for t in sim.terms if isinstance(t, PoreFlow))
        t0 = time.perf_counter()
        pfv.on_remesh(sim, sim.remesh.remesh(sim.state))  # includes the time-step update and its drag-rate estimate
        t_mesh = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(20):
            pfv.add_forces(sim)
        t_coupled_part = (time.perf_counter() - t0) / 20
        t_full = per_step(sim, steps)
        print(f"| {n} | {remesh} | {t_mesh:.3f} | {1e3 * t_coupled_part:.2f} | {1e3 * t_plain:.2f} "
              f"| {1e3 * t_full:.2f} | {t_full / t_plain:.2f} | {pfv.geom.n_pores} "
              f"| {sim.dt:.2e} |")


if __name__ == "__main__":
    main()
