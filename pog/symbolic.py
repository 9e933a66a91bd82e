"""Symbolic derivation: a power-oriented graph → its POG state-space model.

The model is ::

    L ẋ = A x + B u + n(x, u, t),      y = C x + D u + n_y(x, u, t)

with ``L`` block diagonal (one block per energy store), ``A`` the power matrix, ``B`` the
input matrix and ``n`` the explicit nonlinear terms of nonlinear static blocks. Gains that
depend on time or on a state stay inside ``A`` (the PMSM's ``p² w_m L_se``), as POG writes
them. The stored energy is ``E = ½ xᵀ L x``.

The derivation reads each store's input off the graph as a sparse linear combination of the
states and inputs it receives (through connection blocks and static blocks), so its cost
grows with the number of sections, not with the square of the number of states; sympy
work is one product per block, and nothing is simplified or inverted.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Iterable, Mapping

import sympy as sp

from .errors import CoefficientError, ModelError, ParameterError
from .expr import TIME
from .graph import Graph, Node, Parameter, Section, symbol_for

__all__ = ["Model", "Block", "PowerBalance", "PassivityReport", "derive"]


@dataclasses.dataclass(frozen=True)
class Block:
    """Where an energy store's states sit in ``x``: ``x[start:stop]``."""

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
    ``blocks`` lists where every energy store's states are in ``x``. ``symbols`` maps each
    symbol to its display name (``em2__I_q`` → ``em2.I_q``).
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
    blocks: tuple[Block, ...] = ()
    dissipation: Mapping[str, sp.Expr] = dataclasses.field(default_factory=dict)
    supply: Mapping[str, sp.Expr] = dataclasses.field(default_factory=dict)
    section_variables: Mapping[str, tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]] = \
        dataclasses.field(default_factory=dict)
    descriptions: Mapping[str, str] = dataclasses.field(default_factory=dict)
    history: tuple[str, ...] = ()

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
        """Energy of each store, ``½ x_iᵀ L_i x_i`` (J), by block name."""
        out = {}
        for b in self.blocks:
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
        for M in (self.L, self.A, self.B, self.C, self.D, self.nonlinear, self.output_nonlinear):
            out |= M.free_symbols
            out |= M.atoms(sp.core.function.AppliedUndef)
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

    def values(self, overrides: Mapping[str, float] | None = None, *,
               strict: bool = True) -> dict[sp.Basic, float]:
        """Numeric values of the parameters as a ``{symbol: value}`` map.

        ``overrides`` replaces values by parameter name. With ``strict``, a parameter the
        matrices need but has no value raises :class:`~pog.errors.ParameterError`.
        """
        overrides = dict(overrides or {})
        for k in overrides:
            if k not in self.parameters:
                import difflib
                near = difflib.get_close_matches(k, list(self.parameters), n=3)
                raise ParameterError(f"unknown parameter {k!r} for model {self.name!r}",
                                     where=k, hint=("did you mean " + " or ".join(near) + "?")
                                     if near else "see Model.parameters")
        out: dict[sp.Basic, float] = {}
        missing = []
        for name, p in self.parameters.items():
            v = overrides.get(name, p.value)
            if v is None:
                if p.symbol in self.free_symbols and not p.time_varying:
                    missing.append(name)
                continue
            out[p.symbol] = float(v)
        if strict and missing:
            raise ParameterError(f"model {self.name!r}: parameters without a value: "
                                 f"{', '.join(missing)}", where=", ".join(missing),
                                 hint="give them values (Graph.parameter or --set NAME=VALUE)")
        return out

    def subs(self, values: Mapping[Any, Any]) -> "Model":
        """A copy with some parameters replaced by numbers or expressions (by name or symbol)."""
        sub = {}
        for k, v in values.items():
            if isinstance(k, str) and k not in self.parameters:
                import difflib
                near = difflib.get_close_matches(k, list(self.parameters), n=3)
                raise ParameterError(f"unknown parameter {k!r} for model {self.name!r}",
                                     where=k, hint=("did you mean " + " or ".join(near) + "?")
                                     if near else "see Model.parameters")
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
            blocks=tuple(dataclasses.replace(b, coefficient=b.coefficient.xreplace(sub))
                         for b in self.blocks),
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
        for b in self.blocks:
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
        from .export.latex import to_latex
        return to_latex(self, **options)

    def to_json(self, **options: Any) -> dict:
        """The model as JSON-ready data; see :func:`pog.export.jsonfmt.to_json`."""
        from .export.jsonfmt import to_json
        return to_json(self, **options)

    def to_text(self, **options: Any) -> str:
        """A plain-text listing of the model; see :func:`pog.export.text.to_text`."""
        from .export.text import to_text
        return to_text(self, **options)

    def to_scipy(self, values: Mapping[str, float] | None = None, *, t: float = 0.0,
                 **options: Any):
        """Numeric LTI ``ẋ = L⁻¹A x + L⁻¹B u`` as ``scipy.signal.StateSpace``; see
        :func:`pog.export.lti.to_scipy`."""
        from .export.lti import to_scipy
        return to_scipy(self, values, t=t, **options)

    def __repr__(self) -> str:
        return (f"Model({self.name!r}, {self.n_states} states, {len(self.inputs)} inputs, "
                f"{len(self.outputs)} outputs)")


