"""The constraint-elimination engine behind the rigid and massless reductions.

Removing stores whose rows become pure constraints (a spring ``K⁻¹ Ḟ = R w`` as ``K → ∞``,
a body ``J ẇ = −R_kᵀ F`` as ``J → 0``) leaves ``R w = 0`` on the states ``w`` they tie. The
constraint is split into independent groups (connected components of the elements and the
states they tie); in each, the independent states ``w_I`` are chosen (a greedy column basis
by priority, or the user's ``keep``, with rank checks that name what is dependent), the
others are solved for exactly, ``w_D = −R_D⁻¹ R_I w_I``, by sparse Gauss–Jordan elimination,
and ``R Q1 = 0`` is verified. The result ``x = T1 x1``, ``T1 = [Q1; 0]``, goes through the
congruence (:mod:`pog.reduce.transform`); the constraint forces of the removed elements
are computed on first use from the dependent rows of the body equations.
"""

from __future__ import annotations

import heapq
from typing import Any, Callable, Mapping, Sequence, TypeVar

import sympy as sp

from ..errors import ReductionError
from ..expr import TIME
from ..graph import EFFORT, FLOW
from ..names import suggest
from ..symbolic import Model, StateSlot
from ..symbolic.monomials import times
from .transform import (SIMPLIFY_LIMIT, ReducedModel, ReductionReport, Rows, _apply, _display,
                         _Point, _rows, _sparse, _state_index, _tidy_ratio, _times)

__all__: list[str] = []



def _article(noun: str) -> str:
    """``noun`` with its indefinite article (an inductor, a spring)."""
    return ("an " if noun[:1].lower() in "aeiou" else "a ") + noun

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
    named: set[str] = set()  # a name given twice counts once (slot names are unique)
    for e in elements:
        if not isinstance(e, str) or e not in by_name:
            raise ReductionError(f"no element {e!r} in model {model.name!r}", where=str(e),
                                 hint=suggest(str(e), by_name))
        b = by_name[e]
        if rigid and not _is_elastic(b):
            what = "flow store" if b.kind == FLOW else "store"
            raise ReductionError(
                f"element {e!r} is {_article(b.type_name)} ({b.quantity}, a {what}), not an elastic "
                "element: only springs can be made rigid", where=e,
                hint="for an inertia → 0 use pog.reduce_massless; elastic elements here: "
                     + (", ".join(x.name for x in model.slots if _is_elastic(x)) or "none"))
        if not rigid and b.kind != FLOW:
            raise ReductionError(
                f"element {e!r} is {_article(b.type_name)} (an effort store), not an inertia", where=e,
                hint="reduce_massless removes inertias/masses (flow stores); for K → ∞ use "
                     "pog.reduce_rigid")
        if b.name in named:
            continue
        named.add(b.name)
        out.append(b)
    return out


def _numeric_values(model: Model, values: Mapping[str, float] | None) -> dict[sp.Basic, sp.Float]:
    """The model's values (overridden by ``values``) as sympy numbers."""
    return {k: sp.Float(v) for k, v in model.values(values, strict=False).items()}


