"""The next re-mesh's triangulation by flips of the last one, instead of a Qhull rebuild.

Between two re-meshes the spheres move by a fraction of a radius and about a twentieth of
the tetrahedra change (docs/performance.md). The last mesh's tetrahedra, at the new
positions, are a triangulation as long as none has turned over; 2-3 and 3-2 flips of the
faces that are no longer regular (the power test on the same perturbed weights as Qhull's
lifting) then lead to the regular triangulation, the one Qhull would build: for points
in general position it is unique. The plate points do not move in x and z, so the plate
faces stay as they are. Whenever the update cannot vouch for its result (a tetrahedron
turned over, a sign within round-off of zero, a face no flip mends, a flat tetrahedron)
it returns None and the caller rebuilds with Qhull.

Both ways end in `canonical` (kernels/flips.py): the same tetrahedra in the same order
with the same shifts, whichever way they were made, so that which way a mesh was made
changes nothing downstream (nor does a resumed run, which rebuilds its first mesh with
Qhull).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..._kernels import flips as kf
from .triangulation import Triangulation, sites

# at most this many flips per tetrahedron before the update gives up (a re-mesh flips ~0.05)
MAX_FLIPS_PER_TET = 0.5
# a tetrahedron with |6 V| below this fraction of the product of its edges is flat: its power
# centre is Qhull's facet plane's (triangulate), so the update leaves such meshes to Qhull
FLAT = 1e-12
# a motion that turns a tetrahedron over is tried in halves, quarters, eighths
MAX_HALVINGS = 3


def canonical(tri: Triangulation) -> Triangulation:
    """tri in canonical form (kernels/flips.canonical), with its face adjacency [t, 4] in its
    cache for the next update; tri itself if its tetrahedra cannot be put so (repeated ids or
    shifts beyond int8: cells of a few spheres; more points than the face keys hold)."""
    nbr, ok = kf.face_adjacency(tri.tets, tri.shifts.astype(np.int64), tri.plate)
    if not ok:
        return tri
    form = _canonical_form(tri.points, tri.tets, tri.shifts.astype(np.int64), nbr,
                           tri.length, tri.width, tri.height)
    if form is None:
        return tri
    tets, shifts, nbr, order = form
    hint = None if tri._centre_hint is None else tri._centre_hint[order]
    out = Triangulation(tri.points, tri.weights, tri.n_spheres, tri.plate, tets, shifts,
                        tri.length, tri.width, tri.height, tri.joggled, tri.band,
                        tri.n_extended, tri.band_needed, hint, flips=tri.flips)
    out._cache["adjacency"] = nbr
    return out


def update(old: Triangulation, x, radius, length, width, height, seed=0,
           halvings=MAX_HALVINGS) -> Triangulation | None:
    """The periodic regular triangulation of spheres x [n, 3] [m], radius [n] [m] in the
    cell (length, width, height [m]), by flips of old (a canonical triangulation of the same
    spheres, from `canonical` or an earlier update, made with the same seed), in canonical
    form; None where the update cannot vouch for it (then rebuild with triangulate).

    Where the motion turned a tetrahedron over, or left a face no flip mends, the motion is
    made in two halves, each updated in turn (at most `halvings` times nested)."""
    nbr = old._cache.get("adjacency")
    if nbr is None or float(length) != old.length or float(width) != old.width:
        return None
    points, weights, plate, lift, _, _ = sites(x, radius, length, width, height, None, seed)
    n = old.n_spheres
    if (len(points) != len(old.points) or not np.array_equal(plate, old.plate)
            or not np.array_equal(points[n:, 0::2], old.points[n:, 0::2])):
        return None  # other plate points (a dilute sample's spacing follows its height)
    # a sphere that crossed a periodic face since: its base position jumped by a cell, the
    # images of it in the tetrahedra shift the other way
    wrap = np.zeros((len(points), 2), np.int64)
    wrap[:n, 0] = np.rint((old.points[:n, 0] - points[:n, 0]) / old.length)
    wrap[:n, 1] = np.rint((old.points[:n, 2] - points[:n, 2]) / old.width)
    shifts = old.shifts.astype(np.int64) + wrap[old.tets]
    max_flips = int(MAX_FLIPS_PER_TET * old.n_tets) + 16
    status, tets, shifts, nbr, n_flips = kf.flip_to_regular(
        points, lift, old.tets, shifts, nbr, old.length, old.width, max_flips)
    if status in (kf.FAIL_INVERTED, kf.FAIL_STUCK) and halvings > 0:
        across = np.column_stack([wrap[:n, 0] * old.length, np.zeros(n), wrap[:n, 1] * old.width])
        motion = points[:n] + across - old.points[:n]  # [n, 3] [m], continuous
        half = update(old, old.points[:n] + 0.5 * motion, radius, length, width,
                      0.5 * (old.height + float(height)), seed, halvings - 1)
        if half is None:
            return None
        tri = update(half, x, radius, length, width, height, seed, halvings - 1)
        return None if tri is None else replace(tri, flips=half.flips + tri.flips)
    if status != kf.OK:
        return None
    form = _canonical_form(points, tets, shifts, nbr, old.length, old.width, float(height))
    if form is None:
        return None
    tets, shifts, nbr, _ = form
    centres, needed, flat = kf.power_spheres(points, weights, tets, shifts, old.length,
                                             old.width, FLAT)
    if flat:
        return None  # a flat tetrahedron: its centre needs Qhull's facet plane
    tri = Triangulation(points, weights, n, plate, tets, shifts, old.length, old.width,
                        float(height), False, old.band, 0, needed, centres, flips=n_flips)
    tri._cache["adjacency"] = nbr
    return tri


def _canonical_form(points, tets, shifts, nbr, length, width, height):
    """(tets [t, 4], shifts [t, 4, 2] int8, nbr [t, 4], order [t]: the input index of each)
    of the canonical form, in the Z-order of the centroids, ties by vertex ids, then shifts
    (sorted by ids alone, neighbouring pores would be far apart in memory: a coupled step
    cost twice as much); None if a tetrahedron has no image in the cell or shifts beyond
    int8."""
    tets, shifts, perm, ok = kf.canonical(points, tets, shifts, length, width)
    if not ok or np.abs(shifts).max(initial=0) > 127:
        return None
    by_ids = kf.tet_order(tets, shifts, len(points))
    keys = kf.morton_keys(points, tets, shifts, length, width, height)
    order = by_ids[np.argsort(keys[by_ids], kind="stable")]
    return (tets[order], shifts[order].astype(np.int8), kf.permute_adjacency(nbr, order, perm),
            order)
