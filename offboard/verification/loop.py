"""The law's own closed loop as flown: a feedback sampled every T, held, acting after a dead time and a lag.

The app evaluates the law once per ATTITUDE sample (period T) on the state that sample reports, and its output
acts on the body from a dead time θ after the sample's stamp, through a first-order lag T_l (the actuation path:
the rate loop on the rates path, the rotors' lag where no lead undoes it), held until the next cycle's output
acts. In the record's own time frame (a measurement at t is the body at t − L: every stamp here is the
measurement's), that is, per cycle k on a uniform grid of period T::

    x' = A x + b_f w(t) + B_in v_k            (the plant, continuous, between grid points)
    T_l w' = −w + u_{j(t)}                    (the actuation lag; w = u_{j(t)} when T_l = 0)
    u_k = −K x_k + s_k                        (the law on the sampled state; s_k its known inputs)

where u_j acts from t_j + θ on. :class:`SampledLoop` discretises this exactly (zero-order hold, θ = m T + r
split into whole periods and a remainder) into an augmented discrete system z_{k+1} = Φ z_k + Γ s_k + Γ_in v_k,
y_k = η_k, whose responses are computed from its Markov parameters (no Python loop per sample and window).

With the motor lead on (``--motor-lead``: the actuator, torque and motors outputs; :class:`LoopTiming`'s
``lead``), the held value is not u_k but the lead's output c_k (:mod:`offboard.output.motor_lead`, the app's own
per-cycle arithmetic: a replica m of the rotors' lag and the undelivered impulse D), and the rotors' own
first-order lag T_m (the vehicle file's) comes before the fitted dead time and lag::

    m_k = c_{k−1} + (m_{k−1} − c_{k−1}) a,   a = e^{−T/T_m}
    D_k = D_{k−1} + (u_{k−1} − c_{k−1}) T − (m_{k−1} − c_{k−1}) T_m (1 − a)
    c_k = (1 + g) u_k − g m_k + k_D D_k      (g, k_D: MotorLeadParams.gains(T))
    T_m v' = −v + c_{j(t)}                    (the rotors; w, or the plant, driven by v)

Without it the lead-compensated rotors (a response with no mean delay that overshoots, not a dead time and a
lag) are read as about 1 ms of extra delay, which moves N̂ of a light, stiff body by 1–2 % per ms
(docs/verify.md). Its clamps (the deficit bound, saturation) are not modelled: a window that saturates is
refused as such.

With θ = T_l = 0 and T → 0 this is the continuous closed loop (41); a delay τ = T/2 + θ + T_l in the loop of
N η̈ + K̄_R η̇ + K_P e = 0 turns, to first order, a₀ into a₀/(1 − a₁τ) — the shortfall the continuous fit shows
(docs/verify.md).

Units: seconds, and whatever the states are (rad, rad/s; m/s along thrust).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from offboard.output.motor_lead import MotorLeadParams

__all__ = ["LoopTiming", "SampledLoop"]

FFT_FROM = 400  # samples: longer responses are convolved by FFT (equal to the direct sum within 1e-12 of its scale)


@dataclass(frozen=True)
class LoopTiming:
    """The law's loop timing on one axis, as measured from a record.

    Parameters
    ----------
    period : float
        T [s], the cycle's period (the record's median sample interval), > 0.
    dead_time : float
        θ [s] from a cycle's stamp to the start of its output's effect, >= 0.
    lag : float
        T_l [s], the first-order lag of the actuation path after the dead time, >= 0 (0: none).
    lead : MotorLeadParams or None
        The app's motor lead and the rotors' lag T_m it compensates, when the flight had one (``--motor-lead``):
        a known block of the actuation path ahead of θ and T_l (module docstring); None: none (or T_m = 0).
    """

    period: float
    dead_time: float = 0.0
    lag: float = 0.0
    lead: MotorLeadParams | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period) and self.period > 0.0):
            raise ValueError(f"loop period must be > 0 s, got {self.period!r}")
        for name in ("dead_time", "lag"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 10.0):
                raise ValueError(f"loop {name} must be in [0, 10] s, got {v!r}")
        if self.lead is not None and self.lead.time_constant == 0.0:
            object.__setattr__(self, "lead", None)  # T_m = 0: the lead is a pass-through

    @property
    def delay(self) -> float:
        """τ [s] = T/2 + θ + T_l: the loop's equivalent feedback delay (the hold's half period, the dead time and
        the lag's first moment)."""
        return 0.5 * self.period + self.dead_time + self.lag


