"""Control and signal blocks in closed loops with POG plants, against analytic solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pog
from canned import rotor_graph
from pog.blocks import (PI, ClosedLoop, Constant, FirstOrderLag, Gain, Hysteresis, Lookup1D,
                        Lookup2D, RateLimiter, Saturation, ScheduledSwitch, StateMachine, Sum,
                        TimeTable)
from pog.compile import compile_model
from pog.errors import AlgebraicLoopError, SignalError
from pog.simulation import simulate

J, B = 0.5, 2.0


def plant():
    """First-order plant J ω' = −b ω + T."""
    return pog.derive(rotor_graph(J, B))


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("blockcache")


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_pi_loop_first_order_plant_analytic(cache, backend):
    """With K_I = J/b the PI zero cancels the plant pole: ω/ω_ref = K_P/(J s + K_P), so a
    step gives ω = ω_ref (1 − e^{−K_P t/J}) and the integral part tends to b ω_ref."""
    KP = 5.0
    loop = ClosedLoop(plant()).add(Constant("w_ref", 10.0),
                                   PI("pi", "w_ref", "w", K_P=KP, K_I=J / B))
    loop.drive("T_in", "pi")
    cm = compile_model(loop, backend=backend, cache_dir=cache)
    r = simulate(cm, (0, 2), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r["w"], 10.0 * (1 - np.exp(-KP / J * r.t)), atol=1e-7)
    assert r["pi.I"][-1] == pytest.approx(B * 10.0, rel=1e-6)
    np.testing.assert_allclose(r["T_in"], r["pi"])  # the driven input is a channel
    assert r.energy_balance.relative_error <= 1e-6


def test_pi_gains_are_parameters(cache):
    loop = ClosedLoop(plant()).add(Constant("w_ref", 10.0),
                                   PI("pi", "w_ref", "w", K_P=5.0, K_I=J / B))
    loop.drive("T_in", "pi")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    assert {"pi.K_P", "pi.K_I", "w_ref.value"} <= set(cm.parameter_names)
    r = simulate(cm, (0, 1), params={"pi.K_P": 2.0, "pi.K_I": J / B}, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r["w"], 10.0 * (1 - np.exp(-2.0 / J * r.t)), atol=1e-7)


def test_pi_saturation_and_anti_windup(cache):
    """Output clamped at u_max; the back-calculated integral part settles at u_max instead
    of winding up while the error persists."""
    loop = ClosedLoop(plant()).add(Constant("w_ref", 100.0),
                                   PI("pi", "w_ref", "w", K_P=5.0, K_I=0.2, u_max=20.0,
                                      u_min=-20.0))
    loop.drive("T_in", "pi")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 5), rtol=1e-9, atol=1e-12)
    assert np.all(r["pi"] <= 20.0 + 1e-12)
    # saturated from the start: ω follows the constant-torque response
    np.testing.assert_allclose(r["w"], 20.0 / B * (1 - np.exp(-B / J * r.t)), atol=1e-6)
    assert r["pi.I"][-1] == pytest.approx(20.0, rel=1e-6)
    assert np.max(r["pi.v"]) > 20.0


def test_first_order_lag_and_gain_chain(cache):
    """Torque through a lag τ: T = k_g lag(u), with u a unit step; ω(t) from the two
    first-order responses in series."""
    tau = 0.1
    loop = ClosedLoop(plant()).add(Constant("u", 1.0), FirstOrderLag("lag", "u", tau=tau),
                                   Gain("g", "lag", 4.0))
    loop.drive("T_in", "g")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 2), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r["lag"], 1 - np.exp(-r.t / tau), atol=1e-8)
    a = B / J
    c = 4.0 / J
    expected = c * (1 / a - (np.exp(-a * r.t) / (a - 1 / tau) * (-1 / tau) / a)
                    - np.exp(-r.t / tau) / (1 / tau - a) / 1)
    # solve ω' = −a ω + c (1 − e^{−t/τ}) exactly
    s = 1 / tau
    expected = c / a * (1 - np.exp(-a * r.t)) - c / (a - s) * (np.exp(-s * r.t) - np.exp(-a * r.t))
    np.testing.assert_allclose(r["w"], expected, atol=1e-7)


def test_rate_limiter_slope(cache):
    loop = ClosedLoop(plant()).add(Constant("u", 5.0), RateLimiter("rl", "u", rising=2.0),
                                   Gain("g", "rl", 1.0))
    loop.drive("T_in", "g")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 4), rtol=1e-9, atol=1e-12, dt_out=0.01)
    ramp = r.t < 2.4
    np.testing.assert_allclose(r["rl"][ramp], 2.0 * r.t[ramp], atol=1e-6)
    assert r["rl"][-1] == pytest.approx(5.0, abs=1e-3)


