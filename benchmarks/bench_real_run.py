"""A real `suspsim run` of the bench_vs_yade.py set-up beside the kernel benchmark, in one
sitting: what a run costs per step and per unit strain with everything a run does
(recording, re-meshes on its own schedule, time-step estimates, Verlet rebuilds,
checkpoints, snapshots), against the benchmark's bare step loop.

    python benchmarks/bench_real_run.py [--n 1000] [--models lub pfv] [--strain 1 2]
        [--threads 1] [--folder results/bench/real]

Each model: one campaign of one run at I = 0.14 (I_v = 0.2 when wet; the pore pressure at
α = 100 for pfv), every other field at its default; `suspsim run` to the first strain,
then again to the second (an extension from the first run's final state): the second
invocation's steps and shear wall time (the difference of the datasets' accumulated
`steps` and `wall_time_shear`) are the cost of steady shear, start-up left out. Then
bench_vs_yade.measure on the same set-up for the kernel benchmark's ms per step. Prints a
table: real ms/step, benchmark ms/step, their ratio, s per unit strain of each, re-meshes
per unit strain of the real run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import xarray as xr

HERE = Path(__file__).resolve().parent

CAMPAIGN = """name = "{name}"
[base.geometry]
n_particles = {n}
[base.loading]
inertial_number = 0.14
strain = {strain}
[base.output]
steady_min_strain = {window}
[base.hydrodynamics]
{hydro}
"""


def campaign_text(name: str, n: int, model: str, strain: float) -> str:
    hydro = {"dry": "", "lub": "", "pfv": "pore_pressure = true\npermeability_factor = 100.0"}
    text = CAMPAIGN.format(name=name, n=n, strain=strain, window=min(1.0, 0.5 * strain),
                           hydro=hydro[model])
    if model != "dry":
        text += '[[series]]\ncontrol = "viscosity"\nviscous_number = [0.2]\n'
    return text


def real_run(folder: Path, n: int, model: str, strains: tuple[float, float],
             threads: int) -> dict:
    """(steps, shear wall time [s], strain, re-meshes) of the second invocation."""
    name = f"real_{model}_{n}"
    toml = folder / f"{name}.toml"
    out = folder / name
    figures = []
    for strain in strains:
        toml.write_text(campaign_text(name, n, model, strain))
        env = {**os.environ, "NUMBA_NUM_THREADS": str(max(1, threads))}
        subprocess.run([sys.executable, "-m", "suspsim.cli", "run", str(toml), "--out",
                        str(out), "--threads", str(threads), "--quiet"],
                       check=True, env=env)
        (dataset,) = sorted((out / "runs").glob("*.nc"))
        with xr.open_dataset(dataset) as ds:
            figures.append((int(ds.attrs["steps"]), float(ds.attrs["wall_time_shear"]),
                            int(ds.attrs.get("lubrication_remeshes", 0))))
    (s0, w0, r0), (s1, w1, r1) = figures
    return {"steps": s1 - s0, "wall": w1 - w0, "strain": strains[1] - strains[0],
            "remeshes": r1 - r0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--models", nargs="+", default=["lub", "pfv"], choices=("dry", "lub", "pfv"))
    ap.add_argument("--strain", type=float, nargs=2, default=(1.0, 2.0))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--folder", default="results/bench/real")
    args = ap.parse_args()
    folder = Path(args.folder)
    folder.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(HERE))
    from bench_vs_yade import measure

    print(f"N = {args.n}, {args.threads} thread(s); real: `suspsim run` from strain "
          f"{args.strain[0]:g} to {args.strain[1]:g}; benchmark: bench_vs_yade.measure, "
          "re-mesh every 0.0164 strain")
    print("| model | real ms/step | benchmark ms/step | ratio | real s per unit strain | "
          "benchmark s per unit strain | real re-meshes per unit strain |")
    print("|---|---|---|---|---|---|---|")
    for model in args.models:
        real = real_run(folder, args.n, model, tuple(args.strain), args.threads)
        bench = measure(args.n, model, "defaults", 100, 0, 2, remesh_strain=0.0164,
                        cache=str(folder / "packings"))
        ms_real = 1e3 * real["wall"] / real["steps"]
        per_strain_bench = bench["ms"] / (bench["rate"] * bench["dt"]) / 1e3
        print(f"| {model} | {ms_real:.2f} | {bench['ms']:.2f} | {ms_real / bench['ms']:.2f} | "
              f"{real['wall'] / real['strain']:.1f} | {per_strain_bench:.1f} | "
              f"{real['remeshes'] / real['strain']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
