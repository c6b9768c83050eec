"""Job-array indices per scheduler (docs/batch.md): a malformed or negative index exits 2
naming its variable; LSF's 0 and SGE's 'undefined' mean "not an array job"; the 1-based
SGE and LSF indices map to tasks from 0. Every run records its thread count, and a run
resumed on another thread count says so.

Tiny systems (N = 200, strain 0.3): such runs end 'unsteady', which counts as finished.
"""

import shutil

import numpy as np
import pytest
from test_faults import TINY, TWO, app, cli

from suspsim import files, io
from suspsim.campaign_file import load_campaign
from suspsim.cli import array_task
from suspsim.layout import RunPaths

ARRAY_VARIABLES = ("SLURM_ARRAY_TASK_ID", "PBS_ARRAYID", "PBS_ARRAY_INDEX", "SGE_TASK_ID",
                   "LSB_JOBINDEX")


def invoke_with(env, *args):
    """The command with only the job-array variables of `env` set."""
    full = {var: None for var in ARRAY_VARIABLES} | env
    result = cli.invoke(app, [str(a) for a in args], env=full)
    assert "Traceback" not in result.output, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        result.output, result.exception)
    return result


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The two-run campaign run once (both tasks finished): its folder."""
    root = tmp_path_factory.mktemp("batch")
    toml = root / "two.toml"
    toml.write_text(TWO)
    result = invoke_with({}, "run", toml, "--out", root / "out")
    assert result.exit_code == 0, result.output
    return root / "out"


@pytest.mark.parametrize("var,value", [
    ("SLURM_ARRAY_TASK_ID", "-1"), ("SLURM_ARRAY_TASK_ID", "abc"),
    ("SLURM_ARRAY_TASK_ID", ""), ("SLURM_ARRAY_TASK_ID", "\u00b2"),
    ("PBS_ARRAY_INDEX", "1.5"), ("SGE_TASK_ID", "0"), ("LSB_JOBINDEX", "-3"),
])
def test_a_malformed_array_index_exits_2_naming_the_variable(tmp_path, write_toml, var,
                                                             value):
    path = write_toml(TWO)
    out = tmp_path / "out"
    result = invoke_with({var: value}, "run", path, "--out", out)
    assert result.exit_code == 2, result.output
    assert f"${var}" in result.output and "--task" in result.output, result.output
    assert not (out / "runs").exists()  # nothing ran


@pytest.mark.parametrize("env,expected", [
    ({"SLURM_ARRAY_TASK_ID": "1"}, (1, "SLURM_ARRAY_TASK_ID")),
    ({"PBS_ARRAYID": "0"}, (0, "PBS_ARRAYID")),
    ({"SGE_TASK_ID": "1"}, (0, "SGE_TASK_ID")), ({"SGE_TASK_ID": "2"}, (1, "SGE_TASK_ID")),
    ({"LSB_JOBINDEX": "1"}, (0, "LSB_JOBINDEX")),
    ({"SGE_TASK_ID": "undefined"}, None), ({"LSB_JOBINDEX": "0"}, None), ({}, None),
])
def test_array_indices_map_to_tasks(env, expected):
    assert array_task(env) == expected


@pytest.mark.parametrize("env,tasks", [
    ({"LSB_JOBINDEX": "0"}, (0, 1)),  # not an array job: the whole campaign
    ({"SGE_TASK_ID": "undefined"}, (0, 1)),
    ({"LSB_JOBINDEX": "2"}, (1,)),  # LSF's second index: task 1 (reachable)
    ({"SGE_TASK_ID": "1"}, (0,)),
])
def test_lsf_and_sge_indices_on_the_command_line(reference, tmp_path, write_toml, env,
                                                 tasks):
    path = write_toml(TWO)
    out = tmp_path / "out"
    shutil.copytree(reference / "runs", out / "runs")
    result = invoke_with(env, "run", path, "--out", out)
    assert result.exit_code == 0, result.output
    skipped = {k for k in (0, 1) if f"task {k} (" in result.output
               and "already, skipped" in result.output.split(f"task {k} (")[1].split("\n")[0]}
    assert skipped == set(tasks), result.output


def test_the_thread_count_is_recorded_and_a_change_warned(reference, tmp_path, write_toml):
    path = write_toml(TINY)
    run_id = load_campaign(path).runs()[0].run_id
    assert int(io.read_attrs(RunPaths(reference, run_id).dataset)["threads"]) == 1
    # a checkpoint of the same run whose earlier part ran on 2 threads, resumed on 1
    out = tmp_path / "out"
    shutil.copytree(reference / "packings", out / "packings",
                    ignore=shutil.ignore_patterns("*.lock", "*.json"))
    snap = files.read_checkpoint(RunPaths(reference, run_id).final_state)
    assert int(snap["run/threads"]) == 1
    snap["run/threads"] = np.asarray(2)
    paths = RunPaths(out, run_id)
    files.write_checkpoint(snap, paths.checkpoint)
    result = invoke_with({}, "run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert "warning: resumed on 1 thread(s), its earlier part ran on 2" in result.output
    assert int(io.read_attrs(paths.dataset)["threads"]) == 1
