"""The quasi-static HEWL model (hewl.quasistatic) against the dynamic model and against the
power balance of its own POG graphs."""

import numpy as np
import pytest
import sympy as sp

import pog
from hewl.cycle import loads_cycle
from hewl.params import defaults
from hewl.quasistatic import LIMITS, QuasiStaticModel, mechanical_model

# 4 s of acceleration to 6 km/h in gear F2, then steady with a digging force and pumps
STEADY = ("t [s],v [km/h],gear,F_dig [kN],P_pp [kW],M [kg]\n0,0,2,20,30,14400\n4,6,,,,\n"
          "20,6,2,20,30,14400\n")


@pytest.fixture(scope="module")
def steady_cycle():
    return loads_cycle(STEADY, name="steady")


@pytest.fixture(scope="module")
def qs(steady_cycle):
    return QuasiStaticModel(steady_cycle, dt=0.1)


def test_steady_point_matches_the_forward_simulation(steady_cycle, qs):
    """At the end of a steady stretch the closed loop's engine point, given to the
    quasi-static model, gives the machines' torques and speeds of the forward (elastic)
    simulation: the two share the graphs, not a hand-written copy."""
    from hewl.simulation import simulate_hewl

    # the default machine in both: gearbox/axle loss, the pumps' drive efficiency, the slip
    # tyre. The closed loop's EM1 follows the cycle's speed at the rim (eq. (10)), so the
    # vehicle runs the slip (1.2 % at 20 kN) slower: the quasi-static model is given the
    # vehicle speed the forward run reached, and finds the rim speed from the slip curve
    run = simulate_hewl(steady_cycle)
    c = {k: v[-1] for k, v in run.columns.items()}
    assert c["v"] == pytest.approx(6 / 3.6, rel=0.03)
    assert np.std(run.columns["v"][-100:]) < 1e-4  # at steady state
    kmh = float(c["v"] * 3.6)
    reached = loads_cycle(f"t [s],v [km/h],gear,F_dig [kN],P_pp [kW],M [kg]\n0,{kmh!r},2,20,30,"
                          f"14400\n5,{kmh!r},2,20,30,14400\n", name="reached")
    q = QuasiStaticModel(reached, dt=0.1)
    r = q.evaluate(len(q.demand.t) - 1, np.array([c["w_ice"]]), np.array([c["T_ice"]]))
    for name in ("T_em2", "T_em1"):
        assert r[name][0] == pytest.approx(c[name], rel=2e-3, abs=0.05), name
    for name in ("w_em2", "w_em1"):
        assert r[name][0] == pytest.approx(c[name], rel=1e-3), name
    assert q.demand.w_r[-1] == pytest.approx(c["w_r"], rel=1e-3)
    assert r["feasible"][0]


def _numeric(expr, model, values):
    sub = {p.symbol: values[k] for k, p in model.parameters.items() if k in values}
    return sp.sympify(expr).xreplace(sub)


def test_power_balance_closes(qs):
    """Engine shaft power + machines' power into the gears = load power + the rate of kinetic
    energy + the mechanics' dissipation (summed from the reduced model's own dissipation
    elements); and the machines' bus power exceeds their mechanical power by their losses,
    so that fuel power − losses = Δ stored + wheel + pumps, at an accelerating step."""
    k = 20  # accelerating (t = 2 s)
    d = qs.demand
    assert d.a[k] > 0
    w_c, T_c = np.array([140.0, 150.0]), np.array([600.0, 900.0])
    r = qs.evaluate(k, w_c, T_c)
    m = mechanical_model()
    vals = {n: qs.values[n] for n, p in m.parameters.items() if not p.time_varying}
    vals.update({"tr.R_q": d.R_q[k], "tr.M_v": d.M_v[k]})
    L = m.numeric(vals).L
    syms = [s for s in m.states]
    for j in range(2):
        x = np.array([w_c[j], d.w_r[k]])
        xdot = np.array([0.0, d.a_r[k]])
        # the torques the machines deliver to their gears (N m)
        T2, T1 = qs.delivered(k, w_c[j], T_c[j])
        diss = sum(float(_numeric(e, m, vals).xreplace(dict(zip(syms, x)))
                         .subs(sp.Symbol("t"), 0)) for e in m.dissipation.values())
        shaft = T_c[j] * w_c[j] + T2 * r["w_em2"][j] + T1 * r["w_em1"][j]
        # the load force (the axle loss at the rim included) at the rim speed (the slip)
        load = d.F_l[k] * d.u[k]
        assert shaft == pytest.approx(load + x @ L @ xdot + diss, rel=1e-9)
        # electric side: bus power = mechanical power + the machines' losses (>= 0)
        loss2 = r["P_em2"][j] - T2 * r["w_em2"][j]
        loss1 = r["P_em1"][j] - T1 * r["w_em1"][j]
        assert loss2 > 0 and loss1 > 0
        dE, I, ok = qs.supercap(12.25e6, r["P_bus"][j])
        assert ok
        # the DC/DC's series resistance (the store's ESR with the loss model) takes R_L I_s²
        fuel_power_minus_losses = T_c[j] * w_c[j] - diss - loss1 - loss2 - qs.R_L * I**2
        assert fuel_power_minus_losses == pytest.approx(
            dE + load + x @ L @ xdot + qs.P_pp_bus[k], rel=1e-9)
        # the pumps' electric drive takes its loss from the bus
        assert qs.P_pp_bus[k] == pytest.approx(d.P_pp[k] / qs.values["eta_pd_el"])


