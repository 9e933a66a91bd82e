"""The compiled Rosenbrock method (``method="rodas"``): analytic solutions, stiff systems,
agreement with Radau on nonlinear and time-varying models, events, energy balance,
failures, and the choice of solver."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pog
from canned import chain_graph, msd_graph, rc_graph, rotor_graph
from pog.blocks import PI, ClosedLoop, Constant, Gain, Hysteresis, Sum
from pog.compile import compile_model, find_c_compiler
from pog.errors import SignalError, SolverError
from pog.simulation import Scheduled, ZeroCrossing, simulate

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="needs a C compiler")

#: the compiled kernel's methods: Rodas4 and Rodas5P
KERNEL_METHODS = ["rodas", "rodas5p"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("solvercache")


@pytest.fixture(scope="module")
def rc(cache):
    return compile_model(pog.derive(rc_graph()), backend="c", cache_dir=cache)


@pytest.fixture(scope="module")
def msd(cache):
    return compile_model(pog.derive(msd_graph()), backend="c", cache_dir=cache)


def msd_free(t, v0, M=2.0, K=50.0, b=0.3):
    """Free response of M v' = −b v − F, F' = K v with v(0) = v0, F(0) = 0 (underdamped)."""
    a = b / (2 * M)
    wd = math.sqrt(K / M - a * a)
    return v0 * np.exp(-a * t) * (np.cos(wd * t) - a / wd * np.sin(wd * t))


# ----------------------------------------------------------------------------------------
# analytic solutions
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("rtol", [1e-6, 1e-10])
def test_rc_discharge_error_follows_tolerance(rc, rtol):
    """v = v0 e^{−t/RC}; the global error stays within a small multiple of rtol."""
    r = simulate(rc, (0, 3), {"v": 5.0}, method="rodas", rtol=rtol, atol=rtol * 1e-3)
    assert r.stats["method"] == "rodas"
    err = np.max(np.abs(r["v"] - 5.0 * np.exp(-r.t)) / 5.0)
    assert err < 20 * rtol
    assert r.energy_balance.relative_error < 1e-6


def test_mass_spring_damper_dense_output(msd):
    """Output on a grid much finer than the steps comes from the dense output (order 3
    interpolation), and is as accurate as the step ends."""
    grid = np.linspace(0, 4, 4001)
    r = simulate(msd, (0, 4), {"v": 1.0}, inputs={"F_in": 0.0}, method="rodas", rtol=1e-9,
                 atol=1e-12, t_eval=grid)
    assert r.stats["nsteps"] < len(grid) / 2  # most grid points lie inside steps
    np.testing.assert_array_equal(r.t, grid)
    np.testing.assert_allclose(r["v"], msd_free(grid, 1.0), rtol=0, atol=1e-8)


def test_overdamped_stiff_modes(cache):
    """M v' = −b v − F, F' = K v with b² ≫ 4 M K: two real exponentials
    λ = (−b ± √(b² − 4MK)) / 2M, here −1e-4 and −1e4 (stiffness ratio 1e8). The L-stable
    method follows the slow mode with steps far beyond the fast time constant."""
    M, K = 1.0, 1.0
    b = 1e4 + 1e-4
    cm = compile_model(pog.derive(msd_graph(M=M, K=K, b=b)), backend="c", cache_dir=cache)
    disc = math.sqrt(b * b - 4 * M * K)
    l1, l2 = (-b + disc) / (2 * M), (-b - disc) / (2 * M)
    v0 = 1.0
    # v = c1 e^{λ1 t} + c2 e^{λ2 t}: v(0) = v0, M v'(0) = −b v0 (F(0) = 0)
    c2 = (-b * v0 / M - l1 * v0) / (l2 - l1)
    c1 = v0 - c2
    grid = np.linspace(0, 50, 101)
    r = simulate(cm, (0, 50), {"v": v0}, inputs={"F_in": 0.0}, method="rodas", rtol=1e-8,
                 atol=1e-12, t_eval=grid)
    exact = c1 * np.exp(l1 * grid) + c2 * np.exp(l2 * grid)
    np.testing.assert_allclose(r["v"], exact, rtol=0, atol=1e-9 + 1e-6 * abs(c1))
    # F = K ∫v: the slow force follows the slow mode too
    F_exact = K * (c1 * (np.exp(l1 * grid) - 1) / l1 + c2 * (np.exp(l2 * grid) - 1) / l2)
    np.testing.assert_allclose(r["F_k"], F_exact, rtol=1e-6, atol=1e-12)
    # an explicit method is stable only for h < 2.8/|λ2|: ~1.8e5 steps here
    assert r.stats["nsteps"] < 0.01 * 50 * abs(l2)


def test_pi_loop_first_order_plant(cache):
    """With K_I = J/b the PI zero cancels the plant pole: ω = ω_ref (1 − e^{−K_P t/J})."""
    J, B, KP = 0.5, 2.0, 5.0
    loop = ClosedLoop(pog.derive(rotor_graph(J, B))).add(Constant("w_ref", 10.0),
                                         PI("pi", "w_ref", "w", K_P=KP, K_I=J / B))
    loop.drive("T_in", "pi")
    cm = compile_model(loop, backend="c", cache_dir=cache)
    r = simulate(cm, (0, 2), rtol=1e-10, atol=1e-12)
    assert r.stats["method"] == "rodas"  # the default with the C backend
    np.testing.assert_allclose(r["w"], 10.0 * (1 - np.exp(-KP / J * r.t)), atol=1e-8)
    assert r.energy_balance.relative_error <= 1e-6


def reflected_graph(R=None):
    """A wheel inertia J_w with a motor inertia J_m behind a gear of ratio R (motor speed
    = wheel speed / R): J = J_w + J_m/R², and a motor-side damper b seen as b/R³ (with a
    cube, so that every small power is printed). ``R=None``: R is time-varying."""
    g = pog.Graph("reflected")
    for k, v in dict(J_m=0.02, J_w=0.5, b=0.05).items():
        g.parameter(k, v)
    if R is None:
        g.parameter("R", time_varying=True)
    else:
        g.parameter("R", R)
    g.add(pog.EffortSource("T", input="T_in"),
          pog.Inertia("J", "J_w + J_m/R**2", state="w", time_varying="energy"),
          pog.Damper("d", "b/R**3"))
    g.connect("T", "J")
    g.connect("J", "d")
    return g


@pytest.mark.parametrize("method", ["rodas", "fixed-trapezoidal"])
def test_reflected_inertia_decay_in_compiled_kernels(cache, method):
    """Free decay J ω' = −(b/R³) ω with J = J_w + J_m/R²: ω = ω0 exp(−b t/(R³ J)). The
    compiled kernels evaluate the generated C code, in which a quotient by a small power
    (J_m/R²) must keep its parentheses (J_m/(R)*(R) would be J_m: a 10× wrong inertia
    here, the failure of the HEWL closed loop)."""
    R = 0.5
    cm = compile_model(pog.derive(reflected_graph(R)), backend="c", cache_dir=cache)
    J = 0.5 + 0.02 / R**2
    rate = 0.05 / R**3 / J
    grid = np.linspace(0, 2, 201)
    kw = dict(dt=1e-3) if method == "fixed-trapezoidal" else dict(t_eval=grid)
    r = simulate(cm, (0, 2), {"w": 1.0}, inputs={"T_in": 0.0}, method=method, rtol=1e-10,
                 atol=1e-12, **kw)
    tol = 1e-6 if method == "fixed-trapezoidal" else 1e-8  # O(dt²) for the trapezoid
    np.testing.assert_allclose(r["w"], np.exp(-rate * r.t), rtol=0, atol=tol)
    # the energy channel uses the same coefficient: E = J ω²/2
    np.testing.assert_allclose(r["E_J"], 0.5 * J * r["w"] ** 2, rtol=1e-12)


def test_gear_ratio_from_time_table_matches_radau(cache):
    """The HEWL pattern on one inertia: a gear ratio R(t) from a linear TimeTable (kinks at
    scheduled restarts) drives L(t) = J_w + J_m/R(t)² (energy reading, with dR/dt), a
    saturated PI holds the speed. rodas (generated C) and Radau (generated Python) agree,
    and the balance with the exchanged power ∫ ½ ω² dJ/dt dt closes."""
    from pog.blocks import TimeTable
    loop = ClosedLoop(pog.derive(reflected_graph()))
    loop.add(TimeTable("R_t", [0.0, 0.5, 0.9, 2.0, 2.4, 3.0], [0.3, 0.3, 0.6, 0.6, 0.2, 0.2]),
             Constant("w_ref", 5.0),
             PI("pi", "w_ref", "w", K_P=4.0, K_I=0.2, u_min=-3.0, u_max=3.0))
    loop.drive("R", "R_t")
    loop.drive("T_in", "pi")
    cm = compile_model(loop, backend="c", cache_dir=cache)
    assert not cm.L_const and cm.dt_symbolic  # ∂F/∂t from the generated ∂r/∂t, ∂L/∂t
    grid = np.linspace(0, 3, 301)
    ref = simulate(cm, (0, 3), method="Radau", rtol=1e-10, atol=1e-12, t_eval=grid)
    for method in KERNEL_METHODS:
        r = simulate(cm, (0, 3), method=method, rtol=1e-8, atol=1e-10, t_eval=grid)
        assert r.stats["method"] == method
        scale = np.max(np.abs(ref.x), axis=1, keepdims=True)
        assert np.max(np.abs(r.x - ref.x) / scale) < 1e-6
        # the PI saturates while the ratio steps the inertia up (the Min/Max kinks are crossed)
        assert np.max(np.abs(r["pi"])) == pytest.approx(3.0)
        assert abs(r.energy_balance.relative_error) < 1e-6


# ----------------------------------------------------------------------------------------
# agreement with Radau
# ----------------------------------------------------------------------------------------

def nonlinear_graph():
    """A vector store with a full 2×2 coefficient, a gear ratio varying in time, a stiff
    spring with a damper across it (fast, decaying mode) and quadratic drag (smooth:
    v|v|): nonlinear, non-diagonal L."""
    g = pog.Graph("coupled")
    for k, v in dict(J1=0.8, J2=0.3, Jc=0.1, K=4e4, d_k=50.0, b=0.7, c_d=0.05).items():
        g.parameter(k, v)
    g.parameter("R_q", time_varying=True)
    g.add(pog.EffortSource("T", input="T_in"),
          pog.Storage("body", [["J1", "Jc"], ["Jc", "J2"]], state=["w1", "w2"], kind="flow"),
          pog.Transformer("sel", [[1], [0]]),
          pog.Transformer("gear", [[0, "R_q"]]),
          pog.Spring("k", "K", state="F_k"), pog.Damper("dk", "d_k"),
          pog.Damper("d", [["b", 0], [0, "b"]]),
          pog.Inertia("load", "J2", state="w3"),
          pog.QuadraticDrag("qd", "c_d"))
    g.connect("T", "sel")
    g.connect("sel", "body")
    g.connect("body", "gear")
    g.chain("gear", "k", "load")
    g.chain("gear", "dk", "load")
    g.connect("body", "d")
    g.connect("load", "qd")
    return g


class Ratio:
    def __call__(self, t):
        return 2.0 + 0.5 * math.sin(t)

    def derivative(self, t):
        return 0.5 * math.cos(t)


def test_nonlinear_stiff_model_matches_radau(cache):
    cm = compile_model(pog.derive(nonlinear_graph()), backend="c", cache_dir=cache)
    grid = np.linspace(0, 3, 61)
    kw = dict(inputs={"T_in": lambda t: 3.0 * math.sin(2 * t)}, params={"R_q": Ratio()},
              t_eval=grid)
    # the reference at 1e-10: its error (~1e-10) is far inside the check's 1e-6
    ref = simulate(cm, (0, 3), {"w1": 1.0}, method="Radau", rtol=1e-10, atol=1e-12, **kw)
    for method in KERNEL_METHODS:
        r = simulate(cm, (0, 3), {"w1": 1.0}, method=method, rtol=1e-8, atol=1e-10, **kw)
        scale = np.max(np.abs(ref.x), axis=1, keepdims=True)
        assert np.max(np.abs(r.x - ref.x) / scale) < 1e-6
        assert r.energy_balance.relative_error < 1e-6


def test_time_varying_full_energy_matrix(cache):
    """L(t) = [[J1, Jc(t)], [Jc(t), J2]] (energy reading): each stage solves with L at its
    own time; the result matches Radau and the balance with the exchanged power closes."""
    g = pog.Graph("tvbody")
    for k, v in dict(J1=0.8, J2=0.3, b=0.5, K=40.0).items():
        g.parameter(k, v)
    g.parameter("Jc", time_varying=True)
    g.add(pog.EffortSource("T", input="T_in"),
          pog.Storage("body", [["J1", "Jc"], ["Jc", "J2"]], state=["w1", "w2"], kind="flow",
                      time_varying="energy"),
          pog.Transformer("sel", [[1], [0]]), pog.Damper("d", [["b", 0], [0, "b"]]),
          pog.Transformer("sel2", [[0, 1]]), pog.Spring("k", "K", state="F"))
    g.connect("T", "sel")
    g.connect("sel", "body")
    g.connect("body", "d")
    g.connect("body", "sel2")
    g.connect("sel2", "k")
    cm = compile_model(pog.derive(g), backend="c", cache_dir=cache)
    assert not cm.L_const and not cm.L_diagonal
    grid = np.linspace(0, 5, 51)
    kw = dict(inputs={"T_in": math.cos}, params={"Jc": lambda t: 0.1 + 0.05 * math.sin(3 * t)},
              t_eval=grid)
    # the reference at 1e-10: its error (~1e-10) is far inside the check's 2e-7
    ref = simulate(cm, (0, 5), {"w1": 1.0}, method="Radau", rtol=1e-10, atol=1e-12, **kw)
    for method in KERNEL_METHODS:
        r = simulate(cm, (0, 5), {"w1": 1.0}, method=method, rtol=1e-8, atol=1e-11, **kw)
        np.testing.assert_allclose(r.x, ref.x, rtol=0, atol=2e-7)
        assert r.energy_balance.relative_error < 1e-6


def test_chain_uses_a_narrow_band_and_matches_radau(cache):
    """A 139-state chain is ordered to a band of width ≤ 2 each side (no dense LU), and
    the run agrees with scipy's sparse Radau."""
    cm = compile_model(pog.derive(chain_graph(70)), backend="c", cache_dir=cache)
    band = cm.band_structure()
    assert band["kl"] <= 2 and band["ku"] <= 2
    assert sorted(band["iperm"]) == list(range(cm.n))
    grid = np.linspace(0, 0.05, 11)
    kw = dict(inputs={"T_in": 1.0}, t_eval=grid)
    # Radau at 1e-9 is within 3e-10 of its run at 1e-10 (half the time): far inside the
    # 1e-6 the check allows
    ref = simulate(cm, (0, 0.05), method="Radau", rtol=1e-9, atol=1e-11, **kw)
    r = simulate(cm, (0, 0.05), method="rodas", rtol=1e-8, atol=1e-10, **kw)
    assert np.max(np.abs(r.x - ref.x)) < 1e-6 * np.max(np.abs(ref.x))
    # all the torque goes into the chain: the balance closes
    assert r.energy_balance.relative_error < 1e-6


