"""Grammar-based fuzzing: inputs built to be *valid in structure* so that the cases reach
deep into pog instead of dying at the first syntax check.

* expressions generated from :mod:`pog.expr`'s grammar (numbers with their extremes,
  names, ``+ - * / **``, every function and constant the parser accepts): the parser
  returns a finite real sympy expression or raises an :class:`~pog.errors.ExpressionError`,
  nothing else, within a hypothesis deadline;
* graphs valid by construction (a tree of energy stores with dampers and sources, as
  :mod:`tests.test_properties` builds them, written out as a model file with random
  values): they derive, and a short simulation gives a result or a pog error;
* model files as structurally valid TOML with random content, through ``pog derive`` and
  ``pog draw``: exit 0, or exit 2 with one line on stderr, never a traceback.

The default run keeps every test to a few seconds (``max_examples`` small, fixed
examples); the ``slow`` marker runs the same tests with many more examples. The fraction of
cases that reach each stage is printed (``pytest -s``) and asserted to stay high.
"""

from __future__ import annotations

import collections
import math
import os

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pog
from pog.cli import main as pog_main
from pog.expr import FUNCTIONS, parse_expression
from clirun import call, check_exit

STAGES: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)

EXPLORE = bool(os.environ.get("POG_FUZZ_EXPLORE"))


def budget(examples: int, deadline: int = 3000) -> settings:
    return settings(max_examples=examples, deadline=deadline, derandomize=not EXPLORE,
                    database=None, suppress_health_check=[HealthCheck.too_slow,
                                                          HealthCheck.data_too_large,
                                                          HealthCheck.filter_too_much])


@pytest.fixture(scope="module", autouse=True)
def _stages():
    yield
    print("\nstages reached:\n" + "\n".join(
        f"  {kind}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items()))
        for kind, c in sorted(STAGES.items())))


@pytest.fixture(autouse=True)
def _in_a_new_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the commands write their files there


# ------------------------------------------------------------------------------------------
# Expressions
# ------------------------------------------------------------------------------------------

_NUMBERS = st.one_of(
    st.integers(0, 10**6).map(str),
    st.sampled_from(["0", "0.0", "1", "2", "10", "1e308", "1.7976931348623157e308", "1e309",
                     "5e-324", "1e-400", "4.9e-324", "2.2250738585072014e-308", "1e-300",
                     "9" * 40, "1" + "0" * 330, "0.5", ".5", "1.", "1_000", "0x10", "1e3",
                     "3.141592653589793", "1e-18"]),
    st.floats(allow_nan=False, allow_infinity=False).map(lambda v: repr(abs(v))),
)
_NAMES = st.sampled_from(["t", "x", "a_1", "R", "omega", "em2.L_se", "pi", "E", "K_t"])
_ARITY = {name: (2, 2) if name == "atan2" else (1, 3) if name.lower() in ("min", "max")
          else (1, 1) for name in FUNCTIONS}


def _expressions() -> st.SearchStrategy[str]:
    leaf = st.one_of(_NUMBERS, _NAMES)

    def extend(inner):
        unary = st.tuples(st.sampled_from(["-", "+"]), inner).map(lambda p: f"{p[0]}{p[1]}")
        binary = st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**"]), inner).map(
            lambda p: f"({p[0]}){p[1]}({p[2]})" if p[1] == "**" else f"{p[0]} {p[1]} {p[2]}")
        paren = inner.map(lambda e: f"({e})")
        call = st.sampled_from(sorted(FUNCTIONS)).flatmap(
            lambda f: st.lists(inner, min_size=_ARITY[f][0], max_size=_ARITY[f][1]).map(
                lambda args: f"{f}({', '.join(args)})"))
        varying = st.sampled_from(["r", "M_v"]).map(lambda f: f"{f}(t)")
        return st.one_of(unary, binary, paren, call, varying)

    return st.recursive(leaf, extend, max_leaves=10)


