"""Safe parsing of expressions written in model files, on the command line or as strings.

Text never reaches ``eval`` or ``sympy.sympify``: it is parsed by Python's :mod:`ast` and
only an allow-list of nodes becomes sympy (numbers, names, ``+ - * / **``, unary minus and
calls of a few named math functions). Attribute access, subscripts, lambdas, keywords,
strings and ``#`` are rejected with the column where they stand.

The work is bounded by the text's length: every constant is checked bottom-up, as it is
built, to be a finite real double (``1/0``, ``atan2(0,0)``, ``acos(2)``, ``(-8)**(1/3)``,
``exp(1000)`` and a literal such as ``1e-400`` that a double cannot hold are refused where
they stand), exact numbers stay within double range, and an exponent is at most
:data:`MAX_EXPONENT` in size and, when a fraction, has a denominator of at most
:data:`MAX_EXPONENT` (sympy's exact evaluation of ``a**(1/q)`` grows with ``q``).
"""

from __future__ import annotations

import ast
import math
import operator
import re
from typing import Any, Callable, Iterable, Mapping

import sympy as sp

from .errors import ExpressionError

__all__ = ["parse_expression", "check_syntax", "FUNCTIONS", "TIME", "MAX_EXPONENT", "MAX_LENGTH"]

#: The time symbol shared by every model.
TIME = sp.Symbol("t")

#: Largest absolute exponent accepted in ``a ** n``, and largest denominator of a fractional
#: exponent (bounded so that ``9**9**9`` or ``a**(1/4**18)`` cannot exhaust memory or time).
MAX_EXPONENT = 64
#: Longest expression text accepted, in characters.
MAX_LENGTH = 10_000
_MAX_DEPTH = 60
_ARITHMETIC = {ast.Add: operator.add, ast.Sub: operator.sub,
               ast.Mult: operator.mul, ast.Div: operator.truediv}
_FLOAT_MAX = 1.7976931348623157e308
#: smallest positive (subnormal) double: a number below it (``1e-400``) would become 0
_FLOAT_TINY = 5e-324
#: an exact integer or fraction whose numerator or denominator needs more bits is beyond
#: double range (2**1024 > the largest double)
_MAX_BITS = 1024
#: ``|exponent * log10|base||`` above this: the power of two numbers is beyond double range
_MAX_DECADES = 330
_SPURIOUS_IMAG = 1e-12
_NOT_FINITE = (sp.zoo, sp.oo, -sp.oo, sp.nan)
#: what sympy's arithmetic may raise on numbers it cannot combine (mpmath's division of a
#: float by zero, decimal's InvalidOperation, a NaN comparison)
_MATH_ERRORS = (ArithmeticError, TypeError, ValueError, RecursionError)
_HINT_FINITE = "look for a division by zero, log(0), atan2(0, 0) or an empty min/max"
_HINT_REAL = ("look for the square root or log of a negative number, asin/acos beyond "
              "[-1, 1], or a fractional power of a negative number (for a real cube root "
              "write -(8**(1/3)))")

#: Named functions an expression may call, by name.
FUNCTIONS: Mapping[str, Callable[..., sp.Expr]] = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos,
    "atan": sp.atan, "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
    "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt, "abs": sp.Abs, "Abs": sp.Abs,
    "sign": sp.sign, "sgn": sp.sign, "min": sp.Min, "max": sp.Max, "Min": sp.Min, "Max": sp.Max,
    "Heaviside": sp.Heaviside,
}
_CONSTANTS = {"pi": sp.pi, "E": sp.E}


