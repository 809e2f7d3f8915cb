"""Configuration: files + overrides, validation before any I/O, `offboard config show` round trip."""

from __future__ import annotations

import argparse
import tomllib

import pytest

from offboard import config as cfgmod
from offboard.cli import main as cli_main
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
    # the printed [desired] table is a valid desired-physics file
    f = tmp_path / "d.toml"
    f.write_text("[desired]\n" + "\n".join(f"{k} = {v!r}" for k, v in doc["desired"].items()))
    c = cfgmod.build_config(_ns("--desired", str(f)))
    assert c.desired.damping_rot[0][0] == 14.0


def test_config_show_refuses_invalid(capsys):
    assert cli_main(["config", "show", "--desired-mass", "0"]) == 2
    assert "invalid configuration" in capsys.readouterr().err
