"""Flight sweeps (offboard.sweep.flight): each case one lockstep flight of the app against the emulator at full
speed, the case's seed the emulator's; an invalid desired body is refused before anything flies."""

from __future__ import annotations

import csv
import io

import pytest

from offboard.config.paths import config_dir
from offboard.sweep.design import parse_axis
from offboard.sweep.engine import plan, run_sweep
from offboard.sweep.executor import Executor
from offboard.sweep.flight import FlightRunner, emulator_args

pytestmark = pytest.mark.e2e


def test_two_hovers_with_and_without_noise_and_an_invalid_body(tmp_path):
    runner = FlightRunner(config_dir() / "tasks" / "hover.toml", duration=1.0, timeout=120.0)
    # desired.damping_rot = 0.5 is below k_d N = 1 (eq. 36): refused before anything flies
    p = plan(runner, [parse_axis("emulator.noise=false,true"), parse_axis("desired.damping_rot=[8.0, 8.0, 4.0],0.5")],
             seed=3)
    assert len(p.cases) == 2 and len(p.invalid) == 2 and "eq. 36" in p.invalid[0][1]
    summary, _ = run_sweep(runner, p, tmp_path / "s", Executor("local"), stream=io.StringIO())
    assert (summary.ok, summary.failed, summary.invalid) == (2, 0, 2)
    with (tmp_path / "s" / "results.csv").open() as fh:
        quiet, _, noisy, _ = list(csv.DictReader(fh))
    for r in (quiet, noisy):
        assert r["exit_code"] == "0" and r["exit_reason"] == "duration 1 s reached" and r["seed"] == "3"
        assert int(r["lockstep_waits"]) > 500  # the flight ran in lockstep (from boot: no engagement to count)
        assert 0.0 < float(r["position_error_max_m"]) < 0.1  # m: a hover, not a crash
    assert float(noisy["position_error_rms_m"]) > float(quiet["position_error_rms_m"])  # the noise shows


def test_emulator_settings_are_checked_and_passed_as_flags():
    doc = {"emulator": {"noise": True, "wander": 0.5, "fault": "loss=0.1"}, "vehicle": {"file": "v.toml"}}
    args = emulator_args(doc, 7, None)
    assert args[:4] == ["--lockstep-at-boot", "--speedup", "max", "--seed"] and args[4] == "7"
    assert "--noise" in args and args[args.index("--wander") + 1] == "0.5"
    assert args[args.index("--fault") + 1] == "api:loss=0.1"
    assert args[args.index("--vehicle") + 1] == str(config_dir() / "v.toml")  # relative: to the shipped config
    assert FlightRunner(config_dir() / "tasks" / "hover.toml").base()["vehicle"]["file"] == "vehicles/quad_x.toml"
    with pytest.raises(ValueError, match=r"emulator\.autopilot must be"):
        emulator_args({"emulator": {"autopilot": "betaflight"}}, 0, None)
    with pytest.raises(ValueError, match=r"emulator\.wander must be a finite number"):
        emulator_args({"emulator": {"wander": -1.0}}, 0, None)
    with pytest.raises(ValueError, match="not an emulator setting"):
        emulator_args({"emulator": {"noize": True}}, 0, None)
