"""The paper's Figs. 7–9 from a simulated cycle (matplotlib, no display needed).

* Fig. 7: planetary speeds (ICE and EM1 desired and actual, EM2, ring) and torques (ICE and
  EM2 desired and actual; EM1 desired and actual, and the ring's load torque), with the
  machines' envelopes ``±T_lim(w(t))`` and maximum speed as dotted lines;
* Fig. 8: vehicle speed (desired and actual, with ``t1, t2, t1', t2'``), engaged gear,
  motive and load forces with the pumps' power, and ``V_s`` with the thresholds of rule (7);
* Fig. 9: the ICE operating points on the BSFC map, with the minimum-consumption path and
  ``Q_opt``, ``Q_req``, ``Q_max``, ``Q_min``;
* the electric envelopes (:func:`fig_electric`): each machine's operating points in the
  torque–speed plane inside its envelope ``±T_lim(w)`` and maximum speed, the DC bus
  against its reference, the supercapacitor's current and the DC/DC's power against their
  limits (:mod:`hewl.limits`).
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import sys

import matplotlib as mpl
import numpy as np
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pog.io import atomic_path

from .engine import RPM
from .figure_ticks import freeze_ticks
from .limits import MACHINES, em_torque_limit, machine_envelope
from .strategy import MODES

__all__ = ["fig7", "fig8", "fig9", "fig10", "fig_electric", "save_figure", "draw_bsfc_map"]


def save_figure(fig: Figure, path: str | os.PathLike, *, dpi: int = 110) -> pathlib.Path:
    """Save ``fig`` as the PNG ``path`` through a temporary file renamed over it (a broken
    run never leaves a truncated image under the final name), then release it from pyplot
    if pyplot made it. Returns the path.

    The ticks of a figure not made by pyplot are drawn as a few plain artists first
    (:func:`hewl.figure_ticks.freeze_ticks`: the same marks, labels and grid, at half the
    cost of drawing the figure); such a figure's ticks no longer follow its limits."""
    path = pathlib.Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            if type(fig.canvas) in (FigureCanvasBase, FigureCanvasAgg):
                canvas = FigureCanvasAgg(fig)  # its renderer measures the labels
                with _dpi(fig, dpi):
                    freeze_ticks(fig)
                    canvas.draw()
                _write_png(canvas, tmp, dpi)
            else:
                fig.savefig(tmp, dpi=dpi, pil_kwargs={"compress_level": 3})
    finally:
        plt = sys.modules.get("matplotlib.pyplot")
        if plt is not None:  # a figure of pyplot stays open until closed
            plt.close(fig)
    return path


def _write_png(canvas: FigureCanvasAgg, path, dpi: float) -> None:
    """The drawn ``canvas`` as the PNG ``path``, what ``savefig`` writes but in RGB when
    the image is opaque (every figure here: no alpha channel to compress) and at zlib
    level 3 instead of 6: compressing was a fifth of the time of writing a figure (the
    files are a few per cent smaller than savefig's RGBA at level 6)."""
    from PIL import Image, PngImagePlugin

    rgba = np.asarray(canvas.buffer_rgba())
    opaque = bool(rgba[..., 3].min() == 255)
    image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]) if opaque else rgba)
    info = PngImagePlugin.PngInfo()
    info.add_text("Software", f"Matplotlib version{mpl.__version__}, https://matplotlib.org/")
    image.save(path, format="png", compress_level=3, dpi=(dpi, dpi), pnginfo=info)


@contextlib.contextmanager
def _dpi(fig: Figure, dpi: float):
    old = fig.dpi
    fig.set_dpi(dpi)
    try:
        yield
    finally:
        fig.set_dpi(old)


def _margins(width: float, height: float, *, left: float = 0.8, right: float = 0.25,
             bottom: float = 0.5, top: float = 0.45) -> dict:
    """Fixed margins (inches → figure fractions): the figures' labels are of known size, and
    matplotlib's constrained layout, which measures every text first, cost about a third of
    the time of writing the figures."""
    return dict(left=left / width, right=1 - right / width, bottom=bottom / height,
                top=1 - top / height)


