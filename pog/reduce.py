"""Congruence reductions of POG models: ``x = T1 x1``.

A congruence maps a model ``L ẋ = A x + B u + n``, ``y = C x + D u + n_y`` to one in fewer
states ``x1`` through ``x = T1 x1`` (``T1`` of full column rank, possibly time-varying)::

    L1 = T1ᵀ L T1,   A1 = T1ᵀ A T1 − T1ᵀ L Ṫ1,   B1 = T1ᵀ B,   C1 = C T1,
    n1 = T1ᵀ n(T1 x1),   n_y1 = n_y(T1 x1).

It keeps ``L1`` symmetric positive definite and the symmetric part of ``A1`` negative
semidefinite apart from ``−½ L̇1`` (the symmetric part of ``−T1ᵀ L Ṫ1``), which is not
dissipation: the energy balance of the reduced model closes exactly.

Three passes are built on it, each a function ``Model → ReducedModel`` with a report:

* :func:`congruence` — a ``T1`` of the user's choice;
* :func:`reduce_rigid` — stiffness ``K → ∞`` of chosen elastic elements (or of every one whose
  local mode lies above a frequency): the spring rows ``K⁻¹ Ḟ = R w`` leave the constraint
  ``R w = 0``, and ``T1 = [Q1; 0]`` with ``Q1 = P [I; −R_D⁻¹ R_I]`` spans its kernel exactly;
* :func:`reduce_massless` — the dual, an inertia ``J → 0``: ``0 = −R_kᵀ F`` and the forces
  ``F = Q_F F1`` span ``ker R_kᵀ``.

:func:`switch_reset` gives the state reset of a piecewise-constant ``T1`` (a gear shift of a
rigid driveline), which conserves generalized momentum and dissipates energy.

Everything is exact (sympy) and sparse: the constraint is split into independent groups
(connected components of the elements and the states they tie), each solved by sparse
Gauss–Jordan elimination; products with ``T1`` are done on dictionaries of keys; nothing of
the form ``L1⁻¹ A1`` is ever formed.
"""

from __future__ import annotations

import dataclasses
import difflib
import heapq
import math
import random
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import sympy as sp

from .errors import ReductionError
from .expr import TIME
from .graph import EFFORT, FLOW
from .graph import Parameter
from .symbolic import Model, PowerBalance, StateSlot, linear_split

__all__ = ["ReducedModel", "ReductionReport", "congruence", "reduce_rigid",
           "reduce_massless", "switch_reset", "local_modes"]

#: Models with at most this many states get their reduced matrices simplified by default.
SIMPLIFY_LIMIT = 60
#: Entries with more operations than this are left as they are by the simplification.
_TIDY_OPS = 400
_AUTO = object()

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


class _Lazy(Mapping):
    """A mapping whose values are computed on first use (constraint forces can be costly and
    are often not needed)."""

    def __init__(self, keys: Sequence[Any], compute: Callable[[], Mapping[Any, Any]]):
        self._keys = list(keys)
        self._keyset = set(self._keys)
        self._compute = compute
        self._data: Mapping[Any, Any] | None = None

    def _get(self) -> Mapping[Any, Any]:
        if self._data is None:
            self._data = dict(self._compute())
        return self._data

    def __getitem__(self, key):
        if key not in self._keyset:
            raise KeyError(key)
        return self._get()[key]

    def __iter__(self) -> Iterator[Any]:
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)

    def __contains__(self, key) -> bool:
        return key in self._keyset

    def __repr__(self) -> str:
        state = "computed" if self._data is not None else "not computed yet"
        return f"<{len(self._keys)} entries, {state}: {', '.join(map(str, self._keys[:6]))}>"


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
    return a * b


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
    return sp.ImmutableSparseMatrix(n, m, {(i, j): v for i, r in rows.items()
                                           for j, v in r.items()})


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


