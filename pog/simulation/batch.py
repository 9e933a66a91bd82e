"""Batches: many parameter vectors of one compiled model, integrated in one compiled call.

:func:`simulate_batch` runs ``K`` cases of the same :class:`~pog.compile.CompiledModel` —
the same equations ``L(t) ẋ = A x + B u + n(t, x, u)`` with ``K`` parameter vectors ``p_k``,
initial states ``x0_k`` and constant inputs ``u_k`` — by one call into the generated C
library (``pog_rodas_batch``), which runs the compiled Rodas4 kernel once per case, each
case with its own adaptive step size control, and writes every case's samples on the common
output grid into preallocated arrays. What :func:`pog.simulate` pays in Python per run
(input functions, ``ctypes`` marshalling of some thirty buffers, the result's channels and
energy balance) is paid once per batch; :meth:`BatchResult.case` builds a full
:class:`pog.Result` of one case on demand.

A case is integrated exactly as :func:`pog.simulate` integrates it with the same method and
tolerances (the same kernel calls in the same order), so the two agree to the last bit.

What a batch cannot hold, because the compiled kernel would have to call back into Python
during the run (each refused with :class:`~pog.errors.BatchError`; run those cases with
:func:`pog.simulate`, one call per case):

* inputs or time-varying parameters given as Python functions of ``t``;
* events: :class:`~pog.simulate.ZeroCrossing` / :class:`~pog.simulate.Scheduled` given by the
  user, and the block events of a closed loop (state machines, hysteresis switches,
  scheduled switches), whose discrete updates run in Python between kernel calls;
* methods other than ``"rodas"`` (the scipy solvers step in Python; the fixed-step
  trapezoidal rule is not batched) and models without the C backend.
"""

from __future__ import annotations

import ctypes
import dataclasses
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ..errors import BatchError, ModelError, ParameterError, SignalError, SolverError
from . import rodas
from .diagnostics import Probe
from .problem import Problem, Signals, check_physics, initial_state
from .result import Result, make_result

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..compile import CompiledModel

__all__ = ["simulate_batch", "BatchResult", "BATCH_OPTIONS", "check_batchable"]

#: the options of :func:`pog.simulate` that :func:`simulate_batch` takes too
BATCH_OPTIONS = ("inputs", "method", "rtol", "atol", "max_step", "first_step", "t_eval",
                 "dt_out", "energy", "max_steps", "max_events")

_USE_SIMULATE = "run these cases with pog.simulate, one call per case"


