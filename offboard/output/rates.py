"""Body torque τ̄ [N m] to a body-rate setpoint [rad/s] FRD through a model of the autopilot's rate loop; rate-loop
warnings.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.config.airframe import RATE_GAIN_RANGE
from offboard.output.thrust import SetpointError, _finite
from offboard.physics.params import DesiredPhysics, ParameterError, as_matrix3, as_vector3
from offboard.physics.rotations import Mat3, Vec3
from offboard.physics.smallmat import inverse

__all__ = [
    "DeadTimePredictor",
    "PiRateSetpoint",
    "RateLoopWarning",
    "RateSetpoint",
    "RateSetpointModel",
    "TorqueTrim",
    "desired_poles",
    "rate_loop_warnings",
]


def _mat_vec(M: Sequence[Sequence[float]], v: Sequence[float]) -> Vec3:
    """M v for a 3×3 M (rows) and a 3-vector."""
    return (M[0][0] * v[0] + M[0][1] * v[1] + M[0][2] * v[2], M[1][0] * v[0] + M[1][1] * v[1] + M[1][2] * v[2],
            M[2][0] * v[0] + M[2][1] * v[1] + M[2][2] * v[2])


def _refuse(name: str, values: Sequence[float]) -> None:
    """Raise the :class:`SetpointError` of ``thrust._finite`` for ``values`` (one of them is not finite)."""
    _finite(name, values)
    raise SetpointError(f"non-finite {name} {tuple(values)}: refusing to build a setpoint")  # not reached


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    """a × b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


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
        # J⁻¹ in plain floats (smallmat): the same bits whatever the CPU's LAPACK kernel (1 / J_ii for a diagonal J)
        object.__setattr__(self, "_Jinv", inverse(J))

    def _jw(self, w: Sequence[float]) -> Vec3:
        return _mat_vec(self.inertia, w)

    def acceleration(self, torque: Sequence[float]) -> Vec3:
        """J⁻¹τ [rad/s²]: the angular acceleration a body torque ``torque`` [N m] alone gives (body FRD)."""
        return _mat_vec(self._Jinv, torque)  # type: ignore[attr-defined]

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
        c = _cross(w, self._jw(w))
        a = self.acceleration((tq[0] - c[0], tq[1] - c[1], tq[2] - c[2]))
        tc = self.time_constants
        req = [w[i] + tc[i] * a[i] for i in range(3)]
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
        c = _cross(w, self._jw(w))
        return (ja[0] + c[0], ja[1] + c[1], ja[2] + c[2])


