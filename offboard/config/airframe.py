"""The vehicle file: body, rotors, autopilot rate loop and controller gain of one real quadrotor.

A vehicle file (``config/vehicles/*.toml``) is read by the simulator (plant, rotors, emulated autopilot) and by
the offboard app (controller, setpoint conversion). Sections and units::

    [body]        mass [kg], inertia 3x3 [kg m^2] (body FRD about the CoG), drag 3 [N s/m] (world axes),
                  angular_damping 3 [N m s/rad] (optional, default 0: aerodynamic torque −d ∘ ω, body FRD),
                  gravity [m/s^2]
    [rotors]      positions 4x3 [m] (body FRD, PX4 quad-X order), spin 4 (+1 CCW seen from above, -1 CW),
                  max_thrust [N] per rotor, torque_coefficient [m] (drag torque = coefficient * thrust),
                  time_constant [s] (first-order motor lag), thrust_model_factor (PX4 THR_MDL_FAC, 0..1)
    [rate_loop]   time_constants_px4 3 [s], time_constants_ardupilot 3 [s] (closed-loop body-rate lag per axis
                  roll, pitch, yaw), dead_times_px4 3 [s], dead_times_ardupilot 3 [s] (optional, default 0: the
                  dead time in front of that lag, end to end as `offboard identify` measures it; docs/dead-time.md),
                  gains_px4 3, gains_ardupilot 3 (optional, default 1: the angular acceleration the rate loop realises
                  per one the rates output asks, per axis, as `offboard verify` measures it; docs/verify.md)
    [controller]  k_d [1/s] (precompensation gain of eq. 8)
    [torque_path] gain 3 (optional, default 1: torque delivered per torque asked on the torque and motor outputs,
                  per axis, as `offboard identify --output torque` measures it)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from offboard.physics.params import ParameterError, VehicleParams, as_matrix3, as_vector3
from offboard.physics.rotations import Mat3, Vec3

RATE_GAIN_RANGE = (0.5, 2.0)
"""The rate loop's gain g (realised / asked angular acceleration) accepted per axis: by the vehicle file
(``[rate_loop] gains_<autopilot>``), :class:`offboard.output.rates.PiRateSetpoint` and ``offboard verify
--write-rate-gains``."""

__all__ = ["Airframe", "load_airframe"]


def _pos(name: str, v: Any, unit: str, allow_zero: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number [{unit}], got {v!r}") from None
    if not math.isfinite(f) or f < 0.0 or (f == 0.0 and not allow_zero):
        rule = ">= 0" if allow_zero else "> 0"
        raise ParameterError(f"{name} must be finite and {rule} [{unit}], got {v!r}")
    return f


@dataclass(frozen=True)
class Airframe:
    """A real quad-X vehicle: everything the plant, the emulated autopilot and the app need to know of it.

    Parameters
    ----------
    name : str
        Label.
    mass : float
        m [kg].
    inertia : Mat3
        J [kg m²], body FRD about the CoG, symmetric positive definite.
    drag : Vec3
        Linear aerodynamic drag [N s/m] per world axis (force = −drag ∘ velocity), ≥ 0.
    gravity : float
        g [m/s²].
    rotor_positions : tuple of 4 Vec3
        Rotor hub positions [m] in body FRD relative to the CoG, PX4 quad-X order (FR, RL, FL, RR).
    rotor_spin : tuple of 4 int
        +1 for a rotor spinning CCW seen from above (its reaction torque on the body is +z FRD), −1 for CW.
    max_thrust : float
        Thrust [N] of one rotor at full command.
    torque_coefficient : float
        Rotor drag torque [N m] per newton of its thrust [m].
    motor_time_constant : float
        First-order lag [s] from command to thrust (0 = instantaneous).
    thrust_model_factor : float
        PX4 THR_MDL_FAC f in [0, 1]: thrust fraction = f x² + (1 − f) x for command x in [0, 1].
    rate_time_constants_px4, rate_time_constants_ardupilot : Vec3
        Closed-loop body-rate time constants [s] (roll, pitch, yaw) of each autopilot's rate loop: the lag of a
        first order plus dead time model (with no dead time, the 63 % rise time).
    k_d : float
        Precompensation gain [1/s] of eq. (8).
    rate_dead_times_px4, rate_dead_times_ardupilot : Vec3
        Dead time [s] per axis (roll, pitch, yaw) in front of that lag, end to end (setpoint stamp to the
        reported rate), in [0, 0.5]; 0 turns the rate conversion's dead-time compensation off on that axis.
    torque_trim : float
        Gain [1/s] in [0, 20] of the steady-torque trim of the rate conversion (``[rate_loop] torque_trim``, default
        8; docs/dead-time.md): it makes the rate loop's steady torque the one asked, where the loop's gain and
        integrator are not known exactly (a real autopilot: its gains are not in N m). 0 (off) only for a vehicle
        whose rate loop the model is exactly (the ideal emulator's, ``quad_x_ideal.toml``). ``--torque-trim``
        overrides it.
    angular_damping : Vec3
        Aerodynamic angular damping d [N m s/rad] per body axis (torque −d ∘ ω, body FRD), ≥ 0; the outputs that
        command torque (torque, motors) add d ∘ ω to what they ask. PX4 SIH: SIH_KDW.
    torque_gain : Vec3
        Torque delivered per torque asked on the torque and motor outputs (roll, pitch, yaw), in [0.2, 5]; they
        ask τ̄ / gain. Measured by ``offboard identify --output torque`` (``[torque_path] gain``).
    rate_gains_px4, rate_gains_ardupilot : Vec3
        Angular acceleration realised per angular acceleration asked on the rates output (roll, pitch, yaw), in
        [0.5, 2] (``[rate_loop] gains_px4`` / ``gains_ardupilot``, default 1): an empirical ratio at the body's
        frequencies, measured against this file's J and time constants (identify them again and the gains are to
        be measured again). The conversion asks the rate error T_r J⁻¹τ̄ / gain. Measured by ``offboard verify`` on
        the rates path (its ``rate loop gains`` line, ``--write-rate-gains``).
    torque_trim_free_flight : float
        The same trim's gain [1/s] in [0, 20] without a wrench source (``--wrench none``: the external torque taken
        as zero, as the law takes it; ``[rate_loop] torque_trim_free_flight``, default 2). Lower than with the
        sensor: in free flight it need only remove the loop's steady torque error, and at 8 1/s it read the
        loop's transient lag as gain and made N = 3 I steps 13 % fast on the PX4-like world (docs/dead-time.md).
        ``--torque-trim`` overrides it.
    """

    name: str
    mass: float
    inertia: Mat3
    drag: Vec3
    gravity: float
    rotor_positions: tuple[Vec3, Vec3, Vec3, Vec3]
    rotor_spin: tuple[int, int, int, int]
    max_thrust: float
    torque_coefficient: float
    motor_time_constant: float
    thrust_model_factor: float
    rate_time_constants_px4: Vec3
    rate_time_constants_ardupilot: Vec3
    k_d: float = 1.0
    rate_dead_times_px4: Vec3 = (0.0, 0.0, 0.0)
    rate_dead_times_ardupilot: Vec3 = (0.0, 0.0, 0.0)
    torque_trim: float = 8.0
    torque_trim_free_flight: float = 2.0
    angular_damping: Vec3 = (0.0, 0.0, 0.0)
    torque_gain: Vec3 = (1.0, 1.0, 1.0)
    rate_gains_px4: Vec3 = (1.0, 1.0, 1.0)
    rate_gains_ardupilot: Vec3 = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        # Reuse the controller's validation for m, J, k_d, g.
        vp = VehicleParams(self.mass, self.inertia, self.k_d, self.gravity)
        object.__setattr__(self, "mass", vp.mass)
        object.__setattr__(self, "inertia", vp.inertia)
        drag = as_vector3("body.drag", self.drag)
        if min(drag) < 0.0:
            raise ParameterError(f"body.drag must be >= 0 on every axis [N s/m], got {drag}")
        object.__setattr__(self, "drag", drag)
        damp = as_vector3("body.angular_damping", self.angular_damping)
        if min(damp) < 0.0:
            raise ParameterError(f"body.angular_damping must be >= 0 on every axis [N m s/rad], got {damp}")
        object.__setattr__(self, "angular_damping", damp)
        gain = as_vector3("torque_path.gain", self.torque_gain)
        if not all(0.2 <= g <= 5.0 for g in gain):
            raise ParameterError(f"torque_path.gain must be in [0.2, 5] on every axis (torque delivered per torque "
                                 f"asked), got {gain}: identify it again (offboard identify --output torque)")
        object.__setattr__(self, "torque_gain", gain)
        try:
            pos = np.asarray(self.rotor_positions, dtype=float)
        except (TypeError, ValueError):
            msg = f"rotors.positions must be 4 rows of 3 numbers [m], got {self.rotor_positions!r}"
            raise ParameterError(msg) from None
        if pos.shape != (4, 3) or not np.all(np.isfinite(pos)):
            raise ParameterError(f"rotors.positions must be 4 finite rows of 3 numbers [m], got shape {pos.shape}")
        object.__setattr__(self, "rotor_positions", tuple(tuple(float(x) for x in row) for row in pos))
        raw = tuple(self.rotor_spin) if isinstance(self.rotor_spin, list | tuple) else ()
        spin = tuple(int(s) for s in raw if isinstance(s, int | float) and s in (1, -1))
        if len(raw) != 4 or len(spin) != 4 or sum(spin) != 0:
            raise ParameterError(
                f"rotors.spin must be four entries of +1 (CCW) or -1 (CW), two of each; got {self.rotor_spin!r}"
            )
        object.__setattr__(self, "rotor_spin", spin)
        object.__setattr__(self, "max_thrust", _pos("rotors.max_thrust", self.max_thrust, "N"))
        object.__setattr__(
            self, "torque_coefficient", _pos("rotors.torque_coefficient", self.torque_coefficient, "m")
        )
        object.__setattr__(
            self, "motor_time_constant",
            _pos("rotors.time_constant", self.motor_time_constant, "s", allow_zero=True),
        )
        f = _pos("rotors.thrust_model_factor", self.thrust_model_factor, "-", allow_zero=True)
        if f > 1.0:
            raise ParameterError(f"rotors.thrust_model_factor must be in [0, 1], got {f}")
        object.__setattr__(self, "thrust_model_factor", f)
        for attr in ("rate_time_constants_px4", "rate_time_constants_ardupilot"):
            tc = as_vector3(f"rate_loop.{attr[5:]}", getattr(self, attr))
            if min(tc) <= 0.0:
                raise ParameterError(f"rate_loop.{attr[5:]} must be > 0 [s] on every axis, got {tc}")
            object.__setattr__(self, attr, tc)
        for attr in ("rate_dead_times_px4", "rate_dead_times_ardupilot"):
            dt = as_vector3(f"rate_loop.{attr[5:]}", getattr(self, attr))
            if not all(0.0 <= x <= 0.5 for x in dt):
                raise ParameterError(f"rate_loop.{attr[5:]} must be in [0, 0.5] s on every axis, got {dt}")
            object.__setattr__(self, attr, dt)
        for attr in ("rate_gains_px4", "rate_gains_ardupilot"):
            rg = as_vector3(f"rate_loop.{attr[5:]}", getattr(self, attr))
            lo, hi = RATE_GAIN_RANGE
            if not all(lo <= g <= hi for g in rg):
                raise ParameterError(f"rate_loop.{attr[5:]} must be in [{lo:g}, {hi:g}] on every axis (angular "
                                     f"acceleration realised per one asked), got {rg}: measure it again (offboard "
                                     "verify)")
            object.__setattr__(self, attr, rg)
        for key in ("torque_trim", "torque_trim_free_flight"):
            trim = getattr(self, key)
            if isinstance(trim, bool) or not (isinstance(trim, int | float) and math.isfinite(trim)
                                              and 0.0 <= trim <= 20.0):
                raise ParameterError(f"rate_loop.{key} must be in [0, 20] 1/s (0: off), got {trim!r}")
            object.__setattr__(self, key, float(trim))
        if 4.0 * self.max_thrust <= self.mass * self.gravity:
            raise ParameterError(
                f"4 x rotors.max_thrust = {4 * self.max_thrust:g} N cannot lift m g = {self.mass * self.gravity:g} N: "
                "raise max_thrust or lower the mass"
            )

    def vehicle_params(self) -> VehicleParams:
        """The controller's model of this vehicle (m, J, k_d, g)."""
        return VehicleParams(self.mass, self.inertia, self.k_d, self.gravity)

    def _rate_loop(self, entry: str, autopilot: str) -> Vec3:
        """``rate_<entry>_<autopilot>`` for ``autopilot`` = ``"px4"`` or ``"ardupilot"``."""
        if autopilot not in ("px4", "ardupilot"):
            raise ParameterError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
        return getattr(self, f"rate_{entry}_{autopilot}")

    def rate_time_constants(self, autopilot: str) -> Vec3:
        """Rate-loop time constants [s] for ``autopilot`` = ``"px4"`` or ``"ardupilot"``."""
        return self._rate_loop("time_constants", autopilot)

    def rate_rise_times(self, autopilot: str) -> Vec3:
        """63 % rise times [s] (roll, pitch, yaw) of ``autopilot``'s rate loop: dead time + lag per axis."""
        tc, d = self.rate_time_constants(autopilot), self.rate_dead_times(autopilot)
        return (tc[0] + d[0], tc[1] + d[1], tc[2] + d[2])

    def rate_gains(self, autopilot: str) -> Vec3:
        """Rate-loop gains (realised / asked angular acceleration; roll, pitch, yaw) for ``autopilot``."""
        return self._rate_loop("gains", autopilot)

    def rate_dead_times(self, autopilot: str) -> Vec3:
        """Rate-loop dead times [s] (roll, pitch, yaw) for ``autopilot`` = ``"px4"`` or ``"ardupilot"``."""
        return self._rate_loop("dead_times", autopilot)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> Airframe:
        """Build from the parsed TOML tables; a missing key raises :class:`ParameterError` naming it."""
        try:
            body, rotors, rate, ctrl = data["body"], data["rotors"], data["rate_loop"], data.get("controller", {})
            return cls(
                name=str(data.get("name", Path(source).stem)),
                mass=body["mass"],
                inertia=as_matrix3("body.inertia", body["inertia"]),
                drag=body.get("drag", (0.0, 0.0, 0.0)),
                gravity=body.get("gravity", 9.81),
                rotor_positions=rotors["positions"],
                rotor_spin=rotors["spin"],
                max_thrust=rotors["max_thrust"],
                torque_coefficient=rotors["torque_coefficient"],
                motor_time_constant=rotors.get("time_constant", 0.0),
                thrust_model_factor=rotors.get("thrust_model_factor", 0.0),
                rate_time_constants_px4=rate["time_constants_px4"],
                rate_time_constants_ardupilot=rate["time_constants_ardupilot"],
                k_d=ctrl.get("k_d", 1.0),
                rate_dead_times_px4=rate.get("dead_times_px4", (0.0, 0.0, 0.0)),
                rate_dead_times_ardupilot=rate.get("dead_times_ardupilot", (0.0, 0.0, 0.0)),
                torque_trim=rate.get("torque_trim", 8.0),
                torque_trim_free_flight=rate.get("torque_trim_free_flight", 2.0),
                angular_damping=body.get("angular_damping", (0.0, 0.0, 0.0)),
                torque_gain=data.get("torque_path", {}).get("gain", (1.0, 1.0, 1.0)),
                rate_gains_px4=rate.get("gains_px4", (1.0, 1.0, 1.0)),
                rate_gains_ardupilot=rate.get("gains_ardupilot", (1.0, 1.0, 1.0)),
            )
        except KeyError as exc:
            raise ParameterError(f"{source}: missing key {exc.args[0]!r} in the vehicle file") from None


def load_airframe(path: str | Path) -> Airframe:
    """Read and validate a vehicle TOML file.

    Raises
    ------
    ParameterError
        If the file is missing, not TOML, or a value breaks a rule (the message names it).
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"vehicle file {p} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"vehicle file {p} is not valid TOML: {exc}") from None
    return Airframe.from_dict(data, str(p))
