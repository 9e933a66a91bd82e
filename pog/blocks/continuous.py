"""Continuous signal blocks: constants, gains, sums, formulas, saturations, PI controllers
with anti-windup, first-order lags and rate limiters."""

from __future__ import annotations

from typing import Mapping, Sequence

import sympy as sp

from ..errors import SignalError
from ..names import check_name
from .base import Block, BlockContext, clip

__all__ = ["Constant", "Gain", "Sum", "Expression", "Saturation", "PI", "FirstOrderLag",
           "RateLimiter"]


class Constant(Block):
    """``y = value``."""

    def __init__(self, name: str, value: float):
        super().__init__(name, ())
        self.value = value

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        return [ctx.param("value", self.value)]


class Gain(Block):
    """``y = k u``."""

    def __init__(self, name: str, input: str, k: float | str):
        super().__init__(name, [input])
        self.k = k

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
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

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        return [sum(((1 if s == "+" else -1) * u for s, u in zip(self.signs, ins)),
                    sp.Integer(0))]


#: Parsed formulas of :class:`Expression`, by text and input names: a closed loop is built
#: again for every run of a study or comparison with the same formulas.
_FORMULAS: dict[tuple[str, tuple[str, ...]], tuple[dict[str, sp.Dummy], sp.Expr]] = {}


class Expression(Block):
    """``y = f(inputs)``: a formula of signals and parameters, written as text and parsed by
    the safe parser (never evaluated). ``inputs`` maps the names used in the formula to
    signal names (or is a list of signal names used as they are, if they are identifiers);
    other names in the formula must be parameters of the plant or of other blocks.

    The text's syntax is checked when the block is made (:func:`pog.expr.check_syntax`);
    it becomes sympy (:attr:`formula`, with the checks of its values such as ``1/0``) only
    when the loop's equations are needed: a closed loop found in the cache by its source
    key (:meth:`source_structure`: the normal form of the text) parses no formula.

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
        self.text = formula
        self._where = f"block {name!r} formula"
        self._syntax: tuple[str, frozenset[str]] | None = None
        self._parsed: tuple[dict[str, sp.Dummy], sp.Expr] | None = None
        if isinstance(formula, str):
            from ..expr import check_syntax
            self._syntax = check_syntax(formula, local=self.local, where=self._where)
        else:  # a number or a sympy expression: nothing to put off
            self._parse()

    def _parse(self) -> tuple[dict[str, sp.Dummy], sp.Expr]:
        if self._parsed is None:
            key = (self.text, tuple(self.local))
            if key not in _FORMULAS:
                from ..expr import parse_expression
                placeholders = {k: sp.Dummy(k) for k in self.local}
                parsed = parse_expression(self.text, symbols=placeholders, where=self._where)
                if len(_FORMULAS) >= 4096:
                    _FORMULAS.clear()
                _FORMULAS[key] = (placeholders, parsed)
            # blocks of one formula share its placeholders: each block substitutes its own
            # signals for them in :meth:`equations`, so they never meet in one expression
            self._parsed = _FORMULAS[key]
        return self._parsed

    @property
    def formula(self) -> sp.Expr:
        """The formula as sympy, its inputs as placeholders (parsed when first asked)."""
        return self._parse()[1]

    @property
    def _placeholders(self) -> dict[str, sp.Dummy]:
        return self._parse()[0]

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        placeholders, formula = self._parse()
        params = {s for s in formula.free_symbols if s not in placeholders.values()}
        for s in params:
            ctx.param(s.name, s.name.replace("__", "."))
        return [formula.xreplace({placeholders[k]: v for k, v in zip(self.local, ins)})]

    def source_structure(self, ins: list[sp.Expr], ctx: BlockContext) -> list:
        """The text's normal form and the formula's input names, which determine the
        parse; the parameters it names are checked to exist, as :meth:`equations` does
        (a name the algebra would cancel, ``x - x``, is asked for too: at worst no source
        key and the full build)."""
        if self._syntax is None:
            return self.equations(ins, ctx)
        normal, names = self._syntax
        for n in sorted(names):
            ctx.param(n.replace(".", "__"), n)
        return [("formula", normal, tuple(self.local))]


class Saturation(Block):
    """``y = min(max(u, lower), upper)`` (either bound may be ``None``)."""

    def __init__(self, name: str, input: str, lower: float | None = None,
                 upper: float | None = None):
        super().__init__(name, [input])
        if lower is not None and upper is not None and lower >= upper:
            raise SignalError(f"block {name!r}: lower {lower} must be below upper {upper}",
                              where=name)
        self.lower, self.upper = lower, upper

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        lo = None if self.lower is None else ctx.param("lower", self.lower)
        hi = None if self.upper is None else ctx.param("upper", self.upper)
        return [clip(ins[0], lo, hi)]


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

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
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
        u = clip(v, lo, hi)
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

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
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

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        y = ctx.state_symbol("y")
        r = ctx.param("rising", self.rising)
        f = ctx.param("falling", self.falling)
        tau = ctx.param("tau", self.tau)
        ctx.state("y", sp.Min(sp.Max((ins[0] - y) / tau, -f), r))
        return [y]

