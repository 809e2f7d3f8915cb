"""PX4 personality in process: boot, arming refusals, OFFBOARD entry rule, loss failsafe, auto-disarm, 1.13/1.15."""

from __future__ import annotations

import math

import pytest

from offboard.link.mavlink import px4_custom_mode
from sim.autopilot.core import Result
from tests.sim.inproc import make, rates_sp, run, z


def test_boots_in_hold_and_refuses_arming_while_booting() -> None:
    emu = make("px4")
    base, custom, status = emu.ap.heartbeat(0.0)
    assert custom == px4_custom_mode("AUTO.LOITER") and status == 1 and base & 1
    res, why = emu.ap.arm(True, False, 0.1)
    assert res == Result.TEMPORARILY_REJECTED and "Arming denied" in why
    run(emu, 0.6)
    assert emu.ap.arm(True, False, emu.t) == (Result.ACCEPTED, None)
    assert emu.ap.heartbeat(emu.t)[0] & 128


def test_offboard_needs_a_stream_and_is_rejected_without() -> None:
    emu = make("px4")
    run(emu, 0.6)
    res, why = emu.ap.switch("OFFBOARD", emu.t)
    assert res == Result.TEMPORARILY_REJECTED and "Offboard" in why
    emu.ap.attitude_target(128, (1, 0, 0, 0), (0, 0, 0), 0.0, (0, 0, 0), emu.t)
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.TEMPORARILY_REJECTED  # one setpoint is not a stream
    run(emu, 0.5, rates_sp(0.0))
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.ACCEPTED


@pytest.mark.parametrize(("action", "mode"), [(0, "AUTO.LOITER"), (4, "AUTO.LAND"), (5, "AUTO.LOITER")])
def test_offboard_loss_failsafe_after_com_of_loss_t(action: int, mode: str) -> None:
    emu = make("px4", params={"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": action})
    run(emu, 0.6)
    run(emu, 0.5, rates_sp(0.0))
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.ACCEPTED
    assert emu.ap.arm(True, False, emu.t)[0] == Result.ACCEPTED
    run(emu, 2.0, rates_sp(0.6))
    assert z(emu) < -0.5  # lifted
    last = emu.ap.setpoint.t
    run(emu, 0.8)
    assert emu.ap.mode == mode
    assert emu.ap.failsafe_time - last == pytest.approx(0.5, abs=0.005)
    assert emu.counters.statustexts >= 1  # "Failsafe activated: offboard control lost" (and "Armed")


def test_param_change_moves_the_failsafe() -> None:
    emu = make("px4")
    assert emu.ap.params.set("COM_OF_LOSS_T", 2.0) is None
    run(emu, 0.6)
    run(emu, 0.5, rates_sp(0.0))
    emu.ap.switch("OFFBOARD", emu.t)
    last = emu.ap.setpoint.t
    run(emu, 1.9)
    assert emu.ap.mode == "OFFBOARD"
    run(emu, 0.2)
    assert emu.ap.mode == "AUTO.LOITER"
    assert emu.ap.failsafe_time - last == pytest.approx(2.0, abs=0.005)
    assert emu.ap.params.set("COM_OF_LOSS_T", float("nan")) is not None
    assert emu.ap.params.set("COM_OBL_RC_ACT", 2.5) is not None


def test_auto_disarm_when_no_takeoff() -> None:
    emu = make("px4", params={"COM_DISARM_PRFLT": 2.0})
    run(emu, 0.6)
    emu.ap.arm(True, False, emu.t)
    run(emu, 1.9)
    assert emu.ap.armed
    run(emu, 0.3)
    assert not emu.ap.armed


def test_manual_modes_need_rc_and_unknown_modes_are_denied() -> None:
    emu = make("px4")
    run(emu, 0.6)
    for main in (1, 2, 3, 7):
        assert emu.ap.set_mode_request(1, main, 0, emu.t)[0] == Result.TEMPORARILY_REJECTED
    assert emu.ap.set_mode_request(1, 42, 0, emu.t)[0] == Result.DENIED
    assert emu.ap.set_mode_request(0, 6, 0, emu.t)[0] == Result.DENIED  # custom flag missing