# ----------------------------------------------------------------------------------------
# Derivation
# ----------------------------------------------------------------------------------------

class _Signal:
    """A vector signal as a sparse linear combination of store states and source inputs plus
    an explicit nonlinear part: ``Σ C_j x_j + Σ D_k u_k + n``."""

    __slots__ = ("dim", "x", "u", "n")

    def __init__(self, dim: int):
        self.dim = dim
        self.x: dict[str, sp.Matrix] = {}
        self.u: dict[str, sp.Matrix] = {}
        self.n: sp.Matrix | None = None

    @classmethod
    def of(cls, key: str, dim: int, which: str) -> "_Signal":
        s = cls(dim)
        getattr(s, which)[key] = sp.eye(dim)
        return s

    def scaled(self, G: sp.Matrix) -> "_Signal":
        out = _Signal(G.rows)
        out.x = {k: _mul(G, v) for k, v in self.x.items()}
        out.u = {k: _mul(G, v) for k, v in self.u.items()}
        out.n = None if self.n is None else _mul(G, self.n)
        return out

    def add(self, other: "_Signal", sign: int = 1) -> None:
        for mine, theirs in ((self.x, other.x), (self.u, other.u)):
            for k, v in theirs.items():
                v = v if sign == 1 else -v
                mine[k] = mine[k] + v if k in mine else v
        if other.n is not None:
            n = other.n if sign == 1 else -other.n
            self.n = n if self.n is None else self.n + n

    def expression(self, xsym: Mapping[str, sp.Matrix], usym: Mapping[str, sp.Matrix]) -> sp.Matrix:
        e = sp.zeros(self.dim, 1)
        for k, v in self.x.items():
            e += v * xsym[k]
        for k, v in self.u.items():
            e += v * usym[k]
        if self.n is not None:
            e += self.n
        return e


def _mul(G: sp.Matrix, M: sp.Matrix) -> sp.Matrix:
    if G.shape == (1, 1):
        g = G[0, 0]
        if g == 1:
            return M
        if M.shape == (1, 1):  # scalar chains: skip sympy's matrix product machinery
            return sp.Matrix([[g * M[0, 0]]])
        return -M if g == -1 else M * g
    return G * M


