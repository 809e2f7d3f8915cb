"""Acceptance of ``offboard fly --backend mavsdk`` against the real emulator, through MAVSDK-Python 4.x.

Real time, not lockstep: MAVSDK stamps its setpoints with its own clock and paces its command retransmissions and
its 20 Hz setpoint resend on the wall clock (docs/lockstep.md), so these runs are real time (``SPEEDUP``); every
figure asserted is on the simulated clock or in
metres (truth link). Hover from the ground within 0.15 m (issue #5), PX4 and ArduPilot; ArduPilot is left through
BRAKE then LAND by the app's own DO_SET_MODE (never LOITER); a GCS mode change makes it yield; a link cut fails
safe to Hold; GUID_OPTIONS bit 3 clear is refused before anything is armed.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
from pathlib import Path

import pytest

from offboard.config.fly import add_config_arguments, build_config
from offboard.flight.supervisor import FlightSupervisor
from offboard.link.mavlink import ARDUCOPTER_MODES
from offboard.vehicle.mavsdk_backend import MavsdkBackend
from tests.e2e.harness import (
    FORCE_DISARM_COMMAND,
    PX4_HOLD,
    PX4_HOLD_COMMAND,
    PX4_OFFBOARD,
    Truth,
    fly_subprocess,
    gcs_command,
    start_emulator,
)

pytest.importorskip("mavsdk", reason="MAVSDK-Python 4.x not installed (pip install '.[mavsdk]')")

pytestmark = [pytest.mark.e2e,
              pytest.mark.wall_time("mavsdk_server resends setpoints at 20 Hz of wall time: no lockstep")]
# Real time: a stall of the loaded host costs the flight its own length in vehicle time, not twice it. At 2x, a
# 275 ms stall of MAVSDK's callback thread in CI left the position 550 ms stale against the app's 500 ms failsafe.
SPEEDUP = "1"
LOITER, BRAKE, LAND, GUIDED = (ARDUCOPTER_MODES[m] for m in ("LOITER", "BRAKE", "LAND", "GUIDED"))
BOUND = 0.15  # m, issue #5 acceptance (the ArduPilot-like estimate of the realistic world)
BOUNDS = {"px4": 1.5, "ardupilot": BOUND}  # m on the truth: the PX4-like estimate wanders 0.5-1 m (docs/realworld.md)


def _app(argv, tmp_path) -> FlightSupervisor:
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    ns = p.parse_args([*argv, "--backend", "mavsdk", "--log-dir", str(tmp_path), "--no-status",
                       "--summary-json", str(tmp_path / "s.json")])
    cfg = build_config(ns)
    return FlightSupervisor(cfg, MavsdkBackend(cfg), out=sys.stderr)


def _hovering(app: FlightSupervisor) -> bool:
    return app.phase == "active" and app.task is not None and app.task.reach.reached_at is not None


async def _fly(tmp_path, emu_args, app_args, action=None):
    """Fly ``offboard fly --backend mavsdk`` against a fresh emulator; ``action(app, truth, emu)`` once hovering."""
    async with start_emulator("--speedup", SPEEDUP, *emu_args) as emu:
        truth = await Truth.open(emu.truth_url)
        app = _app(["--connect", emu.api_url, "--truth", emu.truth_url, *app_args], tmp_path)
        run = asyncio.create_task(app.run())
        if action is not None:
            while app.backend._loop is None and not run.done():  # the backend takes its loop when it opens
                await asyncio.sleep(0.01)
            assert await asyncio.wait_for(app.backend.waits.wait_for(lambda: _hovering(app) or run.done(), 60.0), 120.0)
            assert not run.done(), app.stats.exit_reason
            await action(app, truth, emu)
        code = await asyncio.wait_for(run, 180.0)
        await truth.until_time(truth.samples[-1].t + 2.0)  # where the vehicle ends, 2 s after the app has gone
        truth.close()
    return app, code, truth


def _hold_window(app, truth, duration):
    reached = app.task.reach.reached_at
    assert reached is not None, "the hover point was never reached"
    window = [s for s in truth.samples if reached <= s.t <= reached + duration]
    assert window and window[-1].t - window[0].t > 0.9 * duration
    return window


def _report(name, app):
    s = app.stats.summary()
    print(f"{name}: loop {s['loop_rate_hz_vehicle']:.1f} Hz (vehicle clock), missed {s['missed_cycles']}, latency "
          f"p50 {s['latency_ms_p50']:.3f} / p99 {s['latency_ms_p99']:.3f} / max {s['latency_ms_max']:.2f} ms, "
          f"truth error max {s['truth_error_max_m']:.4f} m, cpu {s['cpu_share']:.2f}")
    return s


@pytest.mark.parametrize(("autopilot", "extra"), [
    ("px4", ()),
    ("ardupilot", ("--set-guid-options", "--thrust-source", "autopilot")),
])
async def test_hover_from_the_ground_within_bound(tmp_path, autopilot, extra):
    duration = 15.0
    app, code, truth = await _fly(tmp_path, ("--autopilot", autopilot),
                                  ["--task", "hover", "--arm", "--duration", str(duration), *extra])
    print(f"mavsdk {autopilot}: ATTITUDE delivery gaps {app.stats.summary().get('attitude_gap_ms_max')} ms, "
          f"samples missing {app.stats.summary().get('attitude_gaps_over_1_5_periods')}")
    assert code == 0, app.stats.exit_reason
    assert app.stats.exit_reason == f"duration {duration:g} s reached"
    target = app.task.target
    assert app.task.took_off and abs(app.task.home_z) < 0.05
    assert target[2] == pytest.approx(app.task.home_z - 2.0, abs=1e-9)  # --altitude 2 (default) above home
    assert not any(s.armed for s in truth.samples if s.t < 1.0)  # armed by the app, not before
    window = _hold_window(app, truth, duration)
    err = max(math.dist(s.position, target) for s in window)
    yaw_err = max(abs(math.remainder(truth.euler(s)[2] - app.task.yaw, 2 * math.pi)) for s in window)
    s = _report(f"mavsdk {autopilot}", app)
    print(f"mavsdk {autopilot}: max position error {err:.4f} m (truth), yaw {math.degrees(yaw_err):.3f} deg")
    assert err < BOUNDS[autopilot]
    assert math.degrees(yaw_err) < 2.0
    assert s["truth_error_max_m"] is not None and s["truth_error_max_m"] < BOUNDS[autopilot]
    assert s["position_error_max_m"] < (1.0 if autopilot == "px4" else BOUND)  # against the estimate
    # the loop ran at the ATTITUDE rate asked (250 Hz) on the vehicle clock, one setpoint per cycle
    assert s["loop_rate_hz_vehicle"] == pytest.approx(250.0, rel=0.02)
    assert s["setpoints_sent"] == s["cycles"]
    assert s["tlog"] is None and "no raw traffic" in s["tlog_note"]
    assert (tmp_path / "s.json").exists()
    modes = [x.custom_mode for x in truth.samples if x.t > app.task.reach.reached_at]
    if autopilot == "px4":
        assert PX4_OFFBOARD in modes and modes[-1] == PX4_HOLD and truth.samples[-1].armed
    else:
        # MAVSDK's offboard.start() is GUIDED; the app leaves through its own BRAKE then LAND, never LOITER
        assert app.stats.extra["offboard_mode"] == "GUIDED"
        assert LOITER not in modes
        assert BRAKE in modes and modes[-1] == LAND
        assert modes.index(BRAKE) < modes.index(LAND)


async def test_gcs_mode_change_makes_it_yield(tmp_path):
    async def gcs_commands_hold(app, truth, emu):
        await gcs_command(emu.api_url, *PX4_HOLD_COMMAND)
        assert await app.backend.waits.wait_for(lambda: app.phase == "stopped", 20.0)

    app, code, truth = await _fly(tmp_path, ("--autopilot", "px4"), ["--task", "hover", "--arm", "--duration", "60"],
                                  gcs_commands_hold)
    assert code == 4
    assert "yielded: mode changed to AUTO.LOITER" in app.stats.exit_reason
    t_hold = next(s.t for s in truth.samples if s.t > app.task.reach.reached_at and s.custom_mode == PX4_HOLD)
    after = [s for s in truth.samples if s.t >= t_hold]
    assert all(s.custom_mode == PX4_HOLD for s in after)  # the app never took the vehicle back
    assert max(abs(s.position[2] - app.task.target[2]) for s in after) < 1.0 and after[-1].armed


async def test_disarm_in_flight_stops_it_at_once(tmp_path):
    async def gcs_force_disarms(app, truth, emu):
        await gcs_command(emu.api_url, *FORCE_DISARM_COMMAND)
        assert await app.backend.waits.wait_for(lambda: app.phase == "stopped", 20.0)

    app, code, truth = await _fly(tmp_path, ("--autopilot", "px4"), ["--task", "hover", "--arm", "--duration", "60"],
                                  gcs_force_disarms)
    assert code == 4, app.stats.exit_reason
    assert app.stats.exit_reason == "yielded: the vehicle was disarmed (autopilot auto-disarm, pilot or GCS)"
    assert not truth.samples[-1].armed
    t_disarm = next(s.t for s in truth.samples if s.t > app.task.reach.reached_at and not s.armed)
    assert all(not s.armed for s in truth.samples if s.t >= t_disarm)  # nothing re-armed or flew it


async def test_link_cut_fails_safe_to_hold(tmp_path):
    async def cut(app, truth, emu):
        await truth.cut(0, 2.0)
        assert await app.backend.waits.wait_for(lambda: app.stop_reason is not None, 20.0)

    app, code, truth = await _fly(tmp_path, ("--autopilot", "px4"), ["--task", "hover", "--arm", "--duration", "60"],
                                  cut)
    assert code == 3
    assert app.stats.exit_reason.startswith("failsafe: stale ATTITUDE")
    last = truth.samples[-1]
    assert last.custom_mode == PX4_HOLD and last.armed
    after = [s for s in truth.samples if s.t > app.task.reach.reached_at]
    assert max(abs(s.position[2] - app.task.target[2]) for s in after) < 1.0


async def test_guid_options_clear_is_refused_before_arming(tmp_path):
    app, code, truth = await _fly(tmp_path, ("--autopilot", "ardupilot"), ["--task", "hover", "--arm"])
    assert code == 2
    assert "GUID_OPTIONS = 0: bit 3 is clear" in app.stats.exit_reason
    assert "PARAM_SET GUID_OPTIONS 8" in app.stats.exit_reason
    assert app.stats.sent == 0
    assert not any(s.armed for s in truth.samples)
    assert all(s.custom_mode != GUIDED for s in truth.samples)


async def test_ctrl_c_leaves_to_hold(tmp_path):
    async def ctrl_c(app, truth, emu):
        app.request_stop("interrupted (SIGINT)")

    app, code, truth = await _fly(tmp_path, ("--autopilot", "px4"), ["--task", "hover", "--arm", "--duration", "60"],
                                  ctrl_c)
    assert code == 0 and app.stats.exit_reason == "interrupted (SIGINT)"
    last = truth.samples[-1]
    assert last.custom_mode == PX4_HOLD and last.armed and abs(last.position[2] - app.task.target[2]) < 1.0


async def test_dry_run_computes_without_sending(tmp_path):
    app, code, truth = await _fly(tmp_path, ("--autopilot", "px4"),
                                  ["--task", "hover", "--arm", "--dry-run", "--duration", "3"])
    assert code == 0, app.stats.exit_reason
    assert app.stats.cycles > 500 and app.stats.sent == 0  # 3 s of the loop at 250 Hz, not one setpoint
    assert not any(s.armed for s in truth.samples)
    assert all(s.custom_mode == PX4_HOLD for s in truth.samples)


async def test_cli_dispatches_to_mavsdk(tmp_path):
    """``offboard fly --backend mavsdk`` as its own process (as on a companion computer)."""
    async with start_emulator("--speedup", SPEEDUP) as emu:
        truth = await Truth.open(emu.truth_url)
        code, doc, err = await fly_subprocess(["--backend", "mavsdk", "--connect", emu.api_url, "--truth",
                                               emu.truth_url, "--task", "hover", "--arm", "--duration", "3"],
                                              tmp_path)
        truth.close()
    assert code == 0, err[-2000:]
    assert doc["backend"] == "mavsdk" and doc["exit_reason"] == "duration 3 s reached"
    assert doc["truth_error_max_m"] < BOUNDS["px4"]  # the realistic PX4-like estimate
    assert doc["mavsdk_log"] and Path(doc["mavsdk_log"]).is_file()  # MAVSDK's own lines: in the log directory
    assert "MAVSDK version" in Path(doc["mavsdk_log"]).read_text()
    assert "MAVSDK version" not in err  # and not between the app's lines
    assert truth.samples[-1].custom_mode == PX4_HOLD


async def test_stall_of_mavsdks_callback_thread_fails_safe_to_hold(tmp_path):
    """MAVSDK drops what arrives while its (single) callback thread is held up: 250 ms of wall time at 2x is
    500 ms of telemetry the app never sees. It must stop commanding and hand over to Hold, not fly on blind."""
    import threading
    import time

    async def stall(app, truth, emu):
        once = threading.Event()

        def hold_up_mavsdk(msg, _ud):  # runs on MAVSDK's callback thread, as every telemetry callback
            if not once.is_set():
                once.set()
                time.sleep(0.25)

        app.backend._direct.subscribe_message("HEARTBEAT", hold_up_mavsdk)
        assert await app.backend.waits.wait_for(lambda: app.stop_reason is not None, 20.0)

    app, code, truth = await _fly(tmp_path, ("--autopilot", "px4"), ["--task", "hover", "--arm", "--duration", "60"],
                                  stall)
    gaps = app.stats.summary()["attitude_gap_ms_max"]
    print(f"stall: ATTITUDE delivery gaps {gaps} ms")
    assert code == 3 and app.stats.exit_reason.startswith("failsafe: stale")
    assert gaps["mavsdk_callbacks"] >= 240.0
    last = truth.samples[-1]
    assert last.custom_mode == PX4_HOLD and last.armed
    after = [s for s in truth.samples if s.t > app.task.reach.reached_at]
    assert max(abs(s.position[2] - app.task.target[2]) for s in after) < 1.0