def check_batchable(cm: CompiledModel, *, method: str = "auto", inputs: Any = None,
                    options: Mapping[str, Any] | None = None) -> None:
    """Raise :class:`~pog.errors.BatchError` naming what keeps ``cm`` (with these
    :func:`pog.simulate` options) out of a batch; return None if it can be batched. Given
    ``options``, they must name a common output grid (``t_eval`` or ``dt_out``)."""
    from ..compile import CompiledModel

    if not isinstance(cm, CompiledModel):
        raise BatchError(f"a batch takes a pog.CompiledModel, got {type(cm).__name__}",
                         where="model", hint="compile it once with pog.compile_model(model)")
    name = cm.meta.get("name", "?")
    for k in options or {}:
        if k not in BATCH_OPTIONS:
            what = {"events": "events (ZeroCrossing / Scheduled) are Python functions called "
                              "during the run",
                    "params": "time-varying parameters are Python functions of t; constant "
                              "overrides go in the batch's params",
                    "dt": "the fixed-step trapezoidal rule is not batched",
                    "max_wall_time": "a wall-time limit is not checked inside a batch (use "
                                     "max_steps, which bounds every case)",
                    }.get(k, "it is not an option of a batch (" + ", ".join(BATCH_OPTIONS) +
                          ")")
            raise BatchError(f"option {k!r} cannot be used in a batch: {what}", where=k,
                             hint=_USE_SIMULATE)
    if options is not None and options.get("t_eval") is None and \
            options.get("dt_out") is None:
        raise BatchError("a batch needs a common output grid: give t_eval or dt_out",
                         where="t_eval", hint="e.g. dt_out=0.01 (s): output at every solver "
                                              "step differs from case to case (give an "
                                              "unbatched study the same grid for the same "
                                              "figures)")
    if method not in ("auto", "rodas"):
        raise BatchError(f"method {method!r} cannot run in a batch: only the compiled "
                         "'rodas' kernel is batched", where="method",
                         hint="use method='rodas' (or 'auto'), or " + _USE_SIMULATE)
    if cm.kernel is None:
        raise BatchError(f"model {name!r} is compiled with the {cm.backend!r} backend; a "
                         "batch runs in the compiled C library", where="backend",
                         hint="compile with backend='c' (needs a C compiler), or " +
                              _USE_SIMULATE)
    if cm.kernel.rodas_batch is None:
        raise BatchError(f"the C library of model {name!r} predates batches", where="backend",
                         hint="compile the model again with this version of pog")
    if cm.discrete_events or cm.schedules:
        blocks = sorted({d.name for d in cm.discrete_events} | {s.name for s in cm.schedules})
        raise BatchError(f"model {name!r} has block events ({', '.join(blocks)}): the "
                         "kernel stops at each of them and their discrete updates or "
                         "restarts run in Python", where=", ".join(blocks), hint=_USE_SIMULATE)
    if cm.time_varying:
        tv = ", ".join(cm.time_varying)
        raise BatchError(f"model {name!r} has time-varying parameters ({tv}), given as Python "
                         "functions of t", where=tv,
                         hint="compile them in as expressions of t first "
                              "(pog.compile.compile_time_functions), or " + _USE_SIMULATE)
    if method == "auto" and cm.band_structure()["flops"] > rodas.MAX_FLOPS:
        raise BatchError(f"model {name!r}: its band LU is too wide for method='auto' to "
                         "choose the compiled kernel (pog.simulate would run Radau)",
                         where="method", hint="pass method='rodas' to batch it anyway, or " +
                                              _USE_SIMULATE)
    if inputs is not None:
        if callable(inputs) and not isinstance(inputs, Mapping):
            raise BatchError("inputs given as one function of t cannot run in a batch",
                             where="inputs", hint="give constants {input: value} (or one "
                                                  "value per case), or " + _USE_SIMULATE)
        if isinstance(inputs, Mapping):
            fn = [k for k, v in inputs.items() if callable(v)]
            if fn:
                raise BatchError(f"input(s) {', '.join(map(str, fn))} given as functions of t "
                                 "cannot run in a batch", where=", ".join(map(str, fn)),
                                 hint="give constants (or one value per case), or " +
                                      _USE_SIMULATE)


class _CaseView:
    """The channels of one case that :func:`pog.study` metric reductions read: ``t`` and
    ``view[name]`` for states, inputs and outputs (the precedence of :class:`pog.Result`)."""

    __slots__ = ("t", "_b", "_k")

    def __init__(self, batch: "BatchResult", k: int):
        self.t, self._b, self._k = batch.t, batch, k

    def __getitem__(self, name: str) -> np.ndarray:
        return self._b._channel(self._k, name)


@dataclasses.dataclass(frozen=True)
class BatchCases:
    """What differs from case to case of a batch: the initial states ``x0`` (K, n), the
    constant inputs ``u`` (K, m) and parameter vectors ``p`` (K, n_p), and how each run
    ended (``status``, ``errors``, solver ``stats``)."""

    x0: np.ndarray
    u: np.ndarray
    p: np.ndarray
    status: list[str]
    errors: list[ModelError | None]
    stats: list[dict]


