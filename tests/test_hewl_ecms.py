"""ECMS and A-ECMS in the closed loop (hewl.ecms), the replay of the DP optimum
(hewl.replay): the choice is the instantaneous minimisation it stands for, the runs keep
every limit, and the DP bound is below each strategy's charge-sustaining fuel."""

import numpy as np
import pytest

import pog
from clirun import call
from hewl.cli import main
from hewl.cycle import load_cycle, loads_cycle
from hewl.ecms import G_PER_KWH, candidates
from hewl.params import defaults
from hewl.simulation import simulate_hewl, strategy_from

# 30 s: accelerate in F2, dig, carry at 6 km/h with the pumps on, stop, pumps at rest
CUT = ("t [s],v [km/h],gear,F_dig [kN],P_pp [kW],M [kg]\n0,0,2,0,40,14400\n4,6,,,,\n"
       "8,6,,30,60,14400\n14,6,,0,90,16400\n22,6,,,,\n25,0,,,30,\n30,0,,,30,\n")


#: the DP's fuel is the optimum to within its grids (halving them moves it < 0.5 %)
DP_PRECISION = 0.005


@pytest.fixture(scope="module")
def cut():
    return loads_cycle(CUT, name="cut")


def test_the_table_is_the_instantaneous_minimisation():
    """For every equivalence factor the engine point of the table w_ecms(s) is the candidate
    minimising fuel − s P_g (brute force), away from the ramps between two of them; the
    path's candidates are inside the engine's full load."""
    v = defaults()
    st = strategy_from(v)
    c = candidates(v, st, 41)
    e = st.engine
    assert np.all(c.T <= e.full_load_torque(c.w) + 1e-9)
    xs, ws = c.table()
    for s in np.linspace(150, 280, 400):
        near = np.min(np.abs(c.slopes * G_PER_KWH - s)) if len(c.slopes) else np.inf
        if near < 0.6:
            continue
        assert np.interp(s, xs, ws) == pytest.approx(c.w[c.choose(s / G_PER_KWH)])
    # a low factor (stored energy cheap) idles, a high one runs at full power
    assert c.choose(100 / G_PER_KWH) == int(np.argmin(c.w))
    assert c.choose(400 / G_PER_KWH) == int(np.argmax(c.w))


def _limits_kept(run, values, engine):
    """Every limit of the run: the engine within full load, the electric envelopes, the
    store within its window, the vehicle following the cycle."""
    c = run.columns
    assert np.all(c["T_ice"] <= engine.full_load_torque(c["w_ice"]) * 1.02 + 1.0)
    for name, lim in run.summary["electric_limits"].items():
        assert lim["ratio"] <= 1.02, name
    assert values["st.V_min"] <= c["V_s"].min() and c["V_s"].max() <= values["st.V_max"]
    assert run.summary["speed_rms_error"] < 0.15


@pytest.fixture(scope="module")
def runs(cut):
    from hewl.optimal import solve_dp
    from hewl.replay import replay_dp

    dp = solve_dp(cut, None)
    s0 = dp.info["costate_g_per_J"]["median"]
    out = {"dp": dp, "rule7": simulate_hewl(cut)}
    for name in ("ecms", "aecms"):
        out[name] = simulate_hewl(cut, strategy=name, s=s0)
    out["replay"] = replay_dp(cut, dp=dp)
    return out


#: The closed loops of ECMS, A-ECMS and the DP replay are three more compiled models of the
#: wheel loader (minutes each on an empty cache): their runs are the slow tier; the default
#: run checks the decision table, the errors, and rule (7)'s loop everywhere else.
CLOSED_LOOPS = pytest.mark.slow


@CLOSED_LOOPS
@pytest.mark.parametrize("name", ["rule7", "ecms", "aecms"])
def test_strategies_keep_the_limits_and_stay_above_the_bound(runs, name):
    run = runs[name]
    v = defaults()
    _limits_kept(run, v, run.strategy.engine)
    dp = runs["dp"]
    lam = dp.info["costate_g_per_J"]["median"]
    C = v["st.C_s"]
    dE = 0.5 * C * (run.columns["V_s"][-1] ** 2 - v["V_s0"] ** 2)
    # the DP is the optimum to within its grids' discretisation (0.5 %, docs/ems.md)
    assert run.summary["fuel_g"] - lam * dE >= (1 - DP_PRECISION) * dp.fuel_g


@CLOSED_LOOPS
def test_ecms_runs_compiled_on_the_elastic_plant(runs):
    """The (A-)ECMS decision is part of the compiled loop: its factor is a channel of the
    result, the A-ECMS's moves with the stored energy and the ECMS's does not inside the
    band."""
    for name in ("ecms", "aecms"):
        em = runs[name].summary["energy_management"]
        assert em["strategy"] == name and "s_g_per_kWh" in em
    a = runs["aecms"].summary["energy_management"]["s_g_per_kWh"]
    assert a["max"] - a["min"] > 1.0