def test_actuator_control_obeyed_by_113_dropped_by_115() -> None:
    new = make("px4", px4_version="1.15")
    assert new.ap.actuator_target(0, [0, 0, 0, 0.5, 0, 0, 0, 0], 1.0) is None
    assert new.ap.setpoint is None and new.ap.counters.setpoints_unsupported == 1
    old = make("px4", px4_version="1.13")
    assert old.ap.actuator_target(0, [0, 0, 0, 0.5, 0, 0, 0, 0], 1.0) is None
    assert old.ap.setpoint.kind == "actuator"
    assert old.ap.actuator_target(0, [0, 0, 0, math.nan, 0, 0, 0, 0], 1.0) is not None
    assert old.ap.actuator_target(0, [2.0, 0, 0, 0.5, 0, 0, 0, 0], 1.0) is not None
    assert old.ap.actuator_target(1, [0, 0, 0, 0.5, 0, 0, 0, 0], 1.0) is not None


def test_takeoff_then_hold_then_land_and_disarm() -> None:
    emu = make("px4")
    run(emu, 0.6)
    assert emu.ap.takeoff(math.nan, emu.home[2], emu.t)[0] == Result.ACCEPTED
    assert emu.ap.arm(True, False, emu.t)[0] == Result.ACCEPTED
    run(emu, 6.0)
    assert emu.ap.mode == "AUTO.LOITER"
    assert z(emu) == pytest.approx(-2.5, abs=0.3)
    assert emu.ap.switch("AUTO.LAND", emu.t)[0] == Result.ACCEPTED
    run(emu, 8.0)
    assert emu.ap.landed and not emu.ap.armed  # COM_DISARM_LAND after touchdown


@pytest.mark.parametrize(("bad", "why"), [
    ((math.nan, 0.0, 0.0, 0.5), "NaN"), ((0.0, 0.0, 0.0, math.inf), "NaN"),
    ((100.0, 0.0, 0.0, 0.5), "out of range"), ((0.0, 0.0, 0.0, 3.0), "out of range"),
])
def test_bad_setpoints_refused_and_counted(bad: tuple, why: str) -> None:
    emu = make("px4")
    r, p, y, thr = bad
    res = emu.ap.attitude_target(128, (1, 0, 0, 0), (r, p, y), thr, (0, 0, 0), 1.0)
    assert res is not None and why.split()[0] in res
    assert emu.ap.setpoint is None and emu.ap.counters.setpoints_rejected == 1


def test_throttle_ignore_is_thrust_zero() -> None:
    """PX4 zero-initialises its setpoint: THROTTLE_IGNORE (64) means collective 0, not the previous one."""
    emu = make("px4")
    run(emu, 0.6)
    ap = emu.ap
    assert ap.attitude_target(128, (1, 0, 0, 0), (0, 0, 0), 0.7, (0, 0, 0), emu.t) is None
    assert ap.setpoint.thrust == pytest.approx(0.7)
    assert ap.attitude_target(128 | 64, (1, 0, 0, 0), (0, 0, 0), 0.7, (0, 0, 0), emu.t) is None
    assert ap.setpoint.thrust == 0.0


def test_nan_only_refused_in_the_fields_the_mask_uses() -> None:
    emu = make("px4")
    run(emu, 0.6)
    ap, nan = emu.ap, math.nan
    # rates only (ATTITUDE_IGNORE): a NaN quaternion is not read
    assert ap.attitude_target(128, (nan, nan, nan, nan), (0.1, 0, 0), 0.5, (0, 0, 0), emu.t) is None
    assert ap.setpoint.kind == "rates" and ap.setpoint.rates[0] == pytest.approx(0.1)
    # yaw rate ignored (4): a NaN yaw rate is not read; THROTTLE_IGNORE: a NaN thrust is not read
    assert ap.attitude_target(128 | 4 | 64, (1, 0, 0, 0), (0, 0, nan), nan, (nan, nan, nan), emu.t) is None
    assert ap.setpoint.rates[2] == 0.0 and ap.setpoint.thrust == 0.0
    # attitude mode: body rates 1 and 2 are not read
    assert ap.attitude_target(1 | 2 | 4, (1, 0, 0, 0), (nan, nan, nan), 0.5, (0, 0, 0), emu.t) is None
    assert ap.counters.setpoints_rejected == 0
    # NaN in a used field is still refused
    assert "NaN" in ap.attitude_target(128, (1, 0, 0, 0), (nan, 0, 0), 0.5, (0, 0, 0), emu.t)
    assert "NaN" in ap.attitude_target(0, (nan, 0, 0, 0), (0, 0, 0), 0.5, (0, 0, 0), emu.t)
    assert "NaN" in ap.attitude_target(128, (1, 0, 0, 0), (0, 0, 0), nan, (0, 0, 0), emu.t)
    assert "NaN" in ap.attitude_target(32, (1, 0, 0, 0), (0, 0, 0), 0.5, (0, 0, nan), emu.t)
    assert ap.counters.setpoints_rejected == 4
