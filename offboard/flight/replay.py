"""Replays of recorded vehicle traffic through the real receive path and a real flight supervisor.

A replay builds what ``offboard fly`` builds from a :class:`~offboard.config.fly.FlyConfig` — a backend and a
:class:`~offboard.flight.supervisor.FlightSupervisor` — with no socket and no event loop: the recorded messages
are fed into the backend's receive path in their recorded order, the local clock reads the time recorded with
each one, and the supervisor state that the flight's coroutines would have set (phase, sending, the task, the
pre-task, the task start, the expected mode, the thrust model of ``--thrust-source autopilot``) is applied
between messages, built with the supervisor's own factories. Every setpoint the control cycle produces is
captured (:class:`Out`), with every failsafe it raises. The stale-ATTITUDE deadline is a timer, so it is
disabled: its firing is an input of a replay (:meth:`Replay.timer_failsafe`), not an output.

* :class:`MavlinkReplay`: :class:`~offboard.vehicle.mavlink_backend.MavlinkBackend` opened offline; messages
  (pymavlink objects or raw frames) go through :meth:`MavlinkReplay.feed`.
* :class:`MavsdkReplay`: :class:`~offboard.vehicle.mavsdk_backend.MavsdkBackend`'s callbacks on the event loop
  side, with a stand-in for MAVSDK's offboard plugin that captures the ``AttitudeRate`` fields handed to it
  (roll, pitch, yaw [deg/s] body FRD, thrust [0, 1]).
* :func:`replay_tlog`: a flight's .tlog (``offboard replay``): its received frames through a
  :class:`MavlinkReplay`, the phases inferred from the frames the app itself sent (:func:`infer_phases`).

Used by the golden streams (``tests/golden``) and by ``offboard replay`` (:mod:`offboard.cli.replay`).
"""

from __future__ import annotations

import io
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from pymavlink.dialects.v20 import common as mavlink

from offboard.config.fly import FlyConfig
from offboard.flight.assembly import yaw_step_limit
from offboard.flight.supervisor import FlightSupervisor, Phase
from offboard.output.adapters import Setpoint
from offboard.physics.rotations import Vec3
from offboard.tasks.factory import make_task
from offboard.tasks.hover import HoverTask
from offboard.vehicle.backend import VehicleBackend
from offboard.vehicle.mavlink_backend import NOOP_TYPE_MASK, MavlinkBackend, setpoint_stamp
from offboard.vehicle.mavsdk_backend import MavsdkBackend
from offboard.vehicle.personality import personality_from_heartbeat

__all__ = [
    "SETPOINT_MESSAGES",
    "Marks",
    "MavlinkReplay",
    "MavsdkReplay",
    "Out",
    "Phases",
    "Replay",
    "ReplayClock",
    "ReplayError",
    "ReplaySupervisor",
    "TlogFrame",
    "TlogReplay",
    "float32_bits",
    "infer_phases",
    "read_tlog_frames",
    "replay_tlog",
]

SETPOINT_MESSAGES = ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET")
MAV_CMD_DO_SET_MODE = 176
_MAV_AUTOPILOT_INVALID = 8
_MAV_TYPE_GCS = 6
_MAV_TYPE_ONBOARD_CONTROLLER = 18
_F32 = struct.Struct("<f")


class ReplayError(Exception):
    """A recording that cannot be replayed (missing, not a .tlog, no autopilot, no setpoints); says why."""


def float32_bits(values: Sequence[float]) -> bytes:
    """The values as MAVLink sends them: packed as float32 (little-endian), for a bit-exact comparison."""
    return b"".join(_F32.pack(float(v)) for v in values)


class ReplayClock:
    """The local clock of a replay [s]: the time recorded with the event being handled (set :attr:`value`)."""

    def __init__(self, value: float = 0.0) -> None:
        self.value = value

    def __call__(self) -> float:
        return self.value


