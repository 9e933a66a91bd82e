"""Tables: 1-D and 2-D lookup tables of a signal, and time tables (drive-cycle columns)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np
import sympy as sp

from ..errors import SignalError
from ..expr import TIME
from .base import Block, BlockContext, clip

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["Lookup1D", "Lookup2D", "TimeTable"]


def _check_table(name, xs, what):
    xs = np.asarray(xs, dtype=float)
    if xs.ndim != 1 or len(xs) < 2:
        raise SignalError(f"table {name!r}: {what} needs at least two breakpoints", where=name)
    if np.any(np.diff(xs) <= 0) or not np.all(np.isfinite(xs)):
        raise SignalError(f"table {name!r}: {what} breakpoints must increase strictly",
                          where=name, hint=f"got {xs.tolist()}")
    return xs


def _piecewise_linear(v, xs, ys, extrapolation: str):
    """Linear interpolation through (xs, ys) as a sympy Piecewise; outside, ``"clamp"`` holds
    the end values and ``"linear"`` extends the end segments."""
    pieces = []
    k = len(xs)
    for i in range(k - 1):
        s = (ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i])
        seg = sp.Float(ys[i]) + sp.Float(s) * (v - sp.Float(xs[i]))
        if i == 0:
            pieces.append((sp.Float(ys[0]) if extrapolation == "clamp" else seg,
                           v < sp.Float(xs[0])))
        pieces.append((seg, v < sp.Float(xs[i + 1])) if i < k - 2 else (seg, v <= sp.Float(xs[-1])))
    pieces.append((sp.Float(ys[-1]) if extrapolation == "clamp" else
                   sp.Float(ys[-2]) + sp.Float((ys[-1] - ys[-2]) / (xs[-1] - xs[-2])) *
                   (v - sp.Float(xs[-2])), True))
    return sp.Piecewise(*pieces)


class Lookup1D(Block):
    """1-D lookup table ``y = f(u)``, linear between breakpoints (engine full-load curve).

    ``extrapolation``: ``"clamp"`` (hold the end values; default) or ``"linear"`` (extend
    the first and last segments). Values are baked into the compiled code.
    """

    def __init__(self, name: str, input: str, x: Sequence[float], y: Sequence[float], *,
                 extrapolation: str = "clamp"):
        super().__init__(name, [input])
        self.x = _check_table(name, x, "x")
        self.y = np.asarray(y, dtype=float)
        if self.y.shape != self.x.shape:
            raise SignalError(f"table {name!r}: {len(self.x)} breakpoints but {self.y.size} "
                              "values", where=name)
        if extrapolation not in ("clamp", "linear"):
            raise SignalError(f"table {name!r}: extrapolation {extrapolation!r}", where=name,
                              hint="use 'clamp' or 'linear'")
        self.extrapolation = extrapolation

    def __call__(self, v: ArrayLike) -> np.ndarray | float:
        """The table evaluated numerically (same rule as the compiled code)."""
        v = np.asarray(v, dtype=float)
        out = np.interp(v, self.x, self.y)
        if self.extrapolation == "linear":
            s0 = (self.y[1] - self.y[0]) / (self.x[1] - self.x[0])
            s1 = (self.y[-1] - self.y[-2]) / (self.x[-1] - self.x[-2])
            out = np.where(v < self.x[0], self.y[0] + s0 * (v - self.x[0]), out)
            out = np.where(v > self.x[-1], self.y[-1] + s1 * (v - self.x[-1]), out)
        return out

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        return [_piecewise_linear(ins[0], self.x, self.y, self.extrapolation)]


class Lookup2D(Block):
    """2-D lookup table ``z = f(u₁, u₂)`` (a BSFC map), bilinear in each cell.

    ``table[i, j]`` is the value at ``(x[i], y[j])``. Outside the grid the inputs are
    clamped to its edges (``extrapolation="clamp"``, the only rule: a map is not extended).
    """

    def __init__(self, name: str, inputs: Sequence[str], x: Sequence[float], y: Sequence[float],
                 table: ArrayLike, *, extrapolation: str = "clamp"):
        super().__init__(name, inputs)
        if len(self.inputs) != 2:
            raise SignalError(f"table {name!r}: a 2-D table takes two inputs", where=name)
        self.x = _check_table(name, x, "x")
        self.y = _check_table(name, y, "y")
        self.table = np.asarray(table, dtype=float)
        if self.table.shape != (len(self.x), len(self.y)):
            raise SignalError(f"table {name!r}: values have shape {self.table.shape}, "
                              f"expected {(len(self.x), len(self.y))}", where=name)
        if extrapolation != "clamp":
            raise SignalError(f"table {name!r}: 2-D tables clamp", where=name)
        self.extrapolation = extrapolation

    def __call__(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        from scipy.interpolate import RegularGridInterpolator
        f = RegularGridInterpolator((self.x, self.y), self.table)
        a = np.clip(a, self.x[0], self.x[-1])
        b = np.clip(b, self.y[0], self.y[-1])
        return f(np.stack(np.broadcast_arrays(a, b), axis=-1))

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        # bilinear interpolation as Σ z_ij h_i(a) h_j(b) with piecewise-linear hat functions
        # (min/max only: no nested conditions, continuous, cheap to differentiate)
        a = clip(ins[0], sp.Float(self.x[0]), sp.Float(self.x[-1]))
        b = clip(ins[1], sp.Float(self.y[0]), sp.Float(self.y[-1]))
        ha, hb = _hats(a, self.x), _hats(b, self.y)
        total = sp.Integer(0)
        for i, hi in enumerate(ha):
            row = sum((sp.Float(self.table[i, j]) * hj for j, hj in enumerate(hb)
                       if self.table[i, j] != 0), sp.Integer(0))
            total += hi * row
        return [total]


def _hats(v, xs):
    """Hat functions of the breakpoints ``xs`` at ``v`` (``v`` already clamped)."""
    out = []
    k = len(xs)
    for i in range(k):
        parts = []
        if i > 0:
            parts.append((v - sp.Float(xs[i - 1])) / sp.Float(xs[i] - xs[i - 1]))
        if i < k - 1:
            parts.append((sp.Float(xs[i + 1]) - v) / sp.Float(xs[i + 1] - xs[i]))
        up = parts[0] if len(parts) == 1 else sp.Min(*parts)
        out.append(sp.Max(sp.Integer(0), sp.Min(sp.Integer(1), up)))
    return out


class TimeTable(Block):
    """A signal source from a time table (drive-cycle columns): breakpoints ``times`` (s)
    and ``values``.

    ``interpolation="linear"`` interpolates (the breakpoints become scheduled solver
    restarts, so kinks are hit exactly); ``"previous"`` holds each value until the next
    breakpoint (a discrete variable changed at scheduled events). Before the first
    breakpoint the first value holds, after the last the last. Also callable as ``f(t)``
    (with :meth:`derivative`), to feed :func:`pog.simulate` inputs directly.
    """

    feedthrough = False

    def __init__(self, name: str, times: Sequence[float], values: Sequence[float], *,
                 interpolation: str = "linear"):
        super().__init__(name, ())
        self.times = _check_table(name, times, "times")
        self.values = np.asarray(values, dtype=float)
        if self.values.shape != self.times.shape:
            raise SignalError(f"table {name!r}: {len(self.times)} times but "
                              f"{self.values.size} values", where=name)
        if interpolation not in ("linear", "previous"):
            raise SignalError(f"table {name!r}: interpolation {interpolation!r}", where=name,
                              hint="use 'linear' or 'previous'")
        self.interpolation = interpolation

    def __call__(self, t: ArrayLike) -> np.ndarray | float:
        t = np.asarray(t, dtype=float)
        if self.interpolation == "linear":
            out = np.interp(t, self.times, self.values)
        else:
            k = np.searchsorted(self.times, t, side="right") - 1
            out = self.values[np.clip(k, 0, len(self.values) - 1)]
        return float(out) if out.ndim == 0 else out

    def derivative(self, t: float) -> float:
        if self.interpolation == "previous":
            return 0.0
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0,
                        len(self.times) - 2))
        if t < self.times[0] or t > self.times[-1]:
            return 0.0
        return float((self.values[k + 1] - self.values[k]) / (self.times[k + 1] - self.times[k]))

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        if self.interpolation == "linear":
            ctx.schedule(self.times, [{} for _ in self.times])
            return [_piecewise_linear(TIME, self.times, self.values, "clamp")]
        d = ctx.discrete("value", float(self.values[0]))
        ctx.schedule(self.times, [{"value": float(v)} for v in self.values])
        return [d]