def check_expression(text: str) -> None:
    """The parser's contract: a finite real sympy expression, or an ExpressionError."""
    try:
        expr = parse_expression(text)
    except pog.ExpressionError as exc:
        assert str(exc).strip()
        STAGES["expressions"]["ExpressionError"] += 1
        return
    assert isinstance(expr, sp.Basic), (text, expr)
    assert not expr.has(sp.zoo, sp.oo, -sp.oo, sp.nan), (text, expr)
    if expr.is_number:
        value = complex(sp.N(expr, 17))
        assert math.isfinite(value.real) and abs(value.imag) <= 1e-9 * max(1, abs(value.real)), \
            (text, expr, value)
    STAGES["expressions"]["parsed"] += 1


@budget(200)
@given(_expressions())
def test_generated_expressions_parse_or_raise_expression_error(text):
    check_expression(text)


@pytest.mark.slow
@budget(5000, deadline=10000)
@given(_expressions())
def test_generated_expressions_many(text):
    check_expression(text)


@pytest.mark.parametrize("text", [
    # found by the grammar fuzzer (each raised something else, or returned a non-real value)
    "atan2(0, 0)", "(0)**(-1)", "Min()", "log(-1)", "sqrt(-2)", "acos(2)", "(-8)**(0.5)",
    "0**0", "(1e308)*(10)", "exp(1e6)", "Heaviside(0)", "1/(pi - pi)",
])
def test_expressions_the_fuzzer_found(text):
    check_expression(text)


# ------------------------------------------------------------------------------------------
# Graphs valid by construction → derive → simulate
# ------------------------------------------------------------------------------------------

_POSITIVE = st.one_of(st.floats(0.05, 20.0), st.sampled_from([1e-6, 1e-3, 1e3, 1e6]))


@st.composite
def valid_models(draw, max_stores: int = 5):
    """A model file of a tree of energy stores: each store hangs from an earlier one through
    a direct section (kinds differ), a transformer (kinds differ) or a gyrator (kinds
    equal), in a random direction; some carry a damper or a source of the other kind;
    coefficients are random positive numbers, some through parameters, some with a unit;
    optional outputs read the states. Valid by construction: it must derive."""
    n = draw(st.integers(1, max_stores))
    kinds = [draw(st.sampled_from(["flow", "effort"])) for _ in range(n)]
    params = ["[parameters]"]
    lines: list[str] = []

    def section(a: str, b: str) -> None:
        lines.extend(["[[sections]]", f'from = "{a}"', f'to = "{b}"'])

    for i in range(n):
        value = draw(_POSITIVE)
        if draw(st.booleans()):
            params.append(f"p{i} = {value!r}")
            value_text = f'"p{i}"'
        else:
            value_text = repr(value)
        lines += [f"[nodes.S{i}]", 'type = "storage"', f'kind = "{kinds[i]}"',
                  f"coefficient = {value_text}", f'state = "x{i}"']
        if i:
            parent = draw(st.integers(0, i - 1))
            a, b = (f"S{parent}", f"S{i}") if draw(st.booleans()) else (f"S{i}", f"S{parent}")
            gain = draw(st.floats(0.2, 5.0) | st.floats(-5.0, -0.2))
            if kinds[i] == kinds[parent]:
                lines += [f"[nodes.k{i}]", 'type = "gyrator"', f"gain = {gain!r}"]
                section(a, f"k{i}")
                section(f"k{i}", b)
            elif draw(st.booleans()):
                lines += [f"[nodes.k{i}]", 'type = "transformer"', f"gain = {gain!r}"]
                section(a, f"k{i}")
                section(f"k{i}", b)
            else:
                section(a, b)
        if draw(st.booleans()):
            lines += [f"[nodes.d{i}]", 'type = "static"', f"coefficient = {draw(_POSITIVE)!r}"]
            section(f"S{i}", f"d{i}")
        if draw(st.booleans()):
            src = "flow_source" if kinds[i] == "effort" else "effort_source"
            lines += [f"[nodes.u{i}]", f'type = "{src}"', f'input = "u{i}"']
            section(f"u{i}", f"S{i}")
    if draw(st.booleans()):
        lines += ["[outputs]", f'y = "{draw(st.floats(-3, 3))!r}*x0 + x{n - 1}"']
    return "\n".join((params if len(params) > 1 else []) + lines) + "\n"


