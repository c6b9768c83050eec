"""Pore geometry of the DEM-PFV method on a periodic regular triangulation (docs/model.md §5).

Every tetrahedron of the `Triangulation` is a pore; two pores sharing a facet exchange
fluid through it (a throat). Everything is vectorised numpy, but for the solid angles
(a numba kernel: numpy's temporaries made them ~40 % of the time).

Conventions and decisions (see also docs/model.md §5):

- Facets are matched across periodic images by a translation-independent key (the
  facet's base vertex ids and their shifts relative to one of them), so each physical
  facet is one throat, also when its two pores are kept in different images.
  `throat_shift[f] = T` says that the copy of pore j adjacent to pore i is pore j
  translated by (T_x L, 0, T_z W); all facet quantities are computed in pore i's frame.
  An unmatched facet must lie on a plate (its three vertices plate points of the same
  plate): it is a boundary facet. Anything else (a non-conforming triangulation) raises.
- Sphere sectors: the solid angle Ω of a sphere at a tetrahedron vertex (Van Oosterom &
  Strackee), sector volume Ω a³/3, sphere area Ω a². Plate points have radius 0. The
  sector is not clipped where a sphere pokes through the opposite face (as in YADE), so a
  pore's fluid volume can in rare cases be negative; it is not floored (the sums stay
  exact: Σ fluid volume = L W H − Σ 4/3 π a³ for spheres inside the slab).
- Bi-pyramid {facet, c_i, c_j} of a throat: the union of the sub-tetrahedra
  {facet, c_i} and {facet, c_j}, with **signed** volumes and signed solid angles. A power
  centre may lie outside its tetrahedron, beyond the facet (≈ 10 % of the centres in a
  dense packing): its sub-tetrahedron then counts negatively, and so do the sphere sectors
  inside it, so that the bi-pyramid is the region between the two centres that the facet
  sweeps. Regularity of the triangulation makes n·(c_j − c_i) ≥ 0, i.e. the signed volume
  S_f n·(c_j − c_i)/3 equals YADE's |S_f·(c_i − c_j)|/3. Taking absolute values of the
  sub-tetrahedra instead would count the overlap of the two sub-tetrahedra twice (fluid
  and solid alike) in exactly those pores. Per-vertex wetted areas S_v,f^solid are
  floored at 0 (a negative value is possible only if a facet's power centre lies outside
  the facet's angle at v and a centre lies beyond the facet; none occur in the packings
  tried).
- Plates as wetted walls (**decision**; `plate_drag`, default on): plate points have
  radius 0 and carry no sphere sector, but the plate under the pores is a no-slip solid
  surface. A throat whose facet has an edge (p_a, p_b) on a plate gets the plate area
  under it, the quadrilateral (p_a, c_i, p_b, c_j) projected on the plate,
  ½ |((c_j − c_i) × (p_b − p_a))·e_y| (YADE's wall term; `wall_wetted`), added to its
  solid surface and shared equally by the two plate points in `solid_wetted` (whatever
  uses the drag gives those columns to the plate). Around a plate edge these areas add
  up to the edge's share of the plate (the power centres of its pores project onto the
  perpendicular bisector of the edge). Without it the pores along the plates, whose
  hydraulic radii then see only the few spheres above them (R_h ≈ 0.6 d̄ against 0.13 d̄
  in the bulk), carry most of a flow parallel to the plates: K_x/K_KC ≈ 3.7 instead of
  ≈ 1.65 in the compacted packings (K_y, across the plates, hardly changes: 1.39 → 1.38).
- Floors: S_ij ≥ FLUID_AREA_FLOOR · S_f (overlapping spheres can cover the facet);
  R_h ≥ HYDRAULIC_RADIUS_FLOOR · R_eq with R_eq = ½ √(S_ij/π) (hydraulic radius of a
  circular pipe of area S_ij), also the value used when the bi-pyramid has no solid
  surface at all; l_ij ≥ LENGTH_FLOOR · R_h (≈ 2 % of the throats in a dense packing have
  nearly coincident power centres, l < 0.05 R_h). A flat bi-pyramid (thinner than
  FLAT_BIPYRAMID · √S_f: co-spherical vertices, e.g. lattices, where c_i = c_j and
  V/S = 0/0) joins two pores that are one: it gets the hydraulic radius of their union
  (Σ fluid volumes / Σ sphere areas), no wetted area, and the length floor, i.e. a large
  conductance. `floored` counts each.
- Boundary facets (on a plate): the throat to a reservoir behind the plate. Its fluid
  area is the facet area (plate points carry no solid), its hydraulic radius the pore's
  (fluid volume over the sphere area inside the pore) and its length the distance from
  the pore's **centroid** to the plate. **Decision:** not the power centre: for the thin
  pores between a plate triangle and a sphere the power centre lies beyond the plate in
  ≈ 90 % of the cases (median 0.27 d̄ beyond it, in the compacted packings).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..._kernels import pfv as kp
from .triangulation import SPHERE, Triangulation, _cross

# face k of a positively oriented tetrahedron (opposite vertex k), ordered so that
# (p_b − p_a) × (p_c − p_a) points out of the tetrahedron
FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])

FLUID_AREA_FLOOR = 1e-2  # S_ij ≥ this × S_f
HYDRAULIC_RADIUS_FLOOR = 1e-2  # R_h ≥ this × ½ √(S_ij / π)
LENGTH_FLOOR = 5e-2  # l_ij ≥ this × R_h
FLAT_BIPYRAMID = 1e-9  # a bi-pyramid thinner than this × √S_f is flat (degenerate)


@dataclass(frozen=True, eq=False)
class PoreGeometry:
    """Geometry of the pores (tetrahedra) and throats (interior facets) [SI units].

    Pores [t]: volume V_i, fluid_volume (V_i minus the sphere sectors), solid_angle [t, 4]
    (solid angle Ω of the tetrahedron at each vertex: its sphere's sector is Ω a³/3; plate
    points have radius 0),
    pore_solid_area (Σ Ω a², the sphere area inside the pore).
    Throats [f], each physical facet once: throat_i, throat_j (pores), throat_shift [f, 2]
    (pore j's copy adjacent to i is pore j + (T_x L, 0, T_z W)), face_i, face_j (the
    facet is the face opposite vertex slot face_i of pore i, face_j of pore j),
    facet_vertices [f, 3] base ids and facet_shifts [f, 3, 2] (their shifts in pore i's
    frame), facet_area S_f, facet_normal [f, 3] (unit, from pore i to pore j),
    facet_angle [f, 3] θ_v, solid_area [f, 3] A_v = ½ a_v² θ_v, fluid_area S_ij,
    hydraulic_radius R_h, length l_ij, solid_wetted [f, 3] S_v,f^solid (the sphere area
    of each vertex in the bi-pyramid; for plate points their half of the plate area under
    the throat), wall_wetted [f] (that plate area), centre_distance |c_j − c_i| before
    the floor.
    Boundary facets [b] (on a plate): boundary_facet_pore, boundary_facet_face (vertex slot
    opposite), boundary_facet_vertices [b, 3], boundary_facet_plate (1 bottom, 2 top),
    boundary_facet_area, boundary_hydraulic_radius, boundary_length (see the module
    docstring).
    floored: counts of the throats whose fluid area, hydraulic radius, length or a
    per-vertex wetted area was floored, of flat bi-pyramids, of pores with a negative
    fluid volume and of power centres beyond a throat's facet (not an error).
    """

    volume: np.ndarray
    fluid_volume: np.ndarray
    solid_angle: np.ndarray
    pore_solid_area: np.ndarray
    throat_i: np.ndarray
    throat_j: np.ndarray
    throat_shift: np.ndarray
    face_i: np.ndarray
    face_j: np.ndarray
    facet_vertices: np.ndarray
    facet_shifts: np.ndarray
    facet_area: np.ndarray
    facet_normal: np.ndarray
    facet_angle: np.ndarray
    solid_area: np.ndarray
    fluid_area: np.ndarray
    hydraulic_radius: np.ndarray
    length: np.ndarray
    centre_distance: np.ndarray
    solid_wetted: np.ndarray
    wall_wetted: np.ndarray
    boundary_facet_pore: np.ndarray
    boundary_facet_face: np.ndarray
    boundary_facet_vertices: np.ndarray
    boundary_facet_plate: np.ndarray
    boundary_facet_area: np.ndarray
    boundary_hydraulic_radius: np.ndarray
    boundary_length: np.ndarray
    floored: dict = field(default_factory=dict)

    @property
    def n_pores(self) -> int:
        return len(self.volume)

    @property
    def n_throats(self) -> int:
        return len(self.throat_i)

    def conductance_factor(self) -> np.ndarray:
        """Geometric part S_ij R_h² / (2 l_ij) [f] [m³] of the throat conductances."""
        return self.fluid_area * self.hydraulic_radius**2 / (2.0 * self.length)

    def boundary_conductance_factor(self) -> np.ndarray:
        """Geometric part S_b R_b² / (2 l_b) [b] [m³] of the reservoir conductances."""
        return (self.boundary_facet_area * self.boundary_hydraulic_radius**2
                / (2.0 * self.boundary_length))


def pore_geometry(tri: Triangulation, plate_drag: bool = True) -> PoreGeometry:
    """Pore volumes, sphere sectors, throats and their hydraulic properties (docs/model.md §5).

    plate_drag: count the plates' wetted area in the hydraulic radii of the throats along
    them (module docstring); False leaves the plates without any solid surface.
    """
    pos = tri.vertex_positions()  # [t, 4, 3]
    t = len(pos)
    volume = tri.volumes()
    radius = np.sqrt(np.where(tri.plate == SPHERE, tri.weights, 0.0))  # [n + m]
    rv = radius[tri.tets]  # [t, 4]

    # -- solid angles of the spheres at the tetrahedron vertices ---------------------------
    omega = np.empty((t, 4))
    for k in range(4):
        a, b, c = (pos[:, m] - pos[:, k] for m in FACES[k])
        omega[:, k] = _solid_angle(a, b, c, unsigned=True)
    fluid_volume = volume - np.sum(omega * rv**3, axis=1) / 3.0
    pore_solid_area = np.sum(omega * rv**2, axis=1)

    # -- facets: match the faces of all tetrahedra across periodic images ------------------
    fi, fj, tshift, single = _match_faces(tri)
    ti, ki = fi // 4, fi % 4
    tj, kj = fj // 4, fj % 4
    facet_vertices = tri.tets[ti[:, None], FACES[ki]]  # [f, 3]
    facet_shifts = tri.shifts[ti[:, None], FACES[ki]]  # [f, 3, 2]
    p = pos[ti[:, None], FACES[ki]]  # [f, 3, 3] in pore i's frame
    cr = _cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    norm = _norm(cr)
    facet_area = 0.5 * norm
    normal = cr / np.where(norm > 0, norm, 1.0)[:, None]

    # angles of the facet triangle and sphere cross-sections
    u = p[:, _NEXT] - p  # [f, 3, 3]: edge to the next vertex, from each vertex
    w = p[:, _PREV] - p
    uw = _cross(u.reshape(-1, 3), w.reshape(-1, 3)).reshape(u.shape)
    angle = np.arctan2(_norm(uw), np.einsum("fki,fki->fk", u, w))
    ra = rv[ti[:, None], FACES[ki]]  # [f, 3] radii of the facet's vertices
    solid_area = 0.5 * ra**2 * angle
    raw_fluid = facet_area - solid_area.sum(axis=1)
    fluid_floor = FLUID_AREA_FLOOR * facet_area
    fluid_area = np.maximum(raw_fluid, fluid_floor)

    # power centres, pore j's in pore i's frame
    centres = tri.power_centres()
    ci = centres[ti]
    cj = centres[tj] + _offset(tshift, tri.length, tri.width)
    centre_distance = _norm(cj - ci)

    # bi-pyramid {facet, c_i, c_j}: signed sub-tetrahedra (module docstring)
    h_i = np.einsum("fi,fi->f", normal, p[:, 0] - ci)
    h_j = np.einsum("fi,fi->f", normal, cj - p[:, 0])
    v_bipyramid = facet_area * (h_i + h_j) / 3.0
    om_f = np.empty((len(ti), 3))
    for k in range(3):
        # (u, w, c − p) is positively oriented for c on pore j's side of the facet
        om_f[:, k] = (_solid_angle(u[:, k], w[:, k], cj - p[:, k])
                      - _solid_angle(u[:, k], w[:, k], ci - p[:, k]))
    neg_wet = (om_f < 0) & (ra > 0)
    om_f = np.maximum(om_f, 0.0)
    solid_wetted = om_f * ra**2
    # the plate under a facet edge that lies on it (module docstring): the quadrilateral
    # (p_a, c_i, p_b, c_j) projected on the plate, half on each of the two plate points
    codes = tri.plate[facet_vertices]  # [f, 3]
    wall = np.zeros(len(ti))
    for k in range(3):
        a_, b_ = k, _NEXT[k]
        on = (codes[:, a_] != SPHERE) & (codes[:, a_] == codes[:, b_])
        if plate_drag and np.any(on):
            edge = p[on, b_] - p[on, a_]
            dc = cj[on] - ci[on]
            share = 0.5 * np.abs(dc[:, 2] * edge[:, 0] - dc[:, 0] * edge[:, 2])
            wall[on] += share
            solid_wetted[on, a_] += 0.5 * share
            solid_wetted[on, b_] += 0.5 * share
    s_solid = solid_wetted.sum(axis=1)
    v_fluid = v_bipyramid - np.sum(om_f * ra**3, axis=1) / 3.0
    # flat bi-pyramids (co-spherical vertices, as in lattices: c_i = c_j) have 0/0; the two
    # pores are then one, and the throat gets the hydraulic radius of their union
    flat = (h_i + h_j) <= FLAT_BIPYRAMID * np.sqrt(facet_area)
    solid_wetted[flat] = 0.0
    wall[flat] = 0.0
    s_solid[flat] = 0.0
    union_fluid = fluid_volume[ti] + fluid_volume[tj]
    union_solid = pore_solid_area[ti] + pore_solid_area[tj]
    r_eq = 0.5 * np.sqrt(fluid_area / np.pi)
    has_solid = s_solid > 0
    rh = np.where(has_solid, v_fluid / np.where(has_solid, s_solid, 1.0), r_eq)
    union = flat & (union_solid > 0)
    rh[union] = union_fluid[union] / union_solid[union]
    rh_low = rh < HYDRAULIC_RADIUS_FLOOR * r_eq
    rh = np.maximum(rh, HYDRAULIC_RADIUS_FLOOR * r_eq)
    length_low = centre_distance < LENGTH_FLOOR * rh
    length = np.maximum(centre_distance, LENGTH_FLOOR * rh)

    # -- boundary facets -----------------------------------------------------------------
    tb, kb = single // 4, single % 4
    bverts = tri.tets[tb[:, None], FACES[kb]]
    bplate = tri.plate[bverts[:, 0]].astype(np.int8)
    pb = pos[tb[:, None], FACES[kb]]
    b_area = 0.5 * _norm(_cross(pb[:, 1] - pb[:, 0], pb[:, 2] - pb[:, 0]))
    centroid_y = pos[tb, :, 1].mean(axis=1)
    b_length_raw = np.where(bplate == 1, centroid_y, tri.height - centroid_y)
    b_req = 0.5 * np.sqrt(b_area / np.pi)
    psa = pore_solid_area[tb]
    b_rh = np.where(psa > 0, fluid_volume[tb] / np.where(psa > 0, psa, 1.0), b_req)
    b_rh = np.maximum(b_rh, HYDRAULIC_RADIUS_FLOOR * b_req)
    b_length = np.maximum(b_length_raw, LENGTH_FLOOR * b_rh)

    floored = {
        "fluid_area": int(np.count_nonzero(raw_fluid < fluid_floor)),
        "hydraulic_radius": int(np.count_nonzero(rh_low)),
        "length": int(np.count_nonzero(length_low)),
        "solid_wetted": int(np.count_nonzero(neg_wet & ~flat[:, None])),
        "flat_bipyramid": int(np.count_nonzero(flat)),
        "negative_fluid_volume": int(np.count_nonzero(fluid_volume < 0)),
        "centre_beyond_facet": int(np.count_nonzero(h_i < 0) + np.count_nonzero(h_j < 0)),
    }
    return PoreGeometry(
        volume=volume, fluid_volume=fluid_volume, solid_angle=omega,
        pore_solid_area=pore_solid_area, throat_i=ti, throat_j=tj, throat_shift=tshift,
        face_i=ki, face_j=kj, facet_vertices=facet_vertices, facet_shifts=facet_shifts,
        facet_area=facet_area, facet_normal=normal, facet_angle=angle,
        solid_area=solid_area, fluid_area=fluid_area, hydraulic_radius=rh, length=length,
        centre_distance=centre_distance, solid_wetted=solid_wetted, wall_wetted=wall,
        boundary_facet_pore=tb, boundary_facet_face=kb, boundary_facet_vertices=bverts,
        boundary_facet_plate=bplate, boundary_facet_area=b_area,
        boundary_hydraulic_radius=b_rh, boundary_length=b_length, floored=floored,
    )


def conductances(geom: PoreGeometry, viscosity: float, alpha: float = 1.0) -> np.ndarray:
    """Throat conductances K_ij = α S_ij R_h² / (2 η l_ij) [f] [m³/(Pa s)]."""
    _check_fluid(viscosity, alpha)
    return (alpha / viscosity) * geom.conductance_factor()


def boundary_conductances(geom: PoreGeometry, viscosity: float, alpha: float = 1.0
                          ) -> np.ndarray:
    """Conductances K_b = α S_b R_b² / (2 η l_b) [b] [m³/(Pa s)] from each boundary facet's
    pore to the reservoir behind its plate (used where a plate has an imposed pressure)."""
    _check_fluid(viscosity, alpha)
    return (alpha / viscosity) * geom.boundary_conductance_factor()


def volume_gradients(tri: Triangulation) -> np.ndarray:
    """∂V_i/∂x_v [t, 4, 3] [m²] for the four vertices v of every pore i: one third of the
    area vector of the face opposite v, pointing towards v (the entries of E, see
    volume_rate_matrix; _kernels.pfv.volume_rates applies them without the matrix)."""
    pos = tri.vertex_positions()
    d1, d2, d3 = (pos[:, k] - pos[:, 0] for k in (1, 2, 3))
    grad = np.empty((len(pos), 4, 3))
    grad[:, 1] = _cross(d2, d3) / 6.0
    grad[:, 2] = _cross(d3, d1) / 6.0
    grad[:, 3] = _cross(d1, d2) / 6.0
    grad[:, 0] = -(grad[:, 1] + grad[:, 2] + grad[:, 3])
    return grad


def volume_rate_matrix(tri: Triangulation) -> sp.csr_matrix:
    """E [t, 3 (n + m)] with V̇ = E ẋ, ẋ the vertex velocities flattened (vertex id,
    component): ∂V_i/∂x_v is one third of the area vector of the face opposite v, pointing
    towards v. Periodic images share their base vertex's columns (a shift does not change
    the velocity); a vertex present twice in a tetrahedron (with two shifts) sums. Plate
    points keep their x, z columns (only their y velocity changes a volume physically)."""
    grad = volume_gradients(tri)
    t = len(grad)
    rows = np.repeat(np.arange(t), 12)
    cols = (3 * tri.tets[:, :, None] + np.arange(3)).ravel()
    e = sp.csr_matrix((grad.ravel(), (rows, cols)), shape=(t, 3 * len(tri.points)))
    e.sum_duplicates()
    return e


# -- internals -----------------------------------------------------------------------------


def _check_fluid(viscosity, alpha):
    if not viscosity > 0 or not alpha > 0:
        raise ValueError(f"viscosity ({viscosity}) and alpha ({alpha}) must be positive")


def _match_faces(tri: Triangulation):
    """Pairs of faces (flat ids tet·4 + slot) that are one periodic facet, the shift T of
    the second's pore relative to the first's, and the unmatched faces (on plates)."""
    n = len(tri.points)
    if float(n) ** 3 * 625 >= 2.0**63:
        raise ValueError(f"too many points ({n}) for the int64 facet keys")
    ids = tri.tets[:, FACES].reshape(-1, 3)  # [4t, 3]
    # order the three vertices by (id, shift): the order is the same in every image; the key
    # is the ordered ids and the shifts relative to the first (a kernel: numpy's argsort and
    # take_along_axis over [4t, 3] were ~1/3 of this function)
    key = np.empty(len(ids), np.int64)
    first_shift = np.empty((len(ids), 2), np.int64)
    kp.face_keys(tri.tets.astype(np.int64), tri.shifts.astype(np.int64), FACES, n, key,
                 first_shift)
    srt = np.argsort(key, kind="stable")
    ks = key[srt]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    count = np.diff(np.r_[starts, len(ks)])
    if np.any(count > 2):
        raise ValueError(f"non-conforming triangulation: {int(np.sum(count > 2))} facets "
                         "are shared by more than two tetrahedra")
    first = srt[starts[count == 2]]
    second = srt[starts[count == 2] + 1]
    single = srt[starts[count == 1]]
    codes = tri.plate[ids[single]]
    on_plate = (codes[:, 0] != SPHERE) & (codes[:, 0] == codes[:, 1]) & (
        codes[:, 0] == codes[:, 2])
    if not np.all(on_plate):
        raise ValueError(f"non-conforming triangulation: {int(np.sum(~on_plate))} facets "
                         "off the plates belong to a single tetrahedron")
    # the same vertex (first in the canonical order) in both frames gives the shift
    tshift = (first_shift[first] - first_shift[second]).astype(np.int8)
    return first, second, tshift, single


def _solid_angle(a, b, c, unsigned=False):
    """Solid angle [k] of the trihedral angle (a, b, c) [k, 3] (Van Oosterom & Strackee),
    signed like det(a, b, c) unless unsigned; |Ω| < 2π."""
    out = np.empty(len(a))
    kp.solid_angles(a, b, c, unsigned, out)
    return out


def _norm(x):
    """Euclidean norms over the last axis (np.linalg.norm is slow on rows of 3)."""
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def _offset(shift, length, width):
    """Translation [k, 3] of periodic shifts [k, 2]."""
    out = np.zeros((len(shift), 3))
    out[:, 0] = shift[:, 0] * length
    out[:, 2] = shift[:, 1] * width
    return out
