"""Inputs given as expressions of ``t``, compiled into the model.

An input ``u_k(t)`` given as a Python function is called back from the compiled loop at
every right-hand-side evaluation (Rodas) or tabulated by Python at every step (the
fixed-step rule). Given instead as an expression of ``t`` (``"100 + 50*sin(t)"``, or a sympy
expression in :data:`pog.TIME` and the model's constant parameters), it is substituted into
the system before code generation, ``u_k → expr(t)``, in the right-hand side, ``L``, the
outputs, powers, energies and event functions: the generated code evaluates it with the
rest and no Python runs during the run. The input leaves the model's inputs and becomes an
output of its own name, so that a result still shows its values.

Like a time-varying parameter given as an expression (:mod:`pog.compile.timefunc`), the
expression is structure: a new expression is a new compilation (a cache hit when it was
compiled before); numbers meant to change between runs belong in constant parameters of
the model (``"F_0 + a*sin(w*t)"``).
"""

from __future__ import annotations

import dataclasses
import os
import weakref
from typing import Any, Mapping

import sympy as sp

from ..errors import SignalError
from ..names import suggest
from .spec import SystemSpec, as_spec
from .timefunc import compile_with, is_time_expression, time_expression

__all__ = ["is_input_expression", "with_input_functions", "compile_input_expressions"]


#: whether an ``inputs=`` value is an expression of ``t`` to compile (a text, or a sympy
#: expression that is not a number), rather than a number or a Python function
is_input_expression = is_time_expression


def with_input_functions(model: Any, functions: Mapping[str, Any]) -> SystemSpec:
    """The system of ``model`` (a :class:`pog.Model`, a closed loop or a
    :class:`SystemSpec`) with the inputs named in ``functions`` replaced by their
    expressions of ``t``: ``u_k → expr_k(t)`` everywhere; each such input leaves
    :attr:`SystemSpec.inputs` and becomes an output of its name. Raises
    :class:`~pog.errors.SignalError` naming an unknown input or an expression with other
    names than ``t`` and constant parameters."""
    spec = as_spec(model)
    if not functions:
        return spec
    index = {name: i for i, name in enumerate(spec.input_names)}
    sub: dict[sp.Basic, sp.Basic] = {}
    added: list[tuple[str, sp.Expr]] = []
    for name, value in functions.items():
        if name not in index:
            raise SignalError(f"{name!r} is not an input of model {spec.name!r}", where=name,
                              hint=suggest(name, index, what="inputs",
                                           empty="the model has no input"))
        expr = time_expression(spec, name, value, f"input {name!r}")
        sub[spec.inputs[index[name]]] = expr
        added.append((name, expr))

    def S(e: sp.Basic) -> sp.Basic:
        return e.xreplace(sub)

    keep = [i for i, name in enumerate(spec.input_names) if name not in functions]
    return dataclasses.replace(
        spec,
        inputs=[spec.inputs[i] for i in keep],
        input_names=[spec.input_names[i] for i in keep],
        L=sp.SparseMatrix(spec.L.rows, spec.L.cols,
                          {k: S(v) for k, v in sp.SparseMatrix(spec.L).todok().items()}),
        rhs=[S(e) for e in spec.rhs],
        output_names=[*spec.output_names, *(n for n, _ in added)],
        outputs=[*(S(e) for e in spec.outputs), *(e for _, e in added)],
        powers={k: (kind, S(e)) for k, (kind, e) in spec.powers.items()},
        energies={k: S(e) for k, e in spec.energies.items()},
        events={k: S(e) for k, e in spec.events.items()},
    )


def compile_input_functions(model: Any, functions: Mapping[str, Any], *,
                            backend: str = "auto",
                            cache_dir: str | os.PathLike | None = None) -> Any:
    """Compile ``model`` (a model, a closed loop, a spec, or a
    :class:`~pog.compile.CompiledModel` compiled in this process, which keeps its system)
    with the inputs of ``functions`` given as expressions of ``t``
    (:func:`with_input_functions`)."""
    return compile_with(model, with_input_functions, functions, backend=backend,
                        cache_dir=cache_dir,
                        what="this compiled model does not carry its system (it was "
                             "unpickled or found in the cache by its source), so an input "
                             "expression cannot be compiled into it",
                        hint="pass the pog.Model or closed loop to pog.simulate, or "
                             "give the input as a number or a function of t")


def compile_input_expressions(compiled: Any, inputs: Any) -> tuple[Any, Any]:
    """What a run does with ``inputs=``: the compiled model with the inputs that ``inputs``
    gives as expressions of ``t`` compiled into it, and the rest of ``inputs`` (numbers and
    Python functions stay run-time values)."""
    if not isinstance(inputs, Mapping) or not inputs:
        return compiled, inputs
    exprs = {k: v for k, v in inputs.items()
             if k in compiled.input_names and is_input_expression(v)}
    if not exprs:
        return compiled, inputs
    rest = {k: v for k, v in inputs.items() if k not in exprs}
    # the variant compiled for the same expressions is kept with the model, so that runs
    # after the first cost no symbolic work or cache look-up
    key = tuple(sorted((k, sp.srepr(v) if isinstance(v, sp.Basic) else str(v))
                       for k, v in exprs.items()))
    variants = _VARIANTS.setdefault(compiled, {})
    if key not in variants:
        variants[key] = compile_input_functions(compiled, exprs)
    return variants[key], rest


_VARIANTS: "weakref.WeakKeyDictionary[Any, dict]" = weakref.WeakKeyDictionary()
