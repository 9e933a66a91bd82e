"""The ICE speed set point capped by what the DC bus can absorb: one law for rule (7)
(:func:`hewl.control.closed_loop`) and the ECMS (:mod:`hewl.ecms`).

On the minimum-consumption path, eq. (6), the engine's power goes to EM2, which reacts
its torque (eq. (5)) and makes electric power on the bus. The bus can use, at most,

    P_g,cap = K_q,1 I_q,1 w_em1 + V_dc I_pp + V_dc,m I_L,max                   (W)

EM1's power from the bus (``K_q,1 I_q,1 w_em1``, negative while it regenerates), the
pumps' (``V_dc I_pp``) and the most the DC/DC converter passes to the store,
``V_dc,m I_L,max = min(lim.P_dcdc, min(lim.I_dcdc, lim.I_s) V_s)``
(:func:`hewl.control.add_dcdc_control`; at a low store voltage the current limit binds:
400 A at 400 V is 160 kW, less than the 181 kW of ``Q_max``). Only plant states and
signals with no feedthrough from the set point enter it, so the cap closes no loop of
blocks. ``P_g,cap`` passes through a first-order measurement filter of
:data:`DECISION_TAU` and becomes a speed on the path, ``w_cap = P_g⁻¹(P_g,cap)`` (rad/s):
``P_g(w)`` is the electric power EM2 makes reacting the path's torque at rest,
``T_s = −r_s T_c/(2 r_c)`` at ``w_s = 2 r_c w_c/r_s``, less its losses from its d-q graph
(:func:`path_power`), increasing along the path, inverted on :data:`CAP_POINTS` points
(the ends held: below the path's zero-torque end ``Q_full`` the cap is ``Q_full``'s
speed, above ``P_g(Q_max)`` it is ``Q_max``'s, that is no cap). The energy management's
speed ``w_want`` is then capped, ``w_set = min(w_want, w_cap)``; the torque follows the
path at the (rate-limited) speed, so the whole set point moves down the path.

With the vehicle moving, the ring takes part of the engine's power mechanically and EM2
makes less than ``P_g(w)``: the cap is on the safe side there.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from pog.blocks import ClosedLoop, Expression, FirstOrderLag

from .strategy import Strategy

__all__ = ["path_power", "add_speed_cap", "cap_power_blocks", "cap_speed_blocks",
           "em2_bus_power", "RULE7_SHARE", "cap_at_rest", "capped_speed", "ramps",
           "CAP_POINTS", "DECISION_TAU", "PATH_POINTS"]

#: points of the path's electric power P_g(w) the speed cap interpolates
CAP_POINTS = 11
#: points of the path on which P_g(w) is evaluated (the ECMS's candidates)
PATH_POINTS = 41
#: time constant of the measurement filter of the cap's power (s): a 10 Hz decision
DECISION_TAU = 0.1
#: the signals whose product scales rule (7)'s share of the converter's power: the bus
#: budget's ``lim.bus_share`` times the energy management's ``lim.margin``
#: (:func:`hewl.control.closed_loop`)
RULE7_SHARE = ("lim_bus_share", "lim_margin")


def ramps(var: str, xs: np.ndarray, ys: np.ndarray) -> str:
    """The piecewise-linear function through ``(xs, ys)`` (``xs`` increasing; the end values
    held outside) as a formula in ``var`` of clipped ramps,
    ``y_0 + Σ_k (y_k+1 − y_k) clip((var − x_k)/(x_k+1 − x_k), 0, 1)`` with
    ``clip(x, 0, 1) = (1 + |x| − |x − 1|)/2``: absolute values only, no nested min/max or
    conditions, so that deriving its Jacobian stays cheap (sympy's nested ``Min``/``Max``
    compare their arguments pairwise on every rebuild)."""
    xs = [float(x) for x in xs]
    ys = [float(y) for y in ys]
    terms = [f"{ys[0]!r}"]
    for k in range(len(xs) - 1):
        dy = ys[k + 1] - ys[k]
        if dy != 0.0:
            x = f"({var} - {xs[k]!r})/{xs[k + 1] - xs[k]!r}"
            terms.append(f"{dy / 2!r}*(1 + abs({x}) - abs({x} - 1))")
    return " + ".join(terms)


def path_power(values: Mapping[str, float], strategy: Strategy, n: int = PATH_POINTS
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(w, T, P_g)``: ``n`` speeds (rad/s) of the minimum-consumption path from ``Q_full``
    to ``Q_max``, the path's torque there (N m, ≥ 0) and the electric power EM2 makes
    reacting it at rest (W; module docstring), EM2 that of the loss model when
    ``loss_model`` is on, as in the plant."""
    w = np.linspace(strategy.Q_full.w, strategy.Q_max.w, int(n))
    T = np.maximum(np.asarray(strategy.engine.path_torque(w), dtype=float), 0.0)
    return w, T, -em2_bus_power(values, w, T)


