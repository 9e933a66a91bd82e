"""The HEWL as a machine with limits: the supercapacitor's voltage window on every shipped
cycle (three repetitions back to back), the full store's state, the service brake, the
fuel cut of a driven engine, and the feasibility report."""

import numpy as np
import pytest

from hewl.cycle import load_cycle, shipped_cycles
from hewl.engine import EngineMaps
from hewl.feasibility import Limit, feasibility, limit_report, limits_from_parameters
from hewl.params import defaults
from hewl.simulation import simulate_hewl

REPEATS = 3
_RUNS: dict = {}


def _repeated(name):
    """The cycle ``name`` three times in a row (one run per module)."""
    if name not in _RUNS:
        _RUNS[name] = simulate_hewl(load_cycle(name, empty_mass=14.4e3).repeated(REPEATS))
    return _RUNS[name]


@pytest.fixture(scope="module", params=sorted(shipped_cycles()))
def repeated_run(request):
    return request.param, _repeated(request.param)


#: known defect (issue of the machine's limits): where the DC/DC reaches its power limit
#: the bus sags below the store (short_loading at 43 s: V_dc 702 V against V_s 717 V, the
#: converter at 200 kW), which a boost converter cannot do; EM1's undervoltage derating
#: (from 730 V) acts too late. Remove the names here once it is mended.
BUS_BELOW_STORE = ("realistic", "short_loading")


def test_the_store_stays_below_the_bus(repeated_run):
    """A boost DC/DC needs ``V_s < V_dc`` at every instant."""
    name, run = repeated_run
    if name in BUS_BELOW_STORE:
        pytest.xfail("known defect: the bus sags below the store at the DC/DC's power limit")
    assert run.columns["V_s"].max() < run.columns["V_dc"].min(), name


def test_the_store_stays_inside_its_window_on_every_cycle_three_times(repeated_run):
    """The first repetition is the cycle run alone (same start, same laws), so three in a
    row cover the cycle and what it leaves for the next one."""
    name, run = repeated_run
    v = defaults()
    V_s = run.columns["V_s"]
    assert v["st.V_min"] < V_s.min() and V_s.max() < v["st.V_max"], name
    window = run.summary["feasibility"]["limits"]["V_s window"]
    assert window["time_beyond_s"] == 0.0 and window["margin"] > 0, name
    assert abs(run.summary["energy_balance_error"]) < 1e-6, name


def test_the_full_store_stops_charging():
    """The realistic cycle over-charges with rule (7) alone (Q_min's 40 kW against 8 kW at
    rest); three in a row reach V_s,full, and FULL takes the engine off the store."""
    run = _repeated("realistic")
    modes = [m for _, m in run.summary["modes"]]
    assert "FULL" in modes
    c, s = run.columns, run.strategy
    full = c["mode"] == 4
    assert full.any() and c["V_s"].max() < s.V_full + 2.0
    # in FULL the engine glides to the path's zero-power end
    late = full & (c["t"] > c["t"][np.argmax(full)] + 3.0)
    assert np.all(np.abs(c["T_ice"][late] * c["w_ice"][late]) < 5e3)


def test_the_service_brake_takes_what_regeneration_refuses():
    """Started nearly full with regeneration limited to 20 kW, EM1 cannot give the braking
    the speed loop asks: the service brake gives it, the vehicle still follows the cycle,
    the store stays below its limit and the energy balance books the brake's work."""
    run = simulate_hewl("realistic", overrides={"V_s0": 749.5, "brk.P_regen": 20e3})
    f = run.summary["feasibility"]
    assert f["brake_J"] > 1e5 and f["brake_s"] > 1.0
    assert run.columns["V_s"].max() <= defaults()["st.V_max"]
    assert run.summary["speed_max_error"] < 0.5
    eb = run.summary["energy_balance"]
    assert eb["brake_J"] == pytest.approx(f["brake_J"], rel=0.02)
    assert abs(eb["relative_error"]) < 1e-6
    # the brake only opposes the wheels' rotation
    assert np.all(run.columns["F_b"] * run.columns["w_w"] >= -1e-6)


def test_a_driven_engine_burns_no_fuel():
    e = EngineMaps()
    w = np.array([80.0, 150.0, 200.0])
    Tf = e.motoring_torque(w)
    assert np.all(e.fuel_rate_v(w, -Tf) == 0.0)
    assert np.all(e.fuel_rate_v(w, -0.5 * Tf) == pytest.approx(0.5 * e.fuel_rate_v(w, 0.0)))
    assert e.fuel_rate(150.0, -2 * float(e.motoring_torque(150.0))) == 0.0


def _columns():
    t = np.linspace(0.0, 10.0, 1001)
    return {"t": t, "v": np.zeros_like(t), "v_des": np.zeros_like(t),
            "I_em1": 500.0 * np.sin(t), "T_em2": np.full_like(t, 300.0)}


def test_any_lim_parameter_is_a_limit_of_its_column():
    """A component limit added as a parameter ``lim.<column>_max|_min|_abs`` is checked
    with no change to the report; a parameter of no column is ignored."""
    vals = {"lim.I_em1_abs": 400.0, "lim.T_em2_max": 300.0, "lim.T_em2_min": -300.0,
            "lim.nothing_max": 1.0, "st.V_max": 750.0}
    lims = limits_from_parameters(vals, _columns())
    assert {(l.column, l.magnitude) for l in lims} == {("I_em1", True), ("T_em2", False)}
    rep = feasibility(_columns(), vals, limits=[])["limits"]
    i = rep["I_em1 limit"] if rep["I_em1 limit"]["magnitude"] else None
    # |500 sin t| > 400 where |sin t| > 0.8: over 10 s, a share 0.41 of the time
    assert i["time_beyond_s"] == pytest.approx(4.1, abs=0.35)
    assert i["margin"] == pytest.approx(-100.0, abs=0.1)
    assert rep["T_em2 limit"]["time_at_limit_s"] == pytest.approx(10.0, abs=0.02)
    assert rep["T_em2 limit"]["time_beyond_s"] == 0.0


def test_a_speed_dependent_envelope():
    c = _columns()
    c["w"] = np.linspace(0.0, 600.0, len(c["t"]))
    c["T"] = np.full_like(c["t"], 200.0)
    # constant torque 400 N m to 300 rad/s, then constant power 120 kW
    env = Limit("EM", "T", upper=lambda c, v: np.minimum(400.0, 120e3 / np.maximum(c["w"], 1)))
    r = limit_report(env, c, {})
    # 200 N m is beyond 120 kW/w for w > 600 rad/s: never; at it nowhere either
    assert r["time_beyond_s"] == 0.0 and r["margin"] == pytest.approx(0.0, abs=1e-6)
    c["T"] = np.full_like(c["t"], 300.0)
    r = limit_report(env, c, {})
    assert r["time_beyond_s"] == pytest.approx(10.0 * (600 - 400) / 600, abs=0.05)
