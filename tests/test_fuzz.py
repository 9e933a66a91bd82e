"""Fuzzing: random and mutated model files, cycle files and command lines.

The only outcomes allowed are a result or one of the documented errors: the
:class:`pog.ModelError` family, or on the command line exit code 2 with one line
``pog: error: ...`` / ``hewl: error: ...``. Any other exception, an internal-error exit
code or a case that takes longer than its deadline fails. The runs are bounded
(``max_examples`` and a per-case deadline) so that the whole file stays well under a
minute; the number of cases tried per input kind and their outcomes are printed at the end
(``pytest -s``) and written to ``fuzz_counts.json`` in pytest's temporary folder.

The default run replays fixed examples (deterministic, as CI needs); set
``POG_FUZZ_EXPLORE=1`` to draw new examples on every run and hunt for holes.
"""

from __future__ import annotations

import collections
import json
import os
import pathlib
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pog
from pog.cli import main as pog_main
from pog.io import EXAMPLES_DIR, NODE_TYPES, loads_model

hewl_cli = pytest.importorskip("hewl.cli")
from hewl.cycle import loads_cycle  # noqa: E402
from clirun import call, check_exit  # noqa: E402

COUNTS: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)

#: the default run (and so CI) replays the same examples every time, so that a commit
#: cannot fail on a hole it did not open; POG_FUZZ_EXPLORE=1 draws new ones on each run,
#: for hunting (a hole found that way becomes a fixed regression test)
EXPLORE = bool(os.environ.get("POG_FUZZ_EXPLORE"))
FUZZ = settings(max_examples=400, deadline=2000, derandomize=not EXPLORE, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])
FUZZ_CLI = settings(FUZZ, max_examples=300)
FUZZ_CHEAP = settings(FUZZ, max_examples=1500)


@pytest.fixture(scope="module", autouse=True)
def _report(tmp_path_factory):
    """Run in an empty folder (``--out`` files land there), check that no payload created
    its sentinel file, and report the counts."""
    folder = tmp_path_factory.mktemp("fuzz")
    old = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(old)
    assert not (folder / "PWNED").exists(), "a payload was executed"
    lines = [f"  {kind}: {sum(c.values())} cases ({', '.join(f'{k} {v}' for k, v in sorted(c.items()))})"
             for kind, c in sorted(COUNTS.items())]
    print("\nfuzz cases tried per input kind:\n" + "\n".join(lines))
    out = tmp_path_factory.getbasetemp() / "fuzz_counts.json"
    out.write_text(json.dumps({k: dict(v) for k, v in COUNTS.items()}, indent=2))


def outcome(kind: str, fn, *args, **kwargs):
    """Run ``fn``; a result or a ModelError is fine (counted), anything else propagates."""
    try:
        result = fn(*args, **kwargs)
    except pog.ModelError as exc:
        assert str(exc).strip(), "an error without a message"
        COUNTS[kind][f"error:{_base_class(exc)}"] += 1
        return None
    COUNTS[kind]["ok"] += 1
    return result


def _base_class(exc: pog.ModelError) -> str:
    """The documented class of ``exc``: for a located error of another class (a
    ``ModelFileError`` that is also an ``ExpressionError``), that other class."""
    names = [c.__name__ for c in type(exc).__mro__ if c.__module__ == "pog.errors"]
    specific = [n for n in names if n not in ("ModelFileError", "ModelError")]
    return (specific or names)[0]


# ------------------------------------------------------------------------------------------
# Mutations
# ------------------------------------------------------------------------------------------

NASTY = ["__import__('os').system('touch PWNED')", "a.__class__", "lambda: 1", "9**9**9",
         "1" + "0" * 400, "(" * 300 + "1" + ")" * 300, "-" * 3000 + "1", "1/0", "log(0)",
         "sqrt(-1)", "exp(1000)", "nan", "inf", "-1", "0", "1e999", "", " ", "\x00",
         "\u202e", "K_t(t)", "t", "omega", "x" * 2000, "2 mH", "5 furlong", "1 m^99",
         '"', "'", "[", "]", "{", "}", "=", "\n", "#", "\\", "é", "Ω", "1e-300", "sin(t)"]
