"""The two output paths that reach PX4's allocator or motors straight (PX4 ≥ 1.14, over its Zenoh bridge).

* :class:`TorqueOutput` — ``--output torque``: ``vehicle_torque_setpoint`` + ``vehicle_thrust_setpoint``
  (``offboard_control_mode.thrust_and_torque``): PX4's rate controller is bypassed and its control allocator takes
  the normalised torque and thrust. The normalisation is the inverse of PX4's own mix
  (:mod:`offboard.output.px4_allocator`), so that the torque [N m] asked is the torque the rotors deliver.
* :class:`MotorsOutput` — ``--output motors``: ``actuator_motors`` (``offboard_control_mode.direct_actuator``):
  the app's own allocation, per-motor thrust fractions in PX4's actuator order.

Both allocate the law's (ρ [N], τ̄ [N m] body FRD) on the vehicle file's rotors first
(:class:`~offboard.output.actuator.ActuatorMixer`: roll/pitch keep priority, then collective thrust, yaw last;
every reduction reported as saturation), optionally through the impulse-conserving motor-lag lead
(:mod:`offboard.output.motor_lead`). The setpoint's values:

* ``"torque"``: (τx, τy, τz) normalised, body FRD, and the thrust fraction in [0, 1] (sent as z = −thrust);
* ``"motors"``: the four motor thrust fractions in [0, 1], PX4's actuator order (``CA_ROTOR<i>``).
"""

from __future__ import annotations

from offboard.output.actuator import ActuatorMixer, ActuatorSetpoint
from offboard.output.adapters import OutputRefusedError, Setpoint, allocate
from offboard.output.motor_lead import MotorLagCompensator
from offboard.output.px4_allocator import Px4Mix
from offboard.physics.idapbc import ControlOutput
from offboard.physics.rotations import Vec3
from offboard.tasks.base import TaskOutput

__all__ = ["MotorsOutput", "TorqueOutput"]

_TORQUE_LIMIT = 1.0  # PX4's normalised torque range is [-1, 1]


class _AllocatedOutput:
    """What both paths share: the wrench allocated on the vehicle's rotors (with the lead), as thrust fractions."""

    kind = ""

    def __init__(self, mixer: ActuatorMixer, px4: Px4Mix, max_thrust: float,
                 lead: MotorLagCompensator | None = None, damping: Vec3 = (0.0, 0.0, 0.0),
                 gain: Vec3 = (1.0, 1.0, 1.0)) -> None:
        self.mixer = mixer
        self.damping = damping
        self.gain = gain
        self.px4 = px4
        self.max_thrust = float(max_thrust)
        self.lead = lead
        self.lead_clamped = 0
        self._applied: tuple[tuple[float, float, float, float], tuple[float, Vec3]] | None = None

    def _allocate(self, u: ControlOutput, rates: Vec3, out: TaskOutput, now: float) -> tuple[ActuatorSetpoint, bool]:
        rho = min(max(u.thrust, 0.0), self.max_thrust)
        sat = rho != u.thrust
        if out.body_rates is not None:
            raise OutputRefusedError(f"task {out.phase} asks for body rates, which --output {self.kind} cannot send")
        d, g, t = self.damping, self.gain, u.torque
        # what the rotors must give for the body to get τ̄: the body's own damping added back, the measured gain out
        torque = ((t[0] + d[0] * rates[0]) / g[0], (t[1] + d[1] * rates[1]) / g[1], (t[2] + d[2] * rates[2]) / g[2])
        a, clamped = allocate(self.mixer, self.lead, rho, torque, now)
        self.lead_clamped += clamped
        return a, sat or a.saturated

    def _fractions(self, a: ActuatorSetpoint) -> tuple[float, ...]:
        """Per-motor thrust fractions (vehicle-file order): what PX4's allocator outputs are (before THR_MDL_FAC)."""
        tm = self.mixer.thrust_model
        return tuple(tm.command_to_fraction(x) for x in a.motors)

    def _setpoint(self, now: float, values: tuple[float, float, float, float], a: ActuatorSetpoint,
                  sat: bool) -> Setpoint:
        sp = Setpoint(self.kind, now, values, sat)
        self._applied = (values, (a.thrust, a.torque))
        return sp

    def neutral(self, now: float) -> Setpoint:
        if self.lead is not None:
            self.lead.reset()
        self._applied = None
        return Setpoint(self.kind, now, (0.0, 0.0, 0.0, 0.0), neutral=True)

    def applied(self, sp: Setpoint) -> tuple[float, Vec3] | None:
        """The (ρ [N], τ̄ [N m] body FRD) the rotors will apply for ``sp`` (the last one this adapter made)."""
        if sp.neutral:
            return (0.0, (0.0, 0.0, 0.0))
        if self._applied is not None and self._applied[0] == sp.values:
            return self._applied[1]
        return None


class TorqueOutput(_AllocatedOutput):
    """``--output torque``: normalised torque and thrust for PX4's allocator (see the module docstring).

    Parameters
    ----------
    mixer : ActuatorMixer
        The vehicle file's rotors.
    px4 : Px4Mix
        PX4's allocator, from its ``CA_ROTOR*`` parameters.
    max_thrust : float
        Largest total thrust [N] commanded.
    lead : MotorLagCompensator or None
    damping : Vec3
        The body's angular damping [N m s/rad] (vehicle file), added back as d ∘ ω.
    gain : Vec3
        Torque delivered per torque asked (vehicle file's ``[torque_path] gain``).
    """

    kind = "torque"

    def convert(self, u: ControlOutput, rates: Vec3, now: float, out: TaskOutput,
                external_torque: Vec3 | None = None) -> Setpoint:
        a, sat = self._allocate(u, rates, out, now)
        c = self.px4.controls(self._fractions(a))
        if max(abs(c[0]), abs(c[1]), abs(c[2])) > _TORQUE_LIMIT:
            sat = True  # beyond PX4's normalised range: PX4 may clip it (never seen while the fractions fit)
        return self._setpoint(now, (c[0], c[1], c[2], min(max(c[3], 0.0), 1.0)), a, sat)


class MotorsOutput(_AllocatedOutput):
    """``--output motors``: per-motor thrust fractions in PX4's actuator order (see the module docstring).

    Parameters are those of :class:`TorqueOutput`.
    """

    kind = "motors"

    def convert(self, u: ControlOutput, rates: Vec3, now: float, out: TaskOutput,
                external_torque: Vec3 | None = None) -> Setpoint:
        a, sat = self._allocate(u, rates, out, now)
        f = self.px4.px4_order(self._fractions(a))
        return self._setpoint(now, f, a, sat)
