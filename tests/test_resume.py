"""Robustness: checkpoints and resume (SIGKILL, SIGTERM), parallel tasks, failed runs."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr

from suspsim.campaign_file import load_campaign
from suspsim.layout import RunPaths
from suspsim.spec import resolve

CAMPAIGN = """
name = "resume"
[base]
seed = 3
[base.geometry]
n_particles = 300
[base.loading]
inertial_number = 0.01
strain = 1.0
[base.output]
steady_min_strain = 0.2
"""


def suspsim(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "suspsim.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)



def wait_for(path: Path, proc, timeout=120.0):
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, "no checkpoint appeared"
        time.sleep(0.05)


def assert_same_samples(a: Path, b: Path):
    with xr.open_dataset(a) as da, xr.open_dataset(b) as db:
        assert da.sizes["strain"] == db.sizes["strain"]
        for name in ("strain_measured", "T_x", "T_y", "phi", "tau_contact", "height",
                     "profile_phi", "profile_tau_contact"):
            np.testing.assert_array_equal(da[name].values, db[name].values, err_msg=name)
        assert float(da.mu_steady) == float(db.mu_steady)


def test_sigkill_then_resume_gives_the_uninterrupted_result(tmp_path, write_toml):
    toml = write_toml(CAMPAIGN)
    entry_id = load_campaign(toml).runs()[0].run_id
    ref = suspsim("run", str(toml), "--out", str(tmp_path / "ref"))
    assert ref.wait() == 0, ref.communicate()
    out = tmp_path / "killed"
    proc = suspsim("run", str(toml), "--out", str(out), "--checkpoint-every", "1")
    ckpt = RunPaths(out, entry_id).checkpoint
    wait_for(ckpt, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "runs" / f"{entry_id}.nc").exists()
    again = suspsim("run", str(toml), "--out", str(out))
    stdout, stderr = again.communicate()
    assert again.returncode == 0, stderr
    assert "resumed from its checkpoint" in stderr
    assert not ckpt.exists()
    assert_same_samples(out / "runs" / f"{entry_id}.nc", tmp_path / "ref" / "runs" / f"{entry_id}.nc")


def test_sigterm_writes_a_checkpoint_and_exits_cleanly(tmp_path, write_toml):
    # long enough that the signal (after a `list` call) comes during the shear
    toml = write_toml(CAMPAIGN.replace("strain = 1.0", "strain = 20.0"))
    entry_id = load_campaign(toml).runs()[0].run_id
    out = tmp_path / "out"
    proc = suspsim("run", str(toml), "--out", str(out), "--checkpoint-every", "1")
    wait_for(RunPaths(out, entry_id).checkpoint, proc)  # the shear phase has started
    live = subprocess.run([sys.executable, "-m", "suspsim.cli", "list", str(toml), "--out",
                           str(out)], capture_output=True, text=True)
    assert "running" in live.stdout and "strain" in live.stdout
    os.remove(RunPaths(out, entry_id).checkpoint)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 75, stderr
    assert "Traceback" not in stderr and "resume" in stderr
    assert RunPaths(out, entry_id).checkpoint.exists()  # written on the signal
    listing = subprocess.run([sys.executable, "-m", "suspsim.cli", "list", str(toml), "--out",
                              str(out)], capture_output=True, text=True)
    assert "interrupted" in listing.stdout


def test_two_tasks_in_parallel_on_one_folder(tmp_path, write_toml):
    toml = write_toml(CAMPAIGN.replace("strain = 1.0", "strain = 0.3")
                 + '[sweep]\nfield = "loading.inertial_number"\nvalues = [0.01, 0.02]\n')
    out = tmp_path / "out"
    procs = [suspsim("run", str(toml), "--out", str(out), "--task", str(k)) for k in (0, 1)]
    for p in procs:
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr
    files = sorted((out / "runs").glob("*.nc"))
    assert len(files) == 2
    assert not list(out.rglob("*.tmp"))  # no leftovers of the atomic writes


def test_a_diverging_run_fails_alone(tmp_path, write_toml):
    toml = write_toml(CAMPAIGN.replace("strain = 1.0", "strain = 0.3")
                 + '[sweep]\nfield = "numerics.max_overlap"\nvalues = [0.3, 1e-6]\n')
    out = tmp_path / "out"
    proc = suspsim("run", str(toml), "--out", str(out))
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 1
    assert "FAILED" in stderr and "overlap" in stderr
    runs = load_campaign(toml).runs()
    with xr.open_dataset(out / "runs" / f"{runs[0].run_id}.nc") as ok:
        assert ok.attrs["status"] in ("done", "unsteady")  # finished (a short run)
    with xr.open_dataset(out / "runs" / f"{runs[1].run_id}.nc") as bad:
        assert bad.attrs["status"] == "failed" and "overlap" in bad.attrs["error"]


def test_packing_made_once_under_a_lock(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    from suspsim import packings
    from suspsim.testing import small_run_config

    cfg = small_run_config(n_particles=200)
    calls = []
    real = packings.make_packing

    def counting(c, log=None, **kw):
        calls.append(1)
        return real(c, log, **kw)

    packings.make_packing = counting
    try:
        with ThreadPoolExecutor(2) as pool:
            made = list(pool.map(lambda _: packings.prepare(resolve(cfg), tmp_path), range(2)))
    finally:
        packings.make_packing = real
    assert len(calls) == 1
    np.testing.assert_array_equal(made[0].x, made[1].x)
    assert not list(tmp_path.glob("*.json"))  # the maker's holder record is gone


def test_sigterm_to_a_worker_pool_stops_everything_resumably(tmp_path, write_toml):
    toml = write_toml(CAMPAIGN.replace("strain = 1.0", "strain = 2.0")
                 + '[sweep]\nfield = "loading.inertial_number"\nvalues = [0.01, 0.011, 0.012]\n')
    out = tmp_path / "out"
    runs = load_campaign(toml).runs()
    proc = suspsim("run", str(toml), "--out", str(out), "--workers", "2")
    t0 = time.monotonic()
    while len(list((out / "status").glob("*.json"))) < 2 if (out / "status").exists() else True:
        assert proc.poll() is None and time.monotonic() - t0 < 120, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 75, stderr
    ckpts = {p.stem for p in (out / "checkpoints").glob("*.npz")}
    assert ckpts == {runs[0].run_id, runs[1].run_id}  # the third never started
    assert not list((out / "runs").glob("*.nc"))
    again = suspsim("run", str(toml), "--out", str(out), "--workers", "2")
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode == 0, stderr
    assert stderr.count("resumed from its checkpoint") == 2
    assert len(list((out / "runs").glob("*.nc"))) == 3


def test_atomic_files_are_readable_like_normal_files(tmp_path):
    """mkstemp's 0600 must not survive the rename: results are shared on HPC machines."""
    import os
    import stat

    from suspsim import files

    path = tmp_path / "a.json"
    files.write_json_atomic({"x": 1}, path)
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
    assert list(tmp_path.iterdir()) == [path]  # no temporary left behind


