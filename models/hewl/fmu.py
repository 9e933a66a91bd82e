"""``hewl export-fmu``: the closed-loop HEWL as an FMI 2.0 unit (Model Exchange and
Co-Simulation), with the work cycle built in.

The unit is the loop :func:`hewl.simulation.simulate_hewl` integrates: the reduced plant,
the controllers and rule (7)'s energy management, and the cycle's tables (speed, digging
force, pump power, mass, gearbox ratio) as time tables whose breakpoints are the unit's time
events. It has no inputs: the importing tool runs it from 0 to the cycle's end (its default
experiment) and reads the outputs (speeds, torques, voltages, the mode). The controller
gains and thresholds (:func:`hewl.control.runtime_parameters`) and every plant parameter are
tunable parameters of the unit, with the values of ``--set`` as start values; the initial
state is :func:`hewl.simulation.initial_state`'s.
"""

from __future__ import annotations

import os
import pathlib
from typing import Mapping

import pog
from pog.export import to_fmu

from .control import closed_loop, runtime_parameters
from .cycle import load_cycle
from .params import defaults
from .plant import KINDS, plant_model
from .simulation import initial_state, strategy_from

__all__ = ["export_hewl_fmu"]


def export_hewl_fmu(path: str | os.PathLike, *, cycle: str = "paper", kind: str = "elastic",
                    overrides: Mapping[str, float] | None = None, fmu_kind: str = "both",
                    stop_time: float | None = None, rtol: float = 1e-6,
                    atol: float = 1e-6) -> pathlib.Path:
    """Write the closed-loop HEWL (``kind`` ``"elastic"`` or ``"rigid"``) on ``cycle`` as
    an FMI 2.0 unit at ``path``; ``stop_time`` (s, default the cycle's duration) and
    ``rtol`` make its default experiment, ``rtol``/``atol`` are the tolerances of the
    Co-Simulation's Rodas4 (those of ``hewl simulate``). Returns the path."""
    if kind not in KINDS:
        raise pog.ModelError(f"unknown model variant {kind!r}", where="--model",
                             hint="use " + " or ".join(KINDS))
    values = defaults()
    values.update(overrides or {})
    strategy = strategy_from(values)
    cyc = load_cycle(cycle, empty_mass=14.4e3)
    if values["pump_offset"]:
        cyc = cyc.with_pump_offset(values["pump_offset"])
    loop = closed_loop(plant_model(kind, values), cyc, values, strategy)
    stop = cyc.duration if stop_time is None else float(stop_time)
    return to_fmu(loop, path, kind=fmu_kind, params=runtime_parameters(values, strategy),
                  x0=initial_state(values, strategy), stop_time=stop, rtol=rtol, atol=atol)