class BatchResult:
    """The ``K`` runs of :func:`simulate_batch` on the common output times :attr:`t` (s).

    ``x`` (K, n, nt) states, ``y`` (K, ny, nt) outputs, ``u`` (K, m) the constant inputs,
    ``q`` (K, npw, nt) the integrals ``∫P dt`` (J) of the powers from ``t0`` (with
    ``energy``), ``p`` (K, n_p) the parameter vectors; ``status[k]`` is ``"ok"`` or
    ``"error"``, ``errors[k]`` the case's :class:`~pog.errors.SolverError` (or None), and the
    samples of a failed case after its failure are NaN. ``batch[name]`` is a (K, nt) array
    of a state, input or output; :meth:`case` the full :class:`pog.Result` of one case."""

    def __init__(self, problem: Problem, t: np.ndarray, Z: np.ndarray, Y: np.ndarray,
                 cases: "BatchCases"):
        cm = problem.compiled
        U, P, x0 = cases.u, cases.p, cases.x0
        status, errors, stats = cases.status, cases.errors, cases.stats
        #: the run all cases share (time span, grid, options); the cases differ in x0, p, u
        self.problem = problem
        self.compiled = cm
        self.t = t
        n = cm.n
        self._Z = Z                           # (K, nt, n + npw), as the kernel wrote it
        self.x = Z[:, :, :n].transpose(0, 2, 1)
        self.q = Z[:, :, n:].transpose(0, 2, 1)
        self.y = Y.transpose(0, 2, 1)
        self.u = U
        self.p = P
        self.w = problem.w0
        #: the initial state of each case (K, n), at t0
        self.x0 = x0
        self.status = status
        self.errors = errors
        self.stats = stats
        self._index: dict[str, tuple[str, int]] = {}
        for i, name in enumerate(cm.state_names):
            self._index.setdefault(name, ("x", i))
        for i, name in enumerate(cm.input_names):
            self._index.setdefault(name, ("u", i))
        for i, name in enumerate(cm.output_names):
            self._index.setdefault(name, ("y", i))

    def __len__(self) -> int:
        return len(self.status)

    @property
    def ok(self) -> np.ndarray:
        """Which cases ran to the end (a boolean array)."""
        return np.array([s == "ok" for s in self.status], dtype=bool)

    @property
    def failed(self) -> list[int]:
        """The indices of the failed cases."""
        return [k for k, s in enumerate(self.status) if s != "ok"]

    def _which(self, name: str) -> tuple[str, int]:
        got = self._index.get(name)
        if got is None:
            raise SignalError(f"a batch has no channel {name!r}", where=str(name),
                              hint="channels of a batch: states, inputs and outputs (" +
                                   ", ".join(self._index) + "); the powers and energies are "
                                   "in batch.case(k)")
        return got

    def _channel(self, k: int, name: str) -> np.ndarray:
        kind, i = self._which(name)
        if kind == "x":
            return self._Z[k, :, i]
        if kind == "y":
            return self.y[k, i]
        return np.full(len(self.t), self.u[k, i])

    def __getitem__(self, name: str) -> np.ndarray:
        """A state, input or output of every case: a (K, nt) array."""
        kind, i = self._which(name)
        if kind == "x":
            return self.x[:, i, :]
        if kind == "y":
            return self.y[:, i, :]
        return np.repeat(self.u[:, i:i + 1], len(self.t), axis=1)

    def view(self, k: int) -> _CaseView:
        """Case ``k``'s time and channels (states, inputs, outputs) without building a
        :class:`pog.Result`."""
        return _CaseView(self, k)

    def case(self, k: int) -> Result:
        """The :class:`pog.Result` of case ``k`` (channels, powers, energies, energy balance),
        equal to that of :func:`pog.simulate`; a failed case raises its error."""
        error = self.errors[k]
        if error is not None:
            raise error
        n = self.compiled.n
        u = self.u[k].copy()
        problem = self.problem.replace(x0=self.x0[k], p=self.p[k],
                                       signals=Signals(lambda t: u, True, ()))
        return make_result(problem, self.t, self._Z[k, :, :n].T, self._Z[k, :, n:].T, None,
                           [], dict(self.stats[k]))

    def __repr__(self) -> str:
        return (f"<BatchResult {len(self)} cases of {self.compiled.meta.get('name', '?')!r}, "
                f"{len(self.failed)} failed, {len(self.t)} samples>")


def _per_case(value, K: int | None, what: str) -> int | None:
    """K implied by a per-case argument (a sequence of K items), checked against ``K``."""
    if value is None:
        return K
    k = len(value)
    if K is not None and k != K:
        raise BatchError(f"{what} has {k} cases, another argument has {K}", where=what,
                         hint="give every per-case argument the same number of cases")
    return k


