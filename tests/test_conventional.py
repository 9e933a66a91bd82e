"""The conventional wheel loader (hewl.conventional) and `hewl compare`: the torque
converter against its table, its passivity, the machine's energy balance, the cycle it sees
and how well it follows it."""

from __future__ import annotations

import json

import numpy as np
import pytest

hewl = pytest.importorskip("hewl")

from hewl.compare import SPEED_TOLERANCE, charge_correction  # noqa: E402
from hewl.conventional import (TC_K, TC_SR, TC_TR, converter_torques,  # noqa: E402
                               simulate_conventional)
from hewl.engine import RPM, EngineMaps  # noqa: E402


def test_stall_torque_ratio_and_efficiency_from_the_table():
    w_p = 1800 * RPM
    Tp, Tt = converter_torques(w_p, 0.0)
    assert Tt / Tp == pytest.approx(2.90)
    assert Tp == pytest.approx((w_p / 5.8) ** 2)            # K = w_p/√T_p at stall
    for sr, tr, k in zip(TC_SR[:-1], TC_TR[:-1], TC_K[:-1]):
        Tp, Tt = converter_torques(w_p, sr * w_p)
        assert Tt / Tp == pytest.approx(tr)
        assert w_p / np.sqrt(Tp) == pytest.approx(k)
        # efficiency: turbine power over pump power = SR·TR
        assert (Tt * sr * w_p) / (Tp * w_p) == pytest.approx(sr * tr)


def test_converter_is_passive_everywhere():
    w_p = np.linspace(1.0, 240.0, 60)[:, None]
    sr = np.linspace(-0.5, 2.5, 301)[None, :]
    Tp, Tt = converter_torques(w_p, sr * w_p)
    loss = Tp * w_p - Tt * sr * w_p
    assert np.all(loss >= -1e-9 * np.abs(Tp * w_p).max())


@pytest.fixture(scope="module")
def conv():
    return simulate_conventional("realistic")


def test_energy_balance_closes(conv):
    eb = conv.summary["energy_balance"]
    assert abs(eb["relative_error"]) < 5e-3
    # every loss is a loss, and the fuel covers the shaft work
    for k in ("converter_loss_J", "clutch_loss_J", "gearbox_loss_J", "brake_J",
              "driveline_friction_J", "engine_losses_J"):
        assert eb[k] >= 0, k
    c = conv.columns
    assert np.all(c["T_p"] * c["w_ice"] - c["T_t"] * c["w_tu"] >= -1e-6)
    # the clutch only takes power: T_cl (w_tu − w_tb) ≥ 0 at every sample
    assert np.all(c["T_cl"] * (c["w_tu"] - c["w_tb"]) >= -1e-9)


def test_follows_the_speed_profile_and_engine_governed(conv):
    c = conv.columns
    err = np.abs(c["v"] - c["v_des"])
    assert err.max() <= SPEED_TOLERANCE
    assert np.sqrt(np.mean(err**2)) < 0.15
    # governed at 1800–2100 rpm while the hydraulics work, never stalled
    work = c["P_pp"] >= 30e3
    assert np.median(c["w_ice"][work]) / RPM > 1400
    assert c["w_ice"].min() > 0.9 * EngineMaps().idle_rpm * RPM
    assert np.all(c["w_ice_des"] <= 2100 * RPM + 1e-9)


def test_both_machines_see_the_identical_cycle(conv):
    from hewl.simulation import simulate_hewl

    hyb = simulate_hewl("realistic", kind="elastic")
    h, c = hyb.columns, conv.columns
    assert np.array_equal(h["t"], c["t"])
    for k in ("v_des", "P_pp", "M_v"):
        assert np.allclose(h[k], c[k], rtol=0, atol=1e-9), k
    # the load law is the same: F_l − F_dig depends on the speed only through tanh(v/v_eps)
    assert np.allclose(h["F_l"][0], c["F_l"][0])


def test_charge_correction_is_the_stored_energy_at_the_engines_best_efficiency():
    eng = EngineMaps()
    w = 1306 * RPM
    corr = charge_correction(50.0, 700.0, 710.0, w, eng)
    dE = 0.5 * 50.0 * (710.0**2 - 700.0**2)
    assert corr["delta_E_sc_J"] == pytest.approx(dE)
    # g = J / (J/g): with BSFC b (g/kWh) the fuel for dE is b·dE/3.6e6
    b = eng.bsfc(w, float(eng.path_torque(w)))
    assert corr["delta_fuel_g"] == pytest.approx(b * dE / 3.6e6)
    assert charge_correction(50.0, 700.0, 700.0, w, eng)["delta_fuel_g"] == 0.0


