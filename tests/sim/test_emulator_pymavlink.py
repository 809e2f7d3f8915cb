"""End to end with a raw pymavlink client (our link layer) against ``python -m sim`` on loopback.

Runs faster than real time (--speedup); the client paces its setpoints on the emulator's ATTITUDE stream, so
rates and timings are judged on the simulated clock. Truth comes from the emulator's truth link.
"""

from __future__ import annotations

import itertools
import math

import pytest

from offboard.link.mavlink import ARDUCOPTER_MODES, px4_custom_mode
from tests.e2e.harness import PX4_HOLD_COMMAND, Client, Truth, set_mode_command, speed, start_emulator, tilt_deg

pytestmark = pytest.mark.e2e


class SetpointStream:
    """Sends SET_ATTITUDE_TARGET (body rates, type_mask 128) on every ATTITUDE message, while ``on``."""

    def __init__(self, client: Client, thrust: float = 0.0) -> None:
        self.client = client
        self.thrust = thrust
        self.rates = (0.0, 0.0, 0.0)
        self.on = True
        client.on_message = self._on

    def _on(self, m) -> None:
        if self.on and m.get_type() == "ATTITUDE":
            self.client.send(self.client.mav.set_attitude_target_encode(
                m.time_boot_ms, 1, 1, 128, [1, 0, 0, 0], *self.rates, self.thrust))


