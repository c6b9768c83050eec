"""Where a real run's step goes: the steady-shear extension of a real `suspsim run` under
cProfile, its step loop split into parts, in ms per step and as shares of the loop.

    python benchmarks/profile_real_run.py [--n 1000] [--model lub|pfv] [--iv 0.2]
        [--strain 1 2] [--folder results/bench/profile] [--top 0]

The set-up of bench_real_run.py (I = 0.14, defaults, one thread; the pore pressure at
α = 100 for pfv): `suspsim run` to the first strain, then its extension to the second in
this process, its step loop (ShearRun.run) under cProfile. cProfile adds a little to every
Python call, so the parts made of many small calls (the glue) come out somewhat larger
than they are; the kernels are single calls. --top K also prints the K functions of
largest own time.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
CHECKOUT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(Path(__file__).parent), str(CHECKOUT)]

from bench_real_run import campaign_text, env_for  # noqa: E402

# part: the (file, function) pairs whose cumulative time it is, inside ShearRun.run
PARTS = {
    "implicit solve": [("suspsim/integrators.py", "solve")],
    "re-mesh (triangulation, the terms' rebuild)": [
        ("suspsim/physics/lubrication.py", "on_remesh"),
        ("suspsim/physics/pore_flow.py", "on_remesh")],
    "lubrication forces": [("suspsim/physics/lubrication.py", "add_forces")],
    "pore-pressure forces and solve": [("suspsim/physics/pore_flow.py", "add_forces")],
    "contacts (Verlet list, forces)": [("suspsim/physics/contact.py", "prepare"),
                                       ("suspsim/physics/contact.py", "add_forces")],
    "time-step estimates": [("suspsim/engine.py", "update_dt")],
    "re-mesh trigger": [("suspsim/physics/remesh.py", "due")],
    "position update": [("suspsim/engine.py", "advance")],
    "recording samples": [("suspsim/recorder.py", "sample")],
    "VTK snapshots": [("suspsim/runner.py", "_try_snapshot")],
    "checkpoints": [("suspsim/runner.py", "checkpoint")],
    "progress": [("suspsim/progress.py", "update")],
}
LOOP = ("suspsim/runner.py", "run")


def timed(stats: pstats.Stats, where: tuple[str, str]) -> tuple[int, float]:
    """(calls, cumulative time [s]) of the function `where` (file suffix, name): 0, 0.0 if
    it was never called."""
    rows = [v for (f, _, name), v in stats.stats.items()
            if f.endswith(where[0]) and name == where[1]]
    return sum(v[1] for v in rows), sum(v[3] for v in rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--model", default="lub", choices=("dry", "lub", "pfv"))
    ap.add_argument("--iv", type=float, default=0.2)
    ap.add_argument("--strain", type=float, nargs=2, default=(1.0, 2.0))
    ap.add_argument("--folder", default="results/bench/profile")
    ap.add_argument("--top", type=int, default=0)
    args = ap.parse_args()
    folder = Path(args.folder).absolute()
    folder.mkdir(parents=True, exist_ok=True)
    name = f"profile_{args.model}_{args.n}"
    toml, out = folder / f"{name}.toml", folder / name
    shutil.rmtree(out, ignore_errors=True)

    toml.write_text(campaign_text(name, args.n, args.model, args.strain[0], args.iv))
    subprocess.run([sys.executable, "-m", "suspsim.cli", "run", str(toml), "--out", str(out),
                    "--quiet"], check=True, env=env_for(CHECKOUT), stdout=subprocess.DEVNULL,
                   cwd=CHECKOUT)  # `-m` puts the working folder ahead of PYTHONPATH
    toml.write_text(campaign_text(name, args.n, args.model, args.strain[1], args.iv))
    from suspsim import runner  # this checkout's (first on sys.path), as the child's
    from suspsim.cli import main as cli

    # only the step loop is profiled: set-up (the first dt estimate, the packing, the mesh)
    # and the dataset's writing would otherwise count in its parts
    profile, loop_only = cProfile.Profile(), runner.ShearRun.run

    def profiled(run, *args, **kwargs):
        profile.enable()
        try:
            return loop_only(run, *args, **kwargs)
        finally:
            profile.disable()

    runner.ShearRun.run = profiled
    sys.argv = ["suspsim", "run", str(toml), "--out", str(out), "--quiet"]
    try:
        cli()
    except SystemExit as done:
        if done.code:
            raise
    stats = pstats.Stats(profile)
    loop = timed(stats, LOOP)[1]
    steps = timed(stats, ("suspsim/engine.py", "compute_forces"))[0]
    print(f"N = {args.n}, {args.model}, I_v = {args.iv:g}, one thread: the extension from "
          f"strain {args.strain[0]:g} to {args.strain[1]:g}, {steps} steps, "
          f"{1e3 * loop / steps:.2f} ms per step in the step loop (under cProfile), "
          f"load average {os.getloadavg()[0]:.2f}")
    print("| part | calls | ms per step | share of the step loop |")
    print("|---|---|---|---|")
    named = 0.0
    for part, where in PARTS.items():
        n, t = (sum(col) for col in zip(*(timed(stats, w) for w in where)))
        if t == 0.0:
            continue
        named += t
        print(f"| {part} | {n} | {1e3 * t / steps:.3f} | {100 * t / loop:.1f} % |")
    rest = loop - named
    print(f"| the rest of the loop (its own Python) | – | {1e3 * rest / steps:.3f} | "
          f"{100 * rest / loop:.1f} % |")
    if args.top:
        stats.sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