def _closest(name: str, candidates: Iterable[str]) -> str:
    cands = list(candidates)
    near = difflib.get_close_matches(name, cands, n=3)
    if near:
        return "did you mean " + " or ".join(repr(n) for n in near) + "?"
    return "known: " + ", ".join(cands[:12]) + (" ..." if len(cands) > 12 else "")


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
                                     hint=_closest(k, [p for p, q in model.parameters.items()
                                                       if q.time_varying]))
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
        syms = [s if isinstance(s, sp.Symbol) else sp.Symbol(str(s).replace(".", "__"))
                for s in states]
        if len(syms) != n1:
            raise ReductionError(f"congruence: {len(syms)} state names for {n1} columns of T1",
                                 where="states")
        if len(set(syms)) != n1:
            raise ReductionError("congruence: repeated new state names", where="states")
        return syms
    syms: list[sp.Symbol] = []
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
    # x = T1 x1, row by row
    recon: dict[sp.Basic, sp.Expr] = {}
    for i, s in enumerate(model.states):
        if i in removed:
            continue
        r = T1rows.get(i, {})
        terms = [_times(v, x1[j]) for j, v in r.items()]
        recon[s] = sp.Add(*terms) if terms else sp.Integer(0)
    removed_syms = [model.states[i] for i in sorted(removed)]
    state_set = set(model.states)

    def has_states(M) -> bool:
        return bool(M.free_symbols & state_set)

    sub_states = dict(recon)
    for s in removed_syms:
        sub_states[s] = sp.Integer(0)  # only reached if a matrix holds one (checked below)

    def on_motion(rows: Rows) -> Rows:
        return _map(rows, lambda v: v.xreplace(sub_states) if v.free_symbols & state_set else v)

    Lr, Ar, Br, Cr = _rows(model.L), _rows(model.A), _rows(model.B), _rows(model.C)
    for nm, M in (("L", model.L), ("A", model.A), ("B", model.B)):
        if removed_syms and M.free_symbols & set(removed_syms):
            bad = ", ".join(map(_display, sorted(M.free_symbols & set(removed_syms), key=str)))
            raise ReductionError(f"{nm} holds a gain modulated by {bad}, a state the reduction "
                                 "removes", where=bad, hint="keep that element elastic")
    if has_states(model.L):
        Lr = on_motion(Lr)
    if has_states(model.A):
        Ar = on_motion(Ar)
    if has_states(model.B):
        Br = on_motion(Br)

    # Ṫ1 (only entries that depend on time)
    T1dot: Rows = {}
    for i, r in T1rows.items():
        for j, v in r.items():
            if v.has(TIME):
                d = sp.diff(v, TIME)
                if rates:
                    d = d.xreplace(rates)
                if d != 0:
                    T1dot.setdefault(i, {})[j] = d
    LT = _matmul(Lr, T1rows)
    L1 = _matmul(T1T, LT)
    A1 = _matmul(T1T, _matmul(Ar, T1rows))
    if T1dot:
        A1 = _add(A1, _matmul(T1T, _matmul(Lr, T1dot)), -1)
    B1 = _matmul(T1T, Br)
    C1 = _matmul(Cr, T1rows)
    nl = [v for v in model.nonlinear]
    nl_sub = [v.xreplace(sub_states) if v != 0 else v for v in nl]
    n1_vec = []
    for j in range(n1):
        terms = [_times(v, nl_sub[i]) for i, v in T1T.get(j, {}).items() if nl_sub[i] != 0]
        n1_vec.append(sp.Add(*terms) if terms else sp.Integer(0))
    ny = [v.xreplace(sub_states) if v != 0 else v for v in model.output_nonlinear]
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
        fvals = force_values()
        Drows = _rows(Dm)
        for i, r in C_removed.items():
            extra = sp.Add(*[v * fvals[model.states[j]] for j, v in r.items()])
            crow, drow, rest_ = linear_split(sp.expand(extra), x1, model.inputs)
            for j, v in crow.items():
                C1.setdefault(i, {})[j] = C1.get(i, {}).get(j, 0) + v
            for j, v in drow.items():
                Drows.setdefault(i, {})[j] = Drows.get(i, {}).get(j, 0) + v
            ny[i] = ny[i] + rest_
        Dm = _sparse(Drows, Dm.rows, Dm.cols)
    dissipation = {k: v.xreplace(sub_states) for k, v in model.dissipation.items()}
    supply = {k: v.xreplace(sub_states) for k, v in model.supply.items()}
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
        parent=model, T1=report.T1 if report.T1.shape == (n, n1) else _sparse(T1rows, n, n1),
        reconstruction=recon,
        constraint_forces=forces_map, report=report)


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


# ----------------------------------------------------------------------------------------
# Constraint reductions (K → ∞, J → 0)
# ----------------------------------------------------------------------------------------


def _kinds(model: Model) -> list[str]:
    kinds = [""] * model.n_states
    for b in model.slots:
        for i in b.indices:
            kinds[i] = b.kind
    return kinds


def _is_elastic(b: StateSlot) -> bool:
    return b.stiffness is not None or b.type_name == "spring"


def _resolve_elements(model: Model, elements: Sequence[str] | str, rigid: bool) -> list[StateSlot]:
    if isinstance(elements, str):
        elements = [elements]
    by_name = {b.name: b for b in model.slots}
    out = []
    for e in elements:
        if not isinstance(e, str) or e not in by_name:
            raise ReductionError(f"no element {e!r} in model {model.name!r}", where=str(e),
                                 hint=_closest(str(e), by_name))
        b = by_name[e]
        if rigid and not _is_elastic(b):
            what = "flow store" if b.kind == FLOW else "store"
            raise ReductionError(
                f"element {e!r} is a {b.type_name} ({b.quantity}, a {what}), not an elastic "
                "element: only springs can be made rigid", where=e,
                hint="for an inertia → 0 use pog.reduce_massless; elastic elements here: "
                     + (", ".join(x.name for x in model.slots if _is_elastic(x)) or "none"))
        if not rigid and b.kind != FLOW:
            raise ReductionError(
                f"element {e!r} is a {b.type_name} (an effort store), not an inertia", where=e,
                hint="reduce_massless removes inertias/masses (flow stores); for K → ∞ use "
                     "pog.reduce_rigid")
        if b in out:
            continue
        out.append(b)
    return out


