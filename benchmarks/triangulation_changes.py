"""How much of the triangulation changes from one re-mesh to the next? (run by hand; prints
a table)

    python benchmarks/triangulation_changes.py [--n 1000] [--steps 600] [--iv 0.2]

A lubricated run of the reference set-up (bench_implicit.py's: offset roughness, normal +
shear + rolling 3/5, implicit dashpots) is sheared 300 steps, then every re-mesh of the
next --steps steps is recorded. For each pair of consecutive meshes it prints the strain
between them and how many tetrahedra (as sets of four vertex ids) and sphere pairs (the
lubrication pairs) are new. A re-mesh rebuilds the whole triangulation with Qhull; this is
the share of it that an updated (flipped) triangulation would have to redo.
"""

from __future__ import annotations

import argparse
import itertools
import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
from bench_implicit import build, config, time_steps

from suspsim.physics import remesh


def tetrahedra(tri) -> set:
    return set(map(tuple, np.sort(tri.tets, axis=1).tolist()))


def sphere_pairs(tri) -> set:
    i, j = tri.sphere_pairs()
    return set(zip(i.tolist(), j.tolist()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--iv", type=float, default=0.2)
    args = ap.parse_args()
    sim = build(config(args.n, "implicit", True, "offset", iv=args.iv))
    time_steps(sim, 300)
    meshes = []
    triangulate = remesh.triangulate

    def recording(*a, **kw):
        tri = triangulate(*a, **kw)
        meshes.append((sim.state.strain, tri))
        return tri

    remesh.triangulate = recording
    try:
        time_steps(sim, args.steps)
    finally:
        remesh.triangulate = triangulate
    print(f"N = {args.n}, I_v = {args.iv}, dt = {sim.dt:.3g} s")
    print("| strain between meshes | tetrahedra | new | sphere pairs | new | gone |")
    print("|---|---|---|---|---|---|")
    for (s0, a), (s1, b) in itertools.pairwise(meshes):
        ta, tb, pa, pb = tetrahedra(a), tetrahedra(b), sphere_pairs(a), sphere_pairs(b)
        new = len(tb - ta)
        print(f"| {s1 - s0:.4f} | {len(tb)} | {new} ({100 * new / len(tb):.1f} %) "
              f"| {len(pb)} | {len(pb - pa)} | {len(pa - pb)} |")


if __name__ == "__main__":
    main()
