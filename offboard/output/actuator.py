"""Actuator output: (ρ [N], τ̄ [N m]) to normalised torques and thrust through the vehicle's geometry (PX4 mixer)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.config.airframe import Airframe
from offboard.output.thrust import SetpointError, ThrustModel, _finite
from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3
from offboard.physics.smallmat import inverse, mat_vec, rows

__all__ = ["ActuatorMixer", "ActuatorSetpoint"]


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

    The matrices are computed once here; every conversion after that is plain float arithmetic over tuples in a
    fixed order (:mod:`offboard.physics.smallmat`), so a setpoint does not depend on the CPU's BLAS kernel.

    Parameters
    ----------
    airframe : Airframe
        Rotor positions (body FRD, from the CoG), spins, max_thrust, torque_coefficient, thrust_model_factor.

    Attributes
    ----------
    effectiveness : ndarray (4, n), read-only
        Rows (ρ, τ_x, τ_y, τ_z) per newton of each rotor's thrust.
    mixer : ndarray (n, 4), read-only
        Normalised mixer: column order (roll, pitch, yaw, thrust), motor command ``x = mixer (r, p, y, T)``
        (relative thrust when the thrust model is linear).

    Raises
    ------
    ParameterError
        If the vehicle has not 4 rotors, or their geometry cannot give independent thrust, roll, pitch and yaw.
    """

    def __init__(self, airframe: Airframe) -> None:
        pos = np.array(airframe.rotor_positions, dtype=float)
        spin = np.array(airframe.rotor_spin, dtype=float)
        n = pos.shape[0]
        if n != 4:
            raise ParameterError(f"the actuator output supports quadrotors only (4 rotors), got {n}")
        km = airframe.torque_coefficient
        E = np.vstack([np.ones(n), -pos[:, 1], pos[:, 0], spin * km])  # (ρ, τx, τy, τz) per N of rotor thrust
        self._E = rows(E)
        try:  # rotor thrusts [N] = alloc (ρ, τx, τy, τz); E is square, so of full rank its pseudo-inverse is E⁻¹
            self._alloc = inverse(self._E)
        except ValueError:
            raise ParameterError("rotor geometry cannot produce independent roll, pitch, yaw torque and thrust: "
                                 "check the vehicle file's rotor positions, spins and torque_coefficient") from None
        # PX4-style normalisation of the allocation's columns (thrust, roll, pitch, yaw), sums in rotor order
        cols = tuple(zip(*self._alloc, strict=True))
        nz = lambda c: max(1, sum(1 for x in c if abs(x) > 1e-9))  # noqa: E731
        sq = lambda c: sum(x * x for x in c)  # noqa: E731
        roll_s = math.sqrt(sq(cols[1]) / (nz(cols[1]) / 2.0))
        pitch_s = math.sqrt(sq(cols[2]) / (nz(cols[2]) / 2.0))
        rp = max(roll_s, pitch_s)
        yaw_s = max(abs(x) for x in cols[3])
        thr_s = sum(cols[0]) / n
        self._mixer = tuple((cols[1][i] / rp, cols[2][i] / rp, cols[3][i] / yaw_s, cols[0][i] / thr_s)
                            for i in range(n))
        self._mixer_inv = inverse(self._mixer)
        self.effectiveness = _read_only(E)
        self.mixer = _read_only(np.array(self._mixer))
        self.thrust_model = ThrustModel.from_airframe(airframe)
        self.max_thrust = airframe.max_thrust
        self._b = self._motors_for(1.0, (0.0, 0.0, 0.0))  # per-motor fraction per newton of collective thrust (> 0)

    # -- physical -> normalised
    def _motors_for(self, thrust: float, torque: Sequence[float]) -> tuple[float, ...]:
        """Per-motor thrust fractions (of max_thrust) for a thrust ρ [N] and torque τ̄ [N m] (body FRD), unclipped."""
        m = self.max_thrust
        return tuple(s / m for s in mat_vec(self._alloc, (thrust, torque[0], torque[1], torque[2])))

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
        tq = _finite("torque", torque)
        frac, rho_a, k_rp, k_y = self._allocate(rho, tq)
        m = self.max_thrust
        w = mat_vec(self._E, tuple(f * m for f in frac))
        x, c = self._controls(frac)
        saturated = rho_a != rho or k_rp < 1.0 or k_y < 1.0
        return ActuatorSetpoint(
            c,
            x,
            w[0],
            (w[1], w[2], w[3]),
            saturated,
            rho - w[0] if saturated else 0.0,
            (tq[0] - w[1], tq[1] - w[2], tq[2] - w[3]) if saturated else (0.0, 0.0, 0.0),
        )

    def _allocate(self, rho: float, tq: Sequence[float]) -> tuple[tuple[float, ...], float, float, float]:
        """Per-motor thrust fractions for ρ [N] and τ̄ [N m], by priority: roll/pitch, collective thrust, yaw.

        Returns
        -------
        frac : tuple of n floats
            Thrust fraction of each motor, in [0, 1].
        rho_a : float
            Collective thrust [N] kept (ρ moved into the range that leaves room for roll and pitch).
        k_rp, k_y : float
            Scales in [0, 1] of the roll/pitch and of the yaw torque (1: not reduced).
        """
        tmax = self.thrust_model.total_max
        b = self._b
        rp = self._motors_for(0.0, (tq[0], tq[1], 0.0))
        yw = self._motors_for(0.0, (0.0, 0.0, tq[2]))
        # 1) roll/pitch first (attitude authority), shifting the collective thrust if it must; 2) then yaw.
        k_rp = 1.0 if _rp_fits(b, rp, tmax) else _rp_scale(b, rp, tmax)
        krp = tuple(k_rp * v for v in rp)
        lo, hi = _thrust_interval(b, krp, tmax)
        rho_a = min(max(rho, lo), hi)
        g = tuple(bi * rho_a + v for bi, v in zip(b, krp, strict=True))  # thrust and roll/pitch, in range
        k_y = 1.0 if _fits(tuple(gi + yi for gi, yi in zip(g, yw, strict=True))) else _yaw_scale(g, yw)
        frac = tuple(min(max(gi + k_y * yi, 0.0), 1.0) for gi, yi in zip(g, yw, strict=True))
        return frac, rho_a, k_rp, k_y

    def _controls(self, frac: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, float, float, float]]:
        """Motor commands x_i for thrust fractions in [0, 1], and the clipped controls (r, p, y, T) giving them.

        Raises
        ------
        SetpointError
            If the controls are not finite.
        """
        x = tuple(self.thrust_model.fraction_to_command(v) for v in frac)
        c = mat_vec(self._mixer_inv, x)
        if not all(math.isfinite(v) for v in c):
            raise SetpointError(f"actuator controls overflowed ({c}): refusing to send them")
        r, p, y = (min(max(v, -1.0), 1.0) for v in c[:3])
        return x, (r, p, y, min(max(c[3], 0.0), 1.0))

    # -- normalised -> physical
    def motors(self, controls: Sequence[float]) -> tuple[float, ...]:
        """Per-motor commands x_i = mixer (r, p, y, T) (what PX4's mixer outputs, before clipping).

        Raises
        ------
        SetpointError
            If any control is not finite.
        """
        return mat_vec(self._mixer, _finite("controls", controls))

    def wrench(self, controls: Sequence[float]) -> tuple[float, Vec3]:
        """Thrust ρ [N] and torque τ̄ [N m] (body FRD) that normalised controls produce (motors clipped to [0, 1])."""
        m = self.max_thrust
        t = tuple(self.thrust_model.command_to_fraction(min(max(v, 0.0), 1.0)) * m for v in self.motors(controls))
        w = mat_vec(self._E, t)
        return w[0], (w[1], w[2], w[3])


