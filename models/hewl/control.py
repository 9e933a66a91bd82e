"""The HEWL's controllers and cycle signals, as pog control blocks around the plant.

* Rule (7) on ``V_s`` (a latched :class:`pog.blocks.StateMachine`), the ICE set point of the
  mode (``Q_opt``, ``Q_req``, ``Q_max``, ``Q_min`` on the minimum-consumption path), its
  speed capped by what the bus can absorb, ``w_ice_target = min(w_ice_mode, w_cap)``
  (:mod:`hewl.buscap`: ``P_g(w_cap) = K_q,1 I_q,1 w_em1 + V_dc I_pp + k V_dc,m I_L,max``,
  W, the law the ECMS uses, with ``k = k_b k_m`` the bus budget's share times the energy
  management's margin, ``lim.bus_share`` and ``lim.margin``): the mode still says
  ``MAX``, the set point is what the bus and the DC/DC can take, with the room the
  voltage loop and EM1's braking need;
* between modes, the set point glides along the path (the speed rate-limited, the torque
  on eq. (6));
* the ICE speed PI, eq. (8), saturated by the full-load curve at the engine's speed;
* the EM2 torque PI, eq. (9), acting on the ICE torque error;
* the EM1 speed reference, eq. (10), from the desired vehicle speed, and its PI, eq. (11);
* the machines' envelopes (:func:`hewl.limits.em_torque_limit`: peak torque, inverter
  current, peak power, ``lim.*`` in :mod:`hewl.params`): PIs (9) and (11) saturate on them with
  back-calculation anti-windup, the EM1 speed reference is clipped to EM1's maximum speed,
  and the ICE torque set point to what EM2 can hold at its speed (eq. (5));
* vector control of both machines (``I_d → 0``, ``I_q → T_des/K_q`` as first-order tracking
  with time constant ``τ_s``), written as the voltages that give exactly that tracking
  on the d-q model, applied through the inverters' modulations ``m = V/V_dc``;
* the DC/DC converter's control (:func:`add_dcdc_control`), holding ``V_dc`` near its
  reference from *measured* quantities: ``V_dc`` and the bus load current through a
  first-order measurement filter ``τ_m``, a voltage PI with crossover ``w_dc`` plus the
  measured load current as feed-forward, limited to the converter's power and current and
  the supercapacitor's current (anti-windup), and the current loop as a first-order lag
  ``τ_i``: the bus deviates, and the summary reports by how much (``docs/hewl.md``);
* the cycle: desired speed, gear ratio (same-direction shifts ramped, shuttle shifts at
  standstill stepped), digging force, pump power, vehicle mass.

The plant is the reduced HEWL model (:func:`hewl.plant.plant_model`); every signal name
below is a plant state or output (display names) or a block output.
"""

from __future__ import annotations

import warnings
from typing import Mapping

import numpy as np

import pog
from pog.blocks import (PI, ClosedLoop, Constant, Expression, FirstOrderLag, Lookup1D,
                        RateLimiter, StateMachine, TimeTable)

from .buscap import RULE7_SHARE, add_speed_cap, path_power
from .cycle import Cycle
from .engine import RPM
from .limits import MACHINES, machine_envelope
from .plant import loss_coefficients
from .strategy import MODES, Strategy
from .transmission import drive_tyre

__all__ = ["closed_loop", "runtime_parameters", "rule_seven", "ice_speed_pi", "em2_torque_pi",
           "em1_speed_reference", "em1_speed_command", "em1_speed_pi", "add_cycle_signals",
           "gear_ratio_table", "add_em_limits", "bus_budget", "add_dcdc_control", "dcdc_initial_state",
           "regen_limit", "service_brake", "axle_loss", "pump_drive", "ice_torque_floor",
           "mechanical_constants", "GRAVITY", "RULE7"]

GRAVITY = 9.81


