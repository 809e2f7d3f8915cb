"""The vehicle's motor model: reported motor outputs → applied thrust ρ [N] and body torque τ̄ [N m].

The wrench observer (``--wrench observer``) needs the thrust and torque the rotors actually applied. An autopilot
reports what its motors got: PX4 ACTUATOR_OUTPUT_STATUS (normalised commands x ∈ [0, 1]) or SERVO_OUTPUT_RAW
(PWM 1000–2000 µs, x = (pwm − 1000) / 1000; ArduPilot reports only this one). Per rotor, the thrust is
``t_i = max_thrust · (f x_i² + (1 − f) x_i)`` (PX4 THR_MDL_FAC f, the vehicle file's ``thrust_model_factor``), and the
total from the rotor geometry (body FRD, see :class:`offboard.output.actuator.ActuatorMixer`)::

    ρ   = Σ t_i,   τ_x = Σ −r_iy t_i,   τ_y = Σ r_ix t_i,   τ_z = Σ s_i k_m t_i.

The rotors follow their command with the first-order lag ``rotors.time_constant`` T_m of the vehicle file:
:class:`WrenchLag` gives the wrench averaged over each observer interval (exact for a command held over it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from offboard.config.airframe import Airframe
from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3
from offboard.physics.smallmat import mat_vec, rows

__all__ = ["MotorModel", "WrenchLag", "pwm_to_command"]

PWM_MIN = 1000.0  # µs: command 0
PWM_MAX = 2000.0  # µs: command 1


def pwm_to_command(pwm: float) -> float:
    """Normalised motor command x ∈ [0, 1] for a PWM pulse [µs] (1000 → 0, 2000 → 1, clipped)."""
    x = (float(pwm) - PWM_MIN) / (PWM_MAX - PWM_MIN)
    return min(max(x, 0.0), 1.0) if math.isfinite(x) else 0.0


class MotorModel:
    """Per-motor commands → (ρ [N], τ̄ [N m] body FRD) from the vehicle file's rotors.

    Parameters
    ----------
    airframe : Airframe
        Rotor positions (body FRD, from the CoG), spins, max_thrust, torque_coefficient, thrust_model_factor.
    """

    def __init__(self, airframe: Airframe) -> None:
        pos = np.array(airframe.rotor_positions, dtype=float)
        spin = np.array(airframe.rotor_spin, dtype=float)
        self.rotors = pos.shape[0]
        km = airframe.torque_coefficient
        # (ρ, τ_x, τ_y, τ_z) per N of each rotor's thrust, applied in plain floats (no BLAS kernel: smallmat)
        self._E = rows(np.vstack([np.ones(self.rotors), -pos[:, 1], pos[:, 0], spin * km]))
        self.max_thrust = float(airframe.max_thrust)
        self.factor = float(airframe.thrust_model_factor)
        self.time_constant = float(airframe.motor_time_constant)

    def wrench(self, commands: Sequence[float]) -> tuple[float, Vec3]:
        """(ρ [N], τ̄ [N m] body FRD) for per-motor commands x_i (clipped to [0, 1]; the first ``rotors`` used).

        Raises
        ------
        ParameterError
            If fewer commands than rotors are given.
        """
        if len(commands) < self.rotors:
            raise ParameterError(f"{len(commands)} motor commands for {self.rotors} rotors")
        f = self.factor
        t = []
        for v in commands[: self.rotors]:
            x = float(v)
            x = min(max(x, 0.0), 1.0) if math.isfinite(x) else 0.0
            t.append(self.max_thrust * (f * x * x + (1.0 - f) * x))
        w = mat_vec(self._E, t)
        return w[0], (w[1], w[2], w[3])

    def wrench_from_pwm(self, pwm: Sequence[float]) -> tuple[float, Vec3]:
        """(ρ [N], τ̄ [N m]) for SERVO_OUTPUT_RAW pulses [µs] of the motors (first ``rotors`` outputs)."""
        return self.wrench([pwm_to_command(p) for p in pwm[: self.rotors]])


class WrenchLag:
    """First-order lag T_m [s] of the rotors, applied to the commanded wrench (linear, so per rotor = in total).

    :meth:`update` takes the wrench the latest commands ask for, held since the previous call, and returns the
    wrench the rotors applied averaged over that interval: with y₀ the lagged wrench at the start, u the target
    and a = e^{−dt/T_m}, the mean is ``u + (y₀ − u) T_m (1 − a) / dt`` and the end value ``u + (y₀ − u) a``.

    Parameters
    ----------
    time_constant : float
        T_m [s], ≥ 0 (0: no lag).
    """

    def __init__(self, time_constant: float) -> None:
        if not (math.isfinite(time_constant) and time_constant >= 0.0):
            raise ParameterError(f"motor time constant must be >= 0 s, got {time_constant!r}")
        self.time_constant = float(time_constant)
        self._y: list[float] | None = None
        self._t: float | None = None

    def reset(self) -> None:
        """Forget the state: the next call starts from its target."""
        self._y = None
        self._t = None

    def update(self, t: float, thrust: float, torque: Sequence[float]) -> tuple[float, Vec3]:
        """Mean applied (ρ [N], τ̄ [N m] body FRD) over (previous t, t] for the target held over it."""
        u = [float(thrust), float(torque[0]), float(torque[1]), float(torque[2])]
        y0, t0 = self._y, self._t
        self._t = t
        if y0 is None or t0 is None or not t > t0 or self.time_constant <= 0.0:
            self._y = u
            return u[0], (u[1], u[2], u[3])
        dt = t - t0
        a = math.exp(-dt / self.time_constant)
        k = self.time_constant * (1.0 - a) / dt
        mean = [ui + (yi - ui) * k for ui, yi in zip(u, y0, strict=True)]
        self._y = [ui + (yi - ui) * a for ui, yi in zip(u, y0, strict=True)]
        return mean[0], (mean[1], mean[2], mean[3])
