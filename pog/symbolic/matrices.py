"""Building sympy matrices in time linear in their entries.

A model of ``n`` states has ``O(n)`` matrix entries; sympy's ``ImmutableSparseMatrix(n, m,
dok)`` orders its entries by each entry's full sort key (a walk of the whole expression, and
a comparison of such keys), and ``ImmutableMatrix(M)`` of a small matrix re-reads its input
through the general creation path. For a 1000-stage chain that was a third of the reduction.
The functions here give the very same objects (equal, same ``srepr``, same hash) by
ordering on what decides sympy's order anyway: the node count of each ``(key, value)`` pair
and then the key. Where the sympy in use lacks the internals relied on, they fall back to
the plain constructors.
"""

from __future__ import annotations

from typing import Mapping

import sympy as sp
from sympy.polys.domains import EXRAW, QQ, ZZ
from sympy.polys.matrices import DomainMatrix

__all__ = ["immutable_sparse", "immutable_column"]

_FAST = all(hasattr(c, "_fromrep") for c in (sp.ImmutableSparseMatrix, sp.ImmutableDenseMatrix))


def _nodes(e: sp.Basic) -> float:
    """The node count sympy's ``ordered`` ranks by first (a Float counts one half)."""
    if e.is_Float:
        return 0.5
    return 1 + sum(_nodes(a) for a in e.args)


def immutable_sparse(rows: int, cols: int, dok: Mapping[tuple[int, int], sp.Expr]
                     ) -> sp.ImmutableSparseMatrix:
    """``sp.ImmutableSparseMatrix(rows, cols, dok)``, zeros left out, in ``O(nnz log nnz)``
    with one walk of each entry."""
    smat = {}
    for k, v in dok.items():
        v = sp.sympify(v)
        if v != 0:
            smat[k] = v
    if not _FAST or any(isinstance(v, sp.MatrixBase) or not isinstance(v, sp.Expr)
                        for v in smat.values()):
        return sp.ImmutableSparseMatrix(rows, cols, smat)
    dod: dict[int, dict[int, sp.Expr]] = {}
    for (i, j), v in smat.items():
        dod.setdefault(i, {})[j] = v
    rep = DomainMatrix(dod, (rows, cols), EXRAW)
    types = set(map(type, smat.values()))
    if all(issubclass(t, sp.Rational) for t in types):
        rep = rep.convert_to(ZZ if all(issubclass(t, sp.Integer) for t in types) else QQ)
    # sympy's Dict orders its items by (node count, default sort key); the sort key of an
    # item (i, j) → v is decided by (i, j), all keys being distinct pairs of integers
    items = sorted(((4 + _nodes(v), i, j, v) for (i, j), v in smat.items()),
                   key=lambda t: t[:3])
    pairs = [sp.Tuple(sp.Tuple(sp.Integer(i), sp.Integer(j)), v) for _, i, j, v in items]
    d = sp.Basic.__new__(sp.Dict, *pairs)
    d.elements = frozenset(pairs)
    d._dict = dict(pairs)
    obj = sp.Basic.__new__(sp.ImmutableSparseMatrix, sp.Integer(rows), sp.Integer(cols), d)
    obj._rows, obj._cols, obj._rep = rows, cols, rep
    return obj


def immutable_column(entries: list[sp.Expr]) -> sp.ImmutableDenseMatrix:
    """``sp.ImmutableMatrix(entries)`` (a column) without the general creation path."""
    if not _FAST:
        return sp.ImmutableMatrix(entries)
    return sp.ImmutableDenseMatrix._new(len(entries), 1, [sp.sympify(e) for e in entries],
                                        copy=False)
