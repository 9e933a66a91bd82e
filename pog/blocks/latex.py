r"""Control blocks as equations, in LaTeX, for papers (:meth:`pog.blocks.Block.latex`).

Each block gives the lines of its law as ``(left, right)`` pairs of LaTeX, written from the
block itself (its inputs, its parameters, its formula), so that the equations printed are
the ones simulated:

* :class:`~pog.blocks.PI`: the transfer form of the POG literature
  :math:`u = \frac{K_P + K_P K_I s}{K_I s} e` with :math:`e = r - y` (``K_I`` an integral
  time), then the law in time with its clamp and back-calculation anti-windup:
  :math:`v = K_P e + I`, :math:`\dot I = \frac{K_P}{K_I} e + \frac{u - v}{T_t}`,
  :math:`u = \min\{\max\{v, u_{min}\}, u_{max}\}`;
* :class:`~pog.blocks.StateMachine`: the next mode as a ``cases`` environment of its
  transitions in priority order (a mode is held otherwise);
* :class:`~pog.blocks.Expression`: ``y = f(inputs)``;
* :class:`~pog.blocks.Gain`, :class:`~pog.blocks.Sum`, :class:`~pog.blocks.Constant`,
  :class:`~pog.blocks.FirstOrderLag`, :class:`~pog.blocks.Saturation`.

``names`` maps signal names, parameter names (``"ice_pi.K_P"``, or a plant parameter
``"tr.R_d"``) and mode names to the LaTeX a paper uses; everything else is written by the
name mapping of :mod:`pog.export.latexnames`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Mapping

import sympy as sp

from ..errors import SignalError
from ..export.latexnames import latex_name

if TYPE_CHECKING:
    from .base import Block

__all__ = ["block_latex", "Line"]

#: one line of a block's law: (left-hand side, right-hand side), both LaTeX
Line = tuple[str, str]


class _Names:
    """LaTeX of a signal, parameter or mode: ``names`` first, else the name mapping."""

    def __init__(self, block: Block, names: Mapping[str, str]):
        self.block, self.names = block, names

    def __call__(self, key: str) -> str:
        return self.names[key] if key in self.names else latex_name(key)

    def arg(self, a: str, value: object) -> str:
        """A block argument: its LaTeX in ``names`` (``"<block>.<a>"``), else the signal or
        parameter it names, else the argument's symbol ``<block>.<a>``."""
        key = f"{self.block.name}.{a}"
        if key in self.names or not isinstance(value, str):
            return self(key)
        return self(value)

    def number_or_arg(self, a: str, value: object) -> str:
        """As :meth:`arg`, but a number without a name in ``names`` is written as itself."""
        key = f"{self.block.name}.{a}"
        if key not in self.names and isinstance(value, (int, float)):
            return f"{value:g}"
        return self.arg(a, value)


def _expr(expr: sp.Basic, symbols: Mapping[sp.Symbol, str]) -> str:
    return sp.latex(expr, symbol_names=dict(symbols)).replace(r"\operatorname{sign}",
                                                               r"\mathrm{sgn}")


def _signal_error(block: Block) -> SignalError:
    return SignalError(f"block {block.name!r} ({type(block).__name__}) has no LaTeX form",
                       where=block.name,
                       hint="PI, StateMachine, Expression, Gain, Sum, Constant, "
                            "FirstOrderLag and Saturation have one")


