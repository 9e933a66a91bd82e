"""The whole HEWL plant as one power-oriented graph, and its reductions.

Fig. 2 of the paper joins, through power sections: EM2 (on the sun) and EM1 (on gear m),
each with its inverter on the DC bus; the supercapacitor behind the DC/DC converter; the
ICE on the carrier; the planetary gear set; and, on the ring, the transmission and vehicle.
Here each subsystem is its own graph (:mod:`hewl.pmsm`, :mod:`hewl.storage`,
:mod:`hewl.planetary`, :mod:`hewl.transmission`) and :func:`plant_graph` joins them at
their ports.

The joined graph is fully elastic: every gear mesh is a spring (with its damper) and each
machine's rotor sits on its gear through a stiff shaft. :func:`plant_model` derives it and
removes the stiff modes by exact rigid reductions (:func:`pog.reduce.reduce_rigid`):

* ``"elastic"`` (default): the meshes and rotor shafts are rigid (the rotor inertia lumps
  into its gear, ``J_s = 0.67e-3 + J_M`` as Table I writes it; the paper's reduced planetary
  model, eq. (4), keeps ``w_c`` and ``w_r``); ``K_t``, ``K_w`` and ``K_v`` stay elastic;
* ``"rigid"``: also the gearbox spring ``K_t`` with the transmission shaft (a mode near
  ``1.6·10⁵ rad/s``), through the time-varying ratio ``R_q(t)``: the reduction's ``T1(t)``
  brings the ``−T1ᵀ L Ṫ1`` term.
"""

from __future__ import annotations

import functools
from typing import Mapping

import pog
import pog.compile

from .pmsm import pmsm
from .storage import storage
from .transmission import transmission

__all__ = ["plant_graph", "planetary_graph", "plant_model", "plant_source", "apply_loss_model",
           "plant_values", "tyre_of", "join_mechanics", "OUTPUTS", "STIFF_ELEMENTS", "KINDS"]

#: the model variants of :func:`plant_model`
KINDS = ("elastic", "rigid")
#: elastic elements removed in every variant: the gear meshes and the rotor shafts
STIFF_ELEMENTS = ("pg.Kps", "pg.Kpr", "pg.Kra", "pg.Kam", "pg.Ksh2", "pg.Ksh1")

#: the paper's radius matrix R (eq. after (2)), row by row: mesh → {body: coefficient}
RADIUS_ROWS = {
    "ps": {"c": "r_c", "p": "-r_p", "s": "-r_s"},
    "pr": {"c": "r_c", "p": "r_p", "r": "-r_r1"},
    "ra": {"r": "-r_r2", "a": "-r_a1"},
    "am": {"a": "-r_a2", "m": "-r_m"},
}

#: the plant's named outputs (display name → expression in the joined graph's names)
OUTPUTS = {
    "w_ice": "pg.w_c",
    "w_em2": "em2.w_m",
    "w_em1": "em1.w_m",
    "w_r": "pg.w_r",
    "w_s": "pg.w_s",
    "w_p": "pg.w_p",
    "w_a": "pg.w_a",
    "w_m": "pg.w_m",
}


