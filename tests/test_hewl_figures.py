"""The figures of ``hewl simulate``: what matplotlib would draw, drawn faster.

A saved figure's ticks, tick labels and grid are drawn as a few plain artists
(:mod:`hewl.figure_ticks`): the PNG is the same, pixel for pixel, as matplotlib's own
ticks give, on shared and twin axes, fixed ticks, negative labels and axes it must leave
to matplotlib (a log scale, an offset text). And every curve, limit line, axis label with
its unit, legend entry and title of the paper's figures is still there, in plain text
(no mathtext: its parser cost a fifth of writing the figures)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from hewl.figure_ticks import freeze_ticks
from hewl.figures import fig7, fig8, fig9, fig10, fig_electric, save_figure
from hewl_runs import shipped_run


def _sample(kind: str) -> Figure:
    """A small figure of the cases the tick drawing must reproduce."""
    fig = Figure(figsize=(4, 3.2))
    ax = fig.subplots(2, 1, sharex=True, gridspec_kw=dict(left=0.2, right=0.8))
    t = np.linspace(-3, 7, 50)
    ax[0].plot(t, np.sin(t) * 300)  # negative labels (a Unicode minus)
    ax[0].set_ylabel("torque [N m]")
    ax[1].step(t, np.round(t / 3), where="post")
    ax[1].set_yticks(range(-1, 3))  # fixed ticks
    ax[1].set_xlabel("time [s]")
    twin = ax[1].twinx()
    twin.plot(t, t * 20, color="C1")
    twin.set_ylabel("power [kW]", color="C1")
    if kind == "left to matplotlib":
        ax[0].set_yscale("log")  # a scale the plain ticks do not draw
        ax[0].set_ylim(1, 1e3)
        twin.set_ylim(1e6, 1e6 + 1)  # an offset text beside the axis
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle("sample")
    return fig


def _pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"), dtype=int)


@pytest.mark.parametrize("kind", ["plain", "left to matplotlib"])
def test_a_saved_figure_is_the_image_matplotlibs_own_ticks_give(tmp_path, kind):
    ref = tmp_path / "matplotlib.png"
    _sample(kind).savefig(ref, dpi=70)  # matplotlib's own ticks
    saved = save_figure(_sample(kind), tmp_path / "saved.png", dpi=70)
    a, b = _pixels(ref), _pixels(saved)
    assert a.shape == b.shape
    assert np.array_equal(a, b), f"{np.count_nonzero(np.any(a != b, axis=2))} pixels differ"


def test_the_axes_the_plain_ticks_cannot_draw_are_left_to_matplotlib():
    plain, other = _sample("plain"), _sample("left to matplotlib")
    for fig in (plain, other):
        FigureCanvasAgg(fig)
    # 2 x axes (the twin's is hidden), 3 y axes; the log scale and the offset are left
    assert freeze_ticks(plain) == 5
    assert freeze_ticks(other) == 3
    # constrained layout resizes the axes at the draw, and their ticks with them
    laid_out = _sample("plain")
    laid_out.set_layout_engine("constrained")
    FigureCanvasAgg(laid_out)
    assert freeze_ticks(laid_out) == 0


@pytest.fixture(scope="module")
def run():
    return shipped_run("paper")


def _texts(fig) -> list[str]:
    out = [fig.get_suptitle()]
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        out += [t.get_text() for t in ax.texts]
        if ax.get_legend() is not None:
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    return [s for s in out if s]


@pytest.mark.parametrize("make, words", [
    (fig7, ["Fig. 7", "speed [rpm]", "torque [N m]", "time [s]", "ω_ice,des", "ω_ice = ω_c",
            "ω_EM1,des", "ω_EM2 = ω_s", "ω_r", "T_ice,des", "T_EM2 = T_s", "T_EM1,des",
            "T_r (load on the ring)", "EM maximum speed", "EM1 envelope", "EM2 envelope"]),
    (fig8, ["Fig. 8", "speed [km/h]", "gear", "force [kN]", "power [kW]", "voltage [V]",
            "v_des", "t₁, t₂, t₁′, t₂′", "load force F_l", "pumps P_pp", "V_s",
            " V_s,min", " V_s,low", " V_s,ref", " V_s,up", " V_s,full", "REQ"]),
    (fig9, ["Fig. 9", "engine speed [rpm]", "engine torque [N m]", "operating points",
            "full load", "minimum-consumption path, eq. (6)", "Q_opt", "Q_req", "Q_max",
            "Q_min"]),
    (fig10, ["Fig. 10", "voltage [V]", "force [kN]", "power [kW]", "slip [-]",
             "friction [-]", " st.V_max", " V_s,full", "service brake F_b",
             "EM1 regeneration", "slip s", "friction used |F|/(M_v g)", " peak"]),
    (fig_electric, ["Electric envelopes", "EM1 speed [rpm]", "EM2 torque [N m]",
                    "current [A]", "envelope ±T_lim(ω)", "maximum speed", "torque asked for",
                    "torque given", "V_dc", "V_dc,ref", "EM1 derating",
                    "Î_L (supercapacitor, DC/DC inductor)", "DC/DC current limit",
                    "DC/DC power", "DC/DC power limit"]),
])
def test_every_label_and_legend_entry_is_there_in_plain_text(run, tmp_path, make, words):
    fig = make(run)
    texts = _texts(fig)
    missing = [w for w in words if not any(w == s or w in s for s in texts)]
    assert not missing, f"not in {make.__name__}: {missing}"
    assert not [s for s in texts if "$" in s]  # no mathtext
    curves = sum(len(ax.lines) for ax in fig.axes)
    path = save_figure(fig, tmp_path / f"{make.__name__}.png")
    assert Image.open(path).size[0] >= 990
    # saving drew the ticks and grid as lines of their own: every curve is still there
    assert sum(len([ln for ln in ax.lines if not ln.get_label().startswith("_tick")])
               for ax in fig.axes) == curves
