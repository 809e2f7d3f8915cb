"""Configuration: files + overrides, validation before any I/O, `offboard config show` round trip."""

from __future__ import annotations

import argparse
import tomllib

import pytest

from offboard.cli.main import main as cli_main
from offboard.config import fly as cfgmod
from offboard.physics.params import ParameterError


def _ns(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    cfgmod.add_config_arguments(p)
    return p.parse_args(list(argv))


def test_defaults_are_valid_and_hover():
    c = cfgmod.build_config(_ns())
    assert c.task.kind == "hover" and c.task.altitude == 2.0
    assert c.options.output == "rates" and not c.options.arm and c.link.url.startswith("udpin://")
    assert c.desired.stiffness[0][0] == 16.0


def test_overrides_win_over_files():
    c = cfgmod.build_config(_ns("--desired-mass", "1.5", "--desired-inertia", "0.3,0.3,0.3", "--stiffness", "10",
                                "--damping-rot", "4,4,3", "--damping-thrust", "7", "--task", "slide",
                                "--connect", "udpout://127.0.0.1:14580", "--altitude", "3"))
    d = c.desired
    assert d.mass == 1.5 and d.inertia[1][1] == 0.3 and d.stiffness[2][2] == 10.0 and d.damping_thrust == 7.0
    assert d.damping_rot[2][2] == 3.0
    assert c.task.kind == "slide" and c.task.slide.ceiling_height == 1.5 and c.task.altitude == 3.0
    assert c.link.url == "udpout://127.0.0.1:14580"


def test_backend_flag():
    assert cfgmod.build_config(_ns()).options.backend == "mavlink"
    assert cfgmod.build_config(_ns("--backend", "mavsdk")).options.backend == "mavsdk"
    with pytest.raises(ParameterError, match="backend must be one of mavlink, mavsdk"):
        cfgmod.FlyOptions(backend="ros")


def test_sensor_rate_and_motor_lead():
    o = cfgmod.build_config(_ns()).options
    assert o.sensor_hz is None and o.motor_lead is None
    o = cfgmod.build_config(_ns("--output", "actuator", "--rate", "1000", "--sensor-rate", "1000",
                                "--motor-lead", "200")).options
    assert (o.sensor_hz, o.motor_lead, o.rate_hz) == (1000.0, 200.0, 1000.0)
    with pytest.raises(ParameterError, match=r"sensor_hz must be in \[1, min\(1000, rate_hz = 250.0\)\] Hz"):
        cfgmod.build_config(_ns("--sensor-rate", "500"))  # faster than the loop that reads it
    with pytest.raises(ParameterError, match="--motor-lead needs --output actuator"):
        cfgmod.build_config(_ns("--motor-lead", "200"))
    with pytest.raises(ParameterError, match=r"motor_lead must be in \[1, 2000\] rad/s, got nan"):
        cfgmod.build_config(_ns("--output", "actuator", "--motor-lead", "nan"))


def test_nine_value_inertia():
    c = cfgmod.build_config(_ns("--desired-inertia", "1,0.1,0,0.1,1,0,0,0,1"))
    assert c.desired.inertia[0][1] == 0.1


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--desired-mass", "-1"), "desired mass"),
        (("--desired-inertia", "1,2"), "--desired-inertia takes 1, 3"),
        (("--desired-inertia", "1,x,3"), "numbers"),
        (("--stiffness", "1,-1,1"), "positive definite"),
        (("--desired-inertia", "9,9,9"), "K_R_bar - k_d N must be positive definite"),
        (("--connect", "udp://:14540"), "link url"),
        (("--altitude", "0.1"), "altitude"),
        (("--rate", "5"), "rate_hz"),
        (("--vehicle", "/nonexistent.toml"), "does not exist"),
        (("--target", "1,2"), "--target"),
    ],
)
def test_invalid_configuration_is_refused_with_a_message(argv, message):
    with pytest.raises(ParameterError, match=message):
        cfgmod.build_config(_ns(*argv))


