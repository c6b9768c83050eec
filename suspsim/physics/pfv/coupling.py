"""Fluid forces of the DEM-PFV method on the spheres and the plates (docs/model.md §5, last bullets).

Force on vertex k (sphere or plate point) from the pore pressures, over the **unique**
facets f containing k (each physical throat i → j once, in pore i's frame):

    F_k = Σ_f (p_i − p_j) w_k,f n_{i→j},   w_k,f = A_k + S_ij S_k,f^solid / S_f^solid,

the pressure on the sphere's cross-section A_k plus its share of the viscous drag,
shared by wetted area (S_f^solid = Σ_v S_v,f^solid over the facet's three vertices).
Plate points have A = 0 and, with geometry's `plate_drag`, their half of the plate area
under the throat as S^solid: their rows are the plates' share of the drag. The plates also
take the pressure of the pores touching them: a boundary facet b of pore i (area S_b)
pushes its plate with p_i S_b along the outward normal of the fluid domain (−y on the
bottom plate, +y on the top), a third on each of its three plate points. Summing the rows
of a plate's points gives the full fluid force on that plate (`plate_forces`).

Decisions:
- Fluid area in the drag share: S_f − Σ_v A_v, **not** geometry's floored S_ij. Then
  Σ_v w_v,f = S_f exactly, so the forces on a facet's three vertices sum to
  (p_i − p_j) S_f n_{i→j} and momentum is conserved to round-off: by the divergence
  theorem on every (closed) tetrahedron, Σ_f (p_i − p_j) S_f n_{i→j} is minus the
  boundary sum Σ_b p_i S_b n_out, so for a periodic pressure field the forces on all
  vertices (plate pressure included) sum to zero, for any p. The two areas differ only
  where overlapping spheres cover (nearly) the whole facet (geom.floored["fluid_area"]);
  the drag share is then negative, which removes the cross-sections counted twice.
- A facet with no wetted solid surface at all (S_f^solid = 0: flat bi-pyramids, or plate
  points only with plate_drag off) shares its drag equally among its three vertices.
- Mean gradient (solver convention: the image of pore j shifted by (T_x L, 0, T_z W) has
  pressure p_j + g_x T_x L + g_z T_z W): the jump Δ_ij enters the facet's pressure
  difference, p_i − p_j − Δ_ij; `mean_gradient_forces` gives the −Δ_ij part. G's plate
  pressure uses p_i, the pressure of pore i at its base position; `mean_gradient_forces`
  also moves the plates' g·x load onto the exact cell window (see there), without which
  the two plates' jagged windows leave a spurious net y force of 0.3-4 % of g L W H.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .geometry import FACES, PoreGeometry
from .triangulation import BOTTOM_PLATE, TOP_PLATE, Triangulation


def facet_weights(geom: PoreGeometry) -> np.ndarray:
    """w_v,f = A_v + (S_f − Σ_u A_u) S_v,f^solid / S_f^solid [f, 3] [m²]: the area on which
    the pressure difference of throat f acts for each of its vertices (they sum to S_f)."""
    fluid = geom.facet_area - geom.solid_area.sum(axis=1)  # unfloored: see module docstring
    wet = geom.solid_wetted
    s_solid = wet.sum(axis=1)
    has = s_solid > 0
    share = np.where(has[:, None], wet / np.where(has, s_solid, 1.0)[:, None], 1.0 / 3.0)
    return geom.solid_area + fluid[:, None] * share


def force_weights(geom: PoreGeometry, plate_pressure: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The entries of G: (w_k,f n_{i→j} [f, 3 vertices, 3 components], ± S_b/3 [b]) [m²],
    the latter the plate-pressure load per plate point of each boundary facet along the
    fluid's outward normal (+y on the top plate, −y on the bottom; zeros unless
    plate_pressure). _kernels.pfv.fluid_forces applies them without the matrix."""
    weights = facet_weights(geom)[:, :, None] * geom.facet_normal[:, None, :]
    sign = np.where(geom.boundary_facet_plate == TOP_PLATE, 1.0, -1.0)
    load = sign * geom.boundary_facet_area / 3.0 if plate_pressure else np.zeros(
        len(geom.boundary_facet_pore))
    return weights, load


def fluid_force_matrix(tri: Triangulation, geom: PoreGeometry,
                       plate_pressure: bool = True) -> sp.csr_matrix:
    """G [3 (n + m), t] [m²]: forces = G @ p [N] (p [t] [Pa] the pore pressures, the periodic
    part with a mean gradient) on every vertex, flattened (vertex id, component): spheres,
    then plate points (bottom ones first).

    Row 3k + c: Σ_f (δ_col,i − δ_col,j) w_k,f n_{i→j,c} over the facets containing k, plus,
    if plate_pressure, p_i S_b/3 along the fluid's outward normal on each plate point of a
    boundary facet b of pore i. Periodic images share their base vertex's rows (a vertex
    present twice in a facet, in tiny cells, sums).
    """
    nv, t = len(tri.points), geom.n_pores
    val, load = force_weights(geom, plate_pressure)  # [f, 3 vertices, 3 components], [b]
    rows = 3 * geom.facet_vertices[:, :, None] + np.arange(3)  # [f, 3, 3]
    ci = np.broadcast_to(geom.throat_i[:, None, None], rows.shape)
    cj = np.broadcast_to(geom.throat_j[:, None, None], rows.shape)
    r = [rows.ravel(), rows.ravel()]
    c = [ci.ravel(), cj.ravel()]
    v = [val.ravel(), -val.ravel()]
    if plate_pressure and len(geom.boundary_facet_pore):
        r.append((3 * geom.boundary_facet_vertices + 1).ravel())
        c.append(np.repeat(geom.boundary_facet_pore, 3))
        v.append(np.repeat(load, 3))
    g = sp.coo_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))),
                      shape=(3 * nv, t)).tocsr()
    g.sum_duplicates()
    return g


