"""Safe parsing of expressions written in model files, on the command line or as strings.

Text never reaches ``eval`` or ``sympy.sympify``: it is parsed by Python's :mod:`ast` and
only an allow-list of nodes becomes sympy (numbers, names, ``+ - * / **``, unary minus and
calls of a few named math functions). Attribute access, subscripts, lambdas, keywords,
strings and huge exponents are rejected with the column where they stand.
"""

from __future__ import annotations

import ast
from typing import Callable, Iterable, Mapping

import sympy as sp

from .errors import ExpressionError

__all__ = ["parse_expression", "FUNCTIONS", "TIME", "MAX_EXPONENT", "MAX_LENGTH"]

#: The time symbol shared by every model.
TIME = sp.Symbol("t")

#: Largest absolute integer exponent accepted in ``a ** n`` (bounded so that ``9**9**9``
#: cannot exhaust memory or time).
MAX_EXPONENT = 64
#: Longest expression text accepted, in characters.
MAX_LENGTH = 10_000
_MAX_DEPTH = 60
_ARITHMETIC = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
               ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}
_FLOAT_MAX = 1.7976931348623157e308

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
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{_prefix(where)}expression is {len(text)} characters long; "
                              f"the limit is {MAX_LENGTH}")
    src = text.strip()
    if not src:
        raise ExpressionError(f"{_prefix(where)}empty expression")
    try:
        tree = ast.parse(src, mode="eval")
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
    conv = _Converter(src, symbols or {}, allow_unknown, where, set(functions))
    expr = conv.visit(tree.body, 0)
    _check_finite(expr, text, where)
    return expr


def _check_finite(expr: sp.Basic, text: str, where: str | None) -> None:
    """Reject ``1/0``, ``log(0)``, an empty ``max()`` and numbers beyond double range: sympy
    would carry them as ``zoo``/``oo`` and the model would be silently meaningless."""
    if expr.has(sp.zoo, sp.oo, -sp.oo, sp.nan):
        raise ExpressionError(f"{_prefix(where)}{text!r} is not finite ({expr})",
                              hint="look for a division by zero, log(0) or an empty min/max")
    if expr.has(sp.I):
        raise ExpressionError(f"{_prefix(where)}{text!r} is not real ({expr})",
                              hint="look for the square root or log of a negative number")
    for num in expr.atoms(sp.Number):
        if abs(num) > _FLOAT_MAX:
            raise ExpressionError(f"{_prefix(where)}a number in {text!r} is beyond "
                                  "floating-point range", hint=f"|value| <= {_FLOAT_MAX:.4g}")


def _prefix(where: str | None) -> str:
    return f"{where}: " if where else ""


