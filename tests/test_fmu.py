"""FMI 2.0 units of pog models (pog.export.to_fmu), checked by FMPy: every unit validates with
no problem, and its Model Exchange run (FMPy's CVode integrating the unit's derivatives) and
its Co-Simulation run (pog's Rodas4 inside the unit) follow pog.simulate of the same model.

Default run: the DC motor, a closed loop with a PI, a hysteresis relay (state events) and a
time table (time events), and a rigidly reduced gear train with a time-varying ratio
r(t) (L(t), the −T1ᵀ L Ṫ1 term); each unit is built once per module. Slow tier: every
shipped example, the rigidly reduced planetary gear set and the wheel loader on the first
20 s of the paper cycle.
"""

from __future__ import annotations

import shlex
import subprocess
import zipfile

import numpy as np
import pytest

import pog
from pog.compile import find_c_compiler
from pog.export import to_fmu

try:
    import fmpy
    from fmpy.validation import validate_fmu
except ImportError:  # the refusals below need neither FMPy nor a compiler
    fmpy = None

#: what building and running a unit needs
needs_unit = pytest.mark.skipif(
    fmpy is None or find_c_compiler() is None,
    reason="FMPy is not installed (pip install fmpy: the 'test' extra)" if fmpy is None
    else "no C compiler found: an FMU needs one")


def rotor_loop():
    """J ω' = −b ω + T, T = PI(ω_ref − ω) − 4 h: a relay h (on above ω = 8, off below 3)
    and a reference from a time table (2 → 10 → 1 rad/s at t = 1 s and 2 s)."""
    from canned import rotor_graph
    from pog.blocks import PI, ClosedLoop, Gain, Hysteresis, Sum, TimeTable

    loop = ClosedLoop(pog.derive(rotor_graph(0.5, 2.0))).add(
        TimeTable("w_ref", [0, 1, 2], [2.0, 10.0, 1.0]),
        PI("pi", "w_ref", "w", K_P=5.0, K_I=0.25), Hysteresis("h", "w", 3.0, 8.0),
        Gain("dist", "h", -4.0), Sum("T", ["pi", "dist"]))
    loop.drive("T_in", "T")
    return loop


def ratio_model():
    """J1 → gear r(t) → stiff spring K → J2, reduced with K rigid: (J1 + J2 r²) ẇ1 =
    (−J2 r ṙ − b1 − b2 r²) w1 + u1 + r u2 with r = 1 + 0.5 sin 2t."""
    from test_reduce import ratio_chain

    g = ratio_chain()
    for k, v in dict(J_1=0.3, J_2=1.2, b_1=0.1, b_2=0.4, K=1e4, d=5.0).items():
        g.parameter(k, v)
    return pog.reduce_rigid(pog.derive(g), ["K"], keep=["w1"])


RATIO = {"r": "1 + 0.5*sin(2*t)"}

CASES = {
    "dc_motor": dict(model=lambda: pog.derive(pog.load_model(pog.example_path("dc_motor"))),
                     T=0.2, inputs={"V_a": 12.0, "T_L": 0.01}, x0=None, params=None),
    "loop": dict(model=rotor_loop, T=3.0, inputs=None, x0={"w": 1.0}, params=None),
    "ratio": dict(model=ratio_model, T=2.0, inputs={"u1": 1.0, "u2": -0.2}, x0=None,
                  params=RATIO),
}


@pytest.fixture(scope="module")
def units(tmp_path_factory):
    """Each case's model and its unit (Model Exchange and Co-Simulation), built once."""
    folder = tmp_path_factory.mktemp("fmu")
    out = {}
    for name, c in CASES.items():
        model = c["model"]()
        path = to_fmu(model, folder / f"{name}.fmu", inputs=c["inputs"], x0=c["x0"],
                      params=c["params"], stop_time=c["T"])
        out[name] = (model, path)
    return out


