"""In-flight reconfiguration as the supervisor applies it: the parameter table of the flight
(:class:`~offboard.flight.reconfigure.FlightParams`), the rules for a body changed while commanding, and the log of
every PARAM_SET (summary ``param_sets``, CSV ``param_set`` column).

An accepted set is in force from the next control step (the controller's ``set_desired``; the position loops'
feed-forward m k̄_T / m_d follows a new IDA_MASS / IDA_KT), with nothing reset. ``IDA_ATT_R/P`` read the η* of
the last step; ``IDA_ATT_Y`` is the flying task's heading (:class:`~offboard.tasks.base.Task`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from offboard.config.fly import FlyConfig
from offboard.flight.reconfigure import DesiredParamTable, FlightParams
from offboard.output.rates import rate_loop_warnings
from offboard.physics.params import DesiredPhysics, ParameterError
from offboard.physics.rotations import Vec3
from offboard.tasks.position_loop import PositionLoop

if TYPE_CHECKING:
    from offboard.flight.supervisor import FlightSupervisor

__all__ = ["MAX_PARAM_LOG", "InFlightParams"]

MAX_PARAM_LOG = 1000  # PARAM_SETs kept in the summary's param_sets (the newest)


class InFlightParams:
    """The flight's parameters and their bookkeeping (see the module docstring).

    Parameters
    ----------
    sup : FlightSupervisor
        The flight (its phase, controller, cycle, personality and messages).
    cfg : FlyConfig
    """

    def __init__(self, sup: FlightSupervisor, cfg: FlyConfig) -> None:
        self._sup = sup
        self._cfg = cfg
        self.table = FlightParams(DesiredParamTable(sup.controller.vehicle, cfg.desired), self._apply,
                                  self._live_attitude, self._heading, self._set_heading)
        self.loops: list[PositionLoop] = []  # every position loop made, to follow a new m_d / k_T_bar
        self.pending: list[dict[str, Any]] = []  # accepted sets waiting for their first control step
        self.last_step_t = math.nan  # vehicle time [s] of the last control step (CSV row)
        self.apply_warnings: list[str] = []  # rate-loop warnings of the body just applied, for the GCS

    def register(self, loop: PositionLoop) -> PositionLoop:
        """A new position loop follows every later set."""
        self.loops.append(loop)
        return loop

    def first_step(self, t: float) -> str:
        """The control step at vehicle time ``t`` [s] is written: the ids of the sets first in force in it."""
        names = ""
        if self.pending:  # this step is the first one with the new law
            names = ";".join(e["name"] for e in self.pending)
            for e in self.pending:
                e["first_step_t"] = round(t, 6)
            self.pending.clear()
        self.last_step_t = t
        return names

    def logged(self, entry: dict[str, Any]) -> None:
        """One PARAM_SET answered (``entry``: name, requested, type, accepted, value, reason, t)."""
        entry["last_step_t"] = None if math.isnan(self.last_step_t) else round(self.last_step_t, 6)
        entry["first_step_t"] = None
        sets = self._sup.stats.extra.setdefault("param_sets", [])
        sets.append(entry)
        del sets[:-MAX_PARAM_LOG]  # a flood of PARAM_SETs must not grow the summary without bound
        if entry["accepted"]:
            self.pending.append(entry)

    def _apply(self, desired: DesiredPhysics) -> None:
        """Put an accepted desired body in force for the next control step (raises ParameterError: refused)."""
        self._check_in_flight(desired)
        sup = self._sup
        sup.controller.set_desired(desired)
        m = self._cfg.airframe.mass
        for loop in self.loops:
            loop.ff = m * desired.damping_thrust / desired.mass
        if sup.personality is not None:
            for wng in rate_loop_warnings(desired, self._cfg.airframe.rate_rise_times(sup.personality.name)):
                sup.say(f"warning: {wng.message}")
                self.apply_warnings.append(wng.message)

    def _check_in_flight(self, desired: DesiredPhysics) -> None:
        """Extra rules for a body changed while the app commands the vehicle (raises ParameterError: refused).

        On the ground a body the vehicle cannot realise is only warned about; in flight a mistyped value must not
        take effect: refused are a rotational body faster than the autopilot's rate loop (``--output rates``), a
        desired mass outside 0.2–5 × the vehicle's, and a thrust-axis pole k̄_T / m_d faster than 1 / (2 T_m).
        """
        sup = self._sup
        if sup.phase not in ("streaming", "active"):
            return
        af = self._cfg.airframe
        if not 0.2 * af.mass <= desired.mass <= 5.0 * af.mass:
            raise ParameterError(f"in flight m_d must stay within 0.2..5 x the vehicle's {af.mass:g} kg, got "
                                 f"{desired.mass:g} kg (change it on the ground in the desired-physics file)")
        tm = af.motor_time_constant
        if tm > 0.0 and desired.damping_thrust / desired.mass > 0.5 / tm:
            raise ParameterError(f"in flight k_T_bar / m_d = {desired.damping_thrust / desired.mass:g} 1/s is "
                                 f"faster than the rotors (limit 1/(2 T_m) = {0.5 / tm:g} 1/s)")
        if self._cfg.options.output == "rates" and sup.personality is not None:
            w = rate_loop_warnings(desired, af.rate_rise_times(sup.personality.name))
            if w:
                raise ParameterError(f"in flight: {w[0].message}")

    def _live_attitude(self) -> Vec3 | None:
        rec = self._sup.last_record
        return rec.attitude_sp if rec is not None else None

    def _heading(self) -> float | None:
        cycle = self._sup.cycle
        task = cycle.flying if cycle is not None else None
        return task.heading if task is not None else None

    def _set_heading(self, yaw: float) -> str:
        cycle = self._sup.cycle
        task = cycle.flying if cycle is not None else None
        if task is None:
            return "IDA_ATT_Y: no task is flying yet; set it once the task runs"
        return task.set_heading(yaw)
