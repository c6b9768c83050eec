"""A real `suspsim run` of the bench_vs_yade.py set-up beside the kernel benchmark, in one
sitting, for one or several checkouts in turn (a change against its baseline): what a run
costs per step and per unit strain with everything a run does (recording, re-meshes on its
own schedule, time-step estimates, Verlet rebuilds, checkpoints, snapshots), against the
benchmark's bare step loop.

    python benchmarks/bench_real_run.py [--checkouts . /path/to/baseline] [--rounds 2]
        [--n 1000] [--models lub pfv] [--strain 1 2] [--folder results/bench/real]
        [--setups defaults flips]

Each round, each checkout, each model: one campaign of one run at I = 0.14 (I_v = 0.2 when
wet; the pore pressure at α = 100 for pfv), every other field at its default; `suspsim run`
to the first strain, then again to the second (an extension from the first run's final
state): the second invocation's steps and shear wall time are the cost of steady shear,
start-up left out. Then that checkout's benchmarks/bench_vs_yade.py on the same set-up (a
re-mesh every 0.0164 strain) for the kernel benchmark. --setups: bench_vs_yade.py's set-ups
(defaults, maxwell, flips, maxwell_flips), the same fields in the run's campaign. Every
command runs on one thread with the checkout first on PYTHONPATH. Prints one table row per
measurement.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import xarray as xr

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
[base.numerics]
{numerics}
"""
# the campaign fields of bench_vs_yade.py's set-ups that a real run can be compared on
SETUP_FIELDS = {"defaults": ("", ""), "maxwell": ("", "maxwell_dt_factor = 0.5"),
                "flips": ('remesh_method = "flips"', ""),
                "maxwell_flips": ('remesh_method = "flips"', "maxwell_dt_factor = 0.5")}


def campaign_text(name: str, n: int, model: str, strain: float, iv: float = 0.2,
                  setup: str = "defaults") -> str:
    """The one-run campaign of the set-up: I = 0.14, wet runs at viscous number iv."""
    hydro = {"dry": "", "lub": "", "pfv": "pore_pressure = true\npermeability_factor = 100.0"}
    extra_hydro, numerics = SETUP_FIELDS[setup]
    text = CAMPAIGN.format(name=name, n=n, strain=strain, window=min(1.0, 0.5 * strain),
                           hydro="\n".join(filter(None, (hydro[model], extra_hydro))),
                           numerics=numerics)
    if model != "dry":
        text += f'[[series]]\ncontrol = "viscosity"\nviscous_number = [{iv}]\n'
    return text


def env_for(checkout: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(checkout), "NUMBA_NUM_THREADS": "1"}


def shear_figures(dataset: Path) -> tuple[int, float, int, bool]:
    """(steps, shear wall time [s], lubrication re-meshes, whether the wall time is the
    total over invocations: datasets of before format_version 1 kept the last one's part)."""
    with xr.open_dataset(dataset) as ds:
        a = ds.attrs
        return (int(a["steps"]), float(a["wall_time_shear"]),
                int(a.get("lubrication_remeshes", 0)), "format_version" in a)


def real_run(checkout: Path, folder: Path, n: int, model: str,
             strains: tuple[float, float], setup: str) -> dict:
    """Steps, shear wall time [s] and re-meshes of the extension from strains[0] to
    strains[1], in a fresh output folder."""
    name = f"real_{model}_{n}_{setup}"
    toml, out = folder / f"{name}.toml", folder / name
    shutil.rmtree(out, ignore_errors=True)
    figures = []
    for strain in strains:
        toml.write_text(campaign_text(name, n, model, strain, setup=setup))
        # from the checkout: `python -m` puts the working folder first on sys.path, ahead
        # of PYTHONPATH, so from elsewhere it would run the working folder's code
        subprocess.run([sys.executable, "-m", "suspsim.cli", "run", str(toml), "--out",
                        str(out), "--quiet"], check=True, env=env_for(checkout),
                       stdout=subprocess.DEVNULL, cwd=checkout)
        (dataset,) = sorted((out / "runs").glob("*.nc"))
        figures.append(shear_figures(dataset))
    (s0, w0, r0, _), (s1, w1, r1, total) = figures
    return {"steps": s1 - s0, "wall": w1 - w0 if total else w1, "remeshes": r1 - r0,
            "strain": strains[1] - strains[0]}


def kernel_benchmark(checkout: Path, n: int, model: str, cache: Path, setup: str) -> dict:
    """ms per step and s per unit strain of the checkout's own bench_vs_yade.py row."""
    out = subprocess.run(
        [sys.executable, str(checkout / "benchmarks" / "bench_vs_yade.py"), "--sizes", str(n),
         "--models", model, "--setups", setup, "--remesh-strain", "0.0164", "--cache",
         str(cache), "--no-header"], check=True, env=env_for(checkout), capture_output=True,
        text=True).stdout
    row = next(line for line in out.splitlines() if line.startswith("RESULT"))
    ms = float(re.search(r" ms/step=([\d.]+)", row).group(1))
    return {"ms": ms, "per_strain": float(re.search(r" s/strain=([\d.]+)", row).group(1))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkouts", nargs="+", default=["."])
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--models", nargs="+", default=["lub", "pfv"], choices=("dry", "lub", "pfv"))
    ap.add_argument("--strain", type=float, nargs=2, default=(1.0, 2.0))
    ap.add_argument("--folder", default="results/bench/real")
    ap.add_argument("--setups", nargs="+", default=["defaults"], choices=sorted(SETUP_FIELDS))
    args = ap.parse_args()
    folder = Path(args.folder).absolute()
    folder.mkdir(parents=True, exist_ok=True)
    print(f"N = {args.n}, one thread; real: `suspsim run` from strain {args.strain[0]:g} to "
          f"{args.strain[1]:g}; benchmark: bench_vs_yade.py, a re-mesh every 0.0164 strain")
    print("| round | checkout | set-up | model | real ms/step | benchmark ms/step | ratio | "
          "real s per unit strain | benchmark s per unit strain | real re-meshes per unit "
          "strain | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in range(1, args.rounds + 1):
        for checkout in (Path(c).absolute() for c in args.checkouts):
            for setup, model in ((s, m) for s in args.setups for m in args.models):
                real = real_run(checkout, folder, args.n, model, tuple(args.strain), setup)
                bench = kernel_benchmark(checkout, args.n, model, folder / "packings", setup)
                ms = 1e3 * real["wall"] / real["steps"]
                print(f"| {r} | {checkout.name} | {setup} | {model} | {ms:.2f} | "
                      f"{bench['ms']:.2f} | "
                      f"{ms / bench['ms']:.2f} | {real['wall'] / real['strain']:.1f} | "
                      f"{bench['per_strain']:.1f} | "
                      f"{real['remeshes'] / real['strain']:.0f} | "
                      f"{os.getloadavg()[0]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
