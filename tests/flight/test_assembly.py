"""offboard/flight/assembly.py: which steady-torque trim the rates output gets, per wrench source and vehicle."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from offboard.config.fly import add_config_arguments, build_config
from offboard.flight.assembly import CycleAssembly
from offboard.output.adapters import RatesOutput
from offboard.vehicle.personality import ARDUPILOT, PX4

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _at_root(monkeypatch):
    monkeypatch.chdir(ROOT)  # the default and named vehicle files are repository-relative


def _output(*argv: str) -> RatesOutput:
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    cfg = build_config(p.parse_args(["--output", "rates", *argv]))
    out = CycleAssembly(cfg).output(PX4)
    assert isinstance(out, RatesOutput)
    return out


@pytest.mark.parametrize(("argv", "gain", "free"), [
    ((), 2.0, True),  # no wrench source: the external torque taken as zero, the free-flight gain
    (("--wrench", "sensor"), 8.0, False),  # the sensor's torque, its own gain
    (("--torque-trim", "5"), 5.0, True),  # the option overrides either
])
def test_the_trim_follows_the_wrench_source(argv, gain, free):
    out = _output(*argv)
    assert out.trim is not None and out.trim.gain == gain and out.free_flight is free


@pytest.mark.parametrize("argv", [
    ("--wrench", "observer"),  # its estimate comes from the same balance: no trim on top of it
    ("--torque-trim", "0"),
    ("--vehicle", "config/vehicles/quad_x_ideal.toml"),  # the ideal loop is the model: nothing to trim
])
def test_no_trim(argv):
    assert _output(*argv).trim is None


@pytest.mark.parametrize(("vehicle", "pers", "gains"), [
    ("config/vehicles/quad_x_ideal.toml", PX4, (1.0, 1.0, 0.932)),  # the ideal yaw loop's, as verify measured it
    ("config/vehicles/quad_x.toml", PX4, (0.936, 0.941, 0.933)),
    ("config/vehicles/quad_x.toml", ARDUPILOT, (0.879, 0.876, 0.97)),
])
def test_the_conversion_asks_with_the_vehicle_files_rate_loop_gains_of_the_autopilot(vehicle, pers, gains):
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    out = CycleAssembly(build_config(p.parse_args(["--output", "rates", "--vehicle", vehicle]))).output(pers)
    assert isinstance(out, RatesOutput) and out.rate_model.gains == gains
