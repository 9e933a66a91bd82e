"""The congruence ``x = T1 x1``: a POG model → one in the states ``x1``.

A congruence maps a model ``L ẋ = A x + B u + n``, ``y = C x + D u + n_y`` to one in fewer
states ``x1`` through ``x = T1 x1`` (``T1`` of full column rank, possibly time-varying)::

    L1 = T1ᵀ L T1,   A1 = T1ᵀ A T1 − T1ᵀ L Ṫ1,   B1 = T1ᵀ B,   C1 = C T1,
    n1 = T1ᵀ n(T1 x1),   n_y1 = n_y(T1 x1).

It keeps ``L1`` symmetric positive definite and the symmetric part of ``A1`` negative
semidefinite apart from ``−½ L̇1`` (the symmetric part of ``−T1ᵀ L Ṫ1``), which is not
dissipation: the energy balance of the reduced model closes exactly.

This module holds the congruence proper (:func:`congruence` for a ``T1`` of the user's
choice, and the step every reduction ends with), its result :class:`ReducedModel` with a
:class:`ReductionReport`, and the sparse row algebra it is computed with: products with
``T1`` are done on dictionaries of keys, and nothing of the form ``L1⁻¹ A1`` is ever formed.
"""

from __future__ import annotations

import dataclasses
import random
from typing import Any, Callable, Mapping, Sequence

import sympy as sp

from ..errors import ReductionError
from ..expr import TIME
from ..graph import Parameter
from ..names import suggest
from ..symbolic.collector import without_collector
from ..symbolic import Model, PowerBalance, StateSlot, linear_split
from ..symbolic.lazy import LazyMapping as _Lazy
from ..symbolic.matrices import immutable_sparse
from ..symbolic.monomials import replaced, symbols_of, times

__all__ = ["ReducedModel", "ReductionReport", "congruence"]

#: Models with at most this many states get their reduced matrices simplified by default.
SIMPLIFY_LIMIT = 60
#: Entries with more operations than this are left as they are by the simplification.
_TIDY_OPS = 400

Rows = dict  # dict[int, dict[int, sp.Expr]]: a sparse matrix as rows of {column: entry}


# ----------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ReductionReport:
    """What a reduction did.

    ``groups`` lists each rigid (or massless) group: the elements removed in it, the states it
    ties and its degrees of freedom (states − rank of its constraint). ``choice`` says how the
    independent states were chosen; ``local_modes`` gives, for a reduction by frequency, each
    elastic element's local mode (rad/s).
    """

    kind: str
    states_before: tuple[str, ...]
    states_after: tuple[str, ...]
    elements_removed: tuple[str, ...]
    T1: sp.ImmutableSparseMatrix
    independent: tuple[str, ...] = ()
    choice: str = ""
    groups: tuple[tuple[tuple[str, ...], tuple[str, ...], int], ...] = ()
    local_modes: Mapping[str, float] = dataclasses.field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def __str__(self) -> str:
        lines = [f"{self.kind} reduction: {len(self.states_before)} → "
                 f"{len(self.states_after)} states"]
        if self.elements_removed:
            lines.append("  elements removed: " + ", ".join(self.elements_removed))
        lines.append("  states after: " + ", ".join(self.states_after))
        if self.independent:
            lines.append("  independent states: " + ", ".join(self.independent)
                         + (f" ({self.choice})" if self.choice else ""))
        for elements, states, dof in self.groups[:20]:
            lines.append(f"  group {{{', '.join(elements)}}} ties {{{', '.join(states)}}}: "
                         f"{dof} degree(s) of freedom")
        if len(self.groups) > 20:
            lines.append(f"  ... and {len(self.groups) - 20} more groups")
        if self.local_modes:
            modes = sorted(self.local_modes.items(), key=lambda kv: kv[1])
            shown = ", ".join(f"{k}: {v:.4g} rad/s" for k, v in modes[:12])
            lines.append("  local modes: " + shown + (" ..." if len(modes) > 12 else ""))
        T1 = self.T1
        if T1.rows * T1.cols <= 120:
            lines.append("  T1 = " + str(sp.Matrix(T1).tolist()))
        else:
            lines.append(f"  T1: {T1.rows}×{T1.cols}, {len(T1.todok())} nonzero entries")
        lines.extend("  note: " + n for n in self.notes)
        return "\n".join(lines)


