"""Lubrication (docs/model.md §4): V1 squeeze film and Maxwell relaxation, V2 frame invariance,
dissipation and momentum balance, history across re-selection of pairs."""

import math

import numpy as np
import pytest

from suspsim._kernels import lubrication as kl
from suspsim.config import Material
from suspsim.engine import PlateControl, Simulation
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.lubrication import Lubrication, LubricationParams
from suspsim.physics.term import TermBase
from suspsim.testing import two_spheres

ETA = 100.0
LAW = ContactLaw.from_material(Material(roughness=0.01, roughness_mode="threshold"))
SKIN = 0.005  # Verlet skin [m]


def lubrication(params=None, **kw):
    return Lubrication(params or LubricationParams(viscosity=ETA, pairs="cutoff", cutoff=2.0,
                                                   **kw), LAW)


def kernel_call(s, li, lj, f_normal, dt, params: LubricationParams, law=LAW):
    """One evaluation of the kernel; returns (force [n, 3], torque [n, 3], f_pair)."""
    force = np.zeros((s.n, 3))
    torque = np.zeros((s.n, 3))
    f_pair = np.zeros((len(li), 2, 3))
    kl.lubrication(s.x, s.v, s.omega, s.radius, li, lj, f_normal, f_pair, s.length, s.width,
                   params.kernel(law), dt, force, torque)
    return force, torque, f_pair


class ConstantForce(TermBase):
    """Test force term: a fixed external force on each sphere."""

    name = "constant"

    def __init__(self, forces):
        self.forces = np.asarray(forces, float)

    def add_forces(self, sim):
        sim.force += self.forces


def test_v1_squeeze_film_equal_spheres():
    a, h0, push = 0.025, 0.2 * 0.025, 1.0
    s = two_spheres(a, a, gap=h0)
    lub = lubrication(shear=False, rolling=False, twist=False)
    sim = Simulation(s, Contacts(LAW, SKIN), PlateControl(pressure=1.0, servo_speed=0.0),
                     terms=(lub, ConstantForce([[push, 0, 0], [-push, 0, 0]])))
    tau = 1.5 * math.pi * ETA * a**2 / push
    sim.dt = min(sim.dt, tau / 4000)
    while s.time < tau:
        sim.step()
    h = np.linalg.norm(s.x[1] - s.x[0]) - 2 * a
    # after the start-up transient (inertia m/ν and spring ν/k_n, both < 2 % of τ here)
    # the gap follows h0 exp(−t/τ)
    assert h / h0 == pytest.approx(math.exp(-s.time / tau), rel=0.02)
    assert abs(lub.f_normal[0] + push) < 0.01 * push  # F = ν ḣ carries the load


def test_v1_maxwell_relaxation_with_frozen_gap():
    a = 0.025
    s = two_spheres(a, 0.5 * a, gap=0.1 * a)
    s.v[1] = (1e-3, 0, 0)  # separating at fixed velocity, positions frozen
    params = LubricationParams(viscosity=ETA, shear=False, rolling=False, twist=False)
    li, lj = np.array([0]), np.array([1])
    f = np.zeros(1)
    kn = LAW.stiffness * 2 * a * 0.5 * a / (1.5 * a)
    abar = 0.75 * a
    nu = 1.5 * math.pi * ETA * abar**2 / (0.1 * a)
    t_relax = nu / kn
    dt = t_relax / 1000
    for _ in range(1000):
        kernel_call(s, li, lj, f, dt, params)
    expected = nu * 1e-3 * (1 - math.exp(-1.0))
    assert f[0] == pytest.approx(expected, rel=2e-3)  # O(dt) error of backward Euler
    for _ in range(20000):
        kernel_call(s, li, lj, f, dt, params)
    assert f[0] == pytest.approx(nu * 1e-3, rel=1e-6)


def random_pair(rng, ratio=2.0):
    a1 = 0.02
    a2 = a1 * ratio
    normal = rng.normal(size=3)
    s = two_spheres(a1, a2, gap=rng.uniform(0.001, 0.3) * a1, normal=normal)
    return s


ALL_ON = dict(viscosity=ETA, normal=True, shear=True, rolling=True, twist=True)


