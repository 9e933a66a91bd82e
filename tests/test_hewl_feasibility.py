"""The HEWL as a machine with limits: the supercapacitor's voltage window on every shipped
cycle (three repetitions back to back), the full store's state, the service brake, the
fuel cut of a driven engine, and the feasibility report."""

import functools

import numpy as np
import pytest

from hewl.cycle import shipped_cycles
from hewl.engine import EngineMaps
from hewl.feasibility import Limit, feasibility, limit_report, limits_from_parameters
from hewl.params import defaults
from hewl.simulation import simulate_hewl

from hewl_runs import REPEATS, shipped_run


@pytest.fixture(scope="module", params=sorted(shipped_cycles()))
def repeated_run(request):
    """A shipped cycle three times in a row (one run per test session)."""
    return request.param, shipped_run(request.param, REPEATS)


def test_the_store_stays_below_the_bus(repeated_run):
    """A boost DC/DC needs ``V_s < V_dc`` at every instant: the bus budget keeps the
    machines' and pumps' load inside what the converter gives (short_loading and three
    repetitions of realistic sagged below the store at its power limit before it)."""
    name, run = repeated_run
    c = run.columns
    assert np.all(c["V_s"] < c["V_dc"]), name
    assert run.summary["dc_bus_deviation_V"] < 6.0, name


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
    run = shipped_run("realistic", REPEATS)
    modes = [m for _, m in run.summary["modes"]]
    assert "FULL" in modes
    c, s = run.columns, run.strategy
    full = c["mode"] == 4
    assert full.any() and c["V_s"].max() < s.V_full + 2.0
    # in FULL the engine glides to the path's zero-power end
    late = full & (c["t"] > c["t"][np.argmax(full)] + 3.0)
    assert np.all(np.abs(c["T_ice"][late] * c["w_ice"][late]) < 5e3)


@functools.lru_cache(maxsize=None)
def _limited_regen():
    """Started nearly full, regeneration limited to 20 kW (one run per session)."""
    return simulate_hewl("realistic", overrides={"V_s0": 749.5, "brk.P_regen": 20e3})


def _turning_points(x: np.ndarray, swing: float) -> int:
    """How often ``x`` turns back by more than ``swing`` (a hysteresis count)."""
    n, ref, up = 0, x[0], None
    for xi in x[1:]:
        if up is None:
            if abs(xi - ref) > swing:
                up, ref = xi > ref, xi
        elif up:
            if xi > ref:
                ref = xi
            elif ref - xi > swing:
                n, up, ref = n + 1, False, xi
        else:
            if xi < ref:
                ref = xi
            elif xi - ref > swing:
                n, up, ref = n + 1, True, xi
    return n


def test_the_service_brake_takes_what_regeneration_refuses():
    """Started nearly full with regeneration limited to 20 kW, EM1 cannot give the braking
    the speed loop asks: the service brake gives it, the vehicle still follows the cycle,
    the store stays below its limit and the energy balance books the brake's work."""
    run = _limited_regen()
    f = run.summary["feasibility"]
    assert f["brake_J"] > 1e5 and f["brake_s"] > 1.0
    assert run.columns["V_s"].max() <= defaults()["st.V_max"]
    assert run.summary["speed_max_error"] < 0.5
    eb = run.summary["energy_balance"]
    assert eb["brake_J"] == pytest.approx(f["brake_J"], rel=0.02)
    assert abs(eb["relative_error"]) < 1e-6
    # the brake only opposes the wheels' rotation
    assert np.all(run.columns["F_b"] * run.columns["w_w"] >= -1e-6)


def test_the_brake_blend_does_not_chatter():
    """With regeneration strongly limited the brake took the speed loop's fast swings
    through its lag and the blend oscillated: 177 turns of the brake force by more than
    5 kN over the cycle (16 on/off switches of its 8 brakings). The brake now takes the
    slow part of what EM1 cannot give and EM1 the fast part: a turn or two per braking."""
    c = _limited_regen().columns
    Fb = np.abs(c["F_b"])
    on = Fb > 1e3
    switches = int(np.sum(np.diff(on.astype(int)) != 0))
    assert switches <= 20
    assert _turning_points(Fb, 5e3) <= 3 * switches
    # what EM1 cannot brake, beyond its envelope as beyond the regeneration limit, is the
    # brake's: the speed loop asks it of both together
    assert np.min(c["T_em1_des"] * np.sign(c["w_em1"])) < -1.5 * defaults()["lim.T_em1"]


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
