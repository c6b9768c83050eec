"""Implicit lubrication dashpots (suspsim.integrators, _kernels/dashpots.py, backward_euler.py,
block_update.py): the blocks bound the dashpot matrix,
the linearised step is stable at the elastic time step, analytic relaxation of a pair,
dissipation and momentum, frame invariance, exact per-pair forces, the explicit switch."""

import math

import numpy as np
import pytest

from suspsim._kernels import backward_euler as kbe
from suspsim._kernels import block_update as kbu
from suspsim._kernels import dashpots as kd
from suspsim._kernels import lubrication as kl
from suspsim._kernels import neighbours as kn
from suspsim.config import Material, RunConfig
from suspsim.engine import PlateControl, Simulation
from suspsim.integrators import IntegratorParams, make_integrator
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.lubrication import Lubrication, LubricationParams
from suspsim.physics.remesh import RemeshPolicy
from suspsim.physics.term import TermBase
from suspsim.state import State
from suspsim.testing import random_cluster, two_spheres

LAW = ContactLaw.from_material(Material(roughness=0.01, roughness_mode="threshold"))
ETA = 98.0  # η of the reference set-up at I_v = 0.2 [Pa s]
SKIN = 0.005  # Verlet skin [m]
SCHEMES = ("implicit", "implicit_block")


def params(eta=ETA, **kw):
    kw = {"normal": True, "shear": True, "rolling": True, "twist": True,
          "rolling_coefficient": 0.6, "pairs": "cutoff", "cutoff": 1.0, **kw}
    return LubricationParams(viscosity=eta, **kw)


def integrator(scheme="implicit", tolerance=1e-8):
    # the scheme's properties are checked with the solve run tight (1e-8); the default
    # tolerance (1e-4) only bounds the force error, which one test checks separately
    return make_integrator(IntegratorParams(scheme, tolerance))


def simulation(s, lub, scheme="implicit", law=LAW, remesh=None, **kw):
    return Simulation(s, Contacts(law, SKIN), PlateControl(pressure=1.0, servo_speed=0.0),
                      terms=(lub,), remesh=remesh, integrator=integrator(scheme), **kw)


def blocks_of(sim):
    """The integrator's weighted self blocks of the lubrication term's dashpots (sums
    [n, NSUM], plate damping) at the last force evaluation."""
    return sim.integrator.damping_blocks(sim, sim.terms[1].dashpots(sim))


def separated_cluster(n, seed, ball=0.09, radius=0.025, gap=0.002):
    """n spheres (radii radius·[0.6, 1.4]) at random in a cube of half-side `ball` [m],
    at least `gap` [m] apart: lubrication without contacts; random velocities and spins."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.6 * radius, 1.4 * radius, n)
    x = []
    for k in range(n):
        for _ in range(100_000):
            p = 0.5 + rng.uniform(-ball, ball, 3)
            if all(np.linalg.norm(p - q) > r[k] + r[m] + gap for m, q in enumerate(x)):
                x.append(p)
                break
        else:
            raise ValueError("the spheres do not fit: a larger ball")
    s = State.from_spheres(np.array(x), r, 2500.0, 1.0, 1.0, 1.0)
    s.v[:] = rng.normal(0, 0.01, (n, 3))
    s.omega[:] = rng.normal(0, 1.0, (n, 3))
    return s


def kinetic(s):
    return 0.5 * np.sum(s.mass[:, None] * s.v**2) + 0.5 * np.sum(s.inertia[:, None] * s.omega**2)


def dashpot_matrix(s, lub):
    """D [6n, 6n] of the lubrication kernel's dashpots (normal force off) at the current
    positions, column by column from unit velocities: the code's own D."""
    n = s.n
    out = np.zeros((6 * n, 6 * n))
    dashpots_only = lub.kernel._replace(normal=False, deflected_gap=False)
    for k in range(n):
        for c in range(6):
            v, w = np.zeros((n, 3)), np.zeros((n, 3))
            (v if c < 3 else w)[k, c % 3] = 1.0
            force, torque = np.zeros((n, 3)), np.zeros((n, 3))
            kl.lubrication(s.x, v, w, s.radius, lub.li, lub.lj, np.zeros(len(lub.li)),
                           np.zeros((len(lub.li), 2, 3)), s.length, s.width, dashpots_only,
                           1e-4, force, torque)
            out[:, 6 * k + c] = -np.concatenate((force, torque), axis=1).ravel()
    return out


def free_and_plate(s):
    """T [6n, m]: generalised velocities of all spheres from the free spheres' and the top
    plate's (last column: a top-glued sphere moves in y with the plate)."""
    free = np.flatnonzero(s.group == 0)
    t = np.zeros((6 * s.n, 6 * len(free) + 1))
    for a, k in enumerate(free):
        t[6 * k:6 * k + 6, 6 * a:6 * a + 6] = np.eye(6)
    t[6 * np.flatnonzero(s.group == 2) + 1, -1] = 1.0
    return free, t


