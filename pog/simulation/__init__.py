"""Simulation of compiled POG models: ``L(t) ẋ = A x + B u + n(t, x, u)`` with events,
named results and an energy balance.

The pieces, each in its own module:

* :mod:`~pog.simulation.problem`: the frozen, validated numeric :class:`Problem` of a run
  (time span, initial state, parameters, inputs, time-varying parameters, events, output
  grid, :class:`SolverOptions`), built by one constructor for every entry point;
* :mod:`~pog.simulation.events`: :class:`ZeroCrossing`, :class:`Scheduled` and the one
  :class:`EventHandler` that implements resets, terminal events, the control blocks'
  discrete updates, the schedule and storm detection for every solver;
* the solvers, one module per family behind one interface (:mod:`~pog.simulation.driver`):
  :mod:`~pog.simulation.rodas` (compiled Rodas4), :mod:`~pog.simulation.scipy_ivp`
  (scipy's Radau, BDF, LSODA, RK45), :mod:`~pog.simulation.trapezoidal` (fixed step);
* :mod:`~pog.simulation.result`: :class:`Result`, :class:`EnergyBalance`;
* :mod:`~pog.simulation.batch`: many parameter vectors in one compiled call.

Energy accounting integrates the power of every source and dissipative element as extra
quadrature states, so that every run reports ``∫P_in dt (+ ∫P_exch dt) = ΔE + ∫P_diss dt``
and its closure error.
"""

from .batch import BATCH_OPTIONS, BatchResult, check_batchable, simulate_batch
from .events import EventHandler, EventRecord, Scheduled, ZeroCrossing
from .problem import METHODS, OPTIONS, Problem, SolverOptions, check_options, initial_state
from .result import EnergyBalance, Result
from .registry import SOLVERS, register_solver
from .driver import run, simulate

__all__ = ["simulate", "run", "register_solver", "Problem", "SolverOptions", "METHODS", "OPTIONS", "SOLVERS",
           "check_options", "initial_state", "Result", "EnergyBalance", "ZeroCrossing",
           "Scheduled", "EventRecord", "EventHandler", "simulate_batch", "BatchResult",
           "BATCH_OPTIONS", "check_batchable"]
