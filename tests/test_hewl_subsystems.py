"""The HEWL subsystems as graphs: the paper's equations, derived."""

import sympy as sp

import pog
from hewl.pmsm import pmsm
from hewl.storage import storage
from hewl.transmission import transmission


def same(M, expected):
    return sp.simplify(sp.Matrix(M) - sp.Matrix(expected)).is_zero_matrix


def test_pmsm_is_the_papers_dq_model():
    m = pog.derive(pmsm())
    p, L_se, R_s, K_q, J_M, b_M, w_m, I_q = sp.symbols("p L_se R_s K_q J_M b_M w_m I_q")
    R_sq, b_c, b_Mq, w_eps = sp.symbols("R_sq b_c b_Mq w_eps")
    assert [s.name for s in m.states] == ["I_d", "I_q", "w_m"]
    assert same(m.L, sp.diag(p * L_se, p * L_se, J_M))
    assert same(m.A, [[-p * R_s, p**2 * w_m * L_se, 0],
                      [-p**2 * w_m * L_se, -p * R_s, -K_q],
                      [0, K_q, -b_M]])
    assert same(m.B, sp.diag(1, 1, -1))
    assert same(m.nonlinear, [0, -R_sq * sp.sign(I_q) * I_q**2,
                              -b_c * sp.tanh(w_m / w_eps) - b_Mq * sp.sign(w_m) * w_m**2])
    assert m.power_balance().residual() == 0


def test_pmsm_inverter_is_lossless():
    """With the inverter ports, the bus current is m_d I_d + m_q I_q and V_d = m_d V_dc."""
    top = pog.Graph("drive")
    top.include(pmsm(standalone=False), "em")
    top.add(pog.EffortSource("bus", input="V_dc"), pog.EffortSource("load", input="T_e"))
    top.add(pog.Port("b"), pog.Port("l"))
    top.connect("bus", "b")
    top.connect("l", "load")
    top.join("b", "em.dc")
    top.join("em.shaft", "l")
    m = pog.derive(top)
    md, mq = sp.Function("em__m_d")(pog.TIME), sp.Function("em__m_q")(pog.TIME)
    Id, Iq, Vdc = sp.symbols("em__I_d em__I_q V_dc")
    assert same(sp.Matrix(m.B)[:2, 0], [md, mq])
    y_bus = (sp.Matrix(m.C)[0, :] * m.x)[0]
    assert sp.expand(y_bus - (md * Id + mq * Iq)) == 0
    assert m.power_balance().residual() == 0


def test_storage_is_eq_1_with_a_lossless_converter():
    m = pog.derive(storage(standalone=True))
    g = sp.Function("g_L")(pog.TIME)
    C_s, C_dc = sp.symbols("C_s C_dc")
    assert [s.name for s in m.states] == ["V_s", "V_dc"]
    assert same(m.L, sp.diag(C_s, C_dc))
    # C_s V̇_s = −g V_dc (= −Î_L);  C_dc V̇_dc = g V_s − I_pp − I_em2 − I_em1 (= I_L − loads)
    assert same(m.A, [[0, -g], [g, 0]])
    assert same(m.B, [[0, 0, 0], [-1, -1, -1]])
    assert m.power_balance().skew_work == 0


def test_transmission_chain_by_hand():
    m = pog.derive(transmission(standalone=True))
    Rq = sp.Function("R_q")(pog.TIME)
    K_t, d_t, J_t, b_t, R_d, K_w, d_w, J_w, b_w, R_r, K_v, d_v, J_r = sp.symbols(
        "K_t d_t J_t b_t R_d K_w d_w J_w b_w R_r K_v d_v J_r")
    by_name = {s.name: s for s in m.states}
    T_t, w_t, T_w, w_w, F_v, v, w_r = (by_name[n] for n in ("T_t", "w_t", "T_w", "w_w", "F_v",
                                                             "v", "w_r"))
    Mv = sp.Function("M_v")(pog.TIME)
    coef = {T_t: 1 / K_t, w_t: J_t, T_w: 1 / K_w, w_w: J_w, F_v: 1 / K_v, v: Mv, w_r: J_r}
    assert same(m.L, sp.diag(*[coef[s] for s in m.states]))
    rhs = sp.Matrix(m.A) * m.x + sp.Matrix(m.B) * m.u
    F_l, T_r = sp.symbols("F_l T_r")
    tq_t = T_t + d_t * (Rq * w_r - w_t)          # gearbox spring ∥ damper
    tq_w = T_w + d_w * (w_t / R_d - w_w)          # differential spring ∥ damper
    f_v = F_v + d_v * (R_r * w_w - v)             # tyre spring ∥ damper
    row = {T_t: Rq * w_r - w_t, w_t: tq_t - b_t * w_t - tq_w / R_d, T_w: w_t / R_d - w_w,
           w_w: tq_w - b_w * w_w - R_r * f_v, F_v: R_r * w_w - v, v: f_v - F_l,
           w_r: T_r - Rq * tq_t}
    expected = sp.Matrix([row[s] for s in m.states])
    assert sp.simplify(rhs - expected).is_zero_matrix
    pb = m.power_balance()
    assert pb.residual() == 0
