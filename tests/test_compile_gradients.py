"""The generated Jacobian ∂r/∂x (pog.compile.derivative: each shared subexpression
differentiated once) is sympy's derivative, and the difference quotient of the generated
right-hand side: for held Min/Max/Abs, a Piecewise, a time-varying L and both wheel-loader
plants."""

import math
import random

import numpy as np
import pytest
import sympy as sp

import pog
from pog.compile import compile_model
from pog.compile.codegen import jacobian_entries, time_derivatives
from pog.compile.derivative import Gradients
from pog.compile.held import held

x, y, z = sp.symbols("x y z", real=True)
p = sp.Symbol("p", real=True)
t = sp.Symbol("t", real=True)
SHARED = sp.tanh(x * y - z) + sp.exp(-x / p)
EXPRS = [
    sp.Min(x**2 + y, sp.Max(z, 3 * x), 5) + sp.Abs(sp.Max(x, y) / p) * x,
    SHARED**2 * sp.sqrt(1 + y**2) - sp.log(2 + sp.cos(z)) * SHARED,
    (1 + x**2)**y + sp.atan2(y, 1 + x**2) * sp.Heaviside(x - z) - sp.sign(y) * z / (1 + x**4),
    sp.Piecewise((x * y, x > z), (sp.sin(z) * x, y < 0), (p * z**3, True)),
    sp.Max(0, sp.Min(1, (x - y) / p)) * sp.tanh(z) - sp.Abs(x * y - z) + sp.erf(x * z),
]


def _sympy_diff(e, v):
    """sympy's derivative with the steps' and signs' δ dropped (almost everywhere)."""
    d = sp.diff(e, v)
    return d.replace(sp.DiracDelta, lambda *a: sp.Integer(0))


@pytest.mark.parametrize("k", range(len(EXPRS)))
def test_gradient_is_sympys_derivative(k):
    (e,) = held([EXPRS[k]])
    grad = Gradients([x, y, z]).gradient(e)
    for v in (x, y, z):
        assert grad.get(v, sp.Integer(0)) == _sympy_diff(e, v), v


def test_gradients_of_many_expressions_share_the_work_and_agree():
    """One Gradients for all rows gives what a fresh one per row gives."""
    exprs = held(EXPRS)
    shared = Gradients([x, y, z])
    for e in exprs:
        assert shared.gradient(e) == Gradients([x, y, z]).gradient(e)


def _num(e, point):
    return float(e.subs(point))


def test_jacobian_entries_are_difference_quotients():
    rows, cols, vals = jacobian_entries(EXPRS, [x, y, z])
    assert len(set(zip(rows, cols))) == len(rows)
    rnd = random.Random(3)
    for _ in range(3):
        point = {s: rnd.uniform(-2, 2) for s in (x, y, z)}
        point[p] = rnd.uniform(0.5, 2)
        for i, c, d in zip(rows, cols, vals):
            s = (x, y, z)[c]
            h = 1e-6
            up, dn = dict(point), dict(point)
            up[s] += h
            dn[s] -= h
            fd = (_num(EXPRS[i], up) - _num(EXPRS[i], dn)) / (2 * h)
            assert _num(d, point) == pytest.approx(fd, rel=1e-5, abs=1e-5)


def test_time_derivatives_of_a_table_and_a_product():
    exprs = [sp.Piecewise((2 * t, t < 1), (3 - t, True)) * x, sp.sin(t) * sp.Max(t, x), x]
    d = time_derivatives(exprs, t)
    assert d[2] == 0
    for point in ({t: 0.4, x: 1.3}, {t: 1.7, x: -0.6}, {t: 2.2, x: 2.5}):
        for e, de in zip(exprs, d):
            h = 1e-6
            up, dn = {**point, t: point[t] + h}, {**point, t: point[t] - h}
            fd = (_num(e, up) - _num(e, dn)) / (2 * h)
            assert _num(de, point) == pytest.approx(fd, rel=1e-6, abs=1e-6)


def _check_jacobian(cm, points, p_vec, w_vec, rtol=1e-3):
    """∂r/∂x of ``cm`` against the central difference of its residual at each (t, x),
    skipping a column where a Min/Max/Abs switches inside the difference interval (the
    one-sided quotients disagree)."""
    u = np.zeros(len(cm.input_names))
    checked = 0
    for tt, xx in points:
        J = np.asarray(cm.jacobian_residual(tt, xx, u, p_vec, w_vec))
        r0 = cm.residual(tt, xx, u, p_vec, w_vec)
        for j in range(cm.n):
            h = 1e-6 * max(1.0, abs(xx[j]))
            e = np.zeros(cm.n)
            e[j] = h
            rp = cm.residual(tt, xx + e, u, p_vec, w_vec)
            rm = cm.residual(tt, xx - e, u, p_vec, w_vec)
            cd = (rp - rm) / (2 * h)
            smooth = np.abs((rp - r0) - (r0 - rm)) / h <= 1e-3 * (1 + np.abs(cd))
            np.testing.assert_allclose(J[smooth, j], cd[smooth], rtol=rtol,
                                       atol=rtol * (1 + np.abs(cd[smooth]).max(initial=0)))
            checked += int(smooth.sum())
    assert checked > 0.8 * len(points) * cm.n * cm.n


@pytest.fixture(scope="module", params=["elastic", "rigid"])
def hewl_run(request):
    from hewl.simulation import simulate_hewl

    if request.param == "elastic":
        from hewl_runs import shipped_run

        return shipped_run("paper")  # the run other test files share
    return simulate_hewl(kind=request.param)


def test_wheel_loader_jacobian_is_the_difference_quotient(hewl_run):
    cm, res = hewl_run.compiled, hewl_run.result
    rng = np.random.default_rng(7)
    points = []
    for k in rng.integers(0, len(res.t), 4):
        points.append((float(res.t[k]),
                       res.x[:, k] * (1 + 0.01 * rng.standard_normal(cm.n))))
    _check_jacobian(cm, points, cm.parameter_vector(), cm.runtime_vector())


def test_jacobian_with_time_varying_L(tmp_path):
    """A mass M(t) read as momentum (L = 1, r = F − b p/M) and as a state (L = M)."""
    for reading in ("momentum", "state"):
        g = pog.Graph("tvm")
        g.parameter("M", time_varying=True)
        g.parameter("b", 0.4)
        g.parameter("c", 0.3)
        g.add(pog.EffortSource("F", input="F_in"),
              pog.Mass("m", "M", state="v", time_varying=reading),
              pog.Damper("d", "b"), pog.QuadraticDrag("q", "c"))
        g.connect("F", "m")
        g.connect("m", "d")
        g.connect("m", "q")
        cm = compile_model(pog.derive(g), backend="numpy", cache_dir=tmp_path)
        rng = np.random.default_rng(1)
        pts = [(0.3 * k, rng.uniform(-3, 3, cm.n)) for k in range(4)]
        w = np.array([10.0 + math.sin(0.3)] * len(cm.runtime_vector()))
        cmu = len(cm.input_names)
        assert cmu == 1
        _check_jacobian(cm, pts, cm.parameter_vector(), w, rtol=1e-6)
