"""DEM-PFV fluid forces on spheres and plates (docs/model.md §5, last bullets): uniform pressure,
momentum balance under a mean gradient and under a pressure drop between the plates,
action-reaction for any pressure field, and a facet-by-facet reference of the formula."""

from __future__ import annotations

import numpy as np
import pytest

from suspsim._kernels import pfv as kp
from suspsim.physics.pfv.coupling import (
    facet_weights,
    fluid_force_matrix,
    fluid_forces,
    force_weights,
    mean_gradient_forces,
    mean_pressure,
    plate_forces,
)
from suspsim.physics.pfv.geometry import conductances, volume_gradients, volume_rate_matrix
from suspsim.physics.pfv.solver import PressureSolver
from suspsim.physics.pfv.triangulation import BOTTOM_PLATE, SPHERE, TOP_PLATE

try:  # tests/ is not a package (pytest's default rootdir-relative imports)
    from test_pfv_geometry import SAMPLES, triangulated
except ImportError:  # pragma: no cover - if tests/ becomes a package
    from .test_pfv_geometry import SAMPLES, triangulated

ETA = 1e-3  # [Pa s]


def boundary_force(tri, g, p):
    """Σ_b p_i S_b n_out [3]: the plate pressure, n_out the fluid's outward normal."""
    sign = np.where(g.boundary_facet_plate == TOP_PLATE, 1.0, -1.0)
    return np.array([0.0, np.sum(sign * p[g.boundary_facet_pore] * g.boundary_facet_area), 0.0])


def plate_mean_pressure(g, p, code):
    """Area-weighted pressure of the pores on a plate's boundary facets."""
    m = g.boundary_facet_plate == code
    a = g.boundary_facet_area[m]
    return float(np.dot(a, p[g.boundary_facet_pore[m]]) / a.sum())


# -- 1. uniform pressure ------------------------------------------------------------------


@pytest.mark.parametrize("name", SAMPLES)
def test_kernels_apply_the_matrices(name):
    """The engine's matrix-free V̇ = E ẋ and G p (_kernels.pfv) equal the sparse products."""
    tri, g, _ = triangulated(name)
    rng = np.random.default_rng(7)
    xdot = rng.normal(size=(len(tri.points), 3))
    p = rng.normal(size=g.n_pores)
    rates = np.empty(g.n_pores)
    kp.volume_rates(tri.tets, volume_gradients(tri), xdot, rates)
    expect = volume_rate_matrix(tri) @ xdot.ravel()
    assert np.abs(rates - expect).max() <= 1e-12 * np.abs(expect).max()
    forces = np.empty((len(tri.points), 3))
    weights, load = force_weights(g)
    kp.fluid_forces(g.throat_i, g.throat_j, g.facet_vertices, weights, g.boundary_facet_pore,
                    g.boundary_facet_vertices, load, p, forces)
    expect = (fluid_force_matrix(tri, g) @ p).reshape(-1, 3)
    assert np.abs(forces - expect).max() <= 1e-12 * np.abs(expect).max()


@pytest.mark.parametrize("name", SAMPLES)
def test_uniform_pressure_loads_only_the_plates(name):
    tri, g, _ = triangulated(name)
    p0 = 3.7e3  # [Pa]
    lw = tri.length * tri.width
    f = (fluid_force_matrix(tri, g) @ np.full(g.n_pores, p0)).reshape(-1, 3)
    n = tri.n_spheres
    assert np.abs(f[:n]).max() <= 1e-12 * p0 * lw
    bottom, top = plate_forces(f, tri)
    # the plates' boundary facets tile them: the fluid pushes each plate outwards with p L W
    np.testing.assert_allclose(bottom, [0.0, -p0 * lw, 0.0], rtol=0, atol=1e-12 * p0 * lw)
    np.testing.assert_allclose(top, [0.0, p0 * lw, 0.0], rtol=0, atol=1e-12 * p0 * lw)


