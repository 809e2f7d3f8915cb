"""The steady-torque trim of the rates output (offboard/output/rates.py TorqueTrim, docs/dead-time.md)."""

from __future__ import annotations

import math

import pytest

from offboard.output.adapters import RatesOutput
from offboard.output.rates import PiRateSetpoint, RateSetpointModel, TorqueTrim
from offboard.output.thrust import ThrustModel
from offboard.physics.idapbc import ControlOutput
from offboard.physics.params import ParameterError
from offboard.tasks.base import TaskOutput

J = ((0.025, 0.0, 0.0), (0.0, 0.025, 0.0), (0.0, 0.0, 0.03))
T, D = 0.045, 0.03  # the vehicle file's lag and dead time (PX4-like)


def _contact_flight(trim: TorqueTrim | None, kp: float, ki: float, limit: float, seconds: float = 4.0,
                    contact: float = -0.75) -> float:
    """One pitch axis: a PI rate loop (gain kp [N m s/rad], integral gain ki, integrator clamp ``limit`` [N m])
    behind a 20 ms motor lag and a 2 ms pure delay, on a body under a steady, measured contact torque. The app asks
    what a compliant desired body asks (docs/dead-time.md): cancel the contact torque and hold θ = 0 with a soft
    potential, τ̄ = −τ_e − 0.4 θ − 0.2 ω (the slide's J N⁻¹ K_P, J N⁻¹ K̄_R). The loop realises G τ̄ with G ≠ 1,
    the body settles at θ = (1/G − 1) τ_e / 0.4 unless the trim restores G = 1. Returns the mean θ [rad] over the
    last 0.5 s."""
    dt, n_loop, n_app = 0.001, 2, 4
    conv = PiRateSetpoint(RateSetpointModel(J, (T, T, 0.35), max_rate=(20.0, 20.0, 20.0)), (0.75, 0.75, 4.0),
                          0.004, 0.3, (D, D, 0.05))
    w = th = tau = integ = cmd = 0.0
    sp = 0.0
    queue = [0.0, 0.0]  # 2 ms pure delay of the setpoint
    out = []
    a = math.exp(-dt / 0.02)
    for k in range(round(seconds / dt)):
        t = k * dt
        ext = contact if t > 0.5 else 0.0
        if k % n_app == 0:
            ask = (0.0, -ext - 0.4 * th - 0.2 * w, 0.0)
            if trim is not None:
                ask = trim.step(t, ask, (0.0, w, 0.0), (0.0, ext, 0.0))
            sp = conv.rate_setpoint(ask, (0.0, w, 0.0), t).rates[1]
        queue.append(sp)
        s = queue.pop(0)
        if k % n_loop == 0:
            e = s - w
            integ = min(max(integ + ki * e * dt * n_loop, -limit), limit)
            cmd = kp * e + integ
        tau = cmd + (tau - cmd) * a
        w += (tau + ext) / J[1][1] * dt
        th += w * dt
        if t > seconds - 0.5:
            out.append(th)
    return sum(out) / len(out)


@pytest.mark.parametrize("kp_factor", [0.6, 1.0, 1.5])
@pytest.mark.parametrize("ki_factor", [0.5, 1.0, 2.0])
def test_the_trim_makes_the_steady_torque_the_asked_one_whatever_the_loop_gains(kp_factor, ki_factor):
    kp = kp_factor * J[1][1] / (T + D)  # the loop's gains are not known to the app: a factor either way
    th = _contact_flight(TorqueTrim(J, (D, D, 0.05)), kp, kp * ki_factor / 0.75, 0.3)
    assert abs(th) < 0.01  # 1 % of the contact torque: 0.0075 N m through the 0.4 N m/rad potential is 0.019 rad


@pytest.mark.parametrize("limit", [0.15, 0.6])
def test_the_trim_does_not_depend_on_the_integrator_limit(limit):
    kp = J[1][1] / (T + D)
    assert abs(_contact_flight(TorqueTrim(J, (D, D, 0.05)), kp, kp / 0.75, limit)) < 0.01


def test_without_the_trim_a_loop_gain_error_tilts_the_compliant_body():
    kp = 0.6 * J[1][1] / (T + D)
    assert abs(_contact_flight(None, kp, kp / 0.75, 0.3)) > 0.1


def test_the_trim_is_zero_when_the_torque_is_realised():
    trim = TorqueTrim(J, (0.0, 0.0, 0.0))
    w = 0.0
    for k in range(500):
        t = 0.004 * k
        tq = trim.step(t, (0.0, 0.05, 0.0), (0.0, w, 0.0), (0.0, 0.0, 0.0))
        w += 0.05 / J[1][1] * 0.004  # the asked torque, realised exactly
    assert tq[1] == pytest.approx(0.05, abs=1e-6)
    trim.reset()
    assert trim.trim == [0.0, 0.0, 0.0]


def test_trim_parameters_are_validated():
    with pytest.raises(ParameterError, match="gain"):
        TorqueTrim(J, (0.03, 0.03, 0.05), gain=0.0)
    with pytest.raises(ParameterError, match="dead times"):
        TorqueTrim(J, (0.6, 0.03, 0.05))


@pytest.mark.parametrize("trimmed", [True, False])
def test_free_flight_trim_removes_a_loop_gain_error_with_zero_external_torque(trimmed):
    """--wrench none: RatesOutput trims with τ_e = 0 (as the law takes it) and keeps the free-flight prediction."""
    tm = ThrustModel(4.0, 0.0)
    out = RatesOutput(tm, PiRateSetpoint(RateSetpointModel(J, (0.03, 0.03, 0.1)), None, 0.004, 0.3),
                      tm.total_max, TorqueTrim(J, (0.0, 0.0, 0.0), 8.0) if trimmed else None, free_flight=True)
    task_out = TaskOutput(z=(9.81, 0.0, 0.0, 0.0), attitude=(0.0, 0.0, 0.0), phase="hold", target=(0.0, 0.0, -2.0))
    # a loop that delivers 60 % of what the conversion asks, on a body with no external torque: J ω̇ = 0.6 τ_asked
    w, dt, asked = [0.0, 0.0, 0.0], 0.004, 0.01  # N m about roll, what the law wants
    n = int(2.0 / dt)
    for k in range(n):  # the body spins up (0.4 rad/s², no rate limit reached)
        if k == n - 125:
            w_half = w[0]  # 0.5 s before the end
        z3 = (0.0, 0.0, 0.0)
        u = ControlOutput(9.81, (asked, 0.0, 0.0), z3, z3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)
        sp = out.convert(u, tuple(w), k * dt, task_out)
        tau = 0.6 * J[0][0] * (sp.values[0] - w[0]) / 0.03  # the loop's torque: 0.6 × J/T (ω_sp − ω)
        w[0] += tau / J[0][0] * dt
    delivered = J[0][0] * (w[0] - w_half) / 0.5  # J ω̇ over the last 0.5 s
    if trimmed:
        assert delivered == pytest.approx(asked, rel=0.03)
    else:
        assert delivered < 0.7 * asked  # the loop's 60 % (and the conversion's hold correction)
