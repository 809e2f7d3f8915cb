"""Fitting the autopilot's closed-loop body-rate response and the real hover thrust from flight data.

Pure math on logged arrays (no I/O): the ``offboard identify`` flight (small body-rate steps per axis in a
safe hover, :mod:`offboard.tasks.identify`) records, per axis, the body-rate setpoint it sent and the body rate
the vehicle reported, and these functions turn them into the per-axis time constant T_r [s] that
:mod:`offboard.setpoints` uses to turn a body torque into a rate setpoint, with a fit quality.
:func:`fit_first_order_delay_segments` fits one axis over several step windows at once.

Model of one axis of the autopilot's closed rate loop: a first-order lag ``T_r ω̇ = ω_sp − ω``, the model
the rate conversion inverts. The fit simulates that model on the sent setpoint (held between samples, as
the autopilot holds it) from the first measured rate, and chooses T_r that minimises the squared error.
The 63 % rise time of each step is also measured directly from the data, model-free.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

__all__ = [
    "FirstOrderFit",
    "HoverThrustFit",
    "fit_first_order",
    "fit_first_order_delay",
    "fit_first_order_delay_segments",
    "fit_hover_thrust",
    "rise_time_63",
]


@dataclass(frozen=True)
class FirstOrderFit:
    """Result of :func:`fit_first_order`.

    Attributes
    ----------
    time_constant : float
        T_r [s].
    r_squared : float
        Coefficient of determination of the simulated model against the measurement (1 is perfect).
    rms_error : float
        RMS of measurement − model [rad/s].
    samples : int
        Number of samples used.
    delay : float
        Dead time [s] of the model (0 for :func:`fit_first_order`).
    """

    time_constant: float
    r_squared: float
    rms_error: float
    samples: int
    delay: float = 0.0

    @property
    def rise_time_63(self) -> float:
        """63.2 % rise time [s] of the fitted model for a step: delay + time constant."""
        return self.delay + self.time_constant


def _as_arrays(t: Sequence[float], *series: Sequence[float]) -> tuple[np.ndarray, ...]:
    arrays = [np.asarray(t, dtype=float)] + [np.asarray(s, dtype=float) for s in series]
    n = arrays[0].size
    if n < 5:
        raise ValueError(f"need at least 5 samples to fit, got {n}")
    if any(a.shape != (n,) for a in arrays):
        raise ValueError("time and signals must be 1-D arrays of the same length")
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise ValueError("time and signals must be finite (drop NaN samples before fitting)")
    if np.any(np.diff(arrays[0]) <= 0.0):
        raise ValueError("time must be strictly increasing (vehicle clock)")
    return tuple(arrays)


def _simulate(tau: float, dt: np.ndarray, u: np.ndarray, y0: float) -> np.ndarray:
    a = np.exp(-dt / tau)
    y = np.empty(u.size)
    y[0] = y0
    acc = y0
    for k in range(1, u.size):
        acc = a[k - 1] * acc + (1.0 - a[k - 1]) * u[k - 1]
        y[k] = acc
    return y


def fit_first_order(
    t: Sequence[float],
    setpoint: Sequence[float],
    measured: Sequence[float],
    bounds: tuple[float, float] = (0.005, 3.0),
) -> FirstOrderFit:
    """Least-squares time constant of ``T_r ω̇ = ω_sp − ω`` for one axis.

    Parameters
    ----------
    t : array
        Sample times [s] on the vehicle's clock, strictly increasing.
    setpoint : array
        Body-rate setpoint [rad/s] in force from each sample to the next.
    measured : array
        Measured body rate [rad/s] at each sample.
    bounds : (float, float)
        Search interval for T_r [s].

    Raises
    ------
    ValueError
        On too few, non-finite or unordered samples, or a flat setpoint (nothing to identify).
    """
    tt, u, y = _as_arrays(t, setpoint, measured)
    if np.ptp(u) <= 1e-9:
        raise ValueError("the setpoint never changes: fly a step to identify the rate loop")
    dt = np.diff(tt)

    def cost(tau: float) -> float:
        e = _simulate(tau, dt, u, y[0]) - y
        return float(e @ e)

    lo, hi = bounds
    res = minimize_scalar(lambda lt: cost(math.exp(lt)), bounds=(math.log(lo), math.log(hi)), method="bounded",
                          options={"xatol": 1e-4})
    tau = math.exp(float(res.x))
    e = _simulate(tau, dt, u, y[0]) - y
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(e @ e) / ss if ss > 0 else 0.0
    return FirstOrderFit(tau, r2, float(np.sqrt(np.mean(e * e))), int(y.size))


def _simulate_delayed(tau: float, t: np.ndarray, u: np.ndarray, y0: float, delay: float) -> np.ndarray:
    """Exact response at the sample times ``t`` to the setpoint ``u`` held from ``t[k] + delay`` onward."""
    switch = t + delay
    y = np.empty(t.size)
    y[0] = y0
    acc = y0
    j = int(np.searchsorted(switch, t[0], side="right")) - 1  # setpoint in force at t[0]
    cur = u[j] if j >= 0 else y0
    for k in range(1, t.size):
        now = t[k - 1]
        while j + 1 < t.size and switch[j + 1] <= t[k]:
            j += 1
            acc = cur + (acc - cur) * math.exp(-(switch[j] - now) / tau)
            now = switch[j]
            cur = u[j]
        acc = cur + (acc - cur) * math.exp(-(t[k] - now) / tau)
        y[k] = acc
    return y


def fit_first_order_delay(
    t: Sequence[float],
    setpoint: Sequence[float],
    measured: Sequence[float],
    max_delay: float = 0.03,
    delay_step: float = 0.002,
    bounds: tuple[float, float] = (0.005, 3.0),
) -> FirstOrderFit:
    """Least-squares first order plus dead time ``T_r ω̇(t) = ω_sp(t − d) − ω(t)`` for one axis.

    The autopilot's rate loop is not exactly first order (PID, motor lag, its own sampling); the dead time d
    takes up what a first-order model cannot, and :attr:`FirstOrderFit.rise_time_63` (d + T_r) is the model's
    63 % rise time — the figure the rate conversion's T_r should be. d is searched on a grid of ``delay_step``
    [s] up to ``max_delay`` [s]; for each, T_r is fitted within ``bounds`` [s].

    Raises
    ------
    ValueError
        As :func:`fit_first_order`.
    """
    return fit_first_order_delay_segments([(t, setpoint, measured)], max_delay, delay_step, bounds)


def fit_first_order_delay_segments(
    segments: Sequence[tuple[Sequence[float], Sequence[float], Sequence[float]]],
    max_delay: float = 0.03,
    delay_step: float = 0.002,
    bounds: tuple[float, float] = (0.005, 3.0),
) -> FirstOrderFit:
    """One first order plus dead time fitted jointly to several records of the same axis (e.g. its step windows).

    Each segment ``(t [s], setpoint [rad/s], measured [rad/s])`` is simulated from its own first measured rate,
    so the gaps between segments (the hover in between, flown on another controller) do not enter the fit. The
    cost is the sum of squared errors over all segments; R² and the RMS error are over all their samples.

    Raises
    ------
    ValueError
        On no segment, or a segment that :func:`fit_first_order` would refuse (too few, non-finite or unordered
        samples); when the setpoint is flat in every segment.
    """
    if not segments:
        raise ValueError("no segment to fit: fly a step to identify the rate loop")
    segs = [_as_arrays(t, u, y) for t, u, y in segments]
    if all(np.ptp(u) <= 1e-9 for _, u, _ in segs):
        raise ValueError("the setpoint never changes: fly a step to identify the rate loop")
    lo, hi = bounds

    def sse(tau: float, d: float) -> float:
        total = 0.0
        for tt, u, y in segs:
            e = _simulate_delayed(tau, tt, u, y[0], d) - y
            total += float(e @ e)
        return total

    memo: dict[int, tuple[float, float]] = {}

    def at(k: int) -> tuple[float, float]:
        """(cost, T_r) of the best T_r for the dead time k · delay_step."""
        if k not in memo:
            d = k * delay_step
            res = minimize_scalar(lambda lt: sse(math.exp(lt), d), bounds=(math.log(lo), math.log(hi)),
                                  method="bounded", options={"xatol": 1e-3})
            memo[k] = (float(res.fun), math.exp(float(res.x)))
        return memo[k]

    # the cost is smooth in d: a grid of 4 delay_step, then every delay_step around its best point
    n = math.floor(max_delay / delay_step + 1e-9)
    coarse = min(range(0, n + 1, 4), key=lambda k: at(k)[0])
    k_best = min(range(max(coarse - 4, 0), min(coarse + 4, n) + 1), key=lambda k: at(k)[0])
    tau, delay = at(k_best)[1], k_best * delay_step
    y_all = np.concatenate([y for _, _, y in segs])
    ss = float(np.sum((y_all - y_all.mean()) ** 2))
    e2 = sse(tau, delay)
    r2 = 1.0 - e2 / ss if ss > 0 else 0.0
    return FirstOrderFit(tau, r2, math.sqrt(e2 / y_all.size), int(y_all.size), delay)


def rise_time_63(t: Sequence[float], setpoint: Sequence[float], measured: Sequence[float]) -> float:
    """Time [s] from the setpoint's (largest) step until the measurement covers 63.2 % of it.

    The step is where the setpoint changes most between two samples; the baseline is the measurement at
    that sample and the target the setpoint after it. The crossing is interpolated linearly.

    Raises
    ------
    ValueError
        When there is no step, or the measurement never reaches 63.2 % of it.
    """
    tt, u, y = _as_arrays(t, setpoint, measured)
    du = np.diff(u)
    k = int(np.argmax(np.abs(du)))
    if abs(du[k]) <= 1e-9:
        raise ValueError("the setpoint has no step")
    y0 = y[k]
    target = y0 + 0.632 * (u[k + 1] - y0)
    sign = 1.0 if u[k + 1] > y0 else -1.0
    for i in range(k + 1, y.size):
        if sign * (y[i] - target) >= 0.0:
            prev = y[i - 1]
            frac = (target - prev) / (y[i] - prev) if y[i] != prev else 1.0
            return float(tt[i - 1] + frac * (tt[i] - tt[i - 1]) - tt[k])
    raise ValueError("the measured rate never reached 63.2 % of the step: fly a longer step")


@dataclass(frozen=True)
class HoverThrustFit:
    """Result of :func:`fit_hover_thrust`.

    Attributes
    ----------
    hover_thrust : float
        Normalised collective thrust [0..1] that balances gravity for a level vehicle.
    thrust_gain : float
        c [m/s² per unit normalised thrust]: vertical specific force = c · thrust · cos φ cos θ.
    r_squared : float
        Fit quality of the vertical acceleration model.
    """

    hover_thrust: float
    thrust_gain: float
    r_squared: float


def fit_hover_thrust(
    t: Sequence[float],
    thrust: Sequence[float],
    tilt_cos: Sequence[float],
    velocity_down: Sequence[float],
    gravity: float = 9.81,
    drag_per_mass: float = 0.0,
) -> HoverThrustFit:
    """Fit the vertical model ``v̇_z = g − c · thrust · cos φ cos θ − (D/m) v_z`` (NED, down positive).

    Parameters
    ----------
    t : array
        Times [s] (vehicle clock).
    thrust : array
        Normalised collective thrust sent [0..1], held from each sample to the next.
    tilt_cos : array
        cos φ cos θ at each sample.
    velocity_down : array
        v_z [m/s], world NED (down positive).
    gravity : float
        g [m/s²].
    drag_per_mass : float
        Known vertical drag over mass D/m [1/s] (0 when unknown).

    Raises
    ------
    ValueError
        On bad data or a fit that does not explain the data (non-positive gain).
    """
    tt, x, c, vz = _as_arrays(t, thrust, tilt_cos, velocity_down)
    dt = np.diff(tt)
    acc = np.diff(vz) / dt  # mean acceleration over each interval
    vmid = 0.5 * (vz[1:] + vz[:-1])
    reg = x[:-1] * 0.5 * (c[1:] + c[:-1])
    rhs = gravity - drag_per_mass * vmid - acc  # = gain * reg
    denom = float(reg @ reg)
    if denom <= 0.0:
        raise ValueError("thrust was zero throughout: nothing to fit")
    gain = float(reg @ rhs) / denom
    if not gain > 0.0:
        raise ValueError(f"fitted thrust gain {gain:.3g} is not positive: the data do not show thrust lifting")
    e = rhs - gain * reg
    ss = float(np.sum((rhs - rhs.mean()) ** 2))
    r2 = 1.0 - float(e @ e) / ss if ss > 0 else 1.0
    return HoverThrustFit(gravity / gain, gain, r2)
