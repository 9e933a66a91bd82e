"""The solver registry: integration method name → solver function.

A solver is a function ``run(problem, handler, out, progress) -> stats`` (see
:mod:`pog.simulation.driver`). The built-in ones are registered when :mod:`pog.simulation` is
imported; :func:`register_solver` adds another, which ``method=`` then accepts everywhere.
"""

from __future__ import annotations

from typing import Any, Callable

from ..errors import ModelError
from ..names import check_name

__all__ = ["SOLVERS", "Solver", "register_solver", "methods"]

#: the solver interface: ``run(problem, handler, out, progress) -> stats``
Solver = Callable[[Any, Any, Any, Any], dict]

#: integration method → solver
SOLVERS: dict[str, Solver] = {}


def register_solver(name: str, solver: Solver, *, replace: bool = False) -> None:
    """Make ``solver`` the integration method ``name`` of :func:`pog.simulate`; an existing
    name is refused unless ``replace``."""
    if name != "fixed-trapezoidal":
        check_name(name, "solver")
    if name == "auto":
        raise ModelError("'auto' chooses among the solvers and cannot be one", where=name)
    if name in SOLVERS and not replace:
        raise ModelError(f"a solver {name!r} is registered already", where=name,
                         hint="pass replace=True to replace it, or choose another name")
    if not callable(solver):
        raise ModelError(f"solver {name!r} must be a function run(problem, handler, out, "
                         "progress) -> stats", where=name)
    SOLVERS[name] = solver


def methods() -> tuple[str, ...]:
    """The values ``method=`` takes: ``"auto"`` and every registered solver."""
    return ("auto", *SOLVERS)