def simulate_text(text: str) -> None:
    graph = pog.io.loads_model(text, source="fuzz.toml")
    STAGES["valid graphs"]["loaded"] += 1
    model = pog.derive(graph)
    STAGES["valid graphs"]["derived"] += 1
    cm = pog.compile_model(model, backend="numpy")
    x0 = {name: 0.1 * (k + 1) for k, name in enumerate(cm.state_names)}
    try:
        res = pog.simulate(cm, (0.0, 0.05), x0, inputs={u: 1.0 for u in cm.input_names},
                           dt_out=0.01, max_wall_time=1.0, method="Radau")
    except pog.ModelError as exc:
        assert str(exc).strip()
        STAGES["valid graphs"][f"simulate: {type(exc).__name__}"] += 1
        if os.environ.get("POG_FUZZ_SHOW"):
            print("\n---\n" + text + str(exc))
        return
    assert len(res.t) == 6 and all(np.isfinite(v).all() for v in res.channels.values())
    assert abs(res.energy_balance.relative_error) < 1e-3, res.energy_balance
    STAGES["valid graphs"]["simulated"] += 1


@budget(10, deadline=20000)
@given(valid_models())
def test_valid_graphs_derive_and_simulate(text):
    simulate_text(text)


def test_valid_graphs_derive_mostly():
    """What fraction of the generated graphs reach derivation and simulation (was 6 % of
    the random graphs of test_fuzz): every one derives, as they are valid by construction;
    most simulate (a very stiff one may spend its wall-time budget, a pog error)."""
    counts = STAGES["valid graphs"]
    if not counts["loaded"]:
        pytest.skip("run with test_valid_graphs_derive_and_simulate")
    assert counts["derived"] == counts["loaded"]
    assert counts["simulated"] >= 0.7 * counts["derived"], counts


@pytest.mark.slow
@budget(400, deadline=30000)
@given(valid_models(max_stores=8))
def test_valid_graphs_many(text):
    simulate_text(text)


# ------------------------------------------------------------------------------------------
# Structurally valid TOML with random content → pog derive / pog draw
# ------------------------------------------------------------------------------------------

_TYPES = sorted(pog.io.NODE_TYPES) + ["nope", "Mass", ""]
_KEYS = ["type", "M", "K", "L", "C", "R", "b", "k", "r", "state", "input", "kind", "dim",
         "gyrator", "function", "coefficient", "time_varying", "bogus", "value", "unit"]
_NODE_NAMES = st.sampled_from(["a", "b", "c", "d", "R", "em2", "x0", "bad name", "é", "1a"])
_TOML_STRINGS = st.one_of(
    st.sampled_from(["p", "2*p", "-p", "x0", "r(t)", "1 kg", "2 mH", "5 furlong", "sin(t)",
                     "9**9**9", "1/0", "", "#", "nan", "__import__('os')", "a", "b", "flow",
                     "effort", "mass", "spring", "u", "y"]),
    st.text(alphabet="abpx01+-*/() .", max_size=8))
_TOML_SCALAR = st.one_of(
    _TOML_STRINGS.map(lambda s: '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'),
    st.integers(-10**6, 10**6).map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.sampled_from(["true", "false", "nan", "inf", "-inf", "1e308", "[]", "{}", "[[1, 0]]",
                     '[["p"], ["q"]]', "[1, 2]", '{value = 1, unit = "kg"}',
                     "{time_varying = true}"]))


