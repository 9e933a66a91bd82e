"""Errors raised by pog.

Every error a user can provoke with a bad model, file or argument is a subclass of
:class:`ModelError`. Each names what is wrong (a node, a section, a parameter, a file
position) and, where one exists, what would be valid. The catalogue is ``docs/errors.md``.
"""

from __future__ import annotations

from typing import Any, Mapping

__all__ = [
    "ModelError",
    "DuplicateNameError",
    "UnknownNodeTypeError",
    "DanglingSectionError",
    "DoubleConnectionError",
    "OrientationError",
    "OpenPortError",
    "DependentStatesError",
    "AlgebraicLoopError",
    "DimensionError",
    "CoefficientError",
    "ExpressionError",
    "UnitError",
    "ParameterError",
    "ModelFileError",
    "ReductionError",
    "LinearityError",
    "SolverError",
    "SignalError",
    "GeometryError",
    "StudyError",
    "SimulationInterruptedError",
    "BatchError",
    "LockedError",
    "CompilerError",
    "FMUError",
]


class ModelError(Exception):
    """Base class of every error caused by the user's model, file or arguments.

    Attributes
    ----------
    where:
        The offending node, section, parameter or file position, as a short string.
    hint:
        What would be valid, or how to fix it (may be empty).
    """

    def __init__(self, message: str, *, where: str | None = None, hint: str | None = None):
        self.where = where
        self.hint = hint
        self.message = message
        text = message
        if hint:
            text = f"{text} ({hint})"
        super().__init__(text)


class DuplicateNameError(ModelError):
    """Two nodes, parameters, states or inputs share one name."""


class UnknownNodeTypeError(ModelError):
    """A model file asks for a node type pog does not know."""


class DanglingSectionError(ModelError):
    """A power section names a node that does not exist, or a node lacks a section it needs."""


class DoubleConnectionError(ModelError):
    """A section is given twice, joins a node to itself, or a one-section node has several."""


class OrientationError(ModelError):
    """Power orientation through a connection block or a port join is inconsistent."""


class OpenPortError(ModelError):
    """A port (a power section left open for composition) is still open at derivation."""


class DependentStatesError(ModelError):
    """Two energy stores (or a source and a store) impose the same power variable.

    Their states are not independent: a rigid connection, to be modelled by an elastic
    element in between or removed by a rigid reduction (:mod:`pog.reduce`).
    """


class AlgebraicLoopError(ModelError):
    """Static blocks feed each other without an energy store between them."""


class DimensionError(ModelError):
    """The sizes of a section's two ends, or of a gain matrix, do not match."""


class CoefficientError(ModelError):
    """An energy or dissipation coefficient is zero, negative, non-symmetric or malformed."""


class ExpressionError(ModelError):
    """An expression could not be parsed, or uses something the safe parser forbids."""


class UnitError(ModelError):
    """A value carries a unit pog does not know or of another dimension than its
    parameter's declared unit, or its text is malformed."""


class ParameterError(ModelError):
    """A parameter is unknown, declared twice, or given an invalid value."""


class ModelFileError(ModelError):
    """A model file is malformed; the message gives the file and, where known, line and column."""

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 column: int | None = None, hint: str | None = None):
        self.file, self.line, self.column = file, line, column
        loc = file or "<model>"
        if line is not None:
            loc += f":{line}"
            if column is not None:
                loc += f":{column}"
        super().__init__(f"{loc}: {message}", where=loc, hint=hint)


class ReductionError(ModelError):
    """A reduction cannot be applied as asked (rank loss, unknown element, bad choice of states)."""


class LinearityError(ModelError):
    """A linear (LTI) export was asked of a model with nonlinear terms or state-modulated gains."""


class SolverError(ModelError):
    """A simulation could not go on: the solver failed, or hit its step or time budget.

    ``time`` is where it stopped (s) and ``states`` the offending states by name (those
    changing fastest, or not finite), with their values. ``partial`` is the
    :class:`pog.Result` computed up to ``time`` when a budget (``max_steps``,
    ``max_wall_time``) stopped the run (``partial.stats["stopped"]`` says which), else None.
    """

    def __init__(self, message: str, *, time: float | None = None,
                 states: Mapping[str, float] | None = None, hint: str | None = None,
                 partial: Any = None):
        self.time = time
        self.states = dict(states or {})
        self.partial = partial
        where = f"t = {time:.9g} s" if time is not None else None
        if self.states:
            listed = ", ".join(f"{k} = {v:.6g}" for k, v in list(self.states.items())[:6])
            message = f"{message} at t = {time:.9g} s; offending states: {listed}"
        elif time is not None:
            message = f"{message} at t = {time:.9g} s"
        super().__init__(message, where=where, hint=hint)


class SignalError(ModelError):
    """A control block, signal or input is malformed or connected wrongly."""


class GeometryError(ModelError):
    """A gear set's radii contradict each other (a planet's axis distance, ``R 1 ≠ 0`` on a
    carrier's meshes); the message names the relation and both values."""


class StudyError(ModelError):
    """A study is malformed (its space, case, metrics, executor or result store), or its
    executor cannot run (a missing optional dependency, a dead worker)."""


class LockedError(ModelError):
    """Another process is writing the output folder or the study store (its lock file
    names that process): a second writer is refused at once, before it writes anything.
    A lock left by a process that died is taken over (:mod:`pog.io.lock`)."""


class BatchError(ModelError):
    """A model, an input or an option cannot run in a batch (:func:`pog.simulate_batch`, a
    batched :class:`pog.study.ModelCase`): it needs Python during the run (inputs or
    time-varying parameters given as functions, events, block events), or a solver other
    than the compiled Rosenbrock kernel. The message names it; run such cases with
    :func:`pog.simulate`, one call per case."""


class CompilerError(ModelError):
    """The C backend cannot build a model: no C compiler is found, ``$CC`` names one that
    cannot be run, or the build fails (the message gives the compiler's first error line).
    Raised by ``backend="c"``; ``backend="auto"`` warns instead and uses the numpy
    backend."""


class FMUError(ModelError):
    """A model, an input, a parameter or an event cannot be represented in an FMI unit
    (:func:`pog.export.to_fmu`): a Python function of time, a time-varying parameter without
    an expression of ``t``, an event whose function or reset is Python. The message names
    it; nothing has been written."""


class SimulationInterruptedError(SolverError):
    """A simulation was interrupted (Ctrl-C, :class:`KeyboardInterrupt`) before its end.

    ``time`` is the last time reached (s) and ``partial`` a :class:`pog.Result` of
    the samples computed up to there (``partial.stats["interrupted"]`` is True), or None
    when none could be kept.
    """

    def __init__(self, message: str, *, time: float | None = None, partial: Any = None,
                 hint: str | None = None):
        super().__init__(message, time=time, hint=hint, partial=partial)


# the short name reads better in ``except`` clauses; the catalogue lists the long one
