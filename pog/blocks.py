"""Control and signal blocks, and closed loops of a POG plant with them.

Blocks are written symbolically, so that a plant and its controllers compile into one
system (:func:`pog.compile.compile_model`) with one exact Jacobian: a PI loop around a stiff
driveline is integrated as a whole, implicitly. A :class:`ClosedLoop` holds a plant model and
blocks; block inputs name signals (block outputs, plant states by display name, plant
outputs, external plant inputs, or ``"t"``), and :meth:`ClosedLoop.drive` connects a signal
to a plant input.

Numeric block arguments become parameters named ``<block>.<argument>`` (``pi.K_P``), so
that gains change without recompiling (``simulate(..., params={"pi.K_P": 2.0})``).
Discrete blocks (:class:`Hysteresis`, :class:`StateMachine`, :class:`ScheduledSwitch`,
:class:`TimeTable` with held values) keep their mode in a run-time variable changed only at
events: zero crossings of their switching functions or scheduled times.

Algebraic loops (a cycle of signals through blocks with direct feed-through, with no state
between) are reported by name (:class:`~pog.errors.AlgebraicLoopError`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

import numpy as np
import sympy as sp

from .errors import AlgebraicLoopError, SignalError
from .expr import TIME
from .graph import symbol_for
from .names import check_name

if TYPE_CHECKING:
    from numpy.typing import ArrayLike
    from .compile import CompiledModel, SystemSpec
    from .symbolic import Model

__all__ = ["ClosedLoop", "Block", "Gain", "Sum", "Saturation", "PI", "FirstOrderLag",
           "RateLimiter", "Lookup1D", "Lookup2D", "TimeTable", "Hysteresis", "StateMachine",
           "ScheduledSwitch", "Constant", "Expression"]


class _Ctx:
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

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:  # pragma: no cover
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, inputs={self.inputs})"


class Constant(Block):
    """``y = value``."""

    def __init__(self, name: str, value: float):
        super().__init__(name, ())
        self.value = value

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        return [ctx.param("value", self.value)]


class Gain(Block):
    """``y = k u``."""

    def __init__(self, name: str, input: str, k: float | str):
        super().__init__(name, [input])
        self.k = k

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        return [ctx.param("k", self.k) * ins[0]]


class Sum(Block):
    """``y = Σ sᵢ uᵢ`` with signs ``"+-"`` (one per input)."""

    def __init__(self, name: str, inputs: Sequence[str], signs: str | None = None):
        super().__init__(name, inputs)
        signs = signs or "+" * len(self.inputs)
        if len(signs) != len(self.inputs) or set(signs) - {"+", "-"}:
            raise SignalError(f"block {name!r}: signs {signs!r} must be one + or - per input",
                              where=name)
        self.signs = signs

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        return [sum(((1 if s == "+" else -1) * u for s, u in zip(self.signs, ins)),
                    sp.Integer(0))]


class Expression(Block):
    """``y = f(inputs)``: a formula of signals and parameters, written as text and parsed by
    the safe parser (never evaluated). ``inputs`` maps the names used in the formula to
    signal names (or is a list of signal names used as they are, if they are identifiers);
    other names in the formula must be parameters of the plant or of other blocks.

    >>> Expression("I_pp", {"P": "P_pp", "V": "V_dc"}, "P / V")     # doctest: +SKIP
    """

    def __init__(self, name: str, inputs: Mapping[str, str] | Sequence[str], formula: str):
        if isinstance(inputs, Mapping):
            local = dict(inputs)
        else:
            local = {}
            for s in inputs:
                check_name(s.replace(".", "_"), "formula input")
                local[s.replace(".", "_")] = s
        super().__init__(name, list(local.values()))
        self.local = list(local)
        from .expr import parse_expression
        self._placeholders = {k: sp.Dummy(k) for k in self.local}
        self.formula = parse_expression(formula, symbols=self._placeholders,
                                        where=f"block {name!r} formula")

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        params = {s for s in self.formula.free_symbols if s not in self._placeholders.values()}
        for s in params:
            ctx.param(s.name, s.name.replace("__", "."))
        return [self.formula.xreplace({self._placeholders[k]: v
                                       for k, v in zip(self.local, ins)})]


def _clip(v, lo, hi):
    if lo is not None:
        v = sp.Max(v, lo)
    if hi is not None:
        v = sp.Min(v, hi)
    return v


class Saturation(Block):
    """``y = min(max(u, lower), upper)`` (either bound may be ``None``)."""

    def __init__(self, name: str, input: str, lower: float | None = None,
                 upper: float | None = None):
        super().__init__(name, [input])
        if lower is not None and upper is not None and lower >= upper:
            raise SignalError(f"block {name!r}: lower {lower} must be below upper {upper}",
                              where=name)
        self.lower, self.upper = lower, upper

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        lo = None if self.lower is None else ctx.param("lower", self.lower)
        hi = None if self.upper is None else ctx.param("upper", self.upper)
        return [_clip(ins[0], lo, hi)]


class PI(Block):
    """PI controller in the paper's form ``C(s) = K_P (1 + 1/(K_I s))`` (eqs. (8), (9), (11)).

    ``K_I`` is an integral *time* (s): the integral gain is ``K_P/K_I``. With the error
    ``e = reference − measurement`` (or ``e`` = the one input), the integral part ``I`` (in
    output units) obeys ``İ = (K_P/K_I) e + (u − v)/T_t`` with ``v = K_P e + I`` and the
    output ``u = min(max(v, u_min), u_max)``: back-calculation anti-windup with tracking time
    ``T_t`` (default ``K_I``), continuous, so implicit solvers keep their exact Jacobian.
    State: ``<name>.I``. Outputs: ``<name>`` (saturated) and ``<name>.v`` (unsaturated).
    """

    def __init__(self, name: str, reference: str, measurement: str | None = None, *,
                 K_P: float | str, K_I: float | str, u_min: float | None = None,
                 u_max: float | None = None, T_t: float | str | None = None,
                 u_min_signal: str | None = None, u_max_signal: str | None = None):
        ins = [reference] + ([measurement] if measurement is not None else [])
        self._n_err = len(ins)
        for which, fixed, sig in (("u_min", u_min, u_min_signal), ("u_max", u_max, u_max_signal)):
            if fixed is not None and sig is not None:
                raise SignalError(f"PI {name!r}: give {which} or {which}_signal, not both",
                                  where=name)
        # limits that move with the plant (an engine's full-load torque at its speed)
        self._limit_signals = [s for s in (u_min_signal, u_max_signal) if s is not None]
        super().__init__(name, ins + self._limit_signals, [name, f"{name}.v"])
        if isinstance(K_I, (int, float)) and K_I <= 0:
            raise SignalError(f"PI {name!r}: K_I is an integral time and must be > 0 s",
                              where=name, hint="K_I = K_P / (integral gain)")
        self.K_P, self.K_I, self.u_min, self.u_max, self.T_t = K_P, K_I, u_min, u_max, T_t
        self.u_min_signal, self.u_max_signal = u_min_signal, u_max_signal

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        lim = dict(zip(self._limit_signals, ins[self._n_err:]))
        ins = ins[:self._n_err]
        e = ins[0] - ins[1] if len(ins) == 2 else ins[0]
        KP = ctx.param("K_P", self.K_P)
        KI = ctx.param("K_I", self.K_I)
        Tt = KI if self.T_t is None else ctx.param("T_t", self.T_t)
        lo = lim.get(self.u_min_signal) if self.u_min_signal else (
            None if self.u_min is None else ctx.param("u_min", self.u_min))
        hi = lim.get(self.u_max_signal) if self.u_max_signal else (
            None if self.u_max is None else ctx.param("u_max", self.u_max))
        I = ctx.state_symbol("I")
        v = KP * e + I
        u = _clip(v, lo, hi)
        ctx.state("I", KP / KI * e + ((u - v) / Tt if (lo is not None or hi is not None)
                                      else 0))
        return [u, v]


class FirstOrderLag(Block):
    """``τ ẏ = k u − y`` (the vector-controlled current loop with ``τ_s``); state ``<name>``
    is the output itself (no feed-through)."""

    feedthrough = False

    def __init__(self, name: str, input: str, tau: float | str, k: float | str = 1.0):
        super().__init__(name, [input])
        self.tau, self.k = tau, k

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        tau = ctx.param("tau", self.tau)
        k = ctx.param("k", self.k)
        y = ctx.state_symbol("y")
        ctx.state("y", (k * ins[0] - y) / tau)
        return [y]


class RateLimiter(Block):
    """Slew-rate limiter: ``ẏ = min(max((u − y)/τ, −falling), rising)``.

    The output follows the input with the fast time constant ``τ`` (s, default 1 ms) and its
    rate is limited to ``rising`` and ``falling`` (units of ``u`` per second). Continuous,
    with a state (no feed-through).
    """

    feedthrough = False

    def __init__(self, name: str, input: str, rising: float | str, falling: float | str | None = None,
                 tau: float | str = 1e-3):
        super().__init__(name, [input])
        self.rising = rising
        self.falling = rising if falling is None else falling
        self.tau = tau

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        y = ctx.state_symbol("y")
        r = ctx.param("rising", self.rising)
        f = ctx.param("falling", self.falling)
        tau = ctx.param("tau", self.tau)
        ctx.state("y", sp.Min(sp.Max((ins[0] - y) / tau, -f), r))
        return [y]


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

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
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

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        # bilinear interpolation as Σ z_ij h_i(a) h_j(b) with piecewise-linear hat functions
        # (min/max only: no nested conditions, continuous, cheap to differentiate)
        a = _clip(ins[0], sp.Float(self.x[0]), sp.Float(self.x[-1]))
        b = _clip(ins[1], sp.Float(self.y[0]), sp.Float(self.y[-1]))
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

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        if self.interpolation == "linear":
            ctx.schedule(self.times, [{} for _ in self.times])
            return [_piecewise_linear(TIME, self.times, self.values, "clamp")]
        d = ctx.discrete("value", float(self.values[0]))
        ctx.schedule(self.times, [{"value": float(v)} for v in self.values])
        return [d]


class ScheduledSwitch(Block):
    """A value switched at scheduled times (gear index, mass steps): ``initial`` until
    ``times[0]``, then ``values[k]`` from ``times[k]`` on. A discrete variable, exact at the
    switching times."""

    feedthrough = False

    def __init__(self, name: str, times: Sequence[float], values: Sequence[float], *,
                 initial: float | None = None):
        super().__init__(name, ())
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if self.times.shape != self.values.shape or np.any(np.diff(self.times) < 0):
            raise SignalError(f"switch {name!r}: times must be sorted, one per value",
                              where=name)
        self.initial = float(self.values[0] if initial is None else initial)

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        d = ctx.discrete("value", self.initial)
        ctx.schedule(self.times, [{"value": float(v)} for v in self.values])
        return [d]


class StateMachine(Block):
    """A latched state machine on one input signal (rule (7) of the paper).

    ``modes`` are names (output: the mode's index, as a float); ``transitions`` are
    ``(from_mode, to_mode, threshold, direction)``: leave ``from_mode`` for ``to_mode`` when
    the input crosses ``threshold`` upward (``direction=+1``) or downward (``-1``). A mode
    is held (latched) until one of its transitions fires; the first listed transition wins
    when several fire together (priority). Crossings are located as solver events.
    """

    feedthrough = False

    def __init__(self, name: str, input: str, modes: Sequence[str],
                 transitions: Sequence[tuple[str, str, float, int]], *, initial: str | None = None):
        super().__init__(name, [input])
        self.modes = list(modes)
        for fr, to, thr, d in transitions:
            if fr not in self.modes or to not in self.modes:
                raise SignalError(f"state machine {name!r}: transition {fr!r} → {to!r} "
                                  "names an unknown mode", where=name,
                                  hint="modes: " + ", ".join(self.modes))
            if d not in (1, -1):
                raise SignalError(f"state machine {name!r}: direction must be +1 or -1",
                                  where=name)
        self.transitions = list(transitions)
        self.initial = initial or self.modes[0]

    def equations(self, ins: list[sp.Expr], ctx: _Ctx) -> list[sp.Expr]:
        d = ctx.discrete("mode", float(self.modes.index(self.initial)))
        for k, (fr, to, thr, direction) in enumerate(self.transitions):
            ctx.event(f"{self.name}: {fr} → {to}", ins[0] - ctx.param(f"threshold{k}", thr),
                      direction, when={"mode": float(self.modes.index(fr))},
                      set={"mode": float(self.modes.index(to))})
        return [d]


class Hysteresis(StateMachine):
    """Latched relay: output 1 after the input rises above ``high``, 0 after it falls below
    ``low`` (held in between)."""

    def __init__(self, name: str, input: str, low: float, high: float, *, initial: int = 0):
        if not low < high:
            raise SignalError(f"hysteresis {name!r}: low {low} must be below high {high}",
                              where=name)
        super().__init__(name, input, ["off", "on"],
                         [("off", "on", high, 1), ("on", "off", low, -1)],
                         initial="on" if initial else "off")


# ----------------------------------------------------------------------------------------
# Closed loop
# ----------------------------------------------------------------------------------------

class ClosedLoop:
    """A plant (:class:`pog.Model`) with control and signal blocks, compiled as one system.

    >>> loop = ClosedLoop(plant)                                  # doctest: +SKIP
    >>> loop.add(PI("pi", "w_ref", "J.omega", K_P=2, K_I=0.5))    # doctest: +SKIP
    >>> loop.drive("T_in", "pi")                                  # doctest: +SKIP
    """

    def __init__(self, plant: Model, *, name: str | None = None):
        self.plant = plant
        self.name = name or f"{plant.name}_loop"
        self.blocks: list[Block] = []
        self.driven: dict[str, str] = {}
        self.driven_parameters: dict[str, str] = {}
        self._params: dict[str, float] = {}

    def add(self, *blocks: Block) -> "ClosedLoop":
        for b in blocks:
            if not isinstance(b, Block):
                raise SignalError(f"add() takes pog.blocks blocks, got {b!r}")
            if any(b.name == o.name for o in self.blocks):
                raise SignalError(f"block {b.name!r} is added twice", where=b.name)
            self.blocks.append(b)
        return self

    def drive(self, plant_input: str, signal: str) -> "ClosedLoop":
        """Feed ``signal`` to the plant input named ``plant_input``, or to a time-varying
        parameter of the plant (an inverter's modulation ``m_q(t)``, a gear ratio
        ``R_q(t)``), which then follows the signal instead of a function of time."""
        names = self.plant.symbols
        inputs = [names[s] for s in self.plant.inputs]
        varying = [k for k, p in self.plant.parameters.items() if p.time_varying]
        if plant_input not in inputs and plant_input not in varying:
            raise SignalError(f"the plant has no input or time-varying parameter "
                              f"{plant_input!r}", where=plant_input,
                              hint="inputs: " + ", ".join(inputs) +
                                   ("; time-varying parameters: " + ", ".join(varying)
                                    if varying else ""))
        if plant_input in self.driven or plant_input in self.driven_parameters:
            raise SignalError(f"plant input {plant_input!r} is driven twice", where=plant_input)
        if plant_input in inputs:
            self.driven[plant_input] = signal
        else:
            self.driven_parameters[plant_input] = signal
        return self

    # -- assembly ---------------------------------------------------------------------
    def to_spec(self) -> SystemSpec:
        from .compile import spec_from_model

        spec = spec_from_model(self.plant)
        self._params = {}
        state_sym = dict(zip(spec.state_names, spec.states))
        input_sym = dict(zip(spec.input_names, spec.inputs))
        out_expr = dict(zip(spec.output_names, spec.outputs))
        producers: dict[str, Block] = {}
        for b in self.blocks:
            for o in b.outputs:
                if o in producers or o in state_sym or o in out_expr or o in input_sym:
                    raise SignalError(f"signal {o!r} of block {b.name!r} is defined twice",
                                      where=b.name, hint="rename the block")
                producers[o] = b
        self._check_loops(spec, producers, state_sym, out_expr, input_sym)
        new_states: list[tuple[sp.Symbol, str, sp.Expr]] = []
        runtime_extra: list[tuple[str, sp.Symbol, float]] = []
        events: list[tuple[str, sp.Expr, int, dict, dict]] = []
        schedules: list[tuple[str, list, list]] = []
        base_w = len(spec.runtime_names)
        resolved: dict[str, sp.Expr] = {}
        sub_u = {input_sym[k]: None for k in self.driven}

        def signal(name: str, stack=()) -> sp.Expr:
            if name in resolved:
                return resolved[name]
            if name == "t":
                return TIME
            if name in producers:
                b = producers[name]
                self._expand(b, signal, new_states, runtime_extra, events, schedules, resolved,
                             base_w)
                return resolved[name]
            if name in state_sym:
                return state_sym[name]
            if name in out_expr:
                return plant_out(name)
            if name in input_sym:
                if name in self.driven:
                    return signal(self.driven[name])
                return input_sym[name]
            raise SignalError(f"unknown signal {name!r}", where=name,
                              hint="a block output, a plant state, output or input, or 't'")

        def plant_out(name):
            # only what the output feeds through: substituting every driven input would
            # recurse through controllers that measure this very output
            e = out_expr[name]
            sub = {input_sym[k]: signal(v) for k, v in self.driven.items()
                   if input_sym[k] in e.free_symbols}
            for k, v in self.driven_parameters.items():
                sym = spec.runtime_symbols[spec.time_varying[k][0]]
                if sym in e.free_symbols:
                    sub[sym] = signal(v)
            return e.xreplace(sub)

        for b in self.blocks:
            for o in b.outputs:
                signal(o)
        usub = {input_sym[k]: signal(v) for k, v in self.driven.items()}
        del sub_u
        usub.update(self._parameter_substitution(spec, signal, state_sym))
        rhs = [e.xreplace(usub) for e in spec.rhs]
        outs = [e.xreplace(usub) for e in spec.outputs]
        powers = {k: (kind, e.xreplace(usub)) for k, (kind, e) in spec.powers.items()}
        n0 = spec.n
        states = list(spec.states) + [s for s, _, _ in new_states]
        names = list(spec.state_names) + [nm for _, nm, _ in new_states]
        rhs += [d for _, _, d in new_states]
        L = sp.SparseMatrix(len(states), len(states),
                            {k: v.xreplace(usub) for k, v in sp.SparseMatrix(spec.L).todok().items()})
        for i in range(n0, len(states)):
            L[i, i] = 1
        ext = [s for s in spec.inputs if s not in usub]
        ext_names = [nm for nm, s in zip(spec.input_names, spec.inputs) if s not in usub]
        sig_names = [o for b in self.blocks for o in b.outputs]
        outs += [resolved[o] for o in sig_names]
        # driven plant inputs are reported under their own names
        drv = [k for k in spec.input_names if k in self.driven]
        outs += [usub[input_sym[k]] for k in drv]
        params = dict(spec.parameters)
        psyms = dict(spec.parameter_symbols)
        for k, v in self._params.items():
            params[k] = v
            psyms[k] = symbol_for(k)
        rt_names = list(spec.runtime_names) + [nm for nm, _, _ in runtime_extra]
        rt_syms = list(spec.runtime_symbols) + [s for _, s, _ in runtime_extra]
        rt_def = list(spec.runtime_defaults) + [v for _, _, v in runtime_extra]
        ev_exprs = {nm: e.xreplace(usub) for nm, e, _, _, _ in events}
        from .compile import DiscreteEvent, DiscreteSchedule, SystemSpec
        discrete_events = [DiscreteEvent(nm, k, int(d), when, set_)
                           for k, (nm, _, d, when, set_) in enumerate(events)]
        scheduled = [DiscreteSchedule(name, tuple(float(t) for t in times), tuple(sets))
                     for name, times, sets in schedules]
        return SystemSpec(
            name=self.name, states=states, state_names=names, inputs=ext, input_names=ext_names,
            L=L, rhs=rhs, output_names=list(spec.output_names) + sig_names + drv,
            outputs=outs, parameters=params, parameter_symbols=psyms,
            runtime_names=rt_names, runtime_symbols=rt_syms, runtime_defaults=rt_def,
            time_varying={k: v for k, v in spec.time_varying.items()
                          if k not in self.driven_parameters},
            powers=powers, energies={k: e.xreplace(usub) for k, e in spec.energies.items()},
            events=ev_exprs, block_states=dict(spec.block_states),
            discrete_events=discrete_events, schedules=scheduled,
            discrete_init={base_w + i: v for i, (_, _, v) in enumerate(runtime_extra)})

    def _parameter_substitution(self, spec, signal, state_sym) -> dict:
        """Run-time symbols of driven time-varying parameters → their signals (and their
        time derivatives, where the model needs them: those signals must not depend on a
        state, whose derivative the algebra does not have)."""
        out = {}
        states = set(state_sym.values())
        for name, sig in self.driven_parameters.items():
            iv, idd = spec.time_varying[name]
            expr = signal(sig)
            out[spec.runtime_symbols[iv]] = expr
            der = spec.runtime_symbols[idd]
            used = any(der in e.free_symbols for e in (*spec.rhs, *spec.outputs,
                                                       *[e for _, e in spec.powers.values()],
                                                       *sp.SparseMatrix(spec.L).values()))
            if used:
                if expr.free_symbols & states:
                    raise SignalError(
                        f"the model needs d/dt of {name!r}, but the signal {sig!r} driving it "
                        "depends on a state", where=name,
                        hint="drive it with a signal of time (a TimeTable), or use the "
                             "'state' reading of the time-varying coefficient")
                out[der] = sp.diff(expr, TIME)
        return out

    def _expand(self, b: Block, signal, new_states, runtime_extra, events, schedules,
                resolved, base_w) -> None:
        loop = self
        local_discrete: dict[str, int] = {}

        class Ctx(_Ctx):
            def state_symbol(self, local):
                return symbol_for(f"{b.name}.{local}")

            def state(self, local, derivative):
                new_states.append((symbol_for(f"{b.name}.{local}"), f"{b.name}.{local}",
                                   derivative))

            def discrete(self, local, initial):
                idx = base_w + len(runtime_extra)
                sym = sp.Symbol(f"_d{len(runtime_extra)}")
                runtime_extra.append((f"{b.name}.{local}", sym, float(initial)))
                local_discrete[local] = idx
                return sym

            def _idx(self, m):
                return {local_discrete[k]: float(v) for k, v in m.items()}

            def event(self, name, expr, direction, *, when, set):
                events.append((name, expr, direction, self._idx(when), self._idx(set)))

            def schedule(self, times, actions):
                schedules.append((b.name, list(times), [self._idx(a) for a in actions]))

        ctx = Ctx(loop, b)
        ins = [signal(i) for i in b.inputs]
        outs = b.equations(ins, ctx)
        for o, e in zip(b.outputs, outs):
            resolved[o] = e

    def _check_loops(self, spec, producers, state_sym, out_expr, input_sym) -> None:
        import networkx as nx

        G = nx.DiGraph()
        for b in self.blocks:
            if b.feedthrough:
                for i in b.inputs:
                    for o in b.outputs:
                        G.add_edge(i, o, via=b.name)
        for k, v in self.driven.items():
            G.add_edge(v, k, via=f"drive {k}")
        for oname, e in out_expr.items():
            for k in self.driven:
                if input_sym[k] in e.free_symbols:
                    G.add_edge(k, oname, via=f"plant feed-through {k} → {oname}")
        for k, v in self.driven_parameters.items():
            G.add_edge(v, k, via=f"drive {k}")
            sym = spec.runtime_symbols[spec.time_varying[k][0]]
            for oname, e in out_expr.items():
                if sym in e.free_symbols:
                    G.add_edge(k, oname, via=f"plant feed-through {k} → {oname}")
        try:
            cycle = nx.find_cycle(G)
        except nx.NetworkXNoCycle:
            return
        names = []
        for a, c in cycle:
            via = G.edges[a, c]["via"]
            names.append(via)
        raise AlgebraicLoopError(
            "algebraic loop through " + " → ".join(dict.fromkeys(names)),
            where=", ".join(dict.fromkeys(names)),
            hint="break it with a state (FirstOrderLag) or measure a plant state instead of "
                 "a feed-through output")

    def compile(self, **options: Any) -> CompiledModel:
        from .compile import compile_model
        return compile_model(self, **options)