def _title(ax, text: str, **kw) -> None:
    """``ax``'s title at the axes' top (``y=1``, where matplotlib puts it above bottom-tick
    axes anyway): a title placed automatically measures every axis of its row at each
    draw, a sixth of the drawing of the electric figure."""
    ax.set_title(text, y=1.0, **kw)


def _axes(rows: int, height: float = 2.6, sharex: bool = True, *, right: float = 0.25):
    fig = Figure(figsize=(10, height * rows))
    axes = fig.subplots(rows, 1, sharex=sharex, gridspec_kw=dict(
        hspace=0.12, **_margins(10, height * rows, right=right)))
    return fig, np.atleast_1d(axes)


def fig7(run) -> Figure:
    """Planetary gear set angular velocities and torques."""
    c = run.columns
    t = c["t"]
    fig, ax = _axes(3)
    k = 30 / np.pi
    ax[0].plot(t, c["w_ice_des"] * k, "--", color="C0", label="ω_ice,des")
    ax[0].plot(t, c["w_ice"] * k, color="C0", label="ω_ice = ω_c")
    if "w_ice_cap" in c and np.any(np.isfinite(c["w_ice_cap"])):
        # the bus cap on the ICE set point (hewl.buscap), drawn where it lies below Q_max
        top = run.strategy.Q_max.w
        cap = np.where(c["w_ice_cap"] < top * (1 - 2e-3), c["w_ice_cap"], np.nan)
        if np.any(np.isfinite(cap)):
            ax[0].plot(t, cap * k, ":", color="C0", lw=1.5,
                       label="ω_cap (what the bus absorbs)")
    ax[0].plot(t, c["w_em1_des"] * k, "--", color="C1", label="ω_EM1,des")
    ax[0].plot(t, c["w_em1"] * k, color="C1", label="ω_EM1 = ω_m")
    ax[0].plot(t, c["w_em2"] * k, color="C2", label="ω_EM2 = ω_s")
    ax[0].plot(t, c["w_r"] * k, color="C3", label="ω_r")
    ax[0].set_ylabel("speed [rpm]")
    ax[1].plot(t, c["T_ice_des"], "--", color="C0", label="T_ice,des")
    ax[1].plot(t, c["T_ice"], color="C0", label="T_ice = T_c")
    ax[1].plot(t, c["T_em2_des"], "--", color="C2", label="T_EM2,des")
    ax[1].plot(t, c["T_em2"], color="C2", label="T_EM2 = T_s")
    ax[1].set_ylabel("torque [N m]")
    ax[2].plot(t, c["T_em1_des"], "--", color="C1", label="T_EM1,des")
    ax[2].plot(t, c["T_em1"], color="C1", label="T_EM1 = T_m")
    ax[2].plot(t, c["T_r"], color="C3", label="T_r (load on the ring)")
    ax[2].set_ylabel("torque [N m]")
    ax[2].set_xlabel("time [s]")
    # the machines' envelopes at their speeds, and their maximum speed (hewl.limits)
    v = run.values
    if "lim.T_em1" in v:
        ax[0].axhline(v["lim.w_em1"] / RPM, color="gray", ls=":", lw=1,
                      label="EM maximum speed")
        for a, em, col in ((ax[1], "em2", "C2"), (ax[2], "em1", "C1")):
            lim = em_torque_limit(c[f"w_{em}"], v, em)
            a.plot(t, lim, ":", color=col, lw=1, label=f"{em.upper()} envelope")
            a.plot(t, -lim, ":", color=col, lw=1)
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="upper right", fontsize=8, ncol=3)
    fig.suptitle(f"Fig. 7 — planetary gear set ({run.summary['model']} model, cycle "
                 f"{run.summary['cycle']})")
    return fig


