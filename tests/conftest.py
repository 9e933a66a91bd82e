import os
import pathlib
import sys

import matplotlib

matplotlib.use("Agg")

# the canned models next to the tests are importable as `canned`
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
os.environ.setdefault("MPLBACKEND", "Agg")


# -- which documented errors the tests actually raise -----------------------------------
#
# Every `pytest.raises` of the session records the pog error classes of the exception it
# caught (its class and the documented classes it derives from). At the end of a run of the
# whole suite, every class with an entry in docs/errors.md must have been raised by some
# test, or the session fails: a documented error that no test provokes is either dead or
# untested. (tests/test_error_catalogue.py also reads the sources for such tests, which a
# run of one file can check.)

import collections  # noqa: E402
import re  # noqa: E402

import pytest  # noqa: E402

RAISED: collections.Counter = collections.Counter()
_real_raises = pytest.raises


def record_raised(exc: BaseException | None) -> None:
    """Count ``exc``'s class and the classes of ``pog.errors`` it derives from."""
    if exc is None:
        return
    for cls in type(exc).__mro__:
        if cls.__module__ == "pog.errors":
            RAISED[cls.__name__] += 1


class _RecordingRaises:
    def __init__(self, ctx):
        self.ctx = ctx

    def __enter__(self):
        self.info = self.ctx.__enter__()
        return self.info

    def __exit__(self, *exc_info):
        swallowed = self.ctx.__exit__(*exc_info)
        if swallowed:
            record_raised(exc_info[1])
        return swallowed


def _recording_raises(expected_exception, *args, **kwargs):
    if args:  # the form pytest.raises(Error, func, *args)
        info = _real_raises(expected_exception, *args, **kwargs)
        record_raised(info.value)
        return info
    return _RecordingRaises(_real_raises(expected_exception, **kwargs))


pytest.raises = _recording_raises


def documented_errors() -> list[str]:
    text = (pathlib.Path(__file__).resolve().parent.parent / "docs" / "errors.md") \
        .read_text(encoding="utf-8")
    return re.findall(r"^## `?([A-Za-z_][A-Za-z0-9_]*)`?\s*$", text, re.M)


def never_raised(raised: collections.Counter) -> list[str]:
    """The documented error classes that no test raised."""
    return sorted(set(documented_errors()) - {k for k, v in raised.items() if v})


def _whole_suite(session) -> bool:
    tests = pathlib.Path(__file__).resolve().parent
    args = [pathlib.Path(str(a).split("::")[0]).resolve() for a in session.config.args]
    opt = session.config.option
    return (not opt.keyword and not opt.collectonly and not getattr(opt, "deselect", None)
            and not getattr(opt, "ignore", None) and not getattr(opt, "ignore_glob", None)
            and not session.shouldstop and not session.shouldfail
            and all(a in (tests, tests.parent) for a in args))


def pytest_sessionfinish(session, exitstatus):
    if exitstatus != 0 or not _whole_suite(session):
        return
    missing = never_raised(RAISED)
    if missing:
        session.config.get_terminal_writer().line(
            f"docs/errors.md documents errors no test raised (pytest.raises): {missing}",
            red=True)
        session.exitstatus = 1


# -- work shared by the whole session ---------------------------------------------------
#
# A run of the wheel loader on a whole cycle costs seconds to tens of seconds (more when the
# machine is shared): the tests that only read a run's results share one per (cycle, model,
# overrides) for the whole session instead of each module simulating it again. The runs
# are read-only by convention: a test that changes a run's arrays works on a copy.

_HEWL_RUNS: dict = {}


@pytest.fixture(scope="session")
def hewl_run():
    """``hewl_run(cycle="paper", kind="elastic", **overrides)``: ``simulate_hewl`` of that
    cycle, model and parameter overrides (default compile cache), done once a session."""
    from hewl.simulation import simulate_hewl

    def run(cycle: str = "paper", kind: str = "elastic", **overrides):
        key = (cycle, kind, tuple(sorted(overrides.items())))
        if key not in _HEWL_RUNS:
            _HEWL_RUNS[key] = simulate_hewl(cycle, kind=kind, overrides=overrides or None)
        return _HEWL_RUNS[key]
    return run


@pytest.fixture(scope="session")
def hewl_report(tmp_path_factory):
    """``(folder, files)``: ``hewl.report.write_report`` with its defaults, written once a
    session (every equation derived, the figures drawn: seconds to tens of seconds). Read
    it; a test that writes beside it (a LaTeX build) works on a copy."""
    from hewl.report import write_report

    folder = tmp_path_factory.mktemp("hewl-report") / "rep"
    files = write_report(folder)
    return folder, files
