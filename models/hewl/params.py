"""Every number of the HEWL model, in one place, with where it comes from.

Values are SI. ``source`` is ``"Table I"`` (the paper's Table I), ``"paper"`` (its text or
equations), ``"notes §N"`` (the project's reference notes, which give what the paper leaves
out, with their reasoning: ``docs/hewl.md`` cites them) or ``"design"`` (a choice of this
model, explained in ``docs/hewl.md``). Names are the model's parameter names: scoped
(``em2.L_se``) for plant parameters, plain for controller, strategy and cycle settings.
``hewl simulate --set NAME=VALUE`` overrides any of them, checked against ``bounds``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterator, Mapping

from pog.names import suggest

__all__ = ["Param", "PARAMETERS", "defaults", "check_value"]


@dataclasses.dataclass(frozen=True)
class Param:
    """A parameter: SI value, unit, source, meaning, and the open interval it must lie in."""

    value: float
    unit: str
    source: str
    text: str
    bounds: tuple[float, float] = (0.0, math.inf)
    #: a switch: the values it may take (``None``: any value within ``bounds``)
    choices: tuple[float, ...] | None = None


def _machine(prefix: str, which: str) -> Iterator[tuple[str, Param]]:
    yield from {
        f"{prefix}.p": Param(4, "", "Table I", f"{which} pole pairs", (0.5, 64)),
        f"{prefix}.L_se": Param(32.68e-6, "H", "Table I", f"{which} stator inductance L_s + M_s0/2"),
        f"{prefix}.J_M": Param(0.22, "kg m^2", "Table I", f"{which} rotor inertia"),
        f"{prefix}.R_s": Param(0.95e-3, "Ohm", "Table I", f"{which} stator resistance"),
        f"{prefix}.K_q": Param(0.65, "N m/A", "Table I", f"{which} torque constant"),
        f"{prefix}.b_M": Param(1e-3, "N m s/rad", "Table I", f"{which} rotor viscous friction",
                               (-1e-300, math.inf)),
        f"{prefix}.R_sq": Param(2.64e-9, "V/A^2", "Table I", f"{which} quadratic Joule losses",
                                (-1e-300, math.inf)),
        f"{prefix}.b_c": Param(0.83e-6, "N m", "Table I", f"{which} Coulomb friction",
                               (-1e-300, math.inf)),
        f"{prefix}.b_Mq": Param(3.4e-9, "N m s^2/rad^2", "Table I", f"{which} air friction",
                                (-1e-300, math.inf)),
        f"{prefix}.w_eps": Param(0.01, "rad/s", "design",
                                 f"{which} speed scale of the Coulomb friction's sign"),
    }.items()


_NONNEG = (-1e-300, math.inf)


def _limits() -> Iterator[tuple[str, Param]]:
    """The electric envelopes (the paper gives none; notes §5.6, docs/hewl.md "Limits and
    losses: electric" gives the reason for each number)."""
    for em, which in (("em1", "EM1"), ("em2", "EM2")):
        yield f"lim.T_{em}", Param(400.0, "N m", "notes §5.6",
                                   f"{which} peak torque, constant up to the base speed "
                                   "lim.P/lim.T")
        yield f"lim.P_{em}", Param(200e3, "W", "notes §5.6",
                                   f"{which} peak power, constant above the base speed")
        yield f"lim.w_{em}", Param(6500 * 2 * math.pi / 60, "rad/s", "notes §5.6",
                                   f"{which} maximum speed (6500 rpm)")
    yield from {
        "lim.I_inv": Param(650.0, "A", "notes §5.6", "inverter phase-current amplitude "
                                                     "(each machine's)"),
        "lim.P_dcdc": Param(200e3, "W", "notes §5.6", "DC/DC converter power (one "
                                                      "machine's rating; the bus budget, "
                                                      "lim.bus_share, keeps the machines' "
                                                      "and pumps' load inside it)"),
        "lim.I_dcdc": Param(400.0, "A", "notes §5.6", "DC/DC inductor (supercapacitor-side) "
                                                      "current"),
        "lim.I_s": Param(9500.0, "A", "notes §5.6", "supercapacitor current: 5 strings of "
                                                    "3000 F cells, 1900 A absolute maximum "
                                                    "each"),
        "lim.V_dc_derate": Param(730.0, "V", "design", "bus voltage below which EM1's "
                                                       "motoring torque is derated (the "
                                                       "DC/DC at its limit)"),
        "lim.V_dc_cut": Param(680.0, "V", "design", "bus voltage at which EM1's motoring "
                                                    "torque is derated to nothing",
                              (1.0, math.inf)),
        "lim.bus_share": Param(0.95, "", "design", "share of the DC/DC's power the bus "
                                                   "budget hands out to the machines and "
                                                   "pumps (the rest: the voltage loop's "
                                                   "headroom and EM1's losses)",
                               (0.1, 1.0 + 1e-9)),
        "lim.w_hold_em1": Param(30.0, "rad/s", "design", "EM1 may hold its envelope's "
                                "generating torque below about this speed whatever the bus "
                                "budget (the ring's reaction at a standstill; <= ~4.4 kW, "
                                "inside the voltage loop's headroom)", (1e-3, 200.0)),
        "lim.margin": Param(0.95, "", "design", "share of EM2's envelope the energy "
                                                "management plans the ICE torque on",
                            (0.1, 1.0 + 1e-9)),
        # the DC/DC's control acts on measurements (item 3 of the limits)
        "dcdc.tau_i": Param(0.32e-3, "s", "design", "DC/DC current loop: closed-loop time "
                                                    "constant (500 Hz bandwidth)"),
        "dcdc.tau_m": Param(0.16e-3, "s", "design", "DC/DC measurement filter of V_dc and "
                                                    "the load current (1 kHz)"),
    }.items()

PARAMETERS: dict[str, Param] = {
    **dict(_machine("em2", "EM2")),
    **dict(_machine("em1", "EM1")),
    # planetary gear set (bodies c, p, s, r, a, m); gear inertias without the rotors, which
    # the reduction lumps in: J_s = 0.67e-3 + J_M, J_m = 0.45e-3 + J_M (Table I)
    "pg.J_c": Param(0.047, "kg m^2", "Table I", "carrier inertia (with the engine's, see notes §5.1)"),
    "pg.J_p": Param(0.63e-3, "kg m^2", "Table I", "planet inertia"),
    "pg.J_s": Param(0.67e-3, "kg m^2", "Table I", "sun gear inertia, without EM2's rotor"),
    "pg.J_r": Param(0.06, "kg m^2", "Table I", "ring inertia"),
    "pg.J_a": Param(8.6e-3, "kg m^2", "Table I", "gear a inertia"),
    "pg.J_m": Param(0.45e-3, "kg m^2", "Table I", "gear m inertia, without EM1's rotor"),
    **{f"pg.b_{b}": Param(1e-3, "N m s/rad", "notes §1", f"bearing friction of body {b}", _NONNEG)
       for b in "cpsram"},
    "pg.r_c": Param(0.076, "m", "notes §1", "carrier radius r_p + r_s (Table I prints 7.5 cm)"),
    "pg.r_p": Param(0.034, "m", "Table I", "planet radius"),
    "pg.r_s": Param(0.042, "m", "Table I", "sun radius"),
    "pg.r_r1": Param(0.11, "m", "Table I", "ring inner radius"),
    "pg.r_r2": Param(0.046, "m", "Table I", "ring outer radius"),
    "pg.r_a1": Param(0.0264, "m", "Table I", "gear a radius on the ring"),
    "pg.r_a2": Param(0.046, "m", "Table I", "gear a radius on gear m"),
    "pg.r_m": Param(0.024, "m", "Table I", "gear m radius"),
    **{f"pg.K_{k}": Param(1e8, "N/m", "notes §1", f"mesh stiffness {k} (elastic model only)")
       for k in ("ps", "pr", "ra", "am")},
    **{f"pg.b_{k}": Param(1e3, "N s/m", "design", f"mesh damping {k} (elastic model only)",
                          _NONNEG) for k in ("ps", "pr", "ra", "am")},
    "pg.K_sh": Param(1e8, "N m/rad", "design", "rotor-shaft stiffness (elastic model only)"),
    # storage
    "st.C_s": Param(50.0, "F", "Table I", "supercapacitor"),
    "st.C_dc": Param(10e-3, "F", "Table I", "DC-bus capacitor"),
    # the supercapacitor's voltage window: 50 F at 750 V is five parallel strings of six
    # 125 V, 63 F heavy-transport modules (Maxwell BMOD0063 P125: 125 V rated; 6 × 63 F in
    # series = 10.5 F, five strings = 52.5 F ≈ C_s); docs/hewl.md
    "st.V_max": Param(750.0, "V", "design", "supercapacitor upper voltage limit: six 125 V "
                                            "modules in series (BMOD0063 P125), = V_dc"),
    "st.V_min": Param(375.0, "V", "design", "supercapacitor lower voltage limit: half the "
                                            "rated voltage (75 % of the energy usable; "
                                            "below it the DC/DC current doubles)"),
    # transmission and vehicle
    "tr.K_t": Param(4.01e7, "N m/rad", "Table I", "gearbox stiffness"),
    "tr.d_t": Param(305.6, "N m s/rad", "Table I", "gearbox damping", _NONNEG),
    "tr.J_t": Param(1.5e-3, "kg m^2", "Table I", "transmission shaft inertia"),
    "tr.b_t": Param(2.4, "N m s/rad", "Table I", "transmission shaft friction", _NONNEG),
    "tr.R_d": Param(21.22, "", "Table I", "differential ratio"),
    "tr.K_w": Param(4.01e7, "N m/rad", "Table I", "differential stiffness (= K_t)"),
    "tr.d_w": Param(305.6, "N m s/rad", "Table I", "differential damping (= d_t)", _NONNEG),
    "tr.J_w": Param(4.25e3, "kg m^2", "Table I", "equivalent inertia of the four wheels"),
    "tr.b_w": Param(24.0, "N m s/rad", "Table I", "wheel friction", _NONNEG),
    "tr.R_r": Param(0.58, "m", "Table I", "wheel radius"),
    "tr.K_v": Param(6.2e6, "N/m", "Table I", "tyre stiffness"),
    "tr.d_v": Param(284.5e3, "N s/m", "Table I", "tyre damping", _NONNEG),
    # gear ratios (R_q = 1/r forward, −1/r backward: notes §1)
    **{f"r_{k}f": Param(v, "", "Table I", f"forward gear {k} ratio")
       for k, v in zip((1, 2, 3, 4), (3.145, 1.984, 1.272, 0.936))},
    **{f"r_{k}b": Param(v, "", "Table I", f"backward gear {k} ratio")
       for k, v in zip((1, 2, 3), (3.251, 1.822, 0.945))},
    "shift_ramp": Param(0.4, "s", "notes §5.3", "duration of a same-direction gear shift", (0.0, 5.0)),
    # controllers (eqs. (8), (9), (11): K_I are integral times, notes §1)
    "K_P_ice": Param(220.0, "N m s/rad", "Table I", "ICE speed PI gain"),
    "K_I_ice": Param(1.87, "s", "Table I", "ICE speed PI integral time"),
    "K_P2": Param(35.0, "", "Table I", "EM2 torque PI gain"),
    "K_I2": Param(0.17, "s", "Table I", "EM2 torque PI integral time"),
    "K_P1": Param(80.75, "N m s/rad", "Table I", "EM1 speed PI gain"),
    "K_I1": Param(0.49, "s", "Table I", "EM1 speed PI integral time"),
    "tau_s": Param(3e-3, "s", "Table I", "vector control: current tracking time constant"),
    "ice_rate": Param(30.0, "rad/s^2", "design", "rate at which the ICE set point moves along the path"),
    "V_dc_ref": Param(750.0, "V", "paper", "DC-bus voltage held by the DC/DC converter"),
    "w_dc": Param(200.0, "rad/s", "design", "DC/DC voltage loop crossover"),
    "T_dc": Param(0.05, "s", "design", "DC/DC voltage PI integral time"),
    # strategy (notes §5.2)
    "V_s_min": Param(620.0, "V", "notes §5.2", "supercapacitor: MAX threshold"),
    "V_s_low": Param(670.0, "V", "notes §5.2", "supercapacitor: REQ threshold"),
    "V_s_ref": Param(700.0, "V", "notes §5.2", "supercapacitor: reference (back to OPT)"),
    "V_s_up": Param(730.0, "V", "notes §5.2", "supercapacitor: MIN threshold"),
    "V_s_full": Param(740.0, "V", "design", "supercapacitor: FULL threshold (the ICE to the "
                                            "path's zero-power end, charging stops)"),
    "brk.P_regen": Param(10e6, "W", "design", "regenerative power EM1 may send to the bus "
                                             "below st.V_max - brk.dV_regen: no limit of "
                                             "the store's (a gear shift brakes EM1's rotor "
                                             "with ~600 kW for a moment; the machine's own "
                                             "envelope is its limit)"),
    "brk.F_max": Param(250e3, "N", "design", "service brake force at the ground, at most "
                                              "(the same axle brakes as the conventional "
                                              "machine's, cv.F_b_max)"),
    "brk.tau": Param(0.05, "s", "design", "service brake actuation time constant "
                                          "(hydraulic wet brakes)", (1e-3, 1.0)),
    "brk.tau_blend": Param(0.1, "s", "design", "brake blending: the service brake takes "
                                              "the part of the braking EM1 cannot give "
                                              "slower than this (EM1 the faster part)",
                           (1e-3, 2.0)),
    "brk.dV_regen": Param(5.0, "V", "design", "regenerative braking fades out over this band "
                                              "below st.V_max (the service brake takes over)"),
    "Delta_T": Param(30.0, "s", "notes §5.2", "time to recharge in REQ"),
    "w_opt": Param(1306 * 2 * math.pi / 60, "rad/s", "paper", "Q_opt speed (1306 rpm)"),
    "w_min": Param(1050 * 2 * math.pi / 60, "rad/s", "notes §5.1", "Q_min speed (1050 rpm)"),
    "k1": Param(0.43e-3, "rad/s/W", "paper", "Q_req step 3 slope"),
    "k2": Param(93.16, "rad/s", "paper", "Q_req step 3 offset"),
    # initial state (paper Sec. IV)
    "V_s0": Param(700.0, "V", "paper", "initial supercapacitor voltage"),
    "V_dc0": Param(750.0, "V", "paper", "initial DC-bus voltage"),
    # load (notes §5.3)
    "C_rr": Param(0.03, "", "notes §5.3", "rolling-resistance coefficient", _NONNEG),
    "v_eps": Param(0.05, "m/s", "design", "speed scale of the rolling resistance's sign"),
    "pump_offset": Param(0.0, "W", "notes §5.3", "constant power added to the cycle's P_pp",
                         (-1e-300, 1e6)),
    # conventional wheel loader (hewl.conventional)
    # the engine's own inertia, the same in both machines (notes §5.1: ~2.7 kg m^2 for a
    # real 8.5 L diesel with the converter's impeller; the impeller is cv.J_imp)
    "ice.J_e": Param(2.5, "kg m^2", "notes §5.1", "engine crankshaft and flywheel inertia "
                                                  "(both machines; the hybrid's is on the "
                                                  "carrier, with pg.J_c)", _NONNEG),
    "cv.J_imp": Param(0.2, "kg m^2", "design", "converter impeller inertia (on the "
                                               "conventional engine's shaft)", _NONNEG),
    "cv.J_tu": Param(0.3, "kg m^2", "design", "converter turbine inertia"),
    "cv.J_tb": Param(0.2, "kg m^2", "design", "gearbox input inertia (behind the clutch)"),
    "cv.T_cl_max": Param(6000.0, "N m", "design", "transmission clutch capacity, engaged "
                                                  "(twice the converter's stall torque)"),
    "cv.w_eps_cl": Param(0.5, "rad/s", "design", "slip speed scale of the clutch torque"),
    "cv.inching": Param(1.0, "", "design", "1: the brake pedal's first part opens the "
                                           "transmission clutch (inching); 0: the clutch "
                                           "stays engaged and the brake works against the "
                                           "converter", (-0.5, 1.5), (0.0, 1.0)),
    "cv.u_inch": Param(0.2, "", "design", "inching: the first part of the brake pedal "
                                          "that opens the clutch before the brake acts",
                       (1e-3, 0.9)),
    "cv.w_eps": Param(1.0, "rad/s", "design", "speed scale of the gearbox loss's sign"),
    "cv.K_P_gov": Param(200.0, "N m s/rad", "design", "engine governor PI gain"),
    "cv.K_I_gov": Param(0.5, "s", "design", "engine governor PI integral time"),
    "cv.w_hi": Param(2100 * 2 * math.pi / 60, "rad/s", "notes §5.4",
                     "governor set point at full throttle (2100 rpm)"),
    "cv.w_work": Param(1800 * 2 * math.pi / 60, "rad/s", "notes §5.4",
                       "work-cycle engine speed for the hydraulics (1800 rpm)"),
    "cv.P_pp_idle": Param(8e3, "W", "notes §5.3", "pump power at rest (no hydraulic work)"),
    "cv.P_h": Param(30e3, "W", "design", "pump power from which the engine runs at w_work"),
    "cv.w_as_hi": Param(1200 * 2 * math.pi / 60, "rad/s", "design",
                        "anti-stall: pump power above idle is cut below this engine speed "
                        "(1200 rpm, the full-load torque peak of notes §5.1)"),
    "cv.w_as_lo": Param(1000 * 2 * math.pi / 60, "rad/s", "design",
                        "anti-stall: pump power above idle is fully cut at this speed"),
    "cv.K_P_drv": Param(2.0, "s/m", "design", "driver PI gain (throttle per m/s of error)"),
    "cv.K_I_drv": Param(1.0, "s", "design", "driver PI integral time"),
    "cv.F_b_max": Param(250e3, "N", "design", "service brake force at full pedal "
                                                   "(holds the converter at stall)"),
    "cv.v_eps_b": Param(0.02, "m/s", "design", "speed scale of the brake force's sign"),
    # mechanical losses, the same in both machines (docs/hewl.md, "Braking, traction,
    # losses, fair comparison"); mech_losses = 0 is the lossless variant of the paper
    "mech_losses": Param(1.0, "", "design", "1: gearbox/axle and pump-drive efficiencies and "
                                            "the fuel cut of a driven engine, in both "
                                            "machines; 0: lossless drives, no fuel cut",
                         (-0.5, 1.5), (0.0, 1.0)),
    "eta_gb": Param(0.92, "", "notes §5.4", "gearbox and axle efficiency (both machines)",
                    (0.5, 1.0 + 1e-12)),
    "gb.w_eps": Param(0.1, "rad/s", "design", "wheel-speed scale of the hybrid's axle loss "
                                              "sign"),
    "eta_pd_el": Param(0.90, "", "design", "hybrid: electric pump drive (motor and inverter, "
                                           "a 90 kW-class machine at part load, notes §5.5)",
                       (0.5, 1.0 + 1e-12)),
    "eta_pd_mech": Param(0.97, "", "design", "conventional: pump drive gear (power take-off, "
                                             "two spur stages at 0.985)", (0.5, 1.0 + 1e-12)),
    # traction (hewl.transmission, tyre="slip"): mu(s) = D sin(C atan(B s)), N = M_v g
    "tyre_slip": Param(1.0, "", "design", "1: the tyres' slip curve mu(s) (wheel spin "
                                          "possible); 0: Table I's linear tyre K_v, d_v",
                       (-0.5, 1.5), (0.0, 1.0)),
    "tr.mu_D": Param(0.65, "", "notes §5.6", "peak tyre-ground friction, earth and gravel "
                                             "(0.6-0.8; Wong: gravel 0.6, dry earth 0.68)",
                     (0.05, 1.5)),
    "tr.mu_C": Param(1.3, "", "design", "slip curve shape: sliding friction mu(1) = 0.92 D "
                                        "(Wong: gravel 0.55/0.6, dry earth 0.65/0.68)",
                     (1.0, 2.0)),
    "tr.mu_B": Param(17.4, "", "design", "slip curve stiffness: the peak at 15 % slip "
                                         "(tan(pi/(2C))/B), loose ground's 10-20 %"),
    "tyre.v_0": Param(0.5, "m/s", "design", "slip reference speed floor: the slip is in "
                                            "slip speed below it (at rest)"),
    # electric loss model (notes §5.5; hewl.plant.apply_loss_model, docs/hewl.md "Limits and
    # losses: electric"): on by default, loss_model=0 gives Table I's machines
    "loss_model": Param(1.0, "", "notes §5.5", "1: realistic machine, inverter and DC/DC "
                                                "losses and the supercapacitor's ESR; 0: "
                                                "Table I's machines, lossless DC/DC and store",
                        (-0.5, 1.5), (0.0, 1.0)),
    "loss.eta_em": Param(0.95, "", "notes §5.5", "machine + inverter best efficiency",
                         (0.5, 1.0)),
    "loss.T_em": Param(200.0, "N m", "design", "torque of the best-efficiency point"),
    "loss.w_em": Param(400.0, "rad/s", "design", "speed of the best-efficiency point"),
    "loss.eta_dcdc": Param(0.975, "", "design", "DC/DC efficiency at loss.P_dcdc and V_s_ref",
                           (0.5, 1.0)),
    "loss.P_dcdc": Param(100e3, "W", "design", "DC/DC throughput of loss.eta_dcdc"),
    "loss.R_esr": Param(20.2e-3, "Ohm", "notes §5.6", "supercapacitor ESR: 5 strings of 288 "
                                                      "3000 F cells (the st.V_max stack), "
                                                      "0.35 mOhm per cell",
                        _NONNEG),
    **dict(_limits()),
}


def defaults() -> dict[str, float]:
    """All default values by name (SI)."""
    return {k: float(p.value) for k, p in PARAMETERS.items()}


def check_value(name: str, value: float) -> float:
    """``value`` if ``name`` is a parameter and ``value`` lies in its bounds; else ValueError
    naming the parameter, the value and what is valid."""
    if name not in PARAMETERS:
        raise KeyError(f"unknown parameter {name!r}; " +
                       suggest(name, PARAMETERS, what="parameters"))
    lo, hi = PARAMETERS[name].bounds
    if not (math.isfinite(value) and lo < value < hi):
        unit = PARAMETERS[name].unit
        raise ValueError(f"{name} = {value:g} {unit} is outside ({lo:g}, {hi:g}) {unit}".strip())
    choices = PARAMETERS[name].choices
    if choices is not None and float(value) not in choices:
        raise ValueError(f"{name} is a switch: " + " or ".join(f"{c:g}" for c in choices) +
                         f", not {value:g}")
    return float(value)


def table(names: Mapping[str, Param] | None = None) -> list[tuple[str, str, str, str, str]]:
    """Rows ``(name, value, unit, source, meaning)`` for documentation and reports."""
    return [(k, f"{p.value:g}", p.unit, p.source, p.text)
            for k, p in (names or PARAMETERS).items()]
