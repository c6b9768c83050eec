"""Command line: bad input exits 2 naming the line or field; quickstart end to end."""

from pathlib import Path

import pytest
import xarray as xr
from typer.testing import CliRunner

from suspsim.campaign_file import load_campaign
from suspsim.cli import app
from suspsim.config import RunConfig

ROOT = Path(__file__).resolve().parents[1]
cli = CliRunner()



def test_malformed_toml_names_the_line(tmp_path, write_toml):
    path = write_toml('name = "x"\n[base.loading]\npressure = = 3\n')
    result = cli.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "line 3" in result.output and str(path) in result.output


@pytest.mark.parametrize(
    "body,field",
    [
        ("[base.loading]\npressure = -5.0\n", "base.loading.pressure"),
        ("[base.material]\nfriction_angle = 95\n", "base.material.friction_angle"),
        ("[base.geometry]\nn_particlez = 10\n", "base.geometry.n_particlez"),
        ('[sweep]\nfield = "loading.strain"\nvalues = [1.0, -2.0]\n', "loading.strain"),
        ('[sweep]\nfield = "loading.nothing"\nvalues = [1]\n', "loading.nothing"),
    ],
)
def test_bad_values_name_the_field(tmp_path, body, field, write_toml):
    path = write_toml('name = "x"\n' + body)
    for command in ("validate", "run"):
        result = cli.invoke(app, [command, str(path), *(["--out", str(tmp_path)] * (command == "run"))])
        assert result.exit_code == 2, result.output
        assert field in result.output


def test_message_states_the_allowed_range_and_the_value(tmp_path, write_toml):
    path = write_toml('name = "x"\n[base.material]\nroughness = 0.9\n')
    result = cli.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2
    assert "base.material.roughness" in result.output
    assert "less than or equal to 0.5" in result.output and "0.9" in result.output


@pytest.mark.parametrize("strain", ["0", "-1", "2000"])
def test_extend_to_outside_the_strain_range_exits_2_before_any_work(tmp_path, write_toml,
                                                                    strain):
    path = write_toml('name = "x"\n')
    result = cli.invoke(app, ["run", str(path), "--out", str(tmp_path / "out"),
                              "--extend-to", strain])
    assert result.exit_code == 2, result.output
    assert "--extend-to" in result.output and "(0, 1000]" in result.output
    assert not (tmp_path / "out").exists()


def test_collect_prints_each_warning_once_and_returns():
    """collect's warnings are printed after the block: a CollectWarning as 'warning: ...',
    another (here a RuntimeWarning, as numpy gives) as Python prints it, each once. Printed
    while still recording, the other kind was recorded again into the list being printed,
    and the command never ended (it filled the memory: found on a real collect)."""
    import resource
    import subprocess
    import sys

    code = ("import warnings\n"
            "from suspsim.cli import _collect_warnings\n"
            "from suspsim.collect import CollectWarning\n"
            "with _collect_warnings():\n"
            "    warnings.warn('plain', RuntimeWarning)\n"
            "    warnings.warn('runs left out', CollectWarning)\n"
            "print('after')\n")

    def limit_memory():  # the old code fails here fast instead of filling the machine
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, preexec_fn=limit_memory)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "after"
    assert done.stderr.count("RuntimeWarning: plain") == 1
    assert done.stderr.count("warning: runs left out") == 1


def test_run_id_is_stable_and_sensitive():
    a = RunConfig()
    assert a.run_id == RunConfig().run_id
    b = RunConfig.model_validate({"loading": {"pressure": 751.0}})
    assert b.run_id != a.run_id and b.packing_id != a.packing_id
    c = RunConfig.model_validate({"loading": {"inertial_number": 0.1}})
    assert c.run_id != a.run_id and c.packing_id == a.packing_id  # a series reuses its packing


def short_quickstart(tmp_path: Path) -> Path:
    """The quickstart campaign at strain 3 (its own strain 20 takes ~1.5 min of shear: the
    verdict at that strain is checked on its recorded result, below)."""
    text = (ROOT / "campaigns" / "quickstart.toml").read_text()
    assert "strain = 20.0" in text
    path = tmp_path / "quickstart.toml"
    path.write_text(text.replace("strain = 20.0", "strain = 3.0"))
    return path


