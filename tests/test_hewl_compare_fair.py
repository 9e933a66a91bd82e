"""The like-for-like comparison of hewl compare (hewl.fair): the charge-sustaining search
on synthetic residuals (a continuous one, one that jumps across zero, one of one sign), and
on the default machine (limits and losses on) on a short cycle: the store left where it
was found, the measured fuel/stored-energy slope, the conventional machine's work-speed
band, the savings' range, the same losses and the same measure of cycle following in both
machines."""

import pytest

import hewl.fair as fair
from hewl.cycle import loads_cycle
from hewl.fair import (METHODS, V_TOLERANCE, charge_sustaining, following_note,
                       savings_range)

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

C_S = 50.0


def _fake(end_of, fuel_of=None):
    """A stand-in for one hybrid run: the end voltage ``end_of(V_s0)`` and a fuel that
    grows with the stored energy (50 g/MJ) about 300 g, or ``fuel_of(V_s0, ΔE)``."""
    def run(cyc, kind, overrides, V0, reuse=None, strategy="rule7", s=None):
        V_end = float(end_of(V0))
        dE = 0.5 * C_S * (V_end**2 - V0**2)
        m = fuel_of(V0, dE) if fuel_of else 300.0 + 50e-6 * dE
        return {"V_s0": V0, "V_s_end": V_end, "residual_V": V_end - V0, "fuel_g": m,
                "delta_E_sc_J": dE, "modes": ["OPT"], "assumed_g_per_MJ": 53.3,
                "following": {"speed_unmet_s": 0.0, "pump_unmet_kJ": 0.0,
                              "pump_unmet_pct": 0.0, "distance_pct": 0.0,
                              "wheel_slip_s": 0.0}}
    return run


def test_a_continuous_residual_closes_on_a_zero(monkeypatch):
    # the store relaxes towards 720 V: every start ends nearer 720 V
    monkeypatch.setattr(fair, "_run", _fake(lambda V: 720.0 + 0.3 * (V - 720.0)))
    cs = charge_sustaining(None)
    assert cs["method"] == "zero" and cs["converged"]
    assert abs(cs["residual_V"]) <= V_TOLERANCE and cs["V_s0"] == pytest.approx(720, abs=1)
    assert cs["residual_kJ"] == pytest.approx(0.5 * C_S * (cs["V_s_end"] ** 2 -
                                                           cs["V_s0"] ** 2) / 1e3)
    assert cs["residual_g"] == pytest.approx(cs["residual_kJ"] * 50e-3, rel=1e-6)
    assert cs["slope_g_per_MJ"] == pytest.approx(50.0)


def test_a_residual_that_jumps_across_zero_is_interpolated_in_the_stored_energy(monkeypatch):
    """Rule (7)'s latch: below 716.4 V the run ends at 736.8 V (it reaches another mode),
    above at 714.9 V; no start ends where it started. The fuel is the mix of the two
    bracketing runs whose stored energies cancel."""
    def end(V):
        return 736.8 if V < 716.4 else 714.9

    def fuel(V, dE):  # the two branches burn differently, both 50 g/MJ in ΔE
        return (400.0 if V < 716.4 else 360.0) + 50e-6 * dE - 0.1 * (V - 716.4)

    monkeypatch.setattr(fair, "_run", _fake(end, fuel))
    cs = charge_sustaining(None)
    assert cs["method"] == "interpolated" and cs["converged"] and cs["jump_detected"]
    a, b = cs["bracket"]
    assert a["delta_E_sc_J"] > 0 > b["delta_E_sc_J"]
    assert b["V_s0"] - a["V_s0"] <= fair.JUMP_WIDTH_V
    assert a["V_s0"] < 716.4 <= b["V_s0"]
    w = -a["delta_E_sc_J"] / (b["delta_E_sc_J"] - a["delta_E_sc_J"])
    assert cs["fuel_g"] == pytest.approx(a["fuel_g"] + w * (b["fuel_g"] - a["fuel_g"]))
    assert min(a["fuel_g"], b["fuel_g"]) < cs["fuel_g"] < max(a["fuel_g"], b["fuel_g"])
    assert cs["residual_kJ"] == 0.0 and len(cs["runs"]) <= 14


def test_no_sign_change_in_the_window_falls_back_to_the_slope(monkeypatch):
    # every start charges the store by 10 V: no start voltage sustains the charge
    monkeypatch.setattr(fair, "_run", _fake(lambda V: V + 10.0))
    cs = charge_sustaining(None)
    assert cs["method"] == "slope" and not cs["converged"]
    # on the runs' line the fuel at ΔE = 0 is the 300 g of the stand-in
    assert cs["fuel_g"] == pytest.approx(300.0)
    assert cs["residual_kJ"] > 0 and cs["residual_g"] == pytest.approx(
        cs["residual_kJ"] * 50e-3, rel=1e-6)


def _jump(V):
    """Rule (7)'s latch of the test above: the end voltage of a start ``V`` (V)."""
    return 736.8 if V < 716.4 else 714.9


