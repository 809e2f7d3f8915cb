"""Momentum-based observer of the external wrench (f_e world, τ_e body), with no force sensor.

A generalised-momentum observer: each residual is a first-order low-pass (bandwidth K [rad/s]) of the true
wrench, discretised exactly for a wrench held over the sample interval, with a hover bias calibration and a
validity flag. The model, its discretisation and the validity rule are in docs/observer.md ("The model and its
discretisation").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from offboard.physics.params import ParameterError, VehicleParams, as_vector3
from offboard.physics.rotations import Vec3

__all__ = ["ObserverParams", "WrenchEstimate", "WrenchObserver"]


@dataclass(frozen=True)
class ObserverParams:
    """Observer tuning.

    Parameters
    ----------
    bandwidth_force : float
        K_f [rad/s] of the force residual (time constant 1/K_f), > 0.
    bandwidth_torque : float
        K_τ [rad/s] of the torque residual, > 0.
    drag : Vec3
        Known linear drag of the vehicle [N s/m] per world axis, ≥ 0 (its force is not reported as external).
    max_gap : float
        Longest time [s] between two samples that keeps the estimate valid, > 0.
    """

    bandwidth_force: float = 10.0
    bandwidth_torque: float = 10.0
    drag: Vec3 = (0.0, 0.0, 0.0)
    max_gap: float = 0.1

    def __post_init__(self) -> None:
        for name in ("bandwidth_force", "bandwidth_torque", "max_gap"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0.0:
                raise ParameterError(f"observer {name} must be finite and > 0, got {v!r}")
        d = as_vector3("observer drag", self.drag)
        if min(d) < 0.0:
            raise ParameterError(f"observer drag must be >= 0 [N s/m] on every axis, got {d}")
        object.__setattr__(self, "drag", d)


class WrenchEstimate(NamedTuple):
    """The observer's output.

    Attributes
    ----------
    force : Vec3
        f̂_e [N], world NED, bias removed.
    torque : Vec3
        τ̂_e [N m], body FRD about the CoG, bias removed.
    valid : bool
        True once the residuals have converged on fresh data: 4 / min(K_f, K_τ) seconds of continuous samples,
        none more than ``max_gap`` apart.
    """

    force: Vec3
    torque: Vec3
    valid: bool


_INVALID = WrenchEstimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)


class WrenchObserver:
    """Momentum-based external wrench observer (model and discretisation: docs/observer.md).

    Parameters
    ----------
    vehicle : VehicleParams
        m, J, g of the real vehicle.
    params : ObserverParams
        Bandwidths, known drag, staleness limit.
    """

    def __init__(self, vehicle: VehicleParams, params: ObserverParams | None = None) -> None:
        self.vehicle = vehicle
        self.params = params or ObserverParams()
        self._J = vehicle.inertia
        self._bias_f: Vec3 = (0.0, 0.0, 0.0)
        self._bias_t: Vec3 = (0.0, 0.0, 0.0)
        self._cal: list[float] | None = None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the history: the next sample only initialises; the estimate is invalid until it re-converges."""
        self._prev: tuple | None = None
        self._rf = [0.0, 0.0, 0.0]
        self._rt = [0.0, 0.0, 0.0]
        self._settled = 0.0

    def start_bias_calibration(self) -> None:
        """Begin averaging the residual (hover, free of contact); the current bias is kept until finished."""
        self._cal = [0.0] * 7

    def finish_bias_calibration(self) -> tuple[Vec3, Vec3]:
        """End the calibration and subtract the averaged residual from now on.

        Returns
        -------
        (force_bias [N] world, torque_bias [N m] body)

        Raises
        ------
        RuntimeError
            If no calibration was started or no valid sample was seen during it.
        """
        cal, self._cal = self._cal, None
        if cal is None or cal[6] <= 0.0:
            raise RuntimeError("bias calibration saw no valid sample: hover free of contact for at least 4/K s")
        n = cal[6]
        self._bias_f = (cal[0] / n, cal[1] / n, cal[2] / n)
        self._bias_t = (cal[3] / n, cal[4] / n, cal[5] / n)
        return self._bias_f, self._bias_t

    @property
    def bias(self) -> tuple[Vec3, Vec3]:
        """The bias [N] world and [N m] body currently subtracted."""
        return self._bias_f, self._bias_t

    # ------------------------------------------------------------------ update
    def update(
        self,
        t: float,
        velocity: Sequence[float],
        rates: Sequence[float],
        body_z_world: Sequence[float],
        thrust: float,
        torque: Sequence[float],
    ) -> WrenchEstimate:
        """Take one sample and return the estimate.

        Parameters
        ----------
        t : float
            Sample time [s] on the vehicle's clock (strictly increasing; otherwise the sample resets the observer).
        velocity : 3 floats
            ẋ [m/s], world NED.
        rates : 3 floats
            ω [rad/s], body FRD.
        body_z_world : 3 floats
            R e₃, the body z axis in world NED (third column of R(η)).
        thrust : float
            ρ [N] applied along −z_b since the previous sample.
        torque : 3 floats
            τ̄ [N m] applied (body FRD) since the previous sample.
        """
        v0, v1, v2 = velocity
        w0, w1, w2 = rates
        b0, b1, b2 = body_z_world
        tq0, tq1, tq2 = torque
        if not all(map(math.isfinite, (t, v0, v1, v2, w0, w1, w2, b0, b1, b2, thrust, tq0, tq1, tq2))):
            self.reset()
            return _INVALID
        cur = self._sample(t, v0, v1, v2, w0, w1, w2, b0, b1, b2)
        prev = self._prev
        self._prev = cur
        if prev is None:
            return _INVALID
        dt = t - prev[0]
        if not 0.0 < dt <= self.params.max_gap:
            self.reset()
            self._prev = cur
            return _INVALID
        fm, tm = self._modelled_wrench(prev, cur, thrust, (tq0, tq1, tq2))
        self._advance_residuals(prev, cur, dt, fm, tm)
        valid = self._settle(dt)
        if valid and self._cal is not None:
            self._accumulate_calibration()
        return self._estimate(valid)

    def _sample(
        self,
        t: float,
        v0: float,
        v1: float,
        v2: float,
        w0: float,
        w1: float,
        w2: float,
        b0: float,
        b1: float,
        b2: float,
    ) -> tuple:
        """The stored sample: t [s], ẋ [m/s], L = Jω [N m s], R e₃, and the gyroscopic term ω × Jω [N m]."""
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self._J
        h0 = j00 * w0 + j01 * w1 + j02 * w2
        h1 = j10 * w0 + j11 * w1 + j12 * w2
        h2 = j20 * w0 + j21 * w1 + j22 * w2
        # ω × Jω (gyroscopic term) at this sample.
        g0 = w1 * h2 - w2 * h1
        g1 = w2 * h0 - w0 * h2
        g2 = w0 * h1 - w1 * h0
        return (t, v0, v1, v2, h0, h1, h2, b0, b1, b2, g0, g1, g2)

    def _modelled_wrench(self, prev: tuple, cur: tuple, thrust: float, torque: Vec3) -> tuple[Vec3, Vec3]:
        """The non-environment force [N] (world) and torque [N m] (body) over the interval between two samples."""
        _, v0, v1, v2, _, _, _, b0, b1, b2, g0, g1, g2 = cur
        tq0, tq1, tq2 = torque
        m = self.vehicle.mass
        g = self.vehicle.gravity
        d0, d1, d2 = self.params.drag
        # Modelled force over the interval (world): gravity, thrust along −R e3, drag; trapezoid in the state.
        fm0 = -thrust * 0.5 * (b0 + prev[7]) - d0 * 0.5 * (v0 + prev[1])
        fm1 = -thrust * 0.5 * (b1 + prev[8]) - d1 * 0.5 * (v1 + prev[2])
        fm2 = m * g - thrust * 0.5 * (b2 + prev[9]) - d2 * 0.5 * (v2 + prev[3])
        # Modelled torque (body): applied torque minus the gyroscopic term.
        tm0 = tq0 - 0.5 * (g0 + prev[10])
        tm1 = tq1 - 0.5 * (g1 + prev[11])
        tm2 = tq2 - 0.5 * (g2 + prev[12])
        return (fm0, fm1, fm2), (tm0, tm1, tm2)

    def _advance_residuals(self, prev: tuple, cur: tuple, dt: float, fm: Vec3, tm: Vec3) -> None:
        """Move the residuals towards the momentum change [N, N m] minus the modelled wrench over dt [s]."""
        _, v0, v1, v2, h0, h1, h2 = cur[:7]
        fm0, fm1, fm2 = fm
        tm0, tm1, tm2 = tm
        p = self.params
        m = self.vehicle.mass
        inv = 1.0 / dt
        af = 1.0 - math.exp(-p.bandwidth_force * dt)
        at = 1.0 - math.exp(-p.bandwidth_torque * dt)
        rf, rt = self._rf, self._rt
        rf[0] += af * (m * (v0 - prev[1]) * inv - fm0 - rf[0])
        rf[1] += af * (m * (v1 - prev[2]) * inv - fm1 - rf[1])
        rf[2] += af * (m * (v2 - prev[3]) * inv - fm2 - rf[2])
        rt[0] += at * ((h0 - prev[4]) * inv - tm0 - rt[0])
        rt[1] += at * ((h1 - prev[5]) * inv - tm1 - rt[1])
        rt[2] += at * ((h2 - prev[6]) * inv - tm2 - rt[2])

    def _settle(self, dt: float) -> bool:
        """Add dt [s] of continuous data; True once it reaches 4 / min(K_f, K_τ) seconds."""
        p = self.params
        self._settled += dt
        return self._settled >= 4.0 / min(p.bandwidth_force, p.bandwidth_torque)

    def _accumulate_calibration(self) -> None:
        """Add the current residuals [N, N m] to the running bias sum."""
        c, rf, rt = self._cal, self._rf, self._rt
        c[0] += rf[0]
        c[1] += rf[1]
        c[2] += rf[2]
        c[3] += rt[0]
        c[4] += rt[1]
        c[5] += rt[2]
        c[6] += 1.0

    def _estimate(self, valid: bool) -> WrenchEstimate:
        """The residuals less the calibrated bias, as force [N] world and torque [N m] body."""
        rf, rt = self._rf, self._rt
        bf, bt = self._bias_f, self._bias_t
        return WrenchEstimate(
            (rf[0] - bf[0], rf[1] - bf[1], rf[2] - bf[2]), (rt[0] - bt[0], rt[1] - bt[1], rt[2] - bt[2]), valid
        )