# -- 2. mean gradient: the solids carry the gradient's force on the whole box ---------------


@pytest.mark.parametrize("name", SAMPLES)
@pytest.mark.parametrize("axis", ["x", "z"])
def test_mean_gradient_momentum_balance(name, axis):
    tri, g, _ = triangulated(name)
    L, W, H = tri.length, tri.width, tri.height
    grad = (-250.0, 0.0) if axis == "x" else (0.0, -250.0)  # [Pa/m]
    s = PressureSolver(tri, g, conductances(g, ETA),
                       {"mean_gradient": grad, "reference": 0.0})
    p = s.solve(np.zeros(g.n_pores))
    f = fluid_forces(tri, g, p, grad)
    expected = -np.array([grad[0], 0.0, grad[1]]) * L * W * H
    scale = abs(min(grad)) * L * W * H
    np.testing.assert_allclose(f.sum(axis=0), expected, rtol=0, atol=1e-9 * scale)
    # the spheres take nearly all of it; the plates only their wetted share (a few %)
    c = 0 if axis == "x" else 2
    sphere_share = f[:tri.n_spheres, c].sum() / expected[c]
    assert 0.85 < sphere_share < 1.0, sphere_share
    bottom, top = plate_forces(f, tri)
    assert bottom[c] * expected[c] > 0 and top[c] * expected[c] > 0  # drag along the flow

    # without the exact plate window the jumps alone still give the flow component, but
    # the two plates' jagged windows leave a spurious y force (see mean_gradient_forces)
    f_raw = (fluid_force_matrix(tri, g) @ p).reshape(-1, 3) + mean_gradient_forces(
        tri, g, grad, plate_window=False)
    np.testing.assert_allclose(f_raw.sum(axis=0)[[0, 2]], expected[[0, 2]], rtol=0,
                               atol=1e-9 * scale)


# -- 3. pressure drop between the plates -----------------------------------------------------


@pytest.mark.parametrize("name", SAMPLES)
def test_pressure_drop_momentum_balance(name):
    """Top reservoir at ΔP, bottom at 0. Exact: the forces on spheres + plates sum to zero
    (the pressure field is periodic), and the spheres with the plates' drag share carry
    −(p̄_top − p̄_bottom) L W, p̄ the area-weighted pressure of the pores on each plate.
    Physical: the spheres take nearly all of ΔP L W downwards (flow along −y)."""
    tri, g, _ = triangulated(name)
    lw = tri.length * tri.width
    dp = 1.0e3
    s = PressureSolver(tri, g, conductances(g, ETA),
                       {"top": ("pressure", dp), "bottom": ("pressure", 0.0)})
    p = s.solve(np.zeros(g.n_pores))
    f = fluid_forces(tri, g, p)
    np.testing.assert_allclose(f.sum(axis=0), 0.0, rtol=0, atol=1e-12 * dp * lw)

    drag = (fluid_force_matrix(tri, g, plate_pressure=False) @ p).reshape(-1, 3)
    p_top = plate_mean_pressure(g, p, TOP_PLATE)
    p_bot = plate_mean_pressure(g, p, BOTTOM_PLATE)
    np.testing.assert_allclose(drag.sum(axis=0), [0.0, -(p_top - p_bot) * lw, 0.0],
                               rtol=0, atol=1e-12 * dp * lw)
    bottom, top = plate_forces(f, tri)
    sphere_y = f[:tri.n_spheres, 1].sum()
    assert 0.9 * dp * lw < -sphere_y < dp * lw
    assert 0.9 * dp * lw < top[1] < dp * lw  # pushed up by nearly ΔP L W
    assert -0.05 * dp * lw < bottom[1] < 0.0  # pushed down by the small p̄_bottom


# -- 4. action-reaction for any pressure field ----------------------------------------------


