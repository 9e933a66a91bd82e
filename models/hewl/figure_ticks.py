"""The ticks, tick labels and grid of a figure about to be saved, drawn as a few plain
artists instead of matplotlib's per-tick objects.

matplotlib makes every tick an object of five artists (two tick marks, a grid line, two
labels), copies their properties from the first tick, and lays them out again at each
draw: in the figures of ``hewl simulate`` that was half the time of drawing them. At save
time the axes' limits are final, so :func:`freeze_ticks` asks each axis's own locator and
formatter for the ticks matplotlib would draw (the same positions and label texts), turns
the axis's per-tick machinery off and draws the same marks, labels and grid lines, at the
places matplotlib's own transforms put them, with one line for the marks, one for the
grid and a text per label; the axis label is placed where matplotlib would place it, its
``labelpad`` beyond the labels' extent.

An axis with anything this does not reproduce (a scale other than linear, minor ticks, an
offset or scientific-notation text, tick parameters beyond marks, labels and grid) is left
to matplotlib, as is a figure with a layout engine (its axes move at the draw) and a
figure that is not saved: the figure functions return ordinary, interactive figures.
"""

from __future__ import annotations

import matplotlib as mpl
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.markers import TICKDOWN, TICKLEFT, TICKRIGHT, TICKUP
from matplotlib.text import Text
from matplotlib.ticker import (FixedFormatter, FixedLocator, MaxNLocator, NullLocator,
                               ScalarFormatter)
from matplotlib.transforms import ScaledTranslation

__all__ = ["freeze_ticks"]

#: the tick parameters drawn here (any other set on an axis leaves it to matplotlib)
_HANDLED = {"bottom", "top", "left", "right", "labelbottom", "labeltop", "labelleft",
            "labelright", "gridOn", "grid_alpha"}


def freeze_ticks(fig) -> int:
    """Draw the major ticks of every linear axis of ``fig`` as plain artists (module
    docstring) and switch off the axis's own ticks. ``fig``'s canvas must be the one it
    is saved with, at the dpi it is saved at (the labels' extents place the axis labels).
    Returns the number of axes' axes (x or y) frozen: none in a figure with a layout
    engine (constrained or tight layout moves the axes at the draw, after which
    matplotlib's locators may choose other ticks for the new lengths)."""
    if fig.get_layout_engine() is not None:
        return 0
    renderer = fig.canvas.get_renderer()
    # every axis's ticks first: axes that share an axis share its locator, which the
    # drawing switches off
    todo = [(ax, axis, name, ticks) for ax in fig.axes
            for axis, name in ((ax.xaxis, "x"), (ax.yaxis, "y"))
            if (ticks := _ticks(axis)) is not None]
    for ax, axis, name, ticks in todo:
        _draw(ax, axis, name, *ticks, renderer)
    return len(todo)


def _ticks(axis):
    """``(locations, labels, params)`` of the major ticks matplotlib would draw on
    ``axis``, or ``None`` if it draws something this module does not reproduce."""
    if not axis.get_visible() or axis.get_scale() != "linear":
        return None
    if not isinstance(axis.get_major_locator(), (MaxNLocator, FixedLocator)):
        return None
    if not isinstance(axis.get_minor_locator(), NullLocator):
        return None
    fmt = axis.get_major_formatter()
    if not isinstance(fmt, (ScalarFormatter, FixedFormatter)):
        return None
    params = axis.get_tick_params()
    if set(params) - _HANDLED:
        return None
    locs = np.asarray(axis.get_majorticklocs(), dtype=float)
    labels = fmt.format_ticks(locs)
    if fmt.get_offset():  # a "×10⁶" or "+1e3" beside the axis: matplotlib draws it
        return None
    lo, hi = sorted(axis.get_view_interval())
    tol = 1e-10 * (hi - lo)  # matplotlib keeps the ticks inside the view, to rounding
    keep = (locs >= lo - tol) & (locs <= hi + tol)
    return locs[keep], [lab for lab, k in zip(labels, keep) if k], params


