"""The geometric relations of a gear set's radii (:meth:`pog.reduce.GearSet.geometry`): a
relation, what it means, the values of both sides and whether it holds, and the helpers
that evaluate and print them."""

from __future__ import annotations

import dataclasses

import sympy as sp

from ..errors import ModelError

__all__ = ["GeometryRelation", "GeometryWarning", "equality", "triangle", "solved", "txt",
           "fmt_rel"]


class GeometryWarning(UserWarning):
    """A gear set's radii contradict each other, and the check was asked to warn only."""


@dataclasses.dataclass(frozen=True)
class GeometryRelation:
    """One geometric condition of a gear set: ``relation`` (a sympy ``Eq``, or an inequality
    for two meshing planets), what it means, the values of both sides (m, ``None`` without
    values) and whether it holds (``None`` when it cannot be decided)."""

    relation: sp.Basic
    meaning: str
    lhs_value: float | None
    rhs_value: float | None
    holds: bool | None
    unit: str = "m"

    @property
    def residual(self) -> float | None:
        """``lhs − rhs`` of an equality (m): by how much it fails, 0 when it holds; ``None``
        without values (and for a violated fit of two planets, an inequality)."""
        if self.lhs_value is None or self.rhs_value is None:
            return None
        if self.holds:
            return 0.0
        return self.lhs_value - self.rhs_value if isinstance(self.relation, sp.Eq) else None

    def describe(self) -> str:
        if self.holds is None:
            return f"{self.meaning}: {fmt_rel(self.relation)} (not checked: no values)"
        state = "holds" if self.holds else "violated"
        text = (f"{self.meaning}: {fmt_rel(self.relation)} {state}: "
                f"{_fmt_side(self.relation, 0)} = {_fmt_val(self.lhs_value, self.unit)}, "
                f"{_fmt_side(self.relation, 1)} = {_fmt_val(self.rhs_value, self.unit)}")
        if not self.holds and isinstance(self.relation, sp.Eq):
            text += f" (residual {_fmt_val(self.residual, self.unit)})"
        return text


def fmt_rel(rel: sp.Basic) -> str:
    if isinstance(rel, sp.Eq):
        return f"{txt(rel.lhs)} = {txt(rel.rhs)}"
    return txt(rel)


def _fmt_side(rel: sp.Basic, k: int) -> str:
    if isinstance(rel, sp.Eq):
        return txt(rel.args[k])
    return ["|a1 − a2|", "r_p1 + r_p2"][k]


def txt(e: sp.Basic) -> str:
    return str(e).replace("__", ".").replace("**", "^")


def _fmt_val(v: float | None, unit: str) -> str:
    if v is None:
        return "?"
    from ..units import unit_factor
    try:
        f = unit_factor(unit) if unit and unit != "m" else 1.0
    except ModelError:
        f, unit = 1.0, "m"
    return f"{v / f:.6g} {unit}"


def solved(eq: sp.Eq, sym: sp.Expr) -> sp.Eq:
    """``eq`` solved for ``sym`` when it enters linearly (``r_r1 = 2 r_p + r_s``)."""
    expr = sp.expand(eq.lhs - eq.rhs)
    c = expr.coeff(sym)
    if c == 0 or (sp.expand(expr - c * sym)).has(sym):
        return eq
    return sp.Eq(sym, sp.expand(-(expr - c * sym) / c), evaluate=False)


def _eval(e: sp.Expr, vals) -> float | None:
    v = sp.sympify(e).xreplace({k: sp.Float(x) for k, x in vals.items()})
    if v.free_symbols:
        return None
    return float(v)


def _unit_of(e: sp.Basic, units) -> str:
    us = {units.get(s, "") for s in e.free_symbols}
    us.discard("")
    return us.pop() if len(us) == 1 else "m"


def equality(eq: sp.Eq, meaning: str, vals, units) -> GeometryRelation:
    lv, rv = _eval(eq.lhs, vals), _eval(eq.rhs, vals)
    if lv is None or rv is None:
        holds = None
    else:
        holds = abs(lv - rv) <= 1e-9 * max(abs(lv), abs(rv), 1e-12)
    return GeometryRelation(eq, meaning, lv, rv, holds, _unit_of(eq, units))


def triangle(a1, a2, d, meaning, vals, units) -> GeometryRelation:
    rel = sp.And(sp.Le(sp.Abs(a1 - a2), d), sp.Le(d, a1 + a2))
    v1, v2, vd = _eval(a1, vals), _eval(a2, vals), _eval(d, vals)
    if v1 is None or v2 is None or vd is None:
        return GeometryRelation(rel, meaning, None, None, None, _unit_of(d, units))
    tol = 1e-9 * max(abs(v1), abs(v2), abs(vd))
    holds = abs(v1 - v2) <= vd + tol and vd <= v1 + v2 + tol
    return GeometryRelation(rel, meaning, abs(v1 - v2), vd, holds, _unit_of(d, units))
