"""The HEWL on the default (paper) work cycle: what the paper shows, checked on the run."""

from __future__ import annotations

import csv
import json
import pathlib
import shutil

import numpy as np
import pytest

from hewl.cli import main
from hewl.postprocess import COLUMNS
from hewl.simulation import simulate_hewl


@pytest.fixture(scope="module")
def elastic(hewl_run):
    # the session's run (default compile cache); a cold build of the elastic model is
    # test_a_cold_build_runs_as_the_cached_one, in the slow tier
    return hewl_run("paper", "elastic")


@pytest.fixture(scope="module")
def elastic_cache(elastic, tmp_path_factory):
    """A compile cache of this module's own, where the paper run's compiled code is: a
    copy of the default cache after that run (which other processes may write into while
    the tests run)."""
    from pog.compile.cache import cache_dir

    folder = tmp_path_factory.mktemp("cache")
    for p in cache_dir().iterdir():
        if p.is_file():  # the entries, and the lock files loading a library makes
            shutil.copy2(p, folder / p.name)
    return str(folder)


@pytest.fixture(scope="module")
def rigid(hewl_run):
    # the user's cache and the session's run, shared with the other tests (the elastic run
    # covers a cold build)
    return hewl_run("paper", "rigid")


def test_vehicle_follows_the_desired_speed(elastic):
    s = elastic.summary
    assert s["speed_rms_error"] < 0.1
    assert s["speed_max_error"] < 0.5          # reported; the largest error is at shifts


def test_dc_bus_is_held_at_750_V(elastic):
    assert elastic.summary["vdc_max_deviation"] < 0.01 * 750


def test_paper_sequence_of_operating_points(elastic):
    modes = [m for _, m in elastic.summary["modes"]]
    assert modes == ["OPT", "REQ", "OPT"]
    s = elastic.strategy
    assert s.V_min < elastic.summary["vs_min"] and elastic.summary["vs_max"] < s.V_up


def test_ice_on_the_minimum_consumption_path_at_steady_state(elastic):
    """Within 2 % wherever EM2 can hold it: at the shuttle shifts EM2's command sits at its
    envelope (hewl.limits) for a sample or two, and the ICE leaves the path for as long."""
    from hewl.limits import em_torque_limit
    from hewl.postprocess import STEADY_AFTER_S

    c = elastic.columns
    t, mode = c["t"], c["mode"]
    entered = np.maximum.accumulate(np.where(np.r_[True, mode[1:] != mode[:-1]], t, -np.inf))
    steady = t - entered >= STEADY_AFTER_S
    path = elastic.strategy.engine.path_torque(c["w_ice"])
    off = np.abs(c["T_ice"] - path) > 0.02 * path
    at_limit = np.abs(c["T_em2_des"]) >= em_torque_limit(c["w_em2"], elastic.values,
                                                         "em2") * (1 - 1e-6)
    # the ICE's speed loop takes a few tens of milliseconds to come back
    near = np.convolve(at_limit, np.ones(7), mode="same") > 0
    assert steady.any() and not np.any(off & steady & ~near)
    assert elastic.summary["ice_path_rms_deviation"] < 0.01 * path.max()


def test_whole_vehicle_energy_balance_closes(elastic):
    eb = elastic.summary["energy_balance"]
    assert abs(eb["relative_error"]) < 5e-3
    # and every term is there: fuel in, engine losses, storage, dissipation, pumps, load
    assert eb["fuel_J"] > eb["engine_shaft_J"] > 0
    assert eb["pumps_J"] > 0 and eb["dissipated_J"] > 0


def test_elastic_and_rigid_drivelines_agree(elastic, rigid):
    dv = elastic.columns["v"] - rigid.columns["v"]
    assert np.sqrt(np.mean(dv**2)) < 0.02
    f1, f2 = elastic.summary["fuel_g"], rigid.summary["fuel_g"]
    assert abs(f1 - f2) / f1 < 5e-3
    assert rigid.summary["states"] != elastic.summary["states"]


def test_eq_5_holds_at_steady_state(elastic):
    """At rest after the cycle (speeds constant): T_c + (2 r_c/r_s) T_s = 0 and
    −(r_r1/r_s) T_s + T_r + (r_a2 r_r2/(r_a1 r_m)) T_m = 0, up to the bearing frictions."""
    from hewl.plant import apply_loss_model

    c = elastic.columns
    v = elastic.values
    late = c["t"] > 80.0
    Tc, Ts, Tm, Tr = (c[k][late] for k in ("T_ice", "T_em2", "T_em1", "T_r"))
    # the torque on the sun is EM2's less its rotor's friction (the loss model's, by default)
    b_M = apply_loss_model(v)["em2.b_M"] if v["loss_model"] else v["em2.b_M"]
    Ts = Ts - b_M * c["w_em2"][late]
    rc, rs, rr1 = v["pg.r_c"], v["pg.r_s"], v["pg.r_r1"]
    k = v["pg.r_a2"] * v["pg.r_r2"] / (v["pg.r_a1"] * v["pg.r_m"])
    first = Tc + 2 * rc / rs * Ts
    second = -rr1 / rs * Ts + Tr + k * Tm
    assert np.max(np.abs(first)) < 0.02 * np.max(np.abs(Tc))
    assert np.max(np.abs(second)) < 0.02 * np.max(np.abs(rr1 / rs * Ts))


