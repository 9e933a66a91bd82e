"""Linearisation of a POG model at an operating point, and its steady states.

A model ``L ẋ = F(x, u, t)``, ``F = A(x, u) x + B(x, u) u + n(x, u, t)``, ``y = C x + D u + n_y``
has at the operating point ``(x0, u0, t0)`` the tangent model in the deviation variables
``δx = x − x0``, ``δu = u − u0``, ``δy = y − y0``::

    L(x0, t0) δẋ = A_lin δx + B_lin δu,      δy = C_lin δx + D_lin δu
    A_lin = ∂F/∂x,  B_lin = ∂F/∂u,  C_lin = ∂(C x + D u + n_y)/∂x,  D_lin = ∂(…)/∂u

evaluated at the point. The Jacobians are symbolic (sympy), so the parameters stay symbols:
the linearised PMSM keeps ``p² L_se ω_m0`` in ``A_lin`` (the d-q coupling at the speed
``ω_m0``) and ``p² L_se I_q0`` (the back-EMF of the d-q coupling under a speed change). A
sign function has the derivative 0 (the Coulomb friction ``b_c sgn(ω)`` drops out; at
``ω0 = 0`` this is the slope on either side, not the jump). Time-varying parameters ``f(t)``
stay as they are (the numeric export asks their values); explicit ``t`` becomes ``t0``.

The point need not be a steady state; when ``F(x0, u0, t0) ≠ 0`` the deviation model
describes the motion about the point only to first order, and the history says so.
:func:`steady_state` finds an ``x0`` with ``F(x0, u0, t0) = 0``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np
import sympy as sp
from sympy.core.function import AppliedUndef

from ..errors import LinearityError, ParameterError, SolverError
from ..expr import TIME
from ..names import suggest

if TYPE_CHECKING:
    from .model import Model

__all__ = ["linearize", "steady_state", "point"]


def point(model: Model, values: Mapping[str, float] | Sequence[float] | None, kind: str
          ) -> dict[sp.Symbol, float]:
    """``{symbol: value}`` of the states (``kind="state"``) or inputs (``"input"``) of
    ``model`` from a mapping by display name (others 0) or a sequence in model order."""
    syms = model.states if kind == "state" else model.inputs
    names = {model.symbols.get(s, s.name): s for s in syms}
    names.update({s.name: s for s in syms})
    out = {s: 0.0 for s in syms}
    if values is None:
        return out
    if not isinstance(values, Mapping):
        vals = list(np.asarray(values, dtype=float).ravel())
        if len(vals) != len(syms):
            raise ParameterError(f"model {model.name!r}: {len(vals)} {kind} values for "
                                 f"{len(syms)} {kind}s", where=kind,
                                 hint=f"{kind}s in order: " + ", ".join(names))
        return dict(zip(syms, map(float, vals)))
    for k, v in values.items():
        s = names.get(str(k)) if not isinstance(k, sp.Symbol) else k
        if s not in out:
            shown = [model.symbols.get(x, x.name) for x in syms]
            raise ParameterError(f"model {model.name!r} has no {kind} {k!r}", where=str(k),
                                 hint=suggest(str(k), shown, what=f"{kind}s",
                                              empty=f"the model has no {kind}s"))
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ParameterError(f"{kind} {k!r}: {v!r} is not a number", where=str(k)) from None
        if not math.isfinite(f):
            raise ParameterError(f"{kind} {k!r}: {v!r} is not finite", where=str(k))
        out[s] = f
    return out


def _number(v: float) -> sp.Basic:
    return sp.Integer(int(v)) if float(v).is_integer() and abs(v) < 2**53 else sp.Float(v)


def _protect(exprs: Sequence[sp.Basic]) -> tuple[dict, dict]:
    """Dummies for the time-varying quantities ``f(t)`` and their derivatives, so that
    ``t → t0`` leaves them alone (their values come from the numeric export)."""
    found: set[sp.Basic] = set()
    for e in exprs:  # xreplace matches Derivative(f(t), t) whole before its f(t)
        found |= {d for d in e.atoms(sp.Derivative) if isinstance(d.expr, AppliedUndef)}
        found |= e.atoms(AppliedUndef)
    fwd = {a: sp.Dummy(f"tv{i}", real=True) for i, a in enumerate(sorted(found, key=str))}
    return fwd, {d: a for a, d in fwd.items()}


def _real(model: Model) -> dict[sp.Symbol, sp.Symbol]:
    """Real stand-ins for the states and inputs, so that ``d sgn(x)/dx = 2 δ(x)`` and
    ``d|x|/dx = sgn(x)`` (sympy leaves them unevaluated for a symbol of unknown sign)."""
    return {s: sp.Dummy(s.name, real=True) for s in (*model.states, *model.inputs)}


def _smooth(a: sp.Basic) -> sp.Basic:
    """A derivative sympy left unevaluated, where it has a value away from the switch:
    ``d sgn(g)/dx = 0``, ``d|g|/dx = sgn(g) dg/dx`` (``g`` of parameters of unknown sign)."""
    if isinstance(a.expr, sp.sign):
        return sp.Integer(0)
    g = a.expr.args[0]
    return sp.sign(g) * sp.diff(g, *a.variables)


def _at(e: sp.Expr, sub: Mapping[sp.Basic, sp.Basic]) -> sp.Expr:
    """``e`` at the point: the derivatives of sign functions (DiracDelta) are 0 there."""
    e = e.replace(lambda a: isinstance(a, sp.DiracDelta), lambda a: sp.Integer(0))
    if e.has(sp.Derivative):
        e = e.replace(lambda a: isinstance(a, sp.Derivative) and
                      isinstance(a.expr, (sp.sign, sp.Abs)), _smooth)
    return sp.expand(e.xreplace(sub)) if e.free_symbols & set(sub) else e


def _unbalanced(model: Model, F: sp.Matrix, sub: Mapping[sp.Basic, sp.Basic],
                back: Mapping[sp.Basic, sp.Basic], tol: float = 1e-9) -> list[str]:
    """The states whose row of ``F(x0, u0, t0)`` is not 0 with the model's parameter values
    (relative to the row's largest term); rows that need values not given are left out."""
    vals = {k: sp.Float(v) for k, v in model.values(strict=False).items()}
    out = []
    for s, e in zip(model.states, F):
        terms = [sp.sympify(a).xreplace(sub).xreplace(back).xreplace(vals)
                 for a in sp.Add.make_args(sp.expand(e))]
        if any(t.free_symbols or t.atoms(AppliedUndef) for t in terms):
            continue
        nums = [complex(t.evalf()).real for t in terms]
        if abs(sum(nums)) > tol * max([abs(v) for v in nums] + [1e-300]):
            out.append(model.symbols.get(s, s.name))
    return out


def linearize(model: Model, x0: Mapping[str, float] | Sequence[float] | None = None,
              u0: Mapping[str, float] | Sequence[float] | None = None,
              t0: float = 0.0) -> Model:
    """The tangent model at ``(x0, u0, t0)`` (module docstring): a linear :class:`Model`
    with the states, inputs and outputs of ``model``, now deviation variables
    ``δx = x − x0``, ``δu = u − u0``, ``δy = y − y0`` (same names), ``L`` and the parameters
    kept symbolic. ``x0``/``u0``: ``{name: value}`` (SI, others 0) or sequences in order.

    Raises :class:`~pog.errors.LinearityError` when ``L`` depends on a state or an input
    and the point is not a steady state (``L(x) ẋ`` then has a term ``∂L/∂x ẋ0``), and
    :class:`~pog.errors.ParameterError` for an unknown state or input name.
    """
    from .model import Model

    xs, us = point(model, x0, "state"), point(model, u0, "input")
    real = _real(model)
    sub: dict[sp.Basic, sp.Basic] = {real[s]: _number(v) for s, v in {**xs, **us}.items()}
    X = sp.Matrix([real[s] for s in model.states])
    U = sp.Matrix([real[s] for s in model.inputs])
    mats = [sp.Matrix(M).xreplace(real) for M in (model.L, model.A, model.B, model.C,
                                                  model.D, model.nonlinear,
                                                  model.output_nonlinear)]
    fwd, back = _protect(mats)
    L, A, B, C, D, n, ny = (M.xreplace(fwd) for M in mats)
    sub[TIME] = _number(float(t0))
    F = A * X + (B * U if U.rows else sp.zeros(A.rows, 1)) + n
    Y = C * X + (D * U if U.rows else sp.zeros(C.rows, 1)) + ny

    def jac(V: sp.Matrix, W: sp.Matrix) -> sp.Matrix:
        if not W.rows or not V.rows:
            return sp.zeros(V.rows, W.rows)
        return V.jacobian(W).applyfunc(lambda e: _at(e, sub).xreplace(back))

    moving = {r: s for s, r in real.items()}
    if L.free_symbols & set(moving):
        F0 = F.applyfunc(lambda e: sp.simplify(_at(e, sub)))
        if not F0.is_zero_matrix:
            bad = sorted({model.symbols.get(moving[r], moving[r].name)
                          for r in L.free_symbols & set(moving)})
            raise LinearityError(
                f"model {model.name!r}: L depends on {', '.join(bad)} and the point is no "
                "steady state, so L(x) ẋ has a term ∂L/∂x ẋ0", where=", ".join(bad),
                hint="linearise at a steady state (Model.steady_state)")
    Ln = L.applyfunc(lambda e: _at(e, sub).xreplace(back))
    Alin, Blin, Clin, Dlin = jac(F, X), jac(F, U), jac(Y, X), jac(Y, U)
    at = ", ".join(f"{model.symbols.get(s, s.name)}={v:g}" for s, v in {**xs, **us}.items())
    note = f"linearised at {at or 'the origin'}, t={t0:g}: deviation variables δx = x − x0, " \
           "δu = u − u0, δy = y − y0"
    residual = _unbalanced(model, F, sub, back)
    if residual:
        note += "; not a steady state (L ẋ0 ≠ 0 in the rows of " + ", ".join(residual) + ")"
    im = sp.ImmutableSparseMatrix

    def at_point(M: sp.Matrix) -> sp.Matrix:
        return M.xreplace(real).xreplace(fwd).applyfunc(lambda e: _at(e, sub).xreplace(back))

    slots = tuple(dataclasses.replace(b, coefficient=sp.ImmutableMatrix(
        at_point(sp.Matrix(b.coefficient)))) for b in model.slots)
    return Model(
        name=f"{model.name}_lin", states=model.states, inputs=model.inputs,
        outputs=model.outputs, L=im(Ln), A=im(Alin), B=im(Blin), C=im(Clin), D=im(Dlin),
        nonlinear=sp.ImmutableMatrix.zeros(model.n_states, 1),
        output_nonlinear=sp.ImmutableMatrix.zeros(len(model.outputs), 1),
        parameters=model.parameters, slots=slots, descriptions=model.descriptions,
        history=model.history + (note,), latex_names=model.latex_names)


def steady_state(model: Model, u0: Mapping[str, float] | Sequence[float] | None = None, *,
                 guess: Mapping[str, float] | Sequence[float] | None = None,
                 values: Mapping[str, float] | None = None, t: float = 0.0,
                 tol: float = 1e-10) -> dict[str, float]:
    """A state ``x`` with ``F(x, u0, t) = A x + B u0 + n = 0`` (a steady state: ``ẋ = 0``),
    by name (SI), found by :func:`scipy.optimize.root` from ``guess`` (default 0) with the
    exact Jacobian ``∂F/∂x``; parameter values of the model, overridden by ``values``.

    Converged means every row's residual is below ``tol`` times the largest of its terms.
    Raises :class:`~pog.errors.SolverError` naming the state whose row is furthest from 0
    when the root finder does not converge (no steady state, as a motor driven by a
    constant torque without friction, or one too far from ``guess``).
    """
    import scipy.optimize

    us = point(model, u0, "input")
    x_start = point(model, guess, "state")
    pv: dict[sp.Basic, Any] = dict(model.values(values))
    pv.update({s: v for s, v in us.items()})
    pv[TIME] = float(t)
    real = _real(model)
    X = [real[s] for s in model.states]
    F = (sp.Matrix(model.A) * sp.Matrix(model.states) + sp.Matrix(model.B) *
         sp.Matrix(model.inputs) + sp.Matrix(model.nonlinear)) if X else sp.zeros(0, 1)
    F = F.xreplace({k: sp.Float(v) for k, v in pv.items()}).xreplace(real)
    if F.has(sp.Derivative):  # d/dt of a time-varying parameter held at its value: 0
        F = F.doit()
    left = (F.free_symbols | F.atoms(AppliedUndef)) - set(X)
    if left:
        raise ParameterError(f"model {model.name!r}: the steady state needs values for "
                             f"{', '.join(sorted(map(str, left)))}", where=", ".join(
                                 sorted(map(str, left))),
                             hint="give time-varying parameters values={name: value}")
    if not X:
        return {}
    J = F.jacobian(X).replace(lambda a: isinstance(a, sp.DiracDelta), lambda a: sp.Integer(0))
    terms = [sp.Add.make_args(sp.expand(e)) for e in F]
    f_num = sp.lambdify([X], list(F), "numpy")
    j_num = sp.lambdify([X], J.tolist(), "numpy")
    t_num = sp.lambdify([X], [list(r) for r in terms], "numpy")

    def fun(x):
        return np.asarray(f_num(x), dtype=float).ravel()

    def jacobian(x):
        return np.asarray(j_num(x), dtype=float).reshape(len(X), len(X))

    x_init = np.array([x_start[s] for s in model.states], dtype=float)
    sol = scipy.optimize.root(fun, x_init, jac=jacobian, method="hybr", tol=tol * 1e-2)
    x = np.asarray(sol.x, dtype=float)
    r = fun(x)
    scale = np.array([max([abs(float(v)) for v in np.ravel(row)] + [1e-300])
                      for row in t_num(x)])
    rel = np.abs(r) / np.maximum(scale, np.finfo(float).tiny)
    ok = np.all(np.isfinite(r)) and np.all((rel <= tol) | (np.abs(r) <= 1e-300))
    names = [model.symbols.get(s, s.name) for s in model.states]
    if not ok:
        k = int(np.nanargmax(np.where(np.isfinite(rel), rel, np.inf)))
        raise SolverError(
            f"model {model.name!r}: no steady state found (the row of state {names[k]!r} "
            f"keeps the residual {r[k]:.3g}, {rel[k]:.3g} of its largest term; "
            f"{' '.join(str(sol.message).split())})", time=float(t),
            states={names[k]: float(x[k])},
            hint="try another guess=, or check that the inputs admit a steady state "
                 "(a constant torque on an inertia without friction has none)")
    return dict(zip(names, map(float, x)))
