"""The LTI form of a closed loop whose plant and blocks are linear.

The loop's system ``L ż = r(z, u)``, ``y = h(z, u)`` (:meth:`ClosedLoop.to_spec`: the
plant's states and the blocks' states ``z``, the inputs left undriven ``u``) is linear when
the Jacobians ``∂r/∂z``, ``∂r/∂u``, ``∂h/∂z``, ``∂h/∂u`` are constant (free of ``z``, ``u``,
``t`` and discrete variables). Then ``ż = L⁻¹ ∂r/∂z z + L⁻¹ ∂r/∂u u``, ``y = ∂h/∂z z + ∂h/∂u u``
describes the loop exactly in the deviation from the response to its constant signals (the
references of :class:`~pog.blocks.Constant` blocks): ``r`` is affine, and the constant part
is dropped. A saturation, a rate limiter, a lookup table, a time table or a state machine
makes the loop nonlinear or time-varying; it is refused, naming that block.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping

import numpy as np
import sympy as sp

from ..errors import CoefficientError, LinearityError, ParameterError
from ..expr import TIME

if TYPE_CHECKING:
    from .loop import ClosedLoop

__all__ = ["loop_matrices", "loop_to_scipy", "loop_to_control"]


def _linear(e: sp.Expr, variables: list[sp.Symbol], other: set[sp.Basic]) -> bool:
    """Whether ``e`` is affine in ``variables`` with coefficients free of ``other``."""
    moving = set(variables) | other
    if (e.free_symbols | e.atoms(sp.core.function.AppliedUndef)) & other:
        return False
    return all(not (sp.diff(e, v).free_symbols & moving) for v in variables
               if v in e.free_symbols)


def _culprit(loop: ClosedLoop, spec: Any, bad: set[str]) -> str:
    """The first block whose own law makes a signal nonlinear: a block with a nonlinear
    output or state whose input signals are all linear."""
    for b in loop.blocks:
        mine = [o for o in b.outputs if o in bad] + [s for s in bad
                                                      if s.startswith(b.name + ".")]
        if mine and not any(i in bad or i == "t" for i in b.inputs):
            return b.name
    for b in loop.blocks:
        if any(i == "t" for i in b.inputs):
            return b.name
    return ""


def loop_matrices(loop: ClosedLoop, values: Mapping[str, float] | None = None
                  ) -> tuple[np.ndarray, ...]:
    """``(A, B, C, D)`` of ``ż = A z + B u``, ``y = C z + D u`` of the loop (``L`` solved)
    with the parameter values of the plant and the blocks (SI), overridden by ``values``.

    Raises :class:`~pog.errors.LinearityError` naming the nonlinear or time-varying block
    (or the plant), :class:`~pog.errors.ParameterError` for a parameter without a value.
    """
    if not loop.plant.is_linear:
        raise LinearityError(
            f"closed loop {loop.name!r}: its plant {loop.plant.name!r} is not linear",
            where=loop.plant.name,
            hint="build the loop on the linearised plant: ClosedLoop(plant.linearize(x0, u0))")
    spec = loop.to_spec()
    z, u = list(spec.states), list(spec.inputs)
    other = {TIME, *spec.runtime_symbols}
    exprs = dict(zip(spec.state_names, spec.rhs)) | dict(zip(spec.output_names, spec.outputs))
    bad = {k for k, e in exprs.items() if not _linear(sp.sympify(e), z + u, other)}
    bad |= {spec.state_names[i] for (i, j), v in sp.SparseMatrix(spec.L).todok().items()
            if sp.sympify(v).free_symbols & (set(z) | set(u) | other)}
    if bad or spec.discrete_events or spec.schedules:
        block = _culprit(loop, spec, bad)
        what = f"block {block!r}" if block else "a block"
        raise LinearityError(
            f"closed loop {loop.name!r} is not linear: {what} makes "
            + (", ".join(sorted(bad)[:6]) or "discrete events")
            + " nonlinear or time-varying", where=block or None,
            hint="an LTI export needs linear blocks (Gain, Sum, PI, FirstOrderLag, Constant); "
                 "simulate the loop instead, or linearise it by hand")
    vals: dict[sp.Basic, Any] = {}
    over = dict(values or {})
    for name, sym in spec.parameter_symbols.items():
        v = over.get(name, spec.parameters.get(name))
        if v is not None:
            vals[sym] = sp.Float(float(v))

    def num(rows: list[sp.Expr], cols: list[sp.Symbol], label: str) -> np.ndarray:
        out = np.zeros((len(rows), len(cols)))
        for i, e in enumerate(rows):
            for j, v in enumerate(cols):
                d = sp.diff(e, v).xreplace(vals)
                if d.free_symbols:
                    left = ", ".join(sorted(map(str, d.free_symbols)))
                    raise ParameterError(f"closed loop {loop.name!r}: {label} needs values "
                                         f"for {left}", where=left,
                                         hint="give them values (values={name: number})")
                out[i, j] = float(d)
        return out

    Lm = np.array(sp.Matrix(spec.L).xreplace(vals).evalf(), dtype=float) if z else \
        np.zeros((0, 0))
    if z and np.linalg.cond(Lm) > 1e14:
        raise CoefficientError(f"closed loop {loop.name!r}: L is singular with these values",
                               where="L", hint="every energy coefficient needs a positive value")
    A, B = num(list(spec.rhs), z, "A"), num(list(spec.rhs), u, "B")
    if z:
        A = np.linalg.solve(Lm, A)
        B = np.linalg.solve(Lm, B) if u else B
    return A, B, num(list(spec.outputs), z, "C"), num(list(spec.outputs), u, "D")


def _names(loop: ClosedLoop) -> dict[str, list[str]]:
    from ..export.lti import control_names
    spec = loop.to_spec()
    return {"states": control_names(list(spec.state_names)),
            "inputs": control_names(list(spec.input_names)),
            "outputs": control_names(list(spec.output_names))}


def loop_to_scipy(loop: ClosedLoop, values: Mapping[str, float] | None = None) -> Any:
    """The loop as ``scipy.signal.StateSpace`` (:func:`loop_matrices`)."""
    import scipy.signal
    return scipy.signal.StateSpace(*loop_matrices(loop, values))


def loop_to_control(loop: ClosedLoop, values: Mapping[str, float] | None = None) -> Any:
    """The loop as a python-control ``StateSpace`` with its state, input and output names."""
    from ..export.lti import OptionalDependencyError
    try:
        import control
    except ImportError as exc:
        raise OptionalDependencyError(
            "to_control needs the python-control package, which is not installed",
            hint="pip install pog[control]") from exc
    return control.ss(*loop_matrices(loop, values), **_names(loop), name=loop.name)
