"""The LaTeX of each HEWL subsystem with the reference paper's equation numbers.

``planetary`` is eq. (2); reduced, it is eq. (3) (``x = T1 x1`` with ``Q1``), eq. (4) (the
rigid model) and eq. (5) (the steady-state torque relations ``Q1ᵀ T = 0`` with
``T_p = T_a = 0``); ``storage`` is eq. (1). The PMSM (Sec. II-A) and the transmission
(Fig. 5) have no number in the paper. ``control`` is the energy management and the
controllers of Sec. III, eqs. (7)-(11), written from the closed loop's own blocks
(:mod:`hewl.control`, :meth:`pog.blocks.Block.latex`), so that they are the laws simulated.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import sympy as sp

import pog
from pog.export import latex_expression
from pog.export.latex import PREAMBLE, wrap

from .subsystems import subsystem_model

__all__ = ["subsystem_latex", "controllers_latex", "TITLES", "CONTROL_NAMES"]

#: (subsystem, reduced) → the paper's name for it
TITLES = {
    ("pmsm", False): "PMSM (EM1, EM2) in d-q frame, Sec. II-A",
    ("storage", False): "Supercapacitor, DC/DC converter and DC bus, eq. (1)",
    ("planetary", False): "Planetary gear set, elastic: eq. (2)",
    ("planetary", True): "Planetary gear set, rigid: eqs. (3)-(5)",
    ("transmission", False): "Transmission and vehicle, Fig. 5",
    ("transmission", True): "Transmission with a rigid gearbox",
    ("full", False): "The joined plant",
    ("full", True): "The joined plant, elastic driveline",
    ("control", False): "Energy management and control, eqs. (7)-(11)",
}

#: the paper's symbols for the closed loop's signals, gains and modes (Sec. III)
CONTROL_NAMES = {
    "mode": "Q", "st.V_s": "V_{s}", "OPT": "Q_{opt}", "REQ": "Q_{req}", "MAX": "Q_{max}",
    "MIN": "Q_{min}", "V_min": "V_{s_{min}}", "V_low": "V_{s_{low}}", "V_ref": "V_{s_{ref}}",
    "V_up": "V_{s_{up}}", "FULL": "Q_{full}", "V_full": "V_{s_{full}}",
    "T_ice_min": "-T_{f}(\\omega_{ice})",
    "ice_pi": "T_{ice}", "w_ice_des": "\\omega_{ice_{des}}", "w_ice": "\\omega_{ice}",
    "ice_pi.K_P": "K_{P_{ice}}", "ice_pi.K_I": "K_{I_{ice}}",
    "T_ice_max": "T_{ice_{max}}(\\omega_{ice})",
    "T_em2_des": "T_{EM2_{des}}", "T_ice_des": "T_{ice_{des}}",
    "T_em2_des.K_P": "K_{P_{2}}", "T_em2_des.K_I": "K_{I_{2}}",
    "w_em1_des": "\\omega_{EM1_{des}}", "v_des": "v_{des}", "R_q": "R_{q}(t)",
    "tr.R_d": "R_{d}", "tr.R_r": "R_{r}", "pg.r_a1": "r_{a1}", "pg.r_a2": "r_{a2}",
    "pg.r_r2": "r_{r2}", "pg.r_m": "r_{m}",
    "T_em1_des": "T_{EM1_{des}}", "w_em1": "\\omega_{EM1}",
    "T_em1_des.K_P": "K_{P_{1}}", "T_em1_des.K_I": "K_{I_{1}}",
    # the machines' envelopes (hewl.limits) and EM1's speed within its maximum
    "T_em2_max": "T_{EM2_{lim}}(\\omega_{EM2})", "T_em2_min": "-T_{EM2_{lim}}(\\omega_{EM2})",
    # PI (11) saturates on what EM1 and the service brake give together (hewl.control)
    "T_drv_max": "T_{drv_{max}}(\\omega_{EM1})", "T_drv_min": "T_{drv_{min}}(\\omega_{EM1})",
    "w_em1_cmd": "\\omega_{EM1_{des}}",
}
_TAGS = {("storage", False): {"model": "1"}, ("planetary", False): {"model": "2"},
         ("planetary", True): {"transformation": "3", "model": "4"}}


def _steady_state(model: pog.Model) -> list[tuple[str, str, str | None]]:
    """Eq. (5): ``B1 u = Q1ᵀ T = 0`` with no torque on the planet and on gear a."""
    from .planetary import UNLOADED

    zero = {u: 0 for u in model.inputs if str(u) in {f"T_{b}" for b in UNLOADED}}
    rows = [sp.expand(e.xreplace(zero)) for e in sp.Matrix(model.B) * sp.Matrix(model.inputs)]
    eqs = ", \\qquad ".join(latex_expression(model, sp.Eq(r, 0)) for r in rows if r != 0)
    return [("At steady state with the dissipation neglected, $\\mathbf{Q}_{1}^{\\top}"
             "\\mathbf{T} = \\mathbf{0}$; with $T_{p} = T_{a} = 0$ (no torque on the planet "
             "and on gear a):", eqs, "5")]


def subsystem_latex(name: str, *, reduced: bool = False,
                    overrides: Sequence[str] | Mapping[str, float] | None = None,
                    check_geometry: bool = True, standalone: bool = False) -> str:
    """The LaTeX of subsystem ``name`` (see :func:`hewl.subsystems.subsystem_model`), with
    the paper's equation numbers; ``standalone`` gives a complete document."""
    model = subsystem_model(name, reduced=reduced, overrides=overrides,
                            check_geometry=check_geometry)
    key = (name, bool(reduced))
    extra = _steady_state(model) if key == ("planetary", True) else []
    return model.to_latex(standalone=standalone, tags=_TAGS.get(key, {}), extra=extra,
                          title=TITLES.get(key))


