"""Work cycles: the desired vehicle speed, gear, digging force, pump power and vehicle mass
over time, read from a CSV file.

File format (``docs/hewl.md``): ``#`` starts a comment line; the first other line is the
header ``t [s], v [km/h], gear, F_dig [kN], P_pp [kW], M [kg]`` (any order, units in
brackets: any unit :mod:`pog.units` reads of the column's dimension, ``t [min]`` or
``M [t]``, converted to SI once at load); each further line is a time with breakpoints.
An empty cell means "no breakpoint of this column at this time". ``t`` and ``v`` are
required; ``gear`` defaults to +1, ``F_dig`` and ``P_pp`` to 0, ``M`` to the empty mass.
``v``, ``F_dig`` and ``P_pp`` are linear between their breakpoints, ``gear`` and ``M`` are
steps held until their next value. Gears: ``+1 … +4`` forward, ``−1 … −3`` reverse, ``0`` a
shuttle shift at standstill (the last ratio is kept).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import pathlib
import re
from typing import Mapping

import numpy as np

import pog
from pog.io.locations import located_class
from pog.units import check_unit, unit_factor

__all__ = ["Cycle", "load_cycle", "loads_cycle", "shipped_cycles", "CHANNELS"]

_DATA = pathlib.Path(__file__).resolve().parent / "data"

#: column name → (SI unit, interpolation, required)
CHANNELS: Mapping[str, tuple[str, str, bool]] = {
    "t": ("s", "time", True),
    "v": ("m/s", "linear", True),
    "gear": ("", "step", False),
    "F_dig": ("N", "linear", False),
    "P_pp": ("W", "linear", False),
    "M": ("kg", "step", False),
}
GEARS = (-3, -2, -1, 0, 1, 2, 3, 4)
#: longest cycle accepted (s): a day of work; beyond, a typo (a time in ms read as s) would
#: ask for more samples than memory holds
MAX_DURATION = 86_400.0
_HEADER = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[([^\]]*)\])?\s*")


@dataclasses.dataclass(frozen=True)
class Cycle:
    """A work cycle: per channel, the breakpoint times and values (SI units).

    ``v`` m/s (signed: negative in reverse), ``F_dig`` N (opposing forward motion),
    ``P_pp`` W (pump power at the DC bus), ``M`` kg, ``gear`` the signed gear index.
    """

    name: str
    breakpoints: Mapping[str, tuple[np.ndarray, np.ndarray]]
    source: str = ""

    @property
    def duration(self) -> float:
        """Length of the cycle (s)."""
        return float(max(t[-1] for t, _ in self.breakpoints.values()))

    def value(self, channel: str, t: float | np.ndarray) -> float | np.ndarray:
        """The channel at time(s) ``t``: linear channels interpolated (held at the ends),
        step channels held at their last breakpoint ``≤ t``."""
        ts, vs = self.breakpoints[channel]
        kind = CHANNELS[channel][1]
        if kind == "linear":
            return np.interp(t, ts, vs)
        idx = np.searchsorted(ts, t, side="right") - 1
        idx = np.clip(idx, 0, len(ts) - 1)
        out = vs[idx]
        return out if np.ndim(t) else float(out)

    def step_times(self, channel: str) -> np.ndarray:
        """Times at which a step channel changes value."""
        ts, vs = self.breakpoints[channel]
        change = np.nonzero(np.diff(vs) != 0)[0] + 1
        return ts[change]

    def with_pump_offset(self, offset_W: float, *, name: str | None = None) -> "Cycle":
        """The same cycle with a constant power added to ``P_pp`` (W)."""
        bp = dict(self.breakpoints)
        ts, vs = bp["P_pp"]
        bp["P_pp"] = (ts, vs + offset_W)
        return dataclasses.replace(self, name=name or f"{self.name}+{offset_W / 1e3:g}kW",
                                   breakpoints=bp)

    def repeated(self, n: int) -> "Cycle":
        """The cycle run ``n`` times back to back (``n`` × :attr:`duration`): each channel
        holds its last value to the end of each repetition; where a linear channel's start
        differs from its end, the next repetition ramps to it over 1 ms."""
        n = int(n)
        if n < 1:
            raise pog.ParameterError(f"a cycle repeats a whole number of times >= 1, not {n}",
                                     where="repeated")
        D = self.duration
        bp = {}
        for ch, (ts, vs) in self.breakpoints.items():
            linear = CHANNELS[ch][1] == "linear"
            T, V = [], []
            ts0 = np.asarray(ts, dtype=float)
            vs0 = np.asarray(vs, dtype=float)
            if ts0[0] > 0:  # held at its first value from the start of each repetition
                ts0, vs0 = np.concatenate([[0.0], ts0]), np.concatenate([[vs0[0]], vs0])
            for i in range(n):
                ti = ts0 + i * D
                if i and linear and vs0[0] != V[-1][-1] and ti[0] <= T[-1][-1]:
                    ti = ti.copy()
                    ti[0] = T[-1][-1] + 1e-3
                T.append(ti)
                V.append(vs0)
                if ts0[-1] < D:
                    T.append(np.array([(i + 1) * D]))
                    V.append(np.array([vs0[-1]]))
            T, V = np.concatenate(T), np.concatenate(V)
            keep = np.ones(len(T), dtype=bool)
            keep[1:] = ~((np.diff(T) <= 0) & (np.diff(V) == 0))  # repeated identical points
            bp[ch] = (T[keep], V[keep])
        return dataclasses.replace(self, name=f"{self.name}x{n}", breakpoints=bp)

    def sample(self, dt: float = 0.01) -> dict[str, np.ndarray]:
        """Every channel on a uniform grid (for plots and CSV output)."""
        t = np.arange(0.0, self.duration + dt / 2, dt)
        return {"t": t, **{c: np.asarray(self.value(c, t), dtype=float)
                           for c in self.breakpoints}}


def shipped_cycles() -> dict[str, pathlib.Path]:
    """Cycles shipped with hewl, by name (``realistic``, ``paper``)."""
    return {p.stem.removeprefix("cycle_"): p for p in sorted(_DATA.glob("cycle_*.csv"))}


def load_cycle(path_or_name: str | pathlib.Path, *, empty_mass: float = 14.4e3) -> Cycle:
    """Load a shipped cycle by name (see :func:`shipped_cycles`) or a cycle from a CSV file.

    A shipped name wins over a file or folder of that name in the working folder
    (``--out paper`` does not hide the cycle ``paper``); write ``./paper`` to read a local
    file of that name."""
    shipped = shipped_cycles()
    if isinstance(path_or_name, str) and path_or_name in shipped:
        p = shipped[path_or_name]
    else:
        p = pathlib.Path(path_or_name)
        try:
            is_file, exists = p.is_file(), p.exists()
        except (OSError, ValueError) as exc:  # a name too long for the file system, a NUL
            raise pog.ModelFileError(f"not a usable file name: "
                                     f"{getattr(exc, 'strerror', None) or exc}",
                                     file=str(path_or_name)[:80]) from None
        if not exists:
            raise pog.ModelFileError(f"no cycle file or shipped cycle named "
                                     f"{str(path_or_name)!r}", file=str(path_or_name),
                                     hint="shipped cycles: " + ", ".join(shipped))
        if not is_file:
            raise pog.ModelFileError("not a cycle file (a folder?)", file=str(path_or_name),
                                     hint="give a CSV file or a shipped cycle: " +
                                          ", ".join(shipped))
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise pog.ModelFileError(f"cannot read the cycle file: {exc}", file=str(p)) from None
    return loads_cycle(text, source=str(p), name=p.stem.removeprefix("cycle_"),
                       empty_mass=empty_mass)


def loads_cycle(text: str, *, source: str = "<cycle>", name: str = "cycle",
                empty_mass: float = 14.4e3) -> Cycle:
    """Parse a cycle from CSV text; errors name the file, the line and the column."""
    def err(msg, line=None, col=None, hint=None):
        return pog.ModelFileError(msg, file=source, line=line, column=col, hint=hint)

    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise err("the cycle file has no header line",
                  hint="first line: t [s],v [km/h],gear,F_dig [kN],P_pp [kW],M [kg]")
    head_no, head = lines[0]
    header = _cells(head, err, head_no)
    columns: list[tuple[str, float]] = []
    for j, cell in enumerate(header, 1):
        m = _HEADER.fullmatch(cell)
        if not m:
            raise err(f"cannot read header cell {cell!r}", head_no, j,
                      hint="write NAME or NAME [unit], e.g. v [km/h]")
        cname, unit = m.group(1), (m.group(2) or "").strip()
        if cname not in CHANNELS:
            raise err(f"unknown column {cname!r}", head_no, j,
                      hint="columns: " + ", ".join(CHANNELS))
        if any(c == cname for c, _ in columns):
            raise err(f"column {cname!r} appears twice", head_no, j)
        si_unit = CHANNELS[cname][0]
        if cname == "gear":
            if unit:
                raise err("the gear column takes no unit", head_no, j)
            factor = 1.0
        else:
            if not unit:
                raise err(f"column {cname!r} needs a unit, e.g. {cname} [{si_unit}]", head_no, j)
            try:
                factor = unit_factor(unit, where=f"column {cname!r}")
                check_unit(unit, si_unit, name=cname, where=f"column {cname!r}")
            except pog.UnitError as exc:  # located, and still a UnitError
                raise located_class(pog.UnitError)(exc.message, file=source, line=head_no,
                                                   column=j, hint=exc.hint) from None
        columns.append((cname, factor))
    names = [c for c, _ in columns]
    for cname, (_, _, required) in CHANNELS.items():
        if required and cname not in names:
            raise err(f"required column {cname!r} is missing", head_no,
                      hint="columns present: " + ", ".join(names))
    data: dict[str, list[tuple[float, float]]] = {c: [] for c in names if c != "t"}
    last_t = -math.inf
    for line_no, ln in lines[1:]:
        cells = _cells(ln, err, line_no)
        if len(cells) != len(columns):
            raise err(f"{len(cells)} cells where the header has {len(columns)}", line_no,
                      hint="leave a cell empty (two commas) for no breakpoint")
        row = {}
        for j, ((cname, factor), cell) in enumerate(zip(columns, cells), 1):
            cell = cell.strip()
            if not cell:
                if cname == "t":
                    raise err("the time cell is empty", line_no, j)
                continue
            try:
                val = float(cell)
            except ValueError:
                raise err(f"{cname}: {cell!r} is not a number", line_no, j) from None
            if not math.isfinite(val):
                raise err(f"{cname}: {cell!r} is not a finite number", line_no, j)
            if cname == "gear":
                if val != int(val) or int(val) not in GEARS:
                    raise err(f"unknown gear {cell!r}", line_no, j,
                              hint="gears: +1..+4 forward, -1..-3 reverse, 0 shuttle shift")
            row[cname] = val * factor
            if not math.isfinite(row[cname]):  # finite as written, beyond range in SI
                raise err(f"{cname}: {cell!r} is out of range in SI units", line_no, j)
            if cname == "M" and row[cname] <= 0:
                raise err(f"vehicle mass {cell!r} is not positive", line_no, j)
            if cname == "P_pp" and row[cname] < 0:
                raise err(f"pump power {cell!r} is negative", line_no, j,
                          hint="P_pp is the power the pumps draw, >= 0")
        t = row["t"]
        if t < 0:
            raise err(f"time {t:g} s is negative", line_no, 1)
        if t > MAX_DURATION:
            raise err(f"time {t:g} s is beyond the longest cycle accepted "
                      f"({MAX_DURATION:g} s)", line_no, names.index("t") + 1,
                      hint="times are in the unit of the t column's header, e.g. t [s]")
        if t <= last_t:
            raise err(f"time {t:g} s does not increase (previous {last_t:g} s)", line_no,
                      names.index("t") + 1, hint="times must be strictly increasing")
        last_t = t
        for cname, val in row.items():
            if cname != "t":
                data[cname].append((t, val))
    if len(lines) < 3:
        raise err("the cycle needs at least two time rows", head_no)
    bp: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    end = last_t
    defaults = {"gear": 1.0, "F_dig": 0.0, "P_pp": 0.0, "M": empty_mass}
    for cname in CHANNELS:
        if cname == "t":
            continue
        pts = data.get(cname, [])
        if not pts:
            if cname in names:
                raise err(f"column {cname!r} has no value", head_no, names.index(cname) + 1)
            pts = [(0.0, defaults[cname])]
        ts = np.array([p[0] for p in pts])
        vs = np.array([p[1] for p in pts])
        if ts[0] > 0:  # hold the first value back to t = 0
            ts, vs = np.r_[0.0, ts], np.r_[vs[0], vs]
        if ts[-1] < end:
            ts, vs = np.r_[ts, end], np.r_[vs, vs[-1]]
        bp[cname] = (ts, vs)
    return Cycle(name=name, breakpoints=bp, source=source)


def _cells(line: str, err, line_no: int) -> list[str]:
    """The cells of one CSV line; the csv module's own limits (a cell of over 128 kB, an
    unterminated quote) become located errors."""
    try:
        return next(csv.reader(io.StringIO(line)))
    except csv.Error as exc:
        raise err(f"cannot read the line as CSV: {exc}", line_no,
                  hint="cells are numbers separated by commas") from None

