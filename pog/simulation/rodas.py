"""The compiled Rosenbrock method: Rodas4 (Hairer & Wanner), an adaptive L-stable, stiffly
accurate method of order 4 (embedded order 3) with the exact Jacobian, whose whole loop
(stages, band or sparse LU of ``L/(hγ) − ∂r/∂x``, step-size control, dense output, event
location) runs in the model's C library (``pog_rodas``). This module drives it: segments
between scheduled times, restarts after events, inputs and user event functions called
back into Python only when they are Python functions."""

from __future__ import annotations

import ctypes
import time
from typing import Any

import numpy as np

from ..errors import ModelError, SolverError
from .diagnostics import BUDGET_HINT, Budget, Probe
from .events import EventHandler
from .result import Trajectory

__all__ = ["run", "choose", "kernel_options", "failure", "MAX_FLOPS"]

#: Above this cost of one band LU (floating-point operations) ``method="auto"`` prefers
#: scipy's sparse Radau to the compiled Rosenbrock method (a wide band is dense work).
MAX_FLOPS = 2e7

_FAILURES = {
    -1: ("step size too small", "the solution may blow up (check signs and parameter values), "
                                "or a discontinuity that is not an event forces tiny steps; "
                                "loosen rtol/atol or declare the switching as an event"),
    -2: ("the matrix L/(hγ) − ∂r/∂x is repeatedly singular",
         "check the parameter values (masses, inertias, compliances > 0)"),
    -4: ("out of memory", "use method='Radau' for this model"),
}


def choose(compiled: Any, method: str) -> str:
    """``"rodas"`` when the compiled kernel can run this model (``method`` "auto" or
    "rodas"), else ``"Radau"``."""
    if compiled.kernel is None:
        return "Radau"
    # one zero-crossing function per block event (what the kernel's event masks assume)
    functions = [d.function for d in compiled.discrete_events]
    if len(set(functions)) != len(functions):
        return "Radau"
    if method == "auto" and compiled.band_structure()["flops"] > MAX_FLOPS:
        return "Radau"
    return "rodas"