def _rate(stamps: list[float]) -> tuple[float, float]:
    """Rate [Hz] of a stream from its messages' own timestamps [s], and the fraction received.

    The period is the median gap (a lost datagram leaves a gap of two periods); the rate is the number of
    periods in the span over the span, so lost datagrams and a loaded host (late delivery) do not change it."""
    ts = sorted(set(stamps))
    gaps = sorted(b - a for a, b in itertools.pairwise(ts))
    period = gaps[len(gaps) // 2]
    span = ts[-1] - ts[0]
    k = round(span / period)
    return k / span, len(ts) / (k + 1)


async def _sim_wait(c: Client, seconds: float) -> float:
    """Wait until the emulator's clock (ATTITUDE time_boot_ms) has advanced by ``seconds``; returns the time."""
    t0 = c.sim_time()
    m = await c.wait(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms / 1000.0 >= t0 + seconds)
    return m.time_boot_ms / 1000.0


async def test_px4_end_to_end() -> None:
    c = await Client.open("udpin://127.0.0.1:0", keep=True)
    port = c.conn.link.local_port
    async with start_emulator("--api", f"udpout://127.0.0.1:{port}", "--gcs", "none", "--truth", "tcpin://127.0.0.1:0",
                              "--speedup", "5") as emu:
        tr = await Truth.open(emu.truth_url)
        try:
            hb = await c.wait("HEARTBEAT")
            assert (hb.autopilot, hb.type, hb.get_srcSystem(), hb.get_srcComponent()) == (12, 2, 1, 1)
            assert hb.custom_mode == px4_custom_mode("AUTO.LOITER") and hb.base_mode & 1
            # identity
            av_task = c.expect("AUTOPILOT_VERSION")
            assert await c.command(512, 148) == 0
            av = await av_task
            assert av.flight_sw_version == (1 << 24) | (15 << 16) | 255
            assert av.capabilities & 16 and av.capabilities & 64 and not av.capabilities & 131072  # bytewise
            # requested rates, judged on the simulated clock
            assert await c.command(511, 30, 4000) == 0  # ATTITUDE 250 Hz
            assert await c.command(511, 331, 20000) == 0  # ODOMETRY 50 Hz
            t1 = await _sim_wait(c, 0.2)
            await _sim_wait(c, 1.2)
            att = [m for m in c.messages if m.get_type() == "ATTITUDE" and t1 <= m.time_boot_ms / 1e3 < t1 + 1.0]
            odo = [m for m in c.messages if m.get_type() == "ODOMETRY" and t1 <= m.time_usec / 1e6 < t1 + 1.0]
            rate, got = _rate([m.time_boot_ms / 1e3 for m in att])
            assert rate == pytest.approx(250, rel=0.02) and got > 0.9
            rate, got = _rate([m.time_usec / 1e6 for m in odo])
            assert rate == pytest.approx(50, rel=0.02) and got > 0.9
            assert odo[-1].frame_id == 1 and len(odo[-1].q) == 4
            assert any(m.get_type() == "LOCAL_POSITION_NED" for m in c.messages)
            c.keep = False
            c.messages.clear()
            # OFFBOARD without a setpoint stream: TEMPORARILY_REJECTED with a STATUSTEXT
            txt_task = c.expect("STATUSTEXT")
            assert await c.command(*set_mode_command("OFFBOARD")) == 1
            txt = await txt_task
            assert "Offboard" in (txt.text if isinstance(txt.text, str) else txt.text.decode())
            # stream, switch, arm, lift
            sp = SetpointStream(c, 0.0)
            await _sim_wait(c, 1.0)
            assert await c.command(*set_mode_command("OFFBOARD")) == 0
            assert await c.command(400, 1) == 0
            hb = await c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & 128)
            assert hb.custom_mode == px4_custom_mode("OFFBOARD")
            sp.thrust = 0.6
            s = await tr.wait(lambda s: s["z"] < -3.0)
            assert s["vz"] < -1.0 and tilt_deg(s) < 2.0
            # what the motors really got: PX4 mix of the commanded collective
            aos = await c.wait("ACTUATOR_OUTPUT_STATUS")
            assert aos.active == 0xF and all(0.5 < u < 0.7 for u in aos.actuator[:4])
            sor = await c.wait("SERVO_OUTPUT_RAW")
            assert all(1500 < pwm < 1700 for pwm in (sor.servo1_raw, sor.servo2_raw, sor.servo3_raw, sor.servo4_raw))
            assert (await c.wait("EXTENDED_SYS_STATE")).landed_state == 2  # in air
            # Hold: stop streaming and switch, as MAVSDK's offboard.stop() does
            sp.on = False
            assert await c.command(*PX4_HOLD_COMMAND) == 0
            engaged = tr.now()
            s = await tr.wait(lambda s: s["t"] > engaged["t"] + 6.0)
            assert abs(s["z"] - engaged["z"]) < 2.5 and speed(s) < 0.3 and s["armed"] == 1.0
            assert s["custom_mode"] == px4_custom_mode("AUTO.LOITER")
            # PARAM_SET changes the offboard-loss timeout; the failsafe is judged on the simulated clock
            pv_task = c.expect(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T")
            c.send(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, 9))
            pv = await pv_task
            assert pv.param_value == pytest.approx(0.5)
            sp.thrust, sp.on = 0.4905, True
            await _sim_wait(c, 1.0)
            assert await c.command(*set_mode_command("OFFBOARD")) == 0
            await _sim_wait(c, 1.0)
            sp.on = False
            s = await tr.wait(lambda s: not math.isnan(s["failsafe_time"]))
            assert s["failsafe_time"] - s["last_setpoint_time"] == pytest.approx(0.5, abs=0.005)
            await c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == px4_custom_mode("AUTO.LOITER"))
            # other protocol bits
            mc = c.expect("MISSION_COUNT")
            c.send(c.mav.mission_request_list_encode(1, 1, 0))
            assert (await mc).count == 0
            ts_task = c.expect(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789)
            c.send(c.mav.timesync_encode(0, 123456789))
            assert (await ts_task).tc1 > 0
            c.keep, c.messages = True, []
            last = c.expect(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == m.param_count - 1)
            c.send(c.mav.param_request_list_encode(1, 1))
            n = (await last).param_count
            idx = sorted(m.param_index for m in c.messages if m.get_type() == "PARAM_VALUE")
            assert n >= 10 and idx == list(range(n))
        finally:
            tr.close()
            c.close()


