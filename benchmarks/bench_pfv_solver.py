"""Direct against iterative pore-pressure solves on sheared packings (run by hand).

    python benchmarks/bench_pfv_solver.py [--sizes 1000 8000 64000] [--warmup 300]
        [--steps 30] [--methods direct amg ic0 jacobi] [--rtol R] [--direct-max N]
        [--drag-methods direct amg] [--json FILE]

Set-up of bench_pfv.py (I_v = 0.2, α = 100, normal + shear lubrication, re-mesh every 100
steps), packings from suspsim.packings.prepare (cached in results/bench/packings). Per N:

1. --warmup coupled steps from the prepared packing (the pressure by CG + AMG, warm-started
   as PoreFlow does, whatever the default: a direct factorisation per re-mesh would make
   the warm-up of N = 64 000 take far longer), then a fresh re-mesh;
2. the right-hand sides of the next --steps coupled steps are recorded (the actual V̇ of
   the sheared state, one time step apart, on one mesh);
3. for each method: the set-up (factorisation, or the CG preconditioner) and the solves of
   the recorded sequence, each CG solve started from `extrapolate` of its own previous
   solutions (as PoreFlow does), the first one from zero (as after a re-mesh); the drag
   rate of the time step (20 solves from zero, PoreFlow.drag_rate, on the CG path at
   pore_flow.DRAG_RTOL, also timed at the forces' tolerance) with the solvers of
   --drag-methods (for the others it is about 20 first solves);
4. the fluid forces G p of every solve against the direct solve's: relative error
   ‖G (p − p_direct)‖₂ / ‖G p_direct‖₂ over all vertices (the "force error"), the worst
   sphere's |δF| over the rms sphere force, the top plate's y force, and the relative
   energy-norm error of the pressure √(δpᵀ L δp / pᵀ L p).

Times are CPU seconds (process_time: the machine is shared), one numba thread; OpenBLAS
keeps its default threads, as in a run (the CG path avoids numpy's BLAS calls: their
threads made each ~50x slower on the loaded 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
from bench_pfv import shear_run

from suspsim.physics.pfv import solver as ps
from suspsim.physics.pore_flow import PoreFlow

BOUNDARY = {"top": ("pressure", 0.0), "bottom": ("no_flux", None)}


def sheared_sequence(n: int, warmup: int, steps: int):
    """(sim, pfv, rates [steps, t]): V̇ of `steps` coupled steps on one fresh mesh after
    `warmup` coupled steps (CG + AMG during the warm-up)."""
    saved = ps.AUTO_CG_PORES
    ps.AUTO_CG_PORES = 0  # "auto" → CG for the warm-up (see the module docstring)
    try:
        sim = shear_run(n, coupled=True).sim
        pfv = next(t for t in sim.terms if isinstance(t, PoreFlow))
        t0 = time.process_time()
        for _ in range(warmup):
            sim.step()
        print(f"N = {n}: {warmup} warm-up steps in {time.process_time() - t0:.1f} s CPU",
              flush=True)
        pfv.on_remesh(sim, sim.remesh.remesh(sim.state))
    finally:
        ps.AUTO_CG_PORES = saved
    rates = []
    solve = pfv.solver.solve

    def recording(volume_rate, guess=None, rtol=None):
        rates.append(np.array(volume_rate))
        return solve(volume_rate, guess, rtol)

    pfv.solver.solve = recording
    for _ in range(steps):
        sim.step()
    if len(rates) != steps:
        raise RuntimeError("the mesh changed while recording: lower --steps")
    return sim, pfv, np.array(rates)


def make_solver(pfv, method: str, rtol: float):
    k = pfv.solver.K
    if method == "direct":
        return ps.PressureSolver(pfv.tri, pfv.geom, k, BOUNDARY, method="direct")
    return ps.PressureSolver(pfv.tri, pfv.geom, k, BOUNDARY, method="cg",
                             preconditioner=method, rtol=rtol)


def run_sequence(solver, rates):
    """Pressures [steps, t], CPU s and iterations per solve; warm-started like PoreFlow."""
    history = np.zeros((0, rates.shape[1]))
    out, times, its = [], [], []
    for r in rates:
        guess = ps.extrapolate(history)
        t0 = time.process_time()
        p = solver.solve(r, guess=guess)
        times.append(time.process_time() - t0)
        its.append(solver.last_iterations)
        history = np.concatenate([history[-2:], p[None]])
        out.append(p)
    return np.array(out), np.array(times), np.array(its)


def drag_rate_cost(sim, pfv, solver, rtol=None):
    """CPU s of PoreFlow.drag_rate (20 solves from zero, at pore_flow.DRAG_RTOL on the CG
    path) with `solver` (its solves at `rtol` instead if given), and λ [1/s]."""
    kept = pfv.solver
    pfv.solver = solver
    if rtol is not None:
        solve = solver.solve

        def forced(volume_rate, guess=None, **_):
            return solve(volume_rate, guess, rtol)

        solver.solve = forced
    try:
        t0 = time.process_time()
        lam = pfv.drag_rate(sim)
        return time.process_time() - t0, lam
    finally:
        pfv.solver = kept
        if rtol is not None:
            del solver.solve


def force_errors(pfv, p, p_ref, matrix):
    f, f_ref = pfv.vertex_forces(p), pfv.vertex_forces(p_ref)
    n = pfv.tri.n_spheres
    df = f - f_ref
    rms = np.sqrt(np.mean(np.sum(f_ref[:n] ** 2, axis=1)))
    top = pfv.tri.plate == 2
    dp = p - p_ref
    return {
        "force": float(np.linalg.norm(df) / np.linalg.norm(f_ref)),
        "sphere_max": float(np.sqrt(np.max(np.sum(df[:n] ** 2, axis=1))) / rms),
        "top_plate_y": float(abs(df[top, 1].sum()) / abs(f_ref[top, 1].sum())),
        "energy": float(np.sqrt(dp @ (matrix @ dp) / (p_ref @ (matrix @ p_ref)))),
    }


def bench(n: int, args) -> list[dict]:
    sim, pfv, rates = sheared_sequence(n, args.warmup, args.steps)
    t, f = pfv.geom.n_pores, pfv.geom.n_throats
    change = np.linalg.norm(np.diff(rates, axis=0), axis=1) / np.linalg.norm(rates[1:], axis=1)
    print(f"N = {n}: {t} pores, {f} throats; |ΔV̇|/|V̇| per step {np.median(change):.2e}",
          flush=True)
    rows, reference = [], None
    for method in args.methods:
        if method == "direct" and n > args.direct_max:
            continue
        t0 = time.process_time()
        solver = make_solver(pfv, method, args.rtol)
        setup = time.process_time() - t0
        p, times, its = run_sequence(solver, rates)
        if method in args.drag_methods:
            drag_s, lam = drag_rate_cost(sim, pfv, solver)
        else:  # 20 solves from zero: about 20 first solves
            drag_s, lam = 20 * times[0], float("nan")
        if method != "direct" and method in args.drag_methods:
            # the same at the forces' tolerance: what DRAG_RTOL saves
            full_s, full_lam = drag_rate_cost(sim, pfv, solver, solver._cg.rtol)
        row = {"N": n, "pores": t, "method": method, "setup_s": setup,
               "first_ms": 1e3 * times[0], "first_its": int(its[0]),
               "solve_ms": 1e3 * float(np.mean(times[3:])),
               "its": float(np.mean(its[3:])), "its_max": int(its[3:].max()),
               "drag_rate_s": drag_s, "lambda": lam,
               "rtol": getattr(getattr(solver, "_cg", None), "rtol", None)}
        if method != "direct" and method in args.drag_methods:
            row.update(drag_full_s=full_s, lambda_full=full_lam)
        if method == "direct":
            reference = p
            row["factor_nnz"] = int(solver._solve.factor.L.nnz + solver._solve.factor.U.nnz
                                    if hasattr(solver._solve, "factor") else -1)
        elif reference is not None:
            a = solver.matrix
            errs = [force_errors(pfv, p[i], reference[i], a) for i in range(len(p))]
            for key in errs[0]:
                row[f"err_{key}"] = max(e[key] for e in errs)
        # amortised per step with a re-mesh every 100 steps (set-up and drag rate included)
        row["per_step_ms"] = row["solve_ms"] + 1e3 * (setup + drag_s) / 100
        print(json.dumps(row), flush=True)
        rows.append(row)
        del solver
    return rows


def table(rows) -> None:
    print("\n| N | pores | method | set-up [s] | solve [ms] | iterations (max) | first solve "
          "[ms] (its) | drag rate [s] | per step, re-mesh/100 [ms] | force error | worst "
          "sphere | top plate | energy |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        errs = " | ".join(f"{r[k]:.1e}" if k in r else "–" for k in (
            "err_force", "err_sphere_max", "err_top_plate_y", "err_energy"))
        its = "–" if r["method"] == "direct" else f"{r['its']:.1f} ({r['its_max']})"
        first = (f"{r['first_ms']:.1f}" if r["method"] == "direct"
                 else f"{r['first_ms']:.0f} ({r['first_its']})")
        drag = f"{r['drag_rate_s']:.2f}"
        if "drag_full_s" in r:  # at the forces' tolerance instead of DRAG_RTOL
            drag += (f" ({r['drag_full_s']:.2f} at rtol, λ "
                     f"{r['lambda'] / r['lambda_full'] - 1:+.1e})")
        print(f"| {r['N']} | {r['pores']} | {r['method']} | {r['setup_s']:.3f} | "
              f"{r['solve_ms']:.2f} | {its} | {first} | {drag} | "
              f"{r['per_step_ms']:.1f} | {errs} |")


def compile_kernels() -> None:
    """Run every CG kernel once on a tiny system, so that no timing includes numba's
    compilation (or loading from its cache)."""
    import scipy.sparse as sp
    a = sp.diags([-np.ones(9), 2.5 * np.ones(10), -np.ones(9)], [-1, 0, 1]).tocsr()
    for pre in ("amg", "ic0", "jacobi"):
        ps.ConjugateGradients(a, pre).solve(np.ones(10))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    parser.add_argument("--warmup", type=int, default=300)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--methods", nargs="+", default=["direct", "amg", "ic0", "jacobi"])
    parser.add_argument("--rtol", type=float, default=None,
                        help="CG tolerance (default: DEFAULT_RTOL of each preconditioner)")
    parser.add_argument("--direct-max", type=int, default=10**9,
                        help="skip the direct solve above this N")
    parser.add_argument("--drag-methods", nargs="*", default=["direct", "amg"],
                        help="methods whose drag-rate estimate is timed (else 20 x the "
                        "first solve)")
    parser.add_argument("--json", help="append the rows to this file (JSON lines)")
    args = parser.parse_args()
    compile_kernels()
    rows = []
    for n in args.sizes:
        rows += bench(n, args)
        if args.json:
            with open(args.json, "a") as fh:
                for r in rows:
                    if r["N"] == n:
                        fh.write(json.dumps(r) + "\n")
    table(rows)


if __name__ == "__main__":
    main()
