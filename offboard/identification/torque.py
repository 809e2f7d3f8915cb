"""The torque path identified from flight (``offboard identify --output torque``): what a torque asked delivers.

On ``--output torque`` (and ``motors``) the app allocates its torque on the vehicle file's rotors and PX4's
allocator reproduces those motor commands (:mod:`offboard.output.px4_allocator`), so what remains unknown is the
body: how much torque the rotors really give per torque asked, how fast they follow, and how much the air damps
the rotation. Per body axis i the model is

    ṁ_i = (a_i − m_i) / T_m                         the rotors' torque m [N m] following the torque asked a
    J_ii ω̇_i = g_i m_i − d_i ω_i − (ω × J ω)_i      the body [rad/s], body FRD

with a_i = (τ̄_i + d⁰_i ω_i) / g⁰_i, what the flight asked of the rotors (τ̄ the law's torque in the CSV, d⁰ and g⁰
the vehicle file's ``[body] angular_damping`` and ``[torque_path] gain`` the flight flew with), and the unknowns
the gain g_i (delivered per asked), the damping d_i [N m s/rad] and the rotors' lag T_m [s] (one for all axes).
``g_i / J_ii`` is the torque-to-angular-acceleration gain [rad/s² per N m].

The fit is output-error (:func:`fit_torque`): the model is simulated from the recorded a and the measured
ω × J ω over short windows, each started at the rate that fits it best (in closed form), and compared with the
measured rate — no differentiated signal, so the rate's noise does not bias the gains (equation error on ω̇ would
need a filter whose lag looks like T_m). Cycles whose setpoint was saturated are left out.
``scipy.optimize.least_squares`` over the seven parameters; R² per axis on the windows.
"""

from __future__ import annotations

import csv
import gzip
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

__all__ = ["TorqueFit", "TorqueRecord", "fit_torque", "load_torque_record"]

AXES = ("roll", "pitch", "yaw")
WINDOW_S = 0.6  # s: each simulated window (the rate re-started from the measurement at its start)
MIN_SAMPLES = 200  # fewer usable samples than this: no fit


@dataclass(frozen=True)
class TorqueRecord:
    """What a torque-path flight recorded (its CSV), on the vehicle clock.

    Attributes
    ----------
    t : ndarray
        Vehicle time [s].
    rates : ndarray (n, 3)
        Body rates ω [rad/s], FRD.
    torque : ndarray (n, 3)
        The law's torque τ̄ [N m], body FRD.
    usable : ndarray of bool
        Cycles of the law in flight with an unsaturated setpoint.
    """

    t: np.ndarray
    rates: np.ndarray
    torque: np.ndarray
    usable: np.ndarray


def load_torque_record(path: str | Path) -> TorqueRecord:
    """The rows of a flight's CSV (``.csv`` or ``.csv.gz``) that the fit reads.

    Raises
    ------
    ValueError
        When a column is missing or the file holds no flight.
    """
    p = Path(path)
    opener = gzip.open if p.name.endswith(".gz") else open
    with opener(p, "rt", newline="") as fh:  # type: ignore[operator]
        rows = list(csv.DictReader(fh))
    need = ("t", "phase", "p", "q", "r", "tau_bar_x", "tau_bar_y", "tau_bar_z", "saturated")
    if not rows or any(k not in rows[0] for k in need):
        raise ValueError(f"{p}: not a flight CSV of offboard fly (needs the columns {', '.join(need)})")

    def col(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r[name] not in ("", "nan") else math.nan for r in rows])

    t = col("t")
    rates = np.column_stack([col("p"), col("q"), col("r")])
    torque = np.column_stack([col("tau_bar_x"), col("tau_bar_y"), col("tau_bar_z")])
    sat = np.array([r["saturated"] in ("1", "True", "true") for r in rows])
    phase = np.array([r["phase"] for r in rows])
    usable = ~sat & np.all(np.isfinite(rates), axis=1) & np.all(np.isfinite(torque), axis=1) & (phase != "neutral")
    return TorqueRecord(t, rates, torque, usable)


@dataclass(frozen=True)
class TorqueFit:
    """The torque path as flown.

    Attributes
    ----------
    gain : tuple of 3 float
        g: torque delivered per torque asked, roll, pitch, yaw.
    damping : tuple of 3 float
        d [N m s/rad] per axis.
    motor_lag : float
        T_m [s] of the rotors.
    accel_gain : tuple of 3 float
        g_i / J_ii [rad/s² per N m].
    r_squared : tuple of 3 float
        Of the simulated rate on the windows, per axis.
    windows : int
        Windows fitted.
    samples : int
        Samples in them.
    """

    gain: tuple[float, float, float]
    damping: tuple[float, float, float]
    motor_lag: float
    accel_gain: tuple[float, float, float]
    r_squared: tuple[float, float, float]
    windows: int
    samples: int


def _windows(rec: TorqueRecord) -> list[np.ndarray]:
    """Index runs of usable samples, cut into windows of :data:`WINDOW_S` (at least 20 samples each)."""
    out: list[np.ndarray] = []
    idx = np.flatnonzero(rec.usable)
    if idx.size == 0:
        return out
    breaks = np.flatnonzero((np.diff(idx) != 1) | (np.diff(rec.t[idx]) > 0.05)) + 1
    for run in np.split(idx, breaks):
        start = 0
        while start < run.size:
            t0 = rec.t[run[start]]
            stop = start + int(np.searchsorted(rec.t[run[start:]], t0 + WINDOW_S))
            if stop - start >= 20:
                out.append(run[start:stop])
            start = max(stop, start + 1)
    return out


