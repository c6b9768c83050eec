"""Periodic regular (weighted Delaunay) triangulation of sphere centres between two plates.

docs/model.md §5, first bullet. The spheres (centres x, radii a) live in a cell periodic in x
(length L) and z (width W), between plates at y = 0 and y = H. The regular triangulation
with weights a² (power distance |p − c|² − a²) is the lower convex hull of the points
lifted to (x, y, z, |x|² − a²), computed by Qhull (scipy.spatial.ConvexHull in 4-D).

- Plates: "plate points" of weight 0 on each plate plane (a jittered grid, spacing about
  the mean diameter) are vertices of the triangulation, so that its tetrahedra tile the
  slab 0 ≤ y ≤ H exactly. Two internal "sentinel" points far beyond the plates keep
  Qhull from building each plate as one huge degenerate facet; their tetrahedra are
  dropped, and they are checked to change no tetrahedron between the plates.
- Periodicity: images of the points within a band of the x and z faces are added; a
  tetrahedron is kept iff its centroid lies in [0, L) × [0, W), decided by an exact test
  that gives the same answer for every image of it, so each periodic tetrahedron is kept
  exactly once. Every kept tetrahedron is checked to be a true tetrahedron of the
  infinite periodic triangulation (its power sphere, grown by the largest radius, lies
  inside the extended region); if one is not, the band is widened and Qhull rerun.
- Degeneracies (lattices: many co-spherical points) are broken consistently in all
  images by a tiny, fixed per-point perturbation of the lifted weights (PERTURBATION ·
  d̄²), so that the periodic triangulation is well defined and conforming. Facets Qhull
  still merges are kept or dropped as a whole, so that the volume sum stays exact.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..._kernels import triangulation as kt

try:  # Qhull's facets without ConvexHull's extras (its volume and area, 7-16 % of the call)
    from scipy.spatial._qhull import _Qhull
except ImportError:  # a scipy without it: ConvexHull, the same Qhull run
    _Qhull = None

SPHERE, BOTTOM_PLATE, TOP_PLATE = 0, 1, 2  # codes of Triangulation.plate

# Qt: simplicial output (merged facets triangulated); Q12: accept wide merges, which
# nearly degenerate inputs (lattices) can produce, rather than stop with an error.
QHULL_OPTIONS = "Qt Q12"
# default band of periodic images, in largest diameters: wide enough that the kept
# tetrahedra of sheared packings are certified at the first Qhull run (no widening in 18
# re-meshes at N = 1000, I_v = 0.2 and 0.45, against 6 of 8 at 1.0 and 2 of 10 at 1.1); loose
# samples and lattices need more and get it from the widening, silently at the default
BAND = 1.25
# facets with normal·e4 above −LOWER_TOL are vertical (their projection is flat) or upper
LOWER_TOL = 1e-10
# relative size (units of d̄², d̄ the mean diameter) of the per-point perturbation of the
# lifted weights: ≳10³ × Qhull's round-off up to ~10⁵ points, physically negligible
PERTURBATION = 1e-9

_EDGE_SLOTS = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
# _REL[code_i, code_j]: code of the shift of j relative to i, shift codes (kx+1)·3 + kz+1
_REL = np.array([[(kj // 3 - ki // 3 + 2) * 5 + (kj % 3 - ki % 3 + 2) for kj in range(9)]
                 for ki in range(9)], dtype=np.int64)


class TriangulationWarning(UserWarning):
    """The triangulation needed a fallback (joggle, wider band) or failed a self-check."""


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Periodic regular triangulation of spheres + plate points between the plates.

    points [n + m, 3] base positions [m] (spheres wrapped into [0, L) × [0, W) in x, z,
    then plate points: bottom ones first); weights [n + m] a² for spheres, 0 for plate
    points [m²]; plate [n + m] int8: 0 sphere, 1 bottom plate point, 2 top plate point;
    tets [t, 4] int64 base vertex ids, positively oriented; shifts [t, 4, 2] int8 periodic
    image shift (kx, kz) of each vertex: its position is points[id] + (kx L, 0, kz W).
    length, width, height: L, W, H [m]; joggled: Qhull needed "QJ" (input joggled);
    band: width [m] of the band of periodic images finally used; n_extended: number of
    points (with images) given to Qhull; band_needed: the narrowest band [m] that certifies
    every tetrahedron (how far their power spheres, grown by the largest weight's root,
    reach beyond the x and z faces); flips: made from the previous mesh by this many flips
    (physics/pfv/flips.py), −1 if built by Qhull.
    """

    points: np.ndarray
    weights: np.ndarray
    n_spheres: int
    plate: np.ndarray
    tets: np.ndarray
    shifts: np.ndarray
    length: float
    width: float
    height: float
    joggled: bool
    band: float = 0.0
    n_extended: int = 0
    band_needed: float = 0.0
    # power centres from Qhull's facet planes: the fallback for (near-)flat tetrahedra
    _centre_hint: np.ndarray | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)
    flips: int = -1

    @property
    def n_tets(self) -> int:
        return len(self.tets)

    def plate_points(self, code: int) -> np.ndarray:
        """Vertex ids [k] of the points of one plate (code BOTTOM_PLATE or TOP_PLATE), in
        increasing order. Cached, read-only (the fluid forces on the plates, every step)."""
        key = ("plate_points", code)
        if key not in self._cache:
            ids = np.flatnonzero(self.plate == code)
            ids.setflags(write=False)
            self._cache[key] = ids
        return self._cache[key]

    def vertex_positions(self) -> np.ndarray:
        """Actual (shifted) vertex positions [t, 4, 3] [m]. Cached, read-only (the pore
        geometry, the volumes and the power centres each need them)."""
        if "positions" not in self._cache:
            pos = _shifted(self.points[self.tets], self.shifts, self.length, self.width)
            pos.setflags(write=False)
            self._cache["positions"] = pos
        return self._cache["positions"]

    def volumes(self) -> np.ndarray:
        """Signed tetrahedron volumes [t] [m³] (≥ 0: tetrahedra are positively oriented)."""
        return _signed_volumes(self.vertex_positions())

    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unique periodic edges: (i [e], j [e], shift [e, 2]) with i < j and the image of j
        at base + shift relative to i; each periodic edge exactly once.

        i == j only for an edge between a point and its own image (cells narrower than
        about two tetrahedra); its shift is then chosen lexicographically positive.
        Sorted by (i, j, shift). Arrays are cached and read-only.
        """
        if "edges" not in self._cache:
            a = self.tets[:, _EDGE_SLOTS[:, 0]]  # [t, 6]
            b = self.tets[:, _EDGE_SLOTS[:, 1]]
            sc = (self.shifts[..., 0] + 1) * 3 + (self.shifts[..., 1] + 1)  # [t, 4] in 0..8
            # relative shift of b from a, coded (rx + 2) * 5 + (rz + 2) in 0..24; the
            # opposite edge has code 24 − rel, and (0, 0) is 12
            rel = _REL[sc[:, _EDGE_SLOTS[:, 0]], sc[:, _EDGE_SLOTS[:, 1]]]
            # one orientation per edge: i < j, or for a self-image edge a positive shift
            flip = (a > b) | ((a == b) & (rel < 12))
            rel = np.where(flip, 24 - rel, rel)
            n = len(self.points)
            key = _unique(((np.minimum(a, b) * n + np.maximum(a, b)) * 25 + rel).ravel())
            rel, key = key % 25, key // 25
            out = (key // n, key % n, np.column_stack([rel // 5 - 2, rel % 5 - 2]).astype(np.int8))
            for arr in out:
                arr.setflags(write=False)
            self._cache["edges"] = out
        return self._cache["edges"]

    def sphere_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Unique sphere-sphere pairs (i < j, both < n_spheres), sorted by (i, j), one entry per
        physical pair whatever the shifts (for lubrication). Cached, read-only."""
        if "pairs" not in self._cache:
            # the sphere-sphere edges of edges() without their shifts, i.e. those with
            # i < j < n_spheres, made from the tetrahedra directly
            out = kt.sphere_pairs(self.tets, self.n_spheres)
            for arr in out:
                arr.setflags(write=False)
            self._cache["pairs"] = out
        return self._cache["pairs"]

    def power_centres(self) -> np.ndarray:
        """Power centres [t, 3] [m]: the points at equal power distance from the 4 weighted
        vertices (actual, shifted positions p_k, weights w_k), solving
        2(p_k − p_0)·c = |p_k|² − w_k − |p_0|² + w_0, k = 1..3.

        Solved relative to p_0 by Cramer's rule; for (near-)flat tetrahedra, whose system is
        singular, the centre of Qhull's facet plane is used instead. Cached, read-only.
        """
        if "centres" not in self._cache:
            c = _power_centres(self.vertex_positions(), self.weights[self.tets], self._centre_hint)
            c.setflags(write=False)
            self._cache["centres"] = c
        return self._cache["centres"]


