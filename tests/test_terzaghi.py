"""V4: Terzaghi consolidation of a packing drained at the top (PFV coupled with DEM).

The oedometric modulus E_oed comes from a dry load step, the permeability k from the
pressure solver (V3) on the same packing; c_v = k E_oed / η, T_v = c_v t / H², and the
settlement ratio must follow U(T_v) = 1 − Σ (2/M²) exp(−M² T_v), M = (2m+1)π/2.
"""

import math

import numpy as np
import pytest

from suspsim import packings
from suspsim.engine import PlateControl, Simulation
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.pfv.geometry import conductances, pore_geometry
from suspsim.physics.pfv.solver import PressureSolver
from suspsim.physics.pfv.triangulation import triangulate
from suspsim.physics.pore_flow import PoreFlow, PoreFlowParams
from suspsim.physics.remesh import RemeshPolicy
from suspsim.spec import resolve
from suspsim.state import TOP
from suspsim.testing import small_run_config

P, LOAD = 750.0, 150.0  # Pa: initial normal stress and the sudden step on the top plate


def terzaghi(tv: float) -> float:
    m = np.arange(200)
    big_m = (2 * m + 1) * math.pi / 2
    return float(1 - np.sum(2 / big_m**2 * np.exp(-(big_m**2) * tv)))


def settled(cfg, packing, law):
    """The packing at rest under P (dry, damped), ready for a load step."""
    state = packing.state(cfg.material.density)
    plates = PlateControl(pressure=P, plate_mass=float(state.mass[state.group == TOP].sum()))
    sim = Simulation(state, Contacts(law, 0.005), plates, damping=0.3)
    for _ in range(3000):
        sim.step()
    return sim


def consolidation(n_particles: int, tv_end: float, tmp_path) -> tuple[np.ndarray, np.ndarray]:
    """(T_v [k], U [k]) of a consolidation run, with U from the dry final settlement."""
    cfg = small_run_config(n_particles=n_particles)
    packing = packings.prepare(resolve(cfg), tmp_path)
    law = ContactLaw.from_material(cfg.material)
    dry = settled(cfg, packing, law)
    h0 = dry.state.height
    dry.plates.pressure = P + LOAD
    for k in range(40000):
        dry.step()
        if k > 2000 and abs(dry.state.plate_vy) < 1e-7:
            break
    e_oed = LOAD * h0 / (h0 - dry.state.height)
    # permeability across the plates of the loaded-at-P packing (η = 1, α = 1)
    s = dry.state
    tri = triangulate(s.x, s.radius, s.length, s.width, s.height)
    geom = pore_geometry(tri)
    solver = PressureSolver(tri, geom, conductances(geom, 1.0, 1.0),
                            {"top": ("pressure", 1.0), "bottom": ("pressure", 0.0)})
    flux = abs(solver.plate_flux(solver.solve(np.zeros(geom.n_pores)), "top"))
    k_perm = flux * s.height / s.area
    # η such that T_v = 1 takes 2 s, far slower than the packing's elastic waves
    cv = h0**2 / 2.0
    eta = k_perm * e_oed / cv
    sim = settled(cfg, packing, law)
    sim.damping = 0.0
    sim.add_term(PoreFlow(PoreFlowParams(viscosity=eta, alpha=1.0)), RemeshPolicy(interval=2000))
    h_start, t_start = sim.state.height, sim.state.time
    sim.plates.pressure = P + LOAD
    final = LOAD * h_start / e_oed
    tv, u = [], []
    while (sim.state.time - t_start) * cv / h_start**2 < tv_end:
        sim.step()
        if sim.n_steps % 50 == 0:
            tv.append((sim.state.time - t_start) * cv / h_start**2)
            u.append((h_start - sim.state.height) / final)
    return np.array(tv), np.array(u)


def check(tv, u, points):
    for point in points:
        got = u[np.argmin(abs(tv - point))]
        assert got == pytest.approx(terzaghi(point), rel=0.10), f"T_v = {point}"


def test_v4_terzaghi_fast(tmp_path):
    tv, u = consolidation(300, 0.9, tmp_path)
    check(tv, u, (0.2, 0.85))


@pytest.mark.validation
def test_v4_terzaghi_full(tmp_path):
    tv, u = consolidation(1000, 1.6, tmp_path)
    check(tv, u, (0.2, 0.5, 0.85, 1.5))  # after the early dynamic transient (V4)