@dataclass(frozen=True)
class Out:
    """One setpoint produced by the control path of a replay.

    Attributes
    ----------
    t : float
        Vehicle time [s] of the sample it answers.
    kind : str
        ``"rates"``, ``"actuator"``, or ``"neutralise"`` (the MAVSDK backend's zero-rate resend setpoint, from a
        failsafe, a yield or a disarm; not a control step).
    neutral : bool
        The neutral setpoint (on the ground before the task).
    values : tuple of float
        The setpoint as the cycle made it: rates (p, q, r) [rad/s] body FRD and thrust [0, 1], or the normalised
        actuator controls.
    sent : bool
        It left the app (the supervisor was sending and not in a dry run).
    handed : tuple of float or None
        MAVSDK only: the ``AttitudeRate`` fields handed to the offboard plugin (roll, pitch, yaw [deg/s], thrust).
    """

    t: float
    kind: str
    neutral: bool
    values: tuple[float, ...]
    sent: bool
    handed: tuple[float, ...] | None = None

    @property
    def type(self) -> str:
        """The golden streams' name of the setpoint (``rates``, ``neutral_actuator``, ``neutralise`` …)."""
        return ("neutral_" if self.neutral and self.kind != "neutralise" else "") + self.kind


class ReplaySupervisor(FlightSupervisor):
    """A :class:`FlightSupervisor` that captures its setpoints and failsafes, with the deadline disabled."""

    def __init__(self, cfg: FlyConfig, backend: VehicleBackend, out: IO[str] | None = None) -> None:
        super().__init__(cfg, backend, out=out or io.StringIO(), watch_silence=False)
        self.outs: list[Out] = []
        self.failsafes: list[str] = []
        self.handed: list[tuple[float, ...]] = []  # what a MAVSDK stand-in was handed (see MavsdkReplay)
        self.in_send = False

    def _send(self, sp: Setpoint, arrival: float, rec: Any = None) -> None:
        sent = self.sending and not self.opts.dry_run
        n = len(self.handed)
        self.in_send = True
        try:
            super()._send(sp, arrival, rec)
        finally:
            self.in_send = False
        handed = self.handed[-1] if len(self.handed) > n else None
        self.outs.append(Out(sp.t, sp.kind, sp.neutral, tuple(sp.values), sent, handed))

    def on_failsafe(self, reason: str) -> None:
        if self.sending or self.phase in (Phase.STREAMING, Phase.ACTIVE):
            self.failsafes.append(reason)
        super().on_failsafe(reason)

    def timer_failsafe(self, reason: str) -> None:
        """A failsafe that fired outside any message (the deadline): an input, not listed in :attr:`failsafes`."""
        super().on_failsafe(reason)


@dataclass(frozen=True)
class Marks:
    """The supervisor state of a recorded flight at one point (what its coroutines set between messages).

    Applied in this order, as ``FlightSupervisor`` sets them: personality, thrust model, home, the task, the
    pre-task, then the flags. Fields that can only be set once (the task, the pre-task, the thrust model while
    no task exists) are applied the first time they appear.

    Attributes
    ----------
    phase : str
        :class:`~offboard.flight.supervisor.Phase` value.
    sending : bool
        Setpoints leave the app.
    task_started : bool
        The task flies (``ControlCycle.start_task``).
    task_created : bool
        The control cycle and the task exist.
    personality : str or None
        ``"px4"`` or ``"ardupilot"``.
    home_z : float or None
        Home height [m] NED, while no task exists.
    pre_task : (Vec3, float or None) or None
        In the air at the start: the hold point [m] NED and yaw [rad] of the pre-task.
    thrust_model_hover : float or None
        ``--thrust-source autopilot``: the autopilot's hover-thrust parameter [0, 1].
    expected_mode : int or None
        The autopilot custom_mode the supervisor expects (another one in the active phase: it yields).
    armed_in_task : bool or None
        Armed seen while the task flies; None: the backend's armed state when the task starts.
    sysid : int or None
        MAVSDK only: the autopilot's system id (heartbeats of others are ignored).
    """

    phase: str
    sending: bool
    task_started: bool = False
    task_created: bool = False
    personality: str | None = None
    home_z: float | None = None
    pre_task: tuple[Vec3, float | None] | None = None
    thrust_model_hover: float | None = None
    expected_mode: int | None = None
    armed_in_task: bool | None = None
    sysid: int | None = None


