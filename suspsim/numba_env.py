"""The import of numba, and the NUMBA_NUM_THREADS it reads.

numba reads NUMBA_NUM_THREADS when it is imported and refuses 0 or a negative number with an
exception (and replaces a value it cannot parse with its default, with a warning): any
command would fail before it starts. So suspsim imports numba through import_numba only
(the kernels and threads.py), which sets a value numba refuses aside; `run` then stops
with a message naming the variable (numba_threads_problem), the other commands go on with
numba's default. Standard library only: the command line asks numba_threads_problem before
anything imports numba.
"""

from __future__ import annotations

import os
import sys

THREADS_VARIABLE = "NUMBA_NUM_THREADS"
_set_aside: str | None = None  # its value when import_numba took it out of the environment


def _thread_count(value: str) -> bool:
    """Whether numba takes `value` of NUMBA_NUM_THREADS: a whole number >= 1."""
    try:
        return int(value) >= 1
    except ValueError:
        return False


def import_numba():
    """The numba module, imported (the first time) without a NUMBA_NUM_THREADS it refuses
    or cannot parse: such a value is removed from this process's environment and kept for
    numba_threads_problem, and numba takes its default (the cores available). It stays
    out of the environment: numba reads the variables again when they change."""
    global _set_aside
    if "numba" not in sys.modules:
        value = os.environ.get(THREADS_VARIABLE)
        if value is not None and not _thread_count(value):
            _set_aside = value
            del os.environ[THREADS_VARIABLE]
    import numba

    return numba


def numba_threads_problem() -> str:
    """Why the NUMBA_NUM_THREADS of this process is refused ('' when it is unset or a
    whole number >= 1), naming the variable and the values allowed."""
    value = _set_aside if _set_aside is not None else os.environ.get(THREADS_VARIABLE)
    if value is None or _thread_count(value):
        return ""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    return (f"${THREADS_VARIABLE} = {value!r} is not a thread count: numba takes a whole "
            f"number >= 1, the most threads a process may start (unset: the {cores} cores "
            f"here); unset it or set it to 1 to {cores} (a run's own threads: "
            "`run --threads N`)")
