"""Throughput of the dry contact model (run by hand; prints a table).

    python benchmarks/bench_dem.py [--sizes 1000 8000] [--steps 3000]

For each N: particle-steps per second of full shear steps at the given I (contacts, plates, integration,
neighbour rebuilds) on one core, the split of the time between force evaluation,
integration and rebuilds, and the wall time per unit strain of the docs/model.md §7 set-up
(dry, at I = 0.14 and at the dry reference I = 0.005). Packings are prepared once and
cached in results/bench/packings/.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")


from suspsim import packings
from suspsim.config import RunConfig
from suspsim.engine import Simulation
from suspsim.spec import build_simulation, resolve

CACHE = "results/bench/packings"


def simulation(n: int, inertial_number: float) -> tuple[RunConfig, Simulation]:
    cfg = RunConfig.model_validate(
        {"geometry": {"n_particles": n}, "loading": {"inertial_number": inertial_number}}
    )
    t0 = time.perf_counter()
    spec = resolve(cfg)
    packing = packings.prepare(spec, CACHE)
    dt_prep = time.perf_counter() - t0
    if dt_prep > 1:
        print(f"  (prepared N = {n} in {dt_prep:.0f} s, cached)")
    return cfg, build_simulation(spec, packing.state(spec.density))


def measure(n: int, steps: int, inertial_number: float) -> dict:
    cfg, sim = simulation(n, inertial_number)
    for _ in range(300):  # leave the start-up, compile everything
        sim.step()
    t_force = t_adv = 0.0
    rebuilds0 = sim.contacts.n_rebuilds
    t0 = time.perf_counter()
    for _ in range(steps):
        a = time.perf_counter()
        sim.compute_forces()
        b = time.perf_counter()
        sim.advance()
        c = time.perf_counter()
        t_force += b - a
        t_adv += c - b
    wall = time.perf_counter() - t0
    per_strain = {}
    for i_number in (0.14, 0.005):
        rate = cfg.model_copy(
            update={"loading": cfg.loading.model_copy(update={"inertial_number": i_number})}
        ).shear_rate()
        steps_per_strain = 1.0 / (rate * sim.dt)
        per_strain[i_number] = steps_per_strain * wall / steps
    return {
        "n": n, "steps": steps, "wall": wall, "psteps": n * steps / wall,
        "force_share": t_force / wall, "advance_share": t_adv / wall,
        "rebuild_every": steps / max(1, sim.contacts.n_rebuilds - rebuilds0),
        "pairs_per_sphere": len(sim.contacts.pi) / n,
        "coordination": sim.contacts.sample(sim)["coordination"],
        "dt": sim.dt, "per_strain": per_strain,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--inertial-number", type=float, default=0.005,
                        help="I of the measured shear (0.005: the dense dry reference)")
    args = parser.parse_args()
    rows = [measure(n, args.steps if n <= 2000 else max(300, args.steps // 6),
                    args.inertial_number) for n in args.sizes]
    print()
    print("| N | steps | particle-steps/s | forces | advance (incl. rebuilds) | steps per rebuild "
          "| pairs/sphere | contacts/free sphere | dt [s] | wall s/strain at I=0.14 | at I=0.005 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['n']} | {r['steps']} | {r['psteps']:.3g} | {r['force_share']:.0%} "
              f"| {r['advance_share']:.0%} | {r['rebuild_every']:.0f} "
              f"| {r['pairs_per_sphere']:.1f} | {r['coordination']:.2f} | {r['dt']:.2e} "
              f"| {r['per_strain'][0.14]:.1f} | {r['per_strain'][0.005]:.0f} |")


if __name__ == "__main__":
    main()
