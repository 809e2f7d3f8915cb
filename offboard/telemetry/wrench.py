"""Wrench sources: the external wrench (f_e [N] world NED, τ_e [N m] body FRD) fed to the law's (38) and (8).

One interface (:class:`WrenchSource`), three sources (``--wrench``):

* :class:`NoWrench` — zeros (the law then multiplies contact torques by N J⁻¹, docs/observer.md).
* :class:`SensorWrench` — the tool's force/torque sensor (DEBUG_FLOAT_ARRAY ``FT_SENSOR``) moved from the tool
  tip to the CoG (paper eq. 46); a stale or missing reading is a failsafe.
* :class:`ObserverWrench` — two momentum observers (:class:`~offboard.physics.observer.WrenchObserver`): the force
  updated at every new position sample (its velocity's own time), the torque at every ATTITUDE. The applied
  thrust and torque are the commands sent (actuator output) or the motor outputs the autopilot reports
  (:attr:`TelemetryState.motors`), both through the rotors' first-order lag; stale reports reset the observers.
  The bias is calibrated in free hover; the estimate feeds the law only once calibrated and while valid.

Every source also reports the sensor reading when there is one (logged beside the estimate) and the contact
normal force (world z, the ceiling pushes down) the slide task uses. No I/O: messages for the user are queued
in ``notes``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from offboard.physics.observer import ObserverParams, WrenchEstimate, WrenchObserver
from offboard.physics.params import VehicleParams
from offboard.physics.rotations import Vec3, rotation_matrix
from offboard.tasks.base import TaskOutput
from offboard.telemetry.motors import WrenchLag
from offboard.telemetry.state import WRENCH, Attitude, TelemetryState, tool_wrench_to_cog

__all__ = ["NoWrench", "ObserverWrench", "SensorWrench", "WrenchReading", "WrenchSource"]

ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(slots=True)
class WrenchReading:
    """What a wrench source gives one cycle.

    Attributes
    ----------
    force, torque : Vec3
        f_e [N] world NED and τ_e [N m] body FRD fed to the law (zeros when unknown).
    contact_force : float or None
        Normal contact force [N] (world z) for contact detection, None when nothing measures it.
    sensor : (Vec3, Vec3) or None
        The FT sensor's reading moved to the CoG (f world, τ body), when a fresh one exists (logged).
    estimate : (Vec3, Vec3, bool) or None
        The observer's raw estimate (f̂_e world, τ̂_e body) and its validity (observer only, logged).
    used : bool
        The observer's estimate was fed to the law.
    """

    force: Vec3
    torque: Vec3
    contact_force: float | None = None
    sensor: tuple[Vec3, Vec3] | None = None
    estimate: tuple[Vec3, Vec3, bool] | None = None
    used: bool = False


class WrenchSource(Protocol):
    """What the control cycle needs of a wrench source (``uses_commands``: it wants :meth:`commanded`)."""

    name: str
    notes: list[str]
    uses_commands: bool
    measures_torque: bool  # the torque it reads is measured (not zeros, not estimated from the commands)

    def read(self, att: Attitude, state: TelemetryState, tool_offset: Vec3) -> WrenchReading | str:
        """This cycle's wrench at vehicle time ``att.t``; a str is a failsafe reason."""
        ...

    def after_task(self, now: float, out: TaskOutput) -> None:
        """The task's output of this cycle (bias calibration starts in free hover)."""
        ...

    def commanded(self, applied: tuple[float, Vec3] | None) -> None:
        """The (ρ, τ̄) the command just sent makes the vehicle apply (actuator output), held until the next."""
        ...


def _sensor(state: TelemetryState, att: Attitude, tool_offset: Vec3) -> tuple[Vec3, Vec3] | None:
    """The fresh FT reading moved to the CoG (f_e world NED [N], τ_e body FRD [N m]), or None."""
    w = state.wrench
    if w is None or state.is_stale(WRENCH, att.t):
        return None
    return tool_wrench_to_cog(w.force, w.torque, tool_offset, rotation_matrix(att.euler))


class NoWrench:
    """``--wrench none``: zeros to the law; a sensor reading, when there is one, is logged and detects contact."""

    name = "none"
    uses_commands = False
    measures_torque = False

    def __init__(self) -> None:
        self.notes: list[str] = []

    def read(self, att: Attitude, state: TelemetryState, tool_offset: Vec3) -> WrenchReading:
        ft = _sensor(state, att, tool_offset)
        return WrenchReading(ZERO, ZERO, ft[0][2] if ft is not None else None, ft)

    def after_task(self, now: float, out: TaskOutput) -> None:
        return None

    def commanded(self, applied: tuple[float, Vec3] | None) -> None:
        return None