def derive(graph: Graph, *, conjugate_outputs: bool = True) -> Model:
    """Derive the POG state-space model of ``graph``.

    Each energy store ``i`` contributes ``L_i ẋ_i = Σ_s σ_s v_s`` where ``v_s`` is what the
    block at the other end of section ``s`` sends (a store sends its state, a source its
    input, a static block ``β`` times what it receives, a connection block ``K`` or ``Kᵀ``
    times what reaches its other port) and ``σ_s = +1`` on sections oriented into the block,
    ``−1`` on sections leaving it. A source's conjugate output is minus what it receives, so
    that ``uᵀ y`` is the power it delivers. A connection block of gain ``K`` from store ``j``
    to store ``i`` thus gives ``A[i, j] = K``, ``A[j, i] = −Kᵀ``; a static block ``β`` on
    ``v = gᵀ x`` gives ``−β g gᵀ``.

    ``conjugate_outputs`` adds every source's conjugate output ``y`` (named ``y_<input>``,
    ``em2.y_<input>`` in a scope) before the graph's own outputs.
    """
    graph.validate()
    blocks = graph.blocks
    stores = [b for b in blocks if b.role == "storage"]
    sources = [b for b in blocks if b.role == "source"]
    _check_coefficients(graph, stores)
    _check_dissipation(graph, [b for b in blocks if b.role == "static"
                               and hasattr(b, "coefficient")])

    tv_params = {p.name.replace(".", "__"): p.symbol for p in graph.parameters.values()
                 if p.time_varying}

    def resolve(M: sp.Matrix) -> sp.Matrix:
        # a parameter declared time-varying appears as name(t) even where written as name
        if not tv_params:
            return M
        return M.xreplace({sp.Symbol(k): v for k, v in tv_params.items()})

    xsym: dict[str, sp.Matrix] = {}
    states: list[sp.Symbol] = []
    layout: list[Block] = []
    for b in stores:
        syms = [symbol_for(s) for s in b.states]
        xsym[b.name] = sp.Matrix(syms)
        layout.append(Block(b.name, b.type_name, b.quantity, b.kind, len(states),
                            len(states) + len(syms), sp.ImmutableMatrix(resolve(b.coefficient)),
                            None if getattr(b, "stiffness", None) is None
                            else sp.ImmutableMatrix(resolve(b.stiffness)), b.time_varying))
        states.extend(syms)
    usym: dict[str, sp.Matrix] = {}
    inputs: list[sp.Symbol] = []
    for b in sources:
        syms = [symbol_for(s) for s in b.inputs]
        usym[b.name] = sp.Matrix(syms)
        inputs.extend(syms)

    received_cache: dict[str, _Signal] = {}
    sent_cache: dict[tuple[str, str], _Signal] = {}

    def sent(section: Section, toward: str) -> _Signal:
        """What the block at the far end of ``section`` sends toward ``toward``."""
        other = section.src if section.dst == toward else section.dst
        ob = graph.block(other)
        if ob.role == "storage":
            return _Signal.of(other, ob.dim, "x")
        if ob.role == "source":
            return _Signal.of(other, ob.dim, "u")
        if ob.role == "static":
            r = received(other)
            if hasattr(ob, "coefficient"):
                return r.scaled(resolve(ob.coefficient))
            v = r.expression(xsym, usym)[0, 0]
            out = _Signal(1)
            out.n = sp.Matrix([[resolve(sp.Matrix([[ob.output(v)]]))[0, 0]]])
            return out
        if ob.role == "connection":
            # leaving through the out-port means it came in at the in-port, and back
            out_port = section.src == other
            key = (other, "out" if out_port else "in")
            if key not in sent_cache:
                far = graph.nx.in_edges(other, data=True) if out_port else \
                    graph.nx.out_edges(other, data=True)
                total = _Signal(ob.dim_in if out_port else ob.dim_out)
                for _, _, d in far:
                    total.add(sent(d["section"], other))
                G = resolve(ob.gain)
                sent_cache[key] = total.scaled(G if out_port else G.T)
            return sent_cache[key]
        raise ModelError(f"cannot derive through {ob.role} {other!r}", where=other)

    def received(name: str) -> _Signal:
        if name not in received_cache:
            b = graph.block(name)
            total = _Signal(b.dim_in)
            for s in graph.sections_of(name):
                total.add(sent(s, name), 1 if s.dst == name else -1)
            received_cache[name] = total
        return received_cache[name]

    n = len(states)
    m = len(inputs)
    xindex = {b.name: lay.start for b, lay in zip(stores, layout)}
    uindex: dict[str, int] = {}
    k = 0
    for b in sources:
        uindex[b.name] = k
        k += b.dim

    Ldok: dict[tuple[int, int], sp.Expr] = {}
    Adok: dict[tuple[int, int], sp.Expr] = {}
    Bdok: dict[tuple[int, int], sp.Expr] = {}
    nl = [sp.Integer(0)] * n

    def scatter(dok, r0, c0, M):
        for (i, j), v in sp.SparseMatrix(M).todok().items():
            key = (r0 + i, c0 + j)
            val = dok.get(key, 0) + v
            if val == 0:
                dok.pop(key, None)
            else:
                dok[key] = val

    for b, lay in zip(stores, layout):
        r0 = lay.start
        Lb = resolve(b.coefficient)
        scatter(Ldok, r0, r0, Lb)
        sig = received(b.name)
        for key, M in sig.x.items():
            scatter(Adok, r0, xindex[key], M)
        for key, M in sig.u.items():
            scatter(Bdok, r0, uindex[key], M)
        if sig.n is not None:
            for i in range(b.dim):
                nl[r0 + i] += sig.n[i, 0]
        dL = Lb.diff(TIME)
        if not dL.is_zero_matrix and b.time_varying != "state":
            factor = -1 if b.time_varying == "momentum" else -sp.Rational(1, 2)
            scatter(Adok, r0, r0, factor * dL)

    # outputs: each source's conjugate (power delivered = uᵀ y), then the graph's own
    out_names: list[str] = []
    Crows: list[dict[int, sp.Expr]] = []
    Drows: list[dict[int, sp.Expr]] = []
    ny: list[sp.Expr] = []
    supply: dict[str, sp.Expr] = {}
    if conjugate_outputs:
        for b in sources:
            sig = received(b.name)
            y = -sig.expression(xsym, usym)
            supply[b.name] = sp.expand((usym[b.name].T * y)[0, 0])
            neg = sig.scaled(-sp.eye(b.dim))
            for i in range(b.dim):
                crow: dict[int, sp.Expr] = {}
                drow: dict[int, sp.Expr] = {}
                for key, M in neg.x.items():
                    for j in range(M.cols):
                        if M[i, j] != 0:
                            crow[xindex[key] + j] = crow.get(xindex[key] + j, 0) + M[i, j]
                for key, M in neg.u.items():
                    for j in range(M.cols):
                        if M[i, j] != 0:
                            drow[uindex[key] + j] = drow.get(uindex[key] + j, 0) + M[i, j]
                Crows.append(crow)
                Drows.append(drow)
                ny.append(neg.n[i, 0] if neg.n is not None else sp.Integer(0))
                out_names.append(_conjugate_name(b.inputs[i]))
    else:
        for b in sources:
            y = -received(b.name).expression(xsym, usym)
            supply[b.name] = sp.expand((usym[b.name].T * y)[0, 0])

    known = {s.name: s for s in (*states, *inputs)}
    for oname, expr in graph.outputs.items():
        expr = resolve(sp.Matrix([[expr]]))[0, 0]
        expr = expr.xreplace({sp.Symbol(k): v for k, v in known.items()})
        crow, drow, rest = _linear_split(expr, states, inputs)
        Crows.append(crow)
        Drows.append(drow)
        ny.append(rest)
        out_names.append(oname)

    dissipation: dict[str, sp.Expr] = {}
    for b in blocks:
        if b.role == "static":
            v = received(b.name).expression(xsym, usym)
            f = _static_output(graph, b, received(b.name), xsym, usym, resolve)
            dissipation[b.name] = sp.expand((v.T * f)[0, 0])

    section_vars: dict[str, tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]] = {}
    for s in graph.sections:
        fwd = sent(s, s.dst).expression(xsym, usym)
        bwd = sent(s, s.src).expression(xsym, usym)
        section_vars[s.name] = (sp.ImmutableMatrix(fwd), sp.ImmutableMatrix(bwd))

    def sparse(rows, cols, dok):
        return sp.ImmutableSparseMatrix(rows, cols, dok)

    p = len(out_names)
    Cdok = {(i, j): v for i, row in enumerate(Crows) for j, v in row.items() if v != 0}
    Ddok = {(i, j): v for i, row in enumerate(Drows) for j, v in row.items() if v != 0}
    descriptions = {b.name: b.description for b in blocks if b.description}
    descriptions.update({name: par.description for name, par in graph.parameters.items()
                         if par.description})
    params = _collect_parameters(graph, [Ldok, Adok, Bdok, Cdok, Ddok], nl + ny, states, inputs)
    return Model(
        name=graph.name,
        states=tuple(states), inputs=tuple(inputs), outputs=tuple(out_names),
        L=sparse(n, n, Ldok), A=sparse(n, n, Adok), B=sparse(n, m, Bdok),
        C=sparse(p, n, Cdok), D=sparse(p, m, Ddok),
        nonlinear=sp.ImmutableMatrix(n, 1, nl), output_nonlinear=sp.ImmutableMatrix(p, 1, ny),
        parameters=params, blocks=tuple(layout), dissipation=dissipation, supply=supply,
        section_variables=section_vars, descriptions=descriptions,
        history=(f"derived from graph {graph.name!r}: {len(blocks)} blocks, "
                 f"{len(graph.sections)} sections",),
    )


def _conjugate_name(input_name: str) -> str:
    """Name of a source's conjugate output: ``y_V_a``, or ``em2.y_V_q`` for a scoped input."""
    scope, _, local = input_name.rpartition(".")
    return f"{scope}.y_{local}" if scope else f"y_{local}"


def _static_output(graph, b, sig, xsym, usym, resolve) -> sp.Matrix:
    if hasattr(b, "coefficient"):
        return sig.scaled(resolve(b.coefficient)).expression(xsym, usym)
    v = sig.expression(xsym, usym)[0, 0]
    return resolve(sp.Matrix([[b.output(v)]]))


def _linear_split(expr: sp.Expr, states, inputs):
    """Split ``expr`` into ``C x + D u + rest`` where ``C``, ``D`` do not depend on x, u."""
    xs = list(states) + list(inputs)
    xset = set(xs)
    expr = sp.expand(expr)
    crow, drow = {}, {}
    rest = expr
    for i, s in enumerate(xs):
        c = sp.diff(expr, s)
        if c == 0 or c.free_symbols & xset:
            continue
        if i < len(states):
            crow[i] = c
        else:
            drow[i - len(states)] = c
        rest = rest - c * s
    return crow, drow, sp.expand(rest)


def _check_coefficients(graph: Graph, stores: Iterable[Node]) -> None:
    """Energy coefficients must be symmetric and positive; those with numeric values are
    checked numerically, symbolic ones by their sign where sympy can tell."""
    import numpy as np

    state_syms = {symbol_for(s) for b in stores for s in b.states}
    values = {p.symbol: p.value for p in graph.parameters.values()
              if p.value is not None and not p.time_varying}
    for b in stores:
        L = b.coefficient
        where = f"node {b.name!r}"
        if not L.is_symmetric():
            raise CoefficientError(f"{where}: energy coefficient is not symmetric: {L.tolist()}",
                                   where=b.name, hint="L must be symmetric positive definite")
        if L.free_symbols & state_syms:
            raise CoefficientError(f"{where}: energy coefficient depends on a state",
                                   where=b.name,
                                   hint="pog supports L(t), not L(x); model the dependence "
                                        "through a state-modulated connection block")
        for i in range(L.rows):
            # physical parameters are positive: judge the sign of the diagonal under that
            # assumption, so that "-J_1" is caught while "J_1" is accepted
            d = L[i, i].xreplace({s: sp.Dummy(s.name, positive=True) for s in L[i, i].free_symbols})
            if d.is_zero:
                raise CoefficientError(f"{where}: energy coefficient is zero", where=b.name,
                                       hint="a store needs L > 0; for K → ∞ or J → 0 use a "
                                            "rigid reduction (pog.reduce_rigid)")
            if d.is_negative or d.is_nonpositive:
                raise CoefficientError(f"{where}: energy coefficient {L[i, i]} is not positive",
                                       where=b.name, hint="inertias, masses, inductances, "
                                                          "capacitances and compliances are > 0")
        num = L.xreplace(values)
        if not num.free_symbols and not num.atoms(sp.core.function.AppliedUndef):
            try:
                ev = np.linalg.eigvalsh(np.array(num.evalf(), dtype=float))
            except (TypeError, ValueError):
                continue
            if ev.min() <= 0:
                bad = [s.name for s in L.free_symbols]
                raise CoefficientError(
                    f"{where}: energy coefficient is not positive with the given values "
                    f"(smallest eigenvalue {ev.min():.6g}; parameters {', '.join(bad) or '-'})",
                    where=b.name, hint="check the parameter values and their signs")


