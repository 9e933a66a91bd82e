"""Time-varying parameters given as expressions of ``t``, compiled into the model.

A time-varying parameter ``f(t)`` is a run-time value ``w`` of the compiled model: the solver
asks Python for ``f(t)`` (and ``df/dt``) at every right-hand-side evaluation, which costs a
Python call each time inside the compiled loop. Given instead as an expression of ``t``
(``"1 + 0.5*sin(2*pi*t)"``, or a sympy expression in :data:`pog.TIME` and the model's
constant parameters), it is substituted into the system before code generation, like a
closed loop drives a parameter with a signal: ``f → expr(t)``, ``df/dt → d expr/dt`` (exact,
by sympy), in ``L``, the right-hand side, the outputs, the powers, energies and events.
The generated code then evaluates it with the rest, and no Python runs during the run.

The expression is structure (it is in the generated code and in the structure key): a new
expression is a new compilation, a cache hit when it was compiled before. Its numbers can
be kept as run-time data by writing them as constant parameters of the model
(``"r_0 + a_r*sin(w_r*t)"`` with ``r_0``, ``a_r``, ``w_r`` declared in the graph).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Mapping

import sympy as sp

from ..errors import ExpressionError, SignalError
from ..expr import TIME, parse_expression
from ..names import suggest
from .spec import SystemSpec, as_spec

__all__ = ["is_time_expression", "with_time_functions", "compile_time_functions",
           "compile_time_expressions"]


def is_time_expression(value: Any) -> bool:
    """Whether a ``params=`` value of a time-varying parameter (or an ``inputs=`` value) is
    an expression of ``t`` to compile (a text, or a sympy expression that is not a number),
    rather than a number or a Python function."""
    return isinstance(value, str) or (isinstance(value, sp.Basic) and not value.is_Number)


def time_expression(spec: SystemSpec, name: str, value: Any, where: str) -> sp.Expr:
    """``value`` (a text, parsed safely, or a sympy expression) as an expression of ``t``
    and the constant parameters of ``spec``; ``where`` names it in a
    :class:`~pog.errors.SignalError` (a parse error, or another name than those)."""
    symbols = {k: s for k, s in spec.parameter_symbols.items()}
    symbols.update({k.replace(".", "__"): s for k, s in spec.parameter_symbols.items()})
    if isinstance(value, sp.Basic):
        expr = value
    else:
        try:
            expr = parse_expression(value, symbols=symbols, allow_unknown=False, where=where)
        except ExpressionError as exc:
            raise SignalError(f"{exc}", where=name,
                              hint="an expression of t and the model's constant parameters: "
                                   + ", ".join(sorted(spec.parameter_symbols)[:10])) from None
    allowed = {TIME, *spec.parameter_symbols.values()}
    stray = sorted(map(str, (expr.free_symbols - allowed) |
                   expr.atoms(sp.core.function.AppliedUndef)))
    if stray:
        raise SignalError(f"{where}: {expr} uses {', '.join(stray)}, which is neither t nor "
                          "a constant parameter of the model", where=name,
                          hint="write it in t and the model's constant parameters, or give a "
                               "Python function of t")
    return sp.sympify(expr)


def with_time_functions(model: Any, functions: Mapping[str, Any]) -> SystemSpec:
    """The system of ``model`` (a :class:`pog.Model`, a closed loop or a
    :class:`SystemSpec`) with the time-varying parameters named in ``functions`` replaced
    by their expressions of ``t`` (texts parsed safely by :func:`pog.parse_expression`, or
    sympy expressions in :data:`pog.TIME` and the model's constant parameters), and their
    time derivatives by the exact derivatives of those expressions.

    The parameters leave :attr:`SystemSpec.time_varying` (no function of time is asked for
    them at run time); their run-time slots stay, unused, and each becomes an output of its
    own name, so that a result still shows its value. Raises
    :class:`~pog.errors.SignalError` naming a parameter that is not time-varying, or an
    expression with other names or a derivative the code cannot evaluate."""
    spec = as_spec(model)
    if not functions:
        return spec
    sub: dict[sp.Basic, sp.Basic] = {}
    added: list[tuple[str, sp.Expr]] = []
    used = set()
    for e in (*spec.rhs, *spec.outputs, *(e for _, e in spec.powers.values()),
              *spec.energies.values(), *spec.events.values(), *sp.SparseMatrix(spec.L).values()):
        used |= e.free_symbols
    for name, value in functions.items():
        if name not in spec.time_varying:
            raise SignalError(f"{name!r} is not a time-varying parameter of model "
                              f"{spec.name!r}", where=name,
                              hint=suggest(name, spec.time_varying, what="time-varying parameters",
                                           empty="the model has no time-varying parameter"))
        expr = time_expression(spec, name, value, f"time-varying parameter {name!r}")
        iv, idv = spec.time_varying[name]
        sub[spec.runtime_symbols[iv]] = expr
        der_sym = spec.runtime_symbols[idv]
        if der_sym in used:
            der = sp.diff(expr, TIME)
            if der.has(sp.DiracDelta, sp.Derivative, sp.Subs):
                raise SignalError(f"the model needs d/dt of {name!r}, and {expr} has no "
                                  f"derivative the generated code can evaluate ({der})",
                                  where=name, hint="smooth the expression, or give a "
                                                   "pog.blocks.TimeTable or a function of t")
            sub[der_sym] = der
        if name not in spec.output_names:
            added.append((name, expr))

    def S(e: sp.Basic) -> sp.Basic:
        return e.xreplace(sub)

    return dataclasses.replace(
        spec,
        L=sp.SparseMatrix(spec.L.rows, spec.L.cols,
                          {k: S(v) for k, v in sp.SparseMatrix(spec.L).todok().items()}),
        rhs=[S(e) for e in spec.rhs],
        output_names=[*spec.output_names, *(n for n, _ in added)],
        outputs=[*(S(e) for e in spec.outputs), *(e for _, e in added)],
        time_varying={k: v for k, v in spec.time_varying.items() if k not in functions},
        powers={k: (kind, S(e)) for k, (kind, e) in spec.powers.items()},
        energies={k: S(e) for k, e in spec.energies.items()},
        events={k: S(e) for k, e in spec.events.items()},
    )


def compile_time_functions(model: Any, functions: Mapping[str, Any], *, backend: str = "auto",
                           cache_dir: str | os.PathLike | None = None) -> Any:
    """Compile ``model`` with the time-varying parameters of ``functions`` given as
    expressions of ``t`` (:func:`with_time_functions`). ``model`` may also be a
    :class:`~pog.compile.CompiledModel` compiled in this process (it keeps its system);
    it is then compiled again with its own backend and cache. Returns the new
    :class:`~pog.compile.CompiledModel`."""
    return compile_with(model, with_time_functions, functions, backend=backend,
                        cache_dir=cache_dir,
                        what="this compiled model does not carry its system (it was "
                             "unpickled or loaded), so a time expression cannot be "
                             "compiled into it",
                        hint="compile it in beforehand, pog.compile."
                             "compile_time_functions(model, {name: expression}), and "
                             "run that; or pass the pog.Model to pog.simulate; or give "
                             "the parameter as a function of t")


def compile_with(model: Any, system: Any, functions: Mapping[str, Any], *, backend: str,
                 cache_dir: str | os.PathLike | None, what: str, hint: str) -> Any:
    """Compile ``system(model, functions)`` (a :class:`SystemSpec` with expressions of
    ``t`` put in). A :class:`~pog.compile.CompiledModel` compiled in this process stands
    for its own system, compiled again with its backend and cache; one that does not carry
    it (unpickled, or found in the cache by its source) is refused with ``what``/``hint``."""
    from .pipeline import compile_model

    if hasattr(model, "residual") and hasattr(model, "runtime_names"):  # a CompiledModel
        spec = getattr(model, "spec", None)
        if spec is None:
            raise SignalError(what, where=", ".join(functions), hint=hint)
        backend = model.backend if backend == "auto" else backend
        cache_dir = model.root if cache_dir is None else cache_dir
        model = spec
    return compile_model(system(model, functions), backend=backend, cache_dir=cache_dir)


def compile_time_expressions(compiled: Any, params: Mapping[str, Any] | None
                             ) -> tuple[Any, Mapping[str, Any] | None]:
    """What a run does with ``params=``: the compiled model with the time-varying parameters
    that ``params`` gives as expressions of ``t`` compiled into it
    (:func:`compile_time_functions`), and the rest of ``params``. Parameters given as numbers
    or Python functions stay run-time values filled in by Python."""
    if not params:
        return compiled, params
    exprs = {k: v for k, v in params.items()
             if k in compiled.time_varying and is_time_expression(v)}
    if not exprs:
        return compiled, params
    rest = {k: v for k, v in params.items() if k not in exprs}
    return compile_time_functions(compiled, exprs), rest