def local_modes(model: Model, values: Mapping[str, float] | None = None, *,
                t: float = 0.0) -> dict[str, float]:
    """The local mode of every elastic element (rad/s), as used by ``reduce_rigid(above=)``.

    For a spring state ``F`` with compliance ``c = L[F, F]`` (``1/K``) tying the states ``w``
    through its row ``r = A[F, w]`` of the power matrix, the bodies taken free (every other
    element removed), the undamped local mode is ``ω² = r J_w⁻¹ rᵀ / c`` with ``J_w = L[w, w]``:
    for a spring between two inertias ``ω² = K (1/J_1 + 1/J_2)``, against a fixed frame
    ``K/J``, through a gear ``K (n²/J_1 + 1/J_2)``. A vector spring reports its lowest mode.
    Values come from the model's parameters, overridden by ``values``; time-varying ones
    are read at ``t`` (give them in ``values``).
    """
    import numpy as np

    vals = _numeric_values(model, values)
    Ar, Lr = _rows(model.A), _rows(model.L)
    out: dict[str, float] = {}
    for b in model.slots:
        if not _is_elastic(b):
            continue
        best = math.inf
        for s in b.indices:
            r = {j: v for j, v in Ar.get(s, {}).items() if j not in b.indices}
            if not r:
                continue
            cols = sorted(r)
            try:
                rv = np.array([_num(r[j], vals, t, b.name) for j in cols])
                Jw = np.array([[_num(Lr.get(i, {}).get(j, sp.Integer(0)), vals, t, b.name)
                                for j in cols] for i in cols])
                c = _num(Lr.get(s, {}).get(s, sp.Integer(0)), vals, t, b.name)
                w2 = float(rv @ np.linalg.solve(Jw, rv)) / c
            except np.linalg.LinAlgError:
                w2 = math.inf
            best = min(best, math.sqrt(w2) if w2 > 0 else 0.0)
        if best < math.inf:
            out[b.name] = best
    return out


def _numeric_values(model: Model, values: Mapping[str, float] | None) -> dict[sp.Basic, sp.Float]:
    """The model's values (overridden by ``values``) as sympy numbers."""
    return {k: sp.Float(v) for k, v in model.values(values, strict=False).items()}


def _num(e: sp.Expr, vals: Mapping[sp.Basic, float], t: float, where: str) -> float:
    e = sp.sympify(e).xreplace(vals)
    if e.has(TIME):
        e = e.subs(TIME, t)
    if e.free_symbols or _undefs(e):
        missing = sorted(map(_display, e.free_symbols | _undefs(e)), key=str)
        raise ReductionError(f"the local mode of {where!r} needs values for {', '.join(missing)}",
                             where=where, hint="give them values in the model or pass values="
                                               "{name: value} (SI)")
    return float(e)


def reduce_rigid(model: Model, elements: Sequence[str] | str | None = None, *,
                 above: float | None = None, values: Mapping[str, float] | None = None,
                 keep: Sequence[str | sp.Symbol] | None = None, name: str | None = None,
                 simplify: bool | None = None) -> ReducedModel:
    """Make elastic elements rigid (``K → ∞``) and remove their states.

    A spring row ``K⁻¹ Ḟ = R w`` becomes the constraint ``R w = 0`` as ``K⁻¹ → 0``, with
    ``R = A[spring rows, w]``. The independent states ``w_I`` are kept, the others follow:
    ``w_D = −R_D⁻¹ R_I w_I``, ``x = T1 x1`` with ``T1 = [Q1; 0]`` (zero rows for the spring
    states), ``Q1 = P [I; −R_D⁻¹ R_I]`` exact, and ``R Q1 = 0`` holds symbolically, so the
    constraint forces ``−Rᵀ F`` and any damping ``−Rᵀ B_K R`` on ``R w`` drop out:
    ``L1 = Q1ᵀ J Q1``, ``A1 = Q1ᵀ A_ww Q1 − Q1ᵀ J Q̇1`` (``= −Q1ᵀ B_J Q1`` for constant gears),
    ``B1 = Q1ᵀ B_w``. Degrees of freedom = tied states − rank ``R``.

    Choose the elements by name (``elements``: the springs' names in ``model.slots``), or every
    elastic element whose local mode (see :func:`local_modes`) lies above ``above`` rad/s.
    ``keep`` names the independent states (``["omega_c", "omega_r"]``); otherwise they are
    picked, in each group of tied states, greedily by priority: states driven by an input
    (a nonzero row of ``B``) first, then larger energy coefficient ``L_ii`` with the model's
    values (symbolic ones after numeric ones), then earlier position in ``x``; a state is
    taken as independent when the others can still be solved for. The report says which.
    Raises :class:`~pog.errors.ReductionError` for an unknown or non-elastic element, states
    that are not independent (``R_D`` singular), a dependent set of constraints (rank loss:
    statically indeterminate forces) and a spring driven by a source.
    """
    if (elements is None) == (above is None):
        raise ReductionError("reduce_rigid: give either elements=[names] or above=<rad/s>",
                             hint="elastic elements of this model: " +
                             (", ".join(b.name for b in model.slots if _is_elastic(b)) or "none"))
    modes: dict[str, float] = {}
    notes: list[str] = []
    if above is not None:
        if not isinstance(above, (int, float)) or not above > 0:
            raise ReductionError(f"reduce_rigid: above={above!r} is not a positive frequency",
                                 where="above", hint="a frequency in rad/s, e.g. above=1e4")
        modes = local_modes(model, values)
        chosen = []
        Br, Ar = _rows(model.B), _rows(model.A)
        for b in model.slots:
            if b.name not in modes or not modes[b.name] > above:
                continue
            idx = set(b.indices)
            if any(Br.get(i) for i in idx) or any(j in idx for i in idx for j in Ar.get(i, {})):
                notes.append(f"{b.name} (local mode {modes[b.name]:.4g} rad/s) is driven by a "
                             "source or damped on its own state: kept elastic")
                continue
            chosen.append(b)
        if not chosen:
            low = max(modes.items(), key=lambda kv: kv[1]) if modes else None
            notes.append(f"no elastic element has a local mode above {above:g} rad/s"
                         + (f" (highest: {low[0]} at {low[1]:.4g} rad/s)" if low else ""))
    else:
        chosen = _resolve_elements(model, elements, rigid=True)
    return _constrain(model, chosen, kind="rigid", keep=keep, values=values, name=name,
                      simplify=simplify, modes=modes, notes=notes)


