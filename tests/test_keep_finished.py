"""A finished result ('done' or 'unsteady') is never replaced by a failed one nor by one
that reached less strain: it is kept, and the failed attempt's dataset is kept beside it
(DIR/attempts/) and reported. A VTK write error during the shear is a warning: the run
goes on (VTK files are pictures, not results).

Tiny systems (N = 200, strain 0.3): such runs end 'unsteady', which counts as finished.
"""


import pytest
import xarray as xr
from test_faults import FINISHED, TINY, copy_of, invoke, ran_once, run_id

from suspsim import io, runner
from suspsim.layout import RunPaths


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny campaign run once: its folder (packing, dataset, final state)."""
    return ran_once(tmp_path_factory, TINY, "kept")


def last_strain(path):
    with xr.open_dataset(path) as ds:
        return float(ds.strain_measured[-1]), ds.attrs["status"]


def test_a_vtk_error_during_the_shear_is_a_warning(reference, tmp_path, write_toml):
    path = write_toml(TINY.replace("snapshots = false",
                                   "snapshots = true\nsnapshot_interval = 0.1"))
    rid = run_id(path)
    out = copy_of(reference, tmp_path / "out", "packings")
    paths = RunPaths(out, rid)
    paths.vtk.parent.mkdir(parents=True)
    paths.vtk.write_text("in the way")  # its snapshot folder cannot be made
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert "VTK snapshot 0 at strain 0 not written" in result.output, result.output
    assert "the shear goes on" in result.output
    strain, status = last_strain(paths.dataset)
    assert status in FINISHED and strain >= 0.3 - 1e-9


def test_a_failed_extension_keeps_the_finished_dataset(reference, tmp_path, write_toml,
                                                       monkeypatch):
    path = write_toml(TINY.replace("strain = 0.3", "strain = 0.4"))
    rid = run_id(path)
    out = copy_of(reference, tmp_path / "out", "packings", "runs", "final")
    paths = RunPaths(out, rid)
    before = paths.dataset.read_bytes()
    real = runner.check_sanity

    def diverges_past_0_32(sim, max_overlap):
        if sim.state.strain > 0.32:
            raise runner.DivergenceError(f"injected at strain {sim.state.strain:.4g}")
        real(sim, max_overlap)

    monkeypatch.setattr(runner, "check_sanity", diverges_past_0_32)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 1, result.output
    assert "injected at strain" in result.output
    assert f"its finished dataset {paths.dataset} (to strain 0.3) is kept" in result.output
    assert paths.dataset.read_bytes() == before  # untouched
    attempt = io.read_attrs(paths.attempt)
    assert attempt["status"] == "failed" and "injected" in attempt["error"]
    listing = invoke("list", path, "--out", out).output
    assert "kept: the last attempt to continue it" in listing and "injected" in listing
    # collect takes the finished run
    assert "1 runs collected" in invoke("collect", out).output
    monkeypatch.setattr(runner, "check_sanity", real)
    result = invoke("run", path, "--out", out)  # retried: now it extends
    assert result.exit_code == 0, result.output
    strain, status = last_strain(paths.dataset)
    assert status in FINISHED and strain >= 0.4 - 1e-9
    assert not paths.attempt.exists()


def test_a_failed_preparation_of_an_extension_keeps_the_finished_dataset(
        reference, tmp_path, write_toml, monkeypatch):
    path = write_toml(TINY.replace("strain = 0.3", "strain = 0.4"))
    rid = run_id(path)
    out = copy_of(reference, tmp_path / "out", "runs", "final")  # no packing: made again
    paths = RunPaths(out, rid)
    before = paths.dataset.read_bytes()

    def fails(*args, **kw):
        raise runner.packings.PreparationError("injected preparation failure")

    monkeypatch.setattr(runner.packings, "make_packing", fails)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 1, result.output
    assert "injected preparation failure" in result.output and "is kept" in result.output
    assert paths.dataset.read_bytes() == before
    assert io.read_attrs(paths.attempt)["status"] == "failed"


def test_a_shorter_rerun_does_not_replace_a_longer_finished_run(reference, tmp_path,
                                                                write_toml):
    # another steady-window start and a lower strain, without the final state: running it
    # from the start would leave less strain than the dataset has
    path = write_toml(TINY.replace("strain = 0.3", "strain = 0.25")
                      .replace("steady_min_strain = 0.05", "steady_min_strain = 0.06"))
    rid = run_id(path)
    out = copy_of(reference, tmp_path / "out", "packings", "runs")
    paths = RunPaths(out, rid)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    strain, status = last_strain(paths.dataset)
    assert status in FINISHED and strain >= 0.3 - 1e-9
