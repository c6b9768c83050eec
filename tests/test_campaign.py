"""Campaign expansion, run ids, bad campaign files, process pool, Dask, collection."""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from suspsim import campaign as camp
from suspsim.campaign_file import load_campaign
from suspsim.cli import app
from suspsim.config import ConfigError

cli = CliRunner()
ROOT = Path(__file__).resolve().parents[1]

STUDY = """
name = "study"
seeds = [1, 2]
[base]
seed = 1
[base.geometry]
n_particles = 200
[base.loading]
strain = 0.1
[base.output]
steady_min_strain = 0.0
[[series]]
control = "viscosity"
viscous_number = [0.1, 0.2]
[[series]]
name = "by_rate"
control = "shear_rate"
viscous_number = [0.1]
hydrodynamics = { viscosity = 50.0 }
[[variants]]
name = "normal"
hydrodynamics = { shear = false, rolling = false, twist = false }
[[variants]]
name = "dry"
cross_series = false
loading = { inertial_number = 0.1 }
"""



def test_expansion_product_and_labels(tmp_path, write_toml):
    c = load_campaign(write_toml(STUDY))
    runs = c.expand()
    # (3 series points for 'normal' + 1 for 'dry') x 2 seeds
    assert len(runs) == 8
    wet = [r for r in runs if r.labels["variant"] == "normal"]
    assert {(r.labels["series"], r.labels["I_v"]) for r in wet} == {
        ("viscosity", 0.1), ("viscosity", 0.2), ("by_rate", 0.1)}
    for r in wet:
        assert r.config.rates().viscous_number == pytest.approx(r.labels["I_v"])
        assert not r.config.hydrodynamics.shear
    by_rate = next(r for r in wet if r.labels["series"] == "by_rate")
    assert by_rate.config.rates().viscosity == 50.0
    dry = [r for r in runs if r.labels["variant"] == "dry"]
    assert len(dry) == 2 and all(r.config.rates().viscosity == 0 for r in dry)
    assert {r.config.seed for r in runs} == {1, 2}


def test_run_ids_are_stable_and_sensitive(tmp_path, write_toml):
    a = [r.run_id for r in load_campaign(write_toml(STUDY)).runs()]
    b = [r.run_id for r in load_campaign(write_toml(STUDY, "again.toml")).runs()]
    assert a == b and len(set(a)) == len(a)
    changed = STUDY.replace("viscous_number = [0.1, 0.2]", "viscous_number = [0.1, 0.25]")
    c = [r.run_id for r in load_campaign(write_toml(changed, "c2.toml")).runs()]
    assert sum(x != y for x, y in zip(a, c)) == 2  # the two runs at I_v = 0.2 (two seeds)


@pytest.mark.parametrize("body,words", [
    ("[base.loading]\nstrainn = 1\n", "loading.strainn"),
    ("[[series]]\nviscous_number = []\n", "series.0.viscous_number"),
    ("[base.hydrodynamics]\nviscosity = -1.0\n", "hydrodynamics.viscosity"),
    ('[[series]]\ncontrol = "shear_rate"\nviscous_number = [0.1]\n', "viscosity > 0"),
    ('[[variants]]\nname = "x"\nhydrodynamics = { normall = true }\n', "hydrodynamics.normall"),
    ("bogus = 3\n", "bogus"),
    # the default steady_min_strain = 1 leaves a single sample: no steady window
    ("[base.loading]\nstrain = 1.0\n", "loading.strain = 1 leaves 1 samples"),
])
def test_bad_campaign_files_exit_2_naming_the_field(tmp_path, body, words, write_toml):
    path = write_toml('name = "bad"\n' + body)
    result = cli.invoke(app, ["validate", str(path)])
    assert result.exit_code == 2, result.output
    assert words in result.output
    with pytest.raises(ConfigError):
        load_campaign(path)


def test_validate_prints_the_expanded_table(tmp_path, write_toml):
    result = cli.invoke(app, ["validate", str(write_toml(STUDY))])
    assert result.exit_code == 0
    assert "8 runs" in result.output and "by_rate" in result.output and "dry" in result.output