def reduce_massless(model: Model, elements: Sequence[str] | str, *,
                    keep: Sequence[str | sp.Symbol] | None = None,
                    values: Mapping[str, float] | None = None, name: str | None = None,
                    simplify: bool | None = None) -> ReducedModel:
    """Let inertias (flow stores) go to zero and remove their states: the dual of
    :func:`reduce_rigid`.

    A massless body's row ``J ẇ = −R_kᵀ F`` becomes ``R_kᵀ F = 0`` (here ``R_kᵀ =
    −A[w, F]``), so the forces it joins are ``F = Q_F F1`` with ``Q_F`` spanning the kernel:
    two springs in series through a massless body give ``L1 = 1/K_1 + 1/K_2``. The body must
    carry no friction and no input (its row would not be a pure constraint); its speed is
    then recovered in ``constraint_forces``. ``keep`` names the independent force states
    (default rule as in :func:`reduce_rigid`).
    """
    chosen = _resolve_elements(model, elements, rigid=False)
    return _constrain(model, chosen, kind="massless", keep=keep, values=values, name=name,
                      simplify=simplify, modes={}, notes=[])


def _constrain(model: Model, chosen: list[StateSlot], *, kind: str, keep, values, name, simplify,
               modes, notes) -> ReducedModel:
    n = model.n_states
    simp = (n <= SIMPLIFY_LIMIT) if simplify is None else bool(simplify)
    kinds = _kinds(model)
    want = FLOW if kind == "rigid" else EFFORT
    S = sorted(i for b in chosen for i in b.indices)
    Sset = set(S)
    elem_of = {i: b.name for b in chosen for i in b.indices}
    Ar = _rows(model.A)
    Br = _rows(model.B)
    names = [_display(s) for s in model.states]
    if not S:
        T1rows = {i: {i: sp.Integer(1)} for i in range(n)}
        report = ReductionReport(kind, tuple(names), tuple(names), (),
                                 _sparse(T1rows, n, n), (), "nothing removed", (),
                                 dict(modes), tuple(notes))
        return _apply(model, T1rows, list(model.states), removed=set(), simplify=simp,
                      report=report, name=name, history=f"{kind} reduction: nothing removed")
    # the rows of the removed stores must be pure constraints on stores of the other kind
    for s in S:
        e = elem_of[s]
        if Br.get(s):
            src = [_display(model.inputs[j]) for j in Br[s]]
            raise ReductionError(
                f"element {e!r} is driven directly by the input(s) {', '.join(src)}: its "
                "limit is a constraint with a source, not a congruence", where=e,
                hint="keep it elastic, or move the source onto a neighbouring store")
        if model.nonlinear[s] != 0:
            raise ReductionError(f"element {e!r} has a nonlinear term in its row; it cannot be "
                                 "removed by a congruence", where=e)
        for j, v in Ar.get(s, {}).items():
            if j in Sset:
                other = elem_of[j]
                what = ("a damper or coupling on its own state" if other == e else
                        f"a coupling to {other!r}, also removed")
                raise ReductionError(
                    f"element {e!r} has {what} (A[{names[s]}, {names[j]}] = {v}): its limit "
                    "is not a pure constraint", where=e,
                    hint="only elements that tie stores of the other kind can be removed")
            if kinds[j] != want:
                raise ReductionError(
                    f"element {e!r} is tied to {names[j]}, a {kinds[j] or 'unknown'} state; "
                    f"a {kind} reduction needs it tied to {want} states only", where=e)
    W = sorted({j for s in S for j in Ar.get(s, {})})
    if not W:
        raise ReductionError(f"elements {', '.join(b.name for b in chosen)} are not tied to "
                             "any state", where=chosen[0].name)
    Wset = set(W)
    # the coupling must be power conserving: A[w, F] = −A[F, w]ᵀ
    for i, r in Ar.items():
        if i in Sset:
            continue
        for s, v in r.items():
            if s not in Sset:
                continue
            back = Ar.get(s, {}).get(i, sp.Integer(0))
            if i not in Wset or not (v == -back or sp.expand(v + back) == 0):
                raise ReductionError(
                    f"element {elem_of[s]!r} acts on {names[i]} with {v} but receives "
                    f"{back} from it: not a power-conserving connection", where=elem_of[s],
                    hint="a rigid reduction needs the element joined by connection blocks")
    Rrows = {s: dict(Ar[s]) for s in S}
    state_set = set(model.states)
    for s in S:
        for j, v in Rrows[s].items():
            if v.free_symbols & state_set:
                bad = ", ".join(map(_display, sorted(v.free_symbols & state_set, key=str)))
                raise ReductionError(
                    f"the constraint of {elem_of[s]!r} depends on the state(s) {bad}: T1 would "
                    "depend on the state and Ṫ1 on ẋ", where=elem_of[s],
                    hint="keep it elastic, or make the modulating quantity a time-varying "
                         "parameter")

    # groups: connected components of removed rows and the states they tie
    parent = {k: k for k in [("s", s) for s in S] + [("w", w) for w in W]}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for s in S:
        for j in Rrows[s]:
            ra, rb = find(("s", s)), find(("w", j))
            if ra != rb:
                parent[ra] = rb
    comp: dict[Any, tuple[list[int], list[int]]] = {}
    for s in S:
        comp.setdefault(find(("s", s)), ([], []))[0].append(s)
    for w in W:
        comp.setdefault(find(("w", w)), ([], []))[1].append(w)
    groups = sorted(comp.values(), key=lambda g: g[1][0])

    point = _Point()
    num = {s: {j: point.value(v) for j, v in Rrows[s].items()} for s in S}
    # priority of a state as independent (smaller sorts first)
    vals = _numeric_values(model, values)
    Lr = _rows(model.L)

    def priority(i: int):
        driven = 0 if Br.get(i) else 1
        d = Lr.get(i, {}).get(i, sp.Integer(0))
        try:
            Lv = float(d.xreplace(vals).subs(TIME, 0)) if not d.is_number else float(d)
            known = 0
        except (TypeError, ValueError):
            Lv, known = 0.0, 1
        return (driven, known, -Lv, i)

    keep_idx: set[int] | None = None
    if keep is not None:
        idx = _state_index(model)
        keep_idx = set()
        for k in ([keep] if isinstance(keep, (str, sp.Symbol)) else keep):
            key = k.name if isinstance(k, sp.Symbol) else str(k)
            if key not in idx:
                raise ReductionError(f"keep: no state {key!r} in model {model.name!r}",
                                     where=key, hint=_closest(key, names))
            i = idx[key]
            if i not in Wset:
                tied = ", ".join(names[w] for w in W)
                raise ReductionError(
                    f"keep: state {key!r} is not tied by the removed elements (it stays a "
                    "state anyway)", where=key, hint=f"choose among the tied states: {tied}")
            keep_idx.add(i)

    Q: dict[int, dict[int, sp.Expr]] = {}
    independent: list[int] = []
    group_info = []
    independent_of: dict[int, list[int]] = {}
    D_of: dict[int, list[int]] = {}
    for g, (rows_g, cols_g) in enumerate(groups):
        elems = tuple(dict.fromkeys(elem_of[s] for s in rows_g))
        m = len(rows_g)
        if keep_idx is None:
            order = sorted(cols_g, key=priority, reverse=True)  # least wanted as independent first
            D, pivots = _greedy_basis(num, rows_g, order)
            if len(D) < m:
                _rank_loss(rows_g, pivots, elem_of, len(D))
        else:
            I_g = [w for w in cols_g if w in keep_idx]
            D = [w for w in cols_g if w not in keep_idx]
            _rank_check_keep(num, rows_g, cols_g, elem_of)
            dof = len(cols_g) - m
            if len(I_g) != dof:
                raise ReductionError(
                    f"keep: the states tied by {{{', '.join(elems)}}} have {dof} degree(s) of "
                    f"freedom, but keep names {len(I_g)} of them "
                    f"({', '.join(names[i] for i in I_g) or 'none'})",
                    where=", ".join(elems),
                    hint=f"keep {dof} of: {', '.join(names[w] for w in cols_g)}; e.g. "
                         + ", ".join(names[w] for w in _default_independent(num, rows_g, cols_g,
                                                                              priority)))
            Dsel, piv = _greedy_basis(num, rows_g, D)
            if len(Dsel) < m:
                rel = _relation_among(num, rows_g, cols_g, I_g)
                raise ReductionError(
                    "keep: the states " + ", ".join(names[i] for i in (rel or I_g)) +
                    f" are not independent: the rigid elements {{{', '.join(elems)}}} tie them "
                    "together (R_D is singular)", where=", ".join(names[i] for i in (rel or I_g)),
                    hint="keep e.g. " + ", ".join(
                        names[w] for w in _default_independent(num, rows_g, cols_g, priority)))
        I_g = [w for w in cols_g if w not in set(D)]
        independent_of[g], D_of[g] = I_g, list(D)
        X = _solve(Rrows, num, rows_g, D, I_g)
        if simp:
            X = {d: {i: _tidy_ratio(v) for i, v in r.items()} for d, r in X.items()}
            X = {d: {i: v for i, v in r.items() if v != 0} for d, r in X.items()}
        _verify(Rrows, rows_g, X, I_g, point, exact=simp, where=elems)
        Q.update(X)
        independent.extend(I_g)
        group_info.append((elems, tuple(names[w] for w in cols_g), len(cols_g) - m))

    # T1: every state not removed and not dependent is a new state, in the original order
    col: dict[int, int] = {}
    new_syms: list[sp.Symbol] = []
    for i in range(n):
        if i in Sset or i in Q:
            continue
        col[i] = len(new_syms)
        new_syms.append(model.states[i])
    T1rows: Rows = {}
    for i in range(n):
        if i in col:
            T1rows[i] = {col[i]: sp.Integer(1)}
        elif i in Q:
            r = {col[k]: v for k, v in Q[i].items()}
            if r:
                T1rows[i] = r
    if keep is not None:
        choice = "chosen by keep="
    else:
        choice = ("picked by priority: driven by an input, then larger L_ii, then earlier in x")
    report = ReductionReport(
        kind=kind, states_before=tuple(names), states_after=tuple(map(_display, new_syms)),
        elements_removed=tuple(b.name for b in chosen), T1=_sparse(T1rows, n, len(new_syms)),
        independent=tuple(names[i] for i in sorted(independent)), choice=choice,
        groups=tuple(group_info), local_modes=dict(modes), notes=tuple(notes))
    forces = _forces_factory(model, S, groups, Rrows, Ar, Br, Lr, point, simp,
                             independent_of, D_of)
    what = "rigid" if kind == "rigid" else "massless"
    hist = (f"{what} reduction of {', '.join(b.name for b in chosen)}: {n} → "
            f"{len(new_syms)} states")
    return _apply(model, T1rows, new_syms, removed=Sset, simplify=simp, report=report,
                  name=name, history=hist, forces=forces)


