"""Acceptance: Ctrl-C, a pilot mode change, a 2 s link cut, stale telemetry, NaN telemetry and an invalid
configuration each end in a safe state with a message (emulator on loopback)."""

from __future__ import annotations

import asyncio
import math
import signal
import socket
import sys

import pytest

from offboard.flight.supervisor import Phase
from tests.e2e.harness import (
    FORCE_DISARM_COMMAND,
    PX4_HOLD,
    PX4_HOLD_COMMAND,
    ROOT,
    Truth,
    app_for,
    gcs_command,
    lockstep_app_args,
    start_vehicle,
)

pytestmark = pytest.mark.e2e


async def _until(app, predicate, timeout=60.0):
    """Wait (woken by every MAVLink message the app receives) until ``predicate()``; fail after ``timeout`` s."""
    async def linked() -> None:
        while app.backend.link is None:
            await asyncio.sleep(0.01)  # the app opens its link on its first await

    await asyncio.wait_for(linked(), 10.0)
    ok = await asyncio.wait_for(app.backend.link.wait_for(predicate, timeout), 2 * timeout)
    assert ok, "condition not reached"


def _hovering(app):
    return app.phase == Phase.ACTIVE and app.task is not None and app.task.reach.reached_at is not None


async def _fly_and(tmp_path, action, *emu_args, realtime: str | None = None):
    """Take off and hover, run ``action(app, truth, emu)`` once hovering, let the app end; return the run."""
    # in real time at 1x: the app's 250 Hz cycle then has the real world's 4 ms of wall time, which it keeps beside
    # the lockstep pool and two busy loops (at 3x it once fell behind there and tilted past its limit taking off)
    async with start_vehicle(*(emu_args if not realtime else ("--speedup", "1", *emu_args)), realtime=realtime) as emu:
        truth = await Truth.open(emu.truth_url)
        app = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "60"], tmp_path)
        run = asyncio.create_task(app.run())
        await _until(app, lambda: _hovering(app))
        t_action = app.backend.link.now()
        await action(app, truth, emu)
        code = await asyncio.wait_for(run, 120.0)
        # let the truth show where the vehicle ends (2 s of simulated time after the app has gone)
        await truth.until_time(truth.samples[-1].t + 2.0)
        truth.close()
    return app, code, truth, t_action


def _assert_held_safely(truth, t_from, z_hover):
    after = [s for s in truth.samples if s.t >= t_from]
    assert after[-1].custom_mode == PX4_HOLD, f"vehicle ends in mode {after[-1].custom_mode:#x}, not Hold"
    assert after[-1].armed
    zs = [s.position[2] for s in after]
    assert max(abs(z - z_hover) for z in zs) < 1.0, "the vehicle did not stay near its hover altitude"


