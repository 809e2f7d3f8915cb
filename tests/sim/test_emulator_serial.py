"""The emulator on a serial link (a pseudo-terminal stands in for the cable): heartbeat out, command in, ACK back."""

from __future__ import annotations

import asyncio
import os
import tty

import pytest

from offboard.link.mavlink import MavlinkCodec
from tests.e2e.harness import start_emulator

pytestmark = pytest.mark.e2e


async def test_emulator_over_serial() -> None:
    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    codec = MavlinkCodec(245, 190)
    got: list = []
    ev = asyncio.Event()
    loop = asyncio.get_running_loop()

    def readable() -> None:
        try:
            data = os.read(master, 4096)
        except OSError:
            return
        got.extend(codec.decode(data, "serial", datagram=False))
        ev.set()

    async def wait_for(pred) -> object:
        while True:
            for m in got:
                if pred(m):
                    return m
            ev.clear()
            await asyncio.wait_for(ev.wait(), 30)

    loop.add_reader(master, readable)
    try:
        async with start_emulator("--api", f"serial://{path}:115200", "--gcs", "none", "--speedup", "4",
                                  truth=False) as emu:
            assert emu.ready["api"] == f"serial://{path}:115200"
            hb = await wait_for(lambda m: m.get_type() == "HEARTBEAT")
            assert hb.autopilot == 12 and hb.get_srcSystem() == 1
            os.write(master, codec.encode(codec.mav.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)))
            ack = await wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 512)
            assert ack.result == 0
            await wait_for(lambda m: m.get_type() == "AUTOPILOT_VERSION")
            assert codec.stats.bad_crc == 0
    finally:
        loop.remove_reader(master)
        os.close(master)
        os.close(slave)
