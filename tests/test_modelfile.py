"""Model files (pog.io): the shipped examples against hand derivations, the format's
features (vectors, time-varying readings, composition) and every error kind with its
position in the file."""

from __future__ import annotations

import pathlib
import re

import hypothesis.strategies as st
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings

import pog
from pog.io import NODE_TYPES, example_path, examples, load_model, loads_model

S = sp.Symbol
EXAMPLES = sorted(examples())


def zero(M) -> bool:
    """Every entry of ``M`` simplifies to zero."""
    return all(sp.simplify(e) == 0 for e in sp.Matrix(M))


def derive_example(name: str) -> pog.Model:
    return pog.derive(load_model(example_path(name)))


def numeric(M, model: pog.Model, extra=None) -> np.ndarray:
    vals = model.values(extra, strict=False)
    return np.array(sp.Matrix(M).xreplace(vals).evalf(), dtype=float)


# ----------------------------------------------------------------------------------------
# The shipped examples
# ----------------------------------------------------------------------------------------

def test_the_six_examples_are_shipped_with_descriptions():
    listing = examples()
    assert {"dc_motor", "rlc", "two_inertia_shaft", "quarter_car", "planetary_elastic",
            "pmsm"} <= set(listing)
    for name, desc in listing.items():
        assert desc and "\n" not in desc, name


@pytest.mark.parametrize("name", EXAMPLES)
def test_every_example_derives_to_a_passive_model(name):
    m = derive_example(name)
    assert m.n_states > 0 and m.inputs
    # L is symmetric and positive, A_s negative semidefinite (symbolic mesh dampings
    # of the planetary set get a positive value)
    extra = {p: 50.0 for p, par in m.parameters.items() if par.value is None}
    report = m.check_passivity(extra)
    assert report.L_positive is True, report.detail
    # state-modulated gains (the PMSM's p^2 w_m L_se) are skew: A_s has no state in it
    assert report.A_s_negative is True, report.detail


@pytest.mark.parametrize("name", EXAMPLES)
def test_every_example_keeps_the_power_balance(name):
    m = derive_example(name)
    assert m.power_balance().residual() == 0


def test_dc_motor_matches_hand_derivation():
    m = derive_example("dc_motor")
    R_a, L_a, K_t, J_m, b_m = sp.symbols("R_a L_a K_t J_m b_m")
    assert [s.name for s in m.states] == ["I_a", "omega"]
    assert [s.name for s in m.inputs] == ["V_a", "T_L"]
    assert zero(sp.Matrix(m.L) - sp.diag(L_a, J_m))
    assert zero(sp.Matrix(m.A) - sp.Matrix([[-R_a, -K_t], [K_t, -b_m]]))
    assert zero(sp.Matrix(m.B) - sp.Matrix([[1, 0], [0, -1]]))
    # conjugate outputs: the armature current and minus the speed, then omega in rpm
    assert zero(sp.Matrix(m.C) - sp.Matrix([[1, 0], [0, -1], [0, 30 / sp.pi]]))
    assert m.parameters["L_a"].value == pytest.approx(1.2e-3)
    assert m.parameters["R_a"].value == pytest.approx(0.5)


def test_rlc_matches_hand_derivation_and_its_resonance():
    m = derive_example("rlc")
    R, L, C = sp.symbols("R L C")
    assert [s.name for s in m.states] == ["I", "V_C"]
    assert zero(sp.Matrix(m.L) - sp.diag(L, C))
    assert zero(sp.Matrix(m.A) - sp.Matrix([[-R, -1], [1, 0]]))
    assert zero(sp.Matrix(m.B) - sp.Matrix([[1], [0]]))
    # eigenvalues of L^-1 A are those of L C s^2 + R C s + 1 = 0
    ev = np.linalg.eigvals(np.linalg.solve(numeric(m.L, m), numeric(m.A, m)))
    Rv, Lv, Cv = (m.parameters[k].value for k in "RLC")
    roots = np.roots([Lv * Cv, Rv * Cv, 1.0])
    assert sorted(ev, key=lambda z: (z.real, z.imag)) == pytest.approx(
        sorted(roots, key=lambda z: (z.real, z.imag)))