@pytest.mark.slow   # the whole comparison of a shipped cycle (about a minute)
def test_hewl_compare_one_cycle(tmp_path):
    from hewl.cli import main

    out = tmp_path / "cmp"
    assert main(["compare", "--cycle", "realistic", "--out", str(out)]) == 0
    d = json.loads((out / "comparison.json").read_text())
    e = d["cycles"]["realistic"]
    for m in ("hybrid", "conventional"):
        for k in ("fuel_g", "fuel_L", "g_per_kWh_wheel", "g_per_kWh_pump", "w_ice_std",
                  "T_ice_std", "path_share"):
            assert e[m][k] is not None and np.isfinite(e[m][k]), (m, k)
        assert 0 <= e[m]["path_share"] <= 1
    conv, hyb = e["conventional"]["fuel_g"], e["hybrid"]["fuel_g"]
    assert e["savings_pct"] == pytest.approx(100 * (conv - hyb) / conv)
    assert hyb == pytest.approx(e["hybrid"]["fuel_burnt_g"] - e["hybrid"]["charge_correction_g"])
    # the correction formula and four cycles in a row (a quarter of the correction per
    # cycle) agree on the savings within 3 points
    rep = e["hybrid"]["repeated"]
    assert rep["repeats"] == 4
    assert abs(rep["charge_correction_g"]) < 0.5 * abs(e["hybrid"]["charge_correction_g"])
    assert abs(e["savings_repeated_pct"] - e["savings_pct"]) < 3.0
    assert abs(e["savings_lossless_repeated_pct"] - e["savings_lossless_pct"]) < 3.0
    # the hybrid is the default machine (the loss model on); the other row is Table I's
    assert e["hybrid"]["electric_losses_J"] > 3 * e["hybrid_lossless"]["electric_losses_J"]
    assert "hybrid_losses" not in e
    # the like-for-like comparison is part of it
    lfl = d["like_for_like"]["realistic"]
    assert lfl["method"] in ("zero", "interpolated", "slope") and lfl["losses_same"]
    assert lfl["savings_low_pct"] <= lfl["savings_pct"]["1800"] <= lfl["savings_high_pct"]
    assert e["conventional"]["follows_cycle"] and e["conventional"]["pump_shortfall_pct"] < 2
    for f in ("comparison.md", "operating_points.png", "cumulative_fuel.png",
              "energy_flow.png"):
        assert (out / f).stat().st_size > 0


# --- electric loss model (notes §5.5) ---------------------------------------------------------

def _pmsm_efficiency(values, T, w):
    """Steady-state efficiency of one machine with its inverter, from its POG model: with
    ``I_d = 0``, ``I_q`` about ``T/K_q`` and the rotor at ``w``, the inputs ``(V_d, V_q, T_e)``
    are what makes ``L ẋ = A x + B u + f(x) = 0``; efficiency = ``T_e w/(V_d I_d + V_q I_q)``."""
    import sympy as sp

    from hewl.pmsm import pmsm

    g = pmsm("em2")
    for k in g.parameters:
        g.set_value(k, values[f"em2.{k}"])
    m = pog.derive(g)
    vals = m.values()
    # the d-q coupling gyrator is modulated by w_m: A depends on the state
    A = sp.lambdify(m.states, sp.Matrix(m.A.subs(vals)))
    B = np.array(m.B.subs(vals), dtype=float)
    f = sp.lambdify(m.states, sp.Matrix(m.nonlinear.subs(vals)))
    names = [str(s) for s in m.states]
    ins = [str(s) for s in m.inputs]
    out = []
    for Ti, wi in zip(np.ravel(T), np.ravel(w)):
        x = {"I_d": 0.0, "I_q": Ti / values["em2.K_q"], "w_m": wi}
        xv = np.array([x[n] for n in names])
        r = np.asarray(A(*xv), dtype=float) @ xv + np.asarray(f(*xv), dtype=float).ravel()
        u = dict(zip(ins, np.linalg.solve(B, -r)))
        out.append(u["T_e"] * wi / (u["V_d"] * x["I_d"] + u["V_q"] * x["I_q"]))
    return np.array(out).reshape(np.shape(T))


import pog  # noqa: E402


