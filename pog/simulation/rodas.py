"""The compiled Rosenbrock methods: Rodas4 (Hairer & Wanner; ``method="rodas"``), an
adaptive L-stable, stiffly accurate method of order 4 (embedded order 3) with the exact
Jacobian, and Rodas5P (Steinebach 2023; ``method="rodas5p"``), order 5 (embedded 4) with
8 stages and the same one LU per step, whose whole loop (stages, band or sparse LU of
``L/(hγ) − ∂r/∂x``, step-size control, dense output, event location) runs in the model's
C library (``pog_rodas``). This module drives it: segments between scheduled times,
restarts after events, inputs and user event functions called back into Python only when
they are Python functions."""

from __future__ import annotations

import ctypes
import time
from typing import Any

import numpy as np

from ..compile import RODAS_CALLBACK, address
from ..errors import ModelError, SolverError
from .diagnostics import BUDGET_HINT, Budget, Probe
from .events import EventHandler
from .result import Trajectory

__all__ = ["run", "choose", "kernel_options", "failure", "MAX_FLOPS", "KERNEL_METHODS"]

#: the methods of the compiled kernel → their code in ``pog_rodas``'s ``iopt[13]``
KERNEL_METHODS = {"rodas": 0, "rodas5p": 1}

#: Keep the LUs of ``L(t)`` and of the Rosenbrock matrix while ``L``'s values repeat (a
#: gear ratio from a time table is constant on most of a cycle); False refactorises at
#: every stage, for comparison.
HOLD_L = True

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
    """``method`` (``"rodas"`` for "auto") when the compiled kernel can run this model
    (``method`` "auto", "rodas" or "rodas5p"), else ``"Radau"``."""
    if compiled.kernel is None:
        return "Radau"
    # one zero-crossing function per block event (what the kernel's event masks assume)
    functions = [d.function for d in compiled.discrete_events]
    if len(set(functions)) != len(functions):
        return "Radau"
    if method == "auto" and compiled.band_structure()["flops"] > MAX_FLOPS:
        return "Radau"
    return "rodas" if method == "auto" else method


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
                     band["L_kl"], band["L_ku"], int(HOLD_L),
                     KERNEL_METHODS.get(options.method, 0)], dtype=np.int32)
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


class _Workspace:
    """The arrays ``pog_rodas`` reads and writes for one shape of run (states with power
    integrals ``N``, inputs, run-time values, user and block events, parameters) with their
    addresses taken once, and the model's constant arrays (band, ordering, pattern of
    ``L``): kept in the kernel's pool and reused run after run, so that a run of a small
    model costs no ctypes pointer per array."""

    def __init__(self, cm: Any, N: int, nuser: int, nev: int, npar: int):
        band, kernel = cm.band_structure(), cm.kernel
        self.tio, self.z = np.zeros(2), np.zeros(N)
        self.ub = np.zeros(max(len(cm.input_names), 1))
        self.wb = np.zeros(max(len(cm.runtime_names), 1))
        self.xbuf, self.gbuf = np.zeros(int(cm.n)), np.zeros(max(nuser, 1))
        self.pv = np.zeros(max(npar, 1))
        self.iopt, self.dopt = np.zeros(14, dtype=np.int32), np.zeros(5)
        self.evdir = np.zeros(max(nev, 1))
        self.evact = np.zeros(max(nev, 1), dtype=np.int32)
        self.count, self.gidx = np.zeros(1, dtype=np.int32), np.zeros(1, dtype=np.int32)
        self.stats, self.evout = np.zeros(6), np.zeros(2)
        # the model's constant arrays, kept alive here behind their addresses
        self.constant = [np.ascontiguousarray(a, dtype=np.int32) for a in (
            band["iperm"], band["jpos"], band["lpos"], kernel.L_rows, kernel.L_cols,
            band["L_iperm"], band["L_lpos"], band["sparse"])]
        self.static = [address(a) for a in self.constant]
        a = {k: address(getattr(self, k)) for k in (
            "tio", "z", "ub", "wb", "xbuf", "gbuf", "pv", "iopt", "dopt", "evdir", "evact",
            "count", "gidx", "stats", "evout")}
        self.addr = a
        self.cap = 0
        self.Tout, self.Zout, self.N = np.empty(0), np.empty((0, N)), N
        self.grid = np.zeros(1)
        self.grid_addr = address(self.grid)

    def output(self, cap: int) -> None:
        """Output buffers for at least ``cap`` samples."""
        if cap > self.cap:
            self.cap = cap
            self.Tout, self.Zout = np.empty(cap), np.empty((cap, self.N))
            self.addr["Tout"], self.addr["Zout"] = address(self.Tout), address(self.Zout)

    def set_grid(self, grid: np.ndarray) -> None:
        """The output times inside the span (copied into the work space's own array)."""
        if len(grid) > len(self.grid):
            self.grid = np.zeros(len(grid))
            self.grid_addr = address(self.grid)
        self.grid[:len(grid)] = grid


