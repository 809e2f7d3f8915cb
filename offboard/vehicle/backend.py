"""What the flight supervisor needs of a vehicle backend (:class:`VehicleBackend`), and what a backend feeds it
(:class:`SampleSink`).

Two backends implement it: :class:`~offboard.vehicle.mavlink_backend.MavlinkBackend` (pymavlink's codec over the
app's own transports) and :class:`~offboard.vehicle.mavsdk_backend.MavsdkBackend` (an adapter over MAVSDK-Python).
Where they differ in a way that matters for safety, the backend says so in its :class:`Capabilities` and the
supervisor acts on the capability, never on the backend's name.

Frames and units of the samples: :mod:`offboard.telemetry.state` (vehicle time [s], world NED, body FRD, rad,
rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from offboard.output.adapters import Setpoint
from offboard.telemetry.state import Attitude, LocalPosition, MotorReport, TelemetryState, ToolWrench
from offboard.telemetry.waits import VehicleWaits
from offboard.vehicle.personality import Heartbeat, Personality

__all__ = ["ARRIVAL_STAMPED_LIMIT_S", "STREAMS", "Capabilities", "SampleSink", "VehicleBackend"]

ARRIVAL_STAMPED_LIMIT_S = 0.5
"""Least staleness limit [s of vehicle time] of a position dated on arrival (``stamps_position_on_arrival``).

