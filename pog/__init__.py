"""pog: Power-Oriented Graphs in Python.

Build a power-oriented graph from typed blocks (:mod:`pog.graph`), derive its POG
state-space model ``L ẋ = A x + B u``, ``y = C x + D u`` (:func:`pog.derive`), reduce it,
compile and simulate it, and print it for a paper.
"""

from typing import TYPE_CHECKING

from .errors import *  # noqa: F401,F403
from .errors import __all__ as _errors_all
from .expr import TIME, parse_expression
from .graph import (EFFORT, FLOW, Capacitor, Connection, CoulombFriction, Damper,
                    EffortSource, FlowSource, Graph, Gyrator, Inductor, Inertia, Mass,
                    NonlinearStatic, Node, Parameter, Port, QuadraticDrag, Resistor, Conductor, Section,
                    Source, Spring, Static, Storage, Transformer, symbol_for)
from .symbolic import Model, PassivityReport, PowerBalance, StateSlot, derive
from .compile import CompiledModel, compile_model
from .blocks import (PI, ClosedLoop, Constant, Expression, FirstOrderLag, Gain, Hysteresis,
                     Lookup1D, Lookup2D, RateLimiter, Saturation, ScheduledSwitch, StateMachine,
                     Sum, TimeTable)
from .units import parse_quantity, to_si, unit_factor
from .simulation import (BatchResult, EnergyBalance, Problem, Result, Scheduled, SolverOptions,
                         ZeroCrossing, simulate, simulate_batch)

#: names imported on first use (PEP 562): model files, the reductions, the exports and
#: studies are a fifth of ``import pog`` and not needed to run a cached compiled model
_LAZY = {
    **dict.fromkeys(("example_path", "examples", "load_model", "loads_model"), "io"),
    **dict.fromkeys(("GearSet", "ReducedModel", "ReductionReport", "congruence",
                     "local_modes", "reduce_massless", "reduce_rigid", "switch_reset"),
                    "reduce"),
    **dict.fromkeys(("model_from_json", "numeric_matrices", "to_control", "to_json",
                     "to_latex", "to_scipy", "to_text"), "export"),
    **dict.fromkeys(("ModelCase", "Study", "grid", "samples"), "study"),
}

if TYPE_CHECKING:  # what the lazy names are, for type checkers and readers
    from . import study
    from .export import (model_from_json, numeric_matrices, to_control, to_json, to_latex,
                         to_scipy, to_text)
    from .io import example_path, examples, load_model, loads_model
    from .reduce import (GearSet, ReducedModel, ReductionReport, congruence, local_modes,
                         reduce_massless, reduce_rigid, switch_reset)
    from .study import ModelCase, Study, grid, samples


def __getattr__(name: str):
    import importlib

    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    elif name in ("study", "export", "reduce", "io"):
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'pog' has no attribute {name!r}")
    globals()[name] = value  # the next read finds it without this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


__version__ = "0.1.0"

# a library leaves the handlers of its log to the application (pog.progress.console_logging)
import logging as _logging

_logging.getLogger("pog").addHandler(_logging.NullHandler())

__all__ = [
    "Graph", "Node", "Section", "Parameter",
    "Storage", "Inertia", "Mass", "Inductor", "Capacitor", "Spring",
    "Static", "Damper", "Resistor", "Conductor", "NonlinearStatic", "CoulombFriction", "QuadraticDrag",
    "Connection", "Transformer", "Gyrator",
    "Source", "EffortSource", "FlowSource", "Port", "FLOW", "EFFORT", "symbol_for",
    "load_model", "loads_model", "examples", "example_path",
    "derive", "Model", "StateSlot", "PowerBalance", "PassivityReport",
    "congruence", "reduce_rigid", "reduce_massless", "local_modes", "switch_reset",
    "ReducedModel", "ReductionReport", "GearSet",
    "compile_model", "CompiledModel",
    "ClosedLoop", "Gain", "Sum", "Saturation", "PI", "FirstOrderLag", "RateLimiter",
    "Lookup1D", "Lookup2D", "TimeTable", "Hysteresis", "StateMachine", "ScheduledSwitch",
    "Constant", "Expression",
    "to_latex", "to_json", "to_text", "to_scipy", "to_control", "model_from_json",
    "numeric_matrices",
    "parse_quantity", "to_si", "unit_factor",
    "simulate", "Result", "EnergyBalance", "ZeroCrossing", "Scheduled",
    "simulate_batch", "BatchResult", "Problem", "SolverOptions",
    "study", "Study", "ModelCase", "grid", "samples",
    "parse_expression", "TIME", "__version__",
    *_errors_all,
]
