"""Run datasets and steady.nc: the strain dimension, CF and provenance attributes, units and
long names on every variable, labels as coordinates, gap profiles, open_mfdataset, which
runs `collect` takes, and docs/datasets.md against the schema."""

import datetime as dt
import json
import math
import os
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from suspsim import collect as coll
from suspsim import files, io, packings, provenance, runner, schema
from suspsim import observables as obs
from suspsim._kernels.stress import pair_stress
from suspsim.campaign import run_campaign
from suspsim.campaign_file import load_campaign
from suspsim.cli import app
from suspsim.config import Material, RunConfig
from suspsim.engine import PlateControl, Simulation
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.lubrication import Lubrication, LubricationParams
from suspsim.recorder import Recorder
from suspsim.report.build import load_steady
from suspsim.spec import resolve
from suspsim.state import BOTTOM, FREE, TOP, State

ROOT = Path(__file__).resolve().parents[1]
cli = CliRunner()

# three runs of 200 spheres to strain 0.3 (~half a minute): lubricated (normal + shear),
# dry, and a dry run that fails at its first sample (an overlap threshold no packing meets)
TINY = """
name = "tiny"
[base]
seed = 2
[base.geometry]
n_particles = 200
[base.loading]
strain = 0.3
[base.output]
steady_min_strain = 0.05
profile_bins = 8
[[series]]
control = "viscosity"
viscous_number = [0.1]
[[variants]]
name = "lubricated"
hydrodynamics = { shear = true, rolling = false, twist = false }
[[variants]]
name = "dry"
cross_series = false
loading = { inertial_number = 0.1 }
[[variants]]
name = "broken"
cross_series = false
loading = { inertial_number = 0.1 }
numerics = { max_overlap = 1e-6 }
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """(campaign file, output folder, {variant: run dataset path}, steady.nc path)."""
    root = tmp_path_factory.mktemp("datasets")
    toml = root / "tiny.toml"
    toml.write_text(TINY)
    out = root / "out"
    outcomes = run_campaign(load_campaign(toml), out)
    assert [o.status for o in outcomes][2] == "failed"
    assert all(o.status in coll.FINISHED for o in outcomes[:2])
    paths = {}
    for p in (out / "runs").glob("*.nc"):
        with xr.open_dataset(p) as ds:
            paths[json.loads(ds.attrs["labels"])["variant"]] = p
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", coll.CollectWarning)  # the failed run
        coll.collect(out, load_campaign(toml))
    return toml, out, paths, out / "steady.nc"


def test_readme_snippet_on_a_tiny_run(tiny):
    import matplotlib

    matplotlib.use("Agg")
    _, _, paths, _ = tiny
    ds = xr.open_dataset(paths["lubricated"])
    lines = ds.mu.plot(x="strain")
    print(float(ds.mu_steady), float(ds.mu_steady_err))
    assert math.isfinite(float(ds.mu_steady)) and float(ds.mu_steady_err) > 0
    np.testing.assert_array_equal(lines[0].get_xdata(), ds.strain.values)
    assert ds.mu.dims == ("strain",) and "time" in ds.data_vars and ds.time.attrs["units"] == "s"
    # the coordinate is the sample mark k * record_interval, the same in every run; the
    # strain reached is at most one time step past it
    np.testing.assert_allclose(ds.strain.values, 0.01 * np.arange(ds.sizes["strain"]),
                               rtol=0, atol=1e-12)
    late = ds.strain_measured.values - ds.strain.values
    assert np.all(late >= -1e-12)
    assert np.all(late <= 1.01 * (ds.shear_rate * ds.dt).max().values)
    assert np.all(np.diff(ds.time.values) > 0)
    ds.close()


def _walk(ds: xr.Dataset):
    return [*ds.data_vars, *ds.coords]


def test_every_variable_and_coordinate_has_units_and_long_name(tiny):
    _, _, paths, steady = tiny
    for path in [*paths.values(), steady]:
        with xr.open_dataset(path) as ds:
            names = _walk(ds)
            assert len(names) > 50
            for name in names:
                attrs = ds[name].attrs
                if ds[name].dtype.kind in "OSU":  # a label has no units (CF)
                    assert "units" not in attrs, (path.name, name)
                else:
                    assert attrs.get("units"), (path.name, name)
                assert attrs.get("long_name"), (path.name, name)
    with xr.open_dataset(paths["lubricated"]) as ds:
        # the units that a reader relies on, from the schema and checked against physics
        expected = {"time": "s", "T_x": "Pa", "tau_lub_shear": "Pa", "height": "m",
                    "shear_rate": "1/s", "sigma_contact": "Pa", "theta": "rad", "y": "1",
                    "profile_velocity": "m/s", "profile_velocity_scaled": "1",
                    "profile_tau_contact": "Pa", "T_y_steady_err": "Pa", "mu": "1",
                    "T_y_steady_n_eff": "1", "strain": "1"}
        for name, units in expected.items():
            assert ds[name].attrs["units"] == units, name
        assert abs(float(ds.T_y_steady) - 750.0) < 150.0  # Pa: T_y is the imposed P


def test_cf_and_provenance_attributes(tiny):
    _, _, paths, steady = tiny
    import numba
    import numpy
    import scipy

    for path in [*paths.values(), steady]:
        with xr.open_dataset(path) as ds:
            a = ds.attrs
            assert a["Conventions"] == "CF-1.10"
            assert a["title"] and "tiny" in a["title"]
            assert a["source"] == f"suspsim {provenance.suspsim_version()}"
            assert "Marzougui" in a["references"] and "Boyer" in a["references"]
            assert "10.1007/s10035-015-0560-6" in a["references"]
            assert a["history"].startswith(a["created"] + ": ")
            assert a["command_line"] in a["history"]
            assert a["numpy_version"] == numpy.__version__
            assert a["numba_version"] == numba.__version__
            assert a["scipy_version"] == scipy.__version__
            assert a["xarray_version"] == xr.__version__
            assert a["host"] and a["python_version"]
            commit, dirty = provenance.git_state()
            assert a["git_commit"] == commit and int(a["git_dirty"]) == dirty
    for path in paths.values():
        with xr.open_dataset(path) as ds:
            start = dt.datetime.fromisoformat(ds.attrs["start_time"])
            end = dt.datetime.fromisoformat(ds.attrs["end_time"])
            assert start <= end <= dt.datetime.fromisoformat(ds.attrs["created"])
            assert ds.attrs["status"] in schema.STATUSES


def test_git_state_only_for_a_checkout_that_holds_the_package(tmp_path):
    if shutil.which("git") is None:
        pytest.skip("no git")
    lone = tmp_path / "installed" / "suspsim"
    lone.mkdir(parents=True)
    assert provenance.git_state(lone) == ("", -1)  # not in a checkout: no error
    repo = tmp_path / "repo"
    package = repo / "suspsim"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    venv_package = repo / ".venv" / "lib" / "suspsim"
    venv_package.mkdir(parents=True)

    def git(*args):
        return subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c",
                               "user.email=t@t", *args], check=True, capture_output=True,
                              text=True).stdout.strip()

    git("init", "-q")
    git("add", "suspsim/__init__.py")
    git("commit", "-q", "-m", "x")
    head = git("rev-parse", "HEAD")
    assert provenance.git_state(package) == (head, 0)
    # a package installed into a virtual environment inside some checkout is not it
    assert provenance.git_state(venv_package) == ("", -1)
    (package / "__init__.py").write_text("x = 1\n")
    provenance.git_state.cache_clear()
    assert provenance.git_state(package) == (head, 1)
    provenance.git_state.cache_clear()


def test_labels_are_attributes_and_scalar_coordinates(tiny):
    _, _, paths, _ = tiny
    with xr.open_dataset(paths["lubricated"]) as ds:
        labels = json.loads(ds.attrs["labels"])
        assert labels == {"series": "viscosity", "I_v": 0.1, "variant": "lubricated"}
        assert ds.run.values.item() == ds.attrs["run_id"] and ds.run.dims == ()
        assert ds.series.values.item() == "viscosity" and ds.variant.values.item() == "lubricated"
        assert float(ds.I_v_nominal) == 0.1
        assert int(ds.task) == 0 and ds.campaign.values.item() == "tiny"
        assert ds.status.values.item() == ds.attrs["status"]
    with xr.open_dataset(paths["dry"]) as ds:
        # outside any series: the run's own values, so every run has the same coordinates
        assert ds.series.values.item() == "" and float(ds.I_v_nominal) == 0.0
        assert float(ds.roughness) == 0.035 and int(ds.seed) == 2


def test_sweep_labels_become_coordinates_with_units():
    attrs = {"run_id": "abc", "campaign": "c", "task": 3, "status": "done", "pressure": 750.0,
             "viscosity": 0.0, "imposed_shear_rate": 1.0, "seed": 1, "roughness": 0.03}
    coords = io.label_coords({"loading.pressure": 500.0, "hydrodynamics.shear": True}, attrs)
    _, value, a = coords["loading.pressure"]
    assert value == 500.0 and a["units"] == "Pa" and "loading.pressure" in a["long_name"]
    assert coords["hydrodynamics.shear"][1] == 1  # netCDF has no booleans
    assert schema.config_unit("hydrodynamics.viscosity") == "Pa s"
    assert schema.config_unit("material.radius_halfwidth") == "m"  # not "a − w, a + w"
    assert schema.config_unit("loading.strain") == "1"
    assert schema.config_unit("no.such.field") == "1"


def test_every_run_of_a_campaign_has_the_same_variables(tiny):
    _, _, paths, _ = tiny
    shapes = {}
    for variant, path in paths.items():
        with xr.open_dataset(path) as ds:
            shapes[variant] = ({k: ds[k].dims for k in _walk(ds)}, ds.attrs["status"])
    assert shapes["broken"][1] == "failed"
    assert shapes["broken"][0] == shapes["dry"][0] == shapes["lubricated"][0]
    with xr.open_dataset(paths["broken"]) as ds:
        assert ds.sizes["strain"] < 5  # failed at one of its first samples
        assert np.isnan(float(ds.mu_steady)) and np.isnan(ds.profile_phi).all()
        assert ds.sizes["y"] == 8 and ds.sizes["theta"] == 18


def test_open_mfdataset_concatenates_the_runs(tiny):
    pytest.importorskip("dask")
    _, _, paths, _ = tiny
    files = sorted(paths.values())
    ids = [io.read_run(f).attrs["run_id"] for f in files]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # xarray's announced new defaults
        with xr.open_mfdataset(files, combine="nested", concat_dim="run") as ds:
            plain = ds.load()
    with xr.open_mfdataset(files, combine="nested", concat_dim="run", join="outer",
                           data_vars="all", coords="all", compat="equals") as ds:
        explicit = ds.load()
    in_memory = io.open_runs(files)
    for ds in (plain, explicit, in_memory):
        assert ds.run.values.tolist() == ids  # the run ids index the runs
        assert ds.mu.dims == ("run", "strain") and ds.sizes["strain"] == 31
        assert ds.mu_steady.dims == ("run",) and ds.profile_phi.dims == ("run", "y")
        assert ds.variant.dims == ("run",)
        broken = ds.sel(run=ids[[str(v) for v in ds.variant.values].index("broken")])
        n = int(np.isfinite(broken.mu.values).sum())
        assert 0 < n < 5 and np.isnan(broken.mu.values[n:]).all()  # padded past its end
        lub = ds.where(ds.variant == "lubricated", drop=True)
        assert float(lub.I_v_nominal.item()) == 0.1
    xr.testing.assert_identical(explicit.drop_attrs(), in_memory.drop_attrs())
    # labels shared by all runs stay along run in the explicit form
    assert explicit.campaign.dims == ("run",) and explicit.seed.dims == ("run",)


def test_gap_profiles_in_the_run_dataset(tiny):
    _, _, paths, _ = tiny
    with xr.open_dataset(paths["lubricated"]) as ds:
        assert ds.sizes["y"] == 8
        np.testing.assert_allclose(ds.y.values, (np.arange(8) + 0.5) / 8)
        v = ds.profile_velocity_scaled.values
        # the plates move at ∓γ̇H/2 and carry their glued spheres: a shear profile
        assert v[0] < -0.25 and v[-1] > 0.25 and np.corrcoef(ds.y, v)[0, 1] > 0.9
        rate_h = float((ds.shear_rate * ds.height).sel(
            strain=slice(float(ds.steady_strain_start), None)).mean())
        np.testing.assert_allclose(ds.profile_velocity.values, v * rate_h, rtol=0.05,
                                   atol=0.01 * rate_h)
        # slices of the spheres between the plates: at most the whole-cell fraction
        phi_mean = float(ds.profile_phi.mean())
        assert 0.85 * float(ds.phi_steady) < phi_mean <= float(ds.phi_steady) + 1e-9
        for t in ("contact", "lub_normal", "lub_shear"):
            assert np.isfinite(ds[f"profile_tau_{t}"]).all()
        # the bulk carries the lubrication shares (pairs only)
        assert float(ds.profile_tau_lub_normal.mean()) > 0
        # each bin's standard error, small against the spread of phi across the gap
        err = ds.profile_phi_err.values
        assert ds.profile_phi_err.dims == ("y",) and np.all(np.isfinite(err) & (err > 0))
        assert float(np.median(err)) < float(ds.profile_phi.std())
    with xr.open_dataset(paths["dry"]) as ds:
        assert (ds.profile_tau_lub_normal == 0).all() and (ds.profile_tau_lub_shear == 0).all()


def _lubricated_packing(seed: int = 4) -> Simulation:
    """A small random packing between plates, with glued spheres, contacts and
    lubrication, moving: every profile row has something to bin."""
    rng = np.random.default_rng(seed)
    n, a, box, height = 60, 0.025, 0.25, 0.25
    x = np.column_stack([rng.uniform(0, box, n), rng.uniform(a, height - a, n),
                         rng.uniform(0, box, n)])
    r = rng.uniform(0.8 * a, 1.2 * a, n)
    group = np.full(n, FREE)
    group[x[:, 1] < 0.04] = BOTTOM
    group[x[:, 1] > height - 0.04] = TOP
    s = State.from_spheres(x, r, 2500.0, box, box, height, group=group)
    s.v[:] = rng.normal(0, 0.05, (n, 3))
    law = ContactLaw.from_material(Material())
    lub = Lubrication(LubricationParams(viscosity=50.0, pairs="cutoff", cutoff=1.0), law)
    sim = Simulation(s, Contacts(law, 0.01),
                     PlateControl(pressure=750.0, shear_rate=1.2, servo_speed=0.0), terms=(lub,))
    sim.compute_forces()
    return sim


def test_profile_sums_add_up_to_the_whole_cell():
    sim = _lubricated_packing()
    s = sim.state
    bins = 7
    pairs = sim.pair_forces()
    rows = dict(zip(schema.PROFILE_SUMS, obs.profile_sums(s, sim.shear_rate, bins, pairs),
                    strict=True))
    assert np.isclose(rows["mass"].sum(), s.mass.sum(), rtol=1e-12)
    assert np.isclose(rows["momentum_x"].sum(), (s.mass * s.v[:, 0]).sum(), rtol=1e-12)
    np.testing.assert_allclose(rows["momentum_x_scaled"] * sim.shear_rate * s.height,
                               rows["momentum_x"], rtol=1e-12)
    # exact slice volumes: the bins add up to the solid volume between the plates
    v_bin = s.area * s.height / bins
    inside = obs.solid_volume_in_band(s.x[:, 1], s.radius, 0.0, s.height)
    assert np.isclose((rows["phi"] * v_bin).sum(), inside, rtol=1e-12)
    # the mean over the bins of each pair share is the share of all pairs, -σ_xy
    for term, share in (("contact", "contact"), ("lubrication", "lub_normal"),
                        ("lubrication", "lub_shear")):
        p = pairs[term]
        sigma = pair_stress(s.x, p.i, p.j, s.length, s.width, p.parts[share]) / s.volume
        assert abs(sigma[0, 1]) > 0, share  # the test has forces to bin
        assert np.isclose(rows[f"tau_{share}"].mean(), -sigma[0, 1], rtol=1e-10), share
    # a pair is booked at its midpoint: one pair across two bins goes to the midpoint's
    p = pairs["lubrication"]
    k = int(np.argmax(np.abs(p.parts["lub_normal"][:, 0])))
    one = {"lubrication": type(p)(p.i[k:k + 1], p.j[k:k + 1],
                                  {"lub_normal": p.parts["lub_normal"][k:k + 1]})}
    tau = obs.profile_sums(s, sim.shear_rate, bins, one)[schema.PROFILE_SUMS.index(
        "tau_lub_normal")]
    l_y = s.x[p.j[k], 1] - s.x[p.i[k], 1]
    mid = obs.height_bin(np.array([s.x[p.i[k], 1] + 0.5 * l_y]), s.height, bins)[0]
    assert np.flatnonzero(tau).tolist() == [mid]


def test_recorder_records_one_profile_row_per_sample():
    sim = _lubricated_packing()
    rec = Recorder(viscosity=50.0, density=2500.0, mean_diameter=0.05, band=0.6, bins=5)
    rec.sample(sim)
    rec.sample(sim)
    arrays = rec.arrays()
    assert arrays[schema.PROFILE_FIELD].shape == (2, len(schema.PROFILE_SUMS), 5)
    assert len(arrays["strain"]) == 2


def test_steady_profiles_weight_velocities_by_mass():
    rows = {name: k for k, name in enumerate(schema.PROFILE_SUMS)}
    sums = np.zeros((2, len(schema.PROFILE_SUMS), 2))
    sums[:, rows["mass"]] = [[1.0, 0.0], [3.0, 2.0]]  # bin 1 empty in the first sample
    sums[:, rows["momentum_x"]] = [[1.0, 0.0], [9.0, 4.0]]
    sums[:, rows["phi"]] = [[0.5, 0.0], [0.7, 0.4]]
    sums[:, rows["tau_contact"]] = [[10.0, 20.0], [30.0, 40.0]]
    out = obs.steady_profiles(sums)
    np.testing.assert_allclose(out["profile_velocity"], [10.0 / 4.0, 2.0])
    np.testing.assert_allclose(out["profile_phi"], [0.6, 0.2])
    np.testing.assert_allclose(out["profile_tau_contact"], [20.0, 30.0])
    assert set(out) == set(schema.PROFILES)


def test_start_time_survives_a_resume(tmp_path, packing_cache):
    cfg = RunConfig.model_validate({
        "geometry": {"n_particles": 200}, "loading": {"strain": 0.15, "inertial_number": 0.1},
        "output": {"steady_min_strain": 0.0, "snapshots": False}})
    spec = resolve(cfg)
    packing = packings.prepare(spec, packing_cache)
    run = runner.ShearRun(spec, packing)
    first_start = "2001-02-03T04:05:06+00:00"
    paths = runner.RunPaths(tmp_path, spec.run_id)
    with pytest.raises(runner.Interrupted):
        run.run(stop=runner.StopFlag(requested=True), checkpoint=lambda r: files.write_checkpoint(
            {**r.checkpoint(), runner.START_KEY: np.asarray(first_start)}, paths.checkpoint))
    runner.execute(spec, tmp_path, progress_label=None)
    with xr.open_dataset(paths.dataset) as ds:
        assert ds.attrs["start_time"] == first_start
        assert dt.datetime.fromisoformat(ds.attrs["end_time"]) > dt.datetime.fromisoformat(
            first_start)


# -- steady.nc and which runs collect takes --------------------------------------------
def test_steady_nc_is_indexed_by_run_with_labelled_coordinates(tiny):
    toml, _, paths, steady = tiny
    ids = [r.run_id for r in load_campaign(toml).runs()]
    with xr.open_dataset(steady) as ds:
        assert ds.run.values.tolist() == ids[:2]  # the failed run is left out
        assert ds.run_id.values.tolist() == ids[:2]
        assert ds.attrs["campaign"] == "tiny" and "campaign" not in ds.coords
        assert ds.variant.values.tolist() == ["lubricated", "dry"]
        assert ds.sel(run=ids[0]).I_v.item() == 0.1
        assert ds.profile_phi.dims == ("run", "y") and ds.contact_density.dims == ("run", "theta")
        assert ds.I_v.attrs["units"] == "1" and ds.pressure.attrs["units"] == "Pa"
        assert ds.viscosity.attrs["units"] == "Pa s"
        with xr.open_dataset(paths["lubricated"]) as run:
            assert ds.sel(run=ids[0]).mu.item() == float(run.mu_steady)
            assert ds.sel(run=ids[0]).I_v_measured.item() == float(run.I_v_steady)
            np.testing.assert_array_equal(ds.sel(run=ids[0]).profile_velocity.values,
                                          run.profile_velocity.values)


def _copy_run(src: Path, dst_dir: Path, run_id: str, campaign: str, task: int,
              labels: dict | None = None) -> None:
    """A copy of a run dataset under another run id, campaign and task number (and labels,
    if given): a stand-in for the runs of another campaign sharing the folder."""
    ds = io.read_run(src)
    ds = ds.assign_coords(run=run_id, campaign=campaign, task=task)
    ds.attrs.update(run_id=run_id, campaign=campaign, task=task)
    if labels is not None:
        ds.attrs["labels"] = json.dumps(labels)
    io.write_atomic(ds, dst_dir / f"{run_id}.nc")


@pytest.fixture
def mixed(tiny, tmp_path):
    """The tiny campaign's folder plus two runs of campaign 'other' (its tasks 0 and 1, as
    a campaign numbers its runs) and one of none (task -1)."""
    toml, out, paths, _ = tiny
    folder = tmp_path / "mixed"
    shutil.copytree(out / "runs", folder / "runs")
    for run_id, campaign, task in (("other000001", "other", 0), ("other000002", "other", 1),
                                   ("orphan00001", "", -1)):
        _copy_run(paths["dry"], folder / "runs", run_id, campaign, task)
    return toml, folder


def _collect(*args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", coll.CollectWarning)
        ds = coll.collect(*args, **kwargs)
    return ds, [str(w.message) for w in caught if w.category is coll.CollectWarning]


def test_collect_a_folder_of_several_campaigns_warns_and_adds_the_coordinate(mixed):
    _, folder = mixed
    ds, warned = _collect(folder)
    assert ds.sizes["run"] == 5
    assert sorted(set(ds.campaign.values.tolist())) == ["", "other", "tiny"]
    assert "units" not in ds.campaign.attrs and ds.campaign.attrs["long_name"]
    assert ds.attrs["campaign"] == "other, tiny"
    assert len(warned) == 2
    assert "2 campaigns (other, tiny)" in warned[0] and "--campaign" in warned[0]
    assert "1 run in" in warned[1] and "of no campaign" in warned[1] and "orphan00001" in warned[1]
    with xr.open_dataset(folder / "steady.nc") as on_disk:
        assert on_disk.sizes["run"] == 5 and "campaign" in on_disk.coords


def test_collect_one_campaign_by_name(mixed):
    _, folder = mixed
    ds, warned = _collect(folder, "other")
    assert warned == []
    assert ds.run.values.tolist() == ["other000001", "other000002"]
    assert ds.attrs["campaign"] == "other" and "campaign" not in ds.coords
    with pytest.raises(FileNotFoundError, match="campaigns there: other, tiny"):
        coll.collect(folder, "nope")


def test_collect_a_campaign_file_takes_exactly_its_runs(mixed):
    toml, folder = mixed
    campaign = load_campaign(toml)
    ids = [r.run_id for r in campaign.runs()]
    ds, warned = _collect(folder, campaign)
    assert ds.run.values.tolist() == ids[:2]
    assert any("did not finish" in w and ids[2] in w for w in warned)
    assert any("3 runs" in w and "outside the expansion" in w for w in warned)
    # a run of the file that is not there
    (folder / "runs" / f"{ids[1]}.nc").unlink()
    ds, warned = _collect(folder, campaign)
    assert ds.run.values.tolist() == ids[:1]
    missing = [w for w in warned if "are not in" in w]
    assert len(missing) == 1 and "1 of the 3 runs" in missing[0] and "tasks 1" in missing[0]
    assert ids[1] in missing[0]


def test_collect_includes_the_runs_of_a_dataset_collected_elsewhere(mixed, tmp_path):
    """Runs whose datasets are gone (another machine, an earlier copy of the folder) come
    back from a collected steady.nc; a run in both is taken from the folder; the selection
    applies to the included runs too."""
    toml, folder = mixed
    campaign = load_campaign(toml)
    ids = [r.run_id for r in campaign.runs()]
    full, _ = _collect(folder, campaign)
    saved = tmp_path / "elsewhere.nc"
    shutil.copy(folder / "steady.nc", saved)
    (folder / "runs" / f"{ids[0]}.nc").unlink()
    ds, warned = _collect(folder, campaign, [saved])
    assert ds.run.values.tolist() == ids[:2] and ds.task.values.tolist() == [0, 1]
    assert not any("are not in" in w for w in warned)  # the included run is not missing
    xr.testing.assert_allclose(ds.drop_attrs(), full.drop_attrs())
    assert ds.attrs["n_runs"] == 2 and json.loads(ds.attrs["included"]) == [str(saved)]
    # the report's collection when a run has finished since keeps the included runs
    steady = folder / "steady.nc"
    os.utime(steady, (1e9, 1e9))
    with warnings.catch_warnings(record=True) as caught:  # the folder is mixed: warned
        warnings.simplefilter("always", coll.CollectWarning)
        assert ids[0] in load_steady(folder).run.values.tolist()  # its dataset is gone
    assert any("2 campaigns" in str(w.message) for w in caught)
    # a run in both: the folder's
    edited = xr.load_dataset(saved)
    edited["mu"].loc[{"run": ids[1]}] = 99.0
    edited.to_netcdf(tmp_path / "edited.nc")
    ds, _ = _collect(folder, campaign, [tmp_path / "edited.nc"])
    assert float(ds.mu.sel(run=ids[1])) == float(full.mu.sel(run=ids[1]))
    # by name: of a file holding every campaign, only the named one's runs
    _collect(folder)
    shutil.copy(folder / "steady.nc", tmp_path / "all.nc")
    for p in (folder / "runs").glob("other*.nc"):
        p.unlink()
    ds, _ = _collect(folder, "other", [tmp_path / "all.nc"])
    assert ds.run.values.tolist() == ["other000001", "other000002"]
    # a folder with no runs left at all, and the command line
    shutil.rmtree(folder / "runs")
    (folder / "runs").mkdir()
    result = cli.invoke(app, ["collect", str(toml), "--out", str(folder), "--include",
                              str(saved)])
    assert result.exit_code == 0 and "2 runs collected" in result.output, result.output
    result = cli.invoke(app, ["collect", str(toml), "--out", str(folder), "--include",
                              str(tmp_path / "nothing.nc")])
    assert result.exit_code == 2 and "nothing.nc: no such collected dataset" in result.output
    result = cli.invoke(app, ["collect", str(folder)])
    assert result.exit_code == 2 and "no finished run" in result.output


def test_collect_keeps_each_runs_code_and_cost(mixed, tmp_path):
    """A collected file may gather runs of several machines and commits (--include): each
    run keeps the commit that ran it and what its shear cost; a file collected before
    these were kept gives '' and NaN for its runs instead of failing the merge."""
    toml, folder = mixed
    campaign = load_campaign(toml)
    ids = [r.run_id for r in campaign.runs()]
    full, _ = _collect(folder, campaign)
    for run_id in ids[:2]:
        with xr.open_dataset(folder / "runs" / f"{run_id}.nc") as run:
            a = run.attrs
        dirty = "-dirty" if int(a["git_dirty"]) else ""
        assert str(full.git_commit.sel(run=run_id).values) == a["git_commit"] + dirty
        assert int(full.steps.sel(run=run_id)) == int(a["steps"]) > 0
        assert float(full.wall_time_shear.sel(run=run_id)) == float(a["wall_time_shear"])
    assert full.wall_time_shear.attrs["units"] == "s"
    older = xr.load_dataset(folder / "steady.nc").drop_vars(
        ["git_commit", "steps", "wall_time_shear"])
    older.to_netcdf(tmp_path / "older.nc")
    (folder / "runs" / f"{ids[0]}.nc").unlink()
    ds, _ = _collect(folder, campaign, [tmp_path / "older.nc"])
    assert str(ds.git_commit.sel(run=ids[0]).values) == ""
    assert np.isnan(float(ds.steps.sel(run=ids[0])))
    assert str(ds.git_commit.sel(run=ids[1]).values) == str(full.git_commit.sel(
        run=ids[1]).values)
    with xr.open_dataset(folder / "steady.nc") as on_disk:  # and it writes
        assert on_disk.git_commit.values.tolist() == ds.git_commit.values.tolist()


def test_collect_keeps_each_runs_whole_configuration(mixed, tmp_path):
    """steady.nc holds every run's full configuration (the run dataset's attribute config),
    on disk too, so that the collected file alone says how each run was made; an older
    collected file without it merges with ''."""
    toml, folder = mixed
    campaign = load_campaign(toml)
    full, _ = _collect(folder, campaign)
    configs = {r.run_id: r for r in campaign.runs()}
    assert set(configs) & set(full.run.values.tolist())
    for run_id in full.run.values.tolist():
        stored = RunConfig.model_validate_json(str(full.config.sel(run=run_id).values))
        assert stored.run_id == run_id
        if run_id in configs:
            assert stored == configs[run_id]
    with xr.open_dataset(folder / "steady.nc") as on_disk:
        assert on_disk.config.values.tolist() == full.config.values.tolist()
    older = xr.load_dataset(folder / "steady.nc").drop_vars(["config"])
    older.to_netcdf(tmp_path / "older.nc")
    first = next(i for i in configs if i in full.run.values.tolist())
    (folder / "runs" / f"{first}.nc").unlink()
    ds, _ = _collect(folder, campaign, [tmp_path / "older.nc"])
    assert str(ds.config.sel(run=first).values) == ""


def test_collect_command_line(mixed, tmp_path):
    toml, folder = mixed
    result = cli.invoke(app, ["collect", str(folder)])
    assert result.exit_code == 0, result.output
    assert "warning:" in result.output and "5 runs collected" in result.output
    result = cli.invoke(app, ["collect", str(folder), "--campaign", "tiny"])
    assert result.exit_code == 0 and "warning" not in result.output
    assert "2 runs collected" in result.output
    result = cli.invoke(app, ["collect", str(toml), "--out", str(folder)])
    assert result.exit_code == 0 and "2 runs collected" in result.output
    assert "warning:" in result.output and "outside the expansion" in result.output
    for args, words in (
            ([str(folder), "--campaign", "nope"], "no finished run of campaign nope"),
            ([str(toml), "--campaign", "tiny"], "--campaign goes with an output folder"),
            ([str(folder), "--out", str(tmp_path)], "--out goes with a campaign file"),
            ([str(tmp_path / "nothing")], "no such output folder or campaign file")):
        result = cli.invoke(app, ["collect", *args])
        assert result.exit_code == 2, (args, result.output)
        assert words in result.output


@pytest.fixture
def edited(tiny, tmp_path):
    """The tiny campaign's folder plus the run its file had as task 1 before an edit (a
    copy of the dry run under another run id, with the campaign's name and task 1)."""
    toml, out, paths, _ = tiny
    folder = tmp_path / "edited"
    shutil.copytree(out / "runs", folder / "runs")
    _copy_run(paths["dry"], folder / "runs", "olderdry0001", "tiny", 1,
              {"variant": "dry", "I_v": 0.1})
    ids = [r.run_id for r in load_campaign(toml).runs()]
    return toml, folder, ids


