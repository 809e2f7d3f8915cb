"""The law's loop timing, measured from a flight's record: what the verification's model of the loop needs.

Rotation (per axis): the record holds, per cycle, the rate ω the law read and the torque τ̄ it asked for. The
actuation path between them (the output adapter, the autopilot's rate loop or mixer, the rotors) is fitted as
a gain, a dead time θ and a first-order lag T_l, by output error on ω over the axis's step windows::

    ω(t) = ω₀ + g ∫ w dt + β (t − t₀),      T_l w' = −w + τ̄_{j(t − θ)}      (τ̄ held from each cycle's stamp)

per window ω₀ and β (a steady torque error) free, g shared. With the motor lead on (``lead``), τ̄ first goes
through what is known of the path: the app's own lead (:class:`~offboard.output.motor_lead.MotorLagCompensator`,
re-run on the recorded τ̄) and the rotors' lag T_m; θ and T_l are then what is left (docs/verify.md).

The gain is not used — a mis-scaled actuation (a wrong inertia in the vehicle file) stays in the body the
verification reports —, only the shape (θ, T_l):
that is the loop's delay, known once measured, not a property of the body. The measured ω at a cycle enters
its own torque, so the noise on ω_k would bias a model that let τ̄_k act on ω_k; here τ̄_j acts only from
t_j + θ, θ >= 0, and ω_k is compared with the response to the τ̄_j before it (white rate noise: no bias).

Thrust: the law damps on the velocity last received; the rows where the velocity columns change are the
samples' arrivals, and the held velocity's mean age over the thrust windows is the damping's dead time.

Frames and units: body FRD rates [rad/s], torques [N m], times [s].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from offboard.output.motor_lead import MotorLagCompensator, MotorLeadParams
from offboard.verification.loop import LoopTiming
from offboard.verification.record import AXES, FlightRecord, StepWindow

__all__ = ["TimingFit", "rotation_timing", "thrust_timing"]

MAX_DEAD_TIME = 0.25  # s: the search's bound (ArduPilot-like yaw: 0.1 s dead time)
LAGS = (0.0, 0.004, 0.009, 0.015, 0.025, 0.045, 0.08, 0.15, 0.3)  # s, the lag's coarse grid
PRE_ROLL = 0.5  # s of the record before each window through the lag, so that its state is the record's


@dataclass(frozen=True)
class TimingFit:
    """The measured timing of one axis.

    Attributes
    ----------
    timing : LoopTiming
    gain : float
        ĝ: the realised ω̇ per N m of τ̄ [1/(kg m²)] (J⁻¹ when the actuation is exact; reported, not used).
    r_squared : float
        Of the rate fit (1: ω explained by the held τ̄ alone).
    """

    timing: LoopTiming
    gain: float
    r_squared: float


def _period(record: FlightRecord, windows: Sequence[StepWindow]) -> float:
    d = np.concatenate([np.diff(record.t[w.rows[0]:w.rows[1]]) for w in windows])
    d = d[d > 0.0]
    return float(np.median(d)) if d.size else math.nan


def rotation_timing(record: FlightRecord, axis: str, windows: Sequence[StepWindow],
                    lead: MotorLeadParams | None = None) -> TimingFit | None:
    """θ and T_l of one rotational axis from its step windows (module docstring); None when the record has no
    rates or torque columns, or the fit finds no positive gain (then the loop is taken as sampled only).
    ``lead``: the flight's motor lead and the rotors' lag (None: none); the timing returned carries it."""
    if lead is not None and lead.time_constant == 0.0:
        lead = None
    if record.rates is None or record.torque is None or not windows:
        return None
    k = AXES.index(axis)
    T = _period(record, windows)
    if not (math.isfinite(T) and T > 0.0):
        return None
    # the fine grid: θ resolved to a sixteenth of a period, the held torque's lag integrated on it (a quarter
    # period read the lead-compensated rotors' yaw 0.5-1 ms late: N̂ of a light yaw body 1-2 % heavy)
    h = T / 16.0
    pieces = []
    for w in windows:
        s, e = w.rows
        s0 = int(np.searchsorted(record.t, record.t[s] - PRE_ROLL))
        pieces.append((s0, s, e))
    t, om, tq = record.t, record.rates[:, k], record.torque[:, k]
    prep = []  # per window: its fine grid, the record's times, the basis [1, t − t₀] orthonormal, ω less its part
    var = 0.0
    for s0, s, e in pieces:
        tt = t[s0:e]
        g = np.arange(tt[0], tt[-1] + 0.5 * h, h)
        tw = t[s:e]
        q, _ = np.linalg.qr(np.column_stack([np.ones(tw.size), tw - tw[0]]))
        y = om[s:e]
        yr = y - q @ (q.T @ y)
        var += float(np.sum((y - y.mean()) ** 2))
        prep.append((tt, tq[s0:e], g, tw, q, yr))

    held = []  # per window: τ̄ held on the fine grid from each cycle's stamp (θ = 0); with the lead, its output
    for tt, c_rec, g, _, _, _ in prep:  # through the rotors' lag
        if lead is not None:
            c_rec = _through_lead(lead, tt, c_rec)
        c = c_rec[np.clip(np.searchsorted(tt, g, side="right") - 1, 0, tt.size - 1)]
        if lead is not None:
            a = math.exp(-h / lead.time_constant)
            c = signal.lfilter([1.0 - a], [1.0, -a], c, zi=[a * c[0]])[0]
        held.append(c)
    integrals: dict[float, list[np.ndarray]] = {}

    def integral(lag: float) -> list[np.ndarray]:
        """Per window ∫ w on the fine grid for θ = 0 (the lag's response to the held τ̄, started steady)."""
        if lag not in integrals:
            out = []
            for c in held:
                if lag > 1e-5:
                    a = math.exp(-h / lag)
                    wv = signal.lfilter([1.0 - a], [1.0, -a], c, zi=[a * c[0]])[0]
                else:
                    wv = c
                out.append(np.concatenate([[0.0], np.cumsum(0.5 * (wv[1:] + wv[:-1]) * h)]))
            integrals[lag] = out
        return integrals[lag]

    def cost(theta: float, lag: float) -> tuple[float, float, float]:
        """(residual sum of squares, gain, R²) with each window's ω₀ and β projected out.

        θ is a whole number m of fine steps h, and the model is time-invariant: τ̄ held θ later is the held τ̄
        shifted by m steps (its first value before), so its lagged integral is the θ = 0 one shifted, plus a
        ramp over the first m steps and a constant (which the projection removes): one lag filter per lag and
        window, not per (θ, lag)."""
        m = round(theta / h)
        vv = vy = yy = 0.0
        for (_, _, g, tw, q, yr), c, V0 in zip(prep, held, integral(lag), strict=True):
            if m > 0:
                V = np.concatenate([c[0] * h * np.arange(min(m, V0.size)), c[0] * h * m + V0[:V0.size - m]])
            else:
                V = V0
            vk = np.interp(tw, g, V)
            vk = vk - q @ (q.T @ vk)
            vv += float(vk @ vk)
            vy += float(vk @ yr)
            yy += float(yr @ yr)
        gain = vy / vv if vv > 0.0 else 0.0
        sse = yy - gain * vy
        return sse, gain, 1.0 - sse / var if var > 0.0 else math.nan

    thetas = np.arange(0.0, MAX_DEAD_TIME + T, 2 * T)
    best = (math.inf, 0.0, 0.0)
    for lag in LAGS:  # coarse: θ every two periods, each lag
        for th in thetas:
            c = cost(float(th), lag)[0]
            if c < best[0]:
                best = (c, float(th), lag)
    _, th0, lag0 = best
    lags = sorted({lag0, *(x for x in np.geomspace(max(lag0, 0.002) / 1.6, max(lag0, 0.002) * 1.6, 7)
                           if lag0 > 0.0), *([0.0, 0.0015] if lag0 == 0.0 else [])})
    for lag in lags:  # fine: θ every sixteenth of a period around the coarse best (± 2 periods)
        for th in np.arange(max(th0 - 32 * h, 0.0), th0 + 32.5 * h, h):
            c = cost(float(th), float(lag))[0]
            if c < best[0]:
                best = (c, float(th), float(lag))
    _, th, lag = best
    _, gain, r2 = cost(th, lag)
    if not (gain > 0.0 and math.isfinite(gain)):
        return None
    return TimingFit(LoopTiming(T, th, lag, lead), gain, r2)


def _through_lead(lead: MotorLeadParams, t: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """The app's lead output [N m] for the recorded torques ``torque`` at the stamps ``t`` (one axis; a fresh
    compensator, committed its own output: no saturation)."""
    comp = MotorLagCompensator(lead)
    out = np.empty(torque.size)
    for i, (ti, u) in enumerate(zip(t, torque, strict=True)):
        c = comp.step(float(ti), (float(u), 0.0, 0.0)).torque
        comp.commit(c)
        out[i] = c[0]
    return out


def thrust_timing(record: FlightRecord, windows: Sequence[StepWindow]) -> LoopTiming | None:
    """The thrust axis's loop: the cycle's period and, as the dead time of the damping, the mean age [s] of the
    velocity the law held over the windows' rows; None without the arrival flags."""
    if record.velocity_new is None or not windows:
        return None
    T = _period(record, windows)
    if not (math.isfinite(T) and T > 0.0):
        return None
    ages = []
    for w in windows:
        s, e = w.rows
        new = record.velocity_new[:e]
        idx = np.flatnonzero(new)
        last = idx[np.clip(np.searchsorted(idx, np.arange(s, e), side="right") - 1, 0, idx.size - 1)]
        ages.append(record.t[s:e] - record.t[last])
    age = float(np.mean(np.concatenate(ages)))
    return LoopTiming(T, max(age, 0.0), 0.0)
