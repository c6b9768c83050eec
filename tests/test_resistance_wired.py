"""The correction pair law as the engine runs it (hydrodynamics.resistance, docs/model.md
§4.2): the running kernel's coefficients are resistance.py's, its forces are the reference
block law's, pairs balance, dissipate and get nothing for rigid motions, the implicit
solve's dashpot matrix is the explicit kernel's, and backward Euler conserves momentum."""

import math

import numpy as np
import pytest
from test_implicit import (
    assert_dissipates_and_keeps_momentum,
    dashpot_matrix,
    separated_cluster,
)

from suspsim._kernels import dashpots as kd
from suspsim._kernels import lubrication as kl
from suspsim._kernels import resistance as rs
from suspsim.config import ConfigError, Material, RunConfig
from suspsim.engine import PlateControl, Simulation
from suspsim.integrators import IntegratorParams, make_integrator
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.lubrication import PAIR_LAWS, Lubrication, LubricationParams
from suspsim.state import State
from suspsim.testing import two_spheres

LAW = ContactLaw.from_material(Material(roughness=0.01, roughness_mode="threshold"))
ETA = 98.0  # [Pa s]
SKIN = 0.005  # Verlet skin [m]
STEPS = {"reduced_radius": rs.LEADING, "logarithmic": rs.LOGS, "full": rs.CONSTANTS}
JOIN, CUT = 0.5, 1.0  # the engine's join, as documented


def params(resistance, eta=ETA, **kw):
    kw = {"pairs": "cutoff", "cutoff": 1.5, **kw}
    return LubricationParams(viscosity=eta, resistance=resistance, **kw)


def reference(h, ai, aj, resistance):
    """(ν_n, K11, K12, K22, k_t) from resistance.py's array functions; steps (a) and (b)
    keep the leading law's twist."""
    step = STEPS[resistance]
    kn = rs.squeeze_coefficient(h, ai, aj, ETA, step, JOIN, CUT)
    k11, k12, k22 = rs.shear_rolling_coefficients(h, ai, aj, ETA, step, JOIN, CUT)
    if step == rs.CONSTANTS:
        kt = rs.twist_coefficient(h, ai, aj, ETA, step, JOIN, CUT)
    else:
        kt = kl.twist_coefficient(ETA, 0.5 * (ai + aj), h)
    return kn, k11, k12, k22, kt


def one_call(s, prm, table=None, dt=1e-6, f_normal=None):
    """One kernel evaluation on pair (0, 1): force, torque [2, 3], f_normal [1]."""
    force, torque = np.zeros((2, 3)), np.zeros((2, 3))
    f_normal = np.zeros(1) if f_normal is None else f_normal
    args = (s.x, s.v, s.omega, s.radius, np.array([0]), np.array([1]), f_normal,
            np.zeros((1, 2, 3)), s.length, s.width, prm, dt, force, torque)
    kl.lubrication(*args) if table is None else kl.lubrication(*args, table)
    return force, torque, f_normal


def moving_pair(ai, aj, h, rng):
    s = two_spheres(ai, aj, gap=h, normal=rng.normal(size=3))
    s.v[:] = rng.normal(0, 0.01, (2, 3))
    s.omega[:] = rng.normal(0, 1.0, (2, 3))
    return s