def test_two_inertia_shaft_matches_hand_derivation():
    m = derive_example("two_inertia_shaft")
    J_1, J_2, N_g, K_s, d_s = sp.symbols("J_1 J_2 N_g K_s d_s")
    n = 1 / N_g
    assert [s.name for s in m.states] == ["w_1", "T_k", "w_2"]
    assert zero(sp.Matrix(m.L) - sp.diag(J_1, 1 / K_s, J_2))
    A = sp.Matrix([[-n**2 * d_s, -n, n * d_s],
                   [n, 0, -1],
                   [n * d_s, 1, -d_s]])
    assert zero(sp.Matrix(m.A) - A)
    assert zero(sp.Matrix(m.B) - sp.Matrix([[1, 0], [0, 0], [0, -1]]))
    # locked shaft in steady state: w_1 = N_g w_2 is in the kernel of the skew part
    # only (no twist, no damping)
    x = sp.Matrix([N_g, 0, 1])
    assert zero((sp.Matrix(m.A) + sp.Matrix(m.A).T) * x)


def test_quarter_car_matches_hand_derivation():
    m = derive_example("quarter_car")
    M_s, M_u, K_s, d_s, K_t = sp.symbols("M_s M_u K_s d_s K_t")
    assert [s.name for s in m.states] == ["v_s", "v_u", "F_s", "F_t"]
    assert zero(sp.Matrix(m.L) - sp.diag(M_s, M_u, 1 / K_s, 1 / K_t))
    A = sp.Matrix([[-d_s, d_s, 1, 0],
                   [d_s, -d_s, -1, 1],
                   [-1, 1, 0, 0],
                   [0, -1, 0, 0]])
    assert zero(sp.Matrix(m.A) - A)
    assert zero(sp.Matrix(m.B) - sp.Matrix([[0], [0], [0], [1]]))
    # a constant road velocity lifts everything at that velocity with no spring force
    # change: x = [v, v, F_s, F_t] with F's constant solves A x + B v = 0 only for F = 0
    v = S("v")
    assert zero(sp.Matrix(m.A) * sp.Matrix([v, v, 0, 0]) + sp.Matrix(m.B) * sp.Matrix([v]))


def test_pmsm_matches_the_paper_section_2a():
    m = derive_example("pmsm")
    p, L_se, R_s, J_M, K_q, b_M = sp.symbols("p L_se R_s J_M K_q b_M")
    R_sq, b_c, b_Mq = sp.symbols("R_sq b_c b_Mq")
    I_d, I_q, w_m = sp.symbols("I_d I_q w_m")
    assert list(m.states) == [I_d, I_q, w_m]
    assert [s.name for s in m.inputs] == ["V_d", "V_q", "T_e"]
    assert zero(sp.Matrix(m.L) - sp.diag(p * L_se, p * L_se, J_M))
    A = sp.Matrix([[-p * R_s, p**2 * w_m * L_se, 0],
                   [-p**2 * w_m * L_se, -p * R_s, -K_q],
                   [0, K_q, -b_M]])
    assert zero(sp.Matrix(m.A) - A)
    assert zero(sp.Matrix(m.B) - sp.diag(1, 1, -1))
    # V_q - R_sq sgn(I_q) I_q^2 and -(T_e + b_c sgn(w_m) + b_Mq sgn(w_m) w_m^2)
    n = sp.Matrix([0, -R_sq * sp.sign(I_q) * I_q**2,
                   -b_c * sp.sign(w_m) - b_Mq * sp.sign(w_m) * w_m**2])
    assert zero(sp.Matrix(m.nonlinear) - n)
    assert not m.is_linear
    # Table I values, in SI
    table = {"p": 4, "L_se": 32.68e-6, "R_s": 0.95e-3, "J_M": 0.22, "K_q": 0.65,
             "b_M": 1e-3, "R_sq": 2.64e-9, "b_c": 0.83e-6, "b_Mq": 3.4e-9}
    for k, v in table.items():
        assert m.parameters[k].value == pytest.approx(v, rel=1e-12), k


def _planetary_R():
    r_c, r_p, r_s, r_r1, r_r2, r_a1, r_a2, r_m = sp.symbols(
        "r_c r_p r_s r_r1 r_r2 r_a1 r_a2 r_m")
    return sp.Matrix([[r_c, -r_p, -r_s, 0, 0, 0],
                      [r_c, r_p, 0, -r_r1, 0, 0],
                      [0, 0, 0, -r_r2, -r_a1, 0],
                      [0, 0, 0, 0, -r_a2, -r_m]])


