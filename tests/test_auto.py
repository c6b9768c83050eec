"""numerics.lubrication_integration = "auto" (integrators.AutoDashpots): the choice between
explicit and backward-Euler dashpots at each time-step estimate, its hysteresis, the
claim/release of the dashpots on a switch, bit-for-bit resume, the configuration and what
a run records of it."""

import json

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from suspsim.cli import app
from suspsim.config import Material, RunConfig
from suspsim.engine import PlateControl, Simulation
from suspsim.integrators import AutoDashpots, IntegratorParams, make_integrator
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.lubrication import Lubrication, LubricationParams
from suspsim.testing import random_cluster

LAW = ContactLaw.from_material(Material(roughness=0.01, roughness_mode="threshold"))
ETA = 98.0  # η of the reference set-up at I_v = 0.2 [Pa s]
SKIN = 0.005  # Verlet skin [m]
VISCOUS = 100 * ETA  # the viscous limits bind: dt_e several times below dt_i
NEARLY_DRY = ETA / 1e4  # they do not: dt_e = dt_i to a fraction of a percent


def params(eta, **kw):
    kw = {"normal": True, "shear": True, "rolling": True, "twist": True,
          "rolling_coefficient": 0.6, "pairs": "cutoff", "cutoff": 1.0, **kw}
    return LubricationParams(viscosity=eta, **kw)


def simulation(eta, scheme="auto", seed=6, **kw):
    s = random_cluster(20, seed, spread=0.08)
    # the plates held at their height, far from the cluster, but sliding: γ̇ counts strain
    plates = PlateControl(pressure=1.0, shear_rate=1.0, servo_speed=0.0)
    return Simulation(s, Contacts(LAW, SKIN), plates,
                      terms=(Lubrication(params(eta, **kw), LAW),),
                      integrator=make_integrator(IntegratorParams(scheme, 1e-8)))


def ratio(sim):
    """dt_i / dt_e at sim's current positions."""
    dt_explicit, dt_implicit = sim.time_step.estimates(sim)
    return dt_implicit / dt_explicit


@pytest.mark.parametrize("eta,scheme", [(VISCOUS, "implicit"), (NEARLY_DRY, "explicit")])
def test_chooses_by_the_cost_per_unit_strain_and_runs_that_scheme(eta, scheme):
    """Where the viscous limits bind (r = dt_i/dt_e well above the cost ratio R) auto takes
    the backward-Euler dashpots, where they do not (r ≈ 1 < R) the explicit ones; a run
    that never switches is the chosen scheme's run bit for bit (same dt, same forces)."""
    auto = simulation(eta)
    r, cost = ratio(auto), auto.integrator.cost_ratio()
    # the state points are what the test says they are
    assert r > 3 * cost if scheme == "implicit" else r < 1.01
    implicit = scheme == "implicit"
    assert auto.integrator.implicit is implicit
    assert auto.terms[1].claimed is implicit
    plain = simulation(eta, scheme)
    assert auto.dt == plain.dt
    for _ in range(40):
        auto.step()
        plain.step()
    assert auto.integrator.switches == 0
    np.testing.assert_array_equal(auto.state.x, plain.state.x)
    np.testing.assert_array_equal(auto.state.omega, plain.state.omega)
    stats = auto.statistics()
    assert stats["auto_implicit_step_fraction"] == (1.0 if implicit else 0.0)
    assert stats["auto_implicit_strain_fraction"] == (1.0 if implicit else 0.0)
    assert ("solver_iterations_per_step" in stats) is implicit


def test_the_estimate_gives_both_steps():
    """dt_e is the explicit scheme's estimate, dt_i the implicit one's, whichever scheme
    runs now (the normal element off: its bound k_n dt would depend on the current dt)."""
    auto = simulation(VISCOUS, normal=False)
    explicit = simulation(VISCOUS, "explicit", normal=False)
    implicit = simulation(VISCOUS, "implicit", normal=False)
    both = auto.time_step.estimates(auto)
    assert both == (explicit.time_step.estimate(explicit), implicit.time_step.estimate(implicit))
    assert both[1] > 3 * both[0]