def test_loss_model_and_dcdc(steady_cycle):
    """With the loss model the machines lose more and the DC/DC's series resistance takes
    R_L I_s² (V_s I_s = P_bus + R_L I_s²)."""
    plain = QuasiStaticModel(steady_cycle, {"loss_model": 0.0})
    lossy = QuasiStaticModel(steady_cycle, {"loss_model": 1.0})
    w, T = np.array([136.8]), np.array([848.9])
    k = len(plain.demand.t) - 1
    a, b = plain.evaluate(k, w, T), lossy.evaluate(k, w, T)
    assert b["P_em2"][0] - a["P_em2"][0] > 1e3  # kW more loss at ~40 kW through EM2
    P = 50e3
    E = 12.25e6
    dE, I, ok = lossy.supercap(E, P)
    V = np.sqrt(2 * E / lossy.C_s)
    assert ok and lossy.R_L > 0
    assert V * I == pytest.approx(P + lossy.R_L * I**2, rel=1e-12)
    assert dE == pytest.approx(-V * I)


def test_limits_applied_only_when_given(steady_cycle):
    """A limit in the values makes controls infeasible; one not given is reported as not
    applied, never invented."""
    free = QuasiStaticModel(steady_cycle)
    assert set(free.limits_report()["not_applied"]) == set(LIMITS) - set(defaults())
    tight = QuasiStaticModel(steady_cycle, {"lim.T_em2": 100.0, "lim.I_s": 50.0})
    applied = tight.limits_report()["applied"]
    assert applied["lim.T_em2"] == 100.0 and applied["lim.I_s"] == 50.0
    k = len(free.demand.t) - 1
    w, T = np.array([136.8, 136.8]), np.array([848.9, 200.0])
    r_free, r_tight = free.evaluate(k, w, T), tight.evaluate(k, w, T)
    assert r_free["feasible"].all()
    # Q_opt needs |T_em2| ≈ 234 N m (eq. (5)) > 100 N m; 200 N m on the carrier needs ~55
    assert not r_tight["feasible"][0] and r_tight["feasible"][1]
    assert np.abs(r_tight["T_em2"][1]) < 100
    _, _, ok = tight.supercap(12.25e6, np.array([20e3, 50e3]))
    assert list(ok) == [True, False]  # 50 kW at 700 V is 71 A > 50 A
    # above the full-load curve an engine point is infeasible
    assert not free.evaluate(k, np.array([100.0]), np.array([1200.0]))["feasible"][0]


def test_bad_time_step(steady_cycle):
    with pytest.raises(pog.ParameterError, match="does not divide"):
        QuasiStaticModel(steady_cycle, dt=0.3)
    with pytest.raises(pog.ParameterError, match="positive"):
        QuasiStaticModel(steady_cycle, dt=-1)
    # a typo in dt: refused at once, not 2e10 steps allocated (the process was killed)
    with pytest.raises(pog.ParameterError, match="more than 200000 steps"):
        QuasiStaticModel(steady_cycle, dt=1e-9)