def triangulate(x, radius, length, width, height, band=None, plate_spacing=None, seed=0,
                band_hint=0.0) -> Triangulation:
    """Periodic regular triangulation of the spheres (x [n, 3] [m], radius [n] [m]) between
    plates at y = 0 and y = height, periodic in x (length) and z (width) [m].

    band [m]: width of the band of periodic images (default BAND × the largest diameter);
    widened automatically while a kept tetrahedron might depend on points outside it, with
    a TriangulationWarning when it was given;
    band_hint [m]: without a given band, start from this band where it is wider than the
    default (e.g. the band_needed of the previous mesh of a configuration like this one:
    the same tetrahedra from one Qhull run instead of two, when the default band would be
    too narrow);
    plate_spacing [m]: spacing of the plate points (default: the mean diameter, or the mean
    distance (L W H / n)^(1/3) between centres if larger, i.e. in dilute samples); seed: of
    the plate points' jitter and of the degeneracy-breaking perturbation (deterministic).
    """
    points, weights, plate, lift_weights, spacing, diameter = sites(
        x, radius, length, width, height, plate_spacing, seed)
    length, width, height = float(length), float(width), float(height)
    radius = np.asarray(radius, dtype=np.float64).reshape(-1)
    n = len(radius)

    given = band is not None  # the default band widens silently: the result is the same
    if band is None:
        band = min(max(BAND * 2.0 * float(radius.max()), float(band_hint)), max(length, width))
    band = float(band)
    if band <= 0:
        raise ValueError("band must be positive")
    cell = (length, width, height)
    depth = max(length, width, 4.0 * max(spacing, 2.0 * float(radius.max())))
    depth_tries = 0
    while True:
        (tets, shifts, hint, joggled, n_band, need, needed, n_depth, n_ext,
         total) = _triangulate_once(points, weights, lift_weights, cell, band, depth, diameter)
        retry = False
        if n_depth and depth_tries < 3:
            warnings.warn(f"{n_depth} tetrahedra reach the sentinel points {depth:.4g} m "
                          "beyond the plates: moved twice as far", TriangulationWarning,
                          stacklevel=2)
            depth *= 2.0
            depth_tries += 1
            retry = True
        cell_volume = length * width * height
        short = abs(total - cell_volume) > 1e-9 * cell_volume
        if (n_band or short) and band < max(length, width):
            # a missing volume (tetrahedra absent from the extended set altogether, e.g. a
            # coarse plate grid with no point in the band) calls for whole copies
            new_band = min(max(1.25 * band, 1.05 * need) if n_band else max(length, width),
                           max(length, width))
            what = f"{n_band} tetrahedra" if n_band else "the volume"
            if given:
                warnings.warn(f"band {band:.4g} m too narrow for {what}: widened to "
                              f"{new_band:.4g} m", TriangulationWarning, stacklevel=2)
            band = new_band
            retry = True
        if not retry:
            break
    if n_depth:
        warnings.warn(f"{n_depth} tetrahedra reach the sentinel points {depth:.4g} m beyond "
                      "the plates", TriangulationWarning, stacklevel=2)
    if n_band:
        warnings.warn(f"{n_band} tetrahedra may depend on periodic images beyond one cell "
                      "(cell too small for its spheres)", TriangulationWarning, stacklevel=2)

    tri = Triangulation(points, weights, n, plate, tets, shifts, length, width, height,
                        joggled, band, n_ext, needed, hint)
    if short:
        warnings.warn(f"tetrahedra volume {total:.12g} m³ differs from the cell's "
                      f"{length * width * height:.12g} m³", TriangulationWarning, stacklevel=2)
    return tri