def test_planetary_elastic_is_the_paper_eq_2():
    m = derive_example("planetary_elastic")
    J = sp.diag(*sp.symbols("J_c J_p J_s J_r J_a J_m"))
    B_J = sp.diag(*sp.symbols("b_c b_p b_s b_r b_a b_m"))
    K = sp.diag(*sp.symbols("K_ps K_pr K_ra K_am"))
    B_K = sp.diag(*sp.symbols("b_ps b_pr b_ra b_am"))
    R = _planetary_R()
    assert [s.name for s in m.states] == ["w_c", "w_p", "w_s", "w_r", "w_a", "w_m",
                                          "F_ps", "F_pr", "F_ra", "F_am"]
    L = sp.diag(J, K.inv())
    A = sp.Matrix(sp.BlockMatrix([[-B_J - R.T * B_K * R, -R.T], [R, sp.zeros(4, 4)]]))
    B = sp.Matrix.vstack(sp.eye(6), sp.zeros(4, 6))
    assert zero(sp.Matrix(m.L) - L)
    assert zero(sp.Matrix(m.A) - A)
    assert zero(sp.Matrix(m.B) - B)


def test_planetary_elastic_values_give_the_rigid_inertia_of_the_notes():
    """With Q1 of eq. (3) (read as 6x2), R Q1 = 0 for any radii, and Q1^T J Q1 with the file's
    values is the reduced inertia the notes compute for r_c = 7.6 cm."""
    m = derive_example("planetary_elastic")
    r_c, r_p, r_s, r_r1, r_r2, r_a1, r_a2, r_m = sp.symbols(
        "r_c r_p r_s r_r1 r_r2 r_a1 r_a2 r_m")
    Q1 = sp.Matrix([[1, 0], [-r_c / r_p, r_r1 / r_p], [2 * r_c / r_s, -r_r1 / r_s], [0, 1],
                    [0, -r_r2 / r_a1], [0, r_a2 * r_r2 / (r_a1 * r_m)]])
    R_model = sp.Matrix(m.A)[6:, :6]
    assert zero(R_model * Q1)
    J = sp.Matrix(m.L)[:6, :6]
    L1 = numeric(Q1.T * J * Q1, m)
    assert L1 == pytest.approx(np.array([[2.94037, -2.09617], [-2.09617, 4.06510]]),
                               abs=5e-5)
    # the carrier's locked motion (all bodies together) deflects no carrier mesh
    locked = numeric(R_model[:2, :4] * sp.ones(4, 1), m)
    assert np.abs(locked).max() < 1e-12
    # the mesh dampings are not in the paper: they stay symbolic
    assert all(m.parameters[k].value is None for k in ("b_ps", "b_pr", "b_ra", "b_am"))


# ----------------------------------------------------------------------------------------
# Features of the format
# ----------------------------------------------------------------------------------------

HEAD = '''
[parameters]
R_a = "0.5 Ohm"
L_a = {value = "1.2 mH", description = "armature inductance"}
[nodes.V]
type = "effort_source"
input = "V_a"
[nodes.La]
type = "inductor"
L = "L_a"
state = "I_a"
[nodes.Ra]
type = "resistor"
R = "R_a"
[[sections]]
from = "V"
to = "La"
[[sections]]
from = "La"
to = "Ra"
'''


def test_loads_and_load_give_the_same_model(tmp_path):
    f = tmp_path / "rl.toml"
    f.write_text(HEAD)
    m1, m2 = pog.derive(loads_model(HEAD)), pog.derive(load_model(f))
    assert m1.L == m2.L and m1.A == m2.A and m1.B == m2.B
    assert load_model(f).name == "rl"  # default name: the file's stem


