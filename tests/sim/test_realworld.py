"""The realistic world (sim/sensors.py: RealWorld, RealisticEstimator; config/realworld/*.toml)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from offboard.config.paths import config_dir
from offboard.link.mavlink import MavlinkCodec
from sim.sensors import RealisticEstimator, RealWorld, load_real_world
from tests.sim.inproc import make, run

AT_REST = ((0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def _errors(world: RealWorld, seed: int, seconds: float, h: float = 0.002):
    e = RealisticEstimator(world, random.Random(seed))
    p, v = [], []
    for k in range(round(seconds / h)):
        est = e.update(k * h, *AT_REST)
        p.append(np.subtract(est.position, AT_REST[0]))
        v.append(est.velocity)
    return np.array(p), np.array(v), e


def test_the_velocity_error_is_the_derivative_of_the_position_error():
    w = load_real_world(config_dir() / "realworld" / "px4.toml")
    p, v, _ = _errors(w, 3, 20.0)
    # integrating the estimated velocity gives the estimated position (no independent velocity noise)
    integrated = p[0] + np.cumsum(v[1:] * 0.002, axis=0)
    assert np.max(np.abs(integrated - p[1:])) < 1e-9


@pytest.mark.parametrize(("ap", "spread", "wander"), [("px4", (0.05, 0.6), (0.3, 2.0)),
                                                      ("ardupilot", (0.005, 0.06), (0.02, 0.2))])
def test_the_estimate_spreads_and_wanders_like_the_autopilot(ap, spread, wander):
    w = load_real_world(config_dir() / "realworld" / f"{ap}.toml")
    p, _, _ = _errors(w, 1, 120.0)
    n = round(20.0 / 0.002)
    windows = [p[i:i + n].std(axis=0) for i in range(0, len(p) - n, n)]
    horiz = float(np.mean([np.hypot(s[0], s[1]) for s in windows]))
    print(f"{ap}: 20 s horizontal spread {horiz:.3f} m, largest distance {np.max(np.hypot(p[:, 0], p[:, 1])):.3f} m")
    assert spread[0] < horiz < spread[1]
    assert wander[0] < float(np.max(np.hypot(p[:, 0], p[:, 1]))) < wander[1]


def test_a_seed_repeats_and_another_differs():
    w = load_real_world(config_dir() / "realworld" / "px4.toml")
    a, _, _ = _errors(w, 7, 5.0)
    b, _, _ = _errors(w, 7, 5.0)
    c, _, _ = _errors(w, 8, 5.0)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_the_report_is_latency_behind_the_estimate_the_loops_use():
    w = RealWorld(latency=0.01, rate_noise=(0.0, 0.0, 0.0))
    e = RealisticEstimator(w, random.Random(0))
    for k in range(100):
        t = k * 0.002
        e.update(t, (t, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert e.reported is not None and e.reported.position[0] == pytest.approx(99 * 0.002 - 0.01, abs=1e-9)


def test_bad_files_are_refused(tmp_path):
    f = tmp_path / "w.toml"
    f.write_text("[estimate]\nwander = [1, 2]\n")
    with pytest.raises(ValueError, match="wander must be 3 numbers"):
        load_real_world(f)
    f.write_text("[gps]\nrate = 5\n")
    with pytest.raises(ValueError, match=r"unknown section \[gps\]"):
        load_real_world(f)
    with pytest.raises(ValueError, match="does not exist"):
        load_real_world(tmp_path / "none.toml")


@pytest.mark.parametrize("ap", ["px4", "ardupilot"])
def test_the_emulator_reports_its_accuracy_and_jitters_its_streams(ap):
    emu = make(ap, ideal=False)
    codec = MavlinkCodec(1, 1)
    name = "ESTIMATOR_STATUS" if ap == "px4" else "EKF_STATUS_REPORT"
    run(emu, 1.0)
    msg = emu.build(codec.mav, name)
    assert msg is not None and msg.get_msgId() == (230 if ap == "px4" else 193)
    if ap == "px4":
        assert msg.pos_horiz_accuracy == pytest.approx(0.29) and msg.pos_horiz_ratio >= 0.0
    other = "EKF_STATUS_REPORT" if ap == "px4" else "ESTIMATOR_STATUS"
    assert emu.build(codec.mav, other) is None  # each personality its own
    gaps = [emu.telemetry.interval("ATTITUDE", 0.004) for _ in range(2000)]
    jitter = emu.real_world.jitter
    assert min(gaps) >= 0.004 - jitter - 1e-12 and max(gaps) <= 0.004 + jitter + 1e-12
    assert math.fsum(gaps) == pytest.approx(2000 * 0.004, abs=jitter)  # offsets from the slots: no drift
    assert make(ap).telemetry.interval("ATTITUDE", 0.004) == 0.004  # the ideal world: none


def test_a_world_file_starts_from_its_base_and_replaces_it_key_by_key(tmp_path):
    px4 = load_real_world(config_dir() / "realworld" / "px4.toml")
    sih = load_real_world(config_dir() / "realworld" / "px4_sih.toml")
    assert sih.name == "px4_sih" and px4.px4_yaw_rate is None
    assert sih.px4_yaw_rate == (0.2, 0.1, 1.0, 0.3, 2.0)
    # every other key is px4.toml's
    assert {k: v for k, v in sih.__dict__.items() if k not in ("name", "px4_yaw_rate")} == \
        {k: v for k, v in px4.__dict__.items() if k not in ("name", "px4_yaw_rate")}
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text('base = "b.toml"\n[estimate]\nlatency = 0.01\n')
    b.write_text('base = "a.toml"\n')
    with pytest.raises(ValueError, match="starts a cycle"):
        load_real_world(a)
    b.write_text("[estimate]\nlatency = 0.05\nfix_rate = 2.0\n")
    w = load_real_world(a)
    assert (w.name, w.latency, w.fix_rate) == ("a", 0.01, 2.0)
    a.write_text('base = "none.toml"\n')
    with pytest.raises(ValueError, match=r"none\.toml does not exist"):
        load_real_world(a)


@pytest.mark.parametrize("bad", ["[0.2, 0.1, 1.0, 0.3]", "[0.2, 0.1, 0.0, 0.3, 2.0]", "[0.2, -0.1, 1.0, 0.3, 2.0]",
                                 "[0.2, 0.1, 1.0, 0.3, 2000.0]", "[0.2, 0.1, 1.0, 0.3, nan]", '"px4"'])
def test_a_bad_px4_yaw_rate_is_refused_saying_what_it_must_be(tmp_path, bad):
    f = tmp_path / "w.toml"
    f.write_text(f"[rate_loop]\nlag = [0.05, 0.05, 0.3]\npx4_yaw_rate = {bad}\n")
    with pytest.raises(ValueError, match=r"px4_yaw_rate must be \[MC_YAWRATE_P"):
        load_real_world(f)


def test_px4s_yaw_rate_loop_is_refused_for_the_ardupilot_personality():
    from sim.emulator.config import EmulatorConfig
    from sim.emulator.emulator import Emulator

    with pytest.raises(ValueError, match="px4_yaw_rate, PX4's rate controller: give it to the PX4 personality"):
        Emulator(EmulatorConfig(autopilot="ardupilot", gcs=None,
                                real_world=str(config_dir() / "realworld" / "px4_sih.toml")))
