"""The derivation's fast builders give exactly what sympy's own constructors give."""

import sympy as sp

from pog.symbolic.derivation import _expanded_dot
from pog.symbolic.matrices import immutable_column, immutable_sparse

x, y, z, a, b = sp.symbols("x y z a b")
J = sp.Function("J")(sp.Symbol("t"))


def _same(p, q):
    assert p == q and hash(p) == hash(q) and p.args == q.args and sp.srepr(p) == sp.srepr(q)
    assert type(p) is type(q) and p._rep.domain == q._rep.domain


def test_sparse_matrix_is_sympys_own():
    # entries of different sizes, floats (half a node each), rationals, zeros left out
    dok = {(0, 0): sp.Float(1.5) * x, (0, 1): x + y * z, (1, 0): sp.Integer(2), (1, 1): x,
           (2, 2): sp.Float(2.0), (2, 0): 0, (3, 1): -a * b / (1 + x) ** 2, (0, 3): J * y}
    _same(immutable_sparse(4, 4, dok), sp.ImmutableSparseMatrix(4, 4, dok))
    for dok in ({(0, 0): 1, (1, 1): 3}, {(0, 0): sp.Rational(1, 2), (1, 1): 1}, {}):
        _same(immutable_sparse(2, 3, dok), sp.ImmutableSparseMatrix(2, 3, dok))


def test_column_is_sympys_own():
    for col in ([x * y + 1], [x, 0, sp.Float(0.25) * J], [sp.Integer(3)]):
        _same(immutable_column(col), sp.ImmutableMatrix(col))


def test_power_as_distributed_sum_equals_expand():
    cases = [([x - 2 * y], [a * x + b * y]), ([x, J], [x ** 2 * a, -J * b + y]),
             ([x * (y + 1)], [a * (x - y)]),  # not sums of monomials: sympy's expand
             ([sp.sqrt(x + y)], [x]), ([x * y ** -1], [sp.Rational(1, 3) * y + z])]
    for u, v in cases:
        A, B = sp.Matrix(u), sp.Matrix(v)
        expected = sp.expand(sum(p * q for p, q in zip(u, v)))
        got = _expanded_dot(A, B)
        assert got == expected and sp.srepr(got) == sp.srepr(expected)