def test_inline_and_subtable_forms_are_equivalent():
    inline = '''
[parameters.R]
value = "2 Ohm"
description = "resistance"
[nodes]
V = {type = "effort_source", input = "u"}
L1 = {type = "inductor", coefficient = 0.1, state = "i"}
R1 = {type = "resistor", R = "R"}
[[sections]]
chain = ["V", "L1", "R1"]
'''
    m = pog.derive(loads_model(inline))
    assert m.parameters["R"].value == 2.0 and m.parameters["R"].description == "resistance"
    assert zero(sp.Matrix(m.A) + sp.Matrix([[S("R")]]))
    assert m.L[0, 0] == pytest.approx(0.1)


def test_node_coefficient_with_a_unit_is_converted_to_si():
    m = pog.derive(loads_model(HEAD.replace('L = "L_a"', 'L = "3 mH"')))
    assert float(m.L[0, 0]) == pytest.approx(3e-3)


def test_vector_store_with_a_matrix_coefficient_and_a_matrix_gain():
    text = '''
[parameters]
a = 2
[nodes.T]
type = "effort_source"
input = ["T_1", "T_2"]
[nodes.J]
type = "inertia"
J = [["J_1", 0], [0, "J_2"]]
state = ["w_1", "w_2"]
[nodes.G]
type = "transformer"
K = [["a", -1]]
[nodes.K]
type = "spring"
compliance = "c"
state = "F"
[[sections]]
chain = ["T", "J", "G", "K"]
[parameters.J_1]
value = 1
[parameters.J_2]
value = 3
[parameters.c]
'''
    # parameters may be declared after use: [parameters.c] has no keys (symbolic)
    m = pog.derive(loads_model(text))
    a = S("a")
    G = sp.Matrix([[a, -1]])
    assert zero(sp.Matrix(m.A) - sp.Matrix(sp.BlockMatrix([[sp.zeros(2, 2), -G.T],
                                                            [G, sp.zeros(1, 1)]])))
    assert zero(sp.Matrix(m.L) - sp.diag(S("J_1"), S("J_2"), S("c")))


def test_flat_array_is_a_diagonal_and_default_state_names():
    text = '''
[nodes.T]
type = "effort_source"
dim = 2
[nodes.J]
type = "inertia"
J = [1, 2]
[[sections]]
chain = ["T", "J"]
'''
    m = pog.derive(loads_model(text))
    assert [s.name for s in m.states] == ["x_J_1", "x_J_2"]
    assert [s.name for s in m.inputs] == ["T_1", "T_2"]
    assert sp.Matrix(m.L) == sp.diag(1, 2)


def test_state_modulated_gain_may_name_a_state_declared_later():
    text = '''
[parameters]
k = 0.3
[nodes.A]
type = "inductor"
L = 1
state = "i_a"
[nodes.G]
type = "gyrator"
K = "k*w"
[nodes.B]
type = "inertia"
J = 2
state = "w"
[nodes.r]
type = "damper"
b = 1
[[sections]]
chain = ["A", "G", "B", "r"]
'''
    m = pog.derive(loads_model(text))
    k, w = S("k"), S("w")
    assert zero(sp.Matrix(m.A) - sp.Matrix([[0, -k * w], [k * w, -1]]))
    # state modulated but power conserving: the skew part does no work
    assert m.power_balance().skew_work == 0


@pytest.mark.parametrize("reading, factor", [("state", 0), ("momentum", -1),
                                             ("energy", -sp.Rational(1, 2))])
def test_time_varying_reading_of_a_store(reading, factor):
    text = f'''
[parameters]
M = {{value = 1000, time_varying = true}}
[nodes.F]
type = "effort_source"
[nodes.m]
type = "mass"
M = "M"
state = "v"
time_varying = "{reading}"
[[sections]]
chain = ["F", "m"]
'''
    m = pog.derive(loads_model(text))
    Mt = sp.Function("M")(pog.TIME)
    assert sp.Matrix(m.L) == sp.Matrix([[Mt]])
    assert sp.simplify(m.A[0, 0] - factor * sp.diff(Mt, pog.TIME)) == 0
    assert m.is_time_varying
    assert m.slots[0].time_varying == reading


def test_nonlinear_node_with_a_named_input():
    text = '''
[parameters]
b_c = 0.2
[nodes.T]
type = "effort_source"
[nodes.J]
type = "inertia"
J = 1
state = "w"
[nodes.f]
type = "nonlinear"
function = "b_c*tanh(10*s)"
input = "s"
[[sections]]
chain = ["T", "J", "f"]
'''
    m = pog.derive(loads_model(text))
    w = S("w")
    assert sp.simplify(m.nonlinear[0] + S("b_c") * sp.tanh(10 * w)) == 0


