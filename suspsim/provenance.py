"""What wrote a file: package and library versions, the git commit of the code, host,
command line and time, recorded in every dataset (schema.PROVENANCE_ATTRIBUTES). The standard
library only: nothing is imported for its version, so that the collection never loads numba.
"""

from __future__ import annotations

import contextvars
import datetime as _dt
import functools
import platform
import shlex
import socket
import subprocess
import sys
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path


def suspsim_version() -> str:
    return _version("suspsim")


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"


def now() -> str:
    """The current time, UTC, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


@functools.cache
def git_state(package: Path | None = None) -> tuple[str, int]:
    """(commit, dirty) of the git checkout that holds the package folder `package` (default:
    the one suspsim was imported from): the full hash and 1 / 0 for uncommitted changes to
    tracked files under it; ("", -1) when it is not in a git checkout (an installed wheel,
    no git): never an error. A checkout that merely contains the folder somewhere deeper
    (a virtual environment inside some repository) does not count: the folder must sit at
    the checkout's top level."""
    package = (package or Path(__file__).parent).resolve()

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(package), *args], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()

    try:
        top = Path(git("rev-parse", "--show-toplevel")).resolve()
        if top / package.name != package:
            return "", -1
        commit = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".")
    except (OSError, subprocess.SubprocessError):
        return "", -1
    return commit, int(bool(dirty))


def provenance() -> dict[str, str | int]:
    """Attributes saying what wrote a file: package and library versions, git commit,
    host, command line and time (schema.PROVENANCE_ATTRIBUTES). No module is imported for
    its version: the collection must not load numba."""
    commit, dirty = git_state()
    return {
        "suspsim_version": suspsim_version(), "git_commit": commit, "git_dirty": dirty,
        "python_version": platform.python_version(),
        **{f"{p.lower()}_version": _version(p)
           for p in ("numpy", "numba", "scipy", "xarray", "netCDF4")},
        "host": socket.gethostname(), "command_line": command_line(), "created": now(),
    }


# the command line a run records when it is not this process's own: a Dask task records
# its client's (set per task, in the worker thread that runs it; see recorded_command_line)
_CLIENT_COMMAND_LINE: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "client_command_line", default=None)


def command_line() -> str:
    """The command line of this process (a pool worker inherits its parent's), or the
    client's one while a Dask task runs under recorded_command_line."""
    given = _CLIENT_COMMAND_LINE.get()
    if given is not None:
        return given
    return shlex.join([Path(sys.argv[0]).name if sys.argv else "python", *sys.argv[1:]])


@contextmanager
def recorded_command_line(line: str | None):
    """Within the block, files written by this thread record `line` as their command line
    (None: this process's own)."""
    token = _CLIENT_COMMAND_LINE.set(line)
    try:
        yield
    finally:
        _CLIENT_COMMAND_LINE.reset(token)


def version_text() -> str:
    """'suspsim VERSION', with the git commit of the checkout it runs from, if any (for
    `suspsim --version`, which imports nothing but this module)."""
    commit, dirty = git_state()
    text = f"suspsim {suspsim_version()}"
    if commit:
        text += f" (git {commit[:12]}{', modified' if dirty == 1 else ''})"
    return text
