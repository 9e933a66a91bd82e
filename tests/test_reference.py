"""Reference-result regression: committed trajectories (a few channels, decimated) compared
within tolerance tubes, so that a change that moves the physics fails loudly and on purpose.

Regenerate the references, only when a change is meant to move them, with
``python tests/test_reference.py --regenerate`` (and say why in the commit message).
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

REF = pathlib.Path(__file__).resolve().parent / "reference"

#: channel → absolute half-width of the tube (SI units)
HEWL_TUBES = {"v": 0.01, "V_s": 0.5, "w_ice": 0.5, "T_ice": 5.0, "T_em1": 5.0, "T_em2": 5.0,
              "w_r": 0.5}
DC_TUBES = {"I_a": 1e-6, "omega": 1e-6}


def _read(name: str) -> dict[str, np.ndarray]:
    lines = [ln for ln in (REF / name).read_text().splitlines() if not ln.startswith("#")]
    head = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {h: data[:, i] for i, h in enumerate(head)}


def _hewl_run():
    from hewl.simulation import simulate_hewl
    return simulate_hewl("paper", kind="elastic").columns


def _dc_motor_run():
    import pog
    from pog.io import example_path, load_model

    m = pog.derive(load_model(example_path("dc_motor")))
    res = pog.simulate(m, (0.0, 0.5), {}, inputs={u: (1.0 if i == 0 else 0.0)
                                                  for i, u in enumerate(m.symbols[s] for s in
                                                                        m.inputs)},
                       backend="numpy", method="Radau", rtol=1e-10, atol=1e-12,
                       t_eval=np.linspace(0.0, 0.5, 51))
    return {"t": res.t, **{k: res[k] for k in DC_TUBES}}


def _check(ref: dict[str, np.ndarray], run: dict[str, np.ndarray], tubes: dict[str, float]):
    for ch, width in tubes.items():
        got = np.interp(ref["t"], run["t"], run[ch])
        worst = int(np.argmax(np.abs(got - ref[ch])))
        assert abs(got[worst] - ref[ch][worst]) <= width, (
            f"{ch} left its tube at t = {ref['t'][worst]:g} s: {got[worst]:.6g} vs the "
            f"reference {ref[ch][worst]:.6g} (± {width:g})")


def test_hewl_default_cycle_stays_in_its_tubes(hewl_run):
    """``hewl simulate``'s run (the session's: the compiled model is found by its source,
    so a change of the physics compiles anew and is checked here)."""
    _check(_read("hewl_paper_elastic.csv"), hewl_run("paper", "elastic").columns, HEWL_TUBES)


def test_dc_motor_example_step_response_stays_in_its_tubes():
    _check(_read("dc_motor_step.csv"), _dc_motor_run(), DC_TUBES)


def _dc_motor_closed_form(t: np.ndarray, V: float = 1.0) -> dict[str, np.ndarray]:
    """The step response of ``L_a İ = V − R_a I − K_t ω``, ``J_m ω̇ = K_t I − b_m ω`` from
    rest, by hand: the poles ``σ ± jω_d`` solve ``s² + (R_a/L_a + b_m/J_m) s +
    (R_a b_m + K_t²)/(L_a J_m) = 0`` (complex for this motor); each state is its steady value
    plus ``e^(σt) (c₁ cos ω_d t + c₂ sin ω_d t)`` with ``c₁ = −x_ss`` (rest at t = 0) and
    ``c₂ = (ẋ(0) − σ c₁)/ω_d``, ``İ(0) = V/L_a``, ``ω̇(0) = 0``. Values: the example file."""
    R, L, K, J, b = 0.5, 1.2e-3, 0.05, 2.5e-5, 1e-5
    trace, det = R / L + b / J, (R * b + K * K) / (L * J)
    sigma, wd = -trace / 2, np.sqrt(det - trace ** 2 / 4)
    out = {}
    for name, x_ss, slope0 in (("I_a", V * b / (R * b + K * K), V / L),
                               ("omega", V * K / (R * b + K * K), 0.0)):
        c1 = -x_ss
        c2 = (slope0 - sigma * c1) / wd
        out[name] = x_ss + np.exp(sigma * t) * (c1 * np.cos(wd * t) + c2 * np.sin(wd * t))
    return out


def test_dc_motor_reference_matches_the_closed_form():
    """The committed reference (written by the simulator) and a fresh run both stay inside
    the tubes around the solution by hand: the reference is not only self-consistent."""
    ref = _read("dc_motor_step.csv")
    exact = {"t": ref["t"], **_dc_motor_closed_form(ref["t"])}
    _check(exact, ref, DC_TUBES)
    _check(exact, _dc_motor_run(), DC_TUBES)
    # the tube is narrow against the motion it checks (amplitude ~ 20 rad/s, ~ 0.5 A)
    assert np.ptp(exact["omega"]) > 1e6 * DC_TUBES["omega"]


def _write(name: str, data: dict[str, np.ndarray], keep, note: str) -> None:
    cols = list(data)
    with open(REF / name, "w") as f:
        f.write(f"# {note}\n# Regenerate on purpose only, when a change is meant to move the "
                "physics:\n#   python tests/test_reference.py --regenerate\n")
        f.write(",".join(cols) + "\n")
        for i in keep:
            f.write(",".join(f"{data[k][i]:.9g}" for k in cols) + "\n")


def regenerate() -> None:
    c = _hewl_run()
    t = c["t"]
    keep = np.flatnonzero(np.isclose((t * 100).round() % 50, 0))
    _write("hewl_paper_elastic.csv", {k: c[k] for k in ["t", *HEWL_TUBES]}, keep,
           "Reference trajectory of `hewl simulate` (paper cycle, elastic model), every 0.5 s.")
    d = _dc_motor_run()
    _write("dc_motor_step.csv", d, range(len(d["t"])),
           "Step response of the shipped dc_motor example (1 V), every 10 ms.")


if __name__ == "__main__":
    if "--regenerate" in sys.argv:
        regenerate()
    else:
        sys.exit(pytest.main([__file__, "-q"]))
