"""A plain-text listing of a POG model, for a terminal or a log.

States, inputs and outputs, the matrices ``L``, ``A``, ``B``, ``C``, ``D`` of
``L ẋ = A x + B u + n``, ``y = C x + D u + n_y`` (drawn with sympy's ASCII pretty printer
when they fit in :data:`WIDTH` columns, else listed by non-zero entry with the state and
input names), the nonlinear terms, and the parameters with their values (SI) and units.
Names are the display names (``em2.I_q``).
"""

from __future__ import annotations

import sympy as sp
from sympy.core.function import AppliedUndef

from ..symbolic import Model

__all__ = ["to_text", "WIDTH"]

#: Widest line a pretty-printed matrix may have before it is listed entry by entry.
WIDTH = 110


def _display(model: Model):
    """A substitution from symbols to display-named symbols (``em2__I_q`` → ``em2.I_q``)."""
    sub: dict[sp.Basic, sp.Basic] = {}
    for s, name in model.symbols.items():
        if isinstance(s, AppliedUndef):
            if name != s.func.__name__:
                sub[s] = sp.Function(name)(*s.args)
        elif isinstance(s, sp.Symbol) and name != s.name:
            sub[s] = sp.Symbol(name)
    return sub


def _nonzero(M: sp.MatrixBase):
    return sorted(((k, v) for k, v in M.todok().items() if v != 0), key=lambda kv: kv[0])


def _matrix(label: str, M: sp.MatrixBase, rows: list[str], cols: list[str], sub) -> str:
    if M.rows == 0 or M.cols == 0:
        return f"{label} ({M.rows}x{M.cols}): empty"
    items = _nonzero(M)
    if M.rows * M.cols <= 400:
        pic = sp.pretty(sp.Matrix(M).xreplace(sub), use_unicode=False, wrap_line=False)
        if max(len(line) for line in pic.splitlines()) <= WIDTH:
            return f"{label} =\n" + "\n".join("  " + line for line in pic.splitlines())
    lines = [f"{label} ({M.rows}x{M.cols}, {len(items)} non-zero):"]
    for (i, j), v in items:
        lines.append(f"  {label}[{rows[i]}, {cols[j]}] = {sp.sstr(v.xreplace(sub))}")
    return "\n".join(lines)


def _number(v: float) -> str:
    return f"{v:.6g}"


def to_text(model: Model) -> str:
    """A human-readable listing of ``model`` (see the module docstring)."""
    sub = _display(model)
    names = model.symbols
    xs = [names.get(s, s.name) for s in model.states]
    us = [names.get(s, s.name) for s in model.inputs]
    ys = list(model.outputs)
    has_n = any(v != 0 for v in model.nonlinear)
    has_ny = any(v != 0 for v in model.output_nonlinear)
    eq = "L x' = A x" + (" + B u" if us else "") + (" + n" if has_n else "")
    out = []
    size = ", ".join(f"{k} {w}{'' if k == 1 else 's'}"
                     for k, w in ((len(xs), "state"), (len(us), "input"), (len(ys), "output")))
    out.append(f"Model {model.name!r}: {size}"
               + (", time-varying" if model.is_time_varying else "")
               + ("" if model.is_linear else ", nonlinear"))
    out.append(f"  {eq}")
    if ys:
        out.append("  y = C x + D u" + (" + n_y" if has_ny else ""))
    out.append("")
    owner = {i: b for b in model.slots for i in b.indices}
    out.append("States x:")
    pad = max((len(x) for x in xs), default=0)
    for i, x in enumerate(xs):
        b = owner.get(i)
        out.append(f"  {i + 1:>3}  {x:<{pad}}" + (f"  ({b.name}, {b.quantity})" if b else ""))
    out.append("Inputs u:" + ("" if us else " none"))
    out.extend(f"  {k + 1:>3}  {u}" for k, u in enumerate(us))
    out.append("Outputs y:" + ("" if ys else " none"))
    out.extend(f"  {k + 1:>3}  {y}" for k, y in enumerate(ys))
    out.append("")
    for label, M, rows, cols in (("L", model.L, xs, xs), ("A", model.A, xs, xs),
                                 ("B", model.B, xs, us), ("C", model.C, ys, xs),
                                 ("D", model.D, ys, us)):
        out.append(_matrix(label, M, rows, cols, sub))
        out.append("")
    out.append("Nonlinear terms n:" + ("" if has_n else " none"))
    for i, v in enumerate(model.nonlinear):
        if v != 0:
            out.append(f"  row {xs[i]}: {sp.sstr(v.xreplace(sub))}")
    if has_ny:
        out.append("Output nonlinear terms n_y:")
        for i, v in enumerate(model.output_nonlinear):
            if v != 0:
                out.append(f"  output {ys[i]}: {sp.sstr(v.xreplace(sub))}")
    out.append("")
    out.append("Parameters:" + ("" if model.parameters else " none"))
    width = max((len(n) for n in model.parameters), default=0)
    for name, p in model.parameters.items():
        value = "symbolic" if p.value is None else _number(p.value) + " (SI)"
        unit = f", given in {p.unit}" if p.unit else ""
        tv = ", varies in time" if p.time_varying else ""
        desc = model.descriptions.get(name, p.description)
        out.append(f"  {name:<{width}} = {value}{unit}{tv}" + (f"  -- {desc}" if desc else ""))
    return "\n".join(out) + "\n"