def block_latex(block: Block, names: Mapping[str, str] | None = None) -> list[Line]:
    """The lines of ``block``'s law as LaTeX ``(left, right)`` pairs (see the module
    docstring); the first line is the block's output."""
    from .continuous import PI, Constant, Expression, FirstOrderLag, Gain, Saturation, Sum
    from .discrete import StateMachine

    name = _Names(block, dict(names or {}))
    arg = name.arg
    out = name(block.name)
    if isinstance(block, PI):
        return _pi(block, name, out)
    if isinstance(block, StateMachine):
        return _state_machine(block, name, out)
    if isinstance(block, Expression):
        symbols = {}
        for local, signal in zip(block.local, block.inputs):
            symbols[block._placeholders[local]] = name(signal)  # noqa: SLF001 (own package)
        for s in block.formula.free_symbols:
            if s not in symbols:
                symbols[s] = name(s.name.replace("__", "."))
        return [(out, _expr(block.formula, symbols))]
    ins = [name(s) for s in block.inputs]
    if isinstance(block, Gain):
        return [(out, f"{arg('k', block.k)}\\, {ins[0]}")]
    if isinstance(block, Sum):
        terms = "".join((" - " if sg == "-" else (" + " if i else "")) + x
                        for i, (sg, x) in enumerate(zip(block.signs, ins)))
        return [(out, terms.strip())]
    if isinstance(block, Constant):
        return [(out, name.number_or_arg("value", block.value))]
    if isinstance(block, FirstOrderLag):
        return [(rf"{arg('tau', block.tau)}\, \dot{{{out}}}",
                 f"{arg('k', block.k)}\\, {ins[0]} - {out}")]
    if isinstance(block, Saturation):
        return [(out, _clamp(ins[0], None if block.lower is None else arg("lower", block.lower),
                             None if block.upper is None else arg("upper", block.upper)))]
    raise _signal_error(block)


def _clamp(v: str, lo: str | None, hi: str | None) -> str:
    if lo is not None:
        v = rf"\max\left\{{{v},\, {lo}\right\}}"
    if hi is not None:
        v = rf"\min\left\{{{v},\, {hi}\right\}}"
    return v


def _pi(block, name: _Names, out: str) -> list[Line]:
    """``u = (K_P + K_P K_I s)/(K_I s) e`` and its law in time (the PI's docstring)."""
    ins = [name(s) for s in block.inputs[:block._n_err]]  # noqa: SLF001 (own package)
    e = rf"\left({ins[0]} - {ins[1]}\right)" if len(ins) == 2 else ins[0]
    arg = name.arg
    kp, ki = arg("K_P", block.K_P), arg("K_I", block.K_I)
    lines = [(out, rf"\left(\frac{{{kp} + {kp} {ki} s}}{{{ki} s}}\right) {e}")]
    lo = (name(block.u_min_signal) if block.u_min_signal else
          None if block.u_min is None else name.number_or_arg("u_min", block.u_min))
    hi = (name(block.u_max_signal) if block.u_max_signal else
          None if block.u_max is None else name.number_or_arg("u_max", block.u_max))
    if lo is None and hi is None:
        return lines
    integral = rf"I_{{{out}}}"
    tt = ki if block.T_t is None else arg("T_t", block.T_t)
    v = rf"v_{{{out}}}"
    lines += [(v, rf"{kp} {e} + {integral}"),
              (rf"\dot{{I}}_{{{out}}}", rf"\frac{{{kp}}}{{{ki}}} {e} + "
                                        rf"\frac{{{out} - {v}}}{{{tt}}}"),
              (out, _clamp(v, lo, hi))]
    return lines


def _state_machine(block, name: _Names, out: str) -> list[Line]:
    """The next mode ``m⁺`` from the current one ``m`` and the crossing of the input."""
    signal = name(block.inputs[0])
    mode = {m: name.names.get(m, rf"\mathrm{{{m}}}") for m in block.modes}
    rows = []
    for k, (fr, to, thr, direction) in enumerate(block.transitions):
        level = name.number_or_arg(f"threshold{k}", thr)
        cross = r"\le" if direction < 0 else r"\ge"
        rows.append(rf"{mode[to]} & \text{{if }} {out} = {mode[fr]} \text{{ and }} "
                    rf"{signal} {cross} {level}")
    rows.append(rf"{out} & \text{{otherwise}}")
    body = r"\begin{cases} " + r" \\ ".join(rows) + r" \end{cases}"
    return [(rf"{out}^{{+}}", body)]
