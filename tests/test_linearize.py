"""Linearisation at an operating point, steady states, and the python-control export of
every model kind: hand-derived Jacobians, finite differences of the compiled simulator,
names carried over, and the errors of bad points."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

import pog
from pog.blocks import PI, Constant, Saturation

control = pytest.importorskip("control")


def example(name: str) -> pog.Model:
    return pog.derive(pog.load_model(pog.example_path(name)))


@pytest.fixture(scope="module")
def pmsm():
    return example("pmsm")


@pytest.fixture(scope="module")
def pmsm_compiled(pmsm):
    return pog.compile_model(pmsm, backend="numpy")


def fd_jacobian(cm, x0, u0, t=0.0):
    """Central differences of the compiled ``ẋ = L⁻¹ (A x + B u + n)`` in ``x`` and ``u``."""
    p, w = cm.parameter_vector(), cm.runtime_vector()

    def f(x, u):
        return np.asarray(cm.rhs(t, x, u, p, w), dtype=float)

    def diff(v, k, g):
        h = 1e-6 * max(1.0, abs(v[k]))
        up, dn = v.copy(), v.copy()
        up[k] += h
        dn[k] -= h
        return (g(up) - g(dn)) / (2 * h)

    A = np.column_stack([diff(x0, k, lambda x: f(x, u0)) for k in range(len(x0))])
    B = np.column_stack([diff(u0, k, lambda u: f(x0, u)) for k in range(len(u0))])
    return A, B


def test_pmsm_jacobian_is_the_hand_derived_one(pmsm):
    """F = A(ω) x + B u + n: ∂F/∂x at (I_d0, I_q0, ω0) by hand, with the d-q coupling
    p² L_se ω0 and its speed derivative p² L_se I_q0, the Joule loss 2 R_sq |I_q0| and the
    air friction 2 b_Mq |ω0|; the Coulomb friction drops out."""
    Id, Iq, w = 3.0, -2.0, 150.0
    lin = pmsm.linearize({"I_d": Id, "I_q": Iq, "w_m": w}, {"V_q": 1.0})
    S = {k: p.symbol for k, p in pmsm.parameters.items()}
    p, L_se, R_s, K_q = S["p"], S["L_se"], S["R_s"], S["K_q"]
    expected = sp.Matrix([
        [-p * R_s, p**2 * L_se * w, p**2 * L_se * Iq],
        [-p**2 * L_se * w, -p * R_s - 2 * S["R_sq"] * abs(Iq), -K_q - p**2 * L_se * Id],
        [0, K_q, -S["b_M"] - 2 * S["b_Mq"] * abs(w)]])
    assert sp.simplify(sp.Matrix(lin.A) - expected) == sp.zeros(3, 3)
    assert sp.Matrix(lin.B) == sp.Matrix(pmsm.B)
    assert sp.Matrix(lin.L) == sp.Matrix(pmsm.L)
    assert lin.is_linear and lin.states == pmsm.states and lin.outputs == pmsm.outputs
    assert "deviation variables" in lin.history[-1]


def test_pmsm_poles_at_speed_agree_with_the_simulator(pmsm, pmsm_compiled):
    """The done-when check: at a nonzero speed (the steady state under V_q = 10 V) the
    linearised PMSM has the speed coupling and its poles are those of a finite-difference
    linearisation of the compiled simulator to 1e-6 relative."""
    u0 = {"V_q": 10.0}
    x0 = pmsm.steady_state(u0)
    assert x0["w_m"] > 1.0
    lin = pmsm.linearize(x0, u0)
    assert sp.Matrix(lin.A)[0, 1].free_symbols >= {pmsm.parameters["L_se"].symbol}
    sys = lin.to_control()
    names = [pmsm.symbols[s] for s in pmsm.states]
    A_fd, B_fd = fd_jacobian(pmsm_compiled, np.array([x0[n] for n in names]),
                             np.array([0.0, 10.0, 0.0]))
    ours = np.sort_complex(sys.poles())
    theirs = np.sort_complex(np.linalg.eigvals(A_fd))
    assert np.allclose(ours, theirs, rtol=1e-6, atol=0)
    assert np.allclose(sys.B, B_fd, rtol=1e-6, atol=1e-9 * np.abs(B_fd).max())
    # dropping the nonlinear terms (the old linearisation at x = 0) loses the coupling
    dropped = np.linalg.eigvals(pmsm.to_scipy(nonlinear="drop").A)
    assert not np.allclose(np.sort_complex(dropped), ours, rtol=1e-3)


def test_steady_state_of_the_dc_motor_is_the_analytic_one():
    """L İ = −R I − K ω + V, J ω̇ = K I − b ω: ω = K V / (R b + K²), I = b ω / K."""
    m = example("dc_motor")
    x = m.steady_state({"V_a": 12.0})
    R, K, b = 0.5, 0.05, 1e-5
    w = K * 12 / (R * b + K**2)
    assert x["omega"] == pytest.approx(w, rel=1e-10)
    assert x["I_a"] == pytest.approx(b * w / K, rel=1e-8)
    lin = m.linearize(x, {"V_a": 12.0})
    assert "not a steady state" not in lin.history[-1]
    assert "not a steady state" in m.linearize({"omega": 10.0}).history[-1]


def test_no_steady_state_names_the_state():
    """A constant torque on two inertias without friction to ground has no steady state."""
    m = example("two_inertia_shaft")
    with pytest.raises(pog.SolverError) as exc:
        m.steady_state({"T_m": 1.0})
    assert "no steady state found" in str(exc.value)
    assert set(exc.value.states) <= {"w_1", "T_k", "w_2"} and exc.value.states


def test_bad_operating_points_are_refused_by_name(pmsm):
    with pytest.raises(pog.ParameterError, match=r"no state 'w_n'.*w_m"):
        pmsm.linearize({"w_n": 1.0})
    with pytest.raises(pog.ParameterError, match=r"no input 'Vq'.*V_q"):
        pmsm.steady_state({"Vq": 1.0})
    with pytest.raises(pog.ParameterError, match="not finite"):
        pmsm.linearize({"w_m": float("nan")})
    with pytest.raises(pog.ParameterError, match="2 state values for 3 states"):
        pmsm.linearize([1.0, 2.0])


def test_time_varying_terms_are_frozen_at_t0():
    """A damper b(t) = 2 + sin(t)·t on a mass: A_lin = −b(t0), and the quantity f(t) of a
    time-varying parameter stays for the numeric export."""
    g = pog.Graph("tv")
    g.parameter("c", 1.0)
    g.add(pog.EffortSource("F", input="F_in"), pog.Mass("M", 2.0, state="v"),
          pog.Damper("d", "c*(2 + t)"))
    g.connect("F", "M")
    g.connect("M", "d")
    m = pog.derive(g)
    lin = m.linearize({}, {}, t0=3.0)
    assert lin.to_scipy().A[0, 0] == pytest.approx(-5.0 / 2.0)
    assert not lin.is_time_varying
    # a mass M(t) with quadratic drag ½ sgn(v) v²: A_lin = −|v0|, L = M(t) kept
    g = pog.Graph("tvm")
    g.parameter("M_t", None, time_varying=True)
    g.add(pog.EffortSource("F", input="F_in"), pog.Mass("M", "M_t", state="v"),
          pog.QuadraticDrag("d", 0.5))
    g.connect("F", "M")
    g.connect("M", "d")
    m = pog.derive(g)
    lin = m.linearize({"v": -2.0})
    assert sp.Matrix(lin.L) == sp.Matrix(m.L) and float(lin.A[0, 0]) == -2.0
    assert lin.to_scipy({"M_t": 4.0}).A[0, 0] == pytest.approx(-0.5)


def test_names_are_carried_to_python_control():
    m = example("two_inertia_shaft")
    for model in (m, pog.reduce_rigid(m, ["shaft"]), m.linearize({"w_1": 1.0})):
        sys = model.to_control()
        assert sys.state_labels == [model.symbols[s] for s in model.states]
        assert sys.input_labels == ["T_m", "T_L"]
        assert sys.output_labels == list(model.outputs)
    assert pog.reduce_rigid(m, ["shaft"]).to_control().state_labels == ["w_2"]


def _loop(m, saturate=False):
    loop = pog.ClosedLoop(m).add(Constant("w_ref", 100.0),
                                 PI("pi", "w_ref", "omega", K_P=0.05, K_I=1.0))
    if saturate:
        loop.add(Saturation("sat", "pi", -24.0, 24.0))
    return loop.drive("V_a", "sat" if saturate else "pi")


def test_a_linear_closed_loop_exports_with_its_block_states():
    """The loop's A is the Jacobian of the compiled loop (finite differences), its states
    are the plant's and the PI's (``pi.I`` → ``pi_I``: python-control refuses a dot)."""
    m = example("dc_motor")
    loop = _loop(m)
    sys = loop.to_control()
    assert sys.state_labels == ["I_a", "omega", "pi_I"] and sys.input_labels == ["T_L"]
    cm = loop.compile(backend="numpy")
    A_fd, B_fd = fd_jacobian(cm, np.array([0.3, 50.0, 0.1]), np.array([0.0]))
    assert np.allclose(sys.A, A_fd, rtol=1e-6, atol=1e-6)
    assert np.allclose(sys.B, B_fd, rtol=1e-6)
    assert np.allclose(loop.to_scipy().A, sys.A)


def test_a_nonlinear_closed_loop_is_refused_naming_the_block():
    m = example("dc_motor")
    with pytest.raises(pog.LinearityError, match="block 'sat'"):
        _loop(m, saturate=True).to_control()
    with pytest.raises(pog.LinearityError, match="plant 'pmsm' is not linear"):
        pog.ClosedLoop(example("pmsm")).to_scipy()


def test_sign_of_an_expression_of_parameters():
    """Drag b sgn(n v) (n v)² behind a gear n of unknown sign (a symbol): sympy leaves
    d sgn(n v)/dv unevaluated; its value away from the switch is 0, so
    ∂F/∂v = −2 b n³ v0 sgn(n v0) (−24 for n = 2, b = ½, v0 = 3). (The hewl plant failed
    here with "Can't calculate derivative wrt 0".)"""
    g = pog.Graph("geared_drag")
    g.parameter("n", 2.0)
    g.add(pog.EffortSource("F", input="F_in"), pog.Mass("M", 1.0, state="v"),
          pog.Transformer("gear", "n"), pog.QuadraticDrag("d", 0.5))
    g.chain("F", "M", "gear", "d")
    m = pog.derive(g)
    lin = m.linearize({"v": 3.0})
    assert lin.to_scipy().A[0, 0] == pytest.approx(-24.0)
    assert m.linearize({"v": -3.0}).to_scipy().A[0, 0] == pytest.approx(-24.0)
