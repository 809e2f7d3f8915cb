"""Output adapters: the law's (ρ [N], τ̄ [N m] body FRD) as the setpoint one output path sends.

One interface (:class:`OutputAdapter`), three paths:

* :class:`RatesOutput` — ``--output rates``: SET_ATTITUDE_TARGET body rates [rad/s] FRD and normalised thrust,
  through the thrust model and the model of the autopilot's rate loop (:mod:`offboard.output.rates`).
* :class:`ActuatorOutput` — ``--output actuator``: normalised torques and thrust through the vehicle's mixer
  geometry, optionally with the motor-lag lead (:mod:`offboard.output.motor_lead`).
* :class:`IdealOutput` — ρ and τ̄ as they are, for a plant that applies them directly (the paper's simulations).

Adapters compute; they never send. A :class:`Setpoint` leaves the control cycle only when all its values are
finite (the cycle checks).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from offboard.output.actuator import ActuatorMixer, ActuatorSetpoint
from offboard.output.motor_lead import MotorLagCompensator
from offboard.output.rates import PiRateSetpoint, TorqueTrim
from offboard.output.thrust import ThrustModel
from offboard.physics.idapbc import ControlOutput
from offboard.physics.rotations import Vec3
from offboard.tasks.base import TaskOutput

__all__ = ["ActuatorOutput", "IdealOutput", "OutputAdapter", "OutputRefusedError", "RatesOutput", "Setpoint",
           "allocate"]

_ZERO: Vec3 = (0.0, 0.0, 0.0)  # the external torque [N m] the law takes without a wrench source


@dataclass(slots=True)
class Setpoint:
    """One setpoint for the vehicle.

    Attributes
    ----------
    kind : str
        ``"rates"``: (p, q, r) [rad/s] body FRD and thrust [0, 1]; ``"actuator"``: normalised (roll, pitch, yaw,
        thrust) controls; ``"ideal"``: (ρ [N], τ̄_x, τ̄_y, τ̄_z [N m] body FRD).
    t : float
        Vehicle time [s] of the sample it answers (the message's time stamp).
    values : tuple of 4 floats
    saturated : bool
        Something was clipped (thrust range, rate limits, mixer authority).
    neutral : bool
        The pre-arm neutral setpoint (zero rates or controls, zero thrust).
    """

    kind: str
    t: float
    values: tuple[float, float, float, float]
    saturated: bool = False
    neutral: bool = False

    @property
    def finite(self) -> bool:
        """All values are finite (what may leave the app)."""
        v0, v1, v2, v3 = self.values
        # x − x is 0 for a finite x and NaN for ±inf or NaN: one expression, no calls
        return v0 - v0 == 0.0 and v1 - v1 == 0.0 and v2 - v2 == 0.0 and v3 - v3 == 0.0


class OutputRefusedError(Exception):
    """The adapter cannot express what the task asks (the cycle fails safe with this reason)."""


class OutputAdapter(Protocol):
    """What the control cycle needs of an output path."""

    kind: str

    def convert(self, u: ControlOutput, rates: Vec3, now: float, out: TaskOutput,
                external_torque: Vec3 | None = None) -> Setpoint:
        """The setpoint for the law's output ``u`` at vehicle time ``now`` [s], body rates ``rates`` [rad/s] FRD;
        ``external_torque`` [N m] body FRD when the wrench source measures it (else None).

        Raises :class:`OutputRefusedError` when the task asks for something this path cannot send."""
        ...

    def neutral(self, now: float) -> Setpoint:
        """The neutral setpoint (streamed on the ground before arming); resets any internal state."""
        ...

    def applied(self, sp: Setpoint) -> tuple[float, Vec3] | None:
        """The (ρ [N], τ̄ [N m]) the vehicle will apply for ``sp`` when this path knows it (actuator); else None."""
        ...


class RatesOutput:
    """``--output rates``: ρ [N] clipped to [0, ``max_thrust``] and normalised by the thrust model; τ̄ [N m] as
    body rates through the rate-loop replica; a task's own body rates (identification) are sent as they are.

    Parameters
    ----------
    thrust_model : ThrustModel
    rate_model : PiRateSetpoint
    max_thrust : float
        Largest total thrust [N] commanded.
    trim : TorqueTrim or None
        The steady-torque trim, used in the cycles that give the measured external torque (and in every cycle
        with ``free_flight``).
    free_flight : bool
        No wrench source (``--wrench none``): the trim takes the external torque as zero, as the law does; the
        rate conversion keeps its free-flight prediction.
    """

    kind = "rates"

    def __init__(self, thrust_model: ThrustModel, rate_model: PiRateSetpoint, max_thrust: float,
                 trim: TorqueTrim | None = None, free_flight: bool = False) -> None:
        self.thrust_model = thrust_model
        self.rate_model = rate_model
        self.max_thrust = float(max_thrust)
        self.trim = trim
        self.free_flight = free_flight
        self._clipped = False  # the last rate setpoint was clipped

    def convert(self, u: ControlOutput, rates: Vec3, now: float, out: TaskOutput,
                external_torque: Vec3 | None = None) -> Setpoint:
        thrust, torque = u[0], u[1]  # ControlOutput's thrust ρ [N], τ̄ [N m]
        mt = self.max_thrust
        rho = 0.0 if thrust < 0.0 else thrust  # min(max(ρ, 0), max_thrust), as the builtins compare
        rho = mt if mt < rho else rho
        x, th_sat = self.thrust_model.command(rho)
        sat = rho != thrust or th_sat
        trim = self.trim
        body = out.body_rates
        if body is not None:
            self.rate_model.reset()
            if trim is not None:
                trim.reset()
            self.rate_model.record(now, body)
            return Setpoint(self.kind, now, (body[0], body[1], body[2], x), sat)
        if trim is not None:
            if external_torque is not None:
                torque = trim.step(now, torque, rates, external_torque, hold=self._clipped)
            elif self.free_flight:
                torque = trim.step(now, torque, rates, _ZERO, hold=self._clipped)
            else:
                trim.reset()
        o0, o1, o2, q0, q1, q2 = self.rate_model.rate_values(torque, rates, now, external_torque)
        clipped = q0 - o0 != 0.0 or q1 - o1 != 0.0 or q2 - o2 != 0.0  # RateSetpoint.saturated
        self._clipped = clipped
        return Setpoint(self.kind, now, (o0, o1, o2, x), sat or clipped)

    def neutral(self, now: float) -> Setpoint:
        self.rate_model.reset()
        if self.trim is not None:
            self.trim.reset()
        return Setpoint(self.kind, now, (0.0, 0.0, 0.0, 0.0), neutral=True)

    def applied(self, sp: Setpoint) -> tuple[float, Vec3] | None:
        return None


def allocate(mixer: ActuatorMixer, lead: MotorLagCompensator | None, rho: float, torque: Vec3,
             now: float) -> tuple[ActuatorSetpoint, bool]:
    """Thrust ``rho`` [N] and body torque ``torque`` [N m, FRD] allocated on the rotors by ``mixer``, through the
    motor-lag ``lead`` when there is one: the request's own saturation judged first, the lead stepped at ``now``
    [s], its output allocated, and what the rotors were given committed back to the lead (impulse-conserving).

    Returns
    -------
    (ActuatorSetpoint, bool)
        The allocation, and whether the lead clamped its output this step.
    """
    if lead is None:
        return mixer.normalize(rho, torque), False
    beyond = mixer.normalize(rho, torque).saturated  # the request itself beyond authority?
    step = lead.step(now, torque)
    a = mixer.normalize(rho, step.torque)
    lead.commit(a.torque, beyond)
    return a, bool(step.clamped)


class ActuatorOutput:
    """``--output actuator``: normalised controls from the vehicle's mixer geometry, with the optional motor-lag
    lead (impulse-conserving; its clamping is counted in :attr:`lead_clamped`).

    Parameters
    ----------
    mixer : ActuatorMixer
    max_thrust : float
        Largest total thrust [N] commanded.
    lead : MotorLagCompensator or None
    """

    kind = "actuator"

    def __init__(self, mixer: ActuatorMixer, max_thrust: float, lead: MotorLagCompensator | None = None) -> None:
        self.mixer = mixer
        self.max_thrust = float(max_thrust)
        self.lead = lead
        self.lead_clamped = 0

    def convert(self, u: ControlOutput, rates: Vec3, now: float, out: TaskOutput,
                external_torque: Vec3 | None = None) -> Setpoint:
        rho = min(max(u.thrust, 0.0), self.max_thrust)
        sat = rho != u.thrust
        if out.body_rates is not None:
            raise OutputRefusedError(f"task {out.phase} asks for body rates, which --output actuator cannot send")
        a, clamped = allocate(self.mixer, self.lead, rho, u.torque, now)
        self.lead_clamped += clamped
        c = a.controls
        return Setpoint(self.kind, now, (c[0], c[1], c[2], c[3]), sat or a.saturated)

    def neutral(self, now: float) -> Setpoint:
        return Setpoint(self.kind, now, (0.0, 0.0, 0.0, 0.0), neutral=True)

    def applied(self, sp: Setpoint) -> tuple[float, Vec3] | None:
        if sp.neutral:
            return (0.0, (0.0, 0.0, 0.0))  # zero controls: motors at zero thrust
        return self.mixer.wrench(sp.values) if sp.finite else None


class IdealOutput:
    """ρ [N] and τ̄ [N m] body FRD as the law gives them, for an ideal actuator (the paper's simulations)."""

    kind = "ideal"

    def convert(self, u: ControlOutput, rates: Vec3, now: float, out: TaskOutput,
                external_torque: Vec3 | None = None) -> Setpoint:
        t = u.torque
        return Setpoint(self.kind, now, (u.thrust, t[0], t[1], t[2]))

    def neutral(self, now: float) -> Setpoint:
        return Setpoint(self.kind, now, (0.0, 0.0, 0.0, 0.0), neutral=True)

    def applied(self, sp: Setpoint) -> tuple[float, Vec3] | None:
        v = sp.values
        return (v[0], (v[1], v[2], v[3])) if sp.finite else None
