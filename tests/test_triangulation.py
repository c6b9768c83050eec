"""Periodic regular triangulation (docs/model.md §5): against Delaunay, empty power spheres,
exact tiling, periodic edges and faces, degenerate lattices, invariance, band."""

import warnings

import numpy as np
import pytest
from scipy.spatial import Delaunay

from suspsim._kernels.packing import random_sequential_addition
from suspsim.physics.pfv.triangulation import TriangulationWarning, triangulate

CELL = (0.45, 0.40, 0.45)  # L, W, H [m]: ~ 9 x 8 x 9 mean diameters


def rsa_sample(seed, n=300, a_min=0.015, a_max=0.035, cell=CELL):
    """Random non-overlapping spheres (x [n, 3], radius [n]) in the cell."""
    length, width, height = cell
    rng = np.random.default_rng(seed)
    radius = np.sort(rng.uniform(a_min, a_max, n))[::-1].copy()  # large first: packs better
    x, placed = random_sequential_addition(radius, length, height, width, seed, 20_000)
    assert placed == n
    return x, radius


def simple_cubic(nx, ny, nz, h, offset):
    """Simple cubic lattice of touching spheres; offset 0 puts spheres on the x, z faces."""
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    x = (g.reshape(-1, 3) + [offset, 0.5, offset]) * h
    return x, np.full(len(x), 0.5 * h), (nx * h, nz * h, ny * h)


def fcc(nx, ny, nz, h, offset):
    """Face-centred cubic lattice (cubic cell h, 4 spheres per cell) of touching spheres."""
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    x = ((g.reshape(-1, 1, 3) + basis + [offset, 0.25, offset]) * h).reshape(-1, 3)
    return x, np.full(len(x), h / np.sqrt(8.0)), (nx * h, nz * h, ny * h)


def full_images(points, length, width):
    """All 9 periodic copies: positions [9 N, 3], base ids [9 N], shifts [9 N, 2]."""
    ks = np.array([(kx, kz) for kx in (-1, 0, 1) for kz in (-1, 0, 1)])
    pos = np.concatenate([points + [kx * length, 0.0, kz * width] for kx, kz in ks])
    base = np.tile(np.arange(len(points)), len(ks))
    return pos, base, np.repeat(ks, len(points), axis=0)


def canonical(ids, shifts):
    """Translation-independent key of a periodic simplex: its (id, shift) vertices relative
    to each vertex in turn, the smallest sorted tuple."""
    verts = [(int(i), int(s[0]), int(s[1])) for i, s in zip(ids, shifts)]
    return min(
        tuple(sorted((i, kx - rx, kz - rz) for i, kx, kz in verts)) for _, rx, rz in verts
    )


def tet_keys(tri, mask=None):
    rows = range(tri.n_tets) if mask is None else np.flatnonzero(mask)
    return {canonical(tri.tets[t], tri.shifts[t]) for t in rows}


def plate_clearance(tri):
    """Distance [t] from each power sphere (real radius √R²) to the nearer plate: > 0 means
    no plate point can lie in it, wherever the plate points are."""
    c = tri.power_centres()
    p0 = tri.vertex_positions()[:, 0]
    r2 = np.sum((c - p0) ** 2, axis=1) - tri.weights[tri.tets[:, 0]]
    return np.minimum(c[:, 1], tri.height - c[:, 1]) - np.sqrt(np.maximum(r2, 0.0))


