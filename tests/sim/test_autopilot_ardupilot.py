"""ArduCopter personality in process: boot mode-ignore window, GUIDED rules, climb-rate thrust, GUID_OPTIONS,
GUID_TIMEOUT, BRAKE, LOITER without RC, spool-up and auto-disarm."""

from __future__ import annotations

import math

import pytest

from offboard.link.mavlink import ARDUCOPTER_MODES as MODES
from sim.autopilot.core import Result
from tests.sim.inproc import make, rates_sp, run, vz, z


def _armed_guided(emu, mode: str = "GUIDED_NOGPS") -> None:
    run(emu, 1.1)
    assert emu.ap.switch_number(MODES[mode], emu.t) == (Result.ACCEPTED, None)
    assert emu.ap.mode == mode
    assert emu.ap.arm(True, False, emu.t)[0] == Result.ACCEPTED


def test_mode_change_in_first_window_is_acknowledged_but_ignored() -> None:
    emu = make("ardupilot")
    assert emu.ap.heartbeat(0.0)[1] == MODES["STABILIZE"]
    assert emu.ap.switch_number(MODES["GUIDED_NOGPS"], 0.1) == (Result.ACCEPTED, None)
    assert emu.ap.mode == "STABILIZE"
    run(emu, 0.6)
    assert emu.ap.switch_number(MODES["GUIDED_NOGPS"], emu.t)[0] == Result.ACCEPTED and emu.ap.mode == "GUIDED_NOGPS"


def test_guided_needs_position_and_unknown_modes_fail() -> None:
    emu = make("ardupilot")
    run(emu, 0.55)
    res, why = emu.ap.switch_number(MODES["GUIDED"], emu.t)
    assert res == Result.FAILED and "position" in why
    assert emu.ap.switch_number(MODES["AUTO"], emu.t)[0] == Result.FAILED  # not available
    assert emu.ap.switch_number(99, emu.t)[0] == Result.FAILED
    res, why = emu.ap.arm(True, False, emu.t)
    assert res == Result.FAILED and why.startswith("PreArm")


def test_setpoints_outside_guided_are_ignored() -> None:
    emu = make("ardupilot")
    run(emu, 1.1)
    assert emu.ap.attitude_target(128, (1, 0, 0, 0), (0, 0, 0), 0.9, (0, 0, 0), emu.t) is None
    assert emu.ap.setpoint is None and emu.ap.counters.setpoints_ignored_mode == 1


@pytest.mark.parametrize(("thrust", "climb"), [(0.7, 1.0), (0.8, 1.5)])
def test_thrust_is_a_climb_rate_by_default(thrust: float, climb: float) -> None:
    emu = make("ardupilot")
    _armed_guided(emu)
    run(emu, 6.0, rates_sp(thrust))
    assert -vz(emu) == pytest.approx(climb, abs=0.1)


def test_half_thrust_holds_altitude_and_guid_options_8_is_raw_thrust() -> None:
    emu = make("ardupilot")
    _armed_guided(emu)
    run(emu, 3.0, rates_sp(0.8))
    run(emu, 3.0, rates_sp(0.5))
    assert abs(vz(emu)) < 0.1
    emu2 = make("ardupilot", params={"GUID_OPTIONS": 8})
    _armed_guided(emu2)
    run(emu2, 3.0, rates_sp(0.6))
    assert -vz(emu2) > 3.0  # hover is ~0.49: 0.6 climbs fast and keeps accelerating


def test_guid_timeout_levels_and_holds_altitude_in_mode() -> None:
    emu = make("ardupilot")
    _armed_guided(emu)
    run(emu, 3.0, rates_sp(0.8, (0.0, 0.1, 0.0)))  # climbing and pitching
    last = emu.ap.setpoint.t
    run(emu, 2.9)
    assert emu.ap.failsafe_time is None
    run(emu, 3.0)
    assert emu.ap.failsafe_time - last == pytest.approx(3.0, abs=0.005)
    assert emu.ap.mode == "GUIDED_NOGPS"
    q = emu.body.flat[6:10]
    assert math.degrees(math.acos(1 - 2 * (q[1] ** 2 + q[2] ** 2))) < 2.0  # level
    assert abs(vz(emu)) < 0.2


def test_invalid_setpoints_reinitialise_guided() -> None:
    emu = make("ardupilot")
    _armed_guided(emu)
    ap = emu.ap
    assert "THROTTLE_IGNORE" in ap.attitude_target(128 | 64, (1, 0, 0, 0), (0, 0, 0), 0.5, (0, 0, 0), emu.t)
    assert "all three" in ap.attitude_target(128 | 4, (1, 0, 0, 0), (0, 0, 0), 0.5, (0, 0, 0), emu.t)
    assert "unit" in ap.attitude_target(7, (0.9, 0, 0, 0), (0, 0, 0), 0.5, (0, 0, 0), emu.t)
    assert "NaN" in ap.attitude_target(128, (1, 0, 0, 0), (math.nan, 0, 0), 0.5, (0, 0, 0), emu.t)
    assert ap.setpoint is None and ap.counters.setpoints_rejected == 4


def test_brake_stops_and_holds() -> None:
    emu = make("ardupilot")
    _armed_guided(emu, "GUIDED")
    run(emu, 3.0, rates_sp(0.8))
    assert emu.ap.switch_number(MODES["BRAKE"], emu.t)[0] == Result.ACCEPTED
    run(emu, 3.0)
    z1 = z(emu)
    run(emu, 3.0)
    assert abs(z(emu) - z1) < 0.1 and abs(vz(emu)) < 0.1 and z(emu) < -2.0


def test_loiter_without_rc_follows_the_low_stick_down_and_disarms() -> None:
    emu = make("ardupilot", params={"DISARM_DELAY": 2})
    _armed_guided(emu, "GUIDED")
    run(emu, 3.0, rates_sp(0.9))
    assert emu.ap.switch_number(MODES["LOITER"], emu.t)[0] == Result.ACCEPTED
    run(emu, 1.5)
    assert vz(emu) == pytest.approx(2.5, abs=0.3)  # PILOT_SPEED_DN 0 -> PILOT_SPEED_UP 2.5 m/s down
    run(emu, 8.0)
    assert emu.ap.landed and not emu.ap.armed


def test_spool_up_delays_the_first_thrust() -> None:
    emu = make("ardupilot", real_boot=False)
    _armed_guided(emu)
    run(emu, 0.2, rates_sp(1.0))
    assert z(emu) > -0.01  # still on the ground while spooling (0.5 s)
    run(emu, 1.5, rates_sp(1.0))
    assert z(emu) < -0.3


def test_auto_disarm_without_positive_thrust() -> None:
    emu = make("ardupilot")
    _armed_guided(emu)
    run(emu, 9.5, rates_sp(0.5))
    assert emu.ap.armed
    run(emu, 1.0, rates_sp(0.5))
    assert not emu.ap.armed


def test_attitude_targets_after_takeoff_take_over() -> None:
    """GUIDED switches from the takeoff to angle control on the first SET_ATTITUDE_TARGET."""
    emu = make("ardupilot")
    _armed_guided(emu, "GUIDED")
    assert emu.ap.takeoff(3.0, emu.home[2], emu.t)[0] == Result.ACCEPTED
    run(emu, 8.0)
    assert z(emu) == pytest.approx(-3.0, abs=0.3)
    run(emu, 4.0, rates_sp(0.8))  # climb 1.5 m/s
    assert -vz(emu) == pytest.approx(1.5, abs=0.15)
    assert z(emu) < -6.0