def planetary_graph(*, standalone: bool = False) -> pog.Graph:
    """The paper's planetary gear set, eq. (2), with one block per body and per mesh.

    Bodies ``c, p, s, r, a, m``: inertias ``J_b`` (states ``w_b``) with bearing frictions
    ``b_b``. Mesh ``k``: a spring ``K_k`` (state ``F_k``, the mesh force) with its damping
    ``b_k`` in parallel, fed by the bodies through connection blocks of gains ``R[k, b]``, so
    that the spring integrates ``R w`` and each body receives ``−Rᵀ F``. Ports: ``ice``
    (carrier), ``ring``, and ``em2``/``em1``: the machines' rotors join the sun and gear m
    through stiff shafts ``K_sh`` (removed by the rigid reduction).

    ``standalone=True`` gives the paper's eq. (2) itself: a torque input ``T_b`` on every
    body (``u = T``), no ports and no shafts (the rotors are then inside ``J_s`` and ``J_m``,
    as Table I writes them).
    """
    g = pog.Graph("planetary", description="planetary gear set of the paper's Fig. 3")
    for b in "cpsram":
        g.add(pog.Inertia(b, f"J_{b}", state=f"w_{b}", description=f"body {b}"),
              pog.Damper(f"b{b}", f"b_{b}", description=f"bearing friction of {b}"))
        g.connect(b, f"b{b}")
    for k, row in RADIUS_ROWS.items():
        g.add(pog.Spring(f"K{k}", f"K_{k}", state=f"F_{k}", description=f"mesh {k}"),
              pog.Damper(f"d{k}", f"b_{k}", description=f"mesh {k} damping"))
        for b, r in row.items():
            g.add(pog.Transformer(f"R{k}{b}", r, description=f"R[{k}, {b}]"))
            g.chain(b, f"R{k}{b}", f"K{k}")
            g.connect(f"R{k}{b}", f"d{k}")
    if standalone:
        for b in "cpsram":
            g.add(pog.EffortSource(f"T{b}", input=f"T_{b}", description=f"torque on {b}"))
            g.connect(f"T{b}", b)
        return g
    g.add(pog.Port("ice"), pog.Port("ring"), pog.Port("em2"), pog.Port("em1"),
          pog.Spring("Ksh2", "K_sh", state="T_sh2", description="EM2 rotor shaft"),
          pog.Spring("Ksh1", "K_sh", state="T_sh1", description="EM1 rotor shaft"))
    g.connect("ice", "c")
    g.connect("r", "ring")
    g.chain("em2", "Ksh2", "s")
    g.chain("em1", "Ksh1", "m")
    return g


def plant_graph(planetary: pog.Graph | None = None, *, losses: bool = False,
                tyre: str = "linear") -> pog.Graph:
    """The joined, fully elastic HEWL graph.

    ``planetary`` is the planetary gear set's graph with ports ``ice`` (carrier),
    ``em2`` (sun, through EM2's shaft), ``em1`` (gear m, through EM1's shaft) and ``ring``.
    Inputs of the result: the ICE torque ``T_ice`` (N m), the pumps' current ``I_pp`` (A),
    the load force ``F_l`` (N), the service brake's torque ``T_b`` (N m, on the wheels,
    opposing their rotation) and the gearbox and axle loss torque ``T_gl``
    (N m, on the wheels' shaft: ``(1 − η_gb)|T_w|``, set by the control). Time-varying parameters: the inverters' modulations
    ``em2.m_d``, ``em2.m_q``, ``em1.m_d``, ``em1.m_q``, the DC/DC gain ``st.g_L``, the gear
    ratio ``tr.R_q`` and the vehicle mass ``tr.M_v``: the controllers and the cycle drive them.
    ``losses=True``: also the DC/DC converter's loss conductance ``st.G_L``
    (:func:`hewl.storage.storage`). ``tyre``: the tyres of
    :func:`hewl.transmission.transmission` (``"slip"``: the traction curve, with the
    modulation ``tr.v_s``).
    """
    g = pog.Graph("hewl", description="power-split hybrid electric wheel loader (Fig. 2)")
    g.include(pmsm(standalone=False), "em2")
    g.include(pmsm(standalone=False), "em1")
    g.include(storage(losses=losses), "st")
    g.include(planetary if planetary is not None else planetary_graph(), "pg")
    g.include(transmission(tyre=tyre), "tr")
    g.join("st.em2", "em2.dc")
    g.join("st.em1", "em1.dc")
    join_mechanics(g)
    # the same service brake and gearbox/axle loss as the conventional loader's
    # (hewl.conventional): effort sources the control drives, so their work is booked
    g.add(pog.EffortSource("brake", input="T_b", description="service brake (wheels)"),
          pog.EffortSource("gb_loss", input="T_gl", description="gearbox and axle losses"))
    g.connect("tr.Jw", "brake")
    g.connect("tr.Jw", "gb_loss")
    for name, expr in OUTPUTS.items():
        g.output(name, expr)
    return g


