"""Contact law of docs/model.md §3 against hand values; action-reaction over a random cluster."""

import math

import numpy as np
import pytest

from suspsim import testing
from suspsim.config import Material
from suspsim.physics.contact import ContactLaw
from suspsim.testing import random_cluster, two_spheres

A1, A2 = 0.02, 0.03
KAPPA = 5e5
KN = KAPPA * 2 * A1 * A2 / (A1 + A2)  # 12000 N/m
EPS = 0.035 * 0.5 * (A1 + A2)


def make_law(**kw):
    """The contact law of a Material; threshold mode unless the test says otherwise (the
    hand values below are threshold-mode values)."""
    return ContactLaw.from_material(Material(**{"roughness_mode": "threshold", **kw}))


def simulation(s, law=None):
    return testing.simulation(s, law or make_law())


def test_normal_force_hand_value():
    s = two_spheres(A1, A2, gap=0.4 * EPS)
    sim = simulation(s)
    sim.compute_forces()
    expected = KN * (EPS - 0.4 * EPS)  # δ = ε − h
    np.testing.assert_allclose(sim.force[0], [-expected, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(sim.force[1], [expected, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(sim.torque, 0, atol=1e-15)


def test_roughness_threshold_contact_begins_at_eps():
    sim = simulation(two_spheres(A1, A2, gap=EPS * (1 + 1e-9)))
    sim.compute_forces()
    assert np.all(sim.force == 0)
    sim = simulation(two_spheres(A1, A2, gap=EPS * (1 - 1e-6)))
    sim.compute_forces()
    np.testing.assert_allclose(sim.force[1, 0], KN * EPS * 1e-6, rtol=1e-6)


def test_offset_mode_contact_begins_at_touching():
    sim = simulation(two_spheres(A1, A2, gap=0.5 * EPS), law=make_law(roughness_mode="offset"))
    sim.compute_forces()
    assert np.all(sim.force == 0)
    sim = simulation(two_spheres(A1, A2, gap=-0.1 * EPS), law=make_law(roughness_mode="offset"))
    sim.compute_forces()
    np.testing.assert_allclose(sim.force[1, 0], KN * 0.1 * EPS, rtol=1e-9)


def test_tangential_spring_from_sliding_and_from_spin():
    h = 0.5 * EPS
    s = two_spheres(A1, A2, gap=h)
    u = 1e-3
    s.v[1] = (0, u, 0)  # j slides along +y relative to i
    sim = simulation(s)
    sim.dt = 1e-4
    sim.compute_forces()
    ks = 0.5 * KN
    f = ks * u * sim.dt  # slip at the contact point is exactly Δv_t (v_t scaled by (A+h)/A)
    np.testing.assert_allclose(sim.force[0], [-KN * (EPS - h), f, 0], rtol=1e-10)
    lever = (A1 + A2 + h) / (A1 + A2)
    np.testing.assert_allclose(sim.torque[0], [0, 0, A1 * lever * f], rtol=1e-10)
    np.testing.assert_allclose(sim.torque[1], [0, 0, A2 * lever * f], rtol=1e-10)

    # spin of sphere 0 about z: its contact point moves at λ_0 w along +y
    s = two_spheres(A1, A2, gap=h)
    w = 0.2
    s.omega[0] = (0, 0, w)
    sim = simulation(s)
    sim.dt = 1e-4
    sim.compute_forces()
    np.testing.assert_allclose(sim.force[0, 1], -ks * A1 * lever * w * sim.dt, rtol=1e-10)


def test_rolling_without_slip_loads_no_spring():
    # a_1 ω_1 + a_2 ω_2 = 0 with no translation: the surfaces roll on each other
    s = two_spheres(A1, A2, gap=0.5 * EPS)
    s.omega[0] = (0, 0, 0.3)
    s.omega[1] = (0, 0, -0.3 * A1 / A2)
    sim = simulation(s)
    sim.dt = 1e-4
    sim.compute_forces()
    assert abs(sim.force[0, 1]) < 1e-14


def test_coulomb_cap():
    h = 0.5 * EPS
    s = two_spheres(A1, A2, gap=h)
    s.v[1] = (0, 0, 0.05)
    sim = simulation(s)
    sim.dt = 1e-3
    for _ in range(200):  # keep positions fixed, only load the spring
        sim.compute_forces()
    fn = KN * (EPS - h)
    np.testing.assert_allclose(sim.force[0, 2], math.tan(math.radians(30)) * fn, rtol=1e-12)


def test_spring_resets_when_contact_opens():
    s = two_spheres(A1, A2, gap=0.5 * EPS)
    s.v[1] = (0, 0.01, 0)
    sim = simulation(s)
    sim.compute_forces()
    assert np.abs(sim.contacts.fs).max() > 0
    s.x[1, 0] += 2 * EPS
    sim.compute_forces()
    assert np.all(sim.contacts.fs == 0)
    s.x[1, 0] -= 2 * EPS
    s.v[1] = 0
    sim.compute_forces()
    assert np.all(sim.force[:, 1] == 0)


def test_plate_contact_hand_value():
    a = 0.025
    from suspsim.state import State
    s = State.from_spheres(np.array([[0.5, a + 0.2 * 0.035 * a, 0.5]]), np.array([a]),
                           2500.0, 1.0, 1.0, 1.0)
    sim = simulation(s)
    s.v[0] = (0.01, 0, 0)  # slides over the bottom plate at rest
    sim.dt = 1e-4
    sim.compute_forces()
    kn = 2 * KAPPA * a
    fn = kn * 0.8 * 0.035 * a
    ft = 0.5 * kn * 0.01 * sim.dt
    np.testing.assert_allclose(sim.force[0], [-ft, fn, 0], rtol=1e-10)
    np.testing.assert_allclose(sim.contacts.plate_force[0], [ft, -fn, 0], rtol=1e-10)
    # torque a n × f with n = -y: (0,-1,0) × (-ft,0,0) = (0,0,-ft)
    np.testing.assert_allclose(sim.torque[0], [0, 0, -a * ft], rtol=1e-10)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_action_reaction_and_angular_momentum(seed):
    s = random_cluster(150, seed)
    sim = simulation(s)
    sim.dt = 2e-4
    for _ in range(3):  # load tangential springs, rotated between steps
        sim.compute_forces()
        s.x += s.v * sim.dt
    sim.compute_forces()
    assert sim.contacts.n_contacts.sum() > 100
    total = sim.force.sum(axis=0)
    scale = np.abs(sim.force).sum()
    assert np.abs(total).max() < 1e-12 * scale
    moment = np.cross(s.x, sim.force).sum(axis=0) + sim.torque.sum(axis=0)
    assert np.abs(moment).max() < 1e-12 * scale * s.length  # lever arms ≤ box size


def clipped_dashpot_restitution(e: float) -> float:
    """Restitution of a linear spring-dashpot contact that ends when its force (not its
    overlap) vanishes, from the exact damped-oscillator solution; it exceeds e, the value
    of the classical formula (which lets the dashpot pull at the end)."""
    from scipy.optimize import brentq

    zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
    wd = math.sqrt(1 - zeta**2)  # ω0 = 1, v0 = 1

    def overlap_rate(t):
        return math.exp(-zeta * t) * (math.cos(wd * t) - zeta / wd * math.sin(wd * t))

    def force(t):  # k δ + c δ̇ in units of k v0 / ω0
        return math.exp(-zeta * t) * math.sin(wd * t) / wd + 2 * zeta * overlap_rate(t)

    t_end = brentq(force, 0.5 * math.pi / wd, math.pi / wd)
    return -overlap_rate(t_end)


@pytest.mark.parametrize("restitution", [None, 0.5, 0.8])
def test_head_on_collision_restitution(restitution):
    s = two_spheres(A1, A2, gap=EPS + 2e-4)  # just out of contact
    s.v[0] = (0.05, 0, 0)
    s.v[1] = (-0.05, 0, 0)
    sim = simulation(s, law=make_law(restitution=restitution))
    approach = s.v[1, 0] - s.v[0, 0]
    for _ in range(20000):
        sim.step()
        if sim.contacts.n_contacts.sum() == 0 and s.v[1, 0] - s.v[0, 0] > 0:
            break
    e = (s.v[1, 0] - s.v[0, 0]) / -approach
    expected = 1.0 if restitution is None else clipped_dashpot_restitution(restitution)
    # ~15 steps per collision: the explicit scheme is accurate to about 1 %
    np.testing.assert_allclose(e, expected, rtol=0.02)
