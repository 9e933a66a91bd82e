"""Small inputs that ask for unbounded work are measured first and refused (pog.limits):
the memory of a run's output, the includes of a model file, non-regular or huge files, the
cases of a study; and every solver stops at its wall-time and step budgets with the partial
result. What would hang or exhaust memory before the fix runs in a subprocess with a
timeout."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import pog
from pog.io import example_path, load_model, loads_model
from pog.limits import limit
from pog.study import grid, samples

ROOT = pathlib.Path(__file__).resolve().parent.parent


def load_in_subprocess(*paths: pathlib.Path, timeout: float = 60) -> str:
    """What loading each model file prints in a fresh interpreter: its ModelFileError (a
    hang or a crash fails the test)."""
    done = python(f"""
        import pog
        from pog.io import load_model
        for path in {[str(p) for p in paths]!r}:
            try:
                load_model(path)
            except pog.ModelFileError as exc:
                print(exc)
        """, timeout=timeout)
    assert done.returncode == 0, done.stderr
    return done.stdout


def python(code: str, *, timeout: float = 120, env: dict | None = None,
           cwd: pathlib.Path | None = None) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter (this checkout first on the path)."""
    path = os.pathsep.join([str(ROOT), str(ROOT / "models"), os.environ.get("PYTHONPATH", "")])
    full = dict(os.environ, PYTHONPATH=path, **(env or {}))
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=full, cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def motor():
    return pog.compile_model(pog.derive(load_model(example_path("dc_motor"))))


INPUTS = {"V_a": 1.0, "T_L": 0.0}


# -- output memory --------------------------------------------------------------------