def fig8(run) -> Figure:
    """Vehicle speed; engaged gear; wheel forces and pumps' power; supercapacitor voltage."""
    c = run.columns
    t = c["t"]
    fig, ax = _axes(4, right=0.75)  # room for the power axis and the V_s labels
    ax[0].plot(t, c["v_des"] * 3.6, "b--", label="v_des")
    ax[0].plot(t, c["v"] * 3.6, "k", lw=1, label="v")
    steps = run.cycle.step_times("M")
    ax[0].plot(steps, np.interp(steps, t, c["v"]) * 3.6, "ro", label="t₁, t₂, t₁′, t₂′")
    ax[0].set_ylabel("speed [km/h]")
    ax[1].step(t, c["gear"], where="post", color="C4")
    ax[1].set_ylabel("gear")
    ax[1].set_yticks(range(-3, 5))
    motive = _motive_force(run)
    ax[2].plot(t, motive / 1e3, color="C0", label="motive (tyre) force")
    ax[2].plot(t, c["F_l"] / 1e3, "k--", label="load force F_l")
    ax[2].set_ylabel("force [kN]")
    a2 = ax[2].twinx()
    a2.plot(t, c["P_pp"] / 1e3, color="violet", label="pumps P_pp")
    a2.set_ylabel("power [kW]", color="violet")
    s = run.strategy
    ax[3].plot(t, c["V_s"], color="C2", label="V_s")
    for name, v, style in (("min", s.V_min, ":"), ("low", s.V_low, "--"), ("ref", s.V_ref, "-."),
                           ("up", s.V_up, "--"), ("full", s.V_full, "-")):
        ax[3].axhline(v, color="gray", ls=style, lw=0.8)
        ax[3].text(t[-1], v, f" V_s,{name}", va="center", fontsize=8)
    # shade the time spent away from Q_opt, labelled with the mode of rule (7)
    modes = c["mode"]
    change = np.flatnonzero(np.diff(modes)) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, len(modes) - 1]
    for a, b in zip(starts, ends):
        if modes[a] != 0:
            ax[3].axvspan(t[a], t[b], color="orange", alpha=0.15)
            ax[3].text((t[a] + t[b]) / 2, s.V_up, MODES[modes[a]], ha="center", va="bottom",
                       fontsize=8)
    ax[3].set_ylabel("voltage [V]")
    ax[3].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(loc="upper right", fontsize=8, ncol=3)
    ax[3].legend(loc="lower left", fontsize=8)
    h1, l1 = ax[2].get_legend_handles_labels()
    h2, l2 = a2.get_legend_handles_labels()
    ax[2].legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8, ncol=3)
    fig.suptitle("Fig. 8 — vehicle speed, gear, forces and pumps' power, supercapacitor")
    return fig


def _motive_force(run) -> np.ndarray:
    return run.columns["F_tyre"]


def fig10(run) -> Figure:
    """The machine at its limits: the supercapacitor in its window (the hardware limits
    ``st.V_min``, ``st.V_max`` and the full store's ``V_s,full``), the service brake's force
    against the regenerative power EM1 sends to the bus, and the wheels' slip against the
    slip curve's peak, with the friction used against the friction available."""
    from .transmission import peak_slip

    c, v, s = run.columns, run.values, run.strategy
    t = c["t"]
    fig, ax = _axes(3, right=0.9)  # room for the twin axes' labels on the right
    ax[0].plot(t, c["V_s"], color="C2",
               label=f"V_s (window {v['st.V_min']:.0f} … {v['st.V_max']:.0f} V; "
                     "st.V_min is below the axis)")
    for name, lvl, style in (("st.V_max", v["st.V_max"], "-"), ("V_s,full", s.V_full, "--"),
                             ("V_s,up", s.V_up, ":"), ("V_s,ref", s.V_ref, "-.")):
        ax[0].axhline(lvl, color="r" if name == "st.V_max" else "gray", ls=style, lw=0.9)
        ax[0].text(t[-1], lvl, f" {name}", va="center", fontsize=8)
    ax[0].set_ylabel("voltage [V]")
    ax[1].plot(t, c["F_b"] / 1e3, color="C3", label="service brake F_b")
    ax[1].set_ylabel("force [kN]")
    a1 = ax[1].twinx()
    a1.plot(t, -np.minimum(c["T_em1"] * c["w_em1"], 0.0) / 1e3, color="C0", lw=0.8,
            label="EM1 regeneration")
    a1.set_ylabel("power [kW]", color="C0")
    h1, l1 = ax[1].get_legend_handles_labels()
    h2, l2 = a1.get_legend_handles_labels()
    ax[1].legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8)
    ax[2].plot(t, c["slip"], color="C4", label="slip s")
    if v.get("tyre_slip", 1.0):
        sp = peak_slip(v)
        for lvl in (sp, -sp):
            ax[2].axhline(lvl, color="r", ls="--", lw=0.9)
        ax[2].text(t[-1], sp, " peak", va="center", fontsize=8)
    ax[2].set_ylabel("slip [-]")
    a2 = ax[2].twinx()
    a2.plot(t, np.abs(c["F_tyre"]) / (c["M_v"] * 9.81), color="C1", lw=0.8,
            label="friction used |F|/(M_v g)")
    a2.axhline(v["tr.mu_D"], color="C1", ls=":", lw=0.9)
    a2.set_ylabel("friction [-]", color="C1")
    h1, l1 = ax[2].get_legend_handles_labels()
    h2, l2 = a2.get_legend_handles_labels()
    ax[2].legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8)
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(loc="lower left", fontsize=8)
    fig.suptitle("Fig. 10 — the machine at its limits: store window, braking, traction")
    return fig


