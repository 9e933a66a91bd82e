"""The ``pog`` command (pog.cli) and the graph pictures (pog.export.draw)."""

from __future__ import annotations

import io
import json
import os
import pathlib
import subprocess
import sys

import pytest
import sympy as sp

import pog
from pog.cli import main
from pog.export.draw import draw, layered_layout, to_dot
from pog.io import example_path, examples, load_model

EXAMPLES = sorted(examples())
ROOT = pathlib.Path(__file__).resolve().parent.parent


def run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def assert_one_line_error(code: int, err: str, *words: str) -> None:
    assert code == 2
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith("pog: error:")]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, err)


# ----------------------------------------------------------------------------------------
# derive
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", EXAMPLES)
def test_derive_every_example_in_every_format(name):
    m = pog.derive(load_model(example_path(name)))
    code, text, err = run("derive", name)
    assert code == 0, err
    for s in m.states:
        assert m.symbols[s] in text
    code, tex, err = run("derive", name, "--format", "latex")
    assert code == 0, err
    assert r"\mathbf{A}" in tex and r"\documentclass" not in tex
    code, tex, err = run("derive", name, "--format", "latex", "--standalone")
    assert code == 0, err
    assert r"\documentclass" in tex and r"\end{document}" in tex
    code, js, err = run("derive", name, "--format", "json")
    assert code == 0, err
    data = json.loads(js)
    for key in ("name", "states", "inputs", "outputs", "parameters", "L", "A", "B", "C", "D"):
        assert key in data, key
    assert data["name"] == m.name
    assert len(data["states"]) == m.n_states
    assert len(data["A"]) == m.n_states and all(len(r) == m.n_states for r in data["A"])


def test_json_matrices_are_the_hand_derived_ones():
    code, js, _ = run("derive", "dc_motor", "--format", "json")
    data = json.loads(js)
    names = {n: sp.Symbol(n) for n in ("R_a", "K_t", "b_m", "L_a", "J_m")}
    A = sp.Matrix([[pog.parse_expression(e, symbols=names, allow_unknown=False) for e in row]
                   for row in data["A"]])
    R_a, K_t, b_m = names["R_a"], names["K_t"], names["b_m"]
    assert sp.simplify(A - sp.Matrix([[-R_a, -K_t], [K_t, -b_m]])) == sp.zeros(2, 2)


