"""Loading someone else's model must never run code, nor hang, nor exhaust memory.

Every entry point that takes text is fed the classic injection and resource-exhaustion
payloads: expressions and values in model files, ``pog derive --set``, ``hewl --set`` and
cycle CSV files. Each must be rejected quickly (well under 2 s) with a documented error
(the :class:`pog.ModelError` family; on the command line exit code 2 and one line
``pog: error: ...`` / ``hewl: error: ...``) that says where, and the sentinel file the
payloads try to create must never appear.
"""

from __future__ import annotations

import time

import pytest

import pog
from pog.cli import main as pog_main
from pog.io import EXAMPLES_DIR, loads_model

hewl_cli = pytest.importorskip("hewl.cli")
from hewl.cycle import loads_cycle  # noqa: E402
from hewl.simulation import parse_overrides  # noqa: E402
from clirun import call

SENTINEL = "PWNED"
LIMIT_S = 2.0

#: Expression texts that must never be accepted: code, attribute access, containers,
#: resource exhaustion, non-finite constants.
BAD_EXPRESSIONS = {
    "import": f"__import__('os').system('touch {SENTINEL}')",
    "subclasses": "().__class__.__bases__[0].__subclasses__()",
    "dunder attribute": "a.__class__",
    "attribute of a parameter": "K_t.__class__.__init__",
    "builtins": "__builtins__",
    "lambda": f"(lambda: __import__('os').system('touch {SENTINEL}'))()",
    "comprehension": "[c for c in ().__class__.__base__.__subclasses__()]",
    "eval": "eval('1')",
    "exec": f"exec(\"open('{SENTINEL}', 'w')\")",
    "open": f"open('{SENTINEL}', 'w')",
    "getattr": "getattr(K_t, '__class__')",
    "keyword argument": "sin(x=K_t)",
    "string": "'K_t'",
    "f-string": "f'{K_t}'",
    "walrus": "(K_t := 1)",
    "statement": "K_t; import os",
    "conditional": "K_t if 1 else 0",
    "subscript": "K_t[0]",
    "power tower": "9**9**9",
    "power tower of floats": "9.0**9.0**9.0",
    "huge power": "10**10**10",
    "negative huge power": "2**-9999",
    "huge base": "(10**30)**64",
    "huge integer": "1" + "0" * 5000,
    "big integer": "1" + "0" * 40,
    "exp overflow": "exp(1000)",
    "exp tower": "exp(exp(exp(1000)))",
    "division by zero": "K_t/0",
    "log of zero": "log(0)",
    "empty max": "max()",
    "imaginary": "sqrt(-1)*K_t",
    "deep parentheses": "(" * 1000 + "K_t" + ")" * 1000,
    "deep unary minus": "-" * 5000 + "K_t",
    "long sum": "+".join(["K_t"] * 3000),
    "deep calls": "sin(" * 500 + "K_t" + ")" * 500,
    "1 MB": "K_t+" * 250_000 + "K_t",
    "NUL": "K_t\x00",
}


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    """Every case runs in an empty folder; the sentinel must not appear there."""
    monkeypatch.chdir(tmp_path)
    yield
    assert not (tmp_path / SENTINEL).exists(), "a payload was executed"


def rejected(fn, *args, error=pog.ModelError, **kwargs) -> pog.ModelError:
    """Call ``fn``; it must raise ``error`` within LIMIT_S seconds. Returns the error."""
    t0 = time.perf_counter()
    with pytest.raises(error) as info:
        fn(*args, **kwargs)
    elapsed = time.perf_counter() - t0
    assert elapsed < LIMIT_S, f"rejection took {elapsed:.2f} s"
    return info.value


def run_cli(main, argv) -> tuple[int, str, str]:
    """``main(argv)`` in process: exit code, stdout, stderr, and the time bound."""
    t0 = time.perf_counter()
    got = call(main, argv)
    assert time.perf_counter() - t0 < LIMIT_S
    return got


def assert_one_line_error(code: int, err: str, prog: str) -> str:
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and lines[-1].startswith(f"{prog}: error: "), err
    assert sum(ln.startswith(f"{prog}: error:") for ln in lines) == 1, err
    assert "Traceback" not in err
    return lines[-1]


DC_MOTOR = (EXAMPLES_DIR / "dc_motor.toml").read_text(encoding="utf-8")
GAIN = 'K = "K_t"'
GAIN_LINE = DC_MOTOR[:DC_MOTOR.index(GAIN)].count("\n") + 1


def with_gain(text: str) -> str:
    """dc_motor.toml with the gyrator's gain replaced by ``text`` (a TOML literal string)."""
    assert "'''" not in text
    return DC_MOTOR.replace(GAIN, f"K = '''{text}'''")


