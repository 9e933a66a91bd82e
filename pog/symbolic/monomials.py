"""Products of monomials, formed as sympy forms them, without sympy's general ``Mul.flatten``.

A model's entries are mostly monomials ``c · Π bᵢ^eᵢ`` (a rational ``c``, commutative symbols,
applied functions such as ``J(t)`` or sums as ``bᵢ``, integer ``eᵢ``): a gain times a state, a ratio
times a coefficient. ``Mul.flatten`` handles every kind of factor (numbers under roots,
non-commutative factors, infinities, orders) and was about 40 % of deriving and reducing a
long chain. For monomial factors its result is fixed: the coefficients multiplied, the
exponents of equal bases added (a zero exponent drops the base), the powers ``Pow(b, e)``
sorted by sympy's canonical order (:meth:`sympy.Basic.compare`) behind the coefficient (left
out when it is 1; a zero coefficient is the product). A sum stays a factor unless it is
raised to a power or a number alone multiplies it (sympy distributes: ``2(x + y) = 2x + 2y``). :func:`times` forms exactly that
(equal, same ``srepr``) and leaves every other product to sympy.
"""

from __future__ import annotations

from functools import cmp_to_key

import sympy as sp
from sympy.core.function import AppliedUndef

__all__ = ["times", "power", "replaced", "symbols_of"]

_ORDER = cmp_to_key(sp.Basic.compare)  # the key of sympy's own sort of Mul arguments


def _base(b: sp.Basic) -> bool:
    return (b.is_Symbol or isinstance(b, AppliedUndef) or b.is_Add) and b.is_commutative is True


def _gather(e: sp.Basic, coeff: sp.Rational, powers: dict) -> sp.Rational | None:
    """Fold the monomial ``e`` into ``coeff`` and ``powers`` (base → integer exponent);
    ``None`` when ``e`` is not a monomial of the kind this module handles."""
    if e.is_Rational:
        return coeff * e
    if e.is_Pow:
        b, x = e.args
        if x.is_Integer and _base(b) and not b.is_Add:
            powers[b] = powers.get(b, 0) + int(x)
            return coeff
        return None
    if e.is_Mul:
        for a in e.args:
            coeff = _gather(a, coeff, powers)
            if coeff is None or a.is_Mul:
                return None
        return coeff
    if _base(e):
        powers[e] = powers.get(e, 0) + 1
        return coeff
    return None


def _distributes(factors, coeff, powers) -> bool:
    """Whether sympy distributes a number over a sum in this product: ``2·(x + y)`` is
    ``2x + 2y``, and of two factors one rational, the other ``c·(sum)``, gives a sum too."""
    others = [b for b, x in powers.items() if x != 0]
    if coeff != 1 and len(others) == 1:
        return True
    if len(factors) == 2:
        a, b = factors
        if b.is_Rational:
            a, b = b, a
        return bool(a.is_Rational and b.as_coeff_Mul()[1].is_Add)
    return False


def times(*factors: sp.Expr) -> sp.Expr:
    """``sympy.Mul(*factors)`` (the same expression) of sympy expressions: formed directly
    when every factor is a monomial (rational coefficient, commutative symbols, applied
    functions or sums as bases, integer exponents), by sympy otherwise."""
    factors = tuple(f for f in factors if f is not sp.S.One)  # as sympy drops them first
    coeff: sp.Rational | None = sp.S.One
    powers: dict[sp.Basic, int] = {}
    for f in factors:
        coeff = _gather(f, coeff, powers)
        if coeff is None:
            return sp.Mul(*factors)
    if coeff == 0:
        return sp.S.Zero
    sums = [b for b in powers if b.is_Add]
    if sums and (any(powers[b] != 1 for b in sums) or _distributes(factors, coeff, powers)):
        return sp.Mul(*factors)  # a power of a sum, or a number times a sum: sympy expands
    args = [b if x == 1 else sp.Pow(b, x) for b, x in powers.items() if x != 0]
    if len(args) == 2:
        if args[0].compare(args[1]) > 0:
            args.reverse()
    elif len(args) > 2:
        args.sort(key=_ORDER)
    if coeff != 1:
        args.insert(0, coeff)
    if len(args) < 2:
        return args[0] if args else sp.S.One
    # the arguments are sympy's canonical ones, so the product built from them is the one
    # sympy's evaluation gives (tests/test_symbolic_monomials.py holds them equal)
    return sp.Mul._from_args(args, True)


def power(b: sp.Expr, n: sp.Integer) -> sp.Expr:
    """``sympy.Pow(b, n)`` (the same expression) for an integer ``n``: a product of monomial
    factors is raised factor by factor, as sympy's ``Mul._eval_power`` does; any other base
    is left to sympy."""
    if b.is_Mul and b.is_commutative and not any(a.is_Add for a in b.args):
        return times(*[sp.Pow(a, n) for a in b.args])
    return sp.Pow(b, n)


def replaced(e: sp.Basic, rule: dict) -> sp.Basic:
    """``e.xreplace(rule)`` (the same expression): each node with a replaced argument rebuilt
    by its evaluated constructor, products by :func:`times` and integer powers by
    :func:`power`."""
    if e in rule:
        return rule[e]
    if not e.args:
        return e
    args = [replaced(a, rule) for a in e.args]
    if all(a is b for a, b in zip(args, e.args)):
        return e
    if e.is_Mul:
        return times(*args)
    if e.is_Pow and args[1].is_Integer:
        return power(args[0], args[1])
    return e.func(*args)


def symbols_of(e: sp.Basic, out: set[sp.Basic], seen: set[sp.Basic]) -> None:
    """Add ``e.free_symbols`` and ``e``'s applied functions (``J(t)``) to ``out``, in one walk
    of the sums, products and powers (``seen``: the subexpressions already walked); other
    nodes (a ``Derivative``, an ``Integral`` binding its variable) ask sympy."""
    stack = [e]
    while stack:
        a = stack.pop()
        if a in seen:
            continue
        seen.add(a)
        if a.is_Symbol:
            out.add(a)
        elif a.is_Add or a.is_Mul or a.is_Pow:
            stack.extend(a.args)
        elif isinstance(a, sp.core.function.AppliedUndef):
            out.add(a)
            stack.extend(a.args)
        elif not a.is_Number:
            out |= a.free_symbols
            out |= a.atoms(sp.core.function.AppliedUndef)
