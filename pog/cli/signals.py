"""What the workflow commands read from the command line: ``NAME=VALUE`` options, input
signals as expressions of ``t`` (``--input "T_L=step(1, 20)"``) or tables (``--inputs
file.csv``), and the units of a result's channels for the CSV header.

Input expressions are parsed by :func:`pog.parse_expression` (no ``eval``), with two
shorthands rewritten before: ``step(t_s, h)`` → ``h·H(t − t_s)`` (``0`` before ``t_s``,
``h`` from ``t_s`` on, in the input's SI unit) and ``ramp(t_s, k)`` → ``k·(t − t_s)·H(t − t_s)``
(slope ``k`` per second from ``t_s``).
"""

from __future__ import annotations

import ast
import csv
import math
import pathlib
import re
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import sympy as sp

from ..errors import ExpressionError, ModelFileError, ParameterError, SignalError
from ..expr import TIME, parse_expression
from ..names import suggest

__all__ = ["pairs", "input_signals", "read_input_table", "channel_units", "check_channels",
           "expression_of_time", "SHORTHANDS"]

#: the shorthands of an input expression, with their meaning
SHORTHANDS = {"step": "step(t_s, h): 0 before t_s, h from t_s on",
              "ramp": "ramp(t_s, k): 0 before t_s, then k (t - t_s)"}


def pairs(items: Sequence[str], option: str, hint: str) -> dict[str, str]:
    """``NAME=VALUE`` texts of a repeated option as a dict (the last one wins), refusing an
    item without ``=`` or with an empty side."""
    out: dict[str, str] = {}
    for item in items:
        name, eq, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not eq or not name or not value:
            raise ParameterError(f"{option} {item!r}: expected NAME=VALUE", hint=hint)
        out[name] = value
    return out


class _Shorthands(ast.NodeTransformer):
    def visit_Call(self, node: ast.Call) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.func, ast.Name) and node.func.id in SHORTHANDS:
            if len(node.args) != 2 or node.keywords:
                raise ExpressionError(f"{node.func.id}() takes two numbers: "
                                      f"{SHORTHANDS[node.func.id]}")
            ts, h = node.args
            since = ast.BinOp(ast.Name("t", ast.Load()), ast.Sub(), ts)
            gate = ast.Call(ast.Name("Heaviside", ast.Load()), [since, ast.Constant(1)], [])
            value = h if node.func.id == "step" else ast.BinOp(h, ast.Mult(), since)
            return ast.BinOp(value, ast.Mult(), gate)
        return node


def expression_of_time(text: str, where: str) -> sp.Expr:
    """The expression of ``t`` an input option gives (module docstring)."""
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError:
        tree = None  # parse_expression reports the column
    if tree is not None:
        try:
            tree = _Shorthands().visit(tree)
        except ExpressionError as exc:
            raise ExpressionError(f"{where}: {exc.message}", where=where) from None
        text = ast.unparse(ast.fix_missing_locations(tree))
    try:
        return parse_expression(text, symbols={"t": TIME}, allow_unknown=False, where=where)
    except ExpressionError as exc:
        raise ExpressionError(exc.message, where=where,
                              hint=(exc.hint + "; " if exc.hint else "") + "a number or an "
                              "expression of t, e.g. 12, 5*sin(2*pi*t), " +
                              ", ".join(SHORTHANDS.values())) from None


def _signal(expr: sp.Expr) -> float | Callable[[float], float]:
    if TIME not in expr.free_symbols:
        return float(expr)
    f = sp.lambdify(TIME, expr, "numpy")
    return lambda t: float(f(t))


def input_signals(model: Any, given: Mapping[str, str], table: Mapping[str, Any],
                  ) -> tuple[dict[str, Any], list[str]]:
    """``{input: number | f(t)}`` for ``simulate`` from ``--input NAME=EXPR`` and the
    columns of ``--inputs``; the second value lists the inputs given neither way (set 0)."""
    names = [model.symbols.get(s, s.name) for s in model.inputs]
    out: dict[str, Any] = {}
    for name, text in given.items():
        if name not in names:
            raise SignalError(f"--input {name}: model {model.name!r} has no input {name!r}",
                              where=name, hint=suggest(name, names, what="inputs",
                                                       empty="the model has no inputs"))
        out[name] = _signal(expression_of_time(text, f"--input {name}"))
    for name, f in table.items():
        if name not in names:
            raise SignalError(f"--inputs: column {name!r} is no input of model "
                              f"{model.name!r}", where=name,
                              hint=suggest(name, names, what="inputs"))
        if name in out:
            raise SignalError(f"input {name!r} is given by --input and by --inputs",
                              where=name, hint="give each input one way")
        out[name] = f
    missing = [n for n in names if n not in out]
    for n in missing:
        out[n] = 0.0
    return out, missing


