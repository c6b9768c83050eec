"""The package's version and the git commit of the checkout it runs from.

Standard library only: `suspsim --version` prints these without importing numpy, xarray
or numba (the command line imports those inside the commands that need them).
"""

from __future__ import annotations

import functools
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path


def package_version(package: str = "suspsim") -> str:
    """The installed version of `package`, "unknown" when it is not installed."""
    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"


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


def version_text() -> str:
    """'suspsim VERSION', with the git commit of the checkout it runs from, if any."""
    commit, dirty = git_state()
    text = f"suspsim {package_version()}"
    if commit:
        text += f" (git {commit[:12]}{', modified' if dirty == 1 else ''})"
    return text
