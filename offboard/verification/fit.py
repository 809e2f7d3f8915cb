"""Output-error fits of the closed loop the IDA-PBC law promises, over the step windows of a flight.

Rotational axis i (free flight, diagonal N, K̄_R, K_P; eq. (41) with τ_e = 0)::

    N η̈ + K̄_R η̇ + K_P (η − η* − β) = 0      ⇔      η̈ = −a₁ η̇ − a₀ (η − η* − β),  a₀ = K_P/N, a₁ = K̄_R/N

Along the thrust axis (u = G₁·ẋ [m/s], G₁ = −R e₃; closed loop (41) projected on G₁, with the vehicle file's
vertical drag D and rotor lag T_m as known parts of the plant)::

    u̇ = f − (D/m) u − g cos φ cos θ,     T_m ḟ = −f + (−a u + b z_ρ + c),      a = k̄_T/m_d,  b = 1/m

(T_m = 0: f is its argument, a first order). β [rad] and c [m/s²] are constant offsets (a steady disturbance
torque or thrust error), one per axis.

What is identifiable: η* enters only through K_P, so an η* step response fixes a₀ = K_P/N and a₁ = K̄_R/N and
nothing else — (N, K̄_R, K_P) and (2N, 2K̄_R, 2K_P) fly the same η* steps; likewise a z_ρ step fixes a = k̄_T/m_d
and b = 1/m. A body's absolute scale shows only against a known physical wrench (a measured contact torque or
force), which free flight does not have. :func:`fit_rotation` and :func:`fit_thrust` therefore estimate (a₀, a₁)
and (a, b, c); :mod:`offboard.verification.report` turns them into N̂ = K_P/â₀, K̂_R = K_P â₁/â₀ and
m̂_d = k̄_T/â in the gauge K̂_P = K_P, k̂_T = k̄_T (the spring and the thrust damper as asked), which is where a
mis-scaled plant (a wrong inertia on the actuator path, a wrong rate-loop lag on the rates path, a wrong mass)
shows: it scales the accelerations the law obtains, i.e. the inertia the body appears to have.

Method: output error. Per window the model is simulated on a uniform grid (the record's median period) from a
free initial state (η₀, η̇₀ per rotational window; u₀ per thrust window, started steady), driven by the recorded
inputs held between samples (η*: the ``att_*`` columns, exactly what the law used; z_ρ and the tilt), and
compared with the recorded output at its own times. Noise on the measured output never enters the simulation,
so, unlike an equation-error fit on differentiated signals, the estimate is not biased by it. The initial states
and offsets enter linearly and are solved by linear least squares inside the nonlinear search over the rates
(variable projection; scipy.optimize.least_squares over log a₀, log a₁ or log a).

Confidence: a jackknife over the windows of the axis, deleting two neighbouring windows at a time (a step and
its return: :func:`jackknife_block`) when there are six or more, interval ± t₀.₉₇₅(g−1) · se over the g blocks.
The windows are the replicates; the samples within one are not (the estimate's error is correlated over
seconds), so an interval from the residuals' Jacobian would be too narrow, and a slow error is shared by
neighbouring windows, so a delete-one-window jackknife is too narrow too (:func:`jackknife`).

Units: angles [rad], rates [rad/s], velocities [m/s], z_ρ [N], times [s], a₀ [1/s²], a₁ [1/s], a [1/s],
b [1/kg], c [m/s²].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, optimize, signal, stats

from offboard.verification.loop import LoopTiming, SampledLoop

__all__ = ["AxisFit", "ThrustFit", "Window", "fit_rotation", "fit_thrust", "jackknife", "jackknife_block",
           "simulate_rotation", "simulate_thrust"]

MIN_SAMPLES = 10  # per window


@dataclass(frozen=True)
class Window:
    """One step window of one axis, from the last sample before the step to the window's last sample.

    Attributes
    ----------
    name : str
        The CSV phase (``verify_roll_3``).
    t : array (n,)
        Vehicle time [s], increasing.
    y : array (n,)
        Measured output: η on the axis [rad] (yaw unwrapped) or u along thrust [m/s].
    inputs : array (n, k)
        Inputs in force from each sample to the next: η* on the axis [rad] (k = 1); or z_ρ [N] and
        cos φ cos θ (k = 2).
    """

    name: str
    t: np.ndarray
    y: np.ndarray
    inputs: np.ndarray

    def __post_init__(self) -> None:
        n = self.t.size
        if n < MIN_SAMPLES or self.y.shape != (n,) or self.inputs.shape[0] != n:
            raise ValueError(f"window {self.name}: needs >= {MIN_SAMPLES} samples with one output and inputs each, "
                             f"got t {self.t.shape}, y {self.y.shape}, inputs {self.inputs.shape}")
        if not (np.all(np.isfinite(self.t)) and np.all(np.isfinite(self.y)) and np.all(np.isfinite(self.inputs))):
            raise ValueError(f"window {self.name}: non-finite samples")
        if np.any(np.diff(self.t) <= 0.0):
            raise ValueError(f"window {self.name}: times must increase")

    def grid(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """A uniform grid from the first sample and the inputs held on it."""
        k = math.ceil((self.t[-1] - self.t[0]) / dt) + 1
        g = self.t[0] + dt * np.arange(k)
        idx = np.clip(np.searchsorted(self.t, g + 1e-9 * dt, side="right") - 1, 0, self.t.size - 1)
        return g, self.inputs[idx]


# ---------------------------------------------------------------------------------------------------- LTI pieces
def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,jk->ik", a, b)


def _expm(m: np.ndarray) -> np.ndarray:
    """e^M of a small matrix: scaling and squaring of an order-14 Taylor series (relative error ~1e-16), with
    einsum products — scipy's expm costs ~10 ms a call through BLAS threads on a busy 2-core machine."""
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    s = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0.0 else 0
    a = m / (2.0 ** s)
    term = np.eye(m.shape[0])
    out = term.copy()
    for k in range(1, 15):
        term = _mm(term, a) / k
        out = out + term
    for _ in range(s):
        out = _mm(out, out)
    return out