class Replay:
    """A supervisor and its backend fed from a recording (base of :class:`MavlinkReplay`, :class:`MavsdkReplay`).

    Parameters
    ----------
    sup : ReplaySupervisor
        Built on a backend whose local clock is ``clock``.
    clock : ReplayClock
        Set to each event's recorded local time [s] before it is handled.
    """

    def __init__(self, sup: ReplaySupervisor, clock: ReplayClock) -> None:
        self.sup = sup
        self.cfg = sup.cfg
        self.clock = clock

    @property
    def outs(self) -> list[Out]:
        """Every setpoint produced so far, in order."""
        return self.sup.outs

    @property
    def failsafes(self) -> list[str]:
        """The reasons of the failsafes the replay raised (while streaming or active), in order."""
        return self.sup.failsafes

    def open_csv(self, path: str | Path) -> None:
        """Write the flight's per-step CSV (:mod:`offboard.records.sinks`) to ``path``."""
        self.sup.recorder.open_csv(Path(path))

    def close(self) -> None:
        """Close the CSV (the port energy is computed then, as at the end of a flight)."""
        self.sup.recorder.close()

    def timer_failsafe(self, reason: str) -> None:
        """Apply a recorded failsafe that fired outside any message (the stale-ATTITUDE deadline)."""
        self.sup.timer_failsafe(reason)

    # ------------------------------------------------------------------ the supervisor's steps
    def set_personality(self, name: str) -> None:
        """The autopilot from its heartbeat (``_connect``): ``"px4"`` or ``"ardupilot"``."""
        if self.sup.personality is None:
            self.sup.personality = personality_from_heartbeat(0, name)

    def set_hover_thrust(self, hover: float) -> None:
        """``--thrust-source autopilot``: the thrust model from the autopilot's hover thrust [0, 1] (``_prepare``)."""
        if self.sup.cycle is None:
            self.sup.parts.use_hover_thrust(hover)

    def create_task(self, home_z: float | None = None) -> None:
        """The control cycle and the task, once (end of ``_prepare``); ``home_z`` [m] None: as the supervisor
        decides it (home from HOME_POSITION, else the position's z on the ground, else 0)."""
        sup = self.sup
        if sup.cycle is not None:
            return
        if home_z is not None:
            sup.home_z = home_z
        if sup.home_z is None:
            pos = sup.state.position
            sup.home_z = pos.position[2] if pos is not None and sup.on_ground else 0.0
        if sup.personality is None:
            raise ReplayError("the task is made before the autopilot is known")
        sup.cycle = sup.make_cycle(sup.personality)
        sup.cycle.task = make_task(self.cfg.task, self.cfg.airframe, sup.new_position_loop(), sup.home_z,
                                   yaw_step_limit(self.cfg))

    def create_pre_task(self, p0: Vec3, yaw: float | None) -> None:
        """In the air at the start: hold ``p0`` [m] NED at ``yaw`` [rad] until the task starts (``_engage_and_fly``)."""
        sup = self.sup
        if sup.cycle is not None and sup.cycle.pre_task is None:
            sup.cycle.pre_task = HoverTask(sup.new_position_loop(), sup.home_z or 0.0, self.cfg.task.altitude,
                                           tuple(p0), yaw)

    def start_streaming(self) -> None:
        """Phase streaming, sending on; in the air, the pre-task from the present position and yaw."""
        sup = self.sup
        self.create_task()
        sup.phase = Phase.STREAMING
        sup.sending = True
        pos, att = sup.state.position, sup.state.attitude
        if not sup.on_ground and pos is not None:
            self.create_pre_task(pos.position, att.euler[2] if att else None)

    def start_task(self, expected_mode: int | None = None) -> None:
        """The offboard mode is in and the vehicle armed: the task flies, phase active."""
        sup = self.sup
        if sup.cycle is None:
            return
        sup.expected_mode = expected_mode
        sup.arming.armed_in_task = sup.backend.armed
        sup.cycle.start_task()
        sup.phase = Phase.ACTIVE

    def leave(self) -> None:
        """The exit mode is being commanded (``_leave``): phase leaving (a mode change no longer yields)."""
        if self.sup.phase == Phase.ACTIVE:
            self.sup.phase = Phase.LEAVING

    def stop_sending(self) -> None:
        """No more setpoints leave the app."""
        self.sup.sending = False

    def mark(self, m: Marks) -> None:
        """Apply a recorded supervisor state (see :class:`Marks`)."""
        sup = self.sup
        if m.personality:
            self.set_personality(m.personality)
        if m.thrust_model_hover is not None:
            self.set_hover_thrust(m.thrust_model_hover)
        if m.home_z is not None and sup.cycle is None:
            sup.home_z = m.home_z
        if m.task_created and sup.cycle is None:
            if sup.home_z is None:
                raise ReplayError("a mark creates the task with no home")
            self.create_task()
        if m.pre_task is not None:
            self.create_pre_task(*m.pre_task)
        sup.phase = m.phase
        sup.sending = m.sending
        if m.task_started and sup.cycle is not None:
            first = not sup.cycle.task_started
            sup.cycle.start_task()
            if first and m.armed_in_task is None:
                sup.arming.armed_in_task = sup.backend.armed
        sup.expected_mode = m.expected_mode
        if m.armed_in_task is not None:
            sup.arming.armed_in_task = m.armed_in_task
        if m.sysid is not None:
            self._set_sysid(m.sysid)

    def _set_sysid(self, sysid: int) -> None:
        return None