class SensorWrench(NoWrench):
    """``--wrench sensor``: the tool's FT sensor, at the CoG, fed to the law; stale or missing is a failsafe."""

    name = "sensor"
    measures_torque = True

    def read(self, att: Attitude, state: TelemetryState, tool_offset: Vec3) -> WrenchReading | str:
        if state.wrench is None or state.is_stale(WRENCH, att.t):
            return f"stale force/torque sensor ({state.age(WRENCH, att.t) * 1e3:.0f} ms old)"
        ft = _sensor(state, att, tool_offset)
        assert ft is not None
        return WrenchReading(ft[0], ft[1], ft[0][2], ft)


class ObserverWrench:
    """``--wrench observer`` (see the module docstring).

    Parameters
    ----------
    vehicle : VehicleParams
    params : ObserverParams
    motor_time_constant : float
        T_m [s] of the rotors' first-order lag applied to the commanded or reported wrench.
    motor_limit : float
        Age [s] beyond which a motor report is stale (rates output; the commands are always fresh).
    from_commands : bool
        The applied wrench is the one commanded (actuator output) rather than the reported motor outputs.
    calibration : float
        Length [s] of the bias calibration in free hover.
    """

    name = "observer"
    measures_torque = False

    def __init__(self, vehicle: VehicleParams, params: ObserverParams, motor_time_constant: float,
                 motor_limit: float, from_commands: bool, calibration: float) -> None:
        self.observer_f = WrenchObserver(vehicle, params)
        self.observer_t = WrenchObserver(vehicle, params)
        self._lag_f = WrenchLag(motor_time_constant)
        self._lag_t = WrenchLag(motor_time_constant)
        self.motor_limit = float(motor_limit)
        self.from_commands = bool(from_commands)
        self.uses_commands = self.from_commands
        self.calibration_s = float(calibration)
        self._commanded: tuple[float, Vec3] | None = None
        self._pos_t = math.nan
        self._est_f = self._est_t = WrenchEstimate(ZERO, ZERO, False)
        self.calibration = "pending"  # pending -> running -> done | failed
        self._cal_t0 = math.nan
        self.bias: dict[str, object] | None = None
        self.notes: list[str] = []

    def _held(self, now: float, state: TelemetryState) -> tuple[float, Vec3] | None:
        if self.from_commands:
            return self._commanded
        m = state.motors
        if m is None or abs(now - m.t) > self.motor_limit:
            return None  # stale motor reports: the observers reset (invalid until they re-converge)
        return (m.thrust, m.torque)

    def read(self, att: Attitude, state: TelemetryState, tool_offset: Vec3) -> WrenchReading:
        now, euler, rates = att.t, att.euler, att.rates
        pos = state.position
        assert pos is not None
        held = self._held(now, state)
        if held is None:
            thrust, torque = math.nan, (math.nan, math.nan, math.nan)
            self._lag_f.reset()
            self._lag_t.reset()
        else:
            thrust, torque = held
        R = rotation_matrix(euler)
        bz = (R[0][2], R[1][2], R[2][2])
        if pos.t != self._pos_t:
            self._pos_t = pos.t
            th, tq = (thrust, torque) if held is None else self._lag_f.update(pos.t, thrust, torque)
            self._est_f = self.observer_f.update(pos.t, pos.velocity, rates, bz, th, tq)
        th, tq = (thrust, torque) if held is None else self._lag_t.update(now, thrust, torque)
        self._est_t = self.observer_t.update(now, pos.velocity, rates, bz, th, tq)
        ef, et = self._est_f, self._est_t
        used = self.calibration == "done" and ef.valid and et.valid
        fe, te = (ef.force, et.torque) if used else (ZERO, ZERO)
        ft = _sensor(state, att, tool_offset)  # only logged beside the estimate
        return WrenchReading(fe, te, fe[2] if used else None, ft, (ef.force, et.torque, ef.valid and et.valid),
                             used)

    def after_task(self, now: float, out: TaskOutput) -> None:
        """Bias calibration: from the first cycle holding the hover point (slide: the approach) for the set time."""
        if self.calibration == "pending" and out.hover_reached and not out.in_contact:
            self.observer_f.start_bias_calibration()
            self.observer_t.start_bias_calibration()
            self.calibration, self._cal_t0 = "running", now
            self.notes.append(f"observer: bias calibration for {self.calibration_s:g} s (phase {out.phase})")
        elif self.calibration == "running" and (now - self._cal_t0 >= self.calibration_s or out.in_contact):
            try:
                bf, _ = self.observer_f.finish_bias_calibration()
                _, bt = self.observer_t.finish_bias_calibration()
            except RuntimeError as exc:
                self.calibration = "failed"
                self.notes.append(f"warning: observer {exc}; the estimate will not be used (zeros fed to (38)/(8))")
                return
            self.calibration = "done"
            self.bias = {"force_world_n": list(bf), "torque_body_nm": list(bt),
                         "seconds": round(now - self._cal_t0, 3)}
            self.notes.append(f"observer: bias f {tuple(round(v, 3) for v in bf)} N (world), "
                              f"tau {tuple(round(v, 4) for v in bt)} N m (body); estimate in use")

    def commanded(self, applied: tuple[float, Vec3] | None) -> None:
        if self.from_commands and applied is not None:
            self._commanded = applied