def _write(path: pathlib.Path, text: str) -> pathlib.Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


MOTOR = '''
[parameters]
K_t = 0.05
J_m = 1e-4
R_x = {}
[nodes.I]
type = "flow_source"
input = "I_a"
[nodes.Kt]
type = "gyrator"
K = "K_t"
[nodes.J]
type = "inertia"
J = "J_m"
state = "w"
[nodes.shaft]
type = "port"
[[sections]]
chain = ["I", "Kt", "J", "shaft"]
[outputs]
rpm = "w*30/pi"
'''

LOAD = '''
[parameters]
K_s = 100
[nodes.shaft]
type = "port"
[nodes.K]
type = "spring"
K = "K_s"
state = "T_s"
[nodes.Jl]
type = "inertia"
J = 0.01
state = "w_l"
[[sections]]
chain = ["shaft", "K", "Jl"]
'''


def test_composition_include_shared_set_join(tmp_path):
    _write(tmp_path / "parts" / "motor.toml", MOTOR)
    _write(tmp_path / "load.toml", LOAD)
    main = _write(tmp_path / "main.toml", '''
[parameters]
K_t = 0.07
[include.m]
file = "parts/motor.toml"
shared = ["K_t"]
set = {J_m = "2e-4 kg m^2"}
[include.l]
file = "load.toml"
[[joins]]
a = "m.shaft"
b = "l.shaft"
name = "(10)"
[outputs]
slip = "m.w - l.w_l"
''')
    g = load_model(main)
    m = pog.derive(g)
    w, T_s, w_l = (S(n) for n in ("m__w", "l__T_s", "l__w_l"))
    assert list(m.states) == [w, T_s, w_l]
    J_m, K_s, K_t = S("m__J_m"), S("l__K_s"), S("K_t")
    assert zero(sp.Matrix(m.L) - sp.diag(J_m, 1 / K_s, 0.01))
    assert zero(sp.Matrix(m.A) - sp.Matrix([[0, -1, 0], [1, 0, -1], [0, 1, 0]]))
    assert zero(sp.Matrix(m.B) - sp.Matrix([[K_t], [0], [0]]))
    assert m.parameters["K_t"].value == 0.07
    assert m.parameters["m.J_m"].value == pytest.approx(2e-4)
    assert "(10)" in m.section_variables
    assert m.outputs[-2:] == ("m.rpm", "slip")


def test_error_inside_an_included_file_names_that_file(tmp_path):
    _write(tmp_path / "parts" / "motor.toml", MOTOR.replace('K = "K_t"', 'K = "K_tt"'))
    main = _write(tmp_path / "main.toml", '[include.m]\nfile = "parts/motor.toml"\n')
    with pytest.raises(pog.ModelFileError) as info:
        load_model(main)
    assert info.value.file.endswith("motor.toml") and "parts" in info.value.file
    assert info.value.line == _line_of(MOTOR, 'K = "K_t"')
    assert "did you mean 'K_t'" in str(info.value)


# ----------------------------------------------------------------------------------------
# Errors: each kind is a ModelFileError naming the file and the line
# ----------------------------------------------------------------------------------------

def _line_of(text: str, marker: str) -> int:
    for i, line in enumerate(text.splitlines(), 1):
        if marker in line:
            return i
    raise AssertionError(f"{marker!r} not in the text")


def _fails(text: str, source: str = "bad.toml") -> pog.ModelFileError:
    with pytest.raises(pog.ModelFileError) as info:
        loads_model(text, source=source)
    exc = info.value
    assert exc.file == source
    assert str(exc).startswith(f"{source}:")
    return exc