@pytest.mark.parametrize("strategy", ["rule7", "ecms", "aecms"])
def test_the_search_reuses_only_a_loop_of_the_same_structure(monkeypatch, strategy):
    """The runs of one search share compiled loops by what the loop depends on: rule (7)'s
    by its initial mode (its state machine starts there), the (A-)ECMS's one loop for every
    start (its start is the initial state). A stand-in simulate_hewl builds a "loop" that
    records its structure and refuses one built for another; the factor the first run
    resolves is the one every later run takes; a given run of another strategy is not
    reused."""
    from types import SimpleNamespace

    from hewl.params import defaults
    from hewl.simulation import strategy_from

    built, factors = [], []

    def structure(strategy_, V0):
        if strategy_ == "rule7":
            return ("rule7", strategy_from(defaults()).initial_mode(V0))
        return (strategy_,)

    def simulate(cyc, *, kind, overrides, compiled, strategy, s):
        V0 = overrides["V_s0"]
        if compiled is None:
            compiled = SimpleNamespace(structure=structure(strategy, V0))
            built.append(compiled.structure)
        assert compiled.structure == structure(strategy, V0), "a wrong loop was reused"
        factors.append(s)
        em = {} if strategy == "rule7" else {"energy_management": {
            "strategy": strategy, "s0_g_per_kWh": 190.0 if s is None else s * 3.6e6}}
        return SimpleNamespace(compiled=compiled, columns={"V_s": [V0, _jump(V0)]},
                               values={"st.C_s": C_S, "V_s0": V0},
                               summary={"fuel_g": 300.0, "modes": [[0.0, "OPT"]], **em})

    monkeypatch.setattr(fair, "simulate_hewl", simulate)
    monkeypatch.setattr(fair, "cycle_following", lambda c, v: {"speed_unmet_s": 0.0})
    monkeypatch.setattr(fair, "_assumed_slope", lambda run: 53.3)
    # a rule (7) run from 700 V handed over, as hewl compare does
    given = simulate(None, kind="elastic", overrides={"V_s0": 700.0}, compiled=None,
                     strategy="rule7", s=None)
    built.clear(), factors.clear()
    cs = charge_sustaining(None, run=given, strategy=strategy)
    starts = [r["V_s0"] for r in cs["runs"]]
    assert cs["strategy"] == strategy and cs["method"] == "interpolated"
    if strategy == "rule7":
        # the runs start in OPT (700 V: the loop handed over) and in MIN (above 730 V)
        assert any(V > 730.0 for V in starts) and built == [("rule7", "MIN")]
        assert cs["s_g_per_J"] is None and set(factors) == {None}
    else:
        assert built == [(strategy,)]
        assert factors[0] is None and set(factors[1:]) == {190.0 / 3.6e6}
        assert cs["s_g_per_J"] == pytest.approx(190.0 / 3.6e6)


def test_a_machine_that_fails_where_the_other_follows_is_named():
    ok = {"speed_unmet_s": 2.0, "pump_unmet_kJ": 0.0, "pump_unmet_pct": 0.0,
          "wheel_slip_s": 2.0}
    short = {**ok, "pump_unmet_kJ": 400.0, "pump_unmet_pct": 11.8}
    notes = following_note(ok, {"1500": short, "2000": ok})
    assert len(notes) == 1 and notes[0].startswith("the conventional machine")
    assert "11.8 % of the pump work at 1500 rpm" in notes[0] and "2000" not in notes[0]
    assert following_note(ok, {"1800": ok}) == []
    assert "the hybrid" in following_note({**ok, "speed_unmet_s": 9.0}, {"1800": ok})[0]


# --- the default machine on a short cycle -------------------------------------------------

@pytest.fixture(scope="module")
def comparison():
    """One comparison of the short cycle on the default machine (limits and losses on),
    without the repetitions and the other electric path: its like-for-like part."""
    from hewl.compare import compare_cycle

    cyc = loads_cycle(SHORT, source="short.csv", name="short", empty_mass=14.4e3)
    e, hyb, conv = compare_cycle(cyc, losses=False, repeated=False)
    assert hyb.values["loss_model"] == 1.0 and hyb.values["mech_losses"] == 1.0
    return e, hyb, conv


@pytest.fixture(scope="module")
def entry(comparison):
    return comparison[0]


def test_the_store_ends_where_it_started(entry):
    cs = entry["charge_sustaining"]
    assert cs["method"] in METHODS and cs["converged"]
    # the default start (700 V) does not sustain the charge here: the search moved
    assert abs(cs["runs"][0]["residual_V"]) > V_TOLERANCE and len(cs["runs"]) >= 2
    if cs["method"] == "zero":
        assert abs(cs["V_s_end"] - cs["V_s0"]) <= V_TOLERANCE
    else:
        a, b = cs["bracket"]
        assert a["delta_E_sc_J"] * b["delta_E_sc_J"] < 0
    # the residual stored energy is worth under a gram of fuel
    assert abs(cs["residual_g"]) < 1.0


