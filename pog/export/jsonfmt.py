"""A POG model as JSON-ready data, and back.

:func:`to_json` writes the model ``L ẋ = A x + B u + n``, ``y = C x + D u + n_y`` as plain
data: symbol names, parameter values in SI, and every matrix entry as an expression string
that ``sympy.sympify`` reads back (with the parameter and state names as symbols) and that
:func:`pog.parse_expression` reads back safely. :func:`model_from_json` rebuilds an
equivalent :class:`pog.Model` from that data, never evaluating the text.

Keys: ``name``, ``states``, ``inputs``, ``outputs``, ``parameters`` (symbol name → SI value
or ``null``), ``names`` (symbol name → display name, for the names that differ, such as
``em2__L_se`` → ``em2.L_se``), ``units`` (symbol name → unit as written), ``L``, ``A``,
``B``, ``C``, ``D`` (lists of rows of strings), ``nonlinear``, ``output_nonlinear`` (lists
of strings, one per state or output) and ``time_varying``.
"""

from __future__ import annotations

import math
import sys
from decimal import Decimal
from typing import Any, Mapping

import sympy as sp
from sympy.core.function import AppliedUndef
from sympy.printing.str import StrPrinter

from ..errors import ModelFileError
from ..expr import parse_expression
from ..graph import Parameter
from ..symbolic import Model

__all__ = ["to_json", "model_from_json", "expression_text", "KEYS"]

#: The keys of the data :func:`to_json` returns.
KEYS = ("name", "states", "inputs", "outputs", "parameters", "names", "units", "L", "A", "B",
        "C", "D", "nonlinear", "output_nonlinear", "time_varying")


class _Printer(StrPrinter):
    """``str()`` printing whose floats round-trip exactly, through ``sympify`` as well as
    through Python's float parsing: the shortest repr of the double when it has at most 15
    significant digits (``sympify`` then reads it at double precision), else the exact
    decimal expansion of the double (which any precision reads back to the same value)."""

    def _print_Float(self, expr):
        if expr._prec != 53:
            return super()._print_Float(expr)
        x = float(expr)
        text = repr(x)
        mantissa = text.lower().split("e")[0]
        if len(mantissa.replace("-", "").replace(".", "").strip("0")) <= 15 and \
                (x == 0 or abs(x) >= sys.float_info.min):  # subnormals: exact expansion
            return text
        return format(Decimal(x), "e")


_PRINTER = _Printer({"full_prec": True})


def expression_text(expr: sp.Basic) -> str:
    """An expression as text that both ``sympy.sympify`` and :func:`pog.parse_expression`
    read back to the same expression (``sign``, ``Derivative(R_q(t), t)``, rationals and
    floats included)."""
    return _PRINTER.doprint(expr)


def _rows(M: sp.MatrixBase) -> list[list[str]]:
    grid = [["0"] * M.cols for _ in range(M.rows)]
    items = M.todok().items() if hasattr(M, "todok") else ()
    for (i, j), v in items:
        if v != 0:
            grid[i][j] = expression_text(v)
    return grid


def _column(M: sp.MatrixBase) -> list[str]:
    return [expression_text(M[i, 0]) for i in range(M.rows)]


def _symbol_name(p: Parameter) -> str:
    s = p.symbol
    return s.func.__name__ if isinstance(s, AppliedUndef) else s.name


def to_json(model: Model, *, values: Mapping[str, float] | None = None) -> dict:
    """The model as JSON-ready data (see the module docstring for the keys).

    ``values`` overrides parameter values (SI) by display name, as in
    :meth:`pog.Model.values`. Matrices are written dense, entry by entry, unsimplified.
    """
    vals = dict(values or {})
    model.values(vals, strict=False)  # unknown names raise ParameterError here
    parameters: dict[str, float | None] = {}
    units: dict[str, str] = {}
    names: dict[str, str] = {}
    for pname, p in model.parameters.items():
        key = _symbol_name(p)
        v = vals.get(pname, p.value)
        parameters[key] = None if v is None else float(v)
        units[key] = p.unit
        if key != pname:
            names[key] = pname
    for s in (*model.states, *model.inputs):
        display = model.symbols.get(s, s.name)
        if display != s.name:
            names[s.name] = display
    return {
        "name": model.name,
        "states": [s.name for s in model.states],
        "inputs": [s.name for s in model.inputs],
        "outputs": list(model.outputs),
        "parameters": parameters,
        "names": names,
        "units": units,
        "L": _rows(model.L),
        "A": _rows(model.A),
        "B": _rows(model.B),
        "C": _rows(model.C),
        "D": _rows(model.D),
        "nonlinear": _column(model.nonlinear),
        "output_nonlinear": _column(model.output_nonlinear),
        "time_varying": bool(model.is_time_varying),
    }


# -- reading back ---------------------------------------------------------------------------

def _fail(message: str, hint: str | None = None) -> ModelFileError:
    return ModelFileError(message, file="<json>", hint=hint)


def _names(data: Mapping[str, Any], key: str) -> list[str]:
    value = data.get(key)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _fail(f"{key!r} must be a list of names", hint="e.g. [\"I_a\", \"omega\"]")
    if len(set(value)) != len(value):
        raise _fail(f"{key!r} repeats a name: {value}")
    return value