def _constrain(model: Model, chosen: list[StateSlot], *, kind: str, keep, values, name, simplify,
               modes, notes) -> ReducedModel:
    """Remove the states of ``chosen`` (springs for ``kind="rigid"``, inertias for
    ``"massless"``), whose rows become the constraint ``R w = 0``: check that they are pure
    constraints, split them into groups, choose each group's dependent states, solve
    ``w_D = −R_D⁻¹ R_I w_I`` exactly, and apply ``x = T1 x1`` with ``T1 = [Q1; 0]``."""
    n = model.n_states
    simp = (n <= SIMPLIFY_LIMIT) if simplify is None else bool(simplify)
    S = sorted(i for b in chosen for i in b.indices)
    Sset = set(S)
    elem_of = {i: b.name for b in chosen for i in b.indices}
    Ar, Br, Lr = _rows(model.A), _rows(model.B), _rows(model.L)
    names = [_display(s) for s in model.states]
    if not S:
        T1rows = {i: {i: sp.Integer(1)} for i in range(n)}
        report = ReductionReport(kind, tuple(names), tuple(names), (),
                                 _sparse(T1rows, n, n), (), "nothing removed", (),
                                 dict(modes), tuple(notes))
        return _apply(model, T1rows, list(model.states), removed=set(), simplify=simp,
                      report=report, name=name, history=f"{kind} reduction: nothing removed")
    W, Rrows = _constraint_rows(model, chosen, S, elem_of, Ar, Br, kind, names)
    groups = _groups(S, W, Rrows)
    point = _Point()
    num = {s: {j: point.value(v) for j, v in Rrows[s].items()} for s in S}
    priority = _priority(model, values, Br, Lr)
    keep_idx = _keep_indices(model, keep, W, names)

    Q: dict[int, dict[int, sp.Expr]] = {}
    independent: list[int] = []
    group_info = []
    independent_of: dict[int, list[int]] = {}
    D_of: dict[int, list[int]] = {}
    for g, (rows_g, cols_g) in enumerate(groups):
        elems = tuple(dict.fromkeys(elem_of[s] for s in rows_g))
        D = _dependent_states(num, rows_g, cols_g, keep_idx, priority, elem_of, elems, names)
        I_g = [w for w in cols_g if w not in set(D)]
        independent_of[g], D_of[g] = I_g, list(D)
        X = _solve(Rrows, num, rows_g, D, I_g)
        if simp:
            X = {d: {i: _tidy_ratio(v) for i, v in r.items()} for d, r in X.items()}
            X = {d: {i: v for i, v in r.items() if v != 0} for d, r in X.items()}
        _verify(Rrows, rows_g, X, I_g, point, exact=simp, where=elems)
        Q.update(X)
        independent.extend(I_g)
        group_info.append((elems, tuple(names[w] for w in cols_g), len(cols_g) - len(rows_g)))

    T1rows, new_syms = _assemble_T1(model, Sset, Q)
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


def _constraint_rows(model: Model, chosen: list[StateSlot], S: list[int],
                     elem_of: Mapping[int, str], Ar: Rows, Br: Rows, kind: str,
                     names: list[str]) -> tuple[list[int], Rows]:
    """The states ``W`` the removed rows ``S`` tie and the constraint ``R`` (rows ``S`` of
    ``A``), after checking that each removed row is a pure, state-independent constraint on
    stores of the other kind, joined by power-conserving connections (``A[w, F] = −A[F, w]ᵀ``)."""
    kinds = _kinds(model)
    want = FLOW if kind == "rigid" else EFFORT
    Sset = set(S)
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
    return W, Rrows


def _groups(S: list[int], W: list[int], Rrows: Rows) -> list[tuple[list[int], list[int]]]:
    """The independent groups of the constraint: connected components of the removed rows
    ``S`` and the states ``W`` they tie, as ``(rows, tied states)``, by first tied state."""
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
    return sorted(comp.values(), key=lambda g: g[1][0])


def _priority(model: Model, values: Mapping[str, float] | None, Br: Rows, Lr: Rows
              ) -> Callable[[int], tuple]:
    """The priority of a state as independent (smaller sorts first): driven by an input,
    then a numeric ``L_ii`` before a symbolic one, then larger ``L_ii``, then earlier in x."""
    vals = _numeric_values(model, values)
    memo: dict[int, tuple] = {}

    def priority(i: int) -> tuple:
        if i in memo:
            return memo[i]
        driven = 0 if Br.get(i) else 1
        d = Lr.get(i, {}).get(i, sp.Integer(0))
        v = d.xreplace(vals) if not d.is_number else d
        fs = v.free_symbols
        if fs and TIME not in fs:
            Lv, known = 0.0, 1  # a parameter without a value (float() would say so, slower)
        else:
            try:
                Lv = float(v.subs(TIME, 0)) if not v.is_number else float(v)
                known = 0
            except (TypeError, ValueError):
                Lv, known = 0.0, 1
        memo[i] = (driven, known, -Lv, i)
        return memo[i]

    return priority


def _keep_indices(model: Model, keep, W: list[int], names: list[str]) -> set[int] | None:
    """The positions in x of the states ``keep`` names (``None`` without ``keep``); each must
    be one of the tied states ``W``."""
    if keep is None:
        return None
    idx = _state_index(model)
    Wset = set(W)
    out: set[int] = set()
    for k in ([keep] if isinstance(keep, (str, sp.Symbol)) else keep):
        key = k.name if isinstance(k, sp.Symbol) else str(k)
        if key not in idx:
            raise ReductionError(f"keep: no state {key!r} in model {model.name!r}",
                                 where=key, hint=suggest(key, names))
        i = idx[key]
        if i not in Wset:
            tied = ", ".join(names[w] for w in W)
            raise ReductionError(
                f"keep: state {key!r} is not tied by the removed elements (it stays a "
                "state anyway)", where=key, hint=f"choose among the tied states: {tied}")
        out.add(i)
    return out