def draw_bsfc_map(ax, eng) -> None:
    """The engine ``eng``'s BSFC map (g/kWh contours), full-load curve and eq. (6)'s path on
    the axes ``ax`` (speed in rpm, torque in N m)."""
    w = np.linspace(700, 2250, 120) * RPM
    T = np.linspace(0, 1250, 120)
    W, TT = np.meshgrid(w, T)
    full = eng.full_load_torque(w)
    inside = (TT >= eng.low_torque_Nm) & (TT <= eng.full_load_torque(W))
    bsfc = np.where(inside, eng.bsfc_v(W, np.maximum(TT, eng.low_torque_Nm)), np.nan)
    levels = [192, 194, 197, 200, 205, 210, 220, 235, 250, 275, 300, 350]
    cs = ax.contour(W / RPM, TT, bsfc, levels=levels, cmap="viridis", linewidths=0.8)
    ax.clabel(cs, fmt="%d", fontsize=7)
    ax.plot(w / RPM, full, "k", lw=1.5, label="full load")
    wp = np.linspace(eng.path_w_min, eng.path_meets_full_load(), 100)
    ax.plot(wp / RPM, eng.path_torque(wp), "m", lw=2, label="minimum-consumption path, eq. (6)")
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("engine torque [N m]")
    ax.set_xlim(700, 2250)
    ax.set_ylim(0, 1300)
    ax.grid(alpha=0.3)