# ------------------------------------------------------------------------------------------
# Model files
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("text", BAD_EXPRESSIONS.values(), ids=BAD_EXPRESSIONS.keys())
def test_model_file_expression_is_rejected_with_its_line(text):
    exc = rejected(loads_model, with_gain(text), source="motor.toml",
                   error=pog.ModelFileError)
    assert exc.file == "motor.toml" and exc.line == GAIN_LINE, str(exc)[:300]
    assert str(exc).startswith(f"motor.toml:{GAIN_LINE}:")
    if "\x00" not in text:  # TOML itself refuses a NUL character
        assert isinstance(exc, pog.ExpressionError) and "node 'Kt'" in str(exc)


@pytest.mark.parametrize("text", BAD_EXPRESSIONS.values(), ids=BAD_EXPRESSIONS.keys())
def test_parse_expression_rejects(text):
    exc = rejected(pog.parse_expression, text, symbols={"K_t": pog.symbol_for("K_t")},
                   allow_unknown=False, where="gain", error=pog.ExpressionError)
    assert str(exc).startswith("gain: ")


def test_parse_expression_still_accepts_physics():
    """The limits do not reject what models write."""
    K = pog.symbol_for("K_t")
    ok = ["K_t*30/pi", "sqrt(2)*K_t**2", "exp(-1000)*K_t", "(((K_t)))", "2**-64", "K_t**64",
          "max(K_t, 0)", "sin(10**30)", "1e300*K_t", "-(-(-K_t))"]
    for text in ok:
        assert pog.parse_expression(text, symbols={"K_t": K}, allow_unknown=False).has(K) \
            or "K_t" not in text


PARAMETER_VALUES = {
    "import": f"\"__import__('os').system('touch {SENTINEL}')\"",
    "attribute": '"K.__class__"',
    "lambda": '"lambda: 1"',
    "power tower": '"9**9**9"',
    "huge integer": "1" + "0" * 400,
    "huge integer text": '"1' + "0" * 400 + '"',
    "infinite": "inf",
    "nan": "nan",
    "unit exponent": '"1 m^999999999"',
    "1 MB text": '"' + "1" * 1_000_000 + '"',
}


@pytest.mark.parametrize("value", PARAMETER_VALUES.values(), ids=PARAMETER_VALUES.keys())
def test_model_file_parameter_value_is_rejected_with_its_line(value):
    text = DC_MOTOR.replace('K_t = {value = "0.05 Nm/A"', f"K_t = {{value = {value}")
    line = text[:text.index("K_t = {value")].count("\n") + 1
    exc = rejected(loads_model, text, source="motor.toml", error=pog.ModelFileError)
    assert isinstance(exc, (pog.UnitError, pog.ParameterError))
    assert exc.line == line and "parameter 'K_t'" in str(exc)


TOML_BOMBS = {
    "integer beyond 4300 digits": "x = 1" + "0" * 5000,
    "nested arrays": "x = " + "[" * 5000 + "]" * 5000,
    "nested inline tables": "x = " + "{a = " * 3000 + "1" + "}" * 3000,
    "1 MB of junk": "x" * 1_000_000,
    "NUL": "[model]\nname = \"m\x00\"",
    "node type": "[nodes.a]\ntype = \"__import__('os')\"",
}


@pytest.mark.parametrize("text", TOML_BOMBS.values(), ids=TOML_BOMBS.keys())
def test_toml_bombs_are_rejected(text):
    exc = rejected(loads_model, text, source="bomb.toml", error=pog.ModelFileError)
    assert exc.file == "bomb.toml"


def test_node_type_is_data_not_code():
    text = "[nodes.a]\ntype = \"__import__('os').system('touch PWNED')\"\n"
    with pytest.raises(pog.UnknownNodeTypeError) as info:
        loads_model(text, source="m.toml")
    assert info.value.line == 2 and "valid types" in str(info.value)


def test_file_names_too_long_are_errors():
    """A name longer than the file system allows is a located error, not an OSError."""
    name = "x" * 400 + ".toml"
    assert_one_line_error(*run_cli(pog_main, ["derive", name])[::2], "pog")
    from hewl.cycle import load_cycle
    with pytest.raises(pog.ModelFileError, match="not a usable file name"):
        load_cycle("x" * 400 + ".csv")


def test_integer_coefficient_beyond_float_range():
    exc = rejected(loads_model, DC_MOTOR.replace(GAIN, "K = 1" + "0" * 400),
                   error=pog.ModelFileError)
    assert exc.line == GAIN_LINE and "not a finite number" in str(exc)


@pytest.mark.parametrize("text", list(BAD_EXPRESSIONS.values())[:12] + [BAD_EXPRESSIONS["1 MB"]],
                         ids=list(BAD_EXPRESSIONS)[:12] + ["1 MB"])
