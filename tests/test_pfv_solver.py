"""DEM-PFV pressure system: mass balance, linearity, rigid motions, refused singular
systems, mean gradient across the periodic faces, the factorisations, conjugate gradients
(force accuracy, warm starts, boundary conditions, preconditioners), and the permeability
of lattices and random packings."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from suspsim._kernels import pfv as kp
from suspsim.physics.pfv import solver as ps
from suspsim.physics.pfv.coupling import fluid_force_matrix
from suspsim.physics.pfv.geometry import conductances, pore_geometry, volume_rate_matrix
from suspsim.physics.pfv.solver import (
    ConjugateGradients,
    ConvergenceError,
    PressureSolver,
    amg_available,
    cholmod_available,
    extrapolate,
    metis_available,
    metis_ordering,
    nested_dissection,
)
from suspsim.physics.pfv.triangulation import triangulate

try:  # tests/ is not a package (pytest's default rootdir-relative imports)
    from test_pfv_geometry import cached_packings, compacted_sample, load_packing, triangulated
except ImportError:  # pragma: no cover - if tests/ becomes a package
    from .test_pfv_geometry import cached_packings, compacted_sample, load_packing, triangulated

ETA = 1e-3  # [Pa s]


def balance_residual(s, p, vdot):
    """Per-pore residual of Σ_j K_ij (p_j − p_i) + reservoir inflow − V̇_i, free pores."""
    g = s.geom
    q = s.fluxes(p)
    inflow = np.bincount(g.throat_j, q, g.n_pores) - np.bincount(g.throat_i, q, g.n_pores)
    inflow -= np.bincount(g.boundary_facet_pore, s.boundary_fluxes(p, vdot), g.n_pores)
    return (inflow - vdot)[s.free]


def kozeny_carman(radius, cell):
    phi = 4.0 / 3.0 * math.pi * np.sum(radius**3) / np.prod(cell)
    d = 2.0 * radius.mean()
    return d**2 * (1 - phi) ** 3 / (180 * phi**2), phi


def permeabilities(x, radius, cell, plate_drag=True):
    """V3: K across the plates (ΔP between them) and along x and z (mean gradient, both
    plates no-flux), over K_KC; also the bulk values (central 60 % of H) of K_y and K_x."""
    length, width, height = cell
    tri = triangulate(x, radius, *cell)
    g = pore_geometry(tri, plate_drag=plate_drag)
    k = conductances(g, ETA)
    kkc, phi = kozeny_carman(radius, cell)
    zero = np.zeros(g.n_pores)
    dp = 1.0
    s = PressureSolver(tri, g, k, {"top": ("pressure", dp), "bottom": ("pressure", 0.0)})
    p = s.solve(zero)
    q = s.plate_flux(p, "bottom")
    out = {"phi": phi, "y": q * ETA * height / (length * width * dp) / kkc}
    # bulk K_y from the mean pressure gradient in the central band
    cen = tri.vertex_positions().mean(axis=1)
    band = (cen[:, 1] > 0.2 * height) & (cen[:, 1] < 0.8 * height)
    slope = np.polyfit(cen[band, 1], p[band], 1, w=np.sqrt(g.volume[band]))[0]
    out["y_bulk"] = q * ETA / (length * width * slope) / kkc
    for axis, gr, area in (("x", (-1.0, 0.0), width * height), ("z", (0.0, -1.0),
                                                                 length * height)):
        s = PressureSolver(tri, g, k, {"mean_gradient": gr, "reference": 0.0})
        p = s.solve(zero)
        flux = s.periodic_flux(p)[0 if axis == "x" else 1]
        out[axis] = flux * ETA / area / kkc
        if axis == "x":
            qf = s.fluxes(p)
            ci, cj = cen[g.throat_i], cen[g.throat_j] + offsets(g.throat_shift, tri)
            ym = 0.5 * (ci[:, 1] + cj[:, 1])
            mid = (ym > 0.2 * height) & (ym < 0.8 * height)
            out["x_bulk"] = np.sum(qf[mid] * (cj[mid, 0] - ci[mid, 0])) * ETA / (
                length * width * 0.6 * height) / kkc
    out["bulk_ratio"] = out["x_bulk"] / out["y_bulk"]
    return out


def offsets(shift, tri):
    o = np.zeros((len(shift), 3))
    o[:, 0] = shift[:, 0] * tri.length
    o[:, 2] = shift[:, 1] * tri.width
    return o


def solver(name="compacted", boundary=None, **kw):
    tri, g, _ = triangulated(name)
    k = conductances(g, ETA)
    if boundary is None:
        boundary = {"top": ("pressure", 0.0), "bottom": ("no_flux", None)}
    return PressureSolver(tri, g, k, boundary, **kw)


# -- 1. steady flow between the plates ------------------------------------------------------


@pytest.mark.parametrize("mode", ["pressure", "dirichlet"])
def test_steady_flow_balance_and_linearity(mode):
    zero = np.zeros(triangulated("compacted")[1].n_pores)
    flows = []
    for dp in (1.0, 2.0, -0.5):
        s = solver(boundary={"top": (mode, dp), "bottom": (mode, 0.0)})
        p = s.solve(zero)
        q_in = -s.plate_flux(p, "top", zero)
        q_out = s.plate_flux(p, "bottom", zero)
        assert q_out * dp > 0  # from high to low pressure
        assert abs(q_in - q_out) <= 1e-10 * abs(q_out)
        assert np.abs(balance_residual(s, p, zero)).max() <= 1e-10 * abs(q_out)
        # the pressure lies between the plate pressures (maximum principle)
        assert p.min() >= min(0.0, dp) - 1e-12 and p.max() <= max(0.0, dp) + 1e-12
        flows.append(q_out)
    assert flows[1] == pytest.approx(2.0 * flows[0], rel=1e-10)
    assert flows[2] == pytest.approx(-0.5 * flows[0], rel=1e-10)
    # an offset of both plate pressures changes nothing but the pressure level
    s = solver(boundary={"top": (mode, 11.0), "bottom": (mode, 10.0)})
    p = s.solve(zero)
    assert s.plate_flux(p, "bottom", zero) == pytest.approx(flows[0], rel=1e-9)


def test_reservoir_and_dirichlet_plates_agree():
    out = {}
    zero = np.zeros(triangulated("compacted")[1].n_pores)
    for mode in ("pressure", "dirichlet"):
        s = solver(boundary={"top": (mode, 1.0), "bottom": (mode, 0.0)})
        out[mode] = s.plate_flux(s.solve(zero), "bottom", zero)
    # the boundary half-pores are a small part of the resistance of ~9 diameters
    assert out["pressure"] < out["dirichlet"] < 1.05 * out["pressure"]


# -- 2. motions ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["rsa", "compacted"])
def test_rigid_translation_gives_zero_pressure(name):
    tri = triangulated(name)[0]
    s = solver(name)
    e = volume_rate_matrix(tri)
    n = len(tri.points)
    rng = np.random.default_rng(5)
    # a random motion of the spheres only, as a scale
    vel = np.zeros((n, 3))
    vel[:tri.n_spheres] = rng.normal(size=(tri.n_spheres, 3))
    p_ref = s.solve(e @ vel.ravel())
    assert np.abs(p_ref).max() > 0
    vel = np.tile(rng.normal(size=3), (n, 1))
    p = s.solve(e @ vel.ravel())
    assert np.abs(p).max() <= 1e-10 * np.abs(p_ref).max()
    # compression of the sample at the drained top: p > 0 inside, highest at the bottom
    vel = np.zeros((n, 3))
    vel[:, 1] = -tri.points[:, 1] / tri.height
    p = s.solve(e @ vel.ravel())
    assert p.min() > 0
    cen = tri.vertex_positions().mean(axis=1)
    assert np.corrcoef(cen[:, 1], p)[0, 1] < -0.9
    # the expelled fluid leaves through the top plate: Σ V̇ = −(top outflow)
    vdot = e @ vel.ravel()
    assert s.plate_flux(p, "top") == pytest.approx(-vdot.sum(), rel=1e-10)


def test_solve_satisfies_the_mass_balance_for_any_volume_rates():
    rng = np.random.default_rng(11)
    for boundary in ({"top": ("pressure", 3.0), "bottom": ("no_flux", None)},
                     {"top": ("dirichlet", 0.0), "bottom": ("pressure", -2.0)},
                     {"top": ("pressure", 0.0), "mean_gradient": (0.5, -2.0)}):
        s = solver(boundary=boundary)
        vdot = rng.normal(size=s.geom.n_pores) * 1e-6
        p = s.solve(vdot)
        scale = np.abs(vdot).max()
        assert np.abs(balance_residual(s, p, vdot)).max() <= 1e-9 * scale
        # the same through an independent sparse solve of the full system
        a = s.matrix[s.free][:, s.free].tocsc()
        rhs = (s._b - vdot)[s.free] - s.matrix[s.free][:, s.dirichlet] @ p[s.dirichlet]
        assert np.allclose(spla.spsolve(a, rhs), p[s.free], rtol=1e-8,
                           atol=1e-10 * np.abs(p).max())


# -- 3. singular systems ---------------------------------------------------------------------


def test_no_imposed_pressure_is_refused():
    with pytest.raises(ValueError, match="singular"):
        solver(boundary={"top": ("no_flux", None), "bottom": ("no_flux", None)})
    with pytest.raises(ValueError, match="singular"):
        solver(boundary={"mean_gradient": (1.0, 0.0)})
    with pytest.raises(ValueError, match="reference"):
        solver(boundary={"top": ("pressure", 0.0), "reference": 0.0})
    with pytest.raises(ValueError):
        solver(boundary={"top": ("suction", 0.0)})
    # a closed cell takes only volume rates that sum to zero
    s = solver(boundary={"reference": 5.0})
    rng = np.random.default_rng(2)
    vdot = rng.normal(size=s.geom.n_pores)
    with pytest.raises(ValueError, match="sum to 0"):
        s.solve(vdot)
    vdot -= vdot.mean()
    p = s.solve(vdot)
    assert np.dot(s.geom.volume, p) / s.geom.volume.sum() == pytest.approx(5.0, rel=1e-12)
    assert np.abs(balance_residual(s, p, vdot)).max() <= 1e-9 * np.abs(vdot).max()
    # the gauge pore too
    g = s.geom
    q = s.fluxes(p)
    inflow = np.bincount(g.throat_j, q, g.n_pores) - np.bincount(g.throat_i, q, g.n_pores)
    assert abs(inflow[0] - vdot[0]) <= 1e-9 * np.abs(vdot).max()


# -- 4. mean gradient across the periodic faces ----------------------------------------------


def translated(tri, sx, sz):
    """The same triangulation with every point (plate points too) translated by (sx, 0,
    sz) and wrapped back into the cell: the shifts of the wrapped points and the kept
    image of each tetrahedron change, the physical pores do not."""
    length, width = tri.length, tri.width
    points = tri.points + [sx, 0.0, sz]
    wrap = np.zeros((len(points), 2), np.int64)
    for col, axis, size in ((0, 0, length), (1, 2, width)):
        wrap[:, col] = np.floor(points[:, axis] / size).astype(np.int64)
        points[:, axis] -= wrap[:, col] * size
    shifts = tri.shifts.astype(np.int64) + wrap[tri.tets]
    # keep each tetrahedron's shifts in −1..1 (another image of the same pore)
    top = shifts.max(axis=1, keepdims=True)
    shifts -= np.maximum(top - 1, 0)
    assert shifts.min() >= -1 and shifts.max() <= 1
    return dataclasses.replace(tri, points=points, shifts=shifts.astype(np.int8),
                               _centre_hint=None, _cache={})


@pytest.mark.parametrize("name", ["rsa", "compacted"])  # L ≠ W, L = W
def test_mean_gradient_flux_and_translation_invariance(name):
    tri0, _, _ = triangulated(name)
    results = []
    for tri in (tri0, translated(tri0, tri0.length / 3, -tri0.width / 4)):
        g = pore_geometry(tri)
        s = PressureSolver(tri, g, conductances(g, ETA),
                           {"mean_gradient": (-2.0, 0.5), "reference": 0.0})
        p = s.solve(np.zeros(g.n_pores))
        q = s.fluxes(p)
        face = s.periodic_flux(p)
        # the flux through the x face equals the mean velocity × W H: Σ_f q_f Δx_f / L
        cen = tri.vertex_positions().mean(axis=1)
        dxf = cen[g.throat_j] + offsets(g.throat_shift, tri) - cen[g.throat_i]
        assert np.allclose(q @ dxf[:, [0, 2]] / [tri.length, tri.width], face, rtol=1e-9)
        assert np.abs(balance_residual(s, p, np.zeros(g.n_pores))).max() <= 1e-10 * np.abs(
            q).max()
        # the flow goes down the gradient
        assert face[0] > 0 and face[1] < 0
        # power balance: the dissipation Σ q²/K is the work of the mean gradient,
        # −(g_x L Q_x + g_z W Q_z) (Q through the faces)
        dissipation = np.sum(q**2 / s.K)
        work = -(-2.0 * tri.length * face[0] + 0.5 * tri.width * face[1])
        assert dissipation == pytest.approx(work, rel=1e-9)
        results.append((face, np.sort(np.abs(q))))
    # the same physical pores, with other images and shifts: the same fluxes
    assert np.any(translated(tri0, tri0.length / 3, -tri0.width / 4).shifts != tri0.shifts)
    assert np.allclose(results[0][0], results[1][0], rtol=1e-9)
    assert np.allclose(results[0][1], results[1][1], rtol=1e-7, atol=1e-9 * results[0][1].max())


def test_mean_gradient_with_drained_plates_is_periodic_part():
    """With p = 0 on both plates (periodic part) and a gradient along x, the flow is
    along x only on average: no net flux through the plates."""
    s = solver(boundary={"top": ("pressure", 0.0), "bottom": ("pressure", 0.0),
                         "mean_gradient": (-1.0, 0.0)})
    p = s.solve(np.zeros(s.geom.n_pores))
    face = s.periodic_flux(p)
    q_top, q_bot = s.plate_flux(p, "top"), s.plate_flux(p, "bottom")
    assert face[0] > 0
    assert abs(q_top + q_bot) <= 1e-10 * face[0]
    assert abs(q_top) < 0.05 * face[0]


# -- 5. factorisations -----------------------------------------------------------------------


def test_nested_dissection_ordering():
    s = solver()
    a = s.matrix[s.free][:, s.free].tocsc()
    coo = a.tocoo()
    off = coo.row != coo.col
    cen = s.tri.vertex_positions().mean(axis=1)[s.free]
    perm = nested_dissection(coo.row[off], coo.col[off], cen, leaf=32)
    assert np.array_equal(np.sort(perm), np.arange(a.shape[0]))
    ap = a[perm][:, perm].tocsc()
    nd = spla.splu(ap, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    natural = spla.splu(a, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                        options={"SymmetricMode": True})
    assert nd.L.nnz + nd.U.nnz < 0.5 * (natural.L.nnz + natural.U.nnz)


@pytest.mark.skipif(not metis_available(), reason="pymetis not importable")
def test_metis_ordering_fills_less_and_agrees():
    s = solver(method="splu", ordering="geometric")
    a = s.matrix[s.free][:, s.free].tocsc()
    coo = a.tocoo()
    off = coo.row != coo.col
    perm = metis_ordering(coo.row[off], coo.col[off], a.shape[0])
    assert np.array_equal(np.sort(perm), np.arange(a.shape[0]))
    assert np.array_equal(perm, metis_ordering(coo.row[off], coo.col[off], a.shape[0]))
    m = solver(method="splu", ordering="metis")
    assert m.ordering == "metis" and s.ordering == "geometric"
    fill = {o.ordering: o._solve.factor.L.nnz for o in (s, m)}
    assert fill["metis"] < fill["geometric"]
    vdot = np.random.default_rng(5).normal(size=s.geom.n_pores)
    pm, ps = m.solve(vdot), s.solve(vdot)
    assert np.abs(pm - ps).max() < 1e-11 * np.abs(ps).max()  # round-off
    with pytest.raises(ValueError):
        solver(ordering="amd")


@pytest.mark.skipif(not cholmod_available(), reason="cholespy (CHOLMOD) not importable")
def test_cholmod_and_splu_agree():
    rng = np.random.default_rng(4)
    a, b = solver(method="splu"), solver(method="cholmod")
    vdot = rng.normal(size=a.geom.n_pores)
    assert np.allclose(a.solve(vdot), b.solve(vdot), rtol=1e-9, atol=0)


def test_auto_method(monkeypatch):
    s = solver()
    assert len(s.free) < ps.AUTO_CG_PORES
    assert s.method == ("cholmod" if cholmod_available() else "splu")
    assert s.preconditioner is None and s.ordering is not None
    assert solver(method="direct").method == s.method
    # from CHOLMOD_MAX_PORES free pores on, the direct path is SuperLU's
    monkeypatch.setattr(ps, "CHOLMOD_MAX_PORES", len(s.free))
    assert solver().method == solver(method="direct").method == "splu"
    with pytest.raises(ValueError):
        solver(method="umfpack")
    # from AUTO_CG_PORES free pores on, "auto" is CG with the automatic preconditioner
    monkeypatch.setattr(ps, "AUTO_CG_PORES", len(s.free))
    c = solver()
    assert c.method == "cg" and c.ordering is None
    assert c.preconditioner == (ps.AUTO_PRECONDITIONER if amg_available() else "ic0")
    with pytest.raises(ValueError):
        solver(method="cg", preconditioner="ilu")
    with pytest.raises(ValueError):
        solver(method="cg", rtol=0.0)


# -- 6. conjugate gradients ------------------------------------------------------------------

PRECONDITIONERS = [pytest.param("amg", marks=pytest.mark.skipif(
    not amg_available(), reason="pyamg not importable")), "ic0", "jacobi"]
FORCE_ACCURACY = 1e-6  # relative error of the fluid forces G p the default rtol must give


def sheared_velocities(tri, rng, noise=0.3):
    """Vertex velocities [n + m, 3] of a simple shear v_x = γ̇ (y − H/2) (plates at ∓V/2)
    plus random sphere velocities of `noise` V: the right-hand side of a sheared state."""
    n = tri.n_spheres
    v = np.zeros((len(tri.points), 3))
    v[:, 0] = tri.points[:, 1] / tri.height - 0.5  # V = 1 m/s
    v[:n] += noise * rng.normal(size=(n, 3))
    return v


def force_error(g, p, p_ref):
    """‖G (p − p_ref)‖₂ / ‖G p_ref‖₂ over all vertices (spheres and plate points)."""
    return float(np.linalg.norm(g @ (p - p_ref)) / np.linalg.norm(g @ p_ref))


@pytest.mark.parametrize("pre", PRECONDITIONERS)
def test_cg_agrees_with_the_direct_solve_to_the_force_accuracy(pre):
    tri, geom, _ = triangulated("compacted")
    direct = solver()
    cg = solver(method="cg", preconditioner=pre)
    assert cg.method == "cg" and cg.preconditioner == pre and cg.setup_seconds >= 0
    g = fluid_force_matrix(tri, geom)
    e = volume_rate_matrix(tri)
    rng = np.random.default_rng(7)
    for _ in range(3):
        vdot = e @ sheared_velocities(tri, rng).ravel()
        p_ref, p = direct.solve(vdot), cg.solve(vdot)
        assert 0 < cg.last_iterations and cg.last_error <= ps.DEFAULT_RTOL[pre]
        err = force_error(g, p, p_ref)
        print(f"{pre}: {cg.last_iterations} iterations, force error {err:.2e}")
        assert err < FORCE_ACCURACY
        # the balance holds to the tolerance (the direct one to round-off)
        scale = np.abs(vdot).max()
        assert np.abs(balance_residual(cg, p, vdot)).max() < 1e-5 * scale
    # the tolerance is what gives the accuracy: a loose one does not
    loose = solver(method="cg", preconditioner=pre, rtol=1e-2)
    assert force_error(g, loose.solve(vdot), p_ref) > 10 * FORCE_ACCURACY
    # a per-call tolerance overrides the solver's
    p_tight = cg.solve(vdot, rtol=1e-11)
    assert cg.last_error <= 1e-11
    assert force_error(g, p_tight, p_ref) < 1e-9


def smooth_sequence(tri, steps=8, dt=0.02, seed=3):
    """Volume rates [steps, t] of velocities that drift smoothly in time (a sheared state
    plus a quadratic drift and a little noise, like successive DEM steps)."""
    rng = np.random.default_rng(seed)
    e = volume_rate_matrix(tri)
    v0, v1, v2 = (sheared_velocities(tri, rng) for _ in range(3))
    out = []
    for k in range(steps):
        t = k * dt
        v = v0 + t * v1 + t * t * v2 + 1e-6 * rng.normal(size=v0.shape)
        out.append(e @ v.ravel())
    return np.array(out)


@pytest.mark.parametrize("pre", PRECONDITIONERS)
def test_warm_start_reduces_iterations(pre):
    tri, geom, _ = triangulated("compacted")
    direct, cg = solver(), solver(method="cg", preconditioner=pre)
    g = fluid_force_matrix(tri, geom)
    rates = smooth_sequence(tri)
    history = np.zeros((0, geom.n_pores))
    its = {"zero": [], "last": [], "extrapolated": []}
    for k, vdot in enumerate(rates):
        cg.solve(vdot)
        its["zero"].append(cg.last_iterations)
        if k:
            cg.solve(vdot, guess=history[-1])
            its["last"].append(cg.last_iterations)
        p = cg.solve(vdot, guess=extrapolate(history))
        its["extrapolated"].append(cg.last_iterations)
        assert force_error(g, p, direct.solve(vdot)) < FORCE_ACCURACY
        history = np.concatenate([history[-2:], p[None]])
    print(pre, its)
    zero, last, ext = (np.array(its[k]) for k in ("zero", "last", "extrapolated"))
    # extrapolate: nothing → zero, one → the last solution; then better and better guesses
    assert ext[0] == zero[0] and ext[1] == last[0]
    assert np.all(last < zero[1:])
    assert np.all(ext[3:] < last[2:])
    # (measured: 0.4 of the iterations from zero with amg, 0.5 with ic0 and jacobi, whose
    # slow smooth modes are most of what the extrapolation leaves)
    assert ext[3:].mean() < 0.6 * zero[3:].mean()
    # the exact solution as the guess: no iteration at all
    cg.solve(rates[-1], guess=direct.solve(rates[-1]))
    assert cg.last_iterations == 0


def test_extrapolate():
    t = np.arange(4.0)
    h = np.stack([1.0 + 2 * t + 0.5 * t**2, -t**2]).T  # two "pores", quadratic in time
    assert extrapolate(np.zeros((0, 2))) is None
    assert np.array_equal(extrapolate(h[:1]), h[0])
    assert np.allclose(extrapolate(h[:2]), 2 * h[1] - h[0])
    assert np.allclose(extrapolate(h[:3]), h[3])  # exact for a quadratic
    # four solutions: the last three are used
    assert np.allclose(extrapolate(h), [1.0 + 2 * 4 + 0.5 * 16, -16.0])
    with pytest.raises(ValueError):
        extrapolate(np.zeros(3))


BOUNDARIES = [
    {"top": ("pressure", 3.0), "bottom": ("no_flux", None)},
    {"top": ("pressure", 1.0), "bottom": ("pressure", 0.0)},
    {"top": ("dirichlet", 0.0), "bottom": ("pressure", -2.0)},
    {"top": ("pressure", 0.0), "mean_gradient": (0.5, -2.0)},
    {"top": ("pressure", 0.0), "bottom": ("pressure", 0.0), "mean_gradient": (-1.0, 0.0)},
    {"mean_gradient": (-2.0, 0.5), "reference": 5.0},
]


@pytest.mark.parametrize("boundary", BOUNDARIES, ids=range(len(BOUNDARIES)))
def test_cg_boundary_conditions_agree_with_the_direct_solve(boundary):
    """The same boundary terms on the CG path: the default tolerance gives the force
    accuracy, a tight one the direct solve's pressures and fluxes."""
    tri, geom, _ = triangulated("compacted")
    direct = solver(boundary=boundary)
    cg = solver(boundary=boundary, method="cg")
    tight = solver(boundary=boundary, method="cg", rtol=1e-11)
    g = fluid_force_matrix(tri, geom)
    rng = np.random.default_rng(1)
    vdot = volume_rate_matrix(tri) @ sheared_velocities(tri, rng).ravel()
    if "reference" in boundary:
        vdot -= vdot.mean()  # a closed cell
    p_ref = direct.solve(vdot)
    assert force_error(g, cg.solve(vdot), p_ref) < FORCE_ACCURACY
    q_scale = np.abs(direct.fluxes(p_ref)).max()  # also for the flow of the plates alone
    for rates in (vdot, np.zeros(geom.n_pores)):  # with flow, then imposed pressures alone
        p_ref, p = direct.solve(rates), tight.solve(rates)
        assert np.abs(p - p_ref).max() < 1e-8 * np.abs(p_ref).max()
        if "reference" not in boundary:  # (else the gauge pore, shifted to the reference)
            assert np.array_equal(p[cg.dirichlet], p_ref[cg.dirichlet])
        assert np.allclose(tight.fluxes(p), direct.fluxes(p_ref), rtol=0, atol=1e-8 * q_scale)
        assert np.allclose(tight.periodic_flux(p), direct.periodic_flux(p_ref), rtol=1e-8,
                           atol=1e-8 * q_scale)
        if "reference" in boundary:
            assert np.dot(geom.volume, p) / geom.volume.sum() == pytest.approx(5.0, rel=1e-12)
        else:
            for plate in ("top", "bottom"):
                f_ref = direct.plate_flux(p_ref, plate, rates)
                assert tight.plate_flux(p, plate, rates) == pytest.approx(
                    f_ref, rel=1e-8, abs=1e-8 * q_scale)
        # a warm start from the answer (in the caller's frame, any reference level) is done
        tight.solve(rates, guess=p)
        assert tight.last_iterations == 0


