"""Floating-point values of sympy expressions, read off their tree.

The checks a cache hit makes of a graph's values (:func:`pog.symbolic.check_graph`) probe
nonlinear maps at a few points; building each probe as a sympy number costs the
automatic evaluation of every ``sign``, ``tanh`` or ``sin`` of a float (about a tenth of a
second for the wheel loader, in a new process). :func:`float_value` computes the same
number in IEEE doubles from the expression's tree instead, and says when it cannot (a
node it does not know), so that the caller can fall back on sympy.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping

import sympy as sp

__all__ = ["float_value", "NotNumeric"]


class NotNumeric(Exception):
    """The expression holds a node :func:`float_value` does not evaluate (an undefined
    function of time, a piecewise, a derivative)."""


def _sign(x: float) -> float:
    return float((x > 0) - (x < 0))


def _heaviside(x: float, h0: float = 0.5) -> float:
    return 1.0 if x > 0 else (0.0 if x < 0 else h0)  # sympy's H(0) = 1/2 unless given


_FUNCTIONS: dict[type, Callable[..., float]] = {
    sp.sin: math.sin, sp.cos: math.cos, sp.tan: math.tan, sp.asin: math.asin,
    sp.acos: math.acos, sp.atan: math.atan, sp.atan2: math.atan2, sp.sinh: math.sinh,
    sp.cosh: math.cosh, sp.tanh: math.tanh, sp.exp: math.exp, sp.log: math.log,
    sp.Abs: abs, sp.sign: _sign, sp.Heaviside: _heaviside, sp.Min: min, sp.Max: max,
}


def float_value(expr: sp.Basic, env: Mapping[sp.Basic, float], default: float = 1.0) -> complex:
    """``expr`` evaluated in doubles, each symbol taken from ``env`` (``default`` when it
    has no value there). Raises :class:`NotNumeric` for a node it does not know, and
    Python's own errors where the arithmetic fails (``ZeroDivisionError``,
    ``OverflowError``, ``ValueError`` outside a function's domain); a fractional power of a
    negative number is complex, as sympy's is."""
    if expr in env:
        return env[expr]
    if expr.is_Number:
        return float(expr)
    if expr is sp.pi:
        return math.pi
    if expr is sp.E:
        return math.e
    if isinstance(expr, sp.Symbol):
        return default
    args = [float_value(a, env, default) for a in expr.args]
    if expr.is_Add:
        if any(isinstance(a, complex) for a in args):
            return sum(args)
        return math.fsum(a.real for a in args)
    if expr.is_Mul:
        out: complex = 1.0
        for a in args:
            out *= a
        return out
    if expr.is_Pow:
        return args[0] ** args[1]
    fn = _FUNCTIONS.get(type(expr))
    if fn is None or any(isinstance(a, complex) for a in args):
        raise NotNumeric(type(expr).__name__)
    try:
        return fn(*args)
    except TypeError:  # not the arguments the double's function takes
        raise NotNumeric(type(expr).__name__) from None
