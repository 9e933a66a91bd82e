"""Property tests on random valid chains and trees of energy stores.

For any valid graph: ``A_s ≼ 0`` and ``L ≻ 0`` with positive parameters; the skew part of
``A`` does no work and ``−xᵀ A_s x`` is exactly the dissipation read off the static blocks;
the generalized eigenvalues of ``(A, L)`` do not depend on the names, on the order in
which blocks and sections were added, or on the state basis (:func:`pog.congruence`).
"""

from __future__ import annotations

import random

import numpy as np
import scipy.linalg
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pog


@st.composite
def tree_specs(draw, max_stores: int = 7):
    """A random tree of stores: each store hangs from an earlier one through a direct section
    (kinds differ), a transformer (kinds differ) or a gyrator (kinds equal); some stores carry
    a damper, some a source of the other kind."""
    n = draw(st.integers(1, max_stores))
    kinds = [draw(st.sampled_from([pog.FLOW, pog.EFFORT])) for _ in range(n)]
    pos = st.floats(0.1, 10.0, allow_nan=False, allow_infinity=False)
    gain = st.floats(-5.0, 5.0, allow_nan=False).filter(lambda v: abs(v) > 0.1)
    stores = []
    for i in range(n):
        parent = draw(st.integers(0, i - 1)) if i else None
        link = None
        if parent is not None:
            if kinds[i] == kinds[parent]:
                link = ("gyrator", draw(gain))
            else:
                link = draw(st.sampled_from(["direct", "transformer"]))
                link = (link, draw(gain) if link == "transformer" else 1.0)
        stores.append(dict(kind=kinds[i], L=draw(pos), parent=parent, link=link,
                           into_child=draw(st.booleans()),
                           damper=draw(st.one_of(st.none(), pos)),
                           source=draw(st.booleans())))
    return stores


def build(spec, order=None, rename=lambda s: s):
    """The graph of ``spec``; ``order`` permutes the order in which stores are added."""
    g = pog.Graph("random")
    order = list(range(len(spec))) if order is None else order
    blocks, sections = [], []
    for i, s in enumerate(spec):
        name = rename(f"S{i}")
        blocks.append((i, pog.Storage(name, s["L"], kind=s["kind"], state=rename(f"x{i}"))))
        if s["damper"] is not None:
            blocks.append((i, pog.Static(rename(f"d{i}"), s["damper"])))
            sections.append((i, name, rename(f"d{i}")))
        if s["source"]:
            src_cls = pog.FlowSource if s["kind"] == pog.EFFORT else pog.EffortSource
            blocks.append((i, src_cls(rename(f"u{i}"), input=rename(f"u{i}"))))
            sections.append((i, rename(f"u{i}"), name))
        if s["parent"] is not None:
            parent = rename(f"S{s['parent']}")
            a, b = (parent, name) if s["into_child"] else (name, parent)
            kind, k = s["link"]
            if kind == "direct":
                sections.append((i, a, b))
            else:
                cname = rename(f"k{i}")
                cls = pog.Gyrator if kind == "gyrator" else pog.Transformer
                blocks.append((i, cls(cname, sp.Float(k))))
                sections.extend([(i, a, cname), (i, cname, b)])
    rank = {i: r for r, i in enumerate(order)}
    for _, b in sorted(blocks, key=lambda t: rank[t[0]]):
        g.add(b)
    for _, a, b in sorted(sections, key=lambda t: rank[t[0]]):
        g.connect(a, b)
    return g


def same_spectrum(e1, e2, rtol=1e-7) -> bool:
    """Equal multisets of eigenvalues (matched by least total distance, not by sort order,
    which round-off in the real parts would scramble)."""
    from scipy.optimize import linear_sum_assignment

    if len(e1) != len(e2):
        return False
    cost = np.abs(e1[:, None] - e2[None, :])
    rows, cols = linear_sum_assignment(cost)
    scale = max(1.0, np.abs(e1).max(initial=0.0))
    return bool(cost[rows, cols].max(initial=0.0) <= rtol * scale)