@st.composite
def toml_models(draw):
    """Syntactically valid TOML in the model-file layout (parameters, nodes with a type and
    keys, sections, joins, outputs, includes) with random names, keys and values."""
    out = []
    if draw(st.booleans()):
        out.append("[parameters]")
        for name in draw(st.lists(st.sampled_from(["p", "q", "r", "M", "t", "x0"]),
                                  max_size=3, unique=True)):
            out.append(f"{name} = {draw(_TOML_SCALAR)}")
    names = draw(st.lists(_NODE_NAMES, min_size=1, max_size=4, unique=True))
    for name in names:
        out.append(f'[nodes."{name}"]')
        out.append(f'type = "{draw(st.sampled_from(_TYPES))}"')
        for key in draw(st.lists(st.sampled_from(_KEYS[1:]), max_size=3, unique=True)):
            out.append(f"{key} = {draw(_TOML_SCALAR)}")
    for _ in range(draw(st.integers(0, 4))):
        a, b = draw(st.sampled_from(names)), draw(st.sampled_from(names + ["zz"]))
        out += ["[[sections]]", f'from = "{a}"', f'to = "{b}"']
        if draw(st.booleans()):
            out.append(f"{draw(st.sampled_from(['gain', 'dim', 'name', 'bogus']))} = "
                       f"{draw(_TOML_SCALAR)}")
    if draw(st.integers(0, 4)) == 0:
        target = draw(st.sampled_from(['"nosuch.toml"', '"/dev/zero"', '"."', "1"]))
        out += ["[include.sub]", f"file = {target}"]
    if draw(st.booleans()):
        out += ["[outputs]", f"y = {draw(_TOML_SCALAR)}"]
    return "\n".join(out) + "\n"


def run_main(main, argv: list[str], prog: str) -> int:
    """Run a command line in process: exit 0, or exit 2 with exactly one ``prog: error:``
    line last on stderr; never a traceback or another code. Returns the code."""
    code, _, err = call(main, argv)
    check_exit(argv, code, err, prog)
    return code


def fuzz_command(command: str, text: str, extra: list[str]) -> None:
    path = "fuzz_model.toml"
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    argv = [command, path, *extra]
    if command == "draw":
        argv += ["--out", "fuzz_draw.svg", "--force"]
    code = run_main(pog_main, argv, "pog")
    syntax = False
    if code == 2:  # the TOML was valid: no case may stop at the syntax check
        try:
            pog.io.loads_model(text, source=path)
        except pog.ModelFileError as exc:
            syntax = "TOML syntax error" in str(exc)
        except pog.ModelError:
            pass
    assert not syntax, text
    STAGES[f"pog {command} (valid TOML)"]["exit 0" if code == 0 else "exit 2"] += 1


_EXTRA = st.lists(st.sampled_from(["--set", "p=1", "p=2 kg", "q=", "=1", "nosuch=3",
                                   "--format", "json", "latex", "--layout", "spring",
                                   "--show-values", "--standalone"]), max_size=3)


#: a third of the texts are valid models (to reach exit 0), the rest random content
_TEXTS = st.one_of(toml_models(), toml_models(), valid_models(3))


@budget(80)
@given(_TEXTS, _EXTRA)
def test_pog_derive_on_valid_toml(text, extra):
    extra = [e for e in extra if e not in ("--layout", "spring", "--show-values")]
    fuzz_command("derive", text, extra)


@budget(6, deadline=10000)
@given(_TEXTS, _EXTRA)
def test_pog_draw_on_valid_toml(text, extra):
    extra = [e for e in extra if e not in ("--format", "json", "latex", "--standalone")]
    fuzz_command("draw", text, extra)


@pytest.mark.slow
@budget(3000, deadline=20000)
@given(st.sampled_from(["derive", "draw"]), _TEXTS, _EXTRA)
def test_pog_commands_on_valid_toml_many(command, text, extra):
    drop = ("--layout", "spring", "--show-values") if command == "derive" else \
        ("--format", "json", "latex", "--standalone")
    fuzz_command(command, text, [e for e in extra if e not in drop])


# ------------------------------------------------------------------------------------------
# hewl commands: random argument lists around a tiny cycle
# ------------------------------------------------------------------------------------------