@pytest.mark.parametrize("name", SAMPLES)
def test_action_reaction_any_pressure(name):
    """Σ_v w_v,f = S_f on every facet, so Σ_k F_k (drag and cross-sections) is
    Σ_f (p_i − p_j) S_f n_ij = −Σ_b p_i S_b n_out (divergence theorem on every closed
    tetrahedron); with the plate pressure the total vanishes for any periodic p."""
    tri, g, _ = triangulated(name)
    np.testing.assert_allclose(facet_weights(g).sum(axis=1), g.facet_area, rtol=1e-12)
    rng = np.random.default_rng(4)
    p = rng.normal(0.0, 1.0e3, g.n_pores)
    scale = 1.0e3 * tri.length * tri.width
    drag = (fluid_force_matrix(tri, g, plate_pressure=False) @ p).reshape(-1, 3)
    np.testing.assert_allclose(drag.sum(axis=0), -boundary_force(tri, g, p), rtol=0,
                               atol=1e-11 * scale)
    total = (fluid_force_matrix(tri, g) @ p).reshape(-1, 3)
    np.testing.assert_allclose(total.sum(axis=0), 0.0, rtol=0, atol=1e-11 * scale)
    # the plate pressure sits on plate points only, along y
    extra = total - drag
    assert np.all(extra[tri.plate == SPHERE] == 0) and np.all(extra[:, [0, 2]] == 0)


# -- 5. facet-by-facet reference of the formula ---------------------------------------------


def test_matches_facet_loop_reference():
    """F_k = Σ_f (p_i − p_j)(A_k + S_ij S_k/S^solid) n_ij, written as a plain loop (the rsa
    sample has no floored fluid area, where G uses S_f − Σ A_v instead of S_ij)."""
    tri, g, _ = triangulated("rsa")
    assert g.floored["fluid_area"] == 0
    rng = np.random.default_rng(5)
    p = rng.normal(0.0, 1.0, g.n_pores)
    grad = (30.0, -20.0)
    ref = np.zeros((len(tri.points), 3))
    for f in range(g.n_throats):
        i, j = g.throat_i[f], g.throat_j[f]
        jump = grad[0] * g.throat_shift[f, 0] * tri.length + grad[1] * g.throat_shift[f, 1] * (
            tri.width)
        s_solid = g.solid_wetted[f].sum()
        for slot in range(3):
            k = g.facet_vertices[f, slot]
            share = g.solid_wetted[f, slot] / s_solid if s_solid > 0 else 1.0 / 3.0
            w = g.solid_area[f, slot] + g.fluid_area[f] * share
            ref[k] += (p[i] - p[j] - jump) * w * g.facet_normal[f]
    for b in range(len(g.boundary_facet_pore)):
        sign = 1.0 if g.boundary_facet_plate[b] == TOP_PLATE else -1.0
        for k in g.boundary_facet_vertices[b]:
            ref[k, 1] += sign * p[g.boundary_facet_pore[b]] * g.boundary_facet_area[b] / 3.0
    got = fluid_forces(tri, g, p, grad) - mean_gradient_forces(tri, g, grad) + (
        mean_gradient_forces(tri, g, grad, plate_window=False))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


# -- small helpers ----------------------------------------------------------------------------


def test_mean_pressure_and_plate_forces_shapes():
    tri, g, _ = triangulated("rsa")
    assert mean_pressure(np.full(g.n_pores, 2.5), g) == pytest.approx(2.5, rel=1e-14)
    p = np.zeros(g.n_pores)
    p[0] = 1.0
    assert mean_pressure(p, g) == pytest.approx(g.fluid_volume[0] / g.fluid_volume.sum())
    f = np.zeros((len(tri.points), 3))
    f[tri.plate == TOP_PLATE] = [0.0, 1.0, 0.0]
    bottom, top = plate_forces(f.ravel(), tri)  # flattened rows are accepted
    assert np.all(bottom == 0) and top[1] == np.count_nonzero(tri.plate == TOP_PLATE)
    with pytest.raises(ValueError, match="one row per vertex"):
        plate_forces(f[:-1], tri)
