"""PMSM (EM1, EM2) as a power-oriented graph: the d-q model of the paper's Sec. II-A.

In the rotating d-q frame, with ``p`` pole pairs and per-pole-pair ``L_se``, ``R_s``::

    p L_se İ_d = −p R_s I_d + p² w_m L_se I_q                      + V_d
    p L_se İ_q = −p² w_m L_se I_d − p R_s I_q − K_q w_m            + V̄_q
    J_M ẇ_m    =                   K_q I_q   − b_M w_m             − Γ̄_e

with ``V̄_q = V_q − R_sq sgn(I_q) I_q²`` and ``Γ̄_e = T_e + b_c sgn(w_m) + b_Mq sgn(w_m) w_m²``
(notes §1: the printed ``sgn(ωI_q)`` is damaged), and ``sgn(w_m)`` of the Coulomb term
taken as ``tanh(w_m/w_eps)`` (a machine at rest would otherwise stall any step-size
control; with ``w_eps`` = 0.01 rad/s and ``b_c`` = 0.83 µN m the difference is far below
every other torque). The blocks: two inductors ``p L_se``, the
state-modulated gyrator ``p² w_m L_se`` between them, the torque-constant gyrator ``K_q``
to the rotor inertia, the resistances, the nonlinear losses as explicit static maps.

Standalone, the voltages ``V_d``, ``V_q`` and the load ``T_e`` are sources. Inside the HEWL
the machine has two ports instead: ``dc`` (the inverter: modulated transformers of gains
``m_d(t)``, ``m_q(t)`` from the DC-bus voltage, so that ``V_d = m_d V_dc`` and the bus
current is ``m_d I_d + m_q I_q``: the inverter's lossless power balance) and ``shaft`` (the
rotor, joined to its gear through a stiff shaft that a rigid reduction removes, lumping
``J_M`` into the gear's inertia as Table I does).
"""

from __future__ import annotations

import pog

__all__ = ["pmsm", "PARAMETERS"]

#: parameter → (unit, description); values in hewl.params
PARAMETERS = {
    "p": ("", "pole pairs"),
    "L_se": ("H", "per-pole-pair stator inductance L_s + M_s0/2"),
    "R_s": ("Ohm", "per-pole-pair stator resistance"),
    "K_q": ("N m/A", "torque constant"),
    "J_M": ("kg m^2", "rotor inertia"),
    "b_M": ("N m s/rad", "rotor viscous friction"),
    "R_sq": ("V/A^2", "quadratic Joule-loss term"),
    "b_c": ("N m", "rotor Coulomb friction"),
    "b_Mq": ("N m s^2/rad^2", "air-friction term"),
    "w_eps": ("rad/s", "speed below which the Coulomb friction is taken linear"),
}


def pmsm(name: str = "pmsm", *, standalone: bool = True) -> pog.Graph:
    """The PMSM graph. States ``I_d``, ``I_q`` (A), ``w_m`` (rad/s).

    ``standalone=True``: inputs ``V_d``, ``V_q`` (V) and the load torque ``T_e`` (N m).
    ``standalone=False``: ports ``dc`` (power from the DC bus into the machine, through the
    inverter's modulation gains ``m_d(t)``, ``m_q(t)``) and ``shaft`` (power out of the rotor).
    """
    g = pog.Graph(name, description="PMSM d-q model (paper Sec. II-A)")
    for pname, (unit, text) in PARAMETERS.items():
        g.parameter(pname, None, unit=unit or None, description=text)
    g.add(pog.Inductor("Ld", "p*L_se", state="I_d", description="d-axis stator inductance"),
          pog.Inductor("Lq", "p*L_se", state="I_q", description="q-axis stator inductance"),
          pog.Resistor("Rd", "p*R_s", description="d-axis stator resistance"),
          pog.Resistor("Rq", "p*R_s", description="q-axis stator resistance"),
          pog.QuadraticDrag("Rsq", "R_sq", description="Joule losses R_sq sgn(I_q) I_q^2"),
          pog.Gyrator("Gdq", "p**2*w_m*L_se", description="speed-modulated d-q coupling"),
          pog.Gyrator("Kq", "K_q", description="torque constant"),
          pog.Inertia("J", "J_M", state="w_m", description="rotor inertia"),
          pog.Damper("bM", "b_M", description="rotor viscous friction"),
          pog.CoulombFriction("bc", "b_c", smoothing="w_eps",
                              description="rotor Coulomb friction b_c tanh(w/w_eps)"),
          pog.QuadraticDrag("bMq", "b_Mq", description="air friction b_Mq sgn(w) w^2"))
    g.connect("Ld", "Rd")
    g.connect("Lq", "Rq")
    g.connect("Lq", "Rsq")
    g.chain("Lq", "Gdq", "Ld")
    g.chain("Lq", "Kq", "J")
    for loss in ("bM", "bc", "bMq"):
        g.connect("J", loss)
    if standalone:
        g.add(pog.EffortSource("Vd", input="V_d", description="d-axis voltage"),
              pog.EffortSource("Vq", input="V_q", description="q-axis voltage"),
              pog.EffortSource("Te", input="T_e", description="load torque"))
        g.connect("Vd", "Ld")
        g.connect("Vq", "Lq")
        g.connect("J", "Te")
    else:
        g.parameter("m_d", time_varying=True, description="inverter d-axis modulation V_d/V_dc")
        g.parameter("m_q", time_varying=True, description="inverter q-axis modulation V_q/V_dc")
        g.add(pog.Port("dc", description="DC side of the inverter"),
              pog.Transformer("inv", 1, description="inverter DC node"),
              pog.Transformer("Md", "m_d", description="d-axis modulation"),
              pog.Transformer("Mq", "m_q", description="q-axis modulation"),
              pog.Port("shaft", description="rotor shaft"))
        g.chain("dc", "inv", "Md", "Ld")
        g.chain("inv", "Mq", "Lq")
        g.connect("J", "shaft")
    return g
