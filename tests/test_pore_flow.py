"""The DEM-PFV force term in the engine: kinematic checks, the start of a coupled shear
(negative pore pressure, stress balance with the fluid share) and bit-exact resume."""

import numpy as np
import pytest

from suspsim import packings, runner
from suspsim.engine import PlateControl, Simulation
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.pore_flow import PoreFlow, PoreFlowParams
from suspsim.schema import STRESS_TERMS
from suspsim.spec import resolve
from suspsim.testing import small_run_config

COUPLED = {"rolling": False, "twist": False, "pore_pressure": True,
           "permeability_factor": 100.0}


@pytest.fixture(scope="module")
def packing(packing_cache):
    cfg = small_run_config(n_particles=200, viscous_number=0.2, hydrodynamics=COUPLED)
    return cfg, packings.prepare(resolve(cfg), packing_cache)


def still_simulation(cfg, packing):
    state = packing.state(cfg.material.density)
    term = PoreFlow(PoreFlowParams(viscosity=100.0, alpha=1.0))
    sim = Simulation(state, Contacts(ContactLaw.from_material(cfg.material), 0.005),
                     PlateControl(pressure=750.0, servo_speed=0.0), terms=(term,))
    return sim, term


def test_rigid_translation_gives_no_pore_pressure(packing):
    sim, term = still_simulation(*packing)
    motion = np.array([0.3, 0.0, 0.2])  # spheres and plates move together
    sim.state.v[:] = motion
    sim.v_bottom[:] = motion
    sim.v_top[:] = motion
    sim.compute_forces()
    scale = 100.0 * 0.3 / 0.025  # η v / a, a pressure scale [Pa]
    assert np.abs(term.pressure).max() < 1e-9 * scale


def test_dilation_sucks_fluid_in_and_pulls_the_plate(packing):
    sim, term = still_simulation(*packing)
    s = sim.state
    rate = 0.1  # 1/s: affine vertical expansion, top plate moving up
    s.v[:, 1] = rate * s.x[:, 1]
    s.plate_vy = sim.v_top[1] = rate * s.height
    sim.compute_forces()
    assert term.sample(sim)["pore_pressure"] < 0
    assert (term.pressure <= 1e-9).mean() > 0.99  # suction nearly everywhere
    assert term.plate_load()[1, 1] < 0  # the fluid holds the top plate back
    sig = term.stress_parts(sim)["fluid"]
    assert sig[1, 1] < 0  # suction: a tensile (negative) compression-positive share


def test_coupled_shear_start_negative_pressure_and_stress_balance(packing):
    cfg, pk = packing
    cfg = small_run_config(n_particles=200, strain=0.25, viscous_number=0.2,
                           hydrodynamics=COUPLED)
    samples, sim = runner.shear(resolve(cfg), pk)
    late = samples["strain"] > 0.05
    assert samples["pore_pressure"][late].max() < 0  # dilation sucks fluid in
    # the fluid share of sigma_yy is the mean pore pressure (the drag adds little)
    np.testing.assert_allclose(samples["sigma_yy_fluid"][late], samples["pore_pressure"][late],
                               rtol=0.05)
    total = sum(samples[f"tau_{t}"][late] for t in STRESS_TERMS)
    assert abs(total.mean() / samples["T_x"][late].mean() - 1) < 0.06
    # the peak shear stress of the coupled start is far above the uncoupled steady value
    assert samples["T_x"].max() > 3 * 1.6 * cfg.rates().pressure