def compare(model, path, case, *, rtol=1e-10, nout=40, start=None, tol=1e-6, floor=1e-9):
    """Check that the unit's ME and CS runs deviate from pog.simulate by at most ``tol``
    times each channel's largest value, plus ``floor`` (SI units: a channel that stays at
    0, a d-axis current held at 0 by its controller, is met to CVode's absolute
    tolerance). Compared at the unit's output points, except at the events, where a
    channel jumps and a sample may show either side."""
    T = case["T"]
    grid = np.linspace(0.0, T, nout + 1)
    params = dict(case["params"] or {})
    params.update(start or {})
    ref = pog.simulate(model, (0.0, T), case["x0"], inputs=case["inputs"],
                       params=params or None, rtol=1e-10, atol=1e-12, t_eval=grid)
    events = np.array([e.time for e in ref.events])
    keep = np.array([not np.any(np.abs(events - t) <= 1e-9 * max(1.0, T)) for t in grid])
    cm = pog.compile_model(model)
    names = [*cm.state_names, *cm.output_names]
    scale = {k: np.max(np.abs(ref[k])) for k in names}
    for kind in ("ModelExchange", "CoSimulation"):
        r = fmpy.simulate_fmu(str(path), fmi_type=kind, stop_time=T, output_interval=T / nout,
                              relative_tolerance=rtol, output=names, start_values=start or {})
        t = r["time"]
        last = np.r_[t[1:] != t[:-1], True]           # one sample per time (after events)
        for k in names:
            got = np.interp(grid, t[last], r[k][last])
            dev = np.max(np.abs(got - ref[k])[keep])
            assert dev <= tol * scale[k] + floor, (kind, k, dev, scale[k])
    return ref


@pytest.mark.parametrize("name", list(CASES))
@needs_unit
def test_unit_validates_and_follows_pog_simulate(units, name):
    model, path = units[name]
    assert validate_fmu(str(path)) == []
    compare(model, path, CASES[name])


@needs_unit
def test_unit_rebuilds_from_its_sources(units, tmp_path):
    """The sources alone make the binary: built again (unoptimised, quicker to build) from
    sources/fmu.c, the unit runs as the shipped one."""
    model, path = units["dc_motor"]
    with zipfile.ZipFile(path) as z:
        z.extractall(tmp_path / "unit")
    binary = tmp_path / "unit" / "binaries" / "linux64" / "dc_motor.so"
    binary.unlink()
    subprocess.run([*shlex.split(find_c_compiler()), "-O0", "-shared", "-fPIC", "-std=c99",
                    "-fvisibility=hidden", "-o", str(binary), "fmu.c", "-lm"],
                   cwd=tmp_path / "unit" / "sources", check=True)
    a = fmpy.simulate_fmu(str(tmp_path / "unit"), fmi_type="CoSimulation", stop_time=0.2,
                          output_interval=0.01, output=["omega"])
    b = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", stop_time=0.2,
                          output_interval=0.01, output=["omega"])
    np.testing.assert_allclose(a["omega"], b["omega"], rtol=1e-12)


@needs_unit
def test_model_description_lists_variables_units_and_structure(units):
    md = fmpy.read_model_description(str(units["dc_motor"][1]))
    by = {v.name: v for v in md.modelVariables}
    assert by["omega"].causality == "local" and by["der(omega)"].derivative is by["omega"]
    assert by["V_a"].causality == "input" and float(by["V_a"].start) == 12.0
    assert by["omega_rpm"].causality == "output"
    assert by["L_a"].causality == "parameter" and by["L_a"].variability == "tunable"
    assert float(by["L_a"].start) == pytest.approx(1.2e-3)   # written "1.2 mH", SI inside
    assert by["L_a"].unit == "H"
    assert by["K_t"].unit == "kg.m2.s-2.A-1"                # N m/A, in base units
    assert by["omega"].description == "state of the inertia J (rotor)"
    assert by["omega"].unit == "1/s" and by["I_a"].unit == "A"   # from E = ½ J ω², ½ L i²
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert (units["H"].kg, units["H"].m, units["H"].s, units["H"].A) == (1, 2, -2, -2)
    # the structure from the Jacobian: dI_a/dt reads I_a, omega and V_a, not T_L
    der = {u.variable.name: {d.name for d in u.dependencies} for u in md.derivatives}
    assert der["der(I_a)"] == {"I_a", "omega", "V_a"}
    assert der["der(omega)"] == {"I_a", "omega", "T_L"}


