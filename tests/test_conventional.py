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
    for k in ("converter_loss_J", "gearbox_loss_J", "brake_J", "driveline_friction_J",
              "engine_losses_J"):
        assert eb[k] >= 0, k
    c = conv.columns
    assert np.all(c["T_p"] * c["w_ice"] - c["T_t"] * c["w_tb"] >= -1e-6)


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
    for f in ("comparison.md", "operating_points.png", "cumulative_fuel.png",
              "energy_flow.png"):
        assert (out / f).stat().st_size > 0
