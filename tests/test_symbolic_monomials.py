"""`pog.symbolic.monomials.times` forms the very expression sympy's `Mul` forms."""

import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from pog.symbolic.monomials import power, replaced, times

t = sp.Symbol("t")
x, y, z = sp.symbols("x y z")
p = sp.Symbol("p", positive=True)
A, B = sp.symbols("A B", commutative=False)
J = sp.Function("J")(t)

_ATOMS = [x, y, z, p, J, t, sp.Dummy("d")]
_NUMBERS = [sp.S.Zero, sp.S.One, sp.S.NegativeOne, sp.Integer(2), sp.Integer(-3),
            sp.Rational(1, 2), sp.Rational(-2, 3)]
_OTHER = [sp.Float(1.5), sp.sqrt(2), sp.sin(x), A, x + y, -y - z, 2 * x + 1, sp.oo,
          sp.I, sp.Integer(2) ** sp.Rational(1, 3)]


@st.composite
def factor(draw, depth=2):
    kind = draw(st.integers(0, 5 if depth else 3))
    if kind == 0:
        return draw(st.sampled_from(_NUMBERS))
    if kind == 1:
        return draw(st.sampled_from(_ATOMS))
    if kind == 2:
        return draw(st.sampled_from(_ATOMS)) ** draw(st.integers(-3, 3))
    if kind == 3:
        return draw(st.sampled_from(_OTHER))
    if kind == 4:
        return sp.Mul(*draw(st.lists(factor(depth - 1), min_size=2, max_size=4)))
    return sp.Add(*draw(st.lists(factor(depth - 1), min_size=2, max_size=3)))


@settings(max_examples=200, deadline=None)
@given(st.lists(factor(), min_size=0, max_size=5))
def test_times_is_sympys_product(factors):
    expected = sp.Mul(*factors)
    got = times(*factors)
    assert got == expected
    assert sp.srepr(got) == sp.srepr(expected)
    assert got.is_commutative == expected.is_commutative


def test_times_of_a_chain_stage():
    """The products a gear stage forms: a ratio times a state, a coefficient times a square,
    a sum of dampers times a ratio (kept as a product), a number times a sum (distributed)."""
    n, w, v, b, c, d = sp.symbols("n w v b c d")
    for fs in [(n, w), (-n, w), (b, w ** 2), (-c - d, n), (sp.Integer(-2), d * n, w, v),
               (n ** 2, n ** -2), (sp.Integer(2), c + d), (sp.Rational(1, 2), 2 * (c + d)),
               (n, 1 / n), (J, J), (J, t ** -1)]:
        assert sp.srepr(times(*fs)) == sp.srepr(sp.Mul(*fs)), fs


@settings(max_examples=150, deadline=None)
@given(st.lists(factor(), min_size=1, max_size=3), st.integers(-3, 3))
def test_power_is_sympys_power(factors, n):
    b = sp.Mul(*factors)
    if b == 0 and n < 0:
        return
    expected = sp.Pow(b, sp.Integer(n))
    got = power(b, sp.Integer(n))
    assert sp.srepr(got) == sp.srepr(expected)


@settings(max_examples=150, deadline=None)
@given(factor(), st.dictionaries(st.sampled_from([x, y, J, z ** 2, x + y]), factor(),
                                 max_size=3))
def test_replaced_is_xreplace(e, rule):
    try:
        expected = e.xreplace(rule)
    except (ZeroDivisionError, ValueError):
        return
    assert sp.srepr(replaced(e, rule)) == sp.srepr(expected)


def test_replaced_in_a_power_balance():
    """A gear stage's dissipation with its two speeds put as one body's (``v = n w``)."""
    n, w, v, d, c, W = sp.symbols("n w v d c W")
    P = sp.expand(d * (n * w - v) ** 2 + c * v ** 2)
    rule = {w: W, v: n * W}
    assert sp.srepr(replaced(P, rule)) == sp.srepr(P.xreplace(rule))
    assert replaced(P, rule) == c * n ** 2 * W ** 2
