"""The verdicts of offboard check's lines from given figures (the e2e tests read them from the emulator)."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import pytest

from offboard.check.probe import Spread
from offboard.check.rules import (
    accuracy_line,
    autopilot_line,
    latency_line,
    loss_line,
    param_lines,
    rate_loop_gains_line,
    rate_loop_line,
    spread_line,
)
from offboard.config.fly import add_config_arguments, build_config
from offboard.config.paths import config_dir
from offboard.identification.identify import write_vehicle_rate_loop
from offboard.vehicle.personality import ARDUPILOT, PX4, Heartbeat


def _cfg(*args: str):
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    return build_config(p.parse_args(list(args)))


def _by_name(lines):
    return {x.name: x for x in lines}


def test_px4_parameters():
    cfg = _cfg()
    ok = _by_name(param_lines(PX4, {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 5, "COM_RC_IN_MODE": 0,
                                    "MPC_THR_HOVER": 0.49}, cfg))
    assert {x.verdict for x in ok.values()} == {"ok"}
    bad = _by_name(param_lines(PX4, {"COM_OF_LOSS_T": 2.0, "COM_OBL_RC_ACT": 6, "COM_RC_IN_MODE": 4,
                                     "MPC_THR_HOVER": None}, cfg))
    assert bad["param COM_OF_LOSS_T"].verdict == "FAIL" and "COM_OF_LOSS_T 1" in bad["param COM_OF_LOSS_T"].fix
    assert bad["param COM_OBL_RC_ACT"].verdict == "FAIL" and "Terminate" in bad["param COM_OBL_RC_ACT"].text
    assert bad["param COM_RC_IN_MODE"].verdict == "warn"
    assert bad["param MPC_THR_HOVER"].verdict == "warn" and "could not be read" in bad["param MPC_THR_HOVER"].text
    rtl = _by_name(param_lines(PX4, {"COM_OBL_RC_ACT": 3}, cfg))["param COM_OBL_RC_ACT"]
    assert rtl.verdict == "warn" and "flies away" in rtl.text
    # the vehicle file's thrust model hovers at 9.81 / 20 = 0.4905: 0.6 is 22 % apart
    far = _by_name(param_lines(PX4, {"MPC_THR_HOVER": 0.6}, cfg))["param MPC_THR_HOVER"]
    assert far.verdict == "warn" and far.data["vehicle_file_hover"] == pytest.approx(0.4905)


def test_ardupilot_parameters():
    lines = _by_name(param_lines(ARDUPILOT, {"GUID_OPTIONS": 0, "GUID_TIMEOUT": 3.0, "FS_GCS_ENABLE": 1,
                                             "MOT_THST_HOVER": 0.5}, _cfg()))
    assert lines["param GUID_OPTIONS"].verdict == "FAIL" and "GUID_OPTIONS 8" in lines["param GUID_OPTIONS"].fix
    assert lines["param GUID_TIMEOUT"].verdict == "warn"
    assert lines["param FS_GCS_ENABLE"].verdict == "warn" and "RTL" in lines["param FS_GCS_ENABLE"].text
    assert lines["param MOT_THST_HOVER"].verdict == "ok"
    opt = _by_name(param_lines(ARDUPILOT, {"GUID_OPTIONS": 4}, _cfg("--set-guid-options")))["param GUID_OPTIONS"]
    assert opt.verdict == "warn" and "GUID_OPTIONS 12" in opt.fix  # bit 2 kept, bit 3 added
    assert _by_name(param_lines(ARDUPILOT, {"GUID_OPTIONS": 8}, _cfg()))["param GUID_OPTIONS"].verdict == "ok"


def test_the_output_path_against_the_firmware():
    hb = Heartbeat(1, 1, 12, 2, 0, 0, 3)
    px4_115 = (1 << 24) | (15 << 16)
    assert autopilot_line(PX4, hb, px4_115, _cfg()).verdict == "ok"
    line = autopilot_line(PX4, hb, px4_115, _cfg("--output", "actuator"))
    assert line.verdict == "FAIL" and line.fix == "use --output rates"
    assert autopilot_line(PX4, hb, (1 << 24) | (13 << 16), _cfg("--output", "actuator")).verdict == "ok"
    assert autopilot_line(PX4, hb, 0, _cfg()).verdict == "warn"  # 0.0.0: a build without tags
    assert autopilot_line(ARDUPILOT, hb, 4 << 24, _cfg("--output", "actuator")).verdict == "FAIL"


def test_loss_is_judged_by_the_expected_time_to_a_staleness_failsafe():
    assert loss_line(1000, 0, 0, 250.0).verdict == "ok"
    # 5 % loss at 250 Hz: three in a row every 1 / (250 * 0.05^3) = 32 s
    five = loss_line(950, 50, 0, 250.0)
    assert five.verdict == "FAIL" and five.data["expected_s_to_failsafe"] == pytest.approx(32.0)
    # 2 %: every 500 s -> FAIL; 1 %: every 4000 s -> ok; 1.5 %: 1185 s -> warn
    assert loss_line(980, 20, 0, 250.0).verdict == "FAIL"
    assert loss_line(990, 10, 0, 250.0).verdict == "ok"
    assert loss_line(985, 15, 0, 250.0).verdict == "warn"
    assert loss_line(1000, 0, 50, 250.0).verdict == "FAIL"  # corrupted frames are lost frames too
    assert loss_line(0, 0, 0, 250.0).verdict == "warn"


def test_latency_against_the_loop_period_and_the_staleness_limit():
    assert latency_line([0.002, 0.003], 250.0, 0.05).verdict == "ok"
    assert latency_line([0.012, 0.013], 250.0, 0.05).verdict == "warn"  # over two 4 ms periods
    assert latency_line([0.2, 0.25], 250.0, 0.05).verdict == "FAIL"
    assert latency_line([], 250.0, 0.05).verdict == "warn"
    fast = latency_line([0.2, 0.25], 250.0, 0.05, clock_rate=8.0)
    assert fast.verdict == "warn" and "not judged" in fast.text


def test_the_estimates_spread():
    quiet = Spread(150, 750, (0.01, 0.02, 0.01), (0.002, 0.002, 0.003), (0.01, 0.01, 0.01))
    assert spread_line(quiet, True, False, 0.5).verdict == "ok"
    assert spread_line(quiet, False, True, 0.5).verdict == "warn"  # flying: the spread includes motion
    wander = Spread(150, 750, (0.3, 0.02, 0.01), (0.002, 0.002, 0.003), (0.01, 0.01, 0.01))
    assert spread_line(wander, True, False, 0.5).verdict == "warn"
    assert spread_line(wander, True, False, 0.25).verdict == "FAIL"
    shaky = Spread(150, 750, (0.01, 0.02, 0.01), (0.06, 0.002, 0.003), (0.01, 0.01, 0.01))
    assert spread_line(shaky, True, False, 0.5).verdict == "FAIL"
    assert spread_line(Spread(1, 0, None, None, None), True, False, 0.5).verdict == "FAIL"
    nan = spread_line(Spread(150, 750, (0.01, 0.02, 0.01), (0.002, 0.002, 0.003), (0.01, 0.01, 0.01), 3), True,
                      False, 0.5)
    assert nan.verdict == "FAIL" and "3 attitude/position samples refused" in nan.text


def test_the_autopilots_accuracy_report():
    px4 = {"message": "ESTIMATOR_STATUS", "flags": 895, "vel_ratio": 0.1, "pos_horiz_ratio": 0.1,
           "pos_vert_ratio": 0.1, "pos_horiz_accuracy_m": 0.3, "pos_vert_accuracy_m": 0.3}
    assert accuracy_line(px4, PX4).verdict == "ok"
    assert accuracy_line({**px4, "pos_horiz_ratio": 0.7}, PX4).verdict == "warn"
    assert accuracy_line({**px4, "vel_ratio": 1.2}, PX4).verdict == "FAIL"
    no_pos = accuracy_line({**px4, "flags": 895 & ~8}, PX4)
    assert no_pos.verdict == "FAIL" and "no relative horizontal position" in no_pos.text
    ekf = {"message": "EKF_STATUS_REPORT", "flags": 0x33F, "velocity_variance": 0.1, "pos_horiz_variance": 0.2,
           "pos_vert_variance": 0.3, "compass_variance": 0.1}
    assert accuracy_line(ekf, ARDUPILOT).verdict == "ok"
    assert accuracy_line({**ekf, "velocity_variance": 0.9, "compass_variance": 0.85}, ARDUPILOT).verdict == "FAIL"
    assert accuracy_line(None, ARDUPILOT).verdict == "warn"
    nan = accuracy_line({**px4, "vel_ratio": float("nan")}, PX4)
    assert nan.verdict == "warn" and "vel_ratio not finite" in nan.text


def test_rate_loop_figures_marked_by_offboard_identify(tmp_path):
    shipped = config_dir() / "vehicles" / "quad_x.toml"
    assert rate_loop_line(str(shipped), "px4").verdict == "warn"
    vehicle = tmp_path / "v.toml"
    shutil.copy(shipped, vehicle)
    text = "".join(x for x in vehicle.read_text().splitlines(keepends=True)
                   if not x.startswith("time_constants_ardupilot"))
    vehicle.write_text(text)
    assert rate_loop_line(str(vehicle), "ardupilot").verdict == "warn"  # no entry: the defaults
    write_vehicle_rate_loop(vehicle, "ardupilot", {"roll": 0.03, "pitch": 0.03, "yaw": 0.15})
    line = rate_loop_line(str(vehicle), "ardupilot")
    assert line.verdict == "ok", line.render()
    assert rate_loop_line(str(vehicle), "px4").verdict == "warn"  # identified for ArduPilot only
    assert rate_loop_line(str(Path(tmp_path / "missing.toml")), "px4").verdict == "warn"


def test_rate_loop_gains_measured_or_said_to_be_measured():
    from offboard.config.airframe import load_airframe

    shipped = config_dir() / "vehicles" / "quad_x.toml"
    af = load_airframe(shipped)
    line = rate_loop_gains_line(af, str(shipped), "px4")
    assert line.verdict == "ok" and "[0.936, 0.941, 0.933]" in line.text
    ideal = config_dir() / "vehicles" / "quad_x_ideal.toml"
    line = rate_loop_gains_line(load_airframe(ideal), str(ideal), "ardupilot")  # none measured for ArduPilot
    assert line.verdict == "warn" and "--write-rate-gains" in line.fix and line.data["gains"] == [1.0, 1.0, 1.0]
