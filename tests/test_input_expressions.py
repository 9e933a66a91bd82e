"""Inputs given as expressions of t are compiled into the model: the same trajectory as the
same input given as a Python function, on the fixed-step rule and on rodas; the input
stays a channel of the result; a stray name is refused. Also the per-run work spaces of
the compiled kernel: a run started from inside another run's input function, and a
result that is pickled before it is read."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

import pog
from canned import msd_graph
from pog.compile import compile_model
from pog.errors import SignalError
from pog.simulation import simulate

pytestmark = pytest.mark.skipif(pog.compile.find_c_compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def msd(tmp_path_factory):
    return compile_model(pog.derive(msd_graph()), backend="c",
                         cache_dir=tmp_path_factory.mktemp("pogcache"))


def force(t):
    return 1.0 + 0.5 * math.sin(3.0 * t)


@pytest.mark.parametrize("method", ["fixed-trapezoidal", "rodas"])
def test_expression_input_equals_python_input(msd, method):
    kw = dict(method=method, dt=1e-3, rtol=1e-9, atol=1e-12, dt_out=0.01)
    py = simulate(msd, (0, 2), {"v": 0.2}, inputs={"F_in": force}, **kw)
    ex = simulate(msd, (0, 2), {"v": 0.2}, inputs={"F_in": "1 + 0.5*sin(3*t)"}, **kw)
    np.testing.assert_allclose(ex.t, py.t)
    tol = 1e-12 if method == "fixed-trapezoidal" else 1e-7  # same steps / same tolerance
    np.testing.assert_allclose(ex["v"], py["v"], atol=tol)
    np.testing.assert_allclose(ex["F_k"], py["F_k"], atol=tol * 50)
    # the input is still a channel, with the expression's values
    np.testing.assert_allclose(ex["F_in"], [force(t) for t in ex.t], rtol=1e-12)
    # the source's power and the energy balance see the compiled input
    assert ex.energy_balance.relative_error < 1e-4
    assert ex.energy_balance.supplied == pytest.approx(py.energy_balance.supplied, rel=1e-6)


def test_expression_input_with_a_stray_name_is_refused(msd):
    with pytest.raises(SignalError, match="input 'F_in'") as err:
        simulate(msd, (0, 1), inputs={"F_in": "sin(w*t)"})
    assert err.value.where == "F_in"


def test_run_inside_an_input_function(msd):
    """A run started by another run's input function gets its own work space."""
    inner = []

    def u(t):
        if not inner:
            inner.append(simulate(msd, (0, 1), {"v": 1.0}, inputs={"F_in": 0.0}))
        return 0.0

    outer = simulate(msd, (0, 1), {"v": 1.0}, inputs={"F_in": u})
    alone = simulate(msd, (0, 1), {"v": 1.0}, inputs={"F_in": 0.0})
    np.testing.assert_allclose(inner[0]["v"], alone["v"])
    np.testing.assert_allclose(outer["v"][-1], alone["v"][-1], atol=1e-6)


def test_result_pickled_before_it_is_read(msd):
    r = simulate(msd, (0, 1), {"v": 1.0}, inputs={"F_in": 0.5})
    back = pickle.loads(pickle.dumps(r))
    again = simulate(msd, (0, 1), {"v": 1.0}, inputs={"F_in": 0.5})
    assert back.names == again.names
    np.testing.assert_allclose(back["P_d"], again["P_d"])
    assert back.energy_balance == again.energy_balance
