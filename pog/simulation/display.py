"""How a run shows itself: a compact HTML table for Jupyter and matplotlib plots of channels.

:func:`result_html` is :meth:`pog.Result._repr_html_` (channels, energy balance, events,
timing); :func:`plot_channels` is :meth:`pog.Result.plot`; :func:`html_table` is the one
table writer, used by :class:`pog.study.StudyResult` too.
"""

from __future__ import annotations

import html
import math
from typing import TYPE_CHECKING, Any, Sequence

from ..errors import SignalError

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .result import Result

__all__ = ["html_table", "result_html", "plot_channels", "channel_unit"]

#: channel names shown in the table before "… and N more"
_SHOWN = 24
#: events listed in the table
_EVENTS = 8


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return html.escape(str(value))


def html_table(rows: Sequence[Sequence[Any]], header: Sequence[str] | None = None, *,
               caption: str | None = None) -> str:
    """An HTML ``<table>`` of ``rows`` (cells escaped; floats to 6 significant digits)."""
    out = ["<table>"]
    if caption:
        out.append(f"<caption style='text-align:left'>{html.escape(caption)}</caption>")
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
                   + "</tr>")
    out += ["<tr>" + "".join(f"<td>{_cell(c)}</td>" for c in r) + "</tr>" for r in rows]
    out.append("</table>")
    return "".join(out)


def channel_unit(name: str, result: "Result") -> str:
    """The unit of a channel where it follows from its name: ``P_*`` W, ``W_*`` and
    ``E_*`` J, ``t`` s; else the unit the result was given, or ``""``."""
    if name in result.units:
        return result.units[name]
    if name == "t":
        return "s"
    if name.startswith("P_"):
        return "W"
    if name.startswith(("W_", "E_")):
        return "J"
    return ""


def _names(names: Sequence[str]) -> str:
    shown = ", ".join(names[:_SHOWN])
    more = len(names) - _SHOWN
    return shown + (f", … and {more} more" if more > 0 else "")


def result_html(result: "Result") -> str:
    """The run as a compact HTML summary: its span and channels, the energy balance, the
    events and the solver's statistics."""
    t = result.t
    span = f"{t[0]:g} … {t[-1]:g} s" if len(t) else "empty"
    states = [n for n in result.state_names if n in result.channels]
    others = [n for n in result.names if n not in states]
    rows: list[list[Any]] = [["samples", f"{len(t)}, t = {span}"],
                             ["states", _names(states) or "none"],
                             ["other channels", _names(others) or "none"]]
    parts = [html_table(rows, caption="pog.Result")]
    eb = result.energy_balance
    if eb is not None:
        terms = [(f"supplied by {k}", v) for k, v in eb.supplied.items()]
        terms += [(f"dissipated in {k}", v) for k, v in eb.dissipated.items()]
        terms += [(f"exchanged through {k}", v) for k, v in eb.exchanged.items()]
        terms += [(f"added at event {k}", v) for k, v in eb.at_events.items()]
        terms += [(f"ΔE of {k}", v) for k, v in eb.stored_change.items()]
        terms.append(("closure error", eb.error))
        terms.append(("relative closure error", eb.relative_error))
        parts.append(html_table([[k, v] for k, v in terms], ["energy balance", "J"]))
    if result.events:
        ev = [[e.name, e.time] for e in result.events[:_EVENTS]]
        if len(result.events) > _EVENTS:
            ev.append([f"… and {len(result.events) - _EVENTS} more", ""])
        parts.append(html_table(ev, ["event", "t (s)"],
                                caption=f"{len(result.events)} event(s)"))
    st = result.stats
    timing = [[k, st[k]] for k in ("method", "backend", "nsteps", "nrejected", "nfev",
                                   "wall_time") if k in st]
    if timing:
        parts.append(html_table(timing, ["solver", ""]))
    return "<div>" + "".join(parts) + "</div>"


def plot_channels(result: "Result", channels: Sequence[str], *, ax: "Axes | None" = None,
                  title: str | None = None) -> "Figure":
    """Plot ``channels`` of ``result`` against ``t`` (s); see :meth:`pog.Result.plot`."""
    if any(not isinstance(c, str) for c in channels):
        raise SignalError("plot takes channel names", where=repr(channels),
                          hint="e.g. result.plot('omega', 'I_a')")
    names = list(channels) or [n for n in result.state_names if n in result.channels]
    if not names:
        raise SignalError("the result has no states to plot by default",
                          hint="name the channels: " + _names(result.names))
    data = [(n, result[n]) for n in names]  # an unknown name fails here, with a suggestion
    import matplotlib.pyplot as plt

    fig: Any
    if ax is not None:
        fig = ax.figure
        axes = [ax] * len(data)
    else:
        fig, grid = plt.subplots(len(data), 1, sharex=True, squeeze=False,
                                 figsize=(7.0, 1.2 + 1.9 * len(data)))
        axes = list(grid[:, 0])
    for a, (n, y) in zip(axes, data):
        unit = channel_unit(n, result)
        a.plot(result.t, y, label=n)
        if ax is None:
            a.set_ylabel(f"{n} ({unit})" if unit else n)
        a.grid(True, alpha=0.3)
    if ax is not None:
        ax.legend()
    axes[-1].set_xlabel("t (s)")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig
