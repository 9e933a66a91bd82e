"""Work-cycle files: the shipped cycle, and every malformed input named by file, line, column."""

import numpy as np
import pytest

import pog
from hewl.cycle import load_cycle, loads_cycle

HEAD = "t [s],v [km/h],gear,F_dig [kN],P_pp [kW],M [kg]\n"


def test_shipped_realistic_cycle_matches_the_notes():
    c = load_cycle("realistic")
    assert c.duration == pytest.approx(89.0)
    # the second repetition repeats the first 32 s later
    for t in (4.5, 8.0, 14.5, 21.0, 28.5):
        for ch in ("v", "F_dig", "P_pp", "M", "gear"):
            assert c.value(ch, t) == pytest.approx(c.value(ch, t + 32))
    assert c.value("v", 4.5) == pytest.approx(6 / 3.6)
    assert c.value("F_dig", 9.0) == pytest.approx(100e3)
    assert c.value("P_pp", 10.5) == pytest.approx(90e3)
    assert c.value("gear", 12.0) == -2 and c.value("gear", 2.0) == 2
    # the mass steps at t1 = 10.5 s and t2 = 23.5 s (full bucket in between), and again 32 s later
    assert c.value("M", 10.4) == 14400 and c.value("M", 11.0) == 18400
    assert c.value("M", 23.6) == 14400 and c.value("M", 43.0) == 18400
    assert np.allclose(c.step_times("M"), [10.51, 23.51, 42.51, 55.51])
    # at rest for the last 25 s
    assert c.value("v", np.linspace(64, 89, 20)) == pytest.approx(0.0)


def test_defaults_for_optional_columns():
    c = loads_cycle("t [s],v [m/s]\n0,0\n10,2\n")
    assert c.value("gear", 5.0) == 1 and c.value("P_pp", 5.0) == 0.0
    assert c.value("M", 5.0) == 14.4e3 and c.value("v", 5.0) == pytest.approx(1.0)


@pytest.mark.parametrize("text, line, col, words", [
    (HEAD + "0,0,1,0,8,14400\n1,0,2,,,\n1,1,,,,\n", 4, 1, "does not increase"),
    ("t [s],gear\n0,1\n1,2\n", 1, None, "required column 'v'"),
    (HEAD + "0,0,1,0,8,14400\n1,nan,2,,,\n", 3, 2, "not a finite number"),
    (HEAD + "0,0,1,0,8,14400\n1,abc,2,,,\n", 3, 2, "not a number"),
    (HEAD + "0,0,7,0,8,14400\n1,0,2,,,\n", 2, 3, "unknown gear"),
    ("t [s],v [furlong/s]\n0,0\n1,0\n", 1, 2, "furlong"),
    ("t [s],v [kN]\n0,0\n1,0\n", 1, 2, "unit .kN. is a force .N., but v is a speed"),
    ("t [s],v\n0,0\n1,0\n", 1, 2, "needs a unit"),
    ("t [s],v [m/s],speed [m/s]\n0,0,0\n", 1, 3, "unknown column 'speed'"),
    (HEAD + "0,0,1,0,8\n", 2, None, "5 cells"),
    (HEAD + "0,0,1,0,8,-5\n1,0,1,0,8,-5\n", 2, 6, "mass"),
])
def test_malformed_cycles_are_located(text, line, col, words):
    with pytest.raises(pog.ModelFileError, match=words) as e:
        loads_cycle(text, source="my.csv")
    assert e.value.file == "my.csv" and e.value.line == line
    if col is not None:
        assert e.value.column == col
    assert str(e.value).startswith(f"my.csv:{line}")


def test_missing_file_lists_shipped_cycles():
    with pytest.raises(pog.ModelFileError, match="realistic"):
        load_cycle("no_such_cycle")


def test_absurd_duration_is_refused_not_sampled():
    with pytest.raises(pog.ModelFileError, match="longest cycle") as e:
        loads_cycle("t [s],v [m/s]\n0,0\n1e308,0\n", source="big.csv")
    assert e.value.line == 3


def test_value_out_of_range_after_unit_conversion():
    with pytest.raises(pog.ModelFileError, match="out of range") as e:
        loads_cycle("t [s],v [m/s],P_pp [kW]\n0,0,1e307\n1,0,1\n", source="p.csv")
    assert (e.value.line, e.value.column) == (2, 3)