@pytest.mark.parametrize("extrapolation", ["clamp", "linear"])
def test_lookup_1d_matches_interpolation(cache, extrapolation):
    xs, ys = [0.0, 1.0, 2.5, 4.0], [1.0, 3.0, 2.0, 5.0]
    table = Lookup1D("tab", "ramp", xs, ys, extrapolation=extrapolation)
    loop = ClosedLoop(plant()).add(TimeTable("ramp", [0.0, 6.0], [-1.0, 5.0]), table,
                                   Gain("g", "tab", 1.0))
    loop.drive("T_in", "g")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 6), rtol=1e-8, atol=1e-10, dt_out=0.05)
    np.testing.assert_allclose(r["ramp"], r.t - 1.0, atol=1e-12)
    np.testing.assert_allclose(r["tab"], table(r["ramp"]), atol=1e-12)
    if extrapolation == "clamp":
        assert r["tab"][0] == 1.0 and r["tab"][-1] == 5.0
    else:
        assert r["tab"][0] == pytest.approx(-1.0)


def test_lookup_2d_matches_bilinear(cache):
    from scipy.interpolate import RegularGridInterpolator
    xs, ys = np.array([0.0, 1.0, 3.0]), np.array([0.0, 2.0, 4.0, 5.0])
    Z = np.arange(12.0).reshape(3, 4) ** 1.5
    loop = ClosedLoop(plant()).add(TimeTable("a", [0, 4], [-0.5, 3.5]),
                                   TimeTable("b", [0, 4], [5.5, 0.5]),
                                   Lookup2D("map", ["a", "b"], xs, ys, Z), Gain("g", "map", 0.0))
    loop.drive("T_in", "g")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 4), dt_out=0.1)
    f = RegularGridInterpolator((xs, ys), Z)
    pts = np.stack([np.clip(r["a"], 0, 3), np.clip(r["b"], 0, 5)], axis=-1)
    np.testing.assert_allclose(r["map"], f(pts), atol=1e-12)


@pytest.mark.parametrize("method", ["Radau", "fixed-trapezoidal"])
def test_hysteresis_relay_event_times(cache, method):
    """Torque 20 while off (ω → 10 with τ = J/b), none while on; the relay switches on at
    ω = 8 (t = τ ln 5) and off at ω = 2 (after τ ln 4)."""
    loop = ClosedLoop(plant()).add(Hysteresis("h", "w", 2.0, 8.0), Constant("one", 1.0),
                                   Sum("off", ["one", "h"], "+-"), Gain("g", "off", 20.0))
    loop.drive("T_in", "g")
    cm = compile_model(loop, backend="c", cache_dir=cache)
    r = simulate(cm, (0, 3), method=method, rtol=1e-10, atol=1e-12, dt=1e-4)
    tau = J / B
    times = [e.time for e in r.events]
    tol = 1e-7 if method == "Radau" else 1.01e-4
    assert times[0] == pytest.approx(tau * math.log(5), abs=tol)
    assert times[1] - times[0] == pytest.approx(tau * math.log(4), abs=2 * tol)
    assert [e.name for e in r.events[:2]] == ["h: off → on", "h: on → off"]


def test_state_machine_latches_with_priority(cache):
    """Three modes on ω: LOW → HIGH above 6, HIGH → LOW below 3; mode output drives torque."""
    sm = StateMachine("sm", "w", ["LOW", "HIGH"], [("LOW", "HIGH", 6.0, 1),
                                                 ("HIGH", "LOW", 3.0, -1)])
    loop = ClosedLoop(plant()).add(sm, Constant("base", 16.0), Gain("cut", "sm", -16.0),
                                   Sum("T", ["base", "cut"]))
    loop.drive("T_in", "T")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 2), rtol=1e-10, atol=1e-12)
    assert r.events[0].time == pytest.approx(-J / B * math.log(1 - 6 / 8), abs=1e-7)
    assert set(np.unique(r["sm"])) <= {0.0, 1.0}


def test_scheduled_switch(cache):
    """Torque 4 until t = 1, then 0: ω = 2(1 − e^{−t/τ}) then decays."""
    loop = ClosedLoop(plant()).add(ScheduledSwitch("sw", [1.0], [0.0], initial=4.0))
    loop.drive("T_in", "sw")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 2), rtol=1e-10, atol=1e-12)
    tau = J / B
    w1 = 2 * (1 - math.exp(-1 / tau))
    assert r["w"][-1] == pytest.approx(w1 * math.exp(-1 / tau), rel=1e-7)