SMALL = """
name = "small"
[base]
seed = 2
[base.geometry]
n_particles = 200
[base.loading]
inertial_number = 0.1
strain = 0.3
[base.output]
steady_min_strain = 0.05
[sweep]
field = "loading.inertial_number"
values = [0.05, 0.1]
"""


def test_worker_pool_runs_all_and_collect(tmp_path, write_toml):
    out = tmp_path / "out"
    result = cli.invoke(app, ["run", str(write_toml(SMALL)), "--out", str(out),
                              "--workers", "2"])
    assert result.exit_code == 0, result.output
    assert len(list((out / "runs").glob("*.nc"))) == 2
    result = cli.invoke(app, ["collect", str(out)])
    assert result.exit_code == 0, result.output
    with xr.open_dataset(out / "steady.nc") as ds:
        assert ds.sizes["run"] == 2
        for name in ("mu", "mu_err", "phi", "phi_err", "tau_contact", "T_y"):
            assert name in ds
        for coord in ("I_v", "pressure", "viscosity", "shear_rate", "roughness", "seed",
                      "run_id", "variant", "series"):
            assert coord in ds.coords
        assert sorted(ds.task.values.tolist()) == [0, 1]
        # the steady-window microstructure of each run, on (run, theta)
        for name in ("contact_density", "gap_mean", "vn_mean", "tau_contact_density"):
            assert ds[name].dims == ("run", "theta")
        assert ds.sizes["theta"] == 18 and np.isfinite(ds.contact_density).all()


def test_dask_executor_on_a_local_cluster(tmp_path, write_toml):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        result = cli.invoke(app, ["run", str(write_toml(SMALL)), "--out", str(out),
                                  "--executor", "dask", "--scheduler", cluster.scheduler_address])
    assert result.exit_code == 0, result.output
    assert len(list((out / "runs").glob("*.nc"))) == 2
    for entry in camp.entries(load_campaign(tmp_path / "c.toml"), out):
        assert camp.status(entry)[0] in camp.FINISHED  # tiny runs: often "unsteady"


