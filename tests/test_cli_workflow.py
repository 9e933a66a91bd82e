"""``pog reduce``, ``pog simulate``, ``pog linearize`` and ``pog export`` on the shipped
examples: the physics of what they print and write, and one-line errors for bad options."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

import pog
from pog.cli import main

control = pytest.importorskip("control")

R, K, B_M = 0.5, 0.05, 1e-5  # dc_motor.toml


def run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def one_line_error(argv, *words):
    code, out, err = run(*argv)
    lines = [ln for ln in err.splitlines() if ln.startswith("pog: error:")]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, (code, err)
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def omega_steady(V, T_L=0.0):
    """L İ = −R I − K ω + V, J ω̇ = K I − b ω − T_L at rest: ω = (K V − R T_L)/(R b + K²)."""
    return (K * V - R * T_L) / (R * B_M + K**2)


def test_reduce_two_inertia_shaft():
    code, out, _ = run("reduce", "two_inertia_shaft", "--rigid", "shaft")
    assert code == 0 and "rigid reduction: 3 → 1 states" in out
    code, out, _ = run("reduce", "two_inertia_shaft", "--rigid", "shaft", "--keep", "w_1",
                       "--format", "json")
    data = json.loads(out)
    assert code == 0 and data["states"] == ["w_1"]
    # no elastic element stiff enough: the model is unchanged, and says so
    code, out, _ = run("reduce", "dc_motor", "--above", "1000")
    assert code == 0 and "no elastic element has a local mode above 1000 rad/s" in out


def test_reduce_errors():
    one_line_error(["reduce", "dc_motor"], "reduce needs --rigid")
    one_line_error(["reduce", "two_inertia_shaft", "--rigid", "shft"], "shft")
    one_line_error(["linearize", "two_inertia_shaft", "--keep", "w_1"], "--keep applies")
    one_line_error(["reduce", "two_inertia_shaft", "--rigid", "shaft", "--above", "1"],
                   "not both")


@pytest.fixture(scope="module")
def dc_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dc") / "run"
    code, text, err = run("simulate", "dc_motor", "--t-end", "0.3", "--input", "V_a=12",
                          "--input", "T_L=step(0.15, 0.01)", "--out", str(out))
    assert code == 0, err
    return out, text


def test_simulate_writes_table_plot_and_balance(dc_run):
    out, text = dc_run
    with open(out / "result.csv", newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    assert head[:5] == ["t [s]", "I_a [A]", "omega [rad/s]", "V_a [V]", "T_L [N m]"]
    data = np.array(rows[1:], dtype=float)
    t, omega, T_L = data[:, 0], data[:, 2], data[:, 4]
    # before the load step the motor runs at its no-load speed, after it at the loaded one
    assert omega[np.searchsorted(t, 0.149)] == pytest.approx(omega_steady(12), rel=1e-4)
    assert omega[-1] == pytest.approx(omega_steady(12, 0.01), rel=1e-4)
    assert T_L[t < 0.15].max() == 0 and T_L[t > 0.151].min() == 0.01
    balance = json.loads((out / "energy.json").read_text())
    assert balance["relative_error"] < 1e-4
    assert balance["supplied_J"]["TL"] < 0  # the load takes power out
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "energy balance" in text and "closure error" in text
    # the folder is not overwritten without --force
    one_line_error(["simulate", "dc_motor", "--t-end", "0.1", "--out", str(out)], "--force")


def test_simulate_inputs_from_a_table(tmp_path):
    """A ramp as a table gives the run of the same ramp as an expression."""
    table = tmp_path / "u.csv"
    table.write_text("t [s],V_a [V]\n0,0\n0.1,12\n0.2,12\n")
    runs = []
    for how in (["--inputs", str(table)], ["--input", "V_a=ramp(0, 120) - ramp(0.1, 120)"]):
        out = tmp_path / how[0].strip("-")
        code, _, err = run("simulate", "dc_motor", "--t-end", "0.2", *how, "--input" if
                           how[0] == "--inputs" else "--x0", "T_L=0" if how[0] == "--inputs"
                           else "omega=0", "--out", str(out), "--plot", "omega,V_a")
        assert code == 0, err
        runs.append(np.loadtxt(out / "result.csv", delimiter=",", skiprows=1))
    assert np.allclose(runs[0][:, 2], runs[1][:, 2], rtol=1e-5, atol=1e-6)


def test_simulate_errors(tmp_path):
    base = ["simulate", "dc_motor", "--t-end", "0.1"]
    one_line_error(base + ["--input", "V_b=12"], "--input V_b", "no input 'V_b'", "V_a")
    one_line_error(base + ["--input", "V_a=12*x"], "--input V_a")
    one_line_error(base + ["--input", "V_a=step(1)"], "--input V_a: step() takes two numbers")
    one_line_error(base + ["--input", "V_a"], "--input 'V_a': expected NAME=VALUE")
    one_line_error(base + ["--x0", "omga=1"], "no state 'omga'", "omega")
    one_line_error(base + ["--input", "V_a=1", "--plot", "I_b"], "--plot", "I_a")
    bad = tmp_path / "bad.csv"
    bad.write_text("t,V_a\n0,1\n0.1,x\n")
    one_line_error(base + ["--inputs", str(bad)], "bad.csv:3", "not a number")
    one_line_error(["simulate", "dc_motor", "--t-end", "-1"], "--t-end")
    one_line_error(base + ["--dt-out", "0"], "--dt-out 0")
    one_line_error(base + ["--x0", "omega=inf"], "--x0", "not finite")


def test_linearize_pmsm_at_speed_has_the_coupling():
    code, out, _ = run("linearize", "pmsm", "--at", "V_q=10", "--steady", "--format", "json")
    assert code == 0
    data = json.loads(out)
    m = pog.derive(pog.load_model(pog.example_path("pmsm")))
    x0 = m.steady_state({"V_q": 10.0})
    assert data["operating_point"]["states"] == pytest.approx(x0)
    poles = np.sort_complex(np.linalg.eigvals(m.linearize(x0, {"V_q": 10}).to_scipy().A))
    assert np.allclose([complex(*p) for p in data["poles"]], poles, rtol=1e-9)
    code, out, _ = run("linearize", "dc_motor", "--at", "V_a=12", "--steady")
    assert code == 0 and f"omega = {omega_steady(12):.9g}" in out and "poles (1/s)" in out
    one_line_error(["linearize", "pmsm", "--at", "w=1"], "--at w", "w_m")
    one_line_error(["linearize", "pmsm", "--at", "w_m=fast"], "not a number")
    one_line_error(["linearize", "pmsm", "--at", "w_m=nan"], "--at", "not finite")
    one_line_error(["linearize", "two_inertia_shaft", "--at", "T_m=1", "--steady"],
                   "no steady state found", "w_1")


def test_export_formats():
    code, out, _ = run("export", "two_inertia_shaft", "--to", "control")
    assert code == 0 and "States (3): ['w_1', 'T_k', 'w_2']" in out and "poles:" in out
    code, out, _ = run("export", "dc_motor", "--to", "scipy")
    data = json.loads(out)
    ss = pog.derive(pog.load_model(pog.example_path("dc_motor"))).to_scipy()
    assert np.allclose(data["A"], ss.A) and data["states"] == ["I_a", "omega"]
    code, out, _ = run("export", "dc_motor", "--to", "json")
    assert code == 0 and pog.model_from_json(json.loads(out)).n_states == 2
    one_line_error(["export", "pmsm", "--to", "control"], "not linear", "--at")
    code, out, _ = run("export", "pmsm", "--to", "control", "--at", "V_q=10", "--steady")
    assert code == 0 and "States (3): ['I_d', 'I_q', 'w_m']" in out


def test_export_does_not_overwrite(tmp_path):
    target = tmp_path / "m.json"
    target.write_text("mine")
    one_line_error(["export", "dc_motor", "--to", "json", "--out", str(target)], "--force")
    assert target.read_text() == "mine"


def test_a_file_format_is_one_entry_of_the_table(tmp_path, monkeypatch):
    """A binary format (an FMU, later) is one ``Exporter(file=...)``: it needs ``--out``,
    is written atomically, and never over an existing file without ``--force``."""
    from pog.cli import workflow

    def write(model, path, args):
        path.write_bytes(f"{model.name}:{model.n_states}".encode())

    monkeypatch.setitem(workflow.EXPORTERS, "fake",
                        workflow.Exporter("a test format", file=write, suffix=".bin"))
    one_line_error(["export", "dc_motor", "--to", "fake"], "--out FILE.bin")
    target = tmp_path / "m.bin"
    code, out, _ = run("export", "dc_motor", "--to", "fake", "--out", str(target))
    assert code == 0 and target.read_bytes() == b"dc_motor:2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.bin"]
    one_line_error(["export", "dc_motor", "--to", "fake", "--out", str(target)], "--force")
