"""Faults (issue 14): bad input exits 2 naming the file and the field before anything runs;
corrupt files are named, moved aside and recomputed; runs are claimed; signals are honoured
during the preparation; a failed final write loses nothing; no traceback anywhere.

Tiny systems (N = 200, strain 0.3): such runs end 'unsteady', which counts as finished.
"""

import errno
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from suspsim import files, io, lease
from suspsim.campaign_file import load_campaign
from suspsim.cli import app
from suspsim.layout import RunPaths

cli = CliRunner()

TINY = """
name = "tiny"
[base]
seed = 1
[base.geometry]
n_particles = 200
[base.loading]
inertial_number = 0.05
strain = 0.3
[base.output]
steady_min_strain = 0.05
snapshots = false
"""
TWO = TINY + '[sweep]\nfield = "loading.inertial_number"\nvalues = [0.05, 0.06]\n'
FINISHED = ("done", "unsteady")


def invoke(*args):
    result = cli.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        result.output, result.exception)
    return result


def spawn(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "suspsim.cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def wait_for(path: Path, proc, timeout=120.0):
    t0 = time.monotonic()
    while not path.exists():
        if proc.poll() is not None:
            pytest.fail(f"ended before {path} appeared: {proc.communicate()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail(f"{path} did not appear in {timeout} s: {proc.communicate()[1][-2000:]}")
        time.sleep(0.05)


def finish(proc, timeout=120):
    """(returncode, stdout, stderr) of a spawned command; never a traceback nor a hang."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"hung: killed after {timeout} s; stderr: {err[-2000:]}")
    assert "Traceback" not in err, err
    return proc.returncode, out, err


class Lines:
    """A spawned command's stderr read by a thread, so that a test can wait for a line
    with a deadline (a hung command fails the test instead of hanging it)."""

    def __init__(self, proc):
        self.proc, self.seen, self._queue = proc, [], queue.Queue()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.proc.stderr:
            self._queue.put(line)
        self._queue.put(None)

    def wait_for(self, words: str, timeout: float = 120.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if line is None:
                break
            self.seen.append(line)
            if words in line:
                return line
        self.proc.kill()
        pytest.fail(f"no line with {words!r}; stderr: {''.join(self.seen)[-2000:]}")

    def finish(self, timeout: float = 120.0) -> tuple[int, str]:
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            pytest.fail(f"hung: killed after {timeout} s")
        self._thread.join()
        while (line := self._queue.get()) is not None:
            self.seen.append(line)
        err = "".join(self.seen)
        assert "Traceback" not in err, err
        return self.proc.returncode, err


def ids(toml):
    c = load_campaign(toml)
    return [r.run_id for r in c.runs()], c.runs()[0].packing_id


def run_id(toml):
    """The run id of a one-run campaign file."""
    return load_campaign(toml).runs()[0].run_id


def ran_once(tmp_path_factory, text, label):
    """The output folder of campaign `text` run once, uninterrupted (the body of the
    module-scoped `reference` fixtures)."""
    root = tmp_path_factory.mktemp(label)
    toml = root / "campaign.toml"
    toml.write_text(text)
    result = invoke("run", toml, "--out", root / "out")
    assert result.exit_code == 0, result.output
    return root / "out"


def copy_of(reference, out, *folders):
    """An output folder with copies of the reference's `folders` (no claims)."""
    for name in folders:
        shutil.copytree(reference / name, out / name,
                        ignore=shutil.ignore_patterns("*.lock", "*.json"))
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny campaign run once, uninterrupted: its folder (packing, dataset)."""
    return ran_once(tmp_path_factory, TINY, "reference")


def with_packing(reference, out: Path) -> Path:
    """An output folder holding the reference packing (its runs skip the compaction)."""
    shutil.copytree(reference / "packings", out / "packings",
                    ignore=shutil.ignore_patterns("*.lock", "*.json"))
    return out


@contextmanager
def mounted_tmpfs(path: Path, options: str):
    """A tmpfs at `path` (root on Linux only: else the test is skipped), unmounted after."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a file system needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


# -- item 7 (and 2, 12): bad input exits 2 with the file and the field, before any work --
BAD_INPUT = [
    ("[base.loading]\npressure = inf\n", "base.loading.pressure"),
    ("[base.loading]\npressure = nan\n", "base.loading.pressure"),
    ("[base.loading]\npressure = -inf\n", "base.loading.pressure"),
    ("[base.hydrodynamics]\nviscosity = inf\n", "base.hydrodynamics.viscosity"),
    ("[base.material]\nradius_mean = inf\n", "base.material.radius_mean"),
    ("[base.material]\ndensity = inf\n", "base.material.density"),
    ("[base.material]\nstiffness = inf\n", "base.material.stiffness"),
    ("[base.loading]\nshear_rate = inf\n", "base.loading.shear_rate"),
    ("[base.loading]\nplate_mass = inf\n", "base.loading.plate_mass"),
    ("[base.loading]\npressure = true\n", "base.loading.pressure"),
    ('[base.loading]\npressure = "2"\n', "base.loading.pressure"),
    ("[base.geometry]\nn_particles = 1000.0\n", "base.geometry.n_particles"),
    ("[base.geometry]\nn_particles = true\n", "base.geometry.n_particles"),
    ("[base]\nseed = 1.5\n", "base.seed"),
    ("[base.hydrodynamics]\nnormal = 1\n", "base.hydrodynamics.normal"),
    ('[base.output]\nsnapshots = "yes"\n', "base.output.snapshots"),
    ("[base.loading]\ninertial_number = 0.1\nshear_rate = 2.0\n",
     "loading.shear_rate or loading.inertial_number, not both"),
    ('[base]\n[sweep]\nfield = "loading.strain"\nvalues = [2.0, inf]\n',
     "run 1 (loading.strain = inf): loading.strain: Input should be a finite number"),
    ("roughness = [0.03, nan]\n[base]\n", "roughness.1: Input should be a finite number"),
    ('[[series]]\nviscous_number = ["0.1"]\n', "series.0.viscous_number.0"),
    ("seeds = [1, true]\n[base]\n", "seeds.1: Input should be a valid integer"),
    ("seeds = []\n[base]\n", "seeds = []: give at least one value"),
    ("roughness = []\n[base]\n", "roughness = []: give at least one value"),
    ("[base.compaction]\ndamping = nan\n", "base.compaction.damping"),
    (('[base.loading]\niv_control = "pressure"\nviscous_number = 0.1\nshear_rate = 1e300\n'
      '[base.hydrodynamics]\nviscosity = 1e300\n'), "P [Pa] = inf"),
    ('[base.material]\nstiffness_per_pressure = 1e300\n[base.loading]\npressure = 1e300\n',
     "kappa [Pa] = inf"),
    # the cell is narrower than 3 largest diameters (at seed 1; seed 0 fits)
    ("[base]\nseed = 1\n[base.geometry]\nn_particles = 150\n", "geometry.n_particles = 150"),
]


@pytest.mark.parametrize("body,words", BAD_INPUT)
def test_bad_values_exit_2_naming_the_file_and_field(tmp_path, write_toml, body, words):
    path = write_toml('name = "bad"\n' + body)
    for command in ("validate", "run"):
        out = tmp_path / "out"
        result = invoke(command, path, *(["--out", out] if command == "run" else []))
        assert result.exit_code == 2, result.output
        assert str(path) in result.output and words in result.output, result.output
        assert not (out / "runs").exists()  # nothing started


def test_item1_infeasible_cell_agrees_with_the_preparation(tmp_path):
    # the seed decides the radii: N = 150 fits at seed 0, not at seed 1 (largest sphere)
    from suspsim import packings
    from suspsim.config import RunConfig
    from suspsim.spec import resolve

    ok = resolve(RunConfig.model_validate({"seed": 0, "geometry": {"n_particles": 150}}))
    bad = resolve(RunConfig.model_validate({"seed": 1, "geometry": {"n_particles": 150}}))
    assert packings.cell_problem(ok) == ""
    assert "geometry.height_ratio" in packings.cell_problem(bad)
    with pytest.raises(packings.PreparationError, match="narrower than 3 diameters"):
        packings.make_packing(bad)


def test_an_infeasible_cell_suggests_no_height_ratio_below_its_minimum():
    """N = 20 at height_ratio 18 would need height_ratio 2.2 to fit, under the minimum of
    4: the advice is the particle count only, and says why."""
    from suspsim import packings
    from suspsim.config import RunConfig
    from suspsim.spec import resolve

    text = packings.cell_problem(resolve(RunConfig.model_validate(
        {"seed": 1, "geometry": {"n_particles": 20}})))
    assert re.search(r"use about \d+ particles or more", text)
    assert "or less" not in text and "below its minimum 4" in text


def test_item1_a_failure_before_the_shear_writes_a_failed_dataset_and_is_retried(
        tmp_path, write_toml):
    # compaction.max_steps = 1000 is too few for N = 200: the preparation fails
    path = write_toml(TINY + "[base.compaction]\nmax_steps = 1000\n")
    out = tmp_path / "out"
    (run_id,), _ = ids(path)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 1, result.output
    assert "their datasets say why" in result.output
    with xr.open_dataset(out / "runs" / f"{run_id}.nc") as ds:
        assert ds.attrs["status"] == "failed"
        assert "compaction did not converge" in ds.attrs["error"]
        assert ds.attrs["run_id"] == run_id and ds.sizes["strain"] == 0
    listing = invoke("list", path, "--out", out)
    assert "failed" in listing.output and "compaction did not converge" in listing.output
    again = invoke("run", path, "--out", out)  # failed runs are retried, not skipped
    assert again.exit_code == 1 and "already, skipped" not in again.output


def test_item2_encodings(tmp_path):
    cases = {
        "latin1.toml": ('name = "x"\ndescription = "caf\u00e9"\n[base]\n'.encode("latin-1"),
                        "not UTF-8 text: byte 0xe9 at line 2"),
        "utf16.toml": ('name = "x"\n[base]\n'.encode("utf-16"), "UTF-16"),
        "binary.toml": (bytes(range(256)), "NUL bytes"),
        "bom.toml": (b"\xef\xbb\xbfname = 'x'\n[base.geometry]\nn_particles = 200\n", None),
    }
    for name, (raw, words) in cases.items():
        path = tmp_path / name
        path.write_bytes(raw)
        result = invoke("validate", path)
        if words is None:  # a UTF-8 byte order mark is accepted
            assert result.exit_code == 0, result.output
        else:
            assert result.exit_code == 2 and str(path) in result.output, result.output
            assert words in result.output, result.output


def test_item7_empty_file_is_no_campaign(tmp_path, write_toml):
    for text in ("", "# nothing\n", 'name = "x"\ndescription = "only words"\n'):
        path = write_toml(text)
        result = invoke("validate", path)
        assert result.exit_code == 2 and "no runs" in result.output, result.output
    assert invoke("validate", write_toml("[base.geometry]\nn_particles = 200\n")).exit_code == 0


@pytest.mark.parametrize("name", ["..", ".", "a/b", "../up"])
def test_item12_name_cannot_leave_results(write_toml, name):
    result = invoke("validate", write_toml(f'name = "{name}"\n[base]\n'))
    assert result.exit_code == 2 and "name" in result.output, result.output


def test_unreadable_campaign_paths(tmp_path):
    for path in (tmp_path / "missing.toml", tmp_path):
        result = invoke("validate", path)
        assert result.exit_code == 2 and "cannot read the file" in result.output


# -- item 3: a corrupt result is named, moved aside, recomputed ---------------------------
def test_item3_truncated_and_empty_results(reference, tmp_path, write_toml):
    path = write_toml(TWO)
    (id0, id1), _ = ids(path)
    out = with_packing(reference, tmp_path / "out")
    runs = out / "runs"
    runs.mkdir()
    good = next((reference / "runs").glob("*.nc")).read_bytes()
    (runs / f"{id0}.nc").write_bytes(good[: len(good) // 3])  # truncated
    (runs / f"{id1}.nc").write_bytes(b"")  # empty
    listing = invoke("list", path, "--out", out)
    assert listing.exit_code == 0
    for run_id in (id0, id1):
        row = next(line for line in listing.output.splitlines() if run_id in line)
        assert row.split()[3] == "corrupt" and f"{run_id}.nc is unreadable" in row, row
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    for run_id in (id0, id1):  # both recomputed: the first did not stop the campaign
        assert io.read_attrs(runs / f"{run_id}.nc")["status"] in FINISHED
        assert (runs / f"{run_id}.nc.corrupt").exists()
        assert f"{run_id}.nc is unreadable" in result.output and "moved aside" in result.output
    listing = invoke("list", path, "--out", out)
    assert "corrupt" not in listing.output


def test_item3_collect_and_report_skip_an_unreadable_result(reference, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference / "runs", out / "runs")
    (out / "runs" / "0123456789ab.nc").write_bytes(b"CDF\x01 truncated")
    result = invoke("collect", out)
    assert result.exit_code == 0, result.output
    assert "0123456789ab.nc is unreadable" in result.output and "moved aside" in result.output
    assert "1 runs collected" in result.output
    (out / "runs" / "ba9876543210.nc").write_bytes(b"")
    result = invoke("report", out, "--figures", "fig13", "--format", "png")
    assert "ba9876543210.nc is unreadable" in result.output
    assert (out / "runs" / "ba9876543210.nc.corrupt").exists()


# -- item 4: a corrupt checkpoint or packing is named, moved aside, recomputed -----------
def test_item4_corrupt_checkpoint_and_packing(reference, tmp_path, write_toml):
    path = write_toml(TINY)
    (run_id,), packing_id = ids(path)
    out = with_packing(reference, tmp_path / "out")
    paths = RunPaths(out, run_id)
    paths.checkpoint.parent.mkdir(parents=True)
    paths.checkpoint.write_bytes(b"PK\x03\x04 not a whole zip")
    packing = out / "packings" / f"{packing_id}.npz"
    packing.write_bytes(packing.read_bytes()[:500])
    listing = invoke("list", path, "--out", out)
    assert "corrupt" in listing.output and f"{run_id}.npz is unreadable" in listing.output
    paths.checkpoint.rename(tmp_path / "aside")  # the packing is reported too
    assert f"its packing {packing} is unreadable" in invoke("list", path, "--out", out).output
    (tmp_path / "aside").rename(paths.checkpoint)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert f"{packing_id}.npz is unreadable" in result.output
    assert f"{run_id}.npz is unreadable" in result.output
    assert packing.with_name(packing.name + ".corrupt").exists()
    assert files.corrupt_path(paths.checkpoint).exists() and not paths.checkpoint.exists()
    assert io.read_attrs(paths.dataset)["status"] in FINISHED
    # remade with the same seed: the same packing as the reference
    ref = np.load(reference / "packings" / f"{packing_id}.npz")
    np.testing.assert_array_equal(np.load(packing)["x"], ref["x"])
    listing = invoke("list", path, "--out", out)
    assert "set aside as unreadable" not in listing.output  # finished: no longer of concern


# -- items 5 and 10: runs are claimed; `list` shows the holder, and no dead one ----------
def test_item5_a_run_held_by_a_live_process_is_skipped(reference, tmp_path, write_toml):
    path = write_toml(TINY.replace("strain = 0.3", "strain = 50.0"))
    (run_id,), _ = ids(path)
    out = with_packing(reference, tmp_path / "out")
    first = spawn("run", path, "--out", out)  # the whole campaign
    try:
        wait_for(RunPaths(out, run_id).status, first)  # shearing, under its claim
        second = spawn("run", path, "--out", out, "--task", "0")
        rc, _, err = finish(second)
        assert rc == 0, err
        assert f"held by {lease.HOST} pid {first.pid}" in err and "compaction" not in err
        listing = invoke("list", path, "--out", out)
        assert "running" in listing.output and f"pid {first.pid}" in listing.output
    finally:
        first.kill()
        first.wait()


def test_item10_a_killed_run_is_not_listed_running(reference, tmp_path, write_toml):
    path = write_toml(TINY.replace("strain = 0.3", "strain = 50.0"))
    (run_id,), _ = ids(path)
    out = with_packing(reference, tmp_path / "out")
    proc = spawn("run", path, "--out", out, "--checkpoint-every", "1")
    wait_for(RunPaths(out, run_id).checkpoint, proc)
    assert "running" in invoke("list", path, "--out", out).output
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert RunPaths(out, run_id).status.exists()  # left behind, fresh
    listing = invoke("list", path, "--out", out)
    assert "running" not in listing.output and "interrupted" in listing.output


def test_item5_stale_claims_are_taken_over(reference, tmp_path, write_toml):
    path = write_toml(TINY)
    (run_id,), _ = ids(path)
    out = with_packing(reference, tmp_path / "out")
    record = lease.record_path(RunPaths(out, run_id).lease)
    record.parent.mkdir(parents=True)
    now = time.time()

    def holder(host, pid, age):
        record.write_text(json.dumps({"host": host, "pid": pid, "started": now - age,
                                      "heartbeat": now - age}))

    # another host, beating: its file system lock may not reach us, so it holds the run
    holder("elsewhere", 1234, 5.0)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0 and "held by elsewhere pid 1234" in result.output
    assert "running" in invoke("list", path, "--out", out).output
    # another host, silent for longer than STALE_AFTER: taken over
    holder("elsewhere", 1234, lease.STALE_AFTER + 1)
    assert "running" not in invoke("list", path, "--out", out).output
    # a dead process of this host: taken over at once
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    holder(lease.HOST, dead.pid, 1.0)
    assert "running" not in invoke("list", path, "--out", out).output
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert f"taking over from {lease.HOST} pid {dead.pid}" in result.output
    assert io.read_attrs(RunPaths(out, run_id).dataset)["status"] in FINISHED
    assert not record.exists()  # released


def test_item5_lease_excludes_a_second_holder(tmp_path):
    a, b = lease.Lease(tmp_path / "x.lock"), lease.Lease(tmp_path / "x.lock")
    assert a.try_acquire() is None
    held = b.try_acquire()
    assert held is not None and held.pid == os.getpid()
    a.release()
    assert b.try_acquire() is None
    b.release()
    assert not (tmp_path / "x.json").exists()


# -- item 6: a bad --out is refused before anything starts -------------------------------
def test_item6_output_folder_a_file(tmp_path, write_toml):
    path = write_toml(TINY)
    blocker = tmp_path / "file"
    blocker.write_text("")
    for out in (blocker, blocker / "below"):
        result = invoke("run", path, "--out", out)
        assert result.exit_code == 2, result.output
        assert "output folder" in result.output and str(blocker) in result.output


def test_item6_output_folder_read_only(tmp_path, write_toml):
    path = write_toml(TINY)
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        if os.access(out, os.W_OK):  # root writes anyway: a read-only file system instead
            out.chmod(0o755)
            with mounted_tmpfs(out, "ro,size=64k"):
                result = invoke("run", path, "--out", out)
        else:
            result = invoke("run", path, "--out", out)
    finally:
        out.chmod(0o755)
    assert result.exit_code == 2, result.output
    assert f"cannot write into {out}" in result.output


# -- items 8 and 9: the packing claim and signals during the preparation -----------------
def test_item8_empty_lock_and_foreign_stale_record_do_not_block(tmp_path, write_toml):
    path = write_toml(TINY)
    _, packing_id = ids(path)
    packings = tmp_path / "out" / "packings"
    packings.mkdir(parents=True)
    (packings / f"{packing_id}.lock").write_text("")  # left by the old lock code
    old = time.time() - lease.STALE_AFTER - 10
    (packings / f"{packing_id}.json").write_text(json.dumps(
        {"host": "elsewhere", "pid": 1, "started": old, "heartbeat": old}))
    proc = spawn("run", path, "--out", tmp_path / "out")
    rc, _, err = finish(proc)
    assert rc == 0, err
    assert "taking over from elsewhere pid 1" in err
    assert (packings / f"{packing_id}.npz").exists()


def test_item8_waiting_for_a_packing_is_interruptible(tmp_path, write_toml):
    path = write_toml(TINY)
    _, packing_id = ids(path)
    packings = tmp_path / "out" / "packings"
    holder = lease.Lease(packings / f"{packing_id}.lock")
    assert holder.try_acquire() is None  # "another process" makes the packing
    try:
        proc = spawn("run", path, "--out", tmp_path / "out")
        lines = Lines(proc)
        line = lines.wait_for("waiting")
        assert f"being made by {lease.HOST} pid {os.getpid()}" in line
        proc.send_signal(signal.SIGTERM)
        rc, err = lines.finish(timeout=30)
        assert rc == 75, err
        assert "while waiting for packing" in err
    finally:
        holder.release()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_item9_signal_during_compaction_stops_it(tmp_path, write_toml, sig):
    path = write_toml(TINY.replace("n_particles = 200", "n_particles = 3000"))
    (run_id,), packing_id = ids(path)
    out = tmp_path / "out"
    proc = spawn("run", path, "--out", out)
    wait_for(out / "packings" / f"{packing_id}.json", proc)  # making the packing
    time.sleep(1.0)
    proc.send_signal(sig)
    rc, _, err = finish(proc, timeout=60)
    assert rc == 75, err
    assert "during the preparation" in err
    assert not (out / "packings" / f"{packing_id}.npz").exists()
    assert not (out / "packings" / f"{packing_id}.json").exists()  # claim released
    assert not RunPaths(out, run_id).dataset.exists()
    listing = invoke("list", path, "--out", out)
    assert "todo" in listing.output


# -- item 11: write failures name the file; the final checkpoint keeps the shear ---------
def test_item11_failed_final_write_keeps_the_shear(reference, tmp_path, write_toml,
                                                    monkeypatch):
    path = write_toml(TINY)
    (run_id,), _ = ids(path)
    out = with_packing(reference, tmp_path / "out")
    paths = RunPaths(out, run_id)
    real = xr.Dataset.to_netcdf

    def full_disk(self, target, *args, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full_disk)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 1, result.output
    assert f"cannot write {paths.dataset}: No space left on device" in result.output
    assert "no dataset could be written" in result.output
    assert "their datasets say why" not in result.output
    assert paths.checkpoint.exists() and not paths.dataset.exists()
    monkeypatch.setattr(xr.Dataset, "to_netcdf", real)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert "shear finished: writing its dataset" in result.output
    assert not paths.checkpoint.exists()
    ref = next((reference / "runs").glob("*.nc"))
    with xr.open_dataset(paths.dataset) as a, xr.open_dataset(ref) as b:
        assert a.sizes["strain"] == b.sizes["strain"]
        for name in ("strain", "T_x", "T_y", "phi", "height"):
            np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_item11_full_file_system(reference, tmp_path, write_toml):
    path = write_toml(TINY)
    out = tmp_path / "full"
    with mounted_tmpfs(out, "size=48k"):
        with_packing(reference, out)  # the packing fits; the checkpoint does not
        result = invoke("run", path, "--out", out)
    assert result.exit_code == 1, result.output
    assert "No space left on device" in result.output and f"cannot write {out}" in result.output


# -- a sweep over a whole table is refused before anything runs ---------------------------
@pytest.mark.parametrize("sweep", [
    'field = "loading"\nvalues = [{ inertial_number = 0.05 }, { inertial_number = 0.06 }]',
    'field = "hydrodynamics"\nvalues = [{ shear = true }, { shear = false }]',
])
def test_a_sweep_over_a_whole_table_is_refused(tmp_path, write_toml, sweep):
    # each run's configuration is valid: it failed after its whole shear, on the dataset
    words = "sweep.values: Value error, value 0 is a table: a sweep varies one field"
    path = write_toml(TINY + "[sweep]\n" + sweep + "\n")
    out = tmp_path / "out"
    for command in ("validate", "run"):
        result = invoke(command, path, *(["--out", out] if command == "run" else []))
        assert result.exit_code == 2, result.output
        assert str(path) in result.output and words in result.output, result.output
    assert not (out / "runs").exists()


# -- read-only commands do not write into a folder that is not suspsim's ------------------
def test_collect_and_report_leave_a_foreign_folder_alone(tmp_path):
    out = tmp_path / "notes"
    (out / "runs").mkdir(parents=True)
    mine = {"a.nc": b"my notes, not netCDF\n", "b.nc": b"\x89PNG\r\n\x1a\n an image"}
    for name, data in mine.items():
        (out / "runs" / name).write_bytes(data)
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    for command in (["collect", out], ["report", out, "--figures", "fig13",
                                       "--format", "png"]):
        result = invoke(*command)
        assert result.exit_code == 2, result.output
        assert "a.nc is unreadable" in result.output and "not moved" in result.output
        assert sorted(p.relative_to(out) for p in out.rglob("*")) == before  # nothing made
    for name, data in mine.items():
        assert (out / "runs" / name).read_bytes() == data


# -- no tracebacks: broken inputs and environments are named -----------------------------
def test_collect_include_of_a_broken_file_names_it(reference, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference / "runs", out / "runs")
    assert invoke("collect", out).exit_code == 0
    good = (out / "steady.nc").read_bytes()
    for name, data in (("truncated.nc", good[: len(good) // 2]), ("notes.nc", b"hello\n")):
        bad = tmp_path / name
        bad.write_bytes(data)
        result = invoke("collect", out, "--include", bad)
        assert result.exit_code == 2, result.output
        assert f"{bad}: not a readable collected dataset" in result.output, result.output


def test_deeply_nested_toml_is_a_config_error(write_toml):
    path = write_toml("x = " + "[" * 500 + "]" * 500 + "\n[base]\n")
    result = invoke("validate", path)
    assert result.exit_code == 2 and "nested too deeply" in result.output, result.output


def test_a_dataset_of_a_newer_configuration_is_named_and_skipped(reference, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference / "runs", out / "runs")
    (path,) = sorted((out / "runs").glob("*.nc"))
    ds = io.read_run(path)
    cfg = json.loads(ds.attrs["config"])
    cfg["numerics"]["a_field_of_tomorrow"] = 1
    ds.attrs["config"] = json.dumps(cfg)
    io.write_atomic(ds, path)
    result = invoke("collect", out)  # the only run: skipped, then nothing to collect
    assert result.exit_code == 2, result.output
    assert f"{path}: its configuration cannot be read by this suspsim" in result.output
    assert "numerics.a_field_of_tomorrow" in result.output and path.exists()


def test_report_on_a_broken_steady_nc_and_collect_elsewhere(reference, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference / "runs", out / "runs")
    (out / "steady.nc").write_bytes(b"CDF\x01 truncated")  # newer than the runs
    result = invoke("report", out, "--figures", "fig13", "--format", "png")
    assert result.exit_code == 2, result.output
    assert "the report cannot read its results" in result.output
    blocked = tmp_path / "file"
    blocked.write_text("")
    result = invoke("collect", out, "--output", blocked / "steady.nc")
    assert result.exit_code == 1 and f"cannot write {blocked / 'steady.nc'}" in result.output
    result = invoke("collect", out, "--output", tmp_path / "elsewhere.nc")
    assert result.exit_code == 0 and "elsewhere.nc" in result.output, result.output
    assert io.read_run(tmp_path / "elsewhere.nc").sizes["run"] == 1


def test_an_unreachable_dask_scheduler_is_an_error(tmp_path, write_toml):
    pytest.importorskip("distributed")
    path = write_toml(TINY)
    result = invoke("run", path, "--out", tmp_path / "out", "--executor", "dask",
                    "--scheduler", "tcp://127.0.0.1:1")
    assert result.exit_code == 2, result.output
    assert "--scheduler tcp://127.0.0.1:1: cannot reach a Dask scheduler" in result.output


# -- runs of other bins in one folder: named, not dropped silently ------------------------

def test_runs_of_other_microstructure_bins_are_named_not_dropped(tmp_path, write_toml):
    # two runs of 12 and 18 bins (a tie: the fewer bins are kept), the other one named
    path = write_toml(TINY + '[sweep]\nfield = "output.microstructure_bins"\n'
                      "values = [18, 12]\n")
    runs = load_campaign(path).runs()
    out = tmp_path / "out"
    assert invoke("run", path, "--out", out).exit_code == 0
    result = invoke("collect", out)
    assert result.exit_code == 0, result.output
    assert "theta bins differ (12 bins: 1, 18 bins: 1 runs)" in result.output, result.output
    assert f"no microstructure for 1 run: {runs[0].run_id}" in result.output
    with xr.open_dataset(out / "steady.nc") as ds:
        assert ds.sizes["theta"] == 12
        micro = [v for v in ds.data_vars if "theta" in ds[v].dims]
        assert micro and np.isfinite(ds[micro[0]].sel(run=runs[1].run_id)).all()
        assert np.isnan(ds[micro[0]].sel(run=runs[0].run_id)).all()


# -- a lowered strain: said, not silent -----------------------------------------------
def test_a_lowered_strain_is_said(reference, tmp_path, write_toml):
    out = tmp_path / "out"
    shutil.copytree(reference / "runs", out / "runs")
    lowered = write_toml(TINY.replace("strain = 0.3", "strain = 0.25"), "lower.toml")
    listing = invoke("list", lowered, "--out", out).output
    assert "kept at strain 0.3, more than loading.strain = 0.25" in listing, listing


def test_report_collects_again_the_way_the_file_was_collected(reference, tmp_path,
                                                              write_toml):
    out = tmp_path / "out"
    shutil.copytree(reference / "runs", out / "runs")
    with_packing(reference, out)
    tiny = write_toml(TINY, "tiny.toml")
    other = write_toml(TINY.replace("inertial_number = 0.05", "inertial_number = 0.07"),
                       "other.toml")
    assert invoke("run", other, "--out", out).exit_code == 0  # another campaign's run
    assert invoke("collect", tiny, "--out", out).exit_code == 0
    steady = out / "steady.nc"
    with xr.open_dataset(steady) as ds:
        assert ds.sizes["run"] == 1
    old = time.time() - 3600
    os.utime(steady, (old, old))  # a run finished since: the report collects again
    result = invoke("report", out, "--figures", "fig13", "--format", "png")
    assert result.exit_code == 0, result.output
    with xr.open_dataset(steady) as ds:
        assert ds.sizes["run"] == 1, "collected again without the campaign file's selection"
        assert json.loads(ds.attrs["collected_as"])["campaign_file"] == str(tiny.resolve())
    future = time.time() + 86400
    os.utime(steady, (future, future))  # a wrong clock: not trusted
    result = invoke("report", out, "--figures", "fig13", "--format", "png")
    assert result.exit_code == 0 and "modified in the future" in result.output, result.output
    assert steady.stat().st_mtime < future - 3600