def test_cg_singular_systems_raise_clear_errors():
    with pytest.raises(ValueError, match="singular"):
        solver(boundary={"top": ("no_flux", None), "bottom": ("no_flux", None)}, method="cg")
    with pytest.raises(ValueError, match="singular"):
        solver(boundary={"mean_gradient": (1.0, 0.0)}, method="cg")
    s = solver(boundary={"reference": 0.0}, method="cg")
    with pytest.raises(ValueError, match="sum to 0"):
        s.solve(np.ones(s.geom.n_pores))
    # zero conductances cutting a group of pores off the drained plate
    tri, geom, _ = triangulated("compacted")
    k = conductances(geom, ETA)
    kb = pore_geometry(tri).boundary_conductance_factor() / ETA
    cen = tri.vertex_positions().mean(axis=1)
    low = cen[:, 1] < 0.3 * tri.height
    cut = low[geom.throat_i] != low[geom.throat_j]
    k_cut = np.where(cut, 0.0, k)
    boundary = {"top": ("pressure", 0.0), "bottom": ("no_flux", None)}
    with pytest.raises(ValueError, match="singular.*connected to no imposed pressure"):
        PressureSolver(tri, geom, k_cut, boundary, method="cg", K_boundary=kb)
    # with a pressure on the bottom plate too, both groups are anchored: fine
    both = {"top": ("pressure", 0.0), "bottom": ("pressure", 1.0)}
    s = PressureSolver(tri, geom, k_cut, both, method="cg", K_boundary=kb)
    p = s.solve(np.zeros(geom.n_pores))
    assert np.allclose(p[low], 1.0) and np.allclose(p[~low], 0.0)
    # a tolerance out of reach within maxiter: ConvergenceError, not a silent answer
    s = solver(method="cg", preconditioner="jacobi", maxiter=3)
    with pytest.raises(ConvergenceError, match="did not converge in 3"):
        s.solve(np.random.default_rng(0).normal(size=s.geom.n_pores))