def triangulate_quietly(*args, **kwargs):
    """triangulate, failing the test on any TriangulationWarning (fallbacks, self-checks)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", TriangulationWarning)
        return triangulate(*args, **kwargs)


# -- 1. equal radii: the regular triangulation is the Delaunay triangulation ---------------


def test_equal_radii_match_delaunay():
    length, width, height = CELL
    x, radius = rsa_sample(1, n=300, a_min=0.025, a_max=0.025)
    a = radius[0]
    tri = triangulate_quietly(x, radius, length, width, height)

    # independent reference: scipy's Delaunay of all 9 periodic copies of the spheres only
    pos, base, ks = full_images(x, length, width)
    dl = Delaunay(pos)
    simp = dl.simplices
    cen = pos[simp].mean(axis=1)
    inside = (cen[:, 0] >= 0) & (cen[:, 0] < length) & (cen[:, 2] >= 0) & (cen[:, 2] < width)
    simp = simp[inside]
    p = pos[simp]
    d = p[:, 1:] - p[:, :1]
    # flat simplices (Qhull's triangulation of the hull's degenerate top and bottom faces)
    # have no circumcentre and are not interior
    solid = np.abs(np.linalg.det(d)) > 1e-12
    simp, p, d = simp[solid], p[solid], d[solid]
    # circumcentres: 2 (p_k − p_0)·c' = |p_k − p_0|², c' = c − p_0
    cc = p[:, 0] + np.linalg.solve(2.0 * d, np.sum(d**2, axis=2)[..., None])[..., 0]
    r2 = np.sum((cc - p[:, 0]) ** 2, axis=1) - a**2  # orthosphere radius² (weights a²)
    clear_ref = np.minimum(cc[:, 1], height - cc[:, 1]) - np.sqrt(np.maximum(r2, 0.0))

    # tetrahedra whose power sphere stays clear of both plates cannot depend on the plate
    # points; among them, the two triangulations must agree exactly
    margin = 0.2 * a
    spheres_only = np.all(tri.plate[tri.tets] == 0, axis=1)
    mine = tet_keys(tri, spheres_only & (plate_clearance(tri) > margin))
    ref = {canonical(base[s], ks[s]) for s in simp[clear_ref > margin]}
    assert len(ref) > 0.5 * len(simp), "too few interior tetrahedra: comparison is weak"
    assert mine == ref


# -- 2. empty power spheres --------------------------------------------------------------


def power_violations(centres, r2, pos, w, tol, chunk=500):
    """Number of simplices [len(centres)] with a point q (pos [N, 3], weights w [N]) at power
    distance < R² − tol from their power centre."""
    bad = 0
    for s in range(0, len(centres), chunk):
        c = centres[s:s + chunk]
        pw = np.sum((c[:, None, :] - pos[None]) ** 2, axis=2) - w[None]
        bad += int(np.count_nonzero(np.any(pw < r2[s:s + chunk, None] - tol, axis=1)))
    return bad


@pytest.mark.parametrize("seed", [2, 3])
def test_empty_power_spheres(seed):
    length, width, height = CELL
    x, radius = rsa_sample(seed)
    tri = triangulate_quietly(x, radius, length, width, height)
    d2 = (2.0 * radius.mean()) ** 2

    c = tri.power_centres()
    vp = tri.vertex_positions()
    pw = np.sum((c[:, None] - vp) ** 2, axis=2) - tri.weights[tri.tets]  # [t, 4]
    assert np.all(np.abs(pw - pw[:, :1]) < 1e-9 * d2), "centre not equidistant in power"

    # every point, periodic images and plate points included, is no closer in power
    pos, base, _ = full_images(tri.points, length, width)
    tol = 1e-7 * d2  # the lifting perturbation is 1e-9 d̄²
    assert power_violations(c, pw[:, 0], pos, tri.weights[base], tol) == 0

    # control: the unweighted Delaunay tetrahedra of the same spheres violate it
    sp, sb, _ = full_images(x, length, width)
    simp = Delaunay(sp).simplices
    cen = sp[simp].mean(axis=1)
    inside = (cen[:, 0] >= 0) & (cen[:, 0] < length) & (cen[:, 2] >= 0) & (cen[:, 2] < width)
    p = sp[simp[inside]]
    w = radius[sb[simp[inside]]] ** 2
    d = p[:, 1:] - p[:, :1]
    solid = np.abs(np.linalg.det(d)) > 1e-12
    p, w, d = p[solid], w[solid], d[solid]
    rhs = np.sum(d**2, axis=2) - w[:, 1:] + w[:, :1]
    cd = p[:, 0] + np.linalg.solve(2.0 * d, rhs[..., None])[..., 0]
    r2 = np.sum((cd - p[:, 0]) ** 2, axis=1) - w[:, 0]
    assert power_violations(cd, r2, sp, radius[sb] ** 2, tol) > 0


# -- 3. exact tiling of the slab ---------------------------------------------------------


SAMPLES = {
    "random": lambda: (*rsa_sample(4), CELL),
    "random_dense": lambda: (*rsa_sample(5, n=420), CELL),
    "sc": lambda: simple_cubic(6, 6, 5, 0.05, 0.5),
    "sc_on_faces": lambda: simple_cubic(6, 6, 5, 0.05, 0.0),
    "fcc": lambda: fcc(3, 3, 3, 0.1, 0.25),
    "fcc_on_faces": lambda: fcc(3, 3, 3, 0.1, 0.0),
}


@pytest.mark.parametrize("name", list(SAMPLES))
def test_tiling(name):
    x, radius, (length, width, height) = SAMPLES[name]()
    tri = triangulate_quietly(x, radius, length, width, height)
    vol = tri.volumes()
    assert vol.min() >= 0.0
    assert abs(vol.sum() - length * width * height) <= 1e-9 * length * width * height
    # with disjoint spheres every sphere owns its centre: all points are vertices
    assert np.array_equal(np.unique(tri.tets), np.arange(len(tri.points)))
    assert np.all(np.abs(tri.shifts) <= 1)
    pos = tri.vertex_positions()
    assert np.all((pos[..., 1] >= 0) & (pos[..., 1] <= height))


# -- 4. periodic edges and faces ---------------------------------------------------------


@pytest.mark.parametrize("name", ["random", "sc_on_faces", "fcc"])
def test_edges_and_faces(name):
    x, radius, (length, width, height) = SAMPLES[name]()
    tri = triangulate_quietly(x, radius, length, width, height)
    i, j, s = tri.edges()
    assert np.all(i < j)
    edges = set(zip(i.tolist(), j.tolist(), s[:, 0].tolist(), s[:, 1].tolist()))
    assert len(edges) == len(i), "an edge appears twice"
    assert not any((b, a, -sx, -sz) in edges for a, b, sx, sz in edges)

    # every tetrahedron edge, in either orientation, is listed; and the list has no others
    from_tets = set()
    for t in range(tri.n_tets):
        for u in range(4):
            for v in range(u + 1, 4):
                a, b = tri.tets[t, u], tri.tets[t, v]
                sh = tri.shifts[t, v].astype(int) - tri.shifts[t, u]
                key = (a, b, sh[0], sh[1]) if a < b else (b, a, -sh[0], -sh[1])
                assert key in edges
                from_tets.add(key)
    assert from_tets == edges

    # faces: interior ones shared by exactly 2 tetrahedra, plate ones (3 points of one
    # plate) by 1: a conforming triangulation, consistent across the periodic faces
    count = {}
    for t in range(tri.n_tets):
        for drop in range(4):
            keep = [u for u in range(4) if u != drop]
            key = canonical(tri.tets[t, keep], tri.shifts[t, keep])
            count[key] = count.get(key, 0) + 1
    for key, c in count.items():
        plates = {int(tri.plate[v[0]]) for v in key}
        on_plate = len(plates) == 1 and plates != {0}
        assert c == (1 if on_plate else 2), (key, c)

    # Euler characteristic of (torus × interval) is 0: V − E + F − T = 0
    assert len(tri.points) - len(edges) + len(count) - tri.n_tets == 0

    # sphere pairs: the sphere-sphere edges, one entry per pair of ids
    pi, pj = tri.sphere_pairs()
    ref = sorted({(a, b) for a, b, _, _ in edges if b < tri.n_spheres})
    assert list(zip(pi.tolist(), pj.tolist())) == ref
    assert tri.sphere_pairs()[0] is pi  # cached


# -- 5. robustness -------------------------------------------------------------------------


# the one-layer case needs a wider band than the default (its tetrahedra reach the plates)
@pytest.mark.filterwarnings("ignore:band .* too narrow:suspsim.physics.pfv.triangulation."
                            "TriangulationWarning")
def test_degenerate_inputs_do_not_crash():
    length, width, height = 0.4, 0.4, 0.3
    cases = [
        simple_cubic(8, 6, 8, 0.05, 0.5)[:2],
        fcc(4, 3, 4, 0.1, 0.0)[:2],
    ]
    # two spheres exactly touching, in a random sample
    x, radius = rsa_sample(6, n=100, cell=(length, width, height))
    for direction in np.random.default_rng(6).normal(size=(50, 3)):
        y = x[0] + (radius[0] + radius[1]) * direction / np.linalg.norm(direction)
        d = x[2:] - y
        d[:, 0] -= length * np.round(d[:, 0] / length)
        d[:, 2] -= width * np.round(d[:, 2] / width)
        if (radius[1] < y[1] < height - radius[1]
                and np.all(np.linalg.norm(d, axis=1) > radius[2:] + radius[1])):
            break
    else:
        raise AssertionError("no room to make spheres 0 and 1 touch")
    x[1] = y
    x[1, 0] %= length
    x[1, 2] %= width
    cases.append((x, radius))
    # all centres in one plane, equal radii
    rng = np.random.default_rng(7)
    flat = np.column_stack([rng.uniform(0, length, 40), np.full(40, 0.15),
                            rng.uniform(0, width, 40)])
    cases.append((flat, np.full(40, 0.01)))
    for k, (xc, rc) in enumerate(cases):
        if k < 2:
            cell = (simple_cubic(8, 6, 8, 0.05, 0.5)[2] if k == 0 else fcc(4, 3, 4, 0.1, 0)[2])
        else:
            cell = (length, width, height)
        tri = triangulate(xc, rc, *cell)
        vol = tri.volumes()
        assert vol.min() >= 0.0
        assert abs(vol.sum() - np.prod(cell)) <= 1e-9 * np.prod(cell)
        assert np.all(np.isfinite(tri.power_centres()))
        if k == 2:
            pi, pj = tri.sphere_pairs()
            assert np.any((pi == 0) & (pj == 1)), "touching spheres are not a pair"


@pytest.mark.parametrize("name", ["sc", "sc_on_faces", "fcc_on_faces", "tiny"])
def test_merged_facets_tile_exactly(name, monkeypatch):
    """Without the degeneracy-breaking perturbation Qhull merges the co-spherical facets of
    a lattice (and triangulates them differently in different images): kept or dropped as
    a whole, they still tile the slab exactly."""
    import suspsim.physics.pfv.triangulation as tm

    merged = []
    real = tm._plane_groups

    def spy(eq):
        group, n_groups = real(eq)
        merged.append(n_groups < len(eq))
        return group, n_groups

    monkeypatch.setattr(tm, "_plane_groups", spy)
    if name == "tiny":  # a cell one sphere wide: a point and its images are co-circular
        x, radius, cell = simple_cubic(1, 2, 1, 0.05, 0.0)
    else:
        monkeypatch.setattr(tm, "PERTURBATION", 0.0)
        x, radius, cell = SAMPLES[name]()
    tri = triangulate(x, radius, *cell)
    assert any(merged), "no merged facets: the test does not test the merged path"
    vol = tri.volumes()
    assert vol.min() >= 0.0
    assert abs(vol.sum() - np.prod(cell)) <= 1e-9 * np.prod(cell)
    assert np.all(np.isfinite(tri.power_centres()))


def test_joggle_fallback(monkeypatch):
    """A Qhull error is retried with "QJ", with a warning and the joggled flag."""
    import suspsim.physics.pfv.triangulation as tm

    x, radius = rsa_sample(13)
    plain = triangulate_quietly(x, radius, *CELL)
    real = tm._hull_facets

    def failing(points, options):
        if "QJ" not in options:
            raise tm.QhullError("QH6154 simulated precision error")
        return real(points, options)

    monkeypatch.setattr(tm, "_hull_facets", failing)
    with pytest.warns(TriangulationWarning, match="QJ"):
        jog = triangulate(x, radius, *CELL)
    assert jog.joggled and not plain.joggled
    assert same_triangulation(jog, plain)  # a generic input: joggling changes nothing


def test_rejects_centres_outside_the_plates():
    x, radius = rsa_sample(8, n=50)
    x[3, 1] = CELL[2] + 0.01
    with pytest.raises(ValueError, match="sphere 3"):
        triangulate(x, radius, *CELL)


# -- 6. invariance under periodic translation ----------------------------------------------


@pytest.mark.parametrize("seed", [9, 10])
def test_translation_invariance(seed):
    length, width, height = CELL
    x, radius = rsa_sample(seed)
    tri = triangulate_quietly(x, radius, length, width, height)
    shift = np.random.default_rng(seed).uniform(0, 1, 2) * [length, width]
    y = x.copy()
    y[:, 0] = np.mod(y[:, 0] + shift[0], length)
    y[:, 2] = np.mod(y[:, 2] + shift[1], width)
    moved = triangulate_quietly(y, radius, length, width, height)

    # The plate points stay where they are while the spheres move: sphere pairs whose power
    # facet reaches the plate points' cells (within ~1 diameter of a plate) may change.
    # Tetrahedra whose power sphere is clear of the plates cannot depend on the plate
    # points: they, and their sphere pairs, must be identical.
    margin = 0.1 * radius.mean()
    a = tet_keys(tri, plate_clearance(tri) > margin)
    # a sphere wrapped by the translation has its images renumbered: image k of sphere i
    # in the moved cell is image k − wrap_i in the original one
    wrap = np.zeros((len(moved.points), 2), np.int64)
    wrap[:len(x), 0] = np.round((x[:, 0] + shift[0] - y[:, 0]) / length)
    wrap[:len(x), 1] = np.round((x[:, 2] + shift[1] - y[:, 2]) / width)
    mask = plate_clearance(moved) > margin
    b = {canonical(moved.tets[t], moved.shifts[t] - wrap[moved.tets[t]])
         for t in np.flatnonzero(mask)}
    a_sph = {k for k in a if all(v[0] < len(x) for v in k)}
    b_sph = {k for k in b if all(v[0] < len(x) for v in k)}
    assert len(a_sph) > 0.5 * tri.n_tets
    assert a_sph == b_sph

    def pairs_of(keys):
        return {(min(u[0], v[0]), max(u[0], v[0])) for k in keys for u in k for v in k
                if u[0] != v[0]}

    pa, pb = pairs_of(a_sph), pairs_of(b_sph)
    all_a = set(zip(*[p.tolist() for p in tri.sphere_pairs()]))
    all_b = set(zip(*[p.tolist() for p in moved.sphere_pairs()]))
    assert pa <= all_a and pb <= all_b and pa == pb
    # the pairs that differ are all near a plate
    d = 2.0 * radius.max()
    for i, j in all_a ^ all_b:
        assert min(x[i, 1], x[j, 1], height - x[i, 1], height - x[j, 1]) < 2.0 * d


# -- 7. the default band is wide enough ----------------------------------------------------


def same_triangulation(t1, t2):
    return tet_keys(t1) == tet_keys(t2) and all(
        np.array_equal(a, b) for a, b in zip(t1.sphere_pairs(), t2.sphere_pairs()))


def test_band_sufficiency():
    length, width, height = CELL
    x, radius = rsa_sample(11)
    default = triangulate_quietly(x, radius, length, width, height)
    full = triangulate_quietly(x, radius, length, width, height, band=max(length, width))
    assert full.n_extended > 2 * default.n_extended  # really a bigger problem
    assert same_triangulation(default, full)
    assert np.allclose(np.sort(default.volumes()), np.sort(full.volumes()), rtol=1e-12, atol=0)

    # a band far too narrow is detected by the power-sphere check and widened
    with pytest.warns(TriangulationWarning, match="too narrow"):
        narrow = triangulate(x, radius, length, width, height, band=0.1 * radius.max())
    assert same_triangulation(narrow, full)


def qhull_bands(monkeypatch, *args, **kwargs):
    """(triangulation, the band of each Qhull run it made) of triangulate(*args, **kwargs)."""
    import suspsim.physics.pfv.triangulation as tr

    bands, once = [], tr._triangulate_once

    def counted(points, weights, lift_weights, cell, band, depth, diameter):
        bands.append(band)
        return once(points, weights, lift_weights, cell, band, depth, diameter)

    with monkeypatch.context() as m:
        m.setattr(tr, "_triangulate_once", counted)
        return triangulate(*args, **kwargs), bands


@pytest.mark.parametrize("seed", [11, 13])
def test_band_needed_is_the_narrowest_certifying_band(seed, monkeypatch):
    """band_needed certifies every tetrahedron at the first Qhull run; a band 1 % narrower
    leaves one uncertified (a second run, on a wider band): it is the narrowest."""
    x, radius = rsa_sample(seed)
    full = triangulate_quietly(x, radius, *CELL, band=max(CELL[0], CELL[1]))
    need = full.band_needed
    assert 0.0 < need < max(CELL[0], CELL[1])
    for factor, runs in ((1.001, 1), (0.99, 2)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TriangulationWarning)  # "too narrow", as given
            tri, bands = qhull_bands(monkeypatch, x, radius, *CELL, band=factor * need)
        assert len(bands) == runs and bands[0] == factor * need
        assert same_triangulation(tri, full)


def test_band_hint_starts_wider_and_gives_the_same_tetrahedra(monkeypatch):
    """A band hint wider than the default is the first Qhull run's band (silently); one
    narrower than the default changes nothing; either way the same triangulation."""
    x, radius = rsa_sample(11)
    default, bands = qhull_bands(monkeypatch, x, radius, *CELL)
    wide, wide_bands = qhull_bands(monkeypatch, x, radius, *CELL, band_hint=2.0 * bands[0])
    assert wide_bands == [2.0 * bands[0]] and wide.band == 2.0 * bands[0]
    assert same_triangulation(wide, default)
    assert abs(wide.band_needed - default.band_needed) < 1e-9 * default.band_needed
    narrow, narrow_bands = qhull_bands(monkeypatch, x, radius, *CELL, band_hint=0.5 * bands[0])
    assert narrow_bands == bands
    assert np.array_equal(narrow.tets, default.tets)


def test_remesh_schedule_carries_the_band_and_resumes_it(monkeypatch):
    """Each mesh of the schedule starts from BAND_MARGIN × the band its predecessor needed;
    a checkpoint brings back both bands, so that a restored schedule rebuilds the current
    mesh from the same Qhull input (the same tetrahedra in the same order, as the pore
    geometry needs) and starts the next one from the same band, whether or not the current
    mesh was rebuilt."""
    from suspsim.physics.remesh import BAND_MARGIN, RemeshPolicy, RemeshSchedule
    from suspsim.state import State

    x, radius = rsa_sample(13)
    state = State.from_spheres(x, radius, 2500.0, *CELL)
    schedule = RemeshSchedule(RemeshPolicy())
    first = schedule.start(state).triangulation
    assert schedule.band_hint == 0.0
    state.x = state.x + np.random.default_rng(1).normal(0.0, 1e-3, state.x.shape)
    mesh = schedule.remesh(state)
    assert schedule.band_hint == BAND_MARGIN * first.band_needed > 0.0
    # the hint is wider than the default band here: it is the band of the one Qhull run
    tri, bands = qhull_bands(monkeypatch, mesh.x, radius, *CELL, band_hint=schedule.band_hint)
    assert bands == [schedule.band_hint]
    assert np.array_equal(mesh.triangulation.tets, tri.tets)
    snap = schedule.checkpoint()
    assert snap["next_band_hint"] == BAND_MARGIN * mesh.triangulation.band_needed

    for rebuild in (True, False):
        back = RemeshSchedule(RemeshPolicy())
        back.restore(snap)
        if rebuild:
            again = back.current(state).triangulation
            assert np.array_equal(again.tets, mesh.triangulation.tets)
            assert np.array_equal(again.shifts, mesh.triangulation.shifts)
        back.remesh(state)
        assert back.band_hint == snap["next_band_hint"]

    # a checkpoint from before the band hints restores to the default band
    old = {k: v for k, v in snap.items() if "band_hint" not in k}
    back = RemeshSchedule(RemeshPolicy())
    back.restore(old)
    assert back.band_hint == back.next_band_hint == 0.0


def test_deterministic():
    x, radius = rsa_sample(12)
    t1 = triangulate(x, radius, *CELL)
    t2 = triangulate(x, radius, *CELL)
    assert np.array_equal(t1.tets, t2.tets) and np.array_equal(t1.shifts, t2.shifts)
    assert np.array_equal(t1.points, t2.points)
    plate = t1.plate
    m = np.count_nonzero(plate == 1)
    assert m == np.count_nonzero(plate == 2) and m > 0
    assert np.all(plate[:len(x)] == 0) and np.all(np.diff(plate[len(x):]) >= 0)
    assert np.all(t1.weights[len(x):] == 0)
    p = t1.points[len(x):]
    assert np.all((p[:, 0] >= 0) & (p[:, 0] < CELL[0]) & (p[:, 2] >= 0) & (p[:, 2] < CELL[1]))
    assert np.all(p[plate[len(x):] == 1, 1] == 0) and np.all(p[plate[len(x):] == 2, 1] == CELL[2])


# -- 6. the kernels against the numpy expressions they replaced ------------------------------


def captured_calls(monkeypatch, module, name, *args):
    """The arguments of every call of module.name during triangulate(*args)."""
    calls = []
    real = getattr(module, name)

    def spy(*a):
        calls.append(a)
        return real(*a)

    monkeypatch.setattr(module, name, spy)
    triangulate_quietly(*args)
    monkeypatch.undo()
    return calls


@pytest.mark.parametrize("name", ["random", "sc"])
def test_hull_facets_are_convexhulls(name, monkeypatch):
    """scipy's Qhull wrapper gives ConvexHull's simplices and planes, bit for bit."""
    from scipy.spatial import ConvexHull

    import suspsim.physics.pfv.triangulation as tm

    if tm._Qhull is None:
        pytest.skip("this scipy has no _Qhull: ConvexHull is used")
    x, radius, cell = SAMPLES[name]()
    ((lifted, options),) = captured_calls(monkeypatch, tm, "_hull_facets", x, radius, *cell)
    simplices, equations = tm._hull_facets(lifted, options)
    hull = ConvexHull(lifted, qhull_options=options)
    assert simplices.dtype == hull.simplices.dtype
    assert np.array_equal(simplices, hull.simplices)
    assert equations.tobytes() == hull.equations.tobytes()


def keep_unmerged_numpy(points, pos, base, ks, simp, length, width, tol):
    """The keep-once test of unmerged facets as numpy expressions."""
    keep = np.zeros(len(simp), bool)
    cx = pos[simp, 0].sum(axis=1) * 0.25
    cz = pos[simp, 2].sum(axis=1) * 0.25
    cand = np.flatnonzero((cx > -tol * length) & (cx < (1 + tol) * length)
                          & (cz > -tol * width) & (cz < (1 + tol) * width))
    vb, vk = base[simp[cand]], ks[simp[cand]].astype(np.int64)
    sb = np.sort(vb * 9 + (vk[..., 0] + 1) * 3 + (vk[..., 1] + 1), axis=1) // 9
    ok = np.ones(len(cand), bool)
    for axis, col, size in ((0, 0, length), (2, 1, width)):
        xs = points[sb, axis]
        u = ((xs[:, 0] + xs[:, 1]) + xs[:, 2]) + xs[:, 3]
        ssum = vk[..., col].sum(axis=1).astype(np.float64)
        ok &= (-ssum * size <= u) & (u < (4.0 - ssum) * size)
    keep[cand[ok]] = True
    return keep


@pytest.mark.parametrize("name", ["random", "fcc", "fcc_on_faces"])
def test_keep_unmerged_is_the_numpy_test(name, monkeypatch):
    """The kernel keeps the facets the numpy test keeps; lattice spheres on the cell's
    faces put centroids exactly on them, where the exact test decides."""
    from suspsim._kernels import triangulation as kt

    x, radius, cell = SAMPLES[name]()
    calls = captured_calls(monkeypatch, kt, "keep_unmerged", x, radius, *cell)
    assert calls
    for args in calls:
        got = kt.keep_unmerged(*args)
        assert np.array_equal(got, keep_unmerged_numpy(*args))
        assert 0 < np.count_nonzero(got) < len(got)


@pytest.mark.parametrize("name", ["random", "fcc"])
def test_power_sphere_checks_are_the_numpy_expressions(name, monkeypatch):
    """rho, certified and reached as the numpy expressions give them, bit for bit, also
    with a negative R², a NaN centre and a sentinel moved inside some power spheres."""
    from suspsim._kernels import triangulation as kt

    x, radius, cell = SAMPLES[name]()
    calls = captured_calls(monkeypatch, kt, "power_sphere_checks", x, radius, *cell)
    assert calls
    for hint, pos, first, w0, wmax, sentinels, margin, bx, bz, length, width in calls:
        hint = hint.copy()
        w0 = w0.copy()
        w0[:5] += 10.0  # R² < 0
        hint[5] = np.nan
        sentinels = np.vstack([sentinels, hint[10:11] + 1e-3])  # inside tetrahedron 10's
        args = (hint, pos, first, w0, wmax, sentinels, margin, bx, bz, length, width)
        rho, certified, reached = kt.power_sphere_checks(*args)

        r2 = np.sum((hint - pos[first]) ** 2, axis=1) - w0
        rho_np = np.sqrt(np.maximum(r2, 0.0) + wmax)
        cert_np = ((hint[:, 0] - rho_np >= -bx) & (hint[:, 0] + rho_np <= length + bx)
                   & (hint[:, 2] - rho_np >= -bz) & (hint[:, 2] + rho_np <= width + bz))
        reached_np = np.zeros(len(hint), bool)
        for sp in sentinels:
            reached_np |= np.sum((hint - sp) ** 2, axis=1) < r2 + margin
        assert rho.tobytes() == rho_np.tobytes()
        assert np.array_equal(certified, cert_np) and not certified[5]
        assert np.array_equal(reached, reached_np) and reached[10]
        assert certified.any()


@pytest.mark.parametrize("name", ["random", "sc_on_faces", "tiny"])
def test_sphere_pairs_kernel_is_the_sorted_unique_edges(name):
    """The pairs of the tetrahedra's edges between two different spheres, by np.unique,
    also in a cell one sphere wide (edges from a sphere to its own images)."""
    from suspsim._kernels import triangulation as kt

    if name == "tiny":
        x, radius, cell = simple_cubic(1, 2, 1, 0.05, 0.0)
    else:
        x, radius, cell = SAMPLES[name]()
    tri = triangulate_quietly(x, radius, *cell)
    n = tri.n_spheres
    a = tri.tets[:, [0, 0, 0, 1, 1, 2]].ravel()
    b = tri.tets[:, [1, 2, 3, 2, 3, 3]].ravel()
    m = (a != b) & (a < n) & (b < n)
    key = np.unique(np.minimum(a[m], b[m]) * n + np.maximum(a[m], b[m]))
    pi, pj = kt.sphere_pairs(tri.tets, n)
    assert pi.dtype == pj.dtype == np.int64
    assert np.array_equal(pi, key // n) and np.array_equal(pj, key % n)
    if name == "tiny":
        assert np.any(a == b), "no self-image edge: the case does not test them"