def sites(x, radius, length, width, height, plate_spacing=None, seed=0):
    """The weighted points of the triangulation of spheres x [n, 3] [m], radius [n] [m] in
    the cell: (points [n + m, 3] (spheres wrapped into [0, L) × [0, W), then the plate
    points, bottom first) [m], weights [n + m] [m²], plate codes [n + m] int8, the lifted
    weights with the degeneracy-breaking perturbation [n + m] [m²], the plate spacing [m],
    the mean diameter [m]); the same arrays for the same input, bit for bit (triangulate and
    the flip update both start here)."""
    x = np.array(x, dtype=np.float64, copy=True).reshape(-1, 3)
    radius = np.asarray(radius, dtype=np.float64).reshape(-1)
    length, width, height = float(length), float(width), float(height)
    n = len(x)
    if n == 0 or radius.shape != (n,):
        raise ValueError(f"need n ≥ 1 spheres with one radius each (x {x.shape}, radius "
                         f"{radius.shape})")
    if min(length, width, height) <= 0 or np.any(radius <= 0):
        raise ValueError("cell sizes and radii must be positive")
    if not np.all(np.isfinite(x)):
        raise ValueError("sphere positions must be finite")
    if np.any(x[:, 1] <= 0) or np.any(x[:, 1] >= height):
        k = int(np.argmax((x[:, 1] <= 0) | (x[:, 1] >= height)))
        raise ValueError(f"sphere {k} has its centre at y = {x[k, 1]:.6g}, outside the plates "
                         f"(0, {height:.6g})")
    # base positions in the cell: the periodic-image bookkeeping assumes [0, L) × [0, W)
    for axis, size in ((0, length), (2, width)):
        x[:, axis] = np.mod(x[:, axis], size)
        x[x[:, axis] >= size, axis] -= size  # np.mod(−tiny, L) rounds to L

    diameter = 2.0 * float(radius.mean())
    # about the mean diameter in a dense packing; the mean distance between centres in a
    # dilute one, lest the plates hold far more points than the spheres
    mean_gap = (length * width * height / n) ** (1.0 / 3.0)
    spacing = max(diameter, mean_gap) if plate_spacing is None else float(plate_spacing)
    if spacing <= 0:
        raise ValueError("plate_spacing must be positive")
    rng = np.random.default_rng(seed)
    bottom = _plate_points(rng, length, width, 0.0, spacing)
    top = _plate_points(rng, length, width, height, spacing)
    points = np.vstack([x, bottom, top])
    weights = np.concatenate([radius**2, np.zeros(len(bottom) + len(top))])
    plate = np.concatenate([np.full(n, SPHERE), np.full(len(bottom), BOTTOM_PLATE),
                            np.full(len(top), TOP_PLATE)]).astype(np.int8)
    # plate points need no perturbation: their jitter already makes them generic
    lift_weights = weights.copy()
    lift_weights[:n] += PERTURBATION * diameter**2 * np.random.default_rng(
        [seed, 1]).uniform(-1.0, 1.0, n)
    return points, weights, plate, lift_weights, spacing, diameter


