"""Derivation of L, A, B, C, D against models derived by hand."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import sympy as sp

import pog
from canned import (BODIES, MESHES, dc_motor, planetary_elastic, planetary_R, quarter_car, rlc,
                    two_inertia_shaft)


def S(*names):
    return sp.symbols(names)


def same(M, expected) -> bool:
    M = sp.Matrix(M)
    expected = sp.Matrix(expected)
    return M.shape == expected.shape and sp.simplify(M - expected).is_zero_matrix


def test_dc_motor_by_hand():
    L_a, R_a, K_t, J_m, b_m = S("L_a", "R_a", "K_t", "J_m", "b_m")
    m = pog.derive(dc_motor())
    assert [s.name for s in m.states] == ["I_a", "omega"]
    assert [s.name for s in m.inputs] == ["V_a", "T_l"]
    # L_a İ = V_a − R_a I − K_t ω ;  J ω̇ = K_t I − b ω − T_l
    assert same(m.L, sp.diag(L_a, J_m))
    assert same(m.A, [[-R_a, -K_t], [K_t, -b_m]])
    assert same(m.B, [[1, 0], [0, -1]])
    # conjugate outputs: the source's power u·y, so y = Bᵀ x
    assert same(m.C, sp.Matrix(m.B).T)
    assert same(m.D, sp.zeros(2, 2))
    assert m.is_linear and not m.is_time_varying


def test_rlc_by_hand():
    L, R, C = S("L", "R", "C")
    m = pog.derive(rlc())
    assert same(m.L, sp.diag(L, C))
    assert same(m.A, [[-R, -1], [1, 0]])
    assert same(m.B, [[1], [0]])
    assert same(m.C, [[1, 0]])


def test_two_inertia_shaft_with_gear_by_hand():
    J1, J2, n, K, d, b2 = S("J_1", "J_2", "n", "K", "d", "b_2")
    m = pog.derive(two_inertia_shaft())
    assert [s.name for s in m.states] == ["omega_1", "T_K", "omega_2"]
    # J1 ω̇1 = T − n (T_K + d (n ω1 − ω2)); K⁻¹ Ṫ_K = n ω1 − ω2; J2 ω̇2 = T_K + d (n ω1 − ω2) − b2 ω2
    assert same(m.L, sp.diag(J1, 1 / K, J2))
    assert same(m.A, [[-n**2 * d, -n, n * d],
                      [n, 0, -1],
                      [n * d, 1, -d - b2]])
    assert same(m.B, [[1], [0], [0]])


def test_quarter_car_by_hand():
    kt, mu, ks, cs, ms = S("k_t", "m_u", "k_s", "c_s", "m_s")
    m = pog.derive(quarter_car())
    assert [s.name for s in m.states] == ["F_t", "v_u", "F_s", "v_s"]
    assert same(m.L, sp.diag(1 / kt, mu, 1 / ks, ms))
    assert same(m.A, [[0, -1, 0, 0],
                      [1, -cs, -1, cs],
                      [0, 1, 0, -1],
                      [0, cs, 1, -cs]])
    assert same(m.B, [[1], [0], [0], [0]])
    # the road delivers v_r · F_t
    assert sp.simplify(m.supply["road"] - S("v_r")[0] * S("F_t")[0]) == 0


def test_planetary_elastic_is_eq_2():
    """Eq. (2) with the corrected L = diag(J, K⁻¹) (notes §1)."""
    m = pog.derive(planetary_elastic())
    J = sp.diag(*[sp.Symbol(f"J_{b}") for b in BODIES])
    K = sp.diag(*[sp.Symbol(f"K_{k}") for k in MESHES])
    BJ = sp.diag(*[sp.Symbol(f"b_{b}") for b in BODIES])
    BK = sp.diag(*[sp.Symbol(f"b_{k}") for k in MESHES])
    R = planetary_R()
    assert same(m.L, sp.diag(J, K.inv()))
    A = sp.Matrix(sp.BlockMatrix([[-BJ - R.T * BK * R, -R.T], [R, sp.zeros(4)]]))
    assert same(m.A, A)
    assert same(m.B, sp.Matrix.vstack(sp.eye(6), sp.zeros(4, 6)))
    # y = w: the conjugate outputs of the torque inputs are the body speeds
    assert same(m.C, sp.Matrix.hstack(sp.eye(6), sp.zeros(6, 4)))
    assert [b.name for b in m.slots] == ["J", "K"]
    assert m.slots[1].stiffness is not None


def test_pmsm_gyrator_terms_and_nonlinear_losses():
    """Sec. II-A: ±p² w_m L_se between I_d and I_q, ±K_q to the rotor, and the explicit
    nonlinear terms R_sq sgn(I_q) I_q², b_c sgn(w) + b_Mq sgn(w) w²."""
    g = pog.Graph("pmsm")
    g.add(pog.EffortSource("Vd", input="V_d"), pog.EffortSource("Vq", input="V_q"),
          pog.Inductor("Ld", "p*L_se", state="I_d"), pog.Inductor("Lq", "p*L_se", state="I_q"),
          pog.Resistor("Rd", "p*R_s"), pog.Resistor("Rq", "p*R_s"),
          pog.QuadraticDrag("Rsq", "R_sq"),
          pog.Gyrator("G", "p**2*w_m*L_se"),
          pog.Gyrator("Kq", "K_q"),
          pog.Inertia("Jm", "J_M", state="w_m"),
          pog.Damper("bM", "b_M"), pog.CoulombFriction("bc", "b_c"),
          pog.QuadraticDrag("bMq", "b_Mq"),
          pog.EffortSource("load", input="T_e"))
    g.chain("Vd", "Ld")
    g.chain("Vq", "Lq")
    g.connect("Ld", "Rd")
    g.connect("Lq", "Rq")
    g.connect("Lq", "Rsq")
    g.chain("Lq", "G", "Ld")      # A[I_d, I_q] = +p² w L, A[I_q, I_d] = −p² w L
    g.chain("Lq", "Kq", "Jm")     # A[w, I_q] = K_q, A[I_q, w] = −K_q
    for f in ("bM", "bc", "bMq"):
        g.connect("Jm", f)
    g.connect("Jm", "load")
    m = pog.derive(g)
    p, L_se, R_s, K_q, J_M, b_M, w_m, I_q = S("p", "L_se", "R_s", "K_q", "J_M", "b_M", "w_m",
                                              "I_q")
    R_sq, b_c, b_Mq = S("R_sq", "b_c", "b_Mq")
    assert same(m.L, sp.diag(p * L_se, p * L_se, J_M))
    assert same(m.A, [[-p * R_s, p**2 * w_m * L_se, 0],
                      [-p**2 * w_m * L_se, -p * R_s, -K_q],
                      [0, K_q, -b_M]])
    assert same(m.nonlinear, [0, -R_sq * sp.sign(I_q) * I_q**2,
                              -b_c * sp.sign(w_m) - b_Mq * sp.sign(w_m) * w_m**2])
    assert not m.is_linear
    # the modulated gyrator stays skew: it does no work whatever w_m is
    assert sp.expand(m.power_balance().skew_work) == 0


def test_power_balance_closes_with_statics_fed_by_a_source():
    """V_s → R → C: the resistor sees the source directly, so y has a D term."""
    g = pog.Graph("rc")
    g.add(pog.EffortSource("V", input="V_s"), pog.Resistor("G", "G"),
          pog.Capacitor("C", "C", state="V_C"))
    g.chain("V", "G", "C")
    m = pog.derive(g)
    G, C, Vs, VC = S("G", "C", "V_s", "V_C")
    assert same(m.A, [[-G]]) and same(m.B, [[G]])
    assert same(m.C, [[-G]]) and same(m.D, [[G]])   # y = i = G (V_s − V_C)
    assert m.power_balance().residual() == 0
    assert sp.simplify(m.dissipation["G"] - G * (Vs - VC) ** 2) == 0


@pytest.mark.parametrize("reading, extra", [("state", 0), ("momentum", -1),
                                            ("energy", sp.Rational(-1, 2))])
def test_time_varying_mass_readings(reading, extra):
    """Notes §3: d(Mv)/dt, M v̇, or M v̇ = (A − ½Ṁ) v; the exchanged power is reported."""
    g = pog.Graph("mass")
    g.parameter("M", time_varying=True)
    g.add(pog.EffortSource("F", input="F"), pog.Mass("m", "M", state="v", time_varying=reading),
          pog.Damper("b", "b"))
    g.chain("F", "m", "b")
    model = pog.derive(g)
    M = sp.Function("M")(pog.TIME)
    b, v = S("b", "v")
    assert same(model.L, [[M]])
    assert same(model.A, [[-b + extra * sp.diff(M, pog.TIME)]])
    assert model.is_time_varying
    pb = model.power_balance()
    assert pb.residual() == 0
    exchanged = {"state": M.diff(pog.TIME) * v**2 / 2, "momentum": -M.diff(pog.TIME) * v**2 / 2,
                 "energy": 0}[reading]
    assert sp.simplify(pb.exchanged - exchanged) == 0


def test_time_varying_gearbox_ratio():
    g = pog.Graph("gearbox")
    g.parameter("R_q", time_varying=True)
    g.add(pog.EffortSource("T", input="T_r"), pog.Inertia("J1", "J_1", state="w_1"),
          pog.Transformer("Rq", "R_q"), pog.Spring("Kt", "K_t", state="T_t"),
          pog.Inertia("J2", "J_2", state="w_2"))
    g.chain("T", "J1", "Rq", "Kt", "J2")
    m = pog.derive(g)
    Rq = sp.Function("R_q")(pog.TIME)
    assert same(m.A, [[0, -Rq, 0], [Rq, 0, -1], [0, 1, 0]])
    assert m.is_time_varying
    assert m.parameters["R_q"].time_varying


def test_composition_keeps_scoped_names():
    """Two copies of one motor joined by ports: names stay unique (em1.I_a, em2.I_a)."""
    def motor() -> pog.Graph:
        g = pog.Graph("motor")
        g.parameter("R_a", "0.5 Ohm")
        g.add(pog.EffortSource("V", input="V_a"), pog.Inductor("La", "L_a", state="I_a"),
              pog.Resistor("Ra", "R_a"), pog.Gyrator("Kt", "K_t"),
              pog.Inertia("J", "J_m", state="omega"), pog.Port("shaft"))
        g.chain("V", "La", "Kt", "J", "shaft")
        g.connect("La", "Ra")
        return g

    shaft = pog.Graph("coupling")
    shaft.add(pog.Port("a"), pog.Spring("K", "K_s", state="T_s"), pog.Port("b"))
    shaft.chain("a", "K")
    shaft.connect("b", "K")
    top = pog.Graph("pair")
    top.include(motor(), "em1")
    top.include(motor(), "em2")
    top.include(shaft, "cpl")
    top.join("em1.shaft", "cpl.a")
    top.join("em2.shaft", "cpl.b")
    m = pog.derive(top)
    names = [m.symbols[s] for s in m.states]
    assert names == ["em1.I_a", "em1.omega", "em2.I_a", "em2.omega", "cpl.T_s"]
    assert m.parameters["em1.R_a"].value == pytest.approx(0.5)
    assert "em2.K_t" in m.parameters
    # both motors push on the coupling spring: K⁻¹ Ṫ_s = ω1 + ω2 (both sections enter it)
    row = sp.Matrix(m.A)[4, :]
    w1, w2 = sp.Symbol("em1__omega"), sp.Symbol("em2__omega")
    assert sp.expand((row * m.x)[0] - (w1 + w2)) == 0


def test_generalized_eigenvalues_are_physical():
    """Two-inertia shaft with numbers: the slow mode is the rigid one, the fast one
    sqrt(K (n²/J1 + 1/J2))."""
    m = pog.derive(two_inertia_shaft())
    vals = {"J_1": 0.5, "J_2": 2.0, "n": 3.0, "K": 1e4, "d": 0.0, "b_2": 0.0}
    subs = {sp.Symbol(k): v for k, v in vals.items()}
    A = np.array(sp.Matrix(m.A).xreplace(subs), dtype=float)
    L = np.array(sp.Matrix(m.L).xreplace(subs), dtype=float)
    ev = scipy.linalg.eigvals(A, L)
    fast = np.sqrt(1e4 * (9 / 0.5 + 1 / 2.0))
    assert np.sort(np.abs(ev.imag))[-1] == pytest.approx(fast, rel=1e-9)
    assert np.min(np.abs(ev)) < 1e-9  # the rigid-body mode


def test_outputs_split_into_C_D_and_nonlinear():
    g = dc_motor()
    g.output("speed_rpm", "omega*30/pi")
    g.output("power", "K_t*I_a*omega")
    m = pog.derive(g, conjugate_outputs=False)
    assert m.outputs == ("speed_rpm", "power")
    assert same(m.C, [[0, 30 / sp.pi], [0, 0]])
    I_a, omega, K_t = S("I_a", "omega", "K_t")
    assert same(m.output_nonlinear, [0, K_t * I_a * omega])


def test_passivity_check_numeric_and_symbolic():
    g = dc_motor()
    m = pog.derive(g)
    assert m.check_passivity().passive is None          # symbolic parameters
    vals = {"L_a": 1e-3, "R_a": 0.5, "K_t": 0.1, "J_m": 0.01, "b_m": 1e-3}
    rep = m.check_passivity(vals)
    assert rep.passive is True
    bad = dict(vals, b_m=-1.0)
    assert m.check_passivity(bad).A_s_negative is False


def test_section_variables_carry_power():
    m = pog.derive(two_inertia_shaft())
    fwd, bwd = m.section_variables["J2->b2"]
    w2, b2 = S("omega_2", "b_2")
    assert sp.simplify(fwd[0] - w2) == 0 and sp.simplify(bwd[0] - b2 * w2) == 0
    assert sp.simplify(m.dissipation["b2"] - b2 * w2**2) == 0


def test_model_values_and_subs():
    g = dc_motor()
    g.parameter("L_a", "1.2 mH")
    m = pog.derive(g)
    assert m.parameters["L_a"].value == pytest.approx(1.2e-3)
    with pytest.raises(pog.ParameterError, match="R_a"):
        m.values()
    with pytest.raises(pog.ParameterError, match="did you mean"):
        m.values({"R_aa": 1.0})
    m2 = m.subs({"R_a": 2})
    assert sp.Matrix(m2.A)[0, 0] == -2


def test_derivation_scales_linearly_in_sections():
    """A chain of 300 stages derives (sparse); no dense N² work."""
    g = pog.Graph("chain")
    prev = None
    for i in range(300):
        g.add(pog.Inertia(f"J{i}", f"J_{i}", state=f"w_{i}"), pog.Damper(f"b{i}", f"b_{i}"))
        g.connect(f"J{i}", f"b{i}")
        if prev is not None:
            g.add(pog.Spring(f"K{i}", f"K_{i}", state=f"F_{i}"))
            g.chain(prev, f"K{i}", f"J{i}")
        prev = f"J{i}"
    m = pog.derive(g)
    assert m.n_states == 599
    assert len(m.A.todok()) == 300 + 4 * 299


@pytest.mark.parametrize("function,ok", [("-2*vv", False), ("-b*vv**3", False),
                                          ("b*sign(vv)", True), ("b*vv*abs(vv)", True),
                                          ("b*tanh(vv/0.01)", True), ("vv - 2*vv", False)])
def test_a_nonlinear_static_map_must_dissipate(function, ok):
    """v·f(v) ≥ 0, as for a linear static: ``f = -2 v`` pumps energy in and is refused at
    derivation, naming the node (it was accepted and the model was silently active)."""
    g = pog.Graph("nl")
    g.parameter("J", 1.0)
    g.parameter("b", 0.3)
    g.add(pog.Inertia("J1", "J", state="w"), pog.NonlinearStatic("f", function, input="vv"))
    g.connect("J1", "f")
    if ok:
        pog.derive(g)
        return
    with pytest.raises(pog.CoefficientError) as info:
        pog.derive(g)
    assert info.value.where == "f" and "gives power out" in str(info.value)


@pytest.mark.parametrize("function", ["b*sign(vv)*vv**2", "b*tanh(vv/0.01)",
                                      "9.81*b*sin(1.3*atan(vv*b/(1 + abs(vv))))",
                                      "exp(-vv**2)*vv + max(vv, 0) - Min(vv, 1)/3",
                                      "sqrt(vv**2 + 1) - 1 + Heaviside(vv)*pi*E",
                                      "(vv - 1)**(1/3)*b", "log(vv)", "1/(vv - 1000)", "R_q(t)*vv",
                                      "cosh(vv)*b**-2.5"])
def test_a_maps_value_in_doubles_is_sympys(function):
    """The hit's dissipation probe reads a map's value in doubles from its tree: the
    number sympy's evaluation gives (to rounding), an error or complex value where sympy
    has none that is real, and NotNumeric where the tree holds what doubles cannot read."""
    from pog.symbolic.numeric import NotNumeric, float_value

    v, b = sp.Symbol("vv"), sp.Symbol("b")
    f = pog.parse_expression(function, symbols={"vv": v, "b": b})
    for x in (-1e4, -3.0, -1e-3, 0.0, 1e-3, 2.0, 1e3):
        exact = f.xreplace({v: sp.Float(x), b: sp.Float(0.3)})
        exact = exact.xreplace({s: sp.Integer(1) for s in exact.free_symbols})
        try:
            want = complex(sp.N(exact))
        except (TypeError, ValueError, ZeroDivisionError):
            want = None
        try:
            got = complex(float_value(f, {v: x, b: 0.3}))
        except NotNumeric:
            assert f.atoms(sp.core.function.AppliedUndef)
            continue
        except (ValueError, ZeroDivisionError, OverflowError):
            got = None
        if want is None or got is None or not np.isfinite(want) or want.imag:
            # neither a real finite number: both skipped by the probe
            assert got is None or not np.isfinite(got) or got.imag or want is None
            continue
        assert got == pytest.approx(want, rel=1e-12, abs=1e-300)
