"""The compiled Rodas5P (``method="rodas5p"``): its order measured on problems with known
solutions at fixed steps (a nonlinear decay, the stiff Prothero–Robinson problem with a
time-dependent input), the order of its dense output, and its error control.

The fixed steps: ``first_step = max_step = h`` with tolerances so loose that no step is
rejected or shortened; halving ``h`` divides the global error by about 2^p for a method
of order p."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pog
from canned import rotor_graph
from pog.compile import compile_model, find_c_compiler
from pog.simulation import simulate

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="needs a C compiler")

J, C_D, W0 = 0.5, 0.2, 3.0  # kg m², N m s², rad/s
LAM = 1e3  # 1/s, the stiff decay of the Prothero–Robinson problem


def drag_graph() -> pog.Graph:
    """An inertia J (state ``w``) slowed by quadratic drag: J ω' = −c_d ω|ω|."""
    g = pog.Graph("drag")
    g.parameter("J", J)
    g.parameter("c_d", C_D)
    g.add(pog.Inertia("Jr", "J", state="w"), pog.QuadraticDrag("qd", "c_d"))
    g.connect("Jr", "qd")
    return g


def drag_exact(t):
    """ω(t) = ω0 / (1 + c_d ω0 t / J) for ω0 > 0 (rad/s)."""
    return W0 / (1 + C_D * W0 * np.asarray(t) / J)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    cache = tmp_path_factory.mktemp("rodas5p")
    return {"drag": compile_model(pog.derive(drag_graph()), backend="c", cache_dir=cache),
            "pr": compile_model(pog.derive(rotor_graph(J=1.0, b=LAM)), backend="c",
                                cache_dir=cache)}


def fixed_step(cm, method, h, T=2.0, **kw):
    return simulate(cm, (0, T), method=method, rtol=1e3, atol=1e3, first_step=h,
                    max_step=h, **kw)


def orders(errors):
    return [math.log2(a / b) for a, b in zip(errors, errors[1:])]


@pytest.mark.parametrize("method, p", [("rodas", 4), ("rodas5p", 5)])
def test_order_on_a_nonlinear_decay(models, method, p):
    """J ω' = −c_d ω|ω|: the error at t = 2 s falls as h^p (Rodas4 p = 4, Rodas5P p = 5)."""
    errors = []
    for h in (0.1, 0.05, 0.025):
        r = fixed_step(models["drag"], method, h, x0={"w": W0}, t_eval=[2.0])
        assert r.stats["nsteps"] == round(2.0 / h) and r.stats["nrejected"] == 0
        errors.append(abs(r["w"][-1] - float(drag_exact(2.0))))
    assert min(orders(errors)) == pytest.approx(p, abs=0.3)


def test_stiff_prothero_robinson_problem(models):
    """J ω' = −b (ω − g(t)) + J g'(t) with b/J = 1e3 1/s and g = sin: the solution is g.
    With steps of 50 ms (50 times the stiff time constant) Rodas5P stays within 1e-9 of
    it, Rodas4 (whose order falls to 1–2 on this problem) is three orders of magnitude
    off, and Rodas5P's error still falls as h^3 at least."""
    kw = dict(x0={"w": 0.0}, inputs={"T_in": lambda t: LAM * math.sin(t) + math.cos(t)},
              t_eval=[2.0])
    err = {}
    for method in ("rodas", "rodas5p"):
        err[method] = [abs(fixed_step(models["pr"], method, h, **kw)["w"][-1] - math.sin(2.0))
                       for h in (0.1, 0.05, 0.025)]
    assert err["rodas5p"][1] < 1e-9
    assert err["rodas"][1] > 1e3 * err["rodas5p"][1]
    assert min(orders(err["rodas5p"])) > 3.0


def test_dense_output_order(models):
    """Samples between the step ends come from the dense output, of order 4 for Rodas5P:
    the largest error on a fine grid falls as h^5 with the steps, like the steps' own."""
    grid = np.linspace(0, 2, 801)
    errors = []
    for h in (0.2, 0.1, 0.05):
        r = fixed_step(models["drag"], "rodas5p", h, x0={"w": W0}, t_eval=grid)
        errors.append(np.max(np.abs(r["w"] - drag_exact(r.t))))
    assert min(orders(errors)) > 4.4


@pytest.mark.parametrize("rtol", [1e-6, 1e-10])
def test_error_follows_tolerance_with_fewer_steps(models, rtol):
    """Adaptive: the global error of Rodas5P stays within a small multiple of rtol, with
    fewer steps than Rodas4 at the same tolerance; the energy balance closes."""
    runs = {m: simulate(models["drag"], (0, 5), {"w": W0}, method=m, rtol=rtol,
                        atol=rtol * 1e-3) for m in ("rodas", "rodas5p")}
    r = runs["rodas5p"]
    assert r.stats["method"] == "rodas5p"
    assert np.max(np.abs(r["w"] - drag_exact(r.t)) / W0) < 20 * rtol
    assert r.stats["nsteps"] < runs["rodas"].stats["nsteps"]
    assert abs(r.energy_balance.relative_error) < 1e-6
