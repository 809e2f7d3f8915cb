"""offboard/motor_lead.py: impulse-conserving motor-lag compensation, checked on the emulator's own rotors.

The rotors are sim.rotors.QuadRotors (first-order lag, saturation) driven through the app's ActuatorMixer, i.e.
the parts the emulator flies, at the physics rate of 1 kHz.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from offboard.output.actuator import ActuatorMixer
from offboard.output.motor_lead import MotorLagCompensator, MotorLeadParams
from offboard.physics.params import ParameterError
from sim.rotors import QuadRotors

AF = load_airframe(config_dir() / "vehicles/quad_x.toml")
HOVER = AF.mass * AF.gravity  # N
DT = 1e-3  # s, physics step and loop period


def _fly(request, duration: float, lead: MotorLagCompensator | None, loop_dt: float = DT):
    """Drive the real rotors with ``request(t)`` (roll torque [N m]) at hover thrust.

    Returns per-ms arrays: time [s], roll torque asked [N m], roll torque the rotors gave (mean over the ms) [N m],
    and whether the mixer ever saturated.
    """
    mixer = ActuatorMixer(AF)
    rotors = QuadRotors.from_airframe(AF)
    rotors = QuadRotors(rotors.params, rotors.hover_commands(AF.mass, AF.gravity))
    n_loop = round(loop_dt / DT)
    ts, asked, got, sat = [], [], [], []
    motors = mixer.normalize(HOVER, (0.0, 0.0, 0.0)).motors
    u = 0.0
    for k in range(round(duration / DT)):
        t = k * DT
        if k % n_loop == 0:
            u = request(t)
            tq = (u, 0.0, 0.0) if lead is None else lead.step(t, (u, 0.0, 0.0)).torque
            a = mixer.normalize(HOVER, tq)
            if lead is not None:
                lead.commit(a.torque)
            motors = a.motors
            sat.append(a.saturated)
        before = rotors.wrench()[1][0]
        rotors.step(DT, motors)
        ts.append(t)
        asked.append(u)
        got.append(0.5 * (before + rotors.wrench()[1][0]))  # mean over the step (trapezoid)
    return np.array(ts), np.array(asked), np.array(got), any(sat)


def _lead(bandwidth: float = 200.0, **kw) -> MotorLagCompensator:
    return MotorLagCompensator(MotorLeadParams(AF.motor_time_constant, bandwidth, **kw))


def test_roll_authority_at_hover_is_1_41_n_m():
    # 1 N m (the impulse of paper Fig. 4) is 71 % of what the quad X can do about roll while hovering: two rotors
    # at full thrust (5 N), two stopped, 0.1414 m from the roll axis; the mixer lifts the collective to 10 N for it.
    mixer = ActuatorMixer(AF)
    a = mixer.normalize(HOVER, (5.0, 0.0, 0.0))
    assert a.saturated
    assert a.torque[0] == pytest.approx(2 * AF.max_thrust * 0.141421, rel=1e-6)
    assert a.thrust == pytest.approx(2 * AF.max_thrust, rel=1e-6)


@pytest.mark.parametrize("step", [0.3, 0.7])
def test_a_step_is_delivered_without_impulse_loss(step):
    request = lambda t: step if t >= 0.01 else 0.0  # noqa: E731
    t, asked, bare, _ = _fly(request, 0.3, None)
    _, _, led, _ = _fly(request, 0.3, _lead())
    lost_bare = float(np.sum(asked - bare) * DT)
    lost_led = float(np.sum(asked - led) * DT)
    assert lost_bare == pytest.approx(step * AF.motor_time_constant, rel=0.05)  # = step × T_m: the lag's toll
    assert abs(lost_led) < 0.02 * abs(lost_bare)
    # and it settles fast: within 2 % from 50 ms after the step on, where the bare motors are still 8 % short
    assert np.max(np.abs(led[t >= 0.06] - step)) < 0.02 * step
    assert np.max(np.abs(bare[t >= 0.06] - step)) > 0.07 * step


def test_a_step_near_authority_saturates_and_is_repaid_afterwards():
    # 1 N m needs 72 % of the roll authority: the lead saturates the mixer (reported) and repays afterwards.
    request = lambda t: 1.0 if 0.01 <= t < 0.51 else 0.0  # noqa: E731
    t, asked, bare, _ = _fly(request, 0.7, None)
    lead = _lead()
    _, _, led, sat = _fly(request, 0.7, lead)
    assert sat
    lost_bare = np.cumsum(asked - bare) * DT
    lost_led = np.cumsum(asked - led) * DT
    assert lost_bare[(t > 0.1) & (t < 0.5)].min() > 0.018  # ≈ 1 N m × 20 ms outstanding while the step lasts
    assert np.max(np.abs(lost_led[(t > 0.1) & (t < 0.5)])) < 1e-3  # repaid within 90 ms of the onset
    assert np.max(np.abs(lost_led[t > 0.62])) < 1e-3  # and of the end of the pulse
    assert np.max(np.abs(lost_led)) < 0.012  # at most what full authority cannot avoid at the onset
    assert np.max(np.abs(led)) <= 1.388  # never beyond what the rotors can do


def test_a_request_beyond_authority_clamps_the_owed_impulse():
    request = lambda t: 3.0 if 0.01 <= t < 0.2 else 0.0  # noqa: E731
    lead = _lead(max_deficit=0.02)
    _, _, led, sat = _fly(request, 0.4, lead)
    assert sat
    clamped = lead.step(0.4, (3.0, 0.0, 0.0))
    assert clamped.deficit[0] <= 0.02 + 1e-12
    # after the request ends the repayment is bounded by max_deficit: the torque returns to zero
    assert np.all(np.isfinite(led))
    assert abs(led[-1]) < 0.02


def test_a_request_beyond_authority_is_not_repaid_after_it_ends():
    # 3 N m for 50 ms (over twice the 1.41 N m the rotors can give), then nothing: flagged beyond authority, the
    # lead owes only the lag's toll on what was given, so the torque after the request is not the authority's.
    mixer = ActuatorMixer(AF)
    rotors = QuadRotors.from_airframe(AF)
    rotors = QuadRotors(rotors.params, rotors.hover_commands(AF.mass, AF.gravity))
    lead = _lead()
    after = []
    for k in range(300):
        t = k * DT
        u = (3.0 if 0.01 <= t < 0.06 else 0.0, 0.0, 0.0)
        beyond = mixer.normalize(HOVER, u).saturated
        a = mixer.normalize(HOVER, lead.step(t, u).torque)
        lead.commit(a.torque, beyond)
        rotors.step(DT, a.motors)
        if t >= 0.06:
            after.append(rotors.wrench()[1][0])
    impulse_after = float(np.sum(after) * DT)
    # measured: -0.0006 N m s with the flag (the lead even takes out the motors' own decay from 1.41 N m), 0.029
    # without it (the undeliverable excess repaid: ~1 rad/s of roll rate on J = 0.025 kg m² after the request)
    assert abs(impulse_after) < 0.005
    lead_plain = _lead()
    rotors = QuadRotors(rotors.params, QuadRotors.from_airframe(AF).hover_commands(AF.mass, AF.gravity))
    after_plain = []
    for k in range(300):
        t = k * DT
        u = (3.0 if 0.01 <= t < 0.06 else 0.0, 0.0, 0.0)
        a = mixer.normalize(HOVER, lead_plain.step(t, u).torque)
        lead_plain.commit(a.torque)
        rotors.step(DT, a.motors)
        if t >= 0.06:
            after_plain.append(rotors.wrench()[1][0])
    assert float(np.sum(after_plain) * DT) > impulse_after + 0.01  # the flag is what makes the difference


def test_clamped_flag_reports_the_anti_windup():
    lead = _lead(max_deficit=0.001)
    lead.step(0.0, (0.0, 0.0, 0.0))
    lead.commit((0.0, 0.0, 0.0))
    out = None
    for k in range(1, 20):  # the mixer achieves nothing: everything asked is owed
        out = lead.step(k * DT, (1.0, 0.0, 0.0))
        lead.commit((0.0, 0.0, 0.0))
    assert out is not None and out.clamped
    assert out.deficit[0] == pytest.approx(0.001)


def test_zero_time_constant_is_a_pass_through():
    lead = MotorLagCompensator(MotorLeadParams(0.0))
    for k in range(5):
        out = lead.step(k * DT, (0.1 * k, -0.2, 0.3))
        lead.commit(out.torque)
        assert out.torque == pytest.approx((0.1 * k, -0.2, 0.3))
        assert not out.clamped


def test_a_gap_or_time_going_back_restarts_the_replica():
    lead = _lead()
    lead.step(0.0, (0.0, 0.0, 0.0))
    lead.commit((0.0, 0.0, 0.0))
    first = lead.step(0.001, (0.5, 0.0, 0.0))
    assert first.torque[0] > 0.5 * 2  # the lead acts
    lead.commit(first.torque)
    for t in (0.2, 0.1):  # 199 ms gap, then time going back
        out = lead.step(t, (0.5, 0.0, 0.0))
        lead.commit(out.torque)
        assert out.torque == pytest.approx((0.5, 0.0, 0.0))
        assert out.deficit == (0.0, 0.0, 0.0)


def test_an_uncommitted_step_restarts_the_replica():
    lead = _lead()
    lead.step(0.0, (0.0, 0.0, 0.0))
    lead.commit((0.0, 0.0, 0.0))
    lead.step(0.001, (0.5, 0.0, 0.0))  # the command never reached the mixer (no commit)
    out = lead.step(0.002, (0.5, 0.0, 0.0))
    assert out.torque == pytest.approx((0.5, 0.0, 0.0))


def test_bad_input_is_refused_and_nothing_changes():
    lead = _lead()
    lead.step(0.0, (0.1, 0.0, 0.0))
    lead.commit((0.1, 0.0, 0.0))
    for t, tq in ((0.001, (math.nan, 0.0, 0.0)), (math.inf, (0.0, 0.0, 0.0)), (0.001, (0.0, 0.0))):
        with pytest.raises(ValueError, match="finite"):
            lead.step(t, tq)
    with pytest.raises(ValueError, match="finite"):
        lead.commit((math.inf, 0.0, 0.0))
    out = lead.step(0.002, (0.1, 0.0, 0.0))  # restarts after the refused commit
    assert out.torque == pytest.approx((0.1, 0.0, 0.0))


@pytest.mark.parametrize(("kw", "match"), [
    ({"time_constant": -0.01}, "time_constant"),
    ({"time_constant": math.nan}, "time_constant"),
    ({"time_constant": 0.02, "bandwidth": 0.0}, "bandwidth"),
    ({"time_constant": 0.02, "bandwidth": 10.0}, "1 / \\(2 T_m\\)"),
    ({"time_constant": 0.02, "max_deficit": -1.0}, "max_deficit"),
    ({"time_constant": "fast"}, "number"),
])
def test_parameters_are_validated_with_what_to_change(kw, match):
    with pytest.raises(ParameterError, match=match):
        MotorLeadParams(**kw)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3), min_size=50, max_size=200), st.floats(60.0, 300.0),
       st.sampled_from([1e-3, 2e-3, 4e-3]))
def test_output_is_bounded_by_the_high_frequency_gain(us, bandwidth, h):
    # |c| ≤ |u| + g |u − m| + k |D| with |D| ≤ max_deficit: finite and bounded for any bounded request
    lead = MotorLagCompensator(MotorLeadParams(0.02, bandwidth, max_deficit=0.01))
    wc = min(bandwidth, 0.3 / h)
    gain = 2.0 * wc * 0.02
    for k, u in enumerate(us):
        out = lead.step(k * h, (u, -u, 0.5 * u))
        lead.commit(out.torque)
        assert all(math.isfinite(v) for v in out.torque)
        assert max(abs(v) for v in out.torque) <= (2 * gain + 1) * 0.3 + wc * wc * 0.02 * 0.01 + 1e-9


def test_noise_gain_is_2_wc_tm():
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 0.01, 4000)
    lead = _lead()
    out = []
    for k, u in enumerate(noise):
        c = lead.step(k * DT, (float(u), 0.0, 0.0)).torque
        lead.commit(c)
        out.append(c[0])
    ratio = float(np.std(out) / np.std(noise))
    assert 0.6 * 8.0 < ratio <= 8.0 * 1.1  # white noise sees about the high-frequency gain 2 ω_c T_m = 8
