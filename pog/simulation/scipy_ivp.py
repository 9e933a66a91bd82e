"""The scipy routes: ``Radau``, ``BDF``, ``LSODA`` (stiff, with the exact Jacobian
``∂ẋ/∂x = L⁻¹ ∂r/∂x``, sparse for large models) and ``RK45`` (explicit) of
:func:`scipy.integrate.solve_ivp`, integrated segment by segment between scheduled events,
restarted after each zero crossing that stops the integration."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..errors import ModelError, SolverError
from .diagnostics import Budget, Probe
from .events import EventHandler
from .result import Trajectory

__all__ = ["run", "METHODS"]

METHODS = ("Radau", "BDF", "LSODA", "RK45")

_STIFF_HINT = ("the model may be stiff (use method='Radau' or 'BDF'), raise max_steps / "
               "max_wall_time, or check for a chattering event")


def _recording_method(name: str, log: list):
    """The scipy solver class ``name``, recording each accepted step ``(t, y)`` in ``log``
    (so that an interrupted segment keeps what it computed)."""
    import scipy.integrate as si

    base: Any = getattr(si, name)

    class Recording(base):  # a class chosen at run time
        def step(self):
            msg = super().step()
            if self.status != "failed":
                log.append((float(self.t), np.array(self.y, dtype=float)))
            return msg

    Recording.__name__ = name
    return Recording


class _Functions:
    """``f(t, z)`` and ``∂f/∂z`` of the augmented state ``z = (x, ∫P dt)`` for solve_ivp,
    counting evaluations against the budgets and remembering the first non-finite one."""

    def __init__(self, problem: Any, handler: EventHandler, progress: Any):
        self.cm, self.p, self.h = problem.compiled, problem.p, handler
        self.n, self.npw = problem.n, problem.npw
        self.max_steps = problem.options.max_steps
        self.max_wall = problem.options.max_wall_time
        self.progress = progress
        self.wall0 = time.perf_counter()
        self.nfev = self.njev = 0
        self.bad: tuple[float, np.ndarray] | None = None

    def _count(self, t: float) -> None:
        self.nfev += 1
        if self.nfev > self.max_steps:
            raise Budget(f"more than {self.max_steps} right-hand-side evaluations")
        self.check_wall()
        if self.nfev % 500 == 0:
            self.progress.update(t)

    def check_wall(self) -> None:
        """The wall-time budget, read at every evaluation of ``f`` or ``∂f/∂z`` (a clock
        read costs far less than either; a Newton iteration of a large model may take
        seconds, so a check every few hundred evaluations could overrun it by minutes)."""
        if self.max_wall is not None and time.perf_counter() - self.wall0 > self.max_wall:
            raise Budget(f"wall time above {self.max_wall:g} s")

    def fun(self, t: float, z: np.ndarray) -> np.ndarray:
        self._count(t)
        n, h = self.n, self.h
        u, w = h.u_of(t), h.w_of(t)
        if self.npw:
            out = np.empty(n + self.npw)
            out[:n] = self.cm.rhs(t, z[:n], u, self.p, w)
            out[n:] = self.cm.power_point(t, z[:n], u, self.p, w)
        else:
            out = self.cm.rhs(t, z, u, self.p, w)
        if self.bad is None and not np.isfinite(out).all():
            self.bad = (t, np.array(z[:n], dtype=float))
        return out

    def jac(self, t: float, z: np.ndarray):
        self.njev += 1
        self.check_wall()
        J = self.cm.jacobian(t, z[:self.n], self.h.u_of(t), self.p, self.h.w_of(t))
        if not self.npw:
            return J
        N = self.n + self.npw
        if self.cm.sparse:
            import scipy.sparse as sps
            return sps.block_diag([J, sps.csc_matrix((self.npw, self.npw))], format="csc")
        out = np.zeros((N, N))
        out[:self.n, :self.n] = J
        return out

    def nonfinite_error(self, t: float, z: np.ndarray) -> SolverError | None:
        probe = Probe(self.cm, self.p, self.h.u_of, self.h.w_of)
        err = probe.nonfinite(t, z[:self.n])
        if err is None and self.bad is not None:
            err = probe.nonfinite(*self.bad)
        return err


def _event_functions(handler: EventHandler, n: int) -> list:
    """The crossing functions in solve_ivp's form (``g(t, z)`` with ``direction`` and
    ``terminal`` attributes), in the order of ``handler.crossings``."""
    out = []
    for k, c in enumerate(handler.crossings):
        def g(t, z, k=k):
            return handler.g_one(k, t, z[:n])
        g.direction = c.direction  # type: ignore[attr-defined]  # solve_ivp reads these
        g.terminal = c.stops  # type: ignore[attr-defined]
        out.append(g)
    return out


def _failure(fns: _Functions, method: str, t: float, z: np.ndarray, steps: list,
             message: str, hint: str) -> SolverError:
    tf, zf = steps[-1] if steps else (t, z)
    err = fns.nonfinite_error(tf, zf)
    if err is not None:
        return err
    return SolverError(f"solver {method} {message}", time=tf,
                       states=fns.h.diagnose(tf, zf[:fns.n]), hint=hint)


class _Run:
    """One scipy run: the segments between scheduled times and stopping crossings."""

    def __init__(self, problem: Any, handler: EventHandler, out: Trajectory, progress: Any):
        self.pb, self.h, self.out = problem, handler, out
        self.method = problem.options.method
        self.n, N = problem.n, problem.n + problem.npw
        self.fns = _Functions(problem, handler, progress)
        self.steps: list = []  # the accepted steps of the segment being solved
        self.solver = _recording_method(self.method, self.steps)
        self.events = _event_functions(handler, self.n)
        opts = problem.options
        self.atol = np.full(N, opts.atol)
        self.atol[self.n:] = max(opts.atol, 1e-12)
        self.kw: dict[str, Any] = dict(rtol=opts.rtol, atol=self.atol, max_step=opts.max_step)
        if self.method != "RK45":
            self.kw["jac"] = self.fns.jac
        if opts.first_step is not None:
            self.kw["first_step"] = opts.first_step
        self.nsteps = 0
        self.started = False  # a sample has been kept (the grid's t0 then is not again)

    def segment(self, t: float, z: np.ndarray, t_next: float):
        from scipy.integrate import solve_ivp

        grid = self.pb.grid
        seg_eval = None
        if grid is not None:
            lo = (grid > t) if self.started else (grid >= t)
            seg_eval = np.append(grid[lo & (grid < t_next)], t_next)
        self.steps.clear()
        try:
            sol = solve_ivp(self.fns.fun, (t, t_next), z, method=self.solver,
                            events=self.events or None, t_eval=seg_eval, dense_output=False,
                            **self.kw)
        except Budget as exc:
            self.interrupted(t, z)  # the accepted steps go into the partial result
            tf, zf = self.steps[-1] if self.steps else (t, z)
            raise Budget(str(exc), SolverError(
                f"simulation stopped: {exc}", time=tf, states=self.h.diagnose(tf, zf[:self.n]),
                hint=_STIFF_HINT)) from None
        except ModelError:
            raise
        except (ValueError, FloatingPointError, ZeroDivisionError, OverflowError,
                np.linalg.LinAlgError) as exc:
            raise _failure(self.fns, self.method, t, z, self.steps, f"failed: {exc}",
                           "check parameter values and the initial state") from None
        if sol.status == -1:
            tf = float(sol.t[-1]) if len(sol.t) else t
            zf = sol.y[:, -1] if sol.y.size else z
            raise _failure(self.fns, self.method, tf, zf, self.steps, f"failed ({sol.message})",
                           "the solution may blow up (check signs and parameter values), or "
                           "the model is stiff and needs 'Radau'/'BDF' or a smaller max_step")
        return sol

    def keep(self, sol, t_next: float, fired: int | None) -> None:
        """The segment's samples into the trajectory, with the discrete values they had."""
        grid = self.pb.grid
        t = np.asarray(sol.t, dtype=float)
        y = np.asarray(sol.y, dtype=float).reshape(-1, len(t))
        if grid is None:
            self.nsteps += len(t) - 1
        elif fired is None and len(t) and not np.any(grid == t_next):
            t, y = t[:-1], y[:, :-1]  # the segment end was only asked for to carry the state
        self.out.add(t, y, self.h.w)
        self.started = self.started or len(t) > 0
        self.steps.clear()  # kept in the trajectory now

    def passing_events(self, sol) -> None:
        for k, te in enumerate(sol.t_events or []):
            if self.events[k].terminal:
                continue
            for tk, yk in zip(te, sol.y_events[k]):
                self.h.passing(k, float(tk), yk[:self.n])

    def interrupted(self, t0: float, z0: np.ndarray) -> None:
        """Keep the accepted steps of the interrupted segment (on the grid, if one)."""
        if not self.steps:
            return
        ts = np.array([t0] + [a for a, _ in self.steps])
        ys = np.column_stack([z0] + [b for _, b in self.steps])
        grid = self.pb.grid
        if grid is not None:
            lo = (grid > t0) if self.started else (grid >= t0)
            tg = grid[lo & (grid <= ts[-1])]
            ys = np.array([np.interp(tg, ts, row) for row in ys]).reshape(len(z0), len(tg))
            ts = tg
        elif self.started:
            ts, ys = ts[1:], ys[:, 1:]
        self.out.add(ts, ys, self.h.w)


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