def _draw(ax, axis, name: str, locs, labels, params, renderer) -> None:
    rc = mpl.rcParams
    sides = ("bottom", "top") if name == "x" else ("left", "right")
    size, pad = rc[f"{name}tick.major.size"], rc[f"{name}tick.major.pad"]
    width = rc[f"{name}tick.major.width"]
    color = rc[f"{name}tick.color"]
    labelcolor = rc[f"{name}tick.labelcolor"]
    labelcolor = color if labelcolor == "inherit" else labelcolor
    labelsize = rc[f"{name}tick.labelsize"]
    tr = ax.get_xaxis_transform() if name == "x" else ax.get_yaxis_transform()
    zorder = axis.get_zorder()
    n = len(locs)
    if params.get("gridOn", False) and n:
        # one line through every grid line, broken by NaN (a grid line each, as matplotlib)
        along = np.tile([0.0, 1.0, np.nan], n)
        across = np.repeat(locs, 3)
        xy = (across, along) if name == "x" else (along, across)
        ax.add_artist(Line2D(*xy, transform=tr, color=rc["grid.color"],
                             linewidth=rc["grid.linewidth"], linestyle=rc["grid.linestyle"],
                             alpha=params.get("grid_alpha", rc["grid.alpha"]), zorder=zorder,
                             label="_tick grid"))
    extent = 0.0  # the labels' extent beyond the spine (points), for the axis label
    dpi = ax.get_figure(root=True).dpi
    for k, side in enumerate(sides):
        at = np.full(n, float(k))
        if params.get(side, rc[f"{name}tick.{side}"]) and n:
            marker = ((TICKDOWN, TICKUP) if name == "x" else (TICKLEFT, TICKRIGHT))[k]
            xy = (locs, at) if name == "x" else (at, locs)
            mark = Line2D(*xy, transform=tr, linestyle="none", marker=marker, markersize=size,
                          markeredgewidth=width, color=color, markeredgecolor=color,
                          zorder=zorder, label="_tick marks")
            ax.add_artist(mark)
            mark.set_clip_on(False)
        if not params.get(f"label{side}", rc[f"{name}tick.label{side}"]):
            continue
        # the transforms matplotlib's tick labels use, ``size + pad`` points off the spine
        get = getattr(ax, f"get_{name}axis_text{k + 1}_transform")
        ttr, va, ha = get(size + pad)
        texts = []
        for loc, lab in zip(locs, labels):
            xy = (loc, float(k)) if name == "x" else (float(k), loc)
            text = Text(*xy, lab, transform=ttr, va=va, ha=ha, fontsize=labelsize,
                        color=labelcolor, zorder=zorder)
            ax.add_artist(text)
            text.set_clip_on(False)
            texts.append(text)
        for text in _widest(texts, name, renderer):
            bb = text.get_window_extent(renderer)
            extent = max(extent, (bb.height if name == "x" else bb.width) * 72 / dpi)
    axis.set_major_locator(NullLocator())
    _place_label(ax, axis, name, size + pad + extent if extent else 0.0)


def _widest(texts: list, name: str, renderer) -> list:
    """The tick labels that reach farthest from the spine (the widest on a y axis, the
    tallest on an x axis), by their glyphs' extent alone: a label's whole layout is
    measured only for those (a text's layout cost as much as drawing it)."""
    if len(texts) < 2 or any("$" in t.get_text() for t in texts):  # mathtext: measure all
        return texts
    prop = texts[0].get_fontproperties()
    size = [renderer.get_text_width_height_descent(t.get_text(), prop, ismath=False)
            for t in texts]
    key = [w if name == "y" else h for w, h, _ in size]  # h: the height with the descent
    top = max(key)
    return [t for t, v in zip(texts, key) if v == top]


def _place_label(ax, axis, name: str, extent: float) -> None:
    """The axis label ``labelpad`` points beyond ``extent`` (points) from its spine, where
    matplotlib's own layout puts it from the tick labels' bounding box."""
    pos = axis.get_label_position()
    off = (extent + axis.labelpad) / 72
    sign = -1 if pos in ("bottom", "left") else 1
    dpi_tr = ax.get_figure(root=False).dpi_scale_trans
    edge = 0.0 if pos in ("bottom", "left") else 1.0
    if name == "x":
        xy, shift = (0.5, edge), ScaledTranslation(0, sign * off, dpi_tr)
    else:
        xy, shift = (edge, 0.5), ScaledTranslation(sign * off, 0, dpi_tr)
    axis.set_label_coords(*xy, transform=ax.transAxes + shift)