def test_pog_derive_rejects_bad_model_file(tmp_path, text):
    path = tmp_path / "motor.toml"
    path.write_text(with_gain(text), encoding="utf-8")
    code, out, err = run_cli(pog_main, ["derive", str(path)])
    line = assert_one_line_error(code, err, "pog")
    assert f"motor.toml:{GAIN_LINE}:" in line
    assert out == ""


# ------------------------------------------------------------------------------------------
# --set on the command line
# ------------------------------------------------------------------------------------------

BAD_VALUES = {
    "import": f"__import__('os').system('touch {SENTINEL}')",
    "attribute": "R_a.__class__",
    "lambda": "lambda: 1",
    "power tower": "9**9**9",
    "huge integer": "1" + "0" * 5000,
    "overflow": "1e999",
    "nan": "nan",
    "inf": "inf",
    "unit exponent": "2 mH^999",
    "unknown unit": "2 furlong",
    "deep unary minus": "-" * 5000 + "1",
    "1 MB": "1" * 1_000_000,
    "empty": "",
}


@pytest.mark.parametrize("value", BAD_VALUES.values(), ids=BAD_VALUES.keys())
def test_pog_derive_set_rejects(value):
    code, out, err = run_cli(pog_main, ["derive", "dc_motor", "--set", f"R_a={value}"])
    line = assert_one_line_error(code, err, "pog")
    assert "--set" in line and out == ""


@pytest.mark.parametrize("value", BAD_VALUES.values(), ids=BAD_VALUES.keys())
def test_hewl_parse_overrides_rejects(value):
    exc = rejected(parse_overrides, [f"st.C_s={value}"])
    assert isinstance(exc, (pog.UnitError, pog.ParameterError))
    assert "st.C_s" in str(exc) or "--set" in str(exc)


@pytest.mark.parametrize("value", BAD_VALUES.values(), ids=BAD_VALUES.keys())
def test_hewl_equations_set_rejects(value):
    code, out, err = run_cli(hewl_cli.main, ["equations", "pmsm", "--set", f"L_se={value}"])
    line = assert_one_line_error(code, err, "hewl")
    assert "L_se" in line


@pytest.mark.parametrize("item", [f"__import__('os').system('touch {SENTINEL}')=1",
                                  "__class__=1", "=1", "no_equals_sign", "nosuch=1"])
def test_set_names_are_checked(item):
    assert_one_line_error(*run_cli(pog_main, ["derive", "dc_motor", "--set", item])[::2],
                          "pog")
    assert_one_line_error(*run_cli(hewl_cli.main, ["equations", "pmsm", "--set", item])[::2],
                          "hewl")


# ------------------------------------------------------------------------------------------
# Cycle files
# ------------------------------------------------------------------------------------------

CYCLE = "t [s],v [km/h],gear\n0,0,1\n10,5,2\n"
BAD_CYCLES = {
    "import in a cell": CYCLE + f"20,__import__('os').system('touch {SENTINEL}'),1\n",
    "expression in a cell": CYCLE + "20,9**9**9,1\n",
    "huge number": CYCLE + "20,1" + "0" * 5000 + ",1\n",
    "infinite": CYCLE + "20,inf,1\n",
    "nan": CYCLE + "20,nan,1\n",
    "gear out of range": CYCLE + "20,1,1e300\n",
    "1 MB cell": CYCLE + "20," + "1" * 1_000_000 + ",1\n",
    "1 MB quoted cell": CYCLE + '20,"' + "x" * 1_000_000 + "\n",
    "a million cells": CYCLE + "," * 1_000_000 + "\n",
    "unit injection": "t [__import__('os')],v [km/h]\n0,0\n1,1\n",
    "unit exponent": "t [s^999999999999],v [km/h]\n0,0\n1,1\n",
    "header bomb": "t [" + "s" * 1_000_000 + "],v [km/h]\n0,0\n1,1\n",
    "NUL": CYCLE + "20,\x00,1\n",
}


@pytest.mark.parametrize("text", BAD_CYCLES.values(), ids=BAD_CYCLES.keys())
def test_cycle_file_is_rejected_with_its_line(text):
    exc = rejected(loads_cycle, text, source="cycle.csv", error=pog.ModelFileError)
    expected = 1 if text.splitlines()[0] != CYCLE.splitlines()[0] else 4
    assert exc.file == "cycle.csv" and exc.line == expected, str(exc)[:300]


def test_long_flat_sums_are_not_deep_nesting():
    """A sum of 500 terms is ordinary model text, not a nesting attack."""
    import pog
    expr = pog.parse_expression("+".join(f"x{i}" for i in range(500)))
    assert len(expr.args) == 500