@pytest.mark.parametrize("model", ["frankel_acrivos", "jeffrey_onishi"])
def test_v2_rigid_body_motion_gives_nothing(model):
    rng = np.random.default_rng(5)
    params = LubricationParams(**ALL_ON, shear_model=model)
    for _ in range(50):
        s = random_pair(rng, ratio=rng.uniform(1, 2))
        vel, spin = rng.normal(size=3), rng.normal(size=3) * 20
        centre = s.x.mean(axis=0)
        s.v[:] = vel + np.cross(spin, s.x - centre)
        s.omega[:] = spin
        f = np.zeros(1)
        force, torque, _ = kernel_call(s, np.array([0]), np.array([1]), f, 1e-4, params)
        assert np.abs(force).max() < 1e-12 * ETA and np.abs(torque).max() < 1e-13 * ETA


TERM_SETS = {
    "all": ALL_ON,
    # each term alone: a small energy creation by one term must not hide behind the
    # dissipation of the others
    "shear": dict(viscosity=ETA, normal=False, shear=True, rolling=False, twist=False),
    "normal": dict(viscosity=ETA, normal=True, shear=False, rolling=False, twist=False),
    "rolling": dict(viscosity=ETA, normal=False, shear=False, rolling=True, twist=False),
    "twist": dict(viscosity=ETA, normal=False, shear=False, rolling=False, twist=True),
}


@pytest.mark.parametrize("terms", TERM_SETS)
@pytest.mark.parametrize("model", ["frankel_acrivos", "jeffrey_onishi"])
@pytest.mark.parametrize("near_rolling", [False, True])
def test_v2_dissipation_and_balance(terms, model, near_rolling):
    rng = np.random.default_rng(6)
    params = LubricationParams(**TERM_SETS[terms], shear_model=model)
    for _ in range(200):
        s = random_pair(rng, ratio=2.0)
        s.v[:] = rng.normal(size=(2, 3)) * 0.1
        s.omega[:] = rng.normal(size=(2, 3)) * 5
        if near_rolling:  # a_1 ω_1 + a_2 ω_2 ≈ 0: surfaces roll, v_t is small
            s.omega[1] = -s.radius[0] / s.radius[1] * s.omega[0] + rng.normal(size=3) * 0.05
            s.v[1] = s.v[0] + rng.normal(size=3) * 1e-3
        f = np.zeros(1)
        force, torque, _ = kernel_call(s, np.array([0]), np.array([1]), f, 1e-4, params)
        power = np.sum(force * s.v) + np.sum(torque * s.omega)
        scale = np.sum(np.abs(force * s.v)) + np.sum(np.abs(torque * s.omega))
        assert power <= 1e-12 * scale
        np.testing.assert_allclose(force[0], -force[1], atol=1e-14 * np.abs(force).max())
        moment = np.cross(s.x, force).sum(axis=0) + torque.sum(axis=0)
        assert np.abs(moment).max() <= 1e-12 * (np.abs(torque).max() + np.abs(force).max())


def test_maxwell_history_survives_reselection():
    rng = np.random.default_rng(8)
    from suspsim.testing import random_cluster

    s = random_cluster(80, 3, spread=0.12)
    lub = lubrication()
    sim = Simulation(s, Contacts(LAW, SKIN), PlateControl(pressure=1.0, servo_speed=0.0),
                     terms=(lub,))
    sim.compute_forces()
    before = dict(zip(zip(lub.li.tolist(), lub.lj.tolist()), lub.f_normal.tolist()))
    assert np.count_nonzero(lub.f_normal) > 10
    s.x += rng.normal(size=s.x.shape) * 1e-6  # tiny motion: the same pairs are selected
    lub.on_remesh(sim, sim.remesh.remesh(s))
    after = dict(zip(zip(lub.li.tolist(), lub.lj.tolist()), lub.f_normal.tolist()))
    assert before == after


def test_default_rolling_lead_is_three_fifths():
    """Decision: the rolling coefficient's lead defaults to 3/5 (Jeffrey & Onishi's exact
    pure-rolling value); 3/2 (the paper's print) and 3/20 (YADE) stay selectable."""
    from suspsim.config import RunConfig
    from suspsim.spec import resolve

    cfg = RunConfig.model_validate({"loading": {"viscous_number": 0.2}})
    params = resolve(cfg).term("lubrication")
    assert params.rolling_coefficient == 0.6 == LubricationParams(viscosity=1.0).rolling_coefficient
    a, h = 0.025, 0.001
    lg = math.log(a / h)
    for lead in (0.6, 1.5, 0.15):
        expected = math.pi * ETA * a**3 * (lead * lg + 63 / 500 * (h / a) * lg)
        assert kl.rolling_coefficient(ETA, a, h, lead) == pytest.approx(expected, rel=1e-14)
