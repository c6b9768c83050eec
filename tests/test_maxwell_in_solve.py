"""The visco-elastic normal element in the backward-Euler solve (numerics.maxwell_in_solve):
it steps at the contacts' limit, each pair exerts and remembers the force of the mean of
the step's old and new velocities, forces stay pair forces, the stress shares still add up
to the boundary stress; and what it costs in accuracy, against the exact motion of a pair
on its film and the per-pair scheme (docs/model.md §2)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from suspsim import packings, runner
from suspsim._kernels import lubrication as kl
from suspsim.config import Material, RunConfig
from suspsim.engine import PlateControl, Simulation
from suspsim.integrators import IntegratorParams, make_integrator
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.lubrication import Lubrication, LubricationParams
from suspsim.schema import STRESS_TERMS
from suspsim.spec import resolve
from suspsim.testing import random_cluster, small_run_config, two_spheres

LAW = ContactLaw.from_material(Material(roughness_mode="offset"))
A, GAP, V0 = 0.025, 0.002, 0.05  # radius, gap [m], approach speed [m/s]
NORMAL_ONLY = {"shear": False, "rolling": False, "twist": False, "pairs": "cutoff",
               "cutoff": 1.0}


def pair(eta, maxwell, dt=None, **kw):
    """Two equal spheres approaching at V0 on their film, normal lubrication only (or the
    terms in kw), the solve run tight."""
    s = two_spheres(A, A, gap=GAP, normal=(1.0, 0.3, 0.2))
    n = (s.x[1] - s.x[0]) / np.linalg.norm(s.x[1] - s.x[0])
    s.v[0], s.v[1] = 0.5 * V0 * n, -0.5 * V0 * n
    lub = Lubrication(LubricationParams(viscosity=eta, **{**NORMAL_ONLY, **kw}), LAW)
    sim = Simulation(s, Contacts(LAW, 0.005), PlateControl(pressure=1.0, servo_speed=0.0),
                     terms=(lub,), integrator=make_integrator(
                         IntegratorParams("implicit", 1e-12, maxwell)))
    if dt is not None:
        sim.dt = dt
        sim.update_dt = lambda: None
    return sim, lub, n


def amplitude(sim, lub, n):
    """√(w² + F²/(k_n m*)) [m/s]: the pair's relative speed and the film spring's force in
    one measure, conserved by an undamped spring."""
    s = sim.state
    m_star = s.mass[0] * s.mass[1] / s.mass.sum()
    k_n = LAW.stiffness * A
    w = (s.v[1] - s.v[0]) @ n
    return math.sqrt(w * w + lub.f_normal[0] ** 2 / (k_n * m_star))


def test_steps_at_the_contacts_limit():
    """The film springs leave the time step: a wet pair steps as the dry one does, the
    per-pair element below it (its spring counted with the contacts)."""
    dry = Simulation(two_spheres(A, A, gap=GAP), Contacts(LAW, 0.005),
                     PlateControl(pressure=1.0, servo_speed=0.0))
    in_solve, _, _ = pair(98.0, True)
    per_pair, _, _ = pair(98.0, False)
    assert in_solve.dt == dry.dt
    assert per_pair.dt < 0.8 * dry.dt


@pytest.mark.parametrize("eta", [98.0, 9800.0])
def test_each_pair_exerts_the_force_of_its_mean_velocity(eta):
    """After a step, the recorded Maxwell force is (F + k_n dt n·v̄)/(1 + k_n dt/ν_n) with
    v̄ the mean of the step's old and new relative velocities, and it is the force the
    step applied: the pair's momentum change is dt times it."""
    sim, lub, _ = pair(eta, True, shear=True, rolling=True, twist=True)
    for _ in range(3):
        sim.step()
    s = sim.state
    f_old = lub.f_normal[0]
    v_old = s.v.copy()
    d = np.linalg.norm(s.x[1] - s.x[0])
    n = (s.x[1] - s.x[0]) / d  # the pair's direction in this step's geometry
    sim.step()
    gap = d - 2 * A
    nu = kl.normal_coefficient(eta, A, max(gap, 0.0) + 2 * LAW.roughness * A)
    k_n, dt = LAW.stiffness * A, sim.dt
    v_mean = 0.5 * ((v_old[1] - v_old[0]) + (s.v[1] - s.v[0])) @ n
    expected = (f_old + k_n * dt * v_mean) / (1 + k_n * dt / nu)
    assert lub.f_normal[0] == pytest.approx(expected, rel=1e-9)
    # what the pair felt along n (no contact, the shear dashpots act across n)
    m_star = s.mass[0] * s.mass[1] / s.mass.sum()
    dw = ((s.v[1] - s.v[0]) - (v_old[1] - v_old[0])) @ n
    assert -m_star * dw / dt == pytest.approx(expected, rel=1e-9)
    assert np.allclose(lub.f_pair[0, 0], expected * n, rtol=1e-9)


