"""Canned, hand-checkable graphs shared by the tests (built with the public API only)."""

from __future__ import annotations

import sympy as sp

import pog


def dc_motor() -> pog.Graph:
    """Armature ``L_a, R_a``, torque constant ``K_t`` (a gyrator), rotor ``J_m`` with friction
    ``b_m``, a load torque ``T_l`` taken out of the shaft."""
    g = pog.Graph("dc_motor")
    g.add(pog.EffortSource("V", input="V_a"),
          pog.Inductor("La", "L_a", state="I_a"),
          pog.Resistor("Ra", "R_a"),
          pog.Gyrator("Kt", "K_t"),
          pog.Inertia("J", "J_m", state="omega"),
          pog.Damper("b", "b_m"),
          pog.EffortSource("load", input="T_l"))
    g.chain("V", "La", "Kt", "J", "load")
    g.connect("La", "Ra")
    g.connect("J", "b")
    return g


def rlc() -> pog.Graph:
    """Series RLC driven by a voltage source; states: inductor current, capacitor voltage."""
    g = pog.Graph("rlc")
    g.add(pog.EffortSource("Vs", input="V_s"),
          pog.Inductor("L", "L", state="I"),
          pog.Resistor("R", "R"),
          pog.Capacitor("C", "C", state="V_C"))
    g.chain("Vs", "L", "C")
    g.connect("L", "R")
    return g


def two_inertia_shaft() -> pog.Graph:
    """Motor inertia ``J_1`` → gear ratio ``n`` → shaft spring ``K`` with damper ``d`` in parallel
    → load inertia ``J_2`` with friction ``b_2``."""
    g = pog.Graph("two_inertia_shaft")
    g.add(pog.EffortSource("T", input="T_in"),
          pog.Inertia("J1", "J_1", state="omega_1"),
          pog.Transformer("n", "n"),
          pog.Spring("K", "K", state="T_K"),
          pog.Damper("d", "d"),
          pog.Inertia("J2", "J_2", state="omega_2"),
          pog.Damper("b2", "b_2"))
    g.chain("T", "J1", "n", "K", "J2", "b2")
    g.connect("n", "d")
    g.connect("d", "J2")
    return g


def quarter_car() -> pog.Graph:
    """Road velocity (a flow source) → tyre spring → unsprung mass → suspension spring with
    damper in parallel → sprung mass."""
    g = pog.Graph("quarter_car")
    g.add(pog.FlowSource("road", input="v_r"),
          pog.Spring("Kt", "k_t", state="F_t"),
          pog.Mass("mu", "m_u", state="v_u"),
          pog.Spring("Ks", "k_s", state="F_s"),
          pog.Damper("cs", "c_s"),
          pog.Mass("ms", "m_s", state="v_s"))
    g.chain("road", "Kt", "mu", "Ks", "ms")
    g.connect("mu", "cs")
    g.connect("cs", "ms")
    return g


BODIES = ("c", "p", "s", "r", "a", "m")
MESHES = ("ps", "pr", "ra", "am")


def planetary_R() -> sp.Matrix:
    """The radius matrix of the paper's planetary gear set, as printed (with ``r_c``)."""
    rc, rp, rs, rr1, rr2, ra1, ra2, rm = sp.symbols("r_c r_p r_s r_r1 r_r2 r_a1 r_a2 r_m")
    return sp.Matrix([[rc, -rp, -rs, 0, 0, 0],
                      [rc, rp, 0, -rr1, 0, 0],
                      [0, 0, 0, -rr2, -ra1, 0],
                      [0, 0, 0, 0, -ra2, -rm]])


def planetary_elastic() -> pog.Graph:
    """The paper's eq. (2): inertias ``J`` with bearing friction ``B_J``, the radius matrix
    ``R`` as a matrix connection block, mesh springs ``K`` with mesh damping ``B_K`` in
    parallel, input torques ``T``."""
    g = pog.Graph("planetary_elastic")
    g.add(pog.EffortSource("T", input=[f"T_{b}" for b in BODIES]),
          pog.Inertia("J", sp.diag(*[sp.Symbol(f"J_{b}") for b in BODIES]),
                      state=[f"omega_{b}" for b in BODIES]),
          pog.Damper("B_J", sp.diag(*[sp.Symbol(f"b_{b}") for b in BODIES])),
          pog.Transformer("R", planetary_R()),
          pog.Spring("K", sp.diag(*[sp.Symbol(f"K_{k}") for k in MESHES]),
                     state=[f"F_{k}" for k in MESHES]),
          pog.Damper("B_K", sp.diag(*[sp.Symbol(f"b_{k}") for k in MESHES])))
    g.chain("T", "J", "R", "K")
    g.connect("J", "B_J")
    g.connect("R", "B_K")
    return g


def rc_graph(R=2.0, C=0.5) -> pog.Graph:
    """A capacitor ``C`` (state ``v``) discharging through a resistor ``R``."""
    g = pog.Graph("rc")
    g.parameter("C", C)
    g.parameter("R", R)
    g.add(pog.Capacitor("c", "C", state="v"), pog.Resistor("r", "1/R"))
    g.connect("c", "r")
    return g


def rotor_graph(J=0.5, b=2.0) -> pog.Graph:
    """First-order rotor ``J ω' = −b ω + T``: inertia ``J`` (state ``w``), friction ``b``,
    driven by the torque ``T_in``."""
    g = pog.Graph("rotor")
    g.parameter("J", J)
    g.parameter("b", b)
    g.add(pog.EffortSource("T", input="T_in"), pog.Inertia("Jr", "J", state="w"),
          pog.Damper("d", "b"))
    g.connect("T", "Jr")
    g.connect("Jr", "d")
    return g


def msd_graph(M=2.0, K=50.0, b=0.3) -> pog.Graph:
    """Mass ``M`` (state ``v``) on a spring ``K`` (state ``F_k``) and a damper ``b``, driven
    by the force ``F_in``."""
    g = pog.Graph("msd")
    g.parameter("M", M)
    g.parameter("K", K)
    g.parameter("b", b)
    g.add(pog.EffortSource("F", input="F_in"), pog.Mass("m", "M", state="v"),
          pog.Spring("k", "K", state="F_k"), pog.Damper("d", "b"))
    g.connect("F", "m")
    g.connect("m", "k")
    g.connect("m", "d")
    return g


def chain_graph(N: int, K: float = 1e5) -> pog.Graph:
    """N inertias with dampers to ground, joined by N − 1 springs ``K``, torque on the first."""
    g = pog.Graph(f"chain{N}")
    g.parameter("J", 0.01)
    g.parameter("K", K)
    g.parameter("b", 0.1)
    g.add(pog.EffortSource("T", input="T_in"))
    prev = "T"
    for i in range(N):
        g.add(pog.Inertia(f"J{i}", "J", state=f"w{i}"), pog.Damper(f"b{i}", "b"))
        g.connect(prev, f"J{i}")
        g.connect(f"J{i}", f"b{i}")
        if i < N - 1:
            g.add(pog.Spring(f"K{i}", "K", state=f"F{i}"))
            g.connect(f"J{i}", f"K{i}")
            prev = f"K{i}"
    return g