@dataclasses.dataclass(frozen=True, eq=False)
class ReducedModel(Model):
    """A model obtained by a congruence ``x = T1 x1`` from :attr:`parent`.

    ``reconstruction`` maps every state of the parent that ``x = T1 x1`` expresses to its
    expression in the new states (``ω_p = −r_c/r_p ω_c + r_r1/r_p ω_r``). The force states of
    elements made rigid have zero rows in ``T1`` (they leave the state); their values are the
    constraint forces in :attr:`constraint_forces`, keyed by the parent's state symbols::

        F = (R J⁻¹ Rᵀ)⁻¹ (R J⁻¹ (T − B_J w) + Ṙ w)

    with ``R`` the constraint (the removed spring rows of ``A`` on the states ``w`` they tie),
    ``J`` the parent's ``L`` on ``w`` and ``T − B_J w`` the rest of the right-hand side of the
    ``w`` rows (``A x + B u + n`` without the constraint term), all evaluated on the reduced
    motion ``x = T1 x1``; ``Ṙ w`` is there only when ``R`` varies in time. The same forces are
    computed, without the symbolic inverse of ``R J⁻¹ Rᵀ``, from the dependent rows of the
    body equations: ``R_Dᵀ F = (T − B_J w − J ẇ)_D`` with ``ẇ = T1 ẋ1 + Ṫ1 x1`` and ``ẋ1``
    from the reduced model. The expressions are exact (unsimplified), in ``x1``, ``u`` and
    ``t``, and computed on first use. After a massless reduction the same formula gives the
    speeds of the massless bodies.
    """

    parent: Model | None = None
    T1: sp.ImmutableSparseMatrix | None = None
    reconstruction: Mapping[sp.Basic, sp.Expr] = dataclasses.field(default_factory=dict)
    constraint_forces: Mapping[sp.Basic, sp.Expr] = dataclasses.field(default_factory=dict)
    report: ReductionReport | None = None

    @property
    def Q1(self) -> sp.Matrix:
        """The rows of ``T1`` of the states the reduction keeps in some form (``T1`` without the
        zero rows of the removed elements): the paper's ``Q1`` after a rigid reduction."""
        assert self.T1 is not None and self.parent is not None
        keep = [i for i, s in enumerate(self.parent.states) if s in self.reconstruction]
        return sp.Matrix(self.T1).extract(keep, list(range(self.T1.cols)))

    def power_balance(self) -> PowerBalance:
        """Power balance of the reduced model. The power taken in by time-varying energy
        coefficients is the parent's, on the reduced motion (``−T1ᵀ L Ṫ1`` itself exchanges
        nothing: its symmetric part is ``−½ L̇1``)."""
        pb = Model.power_balance(self)
        if self.parent is None:
            return pb
        sub = dict(self.reconstruction)
        exchanged = sp.Integer(0)
        for b in self.parent.slots:
            Lb = sp.Matrix(b.coefficient)
            dLb = Lb.diff(TIME)
            if dLb.is_zero_matrix:
                continue
            xs = self.parent.states[b.start:b.stop]
            if not all(s in sub for s in xs):
                continue  # a removed element: its energy is zero in the limit
            xb = sp.Matrix([sub[s] for s in xs])
            factor = {"state": sp.Rational(1, 2), "momentum": -sp.Rational(1, 2),
                      "energy": sp.Integer(0)}[b.time_varying]
            exchanged += factor * (xb.T * dLb * xb)[0, 0]
        return dataclasses.replace(pb, exchanged=sp.expand(exchanged))

    def stored_energy(self) -> dict[str, sp.Expr]:
        """Energy of each of the parent's stores on the reduced motion (J); the removed
        elements store nothing in the limit."""
        if self.parent is None:
            return Model.stored_energy(self)
        sub = dict(self.reconstruction)
        out = {}
        for b in self.parent.slots:
            xs = self.parent.states[b.start:b.stop]
            if not all(s in sub for s in xs):
                out[b.name] = sp.Integer(0)
                continue
            xb = sp.Matrix([sub[s] for s in xs])
            out[b.name] = sp.expand((xb.T * sp.Matrix(b.coefficient) * xb)[0, 0] / 2)
        return out

    def subs(self, values: Mapping[Any, Any]) -> "ReducedModel":
        new = Model.subs(self, values)
        sub = {}
        for k, v in values.items():
            sym = self.parameters[k].symbol if isinstance(k, str) else k
            sub[sym] = sp.sympify(v) if not isinstance(v, sp.Basic) else v
        forces = self.constraint_forces
        return dataclasses.replace(
            new, parent=self.parent.subs(values) if self.parent is not None else None,
            T1=self.T1.xreplace(sub) if self.T1 is not None else None,
            reconstruction={k: v.xreplace(sub) for k, v in self.reconstruction.items()},
            constraint_forces=_Lazy(list(forces),
                                    lambda: {k: forces[k].xreplace(sub) for k in forces}))

    def __repr__(self) -> str:
        parent = self.parent.n_states if self.parent is not None else "?"
        return (f"ReducedModel({self.name!r}, {self.n_states} states (from {parent}), "
                f"{len(self.inputs)} inputs, {len(self.outputs)} outputs)")


