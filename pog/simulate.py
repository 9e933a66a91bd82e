"""Hybrid simulation of compiled POG models, with named results and an energy balance.

:func:`simulate` integrates ``L(t) ẋ = A x + B u + n`` from a :class:`~pog.compile.CompiledModel`
(or a model, compiled on the fly) with

* ``"rodas"``: Rodas4, an adaptive L-stable, stiffly accurate Rosenbrock method of order 4
  (embedded order 3, Hairer & Wanner) with the exact Jacobian, compiled: the whole loop
  (stages, band LU of ``L/(hγ) − ∂r/∂x`` in a fill-reducing order, step-size control, dense
  output, event location) runs in the generated C library. The default (``"auto"``) for
  models compiled with the C backend; with the numpy backend ``"auto"`` and ``"rodas"`` run
  ``"Radau"``;
* ``"Radau"``, ``"BDF"``, ``"LSODA"``: stiff implicit solvers of :mod:`scipy.integrate`
  with the exact Jacobian ``L⁻¹ ∂r/∂x`` (sparse for large models);
* ``"RK45"``: explicit, for non-stiff (reduced) models;
* ``"fixed-trapezoidal"``: the implicit trapezoidal rule with a fixed step ``dt``,
  ``L (x₁ − x₀) = dt/2 (r(t₀, x₀) + r(t₁, x₁))``, solved by Newton's method with the exact
  Jacobian; the same steps every run (real-time / hardware-in-the-loop use). With the C
  backend the whole loop runs compiled.

Events: zero crossings (:class:`ZeroCrossing`, located by the solver's root finding on its
dense output) and scheduled times (:class:`Scheduled`), each with an optional state reset.
Energy accounting integrates the power of every source and dissipative element as extra
quadrature states, so that every run reports ``∫P_in dt (+ ∫P_exch dt) = ΔE + ∫P_diss dt``
and its closure error (:class:`EnergyBalance`).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import sys
import time as _time
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .errors import (ModelError, ParameterError, SignalError, SimulationInterruptedError,
                     SolverError)

__all__ = ["simulate", "Result", "EnergyBalance", "ZeroCrossing", "Scheduled", "EventRecord",
           "METHODS"]

METHODS = ("auto", "rodas", "Radau", "BDF", "LSODA", "RK45", "fixed-trapezoidal")

#: Above this cost of one band LU (floating-point operations) ``method="auto"`` prefers
#: scipy's sparse Radau to the compiled Rosenbrock method (a wide band is dense work).
_RODAS_MAX_FLOPS = 2e7


# ----------------------------------------------------------------------------------------
# Events
# ----------------------------------------------------------------------------------------

class _Named:
    """Read-only view of a state vector by display name (``x["J.omega"]``)."""

    __slots__ = ("_v", "_idx")

    def __init__(self, values, index: Mapping[str, int]):
        self._v = values
        self._idx = index

    def __getitem__(self, name: str) -> float:
        try:
            return self._v[self._idx[name]]
        except KeyError:
            raise SignalError(f"no state {name!r}", where=name,
                              hint="states: " + ", ".join(self._idx)) from None

    def __contains__(self, name):
        return name in self._idx

    def keys(self):
        return self._idx.keys()

    def as_dict(self) -> dict[str, float]:
        v = np.asarray(self._v, dtype=float).tolist()
        return {k: v[i] for k, i in self._idx.items()}


@dataclasses.dataclass
class ZeroCrossing:
    """An event at the zeros of ``function(t, x)`` (``x`` readable by state name), or of an
    expression text in the state names (``"C.v_C - 0.5"``).

    ``direction``: +1 rising only, −1 falling only, 0 both. ``reset(t, x)`` may return a
    ``{state: value}`` dict applied after the event. ``terminal``: stop the run at the
    first such event (without a reset). Event times are located to the solver's tolerance.
    """

    name: str
    function: Callable[[float, Any], float] | str
    direction: int = 0
    reset: Callable[[float, Any], Mapping[str, float] | None] | None = None
    terminal: bool = False


@dataclasses.dataclass
class Scheduled:
    """Events at given times (s), each with an optional ``reset(t, x) -> {state: value}``."""

    name: str
    times: Sequence[float]
    reset: Callable[[float, Any], Mapping[str, float] | None] | None = None


@dataclasses.dataclass(frozen=True)
class EventRecord:
    """An event that happened: its name, time (s) and the states just before it."""

    name: str
    time: float
    states: Mapping[str, float]


# ----------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class EnergyBalance:
    """``∫P_in dt + ∫P_exch dt = ΔE + ∫P_diss dt`` over a run (J), with its closure error.

    ``supplied`` (by the sources), ``dissipated`` and ``exchanged`` (taken in through
    time-varying energy coefficients ``L(t)``, :meth:`pog.Model.power_balance`) are per
    element (J); ``stored_change`` is ``E(t_end) − E(t_0)`` per store (J). ``error`` is
    ``Σ supplied + Σ exchanged − ΔE − Σ dissipated`` and ``relative_error`` divides it by
    the largest of the terms.
    """

    supplied: Mapping[str, float]
    dissipated: Mapping[str, float]
    exchanged: Mapping[str, float]
    stored_change: Mapping[str, float]
    error: float
    relative_error: float

    def __str__(self) -> str:
        rows = [f"  supplied   {k:>20s}: {v: .9g} J" for k, v in self.supplied.items()]
        rows += [f"  dissipated {k:>20s}: {v: .9g} J" for k, v in self.dissipated.items()]
        rows += [f"  exchanged  {k:>20s}: {v: .9g} J" for k, v in self.exchanged.items()]
        rows += [f"  ΔE         {k:>20s}: {v: .9g} J" for k, v in self.stored_change.items()]
        rows.append(f"  closure error: {self.error:.3g} J (relative {self.relative_error:.3g})")
        return "energy balance\n" + "\n".join(rows)


class Result:
    """Named channels of a run, all sampled at :attr:`t` (s).

    Channels: states by display name, inputs, outputs, the power of every source and
    dissipative element (``P_<element>``, W), its running integral (``W_<element>``, J),
    the stored energy of every store (``E_<store>``, J) and ``E_total``. ``result[name]``
    gives one channel; :attr:`energy_balance` the balance of the whole run.
    """

    def __init__(self, t: np.ndarray, channels: dict[str, np.ndarray], *, units=None,
                 energy_balance: EnergyBalance | None = None,
                 events: Sequence[EventRecord] = (), stats: Mapping[str, Any] | None = None,
                 state_names: Sequence[str] = ()):
        self.t = t
        self.channels = channels
        self.energy_balance = energy_balance
        self.events = list(events)
        self.stats = dict(stats or {})
        self.state_names = list(state_names)

    @property
    def names(self) -> list[str]:
        return list(self.channels)

    @property
    def x(self) -> np.ndarray:
        """The states as an ``(n, N)`` array."""
        return np.array([self.channels[k] for k in self.state_names])

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        try:
            return self.channels[name]
        except KeyError:
            import difflib
            near = difflib.get_close_matches(name, self.names, n=3)
            raise SignalError(f"no channel {name!r} in the result", where=name,
                              hint=("did you mean " + " or ".join(near) + "?") if near
                              else "channels: " + ", ".join(self.names[:20])) from None

    def __contains__(self, name: str) -> bool:
        return name in self.channels or name == "t"

    def __repr__(self) -> str:
        return (f"Result({len(self.t)} samples, t = {self.t[0]:g}…{self.t[-1]:g} s, "
                f"{len(self.channels)} channels)")

    @staticmethod
    def _target(path, overwrite: bool) -> pathlib.Path:
        p = pathlib.Path(path)
        if p.exists() and not overwrite:
            raise ModelError(f"file {str(p)!r} exists already", where=str(p),
                             hint="pass overwrite=True to replace it, or choose another name")
        return p

    def to_csv(self, path, *, overwrite: bool = False, channels: Sequence[str] | None = None) -> pathlib.Path:
        """Write ``t`` and the channels as CSV (header line of names); never replaces an
        existing file unless ``overwrite``."""
        p = self._target(path, overwrite)
        names = list(channels or self.names)
        data = np.column_stack([self.t] + [self[k] for k in names])
        np.savetxt(p, data, delimiter=",", header=",".join(["t"] + names), comments="",
                   fmt="%.17g")
        return p

    def to_npz(self, path, *, overwrite: bool = False) -> pathlib.Path:
        """Write ``t`` and every channel to a NumPy ``.npz`` archive (names as keys)."""
        p = self._target(path, overwrite)
        if p.suffix != ".npz":
            raise ModelError(f"{str(p)!r}: an npz archive needs the suffix .npz",
                             where=str(p), hint="e.g. run.npz")
        with open(p, "wb") as f:
            np.savez(f, t=self.t, **self.channels)
        return p

    def to_pandas(self):
        """The channels as a ``pandas.DataFrame`` indexed by ``t`` (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ModelError("to_pandas needs pandas", hint="pip install pandas, or use "
                                                            "to_csv / to_npz") from None
        return pd.DataFrame(self.channels, index=pd.Index(self.t, name="t"))


# ----------------------------------------------------------------------------------------
# Inputs and time-varying parameters
# ----------------------------------------------------------------------------------------

def _scalar_signal(value: Any, where: str) -> Callable[[float], float]:
    if callable(value):
        return value
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SignalError(f"{where}: {value!r} is neither a number nor a function of t",
                          where=where, hint="give a number, a function f(t) or a "
                                            "pog.blocks.TimeTable") from None
    if not math.isfinite(v):
        raise SignalError(f"{where}: value {value!r} is not finite", where=where)
    return lambda t, v=v: v


def _input_function(cm, inputs) -> tuple[Callable[[float], np.ndarray], bool]:
    """``u(t)`` as one function, and whether it is constant."""
    m = len(cm.input_names)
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
    unknown = [k for k in inputs if k not in cm.input_names]
    if unknown:
        raise SignalError(f"unknown input(s) {unknown}", where=", ".join(unknown),
                          hint="inputs of this model: " + ", ".join(cm.input_names))
    missing = [k for k in cm.input_names if k not in inputs]
    if missing:
        raise SignalError(f"no value for input(s) {', '.join(missing)}",
                          where=", ".join(missing),
                          hint="give every input a number or a function of t (0 for none)")
    fns = [_scalar_signal(inputs[k], f"input {k!r}") for k in cm.input_names]
    if all(not callable(inputs[k]) for k in cm.input_names):
        const = np.array([f(0.0) for f in fns], dtype=float)
        return (lambda t: const), True
    buf = np.empty(m)

    def u_of(t):
        out = np.empty(m)
        for i, f in enumerate(fns):
            out[i] = f(t)
        return out
    del buf
    return u_of, False


def _derivative(f, t: float) -> float:
    d = getattr(f, "derivative", None)
    if d is not None:
        return float(d(t))
    # central difference with the step that balances truncation and rounding (eps^(1/3))
    h = 6e-6 * max(1.0, abs(t))
    return (float(f(t + h)) - float(f(t - h))) / (2 * h)


def _split_params(cm, params: Mapping[str, Any] | None):
    """Constant overrides, and the time-varying parameters as functions of t."""
    params = dict(params or {})
    const, tv = {}, {}
    for k, v in params.items():
        if k in cm.time_varying:
            tv[k] = _scalar_signal(v, f"time-varying parameter {k!r}")
        else:
            const[k] = v
    missing = [k for k in cm.time_varying if k not in tv]
    if missing:
        raise ParameterError(f"no function of time for time-varying parameter(s) "
                             f"{', '.join(missing)}", where=", ".join(missing),
                             hint="pass params={name: f} with f a function of t "
                                  "(or a number)")
    return const, tv


# ----------------------------------------------------------------------------------------
# The run
# ----------------------------------------------------------------------------------------

class _Budget(Exception):
    pass


class _Progress:
    """A tqdm bar, shown only if tqdm is installed, stderr is a terminal and the run has
    lasted more than ``after`` seconds."""

    def __init__(self, t0: float, t1: float, enabled: bool | None, after: float = 3.0):
        self.t0, self.t1 = t0, t1
        self.start = _time.perf_counter()
        self.after = after
        self.bar = None
        if enabled is None:
            enabled = sys.stderr.isatty()
        self.enabled = enabled
        if enabled:
            try:
                import tqdm  # noqa: F401
            except ImportError:
                self.enabled = False

    def update(self, t: float) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            if _time.perf_counter() - self.start < self.after:
                return
            from tqdm import tqdm
            self.bar = tqdm(total=self.t1 - self.t0, unit="s(sim)", leave=False,
                            file=sys.stderr)
        self.bar.n = min(t - self.t0, self.t1 - self.t0)
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def simulate(model, t_span: tuple[float, float], x0=None, *, inputs=None,
             params: Mapping[str, Any] | None = None, method: str = "auto",
             rtol: float = 1e-6, atol: float = 1e-9, dt: float | None = None,
             max_step: float = np.inf, first_step: float | None = None,
             events: Iterable[ZeroCrossing | Scheduled] = (), t_eval=None,
             dt_out: float | None = None, energy: bool = True,
             max_steps: int = 2_000_000, max_wall_time: float | None = None,
             progress: bool | None = None, backend: str = "auto",
             cache_dir=None, p: np.ndarray | None = None,
             max_events: int = 10_000) -> Result:
    """Simulate ``model`` over ``t_span = (t0, t1)`` (s) from ``x0``.

    ``model``: a :class:`~pog.compile.CompiledModel`, a :class:`pog.Model` or a closed loop
    (compiled here, with ``backend``/``cache_dir``). ``x0``: ``{state name: value}``
    (others start at 0) or an array. ``inputs``: ``{input name: number | f(t)}`` (every
    input needs one) or one function of ``t`` returning all inputs. ``params``: overrides
    of the parameter values by name, and functions of ``t`` for time-varying parameters;
    ``p`` a ready parameter vector (:meth:`~pog.compile.CompiledModel.parameter_vector`).

    ``method``: one of :data:`METHODS` (``"auto"``: the compiled ``"rodas"`` when the C
    backend is loaded and the model's band is narrow enough, else ``"Radau"``);
    ``rtol``/``atol`` for the variable-step ones, ``dt``
    (s) for ``"fixed-trapezoidal"``. Output at ``t_eval``, or every ``dt_out`` seconds,
    else at every solver step (every ``dt`` for the fixed step). ``events``:
    :class:`ZeroCrossing` and :class:`Scheduled`. ``energy``: integrate the powers and
    report :attr:`Result.energy_balance`. The run stops with a
    :class:`~pog.errors.SolverError` (time, offending states, hint) when the solver
    fails or after ``max_steps`` right-hand-side evaluations or ``max_wall_time`` seconds,
    when a state, input or derivative is not finite (NaN/inf: the message names them), and
    at an event storm (more than ``max_events`` events, or more than 100 within 1e-9 s:
    a chattering switch). Ctrl-C (:class:`KeyboardInterrupt`) stops the run with a
    :class:`~pog.errors.SimulationInterruptedError` whose ``partial`` is the
    :class:`Result` computed so far (``partial.stats["interrupted"]`` is True).
    """
    from .compile import CompiledModel, compile_model

    if method not in METHODS:
        raise ModelError(f"unknown method {method!r}", where="method",
                         hint="use one of " + ", ".join(METHODS))
    cm = model if isinstance(model, CompiledModel) else compile_model(
        model, backend=backend, cache_dir=cache_dir)
    t0, t1 = _time_span(t_span)
    sindex = {name: i for i, name in enumerate(cm.state_names)}
    x_init = _initial_state(cm, x0, sindex)
    const, tvf = _split_params(cm, params)
    if p is None:
        p = cm.parameter_vector(const)
    else:
        p = np.asarray(p, dtype=float)
        if p.shape != (len(cm.parameter_names),):
            raise ParameterError(f"parameter vector has shape {p.shape}, expected "
                                 f"({len(cm.parameter_names)},)", where="p",
                                 hint="use CompiledModel.parameter_vector(overrides)")
        if const:
            raise ParameterError("give either p or parameter overrides in params, not both",
                                 where="p")
    u_of, u_const = _input_function(cm, inputs)
    w_static = cm.runtime_vector()
    tv_items = [(cm.time_varying[k], f) for k, f in tvf.items()]
    w_state = {"w": w_static.copy()}  # discrete variables change at events

    if tv_items:
        def w_of(t):
            w = w_state["w"].copy()
            for (iv, idv), f in tv_items:
                w[iv] = f(t)
                w[idv] = _derivative(f, t)
            return w
    else:
        def w_of(t):
            return w_state["w"]

    user_events = list(events)
    for e in user_events:
        if not isinstance(e, (ZeroCrossing, Scheduled)):
            raise ModelError(f"events take pog.simulate.ZeroCrossing or Scheduled, got {e!r}",
                             where="events")
    internal = list(cm.discrete_events)
    internal_sched = list(cm.schedules)
    for k, v in cm.discrete_init.items():
        w_state["w"][k] = v

    npw = len(cm.power_names) if energy else 0
    requested = method
    if method in ("auto", "rodas"):
        method = _choose_rodas(cm, internal, method)
    progress_bar = _Progress(t0, t1, progress)
    wall0 = _time.perf_counter()
    try:
        if method == "fixed-trapezoidal":
            if dt is None or not (dt > 0):
                raise ModelError("method 'fixed-trapezoidal' needs a step dt > 0 (s)",
                                 where="dt", hint="e.g. dt=1e-4")
            T, X, Q, records, stats = _run_fixed(cm, t0, t1, dt, x_init, u_of, u_const, w_of,
                                                 w_state, p, npw, user_events, internal,
                                                 internal_sched, sindex, max_steps,
                                                 max_wall_time, progress_bar, bool(tv_items),
                                                 max_events=max_events)
        elif method == "rodas":
            T, X, Q, records, stats = _run_rodas(cm, t0, t1, x_init, u_of, u_const, w_of,
                                                 w_state, p, npw, rtol, atol, max_step,
                                                 first_step, user_events, internal,
                                                 internal_sched, sindex, t_eval, dt_out,
                                                 max_steps, max_wall_time, progress_bar,
                                                 bool(tv_items), max_events=max_events)
        else:
            T, X, Q, records, stats = _run_variable(cm, method, t0, t1, x_init, u_of, w_of,
                                                    w_state, p, npw, rtol, atol, max_step,
                                                    first_step, user_events, internal,
                                                    internal_sched, sindex, t_eval, dt_out,
                                                    max_steps, max_wall_time, progress_bar,
                                                    max_events=max_events)
    except _Interrupted as stopped:
        T, X, Q, records, stats = stopped.parts
        stats.update(interrupted=True, method=method, backend=cm.backend,
                     wall_time=_time.perf_counter() - wall0)
        t_stop = float(T[-1]) if len(T) else t0
        try:
            partial = _make_result(cm, T, X, Q, u_of, w_of, w_state, p, npw, records, stats,
                                   energy, u_const=u_const, w_static=not tv_items)
        except Exception:  # noqa: BLE001 - keep the interruption, even without samples
            partial = None
        raise SimulationInterruptedError(
            f"simulation interrupted (Ctrl-C) after {len(T)} samples of ({t0:g}, {t1:g}) s",
            time=t_stop, partial=partial,
            hint="the samples computed up to there are in the error's .partial "
                 "(stats['interrupted'] is True); run again to get the whole span") from None
    finally:
        progress_bar.close()
    stats["wall_time"] = _time.perf_counter() - wall0
    stats["method"] = method
    if requested != method:
        stats["requested_method"] = requested
    stats["backend"] = cm.backend
    if method == "fixed-trapezoidal" and (t_eval is not None or dt_out is not None):
        T_old = T
        T, X, Q = _resample(T, X, Q, t_eval, dt_out, t0, t1)
        if w_state.get("history") is not None:
            idx = np.clip(np.searchsorted(T_old, T, side="right") - 1, 0, len(T_old) - 1)
            w_state["history"] = w_state["history"][:, idx]
    return _make_result(cm, T, X, Q, u_of, w_of, w_state, p, npw, records, stats, energy,
                        u_const=u_const, w_static=not tv_items)


def _time_span(t_span) -> tuple[float, float]:
    """``(t0, t1)`` as floats with ``t0 < t1``, both finite (s); else a located error."""
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise ModelError(f"t_span must be (t0, t1), got {t_span!r}", where="t_span") from None
    if not (math.isfinite(t0) and math.isfinite(t1)) or t1 <= t0:
        raise ModelError(f"t_span must have t0 < t1, got {t_span!r}", where="t_span")
    return t0, t1


def _output_grid(t0: float, t1: float, t_eval, dt_out) -> np.ndarray | None:
    """The output times: ``t_eval``, or every ``dt_out`` from ``t0`` with ``t1`` last, or
    ``None`` (every solver step)."""
    if t_eval is not None:
        return np.asarray(t_eval, dtype=float)
    if dt_out is None:
        return None
    k = int(math.floor((t1 - t0) / dt_out + 1e-9))
    grid = t0 + dt_out * np.arange(k + 1)
    if grid[-1] < t1 - 1e-12 * max(1, abs(t1)):
        grid = np.append(grid, t1)
    return grid


def _schedule(user_events, internal_sched, t0: float, t1: float) -> list[tuple[float, int, Any]]:
    """Scheduled times inside ``(t0, t1)``, sorted: ``(t, 0, user Scheduled event)`` before
    ``(t, 1, internal action of a block)`` at the same time."""
    sched: list[tuple[float, int, Any]] = []
    for e in user_events:
        if isinstance(e, Scheduled):
            for tt in e.times:
                if t0 < float(tt) < t1:
                    sched.append((float(tt), 0, e))
    for sc in internal_sched:
        for tt, act in zip(sc.times, sc.sets):
            act = (sc.name, act)
            if t0 < float(tt) < t1:
                sched.append((float(tt), 1, act))
    sched.sort(key=lambda a: (a[0], a[1]))
    return sched


def _initial_state(cm, x0, sindex) -> np.ndarray:
    n = cm.n
    x = np.zeros(n)
    if x0 is None:
        return x
    if isinstance(x0, Mapping):
        for k, v in x0.items():
            if k not in sindex:
                import difflib
                near = difflib.get_close_matches(str(k), list(sindex), n=3)
                raise SignalError(f"x0 names an unknown state {k!r}", where=str(k),
                                  hint=("did you mean " + " or ".join(near) + "?") if near
                                  else "states: " + ", ".join(sindex))
            x[sindex[k]] = float(v)
        return x
    arr = np.asarray(x0, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise SignalError(f"x0 has {arr.size} values, the model has {n} states",
                          where="x0", hint="states: " + ", ".join(cm.state_names))
    return arr.copy()


def _event_function(e: ZeroCrossing, cm, sindex):
    f = e.function
    if isinstance(f, str):
        import sympy as sp

        from .expr import parse_expression
        from .graph import symbol_for
        syms = {name: symbol_for(name) for name in cm.state_names}
        expr = parse_expression(f, symbols=syms, allow_unknown=False,
                                where=f"event {e.name!r}")
        order = [symbol_for(name) for name in cm.state_names]
        fn = sp.lambdify([sp.Symbol("t"), order], expr, modules="math")
        return lambda t, x: fn(t, x)
    if not callable(f):
        raise ModelError(f"event {e.name!r}: function must be callable or an expression text",
                         where=e.name)
    return lambda t, x: f(t, _Named(x, sindex))


def _apply_reset(reset, t, x, sindex, name):
    if reset is None:
        return x
    out = reset(t, _Named(x.copy(), sindex))
    if out is None:
        return x
    x = x.copy()
    if isinstance(out, Mapping):
        for k, v in out.items():
            if k not in sindex:
                raise SignalError(f"event {name!r}: reset names an unknown state {k!r}",
                                  where=name, hint="states: " + ", ".join(sindex))
            x[sindex[k]] = float(v)
        return x
    arr = np.asarray(out, dtype=float).reshape(-1)
    if arr.shape != x.shape:
        raise SignalError(f"event {name!r}: reset returned {arr.size} values for {x.size} "
                          "states", where=name)
    return arr


def _apply_internal(act, w_state) -> None:
    """Assign the discrete values of a block event (a :class:`DiscreteEvent`) or of a
    scheduled action (``(name, {index: value})``)."""
    values = act.set if hasattr(act, "set") else act[1]
    for k, v in values.items():
        w_state["w"][k] = v


def _offending(cm, t, x, u, p, w) -> dict[str, float]:
    """States that are not finite or change fastest relative to their size."""
    out = {}
    bad = [i for i in range(cm.n) if not np.isfinite(x[i])]
    if bad:
        return {cm.state_names[i]: float(x[i]) for i in bad}
    try:
        d = np.asarray(cm.rhs(t, x, u, p, w))
    except Exception:  # noqa: BLE001 - diagnosis only, the solver error is raised anyway
        return {cm.state_names[i]: float(x[i]) for i in range(min(cm.n, 4))}
    score = np.abs(d) / (np.abs(x) + 1e-3 * (np.abs(x).max() + 1e-12))
    score[~np.isfinite(score)] = np.inf
    for i in np.argsort(-score)[:4]:
        out[cm.state_names[i]] = float(x[i])
    return out


#: an event storm: more than this many events within ``_STORM_WINDOW`` seconds (scaled by
#: ``max(1, |t|)``, the resolution of time there) is a chattering switch, not physics
_STORM_COUNT = 100
_STORM_WINDOW = 1e-9


def _check_storm(records, max_events, cm, t, x, u_of, p, w_of) -> None:
    """Stop an event storm: more than ``max_events`` events in the run, or more than
    ``_STORM_COUNT`` within ``_STORM_WINDOW`` s of simulated time."""
    count = len(records)
    if count <= _STORM_COUNT and count <= max_events:
        return
    recent = [r.name for r in records[-(_STORM_COUNT + 1):]]
    name = max(set(recent), key=recent.count)
    span = records[-1].time - records[-(_STORM_COUNT + 1)].time if count > _STORM_COUNT \
        else math.inf
    if count > max_events:
        what = f"event storm: more than {max_events} events (mostly {name!r})"
    elif span <= _STORM_WINDOW * max(1.0, abs(t)):
        what = f"event storm: {_STORM_COUNT + 1} events of {name!r} within {span:.3g} s"
    else:
        return
    raise SolverError(what, time=t, states=_offending(cm, t, x, u_of(t), p, w_of(t)),
                      hint=f"event {name!r} chatters: a switch toggling back and forth "
                           "wants hysteresis (or a deadband) in its switching condition; "
                           "raise max_events only if so many events are genuine")


def _nonfinite(cm, t, x, u_of, p, w_of) -> SolverError | None:
    """A :class:`SolverError` naming what is not finite at ``(t, x)`` (states, inputs,
    run-time values, derivatives), or None when everything is."""
    t = float(t)
    x = np.asarray(x, dtype=float)
    parts, states = [], {}
    bad_x = [i for i in range(cm.n) if not np.isfinite(x[i])]
    if bad_x:
        parts.append("state " + ", ".join(cm.state_names[i] for i in bad_x))
        states = {cm.state_names[i]: float(x[i]) for i in bad_x}
    try:
        u = np.asarray(u_of(t), dtype=float).reshape(-1)
        w = np.asarray(w_of(t), dtype=float).reshape(-1)
    except Exception:  # noqa: BLE001 - diagnosis only
        return None
    bad_u = [cm.input_names[i] for i in range(min(len(u), len(cm.input_names)))
             if not np.isfinite(u[i])]
    if bad_u:
        parts.append("input " + ", ".join(bad_u))
    bad_w = [cm.runtime_names[i] for i in range(min(len(w), len(cm.runtime_names)))
             if not np.isfinite(w[i])]
    if bad_w:
        parts.append("time-varying value " + ", ".join(bad_w))
    if not bad_x:
        try:
            with np.errstate(all="ignore"):
                d = np.asarray(cm.rhs(t, x, u, p, w), dtype=float).reshape(-1)
        except Exception:  # noqa: BLE001 - diagnosis only
            d = np.zeros(cm.n)
        bad_d = [i for i in range(min(cm.n, len(d))) if not np.isfinite(d[i])]
        if bad_d:
            parts.append("derivative of " + ", ".join(cm.state_names[i] for i in bad_d))
            states = {cm.state_names[i]: float(x[i]) for i in bad_d}
    if not parts:
        return None
    return SolverError("non-finite values (NaN or inf): " + "; ".join(parts), time=t,
                       states=states,
                       hint="an input or time-varying parameter function returns NaN/inf, "
                            "a parameter value is invalid (zero mass, negative root, division "
                            "by zero), or the solution blows up (check signs and values)")


class _Interrupted(Exception):
    """KeyboardInterrupt inside a runner, with what it computed: ``parts`` is the runner's
    usual ``(T, X, Q, records, stats)``."""

    def __init__(self, parts):
        super().__init__("interrupted")
        self.parts = parts


def _scipy_method(name: str, log: list):
    """The scipy solver class ``name``, recording each accepted step ``(t, y)`` in ``log``
    (so that an interrupted segment keeps what it computed)."""
    import scipy.integrate as si

    base = getattr(si, name)

    class Recording(base):
        def step(self):
            msg = super().step()
            if self.status != "failed":
                log.append((float(self.t), np.array(self.y, dtype=float)))
            return msg

    Recording.__name__ = name
    return Recording


_BLAS_CONTROL: list = []


def _blas_thread_control():
    """``(get, set)`` of the number of OpenBLAS threads of the loaded numpy/scipy, or None.

    Why: scipy's Radau multiplies an ``(n, 3)`` real array by a complex vector each Newton
    iteration; OpenBLAS runs that ``zgemv`` on all its threads, and on a loaded 2-core machine
    the thread hand-off costs ~8 ms per product at n = 2000 against 10 µs on one thread —
    that, not the linear algebra, made large sparse models cost super-linearly."""
    if _BLAS_CONTROL:
        return _BLAS_CONTROL[0]
    found = None
    try:
        import ctypes
        with open("/proc/self/maps") as f:
            paths = sorted({line.split()[-1] for line in f if "openblas" in line.lower()
                            and line.split()[-1].startswith("/")})
        for path in paths:
            lib = ctypes.CDLL(path)
            for suffix in ("64_", ""):
                for prefix in ("scipy_openblas", "openblas"):
                    g = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                    st = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                    if g is not None and st is not None:
                        g.restype = ctypes.c_int
                        st.argtypes = [ctypes.c_int]
                        found = (g, st)
                        break
                if found:
                    break
            if found:
                break
    except (OSError, AttributeError):
        found = None
    _BLAS_CONTROL.append(found)
    return found


class _OneBlasThread:
    """Run the enclosed code with one OpenBLAS thread (restored afterwards)."""

    def __init__(self, active: bool):
        self.ctl = _blas_thread_control() if active else None
        self.old = None

    def __enter__(self):
        if self.ctl is not None:
            self.old = self.ctl[0]()
            self.ctl[1](1)
        return self

    def __exit__(self, *exc):
        if self.ctl is not None and self.old is not None:
            self.ctl[1](self.old)
        return False


def _run_variable(*args, **kw):
    with _OneBlasThread(active=args[0].n >= 100):
        return _run_variable_impl(*args, **kw)


def _run_variable_impl(cm, method, t0, t1, x_init, u_of, w_of, w_state, p, npw, rtol, atol,
                       max_step, first_step, user_events, internal, internal_sched, sindex,
                       t_eval, dt_out, max_steps, max_wall_time, progress,
                       max_events=10_000):
    from scipy.integrate import solve_ivp

    n = cm.n
    counter = {"nfev": 0, "njev": 0}
    wall0 = _time.perf_counter()
    sparse = cm.sparse

    def check_budget(t):
        counter["nfev"] += 1
        if counter["nfev"] > max_steps:
            raise _Budget(f"more than {max_steps} right-hand-side evaluations")
        if counter["nfev"] % 500 == 0:
            progress.update(t)
            if max_wall_time is not None and _time.perf_counter() - wall0 > max_wall_time:
                raise _Budget(f"wall time above {max_wall_time} s")

    if npw:
        def fun(t, z):
            check_budget(t)
            x = z[:n]
            u = u_of(t)
            w = w_of(t)
            out = np.empty(n + npw)
            out[:n] = cm.rhs(t, x, u, p, w)
            out[n:] = cm.power_point(t, x, u, p, w)
            if "bad" not in counter and not np.isfinite(out).all():
                counter["bad"] = (t, z[:n].copy())
            return out

        def jac(t, z):
            counter["njev"] += 1
            J = cm.jacobian(t, z[:n], u_of(t), p, w_of(t))
            if sparse:
                import scipy.sparse as sps
                return sps.block_diag([J, sps.csc_matrix((npw, npw))], format="csc")
            out = np.zeros((n + npw, n + npw))
            out[:n, :n] = J
            return out
    else:
        def fun(t, z):
            check_budget(t)
            out = cm.rhs(t, z, u_of(t), p, w_of(t))
            if "bad" not in counter and not np.isfinite(out).all():
                counter["bad"] = (t, np.array(z, dtype=float))
            return out

        def jac(t, z):
            counter["njev"] += 1
            return cm.jacobian(t, z, u_of(t), p, w_of(t))

    sched = _schedule(user_events, internal_sched, t0, t1)
    zc = [e for e in user_events if isinstance(e, ZeroCrossing)]
    zc_fns = [_event_function(e, cm, sindex) for e in zc]

    grid = _output_grid(t0, t1, t_eval, dt_out)

    T_parts, X_parts, W_parts = [], [], []
    records: list[EventRecord] = []
    z = np.concatenate([x_init, np.zeros(npw)])
    t = t0
    nsteps = 0
    kw = {}
    if method in ("Radau", "BDF", "LSODA"):
        kw["jac"] = jac
    atol_v = np.full(n + npw, atol)
    if npw:
        atol_v[n:] = max(atol, 1e-12)
    si = 0
    if first_step is not None:
        kw["first_step"] = first_step
    steps: list = []  # accepted steps of the segment being solved
    solver_class = _scipy_method(method, steps)

    def nonfinite_error(tf, zf):
        err = _nonfinite(cm, tf, zf[:n], u_of, p, w_of)
        if err is None and "bad" in counter:
            tb, xb = counter["bad"]
            err = _nonfinite(cm, tb, xb[:n], u_of, p, w_of)
        return err

    def finish():
        T = np.concatenate(T_parts) if T_parts else np.array([t0])
        X = np.concatenate(X_parts, axis=1) if X_parts else z[:, None]
        Wd = np.concatenate(W_parts, axis=1) if W_parts else w_state["w"][:, None]
        stats = dict(nfev=counter["nfev"], njev=counter["njev"], nsteps=nsteps)
        w_state["history"] = Wd
        return T, X[:n], X[n:], records, stats

    seg = (t, z)
    try:
        while t < t1:
            seg = (t, z)
            steps.clear()
            t_next = sched[si][0] if si < len(sched) else t1
            ev_list = []
            for e, f in zip(zc, zc_fns):
                def g(tt, zz, f=f):
                    return f(tt, zz[:n])
                g.direction = e.direction
                g.terminal = bool(e.terminal or e.reset is not None)
                ev_list.append(g)
            for k, d in enumerate(internal):
                def g(tt, zz, k=k, d=d):
                    w = w_of(tt)
                    if not d.active(w):
                        return 1.0
                    return cm.events(tt, zz[:n], u_of(tt), p, w)[d.function]
                g.direction = d.direction
                g.terminal = True
                ev_list.append(g)
            seg_eval = None
            if grid is not None:
                lo = (grid >= t) if not T_parts else (grid > t)
                seg_eval = np.append(grid[lo & (grid < t_next)], t_next)
            try:
                sol = solve_ivp(fun, (t, t_next), z, method=solver_class, rtol=rtol,
                                atol=atol_v,
                                max_step=max_step, events=ev_list or None, t_eval=seg_eval,
                                dense_output=False, **kw)
            except _Budget as exc:
                raise SolverError(f"simulation stopped: {exc}", time=t,
                                  states=_offending(cm, t, z[:n], u_of(t), p, w_of(t)),
                                  hint="the model may be stiff (use method='Radau' or 'BDF'), "
                                       "raise max_steps / max_wall_time, or check for a "
                                       "chattering event") from None
            except ModelError:
                raise
            except (ValueError, FloatingPointError, ZeroDivisionError, OverflowError,
                    np.linalg.LinAlgError) as exc:
                tf, zf = steps[-1] if steps else (t, z)
                err = nonfinite_error(tf, zf)
                if err is not None:
                    raise err from None
                raise SolverError(f"solver {method} failed: {exc}", time=t,
                                  states=_offending(cm, t, z[:n], u_of(t), p, w_of(t)),
                                  hint="check parameter values and the initial state") from None
            if sol.status == -1:
                tf = float(sol.t[-1]) if len(sol.t) else t
                zf = sol.y[:, -1] if sol.y.size else z
                if steps:
                    tf, zf = steps[-1]
                err = nonfinite_error(tf, zf)
                if err is not None:
                    raise err from None
                raise SolverError(f"solver {method} failed ({sol.message})", time=tf,
                                  states=_offending(cm, tf, zf[:n], u_of(tf), p, w_of(tf)),
                                  hint="the solution may blow up (check signs and parameter "
                                       "values), or the model is stiff and needs 'Radau'/'BDF'"
                                       " or a smaller max_step")
            fired = None
            if sol.status == 1:
                best = np.inf
                for k, te in enumerate(sol.t_events):
                    if len(te) and ev_list[k].terminal and te[-1] < best:
                        best, fired = te[-1], k
            if grid is None:
                nsteps += len(sol.t) - 1
                T_parts.append(sol.t)
                X_parts.append(sol.y)
            else:
                # a segment with no requested output time comes back with empty lists
                sol.t = np.asarray(sol.t, dtype=float)
                sol.y = np.asarray(sol.y, dtype=float).reshape(len(z), len(sol.t))
                keep = np.ones(len(sol.t), dtype=bool)
                if fired is None and len(sol.t) and not np.any(grid == t_next):
                    keep[-1] = False  # the segment end was only asked for to carry the state
                T_parts.append(sol.t[keep])
                X_parts.append(sol.y[:, keep])
            W_parts.append(np.repeat(w_state["w"][:, None], len(T_parts[-1]), axis=1))
            steps.clear()  # kept in T_parts now
            for k, te in enumerate(sol.t_events or []):
                if k < len(zc) and not ev_list[k].terminal:
                    for tk, yk in zip(te, sol.y_events[k]):
                        records.append(EventRecord(zc[k].name, float(tk),
                                                   _Named(yk[:n], sindex).as_dict()))
                    if len(te):
                        _check_storm(records, max_events, cm, float(te[-1]),
                                     sol.y_events[k][-1][:n], u_of, p, w_of)
            if fired is not None:
                te = float(sol.t_events[fired][-1])
                ze = np.array(sol.y_events[fired][-1], dtype=float)
                if fired < len(zc):
                    e = zc[fired]
                    records.append(EventRecord(e.name, te, _Named(ze[:n], sindex).as_dict()))
                    if e.reset is None:  # terminal, no reset: the run ends here
                        z, t = ze, te
                        break
                    ze[:n] = _apply_reset(e.reset, te, ze[:n], sindex, e.name)
                else:
                    d = internal[fired - len(zc)]
                    records.append(EventRecord(d.name, te,
                                               _Named(ze[:n], sindex).as_dict()))
                    _apply_internal(d, w_state)
                if grid is None:
                    T_parts.append(np.array([te]))
                    X_parts.append(ze[:, None])
                    W_parts.append(w_state["w"][:, None].copy())
                z, t = ze, te
                _check_storm(records, max_events, cm, te, z[:n], u_of, p, w_of)
                continue
            z = sol.y[:, -1].copy()
            t = t_next
            while si < len(sched) and sched[si][0] <= t:
                tt, kind, obj = sched[si]
                if kind == 0:
                    records.append(EventRecord(obj.name, tt, _Named(z[:n], sindex).as_dict()))
                    z = z.copy()
                    z[:n] = _apply_reset(obj.reset, tt, z[:n], sindex, obj.name)
                    if grid is None:
                        T_parts.append(np.array([tt]))
                        X_parts.append(z[:, None])
                        W_parts.append(w_state["w"][:, None].copy())
                else:
                    records.append(EventRecord(obj[0], tt,
                                               _Named(z[:n], sindex).as_dict()))
                    _apply_internal(obj, w_state)
                si += 1
    except KeyboardInterrupt:
        if steps:
            ts = np.array([seg[0]] + [a for a, _ in steps])
            ys = np.column_stack([seg[1]] + [b for _, b in steps])
            if grid is not None:
                lo = (grid >= seg[0]) if not T_parts else (grid > seg[0])
                tg = grid[lo & (grid <= ts[-1])]
                ys = np.array([np.interp(tg, ts, row) for row in ys]).reshape(len(z), len(tg))
                ts = tg
            elif T_parts:
                ts, ys = ts[1:], ys[:, 1:]
            T_parts.append(ts)
            X_parts.append(ys)
            W_parts.append(np.repeat(w_state["w"][:, None], len(ts), axis=1))
        raise _Interrupted(finish()) from None
    return finish()


#: steps per call of the compiled trapezoidal kernel
_TRAP_CHUNK = 1000


def _run_fixed(cm, t0, t1, dt, x_init, u_of, u_const, w_of, w_state, p, npw, user_events,
               internal, internal_sched, sindex, max_steps, max_wall_time, progress,
               has_tv, max_events=10_000):
    """Fixed-step trapezoidal rule; events take effect at the end of the step in which they
    occur (the step sequence never depends on the solution)."""
    n = cm.n
    nsteps = int(round((t1 - t0) / dt))
    if abs(t0 + nsteps * dt - t1) > 1e-9 * max(1.0, abs(t1)):
        raise ModelError(f"the span {t1 - t0:g} s is not a whole number of steps dt = {dt:g} s",
                         where="dt", hint="choose dt dividing t1 - t0")
    if nsteps > max_steps:
        raise SolverError(f"{nsteps} fixed steps exceed max_steps = {max_steps}", time=t0,
                          hint="raise max_steps or dt")
    sched: list[tuple[int, int, Any]] = []
    for e in user_events:
        if isinstance(e, Scheduled):
            for tt in e.times:
                k = int(math.ceil((float(tt) - t0) / dt - 1e-9))
                if 0 < k <= nsteps:
                    sched.append((k, 0, e))
    for s in internal_sched:
        for tt, act in zip(s.times, s.sets):
            k = int(math.ceil((float(tt) - t0) / dt - 1e-9))
            if 0 < k <= nsteps:
                sched.append((k, 1, (s.name, act)))
    sched.sort(key=lambda a: (a[0], a[1]))
    zc = [e for e in user_events if isinstance(e, ZeroCrossing)]
    zc_fns = [_event_function(e, cm, sindex) for e in zc]
    T = t0 + dt * np.arange(nsteps + 1)
    X = np.empty((n, nsteps + 1))
    Q = np.zeros((npw, nsteps + 1))
    X[:, 0] = x_init
    records: list[EventRecord] = []
    use_c = cm.kernel is not None and not zc
    wall0 = _time.perf_counter()
    stats = dict(nsteps=nsteps, nfev=0, njev=0)

    def g_all(k, x):
        t = T[k]
        vals = [f(t, x) for f in zc_fns]
        if internal:
            w = w_of(t)
            ev = cm.events(t, x, u_of(t), p, w)
            for d in internal:
                if not d.active(w):
                    vals.append(1.0)
                else:
                    vals.append(ev[d.function])
        return np.array(vals, dtype=float)

    def crossed(g0, g1, direction):
        if direction > 0:
            return g0 < 0 <= g1
        if direction < 0:
            return g0 > 0 >= g1
        return (g0 < 0 <= g1) or (g0 > 0 >= g1)

    dirs = [e.direction for e in zc] + [d.direction for d in internal]
    k = 0
    g_prev = g_all(0, X[:, 0]) if dirs else None
    si = 0
    solver = _TrapPy(cm, p, dt) if not use_c else None
    Wd = np.repeat(w_state["w"][:, None], nsteps + 1, axis=1)
    w_state["history"] = Wd
    reached = [0]  # the last step whose state (and energy) is computed
    try:
        while k < nsteps:
            k_stop = sched[si][0] if si < len(sched) else nsteps
            if use_c:
                # in chunks, so that Ctrl-C loses at most one chunk of computed steps
                k_done = _trap_c(cm, T, X, Q, k, min(k_stop, k + _TRAP_CHUNK), u_of, w_of, p,
                                 npw, stats, bool(dirs), has_tv)
            else:
                k_done = k
                while k_done < k_stop:
                    try:
                        x1 = solver.step(T[k_done], X[:, k_done], u_of, w_of)
                    except (ValueError, FloatingPointError, ZeroDivisionError,
                            np.linalg.LinAlgError):
                        x1 = None  # a non-finite Newton matrix: diagnosed below
                    if x1 is None:
                        err = _nonfinite(cm, T[k_done], X[:, k_done], u_of, p, w_of) or \
                            _nonfinite(cm, T[k_done + 1], X[:, k_done], u_of, p, w_of)
                        if err is not None:
                            raise err
                        raise SolverError("Newton iteration of the trapezoidal rule did not "
                                          "converge", time=float(T[k_done]),
                                          states=_offending(cm, T[k_done], X[:, k_done],
                                                            u_of(T[k_done]), p, w_of(T[k_done])),
                                          hint="reduce dt")
                    X[:, k_done + 1] = x1
                    if npw:
                        ta, tb = T[k_done], T[k_done + 1]
                        Pa = cm.power_point(ta, X[:, k_done], u_of(ta), p, w_of(ta))
                        Pb = cm.power_point(tb, x1, u_of(tb), p, w_of(tb))
                        Q[:, k_done + 1] = Q[:, k_done] + 0.5 * dt * (Pa + Pb)
                    k_done += 1
                    reached[0] = k_done
                    if dirs:
                        g1 = g_all(k_done, x1)
                        if any(crossed(a, b, d) for a, b, d in zip(g_prev, g1, dirs)):
                            break
                        g_prev = g1
                    if max_wall_time is not None and k_done % 1000 == 0 and \
                            _time.perf_counter() - wall0 > max_wall_time:
                        raise SolverError(f"wall time above {max_wall_time} s",
                                          time=float(T[k_done]),
                                          hint="raise max_wall_time or dt")
                    if k_done % 2000 == 0:
                        progress.update(T[k_done])
            Wd[:, k + 1:k_done + 1] = w_state["w"][:, None]
            if not np.isfinite(X[:, k:k_done + 1]).all():
                j = k + int(np.argmin(np.isfinite(X[:, k:k_done + 1]).all(axis=0)))
                err = _nonfinite(cm, T[j], X[:, j], u_of, p, w_of) or _nonfinite(
                    cm, T[j - 1], X[:, j - 1], u_of, p, w_of) or SolverError(
                    "non-finite state", time=float(T[j]), hint="reduce dt")
                raise err
            k = k_done
            reached[0] = k
            if dirs:
                g1 = g_all(k, X[:, k])
                stop = False
                for j, (a, b, d) in enumerate(zip(g_prev, g1, dirs)):
                    if crossed(a, b, d):
                        x = X[:, k]
                        if j < len(zc):
                            e = zc[j]
                            records.append(EventRecord(e.name, float(T[k]),
                                                       _Named(x, sindex).as_dict()))
                            if e.reset is not None:
                                X[:, k] = _apply_reset(e.reset, T[k], x, sindex, e.name)
                            elif e.terminal:
                                stop = True
                        else:
                            d_ = internal[j - len(zc)]
                            records.append(EventRecord(d_.name,
                                                       float(T[k]), _Named(x, sindex).as_dict()))
                            _apply_internal(d_, w_state)
                        _check_storm(records, max_events, cm, float(T[k]), X[:, k], u_of, p,
                                     w_of)
                if stop:
                    w_state["history"] = Wd[:, :k + 1]
                    return T[:k + 1], X[:, :k + 1], Q[:, :k + 1], records, stats
                g_prev = g_all(k, X[:, k])
            while si < len(sched) and sched[si][0] <= k:
                kk, kind, obj = sched[si]
                if kind == 0:
                    records.append(EventRecord(obj.name, float(T[k]), _Named(X[:, k],
                                                                              sindex).as_dict()))
                    X[:, k] = _apply_reset(obj.reset, T[k], X[:, k], sindex, obj.name)
                else:
                    records.append(EventRecord(obj[0], float(T[k]),
                                               _Named(X[:, k], sindex).as_dict()))
                    _apply_internal(obj, w_state)
                si += 1
                if solver is not None:
                    solver.invalidate()
                if dirs:
                    g_prev = g_all(k, X[:, k])
    except KeyboardInterrupt:
        kk = reached[0]
        Wd[:, k + 1:kk + 1] = w_state["w"][:, None]
        w_state["history"] = Wd[:, :kk + 1]
        raise _Interrupted((T[:kk + 1], X[:, :kk + 1], Q[:, :kk + 1], records, stats)) from None
    return T, X, Q, records, stats


class _TrapPy:
    """Trapezoidal step in Python: ``L(t1)(x1 − x0) = dt/2 (r0 + r1)`` by Newton's method
    with the exact Jacobian; a constant linear model is factorised once."""

    def __init__(self, cm, p, dt):
        self.cm, self.p, self.dt = cm, p, dt
        self.fact = None
        self.reuse = cm.jac_const and cm.L_const

    def invalidate(self):
        self.fact = None

    def step(self, ta, xa, u_of, w_of):
        cm, p, h = self.cm, self.p, self.dt
        tb = ta + h
        ua, wa, ub, wb = u_of(ta), w_of(ta), u_of(tb), w_of(tb)
        r0 = cm.residual(ta, xa, ua, p, wa)
        L = cm.L(tb, p, wb)
        x1 = np.array(xa, dtype=float)
        if self.fact is None or not self.reuse:
            J = cm.jacobian_residual(tb, x1, ub, p, wb)
            M = L - 0.5 * h * J
            if cm.sparse:
                import scipy.sparse.linalg as spl
                self.fact = ("splu", spl.splu(M.tocsc()))
            else:
                import scipy.linalg as sla
                self.fact = ("lu", sla.lu_factor(M))
        for it in range(20):
            r1 = cm.residual(tb, x1, ub, p, wb)
            res = 0.5 * h * (r0 + r1) - L @ (x1 - xa)
            dx = cm.solve(self.fact, res)
            x1 = x1 + dx
            if not np.all(np.isfinite(x1)):
                return None
            if cm.jac_const or np.max(np.abs(dx)) <= 1e-12 * (1.0 + np.max(np.abs(x1))):
                return x1
        return None


def _trap_c(cm, T, X, Q, k0, k1, u_of, w_of, p, npw, stats, with_events, has_tv):
    """Run the compiled trapezoidal kernel from step ``k0`` to ``k1`` (or to a step where an
    event function changed sign); returns the step index reached."""
    import ctypes
    kernel = cm.kernel
    n = cm.n
    m = len(cm.input_names)
    nw = len(cm.runtime_names)
    ksteps = k1 - k0
    Tg = T[k0:k1 + 1]
    U = np.ascontiguousarray(np.array([u_of(t) for t in Tg]).reshape(ksteps + 1, max(m, 0))
                             if m else np.zeros((ksteps + 1, 1)))
    W = np.ascontiguousarray(np.array([w_of(t) for t in Tg]).reshape(ksteps + 1, nw)
                             if nw else np.zeros((ksteps + 1, 1)))
    Xo = np.empty((ksteps + 1, n))
    x0 = np.ascontiguousarray(X[:, k0])
    pv = np.ascontiguousarray(p if len(p) else np.zeros(1))
    info = np.zeros(1, dtype=np.int32)
    band = cm.band_structure()
    bandv = np.array([band["kl"], band["ku"]], dtype=np.int32)
    dp = ctypes.POINTER(ctypes.c_double)
    ip = ctypes.POINTER(ctypes.c_int)
    flags = (1 if (cm.jac_const and cm.L_const) else 0) | (2 if cm.jac_const else 0) | \
        (4 if with_events else 0)
    ret = kernel.trap(float(T[k0]), float(T[1] - T[0]), ksteps, x0.ctypes.data_as(dp),
                       U.ctypes.data_as(dp), m if m else 1, W.ctypes.data_as(dp),
                       nw if nw else 1, pv.ctypes.data_as(dp), Xo.ctypes.data_as(dp),
                       kernel.L_rows.ctypes.data_as(ip), kernel.L_cols.ctypes.data_as(ip),
                       bandv.ctypes.data_as(ip), band["iperm"].ctypes.data_as(ip),
                       band["jpos"].ctypes.data_as(ip), band["lpos"].ctypes.data_as(ip),
                       20, 1e-12, flags, info.ctypes.data_as(ip))
    if ret < 0:
        s = -ret - 1
        reason = {1: "the Newton matrix L − dt/2 J is singular",
                  2: "the state is not finite", 3: "Newton's method did not converge",
                  4: "out of memory"}
        raise SolverError(f"trapezoidal step failed: {reason.get(int(info[0]), 'error')}",
                          time=float(Tg[s]),
                          states=_offending(cm, Tg[s], Xo[s], u_of(Tg[s]), p, w_of(Tg[s])),
                          hint="reduce dt, or check the parameter values")
    done = int(ret)
    X[:, k0:k0 + done + 1] = Xo[:done + 1].T
    if npw:
        # powers at the grid points (vectorised), integrated by the same trapezoid rule
        tt = Tg[:done + 1]
        Pw = cm.powers(tt, Xo[:done + 1].T, U[:done + 1].T[:m] if m else np.zeros((0, done + 1)),
                       p, W[:done + 1].T[:nw] if nw else np.zeros((0, done + 1)))
        Pw = np.broadcast_to(Pw, (npw, done + 1))
        inc = 0.5 * (tt[1:] - tt[:-1]) * (Pw[:, 1:] + Pw[:, :-1])
        Q[:, k0 + 1:k0 + done + 1] = Q[:, k0:k0 + 1] + np.cumsum(inc, axis=1)
    stats["nfev"] += done
    return k0 + done


# ----------------------------------------------------------------------------------------
# The compiled Rosenbrock method
# ----------------------------------------------------------------------------------------

def _choose_rodas(cm, internal, method: str) -> str:
    """``"rodas"`` when the compiled kernel can run this model, else ``"Radau"``."""
    if cm.kernel is None:
        return "Radau"
    # one zero-crossing function per block event (what the kernel's event masks assume)
    if len({d.function for d in internal}) != len(internal):
        return "Radau"
    if method == "auto" and cm.band_structure()["flops"] > _RODAS_MAX_FLOPS:
        return "Radau"
    return "rodas"


_RODAS_ERRORS = {
    -1: ("step size too small", "the solution may blow up (check signs and parameter values), "
                                "or a discontinuity that is not an event forces tiny steps; "
                                "loosen rtol/atol or declare the switching as an event"),
    -2: ("the matrix L/(hγ) − ∂r/∂x is repeatedly singular",
         "check the parameter values (masses, inertias, compliances > 0)"),
    -4: ("out of memory", "use method='Radau' for this model"),
}


_BUDGET_HINT = "raise max_steps / max_wall_time, or check for a chattering event"


def _rodas_options(cm, band, npw, need_cb, grid_mode, nint, rtol, atol, max_step, max_steps,
                   t0, t1):
    """The integer and real options (``iopt``, ``dopt``) of ``pog_rodas`` for this model."""
    hmax = float(max_step) if np.isfinite(max_step) else 10.0 * (t1 - t0)
    # L that reads no time and only discrete run-time values is constant within each kernel
    # call (calls end at every event and scheduled time, where the discrete values change):
    # the stages then need no solve with L(t) — for a full L one band LU per stage less
    tv_rows = {i for pair in cm.time_varying.values() for i in pair}
    L_frozen = cm.L_const or (not cm.L_t and cm.L_runtime is not None
                              and not (set(cm.L_runtime) & tv_rows))
    # ∂F/∂t: from the generated ∂r/∂t, ∂L/∂t, ∂P/∂t (2) when time enters only explicitly;
    # by differences (1) when inputs or parameters are Python functions of t
    nonauto = 0
    if need_cb or cm.t_explicit:
        nonauto = 2 if (cm.t_explicit and cm.dt_symbolic and not need_cb) else 1
    iopt = np.array([band["kl"], band["ku"], npw, nonauto, int(cm.jac_const), int(L_frozen),
                     int(cm.L_diagonal), 2000, int(grid_mode), nint, band["L_kl"],
                     band["L_ku"]], dtype=np.int32)
    dopt = np.array([rtol, atol, max(atol, 1e-12), hmax, float(max_steps)])
    return iopt, dopt


def _rodas_error(cm, status, t, zz, u_of, p, w_of, first_bad=None) -> SolverError:
    """The located :class:`SolverError` of a failed ``pog_rodas`` call (status −1, −2, −4;
    −3 is the spent budget): what is not finite at ``(t, zz)`` if anything, else the
    solver's reason and the states changing fastest."""
    err = _nonfinite(cm, t, zz, u_of, p, w_of)
    if err is None and first_bad is not None:
        err = _nonfinite(cm, first_bad, zz, u_of, p, w_of)
    if err is not None:
        return err
    what, hint = _RODAS_ERRORS.get(status, ("failed", "try method='Radau'"))
    return SolverError(f"solver rodas: {what}", time=t,
                       states=_offending(cm, t, zz, u_of(t), p, w_of(t)), hint=hint)


def _run_rodas(cm, t0, t1, x_init, u_of, u_const, w_of, w_state, p, npw, rtol, atol,
               max_step, first_step, user_events, internal, internal_sched, sindex, t_eval,
               dt_out, max_steps, max_wall_time, progress, has_tv, max_events=10_000):
    """Drive the compiled Rodas4 kernel (``pog_rodas``) over ``(t0, t1)``: segments between
    scheduled events, restarts after zero crossings (with their resets and the block
    events' discrete updates), output at the grid or at every accepted step."""
    import ctypes

    from .compile import RODAS_CALLBACK

    kernel = cm.kernel
    n = cm.n
    N = n + npw
    m = len(cm.input_names)
    nw = len(cm.runtime_names)
    band = cm.band_structure()
    dp = ctypes.POINTER(ctypes.c_double)
    ip = ctypes.POINTER(ctypes.c_int)

    def P(a, kind=dp):
        return a.ctypes.data_as(kind)

    ub = np.zeros(max(m, 1))
    wb = np.zeros(max(nw, 1))
    failure: list[BaseException] = []
    first_bad: list[float] = []  # the first time an input or run-time value was not finite
    need_cb = (not u_const) or has_tv

    def uw(t):
        try:
            if m:
                ub[:m] = u_of(t)
            if nw:
                wb[:nw] = w_of(t)
            if not first_bad and not (np.isfinite(ub).all() and np.isfinite(wb).all()):
                first_bad.append(t)
            return 0
        except BaseException as exc:  # noqa: BLE001 - re-raised in Python below
            failure.append(exc)
            return 1

    uw_cb = RODAS_CALLBACK(uw) if need_cb else ctypes.cast(None, RODAS_CALLBACK)

    zc = [e for e in user_events if isinstance(e, ZeroCrossing)]
    zc_fns = [_event_function(e, cm, sindex) for e in zc]
    xbuf = np.zeros(n)
    gbuf = np.zeros(max(len(zc), 1))

    def ev(t):
        try:
            for k, f in enumerate(zc_fns):
                gbuf[k] = float(f(t, xbuf))
            return 0
        except BaseException as exc:  # noqa: BLE001 - re-raised in Python below
            failure.append(exc)
            return 1

    ev_cb = RODAS_CALLBACK(ev) if zc else ctypes.cast(None, RODAS_CALLBACK)
    nint = len(cm.event_names) if internal else 0
    by_fn = {d.function: d for d in internal}
    nev = nint + len(zc)
    evdir = np.zeros(max(nev, 1))
    evact = np.zeros(max(nev, 1), dtype=np.int32)
    for k, e in enumerate(zc):
        evdir[nint + k] = e.direction
        evact[nint + k] = 1

    def refresh_masks():
        w = w_state["w"]
        for k in range(nint):
            d = by_fn.get(k)
            if d is None:
                evact[k] = 0
                continue
            evdir[k] = d.direction
            evact[k] = int(d.active(w))

    sched = _schedule(user_events, internal_sched, t0, t1)

    grid = _output_grid(t0, t1, t_eval, dt_out)
    z = np.ascontiguousarray(np.concatenate([x_init, np.zeros(npw)]))
    T_parts: list[np.ndarray] = []
    Z_parts: list[np.ndarray] = []
    W_parts: list[np.ndarray] = []
    if grid is not None:
        if np.any(np.diff(grid) < 0):
            raise ModelError("t_eval must be increasing", where="t_eval")
        at0 = grid[grid == t0]
        if len(at0):
            T_parts.append(at0[:1].copy())
            Z_parts.append(z[None, :].copy())
            W_parts.append(w_state["w"][:, None].copy())
        grid_c = np.ascontiguousarray(grid[(grid > t0) & (grid <= t1)])
        cap = max(len(grid_c), 1)
    else:
        T_parts.append(np.array([t0]))
        Z_parts.append(z[None, :].copy())
        W_parts.append(w_state["w"][:, None].copy())
        grid_c = np.zeros(1)
        cap = 4096
    Tout = np.empty(cap)
    Zout = np.empty((cap, N))
    count = np.zeros(1, dtype=np.int32)
    gidx = np.zeros(1, dtype=np.int32)
    stats_v = np.zeros(6)
    evout = np.zeros(2)
    tio = np.array([t0, float(first_step) if first_step else 0.0])
    iopt, dopt = _rodas_options(cm, band, npw, need_cb, grid is not None, nint, rtol, atol,
                                max_step, max_steps, t0, t1)
    pv = np.ascontiguousarray(p if len(p) else np.zeros(1))
    records: list[EventRecord] = []
    wall0 = _time.perf_counter()
    si = 0
    flushed = 0

    def flush():
        nonlocal flushed
        c = int(count[0])
        if c > flushed:
            T_parts.append(Tout[flushed:c].copy())
            Z_parts.append(Zout[flushed:c].copy())
            W_parts.append(np.repeat(w_state["w"][:, None], c - flushed, axis=1))
        flushed = c
        if grid is None:
            count[0] = 0
            flushed = 0

    def fail(status):
        t, zz = float(tio[0]), z[:n]
        if status == -5:
            exc = failure[0] if failure else RuntimeError("callback failed")
            if isinstance(exc, KeyboardInterrupt):
                raise KeyboardInterrupt
            if isinstance(exc, ModelError):
                raise exc
            raise SolverError(f"an input, parameter or event function raised "
                              f"{type(exc).__name__}: {exc}", time=t,
                              hint="check the functions of t given in inputs / params / "
                                   "events") from exc
        if status == -3:
            raise SolverError(f"simulation stopped: more than {max_steps} right-hand-side "
                              "evaluations", time=t,
                              states=_offending(cm, t, zz, u_of(t), p, w_of(t)),
                              hint=_BUDGET_HINT)
        raise _rodas_error(cm, status, t, zz, u_of, p, w_of, first_bad[0] if first_bad
                           else None)

    # the buffers live through the run: their pointers are taken once
    args_tail = (P(tio), P(z), P(ub), P(wb), uw_cb, ev_cb, P(xbuf), P(gbuf),
                 len(zc), P(pv), P(iopt, ip), P(dopt), P(band["iperm"], ip),
                 P(band["jpos"], ip), P(band["lpos"], ip), P(kernel.L_rows, ip),
                 P(kernel.L_cols, ip),
                 P(evdir), P(evact, ip), P(grid_c), len(grid_c),
                 P(gidx, ip), P(Tout), P(Zout), cap, P(count, ip), P(stats_v), P(evout),
                 P(band["L_iperm"], ip), P(band["L_lpos"], ip), P(band["sparse"], ip))
    def finish():
        T = np.concatenate(T_parts) if T_parts else np.array([t0])
        Z = np.concatenate(Z_parts, axis=0).T if Z_parts else z[:, None]
        Wd = np.concatenate(W_parts, axis=1) if W_parts else w_state["w"][:, None]
        w_state["history"] = Wd
        stats = dict(nfev=int(stats_v[0]), njev=int(stats_v[1]), nsteps=int(stats_v[2]),
                     nrejected=int(stats_v[3]), nlu=int(stats_v[4]),
                     nlu_pivoting=int(stats_v[5]), band=(band["kl"], band["ku"]),
                     sparse_lu=bool(band["sparse"][0]))
        return T, Z[:n], Z[n:], records, stats

    stop = False
    t = t0
    try:
        while t < t1 and not stop:
            t_next = sched[si][0] if si < len(sched) else t1
            while True:
                refresh_masks()
                if not need_cb:
                    if m:
                        ub[:m] = u_of(t)
                    if nw:
                        wb[:nw] = w_state["w"]
                status = kernel.rodas(float(t_next), *args_tail)
                t = float(tio[0])
                if status < 0:
                    flush()
                    fail(status)
                if status == 2 or status == 3:
                    flush()
                    progress.update(t)
                    if max_wall_time is not None and \
                            _time.perf_counter() - wall0 > max_wall_time:
                        raise SolverError("simulation stopped: wall time above "
                                          f"{max_wall_time} s",
                                          time=t, states=_offending(cm, t, z[:n], u_of(t), p,
                                                                    w_of(t)),
                                          hint="raise max_wall_time, or check for a chattering "
                                               "event")
                    continue
                flush()
                if status == 0:
                    break
                # status 1: an event at te = t with the state z (before any reset)
                k = int(evout[1])
                if k < nint:
                    d = by_fn[k]
                    records.append(EventRecord(d.name, t,
                                               _Named(z[:n], sindex).as_dict()))
                    _apply_internal(d, w_state)
                else:
                    e = zc[k - nint]
                    records.append(EventRecord(e.name, t, _Named(z[:n], sindex).as_dict()))
                    if e.reset is not None:
                        z[:n] = _apply_reset(e.reset, t, z[:n].copy(), sindex, e.name)
                    elif e.terminal:
                        stop = True
                        break
                if grid is None:
                    T_parts.append(np.array([t]))
                    Z_parts.append(z[None, :].copy())
                    W_parts.append(w_state["w"][:, None].copy())
                _check_storm(records, max_events, cm, t, z[:n], u_of, p, w_of)
                if t >= t_next:
                    break
            if stop:
                break
            t = t_next
            while si < len(sched) and sched[si][0] <= t:
                tt, kind, obj = sched[si]
                if kind == 0:
                    records.append(EventRecord(obj.name, tt, _Named(z[:n], sindex).as_dict()))
                    z[:n] = _apply_reset(obj.reset, tt, z[:n].copy(), sindex, obj.name)
                else:
                    records.append(EventRecord(obj[0], tt,
                                               _Named(z[:n], sindex).as_dict()))
                    _apply_internal(obj, w_state)
                if grid is None:
                    T_parts.append(np.array([tt]))
                    Z_parts.append(z[None, :].copy())
                    W_parts.append(w_state["w"][:, None].copy())
                si += 1
    except KeyboardInterrupt:
        flush()
        raise _Interrupted(finish()) from None
    return finish()


def _resample(T, X, Q, t_eval, dt_out, t0, t1):
    if t_eval is not None:
        grid = np.asarray(t_eval, dtype=float)
    else:
        k = int(math.floor((t1 - t0) / dt_out + 1e-9))
        grid = t0 + dt_out * np.arange(k + 1)
    Xi = np.array([np.interp(grid, T, row) for row in X])
    Qi = np.array([np.interp(grid, T, row) for row in Q]) if len(Q) else np.zeros((0, len(grid)))
    return grid, Xi, Qi


def _make_result(cm, T, X, Q, u_of, w_of, w_state, p, npw, records, stats, energy, *,
                 u_const=False, w_static=False) -> Result:
    N = len(T)
    m = len(cm.input_names)
    # constant inputs / no time-varying parameters: no Python call per sample
    if m and u_const:
        U = np.repeat(np.asarray(u_of(T[0]), dtype=float).reshape(m, 1), N, axis=1)
    else:
        U = np.array([u_of(t) for t in T]).T.reshape(m, N) if m else np.zeros((0, N))
    nw = len(cm.runtime_names)
    if nw and w_static:
        W = np.repeat(np.asarray(w_state["w"], dtype=float).reshape(nw, 1), N, axis=1)
    else:
        W = np.array([w_of(t) for t in T]).T.reshape(nw, N) if nw else np.zeros((0, N))
    hist = w_state.get("history")
    if nw and hist is not None and hist.shape == (nw, N):
        # discrete variables as they were during the run; time-varying ones from f(t)
        tv_rows = {i for pair in cm.time_varying.values() for i in pair}
        for i in range(nw):
            if i not in tv_rows:
                W[i] = hist[i]
    channels: dict[str, np.ndarray] = {}
    for i, name in enumerate(cm.state_names):
        channels[name] = X[i]
    for i, name in enumerate(cm.input_names):
        channels.setdefault(name, U[i])
    # the compiled library evaluates the samples one by one, faster than the vectorised
    # Python of a model full of Piecewise tables (numpy.select over every branch)
    fast = cm.eval_many if cm.kernel is not None else None
    if fast is not None:  # contiguous once, not per call
        Tc, Xc, Uc, Wc = (np.ascontiguousarray(a, dtype=float) for a in (T, X, U, W))

    def many(which, vectorised):
        out = fast(which, Tc, Xc, Uc, p, Wc) if fast is not None else None
        return vectorised(T, X, U, p, W) if out is None else out

    Y = many(0, cm.outputs)
    for i, name in enumerate(cm.output_names):
        channels.setdefault(name, np.broadcast_to(Y[i], (N,)).astype(float))
    for k, name in enumerate(cm.runtime_names):
        if not name.startswith("d") or "/dt" not in name:
            channels.setdefault(name, W[k])
    P = np.broadcast_to(many(1, cm.powers), (len(cm.power_names), N))
    for i, name in enumerate(cm.power_names):
        channels[name] = np.array(P[i], dtype=float)
    E = np.broadcast_to(many(2, cm.energies), (len(cm.energy_names), N))
    for i, name in enumerate(cm.energy_names):
        channels[name] = np.array(E[i], dtype=float)
    if len(cm.energy_names):
        channels["E_total"] = np.sum(E, axis=0)
    balance = None
    if energy and npw:
        for i, name in enumerate(cm.power_names):
            channels["W" + name[1:]] = Q[i] - Q[i, 0]
        sup, dis, exc = {}, {}, {}
        for i, (name, kind) in enumerate(zip(cm.power_names, cm.power_kinds)):
            val = float(Q[i, -1] - Q[i, 0])
            {"supply": sup, "dissipation": dis, "exchanged": exc}[kind][name[2:]] = val
        dE = {name[2:]: float(E[i, -1] - E[i, 0]) for i, name in enumerate(cm.energy_names)}
        err = sum(sup.values()) + sum(exc.values()) - sum(dE.values()) - sum(dis.values())
        scale = max([abs(v) for v in (*sup.values(), *dis.values(), *exc.values(),
                                      *dE.values())] + [abs(sum(dE.values()))] +
                    [float(np.max(np.abs(channels.get("E_total", np.zeros(1)))))] + [1e-300])
        balance = EnergyBalance(sup, dis, exc, dE, float(err), float(abs(err) / scale))
    elif energy and len(cm.energy_names):
        dE = {name[2:]: float(E[i, -1] - E[i, 0]) for i, name in enumerate(cm.energy_names)}
        scale = max([abs(v) for v in dE.values()] + [1e-300])
        balance = EnergyBalance({}, {}, {}, dE, float(-sum(dE.values())),
                                float(abs(sum(dE.values())) / scale))
    return Result(np.asarray(T, dtype=float), channels, energy_balance=balance, events=records,
                  stats=stats, state_names=cm.state_names)