class _Lti:
    """x' = A x + B u (ZOH on a grid of period dt), y = x[0], for one or two states: forced and free responses
    as lfilter runs of their exact discrete transfer functions."""

    def __init__(self, A: np.ndarray, dt: float) -> None:
        self.n = A.shape[0]
        if self.n not in (1, 2):
            raise ValueError(f"one or two states, got {self.n}")
        self.A = A
        self.dt = dt
        self.Ad = _expm(A * dt)
        ad = self.Ad
        self.den = np.array([1.0, -ad[0, 0]]) if self.n == 1 else \
            np.array([1.0, -(ad[0, 0] + ad[1, 1]), ad[0, 0] * ad[1, 1] - ad[0, 1] * ad[1, 0]])
        # ZOH input matrix: ∫₀^dt e^{Aτ} dτ (applied to a continuous column b)
        n = self.n
        M = np.zeros((2 * n, 2 * n))
        M[:n, :n] = A
        M[:n, n:] = np.eye(n)
        self._gamma = _expm(M * dt)[:n, n:]

    def _num(self, col: np.ndarray) -> np.ndarray:
        """Numerator of C (zI − Ad)⁻¹ col, C = (1, 0…), in powers of z⁻¹ (leading 0: strictly proper)."""
        if self.n == 1:
            return np.array([0.0, col[0]])
        ad = self.Ad
        return np.array([0.0, col[0], -ad[1, 1] * col[0] + ad[0, 1] * col[1]])

    def forced(self, b: np.ndarray, u: np.ndarray) -> np.ndarray:
        """y on the grid from a zero state, input ``u`` (grid values) through the continuous column ``b``."""
        return signal.lfilter(self._num(np.einsum("ij,j->i", self._gamma, b)), self.den, u)

    def free(self, x0: np.ndarray, k: int) -> np.ndarray:
        """y on a grid of ``k`` points from the state ``x0`` with no input: C Ad^i x0."""
        imp = np.zeros(k + 1)
        imp[0] = 1.0
        return signal.lfilter(self._num(np.asarray(x0, dtype=float)), self.den, imp)[1:]