def test_derive_a_model_file_by_path(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text(example_path("rlc").read_text())
    code, text, err = run("derive", str(f))
    assert code == 0, err
    assert "V_C" in text


def test_set_changes_a_value_with_or_without_unit():
    code, js, err = run("derive", "dc_motor", "--format", "json", "--set", "R_a=0.7",
                        "--set", "L_a=2 mH")
    assert code == 0, err
    params = json.loads(js)["parameters"]
    assert params["R_a"] == pytest.approx(0.7)
    assert params["L_a"] == pytest.approx(2e-3)
    # a symbolic parameter gets a value
    code, js, err = run("derive", "planetary_elastic", "--format", "json", "--set",
                        "b_ps=3 N s/m")
    assert code == 0, err
    assert json.loads(js)["parameters"]["b_ps"] == pytest.approx(3.0)


def test_set_rejects_unknown_names_and_bad_values():
    code, out, err = run("derive", "dc_motor", "--set", "R_b=1")
    assert_one_line_error(code, err, "'R_b'", "did you mean 'R_a'")
    assert out == ""
    code, _, err = run("derive", "dc_motor", "--set", "R_a=fast")
    assert_one_line_error(code, err, "R_a")
    code, _, err = run("derive", "dc_motor", "--set", "R_a=1 Ohms")
    assert_one_line_error(code, err, "unknown unit 'Ohms'")
    code, _, err = run("derive", "dc_motor", "--set", "R_a")
    assert_one_line_error(code, err, "NAME=VALUE")


def test_out_writes_and_never_overwrites_without_force(tmp_path):
    out = tmp_path / "m.json"
    code, stdout, err = run("derive", "rlc", "-f", "json", "--out", str(out))
    assert code == 0 and stdout == "", err
    first = json.loads(out.read_text())
    assert first["states"] == ["I", "V_C"]
    out.write_text("keep me")
    code, _, err = run("derive", "rlc", "--out", str(out))
    assert_one_line_error(code, err, "exists", "--force")
    assert out.read_text() == "keep me"
    code, _, err = run("derive", "rlc", "--out", str(out), "--force")
    assert code == 0, err
    assert "V_C" in out.read_text()


def test_examples_lists_every_shipped_example():
    code, out, err = run("examples")
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == len(EXAMPLES)
    for name, desc in examples().items():
        assert any(line.startswith(name) and desc in line for line in lines), name


# ----------------------------------------------------------------------------------------
# errors: one line, exit 2, never a traceback
# ----------------------------------------------------------------------------------------

def test_model_file_error_is_one_line_with_file_and_line(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[nodes.J]\ntype = "inertai"\nJ = 1\n')
    code, out, err = run("derive", str(f))
    assert_one_line_error(code, err, f"{f}:2:", "unknown node type 'inertai'",
                          "did you mean 'inertia'")
    assert out == ""


def test_derive_time_error_names_the_file_and_the_block(tmp_path):
    f = tmp_path / "rigid.toml"
    f.write_text('[nodes.T]\ntype = "effort_source"\n\n[nodes.J1]\ntype = "inertia"\nJ = 1\n'
                 '\n[nodes.J2]\ntype = "inertia"\nJ = 2\n\n[[sections]]\n'
                 'chain = ["T", "J1", "J2"]\n')
    code, _, err = run("derive", str(f))
    assert_one_line_error(code, err, f"{f}:4:", "dependent")


def test_unknown_model_and_bad_arguments():
    code, _, err = run("derive", "no_such_model")
    assert_one_line_error(code, err, "no_such_model", "examples:")
    code, _, err = run("derive", "pmsn")
    assert_one_line_error(code, err, "did you mean 'pmsm'")
    code, _, err = run("derive", "rlc", "--format", "pdf")
    assert_one_line_error(code, err, "invalid choice")
    code, _, err = run("derive", "rlc", "--standalone")
    assert_one_line_error(code, err, "--standalone")
    code, _, err = run("frobnicate")
    assert_one_line_error(code, err, "invalid choice")
    code, _, err = run()
    assert code == 2 and "Traceback" not in err


def test_help_and_version_exit_zero():
    code, out, _ = run("--version")
    assert code == 0 and pog.__version__ in out
    code, out, _ = run("derive", "--help")
    assert code == 0 and "--set NAME=VALUE" in out


def test_python_dash_m_pog_runs_and_fails_cleanly(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    ok = subprocess.run([sys.executable, "-m", "pog", "derive", "rlc"], cwd=tmp_path, env=env,
                        capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "V_C" in ok.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text('[nodes.R]\ntype = "resistor"\nR = "2*R_x"\n')
    fail = subprocess.run([sys.executable, "-m", "pog", "derive", str(bad)], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=120)
    assert fail.returncode == 2
    assert "Traceback" not in fail.stderr
    assert fail.stderr.startswith("pog: error:") and "bad.toml:3:" in fail.stderr


def python_m_pog(*argv: str, cwd: pathlib.Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pog", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_version_in_a_subprocess(tmp_path):
    done = python_m_pog("--version", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == f"pog {pog.__version__}"


def test_an_empty_model_file_is_refused(tmp_path):
    """It used to derive as a model of nothing, with exit status 0."""
    (tmp_path / "empty.toml").write_text("")
    done = python_m_pog("derive", "empty.toml", cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert_one_line_error(done.returncode, done.stderr, "empty.toml:", "defines no nodes")
    (tmp_path / "params.toml").write_text("[parameters]\nR = 1.0\n")
    for command in ("derive", "draw"):
        code, out, err = run(command, str(tmp_path / "params.toml"),
                             *(["--out", str(tmp_path / "p.png")] if command == "draw" else []))
        assert_one_line_error(code, err, "params.toml:", "no nodes: nothing to derive or draw")
        assert out == ""


def test_a_closed_pipe_ends_quietly(tmp_path):
    """``pog derive pmsm | head -1``: no traceback, no "internal error", exit 141."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "pog", "derive", "pmsm", "--format", "json"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader goes away before pog writes anything
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 141 and err == "", err


# ----------------------------------------------------------------------------------------
# draw
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_draw_command_writes_a_picture(tmp_path, suffix):
    out = tmp_path / f"pmsm{suffix}"
    code, _, err = run("draw", "pmsm", "--out", str(out), "--show-values")
    assert code == 0, err
    data = out.read_bytes()
    assert len(data) > 1000
    if suffix == ".png":
        assert data.startswith(b"\x89PNG")
    else:
        assert b"<svg" in data[:2000]
    code, _, err = run("draw", "pmsm", "--out", str(out))
    assert_one_line_error(code, err, "exists")


def test_draw_refuses_other_extensions(tmp_path):
    code, _, err = run("draw", "rlc", "--out", str(tmp_path / "x.pdf"))
    assert_one_line_error(code, err, ".png or .svg")
    with pytest.raises(pog.ModelError):
        draw(load_model(example_path("rlc")), tmp_path / "x.jpg")
    assert not (tmp_path / "x.jpg").exists()


@pytest.mark.parametrize("name", EXAMPLES)
def test_draw_every_example(tmp_path, name):
    g = load_model(example_path(name))
    fig = draw(g, tmp_path / f"{name}.png", show_values=True)
    assert (tmp_path / f"{name}.png").stat().st_size > 1000
    assert fig.axes
    fig2 = draw(g, layout="spring")
    assert fig2.axes


@pytest.mark.parametrize("name", EXAMPLES)
def test_layered_layout_is_a_bfs_from_the_sources(name):
    g = load_model(example_path(name))
    pos = layered_layout(g)
    assert set(pos) == set(g.nx.nodes)
    assert pos == layered_layout(g)  # deterministic
    col = {n: round(x / 2.4) for n, (x, _) in pos.items()}
    for b in g.blocks:
        if b.role == "source":
            assert col[b.name] == 0
    for s in g.sections:  # BFS layers of neighbours differ by at most one
        assert abs(col[s.src] - col[s.dst]) <= 1
    # no two blocks on one spot
    assert len({(round(x, 6), round(y, 6)) for x, y in pos.values()}) == len(pos)


def test_to_dot_has_every_block_and_section():
    g = load_model(example_path("two_inertia_shaft"))
    dot = to_dot(g)
    assert dot.startswith('digraph "two_inertia_shaft" {') and dot.rstrip().endswith("}")
    for b in g.blocks:
        assert f'"{b.name}" [shape=' in dot
    for s in g.sections:
        assert f'"{s.src}" -> "{s.dst}" [label="{s.name}"]' in dot
    assert "shape=diamond" in dot and "shape=box" in dot and "shape=circle" in dot
