"""The numeric problem: one frozen, validated description of a run.

A :class:`Problem` holds everything a solver needs and nothing it computes: the compiled
model, the time span ``(t0, t1)`` (s), the initial state ``x0``, the parameter vector ``p``,
the run-time vector ``w`` at ``t0`` (discrete values of control blocks at their initial
modes), the inputs ``u(t)``, the time-varying parameters ``f(t)`` (with ``df/dt``), the
user events, the output grid and the :class:`SolverOptions`. :meth:`Problem.build` is the one
validating constructor: :func:`pog.simulate`, :func:`pog.simulate_batch` and
:class:`pog.ModelCase` all go through it, so a bad option is refused before any work, with
its name and what would be valid.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..compile.inputfunc import compile_input_expressions
from ..compile.timefunc import compile_time_expressions
from ..errors import ModelError, ParameterError, SignalError
from ..limits import format_bytes, max_output_memory
from ..names import suggest
from .events import Scheduled, ZeroCrossing
from .registry import SOLVERS, methods

__all__ = ["Problem", "SolverOptions", "Signals", "METHODS", "OPTIONS", "initial_state",
           "output_grid", "discrete_start", "time_span", "check_options", "time_derivative",
           "check_physics", "output_memory", "check_output_memory"]

#: the built-in integration methods of :func:`pog.simulate` (:func:`methods` adds the
#: registered ones)
METHODS = ("auto", "rodas", "rodas5p", "Radau", "BDF", "LSODA", "RK45", "fixed-trapezoidal")


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """How to integrate: ``method`` (one of :data:`METHODS`), tolerances ``rtol``/``atol``
    of the variable-step methods, step ``dt`` (s) of the fixed-step rule, ``max_step`` and
    ``first_step`` (s), and the budgets: ``max_steps`` right-hand-side evaluations (or fixed
    steps), ``max_wall_time`` (s), ``max_events`` events in the run."""

    method: str = "auto"
    rtol: float = 1e-6
    atol: float = 1e-9
    dt: float | None = None
    max_step: float = math.inf
    first_step: float | None = None
    max_steps: int = 2_000_000
    max_wall_time: float | None = None
    max_events: int = 10_000

    def __post_init__(self) -> None:
        if self.method != "auto" and self.method not in SOLVERS:
            raise ModelError(f"unknown method {self.method!r}", where="method",
                             hint="use one of " + ", ".join(methods()))
        _positive("rtol", self.rtol)
        _positive("atol", self.atol, zero=True)
        _positive("max_step", self.max_step, infinite=True)
        for name in ("dt", "first_step", "max_wall_time"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name))
        for name in ("max_steps", "max_events"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ModelError(f"{name} must be a positive whole number, got {v!r}",
                                 where=name, hint=f"e.g. {name}=" +
                                 str(SolverOptions.__dataclass_fields__[name].default))
        if self.method == "fixed-trapezoidal" and self.dt is None:
            raise ModelError("method 'fixed-trapezoidal' needs a step dt > 0 (s)",
                             where="dt", hint="e.g. dt=1e-4")


def _positive(name: str, value: Any, *, zero: bool = False, infinite: bool = False) -> None:
    """Refuse a value that is not a real number > 0 (≥ 0 with ``zero``; +inf allowed with
    ``infinite``), naming the option."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{name} must be a number, got {value!r}", where=name) from None
    if math.isnan(v) or (math.isinf(v) and not (infinite and v > 0)) or v < 0 or \
            (v == 0 and not zero):
        bound = "≥ 0" if zero else "> 0"
        raise ModelError(f"{name} must be a finite number {bound}, got {value!r}",
                         where=name, hint=f"{name} {bound}" + (" (or inf)" if infinite else ""))


_SOLVER_OPTIONS = tuple(f.name for f in dataclasses.fields(SolverOptions))

#: the options of :meth:`Problem.build` besides the model, the span and ``x0``
OPTIONS = ("inputs", "params", "p", "events", "t_eval", "dt_out", "energy", "progress",
           *[f.name for f in dataclasses.fields(SolverOptions)])


def check_options(options: Mapping[str, Any], *, where: str = "simulate options",
                  allowed: Sequence[str] = OPTIONS) -> None:
    """Refuse an option name that :func:`pog.simulate` does not take, naming it and the
    closest valid ones (an error before any run, not one per study row)."""
    for k in options:
        if k not in allowed:
            raise ModelError(f"{where}: unknown option {k!r}", where=str(k),
                             hint=suggest(k, allowed, what="options"))


