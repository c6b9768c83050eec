"""Cost of the DEM-PFV pore geometry and pressure system (run by hand; prints a table).

    python benchmarks/bench_pfv_geometry.py [--sizes 1000 8000] [--reps 5] [--colamd]

For each N, on the compacted packing cached by benchmarks/bench_dem.py in
results/bench/packings (generated with suspsim.packings.make_packing if absent, not saved):
wall seconds (best of --reps) of triangulate (for scale), pore_geometry, conductances,
volume_rate_matrix, building + factorising the pressure system (PressureSolver with
SuperLU on a nested-dissection ordering, and with CHOLMOD if cholespy is
importable), and one solve (E ẋ for a random sphere motion, then the back-substitution).
--colamd adds SuperLU with its default COLAMD ordering, for reference (slow at N = 8000:
~20 s). Sizes: pores, throats, nonzeros of the factors.
"""

from __future__ import annotations

import argparse
import glob
import time

import numpy as np
import scipy.sparse.linalg as spla

from suspsim.physics.pfv import triangulate
from suspsim.physics.pfv.geometry import conductances, pore_geometry, volume_rate_matrix
from suspsim.physics.pfv.solver import PressureSolver, cholmod_available

PACKINGS = "results/bench/packings"
BOUNDARY = {"top": ("pressure", 0.0), "bottom": ("no_flux", None)}


def packing(n):
    """(x, radius, cell, source) of a compacted packing of n spheres."""
    from suspsim.packings import Packing
    for path in sorted(glob.glob(f"{PACKINGS}/*.npz")):
        pk = Packing.load(path)
        if len(pk.radius) == n:
            return pk.x, pk.radius, (pk.length, pk.width, pk.height), path
    from suspsim.config import RunConfig
    from suspsim.packings import make_packing
    from suspsim.spec import resolve
    pk = make_packing(resolve(RunConfig.model_validate({"geometry": {"n_particles": n}})))
    return pk.x, pk.radius, (pk.length, pk.width, pk.height), "generated"


def best(fn, reps, *args, **kwargs):
    """(best wall time of fn(*args, **kwargs) over reps calls, its last result)."""
    times, out = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        times.append(time.perf_counter() - t0)
    return min(times), out


def factor_nnz(s):
    f = getattr(s._solve, "factor", None)
    if f is not None and hasattr(f, "L"):
        return f.L.nnz + f.U.nnz  # SuperLU: L and U
    owner = getattr(s._solve, "__self__", s._solve)
    if hasattr(owner, "L"):
        return 2 * owner.L().nnz  # CHOLMOD: L (×2 to compare with L + U)
    return -1


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--colamd", action="store_true")
    args = ap.parse_args()

    rows = []
    for n in args.sizes:
        x, radius, cell, source = packing(n)
        reps = args.reps if n <= 2000 else max(1, args.reps // 2)
        t_tri, tri = best(triangulate, reps, x, radius, *cell)
        t_geom, g = best(pore_geometry, reps, tri)
        t_k, k = best(conductances, reps, g, 1e-3)
        t_e, e = best(volume_rate_matrix, reps, tri)
        rng = np.random.default_rng(0)
        vel = np.zeros((len(tri.points), 3))
        vel[:tri.n_spheres] = rng.normal(size=(tri.n_spheres, 3))
        vel = vel.ravel()
        methods = ["splu"] + (["cholmod"] if cholmod_available() else [])
        for method in methods:
            t_fac, s = best(PressureSolver, reps if method == "cholmod" or n <= 2000 else 1,
                            tri, g, k, BOUNDARY, method=method)
            t_solve, _ = best(lambda s, e, v: s.solve(e @ v), max(reps, 5), s, e, vel)
            rows.append((n, source, g.n_pores, g.n_throats, t_tri, t_geom, t_k, t_e, method,
                         t_fac, s.factor_seconds, t_solve, factor_nnz(s)))
        if args.colamd:
            a = s.matrix[s.free][:, s.free].tocsc()
            t0 = time.perf_counter()
            lu = spla.splu(a)
            t_fac = time.perf_counter() - t0
            t_solve, _ = best(lambda lu, e, v: lu.solve(e @ v), 5, lu, e, vel)
            rows.append((n, source, g.n_pores, g.n_throats, t_tri, t_geom, t_k, t_e,
                         "splu-colamd", t_fac, t_fac, t_solve, lu.L.nnz + lu.U.nnz))

    head = (f"{'N':>6} {'pores':>7} {'throats':>8} {'triang s':>9} {'geom s':>8} "
            f"{'cond s':>8} {'E s':>8} {'method':>11} {'build+fac s':>11} {'fac s':>8} "
            f"{'solve s':>8} {'factor nnz':>11}")
    print(head)
    print("-" * len(head))
    for (n, source, t, f, t_tri, t_geom, t_k, t_e, method, t_build, t_fac, t_solve,
         nnz) in rows:
        print(f"{n:>6} {t:>7} {f:>8} {t_tri:9.4f} {t_geom:8.4f} {t_k:8.5f} {t_e:8.4f} "
              f"{method:>11} {t_build:11.3f} {t_fac:8.3f} {t_solve:8.4f} {nnz:>11}")
    print(f"\npackings: {', '.join(sorted({r[1] for r in rows}))}; CHOLMOD "
          f"{'available' if cholmod_available() else 'not importable (cholespy)'}")


if __name__ == "__main__":
    main()
