"""The ICE maps against the paper's eq. (6) and the operating points of notes §5.1."""

import numpy as np
import pytest

from hewl.engine import RPM, EngineMaps

E = EngineMaps()


def test_path_operating_points():
    # Q_opt = 1306 rpm: 848.9 N m, 116.1 kW (notes §1, eq. (6) with w in rad/s)
    assert E.path_torque(1306 * RPM) == pytest.approx(848.9, abs=0.1)
    assert E.path_power(1306 * RPM) == pytest.approx(116.1e3, rel=1e-3)
    # Q_min = 1050 rpm: 368 N m, 40.5 kW
    assert E.path_torque(1050 * RPM) == pytest.approx(368, abs=0.5)
    # Q_max: where eq. (6) meets the full-load curve, 1619 rpm, 1124 N m, 190.6 kW
    wmax = E.path_meets_full_load()
    assert wmax / RPM == pytest.approx(1619, abs=1)
    assert E.path_torque(wmax) == pytest.approx(1124, abs=1)
    assert E.path_power(wmax) == pytest.approx(190.6e3, rel=1e-3)
    # the parabola's vertex: 179.4 rad/s, 1139.9 N m
    wv = -E.a1 / (2 * E.a2)
    assert wv == pytest.approx(179.4, abs=0.05) and E.path_torque(wv) == pytest.approx(1139.9, abs=0.1)


def test_map_minimum_is_eq_6():
    """The minimum-consumption path recomputed numerically from the map is eq. (6)."""
    P = np.linspace(45e3, 185e3, 12)
    w, T = E.minimum_consumption_path(P)
    assert np.allclose(T, E.path_torque(w), rtol=2e-4)
    assert np.allclose(w * T, P, rtol=1e-9)


def test_bsfc_minimum_value_and_growth_off_path():
    w = 1306 * RPM
    T = float(E.path_torque(w))
    assert E.bsfc(w, T) == pytest.approx(192.0, abs=1e-3)
    # same power at another speed costs more
    assert E.bsfc(1.2 * w, T / 1.2) > E.bsfc(w, T) + 1
    assert E.bsfc(0.85 * w, T / 0.85) > E.bsfc(w, T) + 1


def test_low_torque_fuel_rate_is_continuous_and_motoring_at_zero():
    w = 150.0
    motoring = E.motoring_torque(w) * w / (0.42 * 43.0e3)
    assert E.fuel_rate(w, 0.0) == pytest.approx(motoring)
    assert E.fuel_rate(w, 150.0 - 1e-9) == pytest.approx(E.fuel_rate(w, 150.0), rel=1e-6)
    rates = [E.fuel_rate(w, T) for T in np.linspace(0, 1000, 50)]
    assert np.all(np.diff(rates) > 0)


def test_full_load_clips_torque():
    w = 1800 * RPM
    assert E.full_load_torque(w) == pytest.approx(1088)
    assert E.fuel_rate(w, 5000) == pytest.approx(E.fuel_rate(w, 1088))


def test_vectorised_map_equals_the_pointwise_one():
    """The map over arrays (Fig. 9's grid, the run's samples) is the pointwise map: the
    path speed by bisection against the root finder, to rounding."""
    from hewl.engine import EngineMaps, RPM

    e = EngineMaps()
    W, T = np.meshgrid(np.linspace(700, 2250, 23) * RPM, np.linspace(150, 1250, 19))
    np.testing.assert_allclose(e.bsfc_v(W, T), np.vectorize(e.bsfc)(W, T), rtol=1e-12)
    np.testing.assert_allclose(e.fuel_rate_v(W, T - 200), np.vectorize(e.fuel_rate)(W, T - 200),
                               rtol=1e-12)


def test_path_bsfc_is_the_monotone_cubic_of_its_table():
    """The path's BSFC passes through its table, is monotone between neighbouring
    points (PCHIP: no overshoot), and is scipy's ``PchipInterpolator`` of the table
    (hewl interpolates it itself so that a run does not import scipy)."""
    interpolate = pytest.importorskip("scipy.interpolate")
    rpm = np.asarray(E.path_rpm, dtype=float)
    table = np.asarray(E.path_g_per_kWh, dtype=float)
    assert np.allclose(E.path_bsfc(rpm * RPM), table, rtol=0, atol=1e-12)
    q = np.linspace(rpm[0], rpm[-1], 4001)
    b = E.path_bsfc(q * RPM)
    k = np.clip(np.searchsorted(rpm, q, side="right") - 1, 0, len(rpm) - 2)
    assert np.all(b >= np.minimum(table[k], table[k + 1]) - 1e-9)
    assert np.all(b <= np.maximum(table[k], table[k + 1]) + 1e-9)
    wide = np.linspace(rpm[0] - 100, rpm[-1] + 100, 2001)  # extrapolated by the end cubics
    ref = interpolate.PchipInterpolator(rpm, table, extrapolate=True)(wide * RPM / RPM)
    assert np.array_equal(E.path_bsfc(wide * RPM), ref)