def test_hysteresis_keeps_the_scheme_inside_its_band():
    """r = dt_i/dt_e oscillating by ±15 % around the break-even R: the first choice is the
    cheaper one, then no switch (the band is ±HYSTERESIS); without the band it would flip at
    every estimate. Beyond the band it switches."""
    auto = AutoDashpots()
    cost = auto.cost_ratio()
    assert auto.HYSTERESIS > 1.15
    wobble = [cost * f for f in (1.15, 0.87, 1.15, 0.87, 1.15, 0.87)]

    def run(band):
        auto.implicit, auto.HYSTERESIS, chosen = None, band, []
        for r in wobble:
            auto.implicit = auto.choose(1.0, r)
            chosen.append(auto.implicit)
        return chosen

    assert run(AutoDashpots.HYSTERESIS) == [True] * 6
    assert run(1.0) == [True, False] * 3
    auto.HYSTERESIS = AutoDashpots.HYSTERESIS
    auto.implicit = True
    assert not auto.choose(1.0, 0.99 * cost / auto.HYSTERESIS)
    auto.implicit = False
    assert auto.choose(1.0, 1.01 * cost * auto.HYSTERESIS)
    assert not auto.choose(1.0, 0.99 * cost * auto.HYSTERESIS)


def test_cost_ratio_follows_the_solver_iterations():
    """R grows with the mean conjugate-gradient iterations counted so far (not timings)."""
    auto = AutoDashpots()
    before = auto.cost_ratio()
    auto.solver_calls, auto.solver_iterations = 10, 60
    assert auto.cost_ratio() == pytest.approx(auto.STEP_COST + 6 * auto.ITERATION_COST)
    assert auto.cost_ratio() > before


def test_a_switch_releases_and_claims_the_dashpots():
    """Forced by the cost ratio: to explicit, the term computes its dashpots with its other
    forces (no table, its viscous limits back in dt); back to implicit, it tabulates them
    again and the solve starts cold."""
    sim = simulation(VISCOUS, normal=False)
    lub, auto = sim.terms[1], sim.integrator
    for _ in range(10):
        sim.step()
    assert auto.implicit and auto._du_guess.shape[0] == sim.state.n
    dt_implicit = sim.dt
    auto.STEP_COST = 1e6  # an implicit step now never pays
    sim.dt_stale = True
    sim.compute_forces()
    assert not auto.implicit and not lub.claimed and auto.terms == []
    assert auto.switches == 1
    assert sim.dt == sim.time_step.estimates(sim)[0] < dt_implicit / 3
    # the explicit step's forces are the explicit scheme's: the integrator adds nothing
    assert auto.step_forces(sim, 0.0)[0] is sim.force
    sim.advance()
    for _ in range(10):
        sim.step()
    del auto.STEP_COST
    sim.dt_stale = True
    sim.update_dt()
    assert auto.implicit and lub.claimed and auto.terms == [lub] and auto.switches == 2
    assert auto._du_guess.shape[0] == 0 and auto._preconditioner is None  # cold start
    assert sim.dt == sim.time_step.estimates(sim)[1]
    calls = auto.solver_calls
    sim.step()
    assert auto.solver_calls == calls + 1
    stats = sim.statistics()
    assert stats["auto_implicit_step_fraction"] == pytest.approx(11 / 22)
    assert 0 < stats["auto_implicit_strain_fraction"] < 1
    assert stats["auto_switches"] == 2