def test_loss_model_puts_the_best_efficiency_in_the_documented_range():
    from hewl.params import defaults
    from hewl.plant import apply_loss_model

    v0 = defaults()
    v1 = apply_loss_model({**v0, "loss_model": 1.0})
    T, w = np.meshgrid(np.linspace(20, 350, 34), np.linspace(50, 550, 26))
    eta0 = _pmsm_efficiency(v0, T, w)
    eta1 = _pmsm_efficiency(v1, T, w)
    assert eta0.max() > 0.99                       # Table I: better than any real machine
    assert 0.93 <= eta1.max() <= 0.96              # notes §5.5: 93–96 % at best
    assert np.all(eta1 < eta0)
    # the best point is where the loss model puts it, at the efficiency asked for
    best = _pmsm_efficiency(v1, np.array([v0["loss.T_em"]]), np.array([v0["loss.w_em"]]))[0]
    assert best == pytest.approx(v0["loss.eta_em"], abs=2e-3)
    assert eta1.max() == pytest.approx(best, abs=2e-3)


def test_loss_model_keeps_the_energy_balance_closed_and_books_its_losses():
    from hewl.simulation import simulate_hewl

    runs = {lm: simulate_hewl("realistic", overrides={"loss_model": lm}) for lm in (0.0, 1.0)}
    diss = {lm: r.result.energy_balance.dissipated for lm, r in runs.items()}
    for lm, r in runs.items():
        assert abs(r.summary["energy_balance"]["relative_error"]) < 5e-3, lm
    assert "st.DCDC_loss" not in diss[0.0] and diss[1.0]["st.DCDC_loss"] > 0
    for em in ("em1", "em2"):
        for blk in ("Rq", "bM"):
            assert diss[1.0][f"{em}.{blk}"] > diss[0.0][f"{em}.{blk}"], (em, blk)
    # the machines follow the cycle as before, burning more fuel for the losses
    assert runs[1.0].summary["fuel_g"] > runs[0.0].summary["fuel_g"]
    c1 = runs[1.0].columns
    assert np.max(np.abs(c1["v"] - c1["v_des"])) < SPEED_TOLERANCE
    assert np.max(np.abs(c1["V_dc"] - 750.0)) < 5.0


def test_sensitivity_table_shape(tmp_path):
    from hewl.compare import SENSITIVITY_COLUMNS, sensitivity, write_sensitivity

    grid = {"st.C_s": [40.0, 50.0]}
    rows = sensitivity("realistic", grid, losses=False)
    assert [(r["parameter"], r["value"]) for r in rows] == [("st.C_s", 40.0), ("st.C_s", 50.0)]
    for r in rows:
        assert set(SENSITIVITY_COLUMNS) <= set(r)
        assert r["savings_pct"] == pytest.approx(
            100 * (r["fuel_conventional_g"] - r["fuel_hybrid_g"]) / r["fuel_conventional_g"])
        assert r["savings_losses_pct"] is None
    # C_s does not touch the conventional machine
    assert rows[0]["fuel_conventional_g"] == rows[1]["fuel_conventional_g"]
    assert not any(r["hybrid_q_req_clamped"] for r in rows)
    # a parameter of the conventional machine only re-runs it: a lossier pump drive (the
    # conventional's gears; the gearbox efficiency eta_gb is both machines') burns more
    eta = sensitivity("realistic", {"eta_pd_mech": [0.90, 0.97]}, losses=False)
    assert eta[0]["fuel_conventional_g"] > eta[1]["fuel_conventional_g"]
    assert eta[0]["fuel_hybrid_g"] == eta[1]["fuel_hybrid_g"]
    files = write_sensitivity(rows, tmp_path, figures=False)
    lines = (tmp_path / "sensitivity.csv").read_text().splitlines()
    assert lines[0].split(",") == list(SENSITIVITY_COLUMNS) and len(lines) == 3
    assert all(f.stat().st_size > 0 for f in files)


@pytest.mark.slow   # two fresh worker processes import and load the models (~30 s)
def test_sensitivity_runs_are_independent_of_the_processes():
    from hewl.compare import sensitivity

    grid = {"st.C_s": [40.0, 50.0]}
    assert sensitivity("realistic", grid, losses=False, workers=2) == \
        sensitivity("realistic", grid, losses=False)


