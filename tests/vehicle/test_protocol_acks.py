"""COMMAND_ACK matching in offboard/vehicle.py: PX4's duplicated ACK never answers the next command."""

from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import common as mavlink

from offboard.link.mavlink import open_mavlink
from offboard.telemetry.state import VehicleClock
from offboard.vehicle.protocol import VehicleLink


def _from_autopilot(msg):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.parse_char(msg.pack(mav))


async def _two_commands(autopilot: int) -> tuple[int | None, int | None]:
    conn = await open_mavlink("udpin://127.0.0.1:0", 1, 191, lambda m, p: None)
    try:
        link = VehicleLink(conn, VehicleClock(), target_system=1)
        link.handle(_from_autopilot(mavlink.MAVLink_heartbeat_message(2, autopilot, 0, 0, 3, 3)))
        first = asyncio.ensure_future(link.command(511, (30, 4000), timeout=0.3, retries=1))
        await asyncio.sleep(0)  # let it send
        ack = mavlink.MAVLink_command_ack_message(511, 0, 0, 0, 1, 191)
        link.handle(_from_autopilot(ack))
        r1 = await first
        second = asyncio.ensure_future(link.command(511, (331, 20000), timeout=0.3, retries=1))
        await asyncio.sleep(0)
        link.handle(_from_autopilot(ack))  # PX4's late copy of the first ACK (ACCEPTED)
        link.handle(_from_autopilot(mavlink.MAVLink_command_ack_message(511, 3, 0, 0, 1, 191)))  # the real answer
        r2 = await second
        return r1, r2
    finally:
        conn.close()


async def test_px4_duplicate_ack_is_not_the_next_answer():
    assert await _two_commands(12) == (0, 3)


async def test_ardupilot_acks_are_taken_as_they_come():
    # ArduPilot sends one ACK per command: the second ACCEPTED is the answer to the second command.
    assert await _two_commands(3) == (0, 0)
