"""Where the time of the DEM-PFV coupling goes (run by hand; prints a table).

    python benchmarks/bench_pfv_phases.py [--sizes 1000 8000] [--repeat 5]

Set-up of bench_pfv.py (docs/model.md §7, I_v = 0.2, α = 100, normal + shear lubrication,
re-mesh every 100 steps). Per N, the CPU time (process_time: the machine may be shared;
median of --repeat calls) of each phase of a re-mesh (Qhull triangulation, pore
geometry, pressure solver with its ordering and factorisation, drag-rate estimate) and
of a coupled step (V̇ = E ẋ, solve, G p). The re-mesh's Qhull call is shared with the
lubrication pairs, so the uncoupled step pays it too. Compare ratios within one run.
The rows "(CG + AMG)" are the iterative path's: the preconditioner's set-up instead of the
ordering and factorisation, and the drag rate with it (its warm-started per-step solves:
benchmarks/bench_pfv_solver.py).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
from bench_pfv import coupled_after

from suspsim.physics.pfv import solver as ps
from suspsim.physics.pfv.geometry import conductances, pore_geometry
from suspsim.physics.pfv.triangulation import triangulate


def cpu(f, repeat: int, inner: int = 1):
    """Median CPU time [s] of `inner` calls of f, and f's last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(inner):
            out = f()
        times.append((time.process_time() - t0) / inner)
    return float(np.median(times)), out


METHODS: dict[int, str] = {}  # the default direct method of each N, for the table's note


def phases(n: int, repeat: int) -> dict[str, float]:
    sim, pfv = coupled_after(n)
    s = sim.state
    out = {}
    out["re-mesh: triangulate (Qhull, shared)"], tri = cpu(
        lambda: triangulate(sim.remesh.x_ref, s.radius, s.length, s.width, sim.remesh.mesh_height), repeat)

    def geometry():
        tri._cache.clear()  # the power centres are part of the geometry's cost
        return pore_geometry(tri)

    out["re-mesh: pore_geometry"], geom = cpu(geometry, repeat)
    k = conductances(geom, pfv.p.viscosity, pfv.p.alpha)
    bc = {"top": ("pressure", 0.0), "bottom": ("no_flux", None)}
    out["re-mesh: PressureSolver (default method)"], _ = cpu(
        lambda: ps.PressureSolver(tri, geom, k, bc), repeat)
    out["re-mesh: PressureSolver (SuperLU)"], solver = cpu(
        lambda: ps.PressureSolver(tri, geom, k, bc, method="splu"), repeat)
    a = solver.matrix[solver.free][:, solver.free].tocsc()
    coo = a.tocoo()
    off = coo.row != coo.col
    if solver.ordering == "metis":
        out["  of which ordering (METIS)"], _ = cpu(
            lambda: ps.metis_ordering(coo.row[off], coo.col[off], a.shape[0]), repeat)
    else:
        centres = tri.vertex_positions().mean(axis=1)[solver.free]
        out["  of which ordering (geometric)"], _ = cpu(
            lambda: ps.nested_dissection(coo.row[off], coo.col[off], centres), repeat)
    out["re-mesh: PressureSolver (CG + AMG set-up)"], cg = cpu(
        lambda: ps.PressureSolver(tri, geom, k, bc, method="cg", preconditioner="amg"), repeat)
    mesh = sim.remesh.current(s)
    pfv.on_remesh(sim, mesh)

    def drag(cold=True):  # cold: from the random start, as on a run's first mesh
        pfv._lambda = None
        return pfv.drag_rate(sim, cold)

    out["re-mesh: drag rate (20 power iterations)"], _ = cpu(drag, repeat)
    out["re-mesh: drag rate (from the last mode)"], _ = cpu(lambda: drag(False), repeat)
    out["re-mesh: PoreFlow.on_remesh, mesh cached"], _ = cpu(
        lambda: pfv.on_remesh(sim, mesh), repeat)
    direct, cg = pfv.solver, ps.PressureSolver(pfv.tri, pfv.geom, pfv.solver.K, bc,
                                               method="cg", preconditioner="amg")
    pfv.solver = cg
    out["re-mesh: drag rate (CG + AMG)"], _ = cpu(drag, repeat)
    pfv.solver = direct
    inner = 50
    xdot = np.zeros((len(pfv.tri.plate), 3))
    xdot[: s.n] = s.v
    out["step: V̇ = E ẋ"], rates = cpu(lambda: pfv.volume_rates(xdot), repeat, inner)
    out["step: solve (default method)"], p = cpu(lambda: pfv.solver.solve(rates), repeat, inner)
    METHODS[n] = pfv.solver.method
    out["step: G p"], _ = cpu(lambda: pfv.vertex_forces(p), repeat, inner)
    out["step: PoreFlow.add_forces"], _ = cpu(lambda: pfv.add_forces(sim), repeat, inner)
    out["nonzeros of SuperLU's L [millions] (not ms)"] = solver._solve.factor.L.nnz * 1e-9
    out["pores [thousands] (not ms)"] = geom.n_pores * 1e-6
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    table = {n: phases(n, args.repeat if n <= 2000 else max(1, args.repeat // 2))
             for n in args.sizes}
    print("| phase [ms CPU] | " + " | ".join(f"N = {n}" for n in args.sizes) + " |")
    print("|---|" + "---|" * len(args.sizes))
    for name in table[args.sizes[0]]:
        print(f"| {name} | " + " | ".join(f"{1e3 * table[n][name]:.3g}" for n in args.sizes)
              + " |")
    print("\ndefault method: " + ", ".join(f"N = {n}: {METHODS[n]}" for n in args.sizes))


if __name__ == "__main__":
    main()