@CLOSED_LOOPS
def test_replay_respects_every_limit(runs):
    r = runs["replay"]
    run = r["run"]
    _limits_kept(run, defaults(), run.strategy.engine)
    # the engine follows the DP's speeds (through the rate limit of the set point)
    dp = r["dp"]
    w = np.interp(dp.t + dp.info["dt_s"] / 2, run.columns["t"], run.columns["w_ice"])
    assert np.median(np.abs(w - dp.columns["w_c"])) < 5.0
    assert r["fuel_costate_g"] >= (1 - DP_PRECISION) * dp.fuel_g


def test_strategy_errors(tmp_path):
    with pytest.raises(pog.ParameterError, match="unknown strategy 'ecm'"):
        simulate_hewl("paper", strategy="ecm")
    with pytest.raises(pog.ParameterError, match="--s is for --strategy ecms"):
        simulate_hewl("paper", s=5e-5)
    code, _, err = call(main, ["simulate", "--strategy", "ecms", "--s", "-1", "--out",
                               str(tmp_path / "o"), "--no-figures"])
    assert code == 2 and "equivalence factor must be a positive number" in err
    assert err.count("\n") == 1


@pytest.mark.slow
@pytest.mark.parametrize("cycle", ["paper", "realistic", "short_loading", "load_carry"])
def test_dp_bound_below_every_strategy_on_shipped_cycles(cycle):
    """Issue 18's Done-when with hewl compare's booking: rule (7), ECMS and A-ECMS each
    charge-sustaining by the start-voltage search (hewl.fair.charge_sustaining, converged:
    its run ends where it started, or two runs bracket the jump), every run the figure is
    made of within every limit, and the DP bound at most each one's fuel."""
    from hewl.ems_rows import SEARCHED, ems_rows
    from hewl.fair import loop_key

    cyc = load_cycle(cycle, empty_mass=14.4e3)
    rows = {r["key"]: r for r in ems_rows(cyc, conventional=False, replay=False)}
    bound = rows["dp"]["fuel_g"]
    lam = rows["dp"]["costate_g_per_kWh"] / G_PER_KWH
    v = defaults()
    loops: dict = {}
    for name in SEARCHED:
        r = rows[name]
        assert r["converged"] and r["method"] in ("zero", "interpolated"), name
        assert r["fuel_g"] >= (1 - DP_PRECISION) * bound, name
        for V in r["starts_V"]:
            ov = {"V_s0": V}
            key = loop_key(name, ov)
            run = simulate_hewl(cyc, strategy=name, s=None if name == "rule7" else lam,
                                overrides=ov, compiled=loops.get(key))
            loops[key] = run.compiled
            _limits_kept(run, v, run.strategy.engine)
            if r["method"] == "zero":
                assert abs(run.columns["V_s"][-1] - V) <= 0.5, name


@CLOSED_LOOPS
@pytest.mark.parametrize("name", ["ecms", "aecms"])
def test_a_reused_ecms_loop_gives_the_fresh_runs_answer(runs, cut, name):
    """The start-voltage search runs every start of the (A-)ECMS on one compiled loop
    (hewl.fair.loop_key): a start above the band (the window guard lowers s, the table's
    initial engine point moves) on the loop compiled from 700 V gives what a loop built for
    that start gives."""
    from hewl.fair import loop_key

    s0 = runs[name].summary["energy_management"]["s0_g_per_kWh"] / G_PER_KWH
    ov = {"V_s0": 736.0}
    assert loop_key(name, ov) == loop_key(name, {"V_s0": 700.0})
    again = simulate_hewl(cut, strategy=name, s=s0, overrides=ov,
                          compiled=runs[name].compiled)
    fresh = simulate_hewl(cut, strategy=name, s=s0, overrides=ov)
    assert again.columns["w_ice"][0] != pytest.approx(runs[name].columns["w_ice"][0])
    assert again.summary["fuel_g"] == pytest.approx(fresh.summary["fuel_g"], rel=1e-9)
    assert np.allclose(again.columns["V_s"], fresh.columns["V_s"], rtol=0, atol=1e-6)


@CLOSED_LOOPS
def test_optimize_draws_the_closed_loop_strategies_beside_the_bound(cut, tmp_path):
    """``hewl optimize --forward ecms --forward aecms --rule7``: each closed-loop run is
    booked against the DP bound of the same cycle (charge-sustaining at the co-state, above
    the bound) and drawn on the BSFC map, the energy and the fuel figures."""
    from hewl.optimize import optimize, summary_text, write_optimize

    r = optimize(cut, rule7=True, forward=("ecms", "aecms", "rule7"))
    text = summary_text(r["summary"])
    for key, label in (("rule7", "rule (7)"), ("ecms_forward", "ECMS, closed loop"),
                       ("aecms_forward", "A-ECMS, closed loop")):
        booked = r["summary"][key]
        assert booked["fuel_costate_corrected_g"] >= r["dp"].fuel_g * (1 - DP_PRECISION), key
        assert label in text
    assert r["summary"]["ecms_forward"]["s_g_per_J"] == pytest.approx(
        r["dp"].info["costate_g_per_J"]["median"])
    files = {f.name for f in write_optimize(r, tmp_path)}
    assert {"bsfc.png", "energy.png", "fuel.png"} <= files
    with pytest.raises(pog.ParameterError, match="unknown closed-loop strategy 'ecm'"):
        optimize(cut, forward=("ecm",))
