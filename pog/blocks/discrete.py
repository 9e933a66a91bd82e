"""Discrete blocks: values switched at scheduled times, latched state machines (rule (7))
and relays with hysteresis. Their mode is a run-time variable changed only at events."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import sympy as sp

from ..errors import SignalError
from .base import Block, BlockContext

__all__ = ["ScheduledSwitch", "StateMachine", "Hysteresis"]


class ScheduledSwitch(Block):
    """A value switched at scheduled times (gear index, mass steps): ``initial`` until
    ``times[0]``, then ``values[k]`` from ``times[k]`` on. A discrete variable, exact at the
    switching times."""

    feedthrough = False

    def __init__(self, name: str, times: Sequence[float], values: Sequence[float], *,
                 initial: float | None = None):
        super().__init__(name, ())
        self.times = np.asarray(times, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if self.times.shape != self.values.shape or np.any(np.diff(self.times) < 0):
            raise SignalError(f"switch {name!r}: times must be sorted, one per value",
                              where=name)
        self.initial = float(self.values[0] if initial is None else initial)

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        d = ctx.discrete("value", self.initial)
        ctx.schedule(self.times, [{"value": float(v)} for v in self.values])
        return [d]


class StateMachine(Block):
    """A latched state machine on one input signal (rule (7) of the paper).

    ``modes`` are names (output: the mode's index, as a float); ``transitions`` are
    ``(from_mode, to_mode, threshold, direction)``: leave ``from_mode`` for ``to_mode`` when
    the input crosses ``threshold`` upward (``direction=+1``) or downward (``-1``). A mode
    is held (latched) until one of its transitions fires; the first listed transition wins
    when several fire together (priority). Crossings are located as solver events.
    """

    feedthrough = False

    def __init__(self, name: str, input: str, modes: Sequence[str],
                 transitions: Sequence[tuple[str, str, float, int]], *, initial: str | None = None):
        super().__init__(name, [input])
        self.modes = list(modes)
        for fr, to, thr, d in transitions:
            if fr not in self.modes or to not in self.modes:
                raise SignalError(f"state machine {name!r}: transition {fr!r} → {to!r} "
                                  "names an unknown mode", where=name,
                                  hint="modes: " + ", ".join(self.modes))
            if d not in (1, -1):
                raise SignalError(f"state machine {name!r}: direction must be +1 or -1",
                                  where=name)
        self.transitions = list(transitions)
        self.initial = initial or self.modes[0]

    def equations(self, ins: list[sp.Expr], ctx: BlockContext) -> list[sp.Expr]:
        d = ctx.discrete("mode", float(self.modes.index(self.initial)))
        for k, (fr, to, thr, direction) in enumerate(self.transitions):
            ctx.event(f"{self.name}: {fr} → {to}", ins[0] - ctx.param(f"threshold{k}", thr),
                      direction, when={"mode": float(self.modes.index(fr))},
                      set={"mode": float(self.modes.index(to))})
        return [d]


class Hysteresis(StateMachine):
    """Latched relay: output 1 after the input rises above ``high``, 0 after it falls below
    ``low`` (held in between)."""

    def __init__(self, name: str, input: str, low: float, high: float, *, initial: int = 0):
        if not low < high:
            raise SignalError(f"hysteresis {name!r}: low {low} must be below high {high}",
                              where=name)
        super().__init__(name, input, ["off", "on"],
                         [("off", "on", high, 1), ("on", "off", low, -1)],
                         initial="on" if initial else "off")