def kernel_options(problem: Any, band: dict, need_cb: bool, nint: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The integer and real options (``iopt``, ``dopt``) of ``pog_rodas`` for ``problem``
    (with the band structure ``band`` of its model, Python callbacks or not, ``nint``
    block event functions)."""
    compiled, options, t0, t1 = problem.compiled, problem.options, problem.t0, problem.t1
    grid_mode, npw = problem.grid is not None, problem.npw
    max_step = options.max_step
    hmax = float(max_step) if np.isfinite(max_step) else 10.0 * (t1 - t0)
    # L that reads no time and only discrete run-time values is constant within each kernel
    # call (calls end at every event and scheduled time, where the discrete values change):
    # the stages then need no solve with L(t) — for a full L one band LU per stage less
    tv_rows = {i for pair in compiled.time_varying.values() for i in pair}
    L_frozen = compiled.L_const or (not compiled.L_t and compiled.L_runtime is not None
                                    and not (set(compiled.L_runtime) & tv_rows))
    # ∂F/∂t: from the generated ∂r/∂t, ∂L/∂t, ∂P/∂t (2) when time enters only explicitly;
    # by differences (1) when inputs or parameters are Python functions of t
    nonauto = 0
    if need_cb or compiled.t_explicit:
        nonauto = 2 if (compiled.t_explicit and compiled.dt_symbolic and not need_cb) else 1
    iopt = np.array([band["kl"], band["ku"], npw, nonauto, int(compiled.jac_const),
                     int(L_frozen), int(compiled.L_diagonal), 2000, int(grid_mode), nint,
                     band["L_kl"], band["L_ku"]], dtype=np.int32)
    dopt = np.array([options.rtol, options.atol, max(options.atol, 1e-12), hmax,
                     float(options.max_steps)])
    return iopt, dopt


def failure(probe: Probe, status: int, t: float, x: np.ndarray, *, max_steps: int,
            first_bad: float | None = None) -> SolverError:
    """The located :class:`~pog.errors.SolverError` of a failed kernel call (status −1,
    −2, −3 the spent budget of ``max_steps`` evaluations, −4): what is not finite at
    ``(t, x)`` if anything (or at ``first_bad``, the first time an input was not), else
    the solver's reason and the states changing fastest."""
    if status == -3:
        return SolverError(f"simulation stopped: more than {max_steps} right-hand-side "
                           "evaluations", time=t, states=probe.offending(t, x),
                           hint=BUDGET_HINT)
    err = probe.nonfinite(t, x)
    if err is None and first_bad is not None:
        err = probe.nonfinite(first_bad, x)
    if err is not None:
        return err
    what, hint = _FAILURES.get(status, ("failed", "try method='Radau'"))
    return SolverError(f"solver rodas: {what}", time=t, states=probe.offending(t, x), hint=hint)


class _Kernel:
    """The buffers of one run of ``pog_rodas`` (their pointers are taken once) and the
    Python callbacks it calls: inputs and run-time values, and the user event functions."""

    def __init__(self, problem: Any, h: EventHandler):
        from ..compile import RODAS_CALLBACK

        cm = problem.compiled
        self.pb, self.h, self.cm = problem, h, cm
        n, N = problem.n, problem.n + problem.npw
        self.n, self.m, self.nw = n, len(cm.input_names), len(cm.runtime_names)
        self.band = band = cm.band_structure()
        self.ub, self.wb = np.zeros(max(self.m, 1)), np.zeros(max(self.nw, 1))
        self.failures: list[BaseException] = []
        self.first_bad: list[float] = []  # the first time an input or run-time value was not finite
        self.need_cb = (not problem.signals.u_constant) or bool(problem.signals.time_varying)
        no_callback = ctypes.cast(None, RODAS_CALLBACK)  # type: ignore[arg-type]  # NULL
        self.uw_cb = RODAS_CALLBACK(self._uw) if self.need_cb else no_callback
        self.nuser = h.n_user
        self.xbuf, self.gbuf = np.zeros(n), np.zeros(max(self.nuser, 1))
        self.ev_cb = RODAS_CALLBACK(self._ev) if self.nuser else no_callback
        self.nint = len(cm.event_names) if cm.discrete_events else 0
        # kernel event index → handler crossing index, and → the block event
        self.block_at = {d.function: h.n_user + i for i, d in enumerate(cm.discrete_events)}
        self.block_event = {d.function: d for d in cm.discrete_events}
        nev = self.nint + self.nuser
        self.evdir = np.zeros(max(nev, 1))
        self.evact = np.zeros(max(nev, 1), dtype=np.int32)
        for k, c in enumerate(h.crossings[:self.nuser]):
            self.evdir[self.nint + k], self.evact[self.nint + k] = c.direction, 1
        grid = problem.grid
        self.grid_c = np.ascontiguousarray(grid[(grid > problem.t0) & (grid <= problem.t1)]) \
            if grid is not None else np.zeros(1)
        self.cap = max(len(self.grid_c), 1) if grid is not None else 4096
        self.Tout, self.Zout = np.empty(self.cap), np.empty((self.cap, N))
        self.count, self.gidx = np.zeros(1, dtype=np.int32), np.zeros(1, dtype=np.int32)
        self.stats, self.evout = np.zeros(6), np.zeros(2)
        opts = problem.options
        self.tio = np.array([problem.t0, float(opts.first_step) if opts.first_step else 0.0])
        self.z = np.ascontiguousarray(np.concatenate([problem.x0, np.zeros(problem.npw)]))
        self.iopt, self.dopt = kernel_options(problem, band, self.need_cb, self.nint)
        self.pv = np.ascontiguousarray(problem.p if len(problem.p) else np.zeros(1))
        self.args = self._arguments()

    def _arguments(self) -> tuple:
        dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
        kernel, band = self.cm.kernel, self.band

        def P(a, kind=dp):
            return a.ctypes.data_as(kind)

        return (P(self.tio), P(self.z), P(self.ub), P(self.wb), self.uw_cb, self.ev_cb,
                P(self.xbuf), P(self.gbuf), self.nuser, P(self.pv), P(self.iopt, ip),
                P(self.dopt), P(band["iperm"], ip), P(band["jpos"], ip), P(band["lpos"], ip),
                P(kernel.L_rows, ip), P(kernel.L_cols, ip), P(self.evdir), P(self.evact, ip),
                P(self.grid_c), len(self.grid_c) if self.pb.grid is not None else 1,
                P(self.gidx, ip), P(self.Tout), P(self.Zout), self.cap, P(self.count, ip),
                P(self.stats), P(self.evout), P(band["L_iperm"], ip), P(band["L_lpos"], ip),
                P(band["sparse"], ip))

    def _uw(self, t: float) -> int:
        try:
            if self.m:
                self.ub[:self.m] = self.h.u_of(t)
            if self.nw:
                self.wb[:self.nw] = self.h.w_of(t)
            if not self.first_bad and not (np.isfinite(self.ub).all() and
                                           np.isfinite(self.wb).all()):
                self.first_bad.append(t)
            return 0
        except BaseException as exc:  # noqa: BLE001 - re-raised in Python below
            self.failures.append(exc)
            return 1

    def _ev(self, t: float) -> int:
        try:
            for k, f in enumerate(self.h.user_functions):
                self.gbuf[k] = float(f(t, self.xbuf))
            return 0
        except BaseException as exc:  # noqa: BLE001 - re-raised in Python below
            self.failures.append(exc)
            return 1

    def refresh_masks(self) -> None:
        """The block events' directions and whether their guards hold now."""
        for k in range(self.nint):
            d = self.block_event.get(k)
            if d is None:
                self.evact[k] = 0
                continue
            self.evdir[k] = d.direction
            self.evact[k] = int(d.active(self.h.w))

    def call(self, t: float, t_next: float) -> int:
        self.refresh_masks()
        if not self.need_cb:
            if self.m:
                self.ub[:self.m] = self.h.u_of(t)
            if self.nw:
                self.wb[:self.nw] = self.h.w
        return int(self.cm.kernel.rodas(float(t_next), *self.args))

    def fail(self, status: int) -> SolverError:
        t, x = float(self.tio[0]), self.z[:self.n]
        if status == -5:
            exc = self.failures[0] if self.failures else RuntimeError("callback failed")
            if isinstance(exc, KeyboardInterrupt):
                raise KeyboardInterrupt
            if isinstance(exc, ModelError):
                raise exc
            err = SolverError(f"an input, parameter or event function raised "
                              f"{type(exc).__name__}: {exc}", time=t,
                              hint="check the functions of t given in inputs / params / events")
            err.__cause__ = exc
            return err
        return failure(Probe(self.cm, self.pb.p, self.h.u_of, self.h.w_of), status, t, x,
                       max_steps=self.pb.options.max_steps,
                       first_bad=self.first_bad[0] if self.first_bad else None)

    def statistics(self) -> dict:
        s, band = self.stats, self.band
        return dict(nfev=int(s[0]), njev=int(s[1]), nsteps=int(s[2]), nrejected=int(s[3]),
                    nlu=int(s[4]), nlu_pivoting=int(s[5]), band=(band["kl"], band["ku"]),
                    sparse_lu=bool(band["sparse"][0]))


class _Output:
    """Moves the kernel's output buffer into the trajectory."""

    def __init__(self, k: _Kernel, out: Trajectory, grid_mode: bool):
        self.k, self.out, self.grid_mode, self.flushed = k, out, grid_mode, 0

    def flush(self) -> None:
        k = self.k
        c = int(k.count[0])
        if c > self.flushed:
            self.out.add(k.Tout[self.flushed:c], k.Zout[self.flushed:c].T, k.h.w)
        self.flushed = c
        if not self.grid_mode:  # every step: the buffer starts over
            k.count[0] = 0
            self.flushed = 0


def _segment(k: _Kernel, o: _Output, t: float, t_next: float, wall0: float,
             progress: Any) -> tuple[float, bool]:
    """Integrate to ``t_next``, firing the crossings met on the way; returns the time
    reached and whether a terminal event ended the run."""
    h, n, pb = k.h, k.n, k.pb
    max_wall = pb.options.max_wall_time
    while True:
        status = k.call(t, t_next)
        t = float(k.tio[0])
        o.flush()
        if status == -3:  # the max_steps budget: the samples so far are kept (flushed)
            raise Budget(f"more than {pb.options.max_steps} right-hand-side evaluations",
                         k.fail(status))
        if status < 0:
            raise k.fail(status)
        if status in (2, 3):  # the output buffer is full / a time slice is over
            progress.update(t)
            if max_wall is not None and time.perf_counter() - wall0 > max_wall:
                raise Budget(f"wall time above {max_wall:g} s", SolverError(
                    f"simulation stopped: wall time above {max_wall:g} s", time=t,
                    states=h.diagnose(t, k.z[:n]),
                    hint="raise max_wall_time, or check for a chattering event"))
            continue
        if status == 0:
            return t, False
        # status 1: an event at t with the state z (before any reset)
        e = int(k.evout[1])
        idx = k.block_at[e] if e < k.nint else e - k.nint
        x, stop = h.fire(idx, t, k.z[:n].copy())
        if stop:
            return t, True
        k.z[:n] = x
        if pb.grid is None:
            o.out.add_point(t, k.z, h.w)
        if t >= t_next:
            return t, False


def run(problem: Any, handler: EventHandler, out: Trajectory, progress: Any) -> dict:
    """Integrate ``problem`` with the compiled Rodas4 kernel, firing events through
    ``handler`` and appending the samples to ``out``; returns the solver statistics."""
    k = _Kernel(problem, handler)
    grid = problem.grid
    o = _Output(k, out, grid is not None)
    if grid is None or np.any(grid == problem.t0):
        out.add_point(problem.t0, k.z, handler.w)
    queue = list(handler.schedule)
    wall0 = time.perf_counter()
    t = problem.t0
    try:
        while t < problem.t1:
            t_next = queue[0].time if queue else problem.t1
            t, stop = _segment(k, o, t, t_next, wall0, progress)
            if stop:
                break
            t = t_next
            while queue and queue[0].time <= t:
                entry = queue.pop(0)
                k.z[:k.n] = handler.fire_scheduled(entry, k.z[:k.n].copy())
                if grid is None:
                    out.add_point(entry.time, k.z, handler.w)
    except KeyboardInterrupt:
        o.flush()
        raise
    return k.statistics()
