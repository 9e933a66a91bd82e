"""The HEWL planetary gear set (the paper's Sec. II-B, Fig. 3), built from its radius matrix.

Six bodies: carrier ``c`` (the ICE), planet ``p``, sun ``s`` (EM2), ring ``r`` (inner teeth
``r_r1`` on the planet, outer teeth ``r_r2`` on gear ``a``; the transmission), gear ``a``
(``r_a1`` on the ring, ``r_a2`` on gear ``m``) and gear ``m`` (EM1). Four meshes: sun–planet
``ps``, planet–ring ``pr`` (internal), ring–gear a ``ra`` and gear a–gear m ``am``. The
planet's axis distance is the paper's ``r_c``, so that :meth:`pog.reduce.GearSet.radius_matrix`
is the printed ``R``::

    R = [[r_c, −r_p, −r_s,  0,     0,     0  ],
         [r_c,  r_p,  0,   −r_r1,  0,     0  ],
         [0,    0,    0,   −r_r2, −r_a1,  0  ],
         [0,    0,    0,    0,    −r_a2, −r_m]]

The elastic model is eq. (2) with ``L = diag(J, K⁻¹)`` (notes §1); its rigid reduction
keeping ``w_c`` and ``w_r`` is eq. (4) with ``Q1`` of eq. (3) and the torque relations (5).

Values come from :mod:`hewl.params` (``pg.*``). This standalone set is the paper's: the
machines' rotor inertias are part of the gears, ``J_s = 0.67e-3 + J_M`` and
``J_m = 0.45e-3 + J_M`` (Table I; ``J_M`` from ``em2.J_M``, ``em1.J_M``). ``r_c`` defaults to
7.6 cm (notes §1): Table I prints 7.5 cm, which contradicts ``r_c = r_p + r_s`` and is
reported as inconsistent geometry unless the check is switched off.
"""

from __future__ import annotations

from typing import Any, Mapping

import pog
from pog.reduce import GearSet

__all__ = ["planetary_gear_set", "planetary_model", "planetary_values", "BODIES", "MESHES",
           "KEEP", "UNLOADED"]

BODIES = ("c", "p", "s", "r", "a", "m")
MESHES = ("ps", "pr", "ra", "am")
#: the paper's independent speeds of the rigid model, eq. (3)
KEEP = ("c", "r")
#: bodies with no torque applied in the HEWL (eq. (5): T_p = T_a = 0)
UNLOADED = ("p", "a")

_RADII = ("r_c", "r_p", "r_s", "r_r1", "r_r2", "r_a1", "r_a2", "r_m")
_DESCRIPTIONS = {
    "c": "carrier (ICE)", "p": "planet", "s": "sun gear (EM2, rotor included)",
    "r": "ring gear (transmission)", "a": "gear a", "m": "gear m (EM1, rotor included)",
}


def planetary_values() -> dict[str, tuple[float, str, str]]:
    """The set's parameters: name → (SI value, unit written, description), from
    :mod:`hewl.params`; radii are written in cm as in Table I."""
    from .params import PARAMETERS

    out: dict[str, tuple[float, str, str]] = {}
    for key, p in PARAMETERS.items():
        if not key.startswith("pg."):
            continue
        name = key[3:]
        if name == "K_sh":
            continue  # the rotor shafts belong to the joined plant, not to this set
        unit = "cm" if name in _RADII else ""
        out[name] = (float(p.value), unit, f"{p.text} [{p.source}]")
    # the standalone set carries the machines' rotors in its gears (Table I)
    for gear, machine in (("J_s", "em2.J_M"), ("J_m", "em1.J_M")):
        base, rotor = PARAMETERS[f"pg.{gear}"], PARAMETERS[machine]
        out[gear] = (float(base.value) + float(rotor.value), "",
                     f"{base.text} plus the rotor inertia {machine} = {rotor.value:g} kg m^2 "
                     "[Table I]")
    return out


def planetary_gear_set(values: Mapping[str, Any] | None = None, *,
                       check_geometry: bool | str = True) -> GearSet:
    """The paper's planetary gear set as a :class:`pog.reduce.GearSet`.

    ``values`` overrides parameters by name (SI numbers, or text with a unit such as
    ``"7.5 cm"``); the scoped names of :mod:`hewl.params` (``pg.r_c``) are accepted too.
    Unknown names raise :class:`pog.ParameterError`.
    """
    gs = GearSet("planetary", check_geometry=check_geometry,
                 description="planetary gear set of the paper's Fig. 3")
    for name, (value, unit, text) in planetary_values().items():
        if unit == "cm":
            gs.parameter(name, f"{value * 100:.12g} cm", description=text)
        else:
            gs.parameter(name, value, description=text)
    for key, v in (values or {}).items():
        name = key[3:] if isinstance(key, str) and key.startswith("pg.") else key
        gs.set_value(name, v)
    gs.carrier("c", description=_DESCRIPTIONS["c"], state="w_c")
    gs.planet("p", carrier="c", arm="r_c", description=_DESCRIPTIONS["p"], state="w_p")
    gs.sun("s", description=_DESCRIPTIONS["s"], state="w_s")
    gs.ring("r", radii=["r_r1", "r_r2"], description=_DESCRIPTIONS["r"], state="w_r")
    gs.gear("a", radii=["r_a1", "r_a2"], description=_DESCRIPTIONS["a"], state="w_a")
    gs.gear("m", description=_DESCRIPTIONS["m"], state="w_m")
    # row signs as printed in the paper
    gs.mesh("ps", "p", "s", sign=-1)
    gs.mesh("pr", "p", "r", internal=True, radii={"r": "r_r1"})
    gs.mesh("ra", "r", "a", radii={"r": "r_r2", "a": "r_a1"}, sign=-1)
    gs.mesh("am", "a", "m", radii={"a": "r_a2"}, sign=-1)
    return gs


def planetary_model(values: Mapping[str, Any] | None = None, *, reduced: bool = False,
                    check_geometry: bool | str = True) -> pog.Model:
    """Eq. (2) (elastic, 10 states) or, with ``reduced``, eq. (4) (rigid, states ``w_c``,
    ``w_r``) of the HEWL planetary gear set."""
    gs = planetary_gear_set(values, check_geometry=check_geometry)
    if reduced:
        return gs.reduced(list(KEEP))
    return gs.model()