@needs_unit
def test_events_are_indicators_and_time_events(units):
    model, path = units["loop"]
    md = fmpy.read_model_description(str(path))
    assert md.numberOfEventIndicators == 2                  # the relay's two switchings
    r = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", stop_time=3.0, output=["h"],
                          relative_tolerance=1e-10, record_events=True)
    # the relay's state h switches on and off as in pog.simulate
    ref = pog.simulate(model, (0.0, 3.0), {"w": 1.0}, rtol=1e-10, atol=1e-12)
    on = [e.time for e in ref.events if e.name.startswith("h")]
    switch = r["time"][1:][np.diff(r["h"]) != 0]
    np.testing.assert_allclose(switch, on, atol=1e-6)


@needs_unit
def test_a_terminal_zero_crossing_of_the_run_ends_the_unit_there(tmp_path):
    """pog.simulate's terminal event ω = 100 rad/s (an expression text) ends the run; the
    unit's ME (terminateSimulation) and CS (fmi2Discard, Terminated) runs end there too."""
    m = pog.derive(pog.load_model(pog.example_path("dc_motor")))
    stop = pog.ZeroCrossing("fast", "omega - 100", direction=1, terminal=True)
    inputs = {"V_a": 12.0, "T_L": 0.01}
    path = to_fmu(m, tmp_path / "m.fmu", inputs=inputs, events=[stop], stop_time=0.2)
    assert validate_fmu(str(path)) == []
    ref = pog.simulate(m, (0.0, 0.2), inputs=inputs, events=[stop], rtol=1e-10, atol=1e-12)
    t_stop = ref.t[-1]
    assert 0 < t_stop < 0.2
    for kind in ("ModelExchange", "CoSimulation"):
        r = fmpy.simulate_fmu(str(path), fmi_type=kind, stop_time=0.2, output_interval=1e-3,
                              relative_tolerance=1e-10, output=["omega"])
        assert r["time"][-1] == pytest.approx(t_stop, abs=1e-9), kind
        assert r["omega"][-1] == pytest.approx(100.0, rel=1e-7), kind


@needs_unit
def test_tunable_parameters_change_the_run_as_in_pog(units):
    model, path = units["loop"]
    ref = compare(model, path, CASES["loop"], start={"pi.K_P": 2.0})
    base = pog.simulate(model, (0.0, 3.0), {"w": 1.0}, rtol=1e-10, atol=1e-12,
                        t_eval=ref.t)
    assert np.max(np.abs(base["w"] - ref["w"])) > 0.1        # the gain matters


