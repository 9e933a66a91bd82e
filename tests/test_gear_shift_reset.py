"""A gear shift in a rigid driveline: a scheduled event whose state reset conserves the
generalized momentum (notes §2, reduction issue), with the energy it dissipates reported."""

import numpy as np
import pytest
import sympy as sp

import pog
from pog.reduce import switch_reset


def test_scheduled_shift_with_momentum_conserving_reset():
    g = pog.Graph("shift")
    for k, v in {"J_1": 0.5, "J_2": 2.0, "K": 1e6, "b_1": 0.01, "b_2": 0.02}.items():
        g.parameter(k, v)
    g.parameter("r", time_varying=True)
    g.add(pog.EffortSource("T", input="u"), pog.Inertia("J1", "J_1", state="w_1"),
          pog.Damper("b1", "b_1"), pog.Transformer("R", "r"),
          pog.Spring("K", "K", state="F"), pog.Inertia("J2", "J_2", state="w_2"),
          pog.Damper("b2", "b_2"))
    g.chain("T", "J1", "R", "K", "J2", "b2")
    g.connect("J1", "b1")
    rigid = pog.reduce_rigid(pog.derive(g), ["K"], keep=["w_1"])
    r_sym = rigid.parameters["r"].symbol
    r1, r2, ts = 2.0, 1.0, 1.0

    def ratio(t):
        return r1 if t < ts else r2

    ratio.derivative = lambda t: 0.0         # piecewise constant: Ṫ1 = 0 between shifts
    parent_L = np.array(sp.Matrix(rigid.parent.L).xreplace(rigid.parent.values()), dtype=float)

    def T1(r):
        return np.array(sp.Matrix(rigid.T1).xreplace({r_sym: r}), dtype=float)

    losses = []

    def reset(t, x):
        x1, dE = switch_reset(T1(r1), T1(r2), parent_L, [x["w_1"]])
        losses.append(dE)
        return {"w_1": float(x1[0])}

    res = pog.simulate(rigid, (0.0, 2.0), {"w_1": 0.0}, inputs={"u": 1.0},
                       params={"r": ratio}, events=[pog.Scheduled("shift", [ts], reset)],
                       method="Radau", rtol=1e-10, atol=1e-12)
    i = np.searchsorted(res.t, ts)
    before, after = res["w_1"][i - 1], res["w_1"][i + 1]
    assert res.t[i - 1] == pytest.approx(ts) and res.t[i + 1] == pytest.approx(ts, abs=1e-6)
    # generalized momentum T1⁺ᵀ L x is continuous: (J1 + J2 r2²) w⁺ = (J1 + J2 r1 r2) w⁻
    J1, J2 = 0.5, 2.0
    assert after * (J1 + J2 * r2**2) == pytest.approx(before * (J1 + J2 * r1 * r2), rel=1e-8)
    # the shift dissipates ½ (J1 + J2 r1²) w⁻² − ½ (J1 + J2 r2²) w⁺², and says so
    expected = 0.5 * (J1 + J2 * r1**2) * before**2 - 0.5 * (J1 + J2 * r2**2) * after**2
    assert losses[0] == pytest.approx(expected, rel=1e-6) and losses[0] > 0
