"""The POG state-space model as a value: ``L ẋ = A x + B u + n``, ``y = C x + D u + n_y``.

``L`` is block diagonal, one block per energy store; where each store's states sit in ``x`` is
a :class:`StateSlot`. ``A`` is the power matrix, ``B`` the input matrix and ``n`` the explicit
nonlinear terms of nonlinear static blocks. The stored energy is ``E = ½ xᵀ L x`` (J); the
power balance (W) is :class:`PowerBalance`, the passivity check (``L ≻ 0``, ``A_s ≼ 0``)
:class:`PassivityReport`. :func:`pog.symbolic.derive` builds a :class:`Model` from a graph.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import TYPE_CHECKING, Any, Mapping, TypeVar

import sympy as sp

from ..errors import ParameterError
from ..expr import TIME
from ..graph import Parameter
from ..names import suggest
from .monomials import symbols_of

if TYPE_CHECKING:
    import scipy.signal

    from ..export.lti import NumericMatrices

__all__ = ["Model", "StateSlot", "PowerBalance", "PassivityReport"]

#: a model class, so that a copying method returns the class it was called on
_ModelT = TypeVar("_ModelT", bound="Model")


@dataclasses.dataclass(frozen=True)
class StateSlot:
    """Where an energy store's states sit in ``x``: ``x[start:stop]``, with the store's
    name, type, physical quantity, kind (flow or effort store), energy coefficient ``L_i``,
    stiffness (springs) and the reading of a time-varying ``L_i`` (``"state"``,
    ``"momentum"`` or ``"energy"``)."""

    name: str
    type_name: str
    quantity: str
    kind: str
    start: int
    stop: int
    coefficient: sp.ImmutableMatrix
    stiffness: sp.ImmutableMatrix | None = None
    time_varying: str = "state"

    @property
    def indices(self) -> range:
        return range(self.start, self.stop)


@dataclasses.dataclass(frozen=True)
class PowerBalance:
    """Power balance of a model: ``Σ supplied + exchanged = dE/dt + Σ dissipated``.

    All entries are sympy expressions in the states, inputs and parameters (W).
    ``exchanged`` is the power brought in by time-varying energy coefficients (zero unless
    ``L`` varies: ``+½ xᵀL̇x`` when the state is kept continuous, ``−½ xᵀL̇x`` when momentum
    is, ``0`` for the energy-conserving reading); ``skew_work`` is ``xᵀ A_w x`` and is
    identically zero for a valid model.
    """

    supplied: dict[str, sp.Expr]
    dissipated: dict[str, sp.Expr]
    stored_rate: sp.Expr
    exchanged: sp.Expr
    skew_work: sp.Expr

    def residual(self) -> sp.Expr:
        """``Σ supplied + exchanged − dE/dt − Σ dissipated``, simplified (0 for a valid model)."""
        r = (sum(self.supplied.values(), sp.Integer(0)) + self.exchanged - self.stored_rate
             - sum(self.dissipated.values(), sp.Integer(0)))
        return sp.simplify(sp.expand(r))


@dataclasses.dataclass(frozen=True)
class PassivityReport:
    """Result of :meth:`Model.check_passivity`: ``L ≻ 0`` and ``A_s = ½(A + Aᵀ) ≼ 0``.

    ``L_positive`` and ``A_s_negative`` are ``True``/``False``, or ``None`` where the answer
    depends on parameters without values. ``detail`` says which entry or eigenvalue decided.
    """

    L_positive: bool | None
    A_s_negative: bool | None
    detail: str

    @property
    def passive(self) -> bool | None:
        if self.L_positive is False or self.A_s_negative is False:
            return False
        if self.L_positive and self.A_s_negative:
            return True
        return None


@dataclasses.dataclass(frozen=True, eq=False)
class Model:
    """A POG state-space model (symbolic layer).

    ``L ẋ = A x + B u + n``, ``y = C x + D u + n_y``. Matrices are immutable sympy sparse
    matrices; ``states``, ``inputs`` are sympy symbols, ``outputs`` names. ``parameters``
    maps each parameter name to its :class:`~pog.graph.Parameter` (value in SI or ``None``).
    ``slots`` lists where every energy store's states are in ``x``. ``symbols`` maps each
    symbol to its display name (``em2__I_q`` → ``em2.I_q``). ``latex_names`` maps a state's
    display name to its own LaTeX where the model gave one (``latex=`` of a store); a
    parameter's is :attr:`Parameter.latex`.
    """

    name: str
    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    outputs: tuple[str, ...]
    L: sp.ImmutableSparseMatrix
    A: sp.ImmutableSparseMatrix
    B: sp.ImmutableSparseMatrix
    C: sp.ImmutableSparseMatrix
    D: sp.ImmutableSparseMatrix
    nonlinear: sp.ImmutableMatrix
    output_nonlinear: sp.ImmutableMatrix
    parameters: Mapping[str, Parameter]
    slots: tuple[StateSlot, ...] = ()
    dissipation: Mapping[str, sp.Expr] = dataclasses.field(default_factory=dict)
    supply: Mapping[str, sp.Expr] = dataclasses.field(default_factory=dict)
    section_variables: Mapping[str, tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]] = \
        dataclasses.field(default_factory=dict)
    descriptions: Mapping[str, str] = dataclasses.field(default_factory=dict)
    history: tuple[str, ...] = ()
    latex_names: Mapping[str, str] = dataclasses.field(default_factory=dict)

    time = TIME

    # -- basic views ------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def x(self) -> sp.Matrix:
        """The state vector as a column."""
        return sp.Matrix(len(self.states), 1, list(self.states))

    @property
    def u(self) -> sp.Matrix:
        """The input vector as a column."""
        return sp.Matrix(len(self.inputs), 1, list(self.inputs))

    @property
    def A_s(self) -> sp.Matrix:
        """Symmetric (dissipative) part ``½(A + Aᵀ)`` of ``A``."""
        return (sp.Matrix(self.A) + sp.Matrix(self.A).T) / 2

    @property
    def A_w(self) -> sp.Matrix:
        """Skew-symmetric (power-conserving) part ``½(A − Aᵀ)`` of ``A``."""
        return (sp.Matrix(self.A) - sp.Matrix(self.A).T) / 2

    @property
    def energy(self) -> sp.Expr:
        """Stored energy ``E = ½ xᵀ L x`` (J)."""
        total = sp.Integer(0)
        for (i, j), v in self.L.todok().items():
            total += v * self.states[i] * self.states[j]
        return total / 2

    def stored_energy(self) -> dict[str, sp.Expr]:
        """Energy of each store, ``½ x_iᵀ L_i x_i`` (J), by store name."""
        out = {}
        for b in self.slots:
            xb = sp.Matrix(self.states[b.start:b.stop])
            out[b.name] = sp.expand((xb.T * sp.Matrix(b.coefficient) * xb)[0, 0] / 2)
        return out

    @property
    def symbols(self) -> dict[sp.Symbol, str]:
        """Display name of every state, input and parameter symbol."""
        names = {s: s.name.replace("__", ".") for s in (*self.states, *self.inputs)}
        for p in self.parameters.values():
            names[p.symbol] = p.name
        return names

    @property
    def parameter_symbols(self) -> dict[str, sp.Basic]:
        return {name: p.symbol for name, p in self.parameters.items()}

    @functools.cached_property
    def free_symbols(self) -> set[sp.Basic]:
        """Every symbol (and time-varying quantity ``f(t)``) the matrices depend on."""
        out: set[sp.Basic] = set()
        seen: set[sp.Basic] = set()
        for M in (self.L, self.A, self.B, self.C, self.D, self.nonlinear, self.output_nonlinear):
            for v in M.todok().values():
                symbols_of(v, out, seen)
        return out

    @property
    def is_time_varying(self) -> bool:
        """True when ``L``, ``A``, ``B``, ``C`` or ``D`` depends on ``t``."""
        return any(TIME in M.free_symbols for M in (self.L, self.A, self.B, self.C, self.D,
                                                     self.nonlinear))

    @property
    def is_linear(self) -> bool:
        """True when there are no nonlinear terms and no state-modulated gains."""
        xs = set(self.states) | set(self.inputs)
        if any(not e.is_zero for e in self.nonlinear) or any(not e.is_zero
                                                             for e in self.output_nonlinear):
            return False
        return not any(M.free_symbols & xs for M in (self.L, self.A, self.B, self.C, self.D))

    def _unknown_parameter(self, name: str) -> ParameterError:
        """The error for a parameter name this model does not have, with a suggestion."""
        return ParameterError(f"unknown parameter {name!r} for model {self.name!r}", where=name,
                              hint=suggest(name, self.parameters, what="parameters of the model",
                                           empty="the model has no parameters"))

    def values(self, overrides: Mapping[str, float] | None = None, *,
               strict: bool = True) -> dict[sp.Basic, float]:
        """Numeric values of the parameters as a ``{symbol: value}`` map.

        ``overrides`` replaces values by parameter name. With ``strict``, a parameter the
        matrices need but has no value raises :class:`~pog.errors.ParameterError`.
        """
        overrides = dict(overrides or {})
        for k in overrides:
            if k not in self.parameters:
                raise self._unknown_parameter(k)
        out: dict[sp.Basic, float] = {}
        missing = []
        for name, p in self.parameters.items():
            v = overrides.get(name, p.value)
            if v is None:
                if strict and not p.time_varying and p.symbol in self.free_symbols:
                    missing.append(name)
                continue
            out[p.symbol] = float(v)
        if strict and missing:
            raise ParameterError(f"model {self.name!r}: parameters without a value: "
                                 f"{', '.join(missing)}", where=", ".join(missing),
                                 hint="give them values (Graph.parameter or --set NAME=VALUE)")
        return out

    def subs(self: _ModelT, values: Mapping[Any, Any]) -> _ModelT:
        """A copy with some parameters replaced by numbers or expressions (by name or symbol)."""
        sub = {}
        for k, v in values.items():
            if isinstance(k, str) and k not in self.parameters:
                raise self._unknown_parameter(k)
            sym = self.parameters[k].symbol if isinstance(k, str) else k
            sub[sym] = sp.sympify(v) if not isinstance(v, sp.Basic) else v

        def f(M):
            return M.xreplace(sub)

        return dataclasses.replace(
            self, L=f(self.L), A=f(self.A), B=f(self.B), C=f(self.C), D=f(self.D),
            nonlinear=f(self.nonlinear), output_nonlinear=f(self.output_nonlinear),
            dissipation={k: v.xreplace(sub) for k, v in self.dissipation.items()},
            supply={k: v.xreplace(sub) for k, v in self.supply.items()},
            section_variables={k: (a.xreplace(sub), b.xreplace(sub))
                               for k, (a, b) in self.section_variables.items()},
            slots=tuple(dataclasses.replace(b, coefficient=b.coefficient.xreplace(sub))
                        for b in self.slots),
            history=self.history + (f"substituted {len(sub)} parameter(s)",))

    # -- energy -----------------------------------------------------------------------
    def power_balance(self) -> PowerBalance:
        """Power balance ``Σ uᵀy + P_exchanged = dE/dt + Σ P_diss``.

        ``dE/dt = xᵀ L ẋ + ½ xᵀ L̇ x`` with ``L ẋ = A x + B u + n``, so
        ``dE/dt = xᵀ A_s x + xᵀ B u + xᵀ n + ½ xᵀ L̇ x`` (the skew part does no work).
        """
        x = self.x
        L = sp.Matrix(self.L)
        rhs = sp.Matrix(self.A) * x + sp.Matrix(self.B) * self.u + sp.Matrix(self.nonlinear)
        Ldot = L.diff(TIME)
        stored = (x.T * rhs)[0, 0] + (x.T * Ldot * x)[0, 0] / 2
        skew = (x.T * self.A_w * x)[0, 0]
        # what the time-varying readings add to A (−L̇ for momentum, −½L̇ for energy) and
        # the ½ xᵀ L̇ x of dE/dt together are the power exchanged through L(t)
        exchanged = sp.Integer(0)
        for b in self.slots:
            Lb = sp.Matrix(b.coefficient)
            dLb = Lb.diff(TIME)
            if dLb.is_zero_matrix:
                continue
            xb = sp.Matrix(self.states[b.start:b.stop])
            factor = {"state": sp.Rational(1, 2), "momentum": -sp.Rational(1, 2),
                      "energy": sp.Integer(0)}[b.time_varying]
            exchanged += factor * (xb.T * dLb * xb)[0, 0]
        return PowerBalance(dict(self.supply), dict(self.dissipation), sp.expand(stored),
                            sp.expand(exchanged), sp.expand(skew))

    def check_passivity(self, values: Mapping[str, float] | None = None, *,
                        tol: float = 1e-9) -> PassivityReport:
        """Check ``L ≻ 0`` and ``A_s ≼ 0``.

        With numbers for every parameter (the model's own values, overridden by ``values``)
        the check is numeric (eigenvalues, relative tolerance ``tol``); state-modulated and
        time-varying entries are evaluated at ``x = 0``, ``t = 0`` only for ``L``, and ``A_s``
        must not depend on them. Otherwise the result is ``None`` for what cannot be decided.
        """
        import numpy as np

        vals = self.values(values, strict=False)
        subs = dict(vals)
        L = sp.Matrix(self.L).xreplace(subs)
        As = self.A_s.xreplace(subs)
        detail = []
        Lpos: bool | None
        Aneg: bool | None
        if L.free_symbols or L.atoms(sp.core.function.AppliedUndef):
            Lpos = None
            detail.append("L depends on " + ", ".join(sorted(map(str, L.free_symbols))))
        else:
            ev = np.linalg.eigvalsh(np.array(L.evalf(), dtype=float)) if L.rows else np.array([1.0])
            Lpos = bool(ev.min() > tol * max(1.0, abs(ev).max()))
            detail.append(f"min eig(L) = {ev.min():.6g}")
        if As.free_symbols or As.atoms(sp.core.function.AppliedUndef):
            Aneg = None
            detail.append("A_s depends on " + ", ".join(sorted(map(str, As.free_symbols))))
        else:
            ev = np.linalg.eigvalsh(np.array(As.evalf(), dtype=float)) if As.rows else np.array([0.0])
            scale = max(1.0, abs(ev).max())
            Aneg = bool(ev.max() <= tol * scale)
            detail.append(f"max eig(A_s) = {ev.max():.6g}")
        return PassivityReport(Lpos, Aneg, "; ".join(detail))

    # -- export (the export layer does the work) -------------------------------------------
    def to_latex(self, **options: Any) -> str:
        """LaTeX of the model in block-matrix form with a symbol table; see
        :func:`pog.export.latex.to_latex`."""
        from ..export.latex import to_latex
        return to_latex(self, **options)

    def to_json(self, **options: Any) -> dict:
        """The model as JSON-ready data; see :func:`pog.export.jsonfmt.to_json`."""
        from ..export.jsonfmt import to_json
        return to_json(self, **options)

    def to_text(self, **options: Any) -> str:
        """A plain-text listing of the model; see :func:`pog.export.text.to_text`."""
        from ..export.text import to_text
        return to_text(self, **options)

    def to_scipy(self, values: Mapping[str, float] | None = None, *, t: float = 0.0,
                 **options: Any) -> scipy.signal.StateSpace:
        """Numeric LTI ``ẋ = L⁻¹A x + L⁻¹B u`` as ``scipy.signal.StateSpace``; see
        :func:`pog.export.lti.to_scipy`."""
        from ..export.lti import to_scipy
        return to_scipy(self, values, t=t, **options)

    def to_control(self, values: Mapping[str, float] | None = None, *, t: float = 0.0,
                   nonlinear: str = "error") -> Any:
        """python-control ``StateSpace`` with the state, input and output names; see
        :func:`pog.export.lti.to_control`."""
        from ..export.lti import to_control
        return to_control(self, values, t=t, nonlinear=nonlinear)

    def linearize(self, x0: Mapping[str, float] | None = None,
                  u0: Mapping[str, float] | None = None, t0: float = 0.0) -> "Model":
        """The tangent model ``L δẋ = A_lin δx + B_lin δu`` at ``(x0, u0, t0)`` in the
        deviation variables; see :func:`pog.symbolic.linearize.linearize`."""
        from .linearize import linearize
        return linearize(self, x0, u0, t0)

    def steady_state(self, u0: Mapping[str, float] | None = None, *,
                     guess: Mapping[str, float] | None = None,
                     values: Mapping[str, float] | None = None, t: float = 0.0,
                     tol: float = 1e-10) -> dict[str, float]:
        """A state with ``A x + B u0 + n = 0`` by name (SI); see
        :func:`pog.symbolic.linearize.steady_state`."""
        from .linearize import steady_state
        return steady_state(self, u0, guess=guess, values=values, t=t, tol=tol)

    def numeric(self, values: Mapping[str, float] | None = None, *, t: float = 0.0,
                nonlinear: str = "error") -> NumericMatrices:
        """``(L, A, B, C, D)`` as numpy arrays with the parameter values (SI) of the model,
        overridden by ``values``, at time ``t`` (a named tuple: ``num.A`` or ``L, A, B, C, D
        = model.numeric()``); see :func:`pog.export.lti.numeric_matrices`. ``L`` is not
        inverted: ``L ẋ = A x + B u``, ``y = C x + D u``."""
        from ..export.lti import numeric_matrices
        return numeric_matrices(self, values, t=t, nonlinear=nonlinear)

    def _repr_latex_(self) -> str:
        """Jupyter's view: the equations as :meth:`to_latex` writes them for a paper (for a
        reduced model the congruence first), without the symbol table (a ``tabular``, which
        MathJax does not render) and the ``%`` comment lines; see
        :func:`pog.export.latex.notebook_latex`."""
        from ..export.latex import notebook_latex
        return notebook_latex(self)

    def __repr__(self) -> str:
        return (f"Model({self.name!r}, {self.n_states} states, {len(self.inputs)} inputs, "
                f"{len(self.outputs)} outputs)")
