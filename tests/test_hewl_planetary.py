"""The HEWL planetary gear set (models/hewl) and ``hewl equations planetary``."""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np
import pytest
import sympy as sp

import pog

try:
    import hewl  # noqa: F401
except ImportError:  # not installed: use the source tree
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "models"))

from hewl.cli import main
from hewl.planetary import KEEP, UNLOADED, planetary_gear_set, planetary_model
from clirun import call

NOTES_L1 = {0.076: [[2.94037, -2.09617], [-2.09617, 4.06510]],
            0.075: [[2.86473, -2.06859], [-2.06859, 4.06510]]}


def run(*argv: str) -> tuple[int, str, str]:
    """``hewl ARGV``: exit code, stdout, stderr (argparse's own errors exit through
    SystemExit, with code 2)."""
    return call(main, argv)


def num(M, vals) -> np.ndarray:
    return np.array(sp.Matrix(M).xreplace(vals).evalf(), dtype=float)


def test_radius_matrix_is_the_papers():
    rc, rp, rs, rr1, rr2, ra1, ra2, rm = sp.symbols("r_c r_p r_s r_r1 r_r2 r_a1 r_a2 r_m")
    R = sp.Matrix([[rc, -rp, -rs, 0, 0, 0], [rc, rp, 0, -rr1, 0, 0],
                   [0, 0, 0, -rr2, -ra1, 0], [0, 0, 0, 0, -ra2, -rm]])
    assert planetary_gear_set().radius_matrix() == R


def test_defaults_follow_table_I_and_the_notes():
    gs = planetary_gear_set()
    p = gs.parameters
    assert p["r_c"].value == pytest.approx(0.076) and p["r_c"].unit == "cm"
    assert p["r_r1"].value == pytest.approx(0.11)
    # the machines' rotors are part of the sun and of gear m (Table I)
    assert p["J_s"].value == pytest.approx(0.67e-3 + 0.22)
    assert p["J_m"].value == pytest.approx(0.45e-3 + 0.22)
    assert all(p[f"b_{b}"].value == pytest.approx(1e-3) for b in "cpsram")
    assert "Table I" in p["J_c"].description and "notes" in p["r_c"].description


def test_reduced_model_is_eq_4_with_the_notes_numbers():
    red = planetary_model(reduced=True)
    assert [s.name for s in red.states] == ["w_c", "w_r"]
    assert np.allclose(num(red.L, red.values()), NOTES_L1[0.076], atol=6e-6)
    A1 = num(red.A, red.values())
    assert np.all(np.linalg.eigvalsh((A1 + A1.T) / 2) < 0)
    assert red.check_passivity().passive is True


def test_printed_r_c_is_refused_unless_overridden():
    with pytest.raises(pog.GeometryError, match="r_c = r_p \\+ r_s"):
        planetary_model({"r_c": 0.075})
    red = planetary_model({"pg.r_c": "7.5 cm"}, reduced=True, check_geometry=False)
    assert np.allclose(num(red.L, red.values()), NOTES_L1[0.075], atol=6e-6)


def test_steady_state_torques_eq_5():
    gs = planetary_gear_set()
    eqs = gs.steady_state(list(KEEP), unloaded=list(UNLOADED))
    Tc, Ts, Tr, Tm = sp.symbols("T_c T_s T_r T_m")
    rc, rs, rr1, rr2, ra1, ra2, rm = sp.symbols("r_c r_s r_r1 r_r2 r_a1 r_a2 r_m")
    hand = [Tc + 2 * rc / rs * Ts, -rr1 / rs * Ts + Tr + ra2 * rr2 / (ra1 * rm) * Tm]
    assert [sp.simplify(e.lhs - h) for e, h in zip(eqs, hand)] == [0, 0]


def test_cli_text_elastic_and_reduced():
    code, out, err = run("equations", "planetary")
    assert code == 0 and err == ""
    assert "F_ps" in out and "K_ps" in out
    code, out, err = run("equations", "planetary", "--reduced")
    assert code == 0 and err == ""
    assert "w_c" in out and "w_r" in out and "10 → 2" in out and "F_ps" not in out.split(
        "rigid reduction")[0]


def test_cli_json_has_the_pog_derive_keys():
    pytest.importorskip("pog.export.jsonfmt")
    code, out, _ = run("equations", "planetary", "--reduced", "--format", "json")
    assert code == 0
    data = json.loads(out)
    for key in ("name", "states", "inputs", "outputs", "parameters", "L", "A", "B", "C", "D"):
        assert key in data
    assert data["states"] == ["w_c", "w_r"]
    syms = {k: sp.Symbol(k) for k in data["parameters"]}
    vals = {sp.Symbol(k): v for k, v in data["parameters"].items() if v is not None}
    L = [[float(pog.parse_expression(e, symbols=syms).xreplace(vals)) for e in row]
         for row in data["L"]]
    assert np.allclose(L, NOTES_L1[0.076], atol=6e-6)


def test_cli_set_and_geometry_errors():
    code, out, err = run("equations", "planetary", "--set", "r_c=0.075")
    assert code == 2 and out == ""
    assert err.startswith("hewl: error:") and "r_c = 7.5 cm" in err and "7.6 cm" in err
    assert err.count("\n") == 1
    pytest.importorskip("pog.export.jsonfmt")
    code, out, err = run("equations", "planetary", "--reduced", "--format", "json",
                         "--set", "J_c=0.05")
    assert code == 0
    assert json.loads(out)["parameters"]["J_c"] == pytest.approx(0.05)


def test_cli_mistakes_are_one_line_exit_2():
    # mistakes in the model or its values: pog.ModelError → one line "hewl: error: ..."
    for argv, text in ((["equations", "planetary", "--set", "r_cc=0.1"], "did you mean"),
                       (["equations", "planetary", "--set", "r_c"], "NAME=VALUE"),
                       (["equations", "planetary", "--set", "J_c=-1"], "J_c")):
        code, out, err = run(*argv)
        assert code == 2, argv
        assert err.startswith("hewl: error:") and err.count("\n") == 1 and text in err, err
    # mistakes on the command line itself: argparse's usage message, exit 2
    for argv in (["equations", "gearbox"], ["equations", "planetary", "--format", "xml"]):
        code, out, err = run(*argv)
        assert code == 2 and "invalid choice" in err and "Traceback" not in err


def test_cli_latex():
    pytest.importorskip("pog.export.latex")
    code, out, _ = run("equations", "planetary", "--reduced", "--format", "latex")
    assert code == 0 and "\\begin{equation}" in out
    # the paper's eq. (4) writes the kept speeds as omega_c, omega_r
    assert r"\omega_{c}" in out and r"\omega_{r}" in out and "J_{c}" in out