@pytest.mark.parametrize("pre", PRECONDITIONERS)
def test_preconditioners_are_symmetric_positive_definite(pre):
    """CG needs an SPD preconditioner: uᵀ M v = vᵀ M u and uᵀ M u > 0."""
    s = solver(method="cg", preconditioner=pre)
    cg = s._cg
    rng = np.random.default_rng(2)
    u, v = rng.normal(size=(2, cg.a.shape[0]))
    mu, mv = np.empty_like(u), np.empty_like(v)
    cg._apply(u, mu)
    cg._apply(v, mv)
    assert abs(u @ mv - v @ mu) <= 1e-10 * np.sqrt((u @ mu) * (v @ mv))
    assert u @ mu > 0 and v @ mv > 0
    if pre == "amg":  # the own V-cycle is pyamg's, operation for operation
        assert len(cg.hierarchy.levels) > 2
        assert np.array_equal(mu, cg.hierarchy.aspreconditioner(cycle="V").matvec(u))


def test_incomplete_cholesky():
    """IC(0): L Lᵀ equals A on A's pattern; with no fill possible (a tridiagonal matrix)
    it is the exact Cholesky factor, and CG converges in one iteration."""
    s = solver(method="cg", preconditioner="ic0")
    a = s._cg.a
    lp, li, lv = kp.ic0_factor(a.indptr.astype(np.int64), a.indices.astype(np.int64), a.data)
    assert lp[0] == 0
    low = sp.csr_matrix((lv, li, lp), shape=a.shape)
    llt = (low @ low.T).tocsr()
    pattern = a.copy()
    pattern.data[:] = 1.0
    diff = (llt - a).multiply(pattern)
    assert np.abs(diff.data).max() <= 1e-12 * np.abs(a.data).max()
    assert np.allclose(np.sort(low.indices[low.indptr[1:] - 1]), np.arange(a.shape[0]))
    n = 50
    tri = sp.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tocsr()
    cg = ConjugateGradients(tri, "ic0", rtol=1e-12)
    b = np.random.default_rng(0).normal(size=n)
    x = cg.solve(b)
    assert cg.last_iterations == 1
    assert np.allclose(tri @ x, b, atol=1e-10 * np.abs(b).max())
    # not positive definite (an anchored but indefinite matrix): refused
    with pytest.raises(ValueError, match="incomplete Cholesky"):
        ConjugateGradients(sp.csr_matrix(np.array([[1.0, -3.0], [-3.0, 4.0]])), "ic0")