def fig9(run) -> Figure:
    """ICE operating points on its specific-consumption map."""
    fig = Figure(figsize=(9, 6.5))
    ax = fig.subplots(gridspec_kw=_margins(9, 6.5, top=0.4))
    draw_bsfc_map(ax, run.strategy.engine)
    c = run.columns
    ax.plot(c["w_ice"] / RPM, c["T_ice"], ".", color="C3", ms=3, alpha=0.6, zorder=5,
            label="operating points")
    s = run.strategy
    for name, q in (("opt", s.Q_opt), ("req", s.Q_req()[0]), ("max", s.Q_max),
                    ("min", s.Q_min)):
        ax.plot(q.w / RPM, q.T, "o", mfc="white", mec="k", ms=8)
        ax.annotate(f"Q_{name}", (q.w / RPM, q.T), textcoords="offset points",
                    xytext=(6, -12), fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    _title(ax, "Fig. 9 — ICE operating points on the BSFC map (g/kWh)")
    return fig


def fig_electric(run) -> Figure:
    """The electric envelopes: EM1 and EM2 operating points (torque against speed) with
    their envelopes ``±T_lim(w)`` and maximum speeds; ``V_dc`` against ``V_dc,ref``; the
    supercapacitor current and the DC/DC power against their limits."""
    c, v = run.columns, run.values
    t = c["t"]
    fig = Figure(figsize=(11, 8.5))
    # fixed margins as the other figures (room for the twin power axis on the right)
    ax = fig.subplots(2, 2, gridspec_kw=dict(wspace=0.3, hspace=0.3,
                                             **_margins(11, 8.5, right=0.8, top=0.6)))
    for a, em in zip(ax[0], MACHINES):
        T0, P, w_max = machine_envelope(v, em)
        w = np.linspace(-w_max, w_max, 801)
        lim = em_torque_limit(w, v, em)
        a.plot(w / RPM, lim, "k", lw=1.5, label="envelope ±T_lim(ω)")
        a.plot(w / RPM, -lim, "k", lw=1.5)
        for s in (-1, 1):
            a.axvline(s * w_max / RPM, color="r", ls="--", lw=1,
                      label="maximum speed" if s > 0 else None)
        a.plot(c[f"w_{em}"] / RPM, c[f"T_{em}_des"], ".", ms=2, color="C1", alpha=0.5,
               label="torque asked for")
        a.plot(c[f"w_{em}"] / RPM, c[f"T_{em}"], ".", ms=2, color="C0", alpha=0.6,
               label="torque given")
        a.set_xlabel(f"{em.upper()} speed [rpm]")
        a.set_ylabel(f"{em.upper()} torque [N m]")
        a.set_ylim(-1.25 * T0, 1.25 * T0)
        _title(a, f"{em.upper()}: {T0:.0f} N m, {P / 1e3:.0f} kW, {w_max / RPM:.0f} rpm, "
                    f"inverter {v['lim.I_inv']:.0f} A", fontsize=9)
    a = ax[1, 0]
    a.plot(t, c["V_dc"], color="C0", lw=0.8, label="V_dc")
    ref = v["V_dc_ref"]
    a.axhline(ref, color="k", ls="--", lw=0.8, label="V_dc,ref")
    # the bus's floors: the store's voltage (a boost converter needs V_dc > V_s) and where
    # EM1's undervoltage derating starts
    a.plot(t, c["V_s"], color="C3", lw=0.8, label="V_s (the bus must stay above)")
    if "lim.V_dc_derate" in v:
        a.axhline(v["lim.V_dc_derate"], color="C1", ls=":", lw=1, label="EM1 derating")
    a.legend(fontsize=7, loc="lower right")
    dev = run.summary.get("dc_bus_deviation_V", float(np.max(np.abs(c["V_dc"] - ref))))
    _title(a, f"DC bus: {dev:.2f} V at most from its reference", fontsize=9)
    a.set_ylabel("voltage [V]")
    a.set_xlabel("time [s]")
    a = ax[1, 1]
    a.plot(t, c["I_s"], color="C2", lw=0.8, label="Î_L (supercapacitor, DC/DC inductor)")
    I_max = min(v["lim.I_dcdc"], v["lim.I_s"])
    for s in (-1, 1):
        a.axhline(s * I_max, color="C2", ls="--", lw=1,
                  label="DC/DC current limit" if s > 0 else None)
    a.set_ylabel("current [A]")
    a.set_xlabel("time [s]")
    a.set_ylim(-1.3 * I_max, 1.3 * I_max)
    a2 = a.twinx()
    a2.plot(t, c["V_dc"] * c["I_L"] / 1e3, color="C4", lw=0.8, label="DC/DC power")
    for s in (-1, 1):
        a2.axhline(s * v["lim.P_dcdc"] / 1e3, color="C4", ls=":", lw=1,
                   label="DC/DC power limit" if s > 0 else None)
    a2.set_ylim(-1.6 * v["lim.P_dcdc"] / 1e3, 1.6 * v["lim.P_dcdc"] / 1e3)
    a2.set_ylabel("power [kW]", color="C4")
    h1, l1 = a.get_legend_handles_labels()
    h2, l2 = a2.get_legend_handles_labels()
    a.legend(h1 + h2, l1 + l2, loc="lower left", fontsize=7, ncol=2)
    _title(a, "supercapacitor current and DC/DC power", fontsize=9)
    for a in ax.flat:
        a.grid(alpha=0.3)
    for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
        a.legend(loc="lower left", fontsize=7)
    fig.suptitle(f"Electric envelopes ({run.summary['model']} model, cycle "
                 f"{run.summary['cycle']})")
    return fig
