"""Claims judged by their lock, not by their record alone: a heartbeat far in the future
(a wrong clock on another host) does not block a run, and says so; a record naming a live
but unrelated process of this host (a recycled PID) is not a running run; a suspended
holder (SIGSTOP) still holds its run, whatever the age of its heartbeat.
"""

import json
import os
import signal
import time

from test_faults import TINY, finish, invoke, run_id, spawn, wait_for, with_packing
from test_signals import reference  # noqa: F401 - the module's reference run

from suspsim import io, lease
from suspsim.layout import RunPaths


def record(paths, host, pid, heartbeat):
    path = lease.record_path(paths.lease)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"host": host, "pid": pid, "started": heartbeat,
                                "heartbeat": heartbeat}))


def test_a_heartbeat_in_the_future_is_stale(reference, tmp_path, write_toml):  # noqa: F811
    path = write_toml(TINY)
    paths = RunPaths(with_packing(reference, tmp_path / "out"), run_id(path))
    record(paths, "elsewhere", 1234, time.time() + 86400.0)  # a day ahead
    holder = lease.read_holder(paths.lease)
    assert not holder.alive() and "in the future" in holder.describe()
    assert "running" not in invoke("list", path, "--out", paths.out_dir).output
    result = invoke("run", path, "--out", paths.out_dir)
    assert result.exit_code == 0, result.output
    assert "taking over from elsewhere pid 1234" in result.output
    assert "in the future" in result.output
    assert io.read_attrs(paths.dataset)["status"] in ("done", "unsteady")


def test_a_recycled_pid_is_not_a_running_run(reference, tmp_path, write_toml):  # noqa: F811
    path = write_toml(TINY)
    paths = RunPaths(with_packing(reference, tmp_path / "out"), run_id(path))
    claim = lease.Lease(paths.lease)
    assert claim.try_acquire() is None
    claim.release()  # the lock file is there, free
    record(paths, lease.HOST, os.getpid(), time.time())  # a live PID that holds nothing
    listing = invoke("list", path, "--out", paths.out_dir).output
    assert "running" not in listing, listing


def test_a_suspended_holder_still_holds_its_run(reference, tmp_path, write_toml):  # noqa: F811
    path = write_toml(TINY.replace("strain = 0.3", "strain = 50.0"))
    paths = RunPaths(with_packing(reference, tmp_path / "out"), run_id(path))
    proc = spawn("run", path, "--out", paths.out_dir)
    try:
        wait_for(paths.status, proc)
        proc.send_signal(signal.SIGSTOP)
        time.sleep(0.5)
        old = time.time() - 10 * lease.STALE_AFTER  # as if it had been stopped for long
        record(paths, lease.HOST, proc.pid, old)
        listing = invoke("list", path, "--out", paths.out_dir).output
        assert "running" in listing and f"pid {proc.pid}" in listing, listing
        second = invoke("run", path, "--out", paths.out_dir)
        assert second.exit_code == 0 and "held by" in second.output, second.output
    finally:
        proc.send_signal(signal.SIGCONT)
        proc.send_signal(signal.SIGTERM)
        finish(proc, timeout=60)
