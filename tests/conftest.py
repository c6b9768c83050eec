"""Fixtures shared by the test modules."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def packing_cache(tmp_path_factory) -> Path:
    """One packing cache for the whole session: the small test runs that differ only in
    their loading or fluid share a packing (the id hashes what determines it)."""
    return tmp_path_factory.mktemp("packings")


@pytest.fixture
def write_toml(tmp_path):
    """write_toml(text, name="c.toml") -> the path of a campaign file in tmp_path."""

    def write(text: str, name: str = "c.toml") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return write
