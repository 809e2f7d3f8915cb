"""The emulator's terminal lines of what the vehicle does (sim/emulator/mavlink/events.py), in process."""

from __future__ import annotations

import io

from sim.autopilot.core import Result
from sim.emulator.mavlink.events import EventLog
from tests.sim.inproc import make, rates_sp, run, z


def _log(emu) -> EventLog:
    log = EventLog(emu.vehicle, out=io.StringIO())
    emu.mavlink.events = log  # the side's log, writing into a buffer
    return log


def test_px4_offboard_arm_take_off_and_the_offboard_loss_failsafe_one_line_each():
    """Polled every 4 ms, as the streams of a running emulator poll it (in process there are none)."""
    emu = make("px4", params={"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 0})
    log = _log(emu)
    send = rates_sp(0.6)

    def flying(e) -> None:
        send(e)
        log.poll()

    run(emu, 0.6)
    run(emu, 0.5, rates_sp(0.0))
    assert emu.ap.switch("OFFBOARD", emu.t)[0] == Result.ACCEPTED
    assert emu.ap.arm(True, False, emu.t)[0] == Result.ACCEPTED
    run(emu, 2.0, flying, period=0.004)
    assert z(emu) < -0.5
    run(emu, 0.8, lambda e: log.poll(), period=0.004)  # setpoints stop: COM_OF_LOSS_T later the failsafe holds
    events = [line.split(" s: ", 1)[1] for line in log.lines]
    assert events == ["mode AUTO.LOITER -> OFFBOARD", "armed", "took off",
                      "failsafe: Failsafe activated: offboard control lost", "mode OFFBOARD -> AUTO.LOITER"], events
    assert all(line.startswith("emulator: t=") for line in log.lines)
    assert log.out.getvalue().splitlines() == log.lines  # type: ignore[union-attr]
    t_fs = float(log.lines[3].split("t=")[1].split(" s")[0])
    assert abs(t_fs - emu.ap.failsafe_time) < 0.005  # stamped when it acted (within one poll)


def test_a_disarm_says_why_and_each_client_is_said_once():
    emu = make("px4")
    log = _log(emu)
    run(emu, 0.6)
    run(emu, 0.5, rates_sp(0.0))
    emu.ap.switch("OFFBOARD", emu.t)
    emu.ap.arm(True, False, emu.t)
    run(emu, 0.1, rates_sp(0.0))
    assert emu.ap.arm(False, False, emu.t)[0] == Result.ACCEPTED
    run(emu, 0.1)

    class Msg:
        def get_srcSystem(self) -> int:
            return 255

        def get_srcComponent(self) -> int:
            return 190

    for _ in range(3):
        log.heard("gcs", Msg(), ("127.0.0.1", 14550))
    log.heard("api", Msg(), ("127.0.0.1", 14540))
    said = [line.split(" s: ", 1)[1] for line in log.lines]
    assert "disarmed (disarmed by command)" in said
    assert said.count("client system 255 component 190 heard on the gcs link from 127.0.0.1:14550") == 1
    assert said[-1] == "client system 255 component 190 heard on the api link from 127.0.0.1:14540"