def gear_ratio_table(cycle: Cycle, ratios: dict[int, float], *, ramp: float = 0.4,
                     step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints of ``R_q(t)`` from the cycle's gear schedule: a shift between gears of the
    same direction is a linear ramp of ``ramp`` seconds (clutch overlap); a shuttle shift
    (a change of sign, done at standstill) takes ``step`` seconds; gear 0 keeps the ratio."""
    ts, gears = cycle.breakpoints["gear"]
    ratio = None
    times, values = [], []
    for t, gear in zip(ts, gears):
        gear = int(gear)
        new = ratio if gear == 0 else ratios[gear]
        if new is None:
            new = ratios[1]
        if ratio is None:
            times.append(float(t))
            values.append(new)
        elif new != ratio:
            dur = ramp if np.sign(new) == np.sign(ratio) else step
            if times and t <= times[-1]:
                t = times[-1] + 1e-6
            times += [float(t), float(t) + dur]
            values += [ratio, new]
        ratio = new
    end = cycle.duration
    if times[-1] < end:
        times.append(end)
        values.append(ratio)
    return np.array(times), np.array(values)


def add_cycle_signals(loop: ClosedLoop, cycle: Cycle, values: dict[str, float]) -> None:
    """The cycle's signals ``v_des``, ``F_dig``, ``P_pp``, ``M_v`` and the gear ratio ``R_q``
    (from the gear schedule and the ratios ``r_kf``, ``r_kb``), driving the transmission's
    time-varying ``tr.R_q`` and ``tr.M_v``."""
    v = values
    ratios = {k: 1.0 / v[f"r_{k}f"] for k in (1, 2, 3, 4)}
    ratios.update({-k: -1.0 / v[f"r_{k}b"] for k in (1, 2, 3)})
    rq_t, rq_v = gear_ratio_table(cycle, ratios, ramp=v["shift_ramp"])
    loop.add(TimeTable("v_des", *cycle.breakpoints["v"]),
             TimeTable("F_dig", *cycle.breakpoints["F_dig"]),
             TimeTable("P_pp", *cycle.breakpoints["P_pp"]),
             TimeTable("M_v", *cycle.breakpoints["M"], interpolation="previous"),
             TimeTable("R_q", rq_t, rq_v))
    loop.drive("tr.R_q", "R_q")
    loop.drive("tr.M_v", "M_v")


def rule_seven(strategy: Strategy, V_s0: float) -> StateMachine:
    """Rule (7): the latched state machine ``mode`` on ``st.V_s`` over :data:`MODES`, with
    the Strategy's thresholds (:data:`RULE7`), starting in the mode of ``V_s0`` (V)."""
    return StateMachine("mode", "st.V_s", MODES, [
        (fr, to, getattr(strategy, level), d) for fr, to, level, d in RULE7],
        initial=strategy.initial_mode(V_s0))


def ice_speed_pi(v: Mapping[str, float]) -> PI:
    """Eq. (8): the ICE torque ``ice_pi`` from the speed error ``w_ice_des − w_ice``,
    limited to ``[T_ice_min, T_ice_max]``: the full-load torque at the engine's speed above,
    and below the drag of the driven engine with its fuel cut, ``−T_f(w)``
    (:func:`ice_torque_floor`; 0 without the mechanical losses, as in the paper)."""
    return PI("ice_pi", "w_ice_des", "w_ice", K_P=v["K_P_ice"], K_I=v["K_I_ice"],
              u_min_signal="T_ice_min", u_max_signal="T_ice_max")


def mechanical_constants(v: Mapping[str, float]) -> dict[str, float]:
    """The mechanical-loss constants of both machines' control, from the parameters:
    ``eta_gb`` (gearbox and axle), ``eta_pd_el`` / ``eta_pd_mech`` (electric / geared pump
    drive) and ``fuel_cut`` (1: a driven engine may pull down to its drag ``−T_f`` with no
    fuel); all 1 and ``fuel_cut`` 0 when ``mech_losses`` is 0 (the lossless variant)."""
    on = bool(v.get("mech_losses", 1.0))
    return {"eta_gb": v["eta_gb"] if on else 1.0,
            "eta_pd_el": v["eta_pd_el"] if on else 1.0,
            "eta_pd_mech": v["eta_pd_mech"] if on else 1.0,
            "fuel_cut": 1.0 if on else 0.0}


def ice_torque_floor(loop: ClosedLoop, eng, v: Mapping[str, float], speed: str) -> None:
    """``T_ice_min = −c T_f(w)`` (N m): the brake torque of the engine driven with its fuel
    cut (its friction ``T_f(w) = f0 + f2 w²``, notes §5.1), ``c`` the constant ``fuel_cut``
    (:func:`mechanical_constants`); ``speed`` is the engine speed's signal."""
    loop.add(Constant("fuel_cut", mechanical_constants(v)["fuel_cut"]),
             Expression("T_ice_min", {"w": speed, "c": "fuel_cut"},
                        f"-c*({eng.friction_f0!r} + {eng.friction_f2!r}*w**2)"))


def regen_limit(loop: ClosedLoop, v: Mapping[str, float]) -> None:
    """Regenerative braking refused when the store is full: the power EM1 may send to the
    bus for the store, ``P_a = P_r clip((V_max − V_s)/ΔV, 0, 1)`` (W; ``P_r`` =
    ``brk.P_regen``, the most it may regenerate below ``V_max − ΔV``, ``ΔV`` =
    ``brk.dV_regen``), the signal ``P_regen_max``. It caps EM1's generating side
    (:func:`bus_budget`); what EM1 then cannot brake, the service brake does
    (:func:`service_brake`)."""
    loop.add(Constant("V_s_max", v["st.V_max"]), Constant("dV_regen", v["brk.dV_regen"]),
             Constant("P_regen", v["brk.P_regen"]),
             Expression("P_regen_max", {"Vs": "st.V_s", "Vm": "V_s_max", "dV": "dV_regen",
                                        "P": "P_regen"}, "P*min(max((Vm - Vs)/dV, 0), 1)"))


#: EM1's torque per unit of traction force at the ground, ``1/G = R_q R_r/(k R_d)`` (m),
#: with ``k = r_a2 r_r2/(r_a1 r_m)`` EM1's speed per ring speed (eq. (10)); signed by the
#: gear, zero through a shuttle shift's neutral
_EM1_PER_FORCE = "Rq*tr.R_r*pg.r_a1*pg.r_m/(pg.r_a2*pg.r_r2*tr.R_d)"
#: the ground force per unit of EM1 torque, ``G = k R_d/(R_q R_r)`` (1/m), taken linear in
#: ``R_q`` where ``|R_q| < 0.05`` (a shuttle shift; every gear has ``|R_q| ≥ 0.3``)
_FORCE_PER_EM1 = "pg.r_a2*pg.r_r2/(pg.r_a1*pg.r_m)*tr.R_d/tr.R_r*Rq/max(Rq**2, 0.0025)"


def service_brake(loop: ClosedLoop, v: Mapping[str, float]) -> None:
    """The driver's brake blending: the speed loop (11) asks a traction torque ``T_d``
    (``T_em1_des``, in EM1's torque), EM1 gives what it can, the service brake the rest,
    and EM1 makes up for the brake's slow actuation.

    * the speed loop's range is EM1's (``T_em1_min … T_em1_max``: envelope, bus budget,
      a full store) widened on the braking side by the brake's capacity ``brk.F_max`` in
      EM1's torque, ``T_bk = F_max |1/G|`` (``1/G = R_q R_r/(k R_d)``, EM1's torque per
      newton at the ground, ``k = r_a2 r_r2/(r_a1 r_m)``): ``T_drv,max = T_em1,max +
      (1 − s) T_bk``, ``T_drv,min = T_em1,min − s T_bk``, ``s = (1 + tanh(w_EM1))/2``
      (braking opposes EM1's rotation), so that PI (11)'s anti-windup holds only what
      neither can give;
    * the brake's demand is what EM1 cannot give, ``e = T_d − clip(T_d, T_em1,min,
      T_em1,max)``, as a force against the motion, ``B = min(F_max, max(0, −e G
      tanh(v/v_eps)))`` (N at the ground, positive against forward motion, as ``F_l``),
      through the brake's actuation lag ``tau_b`` (``brk.tau``, the hydraulics' ~50 ms):
      ``F_b = B_act tanh(u/v_eps)`` with ``u = R_r w_w``, applied by the wheels' brakes as
      ``T_b = F_b R_r`` against the wheels' rotation (``T_b w_w ≥ 0``: it only dissipates);
    * EM1 gives the rest of the demand, ``T_em1,cmd = clip(T_d − T_b1, T_em1,min,
      T_em1,max)`` with ``T_b1 = −F_b/G`` the brake's actual force in EM1's torque: while
      the brake builds up EM1 stays at its limit, and while it releases EM1 brakes less at
      once, so that the blend follows the speed loop at EM1's speed, not the hydraulics'
      (without it the blend of a strongly limited regeneration oscillated through the
      brake's lag).
    """
    loop.add(Constant("F_brake_max", v["brk.F_max"]),
             Expression("T_brake_cap", {"F": "F_brake_max", "Rq": "R_q"},
                        "F*abs(" + _EM1_PER_FORCE + ")"),
             Expression("T_drv_max", {"T": "T_em1_max", "B": "T_brake_cap", "w": "w_em1"},
                        "T + B*(1 - tanh(w))/2"),
             Expression("T_drv_min", {"T": "T_em1_min", "B": "T_brake_cap", "w": "w_em1"},
                        "T - B*(1 + tanh(w))/2"),
             Expression("F_brake_dem", {"d": "T_em1_des", "lo": "T_em1_min", "hi": "T_em1_max",
                                        "Rq": "R_q", "vv": "tr.v", "eps": "v_eps",
                                        "F": "F_brake_max"},
                        "min(F, max(0, -(d - min(max(d, lo), hi))*" + _FORCE_PER_EM1 +
                        "*tanh(vv/eps)))"),
             FirstOrderLag("F_brake_blend", "F_brake_dem", tau=v["brk.tau_blend"]),
             FirstOrderLag("F_brake_act", "F_brake_blend", tau=v["brk.tau"]),
             Expression("F_brake", {"B": "F_brake_act", "ww": "tr.w_w", "eps": "v_eps"},
                        "max(B, 0)*tanh(ww*tr.R_r/eps)"),
             Expression("T_brake", {"F": "F_brake"}, "F*tr.R_r"),
             Expression("T_em1_cmd", {"d": "T_em1_des", "F": "F_brake", "Rq": "R_q",
                                      "lo": "T_em1_min", "hi": "T_em1_max"},
                        "min(max(d + F*" + _EM1_PER_FORCE + ", lo), hi)"))
    loop.drive("T_b", "T_brake")


def axle_loss(loop: ClosedLoop, v: Mapping[str, float]) -> None:
    """Gearbox and axle efficiency ``η_gb`` as a friction torque on the wheels' shaft,
    ``T_gl = (1 − η_gb)|T_w| tanh(w_w/w_eps)`` (N m; ``T_w`` the differential's torque):
    the conventional loader's law (:mod:`hewl.conventional`) on the hybrid's driveline."""
    loop.add(Constant("eta_gb", mechanical_constants(v)["eta_gb"]),
             Constant("gb_w_eps", v["gb.w_eps"]),
             Expression("T_gb_loss", {"Tw": "tr.T_w", "w": "tr.w_w", "eta": "eta_gb",
                                 "eps": "gb_w_eps"}, "(1 - eta)*abs(Tw)*tanh(w/eps)"))
    loop.drive("T_gl", "T_gb_loss")


def pump_drive(loop: ClosedLoop, v: Mapping[str, float]) -> None:
    """The pumps' electric drive: the bus current ``I_pp = P_pp/(η_pd V_dc)`` (A) for the
    pumps' shaft power ``P_pp`` (the cycle's), ``η_pd`` = ``eta_pd_el``."""
    loop.add(Constant("eta_pd", mechanical_constants(v)["eta_pd_el"]),
             Expression("I_pp", {"P": "P_pp", "V": "st.V_dc", "eta": "eta_pd"}, "P/(eta*V)"))
    loop.drive("st.I_pp", "I_pp")


def em2_torque_pi(v: Mapping[str, float]) -> PI:
    """Eq. (9): the EM2 torque ``T_em2_des`` from the ICE torque error
    ``T_ice − T_ice_des``, saturated to ``±T_em2_max`` (EM2's envelope at its speed,
    :func:`hewl.limits.em_torque_limit`) with back-calculation anti-windup."""
    return PI("T_em2_des", "ice_pi", "T_ice_des", K_P=v["K_P2"], K_I=v["K_I2"],
              u_min_signal="T_em2_min", u_max_signal="T_em2_max")


def em1_speed_reference() -> Expression:
    """Eq. (10): ``w_em1_des = w_r,des (r_a2 r_r2)/(r_a1 r_m)`` with the desired ring speed
    ``w_r,des = v_des R_d/(R_r R_q)``. 1/R_q exactly wherever |R_q| ≥ 0.05 (every gear:
    |R_q| ≥ 0.3); a shuttle shift at standstill passes R_q through zero, where the
    reference is taken linear in R_q."""
    return Expression("w_em1_des", {"vd": "v_des", "Rq": "R_q"},
                      "vd*tr.R_d/tr.R_r*Rq/max(Rq**2, 0.0025)*pg.r_a2*pg.r_r2/(pg.r_a1*pg.r_m)")


def em1_speed_command() -> Expression:
    """The reference (10) clipped to EM1's maximum speed, ``w_em1_cmd = min(max(w_em1_des,
    −lim.w_em1), lim.w_em1)``: EM1 is geared rigidly to the ring, so its speed limit is the
    vehicle's top speed in each gear."""
    return Expression("w_em1_cmd", {"w": "w_em1_des"},
                      "min(max(w, -lim_w_em1__value), lim_w_em1__value)")


def em1_speed_pi(v: Mapping[str, float]) -> PI:
    """Eq. (11): the traction torque ``T_em1_des`` (in EM1's torque) from the speed error
    ``w_em1_cmd − w_em1`` (the reference (10) within EM1's maximum speed), saturated with
    back-calculation anti-windup to what EM1 and the service brake together can give,
    ``T_drv_min … T_drv_max`` (:func:`service_brake`: EM1's range at its speed, and on
    the braking side the brake's capacity); EM1 gives its share, ``T_em1_cmd``."""
    return PI("T_em1_des", "w_em1_cmd", "w_em1", K_P=v["K_P1"], K_I=v["K_I1"],
              u_min_signal="T_drv_min", u_max_signal="T_drv_max")


def add_em_limits(loop: ClosedLoop, values: Mapping[str, float]) -> None:
    """The envelopes of both machines as signals: ``T_em2_max = T_lim(w_em2)``,
    ``T_em2_min = −T_em2_max`` (:func:`hewl.limits.em_torque_limit`, with run-time
    parameters), which PI (9) saturates on; EM1's range ``T_em1_min … T_em1_max``, which
    its command stays in (:func:`service_brake`):

    * motoring, ``T_mot = min(k_uv T_lim(w), P_mot/max(|w|, 1 rad/s))``: the envelope,
      derated below ``lim.V_dc_derate`` of the measured bus voltage to nothing at
      ``lim.V_dc_cut`` (``k_uv = clip((V_dc,m − V_cut)/(V_derate − V_cut), 0, 1)``), and
      the bus budget's power ``P_mot`` (:func:`bus_budget`);
    * generating, ``T_gen = min(T_lim(w), P_gen/max(|w|, 1 rad/s) + T_lim(w) (1 −
      tanh((w/w_h)²)))``: the envelope and the power the bus and the store may take
      (``P_gen``, :func:`bus_budget`), and near standstill (``w_h`` = ``lim.w_hold_em1``)
      the torque to hold the ring against the engine's reaction whatever the budget: it
      generates at most ``max_w T_lim w (1 − tanh((w/w_h)²)) ≈ 0.37 T_lim w_h`` (≈ 4.4 kW),
      which the voltage loop's headroom ``(1 − k_b) V_dc,m I_L,max`` takes (with a budget
      of 0, ``T_gen`` was 0 and EM1 could not hold the ring: the bus budget, EM2 and EM1
      cycled at ~16 Hz at a standstill with a low store);
    * ``T_em1_max = s T_mot + (1 − s) T_gen``, ``T_em1_min = −(s T_gen + (1 − s) T_mot)``
      with ``s = (1 + tanh(w_em1))/2`` (motoring is torque along the rotation).
    """
    for em in MACHINES:
        T0, P, _ = machine_envelope(values, em)
        loop.add(Constant(f"lim_T_{em}", T0), Constant(f"lim_P_{em}", P),
                 Expression(f"T_{em}_lim", {"w": f"w_{em}", "T": f"lim_T_{em}",
                                            "P": f"lim_P_{em}"},
                            "min(T, P/max(abs(w), 1.0))"))
    loop.add(Expression("T_em2_max", {"T": "T_em2_lim"}, "T"),
             Expression("T_em2_min", {"T": "T_em2_lim"}, "-T"))
    bus_budget(loop, values)
    # the undervoltage derating stays as the drive's own protection, behind the budget
    loop.add(Constant("lim_V_derate", values["lim.V_dc_derate"]),
             Constant("lim_V_cut", values["lim.V_dc_cut"]),
             Expression("k_uv", {"V": "V_dc_m", "a": "lim_V_derate", "b": "lim_V_cut"},
                        "min(max((V - b)/(a - b), 0), 1)"),
             Expression("T_em1_mot", {"T": "T_em1_lim", "k": "k_uv", "P": "P_em1_mot",
                                      "w": "w_em1"}, "min(k*T, P/max(abs(w), 1.0))"),
             Constant("lim_w_hold", values["lim.w_hold_em1"]),
             Expression("T_em1_gen", {"T": "T_em1_lim", "P": "P_em1_gen", "w": "w_em1",
                                      "wh": "lim_w_hold"},
                        "min(T, P/max(abs(w), 1.0) + T*(1 - tanh((w/wh)**2)))"),
             Expression("T_em1_max", {"m": "T_em1_mot", "g": "T_em1_gen", "w": "w_em1"},
                        "(m*(1 + tanh(w)) + g*(1 - tanh(w)))/2"),
             Expression("T_em1_min", {"m": "T_em1_mot", "g": "T_em1_gen", "w": "w_em1"},
                        "-(g*(1 + tanh(w)) + m*(1 - tanh(w)))/2"),
             Constant("lim_w_em1", values["lim.w_em1"]))


def bus_budget(loop: ClosedLoop, values: Mapping[str, float]) -> None:
    """The DC bus's power budget: what EM1 may draw from or send to the bus so that the
    bus load stays inside what the DC/DC converter can carry (W).

    The converter gives the bus at most ``P_conv = V_dc,m I_L,max − R Î_max²``: its limit
    ``V_dc,m I_L,max = min(P_dcdc, min(I_dcdc, I_s) V_s)`` (:func:`add_dcdc_control`) less
    its own loss and the supercapacitor's there, ``R = R_L + R_esr`` (Ohm, 0 without the
    loss model) at ``Î_max = I_L,max V_dc,m/V_s``, which the bus pays (:mod:`hewl.storage`:
    the loss is a conductance on the bus); EM2 (which holds the engine's
    torque, eq. (9)) and the pumps come first, their bus power measured as EM1's drive
    sees it, ``P_rest = V_dc,m I_rest,m`` (``I_rest = I_EM2 + I_pp`` through the
    measurement filter ``τ_m``). EM1, the traction machine, gets the rest of a share
    ``k_b`` (``lim.bus_share``; the remainder is the voltage loop's headroom and EM1's own
    losses):

    * motoring ``P_em1_mot = max(k_b P_conv − P_rest, 0)``;
    * generating ``P_em1_gen = min(max(k_b V_dc,m I_L,max + P_rest, 0), P_a)``, ``P_a``
      what a full store still takes (:func:`regen_limit`).

    Without it the machines could ask the bus for more than the converter gives, and the
    bus sagged below the supercapacitor's voltage, which a boost converter cannot do.
    """
    v = values
    loop.add(Expression("I_rest", {"a": "I_em2", "c": "I_pp"}, "a + c"),
             FirstOrderLag("I_rest_m", "I_rest", tau=v["dcdc.tau_m"]),
             Constant("lim_bus_share", v["lim.bus_share"]),
             Constant("R_bus_loss", _budget_resistance(v)),
             Expression("P_em1_mot", {"V": "V_dc_m", "I": "I_L_max", "r": "I_rest_m",
                                      "k": "lim_bus_share", "R": "R_bus_loss",
                                      "Vs": "st.V_s"},
                        "max(k*(V*I - R*(I*V/Vs)**2) - V*r, 0)"),
             Expression("P_em1_gen", {"V": "V_dc_m", "I": "I_L_max", "r": "I_rest_m",
                                      "k": "lim_bus_share", "P": "P_regen_max"},
                        "min(max(V*(k*I + r), 0), P)"))


def add_dcdc_control(loop: ClosedLoop, values: Mapping[str, float]) -> None:
    """The DC/DC converter's control from measured quantities (``docs/hewl.md``, "Limits
    and losses: electric").

    * measurements through a first-order filter ``τ_m``: ``V_dc,m`` of ``V_dc`` and
      ``I_load,m`` of the bus load ``I_load = I_em1 + I_em2 + I_pp`` (A);
    * the current the converter may send into the bus, ``I_L,max = min(P_dcdc/V_dc,m,
      min(I_dcdc, I_s) V_s/V_dc,m)`` (the supercapacitor-side current is
      ``Î_L = I_L V_dc/V_s``);
    * the voltage PI ``I_dc`` on ``V_dc,ref − V_dc,m`` (gain ``C_dc w_dc``, integral time
      ``T_dc``), saturated so that ``I_L,ref = I_load,m + I_dc`` stays in
      ``[−I_L,max, I_L,max]`` (back-calculation anti-windup);
    * the current loop ``τ_i İ_L = I_L,ref − I_L``; the converter's gain ``g_L = I_L/V_s``.
    """
    v = values
    loop.add(FirstOrderLag("V_dc_m", "st.V_dc", tau=v["dcdc.tau_m"]),
             Expression("I_load", {"a": "I_em2", "b": "I_em1", "c": "I_pp"}, "a + b + c"),
             FirstOrderLag("I_load_m", "I_load", tau=v["dcdc.tau_m"]),
             Constant("lim_P_dcdc", v["lim.P_dcdc"]),
             Constant("lim_I_dcdc", min(v["lim.I_dcdc"], v["lim.I_s"])),
             Expression("I_L_max", {"V": "V_dc_m", "Vs": "st.V_s", "P": "lim_P_dcdc",
                                    "I": "lim_I_dcdc"},
                        "min(P/max(V, 1.0), I*Vs/max(V, 1.0))"),
             Expression("I_dc_hi", {"m": "I_L_max", "l": "I_load_m"}, "m - l"),
             Expression("I_dc_lo", {"m": "I_L_max", "l": "I_load_m"}, "-m - l"),
             Constant("V_dc_ref", v["V_dc_ref"]),
             PI("I_dc", "V_dc_ref", "V_dc_m", K_P=v["st.C_dc"] * v["w_dc"], K_I=v["T_dc"],
                u_min_signal="I_dc_lo", u_max_signal="I_dc_hi"),
             Expression("I_L_ref", {"l": "I_load_m", "d": "I_dc"}, "l + d"),
             FirstOrderLag("I_L", "I_L_ref", tau=v["dcdc.tau_i"]),
             Expression("g_L", {"I": "I_L", "Vs": "st.V_s"}, "I/Vs"),
             Expression("I_s", {"g": "g_L", "V": "st.V_dc"}, "g*V"))
    loop.drive("st.g_L", "g_L")


def dcdc_initial_state(values: Mapping[str, float], cycle: Cycle | None,
                       P_machines: float = 0.0) -> dict[str, float]:
    """The DC/DC control's states at the start: the filters at the measured ``V_dc0`` and
    the bus load ``(P_machines + P_pp(0)/η_pd)/V_dc0`` (A; the machines' power
    ``P_machines`` in W, the pumps' shaft power at ``t = 0`` of ``cycle`` through their
    drive's efficiency, :func:`pump_drive`; none without a cycle), the current loop
    carrying that load."""
    P_pp = 0.0 if cycle is None else float(np.atleast_1d(cycle.value("P_pp", 0.0))[0])
    I0 = (P_machines + P_pp / mechanical_constants(values)["eta_pd_el"]) / values["V_dc0"]
    return {"V_dc_m.y": values["V_dc0"], "I_load_m.y": I0, "I_L.y": I0,
            "I_rest_m.y": I0, "I_dc.I": 0.0}


def closed_loop(plant: pog.Model, cycle: Cycle, values: dict[str, float],
                strategy: Strategy, energy=None) -> ClosedLoop:
    """The plant with its controllers and the cycle's signals.

    ``values`` holds the plant and controller parameters by name (SI): the plant's own, and
    ``K_P_ice, K_I_ice, K_P2, K_I2, K_P1, K_I1, tau_s, V_dc_ref, w_dc, T_dc, C_rr, v_eps`` and
    the gear ratios ``r_1f … r_4f, r_1b … r_3b``.

    ``energy`` chooses the ICE set point instead of rule (7) (``None``): an object whose
    ``add_set_point(loop, strategy, values)`` adds the blocks of a signal ``w_ice_target``
    (rad/s) and a signal ``mode`` (for the results), and returns the name of the ICE torque
    set point's signal, or ``None`` for the path's torque at ``w_ice_des``, eq. (6)
    (:mod:`hewl.ecms`, :mod:`hewl.replay`).
    """
    v = values
    eng = strategy.engine
    loop = ClosedLoop(plant, name="hewl_loop")
    add_cycle_signals(loop, cycle, v)

    s = strategy
    e = s.engine
    if energy is None:
        # rule (7) and the ICE set point of each mode; the thresholds (``mode.threshold<k>``)
        # and the set points (``w_ice_mode.y<m>``) are run-time parameters; the mode's
        # speed is capped by what the bus can absorb (hewl.buscap, as for the ECMS)
        loop.add(rule_seven(s, v["V_s0"]))
        points = [s.point_of(m) for m in MODES]
        idx = np.arange(len(MODES), dtype=float)
        loop.add(Lookup1D("w_ice_mode", "mode", idx, [q.w for q in points]))
        w_path, _, P_path = path_power(v, s)
        add_speed_cap(loop, w_path, P_path, "w_ice_mode", "w_ice_target", RULE7_SHARE)
        T_set = None
    else:
        T_set = energy.add_set_point(loop, s, v)
    # the set point glides from one point to the next (a rate limit on the speed, the
    # torque on eq. (6) or the strategy's): a step would ask EM2, through the gain of
    # PI (9), for tens of kN m for an instant
    # the set point is what EM2 can hold: by eq. (5), at steady state EM2 carries
    # T_s = r_s T_c/(2 r_c), so the ICE torque is clipped to (2 r_c/r_s) lim.margin
    # T_em2_max(w_em2)
    path = f"{e.a0!r} + {e.a1!r}*w + {e.a2!r}*w**2"
    ins = {"w": "w_ice_des", "Tm": "T_em2_max", "k": "lim_margin"}
    if T_set is not None:
        ins["Tr"] = T_set
    loop.add(RateLimiter("w_ice_des", "w_ice_target", rising=v["ice_rate"]),
             Constant("lim_margin", v["lim.margin"]),
             Expression("T_ice_des", ins,
                        f"min({path if T_set is None else 'Tr'}, 2*pg.r_c/pg.r_s*k*Tm)"))

    # ICE speed PI (8), limited to [0, full load at the engine's speed]
    wf = np.asarray(eng.full_load_rpm, dtype=float) * RPM
    loop.add(Lookup1D("T_ice_max", "w_ice", wf, eng.full_load_Nm))
    ice_torque_floor(loop, eng, v, "w_ice")
    loop.add(ice_speed_pi(v))
    loop.drive("T_ice", "ice_pi")

    # the machines' envelopes, and the EM2 torque PI (9) saturated on EM2's: it drives the
    # ICE torque to its set point
    add_em_limits(loop, v)
    loop.add(em2_torque_pi(v))

    # constants of the laws below, as run-time parameters (changed without recompiling)
    loop.add(Constant("tau_s", v["tau_s"]), Constant("C_rr_g", v["C_rr"] * GRAVITY),
             Constant("v_eps", v["v_eps"]))

    # EM1 speed reference (10) and PI (11)
    loop.add(em1_speed_reference(), em1_speed_command(), em1_speed_pi(v))
    # regenerative braking first (within EM1's envelope: PI (11) saturates on it), the
    # service brake for the rest (a full store)
    regen_limit(loop, v)
    service_brake(loop, v)
    axle_loss(loop, v)

    # vector control and inverters of both machines: the voltages that make the d-q model
    # track I_d → 0, I_q → T_des/K_q with time constant τ_s, applied as m = V/V_dc
    for em, torque in (("em2", "T_em2_des"), ("em1", "T_em1_cmd")):
        ins = {"Id": f"{em}.I_d", "Iq": f"{em}.I_q", "w": f"w_{em}", "V": "st.V_dc",
               "T": torque, "tau": "tau_s"}
        P = f"{em}.p"
        L, R, Kq, Rsq = (f"{em}.{k}" for k in ("L_se", "R_s", "K_q", "R_sq"))
        loop.add(Expression(f"{em}_m_d", ins,
                            f"({P}*{R}*Id - {P}**2*{L}*w*Iq - {P}*{L}*Id/tau)/V"),
                 Expression(f"{em}_m_q", ins,
                            f"({P}*{R}*Iq + {P}**2*{L}*w*Id + {Kq}*w + {Rsq}*sign(Iq)*Iq**2"
                            f" + {P}*{L}*(T/{Kq} - Iq)/tau)/V"),
                 Expression(f"I_{em}", {"Id": f"{em}.I_d", "Iq": f"{em}.I_q",
                                        "md": f"{em}_m_d", "mq": f"{em}_m_q"},
                            "md*Id + mq*Iq"))
        loop.drive(f"{em}.m_d", f"{em}_m_d")
        loop.drive(f"{em}.m_q", f"{em}_m_q")

    # pumps and DC/DC converter
    pump_drive(loop, v)
    add_dcdc_control(loop, v)
    if "st.G_L" in plant.parameters:
        # the loss model's DC/DC and ESR losses R_L Î_L² with Î_L = g_L V_dc
        # (hewl.storage); the voltage PI's integral makes up for the current they draw
        loop.add(Constant("R_L", _loss_resistance(v)),
                 Expression("G_L", {"g": "g_L", "R": "R_L"}, "R*g**2"))
        loop.drive("st.G_L", "G_L")

    # load: digging force plus rolling resistance, whose sign follows the speed; the pile
    # only resists penetration (F_dig acts while moving into it: a loader whose wheels
    # spin stalls in the pile, it is not pushed back out)
    loop.add(Expression("F_l", {"Fd": "F_dig", "M": "M_v", "vv": "tr.v", "k": "C_rr_g",
                                "eps": "v_eps"}, "Fd*max(tanh(vv/eps), 0) + k*M*tanh(vv/eps)"))
    loop.drive("tr.F_l", "F_l")
    drive_tyre(loop, v)
    return loop


def _budget_resistance(values: Mapping[str, float]) -> float:
    """The loss resistance the bus budget counts (Ohm): :func:`_loss_resistance` with the
    loss model, none without it."""
    return _loss_resistance(values) if values.get("loss_model", 0.0) else 0.0


def _loss_resistance(values: Mapping[str, float]) -> float:
    """The loss model's resistance in the supercapacitor's current path (Ohm): the DC/DC's
    ``R_L`` and the supercapacitor's ESR in series (:func:`hewl.plant.loss_coefficients`)."""
    co = loss_coefficients(values)
    return co["R_L"] + co["R_esr"]


#: rule (7)'s transitions: (from, to, the Strategy's voltage level, direction of crossing)
RULE7 = (("OPT", "MAX", "V_min", -1), ("OPT", "REQ", "V_low", -1), ("REQ", "MAX", "V_min", -1),
         ("OPT", "MIN", "V_up", +1), ("REQ", "OPT", "V_ref", +1), ("MAX", "OPT", "V_ref", +1),
         ("MIN", "OPT", "V_ref", -1), ("OPT", "FULL", "V_full", +1),
         ("MIN", "FULL", "V_full", +1), ("FULL", "OPT", "V_ref", -1))


def runtime_parameters(values: Mapping[str, float],
                       strategy: Strategy | None = None) -> dict[str, float]:
    """The run-time parameters of :func:`closed_loop`'s own blocks from the HEWL parameter
    ``values``: the controller gains and constants, the DC/DC loss resistance and, with the
    ``strategy``, rule (7)'s thresholds and each mode's ICE speed set point: the overrides
    that give a compiled loop new ``values`` without compiling it again
    (``pog.simulate(..., params=...)``). The cycle's tables are run-time data too (the
    loop's schedules); the initial mode is chosen at run time from ``V_s0``."""
    names = {"ice_pi.K_P": "K_P_ice", "ice_pi.K_I": "K_I_ice", "T_em2_des.K_P": "K_P2",
             "T_em2_des.K_I": "K_I2", "T_em1_des.K_P": "K_P1", "T_em1_des.K_I": "K_I1",
             "tau_s.value": "tau_s", "v_eps.value": "v_eps", "V_dc_ref.value": "V_dc_ref",
             "I_dc.K_I": "T_dc", "w_ice_des.rising": "ice_rate",
             "w_ice_des.falling": "ice_rate"}
    out = {k: values[v] for k, v in names.items()}
    out["C_rr_g.value"] = values["C_rr"] * GRAVITY
    mech = mechanical_constants(values)
    out.update({"eta_gb.value": mech["eta_gb"], "eta_pd.value": mech["eta_pd_el"],
                "fuel_cut.value": mech["fuel_cut"], "V_s_max.value": values["st.V_max"],
                "dV_regen.value": values["brk.dV_regen"],
                "P_regen.value": values["brk.P_regen"],
                "F_brake_act.tau": values["brk.tau"],
                "F_brake_max.value": values["brk.F_max"],
                "F_brake_blend.tau": values["brk.tau_blend"],
                "gb_w_eps.value": values["gb.w_eps"]})
    if values.get("tyre_slip", 1.0):
        out["tyre_v0.value"] = values["tyre.v_0"]
    out["I_dc.K_P"] = values["st.C_dc"] * values["w_dc"]
    # the envelopes and the DC/DC control (add_em_limits, add_dcdc_control)
    for em in MACHINES:
        out[f"lim_T_{em}.value"], out[f"lim_P_{em}.value"], _ = machine_envelope(values, em)
    out["lim_w_em1.value"] = values["lim.w_em1"]
    out["lim_w_hold.value"] = values["lim.w_hold_em1"]
    out["lim_V_derate.value"] = values["lim.V_dc_derate"]
    out["lim_V_cut.value"] = values["lim.V_dc_cut"]
    out["lim_margin.value"] = values["lim.margin"]
    out["lim_bus_share.value"] = values["lim.bus_share"]
    out["R_bus_loss.value"] = _budget_resistance(values)
    out["lim_P_dcdc.value"] = values["lim.P_dcdc"]
    out["lim_I_dcdc.value"] = min(values["lim.I_dcdc"], values["lim.I_s"])
    out["V_dc_m.tau"] = out["I_load_m.tau"] = out["I_rest_m.tau"] = values["dcdc.tau_m"]
    out["I_L.tau"] = values["dcdc.tau_i"]
    if values.get("loss_model", 0.0):
        out["R_L.value"] = _loss_resistance(values)
    if strategy is not None:
        for k, (_, _, level, _) in enumerate(RULE7):
            out[f"mode.threshold{k}"] = getattr(strategy, level)
        with warnings.catch_warnings():
            # closed_loop() has said it once if Q_req is clamped
            warnings.simplefilter("ignore", UserWarning)
            out.update({f"w_ice_mode.y{i}": strategy.point_of(m).w
                        for i, m in enumerate(MODES)})
    return out