_PIECES = st.one_of(st.sampled_from(NASTY), st.text(max_size=12),
                    st.integers(-10**6, 10**6).map(str),
                    st.floats(allow_nan=True, allow_infinity=True).map(repr))


@st.composite
def mutated(draw, text: str, n_max: int = 4):
    """``text`` with a few character, line or value mutations."""
    for _ in range(draw(st.integers(1, n_max))):
        op = draw(st.sampled_from(["char", "delete", "insert", "line_del", "line_dup",
                                   "line_swap", "value"]))
        if not text:
            text = draw(_PIECES)
            continue
        i = draw(st.integers(0, len(text) - 1))
        lines = text.split("\n")
        a = draw(st.integers(0, len(lines) - 1))
        b = draw(st.integers(0, len(lines) - 1))
        if op == "char":
            text = text[:i] + draw(st.characters()) + text[i + 1:]
        elif op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 40)):]
        elif op == "insert":
            text = text[:i] + draw(_PIECES) + text[i:]
        elif op == "line_del":
            text = "\n".join(lines[:a] + lines[a + 1:])
        elif op == "line_dup":
            text = "\n".join(lines[:a] + [lines[a]] + lines[a:])
        elif op == "line_swap":
            lines[a], lines[b] = lines[b], lines[a]
            text = "\n".join(lines)
        else:
            spans = [m.span(1) for m in re.finditer(r'"([^"\n]*)"', text)] or \
                    [m.span() for m in re.finditer(r"[^,\n]+", text)]
            if spans:
                s, e = draw(st.sampled_from(spans))
                text = text[:s] + draw(_PIECES) + text[e:]
    return text


EXAMPLES = {p.stem: p.read_text(encoding="utf-8") for p in sorted(EXAMPLES_DIR.glob("*.toml"))}


def load_and_derive(kind: str, text: str) -> None:
    graph = outcome(kind, loads_model, text, source="fuzz.toml")
    if graph is not None:
        COUNTS[kind]["ok"] -= 1
        model = outcome(kind, pog.derive, graph)
        if model is not None:
            model.to_text()


# ------------------------------------------------------------------------------------------
# Model files
# ------------------------------------------------------------------------------------------

@FUZZ
@given(st.data())
def test_mutated_model_files(data):
    name = data.draw(st.sampled_from(sorted(EXAMPLES)))
    text = data.draw(mutated(EXAMPLES[name]))
    load_and_derive("model file (mutated example)", text)


@FUZZ_CHEAP
@given(st.text(alphabet=st.sampled_from(list('[]{}="\',.#\n abtyepnodsfrmx0123456789_-+*/()')),
               max_size=300))
def test_random_text_model_files(text):
    load_and_derive("model file (random text)", text)


_NAMES = st.sampled_from(["a", "b", "c", "d", "e"])
_VALUE = st.one_of(st.sampled_from(['"p"', '"q"', '"2*p"', '"-p"', '"p*x1"', '"r(t)"', "1", "0",
                                    '"x1"', "[[1, 0]]", '[["p"], ["q"]]', "[1, 2]", '"1 kg"',
                                    '"p*sign(v)"', "true", "{}"]),
                   st.sampled_from(NASTY).map(json.dumps))


_KEY_VALUES = {
    "state": None, "input": None, "kind": st.sampled_from(['"flow"', '"effort"', '"both"']),
    "gyrator": st.sampled_from(["true", "false", '"yes"']),
    "dim": st.sampled_from(["1", "2", "0", "-1", '"2"']),
    "time_varying": st.sampled_from(['"state"', '"momentum"', '"energy"', "true", '"x"']),
}