@pytest.mark.parametrize("resistance", list(STEPS))
@pytest.mark.parametrize("ratio", [1.0, 2.0, 0.5])
@pytest.mark.parametrize("xi", [0.02, 0.1, 0.3, 0.7])
def test_running_kernel_takes_resistance_coefficients(resistance, ratio, xi):
    """The table of the running kernel (claimed normal element: width 10) holds c_s = s K11,
    β = K12/K11, c_r = K22 − K12²/K11, c_t and c_n of the Maxwell element with resistance.py's
    squeeze as its dashpot; the normal force of one step from F = 0 is k vn dt/(1 + k dt/ν)."""
    ai = 0.02
    aj = ratio * ai
    a = 0.5 * (ai + aj)
    h = xi * a
    s = moving_pair(ai, aj, h, np.random.default_rng(1))
    prm = params(resistance).kernel(LAW)
    table = np.zeros((1, 10))
    dt = 1e-6
    _, _, f_normal = one_call(s, prm, table, dt)
    nu, k11, k12, k22, kt = reference(h, ai, aj, resistance)
    d = np.linalg.norm(s.x[1] - s.x[0])
    n = (s.x[1] - s.x[0]) / d
    sc = (ai + aj) / d
    rel = 1e-12
    assert table[0, 4] == pytest.approx(sc * k11, rel=rel)
    assert table[0, kd.ARM] == pytest.approx(k12 / k11, rel=rel, abs=1e-15 * a)
    assert table[0, 5] == pytest.approx(k22 - k12**2 / k11, rel=1e-9)
    assert table[0, 6] == pytest.approx(kt, rel=rel)
    kn = LAW.stiffness * 2 * ai * aj / (ai + aj)
    vn = (s.v[1] - s.v[0]) @ n
    assert f_normal[0] == pytest.approx(kn * vn * dt / (1 + kn * dt / nu), rel=rel)
    assert table[0, kd.NORMAL] == pytest.approx(0.5 * kn * dt / (1 + kn * dt / nu), rel=rel)
    if ratio == 1.0:
        assert abs(table[0, kd.ARM]) < 1e-12 * a  # no coupling for equal spheres
    else:
        assert abs(table[0, kd.ARM]) > 1e-3 * a


