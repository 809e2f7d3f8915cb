"""The pieces of one control cycle that both backends share (:mod:`offboard.flight.app`,
:mod:`offboard.vehicle.mavsdk_backend`).

Each is a plain function of its inputs (no I/O): the backend calls them in order inside its ATTITUDE callback,
between its own receive path and its own send path::

    reason = pre_checks(state, att, ...)       # stale position / heartbeat, tilt: a failsafe reason or None
    out = task_step(task, pre_task, ...)       # the running task's z and η* (or the pre-task's hold)
    sp = rates_setpoint(u, rates, ...)         # --output rates: body rates [rad/s] FRD and normalised thrust
    record_figures(stats, out, ...)            # hover error, phase changes

Frames: position world NED [m]; Euler angles ZYX [rad]; body rates FRD [rad/s]; thrust ρ [N] along −z body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.output.rates import PiRateSetpoint
from offboard.output.thrust import ThrustModel
from offboard.physics.idapbc import ControlOutput
from offboard.physics.rotations import Vec3, wrap_angle
from offboard.records.log import RunStats
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.hover import HoverTask
from offboard.telemetry.state import HEARTBEAT, POSITION, Attitude, LocalPosition, TelemetryState

__all__ = ["RatesSetpoint", "pre_checks", "rates_setpoint", "record_figures", "task_step", "tilt_of"]

def tilt_of(euler: Vec3) -> float:
    """Tilt [rad] of body z from world down for ZYX Euler angles (φ, θ, ψ) [rad]: acos(cos φ cos θ)."""
    return math.acos(max(-1.0, min(1.0, math.cos(euler[0]) * math.cos(euler[1]))))


def pre_checks(state: TelemetryState, att: Attitude, max_tilt: float, task_started: bool, stats: RunStats,
               position_name: str = "LOCAL_POSITION_NED") -> str | None:
    """The checks before a cycle computes anything; returns the failsafe reason, or None to go on.

    Stale position (its own limit on the vehicle clock at the sample's time ``att.t``), no autopilot heartbeat
    for its limit, and a tilt beyond 1.5 × ``max_tilt`` [rad] once the task has started (the largest tilt is
    recorded in ``stats.max_tilt`` either way).
    """
    now = att.t
    if state.position is None or state.is_stale(POSITION, now):
        return (f"stale {position_name} ({state.age(POSITION, now) * 1e3:.0f} ms old, limit "
                f"{state.limit(POSITION) * 1e3:.0f} ms)")
    if state.is_stale(HEARTBEAT, now):
        return f"no autopilot HEARTBEAT for {state.age(HEARTBEAT, now):.1f} s (limit 3 s)"
    tilt = tilt_of(att.euler)
    stats.max_tilt = max(stats.max_tilt, tilt)
    if tilt > 1.5 * max_tilt and task_started:
        return f"tilt {math.degrees(tilt):.0f} deg beyond 1.5 x the limit {math.degrees(max_tilt):.0f}"
    return None


def task_step(task: object | None, pre_task: HoverTask | None, task_started: bool, inp: TaskInput
              ) -> TaskOutput | None:
    """The running task's output; before the task has started, the pre-task's hold (in the air before the mode
    is ours: hold where we are); None on the ground before arming (send the neutral setpoint)."""
    if task_started and task is not None:
        return task.update(inp)  # type: ignore[attr-defined]
    if pre_task is not None:
        return pre_task.update(inp)
    return None


@dataclass(frozen=True)
class RatesSetpoint:
    """SET_ATTITUDE_TARGET contents: body rates [rad/s] FRD, normalised thrust [0, 1], and whether anything was
    clipped (thrust range, rate limits, the thrust model)."""

    rates: Vec3
    thrust: float
    saturated: bool

    @property
    def values(self) -> tuple[float, float, float, float]:
        """(p, q, r, thrust): what the NaN/Inf guard checks and the CSV logs."""
        return (*self.rates, self.thrust)

    @property
    def finite(self) -> bool:
        return all(math.isfinite(v) for v in self.values)


def rates_setpoint(u: ControlOutput, rates: Vec3, now: float, out: TaskOutput, thrust_model: ThrustModel,
                   rate_model: PiRateSetpoint, max_thrust: float) -> RatesSetpoint:
    """--output rates: the law's (ρ, τ̄) as a body-rate setpoint and normalised thrust.

    ρ [N] is clipped to [0, ``max_thrust``] and normalised through the thrust model; τ̄ [N m] becomes body rates
    through the model of the autopilot's rate loop (:class:`~offboard.setpoints.PiRateSetpoint`, at vehicle time
    ``now`` [s] with measured body rates ``rates`` [rad/s]). A task's own rate setpoint (``out.body_rates``,
    identification steps) is sent as it is, and the rate-loop replica starts afresh when the torque takes over.
    """
    rho = min(max(u.thrust, 0.0), max_thrust)
    th = thrust_model.normalize(rho)
    sat = rho != u.thrust or th.saturated
    if out.body_rates is not None:
        rate_model.reset()
        body = out.body_rates
    else:
        r = rate_model.rate_setpoint(u.torque, rates, now)
        body = r.rates
        sat = sat or r.saturated
    return RatesSetpoint(body, th.normalized, sat)


def record_figures(stats: RunStats, out: TaskOutput, pos: LocalPosition, euler: Vec3, task: object | None,
                   truth: Vec3 | None, last: TaskOutput | None, now: float) -> float:
    """The run's figures for one cycle: hover error against the estimate (and the truth, when the emulator gives
    it) while a hover task holds its point, and the task's phase changes. Returns the position error [m]."""
    err = math.dist(pos.position, out.target)
    if out.hover_reached and isinstance(task, HoverTask):
        truth_err = math.dist(truth, out.target) if truth is not None else None
        stats.hover_error(err, wrap_angle(euler[2] - out.attitude[2]), truth_err)
    if last is None or last.phase != out.phase:
        stats.extra.setdefault("phases", []).append([round(now, 4), out.phase])
    return err
