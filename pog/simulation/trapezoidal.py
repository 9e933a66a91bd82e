"""The fixed-step trapezoidal rule: ``L(t₁)(x₁ − x₀) = dt/2 (r(t₀, x₀) + r(t₁, x₁))``,
solved by Newton's method with the exact Jacobian, the same steps every run (real-time and
hardware-in-the-loop use). With the C backend whole chunks of steps run in the compiled
kernel (``pog_trap``); events take effect at the end of the step in which they occur, so
the step sequence never depends on the solution."""

from __future__ import annotations

import ctypes
import math
import time
from typing import Any

import numpy as np

from ..errors import SolverError
from .diagnostics import Budget, Probe
from .events import EventHandler
from .result import Trajectory

__all__ = ["run"]

#: steps per call of the compiled kernel, so that Ctrl-C loses at most one chunk
CHUNK = 1000

_TRAP_FAILURES = {1: "the Newton matrix L − dt/2 J is singular", 2: "the state is not finite",
                  3: "Newton's method did not converge", 4: "out of memory"}


class _PythonStep:
    """One trapezoidal step in Python by Newton's method with the exact Jacobian; a
    constant linear model is factorised once (until :meth:`invalidate`)."""

    def __init__(self, cm: Any, p: np.ndarray, dt: float):
        self.cm, self.p, self.dt = cm, p, dt
        self.fact: Any = None
        self.reuse = cm.jac_const and cm.L_const

    def invalidate(self) -> None:
        self.fact = None

    def step(self, ta: float, xa: np.ndarray, h: EventHandler) -> np.ndarray | None:
        cm, p, dt = self.cm, self.p, self.dt
        tb = ta + dt
        ub, wb = h.u_of(tb), h.w_of(tb)
        r0 = cm.residual(ta, xa, h.u_of(ta), p, h.w_of(ta))
        L = cm.L(tb, p, wb)
        x1 = np.array(xa, dtype=float)
        if self.fact is None or not self.reuse:
            M = L - 0.5 * dt * cm.jacobian_residual(tb, x1, ub, p, wb)
            if cm.sparse:
                import scipy.sparse.linalg as spl
                self.fact = ("splu", spl.splu(M.tocsc()))
            else:
                import scipy.linalg as sla
                self.fact = ("lu", sla.lu_factor(M))
        for _ in range(20):
            res = 0.5 * dt * (r0 + cm.residual(tb, x1, ub, p, wb)) - L @ (x1 - xa)
            dx = cm.solve(self.fact, res)
            x1 = x1 + dx
            if not np.all(np.isfinite(x1)):
                return None
            if cm.jac_const or np.max(np.abs(dx)) <= 1e-12 * (1.0 + np.max(np.abs(x1))):
                return x1
        return None


class _Grid:
    """The fixed grid ``T`` with the states ``X`` (n, N), power integrals ``Q`` and the
    discrete values ``W`` at every step, filled as the run goes."""

    def __init__(self, problem: Any, handler: EventHandler):
        opts = problem.options
        self.dt = float(opts.dt)
        self.nsteps = int(round((problem.t1 - problem.t0) / self.dt))
        if self.nsteps > opts.max_steps:
            raise SolverError(f"{self.nsteps} fixed steps exceed max_steps = "
                              f"{opts.max_steps}", time=problem.t0, hint="raise max_steps or dt")
        self.T = problem.t0 + self.dt * np.arange(self.nsteps + 1)
        self.X = np.empty((problem.n, self.nsteps + 1))
        self.X[:, 0] = problem.x0
        self.Q = np.zeros((problem.npw, self.nsteps + 1))
        self.W = np.repeat(handler.w[:, None], self.nsteps + 1, axis=1)
        self.reached = 0  # the last step whose state (and energy) is computed

    def step_of(self, t: float) -> int:
        """The step at whose end an event at ``t`` takes effect."""
        return int(math.ceil((t - self.T[0]) / self.dt - 1e-9))

    def keep(self, out: Trajectory, k: int) -> None:
        out.add(self.T[:k + 1], np.vstack([self.X[:, :k + 1], self.Q[:, :k + 1]]),
                self.W[:, :k + 1])