def glued_cluster(seed):
    s = random_cluster(14, seed, spread=0.045)
    s.group[:3] = 2
    s.group[3:5] = 1
    return s


@pytest.mark.parametrize("weighting", [kd.EQUAL, kd.MOBILITY])
def test_blocks_bound_the_dashpot_matrix(weighting):
    for seed in range(3):
        s = glued_cluster(seed)
        lub = Lubrication(params(), LAW)
        sim = simulation(s, lub)
        sim.integrator.weighting = weighting
        sim.compute_forces()
        d = dashpot_matrix(s, lub)
        np.testing.assert_allclose(d, d.T, atol=1e-12 * np.abs(d).max())
        sums, plate = blocks_of(sim)
        blocks = kd.block_matrix(sums)
        free, t = free_and_plate(s)
        b = np.zeros((t.shape[1],) * 2)
        for a, k in enumerate(free):
            b[6 * a:6 * a + 6, 6 * a:6 * a + 6] = blocks[k]
        b[-1, -1] = plate
        reduced = t.T @ d @ t
        assert plate > 0 and np.abs(blocks[s.group != 0]).max() == 0.0
        # D ≤ B on the free spheres and the top plate (Young's inequality per pair)
        assert np.linalg.eigvalsh(b - reduced).min() > -1e-12 * np.abs(reduced).max()
        # the product kernel is D itself
        rng = np.random.default_rng(seed)
        u, up = rng.normal(size=(s.n, 6)), 0.3
        out = np.empty((s.n, 6))
        pp = kd.dashpot_product(lub.table, lub.li, lub.lj, s.radius, s.group, u, up, out)
        x = np.concatenate((u[free].ravel(), [up]))
        ref = reduced @ x
        np.testing.assert_allclose(np.concatenate((out[free].ravel(), [pp])), ref,
                                   atol=1e-12 * np.abs(ref).max())


def test_equal_weights_are_twice_the_self_blocks():
    s = random_cluster(12, 1, spread=0.04)
    lub = Lubrication(params(), LAW)
    sim = simulation(s, lub)
    sim.integrator.weighting = kd.EQUAL
    sim.compute_forces()
    d = dashpot_matrix(s, lub).reshape(s.n, 6, s.n, 6)
    blocks = kd.block_matrix(blocks_of(sim)[0])
    for k in range(s.n):
        np.testing.assert_allclose(blocks[k], 2 * d[k, :, k, :], atol=1e-12 * np.abs(d).max())


def branch_rows(s, i, j, lever):
    """(b_n [6n], G [3, 6n]) of pair (i, j): normal relative velocity n·(v_j − v_i) and the
    slip Δv_t − (λ_i ω_i + λ_j ω_j) × n with lever arms λ = lever·a (contact springs)."""
    l = s.x[j] - s.x[i]
    n = l / np.linalg.norm(l)
    pt = np.eye(3) - np.outer(n, n)
    cross = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    bn = np.zeros(6 * s.n)
    bn[6 * i:6 * i + 3], bn[6 * j:6 * j + 3] = -n, n
    g = np.zeros((3, 6 * s.n))
    g[:, 6 * i:6 * i + 3], g[:, 6 * j:6 * j + 3] = -pt, pt
    g[:, 6 * i + 3:6 * i + 6] = lever * s.radius[i] * cross
    g[:, 6 * j + 3:6 * j + 6] = lever * s.radius[j] * cross
    return bn, g


