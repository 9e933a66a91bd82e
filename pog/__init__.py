"""pog: Power-Oriented Graphs in Python.

Build a power-oriented graph from typed blocks (:mod:`pog.graph`), derive its POG
state-space model ``L ẋ = A x + B u``, ``y = C x + D u`` (:func:`pog.derive`), reduce it,
compile and simulate it, and print it for a paper.
"""

from .errors import *  # noqa: F401,F403
from .errors import __all__ as _errors_all
from .expr import TIME, parse_expression
from .graph import (EFFORT, FLOW, Capacitor, Connection, CoulombFriction, Damper,
                    EffortSource, FlowSource, Graph, Gyrator, Inductor, Inertia, Mass,
                    NonlinearStatic, Node, Parameter, Port, QuadraticDrag, Resistor, Conductor, Section,
                    Source, Spring, Static, Storage, Transformer, symbol_for)
from .io import example_path, examples, load_model, loads_model
from .symbolic import Model, PassivityReport, PowerBalance, StateSlot, derive
from .reduce import (GearSet, ReducedModel, ReductionReport, congruence, local_modes,
                     reduce_massless, reduce_rigid, switch_reset)
from .compile import CompiledModel, compile_model
from .blocks import (PI, ClosedLoop, Constant, Expression, FirstOrderLag, Gain, Hysteresis,
                     Lookup1D, Lookup2D, RateLimiter, Saturation, ScheduledSwitch, StateMachine,
                     Sum, TimeTable)
from .export import (model_from_json, numeric_matrices, to_control, to_json, to_latex,
                     to_scipy, to_text)
from .units import parse_quantity, to_si, unit_factor
from .simulation import (BatchResult, EnergyBalance, Problem, Result, Scheduled, SolverOptions,
                         ZeroCrossing, simulate, simulate_batch)
from . import study
from .study import ModelCase, Study, grid, samples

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
