"""The repository stands alone: nothing in it points to files its users do not have, and
the README's documentation links resolve."""

import re
import subprocess
from pathlib import Path

import pytest
from test_reference import PRIVATE

ROOT = Path(__file__).resolve().parents[1]


def tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / f for f in out if f.endswith((".py", ".md", ".toml", ".sh", ".txt"))]


def test_no_file_mentions_the_private_specification():
    offenders = []
    for path in tracked_text_files():
        text = path.read_text(errors="replace")
        offenders += [f"{path.relative_to(ROOT)}: {w}" for w in PRIVATE if w in text]
    assert not offenders, offenders


def test_readme_links_resolve():
    readme = (ROOT / "README.md").read_text()
    links = re.findall(r"\]\(((?:docs|validation)/[^)#]+)\)", readme)
    assert links
    for link in links:
        assert (ROOT / link).exists(), link
