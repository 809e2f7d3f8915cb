"""The emulator's ground truth (DEBUG_FLOAT_ARRAY ``TRUTH`` on its truth link), for the run's figures only.

Never used for control: the summary's ``truth_error_*`` compare the task's target with it.
"""

from __future__ import annotations

from typing import Any

from offboard.link.mavlink import MavlinkConnection, open_mavlink
from offboard.physics.rotations import Vec3
from offboard.telemetry.state import truth_position

__all__ = ["TruthListener"]

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4


class TruthListener:
    """Listens to the emulator's truth link; :attr:`position` is the newest true CoG position [m] NED, or None."""

    def __init__(self) -> None:
        self.position: Vec3 | None = None
        self._conn: MavlinkConnection | None = None

    async def open(self, url: str, sysid: int, compid: int) -> None:
        """Open ``url`` and say hello (the truth link is ``udpin`` on the emulator's side)."""
        self._conn = await open_mavlink(url, sysid, compid, self._on_message)
        self._conn.send(self._conn.mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0,
                                                        MAV_STATE_ACTIVE))

    def _on_message(self, msg: Any, peer: Any) -> None:
        p = truth_position(msg)
        if p is not None:
            self.position = p

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
