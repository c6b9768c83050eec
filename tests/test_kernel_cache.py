"""numba's cache and this package's kernels: a kernel that inlines a function of another file
is recompiled when only that file changes (suspsim._kernels.load_kernels)."""

import subprocess
import sys
import textwrap

import pytest

PACKAGE_INIT = """
from pathlib import Path
from suspsim._kernels import load_kernels
if {guarded}:
    load_kernels(__name__, Path(__file__).parent)
"""


def make_package(root, value, guarded):
    pkg = root / "kpkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text(PACKAGE_INIT.format(guarded=guarded))
    (pkg / "leaf.py").write_text(textwrap.dedent(f"""
        from numba import njit
        @njit(cache=True, inline="always")
        def value():
            return {value}
    """))
    (pkg / "user.py").write_text(textwrap.dedent("""
        from numba import njit
        from .leaf import value
        @njit(cache=True)
        def use():
            return value() + 0
    """))


def run(root):
    out = subprocess.run([sys.executable, "-c", "from kpkg.user import use; print(use())"],
                         cwd=root, capture_output=True, text=True, check=True, timeout=300,
                         env={"PATH": "/usr/bin:/bin", "PYTHONDONTWRITEBYTECODE": "1"})
    return int(out.stdout.strip())


@pytest.mark.parametrize("guarded", [False, True])
def test_a_changed_inlined_function_is_recompiled(tmp_path, guarded):
    """Without load_kernels numba runs the cached caller with the old inlined value (why it
    exists); with it the caller sees the new one."""
    make_package(tmp_path, 1, guarded)
    assert run(tmp_path) == 1
    make_package(tmp_path, 2, guarded)  # only leaf.py's content changes
    assert run(tmp_path) == (2 if guarded else 1)


def test_the_package_kernels_are_cached_by_their_digest():
    from pathlib import Path

    import numba

    import suspsim._kernels as k
    from suspsim._kernels import lubrication

    digest = k.kernels_digest(Path(k.__file__).parent)[:16]
    assert f"suspsim-{digest}" in lubrication.lubrication._cache._cache_path
    assert f"suspsim-{digest}" not in (numba.config.CACHE_DIR or "")  # restored


def test_a_cache_that_cannot_be_written_falls_back_to_the_temporary_folder(tmp_path):
    """NUMBA_CACHE_DIR on a path that cannot be a folder (as a read-only cache would be):
    the kernels still load, cached under the temporary folder, instead of numba refusing
    to cache them at import."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    code = ("import tempfile; from suspsim._kernels import lubrication as l; "
            "print(l.lubrication._cache._cache_path.startswith(tempfile.gettempdir()))")
    env = {"PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(blocker / "cache"),
           "TMPDIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=False, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"