def star_graph(k=6):
    """A DC bus capacitor feeding k motors (inductor, resistor, gyrator, inertia, damper):
    every branch couples to the bus, so no ordering gives a narrow band (≈ k each side),
    while eliminating the branches first leaves no fill."""
    g = pog.Graph(f"star{k}")
    for name, v in dict(C=1e-3, R=0.05, La=1e-4, Kt=0.8, J=40.0, b=0.2, Rs=0.5).items():
        g.parameter(name, v)
    g.add(pog.EffortSource("V", input="V_in"), pog.Inductor("Ls", "La", state="I_s"),
          pog.Resistor("rs", "Rs"), pog.Capacitor("bus", "C", state="V_b"))
    g.connect("V", "Ls")
    g.connect("Ls", "rs")
    g.connect("Ls", "bus")
    for i in range(k):
        g.add(pog.Inductor(f"L{i}", "La", state=f"I{i}"), pog.Resistor(f"r{i}", "R"),
              pog.Gyrator(f"kt{i}", "Kt"), pog.Inertia(f"J{i}", "J", state=f"w{i}"),
              pog.Damper(f"b{i}", "b"))
        g.connect("bus", f"L{i}")
        g.connect(f"L{i}", f"r{i}")
        g.connect(f"L{i}", f"kt{i}")
        g.chain(f"kt{i}", f"J{i}", f"b{i}")
    return g