def time_span(t_span: Any) -> tuple[float, float]:
    """``(t0, t1)`` as floats with ``t0 < t1``, both finite (s); else a located error."""
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise ModelError(f"t_span must be (t0, t1), got {t_span!r}", where="t_span") from None
    if not (math.isfinite(t0) and math.isfinite(t1)) or t1 <= t0:
        raise ModelError(f"t_span must have t0 < t1, got {t_span!r}", where="t_span")
    return t0, t1


def discrete_start(compiled: Any, t0: float) -> np.ndarray:
    """The run-time vector ``w`` at ``t0``: the defaults, the blocks' initial discrete values,
    then every scheduled assignment at or before ``t0`` in time order (a run that starts
    inside a time table starts on the segment that holds at ``t0``)."""
    w0 = np.asarray(compiled.runtime_vector(), dtype=float).copy()
    for k, v in compiled.discrete_init.items():
        w0[k] = v
    past = sorted(((float(t), j, k, sets) for j, s in enumerate(compiled.schedules)
                   for k, (t, sets) in enumerate(zip(s.times, s.sets)) if float(t) <= t0),
                  key=lambda e: e[:3])
    for *_, sets in past:
        for k, v in sets.items():
            w0[k] = v
    return w0


def output_grid(t0: float, t1: float, t_eval: Any, dt_out: float | None,
                check: Callable[[int, str], None] | None = None) -> np.ndarray | None:
    """The output times (s): ``t_eval`` (finite, increasing, inside ``[t0, t1]``), or every
    ``dt_out`` from ``t0`` with ``t1`` last, or ``None`` (every solver step). ``check(k,
    option)`` is called with the number of samples before a grid of ``dt_out`` is made (so
    that ``dt_out = 1e-9`` over a day is refused, not allocated)."""
    if t_eval is not None:
        if dt_out is not None:
            raise ModelError("give either t_eval or dt_out, not both", where="t_eval")
        try:
            grid = np.asarray(t_eval, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ModelError("t_eval must be a sequence of times (s)", where="t_eval") from None
        if not np.isfinite(grid).all():
            raise ModelError("t_eval has values that are not finite", where="t_eval")
        if np.any(np.diff(grid) < 0):
            raise ModelError("t_eval must be increasing", where="t_eval")
        if check is not None:
            check(len(grid), "t_eval")
        return grid
    if dt_out is None:
        return None
    _positive("dt_out", dt_out)
    span = (t1 - t0) / float(dt_out)
    if check is not None:
        check(int(min(span, 2.0**62)) + 2, "dt_out")
    k = int(math.floor(span + 1e-9))
    grid = t0 + dt_out * np.arange(k + 1)
    if grid[-1] < t1 - 1e-12 * max(1, abs(t1)):
        grid = np.append(grid, t1)
    return grid


def output_memory(compiled: Any, samples: int, energy: bool = True) -> tuple[int, int]:
    """``(bytes, channels)``: the memory the samples of a run take, ``8 · samples ·
    channels`` bytes, counting each sample's states, power integrals and discrete values as
    the solver keeps them and the channels of the :class:`~pog.Result` made of them (states,
    inputs, outputs, run-time values, powers ``P_*``, work ``W_*``, energies ``E_*``)."""
    n, m = int(compiled.n), len(compiled.input_names)
    nw, npw = len(compiled.runtime_names), len(compiled.power_names)
    ny, ne = len(compiled.output_names), len(compiled.energy_names)
    channels = 2 * n + m + ny + 2 * nw + (3 if energy else 1) * npw + ne + 1
    return 8 * int(samples) * channels, channels


def check_output_memory(compiled: Any, samples: int, option: str, energy: bool = True) -> None:
    """Refuse a run whose samples would take more memory than ``$POG_MAX_OUTPUT_MEMORY``
    (default: half the available memory, :mod:`pog.limits`), with the estimate
    :func:`output_memory` and how to reduce it; ``option`` names what sets the count."""
    need, channels = output_memory(compiled, samples, energy)
    cap = max_output_memory()
    if need > cap:
        raise ModelError(f"the output would take about {format_bytes(need)} ({samples:.4g} "
                         f"samples × {channels} channels × 8 bytes), above the limit of "
                         f"{format_bytes(cap)}", where=option,
                         hint="use a coarser dt_out or fewer t_eval points, a shorter span, "
                              "energy=False or a model with fewer outputs; or raise the "
                              "limit with POG_MAX_OUTPUT_MEMORY (bytes, e.g. 16G)")


def initial_state(compiled: Any, x0: Any) -> np.ndarray:
    """The initial state vector of ``compiled`` from ``None`` (all 0), a mapping
    ``{state name: value}`` (the others 0) or an array of all ``n`` values."""
    n = compiled.n
    x = np.zeros(n)
    if x0 is None:
        return x
    if isinstance(x0, Mapping):
        index = {name: i for i, name in enumerate(compiled.state_names)}
        for k, v in x0.items():
            if k not in index:
                raise SignalError(f"x0 names an unknown state {k!r}", where=str(k),
                                  hint=suggest(k, index, what="states"))
            x[index[k]] = _finite(v, f"x0[{k!r}]")
        return x
    try:
        arr = np.asarray(x0, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SignalError("x0 must be a mapping {state: value} or an array of the states",
                          where="x0") from None
    if arr.shape != (n,):
        raise SignalError(f"x0 has {arr.size} values, the model has {n} states",
                          where="x0", hint="states: " + ", ".join(compiled.state_names))
    if not np.isfinite(arr).all():
        bad = [compiled.state_names[i] for i in np.flatnonzero(~np.isfinite(arr))]
        raise SignalError(f"x0 is not finite for {', '.join(bad)}", where=", ".join(bad))
    return arr.copy()


def _finite(value: Any, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SignalError(f"{where}: {value!r} is not a number", where=where) from None
    if not math.isfinite(v):
        raise SignalError(f"{where}: value {value!r} is not finite", where=where)
    return v


def _scalar_signal(value: Any, where: str) -> Callable[[float], float]:
    if callable(value):
        return value
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SignalError(f"{where}: {value!r} is neither a number nor a function of t",
                          where=where, hint="give a number, a function f(t), an expression "
                                            "of t (compiled in) or a pog.blocks.TimeTable"
                          ) from None
    if not math.isfinite(v):
        raise SignalError(f"{where}: value {value!r} is not finite", where=where)
    return lambda t: v


def time_derivative(f: Callable[[float], float], t: float) -> float:
    """``df/dt`` at ``t``: ``f.derivative(t)`` when ``f`` has one (a time table), else a
    central difference."""
    d = getattr(f, "derivative", None)
    if d is not None:
        return float(d(t))
    # central difference with the step that balances truncation and rounding (eps^(1/3))
    h = 6e-6 * max(1.0, abs(t))
    return (float(f(t + h)) - float(f(t - h))) / (2 * h)


@dataclasses.dataclass(frozen=True)
class Signals:
    """The signals of a run: inputs ``u(t)`` (in the order of ``input_names``) and the
    time-varying parameters ``f(t)`` as ``(index of f in w, index of df/dt in w, f)``.

    ``u_constant``: ``u`` does not depend on ``t`` (no Python call per step is needed);
    ``u_value`` its value then."""

    u_of: Callable[[float], np.ndarray]
    u_constant: bool
    time_varying: tuple[tuple[int, int, Callable[[float], float]], ...]

    @property
    def u_value(self) -> np.ndarray:
        return self.u_of(0.0)

    def w_of(self, w: np.ndarray, t: float) -> np.ndarray:
        """The run-time vector at ``t``: the discrete values ``w`` with each time-varying
        parameter and its derivative filled in (``w`` itself when there are none)."""
        if not self.time_varying:
            return w
        out = w.copy()
        for iv, idv, f in self.time_varying:
            out[iv] = f(t)
            out[idv] = time_derivative(f, t)
        return out


def _input_function(compiled: Any, inputs: Any) -> tuple[Callable[[float], np.ndarray], bool]:
    """``u(t)`` as one function, and whether it is constant."""
    names = list(compiled.input_names)
    m = len(names)
    if m == 0:
        zero = np.zeros(0)
        return (lambda t: zero), True
    if inputs is None:
        inputs = {}
    if callable(inputs) and not isinstance(inputs, Mapping):
        def u_all(t, f=inputs):
            return np.asarray(f(t), dtype=float).reshape(m)
        return u_all, False
    if not isinstance(inputs, Mapping):
        raise SignalError("inputs must be a mapping {input name: value or f(t)} or a "
                          "function of t returning all inputs", where="inputs")
    unknown = [k for k in inputs if k not in names]
    if unknown:
        raise SignalError(f"unknown input(s) {unknown}", where=", ".join(map(str, unknown)),
                          hint="inputs of this model: " + ", ".join(names))
    missing = [k for k in names if k not in inputs]
    if missing:
        raise SignalError(f"no value for input(s) {', '.join(missing)}",
                          where=", ".join(missing),
                          hint="give every input a number or a function of t (0 for none)")
    fns = [_scalar_signal(inputs[k], f"input {k!r}") for k in names]
    if all(not callable(inputs[k]) for k in names):
        const = np.array([f(0.0) for f in fns], dtype=float)
        return (lambda t: const), True

    def u_of(t):
        out = np.empty(m)
        for i, f in enumerate(fns):
            out[i] = f(t)
        return out
    return u_of, False


def _split_params(compiled: Any, params: Mapping[str, Any] | None):
    """Constant overrides, and the time-varying parameters as functions of t."""
    const, tv = {}, {}
    for k, v in dict(params or {}).items():
        if k in compiled.time_varying:
            tv[k] = _scalar_signal(v, f"time-varying parameter {k!r}")
        else:
            const[k] = v
    missing = [k for k in compiled.time_varying if k not in tv]
    if missing:
        raise ParameterError(f"no function of time for time-varying parameter(s) "
                             f"{', '.join(missing)}", where=", ".join(missing),
                             hint="pass params={name: f} with f an expression of t "
                                  "(compiled: fast), a function of t or a number")
    return const, tv


def _parameter_vector(compiled: Any, const: Mapping[str, Any], p: Any) -> np.ndarray:
    if p is None:
        return compiled.parameter_vector(const)
    arr = np.asarray(p, dtype=float)
    if arr.shape != (len(compiled.parameter_names),):
        raise ParameterError(f"parameter vector has shape {arr.shape}, expected "
                             f"({len(compiled.parameter_names)},)", where="p",
                             hint="use CompiledModel.parameter_vector(overrides)")
    if const:
        raise ParameterError("give either p or parameter overrides in params, not both",
                             where="p")
    if not np.isfinite(arr).all():
        bad = [compiled.parameter_names[i] for i in np.flatnonzero(~np.isfinite(arr))]
        raise ParameterError(f"parameter vector is not finite for {', '.join(bad)}",
                             where=", ".join(bad))
    return arr


def _check_events(events: Iterable[Any]) -> tuple[ZeroCrossing | Scheduled, ...]:
    out = tuple(events)
    for e in out:
        if not isinstance(e, (ZeroCrossing, Scheduled)):
            raise ModelError(f"events take pog.ZeroCrossing or pog.Scheduled, got {e!r}",
                             where="events")
    return out


@dataclasses.dataclass(frozen=True)
class Problem:
    """A validated run of a compiled model (see the module docstring); build it with
    :meth:`build`. ``w0`` is the run-time vector at ``t0`` before the time-varying
    parameters are filled in; ``grid`` the output times (None: every solver step)."""

    compiled: Any
    t0: float
    t1: float
    x0: np.ndarray
    p: np.ndarray
    w0: np.ndarray
    signals: Signals
    events: tuple[ZeroCrossing | Scheduled, ...]
    grid: np.ndarray | None
    energy: bool
    options: SolverOptions
    progress: bool | None = None

    @property
    def n(self) -> int:
        return int(self.compiled.n)

    @property
    def npw(self) -> int:
        """How many power integrals ``∫P dt`` run beside the states (0 without energy)."""
        return len(self.compiled.power_names) if self.energy else 0

    @classmethod
    def build(cls, compiled: Any, t_span: Any, x0: Any = None, *, inputs: Any = None,
              params: Mapping[str, Any] | None = None, p: Any = None,
              events: Iterable[Any] = (), t_eval: Any = None, dt_out: float | None = None,
              energy: bool = True, progress: bool | None = None,
              options: SolverOptions | None = None, **solver_options: Any) -> "Problem":
        """Validate everything of a run of ``compiled`` (a :class:`~pog.CompiledModel`)
        and freeze it. Options as in :func:`pog.simulate` (the solver's by name, or as one
        ``options``); an unknown option name, a non-positive tolerance, step or output
        interval, a non-finite value or a budget below one is refused here with a located
        :class:`~pog.errors.ModelError`."""
        if options is None:
            check_options(solver_options, allowed=_SOLVER_OPTIONS)
            options = SolverOptions(**solver_options)
        elif solver_options:
            raise ModelError("give the solver options either as options= or by name, not both",
                             where=", ".join(solver_options))
        t0, t1 = time_span(t_span)
        compiled, params = compile_time_expressions(compiled, params)
        compiled, inputs = compile_input_expressions(compiled, inputs)
        x = initial_state(compiled, x0)
        const, tv = _split_params(compiled, params)
        pv = _parameter_vector(compiled, const, p)
        u_of, u_const = _input_function(compiled, inputs)
        w0 = discrete_start(compiled, t0)
        signals = Signals(u_of, u_const, tuple((*compiled.time_varying[k], f)
                                               for k, f in tv.items()))
        if p is not None or const or tv:  # derive checked the model's own values
            check_physics(compiled, pv, signals.w_of(w0, t0), t0, signals.u_of(t0))
        grid = output_grid(t0, t1, t_eval, dt_out, check=lambda k, option:
                           check_output_memory(compiled, k, option, energy))
        if options.method == "fixed-trapezoidal":
            _check_fixed_step(t0, t1, options)
            # the fixed rule keeps every step before it samples the output grid
            assert options.dt is not None  # SolverOptions saw to it
            check_output_memory(compiled, int(round((t1 - t0) / options.dt)) + 1, "dt",
                                energy)
        return cls(compiled, t0, t1, _frozen(x), _frozen(pv), _frozen(w0), signals,
                   _check_events(events), None if grid is None else _frozen(grid),
                   bool(energy), options, progress)

    def replace(self, **changes: Any) -> "Problem":
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)


def check_physics(compiled: Any, p: np.ndarray, w: np.ndarray, t: float,
                  u: np.ndarray, samples: int = 16) -> None:
    """The checks ``derive`` makes of a model's values, for new values given at run time:
    every energy store's block of ``L(t)`` is symmetric positive definite (no zero or
    negative mass, inertia, inductance, capacitance or compliance), and every linear
    dissipative element dissipates, ``P = zᵀ R z ≥ 0``, probed at ``samples`` random states
    and inputs ``z``. Raises :class:`~pog.errors.ParameterError` naming the element."""
    L = compiled.L(t, p, w)
    if hasattr(L, "toarray"):
        L = L.tocsr()
    for name, (a, b) in compiled.block_states.items():
        block = L[a:b, a:b]
        block = np.asarray(block.toarray() if hasattr(block, "toarray") else block, dtype=float)
        sym = 0.5 * (block + block.T)
        finite = bool(np.isfinite(sym).all())
        smallest = float(np.linalg.eigvalsh(sym).min()) if finite and sym.size else 1.0
        if not finite or smallest <= 0.0:
            shown = np.array2string(block, precision=6, separator=", ")
            raise ParameterError(f"element {name!r}: its energy coefficient is "
                                 f"{shown} at t = {t:g} s, not positive", where=name,
                                 hint="masses, inertias, inductances, capacitances and "
                                      "compliances must be > 0; check the values given in "
                                      "params or p")
    quadratic = compiled.meta.get("quadratic_dissipation") or []
    which = [i for i, q in enumerate(quadratic) if q]
    if not which:
        return
    rng = np.random.default_rng(0)
    n, m = compiled.n, len(compiled.input_names)
    X = rng.standard_normal((n, samples))
    U = np.asarray(u, dtype=float).reshape(m, 1) + rng.standard_normal((m, samples))
    W = np.repeat(np.asarray(w, dtype=float).reshape(-1, 1), samples, axis=1)
    with np.errstate(all="ignore"):
        P = np.broadcast_to(compiled.powers(np.full(samples, t), X, U, p, W),
                            (len(compiled.power_names), samples))
    for i in which:
        worst = float(np.min(P[i]))
        if worst < -1e-9 * max(1.0, float(np.max(np.abs(P[i])))):
            name = compiled.power_names[i][2:]
            raise ParameterError(f"element {name!r} is not dissipative with these values: "
                                 f"its power is {worst:.6g} W at a state", where=name,
                                 hint="a damping, resistance or friction coefficient must be "
                                      "≥ 0, a negative one is a source in disguise; check "
                                      "the values given in params or p")


def _check_fixed_step(t0: float, t1: float, options: SolverOptions) -> None:
    assert options.dt is not None  # SolverOptions saw to it
    dt = float(options.dt)
    nsteps = int(round((t1 - t0) / dt))
    if nsteps < 1 or abs(t0 + nsteps * dt - t1) > 1e-9 * max(1.0, abs(t1)):
        raise ModelError(f"the span {t1 - t0:g} s is not a whole number of steps dt = {dt:g} s",
                         where="dt", hint="choose dt dividing t1 - t0")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
