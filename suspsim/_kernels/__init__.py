"""Numba kernels: arrays and scalars in, arrays and scalars out; no config objects, no I/O.

numba checks a cached kernel against its own file only (the hash of its source). A kernel
that inlines or calls a function of another file of this package keeps its cached machine
code when only that other file changes: stale code, run silently. So the kernels are cached
in a folder named after the digest of all their sources together (load_kernels): any change
of any kernel file makes numba compile them all again.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import tempfile
from pathlib import Path

from ..numba_env import import_numba


def kernels_digest(folder: Path) -> str:
    """sha256 of the names and contents of the .py files of `folder`."""
    h = hashlib.sha256()
    for f in sorted(folder.glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def _writable(folder: Path) -> bool:
    """Whether `folder` exists or can be made, and can be written."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK)


def load_kernels(package: str, folder: Path) -> None:
    """Import every module of `package` (in `folder`) with numba's cache directory set, for
    their decoration, to suspsim-<digest> under NUMBA_CACHE_DIR (if set) or under the
    folder's __pycache__, or, where that cannot be written (a read-only installation or
    cache), under the system's temporary folder; the directory numba used before is
    restored afterwards, so that other packages' caches stay where they were. numba is
    imported through numba_env.import_numba (a NUMBA_NUM_THREADS it refuses is set aside)."""
    numba = import_numba()

    previous = numba.config.CACHE_DIR
    name = f"suspsim-{kernels_digest(folder)[:16]}"
    target = (Path(previous) if previous else folder / "__pycache__") / name
    if not _writable(target):  # a read-only installation or cache: numba would refuse
        target = Path(tempfile.gettempdir()) / f"suspsim-numba-{os.getuid()}" / name
    numba.config.CACHE_DIR = str(target)
    try:
        for f in sorted(folder.glob("*.py")):
            if f.stem != "__init__":
                importlib.import_module(f"{package}.{f.stem}")
    finally:
        numba.config.CACHE_DIR = previous


load_kernels(__name__, Path(__file__).parent)