def _setpoints_after_stop(app):
    """SET_ATTITUDE_TARGET setpoints in the app's .tlog after it stopped sending (wall-clock stamps); the
    ``--lockstep`` no-op answers (every field ignored: no setpoint) do not count."""
    from pymavlink import mavutil

    from offboard.vehicle.mavlink_backend import NOOP_TYPE_MASK

    t_stop = app.stats.extra["stopped_sending_wall"]
    mlog = mavutil.mavlink_connection(str(app.backend.tlog.path))
    n = 0
    while (m := mlog.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        n += m._timestamp > t_stop and m.type_mask != NOOP_TYPE_MASK
    return n


async def test_pilot_mode_change_makes_the_app_yield(tmp_path):
    async def gcs_switches_to_hold(app, truth, emu):
        # A ground station on the same link commands Hold (PX4 AUTO.LOITER).
        await gcs_command(emu.api_url, *PX4_HOLD_COMMAND)
        await _until(app, lambda: app.phase == Phase.STOPPED, 20.0)

    app, code, truth, t_action = await _fly_and(tmp_path, gcs_switches_to_hold)
    assert code == 4
    assert "yielded: mode changed to AUTO.LOITER" in app.stats.exit_reason
    assert any("yielding at once" in m for m in app.stats.messages)
    # no setpoint left the app after it saw the new mode
    assert _setpoints_after_stop(app) == 0
    _assert_held_safely(truth, t_action, app.task.target[2])


async def test_disarm_in_flight_makes_the_app_stop_at_once(tmp_path):
    async def gcs_force_disarms(app, truth, emu):
        # A ground station force-disarms the hovering vehicle (MAV_CMD_COMPONENT_ARM_DISARM, param2 21196).
        await gcs_command(emu.api_url, *FORCE_DISARM_COMMAND)
        await _until(app, lambda: app.phase == Phase.STOPPED, 20.0)

    app, code, truth, _ = await _fly_and(tmp_path, gcs_force_disarms)
    assert code == 4, app.stats.exit_reason
    assert app.stats.exit_reason == "yielded: the vehicle was disarmed (autopilot auto-disarm, pilot or GCS)"
    assert any("was disarmed" in m for m in app.stats.messages)
    assert _setpoints_after_stop(app) == 0  # nothing more sent to the disarmed vehicle ...
    assert not any(m.startswith("vehicle in") for m in app.stats.messages)  # ... not even a mode command
    assert not truth.samples[-1].armed


@pytest.mark.wall_time("the silence of a cut link is in wall time")
async def test_link_cut_for_2_s_fails_safe_to_hold(tmp_path):
    async def cut(app, truth, emu):
        await truth.cut(0, 2.0)
        await _until(app, lambda: app.stop_reason is not None, 20.0)

    # real time: a cut link is silence in wall time (in lockstep the emulator free-runs through a cut at its
    # free-run speed, so how long the app hears nothing would depend on that speed, not on the cut)
    app, code, truth, t_action = await _fly_and(tmp_path, cut, realtime="the silence of a cut link is in wall time")
    assert code == 3
    assert app.stats.exit_reason.startswith("failsafe: stale ATTITUDE")
    _assert_held_safely(truth, t_action, app.task.target[2])


async def test_stale_position_fails_safe(tmp_path):
    async def stop_position_stream(app, truth, emu):
        # the vehicle stops streaming LOCAL_POSITION_NED (interval -1 disables a stream)
        app.backend.link.send(app.backend.conn.mav.command_long_encode(1, 1, 511, 0, 32, -1, 0, 0, 0, 0, 0))
        await _until(app, lambda: app.stop_reason is not None, 20.0)

    app, code, truth, t_action = await _fly_and(tmp_path, stop_position_stream)
    assert code == 3
    assert app.stats.exit_reason.startswith("failsafe: stale LOCAL_POSITION_NED")
    assert "limit 60 ms" in app.stats.exit_reason  # max(50 ms, 3 x 1/50 Hz)
    _assert_held_safely(truth, t_action, app.task.target[2])


async def test_nan_telemetry_fails_safe(tmp_path):
    async def inject_nan_attitude(app, truth, emu):
        # a corrupted-but-valid-CRC ATTITUDE from the vehicle's ids, through the app's real receive path
        from pymavlink.dialects.v20 import common

        forger = common.MAVLink(None, srcSystem=1, srcComponent=1)
        msg = forger.attitude_encode(int(app.state.attitude.t * 1e3) + 1, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
        # from the bound vehicle's address: the app trusts no other peer (offboard/vehicle/binding.py)
        app.backend.conn.feed(bytes(msg.pack(forger)), app.backend.binding.bound.peer)
        await _until(app, lambda: app.stop_reason is not None, 20.0)

    app, code, truth, t_action = await _fly_and(tmp_path, inject_nan_attitude)
    assert code == 3
    assert "non-finite ATTITUDE" in app.stats.exit_reason
    _assert_held_safely(truth, t_action, app.task.target[2])


async def test_ctrl_c_leaves_cleanly_to_hold(tmp_path):
    async with start_vehicle() as emu:
        truth = await Truth.open(emu.truth_url)
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "offboard.cli", "fly", *lockstep_app_args(["--connect", emu.api_url]), "--task",
            "hover", "--arm", "--no-status", "--log-dir", str(tmp_path), cwd=str(ROOT), stderr=asyncio.subprocess.PIPE)
        assert proc.stderr is not None
        lines = []
        while True:  # wait for the app to say it is flying, then for the truth to show it in the air
            line = (await asyncio.wait_for(proc.stderr.readline(), 60.0)).decode()
            assert line, "".join(lines)
            lines.append(line)
            if "flying task hover" in line:
                break
        async def airborne() -> None:
            while not truth.samples or truth.samples[-1].position[2] > -1.5:
                await asyncio.sleep(0.02)

        await asyncio.wait_for(airborne(), 60.0)
        proc.send_signal(signal.SIGINT)
        rest = (await asyncio.wait_for(proc.stderr.read(), 60.0)).decode()
        code = await proc.wait()
        await truth.until_time(truth.samples[-1].t + 2.0)
        truth.close()
    assert code == 0, rest
    assert "exit: interrupted (SIGINT)" in rest
    assert "vehicle in AUTO.LOITER" in rest
    last = truth.samples[-1]
    assert last.custom_mode == PX4_HOLD and last.armed and last.position[2] < -1.0


async def test_invalid_configuration_sends_nothing(tmp_path):
    """An invalid desired body is refused before the link is even opened: not one byte reaches the vehicle."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    port = sink.getsockname()[1]
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "offboard.cli", "fly", "--connect", f"udpout://127.0.0.1:{port}", "--arm",
        "--desired-inertia", "9,9,9", "--log-dir", str(tmp_path), cwd=str(ROOT), stderr=asyncio.subprocess.PIPE)
    _, err = await asyncio.wait_for(proc.communicate(), 60.0)
    assert proc.returncode == 2
    msg = err.decode()
    assert "invalid configuration, nothing was sent" in msg
    assert "K_R_bar - k_d N must be positive definite" in msg
    with pytest.raises(BlockingIOError):
        sink.recv(4096)
    sink.close()