def _dt(windows: Sequence[Window]) -> float:
    d = np.concatenate([np.diff(w.t) for w in windows])
    return float(np.median(d))


# ---------------------------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class AxisFit:
    """The rotational fit of one axis.

    Attributes
    ----------
    a0, a1 : float
        K_P/N [1/s²] and K̄_R/N [1/s].
    bias : float
        β [rad]: the steady offset of η from η*.
    delay : float
        δ [s] the fit was given: the measurement at t is the body at t − δ.
    rms : float
        Residual rms [rad].
    r_squared : float
        1 − residual / variance of η about each window's mean.
    windows : tuple of str
    curves : dict
        Per window: (t, measured, fitted) on the record's times, for the plot.
    """

    a0: float
    a1: float
    bias: float
    delay: float
    rms: float
    r_squared: float
    windows: tuple[str, ...]
    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(repr=False, default_factory=dict)


@dataclass(frozen=True)
class ThrustFit:
    """The translational fit.

    Attributes
    ----------
    a : float
        k̄_T/m_d [1/s].
    b : float
        1/m [1/kg], the gain of z_ρ.
    c : float
        Offset [m/s²] at the mean z_ρ of the windows (thrust-model error, unmodelled steady force).
    delay : float
        δ [s] of the velocity measurement the fit was given (as :class:`AxisFit`).
    rms, r_squared, windows, curves
        As :class:`AxisFit` (rms in m/s).
    """

    a: float
    b: float
    c: float
    delay: float
    rms: float
    r_squared: float
    windows: tuple[str, ...]
    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(repr=False, default_factory=dict)


# ---------------------------------------------------------------------------------------------------- rotation
def _rot_system(a0: float, a1: float, dt: float) -> _Lti:
    return _Lti(np.array([[0.0, 1.0], [-a0, -a1]]), dt)


_Grids = list[tuple[Window, np.ndarray, np.ndarray]]


def _grids(windows: Sequence[Window], dt: float) -> _Grids:
    return [(w, *w.grid(dt)) for w in windows]