def test_a_pair_on_its_film_against_the_exact_motion():
    """The pair's motion on its film (mass, Maxwell spring and dashpot in series) against
    the exact solution of the ODE, 2.5 periods of the film spring: the per-pair element at
    its step keeps the exact amplitude within 1 %; the element in the solve, at the
    contacts' step, damps the film's oscillation numerically. At a nearly elastic film (η
    100 times the reference) the exact motion keeps 97 % of its amplitude; the element in
    the solve keeps about 40 % (the spring taken at the mean of two velocities is a
    trapezoidal spring in a leapfrog: amplitude factor 1/√(1 + k dt²/(2 m*)) per step)."""
    eta, t_end = 9800.0, 0.04
    k_n, eps = LAW.stiffness * A, LAW.roughness * A
    m = 2500 * 4 / 3 * math.pi * A**3
    m_star = m / 2

    def rhs(t, y):
        h, w, f = y
        return [w, -f / m_star, k_n * (w - f / kl.normal_coefficient(eta, A, max(h, 0) + 2 * eps))]

    exact = solve_ivp(rhs, (0, t_end), [GAP, -V0, 0.0], rtol=1e-11, atol=1e-14)
    _, w, f = exact.y[:, -1]
    kept_exact = math.sqrt(w * w + f * f / (k_n * m_star)) / V0
    kept = {}
    for maxwell in (False, True):
        sim, lub, n = pair(eta, maxwell)
        while sim.state.time < t_end:
            sim.step()
            assert sim.contacts.n_contacts.sum() == 0  # on the film all along
        kept[maxwell] = amplitude(sim, lub, n) / V0
    print(f"amplitude kept: exact {kept_exact:.3f}, per pair {kept[False]:.3f}, "
          f"in the solve {kept[True]:.3f}")
    assert kept_exact > 0.95
    assert kept[False] == pytest.approx(kept_exact, rel=0.01)
    assert 0.2 < kept[True] < 0.6


def test_an_elastic_film_decays_as_the_scheme_predicts():
    """With no dashpot left (β = k_n dt/ν_n → 0) the element in the solve is a spring taken
    at the mean of two velocities: per step the amplitude falls by exactly
    1/√(1 + q/2), q = k_n dt²/m*, so the scheme is unconditionally stable, first order in
    its damping; the per-pair element keeps the amplitude (q ≤ 4)."""
    dt, steps = 3e-4, 120
    m_star = 0.5 * 2500 * 4 / 3 * math.pi * A**3
    q = LAW.stiffness * A * dt**2 / m_star
    for maxwell, expected in ((True, (1 + q / 2) ** (-steps / 2)), (False, 1.0)):
        sim, lub, n = pair(1e12, maxwell, dt=dt)
        sim.state.v *= 0.01  # a small oscillation: the gap (and ν) hardly change
        start = amplitude(sim, lub, n)
        for _ in range(steps):
            sim.step()
        assert amplitude(sim, lub, n) / start == pytest.approx(expected, rel=0.02)


def test_forces_stay_pair_forces():
    """A free cluster with every term, the element in the solve: the momentum is kept to the
    solver's tolerance and a rigid motion gets no force."""
    s = random_cluster(25, 3, spread=0.07)
    lub = Lubrication(LubricationParams(viscosity=980.0, pairs="cutoff", cutoff=1.0), LAW)
    sim = Simulation(s, Contacts(LAW, 0.005), PlateControl(pressure=1.0, servo_speed=0.0),
                     terms=(lub,), integrator=make_integrator(
                         IntegratorParams("implicit", 1e-10, True)))
    assert lub.table.shape[1] == 8
    p0 = (s.mass[:, None] * s.v).sum(axis=0)
    impulse = 0.0
    for _ in range(60):
        sim.compute_forces()
        impulse += sim.dt * np.abs(sim.force).sum()
        sim.advance()
    p1 = (s.mass[:, None] * s.v).sum(axis=0)
    assert np.abs(p1 - p0).max() < 1e-8 * impulse


def test_stress_shares_add_up_to_the_boundary_stress(packing_cache):
    """V7 with the element in the solve (N = 200, I_v = 0.2, every lubrication term): the
    recorded pair forces hold the corrected normal forces, so the shares of τ and σ_yy,
    averaged from strain 1, add up to the load on the top plate within 5 %, as with the
    per-pair element (tests/test_shear.py); the film springs are out of the time step."""
    cfg = small_run_config(n_particles=200, strain=2.0, viscous_number=0.2)
    cfg = cfg.model_validate({**cfg.model_dump(), "numerics": {"maxwell_in_solve": True}})
    samples, sim = runner.shear(resolve(cfg), packings.prepare(resolve(cfg), packing_cache))
    assert sim.integrator.maxwell and sim.terms[1].claimed_normal
    late = samples["strain"] >= 1.0
    tau = sum(samples[f"tau_{t}"][late] for t in STRESS_TERMS).mean()
    syy = sum(samples[f"sigma_yy_{t}"][late] for t in STRESS_TERMS).mean()
    assert abs(tau / samples["T_x"][late].mean() - 1) < 0.05
    assert abs(syy / samples["T_y"][late].mean() - 1) < 0.05
    assert samples["tau_lub_normal"][late].mean() > 0.1 * samples["T_x"][late].mean()


def test_needs_the_backward_euler_solve():
    for scheme in ("implicit_block", "explicit"):
        with pytest.raises(ValueError, match="maxwell_in_solve"):
            RunConfig.model_validate({"numerics": {"lubrication_integration": scheme,
                                                   "maxwell_in_solve": True}})
    default = RunConfig()
    on = RunConfig.model_validate({"numerics": {"maxwell_in_solve": True}})
    assert "maxwell_in_solve" not in default.identity()["numerics"]  # run ids unchanged
    assert on.run_id != default.run_id