def test_the_quickstart_ends_done():
    """The README's first result: validation/quickstart.nc holds the campaign's runs (the
    same run ids, i.e. configurations but for the strain) sheared to the campaign's strain,
    and each ended `done` under the default steady-state criteria."""
    campaign = load_campaign(ROOT / "campaigns" / "quickstart.toml")
    runs = campaign.runs()
    with xr.open_dataset(ROOT / "validation" / "quickstart.nc") as ds:
        assert sorted(ds.run_id.values.tolist()) == sorted(c.run_id for c in runs)
        for cfg in runs:
            i = ds.run_id.values.tolist().index(cfg.run_id)
            assert float(ds.steady_strain_end.values[i]) == pytest.approx(
                cfg.loading.strain, abs=0.01)
            assert str(ds.status.values[i]) == "done"
            assert cfg.output.steady_min_strain == 2.0
        assert float(ds.phi_n_eff.min()) >= 10 and float(ds.mu_n_eff.min()) >= 10


def test_quickstart_end_to_end(tmp_path):
    path = short_quickstart(tmp_path)
    campaign = load_campaign(path)
    tmp_path = tmp_path / "out"
    result = cli.invoke(app, ["run", str(path), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    files = sorted((tmp_path / "runs").glob("*.nc"))
    assert len(files) == len(campaign.runs())
    with xr.open_dataset(files[0]) as ds:
        for name in ["strain", "shear_rate", "height", "T_x", "T_y", "mu", "phi", "phi_bulk",
                     "I_v", "I", "pore_pressure", "coordination", "steady_strain_start",
                     "steady_strain_end", "mu_steady", "mu_steady_err", "phi_steady_err"]:
            assert name in ds, name
        for term in ("contact", "lub_normal", "lub_shear", "fluid", "inertial"):
            assert f"tau_{term}" in ds and f"sigma_yy_{term}" in ds
            assert f"tau_{term}_steady" in ds
        for attr in ("run_id", "campaign", "config", "suspsim_version", "created", "seed",
                     "stress_sign_convention", "status"):
            assert attr in ds.attrs, attr
        assert ds.attrs["status"] in ("done", "unsteady")  # finished (unsteady: too short)
        assert RunConfig.model_validate_json(ds.attrs["config"]).run_id == ds.attrs["run_id"]
    # a second invocation finds every run done and runs nothing
    again = cli.invoke(app, ["run", str(path), "--out", str(tmp_path)])
    assert again.exit_code == 0 and "skipped" in again.output
    listing = cli.invoke(app, ["list", str(path), "--out", str(tmp_path)])
    finished = listing.output.count("done") + listing.output.count("unsteady")
    assert finished == len(campaign.runs())


COUPLED = """
name = "coupled"
[base.hydrodynamics]
pore_pressure = true
[base.loading]
strain = 3.0
[base.output]
steady_min_strain = 1.0
[[series]]
control = "viscosity"
viscous_number = [0.2, 0.3]
[[variants]]
name = "physical"
hydrodynamics = { permeability_factor = 1.0 }
[[variants]]
name = "paper"
hydrodynamics = { permeability_factor = 100.0 }
[[variants]]
name = "uncoupled"
hydrodynamics = { pore_pressure = false, permeability_factor = 1.0 }
"""


def test_validate_warns_about_the_suction_of_a_coupled_start_of_shear(write_toml):
    """docs/validation.md: at α = 100 and H = 18 ā every coupled run at I_v <= 0.2 ran
    through, and three of four at I_v = 0.3 and 0.45 stopped on the overlap guard; the
    transient's strain grows like I_v (H/ā)²/α. So α = 1 at I_v = 0.2 (100 times longer)
    and α = 100 at I_v = 0.3 are warned, α = 100 at 0.2 and the uncoupled runs are not;
    the run is a warning, not an error."""
    result = cli.invoke(app, ["validate", str(write_toml(COUPLED))])
    assert result.exit_code == 0, result.output
    warned = {line.split()[2] for line in result.output.splitlines()
              if "permeability_factor" in line and line.startswith("warning: task")}
    # tasks: physical 0.2, 0.3; paper 0.2, 0.3; uncoupled 0.2, 0.3
    assert warned == {"0", "1", "3"}, result.output
    (first,) = [line for line in result.output.splitlines() if line.startswith("warning: task 0")]
    assert "α = 1 at I_v = 0.2" in first and "overlap guard" in first
    assert "permeability_factor >= 100" in first  # the paper's α at the measured boundary
    assert "100 times" in first