def test_collecting_a_folder_warns_about_an_edited_campaigns_older_runs(edited):
    """Runs of one campaign with one task number and two run ids: the older version of an
    edited file beside the current one. Collecting the folder (or the campaign by name)
    says so, naming the runs; the campaign file takes the current runs."""
    toml, folder, ids = edited
    for selection in (None, "tiny"):
        ds, warned = _collect(folder, selection)
        assert sorted(ds.run.values.tolist()) == sorted([*ids[:2], "olderdry0001"])
        reused = [w for w in warned if "share task numbers" in w]
        assert len(reused) == 1, warned
        assert f"task 1: {', '.join(sorted([ids[1], 'olderdry0001']))}" in reused[0]
        assert "campaign tiny" in reused[0] and "edited" in reused[0]
        assert "collect FILE" in reused[0]
        assert ids[0] not in reused[0]  # task 0 has one run only
    ds, warned = _collect(folder, load_campaign(toml))
    assert ds.run.values.tolist() == ids[:2]
    assert not any("share task numbers" in w for w in warned)
    result = cli.invoke(app, ["collect", str(folder)])
    assert result.exit_code == 0
    assert "warning:" in result.output and "share task numbers" in result.output


def test_an_included_run_takes_the_label_the_campaign_file_gives_it_now(tiny, tmp_path):
    """A variant renamed in the campaign file (its runs keep their ids): collected with
    the file, the runs of an included steady.nc collected before the rename are labelled
    as the file labels them now, like the folder's own runs."""
    toml, out, _, _ = tiny
    folder = tmp_path / "renamed"
    shutil.copytree(out / "runs", folder / "runs")
    ids = [r.run_id for r in load_campaign(toml).runs()]
    before, _ = _collect(folder, load_campaign(toml))
    assert before.variant.values.tolist() == ["lubricated", "dry"]
    saved = tmp_path / "before.nc"
    shutil.copy(folder / "steady.nc", saved)
    (folder / "runs" / f"{ids[1]}.nc").unlink()  # the dry run: only in the included file
    renamed_toml = tmp_path / "tiny.toml"
    renamed_toml.write_text(TINY.replace('name = "dry"', 'name = "arid"'))
    renamed = load_campaign(renamed_toml)
    assert [r.run_id for r in renamed.runs()] == ids  # a label is not the run's identity
    ds, _ = _collect(folder, renamed, [saved])
    assert ds.run.values.tolist() == ids[:2]
    assert ds.variant.values.tolist() == ["lubricated", "arid"]
    assert ds.task.values.tolist() == [0, 1]
    np.testing.assert_array_equal(ds.I_v.values, before.I_v.values)
    assert float(ds.mu.sel(run=ids[1])) == float(before.mu.sel(run=ids[1]))