def join_mechanics(g: pog.Graph) -> None:
    """Join, in a graph that includes the planetary set as ``pg``, the transmission as
    ``tr`` and the machines' rotors as ``em2``, ``em1`` (each with a port ``shaft``): the
    rotors to the sun and gear m, the ring to the transmission, and the engine torque
    ``T_ice`` (an input, N m) to the carrier."""
    g.join("em2.shaft", "pg.em2")
    g.join("em1.shaft", "pg.em1")
    g.join("pg.ring", "tr.ring")
    g.add(pog.EffortSource("ice", input="T_ice", description="engine torque"),
          pog.Port("ice_port"))
    g.connect("ice", "ice_port")
    g.join("ice_port", "pg.ice")


def plant_model(kind: str = "elastic", values: dict[str, float] | None = None):
    """The derived and reduced HEWL plant (see the module docstring for the variants),
    with parameter values from ``values`` (by name, SI; default :func:`hewl.params.defaults`).

    Returns a :class:`pog.reduce.ReducedModel`; its report says what was removed.
    """
    return plant_source(kind, values).model()


def plant_source(kind: str = "elastic", values: dict[str, float] | None = None):
    """The plant of :func:`plant_model` before its derivation, as a
    :class:`pog.compile.ModelSource`: its graph with the values set, and the reduction as
    its recipe, so that a compiled model of it is found in the cache without deriving it
    (:meth:`ModelSource.model` derives and reduces it)."""
    from .params import defaults

    if kind not in KINDS:
        raise pog.ModelError(f"unknown model variant {kind!r}", where="--model",
                             hint="use " + " or ".join(KINDS))
    vals = plant_values({**defaults(), **(values or {})})
    losses = bool(vals.get("loss_model", 0.0))
    g = plant_graph(losses=losses, tyre=tyre_of(vals))
    for name in g.parameters:
        if name in vals and not g.parameters[name].time_varying:
            g.set_value(name, vals[name])
    elements = list(STIFF_ELEMENTS) + (["tr.Kt"] if kind == "rigid" else [])
    keep = ["pg.w_c", "pg.w_r"]
    # keep names the states, so the reduction's choice does not depend on values
    return pog.compile.ModelSource(
        g, functools.partial(_derive_reduced, vals=vals, elements=elements, keep=keep,
                             name=f"hewl_{kind}"),
        recipe=("hewl plant", kind, losses, elements, keep), name=f"hewl_{kind}",
        values=vals)


def _derive_reduced(g: pog.Graph, *, vals: Mapping[str, float], elements: list[str],
                    keep: list[str], name: str):
    """Derive ``g``, give the parameters it declares only implicitly their ``vals``, reduce
    the ``elements`` rigidly keeping ``keep``, and add the ring torque output."""
    from pog.reduce import reduce_rigid

    full = pog.derive(g)
    missing = [k for k, p in full.parameters.items() if p.value is None and not p.time_varying
               and k in vals]
    if missing:
        full = _with_values(full, {k: vals[k] for k in missing})
    reduced = reduce_rigid(full, elements, keep=keep, name=name)
    return _with_ring_torque(reduced)


def tyre_of(values: Mapping[str, float]) -> str:
    """The tyre model the parameter ``tyre_slip`` asks for (``"slip"`` or ``"linear"``)."""
    return "slip" if values.get("tyre_slip", 1.0) else "linear"


def plant_values(values: Mapping[str, float]) -> dict[str, float]:
    """``values`` with the plant's own parameters derived from the model's: the carrier
    carries the engine's crankshaft and flywheel, ``pg.J_c + ice.J_e`` (kg m²; the same
    engine as the conventional loader's; Table I's ``J_c`` is the carrier alone, notes
    §5.1), and with ``loss_model`` on the loss model's machines
    (:func:`apply_loss_model`). A compiled plant's parameter overrides must come from here
    too."""
    out = dict(values)
    if "pg.J_c" in out:
        out["pg.J_c"] = out["pg.J_c"] + out.get("ice.J_e", 0.0)
    return apply_loss_model(out) if out.get("loss_model") else out


