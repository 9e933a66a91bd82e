"""The LaTeX of each HEWL subsystem with the reference paper's equation numbers.

``planetary`` is eq. (2); reduced, it is eq. (3) (``x = T1 x1`` with ``Q1``), eq. (4) (the
rigid model) and eq. (5) (the steady-state torque relations ``Q1ᵀ T = 0`` with
``T_p = T_a = 0``); ``storage`` is eq. (1). The PMSM (Sec. II-A) and the transmission
(Fig. 5) have no number in the paper.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import sympy as sp

import pog
from pog.export import latex_expression

from .subsystems import subsystem_model

__all__ = ["subsystem_latex", "TITLES"]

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