def _check_dissipation(graph: Graph, statics: Iterable[Node]) -> None:
    """Linear static blocks must dissipate: ``β`` symmetric positive semidefinite. Judged
    numerically with the given values, else by sign with parameters taken as positive, so
    that ``-b_m`` or a value ``R_a = -1`` is an error rather than a silently active model."""
    import numpy as np

    values = {p.symbol: p.value for p in graph.parameters.values()
              if p.value is not None and not p.time_varying}
    hint = ("a static block takes power out (friction, damping, resistance >= 0); "
            "a source of power is a source block")
    for b in statics:
        beta = b.coefficient
        where = f"node {b.name!r}"
        if not beta.is_symmetric():
            raise CoefficientError(f"{where}: dissipation coefficient is not symmetric",
                                   where=b.name, hint=hint)
        for i in range(beta.rows):
            d = beta[i, i].xreplace({s: sp.Dummy(s.name, positive=True)
                                     for s in beta[i, i].free_symbols})
            if d.is_negative:
                raise CoefficientError(f"{where}: dissipation coefficient {beta[i, i]} is "
                                       "negative", where=b.name, hint=hint)
        num = beta.xreplace(values)
        if not num.free_symbols and not num.atoms(sp.core.function.AppliedUndef):
            try:
                ev = np.linalg.eigvalsh(np.array(num.evalf(), dtype=float))
            except (TypeError, ValueError):
                continue
            if ev.min() < -1e-12 * max(1.0, float(np.abs(ev).max())):
                bad = sorted(s.name for s in beta.free_symbols)
                raise CoefficientError(
                    f"{where}: dissipation coefficient is negative with the given values "
                    f"(smallest eigenvalue {ev.min():.6g}; parameters {', '.join(bad) or '-'})",
                    where=b.name, hint=hint)


def _collect_parameters(graph: Graph, doks, exprs, states, inputs) -> dict[str, Parameter]:
    """The declared parameters plus every other symbol the model uses (as symbolic ones)."""
    used: set[sp.Basic] = set()
    for dok in doks:
        for v in dok.values():
            used |= v.free_symbols
            used |= v.atoms(sp.core.function.AppliedUndef)
    for e in exprs:
        used |= e.free_symbols
        used |= e.atoms(sp.core.function.AppliedUndef)
    params = dict(graph.parameters)
    declared = {p.symbol for p in params.values()} | {symbol_for(p.name) for p in params.values()}
    skip = set(states) | set(inputs) | {TIME}
    for s in sorted(used, key=str):
        if s in skip or s in declared:
            continue
        if isinstance(s, sp.core.function.AppliedUndef):
            name = s.func.__name__.replace("__", ".")
            params[name] = Parameter(name, None, "", "", True)
        elif isinstance(s, sp.Symbol):
            name = s.name.replace("__", ".")
            params[name] = Parameter(name)
    return params