def test_star_topology_sparse_lu_matches_radau(cache):
    """Badly scaled (inductances 1e-4 H next to inertias of 40 kg m²) and wide-banded: the
    kernel factorises with the sparse LU in a minimum-degree order, with diagonal pivots
    that pass the scaled threshold test, and agrees with Radau; the balance closes."""
    cm = compile_model(pog.derive(star_graph()), backend="c", cache_dir=cache)
    band = cm.band_structure()
    assert band["kl"] >= 4 and band["sparse"][0] > 0
    grid = np.linspace(0, 0.5, 26)
    kw = dict(inputs={"V_in": lambda t: 100.0 * min(1.0, t / 0.1)}, t_eval=grid)
    ref = simulate(cm, (0, 0.5), method="Radau", rtol=1e-10, atol=1e-10, **kw)
    for method in KERNEL_METHODS:
        r = simulate(cm, (0, 0.5), method=method, rtol=1e-8, atol=1e-9, **kw)
        assert r.stats["sparse_lu"] and r.stats["nlu_pivoting"] < r.stats["nlu"]
        scale = np.max(np.abs(ref.x), axis=1, keepdims=True)
        assert np.max(np.abs(r.x - ref.x) / scale) < 1e-6
        assert r.energy_balance.relative_error < 1e-6