# ----------------------------------------------------------------------------------------
# Sparse helpers
# ----------------------------------------------------------------------------------------


def _rows(M: sp.MatrixBase) -> Rows:
    out: Rows = {}
    for (i, j), v in M.todok().items():
        if v != 0:
            out.setdefault(i, {})[j] = v
    return out


def _transpose(rows: Rows) -> Rows:
    out: Rows = {}
    for i, r in rows.items():
        for j, v in r.items():
            out.setdefault(j, {})[i] = v
    return out


def _times(a: sp.Expr, b: sp.Expr) -> sp.Expr:
    if a == 1:
        return b
    if b == 1:
        return a
    return times(a, b)


def _matmul(X: Rows, Y: Rows) -> Rows:
    """``X Y`` for sparse row dictionaries; every entry is one ``Add`` of its terms."""
    out: Rows = {}
    for i, xr in X.items():
        acc: dict[int, list] = {}
        for k, a in xr.items():
            yr = Y.get(k)
            if not yr:
                continue
            for j, b in yr.items():
                acc.setdefault(j, []).append(_times(a, b))
        row = {}
        for j, terms in acc.items():
            v = terms[0] if len(terms) == 1 else sp.Add(*terms)
            if v != 0:
                row[j] = v
        if row:
            out[i] = row
    return out


def _add(X: Rows, Y: Rows, sign: int = 1) -> Rows:
    out = {i: dict(r) for i, r in X.items()}
    for i, r in Y.items():
        o = out.setdefault(i, {})
        for j, v in r.items():
            w = o.get(j, 0) + (v if sign == 1 else -v)
            if w == 0:
                o.pop(j, None)
            else:
                o[j] = w
    return {i: r for i, r in out.items() if r}


def _map(X: Rows, f: Callable[[sp.Expr], sp.Expr]) -> Rows:
    out: Rows = {}
    for i, r in X.items():
        row = {}
        for j, v in r.items():
            w = f(v)
            if w != 0:
                row[j] = w
        if row:
            out[i] = row
    return out


def _sparse(rows: Rows, n: int, m: int) -> sp.ImmutableSparseMatrix:
    return immutable_sparse(n, m, {(i, j): v for i, r in rows.items() for j, v in r.items()})


def _tidy(e: sp.Expr) -> sp.Expr:
    """A short exact form: cancelled and expanded into a sum of monomials (``J_c + J_p r_c²/r_p²``)."""
    if e.is_number or e.is_Symbol or sp.count_ops(e) > _TIDY_OPS:
        return e
    try:
        return sp.expand(sp.cancel(e))
    except (sp.PolynomialError, TypeError, ValueError):  # pragma: no cover - exotic entries
        return e


