"""Replay of the DP optimum in the forward (elastic) closed-loop simulation.

The DP's engine operating points (:func:`hewl.optimal.dynamic_programming`, one per step of
``Δt``) become time tables of set points instead of rule (7): ``w_ice_target(t) = w_c,k``
and the torque set point ``T_c,k`` (linear between the steps' midpoints; the torque as
the DP's offset from the path, ``T_path(w_ice_des) + T_c − T_path(w_c)``, through a lag of
0.1 s, so that it follows the path while the speed glides), through the same rate limit on
the speed, the same clip of the torque to what EM2 can hold (eq. (5)) and the same PIs
(8), (9) as rule (7)'s set points. The fuel the dynamic plant then burns, made
charge-sustaining at the DP's co-state, against the DP bound says how much the
quasi-static model leaves out (the engine's inertia between steps, the drive's dynamics,
the DC bus, the losses the quasi-static model does not have).

The engine-off point of the DP cannot be replayed (the loop has no engine stop): a DP with
``engine_off`` is refused.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

import pog
from pog.blocks import ClosedLoop, Constant, Expression, FirstOrderLag, TimeTable

from .engine import RPM
from .strategy import Strategy

__all__ = ["ReplayControl", "replay_dp", "SMOOTH_TAU"]

#: the replay's speed set points stay this far above idle (rpm)
IDLE_MARGIN_RPM = 50.0
#: time constant of the torque set point's lag (s)
SMOOTH_TAU = 0.1


@dataclasses.dataclass
class ReplayControl:
    """The DP's set points as an energy management for :func:`hewl.control.closed_loop`:
    step starts ``t`` (s), speeds ``w`` (rad/s) and torques ``T`` (N m)."""

    t: np.ndarray
    w: np.ndarray
    T: np.ndarray

    def __post_init__(self):
        self.t, self.w, self.T = (np.asarray(a, dtype=float) for a in (self.t, self.w, self.T))
        if not (self.t.shape == self.w.shape == self.T.shape) or len(self.t) < 2:
            raise pog.ParameterError("the replay needs one speed and torque per step, at "
                                     "least two steps", where="replay")
        if np.any(self.w <= 0):
            k = int(np.flatnonzero(self.w <= 0)[0])
            raise pog.ParameterError(f"the DP trajectory stops the engine at t = "
                                     f"{self.t[k]:.2f} s: the closed loop cannot replay an "
                                     "engine stop", where="engine_off",
                                     hint="replay a DP without --engine-off")

    def add_set_point(self, loop: ClosedLoop, strategy: Strategy,
                      values: Mapping[str, float]) -> str:
        # linear between the steps' midpoints; the torque as the DP's offset from the path,
        # T_set = max(T_path(w_ice_des) + T_c − T_path(w_c), 0), through a lag of
        # SMOOTH_TAU: while the speed set point glides (its rate limit) the torque follows
        # the path at the engine's speed as rule (7)'s does, instead of loading the engine
        # beyond its full load at the old speed; at the DP's speed it is the DP's torque
        e = strategy.engine
        tm = self.t + 0.5 * (self.t[1] - self.t[0])
        w = self.speeds(e)
        offset = self.T - np.asarray(e.path_torque(w), dtype=float)
        loop.add(Constant("mode", 0.0),
                 TimeTable("w_ice_target", tm, w),
                 TimeTable("T_ice_offset", tm, offset),
                 FirstOrderLag("T_ice_offset_f", "T_ice_offset", tau=SMOOTH_TAU),
                 Expression("T_ice_set", {"w": "w_ice_des", "d": "T_ice_offset_f"},
                            f"max({e.a0!r} + {e.a1!r}*w + {e.a2!r}*w**2 + d, 0)"))
        return "T_ice_set"

    def speeds(self, engine) -> np.ndarray:
        """The speed set points (rad/s): the DP's, at least :data:`IDLE_MARGIN_RPM` above
        the engine's idle (the DP's lowest speed is idle itself, and the speed loop's
        undershoot would take the engine below it, where it has no full load)."""
        return np.maximum(self.w, (engine.idle_rpm + IDLE_MARGIN_RPM) * RPM)

    def initial_states(self, values, strategy, cycle) -> dict[str, float]:
        e = strategy.engine
        w = self.speeds(e)
        return {"T_ice_offset_f.y": float(self.T[0] - e.path_torque(w[0]))}

    def runtime_parameters(self) -> dict[str, float]:
        return {}

    def initial_point(self, values: Mapping[str, float], strategy: Strategy):
        return float(self.speeds(strategy.engine)[0]), float(self.T[0])

    def describe(self) -> dict[str, Any]:
        return {"strategy": "dp_replay", "steps": int(len(self.t)),
                "dt_s": float(self.t[1] - self.t[0])}


def replay_dp(cycle, overrides: Mapping[str, float] | None = None, *, dp=None,
              kind: str = "elastic", **dp_options: Any) -> dict[str, Any]:
    """The DP on ``cycle`` (or the given ``dp``, a :class:`hewl.optimal.DPResult` on the
    same cycle and parameters) replayed in :func:`hewl.simulation.simulate_hewl`:
    ``{"dp": DPResult, "run": HewlRun, "fuel_burnt_g", "fuel_costate_g" (charge-sustaining
    at the DP's median co-state), "gap_pct" (to the DP bound)}``."""
    from .cycle import Cycle, load_cycle
    from .optimal import solve_dp
    from .params import defaults
    from .simulation import simulate_hewl

    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle, empty_mass=14.4e3)
    ov = dict(overrides or {})
    if dp is None:
        dp = solve_dp(cyc, ov, **dp_options)
    c = dp.columns
    run = simulate_hewl(cyc, kind=kind, overrides=ov,
                        energy=ReplayControl(dp.t, c["w_c"], c["T_c"]))
    vals = {**defaults(), **ov}
    C = vals["st.C_s"]
    V0, V1 = vals["V_s0"], float(run.columns["V_s"][-1])
    lam = dp.info["costate_g_per_J"]["median"]
    burnt = float(run.summary["fuel_g"])
    fuel = burnt - lam * 0.5 * C * (V1**2 - V0**2)
    return {"dp": dp, "run": run, "fuel_burnt_g": burnt, "fuel_costate_g": fuel,
            "V_s_end_V": V1, "gap_pct": 100 * (fuel - dp.fuel_g) / dp.fuel_g}
