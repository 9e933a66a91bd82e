"""The like-for-like comparison of hewl compare (hewl.fair) on a short cycle: the
charge-sustaining start voltage, the measured fuel/stored-energy slope, the conventional
machine's work-speed band and the savings' range."""

import pytest

from hewl.cycle import loads_cycle
from hewl.fair import V_TOLERANCE, charge_sustaining, savings_range, work_speed_band

# a dig-and-dump in 14 s: pumps at work, a stop, a short reverse
SHORT = """t [s],v [km/h],gear,F_dig [kN],P_pp [kW],M [kg]
0,0,+1,0,30,14400
1,0,+2,,,
3,6,+1,,40,
4,3,,0,60,
5,,,50,,
6,1,,0,80,14400
6.01,,,,,16400
7,0,-2,,60,
9,-6,,,,
11,0,,,30,
14,0,+1,0,30,14400
"""


@pytest.fixture(scope="module")
def cycle():
    return loads_cycle(SHORT, source="short.csv", name="short", empty_mass=14.4e3)


@pytest.fixture(scope="module")
def cs(cycle):
    # the electric path as Table I's (lossless): with the loss model on, rule (7)'s latch
    # makes the end voltage jump and the secant search does not close yet (docs/hewl.md,
    # "A fair comparison")
    return charge_sustaining(cycle, overrides={"loss_model": 0.0})


def test_the_store_ends_where_it_started(cs):
    assert cs["converged"] and abs(cs["residual_V"]) <= V_TOLERANCE
    assert abs(cs["V_s_end"] - cs["V_s0"]) <= V_TOLERANCE
    # the search moved: the default start (700 V) does not sustain the charge here
    assert abs(cs["runs"][0]["residual_V"]) > V_TOLERANCE
    assert len(cs["runs"]) >= 2


def test_the_measured_slope_is_that_of_an_engine(cs):
    """More stored energy costs more fuel: the slope of the runs' (ΔE_sc, m_f) lies near
    the engine's 1/(η LHV) at its best points (192-250 g/kWh: 53-70 g/MJ), and the fuel
    corrected by it to ΔE_sc = 0 is near the charge-sustaining run's."""
    assert 35.0 < cs["slope_g_per_MJ"] < 90.0
    assert cs["assumed_g_per_MJ"] == pytest.approx(192.0 / 3.6, rel=0.01)
    assert cs["fuel_slope_corrected_g"] == pytest.approx(cs["fuel_g"], rel=0.1)


def test_the_conventional_band_and_the_savings_range(cycle, cs):
    band = work_speed_band(cycle)
    assert set(band) == {"1500", "2000"}
    # the engine governed faster burns more for the same work
    assert band["2000"]["fuel_g"] > band["1500"]["fuel_g"]
    sv = savings_range(cs["fuel_g"], {k: b["fuel_g"] for k, b in band.items()})
    assert sv["low"] == pytest.approx(sv["each"]["1500"])
    assert sv["high"] == pytest.approx(sv["each"]["2000"])
    assert sv["low"] < sv["high"]