def _controllers() -> list[tuple[str, str, object]]:
    """(tag, heading, block) of Sec. III, built as the closed loop builds them."""
    from .control import (em1_speed_pi, em1_speed_reference, em2_torque_pi, ice_speed_pi,
                          rule_seven)
    from .params import defaults
    from .simulation import strategy_from

    v = defaults()
    return [("7", "Rule (7): the ICE operating point from the supercapacitor voltage",
             rule_seven(strategy_from(v), v["V_s0"])),
            ("8", "ICE speed control, eq. (8)", ice_speed_pi(v)),
            ("9", "EM2 torque control, eq. (9)", em2_torque_pi(v)),
            ("10", "EM1 speed reference, eq. (10)", em1_speed_reference()),
            ("11", "EM1 speed control, eq. (11)", em1_speed_pi(v))]


def _names(block) -> dict[str, str]:
    """:data:`CONTROL_NAMES`, with rule (7)'s thresholds by their level (``V_s,min``...)."""
    from .control import RULE7

    names = dict(CONTROL_NAMES)
    if getattr(block, "name", "") == "mode":
        for k, (_, _, level, _) in enumerate(RULE7):
            names[f"mode.threshold{k}"] = CONTROL_NAMES[level]
    return names


_NOTES = {
    "7": (r"Each mode is held until its transition fires (listed by priority); the mode's "
          r"set point $(\omega_{ice_{des}}, T_{ice_{des}}) = Q$ on the minimum specific "
          r"consumption path, eq.~(6), is approached at a limited rate. Thresholds: "
          r"$V_{s_{min}} < V_{s_{low}} < V_{s_{ref}} < V_{s_{up}}$."),
    "8": r"Unsaturated; with the full-load clamp and back-calculation anti-windup:",
    "9": (r"Unsaturated; with EM2's envelope $T_{EM2_{lim}}(\omega) = \min(T_{0}, "
          r"P_{max}/|\omega|)$ and back-calculation anti-windup:"),
    "11": (r"The reference of (10) is held within EM1's maximum speed "
           r"$\omega_{EM1_{max}}$. Unsaturated; with EM1's envelope and back-calculation "
           r"anti-windup:"),
    "10": (r"Wherever $|R_{q}| \ge 0.05$ (every gear: $|R_{q}| \ge 0.3$), this is $\omega_{r_{des}} "
           r"\frac{r_{a2} r_{r2}}{r_{a1} r_{m}}$ with the desired ring speed "
           r"$\omega_{r_{des}} = \frac{v_{des} R_{d}}{R_{r} R_{q}(t)}$; through "
           r"$R_{q} = 0$ (a shuttle shift at standstill) it is taken linear in $R_{q}$."),
}


def controllers_latex(*, standalone: bool = False) -> str:
    """Sec. III's rule (7) and controllers (8)-(11) as LaTeX, each numbered as in the
    paper, from the blocks of :func:`hewl.control.closed_loop`: the first line of a
    block's law is the numbered equation, the rest (a PI's clamp and anti-windup) follow
    unnumbered."""
    parts = [f"% {TITLES[('control', False)]}, written by hewl; needs {PREAMBLE}"]
    for tag, heading, block in _controllers():
        lines = block.latex(_names(block))
        (lhs, rhs), rest = lines[0], lines[1:]
        parts.append(rf"\paragraph{{{heading}}}")
        parts.append(f"\\begin{{equation}}\n{lhs} = {rhs} \\tag{{{tag}}}\n\\end{{equation}}")
        if tag in _NOTES:
            parts.append(_NOTES[tag])
        if rest:
            body = " \\\\\n".join(f"{a} &= {b}" for a, b in rest)
            parts.append(f"\\begin{{align*}}\n{body}\n\\end{{align*}}")
    body = wrap("\n".join(parts)) + "\n"
    if not standalone:
        return body
    return ("\\documentclass{article}\n" + PREAMBLE + "\n\\begin{document}\n"
            + rf"\section*{{{TITLES[('control', False)]}}}" + "\n" + body
            + "\\end{document}\n")
