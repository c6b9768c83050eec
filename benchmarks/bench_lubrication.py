"""Cost of contacts + normal + shear lubrication per step (run by hand; prints a table).

    python benchmarks/bench_lubrication.py [--sizes 1000 8000] [--steps 1000] [--pairs delaunay]

Set-up of docs/model.md §7 at I_v = 0.2 (η from I = 0.14), rolling and twist off, pairs from
the periodic regular triangulation rebuilt every 100 steps (the default) or by cutoff.
Prints seconds per step and where the time goes (contact forces, lubrication forces,
re-meshing including the time-step update, integration and the rest), and the same for
the dry model on the same packing, whose ratio is the cost of lubrication.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from dataclasses import replace

from suspsim import packings
from suspsim.config import RunConfig
from suspsim.engine import Simulation
from suspsim.spec import build_simulation, resolve

CACHE = "results/bench/packings"


class Timed:
    """Wraps a method of an object and adds its wall time to a counter."""

    def __init__(self, obj, name, totals, key):
        self.f = getattr(obj, name)
        self.totals, self.key = totals, key
        setattr(obj, name, self)

    def __call__(self, *args, **kw):
        t = time.perf_counter()
        out = self.f(*args, **kw)
        self.totals[self.key] = self.totals.get(self.key, 0.0) + time.perf_counter() - t
        return out


def build(n: int, pairs: str, wet: bool) -> Simulation:
    cfg = RunConfig.model_validate({
        "geometry": {"n_particles": n},
        "loading": {"viscous_number": 0.2},
        "hydrodynamics": {"pairs": pairs, "rolling": False, "twist": False},
    })
    spec = resolve(cfg)
    packing = packings.prepare(spec, CACHE)
    if not wet:  # the same packing and loading without the fluid
        spec = replace(spec, terms=())
    return build_simulation(spec, packing.state(spec.density))


def measure(n: int, steps: int, pairs: str, wet: bool) -> dict:
    sim = build(n, pairs, wet)
    for _ in range(200):
        sim.step()
    totals: dict[str, float] = {}
    for term in sim.terms[1:]:
        Timed(term, "add_forces", totals, "lubrication")
        Timed(term, "on_remesh", totals, "re-mesh + dt")
    Timed(sim.contacts, "rebuild", totals, "neighbour list + dt")
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    wall = time.perf_counter() - t0
    pairs_n = len(sim.terms[1].li) if wet else 0
    return {"n": n, "wet": wet, "per_step": wall / steps, "totals": totals, "wall": wall,
            "pairs": pairs_n, "dt": sim.dt}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--pairs", default="delaunay", choices=["delaunay", "cutoff"])
    args = parser.parse_args()
    print("| N | model | ms/step | lubrication forces | re-mesh + dt | neighbour list + dt "
          "| rest (contacts, integration) | lubrication pairs | dt [s] | ratio to dry |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        steps = args.steps if n <= 2000 else max(200, args.steps // 8)
        dry = measure(n, steps, args.pairs, wet=False)
        wet = measure(n, steps, args.pairs, wet=True)
        for r in (dry, wet):
            share = {k: v / r["wall"] for k, v in r["totals"].items()}
            rest = 1 - sum(share.values())
            print(f"| {n} | {'contacts + lub (' + args.pairs + ')' if r['wet'] else 'dry'} "
                  f"| {1e3 * r['per_step']:.3f} | {share.get('lubrication', 0):.0%} "
                  f"| {share.get('re-mesh + dt', 0):.0%} | {share.get('neighbour list + dt', 0):.0%} "
                  f"| {rest:.0%} | {r['pairs']} | {r['dt']:.2e} "
                  f"| {r['per_step'] / dry['per_step']:.2f} |")


if __name__ == "__main__":
    main()