# -- 7. V3: permeability ---------------------------------------------------------------------


@pytest.mark.parametrize("jitter", [0.0, 1e-4])
def test_simple_cubic_lattice_permeability(jitter):
    """Simple cubic lattice of touching spheres (φ = π/6) between drained plates on its
    symmetry planes: Zick & Homsy (1982), drag K* = 42.14, i.e. k = 2 a² / (9 φ K*).
    Exact (co-spherical vertices: flat bi-pyramids) and slightly jittered (generic)."""
    h = 0.05
    grid = np.stack(np.meshgrid(np.arange(5), np.arange(6), np.arange(5), indexing="ij"), -1)
    x = (grid.reshape(-1, 3) + 0.5) * h
    x += np.random.default_rng(1).uniform(-jitter, jitter, x.shape) * h
    radius = np.full(len(x), 0.5 * h)
    cell = (5 * h, 5 * h, 6 * h)
    tri = triangulate(x, radius, *cell)
    g = pore_geometry(tri)
    assert (g.floored["flat_bipyramid"] > 0) == (jitter == 0)
    s = PressureSolver(tri, g, conductances(g, ETA),
                       {"top": ("pressure", 1.0), "bottom": ("pressure", 0.0)})
    q = s.plate_flux(s.solve(np.zeros(g.n_pores)), "bottom")
    k = q * ETA * cell[2] / (cell[0] * cell[1])
    a = 0.5 * h
    k_zh = 2 * a**2 / (9 * (math.pi / 6) * 42.14)
    print(f"simple cubic (jitter {jitter}): K / K_ZickHomsy = {k / k_zh:.3f}")
    assert 0.95 < k / k_zh < 1.05