Its age is not the vehicle's: it includes the host's delivery lag (MAVSDK: mavsdk_server's thread, then a gRPC
stream of its own, separate from the attitude's), which on a loaded computer reaches tens of ms of wall time, more
at a speedup (at 2x on a loaded CI machine: 111 ms of vehicle time against the 3-period limit of 60 ms, and once
296 ms). A hovering vehicle moves a few cm in 0.5 s; the attitude, stamped by the vehicle, keeps its 3-period limit
and stays the link-loss failsafe, so a cut link still fails safe within 50 ms of vehicle time."""

STREAMS = ("attitude", "position", "landed", "home", "ft_sensor", "motors")
"""The telemetry streams the supervisor may ask a backend for (:meth:`VehicleBackend.request_streams`)."""


@dataclass(frozen=True)
class Capabilities:
    """What a backend can do, and how it differs where that matters for safety (the defaults: a backend that
    owns the link and sees every frame).

    Attributes
    ----------
    name : str
        ``--backend`` value.
    resends_setpoints : bool
        The backend resends the last setpoint on its own (MAVSDK: every 50 ms of wall time), so a silent app does
        not trip the autopilot's offboard-loss failsafe: the supervisor neutralises the resent setpoint and leaves
        the mode itself on every failsafe, and stops streaming as soon as it starts leaving.
    stamps_position_on_arrival : bool
        The position has no time stamp of its own (it is dated with the vehicle clock at arrival); its staleness
        limit is at least :data:`ARRIVAL_STAMPED_LIMIT_S`.
    own_thread : bool
        Callbacks arrive on the backend's own thread (posted to the event loop); a stalled thread drops samples.
    raw_traffic : bool
        Every frame is seen, so a .tlog is written.
    actuator_output, wrench_inputs, parameter_server, signing : bool
        ``--output actuator``; the FT sensor and the motor outputs; answering the parameter protocol for in-flight
        reconfiguration; MAVLink 2 signing.
    zenoh_outputs : bool
        ``--output torque|motors``: setpoints of those kinds go to PX4's Zenoh bridge through
        :meth:`VehicleBackend.attach_output`, beside this backend's own MAVLink link.
    filters_sources : bool
        The backend binds to one autopilot (peer, system, component) and uses no input from any other
        (:mod:`offboard.vehicle.binding`). MAVSDK picks its system by id alone and exposes neither peer nor source.
    tasks : frozenset of str or None
        The tasks it can fly (None: all).
    position_name : str
        How the position source is named in messages.
    """

    name: str
    position_name: str
    resends_setpoints: bool = False
    stamps_position_on_arrival: bool = False
    own_thread: bool = False
    raw_traffic: bool = True
    actuator_output: bool = True
    wrench_inputs: bool = True
    parameter_server: bool = True
    signing: bool = False
    zenoh_outputs: bool = True
    filters_sources: bool = True
    tasks: frozenset[str] | None = None


class SampleSink(Protocol):
    """Where a backend puts what the vehicle says (the supervisor). ``local`` is the local monotonic time [s] of
    arrival, ``arrival`` the ``perf_counter`` [s] the cycle's latency is measured from."""

    state: TelemetryState
    params: Any  # the flight's parameters (offboard.flight.inflight.InFlightParams): table, logged(), apply_warnings

    def on_attitude(self, att: Attitude, local: float, arrival: float) -> None: ...

    def on_position(self, pos: LocalPosition, local: float) -> None: ...

    def on_wrench(self, w: ToolWrench, local: float) -> None: ...

    def on_motors(self, m: MotorReport) -> None: ...

    def on_landed(self, landed: bool) -> None: ...

    def on_home(self, z: float) -> None: ...

    def on_heartbeat(self, hb: Heartbeat) -> None: ...

    def on_armed(self, armed: bool) -> None: ...

    def on_failsafe(self, reason: str) -> None: ...

    def say(self, text: str) -> None: ...


class VehicleBackend(Protocol):
    """The vehicle as the supervisor sees it. Every wait counts vehicle time (the local clock only before the
    vehicle clock exists); every refusal raises :class:`~offboard.vehicle.personality.VehicleError` with words
    that say what to change."""

    capabilities: Capabilities

    async def open(self, sink: SampleSink) -> None:
        """Open the link; from now on samples go to ``sink``. Raises OSError when the link cannot be opened."""
        ...

    async def connect(self) -> Heartbeat:
        """Wait for the autopilot's first heartbeat (the one the app binds to)."""
        ...

    @property
    def heartbeat(self) -> Heartbeat | None: ...

    @property
    def armed(self) -> bool: ...

    @property
    def waits(self) -> VehicleWaits:
        """Waits on the vehicle clock (:class:`~offboard.telemetry.waits.VehicleWaits`): ``now()`` (the newest
        stamp), ``wait_for(predicate, timeout)``, ``sleep(seconds)``, ``deadline(timeout)`` — vehicle time, a
        silent vehicle ending them."""
        ...

    async def request_streams(self, streams: list[tuple[str, float]], personality: Personality) -> list[str]:
        """Ask for each (stream of :data:`STREAMS`, rate [Hz]); the warnings for those the vehicle refused."""
        ...

    async def get_param(self, name: str) -> float | None:
        """An autopilot parameter, None when it cannot be read."""
        ...

    async def set_param(self, name: str, value: float, integer: bool) -> float | None:
        """Set an autopilot parameter; the value the vehicle confirms, None without confirmation."""
        ...

    async def flight_sw_version(self) -> int | None:
        """AUTOPILOT_VERSION.flight_sw_version, None when the vehicle does not report it."""
        ...

    async def enter_offboard(self, personality: Personality) -> int:
        """Enter the offboard mode (setpoints already streaming), confirmed by the heartbeat; returns the
        custom_mode now expected (a different one later means the pilot or a GCS took over)."""
        ...

    async def set_mode(self, personality: Personality, custom_mode: int, timeout: float, leaving: bool) -> bool:
        """Command a mode, confirmed by the heartbeat within ``timeout`` [s]; ``leaving``: the first mode out of
        offboard (a backend that resends setpoints stops doing so)."""
        ...

    async def arm(self) -> tuple[bool, str]:
        """Arm; (done, why not)."""
        ...

    def send(self, sp: Setpoint) -> None:
        """Send one setpoint (finite: the cycle guarantees it)."""
        ...

    def attach_output(self, kind: str, send: Any) -> None:
        """Setpoints of ``kind`` go out through ``send(sp)`` instead (``capabilities.zenoh_outputs``)."""
        ...

    def neutralise(self, thrust: float | None) -> None:
        """Resending backends: replace the resent setpoint by zero rates and ``thrust`` (None: the last one)."""
        ...

    async def stop_resend(self) -> None:
        """Resending backends: stop resending (the vehicle was disarmed)."""
        ...

    def stop_unused_streams(self) -> str | None:
        """As the task starts: ask the autopilot to stop the streams on this link that the flight does not read;
        what was stopped, said in one line (None: nothing, or a backend whose client owns the streams)."""
        ...

    def drain(self) -> int:
        """Read what waits in the receive buffer now (messages handled); 0 when the backend cannot; negative
        while the backend keeps a backlog for a moment (ask again shortly)."""
        ...

    def statustexts(self) -> list[str]:
        """The newest STATUSTEXTs of the autopilot."""
        ...

    def summary(self) -> dict[str, Any]:
        """The backend's entries for the run's summary (link counters, .tlog path or why there is none, …)."""
        ...

    def close(self) -> None: ...
