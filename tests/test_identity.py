"""Every packing, checkpoint, final state and run dataset says whose it is, and is checked
before use: `run` names a file of another run (or packing, or of a newer format), moves it
aside to <name>.foreign and recomputes; `list`, `collect` and `report` name it and leave it
out. The shear wall time of a resumed or extended run is the sum over its invocations.

Tiny systems (N = 200, strain 0.3): such runs end 'unsteady', which counts as finished.
"""

import shutil

import numpy as np
import pytest
import xarray as xr
from test_faults import FINISHED, TINY, TWO, copy_of, ids, invoke, ran_once

from suspsim import files, io, packings
from suspsim.campaign_file import load_campaign
from suspsim.layout import RunPaths
from suspsim.spec import resolve


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The two-run campaign (I_v = 0.05 and 0.06, one packing) run once: its folder."""
    return ran_once(tmp_path_factory, TWO, "identity")


def same_samples(a, b):
    with xr.open_dataset(a) as da, xr.open_dataset(b) as db:
        assert da.sizes["strain"] == db.sizes["strain"]
        for name in ("strain_measured", "T_x", "T_y", "phi", "height"):
            np.testing.assert_array_equal(da[name].values, db[name].values, err_msg=name)


def row(listing, run_id):
    return next(line for line in listing.splitlines() if run_id in line)


def test_a_checkpoint_of_another_run_is_not_resumed(reference, tmp_path, write_toml):
    # the I_v = 0.05 run's state under the I_v = 0.06 run's checkpoint name: both share
    # the packing, so only the identity tells them apart
    path = write_toml(TWO)
    (id0, id1), _ = ids(path)
    out = copy_of(reference, tmp_path / "out", "packings")
    b = RunPaths(out, id1)
    b.checkpoint.parent.mkdir(parents=True)
    shutil.copy(RunPaths(reference, id0).final_state, b.checkpoint)
    listing = invoke("list", path, "--out", out).output
    assert "mismatch" in row(listing, id1), listing
    assert f"belongs to run {id0}, not to run {id1}" in listing
    result = invoke("run", path, "--out", out, "--task", "1")
    assert result.exit_code == 0, result.output
    assert f"{b.checkpoint} belongs to run {id0}, not to run {id1}" in result.output
    assert "moved aside" in result.output and "resumed" not in result.output
    assert files.corrupt_path(b.checkpoint, ".foreign").exists()
    same_samples(b.dataset, RunPaths(reference, id1).dataset)  # computed straight


def test_a_packing_of_another_configuration_is_remade(reference, tmp_path, write_toml):
    # the 200-sphere packing under the name of the 220-sphere one
    path = write_toml(TINY.replace("n_particles = 200", "n_particles = 220"))
    (run_id,), packing_id = ids(path)
    _, ref_packing = ids(write_toml(TINY, "ref.toml"))
    out = tmp_path / "out"
    (out / "packings").mkdir(parents=True)
    wrong = out / "packings" / f"{packing_id}.npz"
    shutil.copy(reference / "packings" / f"{ref_packing}.npz", wrong)
    listing = invoke("list", path, "--out", out).output
    assert f"belongs to packing {ref_packing}, not to packing {packing_id}" in listing
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert f"belongs to packing {ref_packing}" in result.output, result.output
    assert files.corrupt_path(wrong, ".foreign").exists()
    attrs = io.read_attrs(RunPaths(out, run_id).dataset)
    assert attrs["n_particles"] == 220 and attrs["status"] in FINISHED
    with np.load(wrong) as f:
        assert str(f[files.OWNER_KEY]) == packing_id and f["radius"].size == 220


def test_a_packing_without_identity_is_checked_by_its_spheres(reference, tmp_path,
                                                              write_toml):
    # a packing written before packings carried their id: its radii must be the run's
    _, ref_packing = ids(write_toml(TINY, "ref.toml"))
    with np.load(reference / "packings" / f"{ref_packing}.npz") as f:
        arrays = {k: f[k] for k in f.files if not k.startswith("id/")}
    legacy = tmp_path / "legacy.npz"
    np.savez(legacy, **arrays)
    same = resolve(load_campaign(write_toml(TINY)).runs()[0])
    assert packings.Packing.load(legacy, same).radius.size == 200  # the same run: accepted
    for text, words in (
            (TINY.replace("n_particles = 200", "n_particles = 220"),
             "200 spheres, not geometry.n_particles = 220"),
            (TINY.replace("seed = 1", "seed = 2"), "its radii are not those")):
        other = resolve(load_campaign(write_toml(text)).runs()[0])
        with pytest.raises(files.ForeignFile, match=words):
            packings.Packing.load(legacy, other)


def test_a_copied_dataset_is_not_a_finished_run(reference, tmp_path, write_toml):
    path = write_toml(TWO)
    (id0, id1), _ = ids(path)
    out = copy_of(reference, tmp_path / "out", "packings", "runs")
    b = RunPaths(out, id1)
    shutil.copy(RunPaths(out, id0).dataset, b.dataset)  # B.nc replaced by a copy of A.nc
    listing = invoke("list", path, "--out", out).output
    assert "mismatch" in row(listing, id1), listing
    assert f"{b.dataset} holds run {id0}, not run {id1}" in listing
    result = invoke("collect", out)
    assert result.exit_code == 0, result.output
    assert f"{b.dataset} holds run {id0}" in result.output and "skipped" in result.output
    assert "1 runs collected" in result.output  # A once, not twice
    with xr.open_dataset(out / "steady.nc") as ds:
        assert [str(r) for r in ds.run.values] == [id0]
    assert b.dataset.exists()  # a read-only command moves nothing
    result = invoke("report", out, "--figures", "fig13", "--format", "png")
    assert f"{b.dataset} holds run {id0}" in result.output, result.output
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert f"{b.dataset} holds run {id0}" in result.output and "moved aside" in result.output
    assert files.corrupt_path(b.dataset, ".foreign").exists()
    assert io.read_attrs(b.dataset)["run_id"] == id1
    same_samples(b.dataset, RunPaths(reference, id1).dataset)


def test_a_dataset_of_a_newer_format_is_named_and_skipped(reference, tmp_path, write_toml):
    path = write_toml(TWO)
    (_, id1), _ = ids(path)
    out = copy_of(reference, tmp_path / "out", "runs")
    target = RunPaths(out, id1).dataset
    ds = io.read_run(target)
    ds.attrs["format_version"] = io.RUN_FORMAT + 1
    io.write_atomic(ds, target)
    assert "newer than this suspsim reads" in row(invoke("list", path, "--out", out).output,
                                                   id1)
    result = invoke("collect", out)
    assert result.exit_code == 0, result.output
    assert f"{target} has format {io.RUN_FORMAT + 1}" in result.output
    assert "1 runs collected" in result.output


def test_a_final_state_of_another_run_does_not_extend_this_one(reference, tmp_path,
                                                               write_toml):
    longer = TWO.replace("strain = 0.3", "strain = 0.4")
    path = write_toml(longer)
    (id0, id1), _ = ids(path)
    out = copy_of(reference, tmp_path / "out", "packings", "runs", "final")
    b = RunPaths(out, id1)
    shutil.copy(RunPaths(out, id0).final_state, b.final_state)
    listing = invoke("list", path, "--out", out).output
    assert f"belongs to run {id0}" in row(listing, id1), listing
    result = invoke("run", path, "--out", out, "--task", "1")
    assert result.exit_code == 0, result.output
    assert f"{b.final_state} belongs to run {id0}, not to run {id1}" in result.output
    assert "continues from its final state" not in result.output
    assert files.corrupt_path(b.final_state, ".foreign").exists()
    with xr.open_dataset(b.dataset) as ds:
        assert float(ds.strain_measured[-1]) >= 0.4 - 1e-9
        assert float(ds.strain_measured[0]) < 0.01  # shear started again from its packing


def test_wall_time_of_an_extended_run_is_the_total(reference, tmp_path, write_toml):
    path = write_toml(TINY.replace("strain = 0.3", "strain = 0.35"))
    (run_id,), _ = ids(path)
    out = copy_of(reference, tmp_path / "out", "packings", "runs", "final")
    short = float(io.read_attrs(RunPaths(out, run_id).dataset)["wall_time_shear"])
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0 and "continues from its final state" in result.output
    total = float(io.read_attrs(RunPaths(out, run_id).dataset)["wall_time_shear"])
    assert total >= short  # the extension's 0.05 of strain alone takes a sixth of it


def test_wall_time_of_a_resumed_run_counts_the_earlier_part(reference, tmp_path, write_toml):
    # a checkpoint of a finished shear that had taken 1000 s: the resumed run only writes
    path = write_toml(TINY)
    (run_id,), _ = ids(path)
    out = copy_of(reference, tmp_path / "out", "packings")
    paths = RunPaths(out, run_id)
    snap = files.read_checkpoint(RunPaths(reference, run_id).final_state)
    assert float(snap["run/wall_time_shear"]) > 0.0
    snap["run/wall_time_shear"] = np.asarray(1000.0)
    files.write_checkpoint(snap, paths.checkpoint)
    result = invoke("run", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert "resumed from its checkpoint" in result.output
    assert float(io.read_attrs(paths.dataset)["wall_time_shear"]) >= 1000.0