def _reduce_vector(v: dict[int, float], basis: dict[int, dict[int, float]],
                   created: dict[int, int]) -> dict[int, float]:
    """``v`` minus its components along the basis columns (in order of creation)."""
    v = dict(v)
    heap = [(created[p], p) for p in v if p in basis]
    heapq.heapify(heap)
    seen = set()
    while heap:
        _, p = heapq.heappop(heap)
        if p in seen or p not in v:
            continue
        seen.add(p)
        f = v[p]
        for r, bv in basis[p].items():
            nv = v.get(r, 0.0) - f * bv
            if r == p or abs(nv) <= 1e-12 * (abs(f * bv) + abs(v.get(r, 0.0))):
                v.pop(r, None)
            else:
                if r not in v and r in basis and r not in seen:
                    heapq.heappush(heap, (created[r], r))
                v[r] = nv
    return v


def _greedy_basis(num: Mapping[int, Mapping[int, float]], rows: Sequence[int],
                  order: Sequence[int]) -> tuple[list[int], list[int]]:
    """The first columns of ``order`` that are linearly independent (numerically, at the
    generic point): greedy column basis. Returns the columns and the pivot rows used."""
    colv: dict[int, dict[int, float]] = {}
    for s in rows:
        for j, v in num[s].items():
            colv.setdefault(j, {})[s] = v
    basis: dict[int, dict[int, float]] = {}
    created: dict[int, int] = {}
    chosen: list[int] = []
    m = len(rows)
    for j in order:
        v = _reduce_vector(colv.get(j, {}), basis, created)
        if not v:
            continue
        scale = max(abs(x) for x in colv[j].values())
        p, pv = max(v.items(), key=lambda kv: abs(kv[1]))
        if abs(pv) <= 1e-9 * scale:
            continue
        basis[p] = {r: x / pv for r, x in v.items()}
        created[p] = len(created)
        chosen.append(j)
        if len(chosen) == m:
            break
    return chosen, list(basis)


