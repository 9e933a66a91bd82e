"""Tests of the export layer (pog.export): JSON, LaTeX, text and numeric LTI.

Models: the DC motor, the elastic planetary gear set of the paper's eq. (2), a PMSM whose
d-q coupling ``p² w_m L_se`` is a state-modulated gyrator with the quadratic Joule-loss
term ``R_sq sgn(I_q) I_q²`` and a Coulomb friction, a composed drive with scoped names and
time-varying parameters, and a long chain of inertias and springs.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg
import sympy as sp

import pog
from pog.export import (model_from_json, to_control, to_json, to_latex, to_scipy, to_text)
from pog.export.jsonfmt import KEYS
from pog.export.latex import DENSE_LIMIT, latex_name
from pog.export.lti import OptionalDependencyError

S = sp.Symbol


# -- models -------------------------------------------------------------------------------


def dc_motor_graph() -> pog.Graph:
    g = pog.Graph("dc_motor")
    g.parameter("R_a", "0.5 Ohm", description="armature resistance")
    g.parameter("L_a", "1.5 mH", description="armature inductance")
    g.parameter("K_t", 0.05, unit="Nm/A", description="torque constant")
    g.parameter("J_m", "2e-4 kg m^2", description="rotor inertia")
    g.parameter("b_m", 1e-4, description="viscous friction")
    g.add(pog.EffortSource("V", input="V_a"),
          pog.Inductor("La", "L_a", state="I_a"),
          pog.Resistor("Ra", "R_a"),
          pog.Gyrator("Kt", "K_t"),
          pog.Inertia("J", "J_m", state="omega"),
          pog.Damper("b", "b_m"))
    g.connect("V", "La")
    g.connect("La", "Ra")
    g.connect("La", "Kt")
    g.chain("Kt", "J", "b")
    return g


BODIES = ["c", "p", "s", "r", "a", "m"]
MESHES = ["ps", "pr", "ra", "am"]
RADII = {"r_c": 0.076, "r_p": 0.025, "r_s": 0.051, "r_r1": 0.101, "r_r2": 0.12,
         "r_a1": 0.05, "r_a2": 0.04, "r_m": 0.03}


def radius_matrix() -> sp.Matrix:
    r = {k: S(k) for k in RADII}
    return sp.Matrix([[r["r_c"], -r["r_p"], -r["r_s"], 0, 0, 0],
                      [r["r_c"], r["r_p"], 0, -r["r_r1"], 0, 0],
                      [0, 0, 0, -r["r_r2"], -r["r_a1"], 0],
                      [0, 0, 0, 0, -r["r_a2"], -r["r_m"]]])


def planetary_graph() -> pog.Graph:
    """The elastic planetary gear set of eq. (2): six bodies ``J`` with bearing friction
    ``B_J``, four mesh springs ``K`` with mesh damping ``B_K``, radius matrix ``R``."""
    g = pog.Graph("planetary")
    for b, J in zip(BODIES, [0.047, 0.01, 0.67e-3, 0.9, 0.02, 0.45e-3]):
        g.parameter(f"J_{b}", J, unit="kg m^2", description=f"inertia of body {b}")
        g.parameter(f"b_{b}", 1e-3, unit="N m s/rad")
    for k in MESHES:
        g.parameter(f"K_{k}", 1e8, unit="N/m")
        g.parameter(f"b_{k}", 100.0, unit="N s/m")
    for k, v in RADII.items():
        g.parameter(k, v * 100, unit="cm")
    g.add(pog.EffortSource("T", input=[f"T_{b}" for b in BODIES]),
          pog.Inertia("J", sp.diag(*[S(f"J_{b}") for b in BODIES]),
                      state=[f"w_{b}" for b in BODIES]),
          pog.Damper("BJ", sp.diag(*[S(f"b_{b}") for b in BODIES])),
          pog.Transformer("R", radius_matrix()),
          pog.Spring("K", stiffness=sp.diag(*[S(f"K_{k}") for k in MESHES]),
                     state=[f"F_{k}" for k in MESHES]),
          pog.Damper("BK", sp.diag(*[S(f"b_{k}") for k in MESHES])))
    g.connect("T", "J")
    g.connect("J", "BJ")
    g.connect("J", "R")
    g.connect("R", "K")
    g.connect("R", "BK")
    return g


def pmsm_graph() -> pog.Graph:
    """PMSM in the d-q frame: ``p L_se`` stores, ``p R_s`` resistances, the skew coupling
    ``±p² w_m L_se`` (a gyrator modulated by the state ``w_m``), the torque constant ``K_q``,
    and the nonlinear losses ``R_sq sgn(I_q) I_q²`` and ``b_c sgn(w_m)``. The inductances
    carry the 3/2 of the amplitude-invariant Park transform, for a rational coefficient."""
    g = pog.Graph("pmsm")
    for name, value, unit in [("p", 4, ""), ("L_se", "32.68 uH", ""), ("R_s", "4.5 mOhm", ""),
                              ("J_M", "0.02 kg m^2", ""), ("b_M", 2e-3, "N m s/rad"),
                              ("K_q", 0.3, "N m/A"), ("R_sq", 1e-5, ""), ("b_c", 0.83e-6, "")]:
        g.parameter(name, value, unit=unit or None)
    g.add(pog.EffortSource("Vd", input="V_d"), pog.EffortSource("Vq", input="V_q"),
          pog.Inductor("Ld", "3*p*L_se/2", state="I_d"),
          pog.Inductor("Lq", "3*p*L_se/2", state="I_q"),
          pog.Resistor("Rd", "p*R_s"), pog.Resistor("Rq", "p*R_s"),
          pog.Gyrator("G", "p**2*w_m*L_se"), pog.Gyrator("Kq", "K_q"),
          pog.Inertia("J", "J_M", state="w_m"), pog.Damper("b", "b_M"),
          pog.QuadraticDrag("joule", "R_sq"), pog.CoulombFriction("coulomb", "b_c"),
          pog.EffortSource("Te", input="T_e"))
    g.connect("Vd", "Ld")
    g.connect("Vq", "Lq")
    g.connect("Ld", "Rd")
    g.connect("Lq", "Rq")
    g.chain("Lq", "G", "Ld")
    g.chain("Lq", "Kq", "J")
    g.connect("J", "b")
    g.connect("Lq", "joule")
    g.connect("J", "coulomb")
    g.connect("Te", "J")
    return g


def drive_graph() -> pog.Graph:
    """A composed drive: motor ``em2`` (time-varying gain ``R_q(t)``, explicit time in the
    torque constant, inertia ``J_M(t)`` integrated as momentum, so ``A`` holds
    ``−dJ_M/dt``) joined through ports to a load ``ld``."""
    motor = pog.Graph("motor")
    motor.parameter("L_se", "32.68 uH", description="synchronous inductance")
    motor.parameter("p", 4)
    motor.parameter("R_s", "4.5 mOhm")
    motor.parameter("K_q", 0.3, unit="N m/A")
    motor.parameter("R_q", time_varying=True, description="gear ratio")
    motor.parameter("J_M", time_varying=True, description="rotor inertia")
    motor.add(pog.EffortSource("V", input="V_q"),
              pog.Inductor("Lq", "p*L_se", state="I_q"),
              pog.Resistor("Rs", "p*R_s"),
              pog.Gyrator("G", "K_q*R_q(t)*(2 + sin(t))"),
              pog.Inertia("J", "J_M", state="w_m", time_varying="momentum"),
              pog.Port("shaft"))
    motor.connect("V", "Lq")
    motor.connect("Lq", "Rs")
    motor.chain("Lq", "G", "J", "shaft")
    load = pog.Graph("load")
    load.parameter("b_l", 0.01, unit="N m s/rad", description="load friction")
    load.add(pog.Port("inp"), pog.Damper("b", "b_l"))
    load.connect("inp", "b")
    top = pog.Graph("drive")
    top.include(motor, "em2")
    top.include(load, "ld")
    top.join("em2.shaft", "ld.inp")
    return top


def chain_graph(n: int) -> pog.Graph:
    """``n`` inertias with bearing friction joined by ``n − 1`` springs (``2n − 1`` states)."""
    g = pog.Graph(f"chain{n}")
    g.add(pog.EffortSource("T", input="T_in"))
    prev = "T"
    for i in range(1, n + 1):
        g.parameter(f"J_{i}", 0.1 * i)
        g.parameter(f"b_{i}", 0.01)
        g.add(pog.Inertia(f"J{i}", f"J_{i}", state=f"omega_{i}"), pog.Damper(f"b{i}", f"b_{i}"))
        g.connect(prev, f"J{i}")
        g.connect(f"J{i}", f"b{i}")
        if i < n:
            g.parameter(f"K_{i}", 100.0)
            g.add(pog.Spring(f"K{i}", f"K_{i}", state=f"T_{i}"))
            g.connect(f"J{i}", f"K{i}")
            prev = f"K{i}"
    return g


@pytest.fixture(scope="module")
def dc():
    return pog.derive(dc_motor_graph())


@pytest.fixture(scope="module")
def planetary():
    return pog.derive(planetary_graph())


@pytest.fixture(scope="module")
def pmsm():
    return pog.derive(pmsm_graph())


@pytest.fixture(scope="module")
def drive():
    return pog.derive(drive_graph())


@pytest.fixture(scope="module")
def models(dc, planetary, pmsm, drive):
    return {"dc": dc, "planetary": planetary, "pmsm": pmsm, "drive": drive}


ALL = ["dc", "planetary", "pmsm", "drive"]


def _entries(M):
    return [M[i, j] for i in range(M.rows) for j in range(M.cols)]


def _matrices(m):
    return {"L": m.L, "A": m.A, "B": m.B, "C": m.C, "D": m.D, "nonlinear": m.nonlinear,
            "output_nonlinear": m.output_nonlinear}


# -- the models are what the hand derivation says (so the exports are tested on truth) ------


def test_planetary_is_eq_2(planetary):
    R = radius_matrix()
    BJ = sp.diag(*[S(f"b_{b}") for b in BODIES])
    BK = sp.diag(*[S(f"b_{k}") for k in MESHES])
    A = sp.Matrix(sp.BlockMatrix([[-BJ - R.T * BK * R, -R.T], [R, sp.zeros(4)]]))
    L = sp.diag(*[S(f"J_{b}") for b in BODIES], *[1 / S(f"K_{k}") for k in MESHES])
    assert sp.simplify(sp.Matrix(planetary.A) - A) == sp.zeros(10)
    assert sp.simplify(sp.Matrix(planetary.L) - L) == sp.zeros(10)
    assert sp.Matrix(planetary.B) == sp.Matrix.vstack(sp.eye(6), sp.zeros(4, 6))


def test_pmsm_holds_what_the_tests_need(pmsm):
    I_d, I_q, w_m = S("I_d"), S("I_q"), S("w_m")
    assert pmsm.A[0, 1] == S("p") ** 2 * w_m * S("L_se")
    assert pmsm.nonlinear[1, 0] == -S("R_sq") * sp.sign(I_q) * I_q ** 2
    assert pmsm.L[0, 0] == sp.Rational(3, 2) * S("p") * S("L_se")
    assert pmsm.nonlinear[2, 0] != 0 and pmsm.nonlinear[0, 0] == 0


def test_drive_is_scoped_and_time_varying(drive):
    assert [s.name for s in drive.states] == ["em2__I_q", "em2__w_m"]
    assert drive.is_time_varying
    assert drive.A.atoms(sp.Derivative), "the momentum reading of J_M(t) puts dJ_M/dt in A"
    assert "em2.L_se" in drive.parameters and drive.parameters["em2.R_q"].time_varying


# -- JSON -----------------------------------------------------------------------------------


@pytest.mark.parametrize("key", ALL)
def test_json_keys_and_serialisable(models, key):
    data = to_json(models[key])
    assert set(data) == set(KEYS)
    text = json.dumps(data)
    assert json.loads(text) == data
    m = models[key]
    assert data["states"] == [s.name for s in m.states]
    assert len(data["A"]) == m.n_states and all(len(r) == m.n_states for r in data["A"])
    assert len(data["nonlinear"]) == m.n_states
    assert data["time_varying"] is m.is_time_varying


def _sympify_locals(data):
    loc = {}
    for name in (*data["states"], *data["inputs"], *data["parameters"]):
        loc[name] = S(name)
    texts = " ".join(_all_texts(data))
    for name in data["parameters"]:
        if re.search(rf"\b{name}\(t\)", texts):  # a time-varying parameter, f(t)
            loc[name] = sp.Function(name)
    return loc


def _all_texts(data):
    for key in ("L", "A", "B", "C", "D"):
        for row in data[key]:
            yield from row
    yield from data["nonlinear"]
    yield from data["output_nonlinear"]


@pytest.mark.parametrize("key", ALL)
def test_json_entries_sympify_back(models, key):
    m = models[key]
    data = to_json(m)
    loc = _sympify_locals(data)
    for mkey, M in _matrices(m).items():
        texts = data[mkey]
        flat = [t for row in texts for t in row] if isinstance(texts[0] if texts else [], list) \
            else list(texts)
        for text, original in zip(flat, _entries(M), strict=True):
            back = sp.sympify(text, locals=loc)
            assert sp.simplify(back - original) == 0, (mkey, text, original)


def test_json_covers_the_hard_entries(pmsm, drive):
    """sign(), Derivative(f(t), t), a state-modulated gain, rationals and floats all print
    to text that reads back; the cases are really there."""
    texts = list(_all_texts(to_json(pmsm))) + list(_all_texts(to_json(drive)))
    assert any("sign(" in t for t in texts)
    assert any("Derivative(em2__J_M(t), t)" in t for t in texts)
    assert any("w_m" in t and "L_se" in t and "p**2" in t for t in texts)
    assert any("3*" in t and "/2" in t for t in texts)
    assert any("sin(t)" in t for t in texts)
    # a float that 15 digits would not round-trip
    x = sp.Float(0.1) + sp.Float(0.2)
    from pog.export.jsonfmt import expression_text
    assert sp.sympify(expression_text(x * S("a"))) - x * S("a") == 0
    assert pog.parse_expression(expression_text(x * S("a"))) == x * S("a")


def test_json_round_trip_of_float_entries(dc):
    m = dc.subs({"R_a": sp.Float(0.1) + sp.Float(0.2), "K_t": sp.Float(5e-324)})
    data = to_json(m)
    assert m.A[0, 0] == -(sp.Float(0.1) + sp.Float(0.2))
    back = model_from_json(json.loads(json.dumps(data)))
    assert back.A == m.A
    loc = _sympify_locals(data)
    assert sp.sympify(data["A"][0][0], locals=loc) - m.A[0, 0] == 0
    assert sp.sympify(data["A"][0][1], locals=loc) - m.A[0, 1] == 0


@pytest.mark.parametrize("key", ALL)
def test_json_round_trip(models, key):
    m = models[key]
    back = model_from_json(json.loads(json.dumps(to_json(m))))
    for mkey, M in _matrices(m).items():
        N = _matrices(back)[mkey]
        assert N.shape == M.shape
        assert all(a == b for a, b in zip(_entries(M), _entries(N))), mkey
    assert back.states == m.states and back.inputs == m.inputs and back.outputs == m.outputs
    assert back.name == m.name and back.is_time_varying == m.is_time_varying
    assert {k: (p.value, p.unit, p.time_varying, p.symbol) for k, p in back.parameters.items()} \
        == {k: (p.value, p.unit, p.time_varying, p.symbol) for k, p in m.parameters.items()}
    assert back.symbols == {s: n for s, n in m.symbols.items()}
    assert sp.expand(back.energy - m.energy) == 0
    assert to_json(back) == to_json(m)


def test_json_round_trip_keeps_the_numbers(dc, planetary):
    for m in (dc, planetary):
        a = to_scipy(m)
        b = to_scipy(model_from_json(to_json(m)))
        assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B)


def test_json_scoped_names_and_values(drive, dc):
    data = to_json(drive)
    assert "em2__L_se" in data["parameters"]
    assert data["names"]["em2__L_se"] == "em2.L_se"
    assert data["names"]["em2__I_q"] == "em2.I_q"
    assert data["parameters"]["em2__L_se"] == pytest.approx(32.68e-6)
    assert data["parameters"]["em2__R_q"] is None
    assert data["units"]["ld__b_l"] == "N m s/rad"
    d2 = to_json(dc, values={"R_a": 2.0})
    assert d2["parameters"]["R_a"] == 2.0 and to_json(dc)["parameters"]["R_a"] == 0.5
    with pytest.raises(pog.ParameterError, match="R_aa"):
        to_json(dc, values={"R_aa": 1.0})


def test_model_from_json_rejects_bad_data(dc):
    data = to_json(dc)
    bad = json.loads(json.dumps(data))
    bad["A"][0][0] = "__import__('os').system('echo no')"
    with pytest.raises(pog.ModelError):
        model_from_json(bad)
    bad = json.loads(json.dumps(data))
    bad["A"][0][1] = "-K_t*Z_unknown"
    with pytest.raises(pog.ExpressionError, match="Z_unknown"):
        model_from_json(bad)
    bad = json.loads(json.dumps(data))
    bad["A"] = bad["A"][:1]
    with pytest.raises(pog.ModelFileError, match="'A' must be 2 rows"):
        model_from_json(bad)
    bad = json.loads(json.dumps(data))
    del bad["L"]
    with pytest.raises(pog.ModelFileError, match="missing key"):
        model_from_json(bad)
    bad = json.loads(json.dumps(data))
    bad["parameters"]["R_a"] = "0.5"
    with pytest.raises(pog.ModelFileError, match="R_a"):
        model_from_json(bad)


def test_model_delegates(dc):
    assert dc.to_json() == to_json(dc)
    assert dc.to_latex() == to_latex(dc)
    assert dc.to_text() == to_text(dc)
    assert np.array_equal(dc.to_scipy().A, to_scipy(dc).A)


def test_numeric_matrices_equal_the_lambdified_symbolic_ones(planetary):
    """Model.numeric(values) is the symbolic L, A, B, C, D with the values put in: compared
    with sympy.lambdify of the same matrices, entry by entry."""
    values = {name: 0.1 + 0.05 * k for k, name in enumerate(sorted(planetary.parameters))
              if not planetary.parameters[name].time_varying}
    num = planetary.numeric(values)
    assert isinstance(num, tuple) and len(num) == 5
    L, A, B, C, D = num
    syms = [sp.Symbol(k.replace(".", "__")) for k in values]
    for name, got in zip("LABCD", num):
        f = sp.lambdify(syms, sp.Matrix(getattr(planetary, name)), "numpy")
        want = np.asarray(f(*values.values()), dtype=float)
        assert got.shape == want.shape and np.allclose(got, want, rtol=1e-12, atol=0), name
        assert np.array_equal(getattr(num, name), got)
    assert np.array_equal(pog.numeric_matrices(planetary, values).A, A)
    g = pog.Graph("symbolic")
    g.add(pog.EffortSource("T", input="T_1"), pog.Inertia("J", "J_1", state="w"))
    g.connect("T", "J")
    with pytest.raises(pog.ParameterError, match="without a value: J_1"):
        pog.derive(g).numeric()        # J_1 has no value


# -- LaTeX ----------------------------------------------------------------------------------

# base LaTeX and amsmath/amssymb only: what the snippet may use with
# \usepackage{amsmath,amssymb} (tikz for diagrams)
AMS = {"tag", "tfrac", "top", "linewidth", "renewcommand", "arraystretch", "ell", "usepackage",
       "section", "ddot", "tanh", "prime", "setlength", "arraycolsep", "raggedright"}
ALLOWED = AMS | {
    "begin", "end", "left", "right", "mathbf", "dot", "frac", "cdot", "times", "operatorname",
    "providecommand", "mathop", "mathrm", "nolimits", "hline", "qquad", "quad", "noindent",
    "par", "medskip", "documentclass", "sqrt", "sin", "cos", "tan", "exp", "log", "max", "min",
    "partial", "Omega", "mu", "_", "{", "}", "$", "&", "%", "#", ",", "\\", "textbackslash",
    "alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota", "kappa",
    "lambda", "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "chi", "psi", "omega",
    "Gamma", "Delta", "Theta", "Lambda", "Xi", "Pi", "Sigma", "Upsilon", "Phi", "Psi",
}


def _commands(tex: str) -> set[str]:
    return set(re.findall(r"\\([A-Za-z]+|.)", tex))


def _check_structure(tex: str) -> None:
    body = re.sub(r"(?<!\\)%.*", "", tex)
    plain = re.sub(r"\\[{}$&%#_]", "", body)
    depth = 0
    for ch in plain:
        depth += {"{": 1, "}": -1}.get(ch, 0)
        assert depth >= 0, "a } closes nothing"
    assert depth == 0, "unbalanced braces"
    stack = []
    for kind, env in re.findall(r"\\(begin|end)\{([^}]*)\}", body):
        if kind == "begin":
            stack.append(env)
        else:
            assert stack and stack.pop() == env, f"\\end{{{env}}} closes something else"
    assert not stack, f"unclosed environments {stack}"
    lefts = len(re.findall(r"\\left(?![A-Za-z])", body))
    rights = len(re.findall(r"\\right(?![A-Za-z])", body))
    assert lefts == rights
    assert len(re.findall(r"(?<!\\)\$", plain)) % 2 == 0, "unbalanced $"
    unknown = _commands(body) - ALLOWED
    assert not unknown, f"commands outside amsmath: {sorted(unknown)}"
    long = [line for line in tex.splitlines() if len(line) > 100]
    assert not long, f"source lines over 100 characters: {long[:2]}"


@pytest.mark.parametrize("key", ALL)
def test_latex_structure(models, key):
    for standalone in (False, True):
        _check_structure(to_latex(models[key], standalone=standalone))


def test_latex_names():
    assert latex_name("J_c") == "J_{c}"
    assert latex_name("omega_r") == r"\omega_{r}"
    assert latex_name("em2__I_q") == r"I_{q}^{(\mathrm{em2})}"
    assert latex_name("em2.I_q") == r"I_{q}^{(\mathrm{em2})}"
    assert latex_name("r_r1") == "r_{r1}"
    assert latex_name("J1") == "J_{1}"
    assert latex_name("V_s_ref") == r"V_{s,\mathrm{ref}}"
    # as papers write them: w is an angular speed, Greek names, accents, overrides
    assert latex_name("w_c") == r"\omega_{c}" and latex_name("w1") == r"\omega_{1}"
    assert latex_name("tau_x") == r"\tau_{x}" and latex_name("J_m") == "J_{m}"
    assert latex_name("w_c_dot") == r"\dot{\omega}_{c}" and latex_name("x_star") == "x^{*}"
    assert latex_name("em2.w_m", {"em2.w_m": r"\Omega"}) == r"{\Omega}^{(\mathrm{em2})}"


def test_latex_dc_motor(dc):
    tex = to_latex(dc)
    assert r"\mathbf{L}\,\dot{\mathbf{x}} = \mathbf{A}\,\mathbf{x} + \mathbf{B}\,\mathbf{u}" in tex
    assert r"\mathbf{n}" not in tex, "no nonlinear vector for a linear model"
    assert r"- R_{a} & - K_{t} \\" in tex and r"K_{t} & - b_{m}" in tex
    L = tex[tex.index(r"\mathbf{L} = "):]
    assert re.match(r"\\mathbf\{L\} = \\left\[\\begin\{array\}\{c\|c\}", L), \
        "partitioned by energy domain: electrical | mechanical"
    # symbol table: description, SI value (1.5 mH is 0.0015 H), and quantity of a store
    assert r"armature inductance & $\mathrm{H}$ & $0.0015$" in tex
    assert r"$\omega$ & angular velocity of body J & $\mathrm{rad/s}$ & state" in tex
    assert r"$I_{a}$ & current of La" in tex and r"& $\mathrm{A}$ & state" in tex
    assert r"$J_{m}$ & rotor inertia" in tex and r"y_{V_{a}}" in tex
    assert "tabular" not in to_latex(dc, symbol_table=False)
    assert r"$R_{a}$ & armature resistance & $\mathrm{\Omega}$ & $2$" in to_latex(
        dc, values={"R_a": 2.0})


def test_latex_escapes_text_and_units(tmp_path):
    g = dc_motor_graph()
    g.parameter("R_a", "0.5 kOhm", description="50% & $5 {x}_y #1 \u03a9 \u00b5 caf\u00e9",
                replace=True)
    g.parameter("J_m", "2 g m^2", replace=True)
    g.parameter("b_m", "3 mN m/rpm", replace=True)
    tex = to_latex(pog.derive(g), standalone=True)
    _check_structure(tex)
    assert r"50\% \& \$5 \{x\}\_y \#1 $\Omega$ $\mu$ cafe" in tex
    assert r"$\mathrm{\Omega}$ & $500$" in tex
    assert r"$\mathrm{kg\,m^{2}}$ & $0.002$" in tex
    # 3 mN m/rpm = 3e-3 N m / (2 pi / 60 rad/s)
    assert rf"$\mathrm{{N\,m\,s/rad}}$ & ${3e-3 / (2 * np.pi / 60):.6g}$" in tex
    if shutil.which("pdflatex"):
        _pdflatex(tmp_path, tex, "escapes")


def test_latex_planetary_is_partitioned_like_eq_2(planetary):
    """Eq. (2): L = diag(J, K⁻¹), A = [[-B_J - Rᵀ B_K R, -Rᵀ], [R, 0]] as named blocks."""
    tex = to_latex(planetary)
    flat = " ".join(tex.split())
    assert (r"\mathbf{L} = \left[\begin{array}{cc} \mathbf{L}_{11} & \mathbf{0} \\ "
            r"\mathbf{0} & \mathbf{L}_{22} \end{array}\right]") in flat
    assert (r"\mathbf{A} = \left[\begin{array}{cc} \mathbf{A}_{11} & \mathbf{A}_{12} \\ "
            r"\mathbf{A}_{21} & \mathbf{0} \end{array}\right]") in flat
    block = flat[flat.index(r"\mathbf{A}_{12} = "):]
    block = block[:block.index(r"\end{array}")]
    rows = block.split(r"\\")
    assert len(rows) == 6  # 6 bodies x 4 meshes: -R^T, row w_c, column F_ps is -r_c
    assert rows[0].split("{cccc}")[1].split("&")[0].strip() == "- r_{c}"
    x = tex[tex.index(r"\mathbf{x} = "):]
    assert x[:x.index(r"\end{array}")].count(r"\hline") == 1
    assert "symbolic" not in tex and r"$\mathrm{m}$ & $0.076$" in tex  # 7.6 cm in SI


def test_latex_pmsm_nonlinear(pmsm):
    tex = to_latex(pmsm)
    assert r"+ \mathbf{n}" in tex and r"\mathbf{n} = " in tex
    assert r"\operatorname{sgn}\left(I_{q}\right)" in tex
    assert r"L_{se} \omega_{m} p^{2}" in tex or r"L_{se} p^{2} \omega_{m}" in tex
    assert r"\frac{3 L_{se} p}{2}" in tex


def test_latex_scoped_and_time_varying(drive):
    tex = to_latex(drive)
    assert r"I_{q}^{(\mathrm{em2})}" in tex
    assert r"R_{q}^{(\mathrm{em2})}(t)" in tex
    assert "time-varying" in tex and "gear ratio, varies in time" in tex
    assert r"y_{V_{q}^{(\mathrm{em2})}}" in tex


def test_latex_large_models_list_entries_and_grow_linearly():
    small = pog.derive(chain_graph(30))
    big = pog.derive(chain_graph(60))
    assert small.n_states > DENSE_LIMIT
    t1, t2 = to_latex(small), to_latex(big)
    for tex, m in ((t1, small), (t2, big)):
        _check_structure(tex)
        assert r"\begin{array}" not in tex
        nnz = len(m.A.todok())
        assert len(re.findall(r"\$A_\{\d+,\d+\} = ", tex)) == nnz
        assert r"$A_{1,1} = - b_{1}$" in tex
    assert len(t2) / len(t1) < 2.3, "LaTeX of a sparse model grows linearly"


def _pdflatex(tmp_path, tex: str, name: str) -> None:
    (tmp_path / f"{name}.tex").write_text(tex, encoding="utf-8")
    run = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error",
                          f"{name}.tex"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout[-3000:]
    assert (tmp_path / f"{name}.pdf").exists()


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex is not on PATH")
@pytest.mark.parametrize("key", ALL)
def test_latex_compiles(models, key, tmp_path):
    _pdflatex(tmp_path, to_latex(models[key], standalone=True), key)


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex is not on PATH")
def test_latex_snippet_compiles_in_documents(pmsm, tmp_path):
    snippet = to_latex(pmsm)
    ams = ("\\documentclass{article}\n\\usepackage{amsmath,amssymb}\n\\begin{document}\n"
           + snippet + "\\end{document}\n")
    _pdflatex(tmp_path, ams, "ams")
    _pdflatex(tmp_path, to_latex(pog.derive(chain_graph(25)), standalone=True), "chain")


# -- text -----------------------------------------------------------------------------------


def test_text_listing(dc, pmsm, drive):
    text = to_text(dc)
    for piece in ("I_a", "omega", "V_a", "y_V_a", "L_a", "armature resistance", "given in mH",
                  "0.0015", "-R_a", "Nonlinear terms n: none"):
        assert piece in text, piece
    text = to_text(pmsm)
    assert "row I_q: -I_q**2*R_sq*sign(I_q)" in text
    assert "b_c*sign(w_m)" in text
    text = to_text(drive)
    assert "em2.I_q" in text and "em2__" not in text
    assert "symbolic" in text and "varies in time" in text
    big = to_text(pog.derive(chain_graph(30)))
    assert "A[omega_1, omega_1] = -b_1" in big


# -- LTI ------------------------------------------------------------------------------------


def test_lti_dc_motor_by_hand(dc):
    R_a, L_a, K_t, J_m, b_m = 0.5, 1.5e-3, 0.05, 2e-4, 1e-4
    ss = to_scipy(dc)
    assert np.allclose(ss.A, [[-R_a / L_a, -K_t / L_a], [K_t / J_m, -b_m / J_m]], rtol=1e-12)
    assert np.allclose(ss.B, [[1 / L_a], [0.0]], rtol=1e-12)
    assert np.allclose(ss.C, [[1.0, 0.0]]) and np.allclose(ss.D, [[0.0]])
    ss2 = to_scipy(dc, {"R_a": 1.0})
    assert ss2.A[0, 0] == pytest.approx(-1.0 / L_a)
    # steady state: omega = K_t V / (R_a b_m + K_t^2) per volt
    gain = (-ss.C @ np.linalg.solve(ss.A, ss.B))[0, 0]
    w = -np.linalg.solve(ss.A, ss.B)[1, 0]
    assert w == pytest.approx(K_t / (R_a * b_m + K_t ** 2))
    assert gain == pytest.approx(b_m / (R_a * b_m + K_t ** 2))


def test_lti_planetary_eigenvalues_are_those_of_the_pencil(planetary):
    """``eig(L⁻¹A)`` are the generalized eigenvalues of ``(A, L)``, and ``Re λ ≤ 0``."""
    ss = to_scipy(planetary)
    vals = planetary.values()
    L = np.array(sp.Matrix(planetary.L).xreplace(vals), dtype=float)
    A = np.array(sp.Matrix(planetary.A).xreplace(vals), dtype=float)
    lam = np.sort_complex(np.linalg.eigvals(ss.A))
    ref = np.sort_complex(scipy.linalg.eigvals(A, L))
    assert np.allclose(lam, ref, rtol=1e-6)
    assert lam.real.max() <= 1e-6 * abs(lam).max()


def test_lti_refuses_nonlinear_models(pmsm):
    with pytest.raises(pog.LinearityError) as err:
        to_scipy(pmsm)
    msg = str(err.value)
    assert "I_q" in msg and "w_m" in msg, "names the states whose rows hold nonlinear terms"
    assert "A[I_d, I_q]" in msg and "depends on state w_m" in msg
    assert "nonlinear='drop'" in msg
    assert isinstance(err.value, pog.ModelError)


def test_lti_drop_freezes_modulated_gains_at_zero(pmsm):
    ss = to_scipy(pmsm, nonlinear="drop")
    vals = {k.name: v for k, v in pmsm.values().items()}
    Ld = 1.5 * vals["p"] * vals["L_se"]
    assert ss.A[0, 1] == 0.0 and ss.A[1, 0] == 0.0
    assert ss.A[1, 2] == pytest.approx(-vals["K_q"] / Ld)
    assert ss.A[0, 0] == pytest.approx(-vals["p"] * vals["R_s"] / Ld)
    with pytest.raises(pog.ModelError, match="nonlinear='lin'"):
        to_scipy(pmsm, nonlinear="lin")


def test_lti_needs_values(drive):
    with pytest.raises(pog.ParameterError, match="em2.R_q") as err:
        to_scipy(drive)
    assert "em2.J_M" in str(err.value)
    sym = pog.derive(dc_motor_graph()).subs({"R_a": S("R_x")})
    with pytest.raises(pog.ParameterError, match="R_x"):
        to_scipy(sym)


def test_lti_time_varying_is_frozen_at_t(drive):
    vals = {"em2.R_q": 2.0, "em2.J_M": 0.02}
    a0 = to_scipy(drive, vals, t=0.0).A
    a1 = to_scipy(drive, vals, t=np.pi / 2).A
    K = 0.3 * 2.0
    # row w_m, column I_q: K_q R_q (2 + sin t) / J_M; dJ_M/dt is zero for a held value
    assert a0[1, 0] == pytest.approx(K * 2.0 / 0.02)
    assert a1[1, 0] == pytest.approx(K * 3.0 / 0.02)
    assert a0[1, 1] == pytest.approx(-0.01 / 0.02)


def test_lti_singular_L(dc):
    with pytest.raises(pog.CoefficientError, match="singular"):
        to_scipy(dc, {"L_a": 0.0})


def test_to_control_without_control(dc, monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(OptionalDependencyError, match=r"pip install pog\[control\]") as err:
        to_control(dc)
    assert isinstance(err.value, ImportError) and isinstance(err.value, pog.ModelError)


def test_to_control_with_control(dc):
    control = pytest.importorskip("control")
    sys_ = to_control(dc)
    assert isinstance(sys_, control.StateSpace)
    assert np.allclose(np.asarray(sys_.A), to_scipy(dc).A)
