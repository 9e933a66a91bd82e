"""Numerical failures end in located errors, and an interrupted run keeps what it computed.

Tiny models only: a mass-spring-damper ``M v' = F − F_k − b v``, ``F_k' = K v``. A NaN that
enters through an input is named (time, input, states); a chattering reset is stopped as an
event storm right where it starts; a KeyboardInterrupt (Ctrl-C) raised mid-run gives a
:class:`pog.SimulationInterruptedError` whose partial result matches the free response.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import pog
from canned import msd_graph as _msd
from pog.compile import compile_model, find_c_compiler
from pog.errors import ParameterError, SimulationInterruptedError, SolverError
from pog.simulation import Result, ZeroCrossing, simulate

M, K, B = 2.0, 50.0, 0.3
HAVE_CC = find_c_compiler() is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")

#: (method, backend, extra keywords): the scipy path, the compiled Rodas4 and the
#: trapezoidal rule (compiled and in Python)
METHOD_CASES = [
    pytest.param("Radau", "numpy", {}, id="Radau"),
    pytest.param("RK45", "numpy", {}, id="RK45"),
    pytest.param("rodas", "c", {}, id="rodas", marks=needs_cc),
    pytest.param("fixed-trapezoidal", "c", {"dt": 1e-3}, id="trap-c", marks=needs_cc),
    pytest.param("fixed-trapezoidal", "numpy", {"dt": 1e-3}, id="trap-py"),
]


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    cache = tmp_path_factory.mktemp("robustcache")
    m = pog.derive(_msd(M, K, B))
    out = {"numpy": compile_model(m, backend="numpy")}
    if HAVE_CC:
        out["c"] = compile_model(m, backend="c", cache_dir=cache)
    return out


def msd_free(t, v0):
    """Free response with v(0) = v0, F_k(0) = 0 (underdamped)."""
    a = B / (2 * M)
    wd = math.sqrt(K / M - a * a)
    return v0 * np.exp(-a * t) * (np.cos(wd * t) - a / wd * np.sin(wd * t))


# ----------------------------------------------------------------------------------------
# NaN / inf
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("method, backend, kw", METHOD_CASES)
def test_nan_input_is_named_with_time_and_states(models, method, backend, kw):
    def force(t):
        return math.nan if t > 0.5 else 0.0

    with pytest.raises(SolverError) as info:
        simulate(models[backend], (0, 1), {"v": 1.0}, inputs={"F_in": force}, method=method,
                 energy=False, **kw)
    err = info.value
    text = str(err)
    assert "non-finite" in text and "F_in" in text
    # stopped where the NaN appeared, not at the start nor after the end
    assert 0.49 <= err.time < 0.6
    assert err.states and set(err.states) <= {"v", "F_k"}
    assert err.hint and "NaN" in err.hint


def test_no_silently_wrong_trajectory_from_the_fixed_step(models):
    """The compiled trapezoidal rule used to return NaN samples as a result."""
    with pytest.raises(SolverError, match="non-finite") as info:
        simulate(models["numpy"], (0, 1), {"v": 1.0}, method="fixed-trapezoidal", dt=1e-2,
                 inputs={"F_in": lambda t: math.inf if t > 0.25 else 0.0}, energy=False)
    assert 0.25 <= info.value.time <= 0.27


# ----------------------------------------------------------------------------------------
# event storms
# ----------------------------------------------------------------------------------------

def first_crossing(cm, method):
    ev = ZeroCrossing("relay", "v - 0.1", direction=1, terminal=True)
    r = simulate(cm, (0, 1), {"v": 0.0}, inputs={"F_in": 10.0}, method=method, events=[ev],
                 rtol=1e-9, atol=1e-12, energy=False)
    return r.events[0].time


@pytest.mark.parametrize("method, backend", [("Radau", "numpy"),
                                             pytest.param("rodas", "c", marks=needs_cc)])
def test_chattering_reset_is_an_event_storm_stopped_where_it_starts(models, method, backend):
    """A reset that puts v 1e-12 below the switching level re-triggers it every ~2e-13 s
    (v' ≈ F/M = 5 m/s²): the run must stop within a few ns of the first switch with the
    event's name, not grind through 10⁵ events."""
    cm = models[backend]
    t_switch = first_crossing(cm, method)
    # v ≈ F t / M early on: the first switch is near 0.1 / 5 = 0.02 s
    assert abs(t_switch - 0.02) < 1e-3
    ev = ZeroCrossing("relay", "v - 0.1", direction=1, reset=lambda t, x: {"v": 0.1 - 1e-12})
    with pytest.raises(SolverError, match="event storm") as info:
        simulate(cm, (0, 1), {"v": 0.0}, inputs={"F_in": 10.0}, method=method, events=[ev],
                 rtol=1e-9, atol=1e-12, energy=False)
    err = info.value
    assert "'relay'" in str(err)
    assert "hysteresis" in err.hint
    assert t_switch - 1e-6 <= err.time <= t_switch + 1e-8


def test_too_many_events_in_all(models):
    """A genuine but endless sawtooth (reset to 0.05 at 0.1) is stopped by max_events."""
    ev = ZeroCrossing("saw", "v - 0.1", direction=1, reset=lambda t, x: {"v": 0.05})
    with pytest.raises(SolverError, match=r"more than 20 events \(mostly 'saw'\)") as info:
        simulate(models["numpy"], (0, 5), {"v": 0.0}, inputs={"F_in": 10.0}, method="Radau",
                 events=[ev], max_events=20, energy=False)
    assert 0 < info.value.time < 5
    ok = simulate(models["numpy"], (0, 0.1), {"v": 0.0}, inputs={"F_in": 10.0},
                  method="Radau", events=[ev], max_events=20, energy=False)
    assert 1 <= len(ok.events) <= 20


# ----------------------------------------------------------------------------------------
# Ctrl-C
# ----------------------------------------------------------------------------------------

def ctrl_c_at(t_stop):
    """An input of 0 N that raises KeyboardInterrupt once, when asked past ``t_stop``."""
    fired = []

    def force(t):
        if t > t_stop and not fired:
            fired.append(t)
            raise KeyboardInterrupt
        return 0.0
    return force


@pytest.mark.parametrize("method, backend, kw", METHOD_CASES)
def test_keyboard_interrupt_keeps_the_partial_result(models, method, backend, kw):
    """Ctrl-C at 2.5 s of a 4 s run: the samples up to there are kept (the compiled
    fixed step may lose the chunk of 1000 steps it was in)."""
    with pytest.raises(SimulationInterruptedError) as info:
        simulate(models[backend], (0, 4), {"v": 1.0}, inputs={"F_in": ctrl_c_at(2.5)},
                 method=method, rtol=1e-8, atol=1e-10, **kw)
    err = info.value
    assert isinstance(err, SolverError)
    part = err.partial
    assert isinstance(part, Result)
    assert part.stats["interrupted"] is True
    assert 1.4 < part.t[-1] <= 2.5 + 1e-9
    assert err.time == pytest.approx(part.t[-1])
    assert "interrupted" in str(err) and "t = " in str(err)
    assert np.all(np.diff(part.t) >= 0)
    # what was kept is the true free response up to there
    tol = 1e-3 if method == "fixed-trapezoidal" else 1e-5
    assert np.max(np.abs(part["v"] - msd_free(part.t, 1.0))) < tol


def test_interrupt_with_an_output_grid_keeps_grid_samples(models):
    with pytest.raises(SimulationInterruptedError) as info:
        simulate(models["numpy"], (0, 1), {"v": 1.0}, inputs={"F_in": ctrl_c_at(0.5)},
                 method="Radau", dt_out=0.01, rtol=1e-8, atol=1e-10)
    part = info.value.partial
    k = np.round(part.t / 0.01)
    assert np.allclose(part.t, 0.01 * k, atol=1e-12)
    assert part.t[0] == 0.0 and 0.4 < part.t[-1] <= 0.5
    # grid times inside the interrupted solver segment are linear between accepted steps
    assert np.max(np.abs(part["v"] - msd_free(part.t, 1.0))) < 1e-3


def test_interrupted_error_built_directly():
    err = pog.SimulationInterruptedError("simulation interrupted", time=0.25, partial=None)
    assert isinstance(err, pog.SolverError) and err.partial is None
    assert str(err) == "simulation interrupted at t = 0.25 s"


# ----------------------------------------------------------------------------------------
# output folders of hewl compare / sweep: nothing is overwritten, nothing half-written
# ----------------------------------------------------------------------------------------

def sensitivity_rows(fuel_hybrid_g):
    return [{"cycle": "realistic", "parameter": "pump_offset", "value": 0.1, "fuel_conventional_g": 100.0,
             "fuel_hybrid_g": fuel_hybrid_g, "savings_pct": 100.0 - fuel_hybrid_g,
             "fuel_hybrid_losses_g": None, "savings_losses_pct": None,
             "charge_correction_g": 0.0, "hybrid_time_REQ_s": 0.0, "hybrid_q_req_clamped": False,
             "conventional_pump_shortfall_pct": 0.0, "conventional_follows_cycle": True,
             "hybrid_follows_cycle": True}]


def test_second_compare_does_not_overwrite_the_first(tmp_path, caplog):
    hewl_cli = pytest.importorskip("hewl.cli")
    from hewl.compare import write_sensitivity

    target = str(tmp_path / "cmp")
    first = hewl_cli.output_folder(target, force=False)
    write_sensitivity(sensitivity_rows(80.0), first, figures=False)
    before = {f.name: f.read_bytes() for f in first.iterdir()}
    second = hewl_cli.output_folder(target, force=False)
    assert second != first and second.name == "cmp-2"
    # a warning of the hewl logger (the command prints it as `hewl: warning: ...`)
    assert any("--force" in r.getMessage() and r.name == "hewl" for r in caplog.records)
    write_sensitivity(sensitivity_rows(70.0), second, figures=False)
    assert {f.name: f.read_bytes() for f in first.iterdir()} == before
    assert "70.0" in (second / "sensitivity.md").read_text(encoding="utf-8")
    # no temporary file is left next to the results
    assert all(not f.name.startswith(".") for f in list(first.iterdir()) + list(second.iterdir()))
    assert hewl_cli.output_folder(target, force=True) == first


def test_sweep_folder_resumes_unfinished_and_keeps_finished_studies(tmp_path, caplog):
    hewl_cli = pytest.importorskip("hewl.cli")
    target = tmp_path / "sw"
    assert hewl_cli.sweep_folder(str(target), force=False) == target  # new
    target.mkdir()
    (target / "cases.csv").write_text("case_id\n", encoding="utf-8")
    assert hewl_cli.sweep_folder(str(target), force=False) == target  # unfinished: resume
    (target / "best.json").write_text("{}\n", encoding="utf-8")
    other = hewl_cli.sweep_folder(str(target), force=False)  # finished: kept
    assert other.name == "sw-2" and not other.exists()
    # a warning of the hewl logger (the command prints it as `hewl: warning: ...`)
    assert any("--force" in r.getMessage() and r.name == "hewl" for r in caplog.records)
    assert hewl_cli.sweep_folder(str(target), force=True) == target


# -- new values given at run time meet the checks derive made (issue: M = −2 ran) ---------------

@pytest.mark.parametrize("backend", ["numpy", "c"])
@pytest.mark.parametrize("bad,element", [({"M": -2.0}, "m"), ({"M": 0.0}, "m"),
                                         ({"b": -0.3}, "d")])
def test_run_time_values_that_break_the_physics_are_refused(bad, element, backend, tmp_path):
    """A zero or negative mass and a negative damper are refused by derive; given as
    overrides at run time (params or a parameter vector) they are refused too, naming the
    element, on every solver and in a batch."""
    from canned import msd_graph
    if backend == "c" and find_c_compiler() is None:
        pytest.skip("no C compiler")
    cm = compile_model(pog.derive(msd_graph()), backend=backend, cache_dir=tmp_path)
    inputs = {k: 0.0 for k in cm.input_names}
    for method in ("auto", "Radau", "fixed-trapezoidal"):
        with pytest.raises(ParameterError) as info:
            simulate(cm, (0, 1), {"v": 1.0}, inputs=inputs, params=bad, method=method, dt=1e-3)
        assert info.value.where == element
    with pytest.raises(ParameterError) as info:
        simulate(cm, (0, 1), {"v": 1.0}, inputs=inputs, p=cm.parameter_vector(bad))
    assert info.value.where == element
    if backend == "c":  # a batch refuses that case alone, naming the element
        br = pog.simulate_batch(cm, (0, 1), [{}, bad], inputs=inputs, dt_out=0.1)
        assert br.status == ["ok", "error"] and br.errors[1].where == element


def test_valid_run_time_values_still_run(tmp_path):
    from canned import msd_graph
    cm = compile_model(pog.derive(msd_graph()), backend="numpy", cache_dir=tmp_path)
    r = simulate(cm, (0, 1), {"v": 1.0}, inputs={k: 0.0 for k in cm.input_names},
                 params={"M": 3.0, "b": 0.0})
    assert r.energy_balance.relative_error < 1e-6