def _rotor_torque(t: np.ndarray, asked: np.ndarray, tm: float) -> np.ndarray:
    """The rotors' mean torque over each sample interval [N m] (the asked torque held between samples, through the
    lag T_m), along the whole record: the lag does not depend on the body, so it runs once, unbroken."""
    n = t.size
    mean = np.empty_like(asked)
    m = asked[0].copy()
    h = np.diff(t, append=t[-1])
    for k in range(n):
        hk = h[k]
        if tm > 1e-6 and hk > 0.0:
            e = math.exp(-hk / tm)
            mean[k] = asked[k] + (m - asked[k]) * (tm / hk * (1.0 - e))
            m = asked[k] + (m - asked[k]) * e
        else:
            mean[k] = m = asked[k]
    return mean


def _simulate(w: np.ndarray, t: np.ndarray, m_mean: np.ndarray, gyro: np.ndarray, jd: np.ndarray,
              g: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The model's rates over one window (the rotors' torque given), started at the rate that fits the window best.

    The model is linear in its starting rate ω₀: ω_k = ω₀ P_k + F_k, P the product of the decays, F the response
    from rest. So ω₀ is not the measured first sample (one noisy sample would set the whole window: on a real PX4
    the ATTITUDE rates scatter by 0.01–0.05 rad/s sample to sample) but, per axis, the least-squares ω₀ for the
    window's measured rates ``w`` — a nuisance parameter eliminated in closed form (variable projection).
    """
    h = np.diff(t)[:, None]
    n = t.size
    forced = np.empty((n, 3))
    free = np.empty((n, 3))
    om = np.zeros(3)
    p = np.ones(3)
    forced[0] = om
    free[0] = p
    step = h * (g * m_mean[:-1] + gyro[:-1]) / jd
    decay = 1.0 - h * d / jd
    for k in range(n - 1):
        om = om * decay[k] + step[k]
        p = p * decay[k]
        forced[k + 1] = om
        free[k + 1] = p
    w0 = np.sum(free * (w - forced), axis=0) / np.sum(free * free, axis=0)
    return forced + free * w0


def fit_torque(rec: TorqueRecord, inertia: np.ndarray, flown_damping: tuple[float, float, float],
               flown_gain: tuple[float, float, float], motor_lag_guess: float = 0.03) -> TorqueFit:
    """Fit the model of the module docstring to a torque-path flight.

    Parameters
    ----------
    rec : TorqueRecord
    inertia : ndarray (3, 3)
        J [kg m²] of the vehicle file, body FRD.
    flown_damping, flown_gain : tuple of 3 float
        The vehicle file's ``angular_damping`` and ``[torque_path] gain`` the flight flew with.
    motor_lag_guess : float
        Start of T_m [s].

    Raises
    ------
    ValueError
        Too few usable samples (the message says how many).
    """
    J = np.asarray(inertia, dtype=float)
    jd = np.diag(J).copy()
    d0, g0 = np.array(flown_damping), np.array(flown_gain)
    asked_all = (rec.torque + d0 * rec.rates) / g0
    gyro_all = -np.cross(rec.rates, rec.rates @ J.T)
    wins = _windows(rec)
    n_samples = int(sum(w.size for w in wins))
    if n_samples < MIN_SAMPLES:
        raise ValueError(f"only {n_samples} usable samples of the law in flight (unsaturated; at least "
                         f"{MIN_SAMPLES}): fly the torque identification's steps (offboard identify --output torque)")
    scale = np.array([max(1e-3, float(np.std(rec.rates[w][:, i]))) for i, w in
                      ((i, np.concatenate(wins)) for i in range(3))])

    def sims(x: np.ndarray) -> list[np.ndarray]:
        g, d, tm = x[0:3], x[3:6], x[6]
        m = _rotor_torque(rec.t, asked_all, tm)
        return [_simulate(rec.rates[w], rec.t[w], m[w], gyro_all[w], jd, g, d) for w in wins]

    def residuals(x: np.ndarray) -> np.ndarray:
        return np.concatenate([((sim - rec.rates[w]) / scale).ravel() for sim, w in zip(sims(x), wins, strict=True)])

    x0 = np.concatenate([g0, d0, [max(motor_lag_guess, 1e-3)]])
    lo = np.array([0.1, 0.1, 0.1, -1.0, -1.0, -1.0, 0.0])
    hi = np.array([10.0, 10.0, 10.0, 5.0, 5.0, 5.0, 0.5])
    sol = least_squares(residuals, np.clip(x0, lo + 1e-6, hi - 1e-6), bounds=(lo, hi), x_scale="jac")
    g, d, tm = sol.x[0:3], sol.x[3:6], float(sol.x[6])
    final = sims(sol.x)
    r2 = []
    for i in range(3):
        err, tot = 0.0, 0.0
        for sim, w in zip(final, wins, strict=True):
            y = rec.rates[w][:, i]
            err += float(np.sum((sim[:, i] - y) ** 2))
            tot += float(np.sum((y - np.mean(y)) ** 2))
        r2.append(1.0 - err / tot if tot > 0 else 0.0)
    return TorqueFit(tuple(float(v) for v in g), tuple(float(v) for v in d), tm,  # type: ignore[arg-type]
                     tuple(float(g[i] / jd[i]) for i in range(3)), tuple(r2), len(wins), n_samples)  # type: ignore[arg-type]