class MavlinkReplay(Replay):
    """:class:`~offboard.vehicle.mavlink_backend.MavlinkBackend` (opened offline) and a supervisor.

    Parameters
    ----------
    cfg : FlyConfig
    out : text stream, optional
        The supervisor's messages (default: kept in memory).
    """

    def __init__(self, cfg: FlyConfig, out: IO[str] | None = None) -> None:
        clock = ReplayClock()
        self.backend = MavlinkBackend(cfg, local_clock=clock)
        super().__init__(ReplaySupervisor(cfg, self.backend, out=out), clock)
        self.backend.open_offline(self.sup)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True

    def decode(self, frame: bytes) -> list[Any]:
        """The messages of raw MAVLink bytes (``common`` dialect; their source ids kept)."""
        return [m for m in (self._parser.parse_buffer(frame) or []) if m.get_type() != "BAD_DATA"]

    def feed(self, msg: Any, local: float) -> None:
        """One received message (a pymavlink message) that arrived at local time ``local`` [s]."""
        self.clock.value = local
        self.backend.feed(msg)

    def feed_frame(self, frame: bytes, local: float) -> int:
        """Raw received bytes (one or more frames) that arrived at ``local`` [s]; the number of messages fed."""
        self.clock.value = local
        msgs = self.decode(frame)
        for msg in msgs:
            self.backend.feed(msg)
        return len(msgs)


class _OffboardStandIn:
    """MAVSDK's offboard plugin in a replay: what it is handed goes to the supervisor's capture."""

    def __init__(self, replay: MavsdkReplay) -> None:
        self._replay = replay

    def set_attitude_rate(self, fields: tuple[float, ...]) -> None:
        self._replay.handed(tuple(float(v) for v in fields))

    def start(self) -> None:
        return None

    def stop(self) -> None:
        return None


