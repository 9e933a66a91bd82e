"""The feasibility report of a run: how long each component sat at its limit, what the
machine could not deliver, the brake's work and the wheels' slip.

A limit is a channel (a column of ``results.csv``) and a lower and/or upper bound, each a
number, the name of a parameter (``st.V_max``) or a function of the run's columns and
parameter values (a speed-dependent envelope, ``T_full(w_ice)``): :class:`Limit`. The
report checks :data:`LIMITS` and, generically, every parameter named ``lim.<column>_max``
(upper bound on the column), ``lim.<column>_min`` (lower bound) or ``lim.<column>_abs``
(bound on its magnitude) whose column the run has: a new component limit slots in as a
parameter, with no change here. For each limit: the time at it (within ``tol``, relative,
of the bound, or beyond it), the time beyond it (by more than ``tol``), the peak and the
least margin (bound − value, in the channel's unit; negative: violated).

Besides: the time the ICE speed set point sits at the bus cap (``ice_at_bus_cap_s``,
:mod:`hewl.buscap`: the cap ``w_ice_cap`` below ``Q_max``'s speed, where it binds, and the
set point ``w_ice_des`` at or above it, within ``tol`` relative; the energy management's
mode may say ``MAX`` while the bus takes less), the speed the machine did not follow (time with ``|v − v_des| > 0.1 m/s``), the
pump work it did not deliver, ``∫ max(P_pp − P_pp,delivered, 0) dt`` (J), the service brake's work ``∫ F_b R_r w_w dt`` (J) and
time,
and, with the tyres' slip curve (:mod:`hewl.transmission`), the wheels' slip ``s``: its
peak, and the time it lies beyond the curve's peak (the wheels spin); the friction used,
``|F_tyre|/(M_v g)``, at most.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Iterable, Mapping, Union

import numpy as np

__all__ = ["Limit", "LIMITS", "limits_from_parameters", "limit_report", "feasibility",
           "ice_at_cap_time",
           "SPEED_TOLERANCE", "feasibility_lines"]

Bound = Union[float, str, Callable[[Mapping[str, np.ndarray], Mapping[str, float]], Any], None]

#: a speed error above this counts as a speed the machine did not follow (m/s)
SPEED_TOLERANCE = 0.1
GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class Limit:
    """A channel ``column`` and its bounds: ``lower``, ``upper`` (a number, a parameter
    name, or ``f(columns, values)`` giving a number or an array over the run); with
    ``magnitude`` the bounds apply to ``|column|``. ``tol`` is the relative band around a
    bound that counts as at the limit."""

    name: str
    column: str
    lower: Bound = None
    upper: Bound = None
    magnitude: bool = False
    tol: float = 2e-3


def _full_load(c, v):
    from .engine import EngineMaps
    return EngineMaps().full_load_torque(c["w_ice"])


#: the limits every run is checked against (more come from ``lim.*`` parameters)
LIMITS: list[Limit] = [
    Limit("V_s window", "V_s", lower="st.V_min", upper="st.V_max"),
    Limit("ICE full load", "T_ice", upper=_full_load),
]


def limits_from_parameters(values: Mapping[str, float],
                           columns: Iterable[str]) -> list[Limit]:
    """The :class:`Limit` of every parameter ``lim.<column>_max|_min|_abs`` whose column
    the run has (module docstring); a ``_min`` and a ``_max`` of one column make one
    limit."""
    cols = set(columns)
    found: dict[str, dict[str, str]] = {}
    for name in values:
        if not name.startswith("lim."):
            continue
        stem, _, kind = name[4:].rpartition("_")
        if kind in ("max", "min", "abs") and stem in cols:
            found.setdefault(stem, {})[kind] = name
    out = []
    for col, kinds in sorted(found.items()):
        if "abs" in kinds:
            out.append(Limit(f"{col} limit", col, upper=kinds["abs"], magnitude=True))
        if "max" in kinds or "min" in kinds:
            out.append(Limit(f"{col} limit", col, lower=kinds.get("min"),
                             upper=kinds.get("max")))
    return out


def _bound(b: Bound, c, values) -> np.ndarray | None:
    if b is None:
        return None
    if callable(b):
        return np.asarray(b(c, values), dtype=float)
    if isinstance(b, str):
        return np.asarray(float(values[b]))
    return np.asarray(float(b))


def limit_report(lim: Limit, c: Mapping[str, np.ndarray],
                 values: Mapping[str, float]) -> dict[str, Any]:
    """One limit over a run (module docstring): ``time_at_limit_s``, ``time_beyond_s``,
    ``peak``, ``min``, ``margin`` (the least distance inside the bounds; negative when
    violated) and the bounds' values (their extremes over the run when they vary)."""
    t = np.asarray(c["t"], dtype=float)
    dt = np.gradient(t) if len(t) > 1 else np.zeros_like(t)
    x = np.asarray(c[lim.column], dtype=float)
    x = np.abs(x) if lim.magnitude else x
    lo, hi = _bound(lim.lower, c, values), _bound(lim.upper, c, values)
    at = np.zeros(x.shape, dtype=bool)
    beyond = np.zeros(x.shape, dtype=bool)
    margins = []
    rec: dict[str, Any] = {"column": lim.column, "magnitude": lim.magnitude}
    for bound, sign, key in ((hi, 1.0, "upper"), (lo, -1.0, "lower")):
        if bound is None:
            continue
        band = lim.tol * np.maximum(np.abs(bound), 1e-9)
        over = sign * (x - bound)
        at |= over >= -band
        beyond |= over > band
        margins.append(float(np.min(-over)))
        rec[key] = float(np.min(bound) if sign < 0 else np.max(bound)) if bound.ndim else \
            float(bound)
    rec.update(time_at_limit_s=float(dt[at].sum()), time_beyond_s=float(dt[beyond].sum()),
               peak=float(np.max(x)), min=float(np.min(x)),
               margin=min(margins) if margins else None)
    return rec


