"""The cost of one re-mesh in steady shear, by part, on the set-up of bench_vs_yade.py.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_remesh.py [--sizes 1000 8000] [--repeat 5]
        [--shear-steps 1500 300] [--cache DIR] [--pfv]

For each N: the bench_vs_yade.py packing (`defaults`, lub, I = 0.14, I_v = 0.2), sheared
for --shear-steps steps (once: the state, with the lubrication pairs of its last re-mesh,
is stored in the cache as remesh_state_<N>_<steps>.npz, so that several checkouts time the
same configuration). Then, --repeat times, the lowest kept [CPU ms]:

- triangulation: triangulate() of the state (periodic images, Qhull, certification);
- pairs: the sphere pairs of that triangulation (edge extraction and dedupe);
- lubrication on_remesh: the term's re-selection of its pairs on a mesh whose
  triangulation is already made (its pairs not yet: they are part of it), with the
  carry-over of the Maxwell forces from the stored pairs;
- pore flow on_remesh (--pfv): pore geometry, conductances, factorisation, force weights;
- total: triangulation + the terms' on_remesh.

Also prints a digest of the pair set and the carried history, so that two checkouts can be
checked to give the same pairs, in the same order, with the same history.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).parent))

import numpy as np
from bench_vs_yade import CACHE, config

from suspsim import packings
from suspsim.physics.lubrication import Lubrication
from suspsim.physics.pfv.triangulation import triangulate
from suspsim.physics.pore_flow import PoreFlow
from suspsim.physics.remesh import Mesh
from suspsim.spec import build_simulation, resolve

STATE_FIELDS = ("x", "v", "omega", "radius", "mass", "inertia", "group", "length", "width",
                "height", "plate_vy", "plate_speed", "plate_accel", "time", "strain")


def simulation(n: int, model: str, cache: str):
    spec = resolve(config(n, model, "defaults", 100))
    return build_simulation(spec, packings.prepare(spec, cache).state(spec.density))


def term(sim, kind):
    return next(t for t in sim.terms if isinstance(t, kind))


def sheared_state(n: int, steps: int, cache: str) -> dict:
    """The state after `steps` steps of shear from the packing, with the lubrication pairs
    (li, lj) and Maxwell forces f_normal of its last re-mesh; made once, then read."""
    path = Path(cache) / f"remesh_state_{n}_{steps}.npz"
    if not path.exists():
        sim = simulation(n, "lub", cache)
        for _ in range(steps):
            sim.step()
        lub = term(sim, Lubrication)
        data = {k: np.asarray(getattr(sim.state, k)) for k in STATE_FIELDS}
        data |= {"li": lub.li, "lj": lub.lj, "f_normal": lub.f_normal}
        np.savez(path, **data)
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def load_into(sim, data: dict) -> None:
    for k in STATE_FIELDS:
        v = data[k]
        setattr(sim.state, k, v[()] if v.ndim == 0 else v.copy())


def best_of(repeat: int, setup, run) -> tuple[float, object]:
    """Lowest CPU time [ms] of run(setup()) over `repeat` calls, and the last result (CPU
    time: on a shared machine it is the part of the wall time that is this process's)."""
    best, out = np.inf, None
    for _ in range(repeat):
        arg = setup()
        t = time.process_time()
        out = run(arg)
        best = min(best, time.process_time() - t)
    return 1e3 * best, out


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:12]


def measure(n: int, steps: int, repeat: int, cache: str, pfv: bool) -> dict:
    data = sheared_state(n, steps, cache)
    sim = simulation(n, "lub", cache)
    load_into(sim, data)
    s = sim.state
    out = {}
    out["triangulation"], tri = best_of(
        repeat, lambda: None,
        lambda _: triangulate(s.x, s.radius, s.length, s.width, s.height))

    def fresh_tri(_=None):
        return triangulate(s.x, s.radius, s.length, s.width, s.height)

    out["pairs"], pairs = best_of(repeat, fresh_tri, lambda t: t.sphere_pairs())
    lub = term(sim, Lubrication)

    def fresh_mesh():
        mesh = Mesh(s.x.copy(), s, s.height)
        mesh._tri = tri.__class__(**{f: getattr(tri, f) for f in (
            "points", "weights", "n_spheres", "plate", "tets", "shifts", "length", "width",
            "height", "joggled", "band", "n_extended", "_centre_hint")})
        lub.li, lub.lj, lub.f_normal = data["li"], data["lj"], data["f_normal"].copy()
        return mesh

    out["lubrication on_remesh"], _ = best_of(repeat, fresh_mesh,
                                              lambda m: lub.on_remesh(sim, m))
    out["pairs kept"] = len(lub.li)
    out["digest"] = digest(tri.tets, tri.shifts, pairs[0], pairs[1], lub.li, lub.lj,
                           lub.f_normal)
    if pfv:
        psim = simulation(n, "pfv", cache)
        load_into(psim, data)
        pore = term(psim, PoreFlow)
        out["pore flow on_remesh"], _ = best_of(repeat, fresh_mesh,
                                                lambda m: pore.on_remesh(psim, m))
    # the term's on_remesh makes the pairs of its (fresh) triangulation: "pairs" is part of it
    out["total"] = out["triangulation"] + out["lubrication on_remesh"] + out.get(
        "pore flow on_remesh", 0.0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    ap.add_argument("--shear-steps", type=int, nargs="+", default=[1500],
                    help="steps of shear before the timed re-mesh, one per size (the last "
                         "one for the sizes beyond)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cache", default=CACHE)
    ap.add_argument("--pfv", action="store_true", help="time the pore flow's on_remesh too")
    args = ap.parse_args()
    parts = ["triangulation", "pairs", "lubrication on_remesh"] + (
        ["pore flow on_remesh"] if args.pfv else []) + ["total"]
    print("| N | shear steps | " + " | ".join(f"{p} [ms]" for p in parts)
          + " | pairs | digest | load |")
    print("|---" * (len(parts) + 5) + "|")
    for k, n in enumerate(args.sizes):
        steps = args.shear_steps[min(k, len(args.shear_steps) - 1)]
        r = measure(n, steps, args.repeat, args.cache, args.pfv)
        print(f"| {n} | {steps} | " + " | ".join(f"{r[p]:.1f}" for p in parts)
              + f" | {r['pairs kept']} | {r['digest']} | {os.getloadavg()[0]:.2f} |",
              flush=True)


if __name__ == "__main__":
    main()
