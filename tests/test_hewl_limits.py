"""The HEWL's electric envelopes, its DC bus and its losses, checked on what a user gets:
``results.csv`` of every shipped cycle read back and held against every electric limit
of ``hewl.params`` (``lim.*``); the bus deviates, by the amount the summary reports; the
energy management plans inside EM2's envelope when that is the binding one, and inside
what the DC/DC can pass to a low store."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from hewl.buscap import cap_at_rest, capped_speed, path_power
from hewl.cycle import shipped_cycles
from hewl.limits import em_torque_limit, envelope_check, machine_envelope
from hewl.params import PARAMETERS, defaults
from hewl.simulation import simulate_hewl, strategy_from, write_outputs

from hewl_runs import LOW_V_S0, low_start_run, shipped_run

#: the torque actually given lags the (saturated) command by the current loop's τ_s while
#: the speed moves: a little slack on the envelope, far below any real excess
SLACK = 0.01
#: the bus deviation the DC/DC control holds on every shipped cycle (V; docs/hewl.md)
BUS_DEVIATION = 6.0


def _read(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    return {k: np.array([float(r[i]) if k != "mode" else 0.0 for r in rows[1:]])
            for i, k in enumerate(head)}


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """name → (run, results.csv read back) for every shipped cycle, default parameters."""
    out = {}
    for name in shipped_cycles():
        run = shipped_run(name)
        folder = tmp_path_factory.mktemp(name)
        write_outputs(run, folder, figures=False)
        out[name] = (run, _read(folder / "results.csv"))
    return out


def test_every_limit_has_a_source_and_the_envelope_is_torque_then_power():
    v = defaults()
    for k, p in PARAMETERS.items():
        if k.startswith("lim."):
            assert p.source and p.text and p.value > 0, k
    for em in ("em1", "em2"):
        T0, P, w_max = machine_envelope(v, em)
        w_b = P / T0
        below = np.linspace(0, 0.99 * w_b, 5)
        above = np.linspace(1.01 * w_b, w_max, 5)
        assert np.allclose(em_torque_limit(below, v, em), T0)
        assert np.allclose(em_torque_limit(above, v, em) * above, P)
        assert np.allclose(em_torque_limit(-above, v, em), em_torque_limit(above, v, em))
    # the inverter's current binds when it gives less torque than the machine
    w = np.array([10.0])
    tight = {**v, "lim.I_inv": 300.0}
    assert em_torque_limit(w, tight, "em2")[0] == pytest.approx(300.0 * v["em2.K_q"])


@pytest.mark.parametrize("name", sorted(shipped_cycles()))
def test_results_csv_stays_inside_every_electric_envelope(shipped, name):
    run, c = shipped[name]
    v = run.values
    for em in ("em1", "em2"):
        T0, P, w_max = machine_envelope(v, em)
        lim = em_torque_limit(c[f"w_{em}"], v, em)
        # what the machine gives leaves its envelope only by the current loop's lag
        assert np.all(np.abs(c[f"T_{em}"]) <= lim * (1 + SLACK)), em
        # EM2's command never leaves it; EM1's speed loop asks the service brake for what
        # EM1 cannot brake, so only its motoring side is EM1's envelope
        if em == "em2":
            assert np.all(np.abs(c["T_em2_des"]) <= lim * (1 + 1e-6))  # 9 digits
        else:
            motoring = c["T_em1_des"] * np.sign(c["w_em1"])
            assert np.all(motoring <= lim * (1 + 1e-6))
        assert np.all(np.abs(c[f"w_{em}"]) <= w_max), em
        assert np.all(c[f"I_{em}"] <= v["lim.I_inv"]), em
    assert np.all(np.abs(c["V_dc"] * c["I_L"]) <= v["lim.P_dcdc"] * (1 + SLACK))
    assert np.all(np.abs(c["I_s"]) <= min(v["lim.I_dcdc"], v["lim.I_s"]) * (1 + SLACK))
    # the store inside its window, below the bus (a boost converter), read from the file
    assert v["st.V_min"] < c["V_s"].min() and c["V_s"].max() < v["st.V_max"]
    assert np.all(c["V_s"] < c["V_dc"])
    # the summary's account of it is the same reading of the same columns
    check = run.summary["electric_limits"]
    assert check == envelope_check(run.columns, v)
    assert all(e["ratio"] <= 1 + SLACK for e in check.values()), check


def test_the_paper_cycle_asks_for_more_than_the_machines_give(shipped):
    """Without the envelopes EM2's command spikes to about −660 N m at the shuttle shifts:
    saturated, it sits at the envelope, and the story of rule (7) is unchanged."""
    run, c = shipped["paper"]
    v = run.values
    lim2 = em_torque_limit(c["w_em2"], v, "em2")
    at_limit = np.abs(c["T_em2_des"]) >= lim2 * (1 - 1e-6)
    assert at_limit.any()
    assert [m for _, m in run.summary["modes"]] == ["OPT", "REQ", "OPT"]


@pytest.mark.parametrize("name", sorted(shipped_cycles()))
def test_the_dc_bus_deviates_and_the_summary_says_by_how_much(shipped, name):
    run, c = shipped[name]
    dev = float(np.max(np.abs(c["V_dc"] - run.values["V_dc_ref"])))
    assert run.summary["dc_bus_deviation_V"] == pytest.approx(dev, rel=1e-6, abs=1e-6)
    # measured control with a real current loop: not held exactly, but within a few volts,
    # also where the machines ask more than the DC/DC gives (short_loading at 43 s sagged
    # 48 V, below the store, before the bus budget); EM1's undervoltage derating not needed
    assert 0.5 < dev < BUS_DEVIATION, name
    assert c["V_dc"].min() > run.values["lim.V_dc_derate"], name


def test_losses_are_on_by_default_and_booked(shipped):
    run, _ = shipped["realistic"]
    assert run.values["loss_model"] == 1.0
    diss = run.result.energy_balance.dissipated
    assert diss["st.DCDC_loss"] > 0
    assert abs(run.summary["energy_balance_error"]) < 5e-3


def test_the_ice_set_point_stays_inside_what_em2_can_hold():
    """With a smaller EM2 (250 N m), Q_req's torque would need more than EM2 holds at
    steady state (eq. (5): T_s = r_s T_c/(2 r_c)): the set point is cut to the envelope."""
    v = defaults()
    run = simulate_hewl("paper", overrides={"lim.T_em2": 250.0})
    c = run.columns
    k = 2 * v["pg.r_c"] / v["pg.r_s"] * v["lim.margin"]
    lim2 = em_torque_limit(c["w_em2"], run.values, "em2")
    path = run.strategy.engine.path_torque(c["w_ice_des"])
    assert np.all(c["T_ice_des"] <= k * lim2 + 1e-6)
    assert np.any(c["T_ice_des"] < path - 1.0)          # it was cut somewhere
    assert np.all(np.abs(c["T_em2_des"]) <= lim2 * (1 + 1e-6))
    assert math.isfinite(run.summary["fuel_g"])


def test_a_low_store_caps_rule_sevens_set_point_to_what_the_bus_absorbs():
    """Started at 400 V rule (7) is in MAX, and Q_max's 181 kW from EM2 is more than the
    DC/DC passes to the store there (400 A × 400 V = 160 kW, plus the pumps): the set
    point is capped on the path to what the bus absorbs, from the start, and the converter
    stays inside its current limit (before the cap: 1.142 of I_dcdc, from the start)."""
    run = low_start_run("realistic")
    c, v = run.columns, run.values
    assert run.summary["modes"][0][1] == "MAX"
    i_lim = min(v["lim.I_dcdc"], v["lim.I_s"])
    assert np.all(np.abs(c["I_s"]) <= i_lim * (1 + SLACK))
    assert np.all(np.abs(c["V_dc"] * c["I_L"]) <= v["lim.P_dcdc"] * (1 + SLACK))
    assert all(e["ratio"] <= 1 + SLACK for e in run.summary["electric_limits"].values())
    # the cap is what held it: MAX's speed is cut at the start, by the converter's current
    # at the store's voltage, and the report says for how long
    q_max = run.strategy.Q_max.w
    assert c["w_ice_cap"][0] < q_max - 5.0 and c["w_ice_des"][0] <= c["w_ice_cap"][0] + 1e-9
    assert run.summary["feasibility"]["ice_at_bus_cap_s"] > 1.0
    assert c["V_s"][0] == pytest.approx(LOW_V_S0)


def test_a_low_store_holds_the_machine_and_the_bus_at_a_standstill():
    """Started at 400 V the engine's ~161 kW go through EM2 to a bus the converter can
    barely empty, and the planetary's ring reaction pushes the vehicle: while the driver
    asks a standstill, EM1's holding torque near zero speed (``lim.w_hold_em1``, whatever
    the bus budget) holds it.
    Before, EM1's generating limit was 0 with the budget at 0, the brake faded to nothing
    at zero speed, the vehicle crept at up to 0.09 m/s (EM1 at 33 rad/s), and EM1, EM2 and
    the budget cycled at ~16 Hz: the bus 15.6 V off at 0.19 s."""
    run = low_start_run("realistic")
    c, v = run.columns, run.values
    # after the first 50 ms (the controllers' start from rest) and until v_des rises
    stand = (c["v_des"] == 0.0) & (c["t"] > 0.05)
    assert stand.sum() > 50
    assert float(np.max(np.abs(c["v"][stand]))) < 0.02
    assert float(np.max(np.abs(c["w_em1"][stand]))) < v["lim.w_hold_em1"] / 4
    assert float(np.max(np.abs(c["V_dc"][stand] - v["V_dc_ref"]))) < BUS_DEVIATION


@pytest.mark.xfail(strict=True, reason="open: from a low store the bus is 11.9 V off in "
                   "the first 10 ms (the controllers' start from rest) and 7.9 V at 21 s, "
                   "where EM1 starts regenerating ~180 kW in 40 ms with no limit binding "
                   "(the voltage loop's answer to the step); docs/hewl.md")
def test_a_low_store_holds_the_bus_as_the_shipped_cycles_do():
    run = low_start_run("realistic")
    c, v = run.columns, run.values
    assert float(np.max(np.abs(c["V_dc"] - v["V_dc_ref"]))) < BUS_DEVIATION


def test_on_the_paper_cycle_the_cap_binds_only_while_em1_brakes(shipped):
    """On the paper cycle the DC/DC takes all EM2 makes, except while EM1 sends the
    braking energy to the bus too: then the engine's set point gives way, and rule (7)'s
    story is unchanged."""
    run, c = shipped["paper"]
    assert [m for _, m in run.summary["modes"]] == ["OPT", "REQ", "OPT"]
    top = run.strategy.Q_max.w
    at = (c["w_ice_cap"] < top * (1 - 2e-3)) & (c["w_ice_des"] >= c["w_ice_cap"] * (1 - 2e-3))
    assert float(np.sum(at)) * 0.01 == pytest.approx(
        run.summary["feasibility"]["ice_at_bus_cap_s"], abs=0.05)
    # EM1 regenerates there (its power K_q I_q w, W): it is the bus's other source
    assert np.all(c["T_em1"][at] * c["w_em1"][at] < -50e3)


def test_the_bus_cap_is_the_inverse_of_the_paths_electric_power():
    """``w_cap = P_g⁻¹(P_cap)`` on the minimum-consumption path: EM2 makes less than the
    engine gives (its losses), more along the path; a cap above ``P_g(Q_max)`` cuts
    nothing; at 400 V the converter's 400 A (160 kW) cuts ``Q_max``."""
    v = defaults()
    s = strategy_from(v)
    w, T, P = path_power(v, s)
    assert np.all(np.diff(P) > 0)
    assert np.all(P[T > 0] < (T * w)[T > 0])
    for share in (0.3, 0.6, 0.9):
        wc = capped_speed(s.Q_max.w, share * P[-1], w, P)
        assert np.interp(wc, w, P) == pytest.approx(share * P[-1], rel=0.02)
    assert capped_speed(s.Q_opt.w, 2 * P[-1], w, P) == s.Q_opt.w
    P0 = cap_at_rest({**v, "V_s0": LOW_V_S0})
    assert P0 == pytest.approx(min(v["lim.I_dcdc"], v["lim.I_s"]) * LOW_V_S0)
    assert capped_speed(s.Q_max.w, P0, w, P) < s.Q_max.w - 5.0
