"""The error catalogue (docs/errors.md) and the errors pog raises stay in step.

python-control style: every class of ``pog.errors.__all__`` has an entry (a ``## Name``
heading) in the catalogue, every entry names an existing class, and every documented class
is provoked by some test (``pytest.raises(pog.Name``, ``pytest.raises(Name`` or ``except
pog.Name`` in the test sources), so no entry describes an error nobody has seen.
"""

from __future__ import annotations

import pathlib
import re

import pytest

import pog
import pog.errors

ROOT = pathlib.Path(__file__).resolve().parent.parent
CATALOGUE = ROOT / "docs" / "errors.md"
TESTS = pathlib.Path(__file__).resolve().parent


def documented() -> list[str]:
    text = CATALOGUE.read_text(encoding="utf-8")
    return re.findall(r"^## `?([A-Za-z_][A-Za-z0-9_]*)`?\s*$", text, re.M)


def raised_in_tests() -> set[str]:
    """Error class names that some test expects to be raised."""
    found: set[str] = set()
    for path in TESTS.glob("test_*.py"):
        found |= _scan(path.read_text(encoding="utf-8"))
    return found


def test_every_error_class_is_in_the_catalogue():
    entries = documented()
    missing = [n for n in pog.errors.__all__ if n not in entries]
    assert not missing, f"docs/errors.md lacks entries for {missing}"


def test_every_catalogue_entry_is_an_error_class():
    for name in documented():
        cls = getattr(pog.errors, name, None)
        assert isinstance(cls, type) and issubclass(cls, pog.ModelError), name
        assert name in pog.errors.__all__, name
    assert len(documented()) == len(set(documented())), "an entry is given twice"


def test_every_error_class_is_public():
    for name in pog.errors.__all__:
        assert getattr(pog, name) is getattr(pog.errors, name), name


def test_every_documented_error_is_raised_by_some_test():
    never = sorted(set(documented()) - raised_in_tests())
    assert not never, f"no test provokes {never} (add one, or drop the entry)"


def test_the_scan_sees_what_it_should():
    """The scanner reads the forms the suite uses: qualified, bare, tuples, except."""
    sample = ("with pytest.raises(pog.DimensionError):\nwith pytest.raises((UnitError, "
              "pog.ParameterError)) as e:\nexcept pog.errors.SignalError:\n"
              "except ValueError:\n")
    assert _scan(sample) == {"DimensionError", "UnitError", "ParameterError", "SignalError",
                             "ValueError"}


def _scan(text: str) -> set[str]:
    pattern = re.compile(r"(?:pytest\.raises\(\s*\(?\s*|except\s+\(?\s*)"
                         r"((?:(?:pog(?:\.errors)?\.)?[A-Z][A-Za-z]*Error\s*,\s*)*"
                         r"(?:pog(?:\.errors)?\.)?[A-Z][A-Za-z]*Error)")
    return {n.rsplit(".", 1)[-1] for g in pattern.findall(text) for n in re.split(r"\s*,\s*", g)}


def test_a_raised_error_is_recorded_for_the_session_check():
    """The session check (conftest.py) counts what pytest.raises caught, by its documented
    classes: a documented class nobody raised is reported, and fails a whole-suite run."""
    import conftest

    before = conftest.RAISED["GeometryError"]
    with pytest.raises(pog.GeometryError):
        raise pog.GeometryError("a planet's axis distance")
    assert conftest.RAISED["GeometryError"] == before + 1
    assert conftest.RAISED["ModelError"] >= 1  # its base class, documented too
    assert "GeometryError" not in conftest.never_raised(conftest.RAISED)
    assert conftest.never_raised({}) == sorted(set(documented()))


def test_a_named_but_unraised_error_is_not_enough_for_the_session_check():
    import conftest

    before = dict(conftest.RAISED)
    with pytest.raises(ValueError):
        pog.StudyError("constructed, never raised")
        raise ValueError("another error")
    assert dict(conftest.RAISED) == before
