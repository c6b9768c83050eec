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
                          env={**os.environ, **(env or {})}, timeout=120)
    code, loaded = json.loads(proc.stderr.strip().splitlines()[-1])
    return code, loaded, proc.stdout


def test_importing_the_cli_loads_nothing_heavy():
    proc = subprocess.run(
        [sys.executable, "-c", "import sys, suspsim.cli; "
         f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"],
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
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("suspsim ")
