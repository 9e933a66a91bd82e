"""Rule (7) and Q_req (paper Sec. III-A, notes §1 and §5.2)."""

import pytest

from hewl.engine import RPM
from hewl.strategy import RuleSeven, Strategy

S = Strategy()


def test_q_req_by_steps_1_to_4():
    # Δ_P = ½·50·(700² − 670²)/30 = 34.25 kW; P_req = 116.1 + 51.25 kW; w = 0.43e-3 P + 93.16
    q, clamped = S.Q_req()
    assert not clamped
    assert q.w == pytest.approx(0.43e-3 * (S.Q_opt.P + 34250.0) + 93.16)
    assert q.w / RPM == pytest.approx(1507, abs=1)          # notes §5.2
    assert q.T == pytest.approx(float(S.engine.path_torque(q.w)))


def test_exact_inversion_lands_on_the_requested_power():
    s = Strategy(exact=True)
    q, _ = s.Q_req()
    assert q.P == pytest.approx(S.Q_opt.P + 34250.0, rel=1e-9)


def test_short_delta_t_is_clamped_to_q_max():
    q, clamped = Strategy(Delta_T=10.0).Q_req()
    assert clamped and q == S.Q_max
    with pytest.warns(UserWarning, match="clamped"):
        Strategy(Delta_T=10.0).point_of("REQ")


def test_rule_seven_is_latched_with_priorities():
    r = RuleSeven(S)
    seq = [(690, "OPT"), (670, "REQ"), (650, "REQ"), (690, "REQ"), (700, "OPT"),
           (735, "MIN"), (710, "MIN"), (700, "OPT"), (660, "REQ"), (615, "MAX"),
           (690, "MAX"), (701, "OPT")]
    for V, mode in seq:
        assert r.update(V) == mode, (V, mode)
    # MAX has priority over REQ straight from OPT
    assert RuleSeven(S).update(600) == "MAX"


def test_thresholds_are_validated():
    with pytest.raises(ValueError, match="V_min < V_low"):
        Strategy(V_low=710)