def _tidy_ratio(e: sp.Expr) -> sp.Expr:
    """A short exact form of a kinematic ratio: cancelled and factored (``r_a2 r_r2/(r_a1 r_m)``)."""
    if e.is_number or e.is_Symbol or sp.count_ops(e) > _TIDY_OPS:
        return e
    try:
        return sp.factor(sp.cancel(e))
    except (sp.PolynomialError, TypeError, ValueError):  # pragma: no cover
        return e


def _symbols(M: sp.MatrixBase) -> set[sp.Basic]:
    """The symbols (and applied functions ``f(t)``) of ``M``'s entries, in one walk."""
    out: set[sp.Basic] = set()
    seen: set[sp.Basic] = set()
    for v in M.todok().values():
        symbols_of(v, out, seen)
    return out


def _undefs(e: sp.Basic) -> set:
    return e.atoms(sp.core.function.AppliedUndef)


class _Point:
    """A generic numeric point: every symbol and time-varying quantity gets a random value in
    [0.7, 1.9] (fixed seed), the model's values where asked. Used to decide which entries are
    structurally nonzero and which eliminations are safe, never for the result."""

    def __init__(self, seed: int = 20240607, fixed: Mapping[sp.Basic, float] | None = None):
        self._rng = random.Random(seed)
        self._vals: dict[sp.Basic, float] = dict(fixed or {})

    def value(self, e: sp.Expr) -> float:
        if e.is_number:
            return float(e)
        atoms = set(e.atoms(sp.Derivative)) | _undefs(e) | e.free_symbols
        for a in atoms:
            if a not in self._vals:
                self._vals[a] = self._rng.uniform(0.7, 1.9)
        # derivatives first so that f(t) inside Derivative(f(t), t) is not replaced first
        ders = {a: self._vals[a] for a in atoms if isinstance(a, sp.Derivative)}
        if ders:
            e = e.xreplace(ders)
        try:
            return float(e.xreplace(self._vals))
        except (TypeError, ValueError):
            return float(sp.N(e.xreplace(self._vals)))


def _state_index(model: Model) -> dict[str, int]:
    idx = {}
    for i, s in enumerate(model.states):
        idx[s.name] = i
        idx[s.name.replace("__", ".")] = i
    return idx


def _display(s: sp.Basic) -> str:
    return str(s).replace("__", ".")


# ----------------------------------------------------------------------------------------
# Congruence
# ----------------------------------------------------------------------------------------


