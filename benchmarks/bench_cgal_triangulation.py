"""Would CGAL's regular triangulation make a re-mesh cheaper? (run by hand; prints a table)

    pip install cgal      # CGAL's SWIG bindings; not a dependency of suspsim
    python benchmarks/bench_cgal_triangulation.py [--sizes 1000 8000] [--reps 3]

suspsim's triangulation hands Qhull a 4-D convex hull: the spheres, their periodic images
and the plate points, lifted to (x, |x|² − w). Its lower hull is the regular
triangulation of the weights w = |x|² − lift, so CGAL's Regular_triangulation_3 of those
weighted points is the same triangulation, built incrementally in 3-D as YADE does. This
script takes the lifted points of one re-mesh of the cached compacted packing (the input
Qhull gets inside `triangulate`) and times, in CPU ms (median of --reps):

- Qhull: scipy.spatial.ConvexHull with suspsim's options (what a re-mesh pays now);
- CGAL: making the weighted points (a Python loop: the bindings take one point per call),
  the insertion, and two ways to get the tetrahedra back as vertex indices: iterating over
  the finite cells in Python, or writing the triangulation to a file and parsing it (the
  file lists the vertices in CGAL's own order and rounds their coordinates, so they are
  matched back to the input points by nearest neighbour).

Check: CGAL's number of finite cells equals the number of Qhull's lower facets.
"""

from __future__ import annotations

import argparse
import os
import tempfile

import numpy as np
from bench_pfv_phases import cpu
from bench_triangulation import compacted_packing
from scipy.spatial import ConvexHull, cKDTree

from suspsim.physics.pfv import triangulation as tr

try:
    from CGAL.CGAL_Kernel import Point_3, Weighted_point_3
    from CGAL.CGAL_Triangulation_3 import Regular_triangulation_3
except ImportError as err:  # pragma: no cover - a benchmark's own requirement
    raise SystemExit(f"this benchmark needs CGAL's bindings (pip install cgal): {err}")


def lifted_points(n: int) -> np.ndarray:
    """[m, 4]: the points one `triangulate` call of the compacted packing gives Qhull."""
    x, radius, (length, width, height) = compacted_packing(n)
    captured = []
    hull = tr._hull

    def capture(lifted):
        captured.append(lifted.copy())
        return hull(lifted)

    tr._hull = capture
    try:
        tr.triangulate(x, radius, length, width, height)
    finally:
        tr._hull = hull
    return captured[0]


def cpu_ms(f, reps: int):
    """(median CPU ms of f over reps calls, its last result): bench_pfv_phases.cpu."""
    seconds, out = cpu(f, reps)
    return 1e3 * seconds, out


def cgal_points(lifted: np.ndarray) -> list:
    xs = lifted[:, :3]
    w = np.einsum("ij,ij->i", xs, xs) - lifted[:, 3]
    return [Weighted_point_3(Point_3(*map(float, p)), float(wk)) for p, wk in zip(xs, w)]


def cells_by_iteration(t, lifted: np.ndarray) -> np.ndarray:
    index = {tuple(map(float, p)): k for k, p in enumerate(lifted[:, :3])}
    out = []
    for c in t.finite_cells():
        row = []
        for m in range(4):
            p = c.vertex(m).point().point()
            row.append(index[(p.x(), p.y(), p.z())])
        out.append(row)
    return np.array(out)


def cells_by_file(t, lifted: np.ndarray, path: str) -> np.ndarray:
    t.write_to_file(path)
    with open(path) as f:
        f.readline()  # dimension
        nv = int(f.readline())
        verts = np.loadtxt(f, max_rows=nv)[:, :3]
        nc = int(f.readline())
        cells = np.loadtxt(f, max_rows=nc, dtype=np.int64)
    # vertex 0 of the file is the infinite vertex; the listed ones are 1..nv
    ids = np.concatenate([[-1], cKDTree(lifted[:, :3]).query(verts)[1]])
    cells = ids[cells]
    return cells[(cells >= 0).all(axis=1)]


def row(n: int, reps: int, path: str) -> str:
    lifted = lifted_points(n)
    t_q, hull = cpu_ms(lambda: ConvexHull(lifted, qhull_options=tr.QHULL_OPTIONS), reps)
    lower = int((hull.equations[:, 3] < 0).sum())  # lower facets: outward normal down
    t_p, pts = cpu_ms(lambda: cgal_points(lifted), reps)

    def insert():
        t = Regular_triangulation_3()
        t.insert(pts)
        return t

    t_i, t = cpu_ms(insert, reps)
    t_it, _ = cpu_ms(lambda: cells_by_iteration(t, lifted), 1)
    t_f, cells = cpu_ms(lambda: cells_by_file(t, lifted, path), reps)
    return (f"| {n} | {len(lifted)} | {t_q:.1f} | {t_p:.1f} | {t_i:.1f} | {t_it:.0f} "
            f"| {t_f:.1f} | {t_p + t_i + t_f:.1f} | {lower}, {len(cells)} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    print("| N | points | Qhull | CGAL points | CGAL insert | cells by iteration "
          "| cells by file | CGAL total (file) | cells: Qhull lower, CGAL |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for n in args.sizes:
            print(row(n, args.reps, os.path.join(folder, "regular.txt")))


if __name__ == "__main__":
    main()