def test_unknown_key_in_task_file(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text('[task]\nkind = "slide"\n[slide]\nceiling_hieght = 2.0\n')
    with pytest.raises(ParameterError, match=r"unknown key.*ceiling_hieght"):
        cfgmod.build_config(_ns("--task-file", str(f)))


def test_slide_speed_bound_in_task_file(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text('[task]\nkind = "slide"\n[slide]\nslide_speed = 0.9\n')
    with pytest.raises(ParameterError, match="slide_speed"):
        cfgmod.build_config(_ns("--task-file", str(f)))


def test_config_show_prints_effective_toml_that_reads_back(capsys, tmp_path):
    assert cli_main(["config", "show", "--desired-inertia", "3,3,3", "--damping-rot", "14,14,7"]) == 0
    doc = tomllib.loads(capsys.readouterr().out)
    assert doc["desired"]["inertia"] == [3.0, 3.0, 3.0]
    assert doc["task"]["kind"] == "hover" and doc["options"]["output"] == "rates"
    # the vehicle file's rate loop as the conversion uses it: lag, dead time and gain per autopilot
    assert doc["vehicle"]["rate_dead_times_px4"] == [0.03, 0.03, 0.05]
    assert doc["vehicle"]["rate_gains_ardupilot"] == [0.879, 0.876, 0.97]
    # the printed [desired] table is a valid desired-physics file
    f = tmp_path / "d.toml"
    f.write_text("[desired]\n" + "\n".join(f"{k} = {v!r}" for k, v in doc["desired"].items()))
    c = cfgmod.build_config(_ns("--desired", str(f)))
    assert c.desired.damping_rot[0][0] == 14.0


def test_config_show_refuses_invalid(capsys):
    assert cli_main(["config", "show", "--desired-mass", "0"]) == 2
    assert "invalid configuration" in capsys.readouterr().err


# ------------------------------------------------------------------ --wrench observer and its flags
def test_observer_defaults():
    o = cfgmod.build_config(_ns()).options
    assert o.wrench == "none"
    assert o.observer_bandwidth == 10.0 and o.observer_bandwidth_torque == 50.0 and o.observer_calibration == 1.0
    o = cfgmod.build_config(_ns("--wrench", "observer")).options
    assert o.wrench == "observer"
    assert o.observer_bandwidth == 10.0 and o.observer_bandwidth_torque == 50.0  # docs/observer.md: impact


def test_observer_flags_are_taken():
    o = cfgmod.build_config(_ns("--wrench", "observer", "--observer-bandwidth", "20", "--observer-bandwidth-torque",
                                "50", "--observer-calibration", "2.5")).options
    assert (o.observer_bandwidth, o.observer_bandwidth_torque, o.observer_calibration) == (20.0, 50.0, 2.5)


@pytest.mark.parametrize("value", ["0.5", "100"])
def test_observer_bandwidth_bounds_are_inclusive(value):
    o = cfgmod.build_config(_ns("--wrench", "observer", "--observer-bandwidth", value,
                                "--observer-bandwidth-torque", value)).options
    assert o.observer_bandwidth == float(value) == o.observer_bandwidth_torque


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--observer-bandwidth", "0.4"), r"observer_bandwidth must be in \[0.5, 100\] rad/s, got 0.4"),
        (("--observer-bandwidth", "101"), r"observer_bandwidth must be in \[0.5, 100\] rad/s, got 101"),
        (("--observer-bandwidth", "nan"), r"observer_bandwidth must be in \[0.5, 100\] rad/s, got nan"),
        (("--observer-bandwidth", "-10"), r"observer_bandwidth must be in \[0.5, 100\] rad/s"),
        (("--observer-bandwidth-torque", "0"), r"observer_bandwidth_torque must be in \[0.5, 100\] rad/s, got 0"),
        (("--observer-bandwidth-torque", "inf"), r"observer_bandwidth_torque must be in \[0.5, 100\] rad/s, got inf"),
        (("--observer-bandwidth-torque", "250"), r"observer_bandwidth_torque must be in \[0.5, 100\] rad/s"),
        (("--observer-calibration", "0.1"), r"observer_calibration must be in \[0.2, 10\] s, got 0.1"),
        (("--observer-calibration", "11"), r"observer_calibration must be in \[0.2, 10\] s, got 11"),
        (("--observer-calibration", "nan"), r"observer_calibration must be in \[0.2, 10\] s, got nan"),
    ],
)
def test_observer_flags_out_of_bounds_are_refused_with_the_range(argv, message):
    with pytest.raises(ParameterError, match=message):
        cfgmod.build_config(_ns("--wrench", "observer", *argv))