@pytest.mark.parametrize("resistance", list(STEPS))
def test_kernel_forces_are_the_reference_block_law(resistance):
    """Dashpots only (normal force off): the kernel's forces and torques are
    resistance.pair_forces with the reference coefficients (the coupling K12 included)."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        ai = 0.02
        aj = ai * rng.choice([1.0, 2.0, 0.5, 1.7])
        a = 0.5 * (ai + aj)
        h = a * rng.uniform(0.01, 0.95)
        s = moving_pair(ai, aj, h, rng)
        force, torque, _ = one_call(s, params(resistance, normal=False).kernel(LAW))
        _, k11, k12, k22, kt = reference(h, ai, aj, resistance)
        d = np.linalg.norm(s.x[1] - s.x[0])
        n = (s.x[1] - s.x[0]) / d
        fi, ti, tj = rs.pair_forces(n, d, ai, aj, s.v[1] - s.v[0], s.omega[0], s.omega[1],
                                    0.0, k11, k12, k22, kt)
        scale = np.abs(fi).max()
        np.testing.assert_allclose(force[0], fi, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(force[1], -fi, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(torque[0], ti, rtol=0, atol=1e-10 * scale * a)
        np.testing.assert_allclose(torque[1], tj, rtol=0, atol=1e-10 * scale * a)


def pair_matrix(s, prm):
    """D [12, 12] of the kernel's dashpots (normal force off) for pair (0, 1), column by
    column from unit velocities: force and torque are −D u."""
    dash = prm._replace(normal=False)
    out = np.zeros((12, 12))
    for col in range(12):
        v, w = np.zeros((2, 3)), np.zeros((2, 3))
        (v if col % 6 < 3 else w)[col // 6, col % 3] = 1.0
        s2 = State.from_spheres(s.x, s.radius, 2500.0, s.length, s.width, 1.0)
        s2.v[:], s2.omega[:] = v, w
        force, torque, _ = one_call(s2, dash)
        out[:, col] = -np.concatenate((force, torque), axis=1).ravel()
    return out


@pytest.mark.parametrize("deflected", [False, True])
@pytest.mark.parametrize("ratio", [1.0, 2.0])
@pytest.mark.parametrize("xi", [0.02, 0.3, 0.5, 0.6, 0.8, 0.95, 1.0, 1.05])
def test_leading_cut_is_the_leading_law_times_the_window(xi, ratio, deflected):
    """resistance = 'leading_cut': every coefficient of the leading law times the steps'
    window w(h_e/a) (1 up to 0.5, 1 − 3t² + 2t³ to 0 at 1), the Maxwell dashpot ν_n times w
    at the gap it is evaluated at (h − F/k_n when deflected): the same table and normal
    force as the leading law up to ξ = 0.5, nothing from h = a on."""
    ai = 0.02
    aj = ratio * ai
    a = 0.5 * (ai + aj)
    h = xi * a
    kn = LAW.stiffness * 2 * ai * aj / (ai + aj)
    f0 = -0.2 * h * kn if deflected else 0.0  # a compressed film: h − F/k_n = 1.2 h
    dt = 1e-6
    got = {}
    for law in ("leading", "leading_cut"):
        s = moving_pair(ai, aj, h, np.random.default_rng(10))
        table = np.zeros((1, 8))
        prm = params(law, deflected_gap=deflected).kernel(LAW)
        _, _, f_normal = one_call(s, prm, table, dt, f_normal=np.array([f0]))
        got[law] = (table[0], f_normal[0])
    t = (xi - JOIN) / (CUT - JOIN)
    w = 1.0 if xi <= JOIN else (0.0 if xi >= CUT else 1 - 3 * t**2 + 2 * t**3)
    (lead, f_lead), (cut, f_cut) = got["leading"], got["leading_cut"]
    assert lead[4] > 0  # the leading law's Frankel–Acrivos shear acts at every gap
    np.testing.assert_array_equal(cut[:4], lead[:4])  # n and A/d
    np.testing.assert_allclose(cut[4:7], w * lead[4:7], rtol=1e-13, atol=0)
    d = np.linalg.norm(s.x[1] - s.x[0])
    vn = (s.v[1] - s.v[0]) @ (s.x[1] - s.x[0]) / d
    h_nu = h - f0 / kn
    nu = 1.5 * math.pi * ETA * a * a / h_nu * rs.window(h_nu / a, JOIN, CUT)
    expected = (f0 + kn * vn * dt) / (1 + kn * dt / nu) if nu > 0 else 0.0
    assert f_cut == pytest.approx(expected, rel=1e-12, abs=1e-300)
    if h_nu <= JOIN * a:
        assert f_cut == f_lead and np.array_equal(cut, lead)
    if xi >= CUT:
        assert not cut[4:].any() and f_cut == 0.0


def test_leading_cut_limits_take_the_window():
    """The time-step limit kernel of 'leading_cut': min(w ν, k_n dt) + w c_s, and w times
    the rotational sums, with w = window(h/a); the Maxwell springs count as before."""
    ai, aj = 0.02, 0.04
    a = 0.03
    h = 0.7 * a
    s = moving_pair(ai, aj, h, np.random.default_rng(11))
    dt = 1e-5
    sums = {}
    for law in ("leading", "leading_cut"):
        k_film, c_trans, c_rot = np.zeros(2), np.zeros(2), np.zeros(2)
        kl.lubrication_limits(s.x, s.radius, np.array([0]), np.array([1]), s.length,
                              s.width, params(law).kernel(LAW), dt, k_film, c_trans, c_rot)
        sums[law] = (k_film, c_trans, c_rot)
    w = rs.window(0.7, JOIN, CUT)
    assert 0 < w < 1
    kn = LAW.stiffness * 2 * ai * aj / (ai + aj)
    nu = 1.5 * math.pi * ETA * a * a / h
    cs = kl.shear_coefficient(ETA, a, h, kl.FRANKEL_ACRIVOS)
    np.testing.assert_array_equal(sums["leading_cut"][0], sums["leading"][0])
    assert sums["leading_cut"][1][0] == pytest.approx(min(w * nu, kn * dt) + w * cs, rel=1e-12)
    np.testing.assert_allclose(sums["leading_cut"][2], w * sums["leading"][2], rtol=1e-12)


@pytest.mark.parametrize("resistance", ["leading", "leading_cut", *STEPS])
@pytest.mark.parametrize("ratio", [1.0, 2.0, 1 / 2.33])
def test_pair_balances_dissipates_and_spares_rigid_motion(resistance, ratio):
    """At every gap from 0.001 a to 1.2 a (through the join and beyond h = a): forces equal
    and opposite, no net torque about the origin, D symmetric positive semi-definite (the
    power −uᵀ D u ≤ 0), and D annihilates the rigid motions of the pair."""
    rng = np.random.default_rng(3)
    ai = 0.02
    aj = ratio * ai
    a = 0.5 * (ai + aj)
    for xi in np.concatenate((np.geomspace(1e-3, 0.4, 12), np.linspace(0.45, 1.2, 10))):
        s = moving_pair(ai, aj, xi * a, rng)
        prm = params(resistance).kernel(LAW)
        force, torque, _ = one_call(s, prm, f_normal=np.array([1e-3]))
        scale = np.abs(force).max()
        if resistance != "leading":
            assert (scale > 0) == (xi < 1)  # nothing acts from h = a on
        np.testing.assert_allclose(force[0], -force[1], rtol=0, atol=1e-13 * scale)
        net = torque.sum(axis=0) + np.cross(s.x[0], force[0]) + np.cross(s.x[1], force[1])
        assert np.abs(net).max() <= 1e-12 * scale * np.abs(s.x).max()
        d = pair_matrix(s, prm)
        big = np.abs(d).max()
        np.testing.assert_allclose(d, d.T, atol=1e-12 * big)
        assert np.linalg.eigvalsh(0.5 * (d + d.T)).min() >= -1e-12 * big
        # rigid motions: a translation and a rotation about the origin
        for spin in np.eye(3):
            u = np.concatenate([np.concatenate((np.cross(spin, x), spin)) for x in s.x])
            assert np.abs(d @ u).max() <= 1e-10 * big * np.abs(u).max()
        for vel in np.eye(3):
            u = np.tile(np.concatenate((vel, np.zeros(3))), 2)
            assert np.abs(d @ u).max() <= 1e-12 * big


def simulation(s, lub, scheme, maxwell=False):
    return Simulation(s, Contacts(LAW, SKIN), PlateControl(pressure=1.0, servo_speed=0.0),
                      terms=(lub,), integrator=make_integrator(
                          IntegratorParams(scheme, 1e-8, maxwell=maxwell)))


@pytest.mark.parametrize("resistance", list(STEPS))
def test_implicit_dashpot_matrix_is_the_explicit_kernels(resistance):
    """The table the kernel fills (with the arm column) gives the implicit solve's product
    D u = the explicit kernel's −(force, torque) at any u, and the weighted self blocks
    bound D (EQUAL and MOBILITY weights), as for the leading law."""
    s = separated_cluster(10, 4, ball=0.06, gap=0.0005)
    lub = Lubrication(params(resistance, normal=False), LAW)
    sim = simulation(s, lub, "implicit")
    sim.compute_forces()
    assert lub.table.shape[1] == 9 and np.abs(lub.table[:, kd.ARM]).max() > 0
    d = dashpot_matrix(s, lub)
    rng = np.random.default_rng(5)
    for _ in range(5):
        u = rng.normal(size=(s.n, 6))
        out = np.zeros((s.n, 6))
        kd.dashpot_product(lub.table, lub.li, lub.lj, s.radius, s.group, u, 0.0, out)
        np.testing.assert_allclose(out.ravel(), d @ u.ravel(), rtol=0,
                                   atol=1e-10 * np.abs(d).max() * np.abs(u).max())
    for weighting in (kd.EQUAL, kd.MOBILITY):
        sums = np.empty((s.n, kd.NSUM))
        kd.damping_blocks(lub.table, lub.li, lub.lj, s.radius, s.mass, s.inertia, s.group,
                          weighting, sums)
        blocks = kd.block_matrix(sums)
        b = np.zeros_like(d)
        for k in range(s.n):
            b[6 * k:6 * k + 6, 6 * k:6 * k + 6] = blocks[k]
        assert np.linalg.eigvalsh(b - d).min() >= -1e-10 * np.abs(d).max()


@pytest.mark.parametrize("resistance", list(STEPS))
def test_explicit_and_implicit_one_step_agree_at_small_dt(resistance):
    """A pair at ξ = 0.05 (λ = 2), one step from the same state at a small dt: the shear
    force each records and the velocities it reaches agree between the explicit leapfrog and
    backward Euler (normal element in the solve) to O(dt)."""
    out = {}
    for scheme, maxwell in (("explicit", False), ("implicit", True)):
        s = moving_pair(0.02, 0.04, 0.05 * 0.03, np.random.default_rng(6))
        lub = Lubrication(params(resistance), LAW)
        sim = simulation(s, lub, scheme, maxwell)
        sim.dt = 1e-8
        sim.step()
        out[scheme] = (lub.f_pair.copy(), s.v.copy(), s.omega.copy(), lub.f_normal.copy())
    (fe, ve, we, ne), (fi, vi, wi, ni) = out["explicit"], out["implicit"]
    assert np.abs(fe[:, 1]).max() > 0
    np.testing.assert_allclose(fi[:, 1], fe[:, 1], rtol=0, atol=1e-3 * np.abs(fe[:, 1]).max())
    np.testing.assert_allclose(ni, ne, rtol=1e-3, atol=1e-3 * np.abs(ne).max())
    np.testing.assert_allclose(vi, ve, rtol=0, atol=1e-6 * np.abs(ve).max())
    np.testing.assert_allclose(wi, we, rtol=0, atol=1e-6 * np.abs(we).max())


@pytest.mark.parametrize("resistance", list(STEPS))
@pytest.mark.parametrize("eta", [ETA, 1000 * ETA])
def test_backward_euler_dissipates_and_conserves_momentum(resistance, eta):
    """As for the leading law (test_implicit.py): random clusters, dashpots only, many
    steps: the kinetic energy never increases and the momentum is kept to the solver's
    tolerance."""
    for seed in range(2):
        s = separated_cluster(20, seed)
        lub = Lubrication(params(resistance, eta, normal=False, cutoff=1.0), LAW)
        sim = simulation(s, lub, "implicit")
        assert_dissipates_and_keeps_momentum(sim)


def test_limits_count_the_correction_law():
    """The time-step limit kernel takes the law's coefficients: the rotational sum of a pair
    is c_s ((a_k ∓ β) d/A)² + c_r + c_t with the table's values, the translational one
    min(ν, k_n dt) + c_s with resistance.py's squeeze as ν."""
    s = moving_pair(0.02, 0.04, 0.03 * 0.03, np.random.default_rng(7))
    prm = params("logarithmic").kernel(LAW)
    table = np.zeros((1, 9))
    one_call(s, prm, table)
    k_film, c_trans, c_rot = np.zeros(2), np.zeros(2), np.zeros(2)
    dt = 1e-5
    kl.lubrication_limits(s.x, s.radius, np.array([0]), np.array([1]), s.length, s.width,
                          prm, dt, k_film, c_trans, c_rot)
    _, _, _, sc, cs, cr, ct, _, beta = table[0]
    kn = LAW.stiffness * 2 * 0.02 * 0.04 / 0.06
    nu = rs.squeeze_coefficient(0.03 * 0.03, 0.02, 0.04, ETA, rs.LOGS, JOIN, CUT)
    assert c_trans[0] == pytest.approx(min(nu, kn * dt) + cs, rel=1e-12)
    assert c_rot[0] == pytest.approx(cs * ((0.02 - beta) / sc) ** 2 + cr + ct, rel=1e-12)
    assert c_rot[1] == pytest.approx(cs * ((0.04 + beta) / sc) ** 2 + cr + ct, rel=1e-12)


def test_default_is_the_leading_law_and_keeps_run_ids():
    """resistance = 'leading' is the default, maps to the leading law, is left out of the run
    id at its default, and a step changes the id."""
    assert RunConfig().hydrodynamics.resistance == "leading"
    assert LubricationParams(viscosity=1.0).kernel(LAW).pair_law == kl.LEADING_LAW
    assert PAIR_LAWS["full"] == kl.FULL and kl.FULL - 1 == rs.CONSTANTS
    assert "resistance" not in RunConfig().identity()["hydrodynamics"]
    step = RunConfig.model_validate({"hydrodynamics": {"resistance": "logarithmic"}})
    assert step.run_id != RunConfig().run_id


@pytest.mark.parametrize("hydro, material, words", [
    ({"resistance": "logarithmic", "shear_model": "jeffrey_onishi"}, {}, "shear_model"),
    ({"resistance": "reduced_radius", "rolling_coefficient": 1.5}, {}, "rolling_coefficient"),
    ({"resistance": "full"}, {"radius_halfwidth": 0.016}, "ratio of 4"),
    ({"resistance": "exact"}, {}, "resistance"),
])
def test_refused_combinations(hydro, material, words, tmp_path):
    """Options the correction law would ignore, or ratios its constants do not cover, are
    refused with the field named, before any run."""
    from pydantic import ValidationError

    with pytest.raises((ValidationError, ConfigError)) as err:
        RunConfig.model_validate({"hydrodynamics": hydro, "material": material})
    assert words in str(err.value)
    # and these pass
    RunConfig.model_validate({"hydrodynamics": {"resistance": "full"},
                              "material": {"radius_halfwidth": 0.015}})
    RunConfig.model_validate({"hydrodynamics": {"shear_model": "jeffrey_onishi"}})
    RunConfig.model_validate({"hydrodynamics": {"resistance": "leading_cut",
                                                "shear_model": "jeffrey_onishi",
                                                "rolling_coefficient": 1.5}})


def test_engine_join_is_the_documented_one():
    assert (rs.ENGINE_XI_JOIN, rs.ENGINE_XI_CUT) == (JOIN, CUT)
    # nothing acts from h = a on
    s = moving_pair(0.02, 0.03, 0.025 * 1.01, np.random.default_rng(8))
    force, torque, f_normal = one_call(s, params("full").kernel(LAW), f_normal=np.array([1.0]))
    assert np.abs(force).max() == 0 and np.abs(torque).max() == 0 and f_normal[0] == 0
    assert math.isfinite(rs.squeeze(1e-9, 0.02, 0.03, ETA, rs.CONSTANTS))


def test_deflected_gap_takes_the_squeeze_at_the_deflected_gap():
    """maxwell_gap = 'deflected': the Maxwell element's dashpot is the step's squeeze at
    h − F/k_n (regularised), not at h."""
    ai, aj, h = 0.02, 0.04, 0.1 * 0.03
    s = moving_pair(ai, aj, h, np.random.default_rng(9))
    kn = LAW.stiffness * 2 * ai * aj / (ai + aj)
    f0 = 0.5 * h * kn  # deflects the gap to h/2
    dt = 1e-6
    prm = params("logarithmic", deflected_gap=True).kernel(LAW)
    _, _, f_normal = one_call(s, prm, dt=dt, f_normal=np.array([f0]))
    d = np.linalg.norm(s.x[1] - s.x[0])
    vn = (s.v[1] - s.v[0]) @ (s.x[1] - s.x[0]) / d
    nu = rs.squeeze_coefficient(h - f0 / kn, ai, aj, ETA, rs.LOGS, JOIN, CUT)
    assert f_normal[0] == pytest.approx((f0 + kn * vn * dt) / (1 + kn * dt / nu), rel=1e-12)
    nu_h = rs.squeeze_coefficient(h, ai, aj, ETA, rs.LOGS, JOIN, CUT)
    assert f_normal[0] != pytest.approx((f0 + kn * vn * dt) / (1 + kn * dt / nu_h), rel=1e-6)
