"""Motor-lag compensation of the commanded body torque for ``--output actuator``: lead that conserves impulse.

The rotors follow their command through a first-order lag of time constant T_m (the vehicle file's
``rotors.time_constant``), so a torque the controller asks for in a step reaches the body late, and the angular
impulse missing meanwhile, ΔL = ∫(τ̄ − τ_m) dt [N m s], stays in the real body as a rate error ΔL / J. The
IDA-PBC law has no memory: it takes that rate as the desired body's own velocity, i.e. as a momentum
N ΔL / J (docs/conventions.md), so with N ≫ J (the precompensated system (10) has unit inertia) a 20 ms motor lag alone
multiplies the effect of a step disturbance many times (docs/impulse.md).

:class:`MotorLagCompensator` keeps a replica of the motor lag, per body axis (roll, pitch, yaw),

    m ← c_a + (m − c_a) exp(−h / T_m)                     modelled motor torque [N m] under the held command c_a
    D ← D + ∫ (τ̄ − m) dt                                  impulse asked for but not yet delivered [N m s]

and asks the mixer for

    c = τ̄ + g (τ̄ − m) + k D,     g = 2 ω_c T_m − 1,   k = ω_c² T_m

so that the modelled torque tracks τ̄ as a critically damped second order of bandwidth ω_c [rad/s] with zero
impulse error (∫(τ̄ − m) dt → 0): a step is sped up by the lead g and the impulse lost while the motors (or the
mixer's saturation) could not follow is repaid afterwards by k D. The mixer's *achieved* torque (after its
saturation handling) is what the replica integrates (:meth:`commit`), so saturation is accounted for, not hidden;
|D| is bounded by ``max_deficit`` [N m s] (anti-windup: a request beyond the vehicle's authority is not repaid
without bound), and every step reports whether it clamped.

Costs, stated: the high-frequency gain from τ̄ to c is 1 + g = 2 ω_c T_m (8 for ω_c = 200 rad/s, T_m = 20 ms), so
noise on the controller's inputs (rates, sensor) reaches the motors 2 ω_c T_m times larger; the compensation
needs the loop period h well below 1/ω_c (ω_c is reduced to 0.3 / h per step if the loop is slower); it corrects
only the *modelled* lag (not link latency or the sensor's sample-and-hold). T_m = 0 makes it a pass-through.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3

__all__ = ["LeadOutput", "MotorLagCompensator", "MotorLeadParams"]

_MAX_OMEGA_H = 0.3  # largest ω_c h used: the discrete replica stays well damped below it


@dataclass(frozen=True)
class MotorLeadParams:
    """Parameters of :class:`MotorLagCompensator`.

    Parameters
    ----------
    time_constant : float
        Motor lag T_m [s], ≥ 0 (the vehicle file's ``rotors.time_constant``); 0 disables the compensation.
    bandwidth : float
        ω_c [rad/s], > 0: the modelled torque follows a step as a critically damped second order of this
        bandwidth. The high-frequency gain is 2 ω_c T_m; choose ω_c ≥ 1 / (2 T_m) (gain ≥ 1).
    max_deficit : float
        Bound of |D| [N m s] per axis, ≥ 0 (anti-windup). Default 0.03 N m s: about the impulse a full-authority
        roll step (1.4 N m on the 1 kg quad X) loses to a 20 ms lag.
    max_gap : float
        Longest loop period [s] the replica integrates over; a longer gap (or time going backwards) resets it.
    """

    time_constant: float
    bandwidth: float = 200.0
    max_deficit: float = 0.03
    max_gap: float = 0.05

    def __post_init__(self) -> None:
        for name, positive in (("time_constant", False), ("bandwidth", True), ("max_deficit", False),
                               ("max_gap", True)):
            v = getattr(self, name)
            try:
                f = float(v)
            except (TypeError, ValueError):
                raise ParameterError(f"motor lead {name} must be a number, got {v!r}") from None
            if not math.isfinite(f) or f < 0.0 or (positive and f == 0.0):
                rule = "> 0" if positive else ">= 0"
                raise ParameterError(f"motor lead {name} must be finite and {rule}, got {v!r}")
            object.__setattr__(self, name, f)
        if self.time_constant > 0.0 and 2.0 * self.bandwidth * self.time_constant < 1.0:
            raise ParameterError(
                f"motor lead bandwidth {self.bandwidth} rad/s is slower than the motors (T_m = {self.time_constant}"
                f" s): it must be at least 1 / (2 T_m) = {0.5 / self.time_constant:.1f} rad/s, or set T_m = 0")

    def bandwidth_at(self, h: float) -> float:
        """The bandwidth [rad/s] in effect at a loop period ``h`` [s] (0: the first step): ω_c, reduced to 0.3 / h
        when the loop is slower (module docstring)."""
        return self.bandwidth if h == 0.0 else min(self.bandwidth, _MAX_OMEGA_H / h)

    def gains(self, h: float) -> tuple[float, float]:
        """(g, k) of the lead for a loop period ``h`` [s] (0: the first step): g = 2 ω T_m − 1 (at least 0) and
        k = ω² T_m [1/s] with ω = :meth:`bandwidth_at` h."""
        wc = self.bandwidth_at(h)
        return max(0.0, 2.0 * wc * self.time_constant - 1.0), wc * wc * self.time_constant


@dataclass(frozen=True)
class LeadOutput:
    """One step of :class:`MotorLagCompensator`.

    Attributes
    ----------
    torque : Vec3
        Torque [N m], body FRD, to ask the mixer for.
    deficit : Vec3
        Undelivered impulse D [N m s] per axis (roll, pitch, yaw) before this step's command.
    clamped : bool
        |D| hit ``max_deficit`` on some axis this step (the request exceeds what the motors can deliver).
    """

    torque: Vec3
    deficit: Vec3
    clamped: bool


class MotorLagCompensator:
    """Impulse-conserving lead on the commanded body torque (see the module docstring).

    Call :meth:`step` with the controller's torque every loop, send the result through the mixer, then
    :meth:`commit` the torque the mixer achieved.

    Parameters
    ----------
    params : MotorLeadParams
    """

    def __init__(self, params: MotorLeadParams) -> None:
        self.params = params
        self._m = [0.0, 0.0, 0.0]  # modelled motor torque [N m]
        self._d = [0.0, 0.0, 0.0]  # undelivered impulse [N m s]
        self._u = [0.0, 0.0, 0.0]  # last request τ̄ [N m]
        self._c = [0.0, 0.0, 0.0]  # last achieved command [N m]
        self._t: float | None = None
        self._committed = True
        self._saturated = False  # the last request was beyond the rotors' authority (anti-wind-up)

    def reset(self) -> None:
        """Forget the replica: the next step starts from motors at the requested torque, nothing owed."""
        self._t = None
        self._d = [0.0, 0.0, 0.0]

    @property
    def deficit(self) -> Vec3:
        """Undelivered impulse D [N m s] per axis (roll, pitch, yaw), body FRD."""
        return (self._d[0], self._d[1], self._d[2])

    def step(self, t: float, torque: Sequence[float]) -> LeadOutput:
        """The torque to command at vehicle time ``t`` [s] for the controller's ``torque`` τ̄ [N m] (body FRD).

        Raises
        ------
        ValueError
            If ``t`` or ``torque`` is not finite (nothing is updated then).
        """
        u = [float(v) for v in torque]
        if len(u) != 3 or not all(math.isfinite(v) for v in u) or not math.isfinite(t):
            raise ValueError(f"motor lead needs a finite time and 3 finite torques [N m], got t={t!r}, {torque!r}")
        p = self.params
        clamped = False
        if p.time_constant == 0.0:
            return LeadOutput((u[0], u[1], u[2]), (0.0, 0.0, 0.0), False)
        h = math.nan if self._t is None else t - self._t
        if not (0.0 < h <= p.max_gap) or not self._committed:
            # first step, a gap, time going back, or the last command never reached the mixer: restart
            self._m = list(u)
            self._d = [0.0, 0.0, 0.0]
            h = 0.0
        else:
            tm = p.time_constant
            a = math.exp(-h / tm)
            for i in range(3):
                c, m0 = self._c[i], self._m[i]
                delivered = c * h + (m0 - c) * tm * (1.0 - a)  # ∫ m dt over the hold, exact for first order
                d = self._d[i] + self._u[i] * h - delivered
                if self._saturated and abs(d) > abs(self._d[i]):
                    d = self._d[i]  # no wind-up: what the rotors could never give is not owed later
                if abs(d) > p.max_deficit:
                    d = math.copysign(p.max_deficit, d)
                    clamped = True
                self._d[i] = d
                self._m[i] = c + (m0 - c) * a
        self._t = t
        self._u = u
        g, k = p.gains(h)
        out = tuple(u[i] + g * (u[i] - self._m[i]) + k * self._d[i] for i in range(3))
        self._committed = False
        return LeadOutput((out[0], out[1], out[2]), self.deficit, clamped)

    def commit(self, achieved: Sequence[float], beyond_authority: bool = False) -> None:
        """The torque [N m] (body FRD) the mixer actually commanded after :meth:`step` (its saturation included).

        ``beyond_authority``: the controller's request *itself* (not the lead's output) is more than the rotors can
        give. The undelivered impulse then does not grow until the next step (anti-wind-up): torque the rotors could
        never give is not owed, and so not repaid after the request has ended. A lead output that saturates while
        the request is within authority (a step near authority) keeps its deficit, repaid as soon as it can be.

        Raises
        ------
        ValueError
            If ``achieved`` is not 3 finite numbers (the replica then restarts at the next step).
        """
        c = [float(v) for v in achieved]
        if len(c) != 3 or not all(math.isfinite(v) for v in c):
            self._committed = False
            raise ValueError(f"motor lead: the achieved torque must be 3 finite numbers [N m], got {achieved!r}")
        self._c = c
        self._saturated = bool(beyond_authority)
        self._committed = True