ERRORS = [
    # (kind, replace this, by this, the line that must be reported, words in the message,
    #  also an instance of)
    ("toml syntax", 'type = "resistor"', 'type = resistor', 'type = resistor',
     ["TOML syntax error"], None),
    ("unknown node type", '"resistor"', '"resistr"', 'type = "resistr"',
     ["unknown node type", "did you mean 'resistor'", "inductor"], pog.UnknownNodeTypeError),
    ("unknown key", 'R = "R_a"', 'R = "R_a"\nstat = 1', "stat = 1",
     ["unknown key 'stat'", "valid keys", "coefficient"], None),
    ("missing key", 'L = "L_a"\n', '', "[nodes.La]", ["needs the key 'coefficient'"], None),
    ("bad expression", 'L = "L_a"', 'L = "L_a +* 2"', 'L = "L_a +* 2"',
     ["cannot parse", "column"], pog.ExpressionError),
    ("unknown unit", '"0.5 Ohm"', '"0.5 Ohms"', 'R_a = "0.5 Ohms"', ["unknown unit 'Ohms'"],
     pog.UnitError),
    ("unknown parameter", 'R = "R_a"', 'R = "2*R_b"', 'R = "2*R_b"',
     ["unknown name 'R_b'", "did you mean 'R_a'"], pog.ExpressionError),
    ("section to unknown node", 'to = "Ra"', 'to = "Rb"', 'to = "Rb"',
     ["unknown node 'Rb'", "Ra"], pog.DanglingSectionError),
    ("section without to", 'from = "La"\nto = "Ra"', 'from = "La"', None,
     ["has no 'to'"], None),
    ("unknown time function", 'R = "R_a"', 'R = "R_a*foo(t)"', 'R = "R_a*foo(t)"',
     ["foo(t)", "time_varying = true"], None),
    ("unknown parameter key", 'L_a = {value', 'L_a = {valu', "L_a = {valu",
     ["unknown key 'valu'", "did you mean 'value'"], None),
    ("variable twice", 'input = "V_a"', 'input = "I_a"', 'state = "I_a"',
     ["'I_a' is already defined by node 'V'"], None),
    ("state named like a parameter", 'state = "I_a"', 'state = "R_a"', 'state = "R_a"',
     ["also declared as a parameter"], None),
    ("bad reading", 'state = "I_a"', 'state = "I_a"\ntime_varying = true',
     "time_varying = true", ["\"state\", \"momentum\" or \"energy\""], None),
    ("flat gain", '[nodes.Ra]', '[nodes.G]\ntype = "gyrator"\nK = [1, 2]\n[nodes.Ra]',
     "K = [1, 2]", ["ambiguous"], None),
    ("ragged matrix", 'R = "R_a"', 'R = [["R_a", 0], [0]]', 'R = [["R_a", 0], [0]]',
     ["different lengths"], None),
    ("boolean coefficient", 'R = "R_a"', 'R = true', "R = true",
     ["expected a number or an expression"], None),
    ("unknown top-level table", '[parameters]', '[parameter]', '[parameter]',
     ["unknown key 'parameter'", "did you mean 'parameters'"], None),
    ("alias and coefficient", 'L = "L_a"', 'L = "L_a"\ncoefficient = 1', "coefficient = 1",
     ["same coefficient twice"], None),
    ("spring with both", '[nodes.Ra]',
     '[nodes.S]\ntype = "spring"\nstiffness = 1\ncompliance = 1\n[nodes.Ra]', "compliance = 1",
     ["exactly one of stiffness"], None),
    ("nonlinear input clash", '[nodes.Ra]',
     '[nodes.f]\ntype = "nonlinear"\nfunction = "2*I_a"\ninput = "I_a"\n[nodes.Ra]',
     'input = "I_a"\n', ["input name 'I_a'"], None),
    ("parameter list value", 'R_a = "0.5 Ohm"', 'R_a = [1]', "R_a = [1]",
     ["cannot use [1] as a value"], None),
    ("bad dim", 'input = "V_a"', 'dim = 0', "dim = 0", ["positive integer"], None),
    ("duplicate section", 'from = "La"\nto = "Ra"', 'from = "La"\nto = "Ra"\n[[sections]]\n'
     'from = "Ra"\nto = "La"', None, ["already joined"], pog.DoubleConnectionError),
]


@pytest.mark.parametrize("kind, old, new, marker, words, also", ERRORS,
                         ids=[e[0] for e in ERRORS])