def test_resume_with_pore_pressure_is_bit_exact(packing):
    cfg, pk = packing
    cfg = small_run_config(n_particles=200, strain=0.03, viscous_number=0.2,
                           hydrodynamics=COUPLED)
    whole = runner.ShearRun(resolve(cfg), pk)
    whole.run()
    first = runner.ShearRun(resolve(cfg), pk)
    snaps = []
    first.run(checkpoint=lambda r: snaps.append(r.checkpoint()), checkpoint_every=0.0)
    assert len(snaps) > 2
    resumed = runner.ShearRun(resolve(cfg), pk)
    resumed.restore(snaps[len(snaps) // 2])
    resumed.run()
    for name in ("T_x", "T_y", "pore_pressure", "phi"):
        np.testing.assert_array_equal(resumed.recorder.arrays()[name],
                                      whole.recorder.arrays()[name], err_msg=name)


def test_checkpoint_without_the_drag_mode_resumes(packing):
    """Checkpoints written before the drag-rate estimate kept its dominant mode (16 Dec)
    lack it: the run resumes from them, starting the next estimate afresh."""
    cfg, pk = packing
    cfg = small_run_config(n_particles=200, strain=0.02, viscous_number=0.2,
                           hydrodynamics=COUPLED)
    first = runner.ShearRun(resolve(cfg), pk)
    snaps = []
    first.run(checkpoint=lambda r: snaps.append(r.checkpoint()), checkpoint_every=0.0)
    old = {k: v for k, v in snaps[len(snaps) // 2].items()
           if not k.endswith(PoreFlow._DRAG)}
    assert len(old) == len(snaps[0]) - len(PoreFlow._DRAG)
    resumed = runner.ShearRun(resolve(cfg), pk)
    resumed.restore(old)
    resumed.run()
    assert resumed.recorder.arrays()["strain"][-1] >= 0.02 - 1e-9
    assert np.all(np.isfinite(resumed.recorder.arrays()["pore_pressure"]))


def test_drag_rate_estimate_matches_the_dense_eigenvalue(packing):
    cfg, pk = packing
    sim, term = still_simulation(cfg, pk)
    free = sim.state.group == 0
    k = int(free.sum())
    mass = sim.state.mass[free]
    # dense M^-1/2 D M^-1/2 from the operator, column by column
    dense = np.empty((3 * k, 3 * k))
    for col in range(3 * k):
        e = np.zeros(3 * k)
        e[col] = 1.0 / np.sqrt(mass[col // 3])
        dense[:, col] = (term.drag_operator(sim, e.reshape(k, 3))[0].ravel()
                         * np.sqrt(np.repeat(mass, 3)))
    eig = np.linalg.eigvals(dense)
    dominant = eig[np.argmax(np.abs(eig))]
    assert abs(dominant.imag) < 1e-6 * abs(dominant)  # a real decay rate
    assert dominant.real > 0  # dissipative
    exact = abs(dominant)
    estimate = term.drag_rate(sim, cold=True)  # from the random start
    print(f"drag rate: power iteration {estimate:.6g} 1/s, dense {exact:.6g} 1/s")
    assert abs(estimate / exact - 1) < 0.1
    # from its own dominant mode: a few iterations, at least as close
    before = term.drag_iterations
    again = term.drag_rate(sim)
    assert term.drag_iterations - before <= 3
    assert abs(again / exact - 1) <= abs(estimate / exact - 1) + 1e-3
    # and the time step honours it
    assert sim.time_step.critical_dt(sim) <= 1.0 / estimate * (1 + 1e-12)


def test_drag_limit_covers_a_light_top_plate(packing):
    """The top plate's own drag mode (it and its glued layer squeezing the fluid) enters the
    drag-rate estimate: with a plate 100 times lighter than its glued layer at α = 0.01 the
    plate's rate is ~30 times the spheres', and a time step from the spheres alone lets the
    explicit coupling blow up within ~10 steps (benchmarks/pfv_stability.py)."""
    cfg, pk = packing
    glued = float(pk.state(cfg.material.density).mass[pk.group == 2].sum())
    hydro = dict(COUPLED, permeability_factor=0.01)
    cfg = small_run_config(n_particles=200, viscous_number=0.2, hydrodynamics=hydro,
                           plate_mass=0.01 * glued)
    run = runner.ShearRun(resolve(cfg), pk)
    sim = run.sim
    term = next(t for t in sim.terms if isinstance(t, PoreFlow))
    # the plate mode alone: unit y velocity of the plate body, all else at rest
    _, plate_rate = term.drag_operator(sim, np.zeros((int((sim.state.group == 0).sum()), 3)),
                                       1.0)
    assert term._lambda > 0.9 * plate_rate > 0  # the estimate sees the plate's mode
    assert sim.dt * plate_rate < 0.5  # well inside the explicit limit dt λ < 2
    scale = sim.state.plate_speed
    for _ in range(60):
        sim.step()
    assert np.isfinite(sim.state.v).all()
    assert np.abs(sim.state.v).max() < 10 * scale
    assert abs(sim.state.plate_vy) < 10 * scale
