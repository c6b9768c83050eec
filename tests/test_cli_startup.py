"""The command line's start-up: what --version, --help, `config` and the shell's completion
import, and how the commands behave with a NUMBA_NUM_THREADS numba refuses.

Each case runs in a fresh interpreter (a subprocess): this test session has long imported
numba and xarray itself.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
from test_faults import TINY

# what a command that neither simulates nor reads datasets must not load
HEAVY = ("numba", "xarray", "netCDF4", "scipy", "matplotlib", "numpy", "pandas")


def _loaded_after(args: list[str], env: dict[str, str] | None = None) -> tuple[int, list[str],
                                                                              str]:
    """(exit code, heavy modules loaded, output) of `suspsim ARGS` called in a fresh
    interpreter that imports the command line first."""
    code = textwrap.dedent(f"""
        import json, sys
        import suspsim.cli
        try:
            suspsim.cli.app({args!r}, prog_name="suspsim")
            code = 0
        except SystemExit as exc:
            code = exc.code or 0
        sys.stdout.flush()
        print(json.dumps([code, [m for m in {HEAVY!r} if m in sys.modules]]), file=sys.stderr)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=120, check=False)
    code, loaded = json.loads(proc.stderr.strip().splitlines()[-1])
    return code, loaded, proc.stdout


def test_importing_the_cli_loads_nothing_heavy():
    proc = subprocess.run(
        [sys.executable, "-c", ("import sys, suspsim.cli; "
                                f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")],
        capture_output=True, text=True, check=True, timeout=120)
    assert proc.stdout.split() == []


@pytest.mark.parametrize("args", [["--version"], ["--help"], ["run", "--help"],
                                  ["collect", "--help"], ["report", "--help"], ["config"],
                                  ["config", "--defaults"]])
def test_version_help_and_config_load_nothing_heavy(args):
    code, loaded, out = _loaded_after(args)
    assert code == 0
    assert loaded == []
    if args == ["--version"]:
        assert out.startswith("suspsim ")


def test_shell_completion_loads_nothing_heavy():
    # what bash asks for when the user presses TAB after `suspsim r`
    env = {"_SUSPSIM_COMPLETE": "complete_bash", "COMP_WORDS": "suspsim r",
           "COMP_CWORD": "1"}
    code, loaded, out = _loaded_after([], env)
    assert code == 0
    assert set(out.split()) == {"run", "report"}
    assert loaded == []


def test_version_as_a_program():
    # `python -m suspsim.cli` goes through main(), which resets the stop signals' handlers
    proc = subprocess.run([sys.executable, "-m", "suspsim.cli", "--version"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("suspsim ")


def _suspsim(tmp_path, value: str, *args: str) -> subprocess.CompletedProcess:
    """`python -m suspsim.cli ARGS` in tmp_path with NUMBA_NUM_THREADS = value."""
    return subprocess.run([sys.executable, "-m", "suspsim.cli", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, check=False,
                          env={**os.environ, "NUMBA_NUM_THREADS": value})


@pytest.mark.parametrize("value", ["0", "-1", "abc"])
def test_a_refused_numba_thread_count_stops_run_only(tmp_path, value):
    """numba raises on NUMBA_NUM_THREADS = 0 or -1 when it is imported (and falls back to
    its default on 'abc'): --version, config, validate and list still work, saying so
    where numba is used; run exits 2 naming the variable before anything is made."""
    (tmp_path / "tiny.toml").write_text(TINY)
    for args in (["--version"], ["config", "--defaults"]):
        proc = _suspsim(tmp_path, value, *args)
        assert proc.returncode == 0, proc.stderr
        assert "Traceback" not in proc.stderr
    for args, shown in ((["validate", "tiny.toml"], "1 runs"),
                        (["list", "tiny.toml", "--out", "out"], "todo")):
        proc = _suspsim(tmp_path, value, *args)
        assert proc.returncode == 0, proc.stderr
        assert "Traceback" not in proc.stderr
        assert f"warning: $NUMBA_NUM_THREADS = '{value}'" in proc.stderr, proc.stderr
        assert shown in proc.stdout
    proc = _suspsim(tmp_path, value, "run", "tiny.toml", "--out", "out")
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    first = proc.stderr.strip().splitlines()[0]
    assert first.startswith(f"error: $NUMBA_NUM_THREADS = '{value}' is not a thread count")
    assert "whole number >= 1" in first
    assert not (tmp_path / "out").exists()  # nothing made


def test_a_thread_count_numba_takes_is_not_refused(monkeypatch):
    from suspsim import numba_env

    monkeypatch.setattr(numba_env, "_set_aside", None)
    for value in ("1", "2", "16"):
        monkeypatch.setenv("NUMBA_NUM_THREADS", value)
        assert numba_env.numba_threads_problem() == ""
    monkeypatch.delenv("NUMBA_NUM_THREADS")
    assert numba_env.numba_threads_problem() == ""
    for value in ("0", "-3", "two", "1.5", ""):
        monkeypatch.setenv("NUMBA_NUM_THREADS", value)
        assert "NUMBA_NUM_THREADS" in numba_env.numba_threads_problem()