class MavsdkReplay(Replay):
    """:class:`~offboard.vehicle.mavsdk_backend.MavsdkBackend`'s receive path (its callbacks as posted to the
    event loop) and a supervisor; the offboard plugin is a stand-in that captures the ``AttitudeRate`` fields.

    Parameters
    ----------
    cfg : FlyConfig
    out : text stream, optional
        The supervisor's messages (default: kept in memory).
    """

    CALLBACKS = frozenset({"euler", "rates", "position", "heartbeat", "armed", "landed", "home", "statustext"})

    def __init__(self, cfg: FlyConfig, out: IO[str] | None = None) -> None:
        clock = ReplayClock()
        self.backend = MavsdkBackend(cfg, local_clock=clock)
        super().__init__(ReplaySupervisor(cfg, self.backend, out=out), clock)
        self.backend.open_offline(self.sup, _OffboardStandIn(self), lambda *f: tuple(f))

    def handed(self, fields: tuple[float, ...]) -> None:
        """The offboard plugin was handed ``fields``: in a control step, or the backend's neutralisation."""
        sup = self.sup
        sup.handed.append(fields)
        if not sup.in_send:
            st = sup.state.attitude
            sup.outs.append(Out(st.t if st is not None else math.nan, "neutralise", True,
                                (0.0, 0.0, 0.0, fields[3]), True, fields))

    def callback(self, name: str, args: Sequence[Any], local: float) -> None:
        """One MAVSDK callback ``_on_<name>(*args)`` at local time ``local`` [s]; ``euler`` takes
        ``(t [s], (roll, pitch, yaw) [deg])`` (the perf_counter stamp, latency only, is added)."""
        if name not in self.CALLBACKS:
            raise ReplayError(f"no MAVSDK callback {name!r}")
        self.clock.value = local
        a = list(args)
        if name == "euler" and len(a) == 2:
            a.append(0.0)
        getattr(self.backend, f"_on_{name}")(*a)

    def _set_sysid(self, sysid: int) -> None:
        self.backend.target_system = sysid


# ---------------------------------------------------------------------------------------------------- .tlog
@dataclass(frozen=True)
class TlogFrame:
    """One frame of a .tlog: its stamp [µs] (Unix time, written when it was sent or received) and its message."""

    stamp_us: int
    msg: Any

    @property
    def src(self) -> tuple[int, int]:
        return (self.msg.get_srcSystem(), self.msg.get_srcComponent())

    @property
    def type(self) -> str:
        return str(self.msg.get_type())


def read_tlog_frames(path: str | Path) -> tuple[list[TlogFrame], int]:
    """The frames of a .tlog (:class:`offboard.records.log.TlogWriter`: 8-byte big-endian µs stamp, raw frame).

    Returns
    -------
    (list of TlogFrame, int)
        The decoded frames in file order, and the number of bytes that could not be decoded.

    Raises
    ------
    ReplayError
        The file is missing, unreadable, or not a .tlog.
    """
    p = Path(path)
    if not p.is_file():
        raise ReplayError(f"{p}: no such file")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ReplayError(f"{p}: cannot be read ({exc.strerror or exc})") from None
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    frames: list[TlogFrame] = []
    bad = 0
    i, n = 0, len(data)
    while i + 8 < n:
        stamp = int.from_bytes(data[i:i + 8], "big")
        magic = data[i + 8]
        if magic == 0xFD and i + 10 <= n:
            size = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0) if i + 10 < n else 0
        elif magic == 0xFE and i + 9 < n:
            size = 8 + data[i + 9]
        else:
            size = 0
        if size == 0 or i + 8 + size > n:
            bad += n - i if not frames else 1
            if not frames:
                break
            i += 1  # resynchronise on the next byte
            continue
        msgs = parser.parse_buffer(data[i + 8:i + 8 + size]) or []
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        if good:
            frames.extend(TlogFrame(stamp, m) for m in good)
        else:
            bad += size
        i += 8 + size
    if not frames:
        raise ReplayError(f"{p}: not a .tlog (no MAVLink frame behind 8-byte time stamps)")
    return frames, bad


def _is_autopilot_heartbeat(msg: Any) -> bool:
    return (msg.get_type() == "HEARTBEAT" and msg.autopilot != _MAV_AUTOPILOT_INVALID
            and msg.type not in (_MAV_TYPE_GCS, _MAV_TYPE_ONBOARD_CONTROLLER))


def _is_noop(msg: Any) -> bool:
    """The ``--lockstep`` no-op answer (SET_ATTITUDE_TARGET with every field ignored): no setpoint."""
    return msg.get_type() == "SET_ATTITUDE_TARGET" and msg.type_mask == NOOP_TYPE_MASK


def _neutral_setpoint(msg: Any) -> bool:
    if msg.get_type() == "SET_ATTITUDE_TARGET":
        vals = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust)
    else:
        vals = tuple(msg.controls[:4])
    return all(v == 0.0 for v in vals)


