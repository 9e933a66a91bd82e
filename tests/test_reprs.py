"""Rich display in Jupyter and the plots of a run: what a notebook shows of a graph, a model,
a reduced model, a result and a study, and Result.plot / to_pandas."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import canned
import pog


@pytest.fixture(scope="module")
def motor():
    graph = pog.load_model(pog.example_path("dc_motor"))
    model = pog.derive(graph)
    run = pog.simulate(model, (0.0, 0.5), inputs={"V_a": 12.0, "T_L": 0.0})
    return graph, model, run


def test_a_model_shows_its_equations_in_the_paper_form(motor):
    _, model, _ = motor
    tex = model._repr_latex_()
    # every equation of the paper form, in order (the symbol table left out)
    paper = model.to_latex(symbol_table=False)
    equations = re.findall(r"\\begin\{equation\}.*?\\end\{equation\}", paper, re.S)
    assert equations and re.findall(r"\\begin\{equation\}.*?\\end\{equation\}", tex,
                                    re.S) == equations
    assert r"\mathbf{L}\,\dot{\mathbf{x}} = \mathbf{A}\,\mathbf{x}" in tex
    assert "- R_{a} & - K_{t}" in tex  # the matrix A, entry by entry
    assert "tabular" not in tex and not any(ln.startswith("%") for ln in tex.splitlines())
    assert tex.count(r"\begin{") == tex.count(r"\end{")


def test_a_reduced_model_shows_the_congruence_first():
    shaft = pog.derive(canned.two_inertia_shaft())
    rigid = pog.reduce_rigid(shaft, ["K"], keep=["omega_1"])
    tex = rigid._repr_latex_()
    congruence = tex.index(r"\right] = \mathbf{T}_{1}\,\mathbf{x}_{1}")
    assert congruence < tex.index(r"\mathbf{L}_{1}\,\dot{\mathbf{x}}_{1}")
    # the prose between the equations reads as text in a notebook: no LaTeX escapes
    assert "“two_inertia_shaft”" in tex and "``" not in tex


def test_a_graph_shows_its_drawing_as_svg_and_png(motor):
    graph, _, _ = motor
    svg = graph._repr_svg_()
    root = ET.fromstring(svg)
    assert root.tag.endswith("svg")
    png = graph._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000
    assert pog.Graph("empty")._repr_svg_() is None  # nothing to draw: no picture


def test_a_result_shows_channels_energy_balance_and_timing(motor):
    _, model, run = motor
    page = run._repr_html_()
    ET.fromstring(page)  # well-formed
    for name in ("I_a", "omega", "P_Ra", "energy balance", "closure error", "rodas"):
        assert name in page, name
    eb = run.energy_balance
    assert f"{eb.relative_error:.6g}" in page
    assert f"{len(run.t)}, t = 0 … 0.5 s" in page


def test_result_plot_draws_the_named_channels(motor):
    import matplotlib.pyplot as plt

    _, _, run = motor
    fig = run.plot("omega", "P_Ra")
    try:
        axes = fig.axes
        assert len(axes) == 2
        assert axes[0].get_ylabel() == "omega" and axes[1].get_ylabel() == "P_Ra (W)"
        line = axes[0].get_lines()[0]
        np.testing.assert_array_equal(line.get_xdata(), run.t)
        np.testing.assert_array_equal(line.get_ydata(), run["omega"])
    finally:
        plt.close(fig)
    fig = run.plot()  # the states by default
    assert [a.get_ylabel() for a in fig.axes] == ["I_a", "omega"]
    plt.close(fig)
    fig, ax = plt.subplots()
    assert run.plot("I_a", "omega", ax=ax) is fig and len(ax.get_lines()) == 2
    plt.close(fig)


def test_result_plot_of_an_unknown_channel_names_the_closest(motor):
    _, _, run = motor
    with pytest.raises(pog.SignalError) as info:
        run.plot("omgea")
    assert info.value.where == "omgea" and "omega" in str(info.value)
    with pytest.raises(pog.SignalError):
        run.plot(3)


@pytest.fixture(scope="module")
def study_result(tmp_path_factory):
    cm = pog.compile_model(pog.derive(canned.rotor_graph()), backend="numpy")
    case = pog.ModelCase(cm, (0.0, 1.0), {"w_end": "final:w"}, inputs={"T_in": 1.0})
    study = pog.Study(case, pog.grid(b=[1.0, 2.0, 4.0]))
    return study.run(tmp_path_factory.mktemp("study") / "cases.csv", executor="serial")


def test_study_result_to_pandas_and_html(study_result):
    pd = pytest.importorskip("pandas")
    df = study_result.to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.columns) == study_result.columns
    assert len(df) == 3
    # J ω' = −b ω + T: ω(1 s) = T/b (1 − e^{−b t/J}) with J = 0.5 kg m², T = 1 N m
    b = df["b"].to_numpy(dtype=float)
    np.testing.assert_allclose(df["w_end"].to_numpy(dtype=float),
                               (1 - np.exp(-b * 1.0 / 0.5)) / b, rtol=1e-4)
    page = study_result._repr_html_()
    ET.fromstring(page)
    assert "3 cases, 0 failed" in page and "w_end" in page
    assert len(re.findall("<tr>", page)) == 4  # header and three rows


def test_to_pandas_without_pandas_says_what_to_install(study_result, motor, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(pog.StudyError, match="pip install pandas"):
        study_result.to_pandas()
    with pytest.raises(pog.ModelError, match="pip install pandas"):
        motor[2].to_pandas()