def test_a_filter_reading_many_states_through_a_large_gain_keeps_the_sparse_lu(cache):
    """A measurement filter y' = (k Σ w_i − y)/τ with k/τ large against the inertias'
    rows, eliminated last (it reads every shaft): its column entries are far above the
    shafts' pivots, but the filter feeds nothing back, so eliminating without pivoting
    stays stable (every update small against its own row). The sparse LU keeps its
    diagonal pivots (the classical threshold test sent every factorisation to the band LU
    with partial pivoting) and the run agrees with Radau."""
    k = 6
    shafts = [f"w{i}" for i in range(k)]
    loop = ClosedLoop(pog.derive(star_graph(k))).add(
        Sum("w_sum", shafts), Gain("w_big", "w_sum", 1e3),
        pog.blocks.FirstOrderLag("w_meas", "w_big", tau=1e-4))
    cm = compile_model(loop, backend="c", cache_dir=cache)
    assert cm.band_structure()["sparse"][0] > 0
    grid = np.linspace(0, 0.5, 26)
    kw = dict(inputs={"V_in": lambda t: 100.0 * min(1.0, t / 0.1)}, t_eval=grid)
    ref = simulate(cm, (0, 0.5), method="Radau", rtol=1e-10, atol=1e-10, **kw)
    r = simulate(cm, (0, 0.5), method="rodas", rtol=1e-8, atol=1e-9, **kw)
    assert r.stats["nlu_pivoting"] == 0 < r.stats["nlu"]
    scale = np.max(np.abs(ref.x), axis=1, keepdims=True)
    assert np.max(np.abs(r.x - ref.x) / scale) < 1e-6


