"""The C backend builds and runs every shipped example and every function and constant the
expression parser accepts, with the same numbers as the numpy backend (a regression test:
``pi`` in an output once stopped the dc_motor example, ``M_PI`` not being C99)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pog
from pog.compile import compile_model, find_c_compiler
from pog.expr import FUNCTIONS

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler found")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("c-backend-cache")


def _run(model, backend, cache, inputs):
    cm = compile_model(model, backend=backend, cache_dir=cache)
    assert cm.backend == backend and (cm.kernel is not None) == (backend == "c")
    # an example may leave a parameter for the user to give (a friction): a small value
    unset = {k: 1e-3 for k, v in zip(cm.parameter_names, cm.meta["parameter_defaults"])
             if v is None}
    return pog.simulate(cm, (0.0, 0.01), {}, inputs=inputs, params=unset, method="Radau",
                        rtol=1e-10, atol=1e-12, t_eval=np.linspace(0.0, 0.01, 5))


@pytest.mark.parametrize("name", pog.examples())
def test_every_shipped_example_builds_and_runs_in_c(name, cache):
    model = pog.derive(pog.load_model(pog.example_path(name)))
    inputs = {model.symbols[u]: 1.0 for u in model.inputs}
    c, py = _run(model, "c", cache, inputs), _run(model, "numpy", cache, inputs)
    for ch in (*c.state_names, *model.outputs):
        np.testing.assert_allclose(c[ch], py[ch], rtol=1e-9, atol=1e-12, err_msg=ch)


def test_every_parser_function_and_constant_builds_in_c(cache):
    """One output per function (on arguments inside every domain) plus pi and E: C and
    numpy agree, and both agree with the math module."""
    g = pog.Graph("functions")
    g.parameter("C", 1.0)
    g.add(pog.Capacitor("c", "C", state="v"), pog.Resistor("r", 1.0))
    g.connect("c", "r")
    args = {"atan2": "0.3, 0.7", "min": "0.3, 0.7", "max": "0.3, 0.7", "Min": "0.3, 0.7",
            "Max": "0.3, 0.7"}
    for f in FUNCTIONS:
        g.output(f"y_{f}", f"{f}({args.get(f, '0.25 + 0*v')})")
    g.output("y_pi", "pi*(1 + v)")
    g.output("y_E", "E*(1 + v)")
    model = pog.derive(g)
    c = _run(model, "c", cache, {})
    py = _run(model, "numpy", cache, {})
    for name in model.outputs:
        np.testing.assert_allclose(c[name], py[name], rtol=1e-14, err_msg=name)
    assert c["y_pi"][0] == pytest.approx(math.pi, rel=1e-15)
    assert c["y_E"][0] == pytest.approx(math.e, rel=1e-15)
    assert c["y_atan2"][0] == pytest.approx(math.atan2(0.3, 0.7), rel=1e-15)
    assert c["y_acos"][0] == pytest.approx(math.acos(0.25), rel=1e-15)