def test_a_nanosecond_output_interval_is_refused_before_it_is_allocated():
    """dt_out = 1e-9 over 10 s asks for 10¹⁰ samples: refused at once (before the fix the
    grid alone took 80 GB)."""
    done = python("""
        import pog
        from pog.io import example_path, load_model
        cm = pog.compile_model(pog.derive(load_model(example_path("dc_motor"))))
        try:
            pog.simulate(cm, (0, 10), inputs={"V_a": 1, "T_L": 0}, dt_out=1e-9)
        except pog.ModelError as exc:
            print("refused:", exc.where, exc)
        """, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "refused: dt_out" in done.stdout
    assert "1e+10 samples" in done.stdout and "POG_MAX_OUTPUT_MEMORY" in done.stdout


def test_the_output_limit_is_the_environment_variable(motor, monkeypatch):
    monkeypatch.setenv("POG_MAX_OUTPUT_MEMORY", "100k")
    with pytest.raises(pog.ModelError, match=r"output would take about .*above the limit of "
                                             r"100\.0 kB") as e:
        pog.simulate(motor, (0, 1), inputs=INPUTS, dt_out=1e-3)
    assert e.value.where == "dt_out" and "coarser dt_out" in e.value.hint
    with pytest.raises(pog.ModelError, match="output would take") as e:
        pog.simulate(motor, (0, 1), inputs=INPUTS, t_eval=np.linspace(0, 1, 5000))
    assert e.value.where == "t_eval"
    res = pog.simulate(motor, (0, 1), inputs=INPUTS, dt_out=0.1)  # 11 samples fit
    assert len(res.t) == 11
    monkeypatch.setenv("POG_MAX_OUTPUT_MEMORY", "1G")
    assert len(pog.simulate(motor, (0, 1), inputs=INPUTS, dt_out=1e-3).t) == 1001


def test_the_fixed_step_rule_counts_every_step_it_keeps(motor, monkeypatch):
    monkeypatch.setenv("POG_MAX_OUTPUT_MEMORY", "1M")
    with pytest.raises(pog.ModelError, match="output would take") as e:
        pog.simulate(motor, (0, 1), inputs=INPUTS, method="fixed-trapezoidal", dt=1e-5,
                     dt_out=0.5)
    assert e.value.where == "dt"


def test_a_malformed_limit_is_named(monkeypatch):
    monkeypatch.setenv("POG_MAX_CASES", "many")
    with pytest.raises(pog.ModelError, match="POG_MAX_CASES='many' is not a positive"):
        limit("POG_MAX_CASES")
    monkeypatch.setenv("POG_MAX_CASES", "2k")
    assert limit("POG_MAX_CASES") == 2048


def test_a_day_long_cycle_is_refused_by_hewl_simulate(tmp_path):
    """A valid 3-line cycle of 86 400 s needed 14 GB: now one line and exit 2, with the
    estimate, before the run."""
    cycle = tmp_path / "day.csv"
    cycle.write_text("t [s], v [km/h]\n0, 0\n86400, 0\n")
    path = os.pathsep.join([str(ROOT), str(ROOT / "models"), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path, POG_MAX_OUTPUT_MEMORY="2G")
    done = subprocess.run([sys.executable, "-m", "hewl", "simulate", "--cycle", str(cycle),
                           "--out", str(tmp_path / "out"), "--no-figures"], env=env,
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert "output would take about" in lines[0] and "8.64e+06 samples" in lines[0]


# -- wall time and step budgets -------------------------------------------------------

WALL = """
import json, pog
from pog.io import example_path, load_model
cm = pog.compile_model(pog.derive(load_model(example_path("dc_motor"))))
out = {}
for method, span, kw in METHODS:
    try:
        pog.simulate(cm, span, inputs={"V_a": 1, "T_L": TL}, method=method, **kw)
        out[method] = None
    except pog.SolverError as exc:
        p = exc.partial
        out[method] = dict(message=str(exc), time=exc.time, n=len(p.t), t_last=float(p.t[-1]),
                           stopped=p.stats["stopped"], finite=bool(
                               all(abs(v).max() < 1e300 for v in p.channels.values())))
print(json.dumps(out))
"""


def _stopped(methods: str, tl: str = "0") -> dict:
    code = WALL.replace("METHODS", methods).replace("TL", tl)
    done = python(code, timeout=240)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_every_solver_stops_at_its_wall_time_with_the_partial_result():
    """A run that would take hours stops after max_wall_time = 0.5 s on every solver,
    with the samples up to there (before, scipy kept going for minutes)."""
    methods = """[
        ("RK45", (0, 1e4), dict(rtol=1e-12, atol=1e-14, dt_out=1.0, max_wall_time=0.5)),
        ("Radau", (0, 1e4), dict(rtol=1e-12, atol=1e-14, max_step=1e-4, dt_out=1.0,
                                 max_wall_time=0.5)),
        ("BDF", (0, 1e4), dict(max_step=1e-4, dt_out=1.0, max_wall_time=0.5)),
        ("LSODA", (0, 1e4), dict(max_step=1e-4, dt_out=1.0, max_wall_time=0.5)),
        ("rodas", (0, 1e4), dict(max_step=1e-6, dt_out=1.0, max_wall_time=0.5,
                                 max_steps=10**9)),
        # the compiled fixed step keeps all its steps: few, and a shorter budget
        ("fixed-trapezoidal", (0, 20), dict(dt=1e-5, dt_out=1.0, max_wall_time=0.1,
                                            max_steps=10**9)),
    ]"""
    out = _stopped(methods)
    for method, r in out.items():
        assert r is not None, f"{method} ran 1e4 s to the end within the budget"
        assert "simulation stopped: wall time above" in r["message"], (method, r)
        assert r["stopped"].startswith("wall time above"), method
        assert r["n"] >= 1 and r["t_last"] <= r["time"] + 1e-9 and r["finite"], (method, r)


def test_the_python_fixed_step_and_scipy_stop_at_max_steps_with_the_partial_result():
    methods = """[
        ("RK45", (0, 1e3), dict(dt_out=0.01, max_steps=3000)),
        ("Radau", (0, 1e3), dict(max_step=1e-3, dt_out=0.01, max_steps=3000)),
        ("fixed-trapezoidal", (0, 1e3), dict(dt=1e-3, max_steps=10**9, max_wall_time=0.5)),
    ]"""
    out = _stopped(methods, tl="lambda t: 0.0")  # a function: the Python step
    for method in ("RK45", "Radau"):
        r = out[method]
        assert "more than 3000 right-hand-side evaluations" in r["message"], r
        assert r["n"] > 1 and 0 < r["t_last"] < 1e3
    assert "wall time above" in out["fixed-trapezoidal"]["message"]
    assert out["fixed-trapezoidal"]["n"] > 1


# -- includes and files -----------------------------------------------------------------

LEAF = '[nodes.R]\ntype = "resistor"\nR = 1\n[nodes.V]\ntype = "effort_source"\n'


def test_includes_doubling_fifteen_deep_are_refused_naming_the_chain(tmp_path):
    """15 two-line files each including the previous twice ask for 2¹⁵ copies."""
    (tmp_path / "m0.toml").write_text(LEAF)
    for i in range(1, 16):
        (tmp_path / f"m{i}.toml").write_text(f'[include.a]\nfile = "m{i - 1}.toml"\n'
                                             f'[include.b]\nfile = "m{i - 1}.toml"\n')
    out = load_in_subprocess(tmp_path / "m15.toml", timeout=120)
    assert "more than 1000 included files" in out
    assert "include chain m15.toml → m14.toml" in out and "POG_MAX_INCLUDES" in out


def test_include_depth_is_limited(tmp_path, monkeypatch):
    (tmp_path / "c0.toml").write_text(LEAF)
    for i in range(1, 6):
        (tmp_path / f"c{i}.toml").write_text(f'[include.a]\nfile = "c{i - 1}.toml"\n')
    assert "a.a.a.a.a.R" in [b.name for b in load_model(tmp_path / "c5.toml").blocks]
    monkeypatch.setenv("POG_MAX_INCLUDE_DEPTH", "3")
    with pytest.raises(pog.ModelFileError, match="includes nested 4 deep, more than 3") as e:
        load_model(tmp_path / "c5.toml")
    assert e.value.file.endswith("c2.toml") and e.value.line == 2
    assert "c5.toml → c4.toml → c3.toml → c2.toml → c1.toml" in str(e.value)


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_an_include_of_a_device_is_refused_unread(tmp_path, device):
    if not os.path.exists(device):
        pytest.skip(f"no {device}")
    (tmp_path / "m.toml").write_text(f'[include.z]\nfile = "{device}"\n')
    out = load_in_subprocess(tmp_path / "m.toml")
    assert f"m.toml:2:1: include 'z': '{device}' is a device, not a regular file" in out


def test_an_include_of_a_pipe_or_folder_is_refused(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    (tmp_path / "sub").mkdir()
    (tmp_path / "p.toml").write_text('[include.z]\nfile = "pipe"\n')
    (tmp_path / "d.toml").write_text('[include.z]\nfile = "sub"\n')
    out = load_in_subprocess(tmp_path / "p.toml", tmp_path / "d.toml")
    assert "'pipe' is a pipe or socket, not a regular file" in out
    assert "'sub' is a folder, not a regular file" in out


def test_model_files_over_the_size_limit_are_refused(tmp_path, monkeypatch):
    big = tmp_path / "big.toml"
    big.write_text(LEAF + "# " + "x" * 4000 + "\n")
    (tmp_path / "top.toml").write_text('[include.b]\nfile = "big.toml"\n')
    assert "b.R" in [b.name for b in load_model(tmp_path / "top.toml").blocks]
    monkeypatch.setenv("POG_MAX_MODEL_BYTES", "2k")
    with pytest.raises(pog.ModelFileError, match=r"the model file has 4\.0 kB; it exceeds "
                                                 r"the limit of 2\.0 kB"):
        load_model(big)
    with pytest.raises(pog.ModelFileError, match=r"include 'b': 'big.toml' has 4\.0 kB"):
        load_model(tmp_path / "top.toml")
    with pytest.raises(pog.ModelFileError, match=r"include 'b': 'big.toml' has 4\.0 kB"):
        loads_model((tmp_path / "top.toml").read_text(), source=str(tmp_path / "x.toml"))


def test_the_included_files_share_one_size_budget(tmp_path, monkeypatch):
    (tmp_path / "leaf.toml").write_text(LEAF + "#" * 600 + "\n")
    (tmp_path / "top.toml").write_text("".join(f'[include.i{k}]\nfile = "leaf.toml"\n'
                                               for k in range(4)))
    monkeypatch.setenv("POG_MAX_MODEL_BYTES", "2k")
    with pytest.raises(pog.ModelFileError, match="read before exceed the limit of 2.0 kB"):
        load_model(tmp_path / "top.toml")


# -- study spaces -----------------------------------------------------------------------

def test_a_grid_of_a_trillion_cases_is_refused_before_it_is_built():
    done = python("""
        import numpy as np
        import pog
        from pog.study import grid
        try:
            grid({"a": np.linspace(30, 70, 1000000), "b": np.linspace(10, 30, 1000000)})
        except pog.StudyError as exc:
            print(exc)
        """, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "has 1,000,000,000,000 cases, more than the limit of 1,000,000" in done.stdout
    assert "POG_MAX_CASES=1000000000000" in done.stdout


def test_the_case_limit_is_configurable(monkeypatch):
    monkeypatch.setenv("POG_MAX_CASES", "10")
    assert len(grid({"a": [1, 2], "b": [1, 2, 3, 4, 5]})) == 10
    with pytest.raises(pog.StudyError, match=r"a \(2\) × b \(6\) has 12 cases"):
        grid({"a": [1, 2], "b": [1, 2, 3, 4, 5, 6]})
    with pytest.raises(pog.StudyError, match="the sample has 11 cases"):
        samples({"a": (0, 1)}, 11, seed=0)


def test_hewl_sweep_of_a_trillion_cases_is_one_line(tmp_path):
    path = os.pathsep.join([str(ROOT), str(ROOT / "models"), os.environ.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-m", "hewl", "sweep",
                           "--param", "st.C_s=30:70:1000000",
                           "--param", "Delta_T=10:30:1000000", "--out", str(tmp_path / "s")],
                          env=dict(os.environ, PYTHONPATH=path), cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "1,000,000,000,000 cases" in done.stderr and "POG_MAX_CASES" in done.stderr


def test_a_fixed_step_run_ended_by_a_terminal_event_has_no_samples_after_it(motor):
    """Found by the wall-time test: the fixed step resampled a run stopped early onto the
    whole output grid, holding the last state to t1 (samples that were never computed)."""
    stop = pog.ZeroCrossing("stop", lambda t, x: t - 0.35, terminal=True)
    fixed = pog.simulate(motor, (0, 1), inputs=INPUTS, method="fixed-trapezoidal", dt=1e-3,
                         dt_out=0.1, events=[stop])
    radau = pog.simulate(motor, (0, 1), inputs=INPUTS, method="Radau", dt_out=0.1,
                         events=[stop])
    assert fixed.t[-1] <= 0.35 and np.allclose(fixed.t, radau.t)
    assert np.allclose(fixed["omega"], radau["omega"], rtol=1e-3, atol=1e-6)
