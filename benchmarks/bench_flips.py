"""A re-mesh by flips against a Qhull rebuild, on consecutive meshes of a sheared run (run
by hand; prints a table).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_flips.py [--sizes 1000 8000] [--iv 0.2 0.02]
        [--steps 1500] [--repeat 3]

For each N and I_v: a lubricated run of the reference set-up (bench_implicit.py's) is
sheared 300 steps, then the positions and cell of every re-mesh of the next --steps steps
are recorded. For each consecutive pair of meshes, the second is made both ways from the
recorded input: rebuilt (triangulate, then the canonical order) and updated by flips from
the first one's canonical triangulation (physics/pfv/flips.py); CPU ms, the lowest of
--repeat, and whether the two are the same tetrahedra with the same shifts in the same
order. Updates that fall back (None) are counted; the rebuild then stands in.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
from bench_implicit import build, config, time_steps

from suspsim.physics import remesh
from suspsim.physics.pfv import flips
from suspsim.physics.pfv.triangulation import triangulate


def recorded_meshes(n: int, iv: float, steps: int) -> list[tuple]:
    """(x [n, 3], radius [n], length, width, height, band hint) of each re-mesh."""
    sim = build(config(n, "implicit", True, "offset", iv=iv))
    time_steps(sim, 300)
    meshes = []

    def recording(x, radius, length, width, height, **kw):
        meshes.append((np.array(x), np.array(radius), length, width, height,
                       kw.get("band_hint", 0.0)))
        return triangulate(x, radius, length, width, height, **kw)

    remesh.triangulate = recording
    try:
        time_steps(sim, steps)
    finally:
        remesh.triangulate = triangulate
    return meshes


def best(f, repeat: int):
    """(result, lowest CPU ms) of f() over repeat calls."""
    times = []
    for _ in range(repeat):
        t = time.process_time()
        out = f()
        times.append(1e3 * (time.process_time() - t))
    return out, min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000])
    ap.add_argument("--iv", type=float, nargs="+", default=[0.2, 0.02])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print("| N | I_v | meshes | tetrahedra | flips per mesh | updated | same as rebuilt | "
          "rebuild CPU ms | update CPU ms | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        for iv in args.iv:
            meshes = recorded_meshes(n, iv, args.steps)
            x, r, length, width, height, hint = meshes[0]
            tri = flips.canonical(triangulate(x, r, length, width, height, band_hint=hint))
            flips.update(tri, x, r, length, width, height)  # compiled before timing
            t_rebuild, t_update, n_flips, updated, same = [], [], [], 0, 0
            for x, r, length, width, height, hint in meshes[1:]:
                ref, ms = best(lambda: flips.canonical(triangulate(
                    x, r, length, width, height, band_hint=hint)), args.repeat)
                t_rebuild.append(ms)
                up, ms = best(lambda: flips.update(tri, x, r, length, width, height),
                              args.repeat)
                if up is None:
                    tri = ref
                    continue
                updated += 1
                t_update.append(ms)
                n_flips.append(up.flips)
                same += bool(np.array_equal(up.tets, ref.tets)
                             and np.array_equal(up.shifts, ref.shifts))
                tri = up
            k = len(meshes) - 1
            print(f"| {n} | {iv:g} | {k} | {tri.n_tets} | {np.mean(n_flips):.0f} | "
                  f"{updated} / {k} | {same} / {updated} | {np.median(t_rebuild):.1f} | "
                  f"{np.median(t_update):.2f} | "
                  f"{np.median(t_rebuild) / np.median(t_update):.1f} |", flush=True)


if __name__ == "__main__":
    main()
