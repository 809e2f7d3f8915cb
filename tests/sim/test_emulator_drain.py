"""The emulator reads every datagram waiting on a UDP link before it steps (``Links.drain``), and its
scheduler period (``--tick``), which bounds how long a message waits, is an option.

asyncio's datagram transport reads one datagram per event-loop iteration; an emulator catching up after a stall
would otherwise apply ever older setpoints of a client that sends one per control cycle.
"""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sim.emulator.config import EmulatorConfig
from sim.emulator.emulator import Emulator
from sim.emulator.world import World


async def test_every_waiting_setpoint_is_read_before_the_next_step():
    emu = Emulator(EmulatorConfig(autopilot="px4", px4_version="1.13", api="udpin://127.0.0.1:0", gcs=None,
                                  ideal=True),
                   world=World())
    info = await emu.start()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)
        for k in range(1, 41):  # 40 setpoints sent back to back, as a client would during an emulator stall
            msg = mav.set_actuator_control_target_encode(k * 1000, 0, 1, 1, [0, 0, 0, k / 100, 0, 0, 0, 0])
            client.sendto(msg.pack(mav), ("127.0.0.1", info["api_local_port"]))
        emu.mavlink.drain()  # no event-loop iteration in between: asyncio alone would have read none of them
        assert emu.ap.setpoint is not None
        assert emu.ap.setpoint.controls[3] == pytest.approx(0.40, abs=1e-6)  # the newest one is in force
        assert emu.ap.counters.setpoints_accepted == 40
        emu.mavlink.drain()  # nothing left: a no-op
        assert emu.ap.counters.setpoints_accepted == 40
    finally:
        client.close()
        emu.close()


def test_tick_option_sets_the_scheduler_period_and_is_validated():
    from sim.emulator.cli import config_from_args

    assert config_from_args([]).tick_s == 0.004  # the default is unchanged
    assert config_from_args(["--tick", "0.001"]).tick_s == 0.001
    for bad in ("0", "0.1", "nan"):
        with pytest.raises(ValueError, match="--tick"):
            config_from_args(["--tick", bad])