def _cap_table(w: np.ndarray, P_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints ``(P, w)`` of ``w_cap(P)``, the inverse of ``P_g(w)`` on
    :data:`CAP_POINTS` points of its increasing part."""
    order = np.argsort(P_g)
    P, ws = np.asarray(P_g)[order], np.asarray(w)[order]
    keep = np.r_[True, np.diff(P) > 0]
    pick = np.linspace(0, int(np.sum(keep)) - 1, CAP_POINTS).round().astype(int)
    return P[keep][pick], ws[keep][pick]


def cap_power_blocks(share: tuple[str, ...] = ()) -> list:
    """The blocks of the power the bus can absorb (module docstring): ``P_g_cap`` (W) and
    its filtered ``P_g_cap_m``; ``share`` names signals whose product ``k`` scales the
    converter's part, ``k V_dc,m I_L,max`` (none: ``k = 1``)."""
    ins = {"V": "st.V_dc", "I": "em1.I_q", "w": "w_em1", "p": "I_pp", "m": "I_L_max",
           "Vm": "V_dc_m"}
    k = ""
    for i, name in enumerate(share):
        ins[f"k{i}"] = name
        k += f"k{i}*"
    return [Expression("P_g_cap", ins, f"em1.K_q*I*w + V*p + {k}Vm*m"),
            FirstOrderLag("P_g_cap_m", "P_g_cap", tau=DECISION_TAU)]


def cap_speed_blocks(w: np.ndarray, P_g: np.ndarray, wanted: str, out: str) -> list:
    """The blocks of the cap as a speed on the path ``(w, P_g)`` of :func:`path_power`:
    ``w_cap = P_g⁻¹(P_g_cap_m)`` (rad/s) and the capped set point
    ``out = min(wanted, w_cap)`` (rad/s) of the energy management's speed ``wanted``."""
    P, ws = _cap_table(w, P_g)
    return [Expression("w_cap", {"P": "P_g_cap_m"}, ramps("P", P, ws)),
            Expression(out, {"a": wanted, "b": "w_cap"}, "(a + b - abs(a - b))/2")]


def add_speed_cap(loop: ClosedLoop, w: np.ndarray, P_g: np.ndarray, wanted: str,
                  out: str, share: tuple[str, ...] = ()) -> None:
    """The cap's blocks (module docstring): :func:`cap_power_blocks` (with ``share``), then
    :func:`cap_speed_blocks`, capping the signal ``wanted`` into ``out`` (rad/s)."""
    loop.add(*cap_power_blocks(share), *cap_speed_blocks(w, P_g, wanted, out))


def cap_at_rest(values: Mapping[str, float], cycle=None, share: float = 1.0) -> float:
    """``P_g,cap`` at the start (W): the vehicle and EM1 at rest, the bus at ``V_dc0``, the
    store at ``V_s0``: ``k min(lim.P_dcdc, min(lim.I_dcdc, lim.I_s) V_s0) + P_pp(0)/η_pd``
    (``k`` = ``share``; the pumps' bus power at ``t = 0`` of ``cycle``, none without one;
    ``η_pd`` as in :func:`hewl.control.pump_drive`)."""
    from .control import mechanical_constants

    conv = min(values["lim.P_dcdc"], min(values["lim.I_dcdc"], values["lim.I_s"])
               * values["V_s0"])
    P_pp = 0.0 if cycle is None else float(np.atleast_1d(cycle.value("P_pp", 0.0))[0])
    return share * conv + P_pp / mechanical_constants(values)["eta_pd_el"]


def em2_bus_power(values: Mapping[str, float], w, T) -> np.ndarray:
    """The power EM2 takes from the bus (W; negative: it generates) reacting the engine's
    torque ``T`` (N m) at ``w`` (rad/s) at rest: ``T_s w_s + P_loss(I_q, w_s)`` with
    ``T_s = −r_s T/(2 r_c)``, ``w_s = 2 r_c w/r_s`` (eq. (5)) and EM2's losses from its
    d-q graph (:func:`hewl.quasistatic.machine_relations`; the loss model's machine when
    ``loss_model`` is on, as in the plant)."""
    from .plant import apply_loss_model
    from .quasistatic import machine_relations

    vals = apply_loss_model(values) if values.get("loss_model", 0.0) else dict(values)
    r_s, r_c = vals["pg.r_s"], vals["pg.r_c"]
    T_s = -r_s * np.asarray(T, dtype=float) / (2 * r_c)
    w_s = 2 * r_c * np.asarray(w, dtype=float) / r_s
    current, losses = machine_relations(vals, "em2")
    return T_s * w_s + losses(current(T_s, w_s), w_s)


def capped_speed(w_want: float, P_cap: float, w: np.ndarray, P_g: np.ndarray) -> float:
    """``min(w_want, w_cap(P_cap))`` (rad/s), the compiled law's at the power ``P_cap``
    (W): the start of a run."""
    P, ws = _cap_table(w, P_g)
    return float(min(w_want, np.interp(P_cap, P, ws)))