def test_each_error_kind_names_file_and_line(kind, old, new, marker, words, also):
    assert old in HEAD
    text = HEAD.replace(old, new, 1)
    exc = _fails(text)
    assert exc.line is not None, str(exc)
    if marker is not None:
        assert exc.line == _line_of(text, marker.splitlines()[0] if marker.strip() else marker)
    for w in words:
        assert w in str(exc), (w, str(exc))
    if also is not None:
        assert isinstance(exc, also)
    assert isinstance(exc, pog.ModelError)


def test_expression_error_column_points_into_the_expression():
    text = HEAD.replace('L = "L_a"', 'L = "L_a +* 2"')
    exc = _fails(text)
    line = text.splitlines()[exc.line - 1]
    assert line[exc.column - 1] == "*"
    text = HEAD.replace('R = "R_a"', 'R = "2*R_b"')
    exc = _fails(text)
    line = text.splitlines()[exc.line - 1]
    assert line[exc.column - 1:].startswith("R_b")


def test_syntax_error_line_and_column_come_from_the_toml_parser():
    text = "[model]\nname = \"x\"\n[nodes.A\n"
    exc = _fails(text)
    assert exc.line == 3 and exc.column is not None


def test_include_errors(tmp_path):
    _write(tmp_path / "motor.toml", MOTOR)
    cases = {
        "missing file": ('[include.m]\nfile = "nope.toml"\n', "cannot read 'nope.toml'"),
        "no file key": ('[include.m]\nshared = []\n', "has no 'file' key"),
        "shared unknown": ('[include.m]\nfile = "motor.toml"\nshared = ["K_x"]\n',
                           "shared parameter 'K_x' is not declared"),
        "set unknown": ('[include.m]\nfile = "motor.toml"\nset = {J_n = 1}\n',
                        "set names unknown parameter 'J_n'"),
        "join unknown port": ('[include.m]\nfile = "motor.toml"\n[[joins]]\na = "m.shaft"\n'
                              'b = "m.shft"\n', "unknown port 'm.shft'"),
    }
    for name, (text, words) in cases.items():
        f = _write(tmp_path / f"{name.replace(' ', '_')}.toml", text)
        with pytest.raises(pog.ModelFileError) as info:
            load_model(f)
        assert info.value.file == str(f), name
        assert info.value.line is not None, name
        assert words in str(info.value), (name, str(info.value))


def test_include_cycle_is_an_error(tmp_path):
    a = _write(tmp_path / "a.toml", '[include.b]\nfile = "b.toml"\n')
    _write(tmp_path / "b.toml", '[include.a]\nfile = "a.toml"\n')
    with pytest.raises(pog.ModelFileError, match="cycle"):
        load_model(a)


def test_missing_model_file_is_a_model_file_error(tmp_path):
    with pytest.raises(pog.ModelFileError, match="no such model file"):
        load_model(tmp_path / "missing.toml")
    with pytest.raises(pog.ModelFileError, match="did you mean 'pmsm'"):
        example_path("pmsn")


def test_derive_errors_can_be_located_in_the_file(tmp_path):
    from pog.io import locate_error
    text = '[nodes.T]\ntype = "effort_source"\n[nodes.J1]\ntype = "inertia"\nJ = 1\n' \
           '[nodes.J2]\ntype = "inertia"\nJ = 2\n[[sections]]\nchain = ["T", "J1", "J2"]\n'
    f = _write(tmp_path / "rigid.toml", text)
    with pytest.raises(pog.DependentStatesError) as info:
        pog.derive(load_model(f))
    located = locate_error(info.value, f)
    assert isinstance(located, pog.ModelFileError)
    assert isinstance(located, pog.DependentStatesError)
    assert located.line == _line_of(text, "[nodes.J1]")


def test_docs_list_every_node_type_and_key():
    doc = (pathlib.Path(__file__).resolve().parent.parent / "docs" / "model-files.md").read_text()
    rows = {m.group(1): m.group(0) for m in re.finditer(r"^\| `(\w+)` \|.*$", doc, re.M)}
    for name, typ in NODE_TYPES.items():
        assert name in rows, name
        for key in typ.valid_keys:
            if key not in ("type", "description"):
                assert f"`{key}`" in rows[name], (name, key)


