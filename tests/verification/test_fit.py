"""The output-error fits on synthetic records from the model itself: exact recovery, no bias under noise, and
jackknife intervals that cover the true value about as often as they claim."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from offboard.verification.fit import (
    ThrustPlant,
    Window,
    fit_rotation,
    fit_thrust,
    jackknife,
    jackknife_block,
    simulate_rotation,
)
from offboard.verification.loop import LoopTiming, SampledLoop

DT = 0.004  # s, 250 Hz as the app's ATTITUDE
ROOT = Path(__file__).resolve().parents[2]


def rotation_windows(a0: float, a1: float, levels: list[float], rng: np.random.Generator, noise: float = 0.0,
                     bias: float = 0.0, length: float = 4.0, loop_gain: float = 0.0) -> list[Window]:
    """η windows of η̈ = −a₁ η̇ − a₀ (η − η* − β), integrated finely, sampled every DT with white noise.

    With ``loop_gain`` the recorded η* is the level minus loop_gain · η at each sample (as the position hold
    moves η* in flight): the input is then not a clean step, only known."""
    x = np.array([0.0, 0.0])
    prev = 0.0
    out = []
    t_abs = 0.0
    for k, level in enumerate(levels):
        n = round(length / DT)
        ts = [t_abs - DT]
        ys = [x[0]]
        us = [prev]
        for _ in range(n):
            u = level - loop_gain * x[0]
            sol = solve_ivp(lambda _t, s, u=u: [s[1], -a1 * s[1] - a0 * (s[0] - u - bias)], (0.0, DT), x,
                            rtol=1e-10, atol=1e-12)
            ts.append(t_abs)
            ys.append(x[0])
            us.append(u)
            x = sol.y[:, -1]
            t_abs += DT
        y = np.array(ys) + noise * rng.standard_normal(len(ys))
        out.append(Window(f"verify_roll_{k + 1}", np.array(ts), y, np.array(us).reshape(-1, 1)))
        prev = us[-1]
    return out


def fast_rotation_windows(a0: float, a1: float, levels: list[float], rng: np.random.Generator, noise: float,
                          bias: float = 0.0, length: float = 4.0) -> list[Window]:
    """As :func:`rotation_windows` with clean steps: the exact transition over DT (expm), iterated."""
    ad = expm(np.array([[0.0, 1.0], [-a0, -a1]]) * DT)
    n = round(length / DT)
    x = np.zeros(2)
    out = []
    for k, level in enumerate(levels):
        eq = np.array([level + bias, 0.0])
        xs = [x]
        for _ in range(n):
            x = eq + ad @ (x - eq)
            xs.append(x)
        y = np.array([s[0] for s in xs[:-1]]) + noise * rng.standard_normal(n)
        tt = (np.arange(n) - 1) * DT + k * (length + 1.0)
        u = np.full((n, 1), level)  # the step at the window's first sample (as the generator applies it)
        out.append(Window(f"verify_roll_{k + 1}", tt, y, u))
    return out


LEVELS = [0.1, 0.0, -0.1, 0.0, 0.1, 0.0, -0.1, 0.0]


def test_rotation_exact_recovery_with_a_moving_input():
    """Noise-free, η* moved by a feedback at every sample (as the position hold does): a₀, a₁ and β to 1e-4."""
    rng = np.random.default_rng(0)
    a0, a1 = 16.0 / 3.0, 8.0 / 3.0
    ws = rotation_windows(a0, a1, LEVELS[:4], rng, bias=0.004, length=3.0, loop_gain=0.3)
    fit = fit_rotation(ws, (3.0, 5.0))
    assert fit.a0 == pytest.approx(a0, rel=1e-4)
    assert fit.a1 == pytest.approx(a1, rel=1e-4)
    assert fit.bias == pytest.approx(0.004, abs=1e-5)
    assert fit.r_squared > 0.9999


@pytest.mark.parametrize("n", [0.3, 1.0, 3.0])
def test_rotation_unbiased_under_noise(n):
    """K_P = 16, K̄_R = 8 (the acceptance's roll), 3 mrad white noise on η, 8 windows: over 8 records the mean of
    the fitted a₀ and a₁ is within 3 standard errors of the truth (+0.5 %); a bias would show as a shift."""
    rng = np.random.default_rng(1)
    a0, a1 = 16.0 / n, 8.0 / n
    est = np.array([_a(fit_rotation(fast_rotation_windows(a0, a1, LEVELS, rng, noise=0.003, bias=0.002),
                                    (16.0, 8.0))) for _ in range(8)]) / np.array([a0, a1])
    mean, sem = est.mean(axis=0), est.std(axis=0, ddof=1) / math.sqrt(len(est))
    assert np.all(np.abs(mean - 1.0) < 3.0 * sem + 0.005), (mean, sem)


def _a(f):
    return f.a0, f.a1


def test_rotation_interval_coverage():
    """The 95 % jackknife interval of N̂ = K_P/â₀ over 4 windows covers the true N = 1 in at least 17 of 20
    noisy records (95 % gives 19 on average; 16 or fewer has probability 1.6 %), and is not vacuous: its mean
    half-width is below 12 % of N (3 mrad of white noise on 0.1 rad steps)."""
    rng = np.random.default_rng(2)
    kp, n_true, kr = 16.0, 1.0, 8.0
    a0, a1 = kp / n_true, kr / n_true
    hits, widths = 0, []
    for _ in range(20):
        ws = fast_rotation_windows(a0, a1, LEVELS[:4], rng, noise=0.003, length=3.0)
        f = fit_rotation(ws, (a0, a1))
        _, hw = jackknife(ws, lambda sub, f=f: np.array([kp / fit_rotation(sub, (f.a0, f.a1)).a0]),
                          np.array([kp / f.a0]))
        hits += abs(kp / f.a0 - n_true) <= hw[0]
        widths.append(hw[0])
    assert hits >= 17, hits
    assert np.mean(widths) < 0.12


def test_desired_overlay_is_the_model_at_fixed_rates():
    """simulate_rotation at the true rates reproduces noise-free data (its initial states solved)."""
    rng = np.random.default_rng(3)
    ws = fast_rotation_windows(4.0, 4.0, LEVELS[:4], rng, noise=0.0)
    sims = simulate_rotation(ws, 4.0, 4.0)
    for w in ws:
        assert np.max(np.abs(sims[w.name] - w.y)) < 1e-8


def thrust_windows(a: float, b: float, dz: float, plant: ThrustPlant, rng: np.random.Generator, noise: float,
                   length: float = 3.0, pairs: int = 3, c: float = 0.05) -> list[Window]:
    """u windows of u̇ = f − (D/m) u − g, T_m ḟ = −f + (−a u + b z + c'), z = z_h ± dz, level, from steady."""
    g, dm, tm = plant.gravity, plant.drag_per_mass, plant.motor_lag
    z_h = (g - c) / b  # the hover z_ρ: b z_h + c = g
    u, f = 0.0, g
    zs = [z_h + s * dz for _ in range(pairs) for s in (1.0, -1.0)]
    prev = z_h
    out = []
    t0 = 0.0
    for k, z in enumerate(zs):
        t = np.arange(0.0, length, DT)
        sol = solve_ivp(lambda _t, s, z=z: [s[1] - dm * s[0] - g, (-s[1] + (-a * s[0] + b * z + c)) / tm],
                        (0.0, length), [u, f], t_eval=t, rtol=1e-10, atol=1e-12)
        tt = np.concatenate([[-DT], t]) + t0
        y = np.concatenate([[u], sol.y[0]]) + noise * rng.standard_normal(t.size + 1)
        zz = np.concatenate([[prev], np.full(t.size, z)])
        inputs = np.column_stack([zz, np.ones(zz.size)])
        out.append(Window(f"verify_thrust_{k + 1}", tt, y, inputs))
        u, f = float(sol.y[0, -1]), float(sol.y[1, -1])
        prev = z
        t0 += length + 2.0
        if k % 2 == 1:  # a recenter between pairs: back to a steady hover
            u, f = 0.0, g
            prev = z_h
    return out


def test_thrust_recovery_and_noise():
    """m_d = 1 kg, k̄_T = 2 N s/m (a = 2 /s), m = 1 kg, D/m = 0.5 /s, T_m = 20 ms: exact without noise; with
    0.02 m/s of white velocity noise the mean of 6 fits is within 2 % and the interval covers the truth in at
    least 5."""
    plant = ThrustPlant(0.5, 0.02, 9.81)
    rng = np.random.default_rng(4)
    ws = thrust_windows(2.0, 1.0, 0.4, plant, rng, 0.0)
    f = fit_thrust(ws, 3.0, plant)
    assert f.a == pytest.approx(2.0, rel=1e-4)
    assert f.b == pytest.approx(1.0, rel=1e-4)
    est = []
    covered = 0
    for _ in range(6):
        ws = thrust_windows(2.0, 1.0, 0.4, plant, rng, 0.02)
        f = fit_thrust(ws, 2.0, plant)
        _, hw = jackknife(ws, lambda sub, f=f: np.array([fit_thrust(sub, f.a, plant).a]), np.array([f.a]))
        est.append(f.a)
        covered += abs(f.a - 2.0) <= hw[0]
    assert np.mean(est) == pytest.approx(2.0, rel=0.02)
    assert covered >= 5


def test_thrust_without_motor_lag():
    """T_m = 0 is a first order: exact recovery."""
    plant = ThrustPlant(0.5, 0.0, 9.81)
    rng = np.random.default_rng(5)
    g, dm = 9.81, 0.5
    ws = []
    u = 0.0
    for k, z in enumerate((10.3, 9.3, 10.3, 9.3)):
        t = np.arange(0.0, 3.0, DT)
        a_tot = 2.0 + dm
        u_ss = (z * 1.0 - g) / a_tot
        y = u_ss + (u - u_ss) * np.exp(-a_tot * t)
        tt = np.concatenate([[-DT], t]) + 5.0 * k
        yy = np.concatenate([[u], y])
        zz = np.concatenate([[9.81 if k == 0 else (10.3 if z == 9.3 else 9.3)], np.full(t.size, z)])
        ws.append(Window(f"verify_thrust_{k + 1}", tt, yy, np.column_stack([zz, np.ones(zz.size)])))
        u = float(y[-1])
    del rng
    f = fit_thrust(ws, 1.0, plant)
    assert f.a == pytest.approx(2.0, rel=1e-3)
    assert f.b == pytest.approx(1.0, rel=1e-3)


def test_bad_windows_are_refused_with_a_reason():
    t = np.arange(20) * DT
    with pytest.raises(ValueError, match="non-finite"):
        Window("w", t, np.full(20, math.nan), np.zeros((20, 1)))
    with pytest.raises(ValueError, match="samples"):
        Window("w", t[:5], np.zeros(5), np.zeros((5, 1)))
    with pytest.raises(ValueError, match="increase"):
        Window("w", t[::-1], np.zeros(20), np.zeros((20, 1)))
    w = Window("w", t, np.zeros(20), np.zeros((20, 1)))
    with pytest.raises(ValueError, match="at least 2"):
        fit_rotation([w], (1.0, 1.0))
    with pytest.raises(ValueError, match="at least 3"):
        jackknife([w, w], lambda s: np.zeros(1), np.zeros(1))
    with pytest.raises(ValueError, match="drag_per_mass"):
        ThrustPlant(-1.0, 0.0, 9.81)


def test_windows_that_determine_nothing_give_a_clear_error_not_a_crash():
    """z_ρ steps to which u never responds (a flat, noisy record): either a finite fit or a ValueError that says
    the windows do not determine the rate — never a ZeroDivisionError or a NaN (as the PX4-like seed 2's
    jackknife subset once gave)."""
    rng = np.random.default_rng(6)
    plant = ThrustPlant(0.5, 0.02, 9.81)
    ws = []
    for k, z in enumerate((10.3, 9.3, 10.3, 9.3)):
        t = np.arange(0.0, 2.0, DT) + 5.0 * k
        inputs = np.column_stack([np.full(t.size, z), np.ones(t.size)])
        ws.append(Window(f"verify_thrust_{k + 1}", t, 0.05 * rng.standard_normal(t.size), inputs))
    try:
        f = fit_thrust(ws, 2.0, plant)
    except ValueError as exc:
        assert "do not determine" in str(exc)
    else:
        assert math.isfinite(f.a) and f.a > 0.0 and math.isfinite(f.b)


def gauss_markov_records(count: int, tau: float, rng: np.random.Generator, period: float = 0.02,
                         sigma: float = 0.003, step: float = 0.12, length: float = 2.8) -> list[list[Window]]:
    """Records of the delayed, sampled closed loop (N = I, K_P = 16, K̄_R = 8; θ = 6 ms, T_l = 15 ms) whose law
    acts on an estimate with a Gauss–Markov error (σ [rad], correlation time τ [s]) continuous across the
    windows (+A, 0, −A, 0) × 2 in time order, and 0.01 rad/s of white rate noise: the body responds to the error
    through the law, the record holds the estimate (the realistic worlds' error, config/realworld/*.toml)."""
    timing = LoopTiming(period, 0.006, 0.015)
    loop = SampledLoop(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), np.array([16.0, 8.0]), timing)
    m = round(length / period)
    sp = np.array([0.0] * m + [lv for lv in [step, 0.0, -step, 0.0] * 2 for _ in range(m)])
    a = math.exp(-period / tau)
    out = []
    for _ in range(count):
        drive = sigma * math.sqrt(1.0 - a * a) * rng.standard_normal(sp.size)
        drive[0] = sigma * rng.standard_normal()
        e = signal.lfilter([1.0], [1.0, -a], drive)
        s = 16.0 * (sp - e) - 8.0 * 0.01 * rng.standard_normal(sp.size)  # the law on the estimate
        y = loop.forced(s, sp.size) + e
        t = period * np.arange(sp.size)
        out.append([Window(f"verify_roll_{k + 1}", t[(k + 1) * m - 1:(k + 2) * m], y[(k + 1) * m - 1:(k + 2) * m],
                           sp[(k + 1) * m - 1:(k + 2) * m].reshape(-1, 1)) for k in range(8)])
    return out


def test_block_jackknife_covers_under_a_slow_correlated_estimate_error():
    """A 3 mrad estimate error correlated over 3 s (longer than a window: neighbouring windows share it), in the
    law's loop: the 95 % interval of the jackknife over blocks of two neighbouring windows (4 blocks of the 8)
    covers the true N in at least 25 of 30 records (a true 95 % gives fewer with probability 0.3 %), and is not
    vacuous (mean half-width below 25 % of N)."""
    timing = LoopTiming(0.02, 0.006, 0.015)
    hits, widths = 0, []
    for ws in gauss_markov_records(30, 3.0, np.random.default_rng(5)):
        assert jackknife_block(len(ws)) == 2
        f = fit_rotation(ws, (16.0, 8.0), timing=timing)
        _, hw = jackknife(ws, lambda sub, f=f: np.array([16.0 / fit_rotation(sub, (f.a0, f.a1), timing=timing).a0]),
                          np.array([16.0 / f.a0]), block=2)
        hits += abs(16.0 / f.a0 - 1.0) <= hw[0]
        widths.append(hw[0])
    assert hits >= 25, hits
    assert np.mean(widths) < 0.25, np.mean(widths)


def test_jackknife_blocks_and_their_refusals():
    """Blocks of two over 8 windows: 4 replicates, t(3); the block is 1 below six windows; fewer than three blocks
    or a block below one window is a named error, not a crash."""
    ws = fast_rotation_windows(16.0, 8.0, LEVELS, np.random.default_rng(3), noise=0.003, length=2.0)
    assert [jackknife_block(n) for n in (4, 5, 6, 8)] == [1, 1, 2, 2]
    seen = []

    def fit(sub):
        seen.append(len(sub))
        return np.array([float(len(sub))])

    se, hw = jackknife(ws, fit, np.array([8.0]), block=2)
    assert seen == [6, 6, 6, 6] and se[0] == 0.0 and hw[0] == 0.0
    with pytest.raises(ValueError, match="at least 3 blocks"):
        jackknife(ws[:4], fit, np.array([4.0]), block=2)
    with pytest.raises(ValueError, match="block must be an integer >= 1"):
        jackknife(ws, fit, np.array([4.0]), block=0)


# ------------------------------------------------------------------ a model that does not stay finite
REAL_THRUST = ROOT / "tests/data/sitl/px4-sih-motors-thrust-windows.npz"


def _real_thrust_windows():
    """The six z_ρ windows, plant and loop timing verify fitted on the real PX4 main SIH, ``--output motors`` without
    a lead, N = I, 25 Dec 2026 13:11 UTC (the flight's CSV is 10 MB; the windows as verify cut them, saved)."""
    d = np.load(REAL_THRUST)
    ws = [Window(str(n), d[f"t{i}"], d[f"y{i}"], d[f"u{i}"]) for i, n in enumerate(d["names"])]
    return ws, ThrustPlant(*(float(x) for x in d["plant"])), LoopTiming(*(float(x) for x in d["timing"]))


def test_a_search_through_unstable_models_never_hands_lapack_a_nan(capfd):
    # verify's jackknife refits each subset from the full fit's k_T/m_d (1.03e-8 1/s on this record); from there
    # the search's first steps reach 4.9e8 1/s, where the law's sampled loop is unstable and the model overflows.
    # That model went to LAPACK as NaN: its error handler printed "On entry to DLASCL parameter number 4 had an
    # illegal value" to stdout (the stream of --json) and the fit failed (LinAlgError). Now the search turns back.
    import warnings

    ws, plant, timing = _real_thrust_windows()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning either: the overflow is expected and handled
        f = fit_thrust(ws[1:], 1.028e-08, plant, timing=timing)
    assert math.isfinite(f.a) and f.a > 0.0 and math.isfinite(f.rms)
    out, _ = capfd.readouterr()
    assert out == ""


def test_an_overflowing_model_gets_large_finite_residuals_and_no_solution():
    from offboard.verification.fit import UNSTABLE_RESIDUAL, _solve_linear

    ys = [np.array([0.5, -2.0, 1.0]), np.array([0.0, 1.0])]
    known = [np.zeros(3), np.array([0.0, math.inf])]
    cols = [np.ones((3, 2)), np.ones((2, 2))]
    theta, res = _solve_linear(ys, known, cols, 1)
    assert theta.shape == (3,) and np.all(np.isnan(theta))
    assert res.shape == (5,) and np.all(res == UNSTABLE_RESIDUAL * 3.0)  # × (1 + the data's largest |y|)
    cols[1][0, 0] = math.nan
    known[1][1] = 0.0
    assert np.all(np.isnan(_solve_linear(ys, known, cols, 1)[0]))