def test_lossless_balance_closes(cache):
    """b = 0: ∫P_in = ΔE exactly for the system; the quadratures follow each step by
    Simpson's rule on the dense output."""
    cm = compile_model(pog.derive(msd_graph(b=0.0)), backend="c", cache_dir=cache)
    r = simulate(cm, (0, 10), {"v": 0.5}, inputs={"F_in": lambda t: 2 * math.sin(1.3 * t)},
                 method="rodas", rtol=1e-9, atol=1e-12)
    eb = r.energy_balance
    assert eb.dissipated["d"] == 0
    assert np.max(np.abs(r["W_F"])) > 0.1
    assert eb.relative_error <= 1e-6


# ----------------------------------------------------------------------------------------
# events
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", KERNEL_METHODS)
def test_zero_crossing_time(rc, method):
    """v = 5 e^{−t} crosses 1 at ln 5, located on the dense output."""
    r = simulate(rc, (0, 3), {"v": 5.0}, events=[ZeroCrossing("low", "v - 1", direction=-1)],
                 method=method, rtol=1e-10, atol=1e-12)
    assert [e.name for e in r.events] == ["low"]
    assert r.events[0].time == pytest.approx(math.log(5.0), abs=1e-8)
    assert r.events[0].states["v"] == pytest.approx(1.0, abs=1e-8)