class OneBlasThread:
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


def run(problem: Any, handler: EventHandler, out: Trajectory, progress: Any) -> dict:
    """Integrate ``problem`` with scipy's ``problem.options.method``, firing events through
    ``handler`` and appending the samples to ``out``; returns the solver statistics."""
    with OneBlasThread(active=problem.n >= 100):
        return _run(problem, handler, out, progress)


def _run(problem: Any, handler: EventHandler, out: Trajectory, progress: Any) -> dict:
    r = _Run(problem, handler, out, progress)
    n, grid = r.n, problem.grid
    z = np.concatenate([problem.x0, np.zeros(problem.npw)])
    t, t1 = problem.t0, problem.t1
    queue = list(handler.schedule)
    seg = (t, z)
    try:
        while t < t1:
            seg = (t, z)
            t_next = queue[0].time if queue else t1
            sol = r.segment(t, z, t_next)
            fired, best = None, np.inf
            if sol.status == 1:
                for k, te in enumerate(sol.t_events):
                    if len(te) and r.events[k].terminal and te[-1] < best:
                        best, fired = te[-1], k
            r.keep(sol, t_next, fired)
            r.passing_events(sol)
            if fired is not None:
                te = float(sol.t_events[fired][-1])
                ze = np.array(sol.y_events[fired][-1], dtype=float)
                x, stop = handler.fire(fired, te, ze[:n])
                ze[:n] = x
                z, t = ze, te
                if stop:
                    break
                if grid is None:
                    out.add_point(te, ze, handler.w)
                continue
            z, t = sol.y[:, -1].copy(), t_next
            while queue and queue[0].time <= t:
                entry = queue.pop(0)
                z = z.copy()
                z[:n] = handler.fire_scheduled(entry, z[:n])
                if grid is None and entry.user is not None:
                    out.add_point(entry.time, z, handler.w)
    except KeyboardInterrupt:
        r.interrupted(*seg)
        raise
    return dict(nfev=r.fns.nfev, njev=r.fns.njev, nsteps=r.nsteps)