@without_collector
def congruence(model: Model, T1: Any, *, states: Sequence[str | sp.Symbol] | None = None,
               name: str | None = None, rates: Mapping[sp.Basic, Any] | None = None,
               simplify: bool | None = None) -> ReducedModel:
    """Apply ``x = T1 x1`` to ``model``.

    ``L1 = T1ᵀ L T1``, ``A1 = T1ᵀ A T1 − T1ᵀ L Ṫ1`` (``Ṫ1 = ∂T1/∂t``, so ``T1`` may hold
    ``t`` and time-varying parameters ``r(t)``), ``B1 = T1ᵀ B``, ``C1 = C T1``, ``D1 = D``,
    ``n1 = T1ᵀ n(T1 x1)``. ``T1`` is ``n × n1`` of full column rank.

    ``states`` names the new states; by default a column keeps the symbol of an original
    state whose row of ``T1`` is that column's unit vector (``ω_c`` stays ``ω_c``), and is
    ``x1_<k>`` otherwise. ``rates`` replaces derivatives of time-varying parameters in ``Ṫ1``
    (``{θ(t): p*ω_m}`` states that ``θ̇ = p ω_m``). ``T1`` may not depend on the states: then
    ``Ṫ1`` needs ``ẋ``, which the POG form ``L ẋ = …`` cannot hold (a :class:`ReductionError`
    says so; write the angle as a time-varying parameter and give its rate in ``rates``).
    ``simplify`` (default: for models up to 60 states) cancels and expands the entries.
    """
    try:
        T = sp.Matrix(T1)
    except (TypeError, ValueError) as exc:
        raise ReductionError(f"congruence: cannot read T1: {exc}",
                             hint="T1 is an n × n1 matrix (n = states of the model)") from None
    n = model.n_states
    if T.rows != n:
        raise ReductionError(f"congruence: T1 has {T.rows} rows but model {model.name!r} has "
                             f"{n} states", where="T1",
                             hint="T1 maps the new states to the old ones: x = T1 x1")
    if T.cols == 0 or T.cols > n:
        raise ReductionError(f"congruence: T1 has {T.cols} columns; it needs between 1 and {n}",
                             where="T1")
    old = set(model.states)
    dep = sorted((T.free_symbols & old), key=str)
    new_syms = _new_state_symbols(model, T, states)
    dep_new = sorted(T.free_symbols & (set(new_syms) - old), key=str)
    if dep or dep_new:
        names = ", ".join(map(_display, dep + dep_new))
        raise ReductionError(
            f"congruence: T1 depends on the state(s) {names}: Ṫ1 = Σ ∂T1/∂x ẋ would need the "
            "state derivatives, which the form L1 ẋ1 = A1 x1 + B1 u cannot hold",
            where="T1", hint="write the angle as a time-varying parameter θ(t) (Graph.parameter"
                             "(name, time_varying=True)) and give its rate with rates={θ(t): "
                             "expression}")
    pt = _Point()
    num = [[pt.value(v) for v in T.row(i)] for i in range(T.rows)]
    rank = _numeric_rank(num)
    if rank < T.cols:
        raise ReductionError(f"congruence: T1 has rank {rank} < {T.cols} columns (generic "
                             "values): the new states are not independent", where="T1",
                             hint="drop a column that is a combination of the others")
    T1rows = _rows(T)
    simp = (n <= SIMPLIFY_LIMIT) if simplify is None else bool(simplify)
    rate_map = {}
    for k, v in (rates or {}).items():
        if isinstance(k, str):
            if k not in model.parameters or not model.parameters[k].time_varying:
                raise ReductionError(f"rates: {k!r} is not a time-varying parameter of "
                                     f"{model.name!r}", where=k,
                                     hint=suggest(k, [p for p, q in model.parameters.items()
                                                      if q.time_varying],
                                                  what="time-varying parameters",
                                                  empty="the model has no time-varying "
                                                        "parameter"))
            k = model.parameters[k].symbol
        key = k if isinstance(k, sp.Derivative) else sp.Derivative(k, TIME)
        rate_map[key] = v if isinstance(v, sp.Basic) else sp.sympify(v)
    removed = [i for i in range(n) if i not in T1rows]
    report = ReductionReport(
        kind="congruence", states_before=tuple(map(_display, model.states)),
        states_after=tuple(map(_display, new_syms)), elements_removed=(),
        T1=sp.ImmutableSparseMatrix(T),
        notes=(f"states with zero rows in T1: {', '.join(_display(model.states[i]) for i in removed)}",)
        if removed else ())
    red = _apply(model, T1rows, new_syms, removed=set(), simplify=simp, report=report,
                 name=name, rates=rate_map, history=f"congruence x = T1 x1 ({n} → {T.cols} states)")
    known = set(model.states) | set(model.inputs) | set(new_syms) | {TIME} | \
        {p.symbol for p in model.parameters.values()}
    extra = set()
    for e in (*T, *rate_map.values()):
        extra |= {s for s in e.free_symbols if s not in known}
    if extra:
        params = dict(red.parameters)
        for s in sorted(extra, key=str):
            params.setdefault(_display(s), Parameter(_display(s)))
        red = dataclasses.replace(red, parameters=params)
    return red