def test_time_table_previous_holds_values(cache):
    tt = TimeTable("steps", [0.0, 1.0, 2.0], [1.0, 3.0, -2.0], interpolation="previous")
    assert tt(0.5) == 1.0 and tt(1.5) == 3.0 and tt(5.0) == -2.0
    loop = ClosedLoop(plant()).add(tt)
    loop.drive("T_in", "steps")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 3), t_eval=[0.5, 1.5, 2.5])
    np.testing.assert_array_equal(r["steps"], [1.0, 3.0, -2.0])


def test_saturation_block(cache):
    loop = ClosedLoop(plant()).add(TimeTable("u", [0, 1], [-3, 3]),
                                   Saturation("s", "u", lower=-1.0, upper=2.0))
    loop.drive("T_in", "s")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 1), dt_out=0.05)
    np.testing.assert_allclose(r["s"], np.clip(r["u"], -1, 2), atol=1e-12)


def test_algebraic_loop_is_reported_by_name():
    loop = ClosedLoop(plant()).add(Gain("a", "b", 0.5), Gain("b", "a", 0.5))
    loop.drive("T_in", "a")
    with pytest.raises(AlgebraicLoopError, match="a") as info:
        loop.to_spec()
    assert "b" in str(info.value)


def test_loop_through_a_state_is_not_algebraic(cache):
    loop = ClosedLoop(plant()).add(Gain("k", "w", -1.0))
    loop.drive("T_in", "k")  # T = −ω: a loop through the inertia's state
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 1), {"w": 1.0}, rtol=1e-10, atol=1e-12)
    assert r["w"][-1] == pytest.approx(math.exp(-(B + 1) / J), rel=1e-6)


def test_signal_errors():
    loop = ClosedLoop(plant()).add(Gain("k", "nothing", 1.0))
    loop.drive("T_in", "k")
    with pytest.raises(SignalError, match="nothing"):
        loop.to_spec()
    with pytest.raises(SignalError, match="no input"):
        ClosedLoop(plant()).drive("X", "k")
    with pytest.raises(SignalError, match="integral time"):
        PI("pi", "a", K_P=1, K_I=0)
    with pytest.raises(SignalError, match="increase"):
        Lookup1D("tab", "a", [0, 0], [1, 2])


def test_driving_a_time_varying_parameter_with_a_controller():
    """A speed loop acting through a modulated gear ratio r(t) = K_P (w_ref − w), driven by a
    block signal instead of a function of time; the ratio's derivative is not needed."""
    import pog
    from pog.blocks import ClosedLoop, Gain, Sum, Constant

    g = pog.Graph("modulated")
    g.parameter("r", time_varying=True)
    g.parameter("J", 2.0)
    g.parameter("b", 0.5)
    g.add(pog.EffortSource("T", input="T"), pog.Transformer("R", "r"),
          pog.Inertia("J", "J", state="w"), pog.Damper("b", "b"))
    g.chain("T", "R", "J", "b")
    # without the rotor inertia the source would impose the torque through r: add one
    plant = pog.derive(g)
    loop = ClosedLoop(plant)
    loop.add(Constant("w_ref", 3.0), Sum("e", ["w_ref", "w"], "+-"), Gain("ratio", "e", 4.0),
             Constant("T0", 1.0))
    loop.drive("T", "T0")
    loop.drive("r", "ratio")
    res = pog.simulate(loop, (0.0, 20.0), {"w": 0.0}, method="Radau", rtol=1e-9, atol=1e-12)
    # J ẇ = r·T0 − b w with r = 4 (3 − w): steady state 4 (3 − w) = 0.5 w → w = 12/4.5
    assert res["w"][-1] == pytest.approx(12 / 4.5, rel=1e-6)
    assert abs(res.energy_balance.relative_error) < 1e-6
    with pytest.raises(pog.SignalError, match="no input or time-varying parameter 'q'"):
        ClosedLoop(plant).drive("q", "T0")