def parse_expression(
    text: str | int | float | sp.Basic,
    *,
    symbols: Mapping[str, sp.Basic] | None = None,
    allow_unknown: bool = True,
    where: str | None = None,
    functions: Iterable[str] = (),
) -> sp.Expr:
    """Parse ``text`` into a sympy expression without executing anything.

    Names resolve, in order, to ``symbols[name]``, the time ``t``, the constants ``pi``/``E``,
    and otherwise to a new plain ``sympy.Symbol`` (or an :class:`ExpressionError` when
    ``allow_unknown`` is false). ``f(t)`` with ``f`` not a known function is the time-varying
    quantity ``Function('f')(t)``; with ``allow_unknown`` false, ``f`` must be a key of
    ``symbols`` mapped to ``f(t)`` or be listed in ``functions``. Dotted names (``em2.L_se``,
    from composition) are accepted and become the symbol ``em2__L_se``.
    """
    if isinstance(text, sp.Basic):
        return text
    if isinstance(text, bool):
        raise ExpressionError(f"{_prefix(where)}expected a number or an expression, got {text!r}")
    if isinstance(text, (int, float)):
        return sp.Integer(text) if isinstance(text, int) else sp.Float(text)
    if not isinstance(text, str):
        raise ExpressionError(f"{_prefix(where)}expected a number or an expression text, got "
                              f"{type(text).__name__}")
    src = _source(text, where)
    functions = frozenset(functions)
    key = _memo_key(src, symbols or {}, allow_unknown, functions)
    expr = _PARSED.get(key) if key is not None else None
    if expr is None:
        tree = _parse(src, text, where)
        conv = _Converter(src, symbols or {}, allow_unknown, where, set(functions))
        expr = conv.visit(tree.body, 0)
        _check_finite(expr, text, where)
        if key is not None:
            if len(_PARSED) >= _MEMO_SIZE:
                _PARSED.clear()
            _PARSED[key] = expr
    return expr


def _source(text: str, where: str | None) -> str:
    """``text`` stripped, after the checks of its length, emptiness and ``#``."""
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{_prefix(where)}expression is {len(text)} characters long; "
                              f"the limit is {MAX_LENGTH}")
    src = text.strip()
    if not src:
        raise ExpressionError(f"{_prefix(where)}empty expression")
    if "#" in src:  # Python's parser would read the rest as a comment and drop it
        raise ExpressionError(f"{_prefix(where)}'#' is not allowed in {src!r} at column "
                              f"{src.index('#') + 1}",
                              hint="an expression has no comments; in a model file, write a "
                                   "comment after the closing quote")
    return src