def _new_state_symbols(model: Model, T: sp.Matrix, states) -> list[sp.Symbol]:
    n1 = T.cols
    if states is not None:
        syms: list[sp.Symbol] = [s if isinstance(s, sp.Symbol)
                                 else sp.Symbol(str(s).replace(".", "__")) for s in states]
        if len(syms) != n1:
            raise ReductionError(f"congruence: {len(syms)} state names for {n1} columns of T1",
                                 where="states")
        if len(set(syms)) != n1:
            raise ReductionError("congruence: repeated new state names", where="states")
        return syms
    syms = []
    taken = {s.name for s in model.states} | {p.symbol.name for p in model.parameters.values()
                                              if isinstance(p.symbol, sp.Symbol)}
    unit_row: dict[int, int] = {}
    for i, r in sorted(_rows(T).items()):
        if len(r) == 1:
            (j, v), = r.items()
            if v == 1:
                unit_row.setdefault(j, i)
    for j in range(n1):
        found = model.states[unit_row[j]] if j in unit_row else None
        if found is None or found in syms:
            k = j + 1
            name = f"x1_{k}"
            while name in taken:
                k += 1000
                name = f"x1_{k}"
            found = sp.Symbol(name)
        syms.append(found)
    return syms


def _numeric_rank(rows: list[list[float]]) -> int:
    import numpy as np
    if not rows or not rows[0]:
        return 0
    M = np.array(rows, dtype=float)
    if not np.all(np.isfinite(M)):
        return min(M.shape)
    return int(np.linalg.matrix_rank(M))


