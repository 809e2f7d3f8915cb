"""Telemetry state: vehicle clock (offset and rate), staleness per source, refusal of non-finite samples, eq. (46)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.physics.rotations import rotation_matrix
from offboard.telemetry.state import (
    ATTITUDE,
    POSITION,
    WRENCH,
    Attitude,
    LocalPosition,
    TelemetryState,
    ToolWrench,
    VehicleClock,
    staleness_limit,
    tool_wrench_to_cog,
)


def test_staleness_limit_rule():
    assert staleness_limit(0.004) == 0.05  # 250 Hz -> the 50 ms floor
    assert staleness_limit(1 / 30) == pytest.approx(0.1)
    assert staleness_limit(0.0) == 0.05


@given(st.floats(0.5, 20.0), st.floats(0.0, 1e4), st.floats(-0.002, 0.002))
def test_clock_learns_rate_and_offset(speedup, boot, jitter):
    c = VehicleClock()
    assert math.isnan(c.now(0.0))
    for k in range(200):  # 2 s of local time, one message per 10 ms with alternating arrival jitter
        local = 100.0 + 0.01 * k + (jitter if k % 2 else 0.0)
        c.observe(boot + speedup * 0.01 * k, local)
    assert c.rate == pytest.approx(speedup, rel=0.01)
    # 0.5 s of silence: the clock keeps running at the vehicle's rate
    assert c.now(100.0 + 1.99 + 0.5) == pytest.approx(boot + speedup * 2.49, abs=0.02 * speedup)


def test_clock_restarts_on_reboot_and_ignores_reordering():
    c = VehicleClock()
    for k in range(50):
        c.observe(10.0 + 0.02 * k, 0.02 * k)
    c.observe(10.5, 1.0)  # older than the newest (10.98): ignored
    assert c.now(0.98) == pytest.approx(10.98)
    c.observe(0.1, 1.0)  # reboot
    assert c.now(1.0) == pytest.approx(0.1)
    assert c.rate == 1.0


def test_staleness_per_source_on_vehicle_clock():
    s = TelemetryState({ATTITUDE: 0.004, POSITION: 1 / 30})
    assert s.is_stale(ATTITUDE, 0.0)  # never seen
    s.update_attitude(Attitude(1.0, (0, 0, 0), (0, 0, 0)), 0.0)
    s.update_position(LocalPosition(1.0, (0, 0, 0), (0, 0, 0)), 0.0)
    assert not s.is_stale(ATTITUDE, 1.049)
    assert s.is_stale(ATTITUDE, 1.051)
    assert not s.is_stale(POSITION, 1.099)
    assert s.is_stale(POSITION, 1.101)
    assert s.stale_sources(1.06, [ATTITUDE, POSITION]) == [ATTITUDE]


def test_a_floor_raises_one_source_limit_only():
    s = TelemetryState({ATTITUDE: 0.004, POSITION: 0.02}, {POSITION: 0.25})
    s.update_attitude(Attitude(1.0, (0, 0, 0), (0, 0, 0)), 0.0)
    s.update_position(LocalPosition(1.0, (0, 0, 0), (0, 0, 0)), 0.0)
    assert s.limit(POSITION) == 0.25 and s.limit(ATTITUDE) == 0.05
    assert not s.is_stale(POSITION, 1.249) and s.is_stale(POSITION, 1.251)
    assert s.is_stale(ATTITUDE, 1.051)
    assert TelemetryState({POSITION: 1.0}, {POSITION: 0.25}).limit(POSITION) == 3.0  # a floor, not a cap


@given(st.sampled_from([0.0, 0.004, 1 / 30, 1.0, 2, math.inf, math.nan]),
       st.one_of(st.none(), st.floats(-10.0, 10.0)),
       st.one_of(st.floats(-10.0, 10.0), st.sampled_from([math.nan, math.inf, -math.inf])),
       st.one_of(st.none(), st.sampled_from([0.0, 0.25, 5.0])))
def test_is_stale_is_age_beyond_limit(period, stamped, now, floor):
    """is_stale is inlined for the control cycle: it must stay ``age > limit`` (never seen, a non-finite now, a
    sample from the future, an int, infinite or NaN period, with and without a floor)."""
    s = TelemetryState({POSITION: period}, {} if floor is None else {POSITION: floor})
    if stamped is not None:
        s.stamp(POSITION, stamped)
    assert s.is_stale(POSITION, now) == (s.age(POSITION, now) > s.limit(POSITION))
    assert s.is_stale(WRENCH, now) == (s.age(WRENCH, now) > s.limit(WRENCH))  # no period requested


def test_samples_compare_by_value():
    assert Attitude(1.0, (0.0, 0.1, 0.2), (0.0, 0.0, 0.0)) == Attitude(1.0, (0.0, 0.1, 0.2), (0.0, 0.0, 0.0))
    assert LocalPosition(1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) != LocalPosition(2.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_samples_are_refused_and_reported(bad):
    s = TelemetryState({ATTITUDE: 0.01})
    assert s.update_attitude(Attitude(1.0, (0, 0, 0), (0, 0, 0)), 0.0)
    assert not s.update_attitude(Attitude(1.01, (bad, 0, 0), (0, 0, 0)), 0.01)
    assert s.attitude is not None and s.attitude.t == 1.0  # the bad sample did not replace the good one
    assert s.fault is not None and "non-finite ATTITUDE" in s.fault
    assert not s.update_position(LocalPosition(1.0, (0, bad, 0), (0, 0, 0)), 0.0)
    assert not s.update_wrench(ToolWrench(1.0, (0, 0, 0), (0, 0, bad)), 0.0)
    assert s.fault_count == 3
    assert s.is_stale(POSITION, 1.0) and s.is_stale(WRENCH, 1.0)


@given(
    st.tuples(*(st.floats(-1.0, 1.0),) * 3),
    st.tuples(*(st.floats(-20, 20),) * 3),
    st.tuples(*(st.floats(-2, 2),) * 3),
)
def test_tool_wrench_to_cog_is_eq_46(euler, f_tip_body, t_tip_body):
    d = (0.2, 0.0, -0.2)
    R = np.array(rotation_matrix(euler))
    fw, te = tool_wrench_to_cog(f_tip_body, t_tip_body, d, tuple(map(tuple, R)))
    # (46): f_e = f_t (world), τ_e = S(d) Rᵀ f_t + Rᵀ τ_t, with the world-frame tip wrench f_t = R f_body.
    f_t = R @ np.array(f_tip_body)
    tau_t = R @ np.array(t_tip_body)
    np.testing.assert_allclose(fw, f_t, atol=1e-9)
    np.testing.assert_allclose(te, np.cross(d, R.T @ f_t) + R.T @ tau_t, atol=1e-9)


def test_ceiling_push_gives_nose_down_torque():
    # ceiling pushes the tip (forward, above the CoG) down: pitch torque negative (nose down)
    _, te = tool_wrench_to_cog((0, 0, 3.0), (0, 0, 0), (0.2, 0, -0.2), ((1, 0, 0), (0, 1, 0), (0, 0, 1)))
    assert te[1] == pytest.approx(-0.6)


def test_truth_position_reads_only_the_emulators_truth_message():
    from pymavlink.dialects.v20 import common as mav

    from offboard.telemetry.state import truth_position

    m = mav.MAVLink(None, 1, 1)
    truth = m.debug_float_array_encode(0, b"TRUTH", 0, [1.5, -2.0, -3.25] + [0.0] * 55)
    other = m.debug_float_array_encode(0, b"FT_SENSOR", 1, [9.0] * 58)
    assert truth_position(truth) == (1.5, -2.0, -3.25)
    assert truth_position(other) is None
    assert truth_position(m.heartbeat_encode(6, 8, 0, 0, 4)) is None
