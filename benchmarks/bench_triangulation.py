"""Cost of the periodic regular triangulation (run by hand; prints a table).

    python benchmarks/bench_triangulation.py [--sizes 1000 8000 30000] [--bands 2.5 1.75 1.25]
                                             [--reps 5] [--source both]

For each N and packing: wall seconds per `triangulate` call (best and median of --reps),
its CPU seconds (process time, best; less sensitive to other jobs on the machine), the
wall time spent in Qhull (the rest is the numpy post-processing: images, lifting, the
keep-once test, orientation, checks), the time of edges() + sphere_pairs(), and the
sizes: tetrahedra, edges, sphere pairs, points given to Qhull. --bands are band widths in
largest diameters (1.25 = default); "band/d" is the band finally used (wider if the
power-sphere check widened it).

Packings:
- rsa: random sequential addition at φ ≈ 0.35 in a cell of height 18 ā, L = W (radii
  uniform in [0.015, 0.035] m, docs/model.md §7);
- compacted: the compacted shear packings (φ ≈ 0.58) that benchmarks/bench_dem.py caches in
  results/bench/packings (read only; skipped if absent); N = 30000 is the N = 8000 one
  repeated 2 x 2 in x and z (32000 spheres).
"""

from __future__ import annotations

import argparse
import glob
import math
import time

import numpy as np

from suspsim._kernels.packing import random_sequential_addition
from suspsim.physics.pfv import triangulation as tr

PACKINGS = "results/bench/packings"


def rsa_packing(n, phi=0.35, seed=0):
    rng = np.random.default_rng(seed)
    radius = np.sort(rng.uniform(0.015, 0.035, n))[::-1].copy()
    height = 18 * 0.025
    side = math.sqrt(4.0 / 3.0 * math.pi * np.sum(radius**3) / (phi * height))
    x, placed = random_sequential_addition(radius, side, height, side, seed, 100_000)
    if placed < n:
        raise RuntimeError(f"RSA placed {placed}/{n}")
    return x, radius, (side, side, height)


def compacted_packing(n):
    """The cached compacted packing with n spheres (n = 30000: 2 x 2 copies of 8000)."""
    copies = 1
    if n == 30000:
        n, copies = 8000, 2
    for path in sorted(glob.glob(f"{PACKINGS}/*.npz")):
        with np.load(path) as f:
            if len(f["radius"]) != n:
                continue
            x, radius = f["x"].copy(), f["radius"].copy()
            length, width, height = (float(v) for v in f["cell"])
        xs = [x + [i * length, 0.0, k * width] for i in range(copies) for k in range(copies)]
        return (np.concatenate(xs), np.tile(radius, copies * copies),
                (copies * length, copies * width, height))
    return None


class HullTimer:
    """Wraps triangulation._hull to add up the time spent in Qhull."""

    def __init__(self):
        self.total = 0.0
        self._hull = tr._hull

    def __call__(self, lifted):
        t0 = time.perf_counter()
        try:
            return self._hull(lifted)
        finally:
            self.total += time.perf_counter() - t0


def measure(x, radius, cell, band_factor, reps):
    band = band_factor * 2.0 * radius.max()
    timer = HullTimer()
    tr._hull = timer
    try:
        tri = tr.triangulate(x, radius, *cell, band=band)  # warm-up (and sizes)
        times, cpus, hulls = [], [], []
        for _ in range(reps):
            timer.total = 0.0
            c0, t0 = time.process_time(), time.perf_counter()
            tr.triangulate(x, radius, *cell, band=band)
            times.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            hulls.append(timer.total)
    finally:
        tr._hull = timer._hull
    t0 = time.perf_counter()
    i, _, _ = tri.edges()
    pi, _ = tri.sphere_pairs()
    t_pairs = time.perf_counter() - t0
    k = int(np.argmin(times))
    return dict(best=times[k], median=float(np.median(times)), cpu=min(cpus), hull=hulls[k],
                pairs=t_pairs, tets=tri.n_tets, edges=len(i), spheres=len(pi),
                ext=tri.n_extended, band=tri.band / (2.0 * radius.max()))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000, 30000])
    ap.add_argument("--bands", type=float, nargs="+", default=[2.5, 1.75, 1.25])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--source", choices=["rsa", "compacted", "both"], default="both")
    args = ap.parse_args()

    head = (f"{'packing':>9} {'N':>6} {'phi':>5} {'band/d':>6} {'best s':>8} {'median s':>8} "
            f"{'cpu s':>7} "
            f"{'qhull s':>8} {'post s':>7} {'pairs s':>7} {'tets':>7} {'edges':>7} "
            f"{'sph.pairs':>9} {'ext.pts':>7}")
    print(head)
    print("-" * len(head))
    for n in args.sizes:
        sources = ["rsa", "compacted"] if args.source == "both" else [args.source]
        for src in sources:
            pk = rsa_packing(n) if src == "rsa" else compacted_packing(n)
            if pk is None:
                print(f"{src:>9} {n:>6}  (no cached packing in {PACKINGS})")
                continue
            x, radius, cell = pk
            phi = 4.0 / 3.0 * math.pi * np.sum(radius**3) / np.prod(cell)
            reps = args.reps if n <= 10_000 else max(1, args.reps // 2)
            for bf in args.bands:
                m = measure(x, radius, cell, bf, reps)
                print(f"{src:>9} {len(x):>6} {phi:5.3f} {m['band']:6.2f} {m['best']:8.4f} "
                      f"{m['median']:8.4f} {m['cpu']:7.4f} {m['hull']:8.4f} "
                      f"{m['best'] - m['hull']:7.4f} "
                      f"{m['pairs']:7.4f} {m['tets']:>7} {m['edges']:>7} {m['spheres']:>9} "
                      f"{m['ext']:>7}", flush=True)


if __name__ == "__main__":
    main()
