"""Transmission and vehicle (the paper's Figs. 4 and 5, as read in notes §2).

Ring ``(T_r, w_r)`` → gearbox ratio ``R_q(t)`` (a time-varying connection block; signed,
``−1/r_kb`` in reverse) → gearbox elasticity ``K_t ∥ d_t`` → transmission shaft ``J_t, b_t``
→ differential ``1/R_d`` → ``K_w ∥ d_w`` → wheels ``J_w, b_w`` → wheel radius ``R_r`` → tyre
elasticity ``K_v ∥ d_v`` → vehicle mass ``M_v(t)`` → load force ``F_l``. Spring states are
torques (N m) and the tyre force (N). The mass steps with the bucket's load; its state (the
speed) is kept continuous through a step (notes §3).

``tyre="slip"`` replaces Table I's linear tyre by a traction curve: the longitudinal force
of the four driven wheels is ``F = N μ(s)``, the normal load ``N = M_v g`` (the whole
machine with the bucket's load), the slip ``s = (R_r w_w − v)/v_s`` with
``v_s = max(|v|, |R_r w_w|, v_0)`` (the slip ratio; in slip speed below ``v_0``), and
Pacejka's curve ``μ(s) = D sin(C atan(B s))`` (peak ``D`` at ``s_p = tan(π/(2C))/B``).
It is a nonlinear static POG element between the wheels and the mass (``v · F ≥ 0``: it
only dissipates, the slip losses); ``v_s(t)`` is a modulation the control computes from
the states (:func:`drive_tyre`), as the inverters' ``m(t)``. The carcass compliance ``K_v``
is then left out (its 16 mm at 100 kN hardly matters against the slip).
"""

from __future__ import annotations

import math

import numpy as np

import pog

__all__ = ["transmission", "PARAMETERS", "TYRES", "SLIP_PARAMETERS", "drive_tyre",
           "tyre_force", "slip_ratio", "peak_slip"]

#: the tyre models of :func:`transmission`
TYRES = ("linear", "slip")
#: standard gravity (m/s²) for the tyres' normal load
GRAVITY = 9.81
#: the slip curve's parameters (``tyre="slip"``)
SLIP_PARAMETERS = {
    "mu_D": ("", "peak friction coefficient D of mu(s) = D sin(C atan(B s))"),
    "mu_B": ("", "stiffness factor B of the slip curve"),
    "mu_C": ("", "shape factor C of the slip curve"),
}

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


def transmission(name: str = "transmission", *, standalone: bool = False,
                 tyre: str = "linear") -> pog.Graph:
    """The driveline graph. States ``T_t, w_t, T_w, w_w, F_v, v`` (N m, rad/s, N m, rad/s,
    N, m/s; no ``F_v`` with ``tyre="slip"``, module docstring); input ``F_l`` (N, opposing
    forward motion). ``standalone=True`` drives the ring with a torque input ``T_r``;
    otherwise the ring is the port ``ring`` (power into the transmission)."""
    if tyre not in TYRES:
        raise pog.ModelError(f"unknown tyre model {tyre!r}", where="tyre",
                             hint="use " + " or ".join(TYRES))
    g = pog.Graph(name, description="gearbox, shafts, differential, wheels and vehicle (Fig. 5)")
    for pname, (unit, text) in PARAMETERS.items():
        if tyre == "slip" and pname in ("K_v", "d_v"):
            continue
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
          pog.Mass("Mv", "M_v", state="v", description="vehicle mass"),
          pog.EffortSource("load", input="F_l", description="load force"))
    dampers = [("Rq", "dt", "Jt"), ("Rd", "dw", "Jw")]
    if tyre == "linear":
        g.add(pog.Spring("Kv", "K_v", state="F_v", description="tyre elasticity"),
              pog.Damper("dv", "d_v", description="tyre damping"))
        g.chain("Rq", "Kt", "Jt", "Rd", "Kw", "Jw", "Rr", "Kv", "Mv", "load")
        dampers.append(("Rr", "dv", "Mv"))
    else:
        for pname, (unit, text) in SLIP_PARAMETERS.items():
            g.parameter(pname, None, unit=unit or None, description=text)
        g.parameter("v_s", time_varying=True, description="slip reference speed "
                                                          "max(|v|, |R_r w_w|, v_0)")
        g.add(pog.NonlinearStatic("tyre", f"M_v*{GRAVITY!r}*mu_D*sin(mu_C*atan(mu_B*s/v_s))",
                                  input="s", description="tyre slip: F = M_v g mu(s)"))
        g.chain("Rq", "Kt", "Jt", "Rd", "Kw", "Jw", "Rr", "tyre", "Mv", "load")
    for conn, damper, body in dampers:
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


def drive_tyre(loop, values, prefix: str = "tr.") -> None:
    """The slip curve's modulation ``v_s = max(|v|, |R_r w_w|, v_0)`` (m/s) from the
    states, when the loop's plant has the slip tyre (``tr.v_s``); nothing otherwise."""
    from pog.blocks import Constant, Expression

    if f"{prefix}v_s" not in loop.plant.parameters:
        return
    loop.add(Constant("tyre_v0", values["tyre.v_0"]),
             Expression("tyre_v_s", {"v": f"{prefix}v", "w": f"{prefix}w_w",
                                     "v0": "tyre_v0"},
                        f"max(max(abs(v), abs({prefix}R_r*w)), v0)"))
    loop.drive(f"{prefix}v_s", "tyre_v_s")


def slip_ratio(values, w_w, v) -> np.ndarray:
    """``s = (R_r w_w − v)/max(|v|, |R_r w_w|, v_0)`` over a run's samples."""
    u = values["tr.R_r"] * np.asarray(w_w, dtype=float)
    v = np.asarray(v, dtype=float)
    return (u - v) / np.maximum(np.maximum(np.abs(u), np.abs(v)), values["tyre.v_0"])


def tyre_force(values, w_w, v, M_v, *, slip: bool = True, F_v=None) -> np.ndarray:
    """The tyres' longitudinal force (N) over a run: ``M_v g μ(s)`` (``slip``), or Table
    I's ``F_v + d_v (R_r w_w − v)`` from the spring's state ``F_v``."""
    if not slip:
        return np.asarray(F_v) + values["tr.d_v"] * (values["tr.R_r"] * np.asarray(w_w) -
                                                     np.asarray(v))
    s = slip_ratio(values, w_w, v)
    D, B, C = values["tr.mu_D"], values["tr.mu_B"], values["tr.mu_C"]
    return np.asarray(M_v) * GRAVITY * D * np.sin(C * np.arctan(B * s))


def peak_slip(values) -> float:
    """The slip of the curve's peak, ``tan(π/(2C))/B``: beyond it the wheels spin."""
    return math.tan(math.pi / (2 * values["tr.mu_C"])) / values["tr.mu_B"]