@dataclass
class Phases:
    """The supervisor's phases as a .tlog shows them: indices into its frames (None: never).

    Attributes
    ----------
    autopilot : int
        Frame of the autopilot's first heartbeat (connected: the personality is known after it).
    hover_param : int or None
        Frame of the autopilot's PARAM_VALUE of the hover thrust (``--thrust-source autopilot``).
    stream : int
        The received ATTITUDE that the app's first setpoint answers (streaming starts before it).
    task : int or None
        Where the task starts (before this frame): the ATTITUDE answered by the first non-neutral setpoint, or,
        in the air (every setpoint non-neutral), the frame after the first heartbeat in the offboard mode.
    leave : int or None
        The app's first DO_SET_MODE after the task started (leaving starts before it).
    last : int
        The app's last setpoint (sending stops after it).
    setpoints : list of int
        Every setpoint the app sent.
    setpoint_type : str
        SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET (the more frequent).
    """

    autopilot: int
    hover_param: int | None
    stream: int
    task: int | None
    leave: int | None
    last: int
    setpoints: list[int] = field(default_factory=list)
    setpoint_type: str = "SET_ATTITUDE_TARGET"


def _task_start(frames: Sequence[TlogFrame], app: tuple[int, int], ap: tuple[int, int], sps: Sequence[int],
                stream: int, answered: Callable[[int], int], mode: int) -> int | None:
    """The frame before which the task started: the ATTITUDE answered by the first non-neutral setpoint, or, when
    the first setpoint is already one (in the air), the frame after the first armed heartbeat in offboard mode."""
    first_active = next((i for i in sps if not _neutral_setpoint(frames[i].msg)), None)
    if first_active is None:
        return None
    if first_active != sps[0]:
        return answered(first_active)
    hb = next((i for i in range(stream, len(frames)) if frames[i].src == ap
               and _is_autopilot_heartbeat(frames[i].msg) and frames[i].msg.custom_mode == mode
               and frames[i].msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), None)
    return hb + 1 if hb is not None and hb + 1 < len(frames) else None


def _hover_param_frame(frames: Sequence[TlogFrame], ap: tuple[int, int], first: int, stream: int, name: str
                       ) -> int | None:
    """The autopilot's PARAM_VALUE ``name`` (its hover thrust) before streaming began, or None."""
    for i in range(first, stream):
        f = frames[i]
        if f.src == ap and f.type == "PARAM_VALUE":
            pid = f.msg.param_id if isinstance(f.msg.param_id, str) else f.msg.param_id.decode(errors="replace")
            if pid.rstrip("\x00") == name:
                return i
    return None


def infer_phases(frames: Sequence[TlogFrame], app: tuple[int, int], offboard_mode: Callable[[Any], int],
                 hover_param: Callable[[Any], str] | None = None) -> Phases:
    """Where the phases of a recorded flight began, from the frames the app sent (see :class:`Phases`).

    Parameters
    ----------
    frames : sequence of TlogFrame
    app : (int, int)
        The app's own (sysid, compid): frames from it were sent, every other one was received.
    offboard_mode : callable
        The autopilot's first heartbeat → the custom_mode of its offboard mode.
    hover_param : callable, optional
        The autopilot's first heartbeat → the name of its hover-thrust parameter (``--thrust-source autopilot``).

    Raises
    ------
    ReplayError
        No autopilot heartbeat, or no setpoint from the app.
    """
    first_hb = next((i for i, f in enumerate(frames) if f.src != app and _is_autopilot_heartbeat(f.msg)), None)
    if first_hb is None:
        raise ReplayError("no HEARTBEAT of an autopilot in it (is it a flight's .tlog?)")
    ap = frames[first_hb].src
    sps = [i for i, f in enumerate(frames) if f.src == app and f.type in SETPOINT_MESSAGES and not _is_noop(f.msg)]
    if not sps:
        raise ReplayError(f"no setpoint (SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET) from the app "
                          f"(system {app[0]}, component {app[1]}) in it: a dry run, or another --link?")
    kinds: dict[str, int] = {}
    for i in sps:
        kinds[frames[i].type] = kinds.get(frames[i].type, 0) + 1

    def answered(i: int) -> int:
        """The received ATTITUDE that the setpoint at ``i`` answers (sent within its dispatch)."""
        j = i - 1
        while j > first_hb and not (frames[j].type == "ATTITUDE" and frames[j].src[0] == ap[0]):
            j -= 1
        return j

    stream = answered(sps[0])
    task = _task_start(frames, app, ap, sps, stream, answered, offboard_mode(frames[first_hb].msg))
    leave = None
    if task is not None:
        leave = next((i for i in range(task, len(frames)) if frames[i].src == app and frames[i].type == "COMMAND_LONG"
                      and frames[i].msg.command == MAV_CMD_DO_SET_MODE), None)
    hover = _hover_param_frame(frames, ap, first_hb, stream, hover_param(frames[first_hb].msg)) \
        if hover_param is not None else None
    return Phases(first_hb, hover, stream, task, leave, sps[-1], sps, max(kinds, key=lambda k: kinds[k]))