def test_v3_permeability_compacted_packing():
    """docs/validation.md V3 on the small compacted packing (N = 300, φ ≈ 0.57)."""
    r = permeabilities(*compacted_sample())
    print("V3 N=300: " + ", ".join(f"{k} {v:.3f}" for k, v in r.items()))
    assert 1 / 1.5 < r["y"] < 1.5
    # along the plates the looser layers next to them carry more (reported, wider bound)
    assert 1 / 2 < r["x"] < 2 and 1 / 2 < r["z"] < 2
    # in the bulk the network is about isotropic
    assert 0.75 < r["bulk_ratio"] < 1.33


@pytest.mark.validation
@pytest.mark.parametrize("path", cached_packings() or ["none"])
def test_v3_permeability_cached_packings(path):
    if path == "none":
        pytest.skip("no cached packings in results/bench/packings")
    r = permeabilities(*load_packing(path))
    print(f"V3 {path}: " + ", ".join(f"{k} {v:.3f}" for k, v in r.items()))
    assert 1 / 1.5 < r["y"] < 1.5
    assert 1 / 2 < r["x"] < 2 and 1 / 2 < r["z"] < 2
    assert 0.75 < r["bulk_ratio"] < 1.33


# -- 8. the coupled simulation on the CG path ----------------------------------------------