def check_syntax(text: str, *, local: Iterable[str] = (),
                 where: str | None = None) -> tuple[str, frozenset[str]]:
    """The checks of :func:`parse_expression` that need no algebra, made without sympy:
    the text parses, and uses only numbers (finite literals a double holds), names not
    starting with ``_``, ``+ - * / **``, unary signs and calls of the named functions or of
    ``name(t)``, each refused with the message and column :func:`parse_expression` gives.
    What needs the values (``1/0``, ``acos(2)``, an exponent's size, a function's number
    of arguments) is left to :func:`parse_expression`.

    Returns ``(normal form, names)``: the syntax tree's dump (equal for texts that differ
    only in spacing or redundant parentheses, hence parse alike) and the names the
    expression's symbols will have, dotted (``em2.L_se``; ``t`` included), other than
    those in ``local``, ``pi`` and ``E``.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"{_prefix(where)}expected an expression text, got "
                              f"{type(text).__name__}")
    src = _source(text, where)
    tree = _parse(src, text, where)
    walk = _Syntax(src, frozenset(local), where)
    walk.visit(tree.body, 0)
    return ast.dump(tree.body), frozenset(walk.names)


#: Parsed texts, by :func:`_memo_key`: a closed loop is built again for every run of a study
#: and every comparison, each time with the same block texts (sympy expressions are
#: immutable, so one may be handed out twice). Only successes are kept: an error is raised
#: again, with the ``where`` of the call that made it.
_PARSED: dict[tuple, sp.Expr] = {}
_MEMO_SIZE = 8192
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _memo_key(src: str, symbols: Mapping[str, sp.Basic], allow_unknown: bool,
              functions: frozenset[str]) -> tuple | None:
    """What the parse of ``src`` depends on: the text, the options, and the value in
    ``symbols`` of every name the text could look up (each identifier and each dotted run of
    them, ``em2.L_se``); ``None`` when a value cannot be hashed."""
    names = set(_NAME.findall(src))
    for run in re.findall(r"[A-Za-z_][A-Za-z0-9_]*(?:\s*\.\s*[A-Za-z_][A-Za-z0-9_]*)+", src):
        parts = [p.strip() for p in run.split(".")]
        names.update(".".join(parts[:k]) for k in range(2, len(parts) + 1))
    looked_up = tuple(sorted((n, symbols[n]) for n in names if n in symbols))
    key = (src, allow_unknown, functions, looked_up)
    try:
        hash(key)
    except TypeError:
        return None
    return key


def _parse(src: str, text: str, where: str | None) -> ast.Expression:
    try:
        return ast.parse(src, mode="eval")
    except SyntaxError as exc:
        col = (exc.offset or 1)
        raise ExpressionError(f"{_prefix(where)}cannot parse {text!r} at column {col}: {exc.msg}",
                              hint="use numbers, names, + - * / **, and functions such as "
                                   "sin, exp, sqrt, sign") from None
    except ValueError as exc:  # a NUL character, on Python < 3.12
        raise ExpressionError(f"{_prefix(where)}cannot parse {text!r}: {exc}") from None
    except (RecursionError, MemoryError):
        # Python's own parser gives up on thousands of nested operators ("-----1", "1+1+...")
        raise ExpressionError(f"{_prefix(where)}expression nested too deeply to parse",
                              hint=f"at most {_MAX_DEPTH} levels of operators and calls") from None


def _check_finite(expr: sp.Basic, text: str, where: str | None) -> None:
    """Reject ``1/0``, ``log(0)``, an empty ``max()`` and numbers beyond double range in the
    whole result: sympy would carry them as ``zoo``/``oo`` and the model would be silently
    meaningless."""
    if expr.has(*_NOT_FINITE):
        raise ExpressionError(f"{_prefix(where)}{text!r} is not finite ({expr})",
                              hint=_HINT_FINITE)
    if expr.has(sp.I):
        raise ExpressionError(f"{_prefix(where)}{text!r} is not real ({expr})",
                              hint="look for the square root or log of a negative number")
    for num in expr.atoms(sp.Number):
        if _number_problem(num):
            raise ExpressionError(f"{_prefix(where)}a number in {text!r} is beyond "
                                  "floating-point range", hint=f"|value| <= {_FLOAT_MAX:.4g}")


def _number_problem(num: sp.Number) -> str | None:
    """Why the sympy number ``num`` is no usable double, or ``None``: ``"not finite"``,
    ``"too large"`` or ``"too small"`` (a float that a double would round to 0)."""
    if num in _NOT_FINITE:
        return "not finite"
    if num.is_Rational:
        if num.p.bit_length() > _MAX_BITS or num.q.bit_length() > _MAX_BITS:
            return "too large"
        return None
    if abs(num) > _FLOAT_MAX:
        return "too large"
    if not num.is_zero and float(num) == 0.0:  # below the smallest (subnormal) double
        return "too small"
    return None


def _prefix(where: str | None) -> str:
    return f"{where}: " if where else ""


def _left_spine(node: ast.BinOp) -> tuple[ast.AST, list[ast.BinOp]]:
    """The left-most operand of ``a + b - c * d …`` and the operations above it, innermost
    first: walked without recursion, so that a long flat sum or product is not mistaken
    for deep nesting."""
    chain = []
    cur: ast.AST = node
    while isinstance(cur, ast.BinOp) and type(cur.op) in _ARITHMETIC:
        chain.append(cur)
        cur = cur.left
    return cur, chain[::-1]


class _Converter:
    """The walk from Python's syntax tree to sympy, bottom-up, with every constant checked
    where it is built. ``approx`` holds the double value of each constant seen (so that a
    long sum of constants is checked from its parts, not re-evaluated at every term)."""

    def __init__(self, src: str, symbols: Mapping[str, sp.Basic], allow_unknown: bool,
                 where: str | None, functions: set[str]):
        self.src, self.symbols, self.allow_unknown, self.where = src, symbols, allow_unknown, where
        self.functions = functions
        self.approx: dict[sp.Basic, float] = {}

    def fail(self, node: ast.AST, what: str, hint: str | None = None) -> ExpressionError:
        col = getattr(node, "col_offset", 0) + 1
        return ExpressionError(f"{_prefix(self.where)}{what} in {self.src!r} at column {col}",
                               hint=hint)

    def part(self, node: ast.AST) -> str:
        """How a message names the sub-expression ``node``: its text, or "the expression"."""
        seg = ast.get_source_segment(self.src, node)
        if seg is None or seg.strip() == self.src:
            return "the expression"
        return repr(seg if len(seg) <= 60 else seg[:57] + "...")

    def apply(self, node: ast.AST, fn: Callable[..., Any], *args: Any) -> sp.Basic:
        """``fn(*args)``, sympy's own failures on the numbers (``2.5/0.0``) located at
        ``node``."""
        try:
            return fn(*args)
        except _MATH_ERRORS:
            raise self.fail(node, f"{self.part(node)} is not finite", hint=_HINT_FINITE) from None

    def name(self, node: ast.AST, ident: str) -> sp.Basic:
        if ident in self.symbols:
            return self.symbols[ident]
        if ident == "t":
            return TIME
        if ident in _CONSTANTS:
            value = _CONSTANTS[ident]
            self.approx[value] = float(value)
            return value
        if ident.startswith("_"):
            raise self.fail(node, f"name {ident!r} is not allowed",
                            hint="names start with a letter")
        if not self.allow_unknown:
            known = ", ".join(sorted(self.symbols)[:12])
            raise self.fail(node, f"unknown name {ident!r}",
                            hint=f"declare it as a parameter; known names: {known}" if known
                            else "declare it as a parameter")
        return sp.Symbol(ident.replace(".", "__"))

    def dotted(self, node: ast.AST) -> str | None:
        parts = []
        while isinstance(node, ast.Attribute):
            parts.append(node.attr)
            node = node.value
        if isinstance(node, ast.Name):
            parts.append(node.id)
            return ".".join(reversed(parts))
        return None

    def scoped(self, node: ast.Attribute) -> str:
        """The scoped name ``em2.L_se`` an attribute node writes; any other attribute
        access is refused."""
        ident = self.dotted(node)
        if ident is None or any(p.startswith("_") for p in ident.split(".")):
            raise self.fail(node, "attribute access is not allowed",
                            hint="only scoped names such as em2.L_se are accepted")
        return ident

    def derivative(self, node: ast.Call, depth: int) -> sp.Basic:
        """``Derivative(f(t), t)`` or ``Derivative(f(t), (t, k))``: time derivatives only,
        as sympy prints them (the reduced and time-varying models contain them)."""
        if len(node.args) != 2:
            raise self.fail(node, "Derivative takes an expression and t, or (t, order)")
        expr = self.visit(node.args[0], depth)
        spec = node.args[1]
        order = 1
        if isinstance(spec, ast.Tuple):
            if len(spec.elts) != 2:
                raise self.fail(spec, "write the order as (t, k)")
            var = self.visit(spec.elts[0], depth)
            k = self.visit(spec.elts[1], depth)
            if not (k.is_Integer and 1 <= int(k) <= 4):
                raise self.fail(spec, "derivative order must be an integer from 1 to 4")
            order = int(k)
        else:
            var = self.visit(spec, depth)
        if var != TIME:
            raise self.fail(spec, "only derivatives with respect to t are allowed")
        return self.apply(node, sp.Derivative, expr, (TIME, order))

    # -- the checks of every constant ---------------------------------------------------
    def number(self, node: ast.AST, value: sp.Basic) -> sp.Basic:
        """``value``, a sympy number, if it is a finite double; recorded in ``approx``."""
        problem = _number_problem(value)
        if problem == "not finite":
            raise self.fail(node, f"{self.part(node)} is not finite", hint=_HINT_FINITE)
        if problem is not None:
            raise self.fail(node, f"{self.part(node)} is beyond floating-point range "
                                  f"({problem} for a double)",
                            hint=f"{_FLOAT_TINY:.4g} <= |value| <= {_FLOAT_MAX:.4g}, or 0")
        self.approx[value] = float(value)
        return value

    def bounded(self, node: ast.AST, value: sp.Basic, approx: complex | None = None) -> sp.Basic:
        """``value`` if it has symbols or is a finite real double (``approx``, when given, is
        its value from its parts). A constant such as ``exp(1000)`` or ``acos(2)`` is
        rejected here, bottom-up, before a larger one (``exp(exp(1000))``) could make
        sympy's evaluation overflow or run for ever."""
        if value in _NOT_FINITE:
            raise self.fail(node, f"{self.part(node)} is not finite", hint=_HINT_FINITE)
        if value.is_Number:
            return self.number(node, value)
        if approx is None:
            if value.free_symbols:
                self.coefficient(node, value)
                return value
            if not value.has(sp.Function, sp.Pow, sp.NumberSymbol):
                return value
            try:
                approx = complex(value.evalf(15))
            except (_MATH_ERRORS + (OverflowError,)):
                raise self.fail(node, f"{self.part(node)} has no finite value",
                                hint=_HINT_FINITE) from None
        if approx != approx or not abs(approx) <= _FLOAT_MAX:  # nan, or beyond range
            raise self.fail(node, f"{self.part(node)} is beyond floating-point range",
                            hint=f"|value| <= {_FLOAT_MAX:.4g}")
        if abs(approx.imag) > _SPURIOUS_IMAG * max(1.0, abs(approx.real)):
            raise self.fail(node, f"{self.part(node)} is not real (its value is "
                                  f"{approx.real:.6g}{approx.imag:+.6g}i)", hint=_HINT_REAL)
        self.approx[value] = approx.real
        return value

    def coefficient(self, node: ast.AST, value: sp.Basic) -> None:
        """The numeric coefficient of a sum or product with symbols (``1e300*1e300*x``)
        must be a double too, so that no exact number grows without bound."""
        if (value.is_Add or value.is_Mul) and value.args and value.args[0].is_Number:
            self.number(node, value.args[0])

    # -- the walk -----------------------------------------------------------------------------
    def constant(self, node: ast.Constant) -> sp.Basic:
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise self.fail(node, f"constant {node.value!r} is not a number")
        if isinstance(node.value, int):
            if abs(node.value) > 10**30:
                raise self.fail(node, "integer literal too large")
            return self.number(node, sp.Integer(node.value))
        if node.value != 0.0 and math.isfinite(node.value):
            # its text (slow to cut out of a long formula) only serves the refusals below
            return self.number(node, sp.Float(node.value))
        literal = ast.get_source_segment(self.src, node) or repr(node.value)
        if not math.isfinite(node.value):
            raise self.fail(node, f"the number {literal} is beyond floating-point range",
                            hint=f"|value| <= {_FLOAT_MAX:.4g}")
        nonzero = any(c in "123456789" for c in literal.lower().split("e")[0])
        if nonzero and node.value == 0.0:
            raise self.fail(node, f"the number {literal} is too small for a double (it would "
                                  "become 0)", hint=f"|value| >= {_FLOAT_TINY:.4g}, or 0")
        return self.number(node, sp.Float(node.value))

    def arithmetic(self, link: ast.BinOp, a: sp.Basic, b: sp.Basic) -> sp.Basic:
        op = _ARITHMETIC[type(link.op)]
        value = self.apply(link, op, a, b)
        approx = None
        if a in self.approx and b in self.approx and not value.is_Number:
            try:
                approx = complex(op(self.approx[a], self.approx[b]))
            except ZeroDivisionError:
                raise self.fail(link, f"{self.part(link)} is not finite",
                                hint=_HINT_FINITE) from None
            except OverflowError:
                approx = complex(math.inf)
        return self.bounded(link, value, approx)

    def power(self, node: ast.BinOp, depth: int) -> sp.Basic:
        left = self.visit(node.left, depth)
        exp_node = node.right
        right = self.visit(exp_node, depth)
        if right.is_Number:
            if abs(right) > MAX_EXPONENT:
                raise self.fail(exp_node, f"exponent {right} is too large",
                                hint=f"|exponent| <= {MAX_EXPONENT}")
            if right.is_Rational and right.q > MAX_EXPONENT:
                raise self.fail(exp_node, f"the fractional exponent {right} has a "
                                          f"denominator above {MAX_EXPONENT}",
                                hint="write the exponent as a decimal number, e.g. "
                                     f"{float(right):.6g}")
        elif right in self.approx and abs(self.approx[right]) > MAX_EXPONENT:
            raise self.fail(exp_node, "exponent is too large",
                            hint=f"|exponent| <= {MAX_EXPONENT}")
        for num in left.atoms(sp.Rational):  # exact numbers in a base stay doubles
            self.number(node.left, num)
        if left in self.approx and right in self.approx:
            b, e = self.approx[left], self.approx[right]
            if b != 0 and abs(e * math.log10(abs(b))) > _MAX_DECADES:
                raise self.fail(node, f"{self.part(node)} is beyond floating-point range", hint=f"|value| <= {_FLOAT_MAX:.4g}")
            if b == 0 and e < 0:
                raise self.fail(node, f"{self.part(node)} is not finite", hint=_HINT_FINITE)
        return self.bounded(node, self.apply(node, operator.pow, left, right))

    def call(self, node: ast.Call, depth: int) -> sp.Basic:
        if node.keywords:
            raise self.fail(node, "keyword arguments are not allowed")
        fname = self.dotted(node.func)
        if fname is None:
            raise self.fail(node, "only named functions may be called")
        if fname in ("Derivative", "diff"):
            return self.derivative(node, depth)
        args = [self.visit(a, depth) for a in node.args]
        if fname in FUNCTIONS:
            try:
                value = FUNCTIONS[fname](*args)
            except (TypeError, ValueError) as exc:
                raise self.fail(node, f"bad call of {fname}: {exc}") from None
            except _MATH_ERRORS:
                raise self.fail(node, f"{self.part(node)} is not finite",
                                hint=_HINT_FINITE) from None
            return self.bounded(node, value)
        if len(args) == 1 and args[0] == TIME and not fname.startswith("_"):
            # a quantity that varies with time, such as R_q(t)
            known = self.symbols.get(fname)
            if isinstance(known, sp.core.function.AppliedUndef):
                return known
            if not self.allow_unknown and fname not in self.functions:
                raise self.fail(node, f"unknown time-varying quantity {fname!r}",
                                hint="declare it as a parameter with time_varying = true")
            return sp.Function(fname.replace(".", "__"))(TIME)
        raise self.unknown_function(node, fname)

    def unknown_function(self, node: ast.AST, fname: str) -> ExpressionError:
        return self.fail(node, f"unknown function {fname!r}",
                         hint="known: " + ", ".join(sorted(FUNCTIONS)) +
                              "; or name(t) for a quantity varying in time")

    def visit(self, node: ast.AST, depth: int) -> sp.Basic:
        if depth > _MAX_DEPTH:
            raise self.fail(node, "expression nested too deeply")
        d = depth + 1
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node, node.id)
        if isinstance(node, ast.Attribute):
            return self.name(node, self.scoped(node))
        if isinstance(node, ast.UnaryOp):
            operand = self.visit(node.operand, d)
            if isinstance(node.op, ast.USub):
                value = -operand
                if operand in self.approx:
                    self.approx[value] = -self.approx[operand]
                return value
            if isinstance(node.op, ast.UAdd):
                return operand
            raise self.fail(node, f"operator {type(node.op).__name__} is not allowed")
        if isinstance(node, ast.BinOp) and type(node.op) in _ARITHMETIC:
            first, links = _left_spine(node)
            acc = self.visit(first, d)
            for link in links:
                acc = self.arithmetic(link, acc, self.visit(link.right, d))
            return acc
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            return self.power(node, d)
        if isinstance(node, ast.BinOp):
            raise self.fail(node, f"operator {type(node.op).__name__} is not allowed",
                            hint="use + - * / **")
        if isinstance(node, ast.Call):
            return self.call(node, d)
        raise self.fail(node, f"{type(node).__name__} is not allowed",
                        hint="use numbers, names, + - * / ** and named functions")


