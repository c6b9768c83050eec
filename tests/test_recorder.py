"""The recorder's bookkeeping: the glued layers' stress goes to the term that exerts it,
φ_contact uses the contact law's radius."""

import numpy as np
import pytest

from suspsim.config import Material
from suspsim.engine import PlateControl, Simulation
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.lubrication import Lubrication, LubricationParams
from suspsim.recorder import Recorder
from suspsim.state import FREE, TOP, State

A = 0.025  # m


def glued_pair(roughness_mode: str = "threshold", gap: float = 0.2 * A) -> Simulation:
    """A free sphere below a sphere glued to the top plate, approaching it: no contact
    (gap > ε), only lubrication acts between them."""
    x = np.array([[0.5, 0.5, 0.5], [0.5, 0.5 + 2 * A + gap, 0.5]])
    s = State.from_spheres(x, np.full(2, A), 2500.0, 1.0, 1.0, x[1, 1] + A * 1.01,
                           group=np.array([FREE, TOP]))
    s.v[0] = (0.01, 0.05, 0.0)  # towards the glued sphere, and sliding past it
    law = ContactLaw.from_material(Material(roughness_mode=roughness_mode))
    lub = Lubrication(LubricationParams(viscosity=50.0, pairs="cutoff", cutoff=1.0), law)
    sim = Simulation(s, Contacts(law, 0.005), PlateControl(pressure=750.0, servo_speed=0.0),
                     terms=(lub,))
    sim.compute_forces()
    return sim


def sample(sim: Simulation) -> dict[str, float]:
    rec = Recorder(viscosity=50.0, density=2500.0, mean_diameter=2 * A, band=0.6, bins=4)
    rec.sample(sim)
    return {k: v[-1] for k, v in rec.data.items()}


def test_glued_layer_stress_is_booked_to_the_force_that_acts():
    """The force holding the glued sphere is here pure lubrication: it must appear in the
    lubrication shares, not in the contact share (which booked every glued force once)."""
    sim = glued_pair()
    assert sim.contacts.n_contacts.sum() == 0 and np.abs(sim.force).max() > 0
    row = sample(sim)
    assert row["tau_contact"] == 0.0 and row["sigma_yy_contact"] == 0.0
    assert abs(row["sigma_yy_lub_normal"]) > 0 and abs(row["tau_lub_shear"]) > 0


def test_glued_layer_shares_add_up_to_the_constraint_force():
    """Σ over shares of the glued moment is Σ (m a − F) ⊗ l: nothing lost, nothing twice."""
    from suspsim import observables as obs

    sim = glued_pair()
    s = sim.state
    s.plate_accel[:] = (0.3, -0.2, 0.0)
    parts = {share: -obs.glued_moment(s, f) for term in sim.terms
             for share, f in term.glued_forces(sim).items()}
    total = sum(parts.values()) + obs.glued_moment(s, obs.glued_inertia(s))
    expected = obs.glued_moment(s, obs.glued_inertia(s) - sim.force)
    np.testing.assert_allclose(total, expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("mode,factor", [("threshold", 1 + 0.5 * 0.035), ("offset", 1.0)])
def test_phi_contact_uses_the_contact_radius_of_the_mode(mode, factor):
    row = sample(glued_pair(mode))
    assert row["phi_contact"] == pytest.approx(row["phi"] * factor**3, rel=1e-12)