def test_direction_filter(msd):
    """The free oscillation v crosses 0 falling at the zeros of cos(ω t + φ); a rising-only
    event sees only every other zero."""
    both = simulate(msd, (0, 4), {"v": 1.0}, inputs={"F_in": 0.0}, method="rodas",
                    rtol=1e-10, atol=1e-12, events=[ZeroCrossing("z", "v")])
    up = simulate(msd, (0, 4), {"v": 1.0}, inputs={"F_in": 0.0}, method="rodas",
                  rtol=1e-10, atol=1e-12, events=[ZeroCrossing("z", "v", direction=1)])
    a = 0.3 / 4
    wd = math.sqrt(25 - a * a)
    # v ∝ cos(wd t + φ) with tan φ = a / wd
    phi = math.atan2(a, wd)
    zeros = [(math.pi / 2 + k * math.pi - phi) / wd for k in range(10)]
    zeros = [z for z in zeros if z < 4]
    np.testing.assert_allclose([e.time for e in both.events], zeros, atol=1e-8)
    np.testing.assert_allclose([e.time for e in up.events], zeros[1::2], atol=1e-8)


def test_reset_and_terminal_events(rc):
    ev = ZeroCrossing("recharge", "v - 1", direction=-1, reset=lambda t, x: {"v": 5.0})
    r = simulate(rc, (0, 5), {"v": 5.0}, events=[ev], method="rodas", rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.diff([e.time for e in r.events]), math.log(5.0), atol=1e-7)
    stop = ZeroCrossing("half", lambda t, x: x["v"] - 2.5, terminal=True)
    r = simulate(rc, (0, 5), {"v": 5.0}, events=[stop], method="rodas", rtol=1e-10,
                 atol=1e-12)
    assert r.t[-1] == pytest.approx(math.log(2.0), abs=1e-8)
    assert r["v"][-1] == pytest.approx(2.5, abs=1e-8)


def test_scheduled_reset(rc):
    ev = Scheduled("kick", [1.0], reset=lambda t, x: {"v": x["v"] + 2.0})
    r = simulate(rc, (0, 2), {"v": 1.0}, events=[ev], method="rodas", rtol=1e-10, atol=1e-12)
    assert r["v"][-1] == pytest.approx((math.exp(-1.0) + 2.0) * math.exp(-1.0), rel=1e-8)
    assert [e.name for e in r.events] == ["kick"]


@pytest.mark.parametrize("method", KERNEL_METHODS)
def test_block_events_hysteresis(cache, method):
    """Torque 20 while the relay is off, none while on; it switches on at ω = 8 (t = τ ln 5)
    and off at ω = 2 (τ ln 4 later), τ = J/b — block events with their discrete modes."""
    J, B = 0.5, 2.0
    loop = ClosedLoop(pog.derive(rotor_graph(J, B))).add(Hysteresis("h", "w", 2.0, 8.0), Constant("one", 1.0),
                                         Sum("off", ["one", "h"], "+-"), Gain("g", "off", 20.0))
    loop.drive("T_in", "g")
    cm = compile_model(loop, backend="c", cache_dir=cache)
    r = simulate(cm, (0, 3), method=method, rtol=1e-10, atol=1e-12)
    tau = J / B
    times = [e.time for e in r.events]
    assert [e.name for e in r.events[:2]] == ["h: off → on", "h: on → off"]
    assert times[0] == pytest.approx(tau * math.log(5), abs=1e-8)
    assert times[1] - times[0] == pytest.approx(tau * math.log(4), abs=1e-8)
    # the discrete mode is a channel and switches at the events
    assert set(np.unique(r["h"])) == {0.0, 1.0}


