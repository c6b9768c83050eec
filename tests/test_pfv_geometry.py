"""DEM-PFV pore geometry (docs/model.md §5): volumes and sphere sectors, solid angles, facets
across periodic images, throat sections, bi-pyramids, plate areas, lengths, and the
volume-rate matrix E against finite differences and exact kinematics."""

from __future__ import annotations

import functools
import glob
import math

import numpy as np
import pytest

from suspsim._kernels.packing import random_sequential_addition
from suspsim.physics.pfv.geometry import (
    FACES,
    LENGTH_FLOOR,
    _solid_angle,
    conductances,
    pore_geometry,
    volume_rate_matrix,
)
from suspsim.physics.pfv.triangulation import SPHERE, _shifted, _signed_volumes, triangulate

CELL = (0.45, 0.40, 0.45)  # L, W, H [m]
PACKINGS = "results/bench/packings"


# -- samples (also used by test_pfv_solver) ------------------------------------------------


def rsa_sample(seed=0, n=300, cell=CELL, a_min=0.015, a_max=0.035):
    """Random non-overlapping spheres (x, radius, (L, W, H)), all inside the slab."""
    length, width, height = cell
    rng = np.random.default_rng(seed)
    radius = np.sort(rng.uniform(a_min, a_max, n))[::-1].copy()
    x, placed = random_sequential_addition(radius, length, height, width, seed, 20_000)
    assert placed == n
    return x, radius, cell


@functools.cache
def compacted_sample(n=300):
    """A compacted packing (φ ≈ 0.57) of n spheres: (x, radius, (L, W, H)), made once."""
    from suspsim.config import RunConfig
    from suspsim.packings import make_packing
    from suspsim.spec import resolve
    # threshold mode: the compacted spheres stay inside the slab (offset-mode contacts with
    # the plates overlap them slightly), which the exact volume checks below need
    pk = make_packing(resolve(RunConfig.model_validate(
        {"geometry": {"n_particles": n}, "material": {"roughness_mode": "threshold"}})))
    return pk.x, pk.radius, (pk.length, pk.width, pk.height)


def cached_packings():
    """Paths of the cached compacted packings (benchmarks), possibly none."""
    return sorted(glob.glob(f"{PACKINGS}/*.npz"))


def load_packing(path):
    from suspsim.packings import Packing
    pk = Packing.load(path)
    return pk.x, pk.radius, (pk.length, pk.width, pk.height)


@functools.cache
def triangulated(name):
    x, radius, cell = rsa_sample() if name == "rsa" else compacted_sample()
    tri = triangulate(x, radius, *cell)
    return tri, pore_geometry(tri), radius


SAMPLES = ["rsa", "compacted"]


def offsets(shift, tri):
    out = np.zeros((len(shift), 3))
    out[:, 0] = shift[:, 0] * tri.length
    out[:, 2] = shift[:, 1] * tri.width
    return out


# -- 1. volumes, fluid volumes, sphere sectors ----------------------------------------------


@pytest.mark.parametrize("name", SAMPLES)
def test_volumes_and_sphere_sectors(name):
    tri, g, radius = triangulated(name)
    box = tri.length * tri.width * tri.height
    centres_y = tri.points[:tri.n_spheres, 1]
    assert np.all(centres_y - radius > 0) and np.all(centres_y + radius < tri.height), (
        "the exact fluid volume below needs every sphere strictly inside the slab")
    assert abs(g.volume.sum() - box) <= 1e-12 * box
    solid = 4.0 / 3.0 * math.pi * np.sum(radius**3)
    assert abs(g.fluid_volume.sum() - (box - solid)) <= 1e-6 * box
    # the solid angles around a vertex: 4π at a sphere, 2π at a plate point (half-space)
    total = np.bincount(tri.tets.ravel(), g.solid_angle.ravel(), len(tri.points))
    assert np.allclose(total[:tri.n_spheres], 4.0 * math.pi, rtol=1e-9, atol=0)
    assert np.allclose(total[tri.n_spheres:], 2.0 * math.pi, rtol=1e-9, atol=0)
    a = np.sqrt(np.where(tri.plate == SPHERE, tri.weights, 0.0))[tri.tets]
    sectors = np.bincount(tri.tets.ravel(), (g.solid_angle * a**3 / 3.0).ravel(),
                          len(tri.points))[:tri.n_spheres]
    assert np.allclose(sectors, 4.0 / 3.0 * math.pi * radius**3, rtol=1e-9, atol=0)
    assert np.allclose(g.pore_solid_area, np.sum(g.solid_angle * a**2, axis=1))


