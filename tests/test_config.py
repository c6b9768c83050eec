"""Resolution of P, γ̇ and η from the viscous number (docs/model.md §7) and its errors."""

import math

import pytest
from pydantic import ValidationError

from suspsim.config import RunConfig

D, RHO = 0.05, 2500.0


def cfg(**sections):
    return RunConfig.model_validate(sections)


def test_reference_rates_of_model_section_7():
    r = cfg(loading={"viscous_number": 0.2}).rates()
    # I = 0.14: γ̇ = I / (d √(ρ/P)) ≈ 1.53 1/s, η = I_v P / γ̇ ≈ 98 Pa s
    assert r.shear_rate == pytest.approx(0.14 / (D * math.sqrt(RHO / 750.0)))
    assert r.shear_rate == pytest.approx(1.53, rel=0.01)
    assert r.viscosity == pytest.approx(98, rel=0.01)
    assert r.viscous_number == pytest.approx(0.2)


def test_inertial_number_lowered_in_the_viscous_regime():
    r = cfg(loading={"viscous_number": 0.01}).rates()
    inertial = r.shear_rate * D * math.sqrt(RHO / r.pressure)
    assert inertial == pytest.approx(0.05)  # I = 5 I_v below I_v = 0.028
    assert cfg().rates().viscosity == 0.0  # dry by default, at I = 0.005
    assert cfg().rates().shear_rate * D * math.sqrt(RHO / 750.0) == pytest.approx(0.005)


@pytest.mark.parametrize("control,extra", [
    ("viscosity", {}),
    ("shear_rate", {"hydrodynamics": {"viscosity": 50.0}}),
    ("pressure", {"hydrodynamics": {"viscosity": 50.0}, "shear_rate": 2.0}),
])
def test_each_control_realises_the_viscous_number(control, extra):
    loading = {"viscous_number": 0.1, "iv_control": control}
    if "shear_rate" in extra:
        loading["shear_rate"] = extra["shear_rate"]
    r = cfg(loading=loading, **{k: v for k, v in extra.items() if k != "shear_rate"}).rates()
    assert r.viscosity * r.shear_rate / r.pressure == pytest.approx(0.1)
    if control == "shear_rate":
        assert r.viscosity == 50.0 and r.pressure == 750.0
    if control == "pressure":
        assert r.viscosity == 50.0 and r.shear_rate == 2.0


@pytest.mark.parametrize("sections,words", [
    ({"loading": {"viscous_number": 0.1}, "hydrodynamics": {"viscosity": 5.0}},
     "hydrodynamics.viscosity"),
    ({"loading": {"viscous_number": 0.1, "iv_control": "shear_rate"}}, "viscosity > 0"),
    ({"loading": {"viscous_number": 0.1, "iv_control": "pressure", "shear_rate": 1.0,
                  "pressure": 10.0}, "hydrodynamics": {"viscosity": 5.0}}, "loading.pressure"),
    ({"loading": {"viscous_number": 0.1, "iv_control": "pressure"},
      "hydrodynamics": {"viscosity": 5.0}}, "needs loading.shear_rate"),
    ({"loading": {"viscous_number": -0.1}}, "greater than 0"),
])
def test_inconsistent_loading_is_refused(sections, words):
    with pytest.raises(ValidationError, match=words):
        cfg(**sections)


def test_stiffness_relative_to_the_pressure():
    from suspsim.spec import resolve

    cfg = RunConfig.model_validate({"material": {"stiffness_per_pressure": 400.0},
                                    "loading": {"pressure": 3000.0}})
    assert resolve(cfg).law.stiffness == pytest.approx(1.2e6)
    assert resolve(RunConfig()).law.stiffness == 5e5  # the reference κ by default
    with pytest.raises(ValidationError, match="not both"):
        RunConfig.model_validate({"material": {"stiffness": 1e6,
                                               "stiffness_per_pressure": 400.0}})


def test_validate_warns_of_soft_contacts_in_threshold_mode(tmp_path):
    from typer.testing import CliRunner

    from suspsim.cli import app

    path = tmp_path / "soft.toml"
    # κ ε_r / P = 5e5 · 0.035 / 3000 = 5.8 < 25
    path.write_text('name = "soft"\n[base.material]\nroughness_mode = "threshold"\n'
                    "[base.loading]\npressure = 3000.0\n")
    result = CliRunner().invoke(app, ["validate", str(path)])
    assert result.exit_code == 0 and "κ ε_r / P = 5.83" in result.output
    path.write_text('name = "rigid"\n[base.material]\nroughness_mode = "threshold"\n'
                    "stiffness_per_pressure = 1000.0\n[base.loading]\npressure = 3000.0\n")
    assert "warning" not in CliRunner().invoke(app, ["validate", str(path)]).output


def test_run_id_leaves_out_how_long_and_what_to_write():
    """A longer strain continues the same run, and the VTK or steady-window settings only
    change its files: none of them makes another run; what shapes the trajectory does."""
    base = RunConfig()
    same = [{"loading": {"strain": 12.0}}, {"output": {"snapshot_interval": 0.1}},
            {"output": {"snapshots": False}}, {"output": {"steady_min_strain": 3.0}}]
    for change in same:
        assert RunConfig.model_validate(change).run_id == base.run_id, change
    other = [{"loading": {"pressure": 700.0}}, {"output": {"record_interval": 0.02}},
             {"numerics": {"dt_factor": 0.1}}, {"seed": 3}]
    for change in other:
        assert RunConfig.model_validate(change).run_id != base.run_id, change