def test_included_paths_are_recorded_resolved(mixed, tmp_path, monkeypatch):
    """An include given relative to the working directory is found again when the report
    collects from another one."""
    toml, folder = mixed
    campaign = load_campaign(toml)
    ids = [r.run_id for r in campaign.runs()]
    _collect(folder, campaign)
    shutil.copy(folder / "steady.nc", tmp_path / "elsewhere.nc")
    (folder / "runs" / f"{ids[0]}.nc").unlink()
    monkeypatch.chdir(tmp_path)
    ds, _ = _collect(folder, campaign, [Path("elsewhere.nc")], source=str(toml))
    assert json.loads(ds.attrs["included"]) == [str((tmp_path / "elsewhere.nc").resolve())]
    elsewhere = tmp_path / "another"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    os.utime(folder / "steady.nc", (1e9, 1e9))  # older than the runs: collected again
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", coll.CollectWarning)
        again = load_steady(folder)
    assert not any("gone" in str(w.message) for w in caught)
    assert again.run.values.tolist() == ids[:2]  # the included run too


# -- docs/datasets.md ------------------------------------------------------------------
DOC = ROOT / "docs" / "datasets.md"


def test_doc_tables_are_generated_from_the_schema():
    text = DOC.read_text()
    start, stop = text.index(schema.BEGIN), text.index(schema.END) + len(schema.END)
    assert text[start:stop] == schema.markdown(), (
        "docs/datasets.md is out of date: python -m suspsim.schema docs/datasets.md")