# ----------------------------------------------------------------------------------------
# failures and the choice of solver
# ----------------------------------------------------------------------------------------

def test_blow_up_stops_with_solver_error(cache):
    """Positive speed feedback F = 1e4 v (an unstable loop: derive and simulate refuse a
    negative damper in the plant, a controller may be active): the solution explodes; the
    solver stops with the time and the offending states, never a hang."""
    loop = pog.ClosedLoop(pog.derive(msd_graph(b=1.0)))
    loop.add(pog.Gain("feedback", "v", 1e4))
    loop.drive("F_in", "feedback")
    cm = compile_model(loop, backend="c", cache_dir=cache)
    with pytest.raises(SolverError) as info:
        simulate(cm, (0, 100), {"v": 1.0}, method="rodas", max_steps=200_000)
    err = info.value
    assert err.time is not None and 0 <= err.time < 100
    assert err.states


def test_step_budget(msd):
    with pytest.raises(SolverError, match="right-hand-side evaluations") as info:
        simulate(msd, (0, 100), {"v": 1.0}, inputs={"F_in": 0.0}, method="rodas",
                 rtol=1e-12, atol=1e-14, max_steps=500)
    assert 0 < info.value.time < 100
    assert set(info.value.states) <= {"v", "F_k"}


def test_wall_time_budget(cache):
    cm = compile_model(pog.derive(msd_graph(K=1e9, b=0.0)), backend="c", cache_dir=cache)
    with pytest.raises(SolverError, match="wall time"):
        simulate(cm, (0, 1e4), {"v": 1.0}, inputs={"F_in": 0.0}, method="rodas",
                 rtol=1e-12, atol=1e-14, max_wall_time=0.2, max_steps=10**12, energy=False)


def test_failing_input_function_is_reported(msd):
    def bad(t):
        if t > 0.5:
            raise SignalError("table ends at 0.5 s", where="F_in")
        return 0.0
    with pytest.raises(SignalError, match="table ends"):
        simulate(msd, (0, 1), {"v": 1.0}, inputs={"F_in": bad}, method="rodas")

    def nan_raise(t):
        if t > 0.5:
            raise ZeroDivisionError("boom")
        return 0.0
    with pytest.raises(SolverError, match="ZeroDivisionError"):
        simulate(msd, (0, 1), {"v": 1.0}, inputs={"F_in": nan_raise}, method="rodas")


def test_method_choice(cache):
    m = pog.derive(msd_graph())
    cm_np = compile_model(m, backend="numpy", cache_dir=cache)
    cm_c = compile_model(m, backend="c", cache_dir=cache)
    r_np = simulate(cm_np, (0, 1), {"v": 1.0}, inputs={"F_in": 0.0}, rtol=1e-9, atol=1e-12)
    r_c = simulate(cm_c, (0, 1), {"v": 1.0}, inputs={"F_in": 0.0}, rtol=1e-9, atol=1e-12)
    assert r_np.stats["method"] == "Radau" and r_c.stats["method"] == "rodas"
    # without the C library "rodas" falls back to Radau, with the same answer
    r_fb = simulate(cm_np, (0, 1), {"v": 1.0}, inputs={"F_in": 0.0}, method="rodas",
                    rtol=1e-9, atol=1e-12)
    assert r_fb.stats["method"] == "Radau" and r_fb.stats["requested_method"] == "rodas"
    r_5p = simulate(cm_np, (0, 1), {"v": 1.0}, inputs={"F_in": 0.0}, method="rodas5p",
                    rtol=1e-9, atol=1e-12)
    assert r_5p.stats["method"] == "Radau" and r_5p.stats["requested_method"] == "rodas5p"
    assert r_c["v"][-1] == pytest.approx(r_np["v"][-1], abs=1e-7)


def test_pickled_model_runs_rodas(msd):
    import pickle
    cm = pickle.loads(pickle.dumps(msd))
    r = simulate(cm, (0, 1), {"v": 1.0}, inputs={"F_in": 0.0}, rtol=1e-10, atol=1e-12)
    assert r.stats["method"] == "rodas"
    assert r["v"][-1] == pytest.approx(float(msd_free(np.array(1.0), 1.0)), abs=1e-8)
