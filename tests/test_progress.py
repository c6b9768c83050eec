"""Progress of runs and campaigns: plain lines in batch logs at --log-every, the terminal
display, --quiet, --version, -h, choices of --executor, the pool's output."""

import io as stdio
import json
import os
import re
import time

import pytest
from typer.testing import CliRunner

from suspsim import provenance
from suspsim.cli import app
from suspsim.progress import CampaignProgress, Progress, RunRow, important

cli = CliRunner()

# two runs of 50 spheres in a low cell, to a tiny strain: a few seconds each
TINY = """
name = "tiny"
[base]
seed = 2
[base.geometry]
n_particles = 50
height_ratio = 5.0
[base.loading]
inertial_number = 0.1
strain = 0.1
[base.output]
steady_min_strain = 0.0
[sweep]
field = "loading.inertial_number"
values = [0.05, 0.1]
"""

LINE = re.compile(r"^\[\d\d:\d\d:\d\d\] task (\d) \([0-9a-f]{12}\) strain [0-9.e+-]+/0\.1 "
                  r"\d+ steps/s ETA (\d+:\d\d:\d\d|--:--) \(run (\d) of 2\)$", re.MULTILINE)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def live(path, strain, target=6.0, rate=412.0, eta=250.0, start=0.0):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"strain": strain, "target": target, "steps": 1000,
                                "steps_per_s": rate, "eta_s": eta, "start_strain": start,
                                "pid": os.getpid()}))


def rows(tmp_path, n=3):
    return [RunRow(k, f"{k:012x}", k + 1, tmp_path / "status" / f"{k}.json") for k in range(n)]


def test_plain_lines_come_at_the_interval_with_strain_rate_eta_and_position(tmp_path):
    clock, out = Clock(), stdio.StringIO()
    p = CampaignProgress(stream=out, log_every=60.0, clock=clock)
    assert not p.tty  # a StringIO is no terminal
    p.begin(rows(tmp_path))
    live(tmp_path / "status" / "0.json", 2.41)
    live(tmp_path / "status" / "1.json", 1.0)
    old = time.time() - 3600  # written by a process of an earlier invocation: ignored
    os.utime(tmp_path / "status" / "1.json", (old, old))
    for t in (0.0, 30.0, 59.0):
        clock.t = t
        p.poll()
    assert out.getvalue() == ""
    clock.t = 61.0
    p.poll()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert re.fullmatch(r"\[\d\d:\d\d:\d\d\] task 0 \(000000000000\) strain 2\.41/6 "
                        r"412 steps/s ETA 0:04:10 \(run 1 of 3\)", lines[0])
    # the campaign: the running run's share of its strain counts, 2.41/6 of 1 run in 3
    share = 2.41 / 6 / 3
    eta = 61.0 * (1 - share) / share
    assert lines[1].endswith(f"runs: 0 done, 1 running, 0 failed, 2 waiting; ETA "
                             f"{int(eta) // 3600}:{int(eta) % 3600 // 60:02d}:"
                             f"{int(eta) % 60:02d}")
    clock.t = 100.0
    p.poll()
    assert len(out.getvalue().splitlines()) == 2  # next one due at 121
    p.finished(0, "done")
    live(tmp_path / "status" / "2.json", 0.5, eta=None)
    clock.t = 121.0
    p.poll()
    new = out.getvalue().splitlines()[2:]
    assert len(new) == 2 and "task 0" not in new[0]
    assert "task 2 (000000000002) strain 0.5/6 412 steps/s ETA --:-- (run 3 of 3)" in new[0]
    assert "1 done, 1 running" in new[1]
    (tmp_path / "status" / "2.json").unlink()  # the shear is over: the results are written
    clock.t = 181.0
    p.poll()
    assert out.getvalue().splitlines()[4].endswith(
        "task 2 (000000000002) writing its results (run 3 of 3)")
    p.close()


def test_log_every_zero_and_quiet_print_no_progress(tmp_path):
    for kwargs in ({"log_every": 0.0}, {"quiet": True}):
        clock, out = Clock(), stdio.StringIO()
        p = CampaignProgress(stream=out, clock=clock, **kwargs)
        p.begin(rows(tmp_path, 1))
        live(tmp_path / "status" / "0.json", 2.0)
        for t in (61.0, 1e4, 1e6):
            clock.t = t
            p.poll()
        assert out.getvalue() == ""
    p.log("task 0 (000000000000): done, mu = 0.3 ± 0.01")
    p.log("compaction: step 4000")
    assert out.getvalue() == ""
    for msg in ("warning: no steady state", "error: 1 run(s) failed",
                "task 0 (000000000000): FAILED: diverged", "ab12: warning: final VTK"):
        assert important(msg)
        p.log(msg)
    assert out.getvalue().splitlines()[-1] == "ab12: warning: final VTK"
    assert len(out.getvalue().splitlines()) == 4


