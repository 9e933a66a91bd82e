"""The held Min/Max/Abs of code generation (pog.compile.held) have the values and the
almost-everywhere derivatives of the functions they hold."""

import math
import random

import pytest
import sympy as sp

from pog.compile.codegen import _CPrinter, _PyPrinter, jacobian_entries
from pog.compile.held import HeldAbs, HeldMax, HeldMin, held

x, y, z, p = sp.symbols("x y z p")
EXPRS = [
    sp.Min(x**2 + y, sp.Max(z, 3 * x), 5) + sp.Abs(sp.Max(x, y) / p) * x,
    sp.Max(0, sp.Min(1, (x - y) / p)) * sp.tanh(z) - sp.Abs(x * y - z),
    sp.Min(sp.Max(x * z, -2), sp.Abs(y) + 1, p * x),
]


def _num(e, point):
    return float(e.subs(point))


@pytest.mark.parametrize("e", EXPRS)
def test_held_expressions_have_the_same_values(e):
    (h,) = held([e])
    assert h.has(HeldMin, HeldMax, HeldAbs)
    assert not any(type(a) in (sp.Min, sp.Max, sp.Abs) for a in sp.preorder_traversal(h))
    rnd = random.Random(1)
    for _ in range(20):
        point = {s: rnd.uniform(-3, 3) for s in (x, y, z)}
        point[p] = rnd.choice([-1, 1]) * rnd.uniform(0.5, 2)
        assert _num(h, point) == pytest.approx(_num(e, point), rel=1e-12, abs=1e-12)
        # the printed Python computes the same
        code = _PyPrinter(vector=False).doprint(h)
        got = eval(code, {"math": math, "min": min, "max": max, "abs": abs},
                   {str(k): v for k, v in point.items()})
        assert got == pytest.approx(_num(e, point), rel=1e-12, abs=1e-12)
    assert "fmin" in _CPrinter().doprint(h) or "fmax" in _CPrinter().doprint(h)


@pytest.mark.parametrize("e", EXPRS)
def test_jacobian_of_held_functions_is_the_difference_quotient(e):
    rows, cols, vals = jacobian_entries([e], [x, y, z])
    rnd = random.Random(2)
    for _ in range(10):
        point = {s: rnd.uniform(-3, 3) for s in (x, y, z)}
        point[p] = rnd.uniform(0.5, 2)
        for c, d in zip(cols, vals):
            s = (x, y, z)[c]
            h = 1e-6
            up, dn = dict(point), dict(point)
            up[s] += h
            dn[s] -= h
            fd = (_num(e, up) - _num(e, dn)) / (2 * h)
            assert _num(d, point) == pytest.approx(fd, rel=1e-5, abs=1e-5)


def test_held_of_numbers_is_the_number():
    assert HeldMax(0, sp.Float(0.25)) == sp.Float(0.25)
    assert HeldMin(2, 3) == 2
    assert HeldAbs(-2) == 2
    assert (HeldMax(0, x) + HeldAbs(x - 3)).subs(x, 0.5) == pytest.approx(3.0)