class _FixedRun:
    """One fixed-step run: the grid, the step (Python or compiled) and the events."""

    def __init__(self, problem: Any, handler: EventHandler, progress: Any):
        self.pb, self.h, self.progress = problem, handler, progress
        self.cm, self.p = problem.compiled, problem.p
        self.g = _Grid(problem, handler)
        self.probe = Probe(self.cm, self.p, handler.u_of, handler.w_of)
        self.use_c = self.cm.kernel is not None and handler.n_user == 0
        self.solver = None if self.use_c else _PythonStep(self.cm, self.p, self.g.dt)
        self.stats = dict(nsteps=self.g.nsteps, nfev=0, njev=0)
        self.wall0 = time.perf_counter()

    def python_steps(self, k: int, k_stop: int, g_prev: np.ndarray | None) -> int:
        """Steps from ``k`` towards ``k_stop`` in Python; stops early at the step in which a
        crossing function changes sign. Returns the step reached."""
        h, g, npw = self.h, self.g, self.pb.npw
        T, X, Q = g.T, g.X, g.Q
        assert self.solver is not None  # the Python step runs when the kernel does not
        while k < k_stop:
            try:
                x1 = self.solver.step(T[k], X[:, k], h)
            except (ValueError, FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError):
                x1 = None  # a non-finite Newton matrix: diagnosed below
            if x1 is None:
                raise self.probe.nonfinite(T[k], X[:, k]) or \
                    self.probe.nonfinite(T[k + 1], X[:, k]) or \
                    SolverError("Newton iteration of the trapezoidal rule did not converge",
                                time=float(T[k]), states=self.probe.offending(T[k], X[:, k]),
                                hint="reduce dt")
            X[:, k + 1] = x1
            if npw:
                Q[:, k + 1] = Q[:, k] + 0.5 * g.dt * (self._power(T[k], X[:, k]) +
                                                      self._power(T[k + 1], x1))
            k += 1
            g.reached = k
            if g_prev is not None:
                g1 = h.g(T[k], x1)
                if any(h.crossed(a, b, c.direction)
                       for a, b, c in zip(g_prev, g1, h.crossings)):
                    break
                g_prev = g1
            if k % 1000 == 0:
                self.check_wall(k)
            if k % 2000 == 0:
                self.progress.update(T[k])
        return k

    def check_wall(self, k: int) -> None:
        """Stop (a :class:`Budget`) once the run has taken more than ``max_wall_time``;
        ``k`` is the step reached, whose samples are kept."""
        max_wall = self.pb.options.max_wall_time
        if max_wall is not None and time.perf_counter() - self.wall0 > max_wall:
            t = float(self.g.T[k])
            raise Budget(f"wall time above {max_wall:g} s", SolverError(
                f"simulation stopped: wall time above {max_wall:g} s", time=t,
                states=self.probe.offending(t, self.g.X[:, k]),
                hint="raise max_wall_time or dt"))

    def _power(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.cm.power_point(t, x, self.h.u_of(t), self.p, self.h.w_of(t))

    def c_steps(self, k0: int, k1: int) -> int:
        """Steps ``k0`` → ``k1`` in the compiled kernel (or to a step where a block event
        function changed sign); returns the step reached."""
        cm, p, npw, h, g = self.cm, self.p, self.pb.npw, self.h, self.g
        kernel = cm.kernel
        n, m, nw = cm.n, len(cm.input_names), len(cm.runtime_names)
        ksteps = k1 - k0
        Tg = g.T[k0:k1 + 1]
        U, W = self._signals(Tg, m, nw)
        Xo = np.empty((ksteps + 1, n))
        x0 = np.ascontiguousarray(g.X[:, k0])
        pv = np.ascontiguousarray(p if len(p) else np.zeros(1))
        info = np.zeros(1, dtype=np.int32)
        band = cm.band_structure()
        bandv = np.array([band["kl"], band["ku"]], dtype=np.int32)
        dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
        flags = (1 if (cm.jac_const and cm.L_const) else 0) | (2 if cm.jac_const else 0) | \
            (4 if h.crossings else 0)
        ret = kernel.trap(float(Tg[0]), g.dt, ksteps, x0.ctypes.data_as(dp),
                          U.ctypes.data_as(dp), m if m else 1, W.ctypes.data_as(dp),
                          nw if nw else 1, pv.ctypes.data_as(dp), Xo.ctypes.data_as(dp),
                          kernel.L_rows.ctypes.data_as(ip), kernel.L_cols.ctypes.data_as(ip),
                          bandv.ctypes.data_as(ip), band["iperm"].ctypes.data_as(ip),
                          band["jpos"].ctypes.data_as(ip), band["lpos"].ctypes.data_as(ip),
                          20, 1e-12, flags, info.ctypes.data_as(ip))
        if ret < 0:
            s = -ret - 1
            raise SolverError("trapezoidal step failed: " +
                              _TRAP_FAILURES.get(int(info[0]), "error"), time=float(Tg[s]),
                              states=self.probe.offending(Tg[s], Xo[s]),
                              hint="reduce dt, or check the parameter values")
        done = int(ret)
        g.X[:, k0:k0 + done + 1] = Xo[:done + 1].T
        if npw:
            # powers at the grid points (vectorised), integrated by the same trapezoidal rule
            tt = Tg[:done + 1]
            # (in the compiled library: one pass, no Piecewise evaluated branch by branch)
            Pw = cm.evaluate_all((1,), tt, Xo[:done + 1].T,
                                 U[:done + 1].T[:m] if m else np.zeros((0, done + 1)), p,
                                 W[:done + 1].T[:nw] if nw else np.zeros((0, done + 1)))[0]
            inc = 0.5 * (tt[1:] - tt[:-1]) * (Pw[:, 1:] + Pw[:, :-1])
            g.Q[:, k0 + 1:k0 + done + 1] = g.Q[:, k0:k0 + 1] + np.cumsum(inc, axis=1)
        self.stats["nfev"] += done
        g.reached = k0 + done
        return k0 + done

    def _signals(self, Tg: np.ndarray, m: int, nw: int) -> tuple[np.ndarray, np.ndarray]:
        """The inputs (N, m) and run-time values (N, nw) at the grid times ``Tg``: one row
        repeated when they are constant (no Python call per step), else one call each."""
        h, sig, N = self.h, self.pb.signals, len(Tg)
        if not m:
            U = np.zeros((N, 1))
        elif sig.u_constant:
            U = np.repeat(np.asarray(sig.u_value, dtype=float).reshape(1, m), N, axis=0)
        else:
            U = np.array([h.u_of(t) for t in Tg]).reshape(N, m)
        if not nw:
            W = np.zeros((N, 1))
        elif not sig.time_varying:
            W = np.repeat(h.w.reshape(1, nw), N, axis=0)
        else:
            W = np.array([h.w_of(t) for t in Tg]).reshape(N, nw)
        return np.ascontiguousarray(U), np.ascontiguousarray(W)

    def check_finite(self, k: int, k_done: int) -> None:
        g = self.g
        block = g.X[:, k:k_done + 1]
        if np.isfinite(block).all():
            return
        j = k + int(np.argmin(np.isfinite(block).all(axis=0)))
        raise self.probe.nonfinite(g.T[j], g.X[:, j]) or \
            self.probe.nonfinite(g.T[j - 1], g.X[:, j - 1]) or \
            SolverError("non-finite state", time=float(g.T[j]), hint="reduce dt")

    def fire_crossings(self, k: int, g_prev: np.ndarray) -> bool:
        """Fire every crossing whose function changed sign during step ``k``; True if a
        terminal one ends the run."""
        h, g = self.h, self.g
        g1 = h.g(g.T[k], g.X[:, k])
        stop = False
        for j, (a, b, c) in enumerate(zip(g_prev, g1, h.crossings)):
            if h.crossed(a, b, c.direction):
                x, ends = h.fire(j, float(g.T[k]), g.X[:, k].copy())
                g.X[:, k] = x
                stop = stop or ends
        return stop

    def run(self, out: Trajectory) -> dict:
        h, g = self.h, self.g
        queue = [(g.step_of(e.time), e) for e in h.schedule
                 if 0 < g.step_of(e.time) <= g.nsteps]
        g_prev = h.g(g.T[0], g.X[:, 0]) if h.crossings else None
        k = 0
        try:
            while k < g.nsteps:
                k_stop = queue[0][0] if queue else g.nsteps
                k_done = self.c_steps(k, min(k_stop, k + CHUNK)) if self.use_c else \
                    self.python_steps(k, k_stop, g_prev)
                g.W[:, k + 1:k_done + 1] = h.w[:, None]
                self.check_finite(k, k_done)
                k = g.reached = k_done
                if self.use_c:
                    self.check_wall(k)
                if g_prev is not None:
                    if self.fire_crossings(k, g_prev):
                        g.keep(out, k)
                        return self.stats
                    g_prev = h.g(g.T[k], g.X[:, k])
                while queue and queue[0][0] <= k:
                    g.X[:, k] = h.fire_scheduled(queue.pop(0)[1], g.X[:, k].copy(), at=g.T[k])
                    if self.solver is not None:
                        self.solver.invalidate()
                    if g_prev is not None:
                        g_prev = h.g(g.T[k], g.X[:, k])
        except (KeyboardInterrupt, Budget):
            g.W[:, k + 1:g.reached + 1] = h.w[:, None]
            g.keep(out, g.reached)
            raise
        g.keep(out, g.nsteps)
        return self.stats


def run(problem: Any, handler: EventHandler, out: Trajectory, progress: Any) -> dict:
    """Integrate ``problem`` with the fixed-step trapezoidal rule (step ``options.dt``),
    firing events at the ends of steps through ``handler``; the samples go to ``out``."""
    return _FixedRun(problem, handler, progress).run(out)
