"""Dynamic programming and the quasi-static ECMS (hewl.optimal), and ``hewl optimize``."""

import json
import types

import numpy as np
import pytest

import pog
from hewl.cycle import load_cycle
from hewl.engine import EngineMaps
from hewl.optimal import EngineGrid, dynamic_programming, ecms, tune_ecms
from hewl.quasistatic import QuasiStaticModel

from clirun import call
from hewl.cli import main

A_FUEL, B_FUEL = 5e-5, 1e-10  # fuel rate a P + b P² (g/s, P in W)


class StoreProblem:
    """A lossless store fed by a source of power ``P`` against demands ``D_k`` (W), fuel
    ``a P + b P²``: the interface of :class:`hewl.quasistatic.QuasiStaticModel` that the DP
    uses, on a problem whose optimum is known in closed form."""

    def __init__(self, demands, *, dt=1.0, window=(None, None)):
        self.demand = types.SimpleNamespace(t=np.arange(len(demands)) * dt, dt=dt)
        self.D = np.asarray(demands, dtype=float)
        self.values = {"V_s0": 700.0, "V_dc_ref": 750.0}
        self.C_s = 50.0
        self.engine = EngineMaps()
        self.cycle = types.SimpleNamespace(name="store")
        self.losses = False
        self.limits = {}
        self.window = window

    def evaluate_all(self, w, T):
        P = (np.asarray(w) * np.asarray(T))[None, :] + 0 * self.D[:, None]
        z = np.zeros_like(P)
        return {"fuel": A_FUEL * P + B_FUEL * P**2, "P_bus": self.D[:, None] - P,
                "feasible": np.ones(P.shape, dtype=bool), "T_em2": z, "T_em1": z,
                "w_em2": z, "w_em1": z, "P_em2": z, "P_em1": z}

    def supercap(self, E, P_bus):
        E, P_bus = np.broadcast_arrays(E, P_bus)
        return -P_bus, P_bus / 700.0, np.ones(P_bus.shape, dtype=bool)

    def energy_window(self):
        return self.window

    def limits_report(self):
        return {"applied": {}, "not_applied": {}}


def _power_controls(P_max=40e3, step=250.0):
    P = np.arange(0.0, P_max + step / 2, step)
    return EngineGrid(np.ones_like(P), P, np.zeros(P.shape, dtype=bool))


def test_dp_matches_the_linear_quadratic_optimum():
    """N steps of ``Δt`` against demands ``D_k``, fuel ``Σ (a P_k + b P_k²) Δt``, the store
    ending where it started: ``Σ P_k = Σ D_k``. The Lagrangian ``a + 2 b P_k = λ`` makes
    every ``P_k`` equal to the mean demand ``P̄`` (the store's bounds not reached), so the
    minimum fuel is ``N Δt (a P̄ + b P̄²)`` and the co-state is ``λ = a + 2 b P̄`` (g/J) at
    every step. With D = 30, 10, 25, 5, 20, 30 kW: P̄ = 20 kW, fuel 6.24 g,
    λ = 5.4e-5 g/J."""
    D = [30e3, 10e3, 25e3, 5e3, 20e3, 30e3]
    prob = StoreProblem(D)
    E0 = 0.5 * 50 * 700.0**2
    # the grid's step (250 J) is the controls' (250 W over 1 s): every control lands on a node
    res = dynamic_programming(prob, n_E=401, controls=_power_controls(),
                              E_range=(E0 - 50e3, E0 + 50e3))
    Pbar = np.mean(D)
    assert res.fuel_g == pytest.approx(len(D) * (A_FUEL * Pbar + B_FUEL * Pbar**2), rel=2e-4)
    assert res.E[-1] == pytest.approx(res.E[0], abs=1.0)  # J, charge-sustaining
    assert np.allclose(res.columns["T_c"], Pbar, atol=500)  # W (two control steps)
    assert np.allclose(res.columns["costate"][:-1], A_FUEL + 2 * B_FUEL * Pbar, rtol=0.03)


