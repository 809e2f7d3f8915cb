"""Acceptance, ArduPilot personality: GUID_OPTIONS refusal with the exact PARAM_SET; hover in GUIDED_NOGPS with
the thrust model from MOT_THST_HOVER (8 % off the true hover) and no altitude offset; leave via BRAKE then LAND."""

from __future__ import annotations

import math

import pytest

from offboard.link.mavlink import ARDUCOPTER_MODES
from tests.e2e.harness import Truth, app_for, start_vehicle

pytestmark = pytest.mark.e2e
LOITER, BRAKE, LAND, GUIDED_NOGPS = (ARDUCOPTER_MODES[m] for m in ("LOITER", "BRAKE", "LAND", "GUIDED_NOGPS"))


async def _run(tmp_path, *args, emu_args=()):
    async with start_vehicle("--autopilot", "ardupilot", *emu_args) as emu:
        truth = await Truth.open(emu.truth_url)
        app = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", *args], tmp_path)
        code = await app.run()
        truth.close()
    return app, code, truth


async def test_guid_options_bit_3_clear_is_refused_with_the_parameter_to_set(tmp_path):
    app, code, truth = await _run(tmp_path, "--duration", "5")
    assert code == 2
    assert "GUID_OPTIONS = 0: bit 3 is clear" in app.stats.exit_reason
    assert "PARAM_SET GUID_OPTIONS 8" in app.stats.exit_reason
    assert app.stats.sent == 0
    assert not any(s.armed for s in truth.samples)


async def test_hover_guided_nogps_with_hover_thrust_parameter(tmp_path):
    app, code, truth = await _run(tmp_path, "--duration", "20", "--set-guid-options", "--thrust-source", "autopilot")
    assert code == 0, app.stats.exit_reason
    assert any("thrust model from MOT_THST_HOVER" in m for m in app.stats.messages)
    reached = app.task.reach.reached_at
    window = [s for s in truth.samples if reached <= s.t <= reached + 20.0]
    assert window[-1].t - window[0].t > 18.0
    target = app.task.target
    err = max(math.dist(s.position, target) for s in window)
    z_err = max(abs(s.position[2] - target[2]) for s in window[len(window) // 2:])
    yaw_err = max(abs(math.remainder(truth.euler(s)[2] - app.task.yaw, 2 * math.pi)) for s in window)
    print(f"ardupilot: max position error {err:.4f} m, late altitude error {z_err:.4f} m, "
          f"yaw {math.degrees(yaw_err):.3f} deg")
    # the realistic ArduPilot-like world (estimate within ~7 cm of the truth): the acceptance's 0.15 m, on the truth
    assert err < 0.15
    assert app.stats.summary()["position_error_max_m"] < 0.15  # and against the estimate
    assert z_err < 0.06  # the integral removed the offset an 8 % hover-thrust error would leave
    assert math.degrees(yaw_err) < 2.0
    # left through BRAKE then LAND, never LOITER
    modes = [s.custom_mode for s in truth.samples if s.t > reached]
    assert LOITER not in modes
    assert BRAKE in modes and modes[-1] == LAND
    assert modes.index(BRAKE) < modes.index(LAND)


async def test_waits_for_ekf_origin_and_armability_of_a_real_boot(tmp_path):
    """--real-boot: position from 18 s, armable from 22 s, mode changes ignored in the first second."""
    async with start_vehicle("--autopilot", "ardupilot", "--real-boot") as emu:
        truth = await Truth.open(emu.truth_url)
        # 1 s of hover once there: the subject is the boot's waits and the climb after them (the hover's own bounds
        # are test_hover_guided_nogps_with_hover_thrust_parameter's, 20 s)
        app = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "1",
                       "--set-guid-options"], tmp_path)
        code = await app.run()
        truth.close()
    assert code == 0, app.stats.exit_reason
    t_armed = next(s.t for s in truth.samples if s.armed)
    assert t_armed >= 22.0
    assert any(s.custom_mode == GUIDED_NOGPS and s.position[2] < -1.5 for s in truth.samples)


async def test_actuator_output_is_refused_on_ardupilot(tmp_path):
    app, code, truth = await _run(tmp_path, "--output", "actuator", "--set-guid-options")
    assert code == 2
    assert "ArduPilot has no torque/actuator setpoint over MAVLink" in app.stats.exit_reason
    assert app.stats.sent == 0 and not any(s.armed for s in truth.samples)


async def test_the_sitl_quad_plus_vehicle_file_flies(tmp_path):
    """config/vehicles/ardupilot_sitl_quad_plus.toml (ArduPilot's SITL `--model +`, 3 kg, plus layout, thrust curve
    from MOT_THST_HOVER and MOT_THST_EXPO) for both the emulator's plant and the app, on the realistic world."""
    vehicle = ("--vehicle", "config/vehicles/ardupilot_sitl_quad_plus.toml")
    app, code, truth = await _run(tmp_path, "--duration", "10", "--set-guid-options", "--thrust-source", "autopilot",
                                  *vehicle, emu_args=vehicle)
    assert code == 0, app.stats.exit_reason
    reached = app.task.reach.reached_at
    window = [s for s in truth.samples if reached <= s.t <= reached + 10.0]
    err = max(math.dist(s.position, app.task.target) for s in window)
    print(f"ardupilot SITL quad +: max position error {err:.4f} m (truth)")
    assert err < 0.15 and app.stats.summary()["position_error_max_m"] < 0.15