class DeadTimePredictor:
    """The body rate [rad/s] one dead time ahead, from the rate setpoints already sent (docs/dead-time.md).

    Model per axis (the one ``offboard identify`` fits, end to end from the setpoint's stamp to the reported rate):
    ``T ω̇(t) = ω_sp(t − D) − ω(t)``. A setpoint stamped t acts from t + D, so by then the rate has moved under the
    setpoints sent in (t − D, t], which are known: with each held until the next,
    ω̂(t + D) = the exact first-order response from ω(t) to that sequence. Commanding the acceleration from ω̂(t + D)
    instead of ω(t) keeps the delay a pure delay of the commanded torque instead of a loss of damping.

    With the external torque τ_e measured (``--wrench sensor``), the model is the body's whole balance
    ``T ω̇ = ω_sp(t − D) + E/T_i − ω + T J⁻¹τ_e``: each setpoint's target is shifted by the loop's integrator
    term E/T_i it was sent with (the replica's, ``offset``) and by ``bias`` = T J⁻¹τ_e, the sensed torque held over
    the horizon. Where a contact holds the body against the asked torque, the target is then the measured rate and
    the prediction no change (docs/dead-time.md, "A held body"); without ``bias`` it is the free-flight model above.

    Parameters
    ----------
    dead_times : 3 floats
        D [s] per axis, in [0, 0.5]; 0 on an axis returns the measured rate unchanged.
    time_constants : 3 floats
        T [s] per axis, > 0.
    """

    def __init__(self, dead_times: Sequence[float], time_constants: Sequence[float]) -> None:
        d = as_vector3("rate-loop dead times", dead_times)
        if not all(0.0 <= x <= 0.5 for x in d):
            raise ParameterError(f"rate-loop dead times must be in [0, 0.5] s per axis, got {d}")
        tc = as_vector3("rate-loop time constants T_r", time_constants)
        if min(tc) <= 0.0:
            raise ParameterError(f"rate-loop time constants T_r must be > 0 [s] per axis, got {tc}")
        self.dead_times: Vec3 = d
        self.time_constants: Vec3 = tc
        self.active = max(d) > 0.0
        self._d_max = max(d)
        # (stamp [s], rate setpoint [rad/s], integrator term E/T_i [rad/s] it was sent with) in send order
        self._sent: deque[tuple[float, Vec3, Vec3]] = deque()

    def reset(self) -> None:
        """Forget the setpoints sent (the autopilot's loop starts afresh, or the stream was interrupted)."""
        self._sent.clear()

    def record(self, t: float, rate_setpoint: Sequence[float], offset: Sequence[float] | None = None) -> None:
        """The rate setpoint [rad/s] sent with stamp ``t`` [s] (vehicle time), and the loop's integrator term
        E/T_i [rad/s] the conversion sent it with (None: zero)."""
        off = (0.0, 0.0, 0.0) if offset is None else (float(offset[0]), float(offset[1]), float(offset[2]))
        self._push(float(t), (float(rate_setpoint[0]), float(rate_setpoint[1]), float(rate_setpoint[2])), off)

    def _push(self, t: float, rate_setpoint: Vec3, offset: Vec3) -> None:
        """:meth:`record` of values already floats (the conversion's own)."""
        sent = self._sent
        if sent and t < sent[-1][0]:
            sent.clear()  # the clock went back: nothing sent before is known to act after now
        sent.append((t, rate_setpoint, offset))
        horizon = t - self._d_max
        while len(sent) > 1 and sent[1][0] <= horizon:  # keep the one in force at t − D_max
            sent.popleft()

    def predict(self, t: float, rates: Sequence[float], bias: Sequence[float] | None = None) -> Vec3:
        """ω̂(t + D) [rad/s] per axis from ω(t) = ``rates`` and the setpoints recorded before ``t``; ``bias``
        [rad/s]: T J⁻¹τ_e of the measured external torque (then each target also carries its integrator term).

        An axis without a setpoint in force at t − D (just after a reset) keeps the measured rate: with nothing
        known to act, the best guess is no change.
        """
        out = [float(rates[0]), float(rates[1]), float(rates[2])]
        sent = self._sent
        if not self.active or not sent:
            return (out[0], out[1], out[2])
        seq = tuple(sent)  # one copy per call (indexing a deque's middle walks its blocks)
        n = len(seq)
        exp = math.exp
        dead, tcs = self.dead_times, self.time_constants
        k, last = 0, None
        factors: list[float] = []
        for i in range(3):
            d = dead[i]
            if d <= 0.0:
                continue
            tau = tcs[i]
            if (d, tau) != last:
                # the setpoint in force at t − D, and each held setpoint's decay factor: they depend on (D, T)
                # alone, so the axes of one (D, T) (roll and pitch, as a rule) share them (the same numbers)
                last = (d, tau)
                start = t - d
                k = 0
                while k + 1 < n and seq[k + 1][0] <= start:
                    k += 1
                if seq[k][0] > start:
                    factors = []
                    k = -1  # nothing known in force at t − D
                    continue
                factors = []
                s = t
                for j in range(k + 1, n):
                    tk = seq[j][0]
                    if tk >= t:
                        break
                    sw = tk + d
                    factors.append(exp(-(sw - s) / tau))
                    s = sw
                factors.append(exp(-(t + d - s) / tau))  # the last one held, to t + D
            if k < 0:
                continue
            # the response to the setpoints held in turn; the same operations, in the same order, as the model
            w = out[i]
            if bias is None:
                cur = seq[k][1][i]
                for j in range(len(factors) - 1):
                    w = cur + (w - cur) * factors[j]
                    cur = seq[k + 1 + j][1][i]
            else:
                b = float(bias[i])
                cur = seq[k][1][i] + seq[k][2][i] + b
                for j in range(len(factors) - 1):
                    w = cur + (w - cur) * factors[j]
                    e = seq[k + 1 + j]
                    cur = e[1][i] + e[2][i] + b
            out[i] = cur + (w - cur) * factors[-1]
        return (out[0], out[1], out[2])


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
    dead_times : 3 floats or None
        The rate loop's dead time D [s] per axis (vehicle file); None or zeros: no compensation (the conversion
        is then exactly the one without dead time). With D the acceleration is asked from the rate predicted
        one dead time ahead (:class:`DeadTimePredictor`; with the measured external torque when given), and the
        replica integrates that predicted error.
    gains : 3 floats or None
        The rate loop's gain g per axis in [0.5, 2]: the angular acceleration it realises per one the model asks, as
        ``offboard verify`` measures it at the body's own frequencies — an empirical ratio, not a model: the
        setpoint-to-rate lag T_r (and the dead time) stay as identified, in the predictor and the hold factor. The
        proportional error asked is divided by g, as for a loop whose proportional gain is g J/T_r (the
        integrator replica's term is not: it stands for the loop's own state; its clamp in rad is divided by g, as
        such a loop's clamp in N m is reached at a g-th of the error). None or ones: exactly the conversion
        without it.
    """

    def __init__(self, model: RateSetpointModel, integral_times: Sequence[float] | None = None,
                 sample_period: float = 0.0, integral_limit: float | None = None,
                 dead_times: Sequence[float] | None = None, gains: Sequence[float] | None = None) -> None:
        self.model = model
        g = as_vector3("rate-loop gains", gains if gains is not None else (1.0, 1.0, 1.0))
        lo, hi = RATE_GAIN_RANGE
        if not all(lo <= x <= hi for x in g):
            raise ParameterError(f"rate-loop gains must be in [{lo:g}, {hi:g}] per axis (realised / asked "
                                 f"acceleration), got {g}")
        self.gains: Vec3 = g
        self.predictor = DeadTimePredictor(dead_times if dead_times is not None else (0.0, 0.0, 0.0),
                                           model.time_constants)
        h = float(sample_period)
        if not (math.isfinite(h) and 0.0 <= h <= 0.1):
            raise ParameterError(f"sample_period must be in [0, 0.1] s, got {sample_period!r}")
        tr = model.time_constants
        # the hold's factor and the loop's gain in one factor on the asked error (x / 1.0 is x: no gain, same bits)
        self.zoh: Vec3 = tuple(  # type: ignore[assignment]
            (1.0 if h == 0.0 else (h / tr[i]) / (1.0 - math.exp(-h / tr[i]))) / g[i] for i in range(3))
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
            self.e_limit = tuple(lim * tr[i] / (J[i][i] * self.inv_ti[i]) / g[i]  # type: ignore[assignment]
                                 for i in range(3))
        self.integral = [0.0, 0.0, 0.0]  # E [rad], replica of ∫(ω_sp − ω) dt
        self._t: float | None = None
        self._last_e = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        """Forget the integrator replica (call when the autopilot resets its own: arming, mode entry)."""
        self.integral = [0.0, 0.0, 0.0]
        self._t = None
        self._last_e = (0.0, 0.0, 0.0)
        self.predictor.reset()

    def record(self, t: float, rate_setpoint: Sequence[float]) -> None:
        """A rate setpoint [rad/s] sent at ``t`` [s] without this conversion (the identification's own steps)."""
        if self.predictor.active:
            self.predictor.record(t, rate_setpoint)

    def rate_setpoint(self, torque: Sequence[float], rates: Sequence[float], t: float,
                      external_torque: Sequence[float] | None = None) -> RateSetpoint:
        """Rate setpoint for τ̄ [N m] at measured ω [rad/s] (body FRD), vehicle time ``t`` [s]; ``external_torque``
        [N m] body FRD when measured (the prediction then includes it, :class:`DeadTimePredictor`)."""
        o0, o1, o2, q0, q1, q2 = self.rate_values(torque, rates, t, external_torque)
        clipped = (q0 - o0, q1 - o1, q2 - o2)
        return RateSetpoint((o0, o1, o2), clipped[0] != 0.0 or clipped[1] != 0.0 or clipped[2] != 0.0, clipped)

    def rate_values(self, torque: Sequence[float], rates: Sequence[float], t: float,
                    external_torque: Sequence[float] | None = None) -> tuple[float, float, float, float, float, float]:
        """:meth:`rate_setpoint` as six floats: the rate setpoint to send (p, q, r) and the one requested before
        the rate limits clipped it [rad/s] body FRD (the same values, no objects made).

        The body of :meth:`RateSetpointModel.rate_setpoint` is written out here in plain float arithmetic, each
        expression in the order of operations of the model's (so every result keeps its bits); the checks are
        made in the same order and raise the same :class:`SetpointError`.
        """
        integral = self.integral
        if self._t is not None:
            dt = t - self._t
            dt = 0.0 if dt < 0.0 else dt  # min(max(dt, 0.0), 0.1), as the builtins compare
            dt = 0.1 if dt > 0.1 else dt
            last_e, e_limit = self._last_e, self.e_limit
            for i in range(3):
                # the error the loop has seen since the last setpoint, clamped as the loop clamps its integrator
                lim = e_limit[i]
                v = integral[i] + last_e[i] * dt
                v = -lim if -lim > v else v
                integral[i] = lim if lim < v else v
        self._t = t
        model = self.model
        pred = self.predictor
        active = pred.active
        shifted = False
        if active:  # ask the acceleration of the rate the setpoint will meet, one dead time ahead
            bias = None
            if external_torque is not None:  # the held body's balance (docs/dead-time.md, "A held body")
                e0, e1, e2 = float(external_torque[0]), float(external_torque[1]), float(external_torque[2])
                if not (e0 - e0 == 0.0 and e1 - e1 == 0.0 and e2 - e2 == 0.0):
                    _refuse("external torque", external_torque)
                (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = model._Jinv  # type: ignore[attr-defined]
                ae0 = m00 * e0 + m01 * e1 + m02 * e2
                ae1 = m10 * e0 + m11 * e1 + m12 * e2
                ae2 = m20 * e0 + m21 * e1 + m22 * e2
                tr, dd = model.time_constants, pred.dead_times
                bias = ((tr[0] + dd[0]) * ae0, (tr[1] + dd[1]) * ae1, (tr[2] + dd[2]) * ae2)
                shifted = True
            r0, r1, r2 = float(rates[0]), float(rates[1]), float(rates[2])
            if not (r0 - r0 == 0.0 and r1 - r1 == 0.0 and r2 - r2 == 0.0):
                _refuse("body rates", rates)
            l0, l1, l2 = pred.predict(t, (r0, r1, r2), bias)  # the rate the loop's error is taken against
            if shifted:
                w0, w1, w2 = l0 + -dd[0] * ae0, l1 + -dd[1] * ae1, l2 + -dd[2] * ae2  # the transit
            else:
                w0, w1, w2 = l0, l1, l2
        else:
            l0, l1, l2 = w0, w1, w2 = float(rates[0]), float(rates[1]), float(rates[2])
        # RateSetpointModel.rate_setpoint(torque, (w0, w1, w2)): ω + T_r ∘ J⁻¹(τ̄ − ω × Jω), clipped
        t0, t1, t2 = float(torque[0]), float(torque[1]), float(torque[2])
        if not (t0 - t0 == 0.0 and t1 - t1 == 0.0 and t2 - t2 == 0.0):
            _refuse("torque", torque)
        if not (w0 - w0 == 0.0 and w1 - w1 == 0.0 and w2 - w2 == 0.0):
            _refuse("body rates", (w0, w1, w2))
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = model.inertia
        h0 = j00 * w0 + j01 * w1 + j02 * w2
        h1 = j10 * w0 + j11 * w1 + j12 * w2
        h2 = j20 * w0 + j21 * w1 + j22 * w2
        d0 = t0 - (w1 * h2 - w2 * h1)
        d1 = t1 - (w2 * h0 - w0 * h2)
        d2 = t2 - (w0 * h1 - w1 * h0)
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = model._Jinv  # type: ignore[attr-defined]
        tc, mr = model.time_constants, model.max_rate
        b0 = w0 + tc[0] * (m00 * d0 + m01 * d1 + m02 * d2)
        b1 = w1 + tc[1] * (m10 * d0 + m11 * d1 + m12 * d2)
        b2 = w2 + tc[2] * (m20 * d0 + m21 * d1 + m22 * d2)
        if not (b0 - b0 == 0.0 and b1 - b1 == 0.0 and b2 - b2 == 0.0):
            raise SetpointError(f"rate setpoint overflowed ({[b0, b1, b2]}): refusing to send it")
        m0, m1, m2 = mr
        c0 = -m0 if -m0 > b0 else b0  # min(max(b, −max_rate), max_rate)
        c0 = m0 if m0 < c0 else c0
        c1 = -m1 if -m1 > b1 else b1
        c1 = m1 if m1 < c1 else c1
        c2 = -m2 if -m2 > b2 else b2
        c2 = m2 if m2 < c2 else c2
        # the model's clipped rate plus what it clipped, the zero-order hold, the integrator replica
        z, inv_ti = self.zoh, self.inv_ti
        i0, i1, i2 = integral[0] * inv_ti[0], integral[1] * inv_ti[1], integral[2] * inv_ti[2]
        q0 = w0 + z[0] * (c0 + (b0 - c0) - w0) - i0
        q1 = w1 + z[1] * (c1 + (b1 - c1) - w1) - i1
        q2 = w2 + z[2] * (c2 + (b2 - c2) - w2) - i2
        o0 = -m0 if -m0 > q0 else q0
        o0 = m0 if m0 < o0 else o0
        o1 = -m1 if -m1 > q1 else q1
        o1 = m1 if m1 < o1 else o1
        o2 = -m2 if -m2 > q2 else q2
        o2 = m2 if m2 < o2 else o2
        if not (q0 - q0 == 0.0 and q1 - q1 == 0.0 and q2 - q2 == 0.0):
            raise SetpointError(f"rate setpoint overflowed ({[q0, q1, q2]}): refusing to send it")
        self._last_e = (o0 - l0, o1 - l1, o2 - l2)
        if active:
            pred._push(t, (o0, o1, o2), (i0, i1, i2))
        return (o0, o1, o2, q0, q1, q2)


class TorqueTrim:
    """Slow trim of the commanded body torque so that the torque the rate loop realises matches it at low frequency,
    from the measured rigid-body balance (docs/dead-time.md, "The steady torque").

    A PI(D) rate loop's steady torque is set by gains the app does not know in N m: below the integrator's clamp by
    its integral gain (PX4 MC_ROLLRATE_I × MC_ROLLRATE_K, ArduPilot ATC_RAT_RLL_I), beyond it by the proportional
    gain (MC_ROLLRATE_P, ATC_RAT_RLL_P), both in normalised units times a torque per unit the app does not know.
    With the external torque measured (the tool's force/torque sensor), the torque the loop realised is known from
    the body's equation of motion, J ω̇ = τ_loop + τ_e − ω × Jω. A momentum observer of bandwidth ``bandwidth``
    gives r ≈ (τ_loop − τ̄(t − D)) low-passed (no differentiation of the noisy rate), and an integral of gain
    ``gain`` adds c (|c| ≤ ``limit`` per axis) to what the conversion is asked, until r = 0.

    Parameters
    ----------
    inertia : 3×3
        J [kg m²], body FRD.
    dead_times : 3 floats
        D [s] per axis: the torque asked at t is realised from t + D (0 without dead time).
    gain : float
        Integral gain [1/s] of the trim (> 0); keep it well below the observer's bandwidth and 1/D.
    bandwidth : float
        Momentum observer's bandwidth [rad/s] (> 0).
    limit : float
        Largest trim [N m] per axis (> 0).
    """

    def __init__(self, inertia: Mat3, dead_times: Sequence[float], gain: float = 8.0, bandwidth: float = 10.0,
                 limit: float = 0.5) -> None:
        J = as_matrix3("vehicle inertia J", inertia)
        d = as_vector3("rate-loop dead times", dead_times)
        if not all(0.0 <= x <= 0.5 for x in d):
            raise ParameterError(f"rate-loop dead times must be in [0, 0.5] s per axis, got {d}")
        for name, v in (("torque trim gain", gain), ("torque trim bandwidth", bandwidth), ("torque trim limit", limit)):
            if not (math.isfinite(v) and v > 0.0):
                raise ParameterError(f"{name} must be > 0, got {v!r}")
        self.inertia: Mat3 = J
        self.dead_times: Vec3 = d
        self.gain = float(gain)
        self.bandwidth = float(bandwidth)
        self.limit = float(limit)
        self.trim = [0.0, 0.0, 0.0]  # c [N m]
        self.residual: Vec3 = (0.0, 0.0, 0.0)  # r [N m]: realised minus asked, low-passed
        self._p = [0.0, 0.0, 0.0]  # the observer's momentum [N m s]
        self._drive: Vec3 = (0.0, 0.0, 0.0)  # τ_e − ω × Jω [N m] measured at the last step
        self._t: float | None = None
        self._asked: deque[tuple[float, Vec3]] = deque()  # (stamp, τ̄ asked without the trim)

    def reset(self) -> None:
        """Start afresh (the rate loop was reset, the stream interrupted, or the torque is not the law's)."""
        self.trim = [0.0, 0.0, 0.0]
        self.residual = (0.0, 0.0, 0.0)
        self._t = None
        self._asked.clear()

    def step(self, t: float, torque: Sequence[float], rates: Sequence[float], external_torque: Sequence[float],
             hold: bool = False) -> Vec3:
        """τ̄ + c [N m] to ask the conversion for the law's ``torque`` at vehicle time ``t`` [s], measured ``rates``
        [rad/s] and the measured external torque [N m] (body FRD). ``hold``: do not integrate this cycle (the
        previous setpoint was clipped, so the loop could not realise what was asked)."""
        # in plain floats, each expression in the order of operations of the vector form it replaced
        q0, q1, q2 = float(torque[0]), float(torque[1]), float(torque[2])
        if not (q0 - q0 == 0.0 and q1 - q1 == 0.0 and q2 - q2 == 0.0):
            _refuse("torque", torque)
        w0, w1, w2 = float(rates[0]), float(rates[1]), float(rates[2])
        if not (w0 - w0 == 0.0 and w1 - w1 == 0.0 and w2 - w2 == 0.0):
            _refuse("body rates", rates)
        e0, e1, e2 = float(external_torque[0]), float(external_torque[1]), float(external_torque[2])
        if not (e0 - e0 == 0.0 and e1 - e1 == 0.0 and e2 - e2 == 0.0):
            _refuse("external torque", external_torque)
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self.inertia
        h0 = j00 * w0 + j01 * w1 + j02 * w2  # Jω
        h1 = j10 * w0 + j11 * w1 + j12 * w2
        h2 = j20 * w0 + j21 * w1 + j22 * w2
        asked = self._asked
        dead = self.dead_times
        if self._t is None or t < self._t:
            self.reset()
            self._p = [h0, h1, h2]
        else:  # p over the last interval under what acted in it, then r = k (Jω − p)
            dt = t - self._t
            dt = 0.1 if dt > 0.1 else dt  # min(t − t_last, 0.1)
            k = self.bandwidth
            r0 = self.residual
            p, drive = self._p, self._drive
            j, last = 0, None
            for i in range(3):
                at = t - dead[i]
                if at != last:  # the torque asked at or before t − D_i (the earliest when nothing is that old)
                    j, last = 0, at
                    for n, (tk, _) in enumerate(asked):
                        if tk > at:
                            break
                        j = n
                p[i] += (drive[i] + asked[j][1][i] + r0[i]) * dt
            r = (k * (h0 - p[0]), k * (h1 - p[1]), k * (h2 - p[2]))
            if not hold:
                trim, lim, gain = self.trim, self.limit, self.gain
                for i in range(3):
                    v = trim[i] - gain * r[i] * dt
                    v = -lim if -lim > v else v  # min(max(v, −limit), limit), as the builtins compare
                    trim[i] = lim if lim < v else v
            self.residual = r
        self._t = t
        self._drive = (e0 - (w1 * h2 - w2 * h1), e1 - (w2 * h0 - w0 * h2), e2 - (w0 * h1 - w1 * h0))  # τ_e − ω × Jω
        asked.append((t, (q0, q1, q2)))
        horizon = t - max(dead)
        while len(asked) > 1 and asked[1][0] <= horizon:
            asked.popleft()
        c = self.trim
        return (q0 + c[0], q1 + c[1], q2 + c[2])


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
