"""Each HEWL subsystem on its own, with Table I's values, for ``hewl equations``.

``pmsm`` (the d-q model of Sec. II-A with voltage and load-torque inputs), ``storage``
(eq. (1) with the lossless DC/DC converter; machine currents as inputs), ``planetary``
(eq. (2); reduced: eq. (4)), ``transmission`` (Fig. 5 driven by a ring torque; reduced: the
gearbox spring rigid), ``full`` (the joined plant; reduced: its elastic variant).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import pog
from pog.names import suggest

from .params import defaults

__all__ = ["subsystem_model", "SUBSYSTEMS"]

SUBSYSTEMS = ("pmsm", "storage", "planetary", "transmission", "full")


def _apply(graph: pog.Graph, values: Mapping[str, float], prefix: str) -> None:
    for name, p in graph.parameters.items():
        key = f"{prefix}{name}"
        if not p.time_varying and key in values:
            graph.set_value(name, values[key])


def _overrides(model_parameters: Mapping[str, pog.Parameter],
               pairs: Sequence[str] | Mapping[str, float] | None) -> dict[str, float]:
    """``NAME=VALUE`` pairs checked against the subsystem's own parameter names."""
    from pog.units import to_si

    if not pairs:
        return {}
    if isinstance(pairs, Mapping):
        items = list(pairs.items())
    else:
        items = []
        for item in pairs:
            if "=" not in item:
                raise pog.ParameterError(f"--set {item!r}: expected NAME=VALUE", where=item)
            k, v = item.split("=", 1)
            items.append((k.strip(), v.strip()))
    out = {}
    for k, v in items:
        if k not in model_parameters:
            raise pog.ParameterError(f"--set: unknown parameter {k!r} of this subsystem",
                                     where=k, hint=suggest(k, model_parameters,
                                                           what="parameters", shown=20))
        # a unit must have the dimension of the one the subsystem declares for k
        out[k] = (to_si(v, where=f"--set {k}", expect=model_parameters[k].unit or None,
                        name=k) if isinstance(v, str) else float(v))
    return out


def subsystem_model(name: str, *, reduced: bool = False,
                    overrides: Sequence[str] | Mapping[str, float] | None = None,
                    check_geometry: bool = True) -> pog.Model:
    """The POG model of one subsystem (see the module docstring). ``check_geometry=False``
    accepts radii that violate the planetary set's geometry (Table I's ``r_c = 7.5 cm``)."""
    from pog.reduce import reduce_rigid

    vals = defaults()
    if name == "planetary":
        from .planetary import planetary_gear_set, planetary_model

        extra = _overrides(planetary_gear_set().graph().parameters, overrides)
        return planetary_model(extra, reduced=reduced, check_geometry=check_geometry)
    if name == "full":
        from .plant import plant_graph, plant_model

        if reduced:
            return plant_model("elastic", _scoped(overrides))
        g = plant_graph()
        vals.update(_scoped(overrides))
        for pname, p in g.parameters.items():
            if not p.time_varying and pname in vals:
                g.set_value(pname, vals[pname])
        return pog.derive(g)
    if name == "pmsm":
        from .pmsm import pmsm
        g = pmsm()
        _apply(g, vals, "em2.")
    elif name == "storage":
        from .storage import storage
        g = storage(standalone=True)
        _apply(g, vals, "st.")
    elif name == "transmission":
        from .transmission import transmission
        g = transmission(standalone=True)
        _apply(g, vals, "tr.")
        g.set_value("J_r", vals["pg.J_r"])
    else:
        raise pog.ModelError(f"unknown subsystem {name!r}", where=name,
                             hint="use one of " + ", ".join(SUBSYSTEMS))
    for k, v in _overrides(g.parameters, overrides).items():
        g.set_value(k, v)
    model = pog.derive(g)
    if reduced and name == "transmission":
        return reduce_rigid(model, ["Kt"], keep=["w_r"], name="transmission_rigid")
    return model


def _scoped(overrides) -> dict[str, float]:
    from .simulation import parse_overrides

    if isinstance(overrides, Mapping):
        return dict(overrides)
    return parse_overrides(list(overrides or []))
