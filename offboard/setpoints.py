"""Turn the controller's physical output (thrust ρ [N], body torque τ̄ [N m]) into what an autopilot accepts.

Two outputs, both documented and tested with round trips:

``--output rates`` (SET_ATTITUDE_TARGET, type_mask 128)
    The autopilot's body-rate loop is modelled per axis as first order, ``ω̇ = (ω_sp − ω) / T_r``. Asking for the
    angular acceleration the rigid body (6) would get from τ̄, ``ω̇ = J⁻¹(τ̄ − ω × Jω)``, gives the rate setpoint

        ω_sp = ω + T_r ∘ J⁻¹ (τ̄ − ω × Jω)          (:class:`RateSetpointModel`)

    with T_r the per-axis closed-loop time constants of the vehicle file (roll, pitch, yaw). Real rate loops are
    PI (PX4: MC_ROLLRATE_I / MC_ROLLRATE_P = 1/0.75 s): a persistent ω_sp − ω winds their integrator up, which adds a
    torque ∝ the rate change, i.e. *negative damping* N/T_i in the desired body. :class:`PiRateSetpoint` keeps a
    replica E of that integrator and sends ``ω_sp = ω + T_r ∘ J⁻¹(τ̄ − ω × Jω) − E / T_i`` so that the PI loop's
    total torque is the one asked for (T_i → ∞ gives the first-order formula back). The collective thrust
    goes through :class:`ThrustModel`: 4 rotors of ``max_thrust`` [N] each, per-rotor thrust fraction
    ``F = f x² + (1 − f) x`` for the normalised command x ∈ [0, 1] (PX4 THR_MDL_FAC f), so
    ``x = F⁻¹(ρ / (4 max_thrust))``. The model may be calibrated from the autopilot's hover-thrust parameter
    (PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER) with :meth:`ThrustModel.from_hover`.

``--output actuator`` (SET_ACTUATOR_CONTROL_TARGET, group 0; PX4 ≤ 1.13 and the emulator)
    :class:`ActuatorMixer` builds the effectiveness matrix E (4×4) from the rotor positions r_i (body FRD, from the
    CoG), spins s_i (+1 CCW seen from above) and the torque coefficient k_m::

        ρ  = Σ t_i                    (thrust along −z_b)
        τ_x = Σ −r_iy t_i             (positive roll: right side down)
        τ_y = Σ  r_ix t_i             (positive pitch: nose up)
        τ_z = Σ  s_i k_m t_i          (positive yaw: nose right)

    for rotor thrusts t_i [N]. Its inverse, normalised the way PX4 normalises its pseudo-inverse (roll and pitch
    columns to the same RMS scale, giving ±0.707 on a symmetric quad X; yaw column to a largest entry of 1; thrust
    column to 1), is the mixer ``x_i = T + a_i r + b_i p + c_i y``. For the vehicle file's quad X this is exactly
    ``u1 = −0.707r + 0.707p + y + T`` … of PX4 airframe 4001. The normalised (r, p, y, T) are obtained by inverting
    that mixer for the per-motor commands x_i = F⁻¹(t_i / max_thrust), so the thrust model is respected per motor.

Saturation is never silent: every conversion returns the value actually commanded, a ``saturated`` flag and the
clipped amount (requested minus achieved) in physical units. Non-finite input raises :class:`SetpointError`; no
function here returns NaN or Inf.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.airframe import Airframe
from offboard.physics.params import DesiredPhysics, ParameterError, as_matrix3, as_vector3
from offboard.physics.rotations import Mat3, Vec3

__all__ = [
    "ActuatorMixer",
    "ActuatorSetpoint",
    "PiRateSetpoint",
    "RateLoopWarning",
    "RateSetpoint",
    "RateSetpointModel",
    "SetpointError",
    "ThrustModel",
    "ThrustSetpoint",
    "desired_poles",
    "rate_loop_warnings",
]


class SetpointError(ValueError):
    """A conversion got a non-finite value: nothing may be sent to the vehicle."""


def _finite(name: str, values: Sequence[float]) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in out):
        raise SetpointError(f"non-finite {name} {out}: refusing to build a setpoint")
    return out


# ---------------------------------------------------------------------------------------------------- thrust
@dataclass(frozen=True)
class ThrustSetpoint:
    """A collective thrust command.

    Attributes
    ----------
    normalized : float
        Command x in [0, 1] to send (PX4 SET_ATTITUDE_TARGET.thrust; ArduPilot with GUID_OPTIONS bit 3).
    thrust : float
        Thrust [N] the model predicts for ``normalized`` (equals the request unless saturated).
    saturated : bool
        The request was outside [0, 4 max_thrust] and was clipped.
    clipped : float
        Requested minus achievable thrust [N] (positive when more was asked than available).
    """

    normalized: float
    thrust: float
    saturated: bool
    clipped: float


@dataclass(frozen=True)
class ThrustModel:
    """Collective thrust ↔ normalised command for n rotors with PX4's THR_MDL_FAC model.

    Parameters
    ----------
    max_thrust : float
        Thrust [N] of one rotor at full command (x = 1), > 0.
    factor : float
        THR_MDL_FAC f in [0, 1]: per-rotor thrust fraction ``F(x) = f x² + (1 − f) x``.
    rotors : int
        Number of rotors (4 for a quad).
    """

    max_thrust: float
    factor: float = 0.0
    rotors: int = 4

    def __post_init__(self) -> None:
        mt = float(self.max_thrust)
        if not math.isfinite(mt) or mt <= 0.0:
            raise ParameterError(f"max_thrust must be finite and > 0 [N], got {self.max_thrust!r}")
        f = float(self.factor)
        if not math.isfinite(f) or not 0.0 <= f <= 1.0:
            raise ParameterError(f"thrust_model_factor must be in [0, 1], got {self.factor!r}")
        if int(self.rotors) < 1:
            raise ParameterError(f"rotors must be >= 1, got {self.rotors!r}")
        object.__setattr__(self, "max_thrust", mt)
        object.__setattr__(self, "factor", f)
        object.__setattr__(self, "rotors", int(self.rotors))

    @classmethod
    def from_airframe(cls, airframe: Airframe) -> ThrustModel:
        """The model the vehicle file states (rotors.max_thrust, rotors.thrust_model_factor)."""
        return cls(airframe.max_thrust, airframe.thrust_model_factor, len(airframe.rotor_positions))

    @classmethod
    def from_hover(cls, mass: float, gravity: float, hover: float, factor: float = 0.0, rotors: int = 4) -> ThrustModel:
        """Calibrate max_thrust so that the command ``hover`` lifts m g exactly.

        Parameters
        ----------
        mass, gravity : float
            m [kg], g [m/s²].
        hover : float
            Normalised hover command in (0, 1): PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER.
        factor : float
            THR_MDL_FAC f (ArduPilot: MOT_THST_EXPO plays the same role).
        """
        h = float(hover)
        if not math.isfinite(h) or not 0.05 <= h <= 0.95:
            raise ParameterError(f"hover thrust must be in [0.05, 0.95] (normalised), got {hover!r}")
        f = float(factor)
        frac = f * h * h + (1.0 - f) * h
        return cls(float(mass) * float(gravity) / (rotors * frac), f, rotors)

    @property
    def total_max(self) -> float:
        """Largest collective thrust [N] (all rotors at x = 1)."""
        return self.rotors * self.max_thrust

    def fraction_to_command(self, fraction: float) -> float:
        """Invert ``F(x) = f x² + (1 − f) x`` on [0, 1] (fraction already in [0, 1])."""
        f = self.factor
        if f < 1e-9 or fraction <= 0.0:
            return max(fraction, 0.0)
        b = 1.0 - f
        # x = (−b + sqrt(b² + 4 f F)) / (2 f), written to avoid cancellation for small f.
        return 2.0 * fraction / (b + math.sqrt(b * b + 4.0 * f * fraction))

    def command_to_fraction(self, x: float) -> float:
        """Per-rotor thrust fraction F(x) for a command x in [0, 1]."""
        return self.factor * x * x + (1.0 - self.factor) * x

    def normalize(self, thrust: float) -> ThrustSetpoint:
        """Normalised command for a collective thrust ρ [N], clipped to [0, total_max] and reported.

        Raises
        ------
        SetpointError
            If ``thrust`` is not finite.
        """
        (rho,) = _finite("thrust", (thrust,))
        tmax = self.total_max
        achieved = min(max(rho, 0.0), tmax)
        x = self.fraction_to_command(achieved / tmax)
        x = min(max(x, 0.0), 1.0)
        clipped = rho - achieved
        return ThrustSetpoint(x, achieved, clipped != 0.0, clipped)

    def thrust(self, normalized: float) -> float:
        """Collective thrust [N] for a normalised command (clipped to [0, 1])."""
        (x,) = _finite("normalised thrust", (normalized,))
        x = min(max(x, 0.0), 1.0)
        return self.total_max * self.command_to_fraction(x)


# ---------------------------------------------------------------------------------------------------- rates
@dataclass(frozen=True)
class RateSetpoint:
    """A body-rate setpoint [rad/s] (body FRD) with its saturation report.

    Attributes
    ----------
    rates : Vec3
        ω_sp to send [rad/s], each |component| ≤ the model's rate limit.
    saturated : bool
        Some axis hit the rate limit.
    clipped : Vec3
        Requested minus sent rate [rad/s] per axis.
    """

    rates: Vec3
    saturated: bool
    clipped: Vec3


@dataclass(frozen=True)
class RateSetpointModel:
    """τ̄ → ω_sp through a first-order model of the autopilot's body-rate loop, per axis.

    Parameters
    ----------
    inertia : 3×3 (or 3 / 9 numbers)
        Vehicle inertia J [kg m²], body FRD.
    time_constants : 3 floats
        T_r [s] of the rate loop per axis (roll, pitch, yaw), > 0.
    max_rate : 3 floats
        Largest rate setpoint [rad/s] per axis (PX4 MC_ROLLRATE_MAX 220°/s, yaw 200°/s by default).
    """

    inertia: Mat3
    time_constants: Vec3
    max_rate: Vec3 = (3.8, 3.8, 3.5)

    def __post_init__(self) -> None:
        J = as_matrix3("vehicle inertia J", self.inertia)
        Jm = np.array(J)
        if not np.allclose(Jm, Jm.T) or np.linalg.eigvalsh(Jm).min() <= 0.0:
            raise ParameterError("vehicle inertia J must be symmetric positive definite")
        tc = as_vector3("rate-loop time constants T_r", self.time_constants)
        if min(tc) <= 0.0:
            raise ParameterError(f"rate-loop time constants T_r must be > 0 [s] per axis, got {tc}")
        mr = as_vector3("max_rate", self.max_rate)
        if min(mr) <= 0.0:
            raise ParameterError(f"max_rate must be > 0 [rad/s] per axis, got {mr}")
        object.__setattr__(self, "inertia", J)
        object.__setattr__(self, "time_constants", tc)
        object.__setattr__(self, "max_rate", mr)
        object.__setattr__(self, "_Jinv", tuple(tuple(float(x) for x in r) for r in np.linalg.inv(Jm)))

    def _jw(self, w: Sequence[float]) -> Vec3:
        J = self.inertia
        return tuple(J[i][0] * w[0] + J[i][1] * w[1] + J[i][2] * w[2] for i in range(3))  # type: ignore[return-value]

    def rate_setpoint(self, torque: Sequence[float], rates: Sequence[float]) -> RateSetpoint:
        """ω_sp = ω + T_r ∘ J⁻¹(τ̄ − ω × Jω), clipped per axis to ±max_rate.

        Parameters
        ----------
        torque : 3 floats
            τ̄ [N m], body FRD.
        rates : 3 floats
            Measured ω [rad/s], body FRD.

        Raises
        ------
        SetpointError
            If any input is not finite.
        """
        tq = _finite("torque", torque)
        w = _finite("body rates", rates)
        h = self._jw(w)
        c = (w[1] * h[2] - w[2] * h[1], w[2] * h[0] - w[0] * h[2], w[0] * h[1] - w[1] * h[0])
        d = (tq[0] - c[0], tq[1] - c[1], tq[2] - c[2])
        Ji = self._Jinv  # type: ignore[attr-defined]
        tc = self.time_constants
        req = [w[i] + tc[i] * (Ji[i][0] * d[0] + Ji[i][1] * d[1] + Ji[i][2] * d[2]) for i in range(3)]
        out = [min(max(req[i], -self.max_rate[i]), self.max_rate[i]) for i in range(3)]
        clipped = (req[0] - out[0], req[1] - out[1], req[2] - out[2])
        if not all(math.isfinite(v) for v in req):
            raise SetpointError(f"rate setpoint overflowed ({req}): refusing to send it")
        return RateSetpoint((out[0], out[1], out[2]), any(v != 0.0 for v in clipped), clipped)

    def torque(self, rate_setpoint: Sequence[float], rates: Sequence[float]) -> Vec3:
        """The body torque τ̄ [N m] a rate setpoint realises under the model (inverse of :meth:`rate_setpoint`)."""
        sp = _finite("rate setpoint", rate_setpoint)
        w = _finite("body rates", rates)
        tc = self.time_constants
        acc = ((sp[0] - w[0]) / tc[0], (sp[1] - w[1]) / tc[1], (sp[2] - w[2]) / tc[2])
        ja = self._jw(acc)
        h = self._jw(w)
        c = (w[1] * h[2] - w[2] * h[1], w[2] * h[0] - w[0] * h[2], w[0] * h[1] - w[1] * h[0])
        return (ja[0] + c[0], ja[1] + c[1], ja[2] + c[2])


class PiRateSetpoint:
    """τ̄ → ω_sp for a PI rate loop: the first-order model plus a replica of the loop's integrator.

    Model per axis: torque = k_p (e + E / T_i) with e = ω_sp − ω, E = ∫ e dt and k_p T_r = J (the loop's 63 % rise
    time is T_r). Asking for torque τ gives ``e = T_r J⁻¹(τ̄ − ω × Jω) − E / T_i``.

    Parameters
    ----------
    model : RateSetpointModel
        J, T_r and the rate limits.
    integral_times : 3 floats or None
        T_i [s] per axis (k_p / k_i of the autopilot's rate loop); None: no integrator (pure first order).
    sample_period : float
        h [s] over which each setpoint is held (the loop period). The first-order term is corrected for the
        zero-order hold: a held ω_sp changes ω by ``(ω_sp − ω)(1 − e^(−h/T_r))`` over h, so the error that gives
        the acceleration a on average is ``a h / (1 − e^(−h/T_r))`` (→ a T_r as h → 0). 0: no correction.
    integral_limit : float or None
        Largest torque [N m] the autopilot's integrator may hold (its anti-windup clamp); the replica is clamped
        the same way (|E| ≤ limit T_i T_r / J), so a steady torque beyond it is asked from the proportional part.
    """

    def __init__(self, model: RateSetpointModel, integral_times: Sequence[float] | None = None,
                 sample_period: float = 0.0, integral_limit: float | None = None) -> None:
        self.model = model
        h = float(sample_period)
        if not (math.isfinite(h) and 0.0 <= h <= 0.1):
            raise ParameterError(f"sample_period must be in [0, 0.1] s, got {sample_period!r}")
        tr = model.time_constants
        self.zoh: Vec3 = tuple(  # type: ignore[assignment]
            1.0 if h == 0.0 else (h / tr[i]) / (1.0 - math.exp(-h / tr[i])) for i in range(3))
        if integral_times is not None:
            ti = as_vector3("rate-loop integral times T_i", integral_times)
            if min(ti) <= 0.0:
                raise ParameterError(f"rate-loop integral times T_i must be > 0 [s], got {ti}")
            self.inv_ti: Vec3 = (1.0 / ti[0], 1.0 / ti[1], 1.0 / ti[2])
        else:
            self.inv_ti = (0.0, 0.0, 0.0)
        J = model.inertia
        if integral_limit is None or integral_times is None:
            self.e_limit: Vec3 = (math.inf, math.inf, math.inf)
        else:
            lim = float(integral_limit)
            if not (math.isfinite(lim) and lim > 0.0):
                raise ParameterError(f"rate-loop integral limit must be > 0 [N m], got {integral_limit!r}")
            self.e_limit = tuple(lim * tr[i] / (J[i][i] * self.inv_ti[i]) for i in range(3))  # type: ignore[assignment]
        self.integral = [0.0, 0.0, 0.0]  # E [rad], replica of ∫(ω_sp − ω) dt
        self._t: float | None = None
        self._last_e = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        """Forget the integrator replica (call when the autopilot resets its own: arming, mode entry)."""
        self.integral = [0.0, 0.0, 0.0]
        self._t = None
        self._last_e = (0.0, 0.0, 0.0)

    def rate_setpoint(self, torque: Sequence[float], rates: Sequence[float], t: float) -> RateSetpoint:
        """Rate setpoint for τ̄ [N m] at measured ω [rad/s] (body FRD), vehicle time ``t`` [s]."""
        if self._t is not None:
            dt = min(max(t - self._t, 0.0), 0.1)
            for i in range(3):
                # the error the loop has seen since the last setpoint, clamped as the loop clamps its integrator
                lim = self.e_limit[i]
                self.integral[i] = min(max(self.integral[i] + self._last_e[i] * dt, -lim), lim)
        self._t = t
        base = self.model.rate_setpoint(torque, rates)
        w = tuple(float(x) for x in rates)
        mr = self.model.max_rate
        z = self.zoh
        req = [w[i] + z[i] * (base.rates[i] + base.clipped[i] - w[i]) - self.integral[i] * self.inv_ti[i]
               for i in range(3)]
        out = [min(max(req[i], -mr[i]), mr[i]) for i in range(3)]
        if not all(math.isfinite(v) for v in req):
            raise SetpointError(f"rate setpoint overflowed ({req}): refusing to send it")
        self._last_e = (out[0] - w[0], out[1] - w[1], out[2] - w[2])
        clipped = (req[0] - out[0], req[1] - out[1], req[2] - out[2])
        return RateSetpoint((out[0], out[1], out[2]), any(v != 0.0 for v in clipped), clipped)


# ---------------------------------------------------------------------------------------------------- actuator
@dataclass(frozen=True)
class ActuatorSetpoint:
    """Normalised controls for SET_ACTUATOR_CONTROL_TARGET group 0 and their saturation report.

    Attributes
    ----------
    controls : tuple of 4 floats
        (roll, pitch, yaw) in [−1, 1] and thrust in [0, 1].
    motors : tuple of floats
        Per-motor commands x_i in [0, 1] the mixer will output (PX4 motor order).
    thrust : float
        Achieved collective thrust [N] (along −z_b).
    torque : Vec3
        Achieved body torque [N m], body FRD.
    saturated : bool
        The request did not fit the motors' range and was reduced (roll/pitch keep priority, then thrust, yaw last).
    clipped_thrust : float
        Requested minus achieved thrust [N].
    clipped_torque : Vec3
        Requested minus achieved torque [N m].
    """

    controls: tuple[float, float, float, float]
    motors: tuple[float, ...]
    thrust: float
    torque: Vec3
    saturated: bool
    clipped_thrust: float
    clipped_torque: Vec3


class ActuatorMixer:
    """Physical wrench (ρ [N], τ̄ [N m]) ↔ PX4 normalised controls, from the vehicle's rotor geometry.

    Parameters
    ----------
    airframe : Airframe
        Rotor positions (body FRD, from the CoG), spins, max_thrust, torque_coefficient, thrust_model_factor.

    Attributes
    ----------
    effectiveness : ndarray (4, n)
        Rows (ρ, τ_x, τ_y, τ_z) per newton of each rotor's thrust.
    mixer : ndarray (n, 4)
        Normalised mixer: column order (roll, pitch, yaw, thrust), motor command ``x = mixer @ (r, p, y, T)``
        (relative thrust when the thrust model is linear).
    """

    def __init__(self, airframe: Airframe) -> None:
        pos = np.array(airframe.rotor_positions, dtype=float)
        spin = np.array(airframe.rotor_spin, dtype=float)
        n = pos.shape[0]
        if n != 4:
            raise ParameterError(f"the actuator output supports quadrotors only (4 rotors), got {n}")
        km = airframe.torque_coefficient
        E = np.vstack([np.ones(n), -pos[:, 1], pos[:, 0], spin * km])  # (ρ, τx, τy, τz) per N of rotor thrust
        if np.linalg.matrix_rank(E) < 4:
            raise ParameterError("rotor geometry cannot produce independent roll, pitch, yaw torque and thrust")
        self.effectiveness = E
        self._alloc = np.linalg.pinv(E)  # rotor thrusts [N] = alloc @ (ρ, τx, τy, τz)
        # PX4-style normalisation of the allocation (pseudo-inverse) columns.
        cols = self._alloc  # columns: thrust, roll, pitch, yaw
        nz = lambda c: max(1, int(np.count_nonzero(np.abs(c) > 1e-9)))  # noqa: E731
        roll_s = math.sqrt(float(cols[:, 1] @ cols[:, 1]) / (nz(cols[:, 1]) / 2.0))
        pitch_s = math.sqrt(float(cols[:, 2] @ cols[:, 2]) / (nz(cols[:, 2]) / 2.0))
        rp = max(roll_s, pitch_s)
        yaw_s = float(np.max(np.abs(cols[:, 3])))
        thr_s = float(np.mean(cols[:, 0]))
        self.mixer = np.column_stack([cols[:, 1] / rp, cols[:, 2] / rp, cols[:, 3] / yaw_s, cols[:, 0] / thr_s])
        self._mixer_inv = np.linalg.inv(self.mixer)
        self.thrust_model = ThrustModel.from_airframe(airframe)
        self.max_thrust = airframe.max_thrust

    # -- physical -> normalised
    def _motors_for(self, thrust: float, torque: Sequence[float]) -> np.ndarray:
        return self._alloc @ np.array([thrust, torque[0], torque[1], torque[2]]) / self.max_thrust

    def normalize(self, thrust: float, torque: Sequence[float]) -> ActuatorSetpoint:
        """Normalised (r, p, y, T) for a thrust ρ [N] and body torque τ̄ [N m] (body FRD).

        When the wrench does not fit every motor's [0, 1] thrust fraction, roll and pitch torque keep priority:
        they are scaled together (direction kept) only if no collective thrust in [0, 4 max_thrust] makes room for
        them; the collective thrust is then moved as little as possible into the feasible range, and yaw torque
        is reduced last. Every reduction is reported.

        Raises
        ------
        SetpointError
            If any input is not finite.
        """
        (rho,) = _finite("thrust", (thrust,))
        tq = np.array(_finite("torque", torque))
        tmax = self.thrust_model.total_max
        b = self._motors_for(1.0, (0.0, 0.0, 0.0))  # per-motor fraction per newton of collective thrust (> 0)
        rp = self._motors_for(0.0, (tq[0], tq[1], 0.0))
        yw = self._motors_for(0.0, (0.0, 0.0, tq[2]))

        def thrust_interval(v: np.ndarray) -> tuple[float, float]:
            """Collective thrusts [N] for which b ρ + v fits [0, 1] on every motor (lo > hi: none)."""
            return max(0.0, float(np.max(-v / b))), min(tmax, float(np.min((1.0 - v) / b)))

        def rp_fits(k: float) -> bool:
            lo, hi = thrust_interval(k * rp)
            return lo <= hi + 1e-12

        # 1) roll/pitch first (attitude authority), shifting the collective thrust if it must; 2) then yaw.
        k_rp = 1.0 if rp_fits(1.0) else _rp_scale(b, rp, tmax)
        lo, hi = thrust_interval(k_rp * rp)
        rho_a = min(max(rho, lo), hi)
        base = b * rho_a

        def yaw_fits(k: float) -> bool:
            f = base + k_rp * rp + k * yw
            return bool(np.all(f >= -1e-12) and np.all(f <= 1.0 + 1e-12))

        k_y = 1.0 if yaw_fits(1.0) else _yaw_scale(base + k_rp * rp, yw)
        frac = np.clip(base + k_rp * rp + k_y * yw, 0.0, 1.0)
        t_achieved = frac * self.max_thrust
        w = self.effectiveness @ t_achieved
        x = np.array([self.thrust_model.fraction_to_command(float(v)) for v in frac])
        c = self._mixer_inv @ x
        c[:3] = np.clip(c[:3], -1.0, 1.0)
        c[3] = min(max(float(c[3]), 0.0), 1.0)
        if not np.all(np.isfinite(c)):
            raise SetpointError(f"actuator controls overflowed ({c}): refusing to send them")
        achieved_torque = (float(w[1]), float(w[2]), float(w[3]))
        clipped_torque = (float(tq[0] - w[1]), float(tq[1] - w[2]), float(tq[2] - w[3]))
        clipped_thrust = rho - float(w[0])
        saturated = rho_a != rho or k_rp < 1.0 or k_y < 1.0
        return ActuatorSetpoint(
            (float(c[0]), float(c[1]), float(c[2]), float(c[3])),
            tuple(float(v) for v in x),
            float(w[0]),
            achieved_torque,
            saturated,
            clipped_thrust if saturated else 0.0,
            clipped_torque if saturated else (0.0, 0.0, 0.0),
        )

    # -- normalised -> physical
    def motors(self, controls: Sequence[float]) -> np.ndarray:
        """Per-motor commands x_i = mixer @ (r, p, y, T) (what PX4's mixer outputs, before clipping)."""
        return self.mixer @ np.array(_finite("controls", controls))

    def wrench(self, controls: Sequence[float]) -> tuple[float, Vec3]:
        """Thrust ρ [N] and torque τ̄ [N m] (body FRD) that normalised controls produce (motors clipped to [0, 1])."""
        x = np.clip(self.motors(controls), 0.0, 1.0)
        t = np.array([self.thrust_model.command_to_fraction(float(v)) for v in x]) * self.max_thrust
        w = self.effectiveness @ t
        return float(w[0]), (float(w[1]), float(w[2]), float(w[3]))


def _rp_scale(b: np.ndarray, rp: np.ndarray, tmax: float) -> float:
    """Largest k in [0, 1] for which some collective ρ in [0, tmax] [N] puts every motor's b ρ + k rp in [0, 1].

    Closed form (a bisection over the fit test gives the same k to rounding, ~10× slower,
    which matters when the motor-lag lead saturates the mixer at every step of a 1 kHz loop). With lo(k) =
    max_i(−k rp_i / b_i) and hi(k) = min_j((1 − k rp_j) / b_j), the conditions lo ≤ hi, hi ≥ 0 and lo ≤ tmax are
    each linear in k: k a ≤ c with c > 0.
    """
    k = 1.0
    r = rp / b
    inv = 1.0 / b
    for j in range(len(b)):
        if rp[j] > 0.0:
            k = min(k, 1.0 / float(rp[j]))  # hi >= 0
        if rp[j] < 0.0:
            k = min(k, tmax * float(b[j]) / -float(rp[j]))  # lo <= tmax
        for i in range(len(b)):
            a = float(r[j] - r[i])
            if a > 0.0:
                k = min(k, float(inv[j]) / a)  # lo <= hi
    return max(0.0, k)


def _yaw_scale(g: np.ndarray, yw: np.ndarray) -> float:
    """Largest k in [0, 1] that keeps every motor's g_i + k yw_i in [0, 1] (g: thrust and roll/pitch, in range)."""
    k = 1.0
    for gi, yi in zip(g.tolist(), yw.tolist(), strict=True):
        if yi > 0.0:
            k = min(k, (1.0 - gi) / yi)
        elif yi < 0.0:
            k = min(k, gi / -yi)
    return max(0.0, k)


# ---------------------------------------------------------------------------------------------------- warnings
def desired_poles(desired: DesiredPhysics) -> tuple[tuple[complex, complex], ...]:
    """Poles [1/s] per axis of ``N_i s² + K̄R_i s + KP_i = 0`` (the diagonals of N, K̄_R, K_P)."""
    N = np.array(desired.inertia)
    K = np.array(desired.stiffness)
    D = np.array(desired.damping_rot)
    out = []
    for i in range(3):
        roots = np.roots([N[i, i], D[i, i], K[i, i]])
        out.append((complex(roots[0]), complex(roots[1])))
    return tuple(out)


@dataclass(frozen=True)
class RateLoopWarning:
    """One axis whose desired dynamics are faster than the autopilot's rate loop.

    Attributes
    ----------
    axis : str
        "roll", "pitch" or "yaw".
    fastest_pole : float
        |s| [1/s] of the fastest pole of the desired Euler-angle dynamics on that axis.
    natural_frequency : float
        sqrt(KP/N) [rad/s].
    rate_loop_bandwidth : float
        1/T_r [1/s].
    message : str
        What is wrong and what to change.
    """

    axis: str
    fastest_pole: float
    natural_frequency: float
    rate_loop_bandwidth: float
    message: str


def rate_loop_warnings(
    desired: DesiredPhysics, time_constants: Sequence[float], margin: float = 1.0
) -> list[RateLoopWarning]:
    """Axes where the desired body's fastest pole exceeds ``margin / T_r`` (the rate loop cannot follow it).

    Parameters
    ----------
    desired : DesiredPhysics
        N, K_P, K̄_R (diagonals are used).
    time_constants : 3 floats
        Rate-loop time constants T_r [s] (roll, pitch, yaw).
    margin : float
        Fraction of the rate-loop bandwidth 1/T_r the desired dynamics may use (1 = up to the bandwidth).
    """
    tc = as_vector3("rate-loop time constants T_r", time_constants)
    N = np.array(desired.inertia)
    K = np.array(desired.stiffness)
    out: list[RateLoopWarning] = []
    for i, (axis, poles) in enumerate(zip(("roll", "pitch", "yaw"), desired_poles(desired), strict=True)):
        fastest = max(abs(p) for p in poles)
        bw = margin / tc[i]
        wn = math.sqrt(K[i, i] / N[i, i])
        if fastest > bw:
            out.append(
                RateLoopWarning(
                    axis, fastest, wn, 1.0 / tc[i],
                    f"{axis}: the desired dynamics (N={N[i, i]:g}, K_P={K[i, i]:g}, K_R_bar="
                    f"{np.array(desired.damping_rot)[i, i]:g}) have a pole at {fastest:.3g} 1/s, faster than the "
                    f"autopilot's rate loop (1/T_r = {1.0 / tc[i]:.3g} 1/s): the vehicle will not realise this body; "
                    "raise N, lower K_P or K_R_bar on that axis",
                )
            )
    return out