def feasibility(c: Mapping[str, np.ndarray], values: Mapping[str, float],
                limits: Iterable[Limit] | None = None) -> dict[str, Any]:
    """The feasibility report of a run's columns ``c`` (module docstring), under
    ``limits`` (default :data:`LIMITS` and the ``lim.*`` parameters of ``values``)."""
    lims = list(LIMITS if limits is None else limits)
    lims += limits_from_parameters(values, c.keys())
    t = np.asarray(c["t"], dtype=float)
    dt = np.gradient(t) if len(t) > 1 else np.zeros_like(t)
    out: dict[str, Any] = {"limits": {}}
    for lim in lims:
        if lim.column in c:
            out["limits"][lim.name] = limit_report(lim, c, values)
    if "w_ice_cap" in c and "w_ice_des" in c:
        out["ice_at_bus_cap_s"] = ice_at_cap_time(c)
    err = np.abs(np.asarray(c["v"]) - np.asarray(c["v_des"]))
    out["speed_unmet_s"] = float(dt[err > SPEED_TOLERANCE].sum())
    out["speed_tolerance_m_s"] = SPEED_TOLERANCE
    if "P_pp_delivered" in c:
        # one-sided: work given beyond the demand at one instant (rounding, where the
        # drive delivers what it is asked) does not make up for work not given at another
        out["pump_unmet_J"] = float(np.sum(np.maximum(np.asarray(c["P_pp"]) -
                                                      np.asarray(c["P_pp_delivered"]),
                                                      0.0) * dt))
    else:
        out["pump_unmet_J"] = 0.0     # the electric drive delivers every P_pp it is asked
    if "F_b" in c:
        Fb = np.asarray(c["F_b"], dtype=float)
        # the brake acts at the wheels' rim speed R_r w_w (hewl.control.service_brake)
        u = (values["tr.R_r"] * np.asarray(c["w_w"]) if "w_w" in c and "tr.R_r" in values
             else np.asarray(c["v"]))
        out["brake_J"] = float(np.sum(Fb * u * dt))
        out["brake_s"] = float(dt[np.abs(Fb) > 1.0].sum())
    if "w_w" in c and "tr.mu_B" in values and values.get("tyre_slip", 1.0):
        from .transmission import peak_slip, slip_ratio

        slip = slip_ratio(values, c["w_w"], c["v"])
        out["slip_peak"] = float(np.max(np.abs(slip)))
        out["slip_at_mu_peak"] = peak_slip(values)
        # beyond the curve's peak the wheels spin (or lock): more slip gives less force
        out["wheel_slip_s"] = float(dt[np.abs(slip) > out["slip_at_mu_peak"]].sum())
    if "F_tyre" in c and "M_v" in c:
        mu = np.abs(np.asarray(c["F_tyre"])) / (np.asarray(c["M_v"]) * GRAVITY)
        out["mu_used_peak"] = float(np.max(mu))
        if "tr.mu_D" in values:
            out["mu_available"] = float(values["tr.mu_D"])
    return out


def ice_at_cap_time(c: Mapping[str, np.ndarray], tol: float = 2e-3) -> float:
    """The time (s) the ICE speed set point ``w_ice_des`` sits at (or, while the rate
    limiter brings it down, above) the bus cap ``w_ice_cap`` where the cap binds, below the
    path's end ``Q_max`` (rad/s; module docstring); a cap of nan (none) never binds."""
    from .engine import EngineMaps

    t = np.asarray(c["t"], dtype=float)
    dt = np.gradient(t) if len(t) > 1 else np.zeros_like(t)
    cap = np.asarray(c["w_ice_cap"], dtype=float)
    top = EngineMaps().path_meets_full_load()
    with np.errstate(invalid="ignore"):
        at = (cap < top * (1 - tol)) & (np.asarray(c["w_ice_des"]) >= cap * (1 - tol))
    return float(dt[at].sum())


def feasibility_lines(f: Mapping[str, Any]) -> list[str]:
    """The report as lines of ``hewl simulate``'s table."""
    lines = []
    for name, r in f.get("limits", {}).items():
        lines.append(f"  at limit: {name:<12} {r['time_at_limit_s']:7.2f} s "
                     f"(beyond {r['time_beyond_s']:.2f} s; {r['min']:.4g} … {r['peak']:.4g})")
    if "ice_at_bus_cap_s" in f:
        lines.append(f"  ICE at the bus cap   {f['ice_at_bus_cap_s']:10.2f} s (set point capped "
                     "to what the bus absorbs)")
    lines.append(f"  speed not followed   {f['speed_unmet_s']:10.2f} s "
                 f"(|v − v_des| > {f['speed_tolerance_m_s']:g} m/s)")
    lines.append(f"  pump work not given  {f['pump_unmet_J'] / 1e3:10.1f} kJ")
    if "brake_J" in f:
        lines.append(f"  service brake        {f['brake_J'] / 1e3:10.1f} kJ "
                     f"in {f['brake_s']:.2f} s")
    if "wheel_slip_s" in f:
        lines.append(f"  wheel slip           {f['wheel_slip_s']:10.2f} s beyond the peak "
                     f"(slip up to {f['slip_peak']:.3f}, peak at {f['slip_at_mu_peak']:.3f}; "
                     f"mu used up to {f.get('mu_used_peak', float('nan')):.2f})")
    elif "mu_used_peak" in f:
        lines.append(f"  tyre friction used  {f['mu_used_peak']:10.2f} at most (linear tyre: "
                     "no traction limit)")
    return lines
