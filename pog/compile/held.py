"""``Min``, ``Max`` and ``Abs`` that are not simplified again each time they are rebuilt.

sympy simplifies a ``Min``/``Max`` whenever it is constructed: it compares every pair of
arguments (``factor_terms`` of each difference, then assumptions), at a cost that grows
with the size of the arguments. Code generation rebuilds every expression several times
(renaming symbols, the real symbols of the Jacobian, its derivatives, cse), and a ``Min``
of the wheel loader's control (a limit on a torque, a saturation) holds large arguments:
those comparisons were nine tenths of the compile step on an empty cache, and they decide
nothing new, as the model's own ``Min``/``Max`` were simplified when it was derived.
Likewise ``∂|a|/∂x``: sympy writes it with ``re(a)`` and ``im(a)`` whenever it cannot
prove ``a`` real (a quotient by a parameter), and expands both.

:func:`held` gives the expressions with each ``Min``/``Max``/``Abs`` replaced by
:class:`HeldMin`/:class:`HeldMax`/:class:`HeldAbs`: subclasses, printed as the functions
they hold, whose construction only orders their arguments, and whose derivatives are
those almost everywhere of real arguments (every quantity of a model is real):
``∂ min(a, b)/∂a = H(b − a)``, ``∂ max(a, b)/∂a = H(a − b)``, ``∂|a|/∂a = sgn a``, with
the Heaviside step ``H`` and the sign left for the run time to evaluate.
"""

from __future__ import annotations

from typing import Iterable, Mapping

import sympy as sp
from sympy.core.expr import Expr
from sympy.core.sorting import ordered

__all__ = ["HeldMin", "HeldMax", "HeldAbs", "held"]


def _build(cls, args):
    """The node of ``cls`` over ``args`` without the pairwise simplification (duplicates
    dropped and the arguments ordered, as an evaluated one: equal nodes stay equal);
    numbers alone give the number."""
    argset = frozenset(sp.sympify(a) for a in args)
    if all(a.is_Number for a in argset):
        return cls.__mro__[2](*argset)
    if len(argset) == 1:
        return next(iter(argset))
    obj = Expr.__new__(cls, *ordered(argset))
    obj._argset = argset
    return obj


def _step(arg: sp.Expr) -> sp.Expr:
    """``H(arg)``, evaluated only for a number (proving the sign of a large expression
    costs more than the run time's test)."""
    return sp.Heaviside(arg) if arg.is_Number else sp.Heaviside(arg, evaluate=False)


class _HeldMinMax:
    """What :class:`HeldMin` and :class:`HeldMax` share: construction without the
    simplification, numeric evaluation as the function held, and
    ``∂f(a_1 … a_n)/∂a_k = H(±(f_{j≠k} a_j − a_k))`` (Heaviside; ``+`` for min)."""

    args: tuple
    _sign = 1

    def __new__(cls, *args, **assumptions):
        return _build(cls, args)

    def _eval_evalf(self, prec):
        return type(self).__mro__[2](*self.args)._eval_evalf(prec)

    def fdiff(self, argindex=1):
        k = argindex - 1
        if not 0 <= k < len(self.args):
            raise sp.ArgumentIndexError(self, argindex)
        others = type(self)(*[a for j, a in enumerate(self.args) if j != k])
        return _step(self._sign * (others - self.args[k]))


class HeldMin(_HeldMinMax, sp.Min):
    """``min(a, b, …)``, built without sympy's simplification of its arguments;
    ``∂ min(a_1 … a_n)/∂a_k = H(min_{j≠k} a_j − a_k)``."""


class HeldMax(_HeldMinMax, sp.Max):
    """``max(a, b, …)``, built without sympy's simplification of its arguments;
    ``∂ max(a_1 … a_n)/∂a_k = H(a_k − max_{j≠k} a_j)``."""

    _sign = -1


class HeldAbs(sp.Abs):
    """``|a|`` of a real ``a``, built without sympy's evaluation."""

    def __new__(cls, arg, **assumptions):
        arg = sp.sympify(arg)
        return sp.Abs(arg) if arg.is_Number else Expr.__new__(cls, arg)

    def _eval_evalf(self, prec):
        return sp.Abs(*self.args)._eval_evalf(prec)

    def _eval_derivative(self, x):
        """``∂|a|/∂x = sgn(a) ∂a/∂x`` (``a`` real; almost everywhere)."""
        a = self.args[0]
        da = a.diff(x)
        if da == 0:
            return sp.Integer(0)
        return (sp.sign(a) if a.is_Number else sp.sign(a, evaluate=False)) * da


_HELD = {sp.Min: HeldMin, sp.Max: HeldMax, sp.Abs: HeldAbs}
_UNEVALUATED = (sp.Heaviside, sp.sign)


def held(exprs: Iterable[sp.Basic], replace: Mapping[sp.Basic, sp.Basic] | None = None,
         memo: dict | None = None) -> list[sp.Basic]:
    """``exprs`` with every ``Min``/``Max``/``Abs`` held (the same values) and the
    subexpressions in ``replace`` replaced (as :meth:`~sympy.core.basic.Basic.xreplace`
    does), in one pass. Subexpressions shared between the expressions are rebuilt once;
    ``memo`` (a dict) shares that work between calls with the same ``replace``."""
    replace = replace or {}
    memo = {} if memo is None else memo

    def walk(e: sp.Basic) -> sp.Basic:
        r = replace.get(e)
        if r is not None:
            return r
        if not e.args:
            return e
        hit = memo.get(e)
        if hit is not None:
            return hit
        args = tuple(walk(a) for a in e.args)
        cls = _HELD.get(type(e))
        if cls is not None:
            out: sp.Basic = cls(*args)
        elif type(e) in _UNEVALUATED and not args[0].is_Number:
            # H(a), sgn(a) of a large a: proving its sign costs more than the run time's test
            out = e.func(*args, evaluate=False)
        elif args != e.args:
            out = e.func(*args)
        else:
            out = e
        memo[e] = out
        return out

    return [walk(sp.sympify(e)) for e in exprs]