class _Syntax(_Converter):
    """The walk of :class:`_Converter` that builds nothing: the same rejections of the
    syntax, in the same order, and the names the expression uses."""

    def __init__(self, src: str, local: frozenset[str], where: str | None):
        super().__init__(src, {}, True, where, set())
        self.local = local
        self.names: set[str] = set()

    def ident(self, node: ast.AST, ident: str) -> None:
        if ident in self.local or ident in _CONSTANTS:
            return
        if ident.startswith("_"):
            raise self.fail(node, f"name {ident!r} is not allowed",
                            hint="names start with a letter")
        # the symbol's name, read back as the converter's callers do (a__b is a.b)
        self.names.add(ident.replace(".", "__").replace("__", "."))

    def literal(self, node: ast.Constant) -> None:
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise self.fail(node, f"constant {node.value!r} is not a number")
        if isinstance(node.value, int):
            if abs(node.value) > 10**30:
                raise self.fail(node, "integer literal too large")
            return
        if node.value != 0.0 and math.isfinite(node.value):
            return  # as in the converter: its text only serves the refusals below
        literal = ast.get_source_segment(self.src, node) or repr(node.value)
        if not math.isfinite(node.value):
            raise self.fail(node, f"the number {literal} is beyond floating-point range",
                            hint=f"|value| <= {_FLOAT_MAX:.4g}")
        nonzero = any(c in "123456789" for c in literal.lower().split("e")[0])
        if nonzero and node.value == 0.0:
            raise self.fail(node, f"the number {literal} is too small for a double (it would "
                                  "become 0)", hint=f"|value| >= {_FLOAT_TINY:.4g}, or 0")

    def call_syntax(self, node: ast.Call, depth: int) -> None:
        if node.keywords:
            raise self.fail(node, "keyword arguments are not allowed")
        fname = self.dotted(node.func)
        if fname is None:
            raise self.fail(node, "only named functions may be called")
        if fname in ("Derivative", "diff"):
            if len(node.args) != 2:
                raise self.fail(node, "Derivative takes an expression and t, or (t, order)")
            self.visit(node.args[0], depth)
            spec = node.args[1]
            if isinstance(spec, ast.Tuple):
                if len(spec.elts) != 2:
                    raise self.fail(spec, "write the order as (t, k)")
                for e in spec.elts:
                    self.visit(e, depth)
            else:
                self.visit(spec, depth)
            return
        for a in node.args:
            self.visit(a, depth)
        if fname in FUNCTIONS:
            return
        # name(t): only an argument that is t after the algebra; a number or another
        # name never is (anything else is left to the full parse)
        arg = node.args[0] if len(node.args) == 1 else None
        if (fname.startswith("_") or arg is None or isinstance(arg, ast.Constant)
                or (isinstance(arg, ast.Name) and (arg.id != "t" or "t" in self.local))):
            raise self.unknown_function(node, fname)

    def visit(self, node: ast.AST, depth: int) -> Any:
        if depth > _MAX_DEPTH:
            raise self.fail(node, "expression nested too deeply")
        d = depth + 1
        if isinstance(node, ast.Constant):
            return self.literal(node)
        if isinstance(node, ast.Name):
            return self.ident(node, node.id)
        if isinstance(node, ast.Attribute):
            return self.ident(node, self.scoped(node))
        if isinstance(node, ast.UnaryOp):
            self.visit(node.operand, d)
            if not isinstance(node.op, (ast.USub, ast.UAdd)):
                raise self.fail(node, f"operator {type(node.op).__name__} is not allowed")
            return None
        if isinstance(node, ast.BinOp) and type(node.op) in _ARITHMETIC:
            first, links = _left_spine(node)
            self.visit(first, d)
            for link in links:
                self.visit(link.right, d)
            return None
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            self.visit(node.left, d)
            return self.visit(node.right, d)
        if isinstance(node, ast.BinOp):
            raise self.fail(node, f"operator {type(node.op).__name__} is not allowed",
                            hint="use + - * / **")
        if isinstance(node, ast.Call):
            return self.call_syntax(node, d)
        raise self.fail(node, f"{type(node).__name__} is not allowed",
                        hint="use numbers, names, + - * / ** and named functions")