def test_coupled_run_on_cg_matches_direct_and_resumes_bit_exact(monkeypatch, tmp_path):
    """PoreFlow with CG (method "auto" made to choose it): its drag rate and forces agree
    with the direct path's on the same state, and a resumed run (the warm-start history is checkpointed)
    repeats the uninterrupted one bit for bit."""
    from suspsim import packings, runner
    from suspsim.physics.pore_flow import PoreFlow
    from suspsim.spec import resolve
    from suspsim.testing import small_run_config

    hydro = {"rolling": False, "twist": False, "pore_pressure": True,
             "permeability_factor": 100.0}
    cfg = resolve(small_run_config(n_particles=200, strain=0.03, viscous_number=0.2,
                                   hydrodynamics=hydro))
    pk = packings.prepare(cfg, tmp_path)
    direct = runner.ShearRun(cfg, pk)
    monkeypatch.setattr(ps, "AUTO_CG_PORES", 0)
    cg = runner.ShearRun(cfg, pk)
    pd = next(t for t in direct.sim.terms if isinstance(t, PoreFlow))
    pc = next(t for t in cg.sim.terms if isinstance(t, PoreFlow))
    assert pd.solver.method != "cg" and pc.solver.method == "cg"
    # the drag rate of the time step, from CG solves at the loose DRAG_RTOL
    assert pc._lambda == pytest.approx(pd._lambda, rel=1e-4)
    for run in (direct, cg):  # same state, same mesh: the first steps agree closely
        for _ in range(5):
            run.sim.step()
    assert np.linalg.norm(pc.forces - pd.forces) < FORCE_ACCURACY * np.linalg.norm(pd.forces)
    assert len(pc._history) == 3 and pc.solver.last_iterations < 20
    whole = runner.ShearRun(cfg, pk)
    whole.run()
    first = runner.ShearRun(cfg, pk)
    snaps = []
    first.run(checkpoint=lambda r: snaps.append(r.checkpoint()), checkpoint_every=0.0)
    assert len(snaps) > 2
    resumed = runner.ShearRun(cfg, pk)
    resumed.restore(snaps[len(snaps) // 2])
    resumed.run()
    for name in ("T_x", "T_y", "pore_pressure", "phi"):
        np.testing.assert_array_equal(resumed.recorder.arrays()[name],
                                      whole.recorder.arrays()[name], err_msg=name)
