"""Shared test configuration: hypothesis profiles (CI has no deadline: the machines are shared and noisy) and
the longest tests first."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile("dev", deadline=None, max_examples=200)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))


# Wall seconds of the longest tests (2 pytest workers, quiet 2-core machine, 2026-12-18). They run first, longest
# first: xdist's worksteal hands each worker a contiguous share and steals from its end, so a long flight collected
# late ran alone at the end of the run (the 45 s impulse flights ended an -n 3 run after 99 s). Only the order
# depends on these figures; tests/test_conftest.py checks that every name is still a test of the suite.
LONG_TESTS: dict[str, float] = {
    "tests/e2e/test_impulse.py::test_roll_impulse_follows_desired_inertia": 45,
    "tests/e2e/test_identify.py::test_identify_both_personalities_then_fly_steps_with_the_written_file": 34,
    "tests/e2e/test_impulse.py::test_roll_impulse_follows_the_lag_inclusive_prediction": 20,
    "tests/e2e/test_steps.py::test_attitude_steps_follow_desired_body": 19,
    "tests/test_demo.py::test_demo_flies_hover_then_slide_signed_and_plots": 17,
    "tests/e2e/test_mavsdk.py::test_hover_from_the_ground_within_bound[ardupilot-extra1]": 15,
    "tests/e2e/test_reconfigure.py::test_mavproxy_reads_and_sets_the_app_parameters": 14,
    "tests/e2e/test_observer.py::test_slide_with_observer_keeps_contact_like_the_sensor": 14,
    "tests/e2e/test_mavsdk.py::test_hover_from_the_ground_within_bound[px4-extra0]": 13,
    "tests/e2e/test_pause.py::test_a_paused_app_flies_on_and_a_silent_vehicle_fails_safe": 12,
    "tests/e2e/test_observer.py::test_rough_slide_with_observer_keeps_contact_like_the_sensor": 10,
    "tests/e2e/test_modes.py::test_land_task_lands_a_hovering_vehicle": 10,
    "tests/e2e/test_ardupilot.py::test_waits_for_ekf_origin_and_armability_of_a_real_boot": 10,
    "tests/records/test_plot.py::test_plot_cli_writes_a_png_beside_a_real_flight": 9,
    "tests/sweep/test_ray.py::test_a_sweep_on_a_local_ray_with_two_workers_equals_the_local_one": 8,
    "tests/sim/test_emulator_mavsdk.py::test_mavsdk_flies_px4": 8,
    "tests/sim/test_emulator_mavsdk.py::test_mavsdk_flies_ardupilot": 8,
    "tests/e2e/test_reconfigure.py::test_ground_station_reshapes_the_body_in_flight": 7,
    "tests/e2e/test_mavsdk.py::test_link_cut_fails_safe_to_hold": 7,
    "tests/e2e/test_mavsdk.py::test_cli_dispatches_to_mavsdk": 7,
    "tests/e2e/test_hover.py::test_hover_takes_off_and_holds[actuator-emu_args1-1.0]": 7,
    "tests/e2e/test_ardupilot.py::test_hover_guided_nogps_with_hover_thrust_parameter": 7,
    "tests/e2e/test_slide.py::test_slide_on_the_realistic_world_completes_with_the_pitch_held[ardupilot]": 6,
    "tests/e2e/test_slide.py::test_slide_keeps_contact_within_speed_and_length": 6,
    "tests/e2e/test_signing.py::test_signed_app_flies_a_signed_emulator_and_mavproxy_talks_to_both": 6,
    "tests/e2e/test_mavsdk.py::test_stall_of_mavsdks_callback_thread_fails_safe_to_hold": 6,
    "tests/e2e/test_mavsdk.py::test_gcs_mode_change_makes_it_yield": 6,
    "tests/e2e/test_mavsdk.py::test_disarm_in_flight_stops_it_at_once": 6,
    "tests/e2e/test_mavsdk.py::test_ctrl_c_leaves_to_hold": 6,
    "tests/e2e/test_hover.py::test_hover_takes_off_and_holds[rates-emu_args0-1.0]": 6,
    "tests/sim/test_batch.py::test_rough_ceiling_impulse_and_fall_equal_the_single_case_runner": 5,
    "tests/golden/test_golden.py::test_mavlink_stream_gives_the_recorded_setpoints"
    "[px4_113_impulse_actuator_lead_1khz]": 5,
    "tests/e2e/test_slide.py::test_slide_on_the_realistic_world_completes_with_the_pitch_held[px4]": 5,
    "tests/e2e/test_safety.py::test_link_cut_for_2_s_fails_safe_to_hold": 5,
    "tests/e2e/test_impulse.py::test_fast_motors_fall_in_the_lag_inclusive_band": 5,
    "tests/e2e/test_identity.py::test_another_vehicle_and_a_rogue_sensor_change_nothing": 5,
    "tests/cli/test_replay.py::test_replay_with_the_flights_own_body_gives_every_recorded_setpoint": 5,
}


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    """Longest tests first (:data:`LONG_TESTS`), the rest in collection order (a stable sort); every ``wall_time``
    mark says why the test cannot run in lockstep (tests/suite.py runs those beside the lockstep pool)."""
    for item in items:
        for mark in item.iter_markers("wall_time"):
            if len(mark.args) != 1 or not isinstance(mark.args[0], str) or not mark.args[0].strip():
                raise pytest.UsageError(f"{item.nodeid}: pytest.mark.wall_time needs one reason, e.g. "
                                        f'pytest.mark.wall_time("MAVProxy runs in wall time"), got {mark.args!r}')
    items.sort(key=lambda item: -LONG_TESTS.get(item.nodeid, 0.0))
