"""Dead-time compensation of the torque → body-rate conversion (offboard/output/rates.py, docs/dead-time.md)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.output.rates import DeadTimePredictor, PiRateSetpoint, RateSetpointModel
from offboard.physics.params import ParameterError

J = ((0.025, 0.0, 0.0), (0.0, 0.025, 0.0), (0.0, 0.0, 0.03))


def _fopdt_flight(conv: PiRateSetpoint, accel: float, T: float, D: float, h: float = 0.004, seconds: float = 1.0,
                  sub: int = 40) -> list[tuple[float, float]]:
    """One axis of the model T ω̇ = ω_sp(t − D) − ω, fed every h by ``conv`` asking a constant acceleration;
    (t, ω̇) at each period."""
    w, t = 0.0, 0.0
    queue: list[tuple[float, float]] = []  # (time it acts, setpoint)
    u_now = 0.0
    out = []
    for _ in range(round(seconds / h)):
        sp = conv.rate_setpoint((accel * J[0][0], 0.0, 0.0), (w, 0.0, 0.0), t).rates[0]
        queue.append((t + D, sp))
        w0 = w
        for k in range(sub):
            tk = t + k * h / sub
            while queue and queue[0][0] <= tk + 1e-12:
                u_now = queue.pop(0)[1]
            w += (u_now - w) / T * (h / sub)
        t += h
        out.append((t, (w - w0) / h))
    return out


@pytest.mark.parametrize(("T", "D"), [(0.029, 0.030), (0.045, 0.030), (0.154, 0.1)])
def test_with_the_dead_time_known_the_asked_acceleration_is_realised(T, D):
    model = RateSetpointModel(J, (T, T, T), max_rate=(50.0, 50.0, 50.0))
    plain = PiRateSetpoint(model, sample_period=0.004)  # the setpoint is held over each period
    comp = PiRateSetpoint(model, sample_period=0.004, dead_times=(D, D, D))
    a = 2.0  # rad/s² asked throughout
    late = [x for t, x in _fopdt_flight(comp, a, T, D, seconds=2.0) if t > D + 6 * T]
    assert late and all(x == pytest.approx(a, rel=0.03) for x in late)
    # without it, the loop realises about T / (T + D) of it (docs/dead-time.md, eq. 3)
    late_plain = [x for t, x in _fopdt_flight(plain, a, T, D, seconds=2.0) if t > D + 6 * T]
    assert sum(late_plain) / len(late_plain) == pytest.approx(a * T / (T + D), rel=0.08)


@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=30),
       st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)))
def test_without_dead_time_the_conversion_is_unchanged_bit_for_bit(torques, w):
    model = RateSetpointModel(J, (0.075, 0.075, 0.4))
    a = PiRateSetpoint(model, (0.75, 0.75, 4.0), 0.004, 0.3)
    b = PiRateSetpoint(model, (0.75, 0.75, 4.0), 0.004, 0.3, dead_times=(0.0, 0.0, 0.0))
    for k, tq in enumerate(torques):
        t = 0.004 * k
        assert a.rate_setpoint(tq, w, t) == b.rate_setpoint(tq, w, t)


def test_prediction_is_the_exact_first_order_response_to_what_was_sent():
    p = DeadTimePredictor((0.03, 0.0, 0.1), (0.03, 0.05, 0.15))
    for k in range(100):
        p.record(0.004 * k, (1.0, 1.0, -1.0))
    t = 0.4
    got = p.predict(t, (0.2, 0.2, 0.3))
    assert got[0] == pytest.approx(1.0 + (0.2 - 1.0) * math.exp(-0.03 / 0.03))
    assert got[1] == 0.2  # no dead time on that axis: the measured rate
    assert got[2] == pytest.approx(-1.0 + (0.3 + 1.0) * math.exp(-0.1 / 0.15))
    p.reset()
    assert p.predict(t, (0.2, 0.2, 0.3)) == (0.2, 0.2, 0.3)  # nothing known to act: no change


def test_dead_times_are_validated():
    with pytest.raises(ParameterError, match="dead times must be in"):
        DeadTimePredictor((0.6, 0.0, 0.0), (0.03, 0.03, 0.15))


@pytest.mark.parametrize(("T", "D"), [(0.045, 0.030), (0.029, 0.030)])
def test_on_a_held_body_the_measured_external_torque_keeps_the_first_order_rate_error(T, D):
    """A contact holds the body (ω = 0) against the asked torque, and the sensor reads it (docs/dead-time.md, "A held
    body"): with it in the prediction the rate error asked is the first-order model's T J⁻¹τ̄; without it the model
    expects the gap to close by 1 − e^(−D/T) within D and asks e^(D/T) times that."""
    model = RateSetpointModel(J, (T, T, T), max_rate=(50.0, 50.0, 50.0))
    tq = (0.0, 0.7, 0.0)
    held = PiRateSetpoint(model, dead_times=(D, D, D))
    blind = PiRateSetpoint(model, dead_times=(D, D, D))
    for k in range(200):
        t = 0.004 * k
        a = held.rate_setpoint(tq, (0.0, 0.0, 0.0), t, external_torque=(0.0, -0.7, 0.0)).rates[1]
        b = blind.rate_setpoint(tq, (0.0, 0.0, 0.0), t).rates[1]
    assert a == pytest.approx((T + D) * 0.7 / J[1][1], rel=1e-9)
    assert b == pytest.approx(T * 0.7 / J[1][1] * math.exp(D / T), rel=1e-6)


@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=30),
       st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)))
def test_a_zero_external_torque_without_an_integrator_is_the_free_flight_prediction(torques, w):
    model = RateSetpointModel(J, (0.045, 0.045, 0.3), max_rate=(50.0, 50.0, 50.0))
    a = PiRateSetpoint(model, None, 0.004, dead_times=(0.03, 0.03, 0.05))
    b = PiRateSetpoint(model, None, 0.004, dead_times=(0.03, 0.03, 0.05))
    for k, tq in enumerate(torques):
        t = 0.004 * k
        assert a.rate_setpoint(tq, w, t) == b.rate_setpoint(tq, w, t, external_torque=(0.0, 0.0, 0.0))
