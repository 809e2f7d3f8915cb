"""PX4 1.13 SET_ACTUATOR_CONTROL_TARGET: at the rotor model's exact hover thrust (no noise) the vehicle hovers
open loop: tilt < 1 deg and speed < 0.2 m/s for 5 s. PX4 1.15 drops the message (it cannot enter OFFBOARD)."""

from __future__ import annotations

import pytest

from offboard.config.airframe import load_airframe
from offboard.link.mavlink import px4_custom_mode
from sim.rotors import QuadRotors
from tests.e2e.harness import Client, Truth, set_mode_command, speed, start_emulator, tilt_deg

pytestmark = pytest.mark.e2e


def exact_hover() -> float:
    af = load_airframe("config/vehicles/quad_x.toml")
    cmds = QuadRotors.from_airframe(af).hover_commands(af.mass, af.gravity)
    assert max(cmds) - min(cmds) < 1e-12  # symmetric quad: one collective
    return cmds[0]


class ActuatorStream:
    def __init__(self, c: Client, thrust: float) -> None:
        self.c, self.thrust, self.on = c, thrust, True
        c.on_message = self._on

    def _on(self, m) -> None:
        if self.on and m.get_type() == "ATTITUDE":
            self.c.send(self.c.mav.set_actuator_control_target_encode(
                m.time_boot_ms * 1000, 0, 1, 1, [0.0, 0.0, 0.0, self.thrust, 0.0, 0.0, 0.0, 0.0]))


@pytest.mark.parametrize("version", ["1.13", "1.15"])
async def test_actuator_control_hover(version: str) -> None:
    c = await Client.open("udpin://127.0.0.1:0")
    async with start_emulator("--ideal", "--px4-version", version, "--api", f"udpout://127.0.0.1:{c.conn.link.local_port}",
                              "--gcs", "none", "--truth", "tcpin://127.0.0.1:0", "--speedup", "5") as emu:
        tr = await Truth.open(emu.truth_url)
        try:
            await c.wait("HEARTBEAT")
            av = c.expect("AUTOPILOT_VERSION")
            assert await c.command(512, 148) == 0
            assert ((await av).flight_sw_version >> 16) & 0xFF == int(version.split(".")[1])
            await tr.wait(lambda s: s["t"] > 0.6)
            assert await c.command(22, 0, 0, 0, 0, 0, 0, float("nan")) == 0  # AUTO.TAKEOFF to MIS_TAKEOFF_ALT
            assert await c.command(400, 1) == 0
            s = await tr.wait(lambda s: s["custom_mode"] == px4_custom_mode("AUTO.LOITER") and s["z"] < -2.0)
            s = await tr.wait(lambda t: t["t"] > s["t"] + 3.0)  # settled in Hold
            ActuatorStream(c, exact_hover())
            await tr.wait(lambda t: t["t"] > s["t"] + 1.0)
            result = await c.command(*set_mode_command("OFFBOARD"))
            if version == "1.15":
                assert result == 1  # no offboard signal: the message is dropped
                return
            assert result == 0
            s0 = await tr.wait(lambda s: s["custom_mode"] == px4_custom_mode("OFFBOARD"))
            worst_tilt = worst_speed = 0.0
            while True:
                s = await tr.wait(lambda t: True)
                worst_tilt, worst_speed = max(worst_tilt, tilt_deg(s)), max(worst_speed, speed(s))
                if s["t"] > s0["t"] + 5.0:
                    break
            assert s["custom_mode"] == px4_custom_mode("OFFBOARD") and s["armed"] == 1.0
            assert worst_tilt < 1.0 and worst_speed < 0.2
        finally:
            tr.close()
            c.close()
