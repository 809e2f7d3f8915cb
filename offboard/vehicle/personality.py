"""Who the autopilot is (PX4 or ArduPilot) from its heartbeat: modes, exit modes, parameters."""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from offboard.link.mavlink import ARDUCOPTER_MODES, px4_custom_mode, px4_mode_name

__all__ = ["Heartbeat", "Personality", "VehicleError", "personality_from_heartbeat"]

MAV_AUTOPILOT_PX4 = mavlink.MAV_AUTOPILOT_PX4
MAV_AUTOPILOT_ARDUPILOTMEGA = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
MAV_PARAM_TYPE_INT32 = mavlink.MAV_PARAM_TYPE_INT32
MAV_PARAM_TYPE_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


class VehicleError(RuntimeError):
    """The vehicle refused or did not confirm something the app needs; the message says what and why."""


@dataclass(frozen=True)
class Heartbeat:
    """An autopilot HEARTBEAT: ids, autopilot kind, modes and armed flag."""

    sysid: int
    compid: int
    autopilot: int
    type: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True)
class Personality:
    """What differs between PX4 and ArduPilot for this app.

    Attributes
    ----------
    name : str
        "px4" or "ardupilot".
    offboard_mode : int
        HEARTBEAT custom_mode of the mode the app flies in (PX4 OFFBOARD, ArduPilot GUIDED_NOGPS).
    hover_param : str
        Autopilot parameter with the hover collective (MPC_THR_HOVER / MOT_THST_HOVER).
    """

    name: str
    offboard_mode: int
    hover_param: str

    def mode_name(self, custom_mode: int) -> str:
        """Human name of a custom_mode."""
        if self.name == "px4":
            return px4_mode_name(custom_mode)
        for k, v in ARDUCOPTER_MODES.items():
            if v == custom_mode:
                return k
        return f"MODE{custom_mode}"

    def mode_value(self, name: str) -> int:
        """custom_mode of a mode name (PX4 "AUTO.LOITER", ArduPilot "BRAKE" …); KeyError if unknown."""
        return px4_custom_mode(name) if self.name == "px4" else ARDUCOPTER_MODES[name]

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        """DO_SET_MODE (p1, p2, p3) for a custom_mode."""
        if self.name == "px4":
            return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float((custom_mode >> 16) & 0xFF),
                    float((custom_mode >> 24) & 0xFF))
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode), 0.0)

    def exit_modes(self, exit_mode: str) -> list[str]:
        """The modes to pass through when leaving, in order (never ArduPilot LOITER: it follows a low stick)."""
        if self.name == "px4":
            return {"auto": ["AUTO.LOITER"], "hold": ["AUTO.LOITER"], "brake": ["AUTO.LOITER"],
                    "brake-land": ["AUTO.LOITER", "AUTO.LAND"], "land": ["AUTO.LAND"]}[exit_mode]
        return {"auto": ["BRAKE", "LAND"], "hold": ["BRAKE"], "brake": ["BRAKE"],
                "brake-land": ["BRAKE", "LAND"], "land": ["LAND"]}[exit_mode]


PX4 = Personality("px4", px4_custom_mode("OFFBOARD"), "MPC_THR_HOVER")
ARDUPILOT = Personality("ardupilot", ARDUCOPTER_MODES["GUIDED_NOGPS"], "MOT_THST_HOVER")


def personality_from_heartbeat(autopilot: int, forced: str = "auto") -> Personality:
    """PX4 or ArduPilot from HEARTBEAT.autopilot (or ``forced``); :class:`VehicleError` for anything else."""
    if forced == "px4":
        return PX4
    if forced == "ardupilot":
        return ARDUPILOT
    if autopilot == MAV_AUTOPILOT_PX4:
        return PX4
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUPILOT
    raise VehicleError(f"autopilot type {autopilot} in the heartbeat is neither PX4 (12) nor ArduPilot (3); "
                       "use --autopilot px4|ardupilot to force one")