def simulate_batch(model: CompiledModel, t_span: tuple[float, float],
                   params: Sequence[Mapping[str, float]] | np.ndarray | None = None,
                   x0: Any = None, *, inputs: Mapping[str, Any] | None = None,
                   method: str = "auto", rtol: float = 1e-6, atol: float = 1e-9,
                   max_step: float = np.inf, first_step: float | None = None,
                   t_eval: ArrayLike | None = None, dt_out: float | None = None,
                   energy: bool = True,
                   max_steps: int = 2_000_000, max_events: int = 10_000,
                   events: Sequence[Any] = ()) -> BatchResult:
    """Integrate ``K`` cases of one compiled model over ``t_span = (t0, t1)`` (s) in one call
    of the compiled Rodas4 kernel, each case with its own adaptive steps.

    ``params``: ``K`` mappings of parameter overrides by name (each completed from the
    model's values, :meth:`~pog.compile.CompiledModel.parameter_vector`), or a ``(K, n_p)``
    array of whole parameter vectors in the order of ``parameter_names``. ``x0``: one
    initial state for every case (``{state: value}``, others 0, or an array of ``n``), or
    ``K`` of them (a list of mappings, or a ``(K, n)`` array). ``inputs``:
    ``{input: number}``, or ``{input: [K numbers]}`` for one value per case: inputs are
    constant in time. The output grid (``t_eval`` or every ``dt_out`` s, ``t1`` last) is
    required and shared by every case. ``rtol``, ``atol``, ``max_step``, ``first_step``,
    ``max_steps`` (right-hand-side evaluations, per case) and ``energy`` (integrate the
    powers ``∫P dt`` for the energy balance of :meth:`BatchResult.case`) as in
    :func:`pog.simulate`. ``max_events`` is accepted for symmetry (a batch has no events).

    A case that fails (step size too small, non-finite values, the ``max_steps`` budget)
    is recorded in ``status`` / ``errors`` with the time and the offending states, and the
    other cases go on. What cannot be batched raises :class:`~pog.errors.BatchError`.
    """
    check_batchable(model, method=method, inputs=inputs,
                    options={"t_eval": t_eval, "dt_out": dt_out})
    cm = model
    if events:
        raise BatchError("events (ZeroCrossing / Scheduled) cannot run in a batch: they are "
                         "Python functions called during the run", where="events",
                         hint=_USE_SIMULATE)
    K, P = _parameter_cases(cm, params)
    x0_cases = _state_cases(x0)
    K = _per_case(x0_cases, K, "x0")
    K, U = _input_cases(cm, inputs, K)
    # what every case shares, validated as for pog.simulate (one case's values stand in)
    problem = Problem.build(cm, t_span, None, inputs=dict(zip(cm.input_names, U[0])),
                            t_eval=t_eval, dt_out=dt_out, energy=energy, method=method,
                            rtol=rtol, atol=atol, max_step=max_step, first_step=first_step,
                            max_steps=max_steps, max_events=max_events)
    refused: dict[int, ParameterError] = {}
    if U.shape[0] != K:
        U = np.repeat(U[:1], K, axis=0)
    if P is None:
        P = np.repeat(problem.p[None, :], K, axis=0)
    else:  # new values meet the physical checks of derive, case by case
        w0 = problem.signals.w_of(problem.w0, problem.t0)
        for k, pk in enumerate(P):
            try:
                check_physics(cm, pk, w0, problem.t0, U[k])
            except ParameterError as exc:
                refused[k] = exc
    Z0 = np.zeros((K, problem.n + problem.npw))
    if x0_cases is not None:
        for k, xk in enumerate(x0_cases):
            Z0[k, :problem.n] = initial_state(cm, xk)
    else:
        Z0[:, :problem.n] = initial_state(cm, x0)[None, :]
    if not refused:
        return _run_batch(problem, Z0, U, P)
    run = [k for k in range(K) if k not in refused]
    part = _run_batch(problem, Z0[run], U[run], P[run]) if run else None
    return _with_refused(problem, part, run, refused, BatchCases(Z0[:, :problem.n], U, P,
                                                                 [], [], []))