def _rank(num, rows, cols) -> int:
    return len(_greedy_basis(num, rows, cols)[0])


def _default_independent(num, rows, cols, priority) -> list[int]:
    order = sorted(cols, key=priority, reverse=True)
    D, _ = _greedy_basis(num, rows, order)
    return [w for w in cols if w not in set(D)]


def _rank_loss(rows_g, pivots, elem_of, rank) -> None:
    spare = [elem_of[s] for s in rows_g if s not in set(pivots)]
    elems = list(dict.fromkeys(elem_of[s] for s in rows_g))
    raise ReductionError(
        f"the constraints of {{{', '.join(elems)}}} are dependent (rank {rank} < "
        f"{len(rows_g)} constraints): the rigid forces would be statically indeterminate",
        where=", ".join(elems),
        hint="keep one of them elastic, e.g. " + ", ".join(dict.fromkeys(spare)))


def _rank_check_keep(num, rows_g, cols_g, elem_of) -> None:
    r = _rank(num, rows_g, cols_g)
    if r < len(rows_g):
        _rank_loss(rows_g, _greedy_basis(num, rows_g, cols_g)[1], elem_of, r)


def _relation_among(num, rows_g, cols_g, I_g) -> list[int]:
    """The kept states that one constraint-compatible relation ties together (names for the
    error message): a left null vector of the kernel basis restricted to the kept rows."""
    import numpy as np
    if len(cols_g) > 2000:
        return []
    R = np.array([[num[s].get(j, 0.0) for j in cols_g] for s in rows_g])
    _, sv, vt = np.linalg.svd(R)
    rank = int((sv > 1e-9 * max(sv.max(), 1e-300)).sum())
    N = vt[rank:].T  # kernel basis, columns
    pos = [cols_g.index(i) for i in I_g]
    NI = N[pos, :]
    u, s2, _ = np.linalg.svd(NI)
    k = int((s2 > 1e-9 * max(s2.max(initial=0.0), 1e-300)).sum())
    if k >= len(I_g):
        return []
    c = u[:, -1]
    return [I_g[a] for a in range(len(I_g)) if abs(c[a]) > 1e-6]