def _expm(m: np.ndarray) -> np.ndarray:
    """e^M of a small matrix (scaling and squaring of an order-14 Taylor series)."""
    norm = float(np.max(np.sum(np.abs(m), axis=1))) if m.size else 0.0
    s = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0.0 else 0
    a = m / (2.0 ** s)
    term = np.eye(m.shape[0])
    out = term.copy()
    for k in range(1, 15):
        term = term @ a / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def _zoh(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A h}, ∫₀^h e^{A s} ds B) of x' = A x + B u over h >= 0."""
    n, p = a.shape[0], b.shape[1]
    m = np.zeros((n + p, n + p))
    m[:n, :n] = a * h
    m[:n, n:] = b * h
    e = _expm(m)
    return e[:n, :n], e[:n, n:]


class SampledLoop:
    """The augmented discrete system of the sampled, delayed closed loop (module docstring).

    Parameters
    ----------
    a : array (n, n)
        The plant's continuous state matrix (without the actuation lag).
    b_f : array (n,)
        Where the law's (lagged, delayed) output enters the plant.
    k : array (n,)
        The law's state feedback: u_k = −k · x_k + s_k.
    timing : LoopTiming
    b_in : array (n, q) or None
        Continuous inputs entering the plant directly, held on the grid, not delayed.

    The augmented state is (x, w, v, u_{k−1}, …, u_{k−m−1}, m, D, u) (w only with a lag; v, the held c in place
    of u, and the lead's m, D and last u only with a lead); :meth:`responses` gives y = x[0] on the grid.
    """

    def __init__(self, a: np.ndarray, b_f: np.ndarray, k: np.ndarray, timing: LoopTiming,
                 b_in: np.ndarray | None = None) -> None:
        a = np.asarray(a, dtype=float)
        n = a.shape[0]
        b_f = np.asarray(b_f, dtype=float).reshape(n)
        k = np.asarray(k, dtype=float).reshape(n)
        T = timing.period
        lag = timing.lag > 1e-5
        lead = timing.lead
        # the plant with the lag's state w appended: w' = (−w + u)/T_l, the plant driven by w
        if lag:
            ap = np.zeros((n + 1, n + 1))
            ap[:n, :n] = a
            ap[:n, n] = b_f
            ap[n, n] = -1.0 / timing.lag
            bu = np.zeros((n + 1, 1))
            bu[n, 0] = 1.0 / timing.lag
            kp = np.r_[k, 0.0]
        else:
            ap, bu, kp = a, b_f.reshape(n, 1), k
        if lead is not None:  # the rotors' state v ahead of it: v' = (−v + c)/T_m, what bu drove now driven by v
            q = ap.shape[0]
            tm = lead.time_constant
            ap2 = np.zeros((q + 1, q + 1))
            ap2[:q, :q] = ap
            ap2[:q, q] = bu[:, 0]
            ap2[q, q] = -1.0 / tm
            bu = np.zeros((q + 1, 1))
            bu[q, 0] = 1.0 / tm
            ap, kp = ap2, np.r_[kp, 0.0]
        npl = ap.shape[0]
        m = math.floor(timing.dead_time / T + 1e-9)
        r = max(timing.dead_time - m * T, 0.0)  # in [0, T): u_{k−m−1} acts for r, then u_{k−m}
        ad = _expm(ap * T)
        e_rest, g_rest = _zoh(ap, bu, T - r)
        _, g_r = _zoh(ap, bu, r)
        g1 = (e_rest @ g_r)[:, 0]  # u_{k−m−1} over [t_k, t_k + r), then carried to t_{k+1}
        g0 = g_rest[:, 0]  # u_{k−m} over [t_k + r, t_{k+1})
        nz = npl + m + 1 + (3 if lead is not None else 0)
        phi = np.zeros((nz, nz))
        gam = np.zeros(nz)
        phi[:npl, :npl] = ad
        p = npl  # p + j − 1 holds u_{k−j} (c_{k−j} with the lead), j = 1 … m + 1
        phi[:npl, p + m] += g1
        # the value held from this cycle on, as a row over z_k and a coefficient of s_k: u_k, or the lead's c_k
        row = np.zeros(nz)
        row[:npl] = -kp
        coef = 1.0
        if lead is not None:
            im, i_d, iu = nz - 3, nz - 2, nz - 1  # m_{k−1}, D_{k−1}, u_{k−1}
            tm = lead.time_constant
            ga, kd = lead.gains(T)
            al = math.exp(-T / tm)
            r_m = np.zeros(nz)  # m_k = a m_{k−1} + (1 − a) c_{k−1}
            r_m[im], r_m[p] = al, 1.0 - al
            r_d = np.zeros(nz)  # D_k = D_{k−1} + (u_{k−1} − c_{k−1}) T − (m_{k−1} − c_{k−1}) T_m (1 − a)
            r_d[i_d], r_d[iu] = 1.0, T
            r_d[p] -= T - tm * (1.0 - al)
            r_d[im] -= tm * (1.0 - al)
            r_u = row.copy()
            phi[im], phi[i_d], phi[iu], gam[iu] = r_m, r_d, r_u, 1.0
            row = (1.0 + ga) * r_u - ga * r_m + kd * r_d
            coef = 1.0 + ga
        if m >= 1:
            phi[:npl, p + m - 1] += g0
        else:  # the value of this cycle itself acts within this period
            phi[:npl] += np.outer(g0, row)
            gam[:npl] += g0 * coef
        phi[p] += row  # the new u_k (c_k)
        gam[p] += coef
        for j in range(1, m + 1):
            phi[p + j, p + j - 1] = 1.0
        self.phi, self.gamma = phi, gam
        self.n_plant, self.n_aug, self.lag, self.pending = n, nz, lag, m + 1
        self.n_cont, self.lead = npl, lead is not None
        self.k = kp
        if b_in is not None:
            bi = np.asarray(b_in, dtype=float).reshape(n, -1)
            bi_p = np.vstack([bi, np.zeros((npl - n, bi.shape[1]))])
            _, gi = _zoh(ap, bi_p, T)
            self.gamma_in = np.vstack([gi, np.zeros((nz - npl, bi.shape[1]))])
        else:
            self.gamma_in = np.zeros((nz, 0))
        self._markov: np.ndarray | None = None

    def initial(self, x0: np.ndarray, s0: float) -> np.ndarray:
        """The augmented state of a loop that has held its plant state ``x0`` (n,) with input ``s0``: every
        pending output u = −k·x0 + s0, the lag's state w at that output (a window started from a settled hold)."""
        x0 = np.asarray(x0, dtype=float)
        u = -float(self.k[: self.n_plant] @ x0) + s0
        z = np.zeros(self.n_aug)
        z[: self.n_plant] = x0
        z[self.n_plant:self.n_cont] = u  # the lag's state w and the rotors' v, settled
        held = self.n_cont
        z[held:held + self.pending] = u
        if self.lead:  # the replica settled at u, nothing owed, the last request u
            z[self.n_aug - 3], z[self.n_aug - 2], z[self.n_aug - 1] = u, 0.0, u
        return z

    def markov(self, count: int) -> np.ndarray:
        """C Φ^k for k = 0 … count − 1 (rows), C = e₁ (y = x[0]).

        An unstable Φ (a far candidate of a fit's search) overflows to inf and NaN, silently: the fit refuses
        such a model (:func:`offboard.verification.fit._solve_linear`)."""
        if self._markov is not None and self._markov.shape[0] >= count:
            return self._markov[:count]
        out = np.empty((max(count, 1), self.n_aug))
        out[0] = 0.0
        out[0, 0] = 1.0
        power = self.phi  # Φ^filled: the rows filled so far, times it, are the next as many (doubling)
        filled = 1
        with np.errstate(over="ignore", invalid="ignore"):
            while filled < count:
                take = min(filled, count - filled)
                out[filled:filled + take] = out[:take] @ power
                filled += take
                power = power @ power
        self._markov = out[:count]
        return self._markov

    def free(self, z0: np.ndarray, count: int) -> np.ndarray:
        """y on ``count`` grid points from the augmented state ``z0`` with no input."""
        with np.errstate(over="ignore", invalid="ignore"):
            return self.markov(count) @ z0

    def forced(self, s: np.ndarray, count: int, column: np.ndarray | None = None) -> np.ndarray:
        """y on the grid from a zero state, driven by ``s`` (grid values) through Γ (the law's known input) or
        through ``column`` (one of Γ_in's columns)."""
        g = self.gamma if column is None else column
        h = np.zeros(count)
        if count > 1:
            with np.errstate(over="ignore", invalid="ignore"):  # an unstable Φ: see markov
                h[1:] = self.markov(count - 1) @ g
        if count > FFT_FROM:  # a direct convolution costs count² (a 1 kHz window of 2800 samples: 8e6 products)
            return signal.fftconvolve(np.asarray(s, dtype=float)[:count], h)[:count]
        return np.convolve(s, h)[:count]
