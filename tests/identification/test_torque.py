"""The torque path's identification (offboard/identification/torque.py, torque_cli.py): the fit recovers a known
body from noisy rates, refuses a record it cannot fit, and --write changes only its three entries."""

from __future__ import annotations

import functools
import shutil

import numpy as np
import pytest

from offboard.config.airframe import load_airframe
from offboard.config.paths import config_dir
from offboard.identification.torque import TorqueRecord, fit_torque, load_torque_record
from offboard.identification.torque_cli import write_vehicle_torque_path

J = np.diag([0.025, 0.025, 0.03])
G_TRUE = np.array([0.9, 1.1, 0.95])
D_TRUE = np.array([0.025, 0.025, 0.01])
TM_TRUE = 0.05


@functools.cache
def flown(n: int = 3000, h: float = 1 / 200, noise: float = 0.005, seed: int = 1) -> TorqueRecord:
    """A closed-loop-like flight of the model: piecewise torque steps with rate feedback, integrated finely with
    the asked torque held between samples (as the app's setpoints are), rates measured with white noise."""
    rng = np.random.default_rng(seed)
    jd = np.diag(J)
    t = np.arange(n) * h
    torque, w = np.zeros((n, 3)), np.zeros((n, 3))
    m, om, cmd = np.zeros(3), np.zeros(3), np.zeros(3)
    sub = 20
    for k in range(n):
        if k % 100 == 0:
            cmd = rng.normal(0.0, [0.05, 0.05, 0.01])
        torque[k] = cmd - 0.02 * om
        w[k] = om
        for _ in range(sub):
            hs = h / sub
            m = m + hs * (torque[k] - m) / TM_TRUE
            om = om + hs * (G_TRUE * m - D_TRUE * om - np.cross(om, J @ om)) / jd
    return TorqueRecord(t, w + rng.normal(0.0, noise, w.shape), torque, np.ones(n, bool))


@functools.cache
def fitted():
    return fit_torque(flown(), J, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))


def test_the_fit_recovers_gain_damping_and_lag_from_noisy_rates():
    f = fitted()
    assert np.allclose(f.gain, G_TRUE, rtol=0.03)
    assert np.allclose(f.damping[:2], D_TRUE[:2], rtol=0.15)
    assert f.motor_lag == pytest.approx(TM_TRUE, rel=0.1)
    assert np.allclose(f.accel_gain, G_TRUE / np.diag(J), rtol=0.03)
    assert min(f.r_squared) > 0.9


def test_rates_as_noisy_as_a_real_px4s_do_not_move_the_fit():
    """σ 0.05 rad/s on every rate sample, what the real PX4 SIH's ATTITUDE shows in roll (docs/px4-zenoh.md): each
    window's start is fitted, not taken from one noisy sample, so gains stay within 3 %, the lag within 10 %
    (taken from the first sample, a real PX4 flight's fit ran to the lag's 0.5 s bound with gains of 3 to 7)."""
    f = fit_torque(flown(noise=0.05, seed=2), J, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    assert np.allclose(f.gain, G_TRUE, rtol=0.03)
    assert f.motor_lag == pytest.approx(TM_TRUE, rel=0.1)


def test_what_the_flight_asked_is_taken_with_the_files_damping_and_gain():
    """The same body flown with a file that already compensated half the damping and a gain of 1.1: the torque
    asked of the rotors was (τ̄ + d⁰ω)/g⁰, and the fit still finds the body."""
    rec = flown()
    d0, g0 = np.array([0.01, 0.01, 0.0]), np.array([1.1, 1.1, 1.1])
    law = rec.torque * g0 - d0 * rec.rates  # the τ̄ that makes (τ̄ + d⁰ω)/g⁰ the torque the flight asked
    f = fit_torque(TorqueRecord(rec.t, rec.rates, law, rec.usable), J, tuple(d0), tuple(g0))
    assert np.allclose(f.gain, G_TRUE, rtol=0.03)


def test_too_few_usable_samples_are_refused():
    rec = flown(n=400)
    usable = np.zeros(rec.t.size, bool)
    usable[:150] = True
    with pytest.raises(ValueError, match="only 150 usable samples"):
        fit_torque(TorqueRecord(rec.t, rec.rates, rec.torque, usable), J, (0, 0, 0), (1, 1, 1))


def test_a_file_that_is_not_a_flight_csv_is_refused(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a flight CSV"):
        load_torque_record(p)


def test_write_changes_only_the_three_entries(tmp_path):
    src = config_dir() / "vehicles" / "px4_sih_quad.toml"
    dst = tmp_path / "v.toml"
    shutil.copy(src, dst)
    f = fitted()
    write_vehicle_torque_path(dst, f)
    af = load_airframe(dst)
    assert np.allclose(af.torque_gain, f.gain, rtol=1e-4)
    assert np.allclose(af.angular_damping, [max(0.0, d) for d in f.damping], atol=1e-6)
    assert af.motor_time_constant == pytest.approx(f.motor_lag, rel=1e-3)
    before = [ln for ln in src.read_text().splitlines() if not ln.startswith(("angular_damping", "time_constant ="))]
    after = dst.read_text().splitlines()
    assert [ln for ln in after if not ln.startswith(("angular_damping", "time_constant =", "gain =", "[torque_path]"))
            and "written by offboard identify" not in ln and ln] == [ln for ln in before if ln]