@pytest.mark.parametrize("wrench", ["none", "sensor"])
def test_observer_flags_without_the_observer_are_refused(wrench):
    with pytest.raises(ParameterError, match=rf"--observer-bandwidth set the wrench observer, which runs only with "
                                             rf"--wrench observer \(got --wrench {wrench}\): drop it"):
        cfgmod.build_config(_ns("--wrench", wrench, "--observer-bandwidth", "20"))
    with pytest.raises(ParameterError, match=r"--observer-bandwidth-torque, --observer-calibration .* drop them"):
        cfgmod.build_config(_ns("--wrench", wrench, "--observer-bandwidth-torque", "50",
                                "--observer-calibration", "2"))


def test_observer_options_refused_at_construction_too():
    with pytest.raises(ParameterError, match="observer_bandwidth must be in"):
        cfgmod.FlyOptions(wrench="observer", observer_bandwidth="10")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="wrench must be one of none, sensor, observer, got 'estimate'"):
        cfgmod.FlyOptions(wrench="estimate")


def test_observer_flag_values_that_are_not_numbers_stop_the_parser(capsys):
    with pytest.raises(SystemExit) as exc:
        _ns("--observer-bandwidth", "fast")
    assert exc.value.code == 2
    assert "--observer-bandwidth: invalid float value: 'fast'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _ns("--wrench", "estimate")
    assert "invalid choice: 'estimate'" in capsys.readouterr().err


def test_config_show_prints_the_observer_options(capsys):
    assert cli_main(["config", "show", "--wrench", "observer", "--observer-bandwidth", "20",
                     "--observer-bandwidth-torque", "50", "--observer-calibration", "2"]) == 0
    o = tomllib.loads(capsys.readouterr().out)["options"]
    assert o["wrench"] == "observer"
    assert (o["observer_bandwidth"], o["observer_bandwidth_torque"], o["observer_calibration"]) == (20.0, 50.0, 2.0)
    assert cli_main(["config", "show", "--wrench", "observer", "--observer-bandwidth", "200"]) == 2
    assert "observer_bandwidth must be in [0.5, 100] rad/s, got 200" in capsys.readouterr().err


def test_slide_torque_table_applies_on_the_paths_into_px4s_allocator_only():
    """config/tasks/slide.toml's [slide_torque]: its keys over [slide] on --output torque and motors, not rates."""
    rates = cfgmod.build_config(_ns("--task", "slide")).task
    for out in ("torque", "motors"):
        direct = cfgmod.build_config(_ns("--task", "slide", "--output", out)).task
        assert direct.slide.approach_speed == 0.07 and direct.slide.contact_damping == 10.0, out
        assert direct.slide.contact_thrust_filter == 0.5, out
        assert direct.slide.push_thrust == rates.slide.push_thrust  # the keys it does not name stay [slide]'s
    assert rates.slide.approach_speed == 0.15 and rates.slide.contact_damping == 0.0
    assert rates.slide.contact_thrust_filter == 0.0


def test_slide_torque_table_with_an_unknown_key_is_refused_naming_it(tmp_path):
    f = tmp_path / "slide.toml"
    f.write_text('[task]\nkind = "slide"\n[slide_torque]\napproach_sped = 0.1\n')
    with pytest.raises(ParameterError, match=r"\[slide_torque\]: unknown key\(s\) approach_sped"):
        cfgmod.build_config(_ns("--task", "slide", "--task-file", str(f)))
