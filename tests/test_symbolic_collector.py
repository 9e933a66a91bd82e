"""Deriving and reducing pause Python's cyclic garbage collector and resume it as it was."""

import gc

import pytest

import pog
from pog.errors import ModelError
from pog.reduce import reduce_rigid


def _two_inertias() -> pog.Graph:
    g = pog.Graph("pair")
    g.add(pog.EffortSource("T", input="T_in"), pog.Inertia("J1", "J_1", state="w_1"),
          pog.Spring("K", "K_s", state="F"), pog.Inertia("J2", "J_2", state="w_2"))
    g.chain("T", "J1", "K", "J2")
    return g


@pytest.mark.parametrize("enabled", [True, False])
def test_collector_state_restored(enabled):
    was = gc.isenabled()
    try:
        (gc.enable if enabled else gc.disable)()
        m = pog.derive(_two_inertias())
        assert gc.isenabled() is enabled
        r = reduce_rigid(m, ["K"])
        assert gc.isenabled() is enabled
        assert r.n_states == 1
    finally:
        (gc.enable if was else gc.disable)()


def test_collector_resumed_after_an_error():
    g = pog.Graph("bad")
    g.add(pog.Inertia("J1", "-J_1", state="w_1"))
    assert gc.isenabled()
    with pytest.raises(ModelError):
        pog.derive(g)
    assert gc.isenabled()
    with pytest.raises(pog.errors.ReductionError):
        reduce_rigid(pog.derive(_two_inertias()), ["J1"])
    assert gc.isenabled()