def _with_refused(problem: Problem, part: BatchResult | None, run: list[int],
                  refused: Mapping[int, ParameterError], cases: BatchCases) -> BatchResult:
    """The whole batch from the cases that ran (``part``, in the order of ``run``) and the
    cases refused before the run (their samples NaN, their error the refusal)."""
    cm = problem.compiled
    K = len(cases.p)
    if part is not None:
        t = part.t
    else:  # the times the kernel would have written
        grid = np.asarray(problem.grid, dtype=float)
        t = grid[(grid >= problem.t0) & (grid <= problem.t1)]
    Z = np.full((K, len(t), problem.n + problem.npw), np.nan)
    Y = np.full((K, len(t), len(cm.output_names)), np.nan)
    status = ["error"] * K
    errors: list[ModelError | None] = [refused.get(k) for k in range(K)]
    stats = [dict(method="rodas", backend=cm.backend, batch=True, refused=True)
             for _ in range(K)]
    if part is not None:
        Z[run], Y[run] = part._Z, part.y.transpose(0, 2, 1)
        for i, k in enumerate(run):
            status[k], errors[k], stats[k] = part.status[i], part.errors[i], part.stats[i]
    return BatchResult(problem, t, Z, Y, BatchCases(cases.x0, cases.u, cases.p, status,
                                                    errors, stats))


def _parameter_cases(cm, params) -> tuple[int | None, np.ndarray | None]:
    """The number of cases implied by ``params`` and their parameter vectors (K, n_p)."""
    if params is None:
        return None, None
    npar = len(cm.parameter_names)
    if isinstance(params, np.ndarray) or (len(params) and not isinstance(params[0], Mapping)):
        P = np.array(params, dtype=float)
        if P.ndim != 2 or P.shape[1] != npar:
            raise ParameterError(f"parameter vectors have shape {P.shape}, expected "
                                 f"(K, {npar})", where="params",
                                 hint="one row per case in the order of parameter_names, "
                                      "or a list of override mappings")
        return P.shape[0], P
    return len(params), np.array([cm.parameter_vector(o) for o in params], dtype=float)


def _state_cases(x0) -> list | None:
    """One initial state per case, when ``x0`` gives several (a list of mappings or a
    (K, n) array); None when one ``x0`` serves every case."""
    if x0 is None or isinstance(x0, Mapping):
        return None
    if isinstance(x0, (list, tuple)) and x0 and isinstance(x0[0], Mapping):
        return list(x0)
    arr = np.asarray(x0, dtype=float)
    return list(arr) if arr.ndim == 2 else None


def _input_cases(cm, inputs, K: int | None) -> tuple[int, np.ndarray]:
    """The number of cases and the constant inputs of each (K, m), or of all (1, m)."""
    m = len(cm.input_names)
    u_cases: dict[str, np.ndarray] = {}
    if inputs is not None:
        if not isinstance(inputs, Mapping):
            raise SignalError("inputs must be a mapping {input name: value}", where="inputs")
        unknown = [k for k in inputs if k not in cm.input_names]
        if unknown:
            raise SignalError(f"unknown input(s) {unknown}", where=", ".join(map(str, unknown)),
                              hint="inputs of this model: " + ", ".join(cm.input_names))
        for k, v in inputs.items():
            a = np.asarray(v, dtype=float)
            if a.ndim == 1:
                K = _per_case(a, K, f"input {k!r}")
            elif a.ndim != 0:
                raise SignalError(f"input {k!r}: give a number or one number per case",
                                  where=str(k))
            u_cases[k] = a
    missing = [k for k in cm.input_names if k not in u_cases]
    if missing:
        raise SignalError(f"no value for input(s) {', '.join(missing)}",
                          where=", ".join(missing),
                          hint="give every input a number (or one per case; 0 for none)")
    K = 1 if K is None else K
    if K < 1:
        raise BatchError("a batch needs at least one case", where="params")
    U = np.empty((K, m))
    for i, k in enumerate(cm.input_names):
        U[:, i] = u_cases[k]
    if not np.isfinite(U).all():
        bad = [k for i, k in enumerate(cm.input_names) if not np.isfinite(U[:, i]).all()]
        raise SignalError(f"input(s) {', '.join(bad)} not finite", where=", ".join(bad))
    return K, U


