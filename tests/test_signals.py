"""Real signals: SIGHUP (a closed terminal or ssh session) and SIGUSR1 (a batch system's
warning before its time limit) checkpoint and stop a run like SIGTERM (exit 75), and a
second signal right after the first changes nothing; a SIGKILL while the final state is
written loses no final state (an extension continues from it).

Tiny systems (N = 200); the folders reuse the packing of one reference run.
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from test_faults import (
    FINISHED,
    TINY,
    finish,
    invoke,
    ran_once,
    run_id,
    spawn,
    wait_for,
    with_packing,
)

from suspsim import files, io, lease
from suspsim.campaign_file import load_campaign
from suspsim.layout import RunPaths

LONG = TINY.replace("strain = 0.3", "strain = 50.0")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return ran_once(tmp_path_factory, TINY, "signals")


def shearing(reference, tmp_path, write_toml):
    """A spawned `run` of the long tiny campaign, once its shear has started (its live
    status file is written at the first sample). No periodic checkpoint falls within the
    test (the default interval, 300 s), so a checkpoint afterwards is the signal's. (Waiting
    for a periodic checkpoint and unlinking it raced: a signal during the next periodic
    write, after its rename, rightly stops with that checkpoint, which the unlink could
    have removed.)"""
    path = write_toml(LONG)
    rid = run_id(path)
    out = with_packing(reference, tmp_path / "out")
    proc = spawn("run", path, "--out", out)
    paths = RunPaths(out, rid)
    wait_for(paths.status, proc)
    assert not paths.checkpoint.exists()
    return path, out, rid, proc


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGUSR1])
def test_hangup_and_usr1_checkpoint_and_stop_like_sigterm(reference, tmp_path, write_toml,
                                                          sig):
    path, out, rid, proc = shearing(reference, tmp_path, write_toml)
    proc.send_signal(sig)
    rc, _, err = finish(proc, timeout=60)
    assert rc == 75, (rc, err)
    assert "interrupted: checkpoints written" in err
    ckpt = RunPaths(out, rid).checkpoint
    assert ckpt.exists()
    strain = float(files.read_checkpoint(ckpt)["state/strain"])
    assert strain > 0.0
    listing = invoke("list", path, "--out", out).output
    assert "interrupted" in listing


@pytest.mark.parametrize("delay", [0.01, 0.3])
def test_two_sigterms_in_a_row_still_exit_75(tmp_path, write_toml, delay):
    # the compaction stops within a step: the second signal comes as the command exits
    path = write_toml(TINY.replace("n_particles = 200", "n_particles = 3000"))
    packing_id = load_campaign(path).runs()[0].packing_id
    out = tmp_path / "out"
    proc = spawn("run", path, "--out", out)
    wait_for(out / "packings" / f"{packing_id}.json", proc)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    rc, _, err = finish(proc, timeout=60)
    assert rc == 75, (rc, err)
    assert "interrupted" in err


def test_sigkill_while_the_final_state_is_written_loses_nothing(reference, tmp_path,
                                                                write_toml):
    path = write_toml(TINY)
    rid = run_id(path)
    out = with_packing(reference, tmp_path / "out")
    paths = RunPaths(out, rid)
    # the real SIGKILL, sent by the process to itself as it starts writing final/<id>.npz
    script = textwrap.dedent(f"""
        import os, signal, sys
        from pathlib import Path
        from suspsim import files
        real = files.write_checkpoint
        def write(arrays, path, compressed=False):
            if Path(path).parent.name == "final":
                Path(path).parent.mkdir(parents=True, exist_ok=True)
                with open(Path(path).with_name(".partial.tmp"), "wb") as fh:
                    fh.write(b"PK")  # what a kill mid-write leaves behind
                os.kill(os.getpid(), signal.SIGKILL)
            return real(arrays, path, compressed)
        files.write_checkpoint = write
        from suspsim.cli import app
        sys.argv = ["suspsim", "run", {str(path)!r}, "--out", {str(out)!r}]
        app()
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300, check=False)
    assert done.returncode == -signal.SIGKILL, done.stderr
    assert not paths.final_state.exists() and not paths.dataset.exists()
    rc, _, err = finish(spawn("run", path, "--out", out))  # resumes, writes the dataset
    assert rc == 0, err
    assert io.read_attrs(paths.dataset)["status"] in FINISHED
    assert paths.final_state.exists()
    ref = RunPaths(reference, rid)
    np.testing.assert_array_equal(files.read_checkpoint(paths.final_state)["state/x"],
                                  files.read_checkpoint(ref.final_state)["state/x"])
    longer = write_toml(TINY.replace("strain = 0.3", "strain = 0.35"), "longer.toml")
    rc, _, err = finish(spawn("run", longer, "--out", out))
    assert rc == 0, err
    assert "continues from its final state" in err
    with xr.open_dataset(paths.dataset) as ds:
        assert float(ds.strain_measured[-1]) >= 0.35 - 1e-9


def test_pool_workers_of_a_killed_parent_checkpoint_and_exit(reference, tmp_path,
                                                             write_toml):
    path = write_toml(LONG + '[sweep]\nfield = "loading.inertial_number"\n'
                      'values = [0.05, 0.06, 0.07]\n')
    runs = load_campaign(path).runs()
    out = with_packing(reference, tmp_path / "out")
    proc = spawn("run", path, "--out", out, "--workers", "2")
    status = [RunPaths(out, r.run_id).status for r in runs[:2]]
    deadline = time.monotonic() + 120
    while not all(s.exists() for s in status):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.1)
    workers = [json.loads(s.read_text())["pid"] for s in status]
    proc.kill()  # SIGKILL: the workers are not told
    proc.wait()
    deadline = time.monotonic() + 60
    while any(lease.pid_alive(pid) for pid in workers):
        if time.monotonic() > deadline:
            for pid in workers:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            pytest.fail("the workers of a killed parent did not exit")
        time.sleep(0.2)
    for r in runs[:2]:  # each stopped its run with a checkpoint, as on SIGTERM
        assert RunPaths(out, r.run_id).checkpoint.exists()
    assert not RunPaths(out, runs[2].run_id).checkpoint.exists()


def test_temporaries_of_killed_writes_are_cleared_and_writes_are_flushed(
        reference, tmp_path, write_toml, monkeypatch):
    path = write_toml(TINY)
    rid = run_id(path)
    out = with_packing(reference, tmp_path / "out")
    paths = RunPaths(out, rid)
    left = [paths.checkpoint.with_name(f".{rid}.npz.k1l2d3.tmp"),
            paths.dataset.with_name(f".{rid}.nc.a9b8c7.tmp"),
            paths.final_state.with_name(f".{rid}.npz.zz11yy.tmp")]
    other = paths.dataset.with_name(".0123456789ab.nc.a9b8c7.tmp")  # another run's
    for tmp in [*left, other]:
        tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(b"PK\x03\x04 half a checkpoint")
    synced = []
    real = os.fsync

    def fsync(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert "removed 3 temporary file(s) left by an interrupted write" in result.output
    assert not any(t.exists() for t in left) and other.exists()
    # the dataset, the final state and their folders were flushed to disk
    for target in (paths.dataset, paths.final_state):
        assert str(target.parent) in synced
        assert any(Path(s).name.startswith(f".{target.name}.") for s in synced), synced
