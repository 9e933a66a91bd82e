"""The block interface: a :class:`Block` writes its outputs as sympy expressions of its
input signals, asking a :class:`BlockContext` for parameters ``<block>.<argument>``, states
``<block>.<local>`` and discrete run-time variables changed at events or scheduled times."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

import numpy as np
import sympy as sp

from ..errors import SignalError
from ..graph import symbol_for
from ..names import check_name

if TYPE_CHECKING:
    from .loop import ClosedLoop

__all__ = ["Block", "BlockContext", "clip"]


class BlockContext:
    """What a block's equations can ask for: parameters (:meth:`param`), states ``<block>.<local>``
    (``state``, ``state_symbol``) and discrete variables (``discrete``) that zero crossings
    (``event``) or given times (``schedule``) change."""

    def __init__(self, loop: "ClosedLoop", block: "Block"):
        self.loop, self.block = loop, block

    def param(self, arg: str, value: Any) -> sp.Basic:
        """A numeric argument as a parameter ``<block>.<arg>``; a text names an existing
        parameter of the plant or of another block."""
        if isinstance(value, str):
            if value not in self.loop._params and value not in self.loop.plant.parameters:
                raise SignalError(f"block {self.block.name!r}: {arg} names an unknown "
                                  f"parameter {value!r}", where=self.block.name)
            return symbol_for(value)
        if isinstance(value, sp.Basic):
            return value
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise SignalError(f"block {self.block.name!r}: {arg} = {value!r} is not a number",
                              where=self.block.name) from None
        if not np.isfinite(v):
            raise SignalError(f"block {self.block.name!r}: {arg} = {value!r} is not finite",
                              where=self.block.name)
        name = f"{self.block.name}.{arg}"
        self.loop._params[name] = v
        return symbol_for(name)

    # the rest is given per block by ClosedLoop.to_spec
    def state_symbol(self, local: str) -> sp.Symbol:
        raise NotImplementedError

    def state(self, local: str, derivative: sp.Expr) -> None:
        raise NotImplementedError

    def discrete(self, local: str, initial: float) -> sp.Symbol:
        raise NotImplementedError

    def event(self, name: str, expr: sp.Expr, direction: int, *, when: Mapping[str, float],
              set: Mapping[str, float]) -> None:
        raise NotImplementedError

    def schedule(self, times: Iterable[float], actions: Sequence[Mapping[str, float]]) -> None:
        raise NotImplementedError


class Block:
    """Base class: ``inputs`` are signal names, ``outputs`` the names this block defines.

    ``feedthrough``: whether the outputs depend directly (not through a state) on the
    inputs, for algebraic-loop detection.
    """

    feedthrough = True

    def __init__(self, name: str, inputs: Sequence[str] = (), outputs: Sequence[str] | None = None):
        self.name = check_name(name, "block")
        self.inputs = [inputs] if isinstance(inputs, str) else list(inputs)
        self.outputs = list(outputs) if outputs is not None else [name]

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:  # pragma: no cover
        raise NotImplementedError

    def source_structure(self, ins: list[sp.Expr], ctx: BlockContext) -> list:
        """What the source key of a :class:`~pog.blocks.ClosedLoop` digests of this block's
        law, one item per output, given symbolic inputs: by default its equations. A block
        whose equations cost algebra may give instead any data that determines them
        exactly (equal data, equal equations), asking ``ctx`` for the same parameters."""
        return self.equations(ins, ctx)

    def latex(self, names: Mapping[str, str] | None = None) -> list[tuple[str, str]]:
        """The block's law as LaTeX lines ``(left, right)``, ``names`` mapping signals,
        parameters and modes to a paper's symbols (:func:`pog.blocks.latex.block_latex`)."""
        from .latex import block_latex
        return block_latex(self, names)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, inputs={self.inputs})"



def clip(v: sp.Expr, lo: sp.Expr | None, hi: sp.Expr | None) -> sp.Expr:
    """``min(max(v, lo), hi)``, either bound ``None`` for none."""
    if lo is not None:
        v = sp.Max(v, lo)
    if hi is not None:
        v = sp.Min(v, hi)
    return v