@pytest.mark.parametrize("path", sorted((ROOT / "campaigns").glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_campaigns_expand_and_round_trip(path):
    runs = load_campaign(path).runs()
    assert runs
    for cfg in runs:
        # what a run dataset stores must read back to the same run (collect relies on it)
        again = type(cfg).model_validate_json(cfg.model_dump_json())
        assert again.run_id == cfg.run_id and again.rates() == cfg.rates()


def _scheduler_address(info, deadline: float) -> str:
    """The address the dask scheduler writes into its scheduler file, once the file is
    complete (it appears before its JSON is written: reading it at once may find it empty)."""
    import json
    import time

    while time.monotonic() < deadline:
        try:
            return json.loads(info.read_text())["address"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            time.sleep(0.2)
    raise TimeoutError(f"the dask scheduler wrote no address into {info} within 60 s")


@pytest.fixture
def dask_cluster(tmp_path):
    """A real `dask scheduler` and `dask worker` (loopback, free ports), each started in its
    own working directory, as on a cluster; yields (scheduler address, worker folder). Both
    processes are stopped at the end."""
    pytest.importorskip("distributed")
    import os
    import shutil
    import subprocess
    import time

    dask = shutil.which("dask")
    if dask is None:
        pytest.skip("no `dask` command")
    worker_dir = tmp_path / "worker_cwd"
    worker_dir.mkdir()
    info = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = []
    try:
        procs.append(subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)], cwd=worker_dir, env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = _scheduler_address(info, deadline=time.monotonic() + 60)
        procs.append(subprocess.Popen(
            [dask, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
             "--no-dashboard"], cwd=worker_dir, env=env,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        distributed = pytest.importorskip("distributed")
        with distributed.Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=60)
        yield address, worker_dir
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


TINY = SMALL.replace("values = [0.05, 0.1]", "values = [0.1]").replace("strain = 0.3",
                                                                       "strain = 0.15")


def test_dask_writes_under_the_clients_folder(tmp_path, dask_cluster, monkeypatch):
    """With the default (relative) output folder and a relative campaign file, the runs of
    a Dask worker started elsewhere land in the client's results/<campaign>/ and record the
    client's command line, not the worker's."""
    address, worker_dir = dask_cluster
    client_dir = tmp_path / "client_cwd"
    client_dir.mkdir()
    (client_dir / "c.toml").write_text(TINY)
    monkeypatch.chdir(client_dir)
    monkeypatch.setattr("sys.argv", ["suspsim", "run", "c.toml", "--executor", "dask",
                                     "--scheduler", address])
    result = cli.invoke(app, ["run", "c.toml", "--executor", "dask", "--scheduler", address])
    assert result.exit_code == 0, result.output
    runs = list((client_dir / "results" / "small" / "runs").glob("*.nc"))
    assert len(runs) == 1, result.output
    assert not (worker_dir / "results").exists()
    entry = camp.entries(load_campaign(client_dir / "c.toml"), Path("results/small"))[0]
    assert camp.status(entry)[0] in camp.FINISHED
    with xr.open_dataset(runs[0]) as ds:
        line = ds.attrs["command_line"]
    assert line.startswith("suspsim run "), line
    assert "dask worker" not in line and "dask-worker" not in line
    # the campaign file and the output folder as the client resolves them
    assert str(client_dir / "c.toml") in line, line


def test_an_unsteady_run_says_to_which_strain_to_shear(tmp_path, write_toml):
    """The tiny run ends short of effective samples: the warning, `suspsim list` and the
    dataset give the strain at which its window would hold them, beyond its own."""
    out = tmp_path / "out"
    result = cli.invoke(app, ["run", str(write_toml(TINY)), "--out", str(out)])
    assert result.exit_code == 0, result.output
    (path,) = (out / "runs").glob("*.nc")
    with xr.open_dataset(path) as ds:
        assert ds.attrs["status"] == "unsteady"
        needed = float(ds.attrs["steady_strain_needed"])
    assert needed > 0.15
    assert f"shear to strain {needed:.3g} at least" in result.output
    listed = cli.invoke(app, ["list", str(tmp_path / "c.toml"), "--out", str(out)],
                        env={"COLUMNS": "200"})
    assert listed.exit_code == 0, listed.output
    assert f"shear to strain {needed:.3g}" in listed.output
    assert f"({needed - 0.15:.2g} more)" in listed.output


COSTS = """
name = "costs"
[base.geometry]
n_particles = 200
[base.loading]
strain = 2.0
[[series]]
control = "viscosity"
viscous_number = [0.005, 0.2]
[[variants]]
name = "lubricated"
[[variants]]
name = "coupled"
hydrodynamics = { pore_pressure = true }
[[variants]]
name = "dry"
cross_series = false
loading = { inertial_number = 0.14 }
"""


def test_a_pool_starts_the_dearest_runs_first(tmp_path, write_toml, monkeypatch):
    """expected_cost ranks the runs as their measured costs do (a lower shear rate, the pore
    pressure and a fluid each cost more), and the pool submits them in that order."""
    c = load_campaign(write_toml(COSTS))
    entries = camp.entries(c, tmp_path)
    cost = {(e.labels["variant"], round(e.config.rates().viscous_number, 3)):
            camp.expected_cost(e) for e in entries}
    assert cost[("lubricated", 0.005)] > cost[("lubricated", 0.2)] > cost[("dry", 0.0)] > 0
    assert cost[("coupled", 0.2)] > cost[("lubricated", 0.2)]
    submitted = []

    class Recorder:  # the pool, recording what is submitted and running nothing
        def __init__(self, *args, **kwargs):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def submit(self, fn, entry, *args, **kwargs):
            submitted.append(entry.task)
            raise RuntimeError("recorded")

    monkeypatch.setattr(camp, "ProcessPoolExecutor", Recorder)
    monkeypatch.setattr(camp, "warm_up", lambda: None)
    with pytest.raises(RuntimeError, match="recorded"):
        camp._run_pool(entries, c.name, 2, 300.0, None, 1, None, [], print)
    by_cost = sorted(entries, key=camp.expected_cost, reverse=True)
    assert submitted == [by_cost[0].task]  # the first submission is the dearest run