_UNIT_IN_HEADER = re.compile(r"\s*\[[^\]]*\]\s*$")


def read_input_table(path: str) -> dict[str, Callable[[float], float]]:
    """The columns of a CSV file of inputs: a header line ``t, NAME, …`` (a unit in
    brackets after a name is allowed and ignored: values are SI), then numbers; each
    column is interpolated linearly in ``t`` and held beyond the first and last row."""
    p = pathlib.Path(path)
    try:
        with open(p, newline="", encoding="utf-8") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except OSError as exc:
        raise ModelFileError(f"cannot read the inputs file: {exc.strerror or exc}",
                             file=str(path)) from None
    except UnicodeDecodeError:
        raise ModelFileError("the inputs file is not UTF-8 text", file=str(path)) from None
    if len(rows) < 2:
        raise ModelFileError("an inputs file needs a header line 't,NAME,...' and at least "
                             "one row of numbers", file=str(path))
    head = [_UNIT_IN_HEADER.sub("", c).strip() for c in rows[0]]
    if head[0] != "t" or len(head) < 2:
        raise ModelFileError("the first column of an inputs file is the time t", file=str(path),
                             line=1, hint="a header line such as 't,V_a,T_L'")
    data = []
    for k, r in enumerate(rows[1:], start=2):
        if len(r) != len(head):
            raise ModelFileError(f"{len(r)} values for {len(head)} columns", file=str(path),
                                 line=k)
        try:
            vals = [float(c) for c in r]
        except ValueError:
            raise ModelFileError("not a number in this row", file=str(path), line=k) from None
        if not all(math.isfinite(v) for v in vals):
            raise ModelFileError("a value is not finite", file=str(path), line=k)
        data.append(vals)
    arr = np.array(data)
    if np.any(np.diff(arr[:, 0]) < 0):
        raise ModelFileError("the times t must not decrease", file=str(path))
    t = arr[:, 0]

    def column(y: np.ndarray) -> Callable[[float], float]:
        return lambda s: float(np.interp(s, t, y))

    return {name: column(arr[:, j]) for j, name in enumerate(head) if j}


#: the unit of a store's state by its type; a spring's from what it connects
_STATE_UNITS = {"inductor": "A", "capacitor": "V", "inertia": "rad/s", "mass": "m/s"}
#: the conjugate of a power variable: u·y = W
_CONJUGATE = {"A": "V", "V": "A", "rad/s": "N m", "N m": "rad/s", "m/s": "N", "N": "m/s"}


def channel_units(model: Any) -> dict[str, str]:
    """SI units of the channels of a run of ``model``, where the model tells them: states
    by their store's type (a spring's force or torque from the motion it connects), inputs
    as the conjugates of the states their sources' powers multiply, powers (W), energies
    (J). Channels of unknown unit are left out."""
    names = model.symbols
    parent = getattr(model, "parent", None)  # a reduced model keeps its states' names
    units: dict[str, str] = channel_units(parent) if parent is not None else {}
    A = model.A.todok()
    for b in model.slots:
        for i in b.indices:
            u = _STATE_UNITS.get(b.type_name)
            if u is None and b.type_name == "spring":
                tied = [_STATE_UNITS[c.type_name] for c in model.slots for (r, j) in A
                        if r == i and j in c.indices and c.type_name in _STATE_UNITS]
                u = _CONJUGATE.get(tied[0]) if tied else None
            if u:
                units[names.get(model.states[i], model.states[i].name)] = u
    by_symbol = {s: units.get(names.get(s, s.name)) for s in model.states}
    for power in model.supply.values():
        for u in model.inputs:
            for s, unit in by_symbol.items():
                if unit and sp.expand(power).coeff(u * s) != 0 and power.has(u):
                    units.setdefault(names.get(u, u.name), _CONJUGATE[unit])
    for k in model.supply:
        units[f"P_{k}"], units[f"W_{k}"] = "W", "J"
    for k in model.dissipation:
        units[f"P_{k}"], units[f"W_{k}"] = "W", "J"
    for b in model.slots:
        units[f"E_{b.name}"] = "J"
    units["E_total"] = "J"
    return units


def check_channels(result: Any, wanted: Sequence[str], option: str) -> list[str]:
    """The channels named by ``option`` that the result has, else a :class:`SignalError`."""
    for w in wanted:
        if w not in result.channels:
            raise SignalError(f"{option}: the run has no channel {w!r}", where=w,
                              hint=suggest(w, result.names, what="channels", shown=20))
    return list(wanted)