def test_python_functions_are_refused_before_writing(tmp_path):
    m = pog.derive(pog.load_model(pog.example_path("dc_motor")))
    out = tmp_path / "m.fmu"
    with pytest.raises(pog.FMUError, match="input 'V_a' is given as a Python function") as e:
        to_fmu(m, out, inputs={"V_a": lambda t: 12.0})
    assert e.value.where == "V_a" and e.value.hint
    with pytest.raises(pog.FMUError, match="event 'stop' is a Python event function"):
        to_fmu(m, out, events=[pog.ZeroCrossing("stop", lambda t, x: x["omega"] - 1)])
    with pytest.raises(pog.FMUError, match="event 'kick' has a reset"):
        to_fmu(m, out, events=[pog.ZeroCrossing("kick", "omega - 1",
                                                reset=lambda t, x: {"omega": 0.0})])
    with pytest.raises(pog.FMUError, match="time-varying parameter 'r' is a Python"):
        to_fmu(ratio_model(), out, params={"r": lambda t: 1.0})
    with pytest.raises(pog.FMUError, match="time-varying parameter.*r.*no value"):
        to_fmu(ratio_model(), out)
    with pytest.raises(pog.FMUError, match="unknown input 'V_x'"):
        to_fmu(m, out, inputs={"V_x": 1.0})
    with pytest.raises(pog.FMUError, match="kind"):
        to_fmu(m, out, kind="fmi3")
    with pytest.raises(pog.FMUError, match="stop_time must be a number"):
        to_fmu(m, out, stop_time="soon")
    with pytest.raises(pog.FMUError, match="is a folder"):
        to_fmu(m, tmp_path)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_hewl_export_fmu_refuses_an_existing_file(tmp_path, capsys):
    from hewl.cli import main

    out = tmp_path / "hewl.fmu"
    out.write_text("mine")
    assert main(["export-fmu", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == "mine"
    assert main(["export-fmu", "--out", str(tmp_path)]) == 2


# -- slow tier --------------------------------------------------------------------------

def _example_case(name: str) -> tuple:
    m = pog.derive(pog.load_model(pog.example_path(name)))
    names = m.symbols
    case = dict(T=0.5, inputs={names[s]: 0.5 + 0.1 * i for i, s in enumerate(m.inputs)},
                x0={names[s]: 0.1 for s in m.states},
                params={k: 10.0 for k, p in m.parameters.items()
                        if p.value is None and not p.time_varying} or None)
    return m, case


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(pog.examples()))
@needs_unit
def test_every_shipped_example(tmp_path, name):
    m, case = _example_case(name)
    path = to_fmu(m, tmp_path / f"{name}.fmu", inputs=case["inputs"], x0=case["x0"],
                  params=case["params"], stop_time=case["T"])
    assert validate_fmu(str(path)) == []
    stiff = name.startswith("planetary")   # mesh stiffnesses: CVode needs short intervals
    compare(m, path, case, nout=4000 if stiff else 40, rtol=1e-10,
            tol=1e-5 if stiff else 1e-6)


@pytest.mark.slow
@needs_unit
def test_rigidly_reduced_planetary_gear_set(tmp_path):
    m, case = _example_case("planetary_elastic")
    red = pog.reduce_rigid(m, ["K"])
    case["x0"] = None
    path = to_fmu(red, tmp_path / "planetary_rigid.fmu", inputs=case["inputs"],
                  params=case["params"], stop_time=case["T"])
    assert validate_fmu(str(path)) == []
    compare(red, path, case)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["elastic", "rigid"])
@needs_unit
def test_wheel_loader_first_20_s_of_the_paper_cycle(tmp_path, variant):
    """The closed-loop HEWL (cycle built in as time events, rule (7)'s modes as state
    events) against hewl's own run of the same loop."""
    from hewl.control import closed_loop, runtime_parameters
    from hewl.cycle import load_cycle
    from hewl.fmu import export_hewl_fmu
    from hewl.params import defaults
    from hewl.plant import plant_model
    from hewl.simulation import initial_state, strategy_from

    path = export_hewl_fmu(tmp_path / "hewl.fmu", kind=variant, stop_time=20.0, rtol=1e-8,
                           atol=1e-8)
    assert validate_fmu(str(path)) == []
    values = defaults()
    strategy = strategy_from(values)
    loop = closed_loop(plant_model(variant, values), load_cycle("paper", empty_mass=14.4e3),
                       values, strategy)
    case = dict(T=20.0, inputs=None, x0=initial_state(values, strategy),
                params=runtime_parameters(values, strategy))
    # CVode takes at most 500 steps between output points: short intervals
    compare(loop, path, case, rtol=1e-8, nout=20000, tol=1e-5, floor=1e-4)