# -- internals -----------------------------------------------------------------------------


def _plate_points(rng, length, width, y, spacing) -> np.ndarray:
    """Jittered grid [m, 3] on the plane at height y, strictly inside [0, L) × [0, W)."""
    nx = max(1, round(length / spacing))
    nz = max(1, round(width / spacing))
    ix, iz = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
    # jitter of ±1/4 cell: the grid is then generic (no co-circular quadruples) and stays
    # strictly inside the cell
    jx = rng.uniform(-0.25, 0.25, ix.shape)
    jz = rng.uniform(-0.25, 0.25, iz.shape)
    px = (ix + 0.5 + jx).ravel() * (length / nx)
    pz = (iz + 0.5 + jz).ravel() * (width / nz)
    return np.column_stack([px, np.full(px.shape, y), pz])


def _shifted(pos, shifts, length, width) -> np.ndarray:
    """Positions [..., 3] + (kx L, 0, kz W), shifts [..., 2] (always the same float formula,
    so that an image is bit-identical wherever it is computed)."""
    out = np.array(pos, dtype=np.float64, copy=True)
    out[..., 0] += shifts[..., 0] * length
    out[..., 2] += shifts[..., 1] * width
    return out


def _signed_volumes(pos) -> np.ndarray:
    """Signed volumes [t] of tetrahedra pos [t, 4, 3]; swapping vertices 2 and 3 negates it
    exactly (the cross product's terms only change sign)."""
    d1 = pos[:, 1] - pos[:, 0]
    d2 = pos[:, 2] - pos[:, 0]
    d3 = pos[:, 3] - pos[:, 0]
    return np.einsum("ij,ij->i", d1, _cross(d2, d3)) / 6.0


