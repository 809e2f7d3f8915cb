"""The rate-loop gains of a verification (offboard/verification/calibration.py): what is measured, what is written."""

from __future__ import annotations

import math
import os
import shutil
import tomllib
from pathlib import Path

import pytest

from offboard.config.airframe import load_airframe
from offboard.verification.calibration import RateGains, rate_gains, write_rate_gains

ROOT = Path(__file__).resolve().parents[2]


def _loop(*gains):
    return {a: {"actuation_gain": g} for a, g in zip(("roll", "pitch", "yaw"), gains, strict=True)} | \
        {"thrust": {"period_s": 0.004}}


def test_the_loops_own_gain_is_the_file_gain_times_the_measured_one():
    g = rate_gains(_loop(0.817, 0.788, 0.982), (1.0, 1.0, 1.0), "px4")
    assert g.problem is None and g.calibrated == (0.817, 0.788, 0.982) and g.key == "gains_px4"
    # flown with a calibration already in the file: what is left is measured against it
    again = rate_gains(_loop(1.02, 0.99, 1.0), (0.817, 0.788, 0.982), "px4")
    assert again.calibrated == (round(0.817 * 1.02, 3), round(0.788 * 0.99, 3), 0.982)
    line = again.line()
    assert "gains_px4 = [0.833, 0.780, 0.982]" in line and "1.020 / 0.990 / 1.000" in line
    assert again.as_dict()["calibrated"] == list(again.calibrated)


def test_an_axis_not_measured_or_a_gain_out_of_range_is_not_calibrated():
    g = rate_gains({"roll": {"actuation_gain": 0.9}, "pitch": {"actuation_gain": None}}, (1.0, 1.0, 1.0))
    assert g.problem is not None and "pitch, yaw" in g.problem and math.isnan(g.calibrated[1])
    assert "not calibrated" in g.line() and g.key == "gains_<autopilot>"
    far = rate_gains(_loop(0.3, 1.0, 1.0), (1.0, 1.0, 1.0), "ardupilot")
    assert far.problem is not None and "outside [0.5, 2]" in far.problem
    for unknown in (None, "auto"):  # a record verified from its CSV without --autopilot
        g = rate_gains(_loop(0.9, 0.9, 0.9), (1.0, 1.0, 1.0), unknown)
        assert g.key == "gains_<autopilot>" and "autopilot is not known" in g.problem and "--autopilot" in g.line()
    with pytest.raises(ValueError, match="3 gains"):
        rate_gains(_loop(1.0, 1.0, 1.0), (1.0, 1.0))


def test_write_changes_only_the_gains_line_and_the_file_stays_a_vehicle_file(tmp_path):
    vehicle = tmp_path / "v.toml"
    shutil.copy(ROOT / "config/vehicles/quad_x_ideal.toml", vehicle)
    before = vehicle.read_text().splitlines()
    done = write_rate_gains(vehicle, rate_gains(_loop(1.01, 0.99, 1.003), (1.0, 1.0, 0.932), "px4"))
    assert done == (1.01, 0.99, round(0.932 * 1.003, 3))
    after = vehicle.read_text().splitlines()
    changed = [(a, b) for a, b in zip(before, after, strict=True) if a != b]
    assert len(changed) == 1 and changed[0][1].startswith("gains_px4 = [1.010, 0.990, 0.935]")
    assert load_airframe(vehicle).rate_gains("px4") == (1.01, 0.99, 0.935)
    # a file without the entry gets it, ArduPilot's beside PX4's
    write_rate_gains(vehicle, rate_gains(_loop(0.88, 0.876, 0.97), (1.0, 1.0, 1.0), "ardupilot"))
    written = "gains_ardupilot = [0.880, 0.876, 0.970]  # written by offboard verify --write-rate-gains"
    assert written in vehicle.read_text()
    data = tomllib.loads(vehicle.read_text())["rate_loop"]
    assert data["gains_ardupilot"] == [0.88, 0.876, 0.97] and data["gains_px4"] == [1.01, 0.99, 0.935]


@pytest.mark.parametrize("gains, needle", [
    (RateGains((0.9,) * 3, (1.0,) * 3, (0.9,) * 3, None, None), "autopilot is not known"),
    (RateGains((0.3,) * 3, (1.0,) * 3, (0.3,) * 3, "px4", "outside [0.5, 2]"), "outside"),
])
def test_gains_that_cannot_be_written_are_refused_and_the_file_is_untouched(tmp_path, gains, needle):
    vehicle = tmp_path / "v.toml"
    shutil.copy(ROOT / "config/vehicles/quad_x.toml", vehicle)
    text = vehicle.read_text()
    with pytest.raises(ValueError, match=needle):
        write_rate_gains(vehicle, gains)
    assert vehicle.read_text() == text


def test_a_write_that_fails_leaves_the_file_as_it_was_and_no_temporary_beside_it(tmp_path, monkeypatch):
    vehicle = tmp_path / "v.toml"
    shutil.copy(ROOT / "config/vehicles/quad_x_ideal.toml", vehicle)
    text = vehicle.read_text()

    def full_disk(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    with pytest.raises(OSError, match="No space left"):
        write_rate_gains(vehicle, rate_gains(_loop(1.01, 0.99, 1.003), (1.0, 1.0, 0.932), "px4"))
    assert vehicle.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.toml"]
