"""offboard.flight.cycle: the shared pieces of a control cycle (pre-checks, task step, rates setpoint, figures)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.flight.cycle import pre_checks, rates_setpoint, record_figures, task_step, tilt_of
from offboard.output.rates import PiRateSetpoint, RateSetpointModel
from offboard.output.thrust import ThrustModel
from offboard.physics.idapbc import ControlOutput
from offboard.records.log import RunStats
from offboard.tasks.base import TaskOutput
from offboard.telemetry.state import ATTITUDE, HEARTBEAT, POSITION, Attitude, LocalPosition, TelemetryState

PERIODS = {ATTITUDE: 1 / 250, POSITION: 1 / 50, HEARTBEAT: 1.0}
J = (0.025, 0.025, 0.03)
TR = (0.076, 0.076, 0.401)


def _state(t_pos: float | None = 10.0, t_hb: float | None = 10.0) -> TelemetryState:
    s = TelemetryState(PERIODS)
    if t_pos is not None:
        assert s.update_position(LocalPosition(t_pos, (1.0, 2.0, -2.0), (0.0, 0.0, 0.0)), 0.0)
    if t_hb is not None:
        s.stamp(HEARTBEAT, t_hb)
    return s


def _att(t: float = 10.0, euler=(0.0, 0.0, 0.0)) -> Attitude:
    return Attitude(t, euler, (0.0, 0.0, 0.0))


def _u(thrust: float = 15.0, torque=(0.0, 0.0, 0.0)) -> ControlOutput:
    z3 = (0.0, 0.0, 0.0)
    return ControlOutput(thrust, torque, z3, z3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)


def _out(**kw) -> TaskOutput:
    base = {"z": (0.0, 0.0, 0.0, 0.0), "attitude": (0.0, 0.0, 0.3), "phase": "hold", "target": (1.0, 2.0, -2.5)}
    return TaskOutput(**{**base, **kw})


def test_fresh_telemetry_and_a_level_vehicle_pass():
    stats = RunStats()
    assert pre_checks(_state(), _att(10.01), math.radians(35), True, stats) is None
    assert stats.max_tilt == 0.0


def test_stale_position_names_the_message_and_the_limit():
    reason = pre_checks(_state(t_pos=10.0), _att(10.2), 0.6, True, RunStats(), "position_velocity_ned")
    assert reason == "stale position_velocity_ned (200 ms old, limit 60 ms)"
    assert pre_checks(_state(t_pos=None), _att(), 0.6, True, RunStats()).startswith("stale LOCAL_POSITION_NED")


def test_no_heartbeat_for_3_s_fails():
    reason = pre_checks(_state(t_pos=13.5, t_hb=10.0), _att(13.5), 0.6, True, RunStats())
    assert reason == "no autopilot HEARTBEAT for 3.5 s (limit 3 s)"


def test_tilt_beyond_1_5_limit_fails_only_once_the_task_runs():
    stats = RunStats()
    tilted = _att(10.0, (math.radians(40), math.radians(30), 0.0))
    assert pre_checks(_state(), tilted, math.radians(30), False, stats) is None  # before the task: recorded only
    assert stats.max_tilt == pytest.approx(tilt_of(tilted.euler))
    reason = pre_checks(_state(), tilted, math.radians(30), True, stats)
    assert reason == "tilt 48 deg beyond 1.5 x the limit 30"


@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5))
def test_tilt_is_the_angle_between_body_z_and_down(phi, theta):
    # body z in world for ZYX angles (yaw does not matter): R e3 = (cφ sθ cψ + sφ sψ, ..., cφ cθ)
    assert tilt_of((phi, theta, 0.7)) == pytest.approx(math.acos(math.cos(phi) * math.cos(theta)), abs=1e-12)
    assert 0.0 <= tilt_of((phi, theta, 0.0)) <= math.pi


class _Task:
    def __init__(self, name):
        self.name = name

    def update(self, inp):
        return _out(phase=self.name)


def test_task_step_chooses_the_task_then_the_pre_task_then_nothing():
    inp = object()
    assert task_step(_Task("task"), _Task("pre"), True, inp).phase == "task"
    assert task_step(_Task("task"), _Task("pre"), False, inp).phase == "pre"  # type: ignore[arg-type]
    assert task_step(None, None, True, inp) is None
    assert task_step(_Task("task"), None, False, inp) is None


def _rate_model() -> PiRateSetpoint:
    return PiRateSetpoint(RateSetpointModel(J, TR, max_rate=(3.8, 3.8, 3.5)))


def test_rates_setpoint_converts_torque_and_thrust():
    tm = ThrustModel.from_hover(1.0, 9.81, 0.5)
    rs = rates_setpoint(_u(9.81, (0.01, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0, _out(), tm, _rate_model(), tm.total_max)
    assert rs.thrust == pytest.approx(0.5, abs=1e-6) and not rs.saturated and rs.finite
    assert rs.rates[0] == pytest.approx(TR[0] * 0.01 / J[0]) and rs.rates[1:] == (0.0, 0.0)
    assert rs.values == (*rs.rates, rs.thrust)


def test_rates_setpoint_clips_thrust_and_says_so():
    tm = ThrustModel.from_hover(1.0, 9.81, 0.5)
    neg = rates_setpoint(_u(-3.0), (0.0, 0.0, 0.0), 1.0, _out(), tm, _rate_model(), tm.total_max)
    assert neg.thrust == 0.0 and neg.saturated
    high = rates_setpoint(_u(100.0), (0.0, 0.0, 0.0), 1.0, _out(), tm, _rate_model(), 0.8 * tm.total_max)
    assert high.saturated and high.thrust <= 0.8 + 1e-9


def test_a_task_rate_setpoint_is_sent_as_it_is_and_resets_the_replica():
    tm = ThrustModel.from_hover(1.0, 9.81, 0.5)
    rm = PiRateSetpoint(RateSetpointModel(J, TR), integral_times=(0.76, 0.76, 4.0))
    for k in range(10):  # wind the replica's integrator up
        rates_setpoint(_u(9.81, (0.02, 0.0, 0.0)), (0.0, 0.0, 0.0), k * 0.004, _out(), tm, rm, tm.total_max)
    wound = rates_setpoint(_u(9.81, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), 0.04, _out(), tm, rm, tm.total_max)
    step = rates_setpoint(_u(9.81, (0.05, 0.0, 0.0)), (0.0, 0.0, 0.0), 0.044, _out(body_rates=(0.5, 0.0, 0.0)), tm,
                          rm, tm.total_max)
    assert step.rates == (0.5, 0.0, 0.0)
    fresh = rates_setpoint(_u(9.81, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), 0.048, _out(), tm, rm, tm.total_max)
    assert wound.rates[0] != 0.0 and fresh.rates[0] == 0.0  # the integrator started afresh


def test_non_finite_torque_is_refused_and_a_non_finite_task_rate_is_seen():
    from offboard.output.thrust import SetpointError

    tm = ThrustModel.from_hover(1.0, 9.81, 0.5)
    with pytest.raises(SetpointError, match="non-finite torque"):  # the backends fail safe on it
        rates_setpoint(_u(9.81, (math.nan, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0, _out(), tm, _rate_model(), tm.total_max)
    rs = rates_setpoint(_u(9.81), (0.0, 0.0, 0.0), 1.0, _out(body_rates=(math.inf, 0.0, 0.0)), tm, _rate_model(),
                        tm.total_max)
    assert not rs.finite  # the NaN/Inf guard before sending sees it


def test_figures_count_hover_error_only_for_a_hover_task_and_log_phase_changes():
    from offboard.tasks.hover import HoverTask

    class _Hover(HoverTask):  # only its type matters here
        def __init__(self):
            pass

    stats = RunStats()
    pos = LocalPosition(5.0, (1.0, 2.0, -2.0), (0.0, 0.0, 0.0))
    out = _out(hover_reached=True)
    err = record_figures(stats, out, pos, (0.0, 0.0, 0.25), _Hover(), (1.0, 2.0, -2.4), None, 5.0)
    assert err == pytest.approx(0.5)
    assert stats.pos_err == [pytest.approx(0.5)] and stats.truth_err == [pytest.approx(0.1)]
    assert stats.yaw_err == [pytest.approx(0.05)]
    assert stats.extra["phases"] == [[5.0, "hold"]]
    record_figures(stats, out, pos, (0.0, 0.0, 0.3), _Hover(), None, out, 5.004)  # same phase: not logged again
    assert stats.extra["phases"] == [[5.0, "hold"]] and stats.truth_err == [pytest.approx(0.1)]
    record_figures(stats, _out(phase="land", hover_reached=True), pos, (0.0, 0.0, 0.3), object(), None, out, 6.0)
    assert stats.extra["phases"][-1] == [6.0, "land"] and len(stats.pos_err) == 2  # not a hover task: no error
