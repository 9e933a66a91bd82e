"""The compiled Rodas keeps the LU of a time-varying energy matrix L(t) while its values
repeat (a flat segment of a table) and takes L̂F = r where L(t) = L(t0): the same
trajectory and energy balance as refactorising L at every stage."""

from __future__ import annotations

import numpy as np
import pytest

import pog
from pog.compile import compile_model
from pog.simulation import rodas, simulate

pytestmark = pytest.mark.skipif(pog.compile.find_c_compiler() is None, reason="no C compiler")


def coupled_tv_graph() -> pog.Graph:
    """A vector store with the full coefficient [[M(t), Jc], [Jc, J2]] (M from a table:
    flat, a ramp, flat), a spring to a load, dampers, a torque source."""
    g = pog.Graph("coupled_tv")
    g.parameter("M", time_varying=True)
    g.parameter("J2", 0.3)
    g.parameter("Jc", 0.1)
    g.parameter("K", 400.0)
    g.parameter("b", 0.7)
    g.add(pog.EffortSource("T", input="T_in"),
          pog.Storage("body", [["M", "Jc"], ["Jc", "J2"]], state=["w1", "w2"], kind="flow"),
          pog.Transformer("sel", [[1], [0]]), pog.Transformer("out", [[0, 1]]),
          pog.Spring("k", "K", state="F_k"), pog.Damper("d", [["b", 0], [0, "b"]]),
          pog.Inertia("load", "J2", state="w3"), pog.Damper("bl", "b"))
    g.connect("T", "sel")
    g.connect("sel", "body")
    g.connect("body", "out")
    g.chain("out", "k", "load")
    g.connect("body", "d")
    g.connect("load", "bl")
    return g


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    cache = tmp_path_factory.mktemp("pogcache")
    return compile_model(pog.derive(coupled_tv_graph()), backend="c", cache_dir=cache)


def test_held_factorisation_gives_the_refactorised_trajectory(model, monkeypatch):
    kw = dict(inputs={"T_in": 1.0}, params={"M": "0.8 + Min(0.4, Max(0, 2*(t - 1)))"},
              method="rodas", rtol=1e-8, atol=1e-10, dt_out=0.01)
    held = simulate(model, (0, 3), {"w1": 0.5}, **kw)
    monkeypatch.setattr(rodas, "HOLD_L", False)
    every = simulate(model, (0, 3), {"w1": 0.5}, **kw)
    assert held.stats["nsteps"] > 20
    for name in ("w1", "w2", "F_k", "w3"):
        scale = max(1.0, float(np.max(np.abs(every[name]))))
        np.testing.assert_allclose(held[name], every[name], atol=1e-7 * scale)
    # the balance closes as well as with refactorising (power exchanged through L(t))
    assert held.energy_balance.exchanged
    assert held.energy_balance.relative_error < 1e-5
    assert held.energy_balance.error == pytest.approx(every.energy_balance.error, rel=0.1,
                                                      abs=1e-8)
