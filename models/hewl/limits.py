"""The electric envelopes of the HEWL (``lim.*`` in :mod:`hewl.params`) and the check of a
run against them.

* a machine's torque envelope, ``T_lim(w) = min(T_max, K_q I_inv, P_max/|w|)`` (N m): the
  peak torque (or what the inverter's current gives through the torque constant) up to the
  base speed ``w_b = P_max/min(T_max, K_q I_inv)``, constant power above; its maximum speed
  ``lim.w_em*`` (rad/s);
* the inverter's phase-current amplitude ``|I_dq| = √(I_d² + I_q²) ≤ lim.I_inv`` (A);
* the DC/DC converter's power ``|V_dc I_L| ≤ lim.P_dcdc`` (W) and its inductor current,
  which is the supercapacitor's, ``|Î_L| ≤ lim.I_dcdc`` and ``≤ lim.I_s`` (A).

:func:`envelope_check` reads them off the result columns (``results.csv``): each quantity's
peak, its limit and their ratio (≤ 1 inside the envelope).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

__all__ = ["MACHINES", "em_torque_limit", "machine_envelope", "envelope_check"]

#: the electric machines, by parameter prefix
MACHINES = ("em1", "em2")


def machine_envelope(values: Mapping[str, float], em: str) -> tuple[float, float, float]:
    """``(T0, P_max, w_max)`` of machine ``em``: the torque below the base speed
    ``T0 = min(lim.T_em, K_q lim.I_inv)`` (N m), the peak power (W), the maximum speed
    (rad/s)."""
    T0 = min(values[f"lim.T_{em}"], values[f"{em}.K_q"] * values["lim.I_inv"])
    return T0, values[f"lim.P_{em}"], values[f"lim.w_{em}"]


def em_torque_limit(w, values: Mapping[str, float], em: str):
    """``T_lim(w) = min(T0, P_max/|w|)`` (N m) of machine ``em`` at the speed(s) ``w``
    (rad/s), :func:`machine_envelope`; the same law as the controllers' saturation (whose
    ``max(|w|, 1 rad/s)`` changes nothing below the base speed)."""
    T0, P, _ = machine_envelope(values, em)
    return np.minimum(T0, P / np.maximum(np.abs(np.asarray(w, dtype=float)), 1.0))


def envelope_check(c: Mapping[str, np.ndarray], values: Mapping[str, float]
                   ) -> dict[str, dict[str, Any]]:
    """Every electric envelope against the columns ``c`` of a run: name → ``{"peak",
    "limit", "ratio", "unit"}`` with ``ratio`` the largest of |quantity|/limit over the run
    (the torque's against the speed-dependent ``T_lim(w)``, its ``limit`` at that sample;
    ``peak`` the value there)."""
    out: dict[str, dict[str, Any]] = {}

    def put(name, q, lim, unit):
        q = np.abs(np.asarray(q, dtype=float))
        lim = np.broadcast_to(np.asarray(lim, dtype=float), q.shape)
        r = q / lim
        i = int(np.argmax(r))
        out[name] = {"peak": float(q[i]), "limit": float(lim[i]), "ratio": float(r[i]),
                     "unit": unit}

    for em in MACHINES:
        _, _, w_max = machine_envelope(values, em)
        put(f"T_{em}", c[f"T_{em}"], em_torque_limit(c[f"w_{em}"], values, em), "N m")
        put(f"w_{em}", c[f"w_{em}"], w_max, "rad/s")
        put(f"I_{em}", c[f"I_{em}"], values["lim.I_inv"], "A")
    put("P_dcdc", c["V_dc"] * c["I_L"], values["lim.P_dcdc"], "W")
    put("I_dcdc", c["I_s"], values["lim.I_dcdc"], "A")
    put("I_s", c["I_s"], values["lim.I_s"], "A")
    return out
