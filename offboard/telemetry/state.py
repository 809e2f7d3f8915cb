"""The latest telemetry the app has seen, stamped on the vehicle's clock, with staleness per source.

Every sample carries the vehicle time [s] it was taken at (``time_boot_ms`` / ``time_usec`` of its message, or
the vehicle clock at arrival for messages without a stamp). :class:`VehicleClock` maps the local monotonic clock
onto the vehicle's clock (offset and rate, so a vehicle emulated at ``--speedup K`` is handled like a real one at
1×): between messages it extrapolates, so a link that goes silent makes the samples age and go stale.

A source is stale when its newest sample is older than ``max(50 ms, 3 × requested period)`` on the vehicle clock.
Non-finite telemetry is never stored: the update is refused and recorded in :attr:`TelemetryState.fault`, so the
app can stop commanding and say why.

Frames: position/velocity world NED [m, m/s]; Euler angles ZYX [rad]; body rates FRD [rad/s]; the tool's
force/torque sensor reads the wrench of the environment on the tool, at the tool tip, in body FRD [N, N m].
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from offboard.physics.rotations import Mat3, Vec3

__all__ = [
    "ATTITUDE",
    "HEARTBEAT",
    "POSITION",
    "WRENCH",
    "Attitude",
    "LocalPosition",
    "MotorReport",
    "Source",
    "TelemetryState",
    "ToolWrench",
    "VehicleClock",
    "staleness_limit",
    "tool_wrench_to_cog",
    "truth_position",
]

ATTITUDE = "attitude"
POSITION = "position"
WRENCH = "wrench"
HEARTBEAT = "heartbeat"  # the autopilot's heartbeat (stamped on arrival; its limit comes from a 1 s period)
TRUTH_NAME = "TRUTH"  # the emulator's ground-truth DEBUG_FLOAT_ARRAY (sim.emulator, truth link)


def truth_position(msg: Any) -> Vec3 | None:
    """The emulator's true CoG position [m] NED from its truth message (DEBUG_FLOAT_ARRAY "TRUTH": x, y, z
    first); None for any other message. For the run's figures only, never for control."""
    if msg.get_type() != "DEBUG_FLOAT_ARRAY":
        return None
    name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
    if name.rstrip("\x00") != TRUTH_NAME:
        return None
    d = msg.data
    return (float(d[0]), float(d[1]), float(d[2]))


REBOOT_JUMP_S = 1.0  # s: an ATTITUDE this much older than the newest one means the autopilot rebooted


def staleness_limit(period: float) -> float:
    """Age [s] beyond which a source requested every ``period`` [s] is stale: ``max(0.05, 3 period)``."""
    return max(0.05, 3.0 * float(period))


class VehicleClock:
    """Estimate of the vehicle's clock [s] from stamped messages and the local monotonic clock.

    The rate (vehicle seconds per local second) is the slope over a sliding window of samples; it is 1 until
    0.2 s of local time has been seen. A vehicle clock that jumps back by more than 1 s (a reboot) restarts the
    estimate.

    Parameters
    ----------
    window : float
        Local time span [s] of the samples the rate is estimated from.
    """

    def __init__(self, window: float = 3.0) -> None:
        self._window = float(window)
        self._samples: deque[tuple[float, float]] = deque()
        self._last: tuple[float, float] | None = None  # (local, vehicle) of the newest sample
        self.rate = 1.0

    @property
    def started(self) -> bool:
        """True once a stamped message has been seen."""
        return self._last is not None

    def observe(self, vehicle_time: float, local_time: float) -> None:
        """Record that a message stamped ``vehicle_time`` [s] arrived at ``local_time`` [s] (monotonic)."""
        if not (math.isfinite(vehicle_time) and math.isfinite(local_time)):
            return
        if self._last is not None and vehicle_time < self._last[1] - 1.0:
            self._samples.clear()  # the vehicle rebooted
            self._last = None
            self.rate = 1.0
        if self._last is not None and vehicle_time < self._last[1]:
            return  # reordered datagram: keep the newest
        self._last = (local_time, vehicle_time)
        s = self._samples
        if not s or local_time - s[-1][0] >= 0.01:
            s.append((local_time, vehicle_time))
        while len(s) > 2 and local_time - s[0][0] > self._window:
            s.popleft()
        if len(s) >= 2 and s[-1][0] - s[0][0] >= 0.2:
            r = (s[-1][1] - s[0][1]) / (s[-1][0] - s[0][0])
            if math.isfinite(r) and r > 0.0:
                self.rate = r

    @property
    def latest(self) -> float:
        """Vehicle time [s] of the newest stamped message (``nan`` before the first): the vehicle clock as the
        vehicle itself has said it, with no local-time extrapolation."""
        return self._last[1] if self._last is not None else math.nan

    def now(self, local_time: float) -> float:
        """Vehicle time [s] now (``nan`` before the first stamped message)."""
        if self._last is None:
            return math.nan
        lt, vt = self._last
        return vt + self.rate * max(0.0, local_time - lt)

    def to_local(self, vehicle_time: float) -> float:
        """Local monotonic time [s] at which the vehicle clock reads ``vehicle_time`` (extrapolated)."""
        if self._last is None:
            return math.nan
        lt, vt = self._last
        return lt + (vehicle_time - vt) / self.rate