def _generic(name: str) -> str:
    """A fit attribute of one variant, fit_<variant>_<what>, as the schema declares it,
    fit_<what> (the longest declared ending that matches); other names as they are."""
    if not name.startswith("fit_") or name in schema.STEADY_ATTRIBUTES:
        return name
    fits = sorted((k for k in schema.STEADY_ATTRIBUTES if k.startswith("fit_")), key=len,
                  reverse=True)
    return next((k for k in fits if name.endswith(k[3:])), name)


def test_doc_names_every_variable_coordinate_and_attribute(tiny):
    _, _, paths, steady = tiny
    prose = re.sub(r"```.*?```", "", DOC.read_text(), flags=re.DOTALL)  # code blocks out
    documented = set(re.findall(r"`([^`\n]+)`", prose))
    for path in [*paths.values(), steady]:
        with xr.open_dataset(path) as ds:
            for name in [*_walk(ds), *ds.dims, *map(_generic, ds.attrs)]:
                assert name in documented, (path.name, name)


def test_schema_declares_every_name_a_dataset_gets(tiny):
    """Every name in a real run dataset and steady.nc is in the schema, with the units the
    file carries (so that the generated doc cannot miss one)."""
    _, _, paths, steady = tiny
    for path, lookup in [*((p, schema.variable) for p in paths.values()),
                         (steady, schema.steady_variable)]:
        with xr.open_dataset(path) as ds:
            for name in _walk(ds):
                var = lookup(name)
                assert ds[name].attrs.get("units", "") == var.units, (path.name, name)
                assert tuple(ds[name].dims) == var.dims, (path.name, name)
            assert set(map(_generic, ds.attrs)) <= (set(schema.RUN_ATTRIBUTES)
                                                    | set(schema.STEADY_ATTRIBUTES))