def _dependent_states(num, rows_g: list[int], cols_g: list[int], keep_idx: set[int] | None,
                      priority: Callable[[int], tuple], elem_of: Mapping[int, str],
                      elems: tuple[str, ...], names: list[str]) -> list[int]:
    """The dependent states ``w_D`` of one group (``R_D`` invertible): the greedy basis by
    priority, or every tied state ``keep`` does not name, checked for rank."""
    m = len(rows_g)
    if keep_idx is None:
        order = sorted(cols_g, key=priority, reverse=True)  # least wanted as independent first
        D, pivots = _greedy_basis(num, rows_g, order)
        if len(D) < m:
            _rank_loss(rows_g, pivots, elem_of, len(D))
        return D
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
    Dsel, _ = _greedy_basis(num, rows_g, D)
    if len(Dsel) < m:
        rel = _relation_among(num, rows_g, cols_g, I_g)
        raise ReductionError(
            "keep: the states " + ", ".join(names[i] for i in (rel or I_g)) +
            f" are not independent: the rigid elements {{{', '.join(elems)}}} tie them "
            "together (R_D is singular)", where=", ".join(names[i] for i in (rel or I_g)),
            hint="keep e.g. " + ", ".join(
                names[w] for w in _default_independent(num, rows_g, cols_g, priority)))
    return D


def _assemble_T1(model: Model, removed: set[int], Q: Mapping[int, Mapping[int, sp.Expr]]
                 ) -> tuple[Rows, list[sp.Symbol]]:
    """``T1`` as sparse rows and the new states: every state neither removed nor dependent is
    a new state, in the original order; a dependent state's row is its ``Q1`` row."""
    col: dict[int, int] = {}
    new_syms: list[sp.Symbol] = []
    for i in range(model.n_states):
        if i in removed or i in Q:
            continue
        col[i] = len(new_syms)
        new_syms.append(model.states[i])
    T1rows: Rows = {}
    for i in range(model.n_states):
        if i in col:
            T1rows[i] = {col[i]: sp.Integer(1)}
        elif i in Q:
            r = {col[k]: v for k, v in Q[i].items()}
            if r:
                T1rows[i] = r
    return T1rows, new_syms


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
        for j, x in num[s].items():
            colv.setdefault(j, {})[s] = x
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


#: the column keys of a sparse elimination: state indices, or tuples naming pseudo-columns
_Col = TypeVar("_Col", int, tuple)


def _solve(Rrows: Mapping[int, Mapping[_Col, sp.Expr]], num, rows: Sequence[int],
           D: Sequence[_Col], I: Sequence[_Col]) -> dict[_Col, dict[_Col, sp.Expr]]:
    """Exact ``w_D = −R_D⁻¹ R_I w_I`` by sparse Gauss–Jordan elimination.

    Pivots are chosen on the generic numeric point (fewest entries first, then the largest
    magnitude within the row), so a pivot is never zero symbolically, and elimination follows
    the structure (linear along a chain). Returns ``{d: {i: coefficient}}``."""
    Dset = set(D)
    sym = {s: dict(Rrows[s]) for s in rows}
    nm = {s: dict(num[s]) for s in rows}
    colrows: dict[_Col, set[int]] = {}
    for s in rows:
        for j in sym[s]:
            colrows.setdefault(j, set()).add(s)
    active = set(rows)
    pivot_of: dict[_Col, int] = {}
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
    out: dict[_Col, dict[_Col, sp.Expr]] = {}
    for d in D:
        s = pivot_of[d]
        p = sym[s][d]
        row = {}
        for j, v in sym[s].items():
            if j == d:
                continue
            if j in Dset:  # pragma: no cover - Gauss–Jordan removed every other pivot column
                raise ReductionError("internal: elimination left a dependent state")
            row[j] = times(-v, sp.Pow(p, -1))  # -v / p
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
                    terms.append(times(v, X[j][i]))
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
            eq_sym: dict[int, dict[tuple, sp.Expr]] = {
                d: {("lam", s): Rrows[s][d] for s in rows_g if d in Rrows[s]} for d in D_of[g]}
            eq_num: dict[int, dict[tuple, float]] = {
                d: {k: point.value(v) for k, v in r.items()} for d, r in eq_sym.items()}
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