@pytest.mark.parametrize("case", ["implicit", "explicit", "switched"])
def test_resume_is_identical(case):
    """A checkpointed and restored run continues bit for bit: the scheme, the counters the
    choice depends on and the solver's start are in the integrator's checkpoint ('switched':
    checkpointed while explicit after a forced switch, then switching back after the
    restore; the restored twin is built implicit and must take the checkpoint's scheme)."""
    eta = NEARLY_DRY if case == "explicit" else VISCOUS
    a = simulation(eta)
    for _ in range(20):
        a.step()
    if case == "switched":
        a.integrator.STEP_COST = 1e6
        a.dt_stale = True
        for _ in range(5):
            a.step()
        assert not a.integrator.implicit
        del a.integrator.STEP_COST
    snap = a.checkpoint()
    b = simulation(eta)
    assert b.integrator.implicit is (case != "explicit")
    b.restore(snap)
    assert b.integrator.implicit is a.integrator.implicit
    assert b.terms[1].claimed is a.terms[1].claimed
    for sim in (a, b):
        if case == "switched":
            sim.dt_stale = True
        for _ in range(20):
            sim.step()
    np.testing.assert_array_equal(a.state.x, b.state.x)
    np.testing.assert_array_equal(a.state.omega, b.state.omega)
    assert a.dt == b.dt
    assert a.statistics() == b.statistics()
    if case == "switched":
        assert a.integrator.implicit and a.integrator.switches == 2


def test_configuration():
    """'auto' is accepted and is a run of its own; the default and its id stay as they were;
    the Maxwell element in the solve is refused with it, as with the other non-backward-Euler
    schemes."""
    auto = RunConfig.model_validate({"numerics": {"lubrication_integration": "auto"}})
    default = RunConfig()
    assert default.numerics.lubrication_integration == "implicit"
    assert auto.run_id != default.run_id
    assert IntegratorParams.from_config(auto.numerics).scheme == "auto"
    with pytest.raises(ValueError, match="maxwell_in_solve"):
        RunConfig.model_validate({"numerics": {"lubrication_integration": "auto",
                                               "maxwell_in_solve": True}})
    with pytest.raises(ValueError, match="Maxwell"):
        make_integrator(IntegratorParams("auto", maxwell=True))


def test_maxwell_in_solve_with_auto_exits_2(write_toml):
    path = write_toml('name = "bad"\n[base.numerics]\nlubrication_integration = "auto"\n'
                      "maxwell_in_solve = true\n")
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    assert "maxwell_in_solve" in result.output and "'auto'" in result.output


CAMPAIGN = """
name = "auto"
[base]
seed = 4
[base.geometry]
n_particles = 200
[base.loading]
strain = 0.3
[base.hydrodynamics]
rolling = false
twist = false
[base.numerics]
lubrication_integration = "auto"
[base.output]
steady_min_strain = 0.05
snapshots = false
[[series]]
name = "iv"
viscous_number = [0.2, 0.002]
"""


def test_the_run_dataset_records_the_schemes(tmp_path, write_toml, packing_cache):
    """suspsim run: at I_v = 0.2 the run is implicit throughout, at 0.002 explicit
    throughout, and the dataset says so (the attributes are declared in suspsim.schema)."""
    from suspsim import campaign as camp
    from suspsim.campaign_file import load_campaign

    c = load_campaign(write_toml(CAMPAIGN))
    out = tmp_path / "out"
    (out / "packings").mkdir(parents=True)
    for p in packing_cache.glob("*.npz"):  # share the session's packings
        (out / "packings" / p.name).symlink_to(p)
    camp.run_campaign(c, out, log=lambda line: None)
    seen = {}
    for path in sorted((out / "runs").glob("*.nc")):
        with xr.open_dataset(path) as ds:
            iv = json.loads(ds.attrs["config"])["loading"]["viscous_number"]
            seen[iv] = {k: ds.attrs[k] for k in ds.attrs if k.startswith(("auto_", "solver"))}
    assert seen[0.2]["auto_implicit_step_fraction"] == 1.0
    assert seen[0.2]["auto_switches"] == 0 and seen[0.2]["solver_iterations_per_step"] > 0
    assert seen[0.002]["auto_implicit_step_fraction"] == 0.0
    assert seen[0.002]["auto_implicit_strain_fraction"] == 0.0
    assert "solver_iterations_per_step" not in seen[0.002]
