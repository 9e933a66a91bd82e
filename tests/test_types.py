"""The package type-checks: mypy, configured by ``[tool.mypy]`` in pyproject.toml, finds no
error in ``pog/``. The package ships ``py.typed``, so its annotations are part of its API and
a user's type checker reads them.

mypy keeps its cache in ``.mypy_cache`` at the repository root; with a warm cache the check
takes a few seconds."""

from __future__ import annotations

import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_package_is_marked_typed():
    assert (ROOT / "pog" / "py.typed").is_file()


def test_mypy_finds_no_error(monkeypatch):
    api = pytest.importorskip("mypy.api", reason="mypy is not installed "
                                                 "(pip install -e '.[test]' brings it)")
    monkeypatch.chdir(ROOT)  # mypy reads its configuration (files, options) from here
    stdout, stderr, status = api.run([])
    assert status == 0, f"mypy reports (exit status {status}):\n{stdout}{stderr}"
