"""The safe expression parser (pog.expr) and the name checks: bounded work, located errors,
no silently changed number, nothing after a ``#`` dropped, no name with a trailing newline.

A hang is tested in a subprocess with a timeout, never by timing inside the test process.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest
import sympy as sp

import pog
from pog.io import EXAMPLES_DIR, loads_model
from pog.names import check_name
from pog.reduce import GearSet

ROOT = pathlib.Path(__file__).resolve().parent.parent
K = pog.symbol_for("K_t")

#: short texts whose exact evaluation by sympy ran for minutes (or would): each must be
#: parsed or refused at once
EXPLOSIVE = [
    "(9+4**-18)**-(4**-18)",              # a power of a rational with denominator 4**18
    "(9+4**-18)**(4**-18)",
    "7**(1/4**18)*K_t",
    "(10**30*10**30*10**30*10**30*10**30*10**30*10**30*10**30*10**30*10**30+7)**(63/64)",
    "exp(exp(exp(4)))",
    "sin(10**30*10**30*10**30*10**30*10**30*10**30*10**30*10**30*10**30*10**30*10**30)",
    "+".join(f"sin({k})" for k in range(1, 1000)),  # checked from its parts, not re-evaluated
]


def parse_in_subprocess(text: str) -> str:
    """What ``parse_expression(text)`` prints in a fresh interpreter ("ok" or the
    ExpressionError), given 20 s."""
    code = ("import sys, pog\n"
            "try:\n"
            "    pog.parse_expression(sys.argv[1], where='gain')\n"
            "    print('ok')\n"
            "except pog.ExpressionError as exc:\n"
            "    print(exc)\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    done = subprocess.run([sys.executable, "-c", code, text], env=env, capture_output=True,
                          text=True, timeout=20)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip()


@pytest.mark.parametrize("text", EXPLOSIVE, ids=[t[:30] for t in EXPLOSIVE])
def test_parse_work_is_bounded(text):
    parse_in_subprocess(text)


def test_a_huge_fractional_power_is_refused_naming_the_exponent():
    msg = parse_in_subprocess("(9+4**-18)**-(4**-18)")
    assert "denominator above 64" in msg and "at column 13" in msg and "decimal" in msg, msg


@pytest.mark.parametrize("text, part", [
    ("2.5/0.0", "the expression"),
    ("K_t + 2.5/0.0", "'2.5/0.0'"),
    ("atan2(0,0)**0", "'atan2(0,0)'"),
    ("2**cosh(1e308)", "'cosh(1e308)'"),
    ("exp(1e308)*K_t", "'exp(1e308)'"),
    ("1e-300*1e-300", "the expression"),
    ("0.0**-1", "the expression"),
])
def test_numeric_failures_are_located_expression_errors(text, part):
    """Not ZeroDivisionError, TypeError or decimal.InvalidOperation from inside sympy."""
    with pytest.raises(pog.ExpressionError) as e:
        pog.parse_expression(text, where="gain")
    msg = str(e.value)
    assert msg.startswith("gain: ") and part in msg and "at column" in msg, msg


@pytest.mark.parametrize("text", ["acos(2)", "(-8)**(1/3)", "asin(-3)*K_t", "log(-2)",
                                  "(-2)**0.5"])
def test_complex_constants_are_refused_at_parse_time(text):
    with pytest.raises(pog.ExpressionError, match="is not real") as e:
        pog.parse_expression(text, symbols={"K_t": K}, where="gain")
    assert text in str(e.value)


@pytest.mark.parametrize("text, words", [
    ("1e-400", "too small for a double"),
    ("-1e-400*K_t", "too small for a double"),
    ("1e400", "beyond floating-point range"),
    ("K_t*1e400", "beyond floating-point range"),
])
def test_numbers_a_double_cannot_hold_are_refused(text, words):
    with pytest.raises(pog.ExpressionError, match=words):
        pog.parse_expression(text, symbols={"K_t": K})


def test_numbers_a_double_holds_are_kept():
    assert pog.parse_expression("5e-324") == sp.Float(5e-324)  # the smallest subnormal
    assert pog.parse_expression("0e-400").is_zero and pog.parse_expression("0.0").is_zero
    assert pog.parse_expression("-(8**(1/3))") == -2
    x = sp.Symbol("x")
    assert pog.parse_expression("x**(1/3)") == x ** sp.Rational(1, 3)
    assert pog.parse_expression("x**(1/64)") == x ** sp.Rational(1, 64)
    assert pog.parse_expression("exp(-1000)*x") == sp.exp(-1000) * x


@pytest.mark.parametrize("text, col", [("1 + 2 # + K_t", 7), ("K_t # a comment", 5),
                                       ("K_t*(2#\n+1)", 7)])
def test_hash_is_refused_not_a_comment(text, col):
    with pytest.raises(pog.ExpressionError, match="'#' is not allowed") as e:
        pog.parse_expression(text, symbols={"K_t": K})
    assert f"at column {col}" in str(e.value)


def test_hash_in_a_model_file_expression_is_located():
    text = (EXAMPLES_DIR / "dc_motor.toml").read_text(encoding="utf-8")
    line = text[:text.index('K = "K_t"')].count("\n") + 1
    with pytest.raises(pog.ModelFileError, match="'#' is not allowed") as e:
        loads_model(text.replace('K = "K_t"', 'K = "K_t # 2*K_t"'), source="m.toml")
    assert e.value.line == line and isinstance(e.value, pog.ExpressionError)


@pytest.mark.parametrize("name", ["J_c\n", "J_c\r\n", "J_c ", "\nJ_c"])
def test_a_name_with_a_newline_or_space_fails_every_name_check(name):
    with pytest.raises(pog.ModelError, match="invalid"):
        check_name(name, "node")
    with pytest.raises(pog.ModelError, match="invalid"):
        pog.Graph("m").parameter(name, 1.0)
    with pytest.raises(pog.ModelError, match="invalid body name"):
        GearSet("gs").body(name, "sun", 1.0, radius=0.1)


#: texts whose fault is in the syntax: refused by check_syntax, without sympy, exactly as
#: parse_expression refuses them
SYNTAX_FAULTS = ["x.__class__", "x[0]", "lambda: 1", "'a'", "a if b else c", "sin(x, k=1)",
                 "_x + 1", "a // b", "not a", "~a", "1e-400", "1e999",
                 "100000000000000000000000000000000 + x", "a < b", "f(x)", "f(2)", "g(t, t)",
                 "(a)(t)(t)", "R_a # r", "", "   ", "x +", "sin(" * 70 + "x" + ")" * 70,
                 "Derivative(x)", "Derivative(x, (t, 1, 2))", "a.b()", "2j", "True + x",
                 "-" * 70 + "x"]


@pytest.mark.parametrize("text", SYNTAX_FAULTS)
def test_syntax_check_refuses_as_the_parser_does(text):
    with pytest.raises(pog.ExpressionError) as full:
        pog.parse_expression(text, symbols={"x": sp.Dummy("x")}, where="block 'e' formula")
    with pytest.raises(pog.ExpressionError) as cheap:
        pog.expr.check_syntax(text, local=["x"], where="block 'e' formula")
    assert str(cheap.value) == str(full.value)


@pytest.mark.parametrize("text", ["1/0", "x + acos(2)", "x**100", "sin(x, x)", "exp(1000)",
                                  "Derivative(x, y)"])
def test_faults_of_values_are_left_to_the_parser(text):
    """What needs the algebra is not judged by the syntax check (and still refused by the
    parser)."""
    pog.expr.check_syntax(text, local=["x"])
    with pytest.raises(pog.ExpressionError):
        pog.parse_expression(text, symbols={"x": sp.Dummy("x")})


@pytest.mark.parametrize("text", ["a*x + em2.L_se", "x/(eta*V) + pi*E", "sin(t) + R_q(t)*x",
                                  "max(x, em1__T_max) - Min(b.c.d, 2)", "K_t*x**2",
                                  "sign(x)*abs(w_eps)"])
def test_syntax_names_are_the_parsed_symbols(text):
    """The names the syntax check reports are those of the parsed expression's symbols
    (dotted), the local names, ``pi`` and ``E`` left out."""
    x = sp.Dummy("x")
    parsed = pog.parse_expression(text, symbols={"x": x})
    _, names = pog.expr.check_syntax(text, local=["x"])
    assert names == {s.name.replace("__", ".") for s in parsed.free_symbols if s != x}


def test_syntax_normal_form_ignores_spacing_only():
    form = pog.expr.check_syntax("a*x + 1", local=["x"])[0]
    assert pog.expr.check_syntax(" ( a * x )+1 ", local=["x"])[0] == form
    assert pog.expr.check_syntax("a*x + 1.0", local=["x"])[0] != form
    assert pog.expr.check_syntax("x*a + 1", local=["x"])[0] != form
