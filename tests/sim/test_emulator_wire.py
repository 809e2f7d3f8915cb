"""On the wire, end to end: COMMAND_INT (DO_SET_MODE) on both personalities, and a world file's link faults
(config/emulator/lossy_link.toml) measured on the received stream."""

from __future__ import annotations

import pytest

from offboard.config.paths import config_dir
from offboard.link.mavlink import ARDUCOPTER_MODES, PX4_MODES, px4_custom_mode
from tests.e2e.harness import MAV_CMD_DO_SET_MODE, Client, Truth, set_mode_command, start_emulator

pytestmark = pytest.mark.e2e


async def _command_int(c: Client, cmd: int, p1: float, p2: float, p3: float = 0.0, acks: int = 1) -> int:
    """Send COMMAND_INT until acknowledged; wait for ``acks`` ACKs (PX4 sends each twice) so that a late duplicate
    is not taken for the answer to the next command."""
    for _ in range(20):  # resend when no ACK came (UDP)
        seen: list = []

        def pred(m, seen=seen) -> bool:
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                seen.append(m)
            return len(seen) >= acks

        task = c.expect(pred, 1.0)
        c.send(c.mav.command_int_encode(1, 1, 0, cmd, 0, 0, p1, p2, p3, 0.0, 0, 0, 0.0))
        try:
            return int((await task).result)
        except TimeoutError:
            continue
    raise TimeoutError(f"no COMMAND_ACK for COMMAND_INT {cmd}")


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_command_int_do_set_mode(autopilot: str) -> None:
    c = await Client.open("udpin://127.0.0.1:0")
    async with start_emulator("--autopilot", autopilot, "--api", f"udpout://127.0.0.1:{c.conn.link.local_port}",
                              "--gcs", "none", "--truth", "tcpin://127.0.0.1:0", "--speedup", "4") as emu:
        tr = await Truth.open(emu.truth_url)
        try:
            await c.wait("HEARTBEAT")
            await tr.wait(lambda s: s["t"] > 1.2)  # past the boot windows
            if autopilot == "px4":
                assert await _command_int(c, *set_mode_command("AUTO.LAND"), acks=2) == 0
                want = px4_custom_mode("AUTO.LAND")
                # MANUAL without RC: TEMPORARILY_REJECTED; no custom-mode flag: DENIED
                assert await _command_int(c, *set_mode_command("MANUAL"), acks=2) == 1
                assert await _command_int(c, MAV_CMD_DO_SET_MODE, 0, *PX4_MODES["AUTO.LOITER"], acks=2) == 2
            else:
                assert await _command_int(c, *set_mode_command("GUIDED_NOGPS", "ardupilot")) == 0
                want = ARDUCOPTER_MODES["GUIDED_NOGPS"]
                assert await _command_int(c, MAV_CMD_DO_SET_MODE, 1, 99) == 4  # unknown mode: FAILED
            hb = await c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == want)
            assert hb.get_srcSystem() == 1
            assert (await tr.wait(lambda s: True))["custom_mode"] == float(want)
        finally:
            tr.close()
            c.close()


@pytest.mark.wall_time("a free-running emulator's stream at --speedup 2: starved of the CPU beside the lockstep pool "
                       "it falls behind by more than a period and skips messages, which this count would take for "
                       "the link's loss (18.6 % against the world's 5 % once, at --speedup 5 in the pool)")
async def test_lossy_link_world_loses_packets_on_the_api_stream() -> None:
    world = config_dir() / "emulator" / "lossy_link.toml"
    c = await Client.open("udpin://127.0.0.1:0", keep=True)
    async with start_emulator("--world", str(world), "--api", f"udpout://127.0.0.1:{c.conn.link.local_port}",
                              "--gcs", "none", "--rate", "api:ATTITUDE=100", "--speedup", "2", truth=False):
        try:
            await c.wait(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms > 1000)
            t0 = c.sim_time()
            await c.wait(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms / 1e3 > t0 + 8.0)
            stamps = [m.time_boot_ms for m in c.messages if m.get_type() == "ATTITUDE" and m.time_boot_ms > 1000]
        finally:
            c.close()
    assert len(set(stamps)) == len(stamps)  # no duplication configured
    span = (max(stamps) - min(stamps)) / 1000.0
    expected = span * 100.0 + 1
    loss = 1.0 - len(stamps) / expected
    assert 0.02 < loss < 0.10, (len(stamps), expected)  # loss = 0.05 in the world file
    assert stamps != sorted(stamps)  # jitter 10 ms at a 10 ms period: some overtake others