def numeric(M):
    return np.array(sp.Matrix(M), dtype=float)


SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(tree_specs())
def test_passivity_of_random_trees(spec):
    m = pog.derive(build(spec))
    L, A = numeric(m.L), numeric(m.A)
    assert np.linalg.eigvalsh(L).min() > 0
    As = (A + A.T) / 2
    assert np.linalg.eigvalsh(As).max() <= 1e-9 * max(1.0, np.abs(As).max())
    assert m.check_passivity().passive is True
    # every generalized eigenvalue has Re λ ≤ 0
    ev = scipy.linalg.eigvals(A, L)
    assert np.all(ev.real <= 1e-7 * max(1.0, np.abs(ev).max()))


@SETTINGS
@given(tree_specs())
def test_skew_part_does_no_work_and_dissipation_matches(spec):
    m = pog.derive(build(spec))
    pb = m.power_balance()
    assert sp.expand(pb.skew_work) == 0
    x = m.x
    quadratic = sp.expand((x.T * m.A_s * x)[0, 0])
    assert sp.expand(quadratic + sum(m.dissipation.values(), sp.Integer(0))) == 0
    assert pb.residual() == 0


@SETTINGS
@given(tree_specs(), st.randoms(use_true_random=False))
def test_eigenvalues_invariant_under_renaming_and_reordering(spec, rnd: random.Random):
    m1 = pog.derive(build(spec))
    order = list(range(len(spec)))
    rnd.shuffle(order)
    m2 = pog.derive(build(spec, order=order, rename=lambda s: f"z_{s}"))
    e1 = scipy.linalg.eigvals(numeric(m1.A), numeric(m1.L))
    e2 = scipy.linalg.eigvals(numeric(m2.A), numeric(m2.L))
    assert same_spectrum(e1, e2)
    # the renamed model is the same model in permuted coordinates: P A2 Pᵀ = A1
    pos = {s.name: i for i, s in enumerate(m2.states)}
    perm = [pos[f"z_{s.name}"] for s in m1.states]
    P = np.eye(len(perm))[perm]
    assert np.allclose(P @ numeric(m2.A) @ P.T, numeric(m1.A))
    assert np.allclose(P @ numeric(m2.L) @ P.T, numeric(m1.L))


@SETTINGS
@given(tree_specs(), st.integers(0, 2**31))
def test_eigenvalues_invariant_under_change_of_basis(spec, seed):
    """pog.congruence with an invertible constant T1 (x = T1 x1) keeps the generalized
    eigenvalues of (A, L) and passivity: L1 = T1ᵀ L T1 ≻ 0, A1 = T1ᵀ A T1 with A1_s ≼ 0."""
    m = pog.derive(build(spec))
    n = m.n_states
    rng = np.random.default_rng(seed)
    # an exact T1, invertible by strict diagonal dominance (diagonal entries of either sign)
    T = rng.integers(-2, 3, size=(n, n))
    np.fill_diagonal(T, rng.choice([-1, 1], size=n) * (2 * n - 1))
    T1 = sp.Matrix(n, n, lambda i, j: sp.Rational(int(T[i, j]), 2))
    red = pog.congruence(m, T1)
    assert red.n_states == n
    L1, A1 = numeric(red.L), numeric(red.A)
    e1 = scipy.linalg.eigvals(numeric(m.A), numeric(m.L))
    e2 = scipy.linalg.eigvals(A1, L1)
    assert same_spectrum(e1, e2, rtol=1e-6)
    assert red.check_passivity().passive is True
    assert np.linalg.eigvalsh(L1).min() > 0
    A1s = (A1 + A1.T) / 2
    assert np.linalg.eigvalsh(A1s).max() <= 1e-9 * max(1.0, np.abs(A1s).max())
