"""Transmission and vehicle (the paper's Figs. 4 and 5, as read in notes §2).

Ring ``(T_r, w_r)`` → gearbox ratio ``R_q(t)`` (a time-varying connection block; signed,
``−1/r_kb`` in reverse) → gearbox elasticity ``K_t ∥ d_t`` → transmission shaft ``J_t, b_t``
→ differential ``1/R_d`` → ``K_w ∥ d_w`` → wheels ``J_w, b_w`` → wheel radius ``R_r`` → tyre
elasticity ``K_v ∥ d_v`` → vehicle mass ``M_v(t)`` → load force ``F_l``. Spring states are
torques (N m) and the tyre force (N). The mass steps with the bucket's load; its state (the
speed) is kept continuous through a step (notes §3).
"""

from __future__ import annotations

import pog

__all__ = ["transmission", "PARAMETERS"]

PARAMETERS = {
    "K_t": ("N m/rad", "gearbox stiffness"),
    "d_t": ("N m s/rad", "gearbox damping"),
    "J_t": ("kg m^2", "transmission shaft inertia"),
    "b_t": ("N m s/rad", "transmission shaft friction"),
    "R_d": ("", "differential ratio"),
    "K_w": ("N m/rad", "differential stiffness"),
    "d_w": ("N m s/rad", "differential damping"),
    "J_w": ("kg m^2", "equivalent inertia of the four wheels"),
    "b_w": ("N m s/rad", "wheel friction"),
    "R_r": ("m", "wheel radius"),
    "K_v": ("N/m", "tyre stiffness"),
    "d_v": ("N s/m", "tyre damping"),
}


def transmission(name: str = "transmission", *, standalone: bool = False) -> pog.Graph:
    """The driveline graph. States ``T_t, w_t, T_w, w_w, F_v, v`` (N m, rad/s, N m, rad/s,
    N, m/s); input ``F_l`` (N, opposing forward motion). ``standalone=True`` drives the
    ring with a torque input ``T_r``; otherwise the ring is the port ``ring`` (power into the
    transmission)."""
    g = pog.Graph(name, description="gearbox, shafts, differential, wheels and vehicle (Fig. 5)")
    for pname, (unit, text) in PARAMETERS.items():
        g.parameter(pname, None, unit=unit or None, description=text)
    g.parameter("R_q", time_varying=True, description="gearbox ratio 1/r (signed)")
    g.parameter("M_v", time_varying=True, description="vehicle mass")
    g.add(pog.Transformer("Rq", "R_q", description="gearbox"),
          pog.Spring("Kt", "K_t", state="T_t", description="gearbox elasticity"),
          pog.Damper("dt", "d_t", description="gearbox damping"),
          pog.Inertia("Jt", "J_t", state="w_t", description="transmission shaft"),
          pog.Damper("bt", "b_t", description="shaft friction"),
          pog.Transformer("Rd", "1/R_d", description="differential"),
          pog.Spring("Kw", "K_w", state="T_w", description="differential elasticity"),
          pog.Damper("dw", "d_w", description="differential damping"),
          pog.Inertia("Jw", "J_w", state="w_w", description="wheels"),
          pog.Damper("bw", "b_w", description="wheel friction"),
          pog.Transformer("Rr", "R_r", description="wheel radius"),
          pog.Spring("Kv", "K_v", state="F_v", description="tyre elasticity"),
          pog.Damper("dv", "d_v", description="tyre damping"),
          pog.Mass("Mv", "M_v", state="v", description="vehicle mass"),
          pog.EffortSource("load", input="F_l", description="load force"))
    g.chain("Rq", "Kt", "Jt", "Rd", "Kw", "Jw", "Rr", "Kv", "Mv", "load")
    for conn, damper, body in (("Rq", "dt", "Jt"), ("Rd", "dw", "Jw"), ("Rr", "dv", "Mv")):
        g.connect(conn, damper)
        g.connect(damper, body)
    g.connect("Jt", "bt")
    g.connect("Jw", "bw")
    if standalone:
        g.parameter("J_r", None, unit="kg m^2", description="ring gear inertia")
        g.add(pog.EffortSource("ring", input="T_r", description="ring torque"),
              pog.Inertia("Jr", "J_r", state="w_r", description="ring gear"))
        g.chain("ring", "Jr", "Rq")
    else:
        g.add(pog.Port("ring", description="ring gear of the planetary set"))
        g.connect("ring", "Rq")
    return g
