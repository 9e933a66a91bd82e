"""Events: zero crossings, scheduled times and the control blocks' discrete updates.

One :class:`EventHandler` implements what happens at an event for every solver: the record
of it (:class:`EventRecord`), a user reset of the state, a terminal stop, the discrete
update of a block event (:class:`~pog.compile.DiscreteEvent`) or of a block schedule
(:class:`~pog.compile.DiscreteSchedule`), the schedule of fixed times, and the detection of
an event storm (a chattering switch). The solvers only locate events and call it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, KeysView, Mapping, Sequence

import numpy as np

from ..errors import ModelError, SignalError, SolverError
from ..names import suggest

__all__ = ["ZeroCrossing", "Scheduled", "EventRecord", "NamedStates", "Crossing",
           "ScheduleEntry", "EventHandler", "STORM_COUNT", "STORM_WINDOW"]


class NamedStates:
    """Read-only view of a state vector by display name (``x["J.omega"]``)."""

    __slots__ = ("_v", "_idx")

    def __init__(self, values: Any, index: Mapping[str, int]):
        self._v = values
        self._idx = index

    def __getitem__(self, name: str) -> float:
        try:
            return self._v[self._idx[name]]
        except KeyError:
            raise SignalError(f"no state {name!r}", where=name,
                              hint=suggest(name, self._idx, what="states")) from None

    def __contains__(self, name: object) -> bool:
        return name in self._idx

    def keys(self) -> KeysView[str]:
        return self._idx.keys()

    def as_dict(self) -> dict[str, float]:
        v = np.asarray(self._v, dtype=float).tolist()
        return {k: v[i] for k, i in self._idx.items()}


@dataclasses.dataclass
class ZeroCrossing:
    """An event at the zeros of ``function(t, x)`` (``x`` readable by state name), or of an
    expression text in the state names (``"C.v_C - 0.5"``).

    ``direction``: +1 rising only, −1 falling only, 0 both. ``reset(t, x)`` may return a
    ``{state: value}`` dict applied after the event. ``terminal``: stop the run at the
    first such event (without a reset). Event times are located to the solver's tolerance.
    """

    name: str
    function: Callable[[float, Any], float] | str
    direction: int = 0
    reset: Callable[[float, Any], Mapping[str, float] | None] | None = None
    terminal: bool = False


@dataclasses.dataclass
class Scheduled:
    """Events at given times (s), each with an optional ``reset(t, x) -> {state: value}``."""

    name: str
    times: Sequence[float]
    reset: Callable[[float, Any], Mapping[str, float] | None] | None = None


@dataclasses.dataclass(frozen=True)
class EventRecord:
    """An event that happened: its name, time (s) and the states just before it."""

    name: str
    time: float
    states: Mapping[str, float]


@dataclasses.dataclass(frozen=True)
class Crossing:
    """A zero-crossing function the solver watches: a user :class:`ZeroCrossing`
    (``user`` set) or a control block's :class:`~pog.compile.DiscreteEvent` (``block``
    set). ``stops`` says whether the integration must stop at it (a terminal event, a reset
    or a discrete update); a user crossing that does not stop is only recorded."""

    direction: int
    stops: bool
    user: ZeroCrossing | None = None
    block: Any = None

    @property
    def name(self) -> str:
        return self.user.name if self.user is not None else self.block.name


@dataclasses.dataclass(frozen=True)
class ScheduleEntry:
    """A scheduled time (s): a user :class:`Scheduled` event (``order`` 0) or the discrete
    values ``sets`` of a block schedule named ``name`` (``order`` 1, after the user's)."""

    time: float
    order: int
    name: str
    user: Scheduled | None = None
    sets: Mapping[int, float] | None = None


#: an event storm: more than this many events within ``STORM_WINDOW`` seconds (scaled by
#: ``max(1, |t|)``, the resolution of time there) is a chattering switch, not physics
STORM_COUNT = 100
STORM_WINDOW = 1e-9


def _event_function(e: ZeroCrossing, compiled: Any, index: Mapping[str, int]):
    f = e.function
    if isinstance(f, str):
        import sympy as sp

        from ..expr import parse_expression
        from ..graph import symbol_for
        syms = {name: symbol_for(name) for name in compiled.state_names}
        expr = parse_expression(f, symbols=syms, allow_unknown=False,
                                where=f"event {e.name!r}")
        order = [symbol_for(name) for name in compiled.state_names]
        fn = sp.lambdify([sp.Symbol("t"), order], expr, modules="math")
        return lambda t, x: fn(t, x)
    if not callable(f):
        raise ModelError(f"event {e.name!r}: function must be callable or an expression text",
                         where=e.name)
    return lambda t, x: f(t, NamedStates(x, index))


class EventHandler:
    """The discrete side of one run: the discrete run-time values ``w``, the records, and
    what every event does. Built from a :class:`~pog.simulation.problem.Problem`.

    ``crossings`` lists the user zero crossings first, then the block events (the order of
    :meth:`g`); ``schedule`` the scheduled entries inside ``(t0, t1)``, sorted by time, the
    user's before the blocks' at the same time. ``diagnose(t, x)`` is set by the run to name
    the offending states of an event storm.
    """

    def __init__(self, problem: Any):
        cm = problem.compiled
        self.problem = problem
        self.compiled = cm
        self.index = {name: i for i, name in enumerate(cm.state_names)}
        self.w = np.array(problem.w0, dtype=float)
        self.records: list[EventRecord] = []
        self.max_events = problem.options.max_events
        user = [e for e in problem.events if isinstance(e, ZeroCrossing)]
        self.user_functions = [_event_function(e, cm, self.index) for e in user]
        self.crossings: list[Crossing] = [
            Crossing(int(e.direction), bool(e.terminal or e.reset is not None), user=e)
            for e in user]
        self.crossings += [Crossing(int(d.direction), True, block=d)
                           for d in cm.discrete_events]
        self.n_user = len(user)
        self.schedule = self._schedule(problem)
        #: the stored energy an event added (J) by event name: a reset of the state or a
        #: discrete change of a coefficient (a mass step) moves E with no power flowing
        self.jumps: dict[str, float] = {}
        self._book = bool(problem.energy) and len(cm.energy_names) > 0
        # the discrete values the stored energy reads (through L); None: unknown, book all
        self._energy_reads = None if cm.L_runtime is None else set(cm.L_runtime)
        self.diagnose: Callable[[float, np.ndarray], Mapping[str, float]] = \
            lambda t, x: {}

    @staticmethod
    def _schedule(problem: Any) -> list[ScheduleEntry]:
        t0, t1 = problem.t0, problem.t1
        out: list[ScheduleEntry] = []
        for e in problem.events:
            if isinstance(e, Scheduled):
                out += [ScheduleEntry(float(t), 0, e.name, user=e) for t in e.times
                        if t0 < float(t) < t1]
        for s in problem.compiled.schedules:
            out += [ScheduleEntry(float(t), 1, s.name, sets=v) for t, v in zip(s.times, s.sets)
                    if t0 < float(t) < t1]
        out.sort(key=lambda e: (e.time, e.order))
        return out

    # -- signals with the current discrete values -------------------------------------------
    def u_of(self, t: float) -> np.ndarray:
        return self.problem.signals.u_of(t)

    def w_of(self, t: float) -> np.ndarray:
        """The run-time vector at ``t``: the current discrete values with the time-varying
        parameters (and their derivatives) at ``t``."""
        return self.problem.signals.w_of(self.w, t)

    # -- zero crossings -----------------------------------------------------------------------
    def g(self, t: float, x: np.ndarray) -> np.ndarray:
        """The values of every crossing function at ``(t, x)`` (a block event whose guard
        does not hold reads +1: it cannot fire)."""
        vals = [float(f(t, x)) for f in self.user_functions]
        if len(self.crossings) > self.n_user:
            w = self.w_of(t)
            ev = self.compiled.events(t, x, self.u_of(t), self.problem.p, w)
            vals += [float(ev[c.block.function]) if c.block.active(self.w) else 1.0
                     for c in self.crossings[self.n_user:]]
        return np.array(vals, dtype=float)

    def g_one(self, k: int, t: float, x: np.ndarray) -> float:
        """The value of crossing ``k`` alone (what a root finder watching it calls)."""
        if k < self.n_user:
            return float(self.user_functions[k](t, x))
        c = self.crossings[k]
        if not c.block.active(self.w):
            return 1.0
        w = self.w_of(t)
        return float(self.compiled.events(t, x, self.u_of(t), self.problem.p, w)
                     [c.block.function])

    @staticmethod
    def crossed(g0: float, g1: float, direction: int) -> bool:
        """Whether a function went from ``g0`` to ``g1`` through zero in ``direction``."""
        if direction > 0:
            return g0 < 0 <= g1
        if direction < 0:
            return g0 > 0 >= g1
        return (g0 < 0 <= g1) or (g0 > 0 >= g1)

    def stored_energy(self, t: float, x: np.ndarray) -> float:
        """``E(t, x)``, the energy in every store with the current discrete values (J)."""
        cm, m = self.compiled, len(self.compiled.input_names)
        args = (np.array([t]), np.asarray(x, dtype=float).reshape(-1, 1),
                np.asarray(self.u_of(t), dtype=float).reshape(m, 1), self.problem.p,
                np.asarray(self.w_of(t), dtype=float).reshape(-1, 1))
        return float(np.sum(cm.evaluate_many(2, *args)))

    def _booked(self, name: str, t: float, x: np.ndarray, act: Callable[[], np.ndarray]
                ) -> np.ndarray:
        """Do ``act`` (returns the new state) and book the change of stored energy it made."""
        if not self._book:
            return act()
        before = self.stored_energy(t, x)
        x_new = act()
        jump = self.stored_energy(t, x_new) - before
        if jump != 0.0:
            self.jumps[name] = self.jumps.get(name, 0.0) + jump
        return x_new

    def record(self, name: str, t: float, x: np.ndarray) -> None:
        self.records.append(EventRecord(name, float(t), NamedStates(x, self.index).as_dict()))

    def passing(self, k: int, t: float, x: np.ndarray) -> None:
        """A crossing ``k`` that does not stop the integration happened at ``t``."""
        self.record(self.crossings[k].name, t, x)
        self.check_storm(t, x)

    def fire(self, k: int, t: float, x: np.ndarray) -> tuple[np.ndarray, bool]:
        """Crossing ``k`` fired at ``t`` with the state ``x`` (before any reset): record it
        and do what it does. Returns the state to go on from and whether the run ends
        there (a terminal event without a reset)."""
        c = self.crossings[k]
        self.record(c.name, t, x)
        if c.user is not None:
            user = c.user
            if user.reset is not None:
                x = self._booked(c.name, t, x, lambda: self.reset(user, t, x))
            elif user.terminal:  # terminal, no reset: the run ends here
                return x, True
        else:
            x = self._assign_booked(c.name, t, x, c.block.set)
        self.check_storm(t, x)
        return x, False

    def _assigned(self, values: Mapping[int, float], x: np.ndarray) -> np.ndarray:
        self.assign(values)
        return x

    def _assign_booked(self, name: str, t: float, x: np.ndarray,
                       values: Mapping[int, float]) -> np.ndarray:
        """Assign discrete values, booking the energy jump only where the stored energy
        reads one of them (a mass, a gear ratio in ``L``): a set point changes nothing."""
        if self._energy_reads is not None and not (self._energy_reads & set(values)):
            return self._assigned(values, x)
        return self._booked(name, t, x, lambda: self._assigned(values, x))

    # -- scheduled times ---------------------------------------------------------------------
    def fire_scheduled(self, entry: ScheduleEntry, x: np.ndarray,
                       at: float | None = None) -> np.ndarray:
        """The scheduled ``entry`` at its time (or at ``at``: the end of the fixed step it
        falls in): record it, apply the user's reset or the block's discrete values;
        returns the state to go on from."""
        t = entry.time if at is None else float(at)
        self.record(entry.name, t, x)
        user = entry.user
        if user is not None:
            return self._booked(entry.name, t, x, lambda: self.reset(user, t, x))
        return self._assign_booked(entry.name, t, x, entry.sets or {})

    # -- what events do ----------------------------------------------------------------------
    def assign(self, values: Mapping[int, float]) -> None:
        """Discrete values ``w[i] = v`` of a block event or schedule."""
        for i, v in values.items():
            self.w[i] = v

    def reset(self, event: ZeroCrossing | Scheduled, t: float, x: np.ndarray) -> np.ndarray:
        """The state after the user reset of ``event`` at ``t`` (``x`` itself without one)."""
        if event.reset is None:
            return x
        out = event.reset(t, NamedStates(np.array(x, dtype=float), self.index))
        if out is None:
            return x
        x = np.array(x, dtype=float)
        if isinstance(out, Mapping):
            for k, v in out.items():
                if k not in self.index:
                    raise SignalError(f"event {event.name!r}: reset names an unknown state "
                                      f"{k!r}", where=event.name,
                                      hint=suggest(k, self.index, what="states"))
                x[self.index[k]] = float(v)
            return x
        arr = np.asarray(out, dtype=float).reshape(-1)
        if arr.shape != x.shape:
            raise SignalError(f"event {event.name!r}: reset returned {arr.size} values for "
                              f"{x.size} states", where=event.name)
        return arr

    def check_storm(self, t: float, x: np.ndarray) -> None:
        """Stop an event storm: more than ``max_events`` events in the run, or more than
        :data:`STORM_COUNT` within :data:`STORM_WINDOW` s of simulated time."""
        records = self.records
        count = len(records)
        if count <= STORM_COUNT and count <= self.max_events:
            return
        recent = [r.name for r in records[-(STORM_COUNT + 1):]]
        name = max(set(recent), key=recent.count)
        span = records[-1].time - records[-(STORM_COUNT + 1)].time if count > STORM_COUNT \
            else math.inf
        if count > self.max_events:
            what = f"event storm: more than {self.max_events} events (mostly {name!r})"
        elif span <= STORM_WINDOW * max(1.0, abs(t)):
            what = f"event storm: {STORM_COUNT + 1} events of {name!r} within {span:.3g} s"
        else:
            return
        raise SolverError(what, time=t, states=self.diagnose(t, x),
                          hint=f"event {name!r} chatters: a switch toggling back and forth "
                               "wants hysteresis (or a deadband) in its switching condition; "
                               "raise max_events only if so many events are genuine")
