"""suspsim on the set-up of benchmarks/yade/wet_shear.py: cost per step and per unit strain.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_vs_yade.py [--sizes 1000 8000]
        [--models dry lub pfv] [--setups defaults issue] [--remesh 100 | --remesh-strain
        0.0164] [--steps N] [--repeat 2] [--threads 1] [--cache DIR] [--prepare-only]

Set-up (the one of benchmarks/yade/README.md): N spheres, radii uniform in
[0.015, 0.035] m, ρ = 2500 kg/m³, κ = 5e5 Pa, k_s/k_n = 0.5, friction 30°, ε_r = 0.035,
P = 750 Pa, rough plates (glued layers), I = 0.14 (γ̇ ≈ 1.534 1/s); `lub`: I_v = 0.2
(η ≈ 98 Pa s), lubrication on the pairs of the regular triangulation; `pfv`: the same plus
the pore pressure at α = 100; `dry`: the same γ̇ without fluid. Two set-ups:
`defaults`: every other field at suspsim's default (offset roughness; normal, shear,
rolling and twist lubrication, rolling lead coefficient 0.6; implicit dashpots);
`issue`: the earlier set-up of the comparison table (threshold roughness, rolling and twist
off, still implicit dashpots); `spectral`: the defaults with numerics.time_step =
"spectral"; `maxwell`: the defaults with numerics.maxwell_dt_factor = 0.5; `flips`: the
defaults with hydrodynamics.remesh_method = "flips"; `maxwell_flips`: both. All: dt_factor
0.2, the re-mesh interval given here (or the one that re-meshes every `--remesh-strain` of
shear strain at the run's dt, e.g. 0.0164, YADE's 50 steps at 2.14e-4 s) and the re-mesh
on displacement (0.3 a_min by default).

For each row: a warm-up of 100 steps (numba compilation, first re-mesh), then `--repeat`
timed windows of at least 3 re-mesh intervals, the lowest kept. Prints wall and CPU
(process) ms/step, dt, s per unit strain = ms/step / (γ̇ dt) / 1000, the share of the
time in contacts, lubrication forces, the implicit solve, re-meshing (triangulation, the
terms' rebuild, the time-step update) and the PFV solve + fluid forces, and the load
average. One row per (N, model, set-up); a driver can call it once per row to alternate
with YADE (benchmarks/yade/side_by_side.sh). `--threads T` runs the threaded kernels on T
threads (suspsim.threads.set_threads; NUMBA_NUM_THREADS defaults to T).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def _threads_arg() -> int:
    """--threads T from the command line, before numba is imported (it reads
    NUMBA_NUM_THREADS once)."""
    for i, a in enumerate(sys.argv):
        if a == "--threads" and i + 1 < len(sys.argv):
            return int(sys.argv[i + 1])
        if a.startswith("--threads="):
            return int(a.split("=", 1)[1])
    return 1


os.environ.setdefault("NUMBA_NUM_THREADS", str(_threads_arg()))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from suspsim import packings, threads
from suspsim.config import RunConfig
from suspsim.engine import Simulation
from suspsim.physics.lubrication import Lubrication
from suspsim.physics.pore_flow import PoreFlow
from suspsim.physics.remesh import RemeshPolicy
from suspsim.spec import build_simulation, resolve

CACHE = "results/bench/packings"
MODELS = ("dry", "lub", "pfv")
SETUPS = ("defaults", "issue", "spectral", "maxwell", "flips", "maxwell_flips")


def config(n: int, model: str, setup_name: str, remesh: int,
           displacement: float | None = None) -> RunConfig:
    """The run configuration of one row; setup_name one of SETUPS (module doc)."""
    hydro: dict = {"remesh_interval": remesh}
    material: dict = {}
    numerics: dict = {"spectral": {"time_step": "spectral"},
                      "maxwell": {"maxwell_dt_factor": 0.5},
                      "maxwell_flips": {"maxwell_dt_factor": 0.5}}.get(setup_name, {})
    if setup_name in ("flips", "maxwell_flips"):
        hydro["remesh_method"] = "flips"
    if setup_name == "issue":
        hydro |= {"rolling": False, "twist": False}
        material["roughness_mode"] = "threshold"
    if displacement is not None:
        hydro["remesh_displacement"] = displacement
    loading: dict = {"inertial_number": 0.14}
    if model != "dry":
        loading["viscous_number"] = 0.2
    if model == "pfv":
        hydro |= {"pore_pressure": True, "permeability_factor": 100.0}
    return RunConfig.model_validate({
        "geometry": {"n_particles": n},
        "material": material,
        "loading": loading,
        "hydrodynamics": hydro,
        "numerics": numerics,
    })


class Timed:
    """Wraps a method of an object and adds its wall time and calls to counters."""

    def __init__(self, obj, name, totals, counts, key):
        self.f = getattr(obj, name)
        self.totals, self.counts, self.key = totals, counts, key
        setattr(obj, name, self)

    def __call__(self, *args, **kw):
        t = time.perf_counter()
        out = self.f(*args, **kw)
        self.totals[self.key] = self.totals.get(self.key, 0.0) + time.perf_counter() - t
        self.counts[self.key] = self.counts.get(self.key, 0) + 1
        return out


def instrument(sim: Simulation) -> tuple[dict, dict]:
    totals: dict[str, float] = {}
    counts: dict[str, int] = {}
    for term in sim.terms:
        if isinstance(term, Lubrication):
            Timed(term, "add_forces", totals, counts, "lubrication")
            Timed(term, "on_remesh", totals, counts, "re-mesh")
        elif isinstance(term, PoreFlow):
            Timed(term, "add_forces", totals, counts, "PFV solve")
            Timed(term, "on_remesh", totals, counts, "re-mesh")
        elif term is sim.contacts:
            Timed(term, "add_forces", totals, counts, "contacts")
    Timed(sim.integrator, "solve", totals, counts, "implicit solve")
    if sim.remesh is not None:  # the triangulation itself is built lazily, in on_remesh
        Timed(sim.remesh, "remesh", totals, counts, "triangulation")
    # the time-step update follows a re-mesh or a new neighbour list; with the pore pressure
    # it includes the drag-rate estimate
    Timed(sim, "update_dt", totals, counts, "re-mesh")
    return totals, counts


def measure(n: int, model: str, setup_name: str, remesh: int, steps: int, repeat: int,
            displacement: float | None = None, remesh_strain: float | None = None,
            cache: str = CACHE) -> dict:
    cfg = config(n, model, setup_name, remesh, displacement)
    spec = resolve(cfg)
    t0 = time.perf_counter()
    packing = packings.prepare(spec, cache)
    t_prep = time.perf_counter() - t0
    sim = build_simulation(spec, packing.state(spec.density))
    t0 = time.perf_counter()
    for _ in range(100):  # numba compilation, first re-mesh, settling of the dashpots
        sim.step()
    t_warm = time.perf_counter() - t0
    if remesh_strain is not None and sim.remesh is not None:
        # the interval that re-meshes every remesh_strain of shear at this run's dt, taken
        # after the warm-up: the time-step updates at the first re-meshes change dt by ~10 %
        remesh = max(1, int(remesh_strain / (cfg.rates().shear_rate * sim.dt)))
        sim.remesh.policy = RemeshPolicy(remesh, sim.remesh.policy.displacement)
    totals, counts = instrument(sim)
    steps = max(steps, 3 * remesh + 1) if model != "dry" else steps
    best = None
    for _ in range(repeat):
        totals.clear()
        counts.clear()
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            sim.step()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if best is None or wall < best["wall"]:
            best = {"wall": wall, "cpu": cpu, "totals": dict(totals), "counts": dict(counts),
                    "load": load}
    rate = cfg.rates().shear_rate
    lub = next((t for t in sim.terms if isinstance(t, Lubrication)), None)
    return {
        "n": n, "model": model, "setup": setup_name, "mode": cfg.material.roughness_mode,
        "remesh": remesh if model != "dry" else 0,
        "steps": steps, "ms": 1e3 * best["wall"] / steps, "cpu_ms": 1e3 * best["cpu"] / steps,
        "dt": sim.dt, "rate": rate, "totals": best["totals"], "counts": best["counts"],
        "wall": best["wall"], "load": best["load"], "prep": t_prep, "warm": t_warm,
        "pairs": len(lub.li) if lub is not None else 0,
        "terms": spec_terms(model, cfg),
    }


def spec_terms(model: str, cfg: RunConfig) -> str:
    if model == "dry":
        return "contacts"
    h = cfg.hydrodynamics
    lub = "+".join(k for k in ("normal", "shear", "rolling", "twist") if getattr(h, k))
    return f"contacts + lub. {lub}" + (" + PFV α=100" if model == "pfv" else "")


def commit() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "describe", "--always", "--dirty"],
                             capture_output=True, text=True, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


KEYS = ("contacts", "lubrication", "implicit solve", "re-mesh", "triangulation", "PFV solve")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    parser.add_argument("--setups", nargs="+", default=list(SETUPS), choices=SETUPS)
    parser.add_argument("--remesh", type=int, default=100,
                        help="hydrodynamics.remesh_interval [steps] (default: its default)")
    parser.add_argument("--remesh-strain", type=float, default=None,
                        help="instead of --remesh: the interval that re-meshes every this "
                             "much shear strain at the run's dt (YADE's 50 steps at "
                             "2.14e-4 s: 0.0164)")
    parser.add_argument("--threads", type=int, default=1,
                        help="threads of the threaded kernels (suspsim.threads.set_threads)")
    parser.add_argument("--cache", default=CACHE, help="packing cache folder")
    parser.add_argument("--prepare-only", action="store_true",
                        help="make (or load) the packings of the rows, and stop")
    parser.add_argument("--steps", type=int, default=None,
                        help="timed steps per window (default 1000 for N ≤ 2000, else 200; "
                             "at least 3 re-mesh intervals + 1 with a fluid)")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--displacement", type=float, default=None,
                        help="hydrodynamics.remesh_displacement (default: its default, 0.3; "
                             "the plates move 0.3 a_min in about 130 steps, so a re-mesh "
                             "interval of 1000 needs about 3)")
    parser.add_argument("--no-header", action="store_true")
    args = parser.parse_args()
    threads.set_threads(args.threads)
    print(f"# suspsim {commit()}, NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}, "
          f"threads {args.threads}")
    if args.prepare_only:
        for n in args.sizes:
            for setup_name in args.setups:
                spec = resolve(config(n, "lub", setup_name, args.remesh))
                t0 = time.perf_counter()
                packings.prepare(spec, args.cache, log=print)
                print(f"packing N={n} {setup_name} ({spec.config.packing_id}): "
                      f"{time.perf_counter() - t0:.0f} s", flush=True)
        return
    if not args.no_header:
        print("| N | model (terms) | set-up (roughness) | re-mesh interval, mean run (strain) "
              "| code "
              "| ms/step | CPU ms/step | dt [s] "
              "| s per unit strain | CPU s per unit strain | contacts | lub. forces "
              "| implicit solve | re-mesh | PFV solve | re-meshes "
              "| load |")
        print("|---" * 17 + "|")
    for n in args.sizes:
        for model in args.models:
            for setup_name in args.setups:
                steps = args.steps or (1000 if n <= 2000 else 200)
                r = measure(n, model, setup_name, args.remesh, steps, args.repeat,
                            args.displacement, args.remesh_strain, args.cache)
                share = {k: r["totals"].get(k, 0.0) / r["wall"] for k in KEYS}
                per_strain = r["ms"] / (r["rate"] * r["dt"]) / 1e3
                cpu_per_strain = r["cpu_ms"] / (r["rate"] * r["dt"]) / 1e3
                n_mesh = r["counts"].get("triangulation", 0)
                # the mean interval actually run: the re-mesh on displacement may come first
                every = r["steps"] / n_mesh if n_mesh else 0.0
                mesh = (f"{r['remesh']}, every {every:.0f} ({every * r['rate'] * r['dt']:.4f})"
                        if r["remesh"] else "–")
                print(f"| {n} | {model} ({r['terms']}) | {setup_name} ({r['mode']}) | {mesh} "
                      f"| suspsim{'' if args.threads == 1 else f' {args.threads} thr.'} | {r['ms']:.2f} | {r['cpu_ms']:.2f} | {r['dt']:.3g} "
                      f"| {per_strain:.2f} | {cpu_per_strain:.2f} "
                      f"| {share['contacts']:.0%} | {share['lubrication']:.0%} "
                      f"| {share['implicit solve']:.0%} "
                      f"| {share['re-mesh'] + share['triangulation']:.0%} "
                      f"| {share['PFV solve']:.0%} "
                      f"| {r['counts'].get('triangulation', 0)} | {r['load']:.2f} |", flush=True)
                print(f"RESULT code=suspsim N={n} model={model} setup={setup_name} "
                      f"mode={r['mode']} threads={args.threads} "
                      f"mesh={r['remesh']} remeshes={n_mesh} mean_interval={every:.1f} "
                      f"mesh_strain={every * r['rate'] * r['dt']:.4f} steps={r['steps']} ms/step={r['ms']:.3f} "
                      f"cpu_ms/step={r['cpu_ms']:.3f} dt={r['dt']:.6e} "
                      f"gamma_dot={r['rate']:.4f} s/strain={per_strain:.2f} "
                      f"cpu_s/strain={cpu_per_strain:.2f} pairs={r['pairs']} "
                      f"prep={r['prep']:.1f}s warm={r['warm']:.1f}s load={r['load']:.2f}",
                      flush=True)


if __name__ == "__main__":
    main()