def test_a_block_class_declares_its_model_file_type_once():
    """A new block class is in model files by declaring ``model_file``, nowhere else; a
    subclass that declares none is not, and a type name cannot be taken twice."""
    from pog.graph import NodeFileType, registry
    try:
        class Flywheel(pog.Inertia):
            type_name = "flywheel"
            model_file = NodeFileType(coefficient=("coefficient", "J_f"), keys=("state",),
                                      required=("coefficient",), doc="a flywheel J_f")

        class Unlisted(pog.Inertia):
            type_name = "unlisted"

        assert NODE_TYPES["flywheel"].cls is Flywheel and Flywheel.model_file.name == "flywheel"
        assert "unlisted" not in NODE_TYPES and Unlisted.model_file is None
        with pytest.raises(TypeError, match="already declared by Inertia"):
            class Again(pog.Inertia):
                type_name = "inertia"
                model_file = NodeFileType(coefficient=("J",))
        g = loads_model('[nodes.T]\ntype = "effort_source"\n[nodes.F]\ntype = "flywheel"\n'
                        'J_f = 2\nstate = "w"\n[[sections]]\nfrom = "T"\nto = "F"\n')
        assert isinstance(g.block("F"), Flywheel)
        assert [str(s) for s in pog.derive(g).states] == ["w"]
        with pytest.raises(pog.ModelFileError, match="unknown key 'time_varying'"):
            loads_model('[nodes.F]\ntype = "flywheel"\nJ_f = 2\ntime_varying = "energy"\n')
    finally:
        registry._REGISTRY.pop("flywheel", None)
    assert "flywheel" not in NODE_TYPES


# ----------------------------------------------------------------------------------------
# Robustness: whatever the text, the only exception is a ModelError
# ----------------------------------------------------------------------------------------

_EXAMPLE_TEXTS = [example_path(n).read_text() for n in EXAMPLES]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(_EXAMPLE_TEXTS), st.data())
def test_damaged_example_files_give_model_errors_only(text, data):
    lines = text.splitlines()
    i = data.draw(st.integers(0, len(lines) - 1))
    action = data.draw(st.sampled_from(["drop", "cut", "insert"]))
    if action == "drop":
        lines.pop(i)
    elif action == "cut":
        j = data.draw(st.integers(0, len(lines[i])))
        lines[i] = lines[i][:j]
    else:
        junk = data.draw(st.text(alphabet="ab_=\"'[]{}.,#0123456789 xt", max_size=12))
        lines.insert(i, junk)
    damaged = "\n".join(lines)
    try:
        g = loads_model(damaged, source="damaged.toml")
    except pog.ModelFileError as exc:
        assert str(exc).startswith("damaged.toml")
        return
    try:
        pog.derive(g)
    except pog.ModelError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=80))
def test_arbitrary_text_gives_model_file_errors_only(text):
    try:
        loads_model(text)
    except pog.ModelFileError:
        pass


@pytest.mark.parametrize("stiffness, message", [
    ('["0", "K_pr", "K_ra", "K_am"]', "stiffness entry 0 is zero"),
    ('[["K_pr", "K_pr"], ["K_pr", "K_pr"]]', "the stiffness matrix is singular"),
])
def test_a_spring_without_compliance_is_named(stiffness, message):
    """A zero mesh stiffness in the planetary example (found by the mutation fuzzer) used to
    end in sympy's NonInvertibleMatrixError; it must name the node."""
    text = example_path("planetary_elastic").read_text(encoding="utf-8")
    text = text.replace('stiffness = ["K_ps", "K_pr", "K_ra", "K_am"]',
                        f"stiffness = {stiffness}")
    if "[[" in stiffness:
        text = text.replace('state = ["F_ps", "F_pr", "F_ra", "F_am"]',
                            'state = ["F_ps", "F_pr"]')
    with pytest.raises(pog.CoefficientError, match=message) as info:
        loads_model(text, source="mutated.toml")
    assert "'K'" in str(info.value)


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n", '[model]\nname = "m"\n'])
def test_a_model_file_that_defines_nothing_is_refused(text):
    """An empty file used to load as a graph of nothing (and derive, exit 0)."""
    with pytest.raises(pog.ModelFileError, match="defines no nodes and no parameters") as info:
        loads_model(text, source="empty.toml")
    assert str(info.value).startswith("empty.toml: ") and "[nodes." in str(info.value)
    assert loads_model("[parameters]\nR = 1.0\n").parameters["R"].value == 1.0  # a part