def _apply(model: Model, T1rows: Rows, new_syms: list[sp.Symbol], *, removed: set[int],
           simplify: bool, report: ReductionReport, name: str | None,
           rates: Mapping[sp.Basic, Any] | None = None, history: str = "",
           forces: Callable[[Mapping[sp.Basic, sp.Expr]], Mapping[sp.Basic, sp.Expr]] | None = None
           ) -> ReducedModel:
    """The congruence proper, on sparse rows (``removed``: states whose rows of ``T1`` are zero
    because they became constraint variables; their values come from ``forces``)."""
    n, n1 = model.n_states, len(new_syms)
    x1 = new_syms
    T1T = _transpose(T1rows)
    recon = _reconstruction(model, T1rows, x1, removed)
    removed_syms = [model.states[i] for i in sorted(removed)]
    state_set = set(model.states)
    symbols = {nm: _symbols(M) for nm, M in (("L", model.L), ("A", model.A), ("B", model.B))}

    def has_states(nm: str) -> bool:
        return bool(symbols[nm] & state_set)

    sub_states = dict(recon)
    for s in removed_syms:
        sub_states[s] = sp.Integer(0)  # only reached if a matrix holds one (checked below)

    def on_motion(rows: Rows) -> Rows:
        return _map(rows, lambda v: v.xreplace(sub_states) if v.free_symbols & state_set else v)

    Lr, Ar, Br, Cr = _rows(model.L), _rows(model.A), _rows(model.B), _rows(model.C)
    for nm in ("L", "A", "B"):
        if removed_syms and symbols[nm] & set(removed_syms):
            bad = ", ".join(map(_display, sorted(symbols[nm] & set(removed_syms), key=str)))
            raise ReductionError(f"{nm} holds a gain modulated by {bad}, a state the reduction "
                                 "removes", where=bad, hint="keep that element elastic")
    if has_states("L"):
        Lr = on_motion(Lr)
    if has_states("A"):
        Ar = on_motion(Ar)
    if has_states("B"):
        Br = on_motion(Br)

    T1dot = _time_derivative(T1rows, rates)
    LT = _matmul(Lr, T1rows)
    L1 = _matmul(T1T, LT)
    A1 = _matmul(T1T, _matmul(Ar, T1rows))
    if T1dot:
        A1 = _add(A1, _matmul(T1T, _matmul(Lr, T1dot)), -1)
    B1 = _matmul(T1T, Br)
    C1 = _matmul(Cr, T1rows)
    nl = [v for v in model.nonlinear]
    nl_sub = [replaced(v, sub_states) if v != 0 else v for v in nl]
    n1_vec = []
    for j in range(n1):
        terms = [_times(v, nl_sub[i]) for i, v in T1T.get(j, {}).items() if nl_sub[i] != 0]
        n1_vec.append(sp.Add(*terms) if terms else sp.Integer(0))
    ny = [replaced(v, sub_states) if v != 0 else v for v in model.output_nonlinear]
    Dm = model.D
    if simplify:
        L1, A1, B1, C1 = (_map(M, _tidy) for M in (L1, A1, B1, C1))
        n1_vec = [_tidy(v) if v != 0 else v for v in n1_vec]
        ny = [_tidy(v) if v != 0 else v for v in ny]
    # symmetric by construction; make it so entry by entry (the two products differ in form)
    for i, r in list(L1.items()):
        for j, v in r.items():
            if j > i:
                L1.setdefault(j, {})[i] = v

    where_old = {sym: i for i, sym in enumerate(model.states)}
    col_of = {where_old[sym]: k for k, sym in enumerate(x1) if sym in where_old}
    ctx = {"recon": recon, "x1": x1, "T1": T1rows, "T1dot": T1dot, "L1": L1, "A1": A1,
           "B1": B1, "n1": n1_vec, "col_of": col_of}
    cache: dict[str, Mapping[sp.Basic, sp.Expr]] = {}

    def force_values() -> Mapping[sp.Basic, sp.Expr]:
        if "f" not in cache:
            cache["f"] = forces(ctx) if forces is not None else {}
        return cache["f"]

    # outputs that read a removed state (a mesh force as an output) take its constraint value
    C_removed = {i: {j: v for j, v in r.items() if j in removed} for i, r in Cr.items()}
    C_removed = {i: r for i, r in C_removed.items() if r}
    if C_removed and forces is not None:
        Dm = _outputs_on_constraint(model, C_removed, force_values(), x1, C1, Dm, ny)
    # the powers with the parent states put as x = T1 x1 (sympy's xreplace, products of
    # monomials formed directly: this was half of the reduction of a long chain)
    dissipation = {k: replaced(v, sub_states) for k, v in model.dissipation.items()}
    supply = {k: replaced(v, sub_states) for k, v in model.supply.items()}
    if simplify:
        dissipation = {k: _tidy(v) for k, v in dissipation.items()}
        supply = {k: _tidy(v) for k, v in supply.items()}
    sv = model.section_variables

    def sections():
        need = set(removed_syms)
        fv = force_values() if (forces is not None and need) else {}
        sub = dict(sub_states)
        sub.update(fv)
        return {k: (a.xreplace(sub), b.xreplace(sub)) for k, (a, b) in sv.items()}

    slots = _reduced_slots(model, T1rows, T1T, new_syms, L1, removed)
    forces_map: Mapping[sp.Basic, sp.Expr]
    if forces is not None and removed_syms:
        forces_map = _Lazy(removed_syms, force_values)
    else:
        forces_map = {}
    return ReducedModel(
        name=name or f"{model.name}_reduced",
        states=tuple(new_syms), inputs=model.inputs, outputs=model.outputs,
        L=_sparse(L1, n1, n1), A=_sparse(A1, n1, n1), B=_sparse(B1, n1, model.B.cols),
        C=_sparse(C1, model.C.rows, n1), D=Dm,
        nonlinear=sp.ImmutableMatrix(n1, 1, n1_vec),
        output_nonlinear=sp.ImmutableMatrix(len(ny), 1, ny),
        parameters=dict(model.parameters), slots=slots, dissipation=dissipation,
        supply=supply, section_variables=_Lazy(list(sv), sections),
        descriptions=dict(model.descriptions), history=model.history + (history,),
        latex_names=dict(model.latex_names),
        parent=model, T1=report.T1 if report.T1.shape == (n, n1) else _sparse(T1rows, n, n1),
        reconstruction=recon,
        constraint_forces=forces_map, report=report)


def _reconstruction(model: Model, T1rows: Rows, x1: Sequence[sp.Symbol], removed: set[int]
                    ) -> dict[sp.Basic, sp.Expr]:
    """``x = T1 x1`` row by row: each parent state not removed as its expression in ``x1``."""
    recon: dict[sp.Basic, sp.Expr] = {}
    for i, s in enumerate(model.states):
        if i in removed:
            continue
        terms = [_times(v, x1[j]) for j, v in T1rows.get(i, {}).items()]
        recon[s] = sp.Add(*terms) if terms else sp.Integer(0)
    return recon