def _power_centres(pos, w, hint) -> np.ndarray:
    """Power centres [t, 3] of tetrahedra pos [t, 4, 3] with weights w [t, 4]."""
    d1, d2, d3 = (pos[:, k] - pos[:, 0] for k in (1, 2, 3))
    r1, r2, r3 = ((d * d).sum(1) - w[:, k] + w[:, 0] for d, k in ((d1, 1), (d2, 2), (d3, 3)))
    c23, c31, c12 = _cross(d2, d3), _cross(d3, d1), _cross(d1, d2)
    det = np.einsum("ij,ij->i", d1, c23)
    scale = np.linalg.norm(d1, axis=1) * np.linalg.norm(d2, axis=1) * np.linalg.norm(d3, axis=1)
    ok = np.abs(det) > 1e-12 * scale
    safe = np.where(ok, det, 1.0)
    c = pos[:, 0] + (r1[:, None] * c23 + r2[:, None] * c31 + r3[:, None] * c12) / (
        2.0 * safe[:, None])
    if hint is not None:
        c[~ok] = hint[~ok]
    else:
        c[~ok] = np.nan
    return c


def _extend(points, length, width, bx, bz):
    """Periodic images within bx of the x faces and bz of the z faces (corners included).

    Returns (base ids [N], shifts [N, 2] int8) of the extended set, the cell's own points
    first."""
    xs, zs = points[:, 0], points[:, 2]
    ids, kxs, kzs = [], [], []
    for kx in (0, 1, -1):
        mx = np.ones(len(points), bool) if kx == 0 else (
            xs < bx if kx == 1 else xs >= length - bx)
        for kz in (0, 1, -1):
            mz = np.ones(len(points), bool) if kz == 0 else (
                zs < bz if kz == 1 else zs >= width - bz)
            sel = np.flatnonzero(mx & mz)
            ids.append(sel)
            kxs.append(np.full(len(sel), kx, np.int8))
            kzs.append(np.full(len(sel), kz, np.int8))
    return np.concatenate(ids), np.column_stack([np.concatenate(kxs), np.concatenate(kzs)])


def _hull(lifted):
    """The convex hull of the lifted points [N, 4]: (simplices [F, 4] point indices, plane
    equations [F, 5]) of its facets, as ConvexHull gives them, retried with "QJ" on a Qhull
    error; and whether it was joggled."""
    try:
        return _hull_facets(lifted, QHULL_OPTIONS), False
    except QhullError as err:
        warnings.warn(f"Qhull failed ({str(err).splitlines()[0]}); retrying with joggled "
                      "input (QJ)", TriangulationWarning, stacklevel=4)
    return _hull_facets(lifted, QHULL_OPTIONS + " QJ"), True