class _Converter:
    def __init__(self, src: str, symbols: Mapping[str, sp.Basic], allow_unknown: bool,
                 where: str | None, functions: set[str]):
        self.src, self.symbols, self.allow_unknown, self.where = src, symbols, allow_unknown, where
        self.functions = functions

    def fail(self, node: ast.AST, what: str, hint: str | None = None) -> ExpressionError:
        col = getattr(node, "col_offset", 0) + 1
        return ExpressionError(f"{_prefix(self.where)}{what} in {self.src!r} at column {col}",
                               hint=hint)

    def name(self, node: ast.AST, ident: str) -> sp.Basic:
        if ident in self.symbols:
            return self.symbols[ident]
        if ident == "t":
            return TIME
        if ident in _CONSTANTS:
            return _CONSTANTS[ident]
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
        return sp.Derivative(expr, (TIME, order))

    def bounded(self, node: ast.AST, value: sp.Basic) -> sp.Basic:
        """``value`` if it has symbols or is a finite double; a constant such as
        ``exp(1000)`` is rejected here, bottom-up, before a larger one (``exp(exp(1000))``)
        could make sympy's evaluation overflow or run for ever."""
        if value.is_Number or value.free_symbols or not value.has(sp.Function, sp.Pow,
                                                                   sp.NumberSymbol):
            return value
        try:
            num = complex(value.evalf(15))
        except (TypeError, ValueError, OverflowError, ZeroDivisionError):
            raise self.fail(node, f"the constant {value} has no finite value") from None
        if not abs(num) <= _FLOAT_MAX:  # also catches nan
            raise self.fail(node, f"the constant {value} is beyond floating-point range",
                            hint=f"|value| <= {_FLOAT_MAX:.4g}")
        return value

    def visit(self, node: ast.AST, depth: int) -> sp.Basic:
        if depth > _MAX_DEPTH:
            raise self.fail(node, "expression nested too deeply")
        d = depth + 1
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise self.fail(node, f"constant {node.value!r} is not a number")
            if isinstance(node.value, int):
                if abs(node.value) > 10**30:
                    raise self.fail(node, "integer literal too large")
                return sp.Integer(node.value)
            if node.value != node.value or node.value in (float("inf"), float("-inf")):
                raise self.fail(node, "non-finite number")
            return sp.Float(node.value)
        if isinstance(node, ast.Name):
            return self.name(node, node.id)
        if isinstance(node, ast.Attribute):
            ident = self.dotted(node)
            if ident is None or any(p.startswith("_") for p in ident.split(".")):
                raise self.fail(node, "attribute access is not allowed",
                                hint="only scoped names such as em2.L_se are accepted")
            return self.name(node, ident)
        if isinstance(node, ast.UnaryOp):
            operand = self.visit(node.operand, d)
            if isinstance(node.op, ast.USub):
                return -operand
            if isinstance(node.op, ast.UAdd):
                return operand
            raise self.fail(node, f"operator {type(node.op).__name__} is not allowed")
        if isinstance(node, ast.BinOp) and type(node.op) in _ARITHMETIC:
            # walk the left spine of a + b - c * d … without recursion, so that a long flat
            # sum or product is not mistaken for deep nesting
            chain = []
            cur: ast.AST = node
            while isinstance(cur, ast.BinOp) and type(cur.op) in _ARITHMETIC:
                chain.append(cur)
                cur = cur.left
            acc = self.visit(cur, d)
            for link in reversed(chain):
                acc = self.bounded(link, _ARITHMETIC[type(link.op)](acc,
                                                                    self.visit(link.right, d)))
            return acc
        if isinstance(node, ast.BinOp):
            left = self.visit(node.left, d)
            if isinstance(node.op, ast.Pow):
                exp_node = node.right
                right = self.visit(exp_node, d)
                if right.is_Number and abs(right) > MAX_EXPONENT:
                    raise self.fail(exp_node, f"exponent {right} is too large",
                                    hint=f"|exponent| <= {MAX_EXPONENT}")
                if right.free_symbols == set() and not right.is_Number:
                    val = complex(right.evalf(15))
                    if abs(val) > MAX_EXPONENT:
                        raise self.fail(exp_node, "exponent is too large",
                                        hint=f"|exponent| <= {MAX_EXPONENT}")
                if left.is_Number and right.is_Number and abs(left) > 1 and right > 0:
                    if float(right) * float(sp.log(abs(left), 10)) > 300:
                        raise self.fail(node, "power is too large")
                return self.bounded(node, left ** right)
            right = self.visit(node.right, d)
            ops = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
                   ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}
            op = ops.get(type(node.op))
            if op is None:
                raise self.fail(node, f"operator {type(node.op).__name__} is not allowed",
                                hint="use + - * / **")
            return self.bounded(node, op(left, right))
        if isinstance(node, ast.Call):
            if node.keywords:
                raise self.fail(node, "keyword arguments are not allowed")
            fname = self.dotted(node.func)
            if fname is None:
                raise self.fail(node, "only named functions may be called")
            if fname in ("Derivative", "diff"):
                return self.derivative(node, d)
            args = [self.visit(a, d) for a in node.args]
            if fname in FUNCTIONS:
                try:
                    value = FUNCTIONS[fname](*args)
                except (TypeError, ValueError) as exc:
                    raise self.fail(node, f"bad call of {fname}: {exc}") from None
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
            raise self.fail(node, f"unknown function {fname!r}",
                            hint="known: " + ", ".join(sorted(FUNCTIONS)) +
                                 "; or name(t) for a quantity varying in time")
        raise self.fail(node, f"{type(node).__name__} is not allowed",
                        hint="use numbers, names, + - * / ** and named functions")
