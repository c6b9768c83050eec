"""Stability of the explicit DEM-PFV coupling at small permeability factor α (prints a table).

    python benchmarks/pfv_stability.py [--n 300] [--steps 3000] [--alphas 100 1 0.1 0.01]

Short shear runs of the set-up of docs/model.md §7 at I_v = 0.2 (normal + shear lubrication,
pore pressure, re-mesh every 100 steps), for each α with the engine's drag-rate time-step
guard as it is and with it disabled (PoreFlow.add_limits replaced by a no-op in this
script only). Per run: dt, the drag rate λ the guard estimates (power iteration over the
free spheres and the top plate's y velocity) and that of the top plate alone (its own
rigid-body mode: the fluid force on the plate and its glued layer when they move in y
alone, over the plate mass), dt·max(λ) (the explicit update of a drag is stable for
dt λ < 2), and whether the run stays finite and bounded:
max |v|/V over the free spheres (V the relative plate speed), max |p|/P, max |ΔH|/H.
A run is stopped as diverged once a value is not finite or |v| > 100 V, and as an error
when the engine refuses the state (a sphere thrown out of the cell).

--plate-mass scales the top plate's mass (units of its glued layer's mass, the default):
a light plate has a fast drag mode of its own, which the guard must see too.

Findings (N = 300, 3000 steps): λ ∝ 1/α (2.1e4/s at α = 1); the drag-free time step
(1.7e-5 s, contacts and lubrication) is unstable from α ≈ 0.2 down (dt λ > 2: diverged
within 4-12 steps at α = 0.1 and 0.01), and the guard's dt = 0.2/λ keeps every α stable.
With a plate 100x lighter than its glued layer, the plate's own rate is ~30x the
spheres': the guard needed the plate's y velocity among its degrees of freedom.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from suspsim import packings, runner
from suspsim.config import RunConfig
from suspsim.physics.pore_flow import PoreFlow
from suspsim.spec import resolve

CACHE = "results/bench/packings"


def shear_run(n: int, alpha: float) -> runner.ShearRun:
    cfg = RunConfig.model_validate({
        "geometry": {"n_particles": n},
        "loading": {"viscous_number": 0.2},
        "hydrodynamics": {"rolling": False, "twist": False, "pore_pressure": True,
                          "permeability_factor": alpha},
    })
    spec = resolve(cfg)
    return runner.ShearRun(spec, packings.prepare(spec, CACHE))


def plate_drag_rate(sim, pfv: PoreFlow) -> float:
    """Fluid force on the top plate and its glued spheres [N] per unit y velocity of them
    (all else at rest), over the plate mass [1/s]: the rate of the plate's own mode."""
    k = int((sim.state.group == 0).sum())
    return pfv.drag_operator(sim, np.zeros((k, 3)), 1.0)[1]


def run_one(n: int, alpha: float, guard: bool, steps: int, plate_factor: float = 1.0
            ) -> dict:
    saved = PoreFlow.add_limits
    if not guard:
        PoreFlow.add_limits = lambda self, *args: None  # local hack: no drag limit
    try:
        run = shear_run(n, alpha)
        sim = run.sim
        pfv = next(t for t in sim.terms if isinstance(t, PoreFlow))
        if plate_factor != 1.0:  # a lighter (or heavier) top plate than its glued layer
            sim.plates.plate_mass *= plate_factor
            pfv._lambda = None
            sim.update_dt()
        lam = pfv.drag_rate(sim)
        lam_plate = plate_drag_rate(sim, pfv)
        s = sim.state
        dt0, h0 = sim.dt, s.height
        free = s.group == 0
        v_max = p_max = dh_max = 0.0
        status, t0, done = "stable", time.perf_counter(), 0
        for k in range(steps):
            try:
                sim.step()
            except ValueError as err:  # e.g. a sphere thrown out of the cell
                status = f"error: {str(err)[:40]}"
                break
            done = k + 1
            speed = float(np.sqrt(np.max(np.sum(s.v[free] ** 2, axis=1))))
            v_max = max(v_max, speed / sim.state.plate_speed)
            p_max = max(p_max, float(np.max(np.abs(pfv.pressure))) / sim.plates.pressure)
            dh_max = max(dh_max, abs(s.height - h0) / h0)
            if not (np.isfinite(speed) and np.isfinite(p_max) and np.isfinite(s.height)):
                status = "not finite"
                break
            if v_max > 100.0:
                status = "diverged"
                break
        return dict(alpha=alpha, guard=guard, dt=dt0, dt_end=sim.dt, lam=lam,
                    lam_plate=lam_plate, steps=done, status=status, v=v_max, p=p_max,
                    dh=dh_max, seconds=time.perf_counter() - t0)
    finally:
        PoreFlow.add_limits = saved


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=300)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--alphas", type=float, nargs="+", default=[100.0, 1.0, 0.1, 0.01])
    parser.add_argument("--plate-mass", type=float, nargs="+", default=[1.0, 0.01],
                        help="top plate masses, in units of its glued layer's mass")
    args = parser.parse_args()
    print(f"N = {args.n}, I_v = 0.2, {args.steps} steps")
    print("| α | plate mass | guard | dt [s] | λ guard [1/s] | λ plate alone [1/s] | dt·max λ | steps "
          "| result | max |v|/V | max |p|/P | max |ΔH|/H |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for factor in args.plate_mass:
        for alpha in args.alphas:
            for guard in (True, False):
                r = run_one(args.n, alpha, guard, args.steps, factor)
                print(f"| {r['alpha']:g} | {factor:g} | {'on' if r['guard'] else 'off'} "
                      f"| {r['dt']:.2e} "
                      f"| {r['lam']:.3g} | {r['lam_plate']:.3g} "
                      f"| {r['dt'] * max(r['lam'], r['lam_plate']):.3g} | {r['steps']} "
                      f"| {r['status']} | {r['v']:.3g} | {r['p']:.3g} | {r['dh']:.3g} |",
                      flush=True)


if __name__ == "__main__":
    main()
