"""How a flight's control cycle is put together from its configuration: the output adapter (rates or actuator,
with the thrust model and the rate-loop replica of the autopilot flown), the wrench source, the limits.

The parts that need no autopilot (the mixer, the motor-lead and observer parameters) are built, and so
validated, when the flight is configured; the rest once the autopilot is known.
"""

from __future__ import annotations

from offboard.config.fly import ZENOH_OUTPUTS, FlyConfig
from offboard.flight.cycle import ControlCycle
from offboard.output.actuator import ActuatorMixer
from offboard.output.adapters import ActuatorOutput, OutputAdapter, RatesOutput
from offboard.output.motor_lead import MotorLagCompensator, MotorLeadParams
from offboard.output.px4_allocator import Px4Mix
from offboard.output.px4_direct import MotorsOutput, TorqueOutput
from offboard.output.rates import PiRateSetpoint, RateSetpointModel, TorqueTrim
from offboard.output.thrust import ThrustModel
from offboard.physics.idapbc import IdaPbcController
from offboard.physics.observer import ObserverParams
from offboard.telemetry.wrench import NoWrench, ObserverWrench, SensorWrench, WrenchSource
from offboard.vehicle.link_budget import check_link_budget
from offboard.vehicle.personality import Personality

__all__ = ["CycleAssembly"]


YAW_STEP_AUTHORITY = 0.8
"""Fraction of the rotors' yaw torque at hover a verify yaw step's onset may ask for (:func:`yaw_step_limit`)."""


def yaw_step_limit(cfg: FlyConfig) -> float | None:
    """The largest verify yaw step [rad] whose onset torque stays within :data:`YAW_STEP_AUTHORITY` of the rotors'
    yaw torque at hover, on an output through the vehicle's mixer (None on the rates output: the autopilot's rate
    loop, not the app, allocates there).

    At a step A the law asks τ = J_zz K_P,zz A / N_zz (its precompensation J N⁻¹ on the stiffness), and the motor
    lead, when on, multiplies a step by 1 + g (:meth:`MotorLeadParams.gains` at the loop's period). The yaw
    authority is the largest yaw torque [N m] the vehicle file's mixer gives unreduced at the hover thrust m g.
    """
    o, af, d = cfg.options, cfg.airframe, cfg.desired
    if o.output not in ("actuator", *ZENOH_OUTPUTS):
        return None
    mixer = ActuatorMixer(af)
    rho = af.mass * af.gravity
    lo, hi = 0.0, 10.0  # N m: bisection on "yaw not reduced"
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if mixer.normalize(rho, (0.0, 0.0, mid)).saturated:
            hi = mid
        else:
            lo = mid
    lead = motor_lead_params(cfg)
    kick = 1.0 + lead.gains(1.0 / o.rate_hz)[0] if lead is not None else 1.0
    per_rad = float(af.inertia[2][2]) * float(d.stiffness[2][2]) / float(d.inertia[2][2])  # N m per rad of step
    if not (per_rad > 0.0 and lo > 0.0):
        return None
    return YAW_STEP_AUTHORITY * lo / (kick * per_rad)


def motor_lead_params(cfg: FlyConfig) -> MotorLeadParams | None:
    """The flight's motor lead (``--motor-lead`` on an output through the vehicle's mixer: actuator, torque,
    motors) with the vehicle file's rotor lag T_m; None when it has none (the rates output never has one)."""
    o = cfg.options
    if o.output not in ("actuator", *ZENOH_OUTPUTS) or o.motor_lead is None:
        return None
    return MotorLeadParams(cfg.airframe.motor_time_constant, o.motor_lead)


