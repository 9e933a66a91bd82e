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


def _check_values(name: str, values: ArrayLike, shape: tuple[int, ...]) -> np.ndarray:
    out = np.asarray(values, dtype=float)
    if out.shape != shape:
        what = (f"{shape[0]} breakpoints but {out.size} values" if len(shape) == 1 else
                f"values have shape {out.shape}, expected {shape}")
        raise SignalError(f"table {name!r}: {what}", where=name)
    if not np.all(np.isfinite(out)):
        raise SignalError(f"table {name!r}: values must be finite", where=name,
                          hint=f"got {out.tolist()}")
    return out


def _piecewise_linear(v: sp.Expr, xs: np.ndarray, ys: Sequence[sp.Expr],
                      extrapolation: str) -> sp.Expr:
    """Linear interpolation through ``(xs, ys)`` as a sympy Piecewise: on ``[x_i, x_i+1]``,
    ``y = y_i + (y_i+1 − y_i)(v − x_i)/(x_i+1 − x_i)``; outside, ``"clamp"`` holds the end
    values and ``"linear"`` extends the end segments. ``ys`` may be symbols (run-time
    parameters); the breakpoints ``xs`` are numbers (they place the conditions)."""
    k = len(xs)

    def segment(i: int) -> sp.Expr:
        return ys[i] + (ys[i + 1] - ys[i]) * sp.Float(1.0 / (xs[i + 1] - xs[i])) * \
            (v - sp.Float(xs[i]))

    pieces = [(ys[0] if extrapolation == "clamp" else segment(0), v < sp.Float(xs[0]))]
    for i in range(k - 2):
        pieces.append((segment(i), v < sp.Float(xs[i + 1])))
    pieces.append((segment(k - 2), v <= sp.Float(xs[-1])))
    pieces.append((ys[-1] if extrapolation == "clamp" else segment(k - 2), True))
    return sp.Piecewise(*pieces)


class Lookup1D(Block):
    """1-D lookup table ``y = f(u)``, linear between breakpoints (engine full-load curve).

    ``extrapolation``: ``"clamp"`` (hold the end values; default) or ``"linear"`` (extend
    the first and last segments). The values are run-time parameters ``<name>.y<i>``
    (changed without compiling again, ``simulate(..., params={"T_max.y3": 410.0})``); the
    breakpoints ``x`` are structure (they place the branches of the compiled code).
    """

    def __init__(self, name: str, input: str, x: Sequence[float], y: Sequence[float], *,
                 extrapolation: str = "clamp"):
        super().__init__(name, [input])
        self.x = _check_table(name, x, "x")
        self.y = _check_values(name, y, self.x.shape)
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
        ys = [ctx.param(f"y{i}", v) for i, v in enumerate(self.y)]
        return [_piecewise_linear(ins[0], self.x, ys, self.extrapolation)]

    def source_structure(self, ins: list[sp.Expr], ctx: BlockContext) -> list:
        # what determines the Piecewise exactly, without building it (its conditions
        # cost sympy's relational algebra on every source key)
        ys = [ctx.param(f"y{i}", v) for i, v in enumerate(self.y)]
        return [("piecewise linear", ins[0], self.x, ys, self.extrapolation)]


class Lookup2D(Block):
    """2-D lookup table ``z = f(u₁, u₂)`` (a BSFC map), bilinear in each cell.

    ``table[i, j]`` is the value at ``(x[i], y[j])``. Outside the grid the inputs are
    clamped to its edges (``extrapolation="clamp"``, the only rule: a map is not extended).
    The values are run-time parameters ``<name>.z<i>_<j>``; the breakpoints are structure.
    """

    def __init__(self, name: str, inputs: Sequence[str], x: Sequence[float], y: Sequence[float],
                 table: ArrayLike, *, extrapolation: str = "clamp"):
        super().__init__(name, inputs)
        if len(self.inputs) != 2:
            raise SignalError(f"table {name!r}: a 2-D table takes two inputs", where=name)
        self.x = _check_table(name, x, "x")
        self.y = _check_table(name, y, "y")
        self.table = _check_values(name, table, (len(self.x), len(self.y)))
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
            row = sum((ctx.param(f"z{i}_{j}", self.table[i, j]) * hj
                       for j, hj in enumerate(hb)), sp.Integer(0))
            total += hi * row
        return [total]

    def source_structure(self, ins: list[sp.Expr], ctx: BlockContext) -> list:
        # what determines the sum of hats exactly, without building it
        zs = [[ctx.param(f"z{i}_{j}", self.table[i, j]) for j in range(len(self.y))]
              for i in range(len(self.x))]
        return [("bilinear, clamped", ins[0], ins[1], self.x, self.y, zs)]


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

    ``interpolation="linear"`` interpolates: on the segment ``[t_k, t_k+1)`` the output is
    ``y = y_k + s_k (t − t_k)`` with ``s_k = (y_k+1 − y_k)/(t_k+1 − t_k)``, where ``y_k``,
    ``s_k`` and ``t_k`` are discrete run-time values (``<name>.segment_value``,
    ``<name>.segment_slope``, ``<name>.segment_start``) set at each breakpoint, a
    scheduled solver restart (so kinks are hit exactly). ``"previous"`` holds each value
    until the next breakpoint (``<name>.value``). Before the first breakpoint the first
    value holds, after the last the last.

    The breakpoints and values are run-time data, not code: a compiled model takes another
    table of any length without compiling again. Also callable as ``f(t)`` (with
    :meth:`derivative`), to feed :func:`pog.simulate` inputs directly.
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
        if not np.all(np.isfinite(self.values)):
            k = int(np.flatnonzero(~np.isfinite(self.values))[0])
            raise SignalError(f"table {name!r}: value {self.values[k]} at t = "
                              f"{self.times[k]:g} s is not finite", where=name)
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

    def segments(self) -> list[dict[str, float]]:
        """The discrete values set at each breakpoint ``t_k``: the segment's start value
        ``y_k``, slope ``s_k`` (units per second; 0 after the last breakpoint) and start
        time ``t_k`` (s)."""
        t, y = self.times, self.values
        slopes = np.append(np.diff(y) / np.diff(t), 0.0)
        return [{"segment_value": float(y[k]), "segment_slope": float(slopes[k]),
                 "segment_start": float(t[k])} for k in range(len(t))]

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        if self.interpolation == "linear":
            y0 = ctx.discrete("segment_value", float(self.values[0]))
            s = ctx.discrete("segment_slope", 0.0)
            t0 = ctx.discrete("segment_start", float(self.times[0]))
            ctx.schedule(self.times, self.segments())
            return [y0 + s * (TIME - t0)]
        d = ctx.discrete("value", float(self.values[0]))
        ctx.schedule(self.times, [{"value": float(v)} for v in self.values])
        return [d]