@pytest.mark.slow
@needs_unit
def test_hewl_export_fmu_command(tmp_path, capsys):
    """``hewl export-fmu``: the unit validates, a ``--set`` value is its parameter's start
    value, and the cycle's breakpoints are its time events (no inputs)."""
    from hewl.cli import main

    out = tmp_path / "wl.fmu"
    assert main(["export-fmu", "--model", "rigid", "--kind", "cs", "--stop", "5",
                 "--set", "st.C_s=40 F", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert validate_fmu(str(out)) == []
    md = fmpy.read_model_description(str(out))
    by = {v.name: v for v in md.modelVariables}
    assert float(by["st.C_s"].start) == 40.0 and by["st.C_s"].unit == "F"
    assert md.coSimulation is not None and md.modelExchange is None
    assert not [v for v in md.modelVariables if v.causality == "input"]
    assert float(md.defaultExperiment.stopTime) == 5.0


@pytest.mark.slow
@needs_unit
def test_full_energy_matrix_with_a_time_varying_ratio(tmp_path):
    """A two-body store with a full 2×2 coefficient (L solved by its band LU in the unit),
    a gear of ratio R_q(t) = 1 + 0.5 sin 2t, a spring and quadratic drag."""
    g = pog.Graph("coupled")
    for k, v in dict(J1=0.8, J2=0.3, Jc=0.1, K=400.0, b=0.7, c_d=0.05).items():
        g.parameter(k, v)
    g.parameter("R_q", time_varying=True)
    g.add(pog.EffortSource("T", input="T_in"),
          pog.Storage("body", [["J1", "Jc"], ["Jc", "J2"]], state=["w1", "w2"], kind="flow"),
          pog.Transformer("sel", [[1], [0]]), pog.Transformer("gear", [[0, "R_q"]]),
          pog.Spring("k", "K", state="F_k"), pog.Damper("d", [["b", 0], [0, "b"]]),
          pog.Inertia("load", "J2", state="w3"), pog.QuadraticDrag("qd", "c_d"))
    g.connect("T", "sel")
    g.connect("sel", "body")
    g.connect("body", "gear")
    g.chain("gear", "k", "load")
    g.connect("body", "d")
    g.connect("load", "qd")
    m = pog.derive(g)
    case = dict(T=2.0, inputs={"T_in": 1.0}, x0=None, params={"R_q": "1 + 0.5*sin(2*t)"})
    path = to_fmu(m, tmp_path / "coupled.fmu", inputs=case["inputs"], params=case["params"],
                  stop_time=2.0, atol=1e-12)
    assert validate_fmu(str(path)) == []
    compare(m, path, case, tol=3e-6)


@pytest.mark.slow
@needs_unit
def test_a_kept_binary_that_is_not_the_recorded_one_is_built_again(tmp_path):
    m = pog.derive(pog.load_model(pog.example_path("rlc")))
    cache = tmp_path / "cache"
    first = to_fmu(m, tmp_path / "a.fmu", inputs={"V_in": 1.0}, cache_dir=cache)
    kept = list(cache.glob("fmu-*.so"))
    assert len(kept) == 1
    kept[0].write_bytes(b"not the library pog built")
    again = to_fmu(m, tmp_path / "b.fmu", inputs={"V_in": 1.0}, cache_dir=cache)
    runs = [fmpy.simulate_fmu(str(p), fmi_type="CoSimulation", stop_time=0.1,
                              output=["V_C"])["V_C"] for p in (first, again)]
    np.testing.assert_array_equal(*runs)


@needs_unit
def test_pog_export_to_fmu_writes_a_unit_that_runs_as_pog_simulate(tmp_path):
    """``pog export MODEL --to fmu --out F`` from the command line: the unit validates, its
    inputs are FMI inputs (their start values drive the run) and it follows pog.simulate."""
    from clirun import call

    from pog.cli import main
    out = tmp_path / "dc.fmu"
    code, text, err = call(main, ["export", "dc_motor", "--to", "fmu", "--out", str(out)])
    assert code == 0, err
    assert f"wrote {out}" in text
    assert validate_fmu(str(out)) == []
    model = pog.derive(pog.load_model(pog.example_path("dc_motor")))
    u = {"V_a": 12.0, "T_L": 0.01}
    grid = np.linspace(0.0, 0.2, 21)
    ref = pog.simulate(model, (0.0, 0.2), inputs=u, rtol=1e-10, atol=1e-12, t_eval=grid)
    r = fmpy.simulate_fmu(str(out), fmi_type="CoSimulation", stop_time=0.2,
                          output_interval=0.01, start_values=u, output=["omega"])
    got = np.interp(grid, r["time"], r["omega"])
    assert np.max(np.abs(got - ref["omega"])) <= 1e-6 * np.max(np.abs(ref["omega"]))
    code, _, err = call(main, ["export", "dc_motor", "--to", "fmu", "--out", str(out)])
    assert code == 2 and "--force" in err
