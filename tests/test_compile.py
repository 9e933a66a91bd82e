"""Compilation: generated right-hand side and Jacobian against sympy, parameters as a
run-time vector, caching by structure (also across processes), pickling."""

from __future__ import annotations

import pickle
import subprocess
import sys
import textwrap
import pathlib

import numpy as np
import pytest
import sympy as sp

import pog
from canned import chain_graph
from pog.compile import compile_model, spec_from_model, cache_dir
from pog.errors import ModelError, ParameterError

ROOT = pathlib.Path(__file__).resolve().parent.parent
BACKENDS = ["numpy", "c"]


def coupled_model():
    """Two-body system: a vector store with a full 2×2 coefficient, a time-varying gear
    ratio, a spring, Coulomb friction and quadratic drag (nonlinear), a torque source."""
    g = pog.Graph("coupled")
    g.parameter("J1", 0.8)
    g.parameter("J2", 0.3)
    g.parameter("Jc", 0.1)
    g.parameter("K", 400.0)
    g.parameter("b", 0.7)
    g.parameter("c_f", 0.2)
    g.parameter("c_d", 0.05)
    g.parameter("R_q", time_varying=True)
    g.add(pog.EffortSource("T", input="T_in"),
          pog.Storage("body", [["J1", "Jc"], ["Jc", "J2"]], state=["w1", "w2"], kind="flow"),
          pog.Transformer("sel", [[1], [0]]),
          pog.Transformer("gear", [[0, "R_q"]]),
          pog.Spring("k", "K", state="F_k"),
          pog.Damper("d", [["b", 0], [0, "b"]]),
          pog.Inertia("load", "J2", state="w3"),
          pog.CoulombFriction("cf", "c_f"),
          pog.QuadraticDrag("qd", "c_d"))
    g.connect("T", "sel")
    g.connect("sel", "body")
    g.connect("body", "gear")
    g.chain("gear", "k", "load")
    g.connect("body", "d")
    g.connect("load", "cf")
    g.connect("load", "qd")
    return g


def test_coupled_model_derives():
    m = pog.derive(coupled_model())
    assert m.n_states == 4


def reference_rhs(model, values, t, x, u, Rq, dRq):
    """ẋ = L⁻¹(A x + B u + n) evaluated by sympy, for comparison."""
    sub = dict(values)
    Rf = sp.Function("R_q")(pog.TIME)
    rep = {sp.Derivative(Rf, pog.TIME): dRq}
    M = lambda E: sp.Matrix(E).xreplace(rep).xreplace({Rf: Rq}).xreplace(sub)
    xs = dict(zip(model.states, x))
    us = dict(zip(model.inputs, u))
    r = (M(model.A) * model.x + M(model.B) * model.u + M(model.nonlinear)).xreplace(
        {**xs, **us, pog.TIME: t})
    L = M(model.L).xreplace({pog.TIME: t})
    f = np.array(L.LUsolve(r).evalf(), dtype=float).ravel()
    rs = M(model.A) * model.x + M(model.B) * model.u + M(model.nonlinear)
    real = {s: sp.Symbol(s.name, real=True) for s in model.states}
    Jr = rs.xreplace(real).jacobian([real[s] for s in model.states])
    Jr = Jr.replace(sp.DiracDelta, lambda *a: 0)  # sgn' = 0 almost everywhere
    J = L.LUsolve(Jr).xreplace({real[s]: v for s, v in xs.items()}).xreplace(
        {**us, pog.TIME: t})
    return f, np.array(J.evalf(), dtype=float)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rhs_and_jacobian_match_sympy(backend, tmp_path):
    m = pog.derive(coupled_model())
    cm = compile_model(m, backend=backend, cache_dir=tmp_path)
    p = cm.parameter_vector()
    vals = m.values()
    rng = np.random.default_rng(1)
    iv, idv = cm.time_varying["R_q"]
    for _ in range(3):
        x = rng.normal(size=4)
        u = rng.normal(size=1)
        w = np.zeros(len(cm.runtime_names))
        w[iv], w[idv] = 2.5 + rng.random(), rng.normal()
        f_ref, J_ref = reference_rhs(m, vals, 0.3, x, u, w[iv], w[idv])
        np.testing.assert_allclose(cm.rhs(0.3, x, u, p, w), f_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cm.jacobian(0.3, x, u, p, w), J_ref, rtol=1e-12, atol=1e-12)


def test_jacobian_matches_finite_differences(tmp_path):
    m = pog.derive(coupled_model())
    cm = compile_model(m, backend="numpy", cache_dir=tmp_path)
    p = cm.parameter_vector()
    x = np.array([0.4, -0.2, 3.0, 0.7])
    u = np.array([1.5])
    w = np.array([3.0, 0.1])
    J = cm.jacobian(0.0, x, u, p, w)
    h = 1e-6
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        fd = (cm.rhs(0.0, x + e, u, p, w) - cm.rhs(0.0, x - e, u, p, w)) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-6, atol=1e-6)


def test_c_and_numpy_backends_agree(tmp_path):
    m = pog.derive(coupled_model())
    a = compile_model(m, backend="numpy", cache_dir=tmp_path)
    b = compile_model(m, backend="c", cache_dir=tmp_path)
    import ctypes
    p = a.parameter_vector()
    x = np.array([0.4, -0.2, 3.0, 0.7])
    u = np.array([1.5])
    w = np.array([3.0, 0.1])
    out = np.empty(4)
    dp = ctypes.POINTER(ctypes.c_double)
    b.kernel.lib.pog_rhs(0.0, x.ctypes.data_as(dp), u.ctypes.data_as(dp), p.ctypes.data_as(dp),
                   w.ctypes.data_as(dp), out.ctypes.data_as(dp))
    np.testing.assert_allclose(out, a.residual(0.0, x, u, p, w), rtol=1e-14)


