"""What the emulated vehicle does, on the emulator's terminal: one line each, stamped with simulated time.

    emulator: t=0.000 s: client system 1 component 191 heard on the api link from 127.0.0.1:41236
    emulator: t=3.204 s: mode AUTO.LOITER -> OFFBOARD
    emulator: t=3.208 s: armed
    emulator: t=3.400 s: took off
    emulator: t=15.880 s: failsafe: Failsafe activated: offboard control lost
    emulator: t=15.880 s: mode OFFBOARD -> AUTO.LOITER

:class:`EventLog` is fed by the MAVLink side: :meth:`EventLog.heard` with every message received (a new
(link, peer, system, component) is a client seen), :meth:`EventLog.poll` after each step's streams, which compares
the autopilot's armed state, mode, landed state and failsafe count with the last ones seen (reading the
STATUSTEXTs it has queued, not taking them). Lines go to stderr, as the emulator's other messages; stdout keeps
only the ``EMULATOR READY`` line.
"""

from __future__ import annotations

import sys
from typing import IO, Any

from offboard.link.transport import Peer
from sim.emulator.core import Vehicle

__all__ = ["EventLog"]


class EventLog:
    """The vehicle's events as terminal lines (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        Its autopilot (``vehicle.ap``) is watched and its clock ``vehicle.t`` [s] stamps each line.
    out : text stream
        Where the lines go (stderr by default).
    """

    def __init__(self, vehicle: Vehicle, out: IO[str] | None = None) -> None:
        self.vehicle = vehicle
        self.out = out
        self.lines: list[str] = []  # every line said, for tests and the end of a run
        self._clients: set[tuple[str, Any, int, int]] = set()
        ap = vehicle.ap
        self._armed, self._mode, self._landed, self._failsafes = ap.armed, ap.mode, ap.landed, ap.counters.failsafes

    def say(self, text: str) -> None:
        """One line, ``emulator: t=T s: TEXT``."""
        line = f"emulator: t={self.vehicle.t:.3f} s: {text}"
        self.lines.append(line)
        print(line, file=self.out or sys.stderr, flush=True)

    def heard(self, role: str, msg: Any, peer: Peer) -> None:
        """A message received on the link ``role`` from ``peer``: the first from each (peer, system, component) is
        said (the client seen)."""
        try:
            key = (role, peer, int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        except (AttributeError, TypeError, ValueError):
            return
        if key in self._clients:
            return
        self._clients.add(key)
        where = f" from {peer[0]}:{peer[1]}" if isinstance(peer, tuple) and len(peer) >= 2 else ""
        self.say(f"client system {key[2]} component {key[3]} heard on the {role} link{where}")

    def _queued(self, needle: str) -> str | None:
        """The latest STATUSTEXT the autopilot queued that contains ``needle`` (None: none)."""
        for _, text in reversed(self.vehicle.ap.texts):
            if needle in text:
                return text
        return None

    def poll(self) -> None:
        """Say each change of the autopilot's failsafe count, mode, armed and landed state since the last poll."""
        ap = self.vehicle.ap
        if ap.counters.failsafes != self._failsafes:
            self._failsafes = ap.counters.failsafes
            text = self._queued("ailsafe")
            if text is None and ap.name == "ardupilot":
                text = f"GUID_TIMEOUT: no setpoint for {ap.params['GUID_TIMEOUT']:g} s, holding level"
            self.say(f"failsafe: {text or 'the autopilot failsafe acted'}")
        if ap.mode != self._mode:
            self.say(f"mode {self._mode} -> {ap.mode}")
            self._mode = ap.mode
        if ap.armed != self._armed:
            self._armed = ap.armed
            if ap.armed:
                self.say("armed")
            else:
                why = self._queued("Disarmed")
                self.say(why[0].lower() + why[1:] if why else "disarmed")
        if ap.landed != self._landed:
            self._landed = ap.landed
            self.say("landed" if ap.landed else "took off")