def _read_only(a: np.ndarray) -> np.ndarray:
    """``a`` with writes refused (it mirrors tuples the conversions use)."""
    a.setflags(write=False)
    return a


def _thrust_interval(b: Sequence[float], v: Sequence[float], tmax: float) -> tuple[float, float]:
    """Collective thrusts [N] in [0, tmax] for which b ρ + v fits [0, 1] on every motor (lo > hi: none)."""
    lo = max(-vi / bi for bi, vi in zip(b, v, strict=True))
    hi = min((1.0 - vi) / bi for bi, vi in zip(b, v, strict=True))
    return max(0.0, lo), min(tmax, hi)


def _rp_fits(b: Sequence[float], rp: Sequence[float], tmax: float) -> bool:
    """Whether some collective thrust in [0, tmax] [N] makes room on every motor for the roll/pitch fractions rp."""
    lo, hi = _thrust_interval(b, rp, tmax)
    return lo <= hi + 1e-12


def _fits(f: Sequence[float]) -> bool:
    """Whether every motor's thrust fraction is in [0, 1] (to 1e-12)."""
    return all(-1e-12 <= v <= 1.0 + 1e-12 for v in f)


def _rp_scale(b: Sequence[float], rp: Sequence[float], tmax: float) -> float:
    """Largest k in [0, 1] for which some collective ρ in [0, tmax] [N] puts every motor's b ρ + k rp in [0, 1].

    Closed form (a bisection over the fit test gives the same k to rounding, ~10× slower,
    which matters when the motor-lag lead saturates the mixer at every step of a 1 kHz loop). With lo(k) =
    max_i(−k rp_i / b_i) and hi(k) = min_j((1 − k rp_j) / b_j), the conditions lo ≤ hi, hi ≥ 0 and lo ≤ tmax are
    each linear in k: k a ≤ c with c > 0.
    """
    k = 1.0
    r = [ri / bi for ri, bi in zip(rp, b, strict=True)]
    inv = [1.0 / bi for bi in b]
    for j in range(len(b)):
        if rp[j] > 0.0:
            k = min(k, 1.0 / rp[j])  # hi >= 0
        if rp[j] < 0.0:
            k = min(k, tmax * b[j] / -rp[j])  # lo <= tmax
        for i in range(len(b)):
            a = r[j] - r[i]
            if a > 0.0:
                k = min(k, inv[j] / a)  # lo <= hi
    return max(0.0, k)


def _yaw_scale(g: Sequence[float], yw: Sequence[float]) -> float:
    """Largest k in [0, 1] that keeps every motor's g_i + k yw_i in [0, 1] (g: thrust and roll/pitch, in range)."""
    k = 1.0
    for gi, yi in zip(g, yw, strict=True):
        if yi > 0.0:
            k = min(k, (1.0 - gi) / yi)
        elif yi < 0.0:
            k = min(k, gi / -yi)
    return max(0.0, k)