def test_dp_two_steps_with_the_store_full():
    """Two steps of 1 s, demands 0 and 40 kW, the store may rise by at most 5 kJ. Without
    the bound both steps would give 20 kW (E₁ = E₀ + 20 kJ); with it the constraint is active
    (convex fuel: KKT), E₁ = E₀ + 5 kJ, so P₁ = 5 kW, P₂ = 35 kW and the fuel is
    f(5 kW) + f(35 kW) = 0.2525 + 1.8725 = 2.125 g (against 2.08 g unbounded)."""
    E0 = 0.5 * 50 * 700.0**2
    prob = StoreProblem([0.0, 40e3], window=(E0 - 50e3, E0 + 5e3))
    res = dynamic_programming(prob, n_E=221, controls=_power_controls(),
                              E_range=(E0 - 50e3, E0 + 5e3))
    f = lambda P: A_FUEL * P + B_FUEL * P**2  # noqa: E731
    assert res.fuel_g == pytest.approx(f(5e3) + f(35e3), rel=1e-3)
    assert res.E[1] == pytest.approx(E0 + 5e3, abs=50)
    assert res.E[-1] == pytest.approx(E0, abs=1.0)


@pytest.fixture(scope="module")
def realistic():
    return QuasiStaticModel(load_cycle("realistic"), dt=0.1)


def test_dp_on_the_realistic_cycle(realistic):
    """A coarse DP on the shipped cycle: ends where it started, every step inside the
    engine's full load, the stored energy moving by the power taken from the store, the
    co-state that of a joule of fuel at the engine's better points; ECMS tuned from it ends
    within 25 V of the start and burns no less than the bound, charge-corrected."""
    qs = realistic
    res = dynamic_programming(qs, n_E=61, n_w=16, n_T=8, engine_off=True)
    C = qs.C_s
    assert np.sqrt(2 * res.E[-1] / C) == pytest.approx(700.0, abs=0.05)
    c = res.columns
    on = c["engine_off"] == 0
    assert np.all(c["T_c"][on] <= qs.engine.full_load_torque(c["w_c"][on]) + 1e-9)
    assert np.allclose(np.diff(res.E), -c["P_s"] * qs.demand.dt)
    burnt = np.sum(c["fuel_rate"]) * qs.demand.dt
    assert res.info["fuel_burnt_g"] == pytest.approx(burnt)
    # the end state's miss of the start, booked at the co-state, is a small correction
    assert abs(res.fuel_g - burnt) < 2e-3 * burnt
    lam = res.info["costate_g_per_J"]["median"] * 3.6e6  # g/kWh
    assert 185 < lam < 230
    assert 0 < res.info["engine_off_s"] < qs.cycle.duration
    e = tune_ecms(qs, res.info["costate_g_per_J"]["median"], n_w=16, n_T=8,
                  engine_off=True, iterations=6)
    # a constant s nearly ties charging at the island with idling: the end state jumps with
    # s, and the tuning keeps the nearest (docs/ems.md)
    assert abs(e.info["V_s_end_V"] - 700.0) < 25
    lam_c = e.info["s_g_per_J"]
    corrected = e.fuel_g + (e.E[0] - e.E[-1]) * lam_c
    assert corrected > 0.98 * res.fuel_g


def test_infeasible_cycle_names_the_time_and_the_limit(realistic):
    qs = QuasiStaticModel(realistic.cycle, {"lim.T_em1": 20.0})
    pattern = r"infeasible at t = \d+\.\d\d s.*EM1's envelope \(lim\.T_em1 = 20[,)].* rules out \d+"
    with pytest.raises(pog.ParameterError, match=pattern):
        dynamic_programming(qs, n_E=21, n_w=10, n_T=5)


@pytest.mark.parametrize("kw, match", [({"n_E": 2}, "at least 3 points"),
                                       ({"n_w": 1}, "at least 2 speeds")])