EXTEND = """
name = "extend"
[base]
seed = 4
[base.geometry]
n_particles = 200
[base.loading]
viscous_number = 0.2
strain = {strain}
[base.hydrodynamics]
rolling = false
twist = false
[base.output]
steady_min_strain = {start}
snapshots = false
"""


def test_a_longer_strain_continues_a_finished_run_bit_for_bit(tmp_path, write_toml, packing_cache,
                                                            capfd):
    """Raising loading.strain keeps the run id and continues the finished run from its
    final state: the samples equal those of a run made straight to the longer strain. A new
    steady-window start re-analyses it the same way; results stored under an earlier id of
    the same configuration are adopted, not recomputed."""
    from suspsim import campaign as camp

    def run(text, out, name):
        c = load_campaign(write_toml(text, name))
        (out / "packings").mkdir(parents=True, exist_ok=True)
        for p in packing_cache.glob("*.npz"):  # share the session's packings
            target = out / "packings" / p.name
            if not target.exists():
                target.symlink_to(p)
        logs = []
        outcomes = camp.run_campaign(c, out, log=logs.append)
        return c, outcomes, logs

    short = EXTEND.format(strain=0.3, start=0.05)
    long = EXTEND.format(strain=0.5, start=0.05)
    c_short, _, _ = run(short, tmp_path / "ext", "short.toml")
    entry = camp.entries(c_short, tmp_path / "ext")[0]
    assert entry.paths.final_state.exists()
    capfd.readouterr()
    c_long, _, _ = run(long, tmp_path / "ext", "long.toml")
    assert "continues from its final state at strain 0.3" in capfd.readouterr().err
    assert c_long.runs()[0].run_id == c_short.runs()[0].run_id
    run(long, tmp_path / "straight", "straight.toml")
    assert_same_samples(tmp_path / "ext" / "runs" / f"{entry.run_id}.nc",
                        tmp_path / "straight" / "runs" / f"{entry.run_id}.nc")
    with xr.open_dataset(tmp_path / "ext" / "runs" / f"{entry.run_id}.nc") as ds:
        assert float(ds.strain_measured[-1]) >= 0.5 - 1e-9
    # `run --extend-to 0.5` on the short campaign does the same, and the short campaign
    # then counts the longer run as finished
    flagged = tmp_path / "flagged"
    run(short, flagged, "short.toml")
    outcomes = camp.run_campaign(c_short, flagged, task=0, extend_to=0.5)
    assert len(outcomes) == 1 and outcomes[0].status in camp.FINISHED
    assert_same_samples(flagged / "runs" / f"{entry.run_id}.nc",
                        tmp_path / "straight" / "runs" / f"{entry.run_id}.nc")
    assert camp.run_campaign(c_short, flagged) == []
    # a finished run is not rerun; a new window start re-analyses it without new samples
    _, outcomes, _ = run(long, tmp_path / "ext", "again.toml")
    assert outcomes == []
    later = EXTEND.format(strain=0.5, start=0.2)
    _, outcomes, _ = run(later, tmp_path / "ext", "later.toml")
    assert len(outcomes) == 1
    with xr.open_dataset(tmp_path / "ext" / "runs" / f"{entry.run_id}.nc") as ds:
        assert float(ds.steady_strain_start) >= 0.2 - 1e-9
    # an earlier id of the same configuration: adopted
    moved = tmp_path / "ext" / "runs" / "0123456789ab.nc"
    (tmp_path / "ext" / "runs" / f"{entry.run_id}.nc").rename(moved)
    _, outcomes, logs = run(later, tmp_path / "ext", "adopt.toml")
    assert outcomes == [] and any("adopted" in line for line in logs)
    assert not moved.exists()