@st.composite
def random_models(draw):
    """Small TOML graphs built from the real node types and their keys (sometimes a wrong
    one), random values and random sections: they reach the derivation often."""
    out = ['[parameters]', 'p = "2 kg"', "q = {}", "r = {time_varying = true}"]
    nodes = draw(st.lists(_NAMES, min_size=1, max_size=5, unique=True))
    for k, n in enumerate(nodes):
        typ = draw(st.sampled_from(sorted(NODE_TYPES) + ["nope"]))
        out += [f"[nodes.{n}]", f'type = "{typ}"']
        spec = NODE_TYPES.get(typ)
        keys = list(spec.required) if spec else []
        keys = [spec.coefficient[0] if spec and key in spec.coefficient else key
                for key in keys]
        extra = draw(st.lists(st.sampled_from(
            list(spec.valid_keys[1:]) if spec else ["coefficient"]) | st.just("bogus"),
            max_size=2))
        for key in dict.fromkeys(keys + extra):
            if key in ("state", "input"):
                out.append(f'{key} = "x{k}"')
            elif key in _KEY_VALUES:
                out.append(f"{key} = {draw(_KEY_VALUES[key])}")
            else:
                out.append(f"{key} = {draw(_VALUE)}")
    for _ in range(draw(st.integers(0, 6))):
        a, b = draw(_NAMES), draw(_NAMES)
        out += ["[[sections]]", f'from = "{a}"', f'to = "{b}"']
    if draw(st.booleans()):
        out += ["[outputs]", f"y = {draw(_VALUE)}"]
    return "\n".join(out) + "\n"


@FUZZ
@given(random_models())
def test_random_model_graphs(text):
    load_and_derive("model file (random graph)", text)


# ------------------------------------------------------------------------------------------
# Cycle files
# ------------------------------------------------------------------------------------------

CYCLE_TEXT = (pathlib.Path(hewl_cli.__file__).parent / "data" / "cycle_realistic.csv") \
    .read_text(encoding="utf-8")


@FUZZ_CHEAP
@given(st.data())
def test_mutated_cycle_files(data):
    text = data.draw(mutated(CYCLE_TEXT, n_max=6))
    cycle = outcome("cycle file (mutated)", loads_cycle, text, source="fuzz.csv")
    if cycle is not None:
        # a loaded cycle is usable: every channel is finite and times increase
        for channel in cycle.breakpoints:
            ts, vs = cycle.breakpoints[channel]
            assert (np.diff(ts) >= 0).all() and np.isfinite(vs).all()
            cycle.value(channel, 0.5 * cycle.duration)


# ------------------------------------------------------------------------------------------
# Command lines (in process)
# ------------------------------------------------------------------------------------------

def run_cli(main, argv, prog: str, kind: str) -> None:
    code, _, err = call(main, argv)
    check_exit(argv, code, err, prog)
    COUNTS[kind]["ok" if code == 0 else "exit 2"] += 1


_POG_TOKENS = st.one_of(
    st.sampled_from(["derive", "examples", "dc_motor", "rlc", "pmsm", "quarter_car",
                     "two_inertia_shaft", "nosuch", "nosuch.toml", ".", "", "--format", "-f",
                     "text", "latex", "json", "xml", "--out", "-o", "out.txt", "out.tex",
                     "--set", "R_a=1", "R_a=2 mH", "L_a=1 mH", "R_a=", "=1", "R_a",
                     "R_a=__import__('os')", "R_a=9**9**9", "R_a=nan", "--standalone",
                     "--force", "--traceback", "--version", "-h", "--", "-x"]),
    st.sampled_from(NASTY), st.text(max_size=8))


@FUZZ_CLI
@given(st.sampled_from(["derive", "examples"]), st.lists(_POG_TOKENS, max_size=6))
def test_pog_command_lines(command, tokens):
    run_cli(pog_main, [command, *tokens], "pog", f"pog {command} arguments")


_HEWL_TOKENS = st.one_of(
    st.sampled_from(["pmsm", "storage", "planetary", "transmission", "full", "nosuch",
                     "--reduced", "--format", "text", "latex", "json", "xml", "--set",
                     "L_se=1 mH", "R_s=0.1", "st.C_s=40 F", "C_s=-1", "r_s=1 m", "L_se=",
                     "L_se=__import__('os')", "L_se=9**9**9", "nosuch=1", "--no-check-geometry",
                     "-h", "--", "-x"]),
    st.sampled_from(NASTY), st.text(max_size=8))


@FUZZ_CLI
@given(st.lists(_HEWL_TOKENS, max_size=6))
def test_hewl_equations_command_lines(tokens):
    run_cli(hewl_cli.main, ["equations", *tokens], "hewl", "hewl equations arguments")