Source = tuple[int, int, str]  # (system id, component id, message name) a sample came from

# The four sample types are built at every message (ATTITUDE at up to 1 kHz, one per control cycle): plain slots
# dataclasses, not frozen ones (a frozen dataclass's __init__ goes through object.__setattr__ per field, ~0.5 µs
# a sample on CPython 3.11 against ~0.15 µs). They are immutable by convention: nothing assigns their fields
# after construction (build a new sample instead). Being mutable they are not hashable.


@dataclass(slots=True)
class Attitude:
    """ATTITUDE: t [s] vehicle time, euler (φ, θ, ψ) ZYX [rad], rates ω body FRD [rad/s]; ``src`` where it came
    from (system, component, message), None when the backend does not say. Immutable by convention (see above)."""

    t: float
    euler: Vec3
    rates: Vec3
    src: Source | None = None


@dataclass(slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED: t [s] vehicle time, position and velocity in the local NED frame [m, m/s]; ``src``.
    Immutable by convention (see above)."""

    t: float
    position: Vec3
    velocity: Vec3
    src: Source | None = None


@dataclass(slots=True)
class ToolWrench:
    """Force/torque sensor at the tool tip: t [s], force [N] and torque [N m] on the tool, body FRD; ``src``.
    Immutable by convention (see above)."""

    t: float
    force: Vec3
    torque: Vec3
    src: Source | None = None


@dataclass(slots=True)
class MotorReport:
    """The wrench the reported motor outputs imply (through the vehicle's motor model): t [s] vehicle time,
    thrust ρ [N] along −z body, torque τ̄ [N m] body FRD; ``src``. Immutable by convention (see above)."""

    t: float
    thrust: float
    torque: Vec3
    src: Source | None = None


def tool_wrench_to_cog(
    force_tip_body: Sequence[float], torque_tip_body: Sequence[float], tool_offset: Sequence[float], R: Mat3
) -> tuple[Vec3, Vec3]:
    """External wrench at the CoG from the sensor reading at the tool tip (paper eq. 46).

    Parameters
    ----------
    force_tip_body, torque_tip_body : 3 floats
        Force [N] and torque [N m] of the environment on the tool, at the tip, body FRD.
    tool_offset : 3 floats
        d [m], the tool tip relative to the CoG, body FRD.
    R : 3×3
        Body-to-world rotation R(η).

    Returns
    -------
    (f_e, τ_e)
        f_e [N] in world NED (= R f), τ_e [N m] about the CoG in body FRD (= τ_tip + d × f).
    """
    f = force_tip_body
    d = tool_offset
    fw = tuple(R[i][0] * f[0] + R[i][1] * f[1] + R[i][2] * f[2] for i in range(3))
    te = (
        torque_tip_body[0] + d[1] * f[2] - d[2] * f[1],
        torque_tip_body[1] + d[2] * f[0] - d[0] * f[2],
        torque_tip_body[2] + d[0] * f[1] - d[1] * f[0],
    )
    return fw, te  # type: ignore[return-value]


_isfinite = math.isfinite


def _all_finite(*groups: Iterable[float]) -> bool:
    return all(math.isfinite(float(x)) for g in groups for x in g)


def _finite_sample(t: float, a: Sequence[float], b: Sequence[float]) -> bool:
    """:func:`_all_finite` of a stamp and two 3-vectors in one expression (x − x is 0 for a finite x, NaN for ±inf
    and NaN): no generator, no calls. Anything else (other lengths, not numbers) goes through :func:`_all_finite`."""
    try:
        a0, a1, a2 = a
        b0, b1, b2 = b
        return bool(t - t == 0.0 and a0 - a0 == 0.0 and a1 - a1 == 0.0 and a2 - a2 == 0.0 and b0 - b0 == 0.0
                    and b1 - b1 == 0.0 and b2 - b2 == 0.0)
    except (TypeError, ValueError):
        return _all_finite((t,), a, b)


@dataclass
class TelemetryState:
    """Latest samples per source and their staleness on the vehicle clock.

    Parameters
    ----------
    periods : dict
        Requested period [s] per source name (``"attitude"``, ``"position"``, ``"wrench"``, …).
    floors : dict
        Least staleness limit [s] per source name, above :func:`staleness_limit` of its period. For a source dated
        on arrival rather than by the vehicle (MAVSDK's position), whose age then includes the host's delivery lag.
    """

    periods: dict[str, float]
    floors: dict[str, float] = field(default_factory=dict)
    attitude: Attitude | None = None
    position: LocalPosition | None = None
    wrench: ToolWrench | None = None
    motors: MotorReport | None = None
    landed: bool | None = None  # EXTENDED_SYS_STATE / MAVSDK landed state: on the ground (None: not reported)
    clock: VehicleClock = field(default_factory=VehicleClock)
    fault: str | None = None
    fault_count: int = 0
    reordered: dict[str, int] = field(default_factory=dict)  # samples older than the newest of their kind, dropped
    _stamp: dict[str, float] = field(default_factory=dict)

    def limit(self, source: str) -> float:
        """Staleness limit [s] of ``source``: max(50 ms, 3 × its requested period, its floor)."""
        return max(staleness_limit(self.periods.get(source, 0.0)), self.floors.get(source, 0.0))

    def _older(self, source: str, t: float) -> bool:
        """True (and counted) when a sample stamped ``t`` is older than the newest of ``source``: a datagram
        overtaken on the link. It is dropped: the newest sample stays, and so does its staleness."""
        last = self._stamp.get(source)
        if last is None or t >= last:
            return False
        self.reordered[source] = self.reordered.get(source, 0) + 1
        return True

    def _refuse(self, what: str) -> bool:
        self.fault = what
        self.fault_count += 1
        return False

    def update_attitude(self, sample: Attitude, local_time: float) -> bool:
        """Store an ATTITUDE sample; refuse (False, :attr:`fault` set) if any value is not finite, or if its time
        is more than :data:`REBOOT_JUMP_S` behind the newest one (the autopilot rebooted: its time_boot_ms went
        back; nothing from it is trusted again in this run)."""
        if not _finite_sample(sample.t, sample.euler, sample.rates):
            return self._refuse(f"non-finite ATTITUDE (euler {sample.euler}, rates {sample.rates})")
        last = self.attitude
        if last is not None and sample.t < last.t - REBOOT_JUMP_S:
            return self._refuse(f"the vehicle clock went back from {last.t:.3f} s to {sample.t:.3f} s "
                                "(the autopilot rebooted?)")
        if self._older(ATTITUDE, sample.t):
            return True  # kept the newest; the caller sees ``attitude`` unchanged
        self.clock.observe(sample.t, local_time)
        self.attitude = sample
        self._stamp[ATTITUDE] = sample.t
        return True

    def update_position(self, sample: LocalPosition, local_time: float) -> bool:
        """Store a LOCAL_POSITION_NED sample; refuse (False, :attr:`fault` set) if any value is not finite."""
        if not _finite_sample(sample.t, sample.position, sample.velocity):
            return self._refuse(
                f"non-finite LOCAL_POSITION_NED (position {sample.position}, velocity {sample.velocity})"
            )
        if self._older(POSITION, sample.t):
            return True
        self.clock.observe(sample.t, local_time)
        self.position = sample
        self._stamp[POSITION] = sample.t
        return True

    def update_wrench(self, sample: ToolWrench, local_time: float) -> bool:
        """Store a force/torque sensor sample; refuse (False, :attr:`fault` set) if any value is not finite."""
        if not _finite_sample(sample.t, sample.force, sample.torque):
            return self._refuse(f"non-finite force/torque sensor reading ({sample.force}, {sample.torque})")
        if self._older(WRENCH, sample.t):
            return True
        self.clock.observe(sample.t, local_time)
        self.wrench = sample
        self._stamp[WRENCH] = sample.t
        return True

    def update_motors(self, sample: MotorReport) -> bool:
        """Store a motor report; a non-finite one is ignored (False), as a report the model cannot read."""
        if not _all_finite((sample.t, sample.thrust), sample.torque):
            return False
        self.motors = sample
        return True

    def stamp(self, source: str, vehicle_time: float) -> None:
        """Mark a source without its own sample type (e.g. ``"heartbeat"``) as seen at ``vehicle_time`` [s]."""
        if math.isfinite(vehicle_time):
            self._stamp[source] = vehicle_time

    def age(self, source: str, now: float) -> float:
        """Age [s] of the newest sample of ``source`` at vehicle time ``now`` (inf if never seen)."""
        t = self._stamp.get(source)
        if t is None or not math.isfinite(now):
            return math.inf
        return max(0.0, now - t)

    def is_stale(self, source: str, now: float) -> bool:
        """True when ``source`` was never seen or its newest sample is older than :meth:`limit`.

        The same as ``age(source, now) > limit(source)``, inlined (the control cycle asks twice per sample)."""
        t = self._stamp.get(source)
        limit = 3.0 * self.periods.get(source, 0.0)
        if not limit > 0.05:  # staleness_limit: max(0.05, 3 period)
            limit = 0.05
        if self.floors:
            limit = max(limit, self.floors.get(source, 0.0))
        if t is None or not _isfinite(now):  # never seen, or now not finite: the age is inf
            return limit < math.inf
        return now - t > limit  # max(0, now - t) > limit: the limit is >= 0.05

    def stale_sources(self, now: float, sources: Iterable[str]) -> list[str]:
        """The subset of ``sources`` that is stale at vehicle time ``now`` [s]."""
        return [s for s in sources if self.is_stale(s, now)]
