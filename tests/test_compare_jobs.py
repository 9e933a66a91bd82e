"""``hewl compare`` on a process pool gives the comparison of the serial run, digit for
digit; a worker's user error comes back as that error and its warnings as warnings; and a
new cycle file is run-time data: comparing on it builds no C library."""

from __future__ import annotations

import io
import json
import pickle

import pytest
from test_hewl_compare_fair import SHORT  # a 14 s cycle: two gears, digging, reverse

import pog
import pog.compile.c_backend as c_backend
from hewl import fair
from hewl.cli import main
from hewl.compare_runs import _in_process, _variant
from hewl.cycle import loads_cycle

# C_s = 100 F: rule (7)'s Q_req is clamped, which every hybrid run says as a warning
OPTIONS = ["--no-losses", "--no-figures", "--force", "-q", "--set", "st.C_s=100"]
WARNING = "hewl: warning: Q_req for Delta_T = 30 s and C_s = 100 F"


def _comparison(folder) -> dict:
    d = json.loads((folder / "comparison.json").read_text())
    d.pop("provenance")  # the command line and the time differ, nothing else may
    return d


def _stderr_lines(err: str) -> list[str]:
    return sorted({ln for ln in err.splitlines() if ln})


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The serial comparison of the short cycle from its file (the compiled loops are in
    the user's cache after it, built here if they were not), and what it wrote on stderr."""
    folder = tmp_path_factory.mktemp("cmp")
    (folder / "short.csv").write_text(SHORT)
    searched = []
    with pytest.MonkeyPatch.context() as mp:
        err = io.StringIO()
        mp.setattr("sys.stderr", err)
        real = fair.simulate_hewl
        mp.setattr(fair, "simulate_hewl", lambda *a, **k: (searched.append(k), real(*a, **k))[1])
        assert main(["compare", "--cycle", str(folder / "short.csv"), "--out",
                     str(folder / "j1"), "--jobs", "1", *OPTIONS]) == 0
    return folder, err.getvalue(), len(searched)


def test_the_search_starts_from_the_hybrids_run(serial):
    """The charge-sustaining search's first start is the hybrid's own run (same loop,
    start and parameters): it is taken, not simulated again."""
    folder, _, simulated = serial
    runs = _comparison(folder / "j1")["cycles"]["short"]["charge_sustaining"]["runs"]
    assert len(runs) >= 2 and simulated == len(runs) - 1
    hybrid = _comparison(folder / "j1")["cycles"]["short"]["hybrid"]
    assert runs[0]["fuel_g"] == hybrid["fuel_burnt_g"]
    assert runs[0]["V_s_end"] == hybrid["V_s_end"]


def test_the_pool_gives_the_serial_comparison_digit_for_digit(serial, capsys):
    serial, err, _ = serial
    assert main(["compare", "--cycle", str(serial / "short.csv"), "--out", str(serial / "j2"),
                 "--jobs", "2", *OPTIONS]) == 0
    one, two = _comparison(serial / "j1"), _comparison(serial / "j2")
    assert json.dumps(one) == json.dumps(two)
    # the workers' warnings are this process's, one line each, as in the serial run
    assert _stderr_lines(capsys.readouterr().err) == _stderr_lines(err)
    assert [ln[:len(WARNING)] for ln in _stderr_lines(err)] == [WARNING]
    # the like-for-like search and the work-speed band ran in the pool too
    e = two["cycles"]["short"]
    assert len(e["charge_sustaining"]["runs"]) >= 2 and set(e["work_speed_band"]) == \
        {"1500", "1800", "2000"}


def test_a_new_cycle_file_builds_no_c(serial, monkeypatch):
    serial = serial[0]
    """A copy of the cycle with one value changed (a pump power): the same compiled loops of
    both machines, none built (cycles, like parameters, are run-time data)."""
    changed = SHORT.replace("4,3,,0,60,", "4,3,,0,65,")
    assert changed != SHORT
    (serial / "changed.csv").write_text(changed)
    builds = []
    real = c_backend.build_library
    monkeypatch.setattr(c_backend, "build_library",
                        lambda *a, **k: (builds.append(a), real(*a, **k))[1])
    assert main(["compare", "--cycle", str(serial / "changed.csv"), "--out",
                 str(serial / "changed"), "--jobs", "1", *OPTIONS]) == 0
    assert builds == []
    # the new value was run: the pump work differs from the first cycle's
    a = _comparison(serial / "j1")["cycles"]["short"]["conventional"]["pump_kWh"]
    b = _comparison(serial / "changed")["cycles"]["changed"]["conventional"]["pump_kWh"]
    assert b > a


def test_a_workers_user_error_is_that_error():
    """What a worker sends back for a user's error (pickled, as a process pool does) is
    raised here as that error: its class, its one line, where it points."""
    cyc = loads_cycle(SHORT, source="short.csv", name="short", empty_mass=14.4e3)
    with pytest.raises(pog.ModelError) as here:
        _variant(cyc, "bogus", {})
    sent, _ = _in_process(_variant, (cyc, "bogus", {}))
    with pytest.raises(pog.ModelError) as there:
        raise pickle.loads(pickle.dumps(sent)).error()
    assert type(there.value) is type(here.value)
    assert str(there.value) == str(here.value) and "unknown model variant" in str(here.value)
    assert there.value.where == here.value.where == "--model"
    assert there.value.hint == here.value.hint


def test_jobs_must_be_at_least_one(capsys):
    assert main(["compare", "--jobs", "0", "--out", "unused"]) == 2
    assert "--jobs must be at least 1, not 0" in capsys.readouterr().err