def _solve(Rrows: Mapping[int, Mapping[int, sp.Expr]], num, rows: Sequence[int],
           D: Sequence[int], I: Sequence[int]) -> dict[int, dict[int, sp.Expr]]:
    """Exact ``w_D = −R_D⁻¹ R_I w_I`` by sparse Gauss–Jordan elimination.

    Pivots are chosen on the generic numeric point (fewest entries first, then the largest
    magnitude within the row), so a pivot is never zero symbolically, and elimination follows
    the structure (linear along a chain). Returns ``{d: {i: coefficient}}``."""
    Dset = set(D)
    sym = {s: dict(Rrows[s]) for s in rows}
    nm = {s: dict(num[s]) for s in rows}
    colrows: dict[int, set[int]] = {}
    for s in rows:
        for j in sym[s]:
            colrows.setdefault(j, set()).add(s)
    active = set(rows)
    pivot_of: dict[int, int] = {}
    while active:
        # the active row with the fewest dependent entries
        s = min(active, key=lambda r: (sum(1 for j in nm[r] if j in Dset and j not in pivot_of),
                                       len(nm[r]), r))
        cand = [(j, v) for j, v in nm[s].items() if j in Dset and j not in pivot_of]
        if not cand:  # pragma: no cover - excluded by the rank test before
            raise ReductionError("internal: no pivot left in a constraint row")
        big = max(abs(v) for _, v in cand)
        ok = [(len(colrows.get(j, ())), j) for j, v in cand if abs(v) >= 0.1 * big]
        _, c = min(ok)
        active.discard(s)
        pivot_of[c] = s
        ps, pn = sym[s][c], nm[s][c]
        for r in list(colrows.get(c, ())):
            if r == s:
                continue
            fs = sym[r][c] / ps
            fn = nm[r][c] / pn
            for j, v in sym[s].items():
                if j == c:
                    continue
                old = sym[r].get(j, sp.Integer(0))
                new = old - _times(fs, v)
                newn = nm[r].get(j, 0.0) - fn * nm[s][j]
                if new == 0 or abs(newn) <= 1e-12 * (abs(fn * nm[s][j]) + abs(nm[r].get(j, 0.0))):
                    # numerically cancelled: exact zero only if the symbolic form agrees
                    if new != 0 and sp.expand(sp.cancel(new)) != 0:
                        sym[r][j] = new
                        nm[r][j] = newn
                        colrows.setdefault(j, set()).add(r)
                        continue
                    sym[r].pop(j, None)
                    nm[r].pop(j, None)
                    colrows.get(j, set()).discard(r)
                else:
                    sym[r][j] = new
                    nm[r][j] = newn
                    colrows.setdefault(j, set()).add(r)
            del sym[r][c]
            del nm[r][c]
            colrows[c].discard(r)
    out: dict[int, dict[int, sp.Expr]] = {}
    for d in D:
        s = pivot_of[d]
        p = sym[s][d]
        row = {}
        for j, v in sym[s].items():
            if j == d:
                continue
            if j in Dset:  # pragma: no cover - Gauss–Jordan removed every other pivot column
                raise ReductionError("internal: elimination left a dependent state")
            row[j] = -v / p
        out[d] = row
    return out


def _verify(Rrows, rows, X, I, point: _Point, *, exact: bool, where) -> None:
    """``R Q1 = 0``: symbolically when the model is small, at the generic point otherwise."""
    for s in rows:
        for i in I:
            terms = []
            for j, v in Rrows[s].items():
                if j == i:
                    terms.append(v)
                elif j in X and i in X[j]:
                    terms.append(v * X[j][i])
            e = sp.Add(*terms)
            if e == 0:
                continue
            if exact:
                ok = sp.cancel(e) == 0 or sp.simplify(e) == 0
            else:
                scale = sum(abs(point.value(t)) for t in terms) or 1.0
                ok = abs(point.value(e)) <= 1e-9 * scale
            if not ok:  # pragma: no cover - an internal error, never a user's
                raise ReductionError(f"internal: R Q1 ≠ 0 in the group {where}: {e}")


def _forces_factory(model: Model, S, groups, Rrows, Ar, Br, Lr, point: _Point, simp: bool,
                    independent_of: Mapping[int, list[int]], D_of: Mapping[int, list[int]]):
    """Constraint forces per group, on the reduced motion.

    They solve ``J ẇ = f − Rᵀ λ`` together with the constraint, i.e.
    ``λ = (R J⁻¹ Rᵀ)⁻¹ (R J⁻¹ f + Ṙ w)``; that formula needs a symbolic inverse of the
    ``m × m`` matrix ``R J⁻¹ Rᵀ``, so the same ``λ`` is computed from the dependent rows:
    ``R_Dᵀ λ = (f − J ẇ)_D`` with ``ẇ = T1 ẋ1 + Ṫ1 x1`` and ``ẋ1`` from the group's block of
    the reduced model (``d × d``, ``d`` its degrees of freedom), by sparse elimination."""
    Sset = set(S)
    x, u = model.states, model.inputs
    nl = model.nonlinear

    def compute(ctx) -> dict[sp.Basic, sp.Expr]:
        recon, x1 = ctx["recon"], ctx["x1"]
        T1rows, T1dot = ctx["T1"], ctx["T1dot"]
        L1, A1, B1, n1 = ctx["L1"], ctx["A1"], ctx["B1"], ctx["n1"]
        col_of = ctx["col_of"]
        sub = dict(recon)
        for s in S:
            sub[x[s]] = sp.Integer(0)
        out: dict[sp.Basic, sp.Expr] = {}
        for g, (rows_g, cols_g) in enumerate(groups):
            cset = set(cols_g)
            for i in cols_g:
                outside = [j for j in Lr.get(i, {}) if j not in cset]
                if outside:
                    raise ReductionError(
                        f"constraint forces: L couples {_display(x[i])} to "
                        f"{_display(x[outside[0]])}, outside the rigid group",
                        where=_display(x[i]), hint="reduce the parent model instead")
            # ẋ1 on the group's own coordinates
            c1 = [col_of[i] for i in independent_of[g]]
            xdot1: dict[int, sp.Expr] = {}
            if c1:
                Lg = sp.Matrix(len(c1), len(c1), lambda a, b: L1.get(c1[a], {}).get(c1[b], 0))
                rhs = []
                for a in c1:
                    terms = [_times(v, x1[j]) for j, v in A1.get(a, {}).items()]
                    terms += [_times(v, u[k]) for k, v in B1.get(a, {}).items()]
                    terms.append(n1[a])
                    rhs.append(sp.Add(*terms))
                sol = Lg.LUsolve(sp.Matrix(rhs)) if len(c1) > 1 else \
                    sp.Matrix([rhs[0] / Lg[0, 0]])
                xdot1 = {c1[a]: sol[a] for a in range(len(c1))}
            # f − J ẇ on the dependent rows
            g_rhs: dict[int, sp.Expr] = {}
            for d in D_of[g]:
                terms = [v * x[j] for j, v in Ar.get(d, {}).items() if j not in Sset]
                terms += [v * u[k] for k, v in Br.get(d, {}).items()]
                terms.append(nl[d])
                f = sp.Add(*terms).xreplace(sub)
                Jw = []
                for j, Ldj in Lr.get(d, {}).items():
                    wd = [_times(v, xdot1.get(c, sp.Integer(0))) for c, v in
                          T1rows.get(j, {}).items()]
                    wd += [_times(v, x1[c]) for c, v in T1dot.get(j, {}).items()]
                    Jw.append(Ldj * sp.Add(*wd))
                g_rhs[d] = f - sp.Add(*Jw)
            # R_Dᵀ λ = g_D, solved sparsely: unknowns λ_s, one pseudo-column for g
            eq_sym = {d: {("lam", s): Rrows[s][d] for s in rows_g if d in Rrows[s]}
                      for d in D_of[g]}
            eq_num = {d: {k: point.value(v) for k, v in r.items()} for d, r in eq_sym.items()}
            for d in D_of[g]:
                if g_rhs[d] != 0:
                    eq_sym[d][("g",)] = -g_rhs[d]
                    eq_num[d][("g",)] = point.value(-g_rhs[d]) or 1.0
            X = _solve(eq_sym, eq_num, list(D_of[g]), [("lam", s) for s in rows_g], [("g",)])
            for s in rows_g:
                # left unsimplified: a multivariate gcd here costs minutes for a planetary set
                out[x[s]] = X[("lam", s)].get(("g",), sp.Integer(0))
        return out

    return compute