def test_cli_writes_results_summary_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["simulate", "--out", str(out), "--model", "rigid", "--set", "Delta_T=25"])
    assert code == 0
    with open(out / "results.csv") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == COLUMNS
    t = np.array([float(r[0]) for r in rows[1:]])
    assert np.all(np.diff(t) <= 0.01 + 1e-9) and t[-1] == pytest.approx(89.0)
    assert {r[COLUMNS.index("mode")] for r in rows[1:]} <= {"OPT", "REQ", "MAX", "MIN"}
    summary = json.loads((out / "summary.json").read_text())
    for key in ("duration_s", "fuel_g", "energy_balance_error", "speed_rms_error",
                "speed_max_error", "vdc_max_deviation", "vs_min", "vs_max", "modes",
                "ice_path_rms_deviation", "wall_time_s", "states"):
        assert key in summary
    for fig in ("fig7.png", "fig8.png", "fig9.png", "fig10.png"):
        assert (out / fig).stat().st_size > 20_000
    assert "fuel" in capsys.readouterr().out
    # a second run does not overwrite the first (on a 4 s cycle: which run it is does not
    # matter here)
    short = tmp_path / "short.csv"
    short.write_text(SHORT_CYCLE, encoding="utf-8")
    assert main(["simulate", "--out", str(out), "--no-figures", "--model", "rigid",
                 "--cycle", str(short)]) == 0
    assert (tmp_path / "run-2" / "results.csv").exists()


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--set", "st.C_x=3"], "unknown parameter 'st.C_x'"),
    (["simulate", "--set", "st.C_s=-3"], "outside"),
    (["simulate", "--set", "Delta_T"], "NAME=VALUE"),
    (["simulate", "--cycle", "nowhere.csv"], "nowhere.csv"),
    (["equations", "planetary", "--set", "r_c=7.5 cm"], "inconsistent geometry"),
])
def test_cli_errors_are_one_line(argv, words, capsys, tmp_path):
    assert main(argv + (["--out", str(tmp_path / "o")] if argv[0] == "simulate" else [])) == 2
    err = capsys.readouterr().err
    assert err.startswith("hewl: error:") and words in err and err.count("\n") == 1


def test_cli_cycle_file_errors_name_file_line_column(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t [s],v [km/h]\n0,0\n1,abc\n")
    assert main(["simulate", "--cycle", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert f"{bad}:3:2" in capsys.readouterr().err


def _entries(folder):
    return {p.name: p.stat().st_mtime_ns for p in pathlib.Path(folder).iterdir()}


SHORT_CYCLE = """t [s],v [km/h],gear,F_dig [kN],P_pp [kW],M [kg]
0,0,+1,0,83,14400
0.5,2,,,,
1.5,4,,,95,
2.5,4,+2,20,,15400
4,0,,0,83,
"""


def test_numbers_and_cycles_are_run_time_data(elastic, elastic_cache, tmp_path):
    """A new st.C_s and Delta_T (the strategy's set points move), new thresholds, a new
    gear ratio and a cycle file never seen before run on the compiled code of the paper
    run: no new object in the compile cache (only structure compiles)."""
    from hewl.study import run_case
    from hewl.params import defaults

    before = _entries(elastic_cache)
    cycle = tmp_path / "short.csv"
    cycle.write_text(SHORT_CYCLE, encoding="utf-8")
    # (r_1f = 5 would put the cycle's 4 km/h in F1 at EM1's maximum speed, 6500 rpm, and
    # the upshift to F2 then asks EM1 for more than its envelope: the speed overshoots)
    run = simulate_hewl(str(cycle), kind="elastic", cache_dir=elastic_cache,
                        overrides={"st.C_s": 70.0, "Delta_T": 20.0, "V_s_low": 660.0,
                                   "r_1f": 3.5})
    assert run.summary["duration_s"] == pytest.approx(4.0)
    # the new cycle is followed: the speed of the table, the second gear's step of the mass
    v = run.columns["v"]
    assert np.max(v) == pytest.approx(4 / 3.6, abs=0.05)
    # the 1 t step of the mass at 2.5 s, at about 4 km/h, adds ½ ΔM v² to the store with no
    # power flowing: booked, so the whole-vehicle balance closes
    v_step = float(np.interp(2.5, run.columns["t"], v))
    booked = run.summary["energy_balance"]["at_events_J"]
    assert booked == pytest.approx(0.5 * 1000.0 * v_step**2, rel=0.02)
    assert abs(run.summary["energy_balance_error"]) < 1e-6
    for C_s, dT in ((40.0, 30.0), (70.0, 15.0)):
        values = defaults()
        values.update({"st.C_s": C_s, "Delta_T": dT})
        s = run_case(values, cycle=str(cycle), kind="elastic", cache_dir=elastic_cache)
        assert np.isfinite(s["fuel_g"]) and s["fuel_g"] > 0
    assert _entries(elastic_cache) == before


@pytest.mark.slow
def test_a_cold_build_runs_as_the_cached_one(elastic, tmp_path):
    """The elastic model built into an empty cache (derivation, generated code, C library:
    minutes) runs as the cached one the default tier uses. A cold build of the rigid model
    stays in the default tier (tests/test_cache.py, the run on an unusable cache)."""
    cold = simulate_hewl("paper", kind="elastic", cache_dir=str(tmp_path / "cache"))
    assert any((tmp_path / "cache").iterdir())
    assert cold.summary["fuel_g"] == pytest.approx(elastic.summary["fuel_g"], rel=1e-9)
    assert [m for _, m in cold.summary["modes"]] == ["OPT", "REQ", "OPT"]
    np.testing.assert_allclose(cold.columns["v"], elastic.columns["v"], rtol=1e-9, atol=1e-12)