def _rot_columns(a0: float, a1: float, grids: _Grids, dt: float, delay: float = 0.0,
                 timing: LoopTiming | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per window: the known part (η* forced response) and the columns [β, η₀, η̇₀] at the record's times; with
    ``timing`` those of the law's sampled, delayed loop (:mod:`offboard.verification.loop`)."""
    if timing is not None:
        return _rot_columns_sampled(a0, a1, grids, timing)
    sys_ = _rot_system(a0, a1, dt)
    b = np.array([0.0, a0])
    known, cols = [], []
    for w, g, u in grids:
        k = g.size
        yk = sys_.forced(b, u[:, 0])
        yb = sys_.forced(b, np.ones(k))
        ye = sys_.free(np.array([1.0, 0.0]), k)
        yv = sys_.free(np.array([0.0, 1.0]), k)
        tm = w.t - delay  # the measurement at t is the body at t − δ
        known.append(np.interp(tm, g, yk))
        cols.append(np.column_stack([np.interp(tm, g, c) for c in (yb, ye, yv)]))
    return known, cols


def _rot_columns_sampled(a0: float, a1: float, grids: _Grids, timing: LoopTiming,
                         ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """:func:`_rot_columns` of N η̈ = u_k held, u_k = −K̄_R η̇_k − K_P (η_k − η*_k − β) acting after the loop's
    dead time and lag; each window started from a settled hold (its pending outputs those of its first state)."""
    loop = SampledLoop(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), np.array([a0, a1]), timing)
    count = max(g.size for _, g, _ in grids)
    loop.markov(count)
    known, cols = [], []
    for w, g, u in grids:
        k = g.size
        r = u[:, 0]
        yk = loop.forced(a0 * r, k) + loop.free(loop.initial(np.zeros(2), a0 * r[0]), k)
        yb = loop.forced(np.full(k, a0), k) + loop.free(loop.initial(np.zeros(2), a0), k)
        ye = loop.free(loop.initial(np.array([1.0, 0.0]), 0.0), k)
        yv = loop.free(loop.initial(np.array([0.0, 1.0]), 0.0), k)
        known.append(np.interp(w.t, g, yk))
        cols.append(np.column_stack([np.interp(w.t, g, c) for c in (yb, ye, yv)]))
    return known, cols


UNSTABLE_RESIDUAL = 1e6
"""Residual, in units of the data's largest value, of a model that does not stay finite (:func:`_solve_linear`)."""


def _unstable(theta: np.ndarray, what: str) -> None:
    """ValueError when the fitted model's θ is not finite: the search's end is a model that does not stay finite."""
    if not bool(np.all(np.isfinite(theta))):
        raise ValueError(f"the fitted {what} does not stay finite over the windows (an unstable sampled loop): "
                         "these windows do not determine it")


def _solve_linear(ys: Sequence[np.ndarray], known: Sequence[np.ndarray], cols: Sequence[np.ndarray],
                  shared: int) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of the stacked windows: ``shared`` leading columns common to every window, the others per
    window. Returns (θ, residuals).

    The normal equations are assembled window by window (einsum: no BLAS threads for these thin matrices) and
    solved on scaled columns; an ill-conditioned system falls back to lstsq of the stacked columns.

    A model that does not stay finite (a candidate of the search far out, whose sampled loop is unstable: the
    thrust search reached k_T/m_d = 4.9e8 1/s on a real PX4's motors flight) is never handed to LAPACK, whose
    error handler prints to stdout, the stream of ``--json``: θ is NaN and every residual
    :data:`UNSTABLE_RESIDUAL` times the data's largest value, which the search turns back from."""
    n_w = len(ys)
    per = cols[0].shape[1] - shared
    p = shared + per * n_w
    rs = [y - kn for y, kn in zip(ys, known, strict=True)]
    if not (all(bool(np.all(np.isfinite(c))) for c in cols) and all(bool(np.all(np.isfinite(r))) for r in rs)):
        scale = 1.0 + max(float(np.max(np.abs(y))) if y.size else 0.0 for y in ys)
        return np.full(p, math.nan), np.full(sum(y.size for y in ys), UNSTABLE_RESIDUAL * scale)
    G = np.zeros((p, p))
    h = np.zeros(p)
    for j, (c, r) in enumerate(zip(cols, rs, strict=True)):
        idx = np.r_[0:shared, shared + per * j: shared + per * (j + 1)]
        G[np.ix_(idx, idx)] += np.einsum("ni,nj->ij", c, c)
        h[idx] += np.einsum("ni,n->i", c, r)
    d = np.sqrt(np.diag(G))
    d[d == 0.0] = 1.0
    try:
        theta = linalg.solve(G / np.outer(d, d), h / d, assume_a="pos", check_finite=False) / d
        ok = bool(np.all(np.isfinite(theta)))
    except (linalg.LinAlgError, ValueError):
        ok = False
    if not ok:
        X = np.zeros((sum(y.size for y in ys), p))
        i = 0
        for j, c in enumerate(cols):
            n = c.shape[0]
            X[i:i + n, :shared] = c[:, :shared]
            X[i:i + n, shared + per * j: shared + per * (j + 1)] = c[:, shared:]
            i += n
        theta = np.linalg.lstsq(X, np.concatenate(rs), rcond=None)[0]
    res = [r - c[:, :shared] @ theta[:shared] - c[:, shared:] @ theta[shared + per * j: shared + per * (j + 1)]
           for j, (c, r) in enumerate(zip(cols, rs, strict=True))]
    return theta, np.concatenate(res)


def _r_squared(ys: Sequence[np.ndarray], res: np.ndarray) -> float:
    var = sum(float(np.sum((y - np.mean(y)) ** 2)) for y in ys)
    return 1.0 - float(np.sum(res * res)) / var if var > 0.0 else math.nan


def fit_rotation(windows: Sequence[Window], guess: tuple[float, float], delay: float = 0.0,
                 timing: LoopTiming | None = None) -> AxisFit:
    """Fit (a₀, a₁, β) of one rotational axis over its windows (module docstring).

    Parameters
    ----------
    windows : sequence of Window
        The axis's step windows (input: η* on the axis).
    guess : (a₀, a₁)
        Start of the search: the desired body's K_P/N [1/s²] and K̄_R/N [1/s].
    delay : float
        δ [s], known: the measurement at t is the body at t − δ (0: the record's stamps are the body's). Not
        fitted: over step windows δ trades off against a₀ (a free δ moved N̂ by 20 % on a clean record).
    timing : LoopTiming or None
        The law's loop as the record shows it (period, dead time, lag; :func:`offboard.verification.timing.
        rotation_timing`): the model is then the law's sampled, delayed closed loop, whose (a₀, a₁) are the
        body's; None: the continuous closed loop (41), whose (a₀, a₁) include the loop's delay.

    Raises
    ------
    ValueError
        With fewer than 2 windows, a guess that is not two positive numbers, or a search that ran to a bound
        (a₀ or a₁ beyond e^±20: the windows do not determine them).
    """
    if len(windows) < 2:
        raise ValueError(f"a rotational fit needs at least 2 step windows, got {len(windows)}")
    if not all(math.isfinite(x) and x > 0.0 for x in guess):
        raise ValueError(f"guess (a0, a1) must be positive, got {guess}")
    dt = _dt(windows) if timing is None else timing.period
    ys = [w.y for w in windows]
    grids = _grids(windows, dt)

    def resid(p: np.ndarray) -> np.ndarray:
        a0, a1 = np.exp(np.clip(p, -20.0, 20.0))
        known, cols = _rot_columns(a0, a1, grids, dt, delay, timing)
        return _solve_linear(ys, known, cols, 1)[1]

    sol = optimize.least_squares(resid, np.log(np.asarray(guess, dtype=float)), method="lm", xtol=1e-10,
                                 ftol=1e-12)
    a0, a1 = (float(x) for x in np.exp(np.clip(sol.x, -20.0, 20.0)))
    if np.any(np.abs(sol.x) >= 19.9):
        raise ValueError(f"the search for (a0, a1) ran to a bound ({a0:.3g}, {a1:.3g}): these windows do not "
                         "determine the body")
    known, cols = _rot_columns(a0, a1, grids, dt, delay, timing)
    theta, res = _solve_linear(ys, known, cols, 1)
    _unstable(theta, f"body ({a0:.3g}, {a1:.3g})")
    curves = {w.name: (w.t, w.y, kn + c[:, 0] * theta[0] + c[:, 1:] @ theta[1 + 2 * j: 3 + 2 * j])
              for j, (w, kn, c) in enumerate(zip(windows, known, cols, strict=True))}
    rms = float(np.sqrt(np.mean(res * res)))
    return AxisFit(a0, a1, float(theta[0]), delay, rms, _r_squared(ys, res), tuple(w.name for w in windows), curves)


def simulate_rotation(windows: Sequence[Window], a0: float, a1: float, delay: float = 0.0,
                      timing: LoopTiming | None = None) -> dict[str, np.ndarray]:
    """Each window's best response of the body (a₀, a₁) (in the loop ``timing``, as :func:`fit_rotation`): its
    initial state and offset solved by least squares, the rates fixed (the desired body's overlay in the report's
    plot). Keys: window names; values on the record's times."""
    dt = _dt(windows) if timing is None else timing.period
    known, cols = _rot_columns(a0, a1, _grids(windows, dt), dt, delay, timing)
    theta, _ = _solve_linear([w.y for w in windows], known, cols, 1)
    return {w.name: kn + c[:, 0] * theta[0] + c[:, 1:] @ theta[1 + 2 * j: 3 + 2 * j]
            for j, (w, kn, c) in enumerate(zip(windows, known, cols, strict=True))}


# ---------------------------------------------------------------------------------------------------- thrust
@dataclass(frozen=True)
class ThrustPlant:
    """The known part of the thrust-axis plant, from the vehicle file.

    Parameters
    ----------
    drag_per_mass : float
        D/m [1/s] (vertical drag over mass), >= 0.
    motor_lag : float
        T_m [s] of the rotors' first-order lag, >= 0 (0: no lag).
    gravity : float
        g [m/s²], > 0.
    """

    drag_per_mass: float = 0.0
    motor_lag: float = 0.0
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for name in ("drag_per_mass", "motor_lag"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"thrust plant {name} must be finite and >= 0, got {v!r}")
        if not (math.isfinite(self.gravity) and self.gravity > 0.0):
            raise ValueError(f"thrust plant gravity must be > 0, got {self.gravity!r}")


def _thrust_columns(a: float, grids: _Grids, dt: float, plant: ThrustPlant, z_ref: float, delay: float = 0.0,
                    timing: LoopTiming | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per window: the known part (tilt input, steady start) and the columns [b, c, u₀] at the record's times;
    with ``timing`` the damping −a u is the law's, on the velocity held since its sample (the timing's dead time:
    the held velocity's mean age), once per cycle."""
    if timing is not None:
        return _thrust_columns_sampled(a, grids, plant, z_ref, timing)
    dm, tm, g = plant.drag_per_mass, plant.motor_lag, plant.gravity
    lag = tm > 1e-4
    if lag:
        sys_ = _Lti(np.array([[-dm, 1.0], [-a / tm, -1.0 / tm]]), dt)
        b_in, b_tilt = np.array([0.0, 1.0 / tm]), np.array([-g, 0.0])
    else:
        sys_ = _Lti(np.array([[-(a + dm)]]), dt)
        b_in, b_tilt = np.array([1.0]), np.array([-g])
    known, cols = [], []
    for w, gr, u in grids:
        k = gr.size
        zc = u[:, 0] - z_ref
        tilt = u[:, 1]
        yk = sys_.forced(b_tilt, tilt)
        if lag:
            yk = yk + sys_.free(np.array([0.0, g * tilt[0]]), k)  # started steady: f₀ = (D/m) u₀ + g cos φ cos θ
            y0 = sys_.free(np.array([1.0, dm]), k)
        else:
            y0 = sys_.free(np.array([1.0]), k)
        ybz = sys_.forced(b_in, zc)
        yc = sys_.forced(b_in, np.ones(k))
        tm = w.t - delay
        known.append(np.interp(tm, gr, yk))
        cols.append(np.column_stack([np.interp(tm, gr, c) for c in (ybz, yc, y0)]))
    return known, cols


def _thrust_columns_sampled(a: float, grids: _Grids, plant: ThrustPlant, z_ref: float, timing: LoopTiming,
                            ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    dm, tm, g = plant.drag_per_mass, plant.motor_lag, plant.gravity
    if tm > 1e-4:
        A = np.array([[-dm, 1.0], [0.0, -1.0 / tm]])
        b_f, k_fb = np.array([0.0, 1.0 / tm]), np.array([a, 0.0])
        b_in = np.array([[0.0, -g], [1.0 / tm, 0.0]])  # columns: z_ρ (and c), tilt
    else:
        A = np.array([[-dm]])
        b_f, k_fb = np.array([1.0]), np.array([a])
        b_in = np.array([[1.0, -g]])
    loop = SampledLoop(A, b_f, k_fb, timing, b_in)
    count = max(gr.size for _, gr, _ in grids)
    loop.markov(count)
    col_z, col_tilt = loop.gamma_in[:, 0], loop.gamma_in[:, 1]
    n = A.shape[0]
    known, cols = [], []
    for w, gr, u in grids:
        k = gr.size
        zc = u[:, 0] - z_ref
        tilt = u[:, 1]
        yk = loop.forced(tilt, k, col_tilt)
        if n == 2:  # started steady: f₀ = (D/m) u₀ + g cos φ cos θ
            yk = yk + loop.free(loop.initial(np.array([0.0, g * tilt[0]]), 0.0), k)
            y0 = loop.free(loop.initial(np.array([1.0, dm]), 0.0), k)
        else:
            y0 = loop.free(loop.initial(np.array([1.0]), 0.0), k)
        ybz = loop.forced(zc, k, col_z)
        yc = loop.forced(np.ones(k), k, col_z)
        known.append(np.interp(w.t, gr, yk))
        cols.append(np.column_stack([np.interp(w.t, gr, c) for c in (ybz, yc, y0)]))
    return known, cols


def fit_thrust(windows: Sequence[Window], guess: float, plant: ThrustPlant, delay: float = 0.0,
               timing: LoopTiming | None = None) -> ThrustFit:
    """Fit (a, b, c) of the thrust axis over the z_ρ windows (module docstring).

    Parameters
    ----------
    windows : sequence of Window
        Output u [m/s] along thrust, inputs (z_ρ [N], cos φ cos θ).
    guess : float
        Start of the search: the desired body's k̄_T/m_d [1/s].
    plant : ThrustPlant
        The vehicle file's drag, rotor lag and gravity.
    delay : float
        δ [s] of the velocity measurement, known (as :func:`fit_rotation`).
    timing : LoopTiming or None
        The law's loop along thrust (period; dead time: the held velocity's mean age): the damping is then the
        law's, sampled; None: continuous.

    Raises
    ------
    ValueError
        With fewer than 2 windows, a guess that is not positive, or a search that ran to a bound (a beyond
        e^±20: the windows do not determine it).
    """
    if len(windows) < 2:
        raise ValueError(f"a thrust fit needs at least 2 z_rho windows, got {len(windows)}")
    if not (math.isfinite(guess) and guess > 0.0):
        raise ValueError(f"guess a must be positive, got {guess}")
    dt = _dt(windows) if timing is None else timing.period
    ys = [w.y for w in windows]
    z_ref = float(np.mean(np.concatenate([w.inputs[:, 0] for w in windows])))
    grids = _grids(windows, dt)

    def resid(p: np.ndarray) -> np.ndarray:
        a = float(np.exp(np.clip(p[0], -20.0, 20.0)))
        known, cols = _thrust_columns(a, grids, dt, plant, z_ref, delay, timing)
        return _solve_linear(ys, known, cols, 2)[1]

    sol = optimize.least_squares(resid, np.array([math.log(guess)]), method="lm", xtol=1e-10, ftol=1e-12)
    a = float(np.exp(np.clip(sol.x[0], -20.0, 20.0)))
    if abs(float(sol.x[0])) >= 19.9:
        raise ValueError(f"the search for k_T/m_d ran to a bound ({a:.3g} 1/s): these z_rho windows do not "
                         "determine it")
    known, cols = _thrust_columns(a, grids, dt, plant, z_ref, delay, timing)
    theta, res = _solve_linear(ys, known, cols, 2)
    _unstable(theta, f"thrust axis (k_T/m_d = {a:.3g} 1/s)")
    curves = {w.name: (w.t, w.y, kn + c[:, :2] @ theta[:2] + c[:, 2] * theta[2 + j])
              for j, (w, kn, c) in enumerate(zip(windows, known, cols, strict=True))}
    rms = float(np.sqrt(np.mean(res * res)))
    return ThrustFit(a, float(theta[0]), float(theta[1]), delay, rms, _r_squared(ys, res),
                     tuple(w.name for w in windows), curves)


def simulate_thrust(windows: Sequence[Window], a: float, plant: ThrustPlant, delay: float = 0.0,
                    timing: LoopTiming | None = None) -> dict[str, np.ndarray]:
    """As :func:`simulate_rotation` for the thrust axis at a fixed ``a`` [1/s] (b, c and u₀ solved)."""
    dt = _dt(windows) if timing is None else timing.period
    z_ref = float(np.mean(np.concatenate([w.inputs[:, 0] for w in windows])))
    known, cols = _thrust_columns(a, _grids(windows, dt), dt, plant, z_ref, delay, timing)
    theta, _ = _solve_linear([w.y for w in windows], known, cols, 2)
    return {w.name: kn + c[:, :2] @ theta[:2] + c[:, 2] * theta[2 + j]
            for j, (w, kn, c) in enumerate(zip(windows, known, cols, strict=True))}


# ---------------------------------------------------------------------------------------------------- confidence
def jackknife(windows: Sequence[Window], fit: Callable[[Sequence[Window]], np.ndarray],
              estimate: np.ndarray, level: float = 0.95, block: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Delete-a-block jackknife of the quantities ``fit`` returns, the blocks ``block`` neighbouring windows.

    The windows are the replicates, but an estimate's slow error (a Gauss–Markov attitude error correlated over
    seconds, a hover's drift) is shared by neighbouring windows, and a delete-one-window jackknife then
    underestimates the spread (on synthetic records with a 3 s error: 35 of 40 intervals covered the truth,
    tests/verification/test_loop.py). Deleting ``block`` neighbours at a time keeps what they share inside
    one replicate (Künsch's block jackknife); ``block = 1`` is the delete-one jackknife.

    Parameters
    ----------
    windows : sequence of Window
        The windows in time order; at least 3 blocks of them.
    fit : callable
        Windows → array of quantities (the same function that gave ``estimate`` on all of them).
    estimate : array
        The quantities fitted on every window.
    level : float
        Two-sided confidence level.
    block : int
        Windows per block, >= 1 (the last block takes what is left).

    Returns
    -------
    (se, half_width)
        Jackknife standard errors, se² = (g−1)/g Σ (θ̂₍₋ⱼ₎ − θ̄)² over the g blocks, and the half-widths
        t_{(1+level)/2}(g−1) · se.

    Raises
    ------
    ValueError
        With fewer than 3 blocks or a block size < 1.
    """
    w = len(windows)
    if not (isinstance(block, int) and block >= 1):
        raise ValueError(f"a jackknife block must be an integer >= 1 window, got {block!r}")
    g = math.ceil(w / block)
    if g < 3:
        raise ValueError(f"a jackknife needs at least 3 blocks, got {w} windows in blocks of {block}")
    reps = np.array([fit([x for j, x in enumerate(windows) if j // block != i]) for i in range(g)])
    mean = reps.mean(axis=0)
    se = np.sqrt((g - 1) / g * np.sum((reps - mean) ** 2, axis=0))
    del estimate  # the jackknife's centre is the full fit; its spread is what the interval needs
    return se, float(stats.t.ppf(0.5 + 0.5 * level, g - 1)) * se


def jackknife_block(count: int) -> int:
    """The block the verification's intervals use for ``count`` windows of an axis: two neighbours (a step and
    its return) when that leaves at least 3 blocks (6 windows or more), else one (the delete-one jackknife: four
    windows in two blocks would leave one degree of freedom)."""
    return 2 if count >= 6 else 1
