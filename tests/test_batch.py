"""Batches (pog.simulate_batch, batched studies): many parameter vectors of one compiled
model in one call of the compiled kernel.

The model is the mass-spring-damper of ``canned.msd_graph``: ``M v' = F_in − b v − F_k``,
``F_k' = K v``. From ``v(0) = v0``, ``F_k(0) = 0`` and no force, with ``a = b/(2M)`` and
``ω_d = √(K/M − a²)``: ``v(t) = v0 e^{−a t} (cos ω_d t − (a/ω_d) sin ω_d t)``; under a
constant force ``F0`` the spring ends up holding it: ``v → 0``, ``F_k → F0``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import pog
from pog.blocks import ClosedLoop, Constant, Hysteresis, PI
from pog.simulation import ZeroCrossing
from pog.study import ModelCase, Study, grid

import canned

M, K = 2.0, 50.0


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="module")
def msd(cache):
    cm = pog.compile_model(pog.derive(canned.msd_graph(M=M, K=K)), backend="c",
                           cache_dir=cache)
    if cm.backend != "c":
        pytest.skip("no C compiler")
    return cm


def free_response(t, b, v0=1.0):
    a = b / (2 * M)
    wd = math.sqrt(K / M - a * a)
    return v0 * np.exp(-a * t) * (np.cos(wd * t) - a / wd * np.sin(wd * t))


def test_a_batch_equals_one_simulate_per_case(msd):
    bs = [0.1, 0.3, 1.0, 3.0]
    x0s = [{"v": 1.0}, {"v": -0.5}, {"v": 2.0, "F_k": 1.0}, {"v": 0.0}]
    forces = [0.0, 1.0, -2.0, 5.0]
    opts = dict(rtol=1e-8, atol=1e-10, dt_out=0.01)
    br = pog.simulate_batch(msd, (0.0, 4.0), [{"b": b} for b in bs], x0s,
                            inputs={"F_in": forces}, **opts)
    assert br.status == ["ok"] * 4 and br.x.shape == (4, 2, 401)
    for k, b in enumerate(bs):
        ref = pog.simulate(msd, (0.0, 4.0), x0s[k], inputs={"F_in": forces[k]},
                           params={"b": b}, **opts)
        got = br.case(k)
        assert np.array_equal(got.t, ref.t)
        for name in ref.names:      # states, input, powers, their integrals, energies
            np.testing.assert_allclose(got[name], ref[name], rtol=1e-12, atol=1e-14,
                                       err_msg=name)
        assert got.energy_balance.relative_error == pytest.approx(
            ref.energy_balance.relative_error, rel=1e-9, abs=1e-15)
        assert br.stats[k]["nsteps"] == ref.stats["nsteps"]
        np.testing.assert_array_equal(br["v"][k], ref["v"])
        np.testing.assert_array_equal(br["F_in"][k], forces[k])


def test_a_damping_sweep_gives_the_hand_derived_decay_and_final_force(msd):
    bs = np.array([0.2, 0.5, 1.0, 2.0])
    P = np.array([msd.parameter_vector({"b": b}) for b in bs])     # whole vectors, (K, n_p)
    t = np.linspace(0.0, 3.0, 301)
    free = pog.simulate_batch(msd, (0.0, 3.0), P, {"v": 1.0}, inputs={"F_in": 0.0},
                              t_eval=t, rtol=1e-10, atol=1e-12)
    for k, b in enumerate(bs):
        assert np.max(np.abs(free["v"][k] - free_response(t, b))) < 1e-7
    # the spring force from the momentum balance: F_k = −b v − M v', with
    # v' = v0 e^{−a t} (−2a cos ω_d t + (a²/ω_d − ω_d) sin ω_d t)
    for k, b in enumerate(bs):
        a = b / (2 * M)
        wd = math.sqrt(K / M - a * a)
        dv = np.exp(-a * t) * (-2 * a * np.cos(wd * t) + (a * a / wd - wd) * np.sin(wd * t))
        assert np.max(np.abs(free["F_k"][k] - (-b * free_response(t, b) - M * dv))) < 1e-6
    # the damping sets the decay: the stored energy after 3 s is e^{−2 a t} of the start,
    # up to the phase of the oscillation, so more damping always leaves less
    e_end = 0.5 * M * free["v"][:, -1] ** 2 + 0.5 * free["F_k"][:, -1] ** 2 / K
    assert np.all(np.diff(e_end) < 0)
    # a constant force F0 = 3 N, strongly damped, 40 s: the spring holds the force
    forced = pog.simulate_batch(msd, (0.0, 40.0), [{"b": b} for b in (4.0, 8.0)],
                                inputs={"F_in": 3.0}, dt_out=0.5, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(forced["F_k"][:, -1], 3.0, atol=1e-8)
    np.testing.assert_allclose(forced["v"][:, -1], 0.0, atol=1e-8)


def test_a_failing_case_is_isolated_with_a_located_message(msd):
    opts = dict(inputs={"F_in": 0.0}, dt_out=0.05, rtol=1e-8, atol=1e-10)
    # a case the kernel cannot integrate (v0 = 1e307: K v overflows): its run fails inside
    # the batch, located, and the other cases go on as if alone
    x0s = [{"v": 1.0}, {"v": 1e307}, {"v": 2.0}]
    br = pog.simulate_batch(msd, (0.0, 2.0), None, x0s, **opts)
    assert br.status == ["ok", "error", "ok"] and br.failed == [1]
    assert list(br.ok) == [True, False, True]
    with pytest.raises(pog.SolverError) as alone:
        pog.simulate(msd, (0.0, 2.0), x0s[1], **opts)
    assert isinstance(br.errors[1], pog.SolverError)
    assert str(br.errors[1]) == str(alone.value)
    assert "non-finite values" in str(br.errors[1]) and "at t = 0 s" in str(br.errors[1])
    with pytest.raises(pog.SolverError):
        br.case(1)
    for k in (0, 2):
        ref = pog.simulate(msd, (0.0, 2.0), x0s[k], **opts)
        np.testing.assert_array_equal(br["v"][k], ref["v"])
    # b < 0, an active damper, is refused before the run (as derive and simulate refuse it),
    # as that case's error, named; the other cases run
    dampings = [0.3, -2000.0, 1.0]
    br = pog.simulate_batch(msd, (0.0, 2.0), [{"b": b} for b in dampings], {"v": 1.0}, **opts)
    assert br.status == ["ok", "error", "ok"] and br.failed == [1]
    with pytest.raises(pog.ParameterError) as alone:
        pog.simulate(msd, (0.0, 2.0), {"v": 1.0}, params={"b": -2000.0}, **opts)
    assert str(br.errors[1]) == str(alone.value) and br.errors[1].where == "d"
    assert np.isnan(br["v"][1]).all()
    for k in (0, 2):
        ref = pog.simulate(msd, (0.0, 2.0), {"v": 1.0}, params={"b": dampings[k]}, **opts)
        np.testing.assert_array_equal(br["v"][k], ref["v"])
    # a parameter vector given whole is checked too: a NaN mass fails its case, named
    P = np.array([msd.parameter_vector(), msd.parameter_vector()])
    P[0, msd.parameter_names.index("M")] = np.nan
    br = pog.simulate_batch(msd, (0.0, 2.0), P, {"v": 1.0}, **opts)
    assert br.status == ["error", "ok"]
    assert br.errors[0].where == "m" and "not positive" in str(br.errors[0])


def test_what_needs_python_during_the_run_is_refused(msd, cache):
    span, cases = (0.0, 1.0), [{"b": 0.3}, {"b": 0.6}]
    with pytest.raises(pog.BatchError, match=r"input\(s\) F_in given as functions of t"):
        pog.simulate_batch(msd, span, cases, inputs={"F_in": math.sin}, dt_out=0.1)
    with pytest.raises(pog.BatchError, match="events .* cannot run in a batch"):
        pog.simulate_batch(msd, span, cases, inputs={"F_in": 0.0}, dt_out=0.1,
                           events=[ZeroCrossing("stop", "v")])
    with pytest.raises(pog.BatchError, match="method 'Radau' cannot run in a batch"):
        pog.simulate_batch(msd, span, cases, inputs={"F_in": 0.0}, dt_out=0.1,
                           method="Radau")
    with pytest.raises(pog.BatchError, match="common output grid"):
        pog.simulate_batch(msd, span, cases, inputs={"F_in": 0.0})
    numpy_cm = pog.compile_model(pog.derive(canned.msd_graph()), backend="numpy",
                                 cache_dir=cache)
    with pytest.raises(pog.BatchError, match="'numpy' backend"):
        pog.simulate_batch(numpy_cm, span, cases, inputs={"F_in": 0.0}, dt_out=0.1)
    # a closed loop with a hysteresis switch: its events update a discrete value in Python
    loop = ClosedLoop(pog.derive(canned.msd_graph()))
    loop.add(Hysteresis("relay", "v", 0.1, 0.5), Constant("ref", 1.0),
             PI("pi", "ref", "relay", K_P=1.0, K_I=1.0))
    loop.drive("F_in", "pi")
    lc = pog.compile_model(loop, backend="c", cache_dir=cache)
    with pytest.raises(pog.BatchError, match=r"block events \(relay: off → on, relay: on → "
                                             r"off\)"):
        pog.simulate_batch(lc, span, cases, dt_out=0.1)
    with pytest.raises(pog.BatchError, match="option 'dt' cannot be used in a batch"):
        ModelCase(msd, span, {"v_end": "final:v"}, batch=8, inputs={"F_in": 0.0},
                  dt_out=0.1, dt=1e-3)
    with pytest.raises(pog.BatchError, match="common output grid"):
        ModelCase(msd, span, {"v_end": "final:v"}, batch=8, inputs={"F_in": 0.0})
    with pytest.raises(pog.StudyError, match="batch must be a positive integer"):
        ModelCase(msd, span, {"v_end": "final:v"}, batch=0, inputs={"F_in": 0.0}, dt_out=0.1)


def balance_error(res) -> float:
    """A metric of the whole result, the energy balance (module level: picklable)."""
    return float(res.energy_balance.relative_error)


def test_a_batched_study_gives_the_table_of_the_unbatched_one(msd, tmp_path):
    metrics = {"v_end": "final:v", "F_max": "max:F_k", "v_rms": "rms:v",
               "v_mean": "mean:v", "balance": balance_error}
    opts = dict(x0={"v": 1.0}, inputs={"F_in": 0.5}, dt_out=0.02, rtol=1e-8, atol=1e-10)
    plain = ModelCase(msd, (0.0, 2.0), metrics, **opts)
    batched = ModelCase(msd, (0.0, 2.0), metrics, batch=4, **opts)
    # 9 cases, the 2 with an active damper (b < 0) refused
    space = grid({"M": [2.0, 1.0], "b": [0.2, 0.4, 0.8, -2000.0]}) + \
        grid({"M": [1.0], "b": [0.3]})
    ref = Study(plain, space).run(tmp_path / "plain.csv", executor="serial")
    serial = Study(batched, space).run(tmp_path / "serial.csv", executor="serial")
    pool = Study(batched, space).run(tmp_path / "pool.csv", executor="processes", workers=2)
    assert len(ref) == 9 and len(ref.failed) == 2
    assert all(r["error"].startswith("ParameterError: element 'd' is not dissipative")
               for r in ref.failed)
    assert all(r["balance"] < 1e-6 for r in ref.ok)
    assert serial.table() == ref.table()
    assert pool.table() == ref.table()
    again = Study(batched, space).run(tmp_path / "pool.csv", executor="serial")
    assert again.computed == 0 and again.table() == ref.table()


def test_batched_study_initial_states_and_refused_parameters(msd, tmp_path):
    """``x0:NAME`` study parameters set each case's initial state; a parameter the model
    does not have fails its cases with the same text as unbatched."""
    kw = dict(inputs={"F_in": 0.0}, dt_out=0.02, rtol=1e-9, atol=1e-12)
    xs = grid({"x0:v": [0.5, 1.0, 2.0], "b": [0.3]})
    a = Study(ModelCase(msd, (0.0, 2.0), {"v_end": "final:v"}, batch=3, **kw), xs) \
        .run(tmp_path / "x-batch.csv", executor="serial")
    b = Study(ModelCase(msd, (0.0, 2.0), {"v_end": "final:v"}, **kw), xs) \
        .run(tmp_path / "x-plain.csv", executor="serial")
    assert a.table() == b.table() and not a.failed
    v1 = free_response(np.array([2.0]), 0.3)[0]       # the response is linear in v(0)
    for r in a:
        assert r["v_end"] == pytest.approx(r["x0:v"] * v1, rel=1e-6, abs=1e-9)
    unknown = grid({"b": [0.3], "zeta": [1.0, 2.0]})
    a = Study(ModelCase(msd, (0.0, 2.0), {"v_end": "final:v"}, batch=2, **kw), unknown) \
        .run(tmp_path / "u-batch.csv", executor="serial")
    b = Study(ModelCase(msd, (0.0, 2.0), {"v_end": "final:v"}, **kw), unknown) \
        .run(tmp_path / "u-plain.csv", executor="serial")
    assert len(a.failed) == 2 and a.failed[0]["error"].startswith(
        "ParameterError: unknown parameter 'zeta'")
    assert a.table() == b.table()


def test_a_batched_study_on_dask_gives_the_same_table(msd, tmp_path):
    distributed = pytest.importorskip("distributed")
    kw = dict(x0={"v": 1.0}, inputs={"F_in": 0.0}, dt_out=0.02, rtol=1e-8, atol=1e-10)
    space = grid({"b": [0.2, 0.4, 0.8, -2000.0, 1.6, 3.2]})
    ref = Study(ModelCase(msd, (0.0, 2.0), {"v_end": "final:v"}, **kw), space) \
        .run(tmp_path / "plain.csv", executor="serial")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = Study(ModelCase(msd, (0.0, 2.0), {"v_end": "final:v"}, batch=4, **kw),
                        space).run(tmp_path / "dask.csv", client=client)
    assert len(on_dask.failed) == 1 and on_dask.table() == ref.table()


def test_a_time_expression_compiled_in_makes_a_time_varying_model_batchable(cache):
    """M(t) as a Python function needs Python during the run (refused); compiled in as an
    expression of t the same model batches, and each case equals its simulate run."""
    g = pog.Graph("tv_msd")
    g.parameter("M", time_varying=True)
    g.parameter("b", 0.4)
    g.parameter("a", 0.5)
    g.add(pog.EffortSource("F", input="F_in"), pog.Mass("m", "M", state="v"),
          pog.Damper("d", "b"))
    g.connect("F", "m")
    g.connect("m", "d")
    model = pog.derive(g)
    plain = pog.compile_model(model, backend="c", cache_dir=cache)
    if plain.backend != "c":
        pytest.skip("no C compiler")
    with pytest.raises(pog.BatchError, match="compile_time_functions"):
        pog.simulate_batch(plain, (0.0, 1.0), [{"b": 0.3}], inputs={"F_in": 1.0}, dt_out=0.1)
    from pog.compile import compile_time_functions
    cm = compile_time_functions(plain, {"M": "2 + a*sin(3*t)"})
    assert not cm.time_varying
    cases = [{"a": 0.5}, {"a": 1.5}]
    batch = pog.simulate_batch(cm, (0.0, 1.0), cases, inputs={"F_in": 1.0}, dt_out=0.1)
    for k, case in enumerate(cases):
        one = pog.simulate(plain, (0.0, 1.0), inputs={"F_in": 1.0}, dt_out=0.1,
                           params={**case, "M": lambda t, a=case["a"]: 2 + a * np.sin(3 * t)})
        np.testing.assert_allclose(batch["v"][k], one["v"], rtol=1e-5, atol=1e-8)
