"""One control cycle, pure: a sample and the telemetry in, a :class:`CycleRecord` (with its setpoint), a neutral
:class:`Setpoint` or a :class:`Failsafe` out. No I/O, no clock, no event loop.

Per ATTITUDE sample, in order (docs/architecture.md draws it)::

    pre-checks (stale position, heartbeat, tilt) ─► wrench source (none / sensor / observer)
    ─► task (z, η*; the pre-task's hold before the task starts; None → neutral setpoint on the ground)
    ─► IDA-PBC law ─► Euler guard band ─► output adapter (rates / actuator / ideal) ─► NaN/Inf guard ─► record

Every backend's supervisor (:mod:`offboard.flight.supervisor`) and the simulator's closed loop
(:mod:`sim.closed_loop`) run exactly this. Frames: position world NED [m]; Euler angles ZYX [rad]; body rates FRD
[rad/s]; thrust ρ [N] along −z body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.output.adapters import OutputAdapter, OutputRefusedError, Setpoint
from offboard.physics.idapbc import ControlOutput, IdaPbcController
from offboard.physics.rotations import Vec3
from offboard.records.record import CycleRecord
from offboard.tasks.base import Task, TaskInput
from offboard.telemetry.state import HEARTBEAT, POSITION, Attitude, TelemetryState
from offboard.telemetry.wrench import WrenchSource

_isfinite = math.isfinite

__all__ = ["ControlCycle", "Failsafe", "tilt_of"]


def tilt_of(euler: Vec3) -> float:
    """Tilt [rad] of body z from world down for ZYX Euler angles (φ, θ, ψ) [rad]: acos(cos φ cos θ)."""
    return math.acos(max(-1.0, min(1.0, math.cos(euler[0]) * math.cos(euler[1]))))


@dataclass(frozen=True, slots=True)
class Failsafe:
    """The cycle refuses to command: stop at once and hand the vehicle to the autopilot (``reason`` says why)."""

    reason: str


class ControlCycle:
    """The control cycle (see the module docstring).

    Parameters
    ----------
    controller : IdaPbcController
        The law; its desired body may be swapped between two steps (in-flight reconfiguration).
    output : OutputAdapter
    wrench : WrenchSource
    max_tilt : float
        Tilt [rad] the tasks keep; beyond 1.5 × it, once the task has started, the cycle fails safe.
    tool_offset : Vec3
        Tool tip relative to the CoG [m] body FRD (the FT sensor's reading is moved from it).
    position_name : str
        How the position source is named in failsafe reasons (``LOCAL_POSITION_NED``, ``position_velocity_ned``).

    Attributes
    ----------
    task : Task or None
        The task, flown once :meth:`start_task` has been called.
    pre_task : Task or None
        Flown before the task starts (in the air before the mode is ours: hold where we are).
    max_tilt_seen : float
        Largest tilt [rad] of any sample seen.
    last_output : ControlOutput or None
        The law's output at the last step (None when that step ended before the law), e.g. for τ of (40), which
        the record does not hold.
    """

    def __init__(self, controller: IdaPbcController, output: OutputAdapter, wrench: WrenchSource, *,
                 max_tilt: float, tool_offset: Vec3 = (0.0, 0.0, 0.0),
                 position_name: str = "LOCAL_POSITION_NED") -> None:
        self.controller = controller
        self.output = output
        self.wrench = wrench
        self.max_tilt = float(max_tilt)
        self.tool_offset = tool_offset
        self.position_name = position_name
        self.task: Task | None = None
        self.pre_task: Task | None = None
        self.task_started = False
        self.max_tilt_seen = 0.0
        self._cos_seen = 1.0  # cos of max_tilt_seen
        limit = 1.5 * self.max_tilt  # [rad]; at or beyond π no attitude exceeds it
        self._cos_limit = math.cos(limit) if limit < math.pi else -2.0
        self.last_output: ControlOutput | None = None

    @property
    def flying(self) -> Task | None:
        """The task flying now: the task once started, else the pre-task (None on the ground before arming)."""
        return self.task if self.task_started else self.pre_task

    def start_task(self) -> None:
        """From the next step on the task flies (the pre-task, if any, is left)."""
        self.task_started = True

    def _pre_checks(self, att: Attitude, state: TelemetryState) -> str | None:
        e, w = att.euler, att.rates
        if not (_isfinite(att.t) and _isfinite(e[0]) and _isfinite(e[1]) and _isfinite(e[2]) and _isfinite(w[0])
                and _isfinite(w[1]) and _isfinite(w[2])):  # the state refuses these; never trust that it did
            return f"non-finite ATTITUDE (t {att.t}, euler {e}, rates {w})"
        now = att.t
        if state.position is None or state.is_stale(POSITION, now):
            return (f"stale {self.position_name} ({state.age(POSITION, now) * 1e3:.0f} ms old, limit "
                    f"{state.limit(POSITION) * 1e3:.0f} ms)")
        if state.is_stale(HEARTBEAT, now):
            return f"no autopilot HEARTBEAT for {state.age(HEARTBEAT, now):.1f} s (limit 3 s)"
        euler = att.euler
        # tilt_of compared through its cosine (acos is decreasing): acos only for a new largest tilt or a failsafe
        c = math.cos(euler[0]) * math.cos(euler[1])
        if c < self._cos_seen:
            self._cos_seen = c
            self.max_tilt_seen = math.acos(max(-1.0, min(1.0, c)))
        if c < self._cos_limit and self.task_started:
            tilt = math.acos(max(-1.0, min(1.0, c)))
            return f"tilt {math.degrees(tilt):.0f} deg beyond 1.5 x the limit {math.degrees(self.max_tilt):.0f}"
        return None

    def step(self, att: Attitude, state: TelemetryState, record: bool = True) -> CycleRecord | Setpoint | Failsafe:
        """One cycle for the ATTITUDE sample ``att`` with the latest telemetry ``state``.

        Returns the cycle's record (its ``setpoint`` values are what to send, always finite), the neutral setpoint
        (on the ground before the task), or a failsafe. With ``record=False`` (a caller with no sinks, such as the
        simulator's closed loop) the task's setpoint itself is returned instead of its record (``neutral`` False),
        the law's output being :attr:`last_output`. Raises what the law raises on bad input
        (:class:`~offboard.physics.idapbc.ControllerInputError`, ``ParameterError``, ``SetpointError``): the
        supervisor fails safe on those too.
        """
        self.last_output = None
        reason = self._pre_checks(att, state)
        if reason is not None:
            return Failsafe(reason)
        now = att.t
        pos = state.position
        assert pos is not None
        wrench = self.wrench
        output = self.output
        w = wrench.read(att, state, self.tool_offset)
        if isinstance(w, str):
            return Failsafe(w)
        euler, rates = att.euler, att.rates
        started = self.task_started
        task = self.task if started else self.pre_task  # self.flying
        if task is None:  # pre-arm streaming on the ground: neutral setpoint (zero rates, zero thrust)
            sp = output.neutral(now)
            if wrench.uses_commands:
                wrench.commanded(output.applied(sp))
            return sp
        position, velocity = pos.position, pos.velocity
        out = task.update(TaskInput(now, position, velocity, euler, w.contact_force, state.landed, rates))
        if started:
            wrench.after_task(now, out)
        eta = out.attitude
        controller = self.controller
        controller.set_attitude(eta)  # η* changes every cycle (~1 µs, gains kept)
        u = self.last_output = controller.step(position, velocity, euler, rates, w.force, w.torque, out.z)
        # ControlOutput's fields in one unpacking (a NamedTuple's attribute lookups cost ~0.2 µs for the nine)
        thrust, torque, _, _, hamiltonian, kinetic, potential, power_z, power_ext, dissipation, in_guard = u
        if in_guard:
            return Failsafe(f"attitude pitch {math.degrees(euler[1]):.0f} deg in the Euler guard band (Remark 2)")
        try:
            sp = output.convert(u, rates, now, out, w.torque if wrench.measures_torque else None)
        except OutputRefusedError as exc:
            return Failsafe(str(exc))
        if wrench.uses_commands:
            wrench.commanded(output.applied(sp))
        if not sp.finite:
            return Failsafe(f"non-finite setpoint {sp.values} refused")
        if not record:
            return sp
        est = w.estimate
        ws = state.wrench
        return CycleRecord(
            now, out.phase, position, velocity, euler, rates, out.target, eta, out.z, w.force, w.torque,
            thrust, torque, sp.values, sp.saturated, hamiltonian, kinetic, potential, power_z, power_ext,
            dissipation, math.nan, out.in_contact,
            (*est[0], *est[1], est[2], w.used) if est is not None else None, w.sensor,
            # param_set, hover_reached, done, reason, contact_force, sources (positional: ~0.2 µs less than keywords)
            "", out.hover_reached, out.done, out.reason, w.contact_force,
            (att.src, pos.src, ws.src if ws is not None else None),
        )
