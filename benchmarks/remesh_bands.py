"""How many Qhull runs a real run's re-meshes make, and on how many points: the band of
periodic images each triangulation starts from, for one or several checkouts in turn.

    python benchmarks/remesh_bands.py [--checkouts . /path/to/baseline] [--n 1000]
        [--iv 0.2] [--strain 1 2] [--folder results/bench/bands]

Each checkout: a lubricated `suspsim run` of bench_real_run.py's set-up (I = 0.14, the
given I_v, defaults) to the first strain, then its extension to the second, with every
Qhull run of the extension counted (the triangulation's one-run function wrapped in the
child process). A triangulation whose first band leaves a tetrahedron uncertified runs
Qhull again on a wider band: "Qhull runs per re-mesh" above 1 is that. Prints one row per
checkout: re-meshes, Qhull runs, their mean number of points, the CPU time in Qhull per
re-mesh, and the first band in units of the largest diameter (minimum, median, maximum).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from bench_real_run import campaign_text, env_for


def child(toml: str, out: str, report: str) -> None:
    """Run `suspsim run toml --out out` with each Qhull run logged to `report` (JSON)."""
    import suspsim.physics.pfv.triangulation as tr
    import suspsim.physics.remesh as remesh
    from suspsim.cli import main

    once, log = tr._triangulate_once, []

    def counted(points, weights, lift_weights, cell, band, depth, diameter):
        t0 = time.process_time()
        result = once(points, weights, lift_weights, cell, band, depth, diameter)
        # (first band of this triangulate call or a retry, CPU s, points given to Qhull)
        log.append((band / diameter, time.process_time() - t0, int(result[-2])))
        return result

    calls = []  # the index in log of each re-mesh's first Qhull run

    def counted_call(*args, **kwargs):
        calls.append(len(log))
        return tr.triangulate(*args, **kwargs)

    tr._triangulate_once = counted
    remesh.triangulate = counted_call  # the re-mesh schedule's name for it
    sys.argv = ["suspsim", "run", toml, "--out", out, "--quiet"]
    try:
        main()
    except SystemExit as done:
        if done.code:
            raise
    Path(report).write_text(json.dumps({"runs": log, "calls": calls}))


def measure(checkout: Path, folder: Path, n: int, iv: float, strains) -> dict:
    name = f"bands_{n}"
    toml, out, report = folder / f"{name}.toml", folder / name, folder / "qhull.json"
    shutil.rmtree(out, ignore_errors=True)
    for strain in strains:
        toml.write_text(campaign_text(name, n, "lub", strain, iv))
        subprocess.run([sys.executable, __file__, "--child", str(toml), str(out), str(report)],
                       check=True, env=env_for(checkout), stdout=subprocess.DEVNULL)
    data = json.loads(report.read_text())  # the extension's (the second invocation's)
    runs, calls = data["runs"], data["calls"]
    first = np.array([runs[c][0] for c in calls])
    return {"remeshes": len(calls), "runs": len(runs),
            "points": float(np.mean([r[2] for r in runs])),
            "cpu": sum(r[1] for r in runs) / max(len(calls), 1), "first": first}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--checkouts", nargs="+", default=["."])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--iv", type=float, default=0.2)
    ap.add_argument("--strain", type=float, nargs=2, default=(1.0, 2.0))
    ap.add_argument("--folder", default="results/bench/bands")
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    folder = Path(args.folder).absolute()
    folder.mkdir(parents=True, exist_ok=True)
    print(f"N = {args.n}, I_v = {args.iv:g}, lubrication (defaults), one thread; the "
          f"extension from strain {args.strain[0]:g} to {args.strain[1]:g}")
    print("| checkout | re-meshes | Qhull runs | Qhull runs per re-mesh | points per Qhull "
          "run | Qhull CPU ms per re-mesh | first band / mean diameter (min, median, max) |")
    print("|---|---|---|---|---|---|---|")
    for checkout in (Path(c).absolute() for c in args.checkouts):
        r = measure(checkout, folder, args.n, args.iv, args.strain)
        f = r["first"]
        print(f"| {checkout.name} | {r['remeshes']} | {r['runs']} | "
              f"{r['runs'] / r['remeshes']:.2f} | {r['points']:.0f} | {1e3 * r['cpu']:.1f} | "
              f"{f.min():.2f}, {np.median(f):.2f}, {f.max():.2f} |", flush=True)


if __name__ == "__main__":
    main()
