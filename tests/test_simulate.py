"""Simulation against analytic solutions, energy balance, events, fixed-step determinism,
parameter changes without recompilation, failures, results I/O."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

import pog
from canned import msd_graph, rc_graph
from pog.compile import compile_model
from pog.errors import ModelError, ParameterError, SignalError, SolverError
from pog.simulation import Scheduled, ZeroCrossing, simulate

VARIABLE = ["Radau", "BDF", "LSODA", "RK45"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("pogcache")


@pytest.fixture(scope="module")
def rc(cache):
    return compile_model(pog.derive(rc_graph()), backend="numpy", cache_dir=cache)


@pytest.fixture(scope="module", params=["numpy", "c"])
def msd(request, cache):
    return compile_model(pog.derive(msd_graph()), backend=request.param, cache_dir=cache)


def msd_free(t, v0, M=2.0, K=50.0, b=0.3):
    """Free response of M v' = -b v - F, F' = K v with v(0) = v0, F(0) = 0."""
    a = b / (2 * M)
    wd = math.sqrt(K / M - a * a)
    return v0 * np.exp(-a * t) * (np.cos(wd * t) - a / wd * np.sin(wd * t))


@pytest.mark.parametrize("method", VARIABLE)
def test_rc_discharge(rc, method):
    r = simulate(rc, (0, 3), {"v": 5.0}, method=method, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r["v"], 5.0 * np.exp(-r.t / (2.0 * 0.5)), rtol=1e-6, atol=1e-8)


def test_rc_fixed_step_is_second_order(rc):
    errs = []
    for dt in (1e-2, 5e-3):
        r = simulate(rc, (0, 1), {"v": 1.0}, method="fixed-trapezoidal", dt=dt)
        errs.append(abs(r["v"][-1] - math.exp(-1.0)))
    assert 3.5 < errs[0] / errs[1] < 4.5


@pytest.mark.parametrize("method", VARIABLE + ["fixed-trapezoidal"])
def test_mass_spring_damper(msd, method):
    r = simulate(msd, (0, 4), {"v": 1.0}, inputs={"F_in": 0.0}, method=method, rtol=1e-10,
                 atol=1e-12, dt=1e-4)
    tol = 1e-4 if method == "fixed-trapezoidal" else 1e-6
    np.testing.assert_allclose(r["v"], msd_free(r.t, 1.0), atol=tol)


def test_forced_response_steady_amplitude(msd):
    """Under F = sin(w t), the steady velocity amplitude is w/|K − M w² + j b w|."""
    w = 3.0
    r = simulate(msd, (0, 200), inputs={"F_in": lambda t: math.sin(w * t)}, rtol=1e-8,
                 atol=1e-10, dt_out=0.01)
    tail = r.t > 150
    amp = np.max(np.abs(r["v"][tail]))
    expected = w / abs(50.0 - 2.0 * w * w + 1j * 0.3 * w)
    assert amp == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize("b", [0.0, 0.3])
def test_energy_balance_closes(cache, b):
    """∫P_in = ΔE + ∫P_diss to 1e-6 relative, lossless (b = 0) and lossy, forced."""
    cm = compile_model(pog.derive(msd_graph(b=b)), backend="numpy", cache_dir=cache)
    r = simulate(cm, (0, 10), {"v": 0.5}, inputs={"F_in": lambda t: 2 * math.sin(1.3 * t)},
                 rtol=1e-10, atol=1e-12)
    eb = r.energy_balance
    assert np.max(np.abs(r["W_F"])) > 0.1  # energy really went in and out
    if b == 0:
        assert eb.dissipated["d"] == 0
    else:
        assert eb.dissipated["d"] > 0.1
    assert eb.relative_error <= 1e-6
    # the running integrals are channels too, and the stored energy matches ½ M v² + F²/2K
    np.testing.assert_allclose(r["E_m"], 0.5 * 2.0 * r["v"] ** 2)
    np.testing.assert_allclose(r["E_k"], r["F_k"] ** 2 / (2 * 50.0))
    assert r["W_F"][0] == 0.0


def tv_mass_graph(reading):
    """A mass whose value varies in time, pushed by a force, with viscous friction."""
    g = pog.Graph("tvm")
    g.parameter("M", time_varying=True)
    g.parameter("b", 0.4)
    g.add(pog.EffortSource("F", input="F_in"), pog.Mass("m", "M", state="v",
                                                         time_varying=reading),
          pog.Damper("d", "b"))
    g.connect("F", "m")
    g.connect("m", "d")
    return g


@pytest.mark.parametrize("reading", ["state", "momentum", "energy"])
def test_energy_balance_with_time_varying_mass(cache, reading):
    """A time-varying L exchanges power ½ v² dM/dt (reading-dependent); the balance with
    the exchanged term closes."""
    cm = compile_model(pog.derive(tv_mass_graph(reading)), backend="numpy", cache_dir=cache)

    class Mass:
        def __call__(self, t):
            return 10.0 + 2.0 * math.sin(t)

        def derivative(self, t):
            return 2.0 * math.cos(t)

    r = simulate(cm, (0, 6), {"v": 1.0}, inputs={"F_in": 3.0}, params={"M": Mass()},
                 rtol=1e-10, atol=1e-12)
    eb = r.energy_balance
    assert eb.relative_error <= 1e-6
    if reading == "energy":
        assert not eb.exchanged
    else:
        assert abs(eb.exchanged["exchanged"]) > 1e-3


def test_time_expression_parameter_matches_the_python_function(cache):
    """M(t) given as an expression of t is compiled into the model (its exact derivative
    too); the run matches the one with the same M(t) as a Python function with its
    derivative, to the solver tolerance, and its value is still a channel of the result."""
    # the momentum reading needs dM/dt in A: the derivative is compiled too
    cm = compile_model(pog.derive(tv_mass_graph("momentum")), backend="numpy", cache_dir=cache)

    class Mass:
        def __call__(self, t):
            return 10.0 + 2.0 * math.sin(3.0 * t)

        def derivative(self, t):
            return 6.0 * math.cos(3.0 * t)

    opts = dict(inputs={"F_in": 3.0}, rtol=1e-9, atol=1e-12, t_eval=np.linspace(0, 2, 21))
    by_function = simulate(cm, (0, 2), {"v": 1.0}, params={"M": Mass()}, **opts)
    by_text = simulate(cm, (0, 2), {"v": 1.0}, params={"M": "10 + 2*sin(3*t)"}, **opts)
    t = pog.TIME
    by_sympy = simulate(cm, (0, 2), {"v": 1.0}, params={"M": 10 + 2 * sp.sin(3 * t)}, **opts)
    np.testing.assert_allclose(by_text["v"], by_function["v"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(by_sympy["v"], by_text["v"], rtol=1e-12)
    np.testing.assert_allclose(by_text["M"], 10 + 2 * np.sin(3 * by_text.t), rtol=1e-12)
    assert by_text.energy_balance.relative_error <= 1e-6
    assert by_text.stats["backend"] == "numpy"      # compiled like the model it came from


def test_time_expression_names_what_it_cannot_use(cache):
    cm = compile_model(pog.derive(tv_mass_graph("energy")), backend="numpy", cache_dir=cache)
    with pytest.raises(SignalError, match="unknown name 'w_x'") as err:
        simulate(cm, (0, 1), inputs={"F_in": 1.0}, params={"M": "10 + sin(w_x*t)"})
    assert err.value.where == "M" and "b" in err.value.hint
    with pytest.raises(SignalError, match="no derivative the generated code can evaluate"):
        simulate(cm, (0, 1), inputs={"F_in": 1.0}, params={"M": "10 + Heaviside(t - 0.5)"})
    from pog.compile import with_time_functions
    with pytest.raises(SignalError, match="'b' is not a time-varying parameter"):
        with_time_functions(pog.derive(tv_mass_graph("energy")), {"b": "1 + t"})
    # a constant parameter in the expression stays a run-time value: no recompilation
    varying = simulate(cm, (0, 1), inputs={"F_in": 1.0}, params={"M": "10*b + t"})
    assert varying["M"][-1] == pytest.approx(10 * 0.4 + 1.0)


def test_momentum_reading_conserves_momentum(cache):
    """d(M v)/dt = F − b v: with b = 0 and F = 0 the momentum M v is constant."""
    g = tv_mass_graph("momentum")
    g.set_value("b", 0.0)
    cm = compile_model(pog.derive(g), backend="numpy", cache_dir=cache)
    M = lambda t: 10.0 + 5.0 * t  # noqa: E731
    r = simulate(cm, (0, 2), {"v": 1.0}, inputs={"F_in": 0.0}, params={"M": M},
                 rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(M(r.t) * r["v"], 10.0, rtol=1e-7)


def test_zero_crossing_located_within_tolerance(rc):
    """v = 5 e^{−t/RC} crosses 1 at t = RC ln 5."""
    ev = ZeroCrossing("low", "v - 1", direction=-1)
    r = simulate(rc, (0, 3), {"v": 5.0}, events=[ev], rtol=1e-9, atol=1e-12)
    assert len(r.events) == 1
    assert r.events[0].time == pytest.approx(1.0 * math.log(5.0), abs=1e-7)


def test_terminal_event_with_callable(rc):
    ev = ZeroCrossing("low", lambda t, x: x["v"] - 2.0, terminal=True)
    r = simulate(rc, (0, 3), {"v": 5.0}, events=[ev], rtol=1e-9, atol=1e-12)
    assert r.t[-1] == pytest.approx(math.log(2.5), abs=1e-7)
    assert r["v"][-1] == pytest.approx(2.0, abs=1e-7)


def test_event_reset_recharges(rc):
    """Each time v falls to 1 it is reset to 5: the period is RC ln 5."""
    ev = ZeroCrossing("recharge", "v - 1", direction=-1, reset=lambda t, x: {"v": 5.0})
    r = simulate(rc, (0, 5), {"v": 5.0}, events=[ev], rtol=1e-10, atol=1e-12)
    times = [e.time for e in r.events]
    np.testing.assert_allclose(np.diff(times), math.log(5.0), atol=1e-6)
    assert len(times) == 3


@pytest.mark.parametrize("method", ["Radau", "fixed-trapezoidal"])
def test_scheduled_reset(rc, method):
    ev = Scheduled("kick", [1.0], reset=lambda t, x: {"v": x["v"] + 2.0})
    r = simulate(rc, (0, 2), {"v": 1.0}, events=[ev], method=method, rtol=1e-10,
                 atol=1e-12, dt=1e-4)
    v1 = math.exp(-1.0) + 2.0
    assert r["v"][-1] == pytest.approx(v1 * math.exp(-1.0), rel=1e-6)
    assert [e.name for e in r.events] == ["kick"]


def test_fixed_step_is_deterministic_and_backends_agree(cache):
    m = pog.derive(msd_graph())
    runs = []
    for backend in ("numpy", "c", "c"):
        cm = compile_model(m, backend=backend, cache_dir=cache)
        runs.append(simulate(cm, (0, 2), {"v": 1.0}, inputs={"F_in": lambda t: math.cos(t)},
                             method="fixed-trapezoidal", dt=1e-3))
    np.testing.assert_array_equal(runs[1].x, runs[2].x)
    np.testing.assert_array_equal(runs[1].t, 1e-3 * np.arange(2001))
    np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=0, atol=1e-12)


def test_parameter_change_without_recompiling(msd):
    p = msd.parameter_vector({"b": 0.6, "M": 3.0})
    r = simulate(msd, (0, 3), {"v": 1.0}, inputs={"F_in": 0.0}, p=p, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r["v"], msd_free(r.t, 1.0, M=3.0, b=0.6), atol=1e-6)
    r2 = simulate(msd, (0, 3), {"v": 1.0}, inputs={"F_in": 0.0}, params={"K": 80.0},
                  rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r2["v"], msd_free(r2.t, 1.0, K=80.0), atol=1e-6)


def test_outputs_and_inputs_are_channels(msd):
    r = simulate(msd, (0, 1), {"v": 1.0}, inputs={"F_in": 0.5}, dt_out=0.1)
    np.testing.assert_allclose(r.t, np.linspace(0, 1, 11), atol=1e-12)
    np.testing.assert_allclose(r["y_F_in"], r["v"])  # conjugate output of a force: speed
    np.testing.assert_allclose(r["P_F"], 0.5 * r["v"])
    assert np.all(r["F_in"] == 0.5)


def test_missing_and_unknown_inputs(msd):
    with pytest.raises(SignalError, match="F_in"):
        simulate(msd, (0, 1), {"v": 1.0})
    with pytest.raises(SignalError, match="unknown input"):
        simulate(msd, (0, 1), inputs={"F_in": 0.0, "G": 1.0})
    with pytest.raises(SignalError, match="did you mean"):
        simulate(msd, (0, 1), {"vv": 1.0}, inputs={"F_in": 0.0})


def test_bad_arguments(msd):
    with pytest.raises(ModelError, match="method"):
        simulate(msd, (0, 1), inputs={"F_in": 0.0}, method="Euler")
    with pytest.raises(ModelError, match="dt"):
        simulate(msd, (0, 1), inputs={"F_in": 0.0}, method="fixed-trapezoidal")
    with pytest.raises(ModelError, match="t0 < t1"):
        simulate(msd, (1, 0), inputs={"F_in": 0.0})
    with pytest.raises(ParameterError):
        simulate(msd, (0, 1), inputs={"F_in": 0.0}, params={"Q": 1.0})


def test_step_budget_raises_with_time_and_states(cache):
    """An explicit solver on a stiff model runs out of its step budget: a SolverError with
    the time and the offending states, not a hang."""
    cm = compile_model(pog.derive(msd_graph(K=1e9, b=1e3)), backend="numpy", cache_dir=cache)
    with pytest.raises(SolverError) as info:
        simulate(cm, (0, 10), {"v": 1.0}, inputs={"F_in": 0.0}, method="RK45", max_steps=3000)
    err = info.value
    assert err.time is not None and 0 <= err.time < 10
    assert set(err.states) <= {"v", "F_k"} and err.states
    assert "stiff" in str(err)


def _runaway_loop(backend, cache):
    """The mass-spring-damper under positive speed feedback ``F = 1e4 v``: an unstable
    closed loop (a negative damper of 1e4 N s/m in effect), whose solution explodes. derive
    and simulate refuse a negative damper in the plant; a controller may be active."""
    loop = pog.ClosedLoop(pog.derive(msd_graph(b=1.0)))
    loop.add(pog.Gain("feedback", "v", 1e4))
    loop.drive("F_in", "feedback")
    return compile_model(loop, backend=backend, cache_dir=cache)


def test_blow_up_is_reported(cache):
    """The solution of an unstable loop explodes; the solver stops with a SolverError (the
    step size collapses, the values overflow or the budget ends), never a hang."""
    cm = _runaway_loop("numpy", cache)
    with pytest.raises(SolverError):
        simulate(cm, (0, 100), {"v": 1.0}, method="Radau", max_steps=20000)


def test_wall_time_budget(cache):
    cm = compile_model(pog.derive(msd_graph(K=1e9, b=1e3)), backend="numpy", cache_dir=cache)
    with pytest.raises(SolverError, match="wall time"):
        simulate(cm, (0, 1e3), {"v": 1.0}, inputs={"F_in": 0.0}, method="RK45",
                 max_wall_time=0.2)


def test_csv_npz_never_overwrite(rc, tmp_path):
    r = simulate(rc, (0, 1), {"v": 1.0}, dt_out=0.25)
    path = tmp_path / "run.csv"
    r.to_csv(path)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    header = path.read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "v"]
    np.testing.assert_allclose(data[:, 1], r["v"])
    with pytest.raises(ModelError, match="exists"):
        r.to_csv(path)
    r.to_csv(path, overwrite=True)
    npz = tmp_path / "run.npz"
    r.to_npz(npz)
    with np.load(npz) as z:
        np.testing.assert_array_equal(z["v"], r["v"])
    with pytest.raises(ModelError, match="exists"):
        r.to_npz(npz)


def test_to_pandas(rc):
    r = simulate(rc, (0, 1), {"v": 1.0}, dt_out=0.5)
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(ModelError, match="pandas"):
            r.to_pandas()
    else:
        df = r.to_pandas()
        assert list(df.index) == list(r.t)


def test_unknown_channel(rc):
    r = simulate(rc, (0, 1), {"v": 1.0})
    with pytest.raises(SignalError, match="did you mean"):
        r["vv"]


def test_model_is_compiled_on_the_fly(tmp_path):
    r = simulate(pog.derive(rc_graph()), (0, 1), {"v": 1.0}, cache_dir=tmp_path,
                 backend="numpy", rtol=1e-9, atol=1e-12)
    assert r["v"][-1] == pytest.approx(math.exp(-1.0), rel=1e-7)


def test_sparse_chain_radau(cache):
    """A 139-state chain runs with the sparse Jacobian; a uniform speed is a rest state
    of the undamped-to-ground chain when no torque acts (b = 0)."""
    from canned import chain_graph
    g = chain_graph(70, K=1e4)
    g.set_value("b", 0.0)
    cm = compile_model(pog.derive(g), backend="numpy", cache_dir=cache)
    assert cm.sparse
    x0 = {f"w{i}": 2.0 for i in range(70)}
    r = simulate(cm, (0, 0.1), x0, inputs={"T_in": 0.0}, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(r["w69"], 2.0, rtol=1e-9)
    assert r.energy_balance.relative_error < 1e-6


@pytest.mark.parametrize("backend,method", [("numpy", "Radau"), ("numpy", "fixed-trapezoidal"),
                                            ("c", "rodas"), ("c", "fixed-trapezoidal")])
def test_energy_balance_covers_the_whole_run_when_the_output_starts_late(backend, method, cache):
    """RC discharge v = 2 e^(−t) (R = 2, C = 0.5): E = ½ C v² = e^(−2t), so over [0, 2] the
    resistor dissipates 1 − e^(−4) whatever the output times. A grid starting at 0.5 s must
    not shrink the balance to [0.5, 2] (the supplied, dissipated and stored terms all
    started at the first sample before)."""
    if backend == "c" and not _has_cc():
        pytest.skip("no C compiler")
    cm = compile_model(pog.derive(rc_graph()), backend=backend, cache_dir=cache)
    opts = dict(rtol=1e-10, atol=1e-12) if method != "fixed-trapezoidal" else dict(dt=1e-3)
    r = simulate(cm, (0, 2), {"v": 2.0}, method=method, t_eval=np.linspace(0.5, 2.0, 31),
                 **opts)
    exact = 1.0 - math.exp(-4.0)
    tol = 1e-7 if method != "fixed-trapezoidal" else 1e-6
    assert r.energy_balance.dissipated["r"] == pytest.approx(exact, rel=tol)
    assert r.energy_balance.stored_change["c"] == pytest.approx(-exact, rel=tol)
    assert r.energy_balance.relative_error < 1e-6
    # the running integral is ∫ from t0 too: at the first sample it is 1 − e^(−1) already
    assert r["W_r"][0] == pytest.approx(1.0 - math.exp(-1.0), rel=tol)


def _has_cc() -> bool:
    from pog.compile import find_c_compiler
    return find_c_compiler() is not None


def test_energy_an_event_adds_is_booked(cache):
    """A state reset adds stored energy with no power flowing: the kick v → v + 1 of the RC
    circuit at t = 1 s adds ½ C ((v + 1)² − v²); the balance books it under the event's
    name and closes."""
    cm = compile_model(pog.derive(rc_graph()), backend="numpy", cache_dir=cache)
    kick = Scheduled("kick", [1.0], reset=lambda t, x: {"v": x["v"] + 1.0})
    r = simulate(cm, (0, 2), {"v": 2.0}, events=[kick], rtol=1e-10, atol=1e-12)
    v = 2.0 * math.exp(-1.0)  # just before the kick
    assert r.energy_balance.at_events["kick"] == pytest.approx(0.25 * ((v + 1) ** 2 - v ** 2),
                                                               rel=1e-7)
    assert r.energy_balance.relative_error < 1e-7


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_a_mass_step_is_booked_as_energy_at_the_event(backend, cache):
    """A vehicle of mass M_v(t) switched from 1 t to 5 t at t = 1 s (the 'state' reading:
    v is continuous) coasting at 2 m/s: the stored energy jumps by ½ ΔM v² = 8 kJ with no
    power flowing. Before, that was the balance's closure error; now it is its own term."""
    if backend == "c" and not _has_cc():
        pytest.skip("no C compiler")
    g = pog.Graph("vehicle")
    g.parameter("M_v", time_varying=True)
    g.add(pog.EffortSource("F", input="F_t"), pog.Mass("M", "M_v", state="v"))
    g.chain("F", "M")
    loop = pog.ClosedLoop(pog.derive(g))
    loop.add(pog.ScheduledSwitch("mass", [1.0], [5000.0], initial=1000.0))
    loop.drive("M_v", "mass")
    cm = compile_model(loop, backend=backend, cache_dir=cache)
    r = simulate(cm, (0, 2), {"v": 2.0}, inputs={"F_t": 0.0}, rtol=1e-10, atol=1e-12)
    assert r["v"][-1] == pytest.approx(2.0, rel=1e-12)
    assert r.energy_balance.at_events["mass"] == pytest.approx(0.5 * 4000.0 * 4.0, rel=1e-9)
    assert r.energy_balance.relative_error < 1e-9


def test_time_expression_on_an_unpickled_compiled_model_says_what_to_do(cache):
    import pickle
    cm = compile_model(pog.derive(tv_mass_graph("state")), backend="numpy", cache_dir=cache)
    again = pickle.loads(pickle.dumps(cm))          # a worker's copy: no symbolic system
    with pytest.raises(SignalError, match="does not carry its system") as err:
        simulate(again, (0, 1), inputs={"F_in": 1.0}, params={"M": "2 + t"})
    assert "compile_time_functions" in err.value.hint
    # compiled in beforehand, the copy runs without any function of time
    from pog.compile import compile_time_functions
    ready = pickle.loads(pickle.dumps(compile_time_functions(cm, {"M": "2 + t"})))
    r = simulate(ready, (0, 1), inputs={"F_in": 1.0}, rtol=1e-9, atol=1e-12)
    # state reading: (2 + t) v' = 1 − b v, v(0) = 0  →  v = (1 − (1 + t/2)^(−b)) / b
    b = 0.4
    assert r["v"][-1] == pytest.approx((1 - 1.5 ** -b) / b, rel=1e-6)