def _parse(text: Any, where: str, symbols: Mapping[str, sp.Basic],
           functions: set[str]) -> sp.Expr:
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise _fail(f"{where}: expected an expression text, got {text!r}")
    expr = parse_expression(text, symbols=symbols, allow_unknown=False, where=f"JSON {where}",
                            functions=functions)
    unknown = {f.func.__name__ for f in expr.atoms(AppliedUndef)} - functions
    if unknown:
        raise _fail(f"{where}: {', '.join(sorted(unknown))}(t) is not a parameter",
                    hint="a time-varying parameter must be listed under 'parameters'")
    return expr


def _matrix(data: Mapping[str, Any], key: str, rows: int, cols: int,
            symbols: Mapping[str, sp.Basic], functions: set[str]) -> sp.ImmutableSparseMatrix:
    value = data.get(key)
    if not isinstance(value, list) or len(value) != rows or \
            any(not isinstance(r, list) or len(r) != cols for r in value):
        raise _fail(f"{key!r} must be {rows} rows of {cols} entries",
                    hint="a list of rows of expression texts")
    dok = {}
    for i, row in enumerate(value):
        for j, text in enumerate(row):
            if text in ("0", 0):
                continue
            e = _parse(text, f"{key}[{i}][{j}]", symbols, functions)
            if e != 0:
                dok[(i, j)] = e
    return sp.ImmutableSparseMatrix(rows, cols, dok)


def _vector(data: Mapping[str, Any], key: str, size: int, symbols: Mapping[str, sp.Basic],
            functions: set[str]) -> sp.ImmutableMatrix:
    value = data.get(key)
    if not isinstance(value, list) or len(value) != size:
        raise _fail(f"{key!r} must be a list of {size} expression texts")
    return sp.ImmutableMatrix(size, 1, [_parse(v, f"{key}[{i}]", symbols, functions)
                                        for i, v in enumerate(value)])


def model_from_json(data: Mapping[str, Any]) -> Model:
    """Rebuild a :class:`pog.Model` from the data :func:`to_json` wrote.

    Entries are parsed with :func:`pog.parse_expression` (names must be states, inputs or
    parameters; nothing is evaluated). The matrices, vectors, parameters (values, units,
    time variation) and names come back; the block layout, dissipation, supply and section
    variables are not in the JSON and are left empty.

    Raises
    ------
    ModelFileError
        When a key is missing or malformed; :class:`~pog.errors.ExpressionError` when an
        entry does not parse.
    """
    if not isinstance(data, Mapping):
        raise _fail(f"expected a JSON object, got {type(data).__name__}")
    missing = [k for k in KEYS if k not in data and k not in ("names", "units")]
    if missing:
        raise _fail(f"missing key(s) {', '.join(missing)}", hint="keys: " + ", ".join(KEYS))
    name = data["name"]
    if not isinstance(name, str):
        raise _fail("'name' must be a text")
    states, inputs, outputs = (_names(data, k) for k in ("states", "inputs", "outputs"))
    params = data["parameters"]
    names = data.get("names") or {}
    units = data.get("units") or {}
    for key, value in (("parameters", params), ("names", names), ("units", units)):
        if not isinstance(value, Mapping):
            raise _fail(f"{key!r} must be an object")
    clash = set(params) & set(states + inputs)
    if clash:
        raise _fail(f"{', '.join(sorted(clash))} is both a parameter and a state or input")
    symbols: dict[str, sp.Basic] = {s: sp.Symbol(s) for s in (*states, *inputs, *params)}
    functions = set(params)
    n, m, p = len(states), len(inputs), len(outputs)
    L = _matrix(data, "L", n, n, symbols, functions)
    A = _matrix(data, "A", n, n, symbols, functions)
    B = _matrix(data, "B", n, m, symbols, functions)
    C = _matrix(data, "C", p, n, symbols, functions)
    D = _matrix(data, "D", p, m, symbols, functions)
    nl = _vector(data, "nonlinear", n, symbols, functions)
    ny = _vector(data, "output_nonlinear", p, symbols, functions)

    used_functions = set()
    for M in (L, A, B, C, D, nl, ny):
        used_functions |= {f.func.__name__ for f in M.atoms(AppliedUndef)}
    parameters: dict[str, Parameter] = {}
    for key, value in params.items():
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not math.isfinite(value)):
            raise _fail(f"parameter {key!r}: value {value!r} is not a finite number or null")
        unit = units.get(key, "")
        if not isinstance(unit, str):
            raise _fail(f"parameter {key!r}: unit {unit!r} is not a text")
        display = names.get(key, key)
        parameters[display] = Parameter(display, None if value is None else float(value), unit,
                                        "", key in used_functions)
    return Model(
        name=name, states=tuple(sp.Symbol(s) for s in states),
        inputs=tuple(sp.Symbol(s) for s in inputs), outputs=tuple(outputs),
        L=L, A=A, B=B, C=C, D=D, nonlinear=nl, output_nonlinear=ny, parameters=parameters,
        history=(f"read from JSON data of model {name!r}",))