async def test_ardupilot_end_to_end() -> None:
    c = await Client.open("udpin://127.0.0.1:0", keep=True)
    port = c.conn.link.local_port
    async with start_emulator("--autopilot", "ardupilot", "--api", f"udpout://127.0.0.1:{port}", "--gcs", "none",
                              "--truth", "tcpin://127.0.0.1:0", "--speedup", "5", "--boot", "mode_ignore=1.5") as emu:
        tr = await Truth.open(emu.truth_url)
        try:
            hb = await c.wait("HEARTBEAT")
            assert (hb.autopilot, hb.type, hb.custom_mode) == (3, 2, ARDUCOPTER_MODES["STABILIZE"])
            # a mode change in the first window is acknowledged but not applied
            assert await c.command(*set_mode_command("GUIDED_NOGPS", "ardupilot")) == 0
            await tr.wait(lambda s: s["t"] > 1.4)
            types = {m.get_type() for m in c.messages if m.get_srcComponent() == 1}
            assert types <= {"HEARTBEAT", "COMMAND_ACK", "STATUSTEXT"}  # the autopilot streams nothing until asked
            ft = [m for m in c.messages if m.get_type() == "DEBUG_FLOAT_ARRAY"]
            assert ft and all(m.get_srcComponent() == 158 and m.name == "FT_SENSOR" for m in ft)  # the tool's sensor
            assert tr.now()["custom_mode"] == ARDUCOPTER_MODES["STABILIZE"]
            # ask: SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM; no ODOMETRY on ArduPilot
            assert await c.command(511, 331, 20000) == 3
            c.send(c.mav.request_data_stream_encode(1, 1, 10, 50, 1))  # EXTRA1 -> ATTITUDE 50 Hz
            assert await c.command(511, 32, 100000) == 0  # LOCAL_POSITION_NED 10 Hz
            await c.wait("ATTITUDE")
            await c.wait("LOCAL_POSITION_NED")
            t1 = await _sim_wait(c, 0.1)
            await _sim_wait(c, 1.1)
            att = [m for m in c.messages if m.get_type() == "ATTITUDE" and t1 <= m.time_boot_ms / 1e3 < t1 + 1.0]
            rate, got = _rate([m.time_boot_ms / 1e3 for m in att])
            assert rate == pytest.approx(50, rel=0.02) and got > 0.9
            assert not any(m.get_type() == "ODOMETRY" for m in c.messages)
            c.keep = False
            # GUIDED_NOGPS now applies; arm; climb-rate thrust 0.7 -> 1 m/s
            assert await c.command(*set_mode_command("GUIDED_NOGPS", "ardupilot")) == 0
            await c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == ARDUCOPTER_MODES["GUIDED_NOGPS"])
            assert await c.command(400, 1) == 0
            sp = SetpointStream(c, 0.7)
            s0 = await tr.wait(lambda s: s["z"] < -1.0)
            s = await tr.wait(lambda s: s["t"] > s0["t"] + 2.0)
            assert -s["vz"] == pytest.approx(1.0, abs=0.15)
            # BRAKE holds
            sp.on = False
            assert await c.command(*set_mode_command("BRAKE", "ardupilot")) == 0
            await c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == ARDUCOPTER_MODES["BRAKE"])
            t_brake = tr.now()["t"]
            s1 = await tr.wait(lambda s: s["t"] > t_brake + 2.0)
            s2 = await tr.wait(lambda s: s["t"] > s1["t"] + 3.0)
            assert abs(s2["z"] - s1["z"]) < 0.2 and speed(s2) < 0.2 and s2["custom_mode"] == ARDUCOPTER_MODES["BRAKE"]
            # GUID_TIMEOUT: stale setpoint -> level, hold altitude, stay in the mode
            assert await c.command(*set_mode_command("GUIDED_NOGPS", "ardupilot")) == 0
            sp.thrust, sp.on = 0.5, True
            await _sim_wait(c, 1.0)
            sp.on = False
            s = await tr.wait(lambda s: not math.isnan(s["failsafe_time"]))
            assert s["failsafe_time"] - s["last_setpoint_time"] == pytest.approx(3.0, abs=0.005)
            s = await tr.wait(lambda s: s["t"] > s["failsafe_time"] + 2.0)
            assert s["custom_mode"] == ARDUCOPTER_MODES["GUIDED_NOGPS"] and tilt_deg(s) < 2.0 and abs(s["vz"]) < 0.2
        finally:
            tr.close()
            c.close()
