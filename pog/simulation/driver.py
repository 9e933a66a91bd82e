"""One run: :func:`simulate` builds the :class:`~pog.simulation.problem.Problem`, picks the
solver, lets it integrate with the one :class:`~pog.simulation.events.EventHandler`, and
turns the samples into a :class:`~pog.simulation.result.Result`.

A solver is a function ``run(problem, handler, out, progress) -> stats`` that integrates
``problem`` from ``t0`` to ``t1``, locates the crossings of ``handler.crossings`` and calls
``handler.fire`` / ``handler.passing`` / ``handler.fire_scheduled`` for them, appends its
samples to the :class:`~pog.simulation.result.Trajectory` ``out`` (keeping what it has when
interrupted by Ctrl-C, which it lets through) and returns its statistics. :data:`SOLVERS`
(:mod:`pog.simulation.registry`) maps each method to one; a new solver family is one more
module and one :func:`~pog.simulation.registry.register_solver` call.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any, Iterable, Mapping

import numpy as np

from ..errors import SimulationInterruptedError
from . import rodas, scipy_ivp, trapezoidal
from .diagnostics import Budget, Probe, Progress
from .events import EventHandler, Scheduled, ZeroCrossing
from .problem import Problem, SolverOptions
from .registry import SOLVERS, register_solver
from .result import Result, Trajectory, make_result, resample

__all__ = ["simulate", "run"]

for _name, _solver in (("rodas", rodas.run), ("rodas5p", rodas.run),
                       ("fixed-trapezoidal", trapezoidal.run),
                       *((m, scipy_ivp.run) for m in scipy_ivp.METHODS)):
    register_solver(_name, _solver, replace=True)


def simulate(model: Any, t_span: tuple[float, float], x0: Any = None, *, inputs: Any = None,
             params: Mapping[str, Any] | None = None, method: str = "auto",
             rtol: float = 1e-6, atol: float = 1e-9, dt: float | None = None,
             max_step: float = np.inf, first_step: float | None = None,
             events: Iterable[ZeroCrossing | Scheduled] = (), t_eval: Any = None,
             dt_out: float | None = None, energy: bool = True,
             max_steps: int = 2_000_000, max_wall_time: float | None = None,
             progress: bool | None = None, backend: str = "auto",
             cache_dir: str | os.PathLike | None = None, p: np.ndarray | None = None,
             max_events: int = 10_000) -> Result:
    """Simulate ``model`` over ``t_span = (t0, t1)`` (s) from ``x0``: integrate
    ``L(t) ẋ = A x + B u + n(t, x, u)`` with events, and account for the energy.

    ``model``: a :class:`~pog.compile.CompiledModel`, a :class:`pog.Model` or a closed loop
    (compiled here, with ``backend``/``cache_dir``). ``x0``: ``{state name: value}``
    (others start at 0) or an array. ``inputs``: ``{input name: number | f(t)}`` (every
    input needs one) or one function of ``t`` returning all inputs. ``params``: overrides
    of the parameter values by name, and functions of ``t`` for time-varying parameters;
    ``p`` a ready parameter vector (:meth:`~pog.compile.CompiledModel.parameter_vector`).

    ``method``: one of :data:`~pog.simulation.problem.METHODS` — ``"rodas"``, the compiled
    Rodas4 (the default ``"auto"`` when the C backend is loaded and the model's band is
    narrow enough, else ``"Radau"``); ``"rodas5p"``, the compiled Rodas5P (order 5); ``"Radau"``, ``"BDF"``, ``"LSODA"``, ``"RK45"`` of
    scipy; ``"fixed-trapezoidal"`` with the step ``dt`` (s). ``rtol``/``atol`` for the
    variable-step ones. Output at ``t_eval``, or every ``dt_out`` seconds, else at every
    solver step (every ``dt`` for the fixed step). ``events``: :class:`ZeroCrossing` and
    :class:`Scheduled`. ``energy``: integrate the powers and report
    :attr:`Result.energy_balance`. The run stops with a
    :class:`~pog.errors.SolverError` (time, offending states, hint) when the solver
    fails or after ``max_steps`` right-hand-side evaluations or ``max_wall_time`` seconds
    (on every solver; its ``partial`` is then the :class:`Result` up to there), when a state, input or derivative is not finite (NaN/inf: the message names them), and
    at an event storm (more than ``max_events`` events, or more than 100 within 1e-9 s:
    a chattering switch). Ctrl-C (:class:`KeyboardInterrupt`) stops the run with a
    :class:`~pog.errors.SimulationInterruptedError` whose ``partial`` is the
    :class:`Result` computed so far (``partial.stats["interrupted"]`` is True). An output
    grid whose samples would take more memory than ``$POG_MAX_OUTPUT_MEMORY`` (default half
    the available memory, :mod:`pog.limits`) is refused before the run.
    """
    from ..compile import CompiledModel, compile_model

    # refuse bad options before a compilation that may take long
    options = SolverOptions(method=method, rtol=rtol, atol=atol, dt=dt, max_step=max_step,
                            first_step=first_step, max_steps=max_steps,
                            max_wall_time=max_wall_time, max_events=max_events)
    cm = model if isinstance(model, CompiledModel) else compile_model(
        model, backend=backend, cache_dir=cache_dir)
    resolved = _resolve(cm, method)
    if resolved != method:
        options = dataclasses.replace(options, method=resolved)
    problem = Problem.build(cm, t_span, x0, inputs=inputs, params=params, p=p,
                            events=events, t_eval=t_eval, dt_out=dt_out, energy=energy,
                            progress=progress, options=options)
    return run(problem, requested=method)


def _resolve(compiled: Any, method: str) -> str:
    """The solver that runs ``method`` for this model (``"auto"`` becomes ``"rodas"``, and
    it, ``"rodas"`` and ``"rodas5p"`` stay when the compiled kernel can run the model, else
    ``"Radau"``)."""
    return rodas.choose(compiled, method) if method in ("auto", *rodas.KERNEL_METHODS) \
        else method


def run(problem: Problem, *, requested: str | None = None) -> Result:
    """Integrate a :class:`~pog.simulation.problem.Problem` and return its
    :class:`Result` (what :func:`simulate` does once the problem is built); ``requested``
    is the method the user asked for, recorded in the stats when another one ran."""
    cm = problem.compiled
    requested = requested or problem.options.method
    method = _resolve(cm, problem.options.method)
    if method != problem.options.method:
        problem = problem.replace(options=dataclasses.replace(problem.options, method=method))
    handler = EventHandler(problem)
    handler.diagnose = Probe(cm, problem.p, handler.u_of, handler.w_of).offending
    out = Trajectory(problem.n)
    progress = Progress(problem.t0, problem.t1, problem.progress)
    wall0 = time.perf_counter()
    try:
        stats = SOLVERS[method](problem, handler, out, progress)
    except KeyboardInterrupt:
        stats = dict(interrupted=True, method=method, backend=cm.backend,
                     wall_time=time.perf_counter() - wall0)
        _interrupted(problem, handler, out, stats)
    except Budget as spent:
        stats = dict(stopped=str(spent), method=method, backend=cm.backend,
                     wall_time=time.perf_counter() - wall0)
        _stopped(problem, handler, out, stats, spent.error)
    finally:
        progress.close()
    stats.update(wall_time=time.perf_counter() - wall0, method=method, backend=cm.backend)
    if requested != method:
        stats["requested_method"] = requested
    return _result(problem, handler, out, stats)


def _result(problem: Problem, handler: EventHandler, out: Trajectory, stats: dict) -> Result:
    T, X, Q, W = out.arrays(problem.t0, np.concatenate([problem.x0, np.zeros(problem.npw)]),
                            handler.w)
    if problem.options.method == "fixed-trapezoidal" and problem.grid is not None:
        # only the grid times reached: a run stopped early (a terminal event, a budget,
        # Ctrl-C) has no samples after where it stopped, not its last state held
        reached = problem.grid[problem.grid <= T[-1] * (1 + 1e-12) + 1e-300]
        if len(reached):
            T, X, Q, W = resample(T, X, Q, W, reached)
    return make_result(problem, T, X, Q, W, handler.records, stats, handler.jumps)


def _stopped(problem: Problem, handler: EventHandler, out: Trajectory, stats: dict,
             error: Exception) -> None:
    """Raise ``error`` (a spent budget) with the samples computed so far as its
    ``partial`` :class:`Result` (``partial.stats["stopped"]`` says why)."""
    try:
        error.partial = _result(problem, handler, out, stats)  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - the budget error stands even without samples
        error.partial = None  # type: ignore[attr-defined]
    raise error from None


def _interrupted(problem: Problem, handler: EventHandler, out: Trajectory,
                 stats: dict) -> None:
    """Raise :class:`~pog.errors.SimulationInterruptedError` with what was computed."""
    try:
        partial = _result(problem, handler, out, stats)
    except Exception:  # noqa: BLE001 - keep the interruption, even without samples
        partial = None
    t_stop = out.last_time if out.last_time is not None else problem.t0
    raise SimulationInterruptedError(
        f"simulation interrupted (Ctrl-C) after {len(out)} samples of "
        f"({problem.t0:g}, {problem.t1:g}) s", time=t_stop, partial=partial,
        hint="the samples computed up to there are in the error's .partial "
             "(stats['interrupted'] is True); run again to get the whole span") from None
