"""A read-only results folder (an archive, another user's, a read-only mount): `collect
--output FILE` and `report --output FOLDER` write elsewhere and leave it as it is; without
them the error says what could not be written and which option writes elsewhere.

As root the folder is a real read-only file system (a tmpfs remounted read-only: root
writes through permission bits); otherwise its permission bits are cleared.
"""

import os
import shutil
import subprocess
from contextlib import contextmanager
from pathlib import Path

import pytest
from test_faults import invoke, mounted_tmpfs, reference  # noqa: F401 - the fixture

from suspsim import io


@contextmanager
def read_only_copy(runs: Path, out: Path, collected: bool = False):
    """`out` holding a copy of the run datasets `runs` (as out/runs), and their collected
    steady.nc if `collected`, read only inside."""
    if os.geteuid() == 0:
        with mounted_tmpfs(out, "size=16m"):
            _fill(runs, out, collected)
            done = subprocess.run(["mount", "-o", "remount,ro", str(out)],
                                  capture_output=True, check=False)
            if done.returncode != 0:
                pytest.skip(f"cannot remount read-only: {done.stderr.decode().strip()}")
            yield out
        return
    _fill(runs, out, collected)
    folders = [out, out / "runs"]
    files = [p for p in out.rglob("*") if p.is_file()]
    for p in files:
        p.chmod(0o444)
    for p in folders:
        p.chmod(0o555)
    try:
        yield out
    finally:
        for p in folders:
            p.chmod(0o755)


def _fill(runs: Path, out: Path, collected: bool) -> None:
    shutil.copytree(runs, out / "runs")
    if collected:
        assert invoke("collect", out).exit_code == 0


def _listing(folder: Path) -> list[tuple[str, int]]:
    return sorted((str(p.relative_to(folder)), p.stat().st_mtime_ns)
                  for p in folder.rglob("*"))


def test_collect_and_report_write_elsewhere_for_a_read_only_folder(reference, tmp_path):  # noqa: F811
    with read_only_copy(reference / "runs", tmp_path / "archive") as out:
        with pytest.raises(OSError):
            (out / "probe").write_text("")  # it is read only, for this user too
        before = _listing(out)
        # without --output: what could not be written, and the option that helps
        result = invoke("collect", out)
        assert result.exit_code == 1, result.output
        assert f"cannot write {out / 'steady.nc'}" in result.output
        assert "--output" in result.output
        result = invoke("report", out, "--figures", "fig13", "--format", "png")
        assert result.exit_code == 1, result.output
        assert "cannot write" in result.output and "--output" in result.output
        assert "cannot read its results" not in result.output
        # with it: written elsewhere
        result = invoke("collect", out, "--output", tmp_path / "steady.nc")
        assert result.exit_code == 0, result.output
        assert io.read_run(tmp_path / "steady.nc").sizes["run"] == 1
        report = tmp_path / "report"
        result = invoke("report", out, "--output", report, "--figures", "fig13",
                        "--format", "png")
        assert result.exit_code == 0, result.output
        assert (report / "report.md").is_file() and (report / "report.html").is_file()
        assert (report / "fig13.png").is_file()
        assert io.read_run(report / "steady.nc").sizes["run"] == 1  # collected there
        assert "1 finished runs from `steady.nc`" in (report / "report.md").read_text()
        assert _listing(out) == before  # nothing written, moved or made in the folder


def test_report_of_a_read_only_folder_with_its_steady_nc(reference, tmp_path):  # noqa: F811
    """The folder's steady.nc is up to date: the report reads it, and only its own files
    need writing; without --output the error is about writing DIR/report, not reading."""
    with read_only_copy(reference / "runs", tmp_path / "archive", collected=True) as out:
        before = _listing(out)
        result = invoke("report", out, "--figures", "fig13", "--format", "png")
        assert result.exit_code == 1, result.output
        assert f"cannot write {out / 'report'}" in result.output, result.output
        assert "--output" in result.output
        report = tmp_path / "elsewhere" / "report"
        result = invoke("report", out, "--output", report, "--figures", "fig13",
                        "--format", "png")
        assert result.exit_code == 0, result.output
        assert (report / "fig13.png").is_file() and (report / "report.md").is_file()
        assert not (report / "steady.nc").exists()  # the folder's own was read
        assert _listing(out) == before