class CycleAssembly:
    """The parts of a flight's control cycle (see the module docstring).

    Parameters
    ----------
    cfg : FlyConfig

    Raises
    ------
    ParameterError
        A part that needs no autopilot is invalid (mixer geometry, motor lead, observer bandwidths), or the link
        cannot carry the flight's traffic (:func:`~offboard.vehicle.link_budget.check_link_budget`).
    """

    def __init__(self, cfg: FlyConfig) -> None:
        o, af = cfg.options, cfg.airframe
        self.cfg = cfg
        self.budget = check_link_budget(cfg, o.autopilot if o.autopilot != "auto" else None)
        self.mixer = ActuatorMixer(af) if o.output in ("actuator", *ZENOH_OUTPUTS) else None
        self.px4_mix: Px4Mix | None = None  # --output torque|motors: PX4's allocator, once its CA_ROTOR* are read
        self.lead = motor_lead_params(cfg)
        kf = o.observer_bandwidth
        self.observer = (ObserverParams(kf, o.observer_bandwidth_torque or kf, drag=af.drag)
                         if o.wrench == "observer" else None)
        self.thrust_model = ThrustModel.from_airframe(af)

    @property
    def max_thrust(self) -> float:
        """Largest total thrust [N] the flight commands (``max_thrust_fraction`` of the thrust model's)."""
        return self.cfg.options.max_thrust_fraction * self.thrust_model.total_max

    def use_hover_thrust(self, hover: float) -> None:
        """The thrust model from the autopilot's hover-thrust parameter ``hover`` (normalised, 0..1)."""
        af = self.cfg.airframe
        self.thrust_model = ThrustModel.from_hover(af.mass, af.gravity, hover, af.thrust_model_factor)

    def output(self, pers: Personality) -> OutputAdapter:
        """The output adapter; in rates mode with the rate-loop replica of ``pers``'s rate loop."""
        o, af = self.cfg.options, self.cfg.airframe
        if self.mixer is not None:
            lead = MotorLagCompensator(self.lead) if self.lead is not None else None
            if o.output in ZENOH_OUTPUTS:
                if self.px4_mix is None:
                    raise RuntimeError("--output torque/motors: PX4's allocator (CA_ROTOR*) was not read")
                cls = TorqueOutput if o.output == "torque" else MotorsOutput
                return cls(self.mixer, self.px4_mix, self.max_thrust, lead, af.angular_damping, af.torque_gain)
            return ActuatorOutput(self.mixer, self.max_thrust, lead)
        tr = af.rate_time_constants(pers.name)
        k = o.rate_integral_factor
        # the integrator's time is k times the loop's 63 % rise time (dead time + lag): with no dead time, k T_r
        rise = af.rate_rise_times(pers.name)
        rate_model = PiRateSetpoint(RateSetpointModel(af.inertia, tr), tuple(k * x for x in rise) if k > 0 else None,
                                    1.0 / o.rate_hz, o.rate_integral_limit, af.rate_dead_times(pers.name),
                                    af.rate_gains(pers.name))
        # the steady torque realised is known from the body's balance once the external torque is: measured
        # (--wrench sensor), or zero as the law itself takes it (--wrench none); not from the observer, whose
        # estimate is made from the same balance (docs/dead-time.md, "The steady torque")
        vehicle_gain = af.torque_trim_free_flight if o.wrench == "none" else af.torque_trim
        gain = o.torque_trim if o.torque_trim is not None else vehicle_gain  # the option, else the vehicle's
        trim = (TorqueTrim(af.inertia, af.rate_dead_times(pers.name), gain)
                if o.wrench in ("sensor", "none") and gain > 0.0 else None)
        return RatesOutput(self.thrust_model, rate_model, self.max_thrust, trim, free_flight=o.wrench == "none")

    def wrench(self, controller: IdaPbcController) -> WrenchSource:
        """The wrench source of ``--wrench``."""
        o, af = self.cfg.options, self.cfg.airframe
        if self.observer is not None:
            return ObserverWrench(controller.vehicle, self.observer, af.motor_time_constant,
                                  max(0.05, 3.0 / o.rate_hz), o.output != "rates", o.observer_calibration)
        return SensorWrench() if o.wrench == "sensor" else NoWrench()

    def cycle(self, controller: IdaPbcController, pers: Personality, position_name: str) -> ControlCycle:
        """The control cycle for the autopilot ``pers``."""
        return ControlCycle(controller, self.output(pers), self.wrench(controller), max_tilt=self.cfg.options.max_tilt,
                            tool_offset=self.cfg.task.slide.tool_offset, position_name=position_name)