TINY_CYCLE = "t [s], v [km/h], gear\n0, 0, 1\n0.5, 2, 1\n1, 0, 1\n"
_CYCLES = {"tiny.csv": TINY_CYCLE, "bad.csv": "t [s], v [km/h]\n0, 0\n-1, 3\n",
           "units.csv": "t [s], v [furlong]\n0, 0\n1, 0\n", "empty.csv": "",
           "day.csv": "t [s], v [km/h]\n0, 0\n86400, 0\n"}
_HEWL = {
    "simulate": ["--cycle", "tiny.csv", "bad.csv", "units.csv", "empty.csv", "day.csv",
                 "nosuch.csv", ".", "--model", "elastic", "rigid", "nope", "--set",
                 "Delta_T=1", "Delta_T=20 km", "st.C_s=40 F", "st.C_s=-1", "nosuch=1",
                 "V_s_min=390", "V_s_ref=300", "--out", "out1", "tiny.csv", "--force",
                 "--exact-qreq", "-h", "--", "-x", "--strategy", "ecms", "aecms", "nope",
                 "--s", "-1", "5e-5"],
    "sweep": ["--param", "Delta_T=15:25:1", "st.C_s=30:70:1", "a=1:2:1", "Delta_T=1:0:2",
              "Delta_T=15:25:1000000", "Delta_T", "--samples", "1", "0", "-3", "--seed",
              "x", "--cycle", "tiny.csv", "bad.csv", "--model", "rigid", "--workers", "1",
              "0", "--out", "sw1", "tiny.csv", "--force", "--set", "nosuch=1", "-h"],
    "compare": ["--cycle", "tiny.csv", "bad.csv", "nosuch.csv", "--set", "nosuch=1",
                "--out", "cmp1", "tiny.csv", "--force", "--no-losses", "--workers", "0",
                "-3", "-h"],
    "report": ["--out", "rep1", "tiny.csv", "--force", "--figures", "nosuch", "-h"],
    "optimize": ["--method", "dp", "ecms", "nope", "--grid", "2", "11", "x", "--engine-grid",
                 "6x4", "1x4", "6by4", "--dt", "0.1", "0.3", "0", "-1", "--engine-off", "--s",
                 "-1", "5e-5", "--cycle", "tiny.csv", "bad.csv", "nosuch.csv", "--set",
                 "nosuch=1", "st.C_s=40 F", "--out", "opt1", "tiny.csv", "--force", "-h"],
}


@st.composite
def hewl_argv(draw, command: str):
    tokens = draw(st.lists(st.one_of(st.sampled_from(_HEWL[command]),
                                     st.text(alphabet="ab=:-.1 ", max_size=6)), max_size=5))
    fixed = {"simulate": ["--cycle", "tiny.csv", "--no-figures"],
             "sweep": ["--cycle", "tiny.csv", "--workers", "1", "--no-figures"],
             "compare": ["--cycle", "tiny.csv", "--no-figures", "--no-losses"],
             "report": [],
             "optimize": ["--cycle", "tiny.csv", "--no-figures", "--grid", "11",
                          "--engine-grid", "6x4"]}[command]
    return [command, *fixed, *tokens]


def run_hewl(argv: list[str]) -> None:
    hewl_cli = pytest.importorskip("hewl.cli")
    for name, text in _CYCLES.items():
        with open(name, "w", encoding="utf-8") as f:
            f.write(text)
    code = run_main(hewl_cli.main, argv, "hewl")
    STAGES[f"hewl {argv[0]}"]["exit 0" if code == 0 else "exit 2"] += 1


@pytest.mark.parametrize("command", ["sweep", "report", "optimize"])
@budget(4, deadline=None)
@given(data=st.data())
def test_hewl_commands_exit_0_or_2(command, data):
    """The commands that fail or finish in seconds; simulate and compare run the whole
    model (tens of seconds a case) and are fuzzed in the slow run."""
    run_hewl(data.draw(hewl_argv(command)))


@pytest.mark.slow
@pytest.mark.parametrize("command", ["simulate", "sweep", "compare", "report", "optimize"])
@budget(80, deadline=None)
@given(data=st.data())
def test_hewl_commands_many(command, data):
    run_hewl(data.draw(hewl_argv(command)))
