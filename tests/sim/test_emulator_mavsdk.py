"""MAVSDK 4.x (the native ctypes binding) flies the emulator as it flies PX4 and ArduPilot SITL.

MAVSDK paces its setpoints (20 Hz) and heartbeats on the wall clock, so these runs use a small speedup (2x);
every assertion on time is on the simulated clock (truth link or message timestamps).
"""

from __future__ import annotations

import asyncio
import math

import pytest

from offboard.link.mavlink import ARDUCOPTER_MODES, px4_custom_mode
from tests.e2e.harness import Truth, speed, start_emulator

mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python 4.x not installed (pip install '.[mavsdk]')")
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard.offboard import AttitudeRate, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry.telemetry import FlightMode, TelemetryAsync  # noqa: E402

pytestmark = [pytest.mark.e2e, pytest.mark.wall_time("MAVSDK's native client runs in wall time")]
SPEEDUP = "2"


async def _rate(gen, n: int, stamp) -> float:
    """Rate [Hz] of ``n`` items of an async generator, from their simulated timestamps [s]."""
    ts = []
    async for item in gen:
        ts.append(stamp(item))
        if len(ts) == n:
            break
    return (n - 1) / (ts[-1] - ts[0])


async def _first(gen, pred=lambda x: True, timeout: float = 30.0):
    async def scan():
        async for item in gen:
            if pred(item):
                return item
        return None
    return await asyncio.wait_for(scan(), timeout)


async def _fly(autopilot: str, thrust: float) -> None:
    # the emulator binds port 0 (no free-port race) and reports it; MAVSDK connects to it
    async with start_emulator("--autopilot", autopilot, "--api", "udpin://127.0.0.1:0", "--gcs", "none",
                              "--truth", "tcpin://127.0.0.1:0", "--speedup", SPEEDUP) as emu:
        port = emu.ready["api_local_port"]
        tr = await Truth.open(emu.truth_url)
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        try:
            async with Mavsdk(cfg) as m:
                await m.add_any_connection(f"udpout://127.0.0.1:{port}")
                system = await m.first_autopilot(20.0)
                assert system is not None
                expected = Autopilot.PX4 if autopilot == "px4" else Autopilot.ARDUPILOT
                assert await system.autopilot_type() == expected
                tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
                # requested rates, measured on the emulator's timestamps
                await tel.set_rate_attitude_euler(40.0)
                hz = await _rate(tel.subscribe_attitude_euler(), 30, lambda a: a.timestamp_us * 1e-6)
                assert hz == pytest.approx(40.0, rel=0.1)
                await tel.set_rate_position(10.0)
                pos = await _first(tel.subscribe_position())
                assert abs(pos.relative_altitude_m) < 0.1 and not math.isnan(pos.latitude_deg)
                if autopilot == "px4":
                    await tel.set_rate_odometry(25.0)
                    hz = await _rate(tel.subscribe_odometry(), 20, lambda o: o.time_usec * 1e-6)
                    assert hz == pytest.approx(25.0, rel=0.1)
                    await _first(tel.subscribe_health(), lambda h: h.is_armable)
                else:
                    with pytest.raises(Exception, match="UNSUPPORTED"):
                        await tel.set_rate_odometry(25.0)
                    await tr.wait(lambda s: s["t"] > 1.2)  # ArduPilot's pre-arm checks (short boot)
                await act.arm()
                assert await _first(tel.subscribe_armed(), bool)
                # offboard.set_attitude_rate + start lifts the vehicle
                await off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, thrust))
                if autopilot == "px4":  # PX4 takes setpoints in any mode (the offboard signal); ArduPilot ignores them
                    await tr.wait(lambda s: not math.isnan(s["last_setpoint_time"]))
                t_sp = tr.now()["t"]
                await tr.wait(lambda s: s["t"] > t_sp + 1.0)  # stream >= 1 s before switching (PX4's rule)
                await off.start()
                s = await tr.wait(lambda s: s["z"] < -2.0, timeout=40)
                assert s["vz"] < -0.5
                # offboard.stop() holds (PX4: Hold; ArduPilot: BRAKE with MAVSDK 4.1)
                await off.stop()
                hold_mode = px4_custom_mode("AUTO.LOITER") if autopilot == "px4" else ARDUCOPTER_MODES["BRAKE"]
                s0 = await tr.wait(lambda s: s["custom_mode"] == hold_mode)
                s1 = await tr.wait(lambda s: s["t"] > s0["t"] + 5.0)
                s2 = await tr.wait(lambda s: s["t"] > s1["t"] + 1.0)
                assert abs(s2["z"] - s1["z"]) < 0.3 and speed(s2) < 0.3 and s2["z"] < -1.5 and s2["armed"] == 1.0
                fm = await _first(tel.subscribe_flight_mode())
                assert fm == FlightMode.HOLD
                # stopping the setpoint stream triggers the failsafe on time (simulated clock): cut the API link
                await off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.5 if autopilot == "ardupilot" else 0.49))
                await tr.wait(lambda s: s["t"] > s2["t"] + 1.0)
                await off.start()
                offboard_mode = px4_custom_mode("OFFBOARD") if autopilot == "px4" else ARDUCOPTER_MODES["GUIDED"]
                s3 = await tr.wait(lambda s: s["custom_mode"] == offboard_mode)
                await tr.wait(lambda s: s["last_setpoint_time"] > s3["t"])  # setpoints flowing in the mode
                timeout = 1.0 if autopilot == "px4" else 3.0
                assert await tr.cut(0, timeout + 1.5) == 0
                s = await tr.wait(lambda s: not math.isnan(s["failsafe_time"]), timeout=40)
                assert s["failsafe_time"] - s["last_setpoint_time"] == pytest.approx(timeout, abs=0.01)
                if autopilot == "px4":
                    await tr.wait(lambda s: s["custom_mode"] == px4_custom_mode("AUTO.LOITER"))
                else:
                    # GUID_TIMEOUT keeps GUIDED, levels and holds altitude
                    assert s["custom_mode"] == ARDUCOPTER_MODES["GUIDED"]
        finally:
            tr.close()


async def test_mavsdk_flies_px4() -> None:
    await _fly("px4", 0.7)


async def test_mavsdk_flies_ardupilot() -> None:
    await _fly("ardupilot", 0.8)