def test_an_error_in_the_display_is_swallowed_with_one_warning(tmp_path):
    out = stdio.StringIO()
    calls = []

    def clock():
        calls.append(1)
        if len(calls) > 1:
            raise RuntimeError("broken clock")
        return 0.0

    p = CampaignProgress(stream=out, log_every=1.0, clock=clock)
    p.begin(rows(tmp_path))
    for _ in range(3):
        p.poll()
        p.update(0, {"strain": 1.0, "target": 2.0})
        p.finished(1, "done")
    p.log("still printed")
    p.close()
    text = out.getvalue()
    assert text.count("warning: progress display turned off") == 1
    assert "broken clock" in text and text.endswith("still printed\n")

    # a run's Progress: a failing callback never reaches the run
    seen = []

    def callback(info):
        seen.append(info)
        raise ValueError("bad callback")

    run = Progress(6.0, stream=out, show=False, on_update=callback)
    run.update(0.0, 0)
    run.update(0.1, 100)  # turned off after the first failure: no second call
    run.close()
    assert len(seen) == 1 and seen[0]["strain"] == 0.0 and seen[0]["target"] == 6.0
    assert out.getvalue().count("bad callback") == 1

    # a live file that cannot be written: one warning, the callback still gets the figures
    (tmp_path / "blocker").write_text("")
    seen.clear()
    run = Progress(6.0, stream=out, show=False, live=tmp_path / "blocker" / "x.json",
                   on_update=seen.append)
    run.update(0.0, 0)
    run.update(0.1, 100)
    run.close()
    assert [s["strain"] for s in seen] == [0.0, 0.1]
    assert out.getvalue().count("warning: progress display turned off") == 3


def test_run_progress_hands_over_rate_and_time_left():
    seen = []
    run = Progress(1.0, stream=stdio.StringIO(), show=False, on_update=seen.append)
    run.update(0.2, 0)  # a resumed run: it starts at strain 0.2
    time.sleep(0.01)
    run.update(0.6, 1000)
    first, last = seen
    assert first["start_strain"] == last["start_strain"] == 0.2
    assert first["eta_s"] is None  # nothing sheared yet
    assert last["steps_per_s"] > 0
    # time left: the elapsed time scaled by the strain still to go, 0.4 done, 0.4 to go
    elapsed = 1000 / last["steps_per_s"]
    assert last["eta_s"] == pytest.approx(elapsed, rel=1e-6)


def test_terminal_display_prints_messages_and_stops(tmp_path):
    out = stdio.StringIO()
    p = CampaignProgress(stream=out, tty=True)
    p.begin(rows(tmp_path, 2))
    p.started(0)
    p.update(0, {"strain": 3.0, "target": 6.0, "steps_per_s": 100.0, "eta_s": 30.0,
                 "start_strain": 0.0})
    p.log("compaction: step 4000")
    p.finished(0, "done")
    p.close()
    assert not p.broken
    text = out.getvalue()
    assert "compaction: step 4000" in text
    assert "1 done, 0 running, 0 failed, 1 waiting" in text  # the final campaign bar


def test_unsteady_runs_are_counted_apart_from_done(tmp_path):
    p = CampaignProgress(stream=stdio.StringIO(), log_every=0.0)
    p.begin(rows(tmp_path, 3))
    p.finished(0, "done")
    p.finished(1, "unsteady")
    assert p.summary().startswith("1 done, 1 unsteady, 0 running, 0 failed, 1 waiting")


def _run(args, out, write_toml):
    return cli.invoke(app, ["run", str(write_toml(TINY)), "--out", str(out), *args])


def test_batch_log_has_a_line_per_run_with_position(tmp_path, write_toml):
    result = _run(["--log-every", "1e-6"], tmp_path / "out", write_toml)
    assert result.exit_code == 0, result.output
    found = LINE.findall(result.output)
    assert {(task, k) for task, _, k in found} == {("0", "1"), ("1", "2")}, result.output
    assert any(eta != "--:--" for _, eta, _ in found)
    assert "\r" not in result.output
    assert "compaction" in result.output and "results in" in result.output
    # the preparation's lines say when and for which run (workers interleave them)
    assert re.search(r"^\[\d\d:\d\d:\d\d\] task [01] \([0-9a-f]{12}\): compaction", result.output,
                     re.MULTILINE), result.output


def test_quiet_prints_only_the_summary(tmp_path, write_toml):
    result = _run(["--quiet", "--log-every", "1e-6"], tmp_path / "out", write_toml)
    assert result.exit_code == 0, result.output
    assert not LINE.search(result.output)
    assert "compaction" not in result.output and "runs:" not in result.output
    assert re.search(r"^task +run_id", result.output, re.MULTILINE), result.output
    assert "results in" in result.output


def test_pool_writes_every_dataset_and_no_carriage_return(tmp_path, write_toml):
    out = tmp_path / "out"
    result = _run(["--workers", "2", "--log-every", "0.2"], out, write_toml)
    assert result.exit_code == 0, result.output
    assert len(list((out / "runs").glob("*.nc"))) == 2
    assert "\r" not in result.output
    # the workers' messages reach the parent's output
    assert "compaction" in result.output
    assert sorted(re.findall(r"^task (\d) \([0-9a-f]{12}\): (?:done|unsteady)", result.output,
                             re.MULTILINE)) == ["0", "1"]


def test_version_help_and_choices():
    result = cli.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.startswith(f"suspsim {provenance.suspsim_version()}")
    for args in (["-h"], ["run", "-h"], ["collect", "-h"]):
        result = cli.invoke(app, args)
        assert result.exit_code == 0 and "Usage" in result.output, args
    assert "--quiet" in cli.invoke(app, ["run", "-h"]).output
    result = cli.invoke(app, ["run", "c.toml", "--executor", "slurm"])
    assert result.exit_code == 2
    assert "slurm" in result.output and "'local'" in result.output and "'dask'" in result.output


def test_dask_shows_the_campaign_from_the_futures(tmp_path, write_toml):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        result = _run(["--executor", "dask", "--scheduler", cluster.scheduler_address,
                       "--log-every", "1e-6"], out, write_toml)
    assert result.exit_code == 0, result.output
    assert len(list((out / "runs").glob("*.nc"))) == 2
    # the first poll, right after the submission: nothing finished yet
    assert re.search(r"^\[\d\d:\d\d:\d\d\] runs: 0 done, \d running, 0 failed, \d waiting; ETA",
                     result.output, re.MULTILINE), result.output
    assert "\r" not in result.output