def test_bad_grid(realistic, kw, match):
    with pytest.raises(pog.ParameterError, match=match):
        dynamic_programming(realistic, **kw)


def test_grids_too_large_to_hold(realistic):
    with pytest.raises(pog.ParameterError, match=r"890 steps × 20001 stored-energy points"):
        dynamic_programming(realistic, n_E=20001)
    with pytest.raises(pog.ParameterError, match=r"890 steps × \d+ engine points"):
        ecms(realistic, 5e-5, n_w=400, n_T=100)


def test_ecms_needs_a_positive_factor(realistic):
    with pytest.raises(pog.ParameterError, match="positive"):
        ecms(realistic, -1.0)


SHORT = "t [s],v [km/h],gear,F_dig [kN],P_pp [kW],M [kg]\n0,0,2,0,20,14400\n3,6,,,,\n6,0,,,,\n"


def test_hewl_optimize_writes_trajectory_summary_figures(tmp_path):
    cyc = tmp_path / "short.csv"
    cyc.write_text(SHORT)
    out = tmp_path / "opt"
    code, stdout, stderr = call(main, ["optimize", "--cycle", str(cyc), "--grid", "41",
                                 "--engine-grid", "12x6", "--engine-off", "--out", str(out),
                                 "--method", "ecms"])
    assert code == 0, stderr
    assert "DP fuel bound" in stdout
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0].startswith("t [s],E [J],V_s [V],w_c [rad/s],T_c [N m]")
    assert len(lines) == 1 + 61
    s = json.loads((out / "summary.json").read_text())
    assert s["dp"]["fuel_g"] > 0 and s["ecms"]["fuel_g"] > 0
    # every limit is applied from the parameters that exist, the others reported (never
    # invented), and the terminal says which are not applied
    from hewl.params import defaults
    from hewl.quasistatic import LIMITS
    given = set(LIMITS) & set(defaults())
    assert set(s["limits"]["applied"]) == given
    assert set(s["limits"]["not_applied"]) == set(LIMITS) - given
    assert ("limits not applied" in stdout) == bool(set(LIMITS) - given)
    for name in ("energy.png", "bsfc.png", "fuel.png"):
        assert (out / name).stat().st_size > 10_000


@pytest.mark.parametrize("args, match", [(["--grid", "2"], "at least 3 points"),
                                         (["--engine-grid", "50by20"], "expected NWxNT")])
def test_hewl_optimize_bad_options(tmp_path, args, match):
    code, _, stderr = call(main, ["optimize", "--cycle", "realistic", "--out",
                            str(tmp_path / "o"), "--no-figures", *args])
    assert code == 2
    assert stderr.count("\n") == 1 and match in stderr


@pytest.mark.slow
@pytest.mark.parametrize("cycle, off", [("realistic", True), ("paper", False)])
def test_grid_refinement_converges(cycle, off):
    """Halving both grids (stored energy; engine speeds and torques) changes the DP fuel by
    less than 0.5 %."""
    qs = QuasiStaticModel(load_cycle(cycle), dt=0.1)
    a = dynamic_programming(qs, n_E=201, n_w=50, n_T=20, engine_off=off).fuel_g
    b = dynamic_programming(qs, n_E=401, n_w=100, n_T=40, engine_off=off).fuel_g
    assert abs(a - b) / b < 0.005


@pytest.mark.slow
@pytest.mark.parametrize("cycle", ["realistic", "paper"])
def test_dp_bound_is_below_rule_seven(cycle):
    """On every shipped cycle the DP bound is below rule (7)'s fuel (``hewl simulate``,
    elastic model), charge-sustaining either way it is booked."""
    from hewl.optimize import optimize

    r = optimize(cycle, method="dp", rule7=True)
    r7 = r["summary"]["rule7"]
    assert r["dp"].fuel_g < min(r7["fuel_corrected_g"], r7["fuel_costate_corrected_g"])