def test_solid_angle_against_girard():
    """Van Oosterom–Strackee against the spherical excess of the dihedral angles, for
    trihedra up to nearly a half-space (where the formula's denominator is negative)."""
    rng = np.random.default_rng(7)
    k = 2000
    a, b = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
    c = rng.normal(size=(k, 3))
    c[: k // 4] *= [1.0, 1.0, 1e-2]  # nearly flat ones, solid angle near 0 or 2π
    a[: k // 4, 2] *= 1e-2
    b[: k // 4, 2] *= 1e-2

    def dihedral(p, q, r):  # angle at edge p between the planes (p, q) and (p, r)
        n1, n2 = np.cross(p, q), np.cross(p, r)
        return np.arccos(np.clip(np.einsum("ki,ki->k", n1, n2)
                                 / (np.linalg.norm(n1, axis=1) * np.linalg.norm(n2, axis=1)),
                                 -1, 1))

    girard = dihedral(a, b, c) + dihedral(b, c, a) + dihedral(c, a, b) - math.pi
    omega = _solid_angle(a, b, c, unsigned=True)
    assert np.allclose(omega, girard, atol=1e-7)
    assert omega.max() > 1.9 * math.pi  # the wide branch was exercised
    det = np.einsum("ki,ki->k", a, np.cross(b, c))
    assert np.allclose(_solid_angle(a, b, c), np.sign(det) * girard, atol=1e-7)


# -- 2. facets ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SAMPLES)
def test_facets_once_across_images_and_oriented(name):
    tri, g, _ = triangulated(name)
    t, f, b = g.n_pores, g.n_throats, len(g.boundary_facet_pore)
    assert 2 * f + b == 4 * t
    # every face of every pore is used exactly once
    faces = np.r_[g.throat_i * 4 + g.face_i, g.throat_j * 4 + g.face_j,
                  g.boundary_facet_pore * 4 + g.boundary_facet_face]
    assert np.array_equal(np.sort(faces), np.arange(4 * t))
    pos = tri.vertex_positions()
    # pore j's face, moved by the throat shift, is pore i's face (same points, any order)
    fi = pos[g.throat_i[:, None], FACES[g.face_i]]
    fj = pos[g.throat_j[:, None], FACES[g.face_j]] + offsets(g.throat_shift, tri)[:, None]
    assert np.allclose(np.sort(fi.reshape(f, -1), axis=1), np.sort(fj.reshape(f, -1), axis=1),
                       atol=1e-12)
    assert np.array_equal(tri.tets[g.throat_i[:, None], FACES[g.face_i]], g.facet_vertices)
    # normals: unit, normal to the facet, from pore i to pore j
    n = g.facet_normal
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    for e in (fi[:, 1] - fi[:, 0], fi[:, 2] - fi[:, 0]):
        assert np.abs(np.einsum("fi,fi->f", n, e)).max() < 1e-12
    ci = pos[g.throat_i].mean(axis=1)
    cj = pos[g.throat_j].mean(axis=1) + offsets(g.throat_shift, tri)
    assert np.all(np.einsum("fi,fi->f", n, cj - ci) > 0)
    # areas, angles
    area = 0.5 * np.linalg.norm(np.cross(fi[:, 1] - fi[:, 0], fi[:, 2] - fi[:, 0]), axis=1)
    assert np.allclose(g.facet_area, area, rtol=1e-12)
    assert np.allclose(g.facet_angle.sum(axis=1), math.pi, atol=1e-12)
    u = fi[:, 1] - fi[:, 0]
    w = fi[:, 2] - fi[:, 0]
    cos0 = np.einsum("fi,fi->f", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
    assert np.allclose(g.facet_angle[:, 0], np.arccos(np.clip(cos0, -1, 1)), atol=1e-7)
    # boundary facets: three points of one plate, tiling it exactly
    codes = tri.plate[g.boundary_facet_vertices]
    assert np.all(codes == g.boundary_facet_plate[:, None])
    for plate in (1, 2):
        m = g.boundary_facet_plate == plate
        assert abs(g.boundary_facet_area[m].sum() - tri.length * tri.width) <= 1e-12 * (
            tri.length * tri.width)
    # crossing the periodic faces happens (the images are exercised)
    assert np.any(g.throat_shift != 0)


@pytest.mark.parametrize("name", SAMPLES)
def test_throat_sections(name):
    tri, g, _ = triangulated(name)
    a = np.sqrt(np.where(tri.plate == SPHERE, tri.weights, 0.0))[g.facet_vertices]
    assert np.allclose(g.solid_area, 0.5 * a**2 * g.facet_angle)
    assert np.all(g.solid_area[tri.plate[g.facet_vertices] != SPHERE] == 0)
    raw = g.facet_area - g.solid_area.sum(axis=1)
    assert np.all(g.fluid_area > 0)
    assert np.all(g.fluid_area <= g.facet_area)
    ok = g.fluid_area > raw
    assert np.allclose(g.fluid_area[~ok], raw[~ok])
    assert np.count_nonzero(ok) == g.floored["fluid_area"]
    assert np.count_nonzero(ok) < 0.01 * g.n_throats


# -- 3. bi-pyramids: tiling, sphere areas, hydraulic radii ----------------------------------


@pytest.mark.parametrize("name", SAMPLES)
def test_bipyramids_tile_the_cell_and_cover_each_sphere(name):
    """The signed bi-pyramids {facet, c_i, c_j} and the boundary half-pyramids
    {facet, c_i} tile the slab; their sphere parts cover each sphere exactly once."""
    tri, g, radius = triangulated(name)
    pos = tri.vertex_positions()
    c = tri.power_centres()
    fi = pos[g.throat_i[:, None], FACES[g.face_i]]
    cj = c[g.throat_j] + offsets(g.throat_shift, tri)

    def signed(face, apex):  # volume of (face, apex), positive on the far side of n
        return np.linalg.det(np.stack([face[:, 1] - face[:, 0], face[:, 2] - face[:, 0],
                                       apex - face[:, 0]], axis=1)) / 6.0

    v_bp = signed(fi, cj) - signed(fi, c[g.throat_i])
    fb = pos[g.boundary_facet_pore[:, None], FACES[g.boundary_facet_face]]
    v_half = -signed(fb, c[g.boundary_facet_pore])  # outward face orientation
    box = tri.length * tri.width * tri.height
    assert abs(v_bp.sum() + v_half.sum() - box) <= 1e-9 * box
    assert np.all(v_bp >= -1e-12 * box / g.n_pores), "regularity: n·(c_j − c_i) ≥ 0"
    assert g.floored["solid_wetted"] == 0
    # the sphere areas of the bi-pyramids add up to 4π a² per sphere
    ids = g.facet_vertices.ravel()
    sph = tri.plate[ids] == SPHERE
    area = np.bincount(ids[sph], g.solid_wetted.ravel()[sph], tri.n_spheres)
    assert np.allclose(area, 4.0 * math.pi * radius**2, rtol=1e-9, atol=0)
    # R_h = (V_bp − sphere sectors) / (sphere areas + plate area), where not floored
    a = np.sqrt(np.where(tri.plate == SPHERE, tri.weights, 0.0))[g.facet_vertices]
    v_fluid = v_bp - np.sum(a * g.solid_wetted, axis=1) / 3.0  # Ω a³/3 = a · Ω a² / 3
    s_solid = g.solid_wetted.sum(axis=1)
    rh = v_fluid / s_solid
    assert g.floored["hydraulic_radius"] == 0
    assert np.allclose(g.hydraulic_radius, rh, rtol=1e-9)
    d = 2.0 * radius.mean()
    # sanity: the bulk median is about the packing's (1 − φ)/φ · a/3
    assert 0.03 * d < np.median(g.hydraulic_radius) < 0.5 * d


@pytest.mark.parametrize("name", SAMPLES)
def test_plate_areas_under_the_throats_tile_the_plates(name):
    tri, g, _ = triangulated(name)
    codes = tri.plate[g.facet_vertices]
    for plate in (1, 2):
        edge = np.sum(codes == plate, axis=1) == 2
        assert abs(g.wall_wetted[edge].sum() - tri.length * tri.width) <= 1e-9 * (
            tri.length * tri.width)
    no_edge = (np.sum(codes == 1, axis=1) < 2) & (np.sum(codes == 2, axis=1) < 2)
    assert np.all(g.wall_wetted[no_edge] == 0)
    # the wall share sits on the plate-point columns of solid_wetted
    plate_cols = np.where(codes != SPHERE, g.solid_wetted, 0.0).sum(axis=1)
    assert np.allclose(plate_cols, g.wall_wetted)
    # without plate drag the throats along the plates are much wider
    g0 = pore_geometry(tri, plate_drag=False)
    assert np.all(g0.wall_wetted == 0)
    near = g.wall_wetted > 0
    assert np.all(g0.hydraulic_radius[near] > g.hydraulic_radius[near])
    assert np.array_equal(g0.hydraulic_radius[~near], g.hydraulic_radius[~near])


@pytest.mark.parametrize("name", SAMPLES)
def test_lengths_and_conductances(name):
    tri, g, radius = triangulated(name)
    c = tri.power_centres()
    dist = np.linalg.norm(c[g.throat_j] + offsets(g.throat_shift, tri) - c[g.throat_i], axis=1)
    assert np.allclose(g.centre_distance, dist)
    assert np.allclose(g.length, np.maximum(dist, LENGTH_FLOOR * g.hydraulic_radius))
    # a wrong periodic image would give a length of the order of the cell
    assert g.length.max() < 3.0 * 2.0 * radius.max()
    eta, alpha = 1e-3, 100.0
    k = conductances(g, eta, alpha)
    assert np.allclose(k, alpha * g.fluid_area * g.hydraulic_radius**2 / (2 * eta * g.length))
    assert np.all(k > 0) and np.all(np.isfinite(k))
    with pytest.raises(ValueError):
        conductances(g, 0.0)
    # boundary facets: pore hydraulic radius, centroid distance to the plate
    pos = tri.vertex_positions()
    cy = pos[g.boundary_facet_pore, :, 1].mean(axis=1)
    dy = np.where(g.boundary_facet_plate == 1, cy, tri.height - cy)
    assert np.allclose(g.boundary_length, np.maximum(dy, LENGTH_FLOOR
                                                     * g.boundary_hydraulic_radius))
    assert np.all(g.boundary_hydraulic_radius > 0)


def test_lattices_do_not_break_it():
    """Degenerate input (simple cubic lattice: eight co-spherical centres per cube)."""
    h = 0.05
    grid = np.stack(np.meshgrid(np.arange(6), np.arange(5), np.arange(6), indexing="ij"), -1)
    x = (grid.reshape(-1, 3) + 0.5) * h
    radius = np.full(len(x), 0.5 * h)
    tri = triangulate(x, radius, 6 * h, 6 * h, 5 * h)
    g = pore_geometry(tri)
    box = 6 * h * 6 * h * 5 * h
    assert abs(g.fluid_volume.sum() - (box - len(x) * math.pi * h**3 / 6)) <= 1e-6 * box
    k = conductances(g, 1e-3)
    assert np.all(np.isfinite(k)) and np.all(k > 0)


# -- 4. the volume-rate matrix E ------------------------------------------------------------


def volumes_with(tri, points):
    return _signed_volumes(_shifted(points[tri.tets], tri.shifts, tri.length, tri.width))


@pytest.mark.parametrize("name", SAMPLES)
def test_volume_rate_matrix_finite_differences(name):
    tri, g, radius = triangulated(name)
    e = volume_rate_matrix(tri)
    n = len(tri.points)
    assert e.shape == (tri.n_tets, 3 * n)
    rng = np.random.default_rng(3)
    d = 2.0 * radius.mean()
    x = tri.points
    # an interior sphere, the sphere nearest the x = 0 face (images), a top plate point
    interior = int(np.argmin(np.abs(x[:tri.n_spheres, 1] - 0.5 * tri.height)))
    at_face = int(np.argmin(x[:tri.n_spheres, 0]))
    top = int(np.flatnonzero(tri.plate == 2)[0])
    for v, move in ((interior, rng.normal(size=3)), (at_face, rng.normal(size=3)),
                    (top, np.array([0.0, 1.0, 0.0]))):
        assert np.any(tri.tets == v)
        dx = 1e-3 * d * move / np.linalg.norm(move)
        moved = x.copy()
        moved[v] += dx
        dv = volumes_with(tri, moved) - g.volume
        pred = e[:, 3 * v:3 * v + 3] @ dx
        # a volume is affine in each single vertex: exact up to round-off
        assert np.abs(dv).max() > 0
        assert np.abs(dv - pred).max() < 1e-8 * np.abs(dv).max()
        if v == at_face:  # the sphere's periodic images moved too
            assert np.any(tri.shifts[np.any(tri.tets == v, axis=1)] != 0)
    # all vertices at once (plate points in y only): second order in the step
    move = rng.normal(size=(n, 3))
    move[tri.plate != SPHERE, 0] = 0.0
    move[tri.plate != SPHERE, 2] = 0.0
    move[tri.plate == 1, 1] = 0.0
    errors = []
    for step in (1e-4 * d, 0.5e-4 * d):
        dx = step * move
        dv = volumes_with(tri, x + dx) - g.volume
        err = np.abs(dv - e @ dx.ravel()).max()
        assert err < 1e-3 * np.abs(dv).max()
        errors.append(err)
    assert 0.2 < errors[1] / errors[0] < 0.3  # halving the step quarters the error


@pytest.mark.parametrize("name", SAMPLES)
def test_volume_rate_matrix_rigid_motion_and_stretch(name):
    tri, g, _ = triangulated(name)
    e = volume_rate_matrix(tri)
    n = len(tri.points)
    scale = np.abs(e).sum(axis=1).max()
    v = np.tile([0.3, -1.2, 0.7], n)
    assert np.abs(e @ v).max() < 1e-12 * scale
    # affine vertical stretch ẏ = ε̇ y of spheres and plate points: every volume grows at ε̇
    rate = 0.37
    vel = np.zeros((n, 3))
    vel[:, 1] = rate * tri.points[:, 1]
    vdot = e @ vel.ravel()
    assert np.allclose(vdot, rate * g.volume, rtol=1e-9, atol=1e-12 * rate * g.volume.max())
    box = tri.length * tri.width * tri.height
    assert abs(vdot.sum() - rate * box) <= 1e-9 * rate * box
    # plate tangential motion (x, z columns of plate points) changes no total volume
    vel = np.zeros((n, 3))
    vel[tri.plate == 2, 0] = 1.0
    assert abs((e @ vel.ravel()).sum()) < 1e-12 * scale * tri.n_tets