def test_the_measured_slope_is_that_of_an_engine(entry):
    """More stored energy costs more fuel: the slope of the runs' (ΔE_sc, m_f) lies near
    the engine's 1/(η LHV) at its best points (192-250 g/kWh: 53-70 g/MJ), and the fuel
    corrected by it to ΔE_sc = 0 is near the charge-sustaining fuel."""
    cs = entry["charge_sustaining"]
    assert 35.0 < cs["slope_g_per_MJ"] < 90.0
    assert cs["assumed_g_per_MJ"] == pytest.approx(192.0 / 3.6, rel=0.01)
    assert cs["fuel_slope_corrected_g"] == pytest.approx(cs["fuel_g"], rel=0.1)


def test_the_conventional_band_and_the_savings_range(entry):
    band = entry["work_speed_band"]
    assert list(band) == ["1500", "1800", "2000"]
    # the engine governed faster burns more for the same work
    assert band["1500"]["fuel_g"] < band["1800"]["fuel_g"] < band["2000"]["fuel_g"]
    assert band["1800"]["fuel_g"] == entry["conventional"]["fuel_g"]
    sv = entry["savings_fair"]
    assert sv == savings_range(entry["charge_sustaining"]["fuel_g"],
                               {k: b["fuel_g"] for k, b in band.items()})
    assert sv["low"] == pytest.approx(sv["each"]["1500"])
    assert sv["high"] == pytest.approx(sv["each"]["2000"])


def test_both_machines_have_the_same_losses(entry):
    sym = entry["loss_symmetry"]
    assert sym["same"]
    assert sym["eta_gb"] == (0.92, 0.92) and sym["fuel_cut"] == (1.0, 1.0)
    assert sym["J_engine"] == (2.5, 2.5)
    assert sym["eta_pd"] == (0.90, 0.97)      # electric and geared drives, by design


def test_cycle_following_is_measured_alike_and_reported(entry):
    from hewl.compare import like_for_like_md, table_md

    fol = entry["following"]
    assert set(fol["conventional"]) == {"1500", "1800", "2000"}
    for f in [fol["hybrid"], *fol["conventional"].values()]:
        assert set(f) == {"speed_unmet_s", "pump_unmet_kJ", "pump_unmet_pct", "distance_pct",
                          "wheel_slip_s"}
        assert abs(f["distance_pct"]) < 10
        assert f["speed_unmet_s"] >= 0 and f["pump_unmet_pct"] >= 0
    assert fol["notes"] == following_note(fol["hybrid"], fol["conventional"])
    result = {"cycles": {"short": entry}}
    from hewl.compare import like_for_like_summary

    result["like_for_like"] = {"short": like_for_like_summary(entry)}
    md = table_md(result)
    cs = entry["charge_sustaining"]
    assert f"like for like ({cs['method']})" in md and "Cycle following" in md
    assert like_for_like_md(result) in md
    sv = entry["savings_fair"]
    assert f"**{sv['low']:.1f} … {sv['high']:.1f}**" in like_for_like_md(result)


def test_the_comparison_files_carry_the_like_for_like_part(comparison, tmp_path):
    import json

    from hewl.compare import like_for_like_summary, write_comparison

    e, hyb, conv = comparison
    result = {"cycles": {"short": e}, "like_for_like": {"short": like_for_like_summary(e)}}
    # (the figures: tests/test_conventional.py's whole comparison, slow tier)
    files = write_comparison(result, {"short": (hyb, conv)}, tmp_path, figures=False)
    assert {f.name for f in files} == {"comparison.json", "comparison.md"}
    d = json.loads((tmp_path / "comparison.json").read_text())
    lfl = d["like_for_like"]["short"]
    assert lfl["hybrid_g"] == e["charge_sustaining"]["fuel_g"]
    assert lfl["savings_low_pct"] == e["savings_fair"]["low"] and lfl["losses_same"]
    assert "## Like for like" in (tmp_path / "comparison.md").read_text()


def test_a_reused_compiled_loop_gives_the_fresh_runs_answer(comparison):
    """The search's runs share a compiled loop per initial mode, the band's one loop for
    every work speed: each gives what a run built from scratch gives."""
    import numpy as np

    from hewl.conventional import simulate_conventional
    from hewl.engine import RPM
    from hewl.simulation import simulate_hewl

    e, hyb, conv = comparison
    cyc = hyb.cycle
    # a start in MIN (above V_s,up) on the loop compiled from the same mode's start
    first = simulate_hewl(cyc, overrides={"V_s0": 735.0})
    again = simulate_hewl(cyc, overrides={"V_s0": 738.0}, compiled=first.compiled)
    fresh = simulate_hewl(cyc, overrides={"V_s0": 738.0})
    assert again.summary["fuel_g"] == pytest.approx(fresh.summary["fuel_g"], rel=1e-9)
    assert np.allclose(again.columns["V_s"], fresh.columns["V_s"], rtol=0, atol=1e-6)
    # the conventional machine at 1500 rpm, fresh, against the band's (on 1800's loop)
    low = simulate_conventional(cyc, overrides={"cv.w_work": 1500 * RPM})
    assert e["work_speed_band"]["1500"]["fuel_g"] == pytest.approx(low.summary["fuel_g"],
                                                                   rel=1e-9)
    assert low.summary["fuel_g"] < conv.summary["fuel_g"]