def test_files_follow_the_cf_rules_the_checker_applies(tiny):
    """CF 1.10 as `compliance-checker -t cf:1.10` checks it: a coordinate variable has no
    _FillValue (it may not have missing values), a text variable no units; standard_name
    nowhere but where the CF table has one (none of ours is in it but time, which we do not
    claim as a coordinate)."""
    import netCDF4

    _, _, paths, steady = tiny
    for path in [*paths.values(), steady]:
        with netCDF4.Dataset(path) as nc:
            for name, var in nc.variables.items():
                attrs = var.ncattrs()
                if name in nc.dimensions:
                    assert "_FillValue" not in attrs, (path.name, name)
                if var.dtype is str or getattr(var.dtype, "kind", "") in "OSU":
                    assert "units" not in attrs, (path.name, name)
                assert "standard_name" not in attrs, (path.name, name)
            assert nc.getncattr("Conventions") == "CF-1.10"
            for dim in ("strain", "theta", "y"):
                if dim in nc.variables:
                    assert "_FillValue" not in nc.variables[dim].ncattrs(), (path.name, dim)


def test_compliance_checker_passes_when_installed(tiny):
    """The IOOS compliance checker itself (pip install 'suspsim[cf]'), on a run dataset and
    steady.nc: no error at cf:1.10 (its monotonicity check stumbles on the text
    coordinates row/col, a failure of the checker that it reports as a warning)."""
    import shutil
    import subprocess

    checker = shutil.which("compliance-checker")
    if checker is None:
        pytest.skip("compliance-checker is not installed (pip install 'suspsim[cf]')")
    _, _, paths, steady = tiny
    for path in [next(iter(paths.values())), steady]:
        out = subprocess.run([checker, "-t", "cf:1.10", str(path)], capture_output=True,
                             text=True, timeout=300, check=False).stdout
        assert "All tests passed!" in out, out