@dataclass
class TlogReplay:
    """The result of :func:`replay_tlog`.

    Attributes
    ----------
    replay : MavlinkReplay
        The replay (its supervisor: ``replay.sup``; its setpoints: ``replay.outs``).
    phases : Phases
    received : int
        Received messages fed to the backend.
    attitude_samples : int
        Of them, ATTITUDE messages.
    recorded : list of (t_stamp, values)
        The app's recorded setpoints: their stamp (SET_ATTITUDE_TARGET time_boot_ms [ms],
        SET_ACTUATOR_CONTROL_TARGET time_usec [µs]) and values as sent (float32 widened).
    compared : bool
        The replay computes the recording's setpoint message (same output), so the setpoints were compared.
    equal : int
        Replayed setpoints that left the app equal to the recorded one at the same position (stamp and float32).
    csv_rows : int
        Rows written to the CSV (one per control step that was not neutral).
    undecoded : int
        Bytes of the .tlog that could not be decoded (skipped).
    """

    replay: MavlinkReplay
    phases: Phases
    received: int
    attitude_samples: int
    recorded: list[tuple[int, tuple[float, ...]]]
    compared: bool
    equal: int
    csv_rows: int = 0
    undecoded: int = 0

    @property
    def sent(self) -> list[Out]:
        """The replayed setpoints that would have left the app."""
        return [o for o in self.replay.outs if o.sent]


def replay_tlog(path: str | Path, cfg: FlyConfig, csv: str | Path | None = None,
                out: IO[str] | None = None) -> TlogReplay:
    """Replay a flight's .tlog through :class:`MavlinkReplay` with ``cfg`` (the same or another desired body).

    The received frames (every frame not from the app's own ids, ``cfg.link``) are fed in file order. The local
    clock of each is its .tlog stamp [s] (Unix time): it is the only time recorded, and it was written right when
    the frame was handled, so the vehicle-clock estimate sees the same pairs up to the (constant) offset between
    wall and monotonic time. The supervisor's steps come from :func:`infer_phases`: the autopilot's heartbeat
    (personality), its hover-thrust PARAM_VALUE (``--thrust-source autopilot``), the first setpoint (task made,
    streaming; the pre-task when in the air), the task's start, the exit mode's command, the last setpoint.

    Parameters
    ----------
    path : str or Path
        The .tlog.
    cfg : FlyConfig
        The configuration to replay with (the flight's own, or another desired body …).
    csv : str or Path, optional
        Where to write the per-step CSV.
    out : text stream, optional
        The supervisor's messages (default: kept in memory).

    Raises
    ------
    ReplayError
        Missing file, not a .tlog, no autopilot heartbeat, no setpoint from the app, no hover-thrust parameter
        with ``--thrust-source autopilot``.
    """
    frames, undecoded = read_tlog_frames(path)
    app = (cfg.link.sysid, cfg.link.compid)
    pers, ph = _tlog_phases(path, frames, app, cfg)
    r = MavlinkReplay(cfg, out=out)
    if csv is not None:
        r.open_csv(csv)
    received, attitudes, rows = _feed_tlog(r, frames, app, ph, pers)
    recorded = [_recorded_setpoint(frames[i].msg) for i in ph.setpoints]
    kind = "actuator" if cfg.options.output == "actuator" else "rates"
    compared = SETPOINT_MESSAGES[kind == "actuator"] == ph.setpoint_type
    equal = _equal_setpoints(r, recorded, kind) if compared else 0
    return TlogReplay(r, ph, received, attitudes, recorded, compared, equal, rows, undecoded)