def test_parameter_vector_order_and_overrides(tmp_path):
    m = pog.derive(coupled_model())
    cm = compile_model(m, backend="numpy", cache_dir=tmp_path)
    p = cm.parameter_vector({"K": 1000.0})
    assert "R_q" not in cm.parameter_names
    assert p[cm.parameter_names.index("K")] == 1000.0
    assert p[cm.parameter_names.index("b")] == 0.7
    with pytest.raises(ParameterError, match="did you mean"):
        cm.parameter_vector({"KK": 1.0})
    with pytest.raises(ParameterError, match="time-varying"):
        cm.parameter_vector({"R_q": 1.0})


def test_missing_value_is_reported_by_name(tmp_path):
    g = pog.Graph("rc")
    g.parameter("C")  # no value
    g.parameter("G", 2.0)
    g.add(pog.Capacitor("c", "C", state="v"), pog.Resistor("r", "G"))
    g.connect("c", "r")
    cm = compile_model(pog.derive(g), backend="numpy", cache_dir=tmp_path)
    with pytest.raises(ParameterError, match="C"):
        cm.parameter_vector()
    assert cm.parameter_vector({"C": 1e-3})[0] == 1e-3


def test_unknown_backend(tmp_path):
    m = pog.derive(coupled_model())
    with pytest.raises(ModelError, match="backend"):
        compile_model(m, backend="fortran", cache_dir=tmp_path)


def test_structure_hash_ignores_values_but_not_structure():
    g1 = coupled_model()
    g2 = coupled_model()
    g2.set_value("K", 9.0)
    assert spec_from_model(pog.derive(g1)).structure_key() == \
        spec_from_model(pog.derive(g2)).structure_key()
    g3 = coupled_model()
    g3.add(pog.Damper("extra", "b"))
    g3.connect("load", "extra")
    assert spec_from_model(pog.derive(g3)).structure_key() != \
        spec_from_model(pog.derive(g1)).structure_key()


@pytest.mark.parametrize("backend", BACKENDS)
def test_pickle_round_trip(backend, tmp_path):
    m = pog.derive(coupled_model())
    cm = compile_model(m, backend=backend, cache_dir=tmp_path)
    cm2 = pickle.loads(pickle.dumps(cm))
    x = np.array([0.4, -0.2, 3.0, 0.7])
    args = (0.0, x, np.array([1.0]), cm.parameter_vector(), np.array([2.0, 0.0]))
    np.testing.assert_array_equal(cm.rhs(*args), cm2.rhs(*args))
    assert cm2.backend == backend


def test_cache_hit_in_fresh_subprocess(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time, json
        sys.path.insert(0, {str(ROOT)!r})
        sys.path.insert(0, {str(ROOT / 'tests')!r})
        from test_compile import coupled_model
        import pog
        from pog.compile import compile_model
        m = pog.derive(coupled_model())
        t = time.perf_counter()
        cm = compile_model(m, backend="c", cache_dir={str(tmp_path)!r})
        print(json.dumps({{"hit": cm.cache_hit, "time": time.perf_counter() - t}}))
    """)
    import json
    runs = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                             timeout=300, cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert runs[0]["hit"] is False
    assert runs[1]["hit"] is True
    assert list(tmp_path.glob("*.so")), "the shared library is cached"


def test_cache_dir_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("POG_CACHE_DIR", str(tmp_path / "envcache"))
    assert cache_dir() == tmp_path / "envcache"
    monkeypatch.delenv("POG_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "pog"


def test_large_model_uses_sparse_algebra(tmp_path):
    m = pog.derive(chain_graph(70, K=1e4))  # 139 states
    cm = compile_model(m, backend="numpy", cache_dir=tmp_path)
    assert cm.sparse
    p = cm.parameter_vector()
    rng = np.random.default_rng(0)
    x = rng.normal(size=cm.n)
    u = np.array([1.0])
    J = cm.jacobian(0.0, x, u, p)
    import scipy.sparse as sps
    assert sps.issparse(J)
    # linear model: the Jacobian times x is the state-dependent part of ẋ
    f0 = cm.rhs(0.0, np.zeros(cm.n), u, p)
    np.testing.assert_allclose(J @ x, cm.rhs(0.0, x, u, p) - f0, rtol=1e-10, atol=1e-8)


def test_jacobian_of_abs_of_a_quotient_by_a_parameter():
    """|a x / q|' = (x/q) sgn(a x/q) by a: sympy cannot prove a quotient by a parameter
    real (q might be 0) and writes re()/im(), which no code printer knows; every quantity
    of a model is real, so the derivative is the real one (a conventional loop's gearbox
    loss |T_cl| with the clutch's engagement u/u_inch failed to compile)."""
    import sympy as sp

    from pog.compile.codegen import jacobian_entries

    a, x, q = sp.symbols("a x q")
    _, _, (d,) = jacobian_entries([sp.Abs(a * x / q) + sp.Max(0, a / q) ** 2], [a])
    assert not d.has(sp.re, sp.im, sp.Derivative)
    # at a = 0 too, where |f| = 0 (a clutch at rest): finite, the central difference
    for av, xv, qv in ((0.7, -2.0, 3.0), (-1.5, 0.4, -0.2), (0.0, 1.0, 2.0)):
        h = 1e-7
        f = lambda aa: abs(aa * xv / qv) + max(0.0, aa / qv) ** 2  # noqa: E731
        fd = (f(av + h) - f(av - h)) / (2 * h)
        assert float(d.subs({a: av, x: xv, q: qv})) == pytest.approx(fd, rel=1e-6, abs=1e-6)
