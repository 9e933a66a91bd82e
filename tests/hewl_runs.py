"""Runs of the HEWL shared by the test files of its limits and feasibility: one run per
cycle (and per number of repetitions) in a test session, so that each file reads the same
run instead of simulating it again."""

from __future__ import annotations

import functools

from hewl.cycle import load_cycle
from hewl.simulation import simulate_hewl

#: the repetitions of a cycle that the store's window is checked on
REPEATS = 3


@functools.lru_cache(maxsize=None)
def shipped_run(name: str, repeats: int = 1):
    """The shipped cycle ``name`` run ``repeats`` times back to back, default parameters
    (a :class:`hewl.simulation.HewlRun`; do not change it: it is shared)."""
    cyc = load_cycle(name, empty_mass=14.4e3)
    return simulate_hewl(cyc if repeats == 1 else cyc.repeated(repeats))


#: the start voltage of the low-store runs: rule (7) starts in MAX, where the DC/DC takes
#: less than Q_max's power (400 A at 400 V)
LOW_V_S0 = 400.0


@functools.lru_cache(maxsize=None)
def low_start_run(name: str, V_s0: float = LOW_V_S0):
    """The shipped cycle ``name`` from the store voltage ``V_s0`` (V), default parameters
    otherwise (shared, as :func:`shipped_run`)."""
    return simulate_hewl(load_cycle(name, empty_mass=14.4e3), overrides={"V_s0": V_s0})
