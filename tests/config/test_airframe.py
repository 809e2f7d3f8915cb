"""Tests of the vehicle file loader (offboard/airframe.py)."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from offboard.config.airframe import Airframe, load_airframe
from offboard.physics.params import ParameterError

ROOT = Path(__file__).resolve().parents[2]
FILE = ROOT / "config" / "vehicles" / "quad_x.toml"
DATA = tomllib.loads(FILE.read_text())


def test_shipped_vehicle_file_loads():
    af = load_airframe(FILE)
    assert af.mass == 1.0 and af.rotor_spin == (1, 1, -1, -1)
    assert af.rate_time_constants("px4") == (0.045, 0.045, 0.35)
    assert af.rate_dead_times("px4") == (0.03, 0.03, 0.05)
    assert af.rate_rise_times("ardupilot") == pytest.approx((0.059, 0.059, 0.254))
    ideal = load_airframe(FILE.with_name("quad_x_ideal.toml"))
    assert ideal.rate_rise_times("px4") == (0.075, 0.075, 0.4) and ideal.rate_dead_times("ardupilot") == (0, 0, 0)
    assert af.vehicle_params().inertia[2][2] == 0.03
    assert af.torque_trim == 8.0 and ideal.torque_trim == 0.0  # real loops trimmed; the ideal loop is the model
    assert af.torque_trim_free_flight == 2.0 and ideal.torque_trim_free_flight == 0.0
    with pytest.raises(ParameterError, match="px4' or 'ardupilot"):
        af.rate_time_constants("inav")
    # the rate loop's gain as verify measured it on the realistic PX4-like world and on the ideal yaw loop
    assert af.rate_gains("px4") == (0.936, 0.941, 0.933) and af.rate_gains("ardupilot") == (0.879, 0.876, 0.97)
    assert ideal.rate_gains("ardupilot") == (1.0, 1.0, 1.0)
    assert ideal.rate_gains("px4") == (1.0, 1.0, 0.932)
    with pytest.raises(ParameterError, match="px4' or 'ardupilot"):
        af.rate_gains("inav")


@pytest.mark.parametrize(
    ("section", "key", "value", "needle"),
    [
        ("body", "mass", -1.0, "vehicle mass m"),
        ("rate_loop", "torque_trim", -1.0, "torque_trim must be in"),
        ("rate_loop", "torque_trim", float("nan"), "torque_trim must be in"),
        ("rate_loop", "torque_trim", "8", "torque_trim must be in"),
        ("rate_loop", "torque_trim_free_flight", 21.0, "torque_trim_free_flight must be in"),
        ("rate_loop", "torque_trim_free_flight", True, "torque_trim_free_flight must be in"),
        ("body", "inertia", [0.02, 0.02, -0.03], "vehicle inertia J must be positive definite"),
        ("body", "drag", [0.5, -0.1, 0.5], "body.drag must be >= 0"),
        ("rotors", "spin", [1, 1, 1, -1], "two of each"),
        ("rotors", "spin", [1.5, 1, -1, -1], "two of each"),
        ("rotors", "spin", ["x", 1, -1, -1], "two of each"),
        ("rotors", "positions", [[0, 0, 0]], "4 finite rows"),
        ("rotors", "max_thrust", 2.0, "cannot lift"),
        ("rotors", "thrust_model_factor", 1.5, "[0, 1]"),
        ("rotors", "time_constant", -0.01, "rotors.time_constant"),
        ("rate_loop", "time_constants_px4", [0.075, 0.0, 0.4], "time_constants_px4 must be > 0"),
        ("rate_loop", "gains_px4", [1.0, 0.4, 1.0], "gains_px4 must be in [0.5, 2]"),
        ("rate_loop", "gains_ardupilot", [1.0, 1.0, float("nan")], "gains_ardupilot must be finite"),
        ("rate_loop", "gains_ardupilot", [1.0, 1.0], "gains_ardupilot"),
    ],
)
def test_bad_values_refused_with_their_key(section, key, value, needle):
    data = copy.deepcopy(DATA)
    data[section][key] = value
    with pytest.raises(ParameterError) as exc:
        Airframe.from_dict(data, "test.toml")
    assert needle in str(exc.value)


def test_missing_key_and_bad_files(tmp_path):
    data = copy.deepcopy(DATA)
    del data["rotors"]["max_thrust"]
    with pytest.raises(ParameterError, match="missing key 'max_thrust'"):
        Airframe.from_dict(data, "test.toml")
    with pytest.raises(ParameterError, match="does not exist"):
        load_airframe(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[body\nmass = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_airframe(bad)
