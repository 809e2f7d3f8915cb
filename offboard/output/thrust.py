"""The thrust model: ρ [N] to the autopilot's normalised thrust [0, 1] and back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from offboard.config.airframe import Airframe
from offboard.physics.params import ParameterError

__all__ = ["SetpointError", "ThrustModel", "ThrustSetpoint"]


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
        if f <= 0.0 or fraction <= 0.0:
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

    def command(self, thrust: float) -> tuple[float, bool]:
        """:meth:`normalize` as (normalised command, saturated): the same values, no object made.

        Raises
        ------
        SetpointError
            If ``thrust`` is not finite.
        """
        rho = float(thrust)
        if rho - rho != 0.0:  # ±inf or NaN
            _finite("thrust", (thrust,))
        tmax = self.rotors * self.max_thrust  # total_max
        achieved = 0.0 if rho < 0.0 else rho  # min(max(ρ, 0), total_max), as the builtins compare
        achieved = tmax if tmax < achieved else achieved
        x = self.fraction_to_command(achieved / tmax)
        x = 0.0 if x < 0.0 else x
        x = 1.0 if x > 1.0 else x
        return x, rho - achieved != 0.0

    def thrust(self, normalized: float) -> float:
        """Collective thrust [N] for a normalised command (clipped to [0, 1])."""
        (x,) = _finite("normalised thrust", (normalized,))
        x = min(max(x, 0.0), 1.0)
        return self.total_max * self.command_to_fraction(x)