# ----------------------------------------------------------------------------------------
# Switching T1
# ----------------------------------------------------------------------------------------


def switch_reset(T1_minus: Any, T1_plus: Any, L: Any, x1_minus: Any):
    """State reset at a switch of ``T1`` (a gear shift of a rigid driveline).

    The impulsive constraint force acts in ``ker T1⁺ᵀ``, so the generalized momentum
    ``T1⁺ᵀ L x`` is continuous: ``x1⁺ = (T1⁺ᵀ L T1⁺)⁻¹ T1⁺ᵀ L T1⁻ x1⁻``. The jump dissipates
    ``ΔE = ½ x⁻ᵀ L x⁻ − ½ x⁺ᵀ L x⁺ ≥ 0`` (J), ``x± = T1± x1±``: the reset is the
    ``L``-orthogonal projection of the motion onto the new constraint.

    With numpy arrays (or lists) the result is ``(x1⁺ as a numpy array, ΔE as a float)``;
    with sympy matrices it is ``(x1⁺ as a sympy column, ΔE as a sympy expression)``.
    """
    symbolic = any(isinstance(a, sp.MatrixBase) or isinstance(a, sp.Basic)
                   for a in (T1_minus, T1_plus, L, x1_minus))
    if symbolic:
        Tm, Tp, Lm = sp.Matrix(T1_minus), sp.Matrix(T1_plus), sp.Matrix(L)
        xm = sp.Matrix(x1_minus)
        if xm.cols != 1:
            xm = xm.reshape(len(xm), 1)
        _check_reset_shapes(Tm.shape, Tp.shape, Lm.shape, xm.shape[0])
        L1p = Tp.T * Lm * Tp
        p = Tp.T * Lm * Tm * xm
        xp = L1p.LUsolve(p)
        xp = xp.applyfunc(sp.cancel)
        x_before = Tm * xm
        x_after = Tp * xp
        dE = ((x_before.T * Lm * x_before)[0, 0] - (x_after.T * Lm * x_after)[0, 0]) / 2
        return xp, sp.simplify(dE)
    import numpy as np
    Tm = np.atleast_2d(np.asarray(T1_minus, dtype=float))
    Tp = np.atleast_2d(np.asarray(T1_plus, dtype=float))
    Lm = np.atleast_2d(np.asarray(L, dtype=float))
    xm = np.asarray(x1_minus, dtype=float).reshape(-1)
    if Tm.shape[0] != Lm.shape[0] and Tm.shape[1] == Lm.shape[0]:
        Tm = Tm.T
    if Tp.shape[0] != Lm.shape[0] and Tp.shape[1] == Lm.shape[0]:
        Tp = Tp.T
    _check_reset_shapes(Tm.shape, Tp.shape, Lm.shape, xm.shape[0])
    L1p = Tp.T @ Lm @ Tp
    xp = np.linalg.solve(L1p, Tp.T @ Lm @ Tm @ xm)
    xb, xa = Tm @ xm, Tp @ xp
    dE = 0.5 * float(xb @ Lm @ xb) - 0.5 * float(xa @ Lm @ xa)
    return xp, dE


def _check_reset_shapes(tm, tp, lm, nx1) -> None:
    n = lm[0]
    if lm[0] != lm[1]:
        raise ReductionError(f"switch_reset: L must be square, got {lm[0]}×{lm[1]}")
    if tm[0] != n or tp[0] != n:
        raise ReductionError(f"switch_reset: T1⁻ is {tm[0]}×{tm[1]} and T1⁺ {tp[0]}×{tp[1]}; "
                             f"both need {n} rows (the states of L)")
    if tm[1] != nx1:
        raise ReductionError(f"switch_reset: x1⁻ has {nx1} entries but T1⁻ has {tm[1]} columns")