def _constant(value: np.ndarray):
    """A signal that is ``value`` at every time."""
    return lambda t: value


def _run_batch(problem: Problem, Z0: np.ndarray, U: np.ndarray, P: np.ndarray) -> BatchResult:
    """All cases in one call of ``pog_rodas_batch``; a failed case gets its located error."""
    cm, grid, t0, t1 = problem.compiled, problem.grid, problem.t0, problem.t1
    assert grid is not None  # check_batchable saw to it
    K, N = Z0.shape
    n, ny = cm.n, len(cm.output_names)
    band = cm.band_structure()
    at0 = int(bool(np.any(grid == t0)))
    grid_c = np.ascontiguousarray(grid[(grid > t0) & (grid <= t1)])
    tg = np.ascontiguousarray(np.concatenate([[t0], grid_c]) if at0 else grid_c)
    nt = len(tg)
    iopt, dopt = rodas.kernel_options(problem, band, False, 0)
    Zout = np.full((K, nt, N), np.nan)
    Yout = np.full((K, nt, max(ny, 1)), np.nan)
    status, count = np.zeros(K, dtype=np.int32), np.zeros(K, dtype=np.int32)
    tend, zend, stats_v = np.zeros(K), np.zeros((K, N)), np.zeros((K, 6))
    Z0c = np.ascontiguousarray(Z0, dtype=float)
    Uc = np.ascontiguousarray(U if U.shape[1] else np.zeros((K, 1)))
    Pc = np.ascontiguousarray(P if P.shape[1] else np.zeros((K, 1)))
    w = problem.w0
    wc = np.ascontiguousarray(w if len(w) else np.zeros(1))
    gc = grid_c if len(grid_c) else np.zeros(1)
    dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)

    def D(a):
        return a.ctypes.data_as(dp)

    def I(a):  # noqa: E743 - an int pointer
        return a.ctypes.data_as(ip)

    kernel = cm.kernel
    first_step = problem.options.first_step
    ret = kernel.rodas_batch(
        K, t0, t1, float(first_step) if first_step else 0.0, D(Z0c), D(Uc), D(wc), D(Pc),
        P.shape[1], I(iopt), D(dopt), I(band["iperm"]), I(band["jpos"]), I(band["lpos"]),
        I(kernel.L_rows), I(kernel.L_cols), D(gc), len(grid_c), D(tg), at0, I(band["L_iperm"]),
        I(band["L_lpos"]), I(band["sparse"]), D(Zout), D(Yout), int(ny > 0), I(status),
        I(count), D(tend), D(zend), D(stats_v))
    if ret == -4:
        raise SolverError(f"out of memory for a batch of {K} cases", time=t0,
                          hint="run smaller batches")
    errors: list[ModelError | None] = []
    st_list, stats = [], []
    for k in range(K):
        s = int(status[k])
        stats.append(dict(nfev=int(stats_v[k, 0]), njev=int(stats_v[k, 1]),
                          nsteps=int(stats_v[k, 2]), nrejected=int(stats_v[k, 3]),
                          nlu=int(stats_v[k, 4]), nlu_pivoting=int(stats_v[k, 5]),
                          band=(band["kl"], band["ku"]), sparse_lu=bool(band["sparse"][0]),
                          method="rodas", backend=cm.backend, batch=True))
        if s == 0:
            errors.append(None)
            st_list.append("ok")
            continue
        u_k = U[k].copy()
        probe = Probe(cm, P[k], _constant(u_k), _constant(w))
        errors.append(rodas.failure(probe, s, float(tend[k]), zend[k, :n].copy(),
                                    max_steps=problem.options.max_steps))
        st_list.append("error")
    return BatchResult(problem, tg.copy(), Zout, Yout[:, :, :ny],
                       BatchCases(Z0[:, :n].copy(), U, P, st_list, errors, stats))