def _hull_facets(lifted, options):
    """(simplices, equations) of ConvexHull(lifted, qhull_options=options): the same Qhull
    run through scipy's own wrapper, without the volume and area ConvexHull also computes."""
    if _Qhull is None:
        hull = ConvexHull(lifted, qhull_options=options)
        return hull.simplices, hull.equations
    qhull = _Qhull(b"i", np.ascontiguousarray(lifted, dtype=np.float64),
                   options.encode("latin1"), required_options=b"Qt")
    try:
        qhull.triangulate()
        simplices, _, equations, _, _ = qhull.get_simplex_facet_array()
    finally:
        qhull.close()
    return simplices, equations


def _triangulate_once(points, weights, lift_weights, cell, band, depth, diameter):
    """One Qhull run with periodic images in the given band and sentinels at the given
    depth beyond the plates.

    Returns (tets, shifts, power centre hints, joggled, number of kept tetrahedra not
    certified by the band, the band that would certify them, the band that certifies every
    kept tetrahedron, number reached by a sentinel, number of points given to Qhull, total
    volume).
    """
    length, width, height = cell
    bx, bz = min(band, length), min(band, width)
    base, ks = _extend(points, length, width, bx, bz)
    pos = _shifted(points[base], ks, length, width)
    # One sentinel point far below the bottom plate and one far above the top plate. The
    # plate points are coplanar: without the sentinels each plate is a huge degenerate
    # (vertical) facet of the 4-D hull, which Qhull builds by repeated merging (~1/2 of
    # its time at n = 1000). With them no hull facet contains four plate points, and
    # their cones onto the plate triangles are dropped; they change no tetrahedron
    # between the plates as long as they lie outside its power sphere (checked below).
    sentinels = np.array([[0.5 * length, -depth, 0.5 * width],
                          [0.5 * length, height + depth, 0.5 * width]])
    n_ext = len(base)

    # centre and scale (units of d̄) for Qhull's precision; the lifted coordinate is then
    # scaled to the range of the others (as Qhull's Qbb would), an affine map that
    # leaves the lower hull unchanged
    origin = np.array([0.5 * length, 0.5 * height, 0.5 * width])
    xs = (np.vstack([pos, sentinels]) - origin) / diameter
    lift = np.einsum("ij,ij->i", xs, xs)
    lift[:n_ext] -= lift_weights[base] / diameter**2
    lift -= lift.mean()
    s_lift = np.abs(xs).max() / max(np.abs(lift).max(), 1e-300)
    (simp, eq), joggled = _hull(np.column_stack([xs, lift * s_lift]))

    lower = kt.lower_facets(simp, eq, n_ext, LOWER_TOL)
    simp = simp[lower]
    eq = eq[lower]
    keep = _keep_once(points, pos, base, ks, simp, eq, length, width)
    simp, eq = simp[keep], eq[keep]

    # swapping vertices 2 and 3 orients positively
    vpos = pos[simp]
    vol = _signed_volumes(vpos)
    neg = vol < 0
    vb, vk = kt.orient_and_gather(simp, neg, base, ks)  # [t, 4] base ids, [t, 4, 2] shifts
    vol[neg] = -vol[neg]  # exact: see _signed_volumes
    # flat tetrahedra (co-spherical points Qhull merged) have no unique power centre and no
    # volume: the checks below skip them
    solid = np.abs(vol) > 1e-12 * diameter**3

    # power centre C of the facet plane n·(X, s·l) + d = 0, from l = 2C·X − |C|² + R²
    hint = origin + diameter * (-eq[:, :3] / (2.0 * eq[:, 3:4] * s_lift))
    # A point q missing from the extended set (outside [−bx, L + bx) in x, or the like in
    # z) with weight ≤ w_max is no closer in power than the vertices, whatever its
    # position, if |c − q|² ≥ R² + w_max (R² = |c − p_0|² − w_0): then the tetrahedron is
    # one of the infinite periodic triangulation (certified). The sentinels (weight 0)
    # must be outside every kept power sphere, with a margin well above the lifting
    # perturbation (reached: one is not).
    margin = 1e-6 * diameter**2
    rho, certified, reached = kt.power_sphere_checks(
        hint, pos, simp[:, 0], weights[vb[:, 0]], weights.max(), sentinels, margin, bx, bz,
        length, width)
    bad = solid & ~certified
    return (vb, vk, hint, joggled, int(np.count_nonzero(bad)), _band_needed(hint, rho, bad,
            length, width), _band_needed(hint, rho, solid, length, width),
            int(np.count_nonzero(solid & reached)), n_ext + len(sentinels), float(vol.sum()))


