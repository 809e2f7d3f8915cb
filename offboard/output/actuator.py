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
        frac, rho_a, k_rp, k_y = self._allocate(rho, tq)
        w = self.effectiveness @ (frac * self.max_thrust)
        x, c = self._controls(frac)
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

    def _allocate(self, rho: float, tq: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        """Per-motor thrust fractions for ρ [N] and τ̄ [N m], by priority: roll/pitch, collective thrust, yaw.

        Returns
        -------
        frac : ndarray (n,)
            Thrust fraction of each motor, in [0, 1].
        rho_a : float
            Collective thrust [N] kept (ρ moved into the range that leaves room for roll and pitch).
        k_rp, k_y : float
            Scales in [0, 1] of the roll/pitch and of the yaw torque (1: not reduced).
        """
        tmax = self.thrust_model.total_max
        b = self._motors_for(1.0, (0.0, 0.0, 0.0))  # per-motor fraction per newton of collective thrust (> 0)
        rp = self._motors_for(0.0, (tq[0], tq[1], 0.0))
        yw = self._motors_for(0.0, (0.0, 0.0, tq[2]))
        # 1) roll/pitch first (attitude authority), shifting the collective thrust if it must; 2) then yaw.
        k_rp = 1.0 if _rp_fits(b, rp, tmax) else _rp_scale(b, rp, tmax)
        lo, hi = _thrust_interval(b, k_rp * rp, tmax)
        rho_a = min(max(rho, lo), hi)
        g = b * rho_a + k_rp * rp  # thrust and roll/pitch, in range
        k_y = 1.0 if _fits(g + yw) else _yaw_scale(g, yw)
        frac = np.clip(g + k_y * yw, 0.0, 1.0)
        return frac, rho_a, k_rp, k_y

    def _controls(self, frac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Motor commands x_i for thrust fractions in [0, 1], and the clipped controls (r, p, y, T) giving them.

        Raises
        ------
        SetpointError
            If the controls are not finite.
        """
        x = np.array([self.thrust_model.fraction_to_command(float(v)) for v in frac])
        c = self._mixer_inv @ x
        c[:3] = np.clip(c[:3], -1.0, 1.0)
        c[3] = min(max(float(c[3]), 0.0), 1.0)
        if not np.all(np.isfinite(c)):
            raise SetpointError(f"actuator controls overflowed ({c}): refusing to send them")
        return x, c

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


def _thrust_interval(b: np.ndarray, v: np.ndarray, tmax: float) -> tuple[float, float]:
    """Collective thrusts [N] in [0, tmax] for which b ρ + v fits [0, 1] on every motor (lo > hi: none)."""
    return max(0.0, float(np.max(-v / b))), min(tmax, float(np.min((1.0 - v) / b)))


def _rp_fits(b: np.ndarray, rp: np.ndarray, tmax: float) -> bool:
    """Whether some collective thrust in [0, tmax] [N] makes room on every motor for the roll/pitch fractions rp."""
    lo, hi = _thrust_interval(b, rp, tmax)
    return lo <= hi + 1e-12


def _fits(f: np.ndarray) -> bool:
    """Whether every motor's thrust fraction is in [0, 1] (to 1e-12)."""
    return bool(np.all(f >= -1e-12) and np.all(f <= 1.0 + 1e-12))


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
