"""Numeric LTI export of a POG model: ``ẋ = L⁻¹A x + L⁻¹B u``, ``y = C x + D u``.

Parameters get their numbers (SI) from the model, overridden by ``values``; ``L`` is
solved numerically (``numpy.linalg.solve``), never inverted symbolically. A model that is
not linear (explicit nonlinear terms ``n``, ``n_y``, or gains modulated by a state or an
input, as the PMSM's ``p² w_m L_se``) is refused with :class:`~pog.errors.LinearityError`
unless ``nonlinear="drop"``; a time-varying model is frozen at time ``t``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Mapping, NamedTuple

import numpy as np
import sympy as sp
from sympy.core.function import AppliedUndef

from ..errors import CoefficientError, LinearityError, ModelError, ParameterError
from ..expr import TIME
from ..symbolic import Model

if TYPE_CHECKING:
    import control
    import scipy.signal

__all__ = ["to_scipy", "to_control", "numeric_matrices", "NumericMatrices", "signal_names",
           "control_names",
           "OptionalDependencyError"]

_MODES = ("error", "drop")


class OptionalDependencyError(ModelError, ImportError):
    """An export needs a package that is not installed (``pip install pog[control]``)."""


def _linearity(model: Model, mode: str) -> dict[sp.Basic, float]:
    """Check that ``model`` is linear; with ``mode="drop"`` return the substitution that
    freezes state- and input-modulated gains at ``x = 0``, ``u = 0``."""
    if mode not in _MODES:
        raise ModelError(f"nonlinear={mode!r} is not an option",
                         hint="use nonlinear='error' (refuse nonlinear models) or 'drop'")
    names = model.symbols
    xs, us = set(model.states), set(model.inputs)
    rows = [names.get(model.states[i], str(model.states[i]))
            for i in range(model.n_states) if model.nonlinear[i, 0] != 0]
    outs = [model.outputs[i] for i in range(len(model.outputs))
            if model.output_nonlinear[i, 0] != 0]
    modulated = []
    labels = {"L": (model.states, model.states), "A": (model.states, model.states),
              "B": (model.states, model.inputs), "C": (model.outputs, model.states),
              "D": (model.outputs, model.inputs)}
    for key, M in (("L", model.L), ("A", model.A), ("B", model.B), ("C", model.C),
                   ("D", model.D)):
        r_lab, c_lab = labels[key]
        for (i, j), v in sorted(M.todok().items()):
            dep = v.free_symbols & (xs | us)
            if dep:
                which = ", ".join(("state " if s in xs else "input ") + names.get(s, s.name)
                                  for s in sorted(dep, key=str))
                rn = r_lab[i] if isinstance(r_lab[i], str) else names.get(r_lab[i], str(r_lab[i]))
                cn = c_lab[j] if isinstance(c_lab[j], str) else names.get(c_lab[j], str(c_lab[j]))
                modulated.append(f"{key}[{rn}, {cn}] = {sp.sstr(v)} depends on {which}")
    if (rows or outs or modulated) and mode == "error":
        parts = []
        if rows:
            parts.append("nonlinear terms in the rows of state(s) " + ", ".join(rows))
        if outs:
            parts.append("nonlinear terms in output(s) " + ", ".join(outs))
        if modulated:
            shown = modulated[:6] + ([f"and {len(modulated) - 6} more"] if len(modulated) > 6
                                     else [])
            parts.append("state-modulated gains: " + "; ".join(shown))
        raise LinearityError(
            f"model {model.name!r} is not linear: " + "; ".join(parts),
            where=", ".join(rows + outs) or None,
            hint="pass nonlinear='drop' to drop the nonlinear terms and freeze modulated gains "
                 "at x = 0, u = 0 (their linearisation about the origin), or substitute a "
                 "value for the modulating state with Model.subs")
    return {s: sp.Integer(0) for s in (*model.states, *model.inputs)}


def _to_array(M: sp.MatrixBase, subs: Mapping[sp.Basic, Any], label: str,
              model: Model) -> np.ndarray:
    out = np.zeros((M.rows, M.cols))
    for (i, j), v in M.todok().items():
        e = sp.sympify(v.xreplace(subs))
        if e.has(sp.Derivative):
            e = e.doit()
        left = e.free_symbols | e.atoms(AppliedUndef)
        if left:
            raise ParameterError(
                f"model {model.name!r}: {label}[{i}, {j}] = {sp.sstr(v)} still depends on "
                f"{', '.join(sorted(map(str, left)))}", where=f"{label}[{i}, {j}]",
                hint="give every parameter a value (values={name: number})")
        z = complex(e.evalf())
        if abs(z.imag) > 1e-12 * max(1.0, abs(z.real)) or not math.isfinite(z.real):
            raise ParameterError(f"model {model.name!r}: {label}[{i}, {j}] = {sp.sstr(v)} is "
                                 f"{z} with these values, not a finite real number",
                                 where=f"{label}[{i}, {j}]")
        out[i, j] = z.real
    return out


class NumericMatrices(NamedTuple):
    """The numeric POG matrices of ``L ẋ = A x + B u``, ``y = C x + D u`` (float arrays,
    SI): ``L`` (n×n), ``A`` (n×n), ``B`` (n×m), ``C`` (p×n), ``D`` (p×m)."""

    L: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def numeric_matrices(model: Model, values: Mapping[str, float] | None = None, *,
                     t: float = 0.0, nonlinear: str = "error") -> NumericMatrices:
    """``(L, A, B, C, D)`` as numpy arrays with numeric parameter values, at time ``t``
    (:meth:`pog.Model.numeric`).

    Time-varying parameters ``f(t)`` take their value from ``values`` (by name) and are
    held there: their time derivatives count as zero. See :func:`to_scipy` for the rest.
    """
    frozen = _linearity(model, nonlinear)
    subs: dict[sp.Basic, Any] = dict(frozen)
    subs.update({k: sp.Float(v) for k, v in model.values(values).items()})
    matrices = (model.L, model.A, model.B, model.C, model.D)
    used: set[sp.Basic] = set()
    derivatives: set[sp.Basic] = set()
    for M in matrices:
        used |= M.atoms(AppliedUndef)
        derivatives |= M.atoms(sp.Derivative)
    missing = [name for name, p in model.parameters.items()
               if p.time_varying and p.symbol in used and p.symbol not in subs]
    if missing:
        raise ParameterError(
            f"model {model.name!r} is time-varying: the LTI export at t = {t} needs the value "
            f"of {', '.join(missing)}", where=", ".join(missing),
            hint="pass values={" + ", ".join(f"{n!r}: ..." for n in missing) + "} (SI)")
    # a time-varying parameter held at its value has no time derivative
    subs.update({d: sp.Integer(0) for d in derivatives if isinstance(d.expr, AppliedUndef)})
    subs[TIME] = sp.Float(float(t))
    return NumericMatrices(*(_to_array(M, subs, label, model) for label, M in
                             (("L", model.L), ("A", model.A), ("B", model.B),
                              ("C", model.C), ("D", model.D))))


def to_scipy(model: Model, values: Mapping[str, float] | None = None, *, t: float = 0.0,
             nonlinear: str = "error") -> scipy.signal.StateSpace:
    """The model as ``scipy.signal.StateSpace(L⁻¹A, L⁻¹B, C, D)``.

    Parameters
    ----------
    model:
        The model (:class:`pog.Model`).
    values:
        Parameter values (SI) by name, overriding the model's; time-varying parameters
        ``f(t)`` must be given here (they are held at that value).
    t:
        The time (s) at which a time-varying model is frozen.
    nonlinear:
        ``"error"`` (default) refuses a model with nonlinear terms or state-modulated gains
        (:class:`~pog.errors.LinearityError`, naming the states and entries); ``"drop"``
        drops ``n`` and ``n_y`` and evaluates modulated gains at ``x = 0``, ``u = 0``.

    Raises
    ------
    LinearityError, ParameterError, CoefficientError
        Nonlinear model; parameter without a value; ``L`` singular with these values.
    """
    import scipy.signal

    L, A, B, C, D = numeric_matrices(model, values, t=t, nonlinear=nonlinear)
    n = L.shape[0]
    if n:
        cond = np.linalg.cond(L)
        if not math.isfinite(cond) or cond > 1e14:
            raise CoefficientError(
                f"model {model.name!r}: L is singular with these values (condition number "
                f"{cond:.3g})", where="L",
                hint="every energy coefficient needs a positive value; for a rigid limit "
                     "(K → ∞, J → 0) reduce the model first")
        A = np.linalg.solve(L, A)
        B = np.linalg.solve(L, B) if B.shape[1] else B
    return scipy.signal.StateSpace(A, B, C, D)


def to_control(model: Model, values: Mapping[str, float] | None = None, *, t: float = 0.0,
               nonlinear: str = "error") -> control.StateSpace:
    """The model as a python-control ``StateSpace`` (same matrices as :func:`to_scipy`),
    its states, inputs and outputs named as in the model (``sys.state_labels``, …).

    Raises
    ------
    OptionalDependencyError
        (an :class:`ImportError`) when python-control is not installed.
    """
    try:
        import control
    except ImportError as exc:
        raise OptionalDependencyError(
            "to_control needs the python-control package, which is not installed",
            hint="pip install pog[control]") from exc
    ss = to_scipy(model, values, t=t, nonlinear=nonlinear)
    return control.ss(ss.A, ss.B, ss.C, ss.D, **signal_names(model), name=model.name)


def signal_names(model: Model) -> dict[str, list[str]]:
    """``states=``, ``inputs=``, ``outputs=`` for python-control: the display names of the
    model's states and inputs and its output names (:func:`control_names`)."""
    names = model.symbols
    return {"states": control_names([names.get(s, s.name) for s in model.states]),
            "inputs": control_names([names.get(s, s.name) for s in model.inputs]),
            "outputs": control_names(list(model.outputs))}


def control_names(names: list[str]) -> list[str]:
    """Signal names python-control accepts: it refuses a ``.``, so a scoped name
    ``em2.I_q`` becomes ``em2_I_q`` (``em2__I_q`` where that would clash)."""
    plain = [n.replace(".", "_") for n in names]
    if len(set(plain)) == len(plain):
        return plain
    return [n.replace(".", "__") for n in names]