def _band_needed(hint, rho, mask, length, width) -> float:
    """The band [m] that certifies the tetrahedra of mask [t] (power centres hint [t, 3],
    power radii grown by √w_max rho [t]): how far their spheres reach beyond the cell's x
    and z faces; 0 for none."""
    if not np.any(mask):
        return 0.0
    hb, rb = hint[mask], rho[mask]
    return float(max(np.max(rb - hb[:, 0]), np.max(hb[:, 0] + rb - length),
                     np.max(rb - hb[:, 2]), np.max(hb[:, 2] + rb - width)))


def _keep_once(points, pos, base, ks, simp, eq, length, width) -> np.ndarray:
    """Mask [T] of the lower facets (simp [T, 4] indices into the extended set: positions
    pos, base ids base, shifts ks) to keep: those whose centroid is in [0, L) × [0, W).

    Exact for every image at once: with the vertex set's base coordinates summed in a
    fixed order (sorted by base id and shift) to u, its shift sum S and size k, the
    centroid (u + S L)/k is in [0, L) iff −S·L ≤ u < (k − S)·L, and an image shifted by t
    has S + k t, whose interval ends exactly where the next one starts. Facets that Qhull
    merged (co-spherical points, same plane equation) are triangulated differently in
    different images: they are kept or dropped as a whole, by the centroid of their
    vertex set.
    """
    t = len(simp)
    n = len(points)
    group, n_groups = _plane_groups(eq)
    if n_groups == t:
        # no merged facet: a float prefilter first (it settles all but the tetrahedra
        # within round-off of the cell's faces), then the exact test on the rest
        return kt.keep_unmerged(points, pos, base, ks, simp, length, width, 1e-9)
    vb, vk = base[simp], ks[simp].astype(np.int64)
    code = vb * 9 + (vk[..., 0] + 1) * 3 + (vk[..., 1] + 1)  # [T, 4] (base id, shift) order
    key = _unique((group[:, None] * (9 * n) + code).ravel())  # distinct vertices per group
    g = key // (9 * n)
    b = (key // 9) % n
    kx = (key % 9) // 3 - 1
    kz = key % 3 - 1
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    k = np.diff(np.r_[starts, len(key)]).astype(np.float64)
    keep_g = np.ones(n_groups, bool)
    for axis, kk, size in ((0, kx, length), (2, kz, width)):
        u = np.add.reduceat(points[b, axis], starts)
        ssum = np.add.reduceat(kk, starts).astype(np.float64)
        keep_g &= (-ssum * size <= u) & (u < (k - ssum) * size)
    return keep_g[group]


def _plane_groups(eq) -> tuple[np.ndarray, int]:
    """Group ids [T] of facets with bit-identical plane equations (Qhull shares one plane
    among the simplices of a merged facet), and the number of groups."""
    bits = np.ascontiguousarray(eq).view(np.uint64)
    # identical planes have identical normal·e4 bits: usually all differ, which settles it
    e4 = np.sort(bits[:, 3])
    if len(e4) < 2 or np.all(e4[1:] != e4[:-1]):
        return np.arange(len(eq)), len(eq)
    _, group = np.unique(bits, axis=0, return_inverse=True)
    group = group.reshape(-1)
    return group, int(group.max()) + 1


def _unique(a) -> np.ndarray:
    """Sorted distinct values of a 1-D integer array (np.unique's hash path is ~50x slower
    on large int64 keys)."""
    a = np.sort(a)
    return a[np.r_[True, a[1:] != a[:-1]]] if len(a) else a


def _cross(a, b) -> np.ndarray:
    """Row-wise cross products [t, 3] of a, b [t, 3] (np.cross is slow on small rows)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out