_NULL: Any = None  # the NULL callback, made once


def _null_callback() -> Any:
    global _NULL
    if _NULL is None:
        _NULL = ctypes.cast(None, RODAS_CALLBACK)  # type: ignore[arg-type]
    return _NULL


class _Kernel:
    """One run of ``pog_rodas``: its work space (taken from the kernel's pool, given back by
    :meth:`release`) filled with the run's values, and the Python callbacks it calls:
    inputs and run-time values, and the user event functions."""

    def __init__(self, problem: Any, h: EventHandler):
        cm = problem.compiled
        self.pb, self.h, self.cm = problem, h, cm
        n, N = problem.n, problem.n + problem.npw
        self.n, self.m, self.nw = n, len(cm.input_names), len(cm.runtime_names)
        self.band = band = cm.band_structure()
        self.failures: list[BaseException] = []
        self.first_bad: list[float] = []  # the first time an input or run-time value was not finite
        self.need_cb = (not problem.signals.u_constant) or bool(problem.signals.time_varying)
        self.uw_cb = RODAS_CALLBACK(self._uw) if self.need_cb else _null_callback()
        self.nuser = h.n_user
        self.ev_cb = RODAS_CALLBACK(self._ev) if self.nuser else _null_callback()
        self.nint = len(cm.event_names) if cm.discrete_events else 0
        # kernel event index → handler crossing index, and → the block event
        self.block_at = {d.function: h.n_user + i for i, d in enumerate(cm.discrete_events)}
        self.block_event = {d.function: d for d in cm.discrete_events}
        nev = self.nint + self.nuser
        shape = (N, self.nuser, nev, len(problem.p))
        pool = cm.kernel.workspaces.setdefault(shape, [])
        try:
            ws = pool.pop()
        except IndexError:
            ws = _Workspace(cm, *shape)
        self.ws, self._pool = ws, pool
        self.ub, self.wb, self.xbuf, self.gbuf = ws.ub, ws.wb, ws.xbuf, ws.gbuf
        self.evdir, self.evact = ws.evdir, ws.evact
        self.evdir[:] = 0.0
        self.evact[:] = 0
        for k, c in enumerate(h.crossings[:self.nuser]):
            self.evdir[self.nint + k], self.evact[self.nint + k] = c.direction, 1
        grid = problem.grid
        if grid is not None:
            inside = grid[(grid > problem.t0) & (grid <= problem.t1)]
            ws.set_grid(inside)
            ngrid = len(inside)
            ws.output(max(ngrid, 1))
        else:
            ngrid = 1
            ws.output(4096)
        self.cap = max(ngrid, 1) if grid is not None else 4096
        self.Tout, self.Zout = ws.Tout, ws.Zout
        self.count, self.gidx = ws.count, ws.gidx
        self.count[0] = self.gidx[0] = 0
        self.stats, self.evout = ws.stats, ws.evout
        self.stats[:] = 0.0
        opts = problem.options
        self.tio = ws.tio
        self.tio[0] = problem.t0
        self.tio[1] = float(opts.first_step) if opts.first_step else 0.0
        self.z = ws.z
        self.z[:n] = problem.x0
        self.z[n:] = 0.0
        self.iopt, self.dopt = ws.iopt, ws.dopt
        self.iopt[:], self.dopt[:] = kernel_options(problem, band, self.need_cb, self.nint)
        if len(problem.p):
            ws.pv[:] = problem.p
        a, st = ws.addr, ws.static
        self.args = (a["tio"], a["z"], a["ub"], a["wb"], self.uw_cb, self.ev_cb, a["xbuf"],
                     a["gbuf"], self.nuser, a["pv"], a["iopt"], a["dopt"], st[0], st[1],
                     st[2], st[3], st[4], a["evdir"], a["evact"], ws.grid_addr, ngrid,
                     a["gidx"], a["Tout"], a["Zout"], self.cap, a["count"], a["stats"],
                     a["evout"], st[5], st[6], st[7])

    def release(self) -> None:
        """Give the work space back to the kernel's pool (the run is over)."""
        ws, self.ws = self.ws, None
        if ws is not None:
            self._pool.append(ws)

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
    """Integrate ``problem`` with the compiled Rosenbrock kernel (Rodas4, or Rodas5P for
    ``method="rodas5p"``), firing events through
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
    finally:
        stats = k.statistics()
        k.release()
    return stats