def test_delta_t_sensitivity_moves_to_a_cycle_that_enters_req(monkeypatch, tmp_path):
    """Δ_T only acts in REQ; the realistic cycle never enters it, so the sensitivity adds
    Δ_T on the paper cycle, where a longer recharge time asks a lower Q_req and REQ lasts
    longer. The conventional machine cannot do that cycle's pump work: flagged."""
    import hewl.compare as cmp

    monkeypatch.setattr(cmp, "REQ_DELTA_T", (30.0, 120.0))
    rows = cmp.sensitivity_all("realistic", {"Delta_T": [30.0]}, losses=False)
    assert [(r["cycle"], r["value"]) for r in rows] == \
        [("realistic", 30.0), ("paper", 30.0), ("paper", 120.0)]
    assert rows[0]["hybrid_time_REQ_s"] == 0.0
    short, long_ = rows[1], rows[2]
    assert 0 < short["hybrid_time_REQ_s"] < long_["hybrid_time_REQ_s"]
    assert short["fuel_hybrid_g"] != long_["fuel_hybrid_g"]
    for r in rows[1:]:
        assert cmp._comparable(r).startswith("no: conventional off the cycle (pump work")
    cmp.write_sensitivity(rows, tmp_path)
    assert "| paper | Delta_T | 120 |" in (tmp_path / "sensitivity.md").read_text()
    assert (tmp_path / "sensitivity.png").stat().st_size > 0


# --- anti-stall pump control and the inching clutch ------------------------------------------

@pytest.fixture(scope="module")
def paper_conv():
    return simulate_conventional("paper")


def test_pumps_get_their_power_above_the_anti_stall_band_and_the_engine_never_stalls(
        paper_conv):
    """The paper cycle asks ~165 kW of the pumps while digging: more than the engine can
    give with the converter loaded. Anti-stall cuts the pump power above idle between
    1000 and 1200 rpm; the engine settles there instead of stalling."""
    from hewl.params import defaults

    v = defaults()
    run = paper_conv
    c = run.columns
    lo, hi, idle = v["cv.w_as_lo"], v["cv.w_as_hi"], v["cv.P_pp_idle"]
    assert c["w_ice"].min() > 0.95 * lo
    full = c["w_ice"] >= hi
    assert np.allclose(c["P_pp_delivered"][full], c["P_pp"][full], rtol=1e-9, atol=1e-6)
    s = np.clip((c["w_ice"] - lo) / (hi - lo), 0, 1)
    law = np.minimum(c["P_pp"], idle) + np.maximum(c["P_pp"] - idle, 0) * s
    assert np.allclose(c["P_pp_delivered"], law, rtol=1e-9, atol=1e-6)
    assert 5 < run.summary["pump_shortfall_pct"] < 30
    assert abs(run.summary["energy_balance"]["relative_error"]) < 5e-3


def test_shortfall_makes_a_run_not_comparable(paper_conv):
    from hewl.compare import PUMP_TOLERANCE_PCT, machine_metrics

    run = paper_conv
    m = machine_metrics(run.columns, run.summary["fuel_g"])
    assert m["pump_shortfall_pct"] == pytest.approx(run.summary["pump_shortfall_pct"],
                                                    rel=1e-6)
    assert m["pump_shortfall_pct"] > PUMP_TOLERANCE_PCT and not m["follows_cycle"]


def test_inching_opens_the_clutch_at_rest_and_saves_the_converter_at_stall(conv):
    """At rest in gear (the cycle's last 25 s) the driver holds the vehicle with the
    inching pedal: the clutch opens and the turbine runs with the engine instead of the
    converter churning at stall (idle stall: w_e²/K(0)² · w_e ≈ 11.6 kW)."""
    c = conv.columns
    rest = c["t"] > 66.0
    assert np.all(np.abs(c["v"][rest]) < 0.05)
    # open: the brake acting on the wheels through the slip tyre makes the pedal pulse
    # briefly as the vehicle settles (peaks of 0.076 in the first second, decaying)
    assert c["clutch"][rest].mean() < 0.01 and c["clutch"][rest].max() < 0.1
    P_conv = c["T_p"] * c["w_ice"] - c["T_t"] * c["w_tu"]
    w_idle = EngineMaps().idle_rpm * RPM
    stall = (w_idle / TC_K[0]) ** 2 * w_idle
    assert P_conv[rest].mean() < 0.05 * stall


def test_without_inching_the_clutch_stays_locked_and_the_brake_fights_the_converter(conv):
    off = simulate_conventional("realistic", overrides={"cv.inching": 0})
    eb_on, eb_off = conv.summary["energy_balance"], off.summary["energy_balance"]
    assert np.all(off.columns["clutch"] == 1.0)
    # a locked clutch slips only by T/(T_cl,max/w_ε): its loss is ~nothing
    assert eb_off["clutch_loss_J"] < 0.01 * eb_off["engine_shaft_J"]
    # the inching pedal removes most of what the brake and the converter waste
    assert eb_on["brake_J"] + eb_on["converter_loss_J"] + eb_on["clutch_loss_J"] < \
        0.6 * (eb_off["brake_J"] + eb_off["converter_loss_J"])
    assert off.summary["fuel_g"] > conv.summary["fuel_g"]
    assert off.summary["speed_max_error"] <= SPEED_TOLERANCE