def test_expression_block_and_signal_limits_of_a_pi():
    """A PI whose upper limit is a signal (a speed-dependent torque limit), fed through an
    Expression block; at steady state the limit binds and the integral does not wind up."""
    import pog
    from pog.blocks import PI, ClosedLoop, Constant, Expression

    g = pog.Graph("spin")
    g.parameter("J", 1.0)
    g.parameter("b", 0.2)
    g.add(pog.EffortSource("T", input="T"), pog.Inertia("J", "J", state="w"),
          pog.Damper("b", "b"))
    g.chain("T", "J", "b")
    loop = ClosedLoop(pog.derive(g))
    loop.add(Constant("w_ref", 10.0),
             Expression("T_max", {"w": "w"}, "1 + 0.05*w"),   # limit rises with speed
             PI("pi", "w_ref", "w", K_P=5.0, K_I=0.5, u_min=0.0, u_max_signal="T_max"))
    loop.drive("T", "pi")
    res = pog.simulate(loop, (0.0, 150.0), {"w": 0.0}, method="Radau", rtol=1e-8, atol=1e-10)
    # limited: b w = 1 + 0.05 w → w = 1/0.15 below the reference
    assert res["w"][-1] == pytest.approx(1 / 0.15, rel=1e-4)
    assert res["pi"][-1] == pytest.approx(1 + 0.05 / 0.15, rel=1e-4)
    with pytest.raises(pog.SignalError, match="not both"):
        PI("p", "a", "b", K_P=1, K_I=1, u_max=2.0, u_max_signal="c")
    with pytest.raises(pog.ExpressionError, match="column"):
        Expression("bad", ["x"], "x.__class__")


def test_expression_faults_of_syntax_at_construction_of_values_at_assembly():
    """A formula's syntax is refused when the block is made, naming the block; a fault
    only its algebra shows (``1/0``) when the loop is assembled, naming the block too."""
    from pog.blocks import Expression

    with pytest.raises(pog.ExpressionError, match=r"block 'bad' formula: .*'x\[0\]'"):
        Expression("bad", ["x"], "x[0]")
    with pytest.raises(pog.ExpressionError, match="block 'bad' formula: unknown function 'f'"):
        Expression("bad", ["x"], "f(x)")
    e = Expression("ratio", {"w": "w"}, "w/(1 - 1)")
    loop = ClosedLoop(plant()).add(e, Sum("T", ["ratio"]))
    loop.drive("T_in", "T")
    with pytest.raises(pog.ExpressionError, match="block 'ratio' formula: .*not finite"):
        loop.to_spec()


def _table_loop(times, values, levels=(0.5, 2.0)):
    loop = ClosedLoop(plant()).add(TimeTable("T_tab", times, values),
                                   Lookup1D("gain", "w", [0.0, 10.0], list(levels)),
                                   Sum("T", ["T_tab", "gain"]))
    loop.drive("T_in", "T")
    return loop


def test_tables_and_lookup_values_are_run_time_data(cache):
    """Another time table (other times, values and length) and other Lookup1D values give
    the same compiled code: only the breakpoints of a Lookup1D are structure."""
    a = _table_loop([0.0, 1.0, 2.0], [0.0, 3.0, 1.0]).to_spec().structure_key()
    b = _table_loop([0.0, 0.5, 1.5, 2.5, 4.0], [2.0, -1.0, 0.0, 5.0, 5.0],
                    levels=(1.0, -3.0)).to_spec().structure_key()
    assert a == b
    cm = compile_model(_table_loop([0.0, 1.0, 2.0], [0.0, 3.0, 1.0]), backend="numpy",
                       cache_dir=cache)
    again = compile_model(_table_loop([0.0, 2.0], [4.0, 4.0], levels=(0.0, 0.0)),
                          backend="numpy", cache_dir=cache)
    assert again.cache_hit
    # the second model's own table and values, not the cached first one's: J ω' = −b ω + 4
    r = simulate(again, (0, 2), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r["w"], 4.0 / B * (1 - np.exp(-B / J * r.t)), atol=1e-7)
    assert cm.cache_hit is False


@pytest.mark.parametrize("method", ["rodas", "Radau"])
def test_run_starting_inside_a_time_table(cache, method):
    """A run from t0 = 1.5 s starts on the segment that holds there: T(t) = 2 + 2 (t − 1)
    on [1, 3] s, so J ω' = −b ω + T from ω(1.5) = 0 has the closed form below."""
    loop = ClosedLoop(plant()).add(TimeTable("T_tab", [0.0, 1.0, 3.0], [0.0, 2.0, 6.0]))
    loop.drive("T_in", "T_tab")
    cm = compile_model(loop, backend="numpy", cache_dir=cache)
    r = simulate(cm, (1.5, 3.0), method=method, rtol=1e-10, atol=1e-12)
    a, k = B / J, 2.0 / J          # ω' = −a ω + (3 + 2 (t − 1.5))/J
    s = r.t - 1.5
    c0, c1 = 3.0 / J, k
    exact = (c0 / a - c1 / a**2) * (1 - np.exp(-a * s)) + c1 / a * s
    np.testing.assert_allclose(r["T_tab"], 3.0 + 2.0 * s, atol=1e-9)
    np.testing.assert_allclose(r["w"], exact, atol=1e-6)