def _tlog_phases(path: str | Path, frames: Sequence[TlogFrame], app: tuple[int, int], cfg: FlyConfig
                 ) -> tuple[Any, Phases]:
    """The autopilot's personality and the supervisor's steps of a recorded flight (raises ReplayError)."""
    wanted = cfg.options.autopilot

    def personality(hb: Any) -> Any:
        return personality_from_heartbeat(hb.autopilot, wanted)

    try:
        personality(next(f.msg for f in frames if f.src != app and _is_autopilot_heartbeat(f.msg)))
    except StopIteration:
        raise ReplayError(f"{path}: no HEARTBEAT of an autopilot in it (is it a flight's .tlog?)") from None
    except Exception as exc:  # VehicleError: an autopilot the app does not fly
        raise ReplayError(f"{path}: {exc}") from None
    try:
        ph = infer_phases(frames, app, lambda hb: personality(hb).offboard_mode,
                          (lambda hb: personality(hb).hover_param) if cfg.options.thrust_source == "autopilot"
                          else None)
    except ReplayError as exc:
        raise ReplayError(f"{path}: {exc}") from None
    if cfg.options.thrust_source == "autopilot" and ph.hover_param is None:
        raise ReplayError(f"{path}: --thrust-source autopilot, but the autopilot's hover-thrust parameter is not in "
                          "it; use --thrust-source vehicle (or the flight's own setting)")
    return personality(frames[ph.autopilot].msg), ph


def _feed_tlog(r: MavlinkReplay, frames: Sequence[TlogFrame], app: tuple[int, int], ph: Phases, pers: Any
               ) -> tuple[int, int, int]:
    """Every received frame in file order, the supervisor's steps at their places; (received, ATTITUDE, CSV rows)."""
    received = attitudes = 0
    try:
        for i, f in enumerate(frames):
            if i == ph.stream:
                r.start_streaming()
            if i == ph.task:
                r.start_task(pers.offboard_mode)
            if i == ph.leave:
                r.leave()
            if f.src != app:
                r.feed(f.msg, f.stamp_us * 1e-6)
                received += 1
                attitudes += f.type == "ATTITUDE"
            if i == ph.autopilot:
                r.set_personality(pers.name)
                r.sup.phase = Phase.PREPARING
            elif i == ph.hover_param:
                r.set_hover_thrust(float(f.msg.param_value))
            if i == ph.last:
                r.stop_sending()
    finally:
        log = r.sup.recorder.csv
        rows = log.rows if log is not None else 0
        r.close()
    return received, attitudes, rows


def _recorded_setpoint(m: Any) -> tuple[int, tuple[float, ...]]:
    """(stamp, values) of a setpoint the app sent: SET_ATTITUDE_TARGET (ms; rates, thrust) or
    SET_ACTUATOR_CONTROL_TARGET (µs; the 8 controls)."""
    if m.get_type() == "SET_ATTITUDE_TARGET":
        return int(m.time_boot_ms), (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust)
    return int(m.time_usec), tuple(m.controls)


def _equal_setpoints(r: MavlinkReplay, recorded: Sequence[tuple[int, tuple[float, ...]]], kind: str) -> int:
    """How many replayed setpoints that left the app equal the recorded one at the same position (float32)."""
    equal = 0
    for o, (stamp, vals) in zip((o for o in r.outs if o.sent), recorded, strict=False):
        values = (*o.values, 0.0, 0.0, 0.0, 0.0) if kind == "actuator" else o.values
        if setpoint_stamp(kind, o.t) == stamp and float32_bits(values) == float32_bits(vals):
            equal += 1
    return equal