def loss_coefficients(values: Mapping[str, float]) -> dict[str, float]:
    """The loss model's coefficients (notes §5.5) from its targets in ``values``.

    Machine + inverter losses ``P = a T² + c w²`` (W): the copper and the inverter's
    conduction losses grow with the current squared, ``I_q = T/K_q``; the iron and switching
    losses are taken as growing with the speed squared. The efficiency ``T w/(T w + P)`` is
    then best along ``T/w = √(c/a)``, where it is ``1/(1 + 2√(ac))``; the best point
    ``(loss.T_em, loss.w_em)`` at efficiency ``loss.eta_em`` gives, with
    ``k = (1/η − 1)/2``, ``a = k w*/T*`` (W/(N m)²) and ``c = k T*/w*`` (N m s/rad).
    DC/DC: the series resistance with loss ``(1 − η_dcdc) P_dcdc`` at ``P_dcdc`` and
    ``V_s_ref``: ``R_L = (1 − η_dcdc) V_s_ref²/P_dcdc`` (Ohm). The supercapacitor's ESR
    ``R_esr = loss.R_esr`` (Ohm) carries the same current: the loss resistance in the
    supercapacitor's current path is ``R_L + R_esr``."""
    k = (1.0 / values["loss.eta_em"] - 1.0) / 2.0
    T, w = values["loss.T_em"], values["loss.w_em"]
    return {"a": k * w / T, "c": k * T / w,
            "R_L": (1.0 - values["loss.eta_dcdc"]) * values["V_s_ref"] ** 2
            / values["loss.P_dcdc"], "R_esr": values.get("loss.R_esr", 0.0)}


def apply_loss_model(values: Mapping[str, float]) -> dict[str, float]:
    """``values`` with the loss model's machines: per pole pair the stator resistance
    ``R_s = a K_q²/p`` (Joule loss ``p R_s I_q² = a T²``) and the rotor's viscous friction
    ``b_M = c``, each never below its Table I value; and ``loss.R_L``, the DC/DC's series
    resistance (:func:`loss_coefficients`). The losses stay graph elements (the stator
    resistors, the rotor damper, the converter's loss conductance), so the power balance
    books them and stays closed."""
    out = dict(values)
    co = loss_coefficients(values)
    for em in ("em1", "em2"):
        p, Kq = values[f"{em}.p"], values[f"{em}.K_q"]
        out[f"{em}.R_s"] = max(values[f"{em}.R_s"], co["a"] * Kq**2 / p)
        out[f"{em}.b_M"] = max(values[f"{em}.b_M"], co["c"])
    out["loss.R_L"] = co["R_L"]
    return out


def _with_ring_torque(model):
    """Add the output ``T_r``: the torque the transmission applies to the ring (N m, as an
    input torque of the ring in eq. (5)), ``−R_q (T_t + d_t (R_q w_r − w_t))``. When the
    gearbox spring is rigid its torque ``T_t`` is the constraint force of the reduction."""
    import dataclasses

    import sympy as sp

    parent = model.parent
    sym = {parent.symbols[s]: s for s in parent.states}
    Rq = parent.parameters["tr.R_q"].symbol
    d_t = parent.parameters["tr.d_t"].symbol
    T_t, w_r, w_t = sym["tr.T_t"], sym["pg.w_r"], sym["tr.w_t"]
    expr = -Rq * (T_t + d_t * (Rq * w_r - w_t))
    sub = dict(model.reconstruction)
    if T_t not in sub:
        sub[T_t] = model.constraint_forces[T_t]
    expr = expr.xreplace(sub)
    n_y = len(model.outputs)
    C = sp.SparseMatrix(model.C).row_insert(n_y, sp.zeros(1, model.n_states))
    D = sp.SparseMatrix(model.D).row_insert(n_y, sp.zeros(1, len(model.inputs)))
    ny = sp.Matrix(model.output_nonlinear).row_insert(n_y, sp.Matrix([[expr]]))
    return dataclasses.replace(model, outputs=model.outputs + ("T_r",),
                               C=sp.ImmutableSparseMatrix(C), D=sp.ImmutableSparseMatrix(D),
                               output_nonlinear=sp.ImmutableMatrix(ny))


def _with_values(model: pog.Model, values: dict[str, float]) -> pog.Model:
    """The model with numbers for parameters it declared only implicitly."""
    import dataclasses

    params = dict(model.parameters)
    for k, v in values.items():
        params[k] = dataclasses.replace(params[k], value=float(v))
    return dataclasses.replace(model, parameters=params)
