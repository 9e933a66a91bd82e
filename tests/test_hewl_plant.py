"""The joined HEWL plant: derivation, the rigid reductions, and the paper's reduced
planetary model inside it."""

import numpy as np
import pytest
import sympy as sp

import pog
from hewl.params import defaults
from hewl.plant import plant_graph, plant_model


@pytest.fixture(scope="module")
def elastic():
    return plant_model("elastic")


def numeric(model, M, t_values=None):
    vals = model.values(strict=False)
    out = sp.Matrix(M).xreplace(vals)
    if t_values:
        out = out.xreplace(t_values)
    return np.array(out.evalf(), dtype=float)


def test_full_graph_derives_with_every_subsystem():
    m = pog.derive(plant_graph())
    names = [m.symbols[s] for s in m.states]
    assert m.n_states == 26
    for s in ("em2.I_q", "em1.w_m", "st.V_s", "st.V_dc", "pg.w_c", "pg.F_ps", "tr.T_t", "tr.v"):
        assert s in names
    # and the service brake (on the wheels) and the gearbox/axle loss, driven by the control
    assert sorted(m.symbols[u] for u in m.inputs) == ["T_b", "T_gl", "T_ice", "st.I_pp",
                                                      "tr.F_l"]
    assert m.power_balance().residual() == 0


def test_elastic_variant_keeps_the_papers_reduced_planetary(elastic):
    names = [elastic.symbols[s] for s in elastic.states]
    assert names == ["em2.I_d", "em2.I_q", "em1.I_d", "em1.I_q", "st.V_s", "st.V_dc", "pg.w_c",
                     "pg.w_r", "tr.T_t", "tr.w_t", "tr.T_w", "tr.w_w", "tr.v"]
    # L1 of (w_c, w_r): notes §4 with r_c = 7.6 cm; the rotors are lumped into s and m, the
    # engine's crankshaft and flywheel (ice.J_e) into the carrier
    L1 = numeric(elastic, sp.Matrix(elastic.L)[6:8, 6:8])
    J_e = defaults()["ice.J_e"]
    assert np.allclose(L1, [[2.94037 + J_e, -2.09617], [-2.09617, 4.06510]], atol=5e-5)


def test_rigid_variant_reflects_the_shaft_through_the_gear_ratio():
    r = plant_model("rigid")
    assert r.n_states == 11          # 12 with Table I's linear tyre (its spring F_v)
    Rq = sp.Function("tr__R_q")(pog.TIME)
    J22 = sp.Matrix(r.L)[7, 7]
    assert sp.diff(J22, Rq) != 0            # J_t R_q(t)² enters the ring's inertia
    # the −T1ᵀ L Ṫ1 term: A depends on dR_q/dt
    assert any(e.has(sp.Derivative(Rq, pog.TIME)) for e in sp.Matrix(r.A))


@pytest.mark.parametrize("kind", ["elastic", "rigid"])
def test_reduced_plant_is_passive_with_the_gearbox_frozen(kind):
    r = plant_model(kind)
    frozen = {sp.Function(f"{n}")(pog.TIME): v for n, v in (
        ("tr__R_q", 1 / 1.984), ("tr__M_v", 14.4e3), ("em2__m_d", 0.0), ("em2__m_q", 0.1),
        ("em1__m_d", 0.0), ("em1__m_q", 0.1), ("st__g_L", 1.0), ("st__G_L", 0.01),
        ("tr__v_s", 1.0))}
    frozen.update({sp.Derivative(k, pog.TIME): 0 for k in list(frozen)})
    L = numeric(r, r.L, frozen)
    A = numeric(r, sp.Matrix(r.A).xreplace({s: 0 for s in r.states}), frozen)
    assert np.linalg.eigvalsh(L).min() > 0
    As = (A + A.T) / 2
    assert np.linalg.eigvalsh(As).max() <= 1e-9 * np.abs(As).max()


def test_defaults_cover_every_plant_parameter(elastic):
    d = defaults()
    for name, p in elastic.parameters.items():
        assert p.time_varying or name in d, name
