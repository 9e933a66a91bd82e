"""Energy storage: supercapacitor, lossless DC/DC converter, DC bus and the pumps' load.

The paper's eq. (1), ``C_s V̇_s = Î_L`` and ``C_dc V̇_dc = I_EM2 − I_EM1 − I_L``, with the
converter's lossless balance ``V_s Î_L = V_dc I_L`` (notes §1). As a power-oriented graph
the converter is a gyrator between the two capacitors whose gain ``g(t) = I_L / V_s`` the
converter's control law sets: the bus then receives ``g V_s = I_L`` and the supercapacitor
gives ``g V_dc = Î_L``, and the block neither stores nor dissipates, which is exactly the
lossless converter. The pumps draw the equivalent current ``I_pp = P_pp / V_dc`` (a flow
source). Each machine's inverter joins the bus at a port (``em1``, ``em2``), with power
positive from the bus into the machine.

With ``losses=True`` (the loss model, notes §5.5) the converter gets an equivalent series
resistance ``R_L`` in the supercapacitor's current path, loss ``R_L Î_L²``: with
``Î_L = g V_dc`` this is the shunt conductance ``G_L(t) = R_L g(t)²`` on the bus, a
dissipative static block (power ``G_L V_dc² ≥ 0``) that the energy balance books like
every other loss; the converter's control drives ``G_L`` from its own ``g``.
"""

from __future__ import annotations

import pog

__all__ = ["storage", "PARAMETERS"]

PARAMETERS = {
    "C_s": ("F", "supercapacitor capacitance"),
    "C_dc": ("F", "DC-bus capacitance"),
}


def storage(name: str = "storage", *, machines: tuple[str, ...] = ("em2", "em1"),
            standalone: bool = False, losses: bool = False) -> pog.Graph:
    """Supercapacitor ``C_s`` (state ``V_s``), DC/DC gyrator ``g(t)``, DC bus ``C_dc`` (state
    ``V_dc``), pump current ``I_pp`` (input), and a port per machine. ``standalone=True``
    replaces the machine ports by current inputs ``I_<machine>`` (A, drawn from the bus).
    ``losses=True`` adds the converter's loss conductance ``G_L(t)`` (S) on the bus."""
    g = pog.Graph(name, description="supercapacitor, DC/DC converter and DC bus (eq. (1))")
    for pname, (unit, text) in PARAMETERS.items():
        g.parameter(pname, None, unit=unit, description=text)
    g.parameter("g_L", time_varying=True,
                description="DC/DC gyration gain I_L/V_s set by the converter's control")
    g.add(pog.Capacitor("Cs", "C_s", state="V_s", description="supercapacitor"),
          pog.Gyrator("DCDC", "g_L", description="lossless DC/DC converter"),
          pog.Capacitor("Cdc", "C_dc", state="V_dc", description="DC-bus capacitor"),
          pog.FlowSource("pumps", input="I_pp", description="pumps' equivalent current"))
    g.chain("Cs", "DCDC", "Cdc", "pumps")
    if losses:
        g.parameter("G_L", time_varying=True,
                    description="DC/DC loss conductance R_L g_L^2 (loss R_L I_s^2)")
        g.add(pog.Resistor("DCDC_loss", "G_L", description="DC/DC converter losses"))
        g.connect("Cdc", "DCDC_loss")
    for mach in machines:
        if standalone:
            g.add(pog.FlowSource(mach, input=f"I_{mach}", description=f"{mach} DC current"))
        else:
            g.add(pog.Port(mach, description=f"{mach} inverter"))
        g.connect("Cdc", mach)
    return g