def _time_derivative(T1rows: Rows, rates: Mapping[sp.Basic, Any] | None) -> Rows:
    """``Ṫ1 = ∂T1/∂t`` (only the entries that depend on time), with the derivatives of
    time-varying parameters replaced by ``rates``."""
    T1dot: Rows = {}
    for i, r in T1rows.items():
        for j, v in r.items():
            if v.has(TIME):
                d = sp.diff(v, TIME)
                if rates:
                    d = d.xreplace(rates)
                if d != 0:
                    T1dot.setdefault(i, {})[j] = d
    return T1dot


def _outputs_on_constraint(model: Model, C_removed: Rows, fvals: Mapping[sp.Basic, sp.Expr],
                           x1: Sequence[sp.Symbol], C1: Rows, D: sp.ImmutableSparseMatrix,
                           ny: list[sp.Expr]) -> sp.ImmutableSparseMatrix:
    """Outputs that read a removed state (a mesh force as an output) take its constraint
    value: its ``C`` entries times the force, split into ``C1 x1 + D u + n_y`` (``C1`` and
    ``ny`` updated in place); returns the new ``D``."""
    Drows = _rows(D)
    for i, r in C_removed.items():
        extra = sp.Add(*[v * fvals[model.states[j]] for j, v in r.items()])
        crow, drow, rest = linear_split(sp.expand(extra), x1, model.inputs)
        for j, v in crow.items():
            C1.setdefault(i, {})[j] = C1.get(i, {}).get(j, 0) + v
        for j, v in drow.items():
            Drows.setdefault(i, {})[j] = Drows.get(i, {}).get(j, 0) + v
        ny[i] = ny[i] + rest
    return _sparse(Drows, D.rows, D.cols)


def _reduced_slots(model: Model, T1rows: Rows, T1T: Rows, x1: list[sp.Symbol], L1: Rows,
                   removed: set[int]) -> tuple[StateSlot, ...]:
    """Where the new states sit: a parent slot all of whose states pass through unchanged
    (unit rows and columns of ``T1``) keeps its name, kind and stiffness; the other new states
    form ``reduced_<k>`` slots, one per run of consecutive states (``L1`` may couple runs)."""
    n1 = len(x1)
    owner: dict[int, str] = {}
    for b in model.slots:
        rows = list(b.indices)
        cols = []
        ok = True
        for i in rows:
            r = T1rows.get(i, {})
            if len(r) != 1:
                ok = False
                break
            (j, v), = r.items()
            if v != 1 or len(T1T.get(j, {})) != 1:
                ok = False
                break
            cols.append(j)
        if ok and cols == list(range(cols[0], cols[0] + len(cols))):
            for j in cols:
                owner[j] = b.name
    out: list[StateSlot] = []
    kinds = {}
    reading = {}
    for b in model.slots:
        tv_block = b.coefficient.has(TIME)
        for i in b.indices:
            kinds[i] = b.kind
            if tv_block:
                reading[i] = b.time_varying
    j = 0
    k = 0
    by_name = {b.name: b for b in model.slots}
    while j < n1:
        if j in owner:
            b = by_name[owner[j]]
            size = b.stop - b.start
            out.append(dataclasses.replace(b, start=j, stop=j + size))
            j += size
            continue
        start = j
        while j < n1 and j not in owner:
            j += 1
        k += 1
        coeff = sp.ImmutableMatrix(j - start, j - start,
                                   lambda a, c: L1.get(start + a, {}).get(start + c, 0))
        ks = {kinds[i] for jj in range(start, j) for i in T1T.get(jj, {})}
        kind = ks.pop() if len(ks) == 1 else "mixed"
        # the reading of a time-varying parent store carries over (a step of the vehicle
        # mass keeps the speeds, "state"); a variation through T1 alone exchanges no energy
        # (the symmetric part of −T1ᵀ L Ṫ1 is −½ L̇1): the "energy" reading
        parents = {reading[i] for jj in range(start, j) for i in T1T.get(jj, {})
                   if i in reading}
        if len(parents) == 1:
            tv = parents.pop()
        else:
            tv = "energy" if coeff.has(TIME) else "state"
        out.append(StateSlot(f"reduced_{k}", "reduced", "reduced energy coefficient", kind,
                             start, j, coeff, None, tv))
    return tuple(out)
