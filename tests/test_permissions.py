"""A result another user may not read (mode 600 in a shared folder) is not corrupt: `list`
says so, `collect` names it and leaves it out, `run` leaves it as it is; none moves it.

Done for real: as root, the commands run in a forked child that has dropped to the user
'nobody' (whom mode 600 does shut out); as another user, the file is made mode 000 (which
shuts out its owner too).
"""

import json
import os
import pwd
import shutil
import stat
import tempfile
from pathlib import Path

import pytest
from test_faults import TWO, cli, invoke

import suspsim.collect  # noqa: F401 - loaded before the child drops its privileges
from suspsim import files, io
from suspsim.campaign_file import load_campaign
from suspsim.cli import app
from suspsim.layout import RunPaths


def as_other_user(*args) -> tuple[int, str]:
    """(exit code, output) of a command run by a user who cannot read the private file."""
    if os.geteuid() != 0:
        result = invoke(*args)
        return result.exit_code, result.output
    try:
        nobody = pwd.getpwnam("nobody")
    except KeyError:
        pytest.skip("no user 'nobody' to drop to")
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: drop to nobody, run, report as JSON
        code = 1
        try:
            os.close(read)
            os.setgid(nobody.pw_gid)
            os.setuid(nobody.pw_uid)
            result = cli.invoke(app, [str(a) for a in args])
            text = json.dumps([result.exit_code, result.output])
            with os.fdopen(write, "w") as fh:
                fh.write(text)
            code = 0
        finally:
            os._exit(code)
    os.close(write)
    with os.fdopen(read) as fh:
        text = fh.read()
    _, status = os.waitpid(pid, 0)
    assert status == 0 and text, "the child failed"
    return tuple(json.loads(text))


@pytest.fixture
def shared(tmp_path_factory):
    """A folder every user may enter and write (a shared project folder)."""
    root = Path(tempfile.mkdtemp(prefix="suspsim-shared-"))
    root.chmod(0o777)
    yield root
    shutil.rmtree(root, ignore_errors=True)


def test_a_result_this_user_may_not_read_is_not_corrupt(shared):
    toml = shared / "two.toml"
    toml.write_text(TWO)
    toml.chmod(0o644)
    out = shared / "out"
    assert invoke("run", toml, "--out", out).exit_code == 0
    for folder in [out, *out.iterdir()]:
        if folder.is_dir():
            folder.chmod(0o777)  # anyone could rename the file: only the reading decides
    (id0, id1) = [r.run_id for r in load_campaign(toml).runs()]
    private = RunPaths(out, id0).dataset
    private.chmod(0o600 if os.geteuid() == 0 else 0o000)
    try:
        code, output = as_other_user("list", toml, "--out", out)
        assert code == 0, output
        row = next(line for line in output.splitlines() if id0 in line)
        assert "unreadable" in row and "permission denied" in row, output
        code, output = as_other_user("collect", out)
        assert code == 0, output
        assert f"{private} cannot be read by this user (permission denied)" in output
        assert "1 runs collected" in output
        assert "moved aside" not in output
        code, output = as_other_user("run", toml, "--out", out)
        assert code == 1 and "permission denied" in output.lower(), output
        assert private.exists() and not files.aside_paths(private)
    finally:
        private.chmod(0o644)
    assert stat.S_IMODE(private.stat().st_mode) == 0o644
    assert io.read_attrs(private)["run_id"] == id0  # the same file, untouched
    assert id1