def test_an_include_of_other_profile_bins_is_refused_naming_the_files(tiny, tmp_path):
    """A collected dataset whose profile bins differ from the runs' cannot join them: the
    error names the bins, the setting and each source with its bin count (it used to guess
    at "theta or y bins" for any merge failure)."""
    _, out, _, steady = tiny
    with xr.open_dataset(steady) as ds:
        other = ds.load()
    other = other.isel(y=slice(0, None, 2))  # half the bins
    other = other.assign_coords(run=[f"x{r}" for r in other.run.values])  # other runs
    io.write_atomic(other, tmp_path / "other.nc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", coll.CollectWarning)
        with pytest.raises(ValueError, match="other y bins") as err:
            coll.collect(out, include=[tmp_path / "other.nc"], output=tmp_path / "s.nc")
    text = str(err.value)
    assert "output.profile_bins" in text and str(tmp_path / "other.nc") in text
    assert f": {other.sizes['y']}" in text and f": {2 * other.sizes['y']}" in text


def test_report_collects_again_after_the_campaign_file_was_edited(tiny, tmp_path):
    """A variant renamed in the campaign file a folder was collected from: the file is
    newer than steady.nc, so report collects again, the way it was collected (with the
    file), and the figures get the new label; an untouched file leaves steady.nc alone."""
    from suspsim.report.build import load_steady

    _, out, _, _ = tiny
    folder = tmp_path / "renamed"
    shutil.copytree(out / "runs", folder / "runs")
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY)
    result = cli.invoke(app, ["collect", str(toml), "--out", str(folder)])
    assert result.exit_code == 0, result.output
    steady = folder / "steady.nc"
    old = os.path.getmtime(steady) - 100  # well before: no run and no file is newer
    os.utime(steady, (old + 50, old + 50))
    for p in (folder / "runs").glob("*.nc"):
        os.utime(p, (old, old))
    os.utime(toml, (old, old))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", coll.CollectWarning)
        assert sorted(load_steady(folder).variant.values.tolist()) == ["dry", "lubricated"]
        assert os.path.getmtime(steady) == old + 50  # not collected again
        toml.write_text(TINY.replace('name = "dry"', 'name = "arid"'))  # newer now
        assert sorted(load_steady(folder).variant.values.tolist()) == ["arid", "lubricated"]


def test_collecting_again_keeps_the_fit_of_the_unsteady_runs(tiny, tmp_path):
    """A steady.nc collected with the unsteady runs in its fit (--fit-unsteady) is
    collected again (by report, when a run is newer) with them in the fit too."""
    _, out, _, _ = tiny
    folder = tmp_path / "again"
    shutil.copytree(out / "runs", folder / "runs")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", coll.CollectWarning)
        first = coll.collect(folder, fit_unsteady=True)
        again = coll.collect_again(folder)
    assert first.attrs["fit_with_unsteady"] == 1
    assert again.attrs["fit_with_unsteady"] == 1
