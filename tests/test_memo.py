"""What is remembered between builds of a model (parsed texts, maps found dissipative) must
never carry one build's answer into another build where the answer differs."""

import pytest
import sympy as sp

import pog
from pog.expr import parse_expression


def test_a_text_is_parsed_again_when_its_names_mean_something_else():
    p, q = sp.Symbol("p"), sp.Symbol("q")
    assert parse_expression("a*x + 1", symbols={"a": p}) == p * sp.Symbol("x") + 1
    assert parse_expression("a*x + 1", symbols={"a": q}) == q * sp.Symbol("x") + 1
    assert parse_expression("a*x + 1") == sp.Symbol("a") * sp.Symbol("x") + 1
    # a dotted name looks up the whole name
    assert parse_expression("em2.L", symbols={"em2.L": p}) == p


def test_an_error_is_raised_again_with_the_where_of_its_own_call():
    for where in ("block 'one' formula", "block 'two' formula"):
        with pytest.raises(pog.ExpressionError, match=where):
            parse_expression("1/0 + u", where=where)
    parse_expression("u", allow_unknown=True)
    with pytest.raises(pog.ExpressionError, match="unknown name 'u'"):
        parse_expression("u", allow_unknown=False)


def _graph(b: float) -> pog.Graph:
    g = pog.Graph("nl")
    g.parameter("J", 1.0)
    g.parameter("b", b)
    g.add(pog.Inertia("J1", "J", state="w"), pog.NonlinearStatic("f", "b*vv*abs(vv)", input="vv"))
    g.connect("J1", "f")
    return g


def test_a_map_found_dissipative_is_judged_again_with_other_values():
    """A cached model's graph is checked at every build (``check_graph``); the check of a
    nonlinear map is remembered by its function *and* the values of its parameters."""
    pog.symbolic.check_graph(_graph(0.3))
    pog.symbolic.check_graph(_graph(0.3))
    with pytest.raises(pog.CoefficientError, match="gives power out"):
        pog.symbolic.check_graph(_graph(-0.3))


def test_blocks_of_one_formula_each_get_their_own_signals():
    """Two ``Expression`` blocks of the same text share its parse; each one's output is its
    own inputs' formula."""
    a = pog.blocks.Expression("ya", {"u": "sa"}, "2*u + 1")
    b = pog.blocks.Expression("yb", {"u": "sb"}, "2*u + 1")
    sa, sb = sp.Symbol("sa"), sp.Symbol("sb")

    class Ctx:
        def param(self, name, value):
            return sp.Symbol(name)

    assert a.equations([sa], Ctx()) == [2 * sa + 1]
    assert b.equations([sb], Ctx()) == [2 * sb + 1]