def gradient_jumps(tri: Triangulation, geom: PoreGeometry, gradient) -> np.ndarray:
    """Δ_ij = g_x T_x L + g_z T_z W [f] [Pa]: pressure of pore j's adjacent image minus p_j
    (gradient (g_x, g_z) [Pa/m], as PressureSolver's boundary["mean_gradient"])."""
    gx, gz = np.asarray(gradient, dtype=np.float64).reshape(2)
    s = geom.throat_shift
    return gx * s[:, 0] * tri.length + gz * s[:, 1] * tri.width


def mean_gradient_forces(tri: Triangulation, geom: PoreGeometry, gradient,
                         plate_window: bool = True) -> np.ndarray:
    """Extra forces [n + m, 3] [N] of an imposed mean gradient (g_x, g_z) [Pa/m], so that the
    total forces are (G @ p).reshape(-1, 3) + this:

    - the jump −Δ_ij in the pressure difference of the throats across the periodic faces
      (on their vertices; zero elsewhere);
    - if plate_window, g·(c − x_b) S_b along the fluid's outward normal on each boundary
      facet b (a third on each of its plate points), x_b the facet's centroid (x, z) in its
      pore's frame and c = (L/2, W/2). Why: the plate pressure p_i S_b is taken in the
      pores' base frame, i.e. over a jagged window of the plate (the triangles of the
      pores with centroids in the cell), whose mean x differs between the two plates by
      ~1 % of L in small cells. A linear g·x integrated over it then gives the two plates
      unequal loads: a spurious net y force ~ 1e-2 g_x L W H. Writing p_i = p'_b + g·x_b
      (p'_b = p_i − g·x_b does not depend on the frame) and integrating g·x over the
      exact cell [0, L) × [0, W) instead (∫ g·x dA = g·c L W) removes it: the forces on all
      solids then sum to −(g_x, 0, g_z) L W H to round-off.
    """
    g = np.asarray(gradient, dtype=np.float64).reshape(2)
    delta = gradient_jumps(tri, geom, g)
    cross = np.flatnonzero(delta != 0)
    nv = len(tri.points)
    out = np.zeros((nv, 3))
    if len(cross):
        w = facet_weights(geom)[cross]  # [c, 3]
        val = -(delta[cross, None, None] * w[:, :, None]) * geom.facet_normal[cross, None, :]
        for comp in range(3):  # 3 components, not a loop over facets
            out[:, comp] = np.bincount(geom.facet_vertices[cross].ravel(),
                                       val[:, :, comp].ravel(), nv)
    if plate_window and len(geom.boundary_facet_pore) and np.any(g != 0):
        pos = tri.vertex_positions()
        pb = pos[geom.boundary_facet_pore[:, None], FACES[geom.boundary_facet_face]]
        xb = pb.mean(axis=1)[:, [0, 2]]  # [b, 2] facet centroids (x, z), pore frame
        centre = np.array([0.5 * tri.length, 0.5 * tri.width])
        sign = np.where(geom.boundary_facet_plate == TOP_PLATE, 1.0, -1.0)
        load = sign * ((centre - xb) @ g) * geom.boundary_facet_area / 3.0
        out[:, 1] += np.bincount(geom.boundary_facet_vertices.ravel(), np.repeat(load, 3), nv)
    return out


def fluid_forces(tri: Triangulation, geom: PoreGeometry, p, gradient=None,
                 matrix: sp.csr_matrix | None = None) -> np.ndarray:
    """Fluid forces [n + m, 3] [N] for pore pressures p [t] [Pa] (and a mean gradient
    (g_x, g_z) [Pa/m] if given); matrix: a cached fluid_force_matrix(tri, geom)."""
    g = fluid_force_matrix(tri, geom) if matrix is None else matrix
    out = (g @ np.asarray(p, dtype=np.float64)).reshape(-1, 3)
    if gradient is not None and np.any(np.asarray(gradient) != 0):
        out = out + mean_gradient_forces(tri, geom, gradient)
    return out


def plate_forces(forces, tri: Triangulation) -> tuple[np.ndarray, np.ndarray]:
    """(bottom [3], top [3]) [N]: sums of forces [n + m, 3] (or flattened [3 (n + m)]) over
    the plate points of each plate, i.e. the fluid forces on the plates."""
    f = np.asarray(forces, dtype=np.float64).reshape(-1, 3)
    if len(f) != len(tri.points):
        raise ValueError(f"forces must have one row per vertex ({len(tri.points)}), "
                         f"got {len(f)}")
    return (f[tri.plate_points(BOTTOM_PLATE)].sum(axis=0),
            f[tri.plate_points(TOP_PLATE)].sum(axis=0))


def mean_pressure(p, geom: PoreGeometry) -> float:
    """Fluid-volume-weighted mean pore pressure Σ V_f,i p_i / Σ V_f,i [Pa]."""
    v = geom.fluid_volume
    return float(np.dot(v, np.asarray(p, dtype=np.float64)) / v.sum())