def linear_model(s, sim, lub, scheme):
    """Matrices of the frozen-geometry linearisation on the free spheres: M, K (contact
    springs), the code's D, the code's update operator S (Δu = S dt F), the Maxwell rows
    (b_n, k_n, β) of every lubrication pair."""
    free, t = free_and_plate(s)
    t = t[:, :-1]  # plate held
    m6 = np.repeat(np.stack((s.mass, s.inertia), 1), 3, axis=1).ravel()
    d = t.T @ dashpot_matrix(s, lub) @ t
    k = np.zeros((6 * s.n, 6 * s.n))
    for i, j in zip(sim.contacts.pi, sim.contacts.pj):
        h = np.linalg.norm(s.x[j] - s.x[i]) - s.radius[i] - s.radius[j]
        if h >= LAW.roughness * 0.5 * (s.radius[i] + s.radius[j]):
            continue
        kn_ = LAW.stiffness * 2 * s.radius[i] * s.radius[j] / (s.radius[i] + s.radius[j])
        bn, g = branch_rows(s, i, j, (s.radius[i] + s.radius[j] + h) / (s.radius[i] + s.radius[j]))
        k += kn_ * np.outer(bn, bn) + LAW.stiffness_ratio * kn_ * g.T @ g
    k = t.T @ k @ t
    maxwell = []
    for i, j in zip(lub.li, lub.lj):
        a_i, a_j = s.radius[i], s.radius[j]
        h = np.linalg.norm(s.x[j] - s.x[i]) - a_i - a_j
        a = 0.5 * (a_i + a_j)
        he = kl.effective_gap(h, LAW.roughness * a, lub.p.min_gap * LAW.roughness * a, False)
        kn_ = LAW.stiffness * 2 * a_i * a_j / (a_i + a_j)
        beta = kn_ * sim.dt / kl.normal_coefficient(lub.p.viscosity, a, he)
        maxwell.append((t.T @ branch_rows(s, i, j, 1.0)[0], kn_, beta))
    # the update operator, column by column (linear: the solver is run to round-off)
    nf = 6 * len(free)
    op = np.zeros((nf, nf))
    sums, _ = blocks_of(sim)
    for col in range(nf):
        f = np.zeros((s.n, 6))
        f[free[col // 6], col % 6] = 1.0
        du = np.zeros((s.n, 6))
        if scheme == "implicit_block":
            kbu.implicit_forces(f[:, :3].copy(), f[:, 3:].copy(), s.mass, s.inertia, s.group,
                                sums, sim.integrator.theta, sim.dt, np.empty((s.n, 3)),
                                np.empty((s.n, 3)), du, np.empty(s.n))
        elif scheme == "implicit":
            factors = np.empty((s.n, 6, 6))
            kbe.factor_blocks(sums, s.mass, s.inertia, s.group, sim.dt, factors)
            kbe.solve_backward_euler(lub.table, lub.li, lub.lj, s.radius, s.group, s.mass,
                                     s.inertia, 1.0, False, factors, 1.0, sim.dt,
                                     sim.dt * f, 0.0, du, 1e-14, 500)
        else:
            du = sim.dt * f / m6.reshape(s.n, 6)
        op[:, col] = du[free].ravel() / sim.dt
    return m6 @ t, k, d, op, maxwell


def step_matrix(dt, k, d, op, maxwell):
    """One-step map of z = (ξ, u^{n−½}, Maxwell F): F ← (F + k_n dt b_n u)/(1 + β),
    Δu = dt S (−K ξ − D u − Σ b_n F), ξ ← ξ + dt (u + Δu)."""
    nf, nm = len(d), len(maxwell)
    size = 2 * nf + nm
    out = np.zeros((size, size))
    for col in range(size):
        z = np.zeros(size)
        z[col] = 1.0
        xi, u, f = z[:nf], z[nf:2 * nf], z[2 * nf:]
        f_new = np.array([(f[p] + kn_ * dt * bn @ u) / (1 + beta)
                          for p, (bn, kn_, beta) in enumerate(maxwell)])
        force = -k @ xi - d @ u
        for p, (bn, _, _) in enumerate(maxwell):
            force -= bn * f_new[p]
        u_new = u + dt * op @ force
        out[:, col] = np.concatenate((xi + dt * u_new, u_new, f_new))
    return out


@pytest.mark.parametrize("maxwell_dt_factor", (None, 0.5))
@pytest.mark.parametrize("scheme", SCHEMES)
def test_linearised_step_is_stable_at_the_elastic_time_step(scheme, maxwell_dt_factor):
    """Spectral radius of the linearised one-step map of a random cluster with contacts,
    Maxwell springs and 1000 times the reference viscosity, at the implicit time step, with
    the Maxwell springs counted with the contacts or under their own factor 0.5."""
    s = random_cluster(9, 4, spread=0.035)
    s.group[:2] = 1  # anchored: no free rigid-body drift
    lub = Lubrication(params(1000 * ETA), LAW)
    sim = simulation(s, lub, scheme)
    if maxwell_dt_factor is not None:
        counted = sim.dt
        sim.time_step.stability_factor = maxwell_dt_factor
        sim.update_dt()
        assert sim.dt > 1.2 * counted  # 1.29 here: a compact cluster, many contacts
    sim.compute_forces()
    m, k, d, op, maxwell = linear_model(s, sim, lub, scheme)
    assert np.count_nonzero(k) > 0 and len(maxwell) > 5
    radius = max(abs(np.linalg.eigvals(step_matrix(sim.dt, k, d, op, maxwell))))
    assert radius <= 1.0 + 1e-9
    # the same dashpots stepped explicitly at this time step blow up
    explicit = np.diag(1.0 / m)
    assert max(abs(np.linalg.eigvals(step_matrix(sim.dt, k, d, explicit, maxwell)))) > 2.0
    # dashpots alone: every mode decays without changing sign (factors in [0, 1])
    factors = np.linalg.eigvals(np.eye(len(d)) - sim.dt * op @ d)
    assert np.abs(factors.imag).max() < 1e-9
    assert factors.real.min() > -1e-9 and factors.real.max() < 1 + 1e-9


@pytest.mark.parametrize("scheme", SCHEMES)
def test_discrete_energy_identity_of_the_linearised_update(scheme):
    """E = ½ uᵀ(Q − dt² K/4) u + ½ x̄ᵀ K x̄, Q = P − (dt/2) D with P the update's matrix
    (Δu = dt P⁻¹ F), loses exactly dt ūᵀ D ū per step (docs/model.md §2): the dissipated
    power of the update is never positive, and E is a norm."""
    s = random_cluster(9, 7, spread=0.035)
    s.group[:2] = 1
    lub = Lubrication(params(1000 * ETA, normal=False), LAW)
    sim = simulation(s, lub, scheme)
    sim.compute_forces()
    _, k, d, op, _ = linear_model(s, sim, lub, scheme)
    dt = sim.dt
    p_mat = np.linalg.inv(op)  # S = P⁻¹: P = M + dt Θ B or M + dt D
    np.testing.assert_allclose(p_mat, p_mat.T, atol=1e-9 * np.abs(p_mat).max())
    q = p_mat - 0.5 * dt * d - 0.25 * dt**2 * k
    assert np.linalg.eigvalsh(0.5 * (q + q.T)).min() > 0  # E is a norm
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=len(d)) * 1e-4, rng.normal(size=len(d))

    def energy(x_old, x_new, u_new):
        xb = 0.5 * (x_old + x_new)
        return 0.5 * u_new @ q @ u_new + 0.5 * xb @ k @ xb

    x_new = x + dt * u
    e_old = energy(x - dt * u, x, u)  # any consistent start
    for _ in range(300):
        u_new = u + dt * op @ (-k @ x - d @ u)
        x_new = x + dt * u_new
        e_new = energy(x, x_new, u_new)
        ub = 0.5 * (u + u_new)
        loss = dt * ub @ d @ ub
        assert loss >= 0
        assert e_new - e_old == pytest.approx(-loss, rel=1e-6, abs=1e-12 * e_old)
        x, u, e_old = x_new, u_new, e_new


def test_maxwell_element_is_a_spring_for_the_time_step():
    """The implicit time step counts the Maxwell spring k_n and nothing viscous: it is the
    same for η a million times apart, and the one-degree-of-freedom map of a mass on a
    Maxwell element (docs/model.md §2) is stable at it for every k_n dt/ν_n."""
    dts = []
    for eta in (ETA * 1e-3, ETA * 1e3):
        s = two_spheres(0.025, 0.015, gap=0.002)
        sim = simulation(s, Lubrication(params(eta), LAW))
        dts.append(sim.dt)
    assert dts[0] == dts[1]
    s = two_spheres(0.025, 0.015, gap=0.002)
    dry = Simulation(s, Contacts(LAW, SKIN), PlateControl(pressure=1.0, servo_speed=0.0))
    assert dts[0] < dry.dt  # the spring is counted
    m, kn_ = 1.0, 1.0
    for q in (0.04, 1.0, 3.99):
        for beta in (0.0, 1e-3, 1.0, 1e3):
            dt = math.sqrt(q * m / kn_)
            # z² (1 + β) − (2 + β − q) z + 1 = 0 from F ← (F + k dt v)/(1 + β), m Δv = −dt F
            amp = np.array([[1 / (1 + beta), kn_ * dt / (1 + beta)],
                            [-dt / m / (1 + beta), 1 - q / (1 + beta)]])
            assert max(abs(np.linalg.eigvals(amp))) <= 1 + 1e-12
    amp = np.array([[1.0, dt], [-dt, 1 - 4.5]])  # q = 4.5 > 4 + 2β with β = 0
    assert max(abs(np.linalg.eigvals(amp))) > 1


def test_maxwell_springs_with_their_own_factor():
    """numerics.maxwell_dt_factor c_M: the contacts alone take c_dt and contacts with the
    Maxwell springs c_M, so dt = min(the dry step, (c_M/c_dt) × the step that counts the
    spring); c_M = c_dt is the default rule, bit for bit."""
    s = two_spheres(0.025, 0.015, gap=0.002)
    counted = simulation(s, Lubrication(params(), LAW))
    s = two_spheres(0.025, 0.015, gap=0.002)
    dry = Simulation(s, Contacts(LAW, SKIN), PlateControl(pressure=1.0, servo_speed=0.0))
    for c_m in (0.2, 0.5, 10.0):
        s = two_spheres(0.025, 0.015, gap=0.002)
        sim = Simulation(s, Contacts(LAW, SKIN), PlateControl(pressure=1.0, servo_speed=0.0),
                         terms=(Lubrication(params(), LAW),), maxwell_dt_factor=c_m)
        expected = min(dry.dt, c_m / 0.2 * counted.dt)
        if c_m == 0.2:
            assert sim.dt == counted.dt
        assert sim.dt == pytest.approx(expected, rel=1e-12)
    assert counted.dt < sim.dt == pytest.approx(dry.dt, rel=1e-12)  # c_M = 10: contacts


@pytest.mark.parametrize("scheme", SCHEMES)
def test_pair_and_cluster_stay_stable_at_a_thousand_times_the_viscosity(scheme):
    """A pair and a cluster with contacts forming, stepped at the elastic limit: nothing
    diverges and no energy appears (the kinetic energy stays below the initial one, the
    contacts being loaded only by it); the explicit dashpots at the same step diverge."""
    for make in (lambda: two_spheres(0.03, 0.015, gap=1e-4, normal=(1, 2, 0.5)),
                 lambda: separated_cluster(30, 2, ball=0.12, gap=5e-4)):
        s = make()
        rng = np.random.default_rng(1)
        s.v[:] = rng.normal(0, 0.05, s.v.shape)
        s.omega[:] = rng.normal(0, 2.0, s.omega.shape)
        sim = simulation(s, Lubrication(params(1000 * ETA), LAW), scheme)
        e0 = kinetic(s)
        for _ in range(1500):
            sim.step()
        assert np.isfinite(s.x).all() and np.isfinite(s.v).all()
        assert kinetic(s) < e0
        # the explicit dashpots at the same step diverge
        s2 = make()
        s2.v[:] = rng.normal(0, 0.05, s2.v.shape)
        explicit = simulation(s2, Lubrication(params(1000 * ETA), LAW), "explicit")
        explicit.dt = sim.dt
        explicit.update_dt = lambda: None
        grew = False
        for _ in range(200):  # stop at the first blow-up, before the spheres leave the box
            explicit.step()
            if not kinetic(s2) < 1e2 * e0:
                grew = True
                break
        assert grew


def shear_rate_of_pair(s, i=0, j=1):
    """(v_t [3], rate λ [1/s]) of two free solid spheres, shear dashpot only: the slip decays
    as exp(−λ t), λ = (c_s/s)(μ_i + μ_j), μ_k = s²/m_k + a_k²/J_k (docs/model.md §2)."""
    l = s.x[j] - s.x[i]
    d = np.linalg.norm(l)
    n = l / d
    big_a = s.radius[i] + s.radius[j]
    sc = big_a / d
    dv = s.v[j] - s.v[i]
    vt = sc * (dv - (dv @ n) * n) - np.cross(s.radius[i] * s.omega[i] + s.radius[j] * s.omega[j], n)
    return vt, sc


@pytest.mark.parametrize("scheme", SCHEMES)
def test_shear_relaxation_of_a_pair(scheme):
    """Translation and rotation coupled by the shear force: v_t(t) = v_t(0) exp(−λ t) with
    λ = c_s (1/m_1 + 1/m_2)(s + 5/(2 s)) for solid spheres (J = 2/5 m a²), s = A/d."""
    a1, a2, gap = 0.02, 0.035, 0.002
    s = two_spheres(a1, a2, gap=gap, normal=(1.0, 0.5, -0.3))
    rng = np.random.default_rng(0)
    s.v[:] = rng.normal(0, 1e-6, (2, 3))
    s.omega[:] = rng.normal(0, 1e-4, (2, 3))
    lub = Lubrication(params(ETA, normal=False, rolling=False, twist=False), LAW)
    sim = simulation(s, lub, scheme, remesh=RemeshPolicy(interval=10**6))
    vt0, sc = shear_rate_of_pair(s)
    a = 0.5 * (a1 + a2)
    cs = kl.shear_coefficient(ETA, a, kl.effective_gap(gap, LAW.roughness * a, 0, False), 0)
    rate = cs * (1 / s.mass[0] + 1 / s.mass[1]) * (sc + 2.5 / sc)
    sim.dt = 0.005 / rate  # resolved: λ dt = 0.005
    for _ in range(400):  # t = 2/λ
        sim.step()
    vt, _ = shear_rate_of_pair(s)
    assert np.linalg.norm(vt) / np.linalg.norm(vt0) == pytest.approx(
        math.exp(-rate * s.time), rel=0.02)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_one_unresolved_step_of_a_pair(scheme):
    """λ dt = 5: backward Euler divides the slip by 1 + λ dt; the block update by its
    closed form 1 − Σ_k dt c μ_k/(1 + θ_k f_k dt c μ_k), c = c_s/s (docs/model.md §2)."""
    a1, a2, gap = 0.02, 0.035, 0.002
    s = two_spheres(a1, a2, gap=gap, normal=(0.3, 1.0, 0.2))
    rng = np.random.default_rng(2)
    s.v[:] = rng.normal(0, 1e-3, (2, 3))
    s.omega[:] = rng.normal(0, 0.1, (2, 3))
    lub = Lubrication(params(ETA, normal=False, rolling=False, twist=False), LAW)
    sim = simulation(s, lub, scheme)
    vt0, sc = shear_rate_of_pair(s)
    x0 = s.x.copy()
    a = 0.5 * (a1 + a2)
    cs = kl.shear_coefficient(ETA, a, kl.effective_gap(gap, LAW.roughness * a, 0, False), 0)
    mu = sc**2 / s.mass + s.radius**2 / s.inertia
    c = cs / sc
    sim.dt = 5.0 / (c * mu.sum())
    sim.step()
    s.x[:] = x0  # the slip of the new velocities in the step's geometry
    vt, _ = shear_rate_of_pair(s)
    if scheme == "implicit":
        expected = 1 / (1 + c * mu.sum() * sim.dt)
    else:
        theta = sim.integrator.weights
        f = 1 + mu[::-1] / mu  # MOBILITY weights
        expected = 1 - np.sum(sim.dt * c * mu / (1 + theta * f * sim.dt * c * mu))
        assert 0 <= expected < 0.5 and theta.min() > 0
    np.testing.assert_allclose(vt, expected * vt0, rtol=1e-6, atol=1e-9 * np.abs(vt0).max())


def assert_dissipates_and_keeps_momentum(sim):
    """Up to 150 steps of sim until a contact forms (at least 50): the kinetic energy never
    increases and the total momentum is kept to the solver's tolerance, relative to the
    impulses dt F of the steps."""
    s = sim.state
    p0 = (s.mass[:, None] * s.v).sum(axis=0)
    exchanged = 0.0
    steps = 0
    for _ in range(150):
        sim.compute_forces()
        if sim.contacts.n_contacts.any():
            break
        e = kinetic(s)
        exchanged += sim.dt * np.abs(sim.force).sum()
        sim.advance()
        assert kinetic(s) <= e * (1 + 1e-9)
        steps += 1
    assert steps > 50 and sim.integrator.solver_unconverged == 0
    p1 = (s.mass[:, None] * s.v).sum(axis=0)
    assert np.abs(p1 - p0).max() < 10 * sim.integrator.tolerance * exchanged


@pytest.mark.parametrize("eta", [ETA, 1000 * ETA])
def test_backward_euler_dissipates_and_conserves_momentum(eta):
    """Random clusters, dashpots only (no contact, no normal force), many steps: the kinetic
    energy never increases and the total momentum is kept (pair forces) to the solver's
    tolerance (relative to the impulses dt F of the steps)."""
    for seed in range(3):
        s = separated_cluster(20, seed)
        lub = Lubrication(params(eta, normal=False), LAW)
        sim = simulation(s, lub)
        assert_dissipates_and_keeps_momentum(sim)


class UniformAcceleration(TermBase):
    """Test force term: m_k g on every sphere."""

    name = "uniform"

    def __init__(self, g):
        self.g = g

    def add_forces(self, sim):
        sim.force += sim.state.mass[:, None] * self.g


@pytest.mark.parametrize("eta", [ETA, 1000 * ETA])
def test_block_update_slows_a_rigid_acceleration_backward_euler_does_not(eta):
    """A uniform acceleration g of a cluster is a rigid motion: D does not resist it. Backward
    Euler reproduces v = g t; the block update lags, by no more than its added mass
    (v ≥ g t / (1 + max_k θ_k dt B_k/m_k)): not at all at the reference viscosity (its
    weights are zero there), by more than half at 1000 times it. Lags printed with -s."""
    lag = {}
    for scheme in SCHEMES:
        s = separated_cluster(15, 4, gap=0.001)
        s.v[:] = 0.0
        s.omega[:] = 0.0
        g = np.array([0.0, 0.0, 1e-3])
        lub = Lubrication(params(eta, normal=False), LAW)
        sim = Simulation(s, Contacts(LAW, SKIN), PlateControl(pressure=1.0, servo_speed=0.0),
                         terms=(lub, UniformAcceleration(g)), integrator=integrator(scheme))
        added = 0.0
        for _ in range(100):
            sim.compute_forces()
            sim.advance()
            if scheme == "implicit_block":  # the largest added mass θ_k dt B_k / m_k
                blocks, theta = kd.block_matrix(blocks_of(sim)[0]), sim.integrator.weights
                for k in range(s.n):
                    b = np.linalg.eigvalsh(blocks[k, :3, :3]).max()
                    added = max(added, theta[k] * b * sim.dt / s.mass[k])
        mean_v = (s.mass * s.v[:, 2]).sum() / s.mass.sum()
        lag[scheme] = 1 - mean_v / (g[2] * s.time)
        if scheme == "implicit":
            np.testing.assert_allclose(s.v, np.tile(g * s.time, (s.n, 1)), rtol=1e-5,
                                       atol=1e-6 * g[2] * s.time)
        else:
            assert -1e-9 < lag[scheme] < added / (1 + added) + 1e-9
            if eta > 100 * ETA:
                assert lag[scheme] > 0.5  # the added mass dominates the spheres' own
    print(f"rigid acceleration lag at eta = {eta:g} Pa s: {lag}")


@pytest.mark.parametrize("scheme", SCHEMES)
def test_rigid_body_motion_gets_no_force(scheme):
    rng = np.random.default_rng(5)
    for _ in range(20):
        s = two_spheres(0.02, 0.02 * rng.uniform(1, 2), gap=rng.uniform(0.001, 0.005),
                        normal=rng.normal(size=3))
        vel, spin = rng.normal(size=3) * 0.1, rng.normal(size=3) * 5
        s.v[:] = vel + np.cross(spin, s.x - s.x.mean(axis=0))
        s.omega[:] = spin
        v0, w0 = s.v.copy(), s.omega.copy()
        lub = Lubrication(params(1000 * ETA), LAW)
        sim = simulation(s, lub, scheme)
        sim.compute_forces()
        assert np.abs(kd.block_matrix(blocks_of(sim)[0])).max() > 0
        assert np.abs(lub.f_pair).max() < 1e-12 * 1000 * ETA
        sim.advance()
        np.testing.assert_allclose(s.v, v0, rtol=0, atol=1e-13)
        np.testing.assert_allclose(s.omega, w0, rtol=0, atol=1e-11)


def dashpot_forces(s, lub, x, v, omega):
    """Dashpot forces, torques [n, 3] and shear pair forces [p, 3] of the lubrication kernel
    (normal force off) at positions x and velocities v, omega."""
    force, torque = np.zeros((s.n, 3)), np.zeros((s.n, 3))
    f_pair = np.zeros((len(lub.li), 2, 3))
    kl.lubrication(x, v, omega, s.radius, lub.li, lub.lj, np.zeros(len(lub.li)), f_pair,
                   s.length, s.width, lub.kernel._replace(normal=False, deflected_gap=False),
                   1e-4, force, torque)
    return force, torque, f_pair[:, 1]


def test_recorded_shear_force_is_the_dashpot_force_at_the_new_velocities():
    """Backward Euler: each pair's recorded shear force (the lub_shear share) is its dashpot
    force at u^{n+½} in the step's geometry, and the force the update exerts on a sphere is
    the explicit force with the dashpots moved from u^{n−½} to u^{n+½}: pair forces only."""
    s = glued_cluster(3)
    s.v[:] = np.random.default_rng(0).normal(0, 0.05, s.v.shape)
    lub = Lubrication(params(1000 * ETA), LAW)
    sim = Simulation(s, Contacts(LAW, SKIN),
                     PlateControl(pressure=1.0, plate_mass=s.mass[s.group == 2].sum()),
                     terms=(lub,), integrator=integrator())
    for _ in range(5):
        sim.step()
    sim.compute_forces()
    x, v_old, w_old = s.x.copy(), s.v.copy(), s.omega.copy()
    f_explicit, t_explicit = sim.force.copy(), sim.torque.copy()
    recorded = lub.f_pair[:, 1].copy()
    sim.advance()
    f_old, t_old, _ = dashpot_forces(s, lub, x, v_old, w_old)
    f_new, t_new, shear_new = dashpot_forces(s, lub, x, s.v, s.omega)
    scale = np.abs(recorded).max()
    assert scale > 0
    np.testing.assert_allclose(recorded, shear_new, atol=1e-5 * scale)
    free = s.group == 0
    f_eff, t_eff, _ = sim.integrator.step_forces(sim, 0.0)
    expected_f = f_explicit - f_old + f_new
    expected_t = t_explicit - t_old + t_new
    scale = np.abs(f_explicit[free]).max()
    np.testing.assert_allclose(f_eff[free], expected_f[free], atol=1e-5 * scale)
    np.testing.assert_allclose(t_eff[free], expected_t[free],
                               atol=1e-5 * np.abs(t_explicit[free]).max())
    # and they differ from the explicit forces: the test sees the correction
    assert np.abs(f_eff[free] - f_explicit[free]).max() > 1e-2 * scale


def test_explicit_switch_is_the_unchanged_path():
    """'explicit' is a run of its own (its id differs), takes no implicit branch, and the
    kernel's optional table does not change its forces."""
    explicit = RunConfig.model_validate({"numerics": {"lubrication_integration": "explicit"}})
    assert explicit.run_id != RunConfig().run_id  # implicit by default
    s = random_cluster(25, 3, spread=0.1)
    lub = Lubrication(params(), LAW)
    sim = simulation(s, lub, "explicit")
    assert sim.integrator.name == "explicit" and not lub.claimed
    li, lj = kn.build_pairs(s.x, s.radius, s.group, s.length, s.width, 0.03)
    out = []
    for table in (None, np.empty((len(li), 7))):
        force, torque = np.zeros((s.n, 3)), np.zeros((s.n, 3))
        f_normal = np.full(len(li), 0.01)
        args = (s.x, s.v, s.omega, s.radius, li, lj, f_normal, np.zeros((len(li), 2, 3)),
                s.length, s.width, params(ETA).kernel(LAW), 1e-5, force, torque)
        kl.lubrication(*args) if table is None else kl.lubrication(*args, table)
        out.append((force, torque, f_normal))
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_resume_is_identical(scheme):
    def make():
        s = random_cluster(20, 6, spread=0.08)
        return simulation(s, Lubrication(params(100 * ETA), LAW), scheme)

    a = make()
    for _ in range(20):
        a.step()
    snap = a.checkpoint()
    for _ in range(20):
        a.step()
    b = make()
    b.restore(snap)
    for _ in range(20):
        b.step()
    np.testing.assert_array_equal(a.state.x, b.state.x)
    np.testing.assert_array_equal(a.state.omega, b.state.omega)


def test_default_tolerance_bounds_the_force_error():
    """With the default tolerance the effective forces of a step are within 1e-3 (relative,
    largest component) of the tight solve's: the tolerance is a relative force error."""
    from suspsim.config import Numerics

    tol = Numerics().implicit_tolerance
    forces = []
    for t in (tol, 1e-10):
        s = glued_cluster(5)
        s.v[:] = np.random.default_rng(1).normal(0, 0.05, s.v.shape)
        lub = Lubrication(params(100 * ETA), LAW)
        sim = Simulation(s, Contacts(LAW, SKIN),
                         PlateControl(pressure=1.0, plate_mass=s.mass[s.group == 2].sum()),
                         terms=(lub,), integrator=integrator(tolerance=t))
        sim.compute_forces()
        forces.append(sim.integrator.step_forces(sim, 0.0)[0][s.group == 0])
    scale = np.abs(forces[1]).max()
    assert scale > 0
    assert np.abs(forces[0] - forces[1]).max() < 1e-3 * scale


@pytest.mark.validation
def test_implicit_and_explicit_runs_agree_in_mu_and_phi(tmp_path):
    """N = 300, I_v = 0.2, three seeds, strain 6: the implicit default at the elastic time
    step and the explicit scheme at its own viscous step give the same steady μ and φ
    within the spread of the seeds (two standard errors of the difference)."""
    from suspsim.testing import seed_difference, steady_mu_phi

    results = {scheme: np.array([steady_mu_phi({"lubrication_integration": scheme}, seed,
                                               tmp_path)[:2] for seed in (1, 2, 3)])
               for scheme in ("implicit", "explicit")}
    for k, name in enumerate(("mu", "phi")):
        diff, err = seed_difference(results["implicit"][:, k], results["explicit"][:, k])
        print(f"{name}: implicit {results['implicit'][:, k].mean():.4g}, explicit "
              f"{results['explicit'][:, k].mean():.4g}, difference {diff:.3g} ± {err:.2g}")
        assert abs(diff) < 2 * err + 1e-12


@pytest.mark.validation
def test_maxwell_springs_own_factor_keeps_mu_and_phi(tmp_path):
    """N = 300, I_v = 0.2, four seeds, strain 6: numerics.maxwell_dt_factor = 0.5 (about
    twice the step) and the default rule give the same steady μ and φ: within two paired
    errors (the same packings, so the per-seed differences carry the error), or, where the
    paired error is smaller than the reference results resolve, within their precision
    (0.5 % of μ, 0.001 in φ). Measured (docs/performance.md): Δμ −0.1 % ± 0.06 %,
    Δφ −0.0011 ± 0.0007."""
    from suspsim.testing import paired_difference, steady_mu_phi

    seeds = (1, 2, 3, 4)
    runs = {c: np.array([steady_mu_phi({} if c is None else {"maxwell_dt_factor": c}, seed,
                                       tmp_path) for seed in seeds]) for c in (None, 0.5)}
    assert runs[0.5][:, 2].mean() > 1.5 * runs[None][:, 2].mean()  # the larger step
    for k, name, resolved in ((0, "mu", 0.005 * runs[None][:, 0].mean()), (1, "phi", 0.001)):
        diff, err = paired_difference(runs[0.5][:, k], runs[None][:, k])
        print(f"{name}: {runs[None][:, k].mean():.4g} → {runs[0.5][:, k].mean():.4g}, "
              f"difference {diff:.3g} ± {err:.2g}")
        assert abs(diff) < max(2 * err, resolved)