def test_anti_stall_band_must_be_ordered():
    import pog

    with pytest.raises(pog.ParameterError, match="cv.w_as_hi"):
        simulate_conventional("realistic", overrides={"cv.w_as_hi": 100.0,
                                                      "cv.w_as_lo": 110.0})


# --- charge sustaining by repetition ---------------------------------------------------------

def test_repeated_cycle_is_the_cycle_again_and_again():
    from hewl.cycle import load_cycle

    for name in ("realistic", "paper"):
        c = load_cycle(name)
        r = c.repeated(3)
        assert r.duration == pytest.approx(3 * c.duration)
        t = np.linspace(0.0, c.duration, 1201)[:-1]
        for ch in c.breakpoints:
            assert np.all(np.diff(r.breakpoints[ch][0]) >= 0), ch
            for i in range(3):
                a = np.asarray(r.value(ch, t + i * c.duration), dtype=float)
                b = np.asarray(c.value(ch, t), dtype=float)
                assert np.allclose(a, b, rtol=0, atol=1e-6 * max(1.0, np.abs(b).max())), \
                    (name, ch, i)
    # channels that start late and end early, with different start and end values, are
    # held as in the cycle itself (a 1 ms ramp at each joint of a linear channel)
    from hewl.cycle import Cycle

    c = Cycle("late", {"v": (np.array([2.0, 5.0, 8.0]), np.array([1.0, 3.0, 2.0])),
                       "gear": (np.array([0.0, 4.0]), np.array([1.0, 2.0])),
                       "M": (np.array([0.0, 10.0]), np.array([14e3, 14e3]))})
    r = c.repeated(3)
    t = np.linspace(0.0, 10.0, 2001)[:-1]
    away = t > 2e-3  # clear of the 1 ms joint
    for ch in c.breakpoints:
        for i in range(3):
            a = np.asarray(r.value(ch, t + 10.0 * i), dtype=float)
            b = np.asarray(c.value(ch, t), dtype=float)
            assert np.allclose(a[away], b[away], atol=1e-9), (ch, i)


def test_rule_seven_starts_in_the_mode_the_initial_voltage_asks_for():
    from hewl.simulation import simulate_hewl
    from hewl.strategy import Strategy

    s = Strategy()
    assert [s.initial_mode(V) for V in (600.0, 650.0, 700.0, 735.0, 741.0)] == \
        ["MAX", "REQ", "OPT", "MIN", "FULL"]
    run = simulate_hewl("realistic", overrides={"V_s0": 741.0})
    assert run.summary["modes"][0][1] == "FULL"
    # the store full from the start, the engine gives no power: V_s falls
    assert run.summary["vs_final"] < 741.0


@pytest.mark.parametrize("name", ["loss_model", "cv.inching"])
def test_switches_take_zero_or_one_only(name, capsys):
    from hewl.cli import main

    assert main(["compare", "--set", f"{name}=0.5", "--out", "unused"]) == 2
    assert f"{name} is a switch: 0 or 1, not 0.5" in capsys.readouterr().err


def test_a_clamped_q_req_is_a_column_of_the_sensitivity_not_a_warning():
    """C_s = 100 F asks Delta_P = C_s (V_ref² − V_low²)/(2 Δ_T) = 68.5 kW on top of Q_opt:
    beyond Q_max, so Q_req is clamped; the sensitivity row says so, silently."""
    import warnings

    import hewl.compare as cmp

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        hm = cmp._hybrid_point(cmp._cycle_for("realistic"), {"st.C_s": 100.0})
    assert hm["q_req_clamped"] is True
    assert cmp._hybrid_point(cmp._cycle_for("realistic"), {"st.C_s": 50.0})["q_req_clamped"] \
        is False


def test_hewl_prints_a_warning_as_one_line(tmp_path, capsys):
    from hewl.cli import main

    assert main(["simulate", "--cycle", "realistic", "--set", "st.C_s=100",
                 "--out", str(tmp_path / "run"), "--no-figures"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["hewl: warning: Q_req for Delta_T = 30 s and C_s = 100 F (P_req = P_opt + "
                   "68.5 kW) lies outside [Q_min, Q_max]: clamped to the path's end, 1619 rpm"]
