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
work is one product per block, and nothing is simplified or inverted. Before any algebra the
energy coefficients are checked (symmetric, positive) and the linear static blocks (they
must dissipate).
"""

from __future__ import annotations

from typing import Iterable, Mapping, Sequence, cast

import sympy as sp

from ..errors import CoefficientError, ModelError
from ..expr import TIME
from ..graph import (Connection, Graph, NonlinearStatic, Parameter, Section, Source, Static,
                     Storage, symbol_for)
from .collector import without_collector
from .lazy import LazyMapping
from .matrices import immutable_column, immutable_sparse
from .model import Model, StateSlot
from .monomials import symbols_of, times

__all__ = ["derive", "linear_split", "check_graph"]


class _Scalar:
    """A 1×1 block ``[e]`` of a signal: the few matrix operations the derivation uses, on
    the entry itself (sympy's 1×1 matrices cost a fresh ``DomainMatrix`` per operation,
    which was half the cost of deriving a scalar chain). Never leaves the derivation."""

    __slots__ = ("e",)
    shape = (1, 1)
    rows = cols = 1

    def __init__(self, e: sp.Expr):
        self.e = e

    def __getitem__(self, ij: tuple[int, int]) -> sp.Expr:
        if ij != (0, 0):
            raise IndexError(ij)
        return self.e

    def __iter__(self):
        yield self.e

    @property
    def T(self) -> "_Scalar":
        return self

    def xreplace(self, rule) -> "_Scalar":
        return _Scalar(self.e.xreplace(rule))


def _real(M) -> sp.Matrix:
    """A sympy matrix of ``M`` (a :class:`_Scalar` or already a matrix)."""
    return sp.Matrix([[M.e]]) if isinstance(M, _Scalar) else M


#: identity blocks by size, shared by every signal (never modified)
_EYE: dict[int, object] = {1: _Scalar(sp.S.One)}


class _Signal:
    """A vector signal as a sparse linear combination of store states and source inputs plus
    an explicit nonlinear part: ``Σ C_j x_j + Σ D_k u_k + n``."""

    __slots__ = ("dim", "x", "u", "n", "_expr")

    def __init__(self, dim: int):
        self.dim = dim
        self.x: dict[str, sp.Matrix] = {}
        self.u: dict[str, sp.Matrix] = {}
        self.n: sp.Matrix | None = None
        self._expr: sp.Matrix | None = None

    @classmethod
    def of(cls, key: str, dim: int, which: str) -> "_Signal":
        s = cls(dim)
        if dim not in _EYE:
            _EYE[dim] = sp.ImmutableMatrix(sp.eye(dim))
        getattr(s, which)[key] = _EYE[dim]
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
                v = v if sign == 1 else _neg(v)
                mine[k] = _plus(mine[k], v) if k in mine else v
        if other.n is not None:
            n = other.n if sign == 1 else _neg(other.n)
            self.n = n if self.n is None else _plus(self.n, n)

    def expression(self, xsym: Mapping[str, sp.Matrix], usym: Mapping[str, sp.Matrix]) -> sp.Matrix:
        """``Σ C_j x_j + Σ D_k u_k + n`` (formed once: a signal is complete when read)."""
        if self._expr is None:
            self._expr = self._expression(xsym, usym)
        return self._expr

    def _expression(self, xsym: Mapping[str, sp.Matrix], usym: Mapping[str, sp.Matrix]
                    ) -> sp.Matrix:
        if self.dim == 1 and all(v.shape == (1, 1) for v in (*self.x.values(),
                                                             *self.u.values())):
            # scalar signals (most of a drivetrain): one sum, not 1×1 matrix products
            terms = [times(v[0, 0], xsym[k][0, 0]) for k, v in self.x.items()
                     if xsym[k].rows == 1]
            terms += [times(v[0, 0], usym[k][0, 0]) for k, v in self.u.items()
                      if usym[k].rows == 1]
            if len(terms) == len(self.x) + len(self.u):
                if self.n is not None:
                    terms.append(self.n[0, 0])
                return _m1(sp.Add(*terms))
        e = sp.zeros(self.dim, 1)
        for k, v in self.x.items():
            e += _real(v) * xsym[k]
        for k, v in self.u.items():
            e += _real(v) * usym[k]
        if self.n is not None:
            e += _real(self.n)
        return e


def _m1(e: sp.Expr) -> _Scalar:
    """The 1×1 block ``[e]``."""
    return _Scalar(sp.sympify(e))


def _dot(a: sp.Matrix, b: sp.Matrix) -> sp.Expr:
    """``aᵀ b`` of two column vectors (a power), as a sum of products: sympy's matrix
    product costs tens of milliseconds even for 1×1."""
    return sp.Add(*[a[i, 0] * b[i, 0] for i in range(a.rows)])


def _monomial(e: sp.Expr) -> bool:
    """Whether ``e`` is a number, a symbol, a function of symbols (``J(t)``), an integer power
    of one of these, or a product of such: nothing :func:`sympy.expand` would rewrite."""
    if e.is_Number or e.is_Symbol:
        return True
    if e.is_Pow:
        return e.exp.is_Integer and _monomial(e.base) and not e.base.is_Mul
    if e.is_Mul:
        return all(_monomial(a) and not a.is_Mul for a in e.args)
    if isinstance(e, sp.core.function.AppliedUndef):
        return all(a.is_Symbol for a in e.args)
    return False


def _expanded_dot(a: sp.Matrix, b: sp.Matrix) -> sp.Expr:
    """``expand(aᵀ b)`` (a power as a sum of monomials). Where every entry of ``a`` and ``b``
    is already a sum of monomials, the product is distributed term by term, which gives what
    :func:`sympy.expand` gives (sympy's ``Add`` and ``Mul`` are canonical) at a fraction of
    its cost; otherwise it is :func:`sympy.expand`."""
    terms: list[sp.Expr] = []
    for i in range(a.rows):
        ta, tb = sp.Add.make_args(a[i, 0]), sp.Add.make_args(b[i, 0])
        if not all(_monomial(t) for t in (*ta, *tb)):
            return sp.expand(_dot(a, b))
        terms.extend(times(x, y) for x in ta for y in tb)
    return sp.Add(*terms)


def _neg(M: sp.Matrix) -> sp.Matrix:
    return _m1(-M[0, 0]) if M.shape == (1, 1) else -_real(M)


def _plus(a: sp.Matrix, b: sp.Matrix) -> sp.Matrix:
    return _m1(a[0, 0] + b[0, 0]) if a.shape == (1, 1) == b.shape else _real(a) + _real(b)


def _mul(G: sp.Matrix, M: sp.Matrix) -> sp.Matrix:
    if G.shape == (1, 1):
        g = G[0, 0]
        if g == 1:
            return M
        if M.shape == (1, 1):  # scalar chains: skip sympy's matrix product machinery
            return _m1(times(g, M[0, 0]))
        return -M if g == -1 else M * g
    return G * M[0, 0] if isinstance(M, _Scalar) else G * M


@without_collector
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
    check_graph(graph)
    blocks = graph.blocks
    stores = cast("list[Storage]", [b for b in blocks if b.role == "storage"])
    sources = cast("list[Source]", [b for b in blocks if b.role == "source"])

    tv_params = {p.name.replace(".", "__"): p.symbol for p in graph.parameters.values()
                 if p.time_varying}

    def resolve(M: sp.Matrix) -> sp.Matrix:
        # a parameter declared time-varying appears as name(t) even where written as name
        if not tv_params:
            return M
        return M.xreplace({sp.Symbol(k): v for k, v in tv_params.items()})

    xsym, states, layout = _state_slots(stores, resolve)
    usym: dict[str, sp.Matrix] = {}
    inputs: list[sp.Symbol] = []
    for b in sources:
        syms = [symbol_for(s) for s in b.inputs]
        usym[b.name] = sp.Matrix(syms)
        inputs.extend(syms)

    received_cache: dict[str, _Signal] = {}
    sent_cache: dict[tuple[str, str], _Signal] = {}
    static_cache: dict[str, _Signal] = {}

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
                return static_sent(other)
            v = r.expression(xsym, usym)[0, 0]
            out = _Signal(1)
            out.n = _m1(resolve(_m1(cast(NonlinearStatic, ob).output(v)))[0, 0])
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
                G = resolve(cast(Connection, ob).gain)
                sent_cache[key] = total.scaled(G if out_port else G.T)
            return sent_cache[key]
        raise ModelError(f"cannot derive through {ob.role} {other!r}", where=other)

    def static_sent(name: str) -> _Signal:
        """``β v``: what the linear static block ``name`` sends (the same toward each side)."""
        if name not in static_cache:
            ob = cast(Static, graph.block(name))
            static_cache[name] = received(name).scaled(resolve(ob.coefficient))
        return static_cache[name]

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

    for store, lay in zip(stores, layout):
        r0 = lay.start
        Lb = resolve(store.coefficient)
        _scatter(Ldok, r0, r0, Lb)
        sig = received(store.name)
        for key, M in sig.x.items():
            _scatter(Adok, r0, xindex[key], M)
        for key, M in sig.u.items():
            _scatter(Bdok, r0, uindex[key], M)
        if sig.n is not None:
            for i in range(store.dim):
                nl[r0 + i] += sig.n[i, 0]
        dL = Lb.diff(TIME) if TIME in Lb.free_symbols else None
        if dL is not None and not dL.is_zero_matrix and store.time_varying != "state":
            factor = -1 if store.time_varying == "momentum" else -sp.Rational(1, 2)
            _scatter(Adok, r0, r0, factor * dL)

    # outputs: each source's conjugate (power delivered = uᵀ y), then the graph's own
    out_names: list[str] = []
    Crows: list[dict[int, sp.Expr]] = []
    Drows: list[dict[int, sp.Expr]] = []
    ny: list[sp.Expr] = []
    supply: dict[str, sp.Expr] = {}
    if conjugate_outputs:
        for b in sources:
            sig = received(b.name)
            y = _neg(sig.expression(xsym, usym))
            supply[b.name] = _expanded_dot(usym[b.name], y)
            for i, (crow, drow, n_i) in enumerate(_rows_of(sig.scaled(-sp.eye(b.dim)),
                                                          xindex, uindex)):
                Crows.append(crow)
                Drows.append(drow)
                ny.append(n_i)
                out_names.append(_conjugate_name(b.inputs[i]))
    else:
        for b in sources:
            y = _neg(received(b.name).expression(xsym, usym))
            supply[b.name] = _expanded_dot(usym[b.name], y)

    known = {s.name: s for s in (*states, *inputs)}
    for oname, expr in graph.outputs.items():
        expr = resolve(sp.Matrix([[expr]]))[0, 0]
        expr = expr.xreplace({sp.Symbol(k): v for k, v in known.items()})
        crow, drow, rest = linear_split(expr, states, inputs)
        Crows.append(crow)
        Drows.append(drow)
        ny.append(rest)
        out_names.append(oname)

    dissipation: dict[str, sp.Expr] = {}
    for block in blocks:
        if block.role == "static":
            v = received(block.name).expression(xsym, usym)
            if hasattr(block, "coefficient"):
                f = static_sent(block.name).expression(xsym, usym)
            else:
                f = _static_output(graph, block, received(block.name), xsym, usym, resolve)
            dissipation[block.name] = _expanded_dot(v, f)

    def section_variables() -> dict[str, tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]]:
        # what travels each way along each section: formed when first read (half of the
        # algebra of a long chain, and read only by exports and reports)
        out = {}
        for s in graph.sections:
            fwd = sent(s, s.dst).expression(xsym, usym)
            bwd = sent(s, s.src).expression(xsym, usym)
            out[s.name] = (immutable_column(list(fwd)), immutable_column(list(bwd)))
        return out

    section_vars = LazyMapping([s.name for s in graph.sections], section_variables)

    sparse = immutable_sparse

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
        parameters=params, slots=tuple(layout), dissipation=dissipation, supply=supply,
        section_variables=section_vars, descriptions=descriptions,
        latex_names={x: tex for b in blocks if isinstance(b, Storage)
                     for x, tex in zip(b.states, b.latex) if tex},
        history=(f"derived from graph {graph.name!r}: {len(blocks)} blocks, "
                 f"{len(graph.sections)} sections",),
    )


def _state_slots(stores: Iterable[Storage], resolve
                 ) -> tuple[dict[str, sp.Matrix], list[sp.Symbol], list[StateSlot]]:
    """The state symbols of every store (by store name), the state vector ``x`` in the
    stores' order, and where each store's states sit in it."""
    xsym: dict[str, sp.Matrix] = {}
    states: list[sp.Symbol] = []
    layout: list[StateSlot] = []
    for b in stores:
        syms = [symbol_for(s) for s in b.states]
        xsym[b.name] = immutable_column(syms)
        K = getattr(b, "stiffness", None)
        layout.append(StateSlot(b.name, b.type_name, b.quantity, b.kind, len(states),
                                len(states) + len(syms), _frozen(resolve(b.coefficient)),
                                None if K is None else _frozen(resolve(K)), b.time_varying))
        states.extend(syms)
    return xsym, states, layout


def _frozen(M: sp.Matrix) -> sp.ImmutableMatrix:
    """``sp.ImmutableMatrix(M)``, from ``M``'s own entries (not the general creation path)."""
    if isinstance(M, sp.ImmutableDenseMatrix):
        return M
    if isinstance(M, sp.MutableDenseMatrix):
        return M.as_immutable()
    return sp.ImmutableMatrix(M)


def _scatter(dok: dict[tuple[int, int], sp.Expr], r0: int, c0: int, M: sp.Matrix) -> None:
    """Add ``M`` into the dictionary of keys ``dok`` at row ``r0``, column ``c0``."""
    entries = {(0, 0): M[0, 0]} if M.shape == (1, 1) else sp.SparseMatrix(M).todok()
    for (i, j), v in entries.items():
        if v == 0:
            continue
        key = (r0 + i, c0 + j)
        val = dok[key] + v if key in dok else v
        if val == 0:
            dok.pop(key, None)
        else:
            dok[key] = val


def _rows_of(sig: _Signal, xindex: Mapping[str, int], uindex: Mapping[str, int]
             ) -> list[tuple[dict[int, sp.Expr], dict[int, sp.Expr], sp.Expr]]:
    """The rows ``(C row, D row, n)`` of the signal ``sig = C x + D u + n``, one per entry."""
    rows = []
    for i in range(sig.dim):
        crow: dict[int, sp.Expr] = {}
        drow: dict[int, sp.Expr] = {}
        for key, M in sig.x.items():
            for j in range(M.cols):
                if M[i, j] != 0:
                    crow[xindex[key] + j] = crow.get(xindex[key] + j, 0) + M[i, j]
        for key, M in sig.u.items():
            for j in range(M.cols):
                if M[i, j] != 0:
                    drow[uindex[key] + j] = drow.get(uindex[key] + j, 0) + M[i, j]
        rows.append((crow, drow, sig.n[i, 0] if sig.n is not None else sp.Integer(0)))
    return rows


def _conjugate_name(input_name: str) -> str:
    """Name of a source's conjugate output: ``y_V_a``, or ``em2.y_V_q`` for a scoped input."""
    scope, _, local = input_name.rpartition(".")
    return f"{scope}.y_{local}" if scope else f"y_{local}"


def _static_output(graph, b, sig, xsym, usym, resolve) -> sp.Matrix:
    """``f(v)`` of the nonlinear static block ``b`` on what it receives, ``sig``."""
    v = sig.expression(xsym, usym)[0, 0]
    return resolve(sp.Matrix([[b.output(v)]]))


def linear_split(expr: sp.Expr, states: Sequence[sp.Symbol], inputs: Sequence[sp.Symbol]
                 ) -> tuple[dict[int, sp.Expr], dict[int, sp.Expr], sp.Expr]:
    """Split ``expr`` into ``Σ_i c_i x_i + Σ_k d_k u_k + rest``, the ``c_i``, ``d_k`` free of
    the states and inputs (the output row of ``C x + D u + n_y``).

    Returns ``(crow, drow, rest)``: ``crow`` maps the position ``i`` of a state in ``states``
    to its coefficient ``c_i``, ``drow`` the position ``k`` of an input in ``inputs`` to
    ``d_k`` (only nonzero ones), and ``rest`` is the expanded remainder (terms nonlinear in
    the states or inputs, and terms free of them)."""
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


def check_graph(graph: Graph) -> None:
    """The checks :func:`derive` makes before any algebra: :meth:`Graph.validate`, energy
    coefficients symmetric and positive (numerically with the given values), linear
    dissipation positive semidefinite, nonlinear static maps dissipative. Raises the first
    :class:`~pog.errors.ModelError` found. A model found in the cache by its source
    (:class:`pog.compile.ModelSource`) is not derived, so its graph is checked by this."""
    graph.validate()
    blocks = graph.blocks
    _check_coefficients(graph, cast("list[Storage]", [b for b in blocks
                                                      if b.role == "storage"]))
    _check_dissipation(graph, cast("list[Static]", [b for b in blocks if b.role == "static"
                                                    and hasattr(b, "coefficient")]))
    _check_nonlinear_dissipation(graph, cast("list[NonlinearStatic]", [
        b for b in blocks if isinstance(b, NonlinearStatic)]))


def _positive_monomial(e: sp.Expr) -> bool:
    """Whether ``e`` is positive once its symbols are: a positive number times powers of
    symbols (``J_1``, ``1/K_1``, ``2 m r²``), judged without sympy's assumption system
    (which took a tenth of the derivation of a long chain, one store at a time)."""
    if e.is_Symbol:
        return True
    if e.is_Pow:
        return e.base.is_Symbol and e.exp.is_Rational
    if e.is_Mul:
        c, rest = e.as_coeff_Mul()
        return (c.is_Rational and c > 0 and
                all(_positive_monomial(a) and not a.is_Mul for a in sp.Mul.make_args(rest)))
    return e.is_Rational and e > 0


def _check_coefficients(graph: Graph, stores: Iterable[Storage]) -> None:
    """Energy coefficients must be symmetric and positive; those with numeric values are
    checked numerically, symbolic ones by their sign where sympy can tell."""
    state_syms = {symbol_for(s) for b in stores for s in b.states}
    values = _given_values(graph)
    for b in stores:
        L = b.coefficient
        where = f"node {b.name!r}"
        if L.shape != (1, 1) and not L.is_symmetric():
            raise CoefficientError(f"{where}: energy coefficient is not symmetric: {L.tolist()}",
                                   where=b.name, hint="L must be symmetric positive definite")
        if L.free_symbols & state_syms:
            raise CoefficientError(f"{where}: energy coefficient depends on a state",
                                   where=b.name,
                                   hint="pog supports L(t), not L(x); model the dependence "
                                        "through a state-modulated connection block")
        for i in range(L.rows):
            # physical parameters are positive: judge the sign of the diagonal under that
            # assumption, so that "-J_1" is caught while "J_1" is accepted (a lone symbol is)
            if _positive_monomial(L[i, i]):
                continue
            d = L[i, i].xreplace({s: sp.Dummy(s.name, positive=True) for s in L[i, i].free_symbols})
            if d.is_zero:
                raise CoefficientError(f"{where}: energy coefficient is zero", where=b.name,
                                       hint="a store needs L > 0; for K → ∞ or J → 0 use a "
                                            "rigid reduction (pog.reduce_rigid)")
            if d.is_negative or d.is_nonpositive:
                raise CoefficientError(f"{where}: energy coefficient {L[i, i]} is not positive",
                                       where=b.name, hint="inertias, masses, inductances, "
                                                          "capacitances and compliances are > 0")
        ev = _eigenvalues_with(L, values)
        if ev is not None and ev.min() <= 0:
            bad = [s.name for s in L.free_symbols]
            raise CoefficientError(
                f"{where}: energy coefficient is not positive with the given values "
                f"(smallest eigenvalue {ev.min():.6g}; parameters {', '.join(bad) or '-'})",
                where=b.name, hint="check the parameter values and their signs")


def _check_dissipation(graph: Graph, statics: Iterable[Static]) -> None:
    """Linear static blocks must dissipate: ``β`` symmetric positive semidefinite. Judged
    numerically with the given values, else by sign with parameters taken as positive, so
    that ``-b_m`` or a value ``R_a = -1`` is an error rather than a silently active model."""
    import numpy as np

    values = _given_values(graph)
    hint = ("a static block takes power out (friction, damping, resistance >= 0); "
            "a source of power is a source block")
    for b in statics:
        beta = b.coefficient
        where = f"node {b.name!r}"
        if beta.shape != (1, 1) and not beta.is_symmetric():
            raise CoefficientError(f"{where}: dissipation coefficient is not symmetric",
                                   where=b.name, hint=hint)
        for i in range(beta.rows):
            if _positive_monomial(beta[i, i]):
                continue
            d = beta[i, i].xreplace({s: sp.Dummy(s.name, positive=True)
                                     for s in beta[i, i].free_symbols})
            if d.is_negative:
                raise CoefficientError(f"{where}: dissipation coefficient {beta[i, i]} is "
                                       "negative", where=b.name, hint=hint)
        ev = _eigenvalues_with(beta, values)
        if ev is not None and ev.min() < -1e-12 * max(1.0, float(np.abs(ev).max())):
            bad = sorted(s.name for s in beta.free_symbols)
            raise CoefficientError(
                f"{where}: dissipation coefficient is negative with the given values "
                f"(smallest eigenvalue {ev.min():.6g}; parameters {', '.join(bad) or '-'})",
                where=b.name, hint=hint)


#: where a nonlinear static map is probed: both signs, eight decades
_PROBE = [sign * 10.0 ** k for k in range(-3, 5) for sign in (1.0, -1.0)]


def _check_nonlinear_dissipation(graph: Graph, maps: Iterable[NonlinearStatic]) -> None:
    """A nonlinear static map must dissipate too: ``v · f(v) ≥ 0``, probed at ``v = ±10^k``
    (k = −3 … 4) with the given values (parameters without one taken as 1, as positive as
    the linear check takes them), so that ``f = -2*v`` is an error, not a source."""
    import numpy as np

    from .numeric import NotNumeric, float_value

    values = _given_values(graph)
    for b in maps:
        key = (b.function, tuple(sorted((str(s), values.get(s))
                                        for s in b.function.free_symbols)))
        if key in _DISSIPATIVE:
            continue
        x = sp.Dummy("v")
        fx = b.output(x)
        for v in _PROBE:
            # in doubles from the tree (sympy's numbers cost a tenth of a second per graph
            # in a new process); by sympy where the tree has a node the doubles do not know
            try:
                power = complex(float_value(fx, {**values, x: v})) * v
            except (ValueError, ZeroDivisionError, OverflowError):
                continue
            except NotNumeric:
                f = sp.sympify(sp.sympify(b.output(sp.Float(v))).xreplace(values))
                f = sp.sympify(f.xreplace({s: sp.Integer(1) for s in f.free_symbols}))
                try:
                    power = complex(sp.N(f)) * v
                except (TypeError, ValueError, ZeroDivisionError):
                    continue
            if abs(power.imag) > 0 or not np.isfinite(power.real):
                continue
            if power.real < -1e-12 * max(1.0, abs(v)):
                raise CoefficientError(
                    f"node {b.name!r}: the map {b.function} gives power out: "
                    f"v·f(v) = {power.real:.6g} at v = {v:g}", where=b.name,
                    hint="a static block takes power out, v·f(v) ≥ 0 (friction, drag, a "
                         "diode); a source of power is a source block")
        if len(_DISSIPATIVE) >= 4096:
            _DISSIPATIVE.clear()
        _DISSIPATIVE.add(key)


#: maps found dissipative, by function and the values of its parameters: a model found in
#: the cache is checked at every run of a study, with the same maps
_DISSIPATIVE: set[tuple] = set()


def _given_values(graph: Graph) -> dict[sp.Basic, float]:
    """The values of the graph's constant parameters that have one, by symbol."""
    return {p.symbol: p.value for p in graph.parameters.values()
            if p.value is not None and not p.time_varying}


def _eigenvalues_with(M: sp.Matrix, values: Mapping[sp.Basic, float]):
    """The eigenvalues of the symmetric ``M`` with ``values`` put in (a numpy array), or
    ``None`` when ``M`` still holds a symbol or cannot be evaluated."""
    import numpy as np

    if M.shape == (1, 1) and sp.sympify(M[0, 0].xreplace(values)).free_symbols:
        return None  # a scalar left symbolic: sympy's matrix machinery not needed to tell
    num = M.xreplace(values)
    if num.free_symbols or num.atoms(sp.core.function.AppliedUndef):
        return None
    try:
        return np.linalg.eigvalsh(np.array(num.evalf(), dtype=float))
    except (TypeError, ValueError):
        return None


def _collect_parameters(graph: Graph, doks, exprs, states, inputs) -> dict[str, Parameter]:
    """The declared parameters plus every other symbol the model uses (as symbolic ones)."""
    used: set[sp.Basic] = set()
    seen: set[sp.Basic] = set()
    for dok in doks:
        for v in dok.values():
            symbols_of(v, used, seen)
    for e in exprs:
        symbols_of(e, used, seen)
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
