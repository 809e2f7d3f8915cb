"""Acceptance against the real emulator on loopback: take off and hover (rates and actuator outputs)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tests.e2e.harness import PX4_HOLD, Truth, app_for, start_vehicle

pytestmark = pytest.mark.e2e


async def _hover(tmp_path, emu_args, app_args, duration=20.0):
    async with start_vehicle(*emu_args) as emu:
        truth = await Truth.open(emu.truth_url)
        app = app_for(["--connect", emu.api_url, "--truth", emu.truth_url, "--task", "hover", "--arm",
                       "--duration", str(duration),
                       "--summary-json", str(tmp_path / "s.json"), *app_args], tmp_path)
        code = await app.run()
        truth.close()
    return app, code, truth


def _hold_window(app, truth, duration):
    reached = app.task.reach.reached_at
    assert reached is not None, "the hover point was never reached"
    window = [s for s in truth.samples if reached <= s.t <= reached + duration]
    assert window, "no truth samples in the hold window"
    assert window[-1].t - window[0].t > 0.9 * duration
    return window


@pytest.mark.parametrize(("output", "emu_args", "bound"), [
    ("rates", (), 1.0),
    ("actuator", ("--px4-version", "1.13"), 1.0),
])
async def test_hover_takes_off_and_holds(tmp_path, output, emu_args, bound):
    """On the realistic PX4-like estimate (docs/realworld.md): within 1 m of the target against the estimate the
    controller flies on (the acceptance of issue 12), within 1.5 m against the truth (the estimate wanders 0.5–1 m)."""
    app, code, truth = await _hover(tmp_path, emu_args, ["--output", output])
    assert code == 0, app.stats.exit_reason
    assert app.stats.exit_reason.startswith("duration")
    target = app.task.target
    assert target[2] == pytest.approx(app.task.home_z - 2.0, abs=1e-9)  # took off to --altitude 2 above home
    assert abs(app.task.home_z) < 0.05
    assert app.task.took_off
    window = _hold_window(app, truth, 20.0)
    err = max(math.dist(s.position, target) for s in window)  # the truth
    yaw_err = max(abs(math.remainder(truth.euler(s)[2] - app.task.yaw, 2 * math.pi)) for s in window)
    print(f"{output}: max position error {err:.4f} m, max yaw error {math.degrees(yaw_err):.3f} deg")
    assert err < 1.5 * bound
    assert math.degrees(yaw_err) < 2.0
    s = app.stats.summary()
    assert s["position_error_max_m"] < bound
    assert s["truth_error_max_m"] is not None and s["truth_error_max_m"] < 1.5 * bound  # --truth: the emulator's
    q = s["estimate_quality"]  # the estimate seen, and PX4's own accuracy report (ESTIMATOR_STATUS)
    assert q is not None and max(q["position_std_m"]) > 0.01 and q["truth_distance_max_m"] > 0.05
    assert q["autopilot_accuracy"]["pos_horiz_accuracy_m"] == pytest.approx(0.29, abs=1e-6)
    assert s["missed_cycles"] <= 0.01 * s["cycles"]
    # the vehicle was handed back to Hold at the end
    assert truth.samples[-1].custom_mode == PX4_HOLD
    assert (tmp_path / "s.json").exists()
    _check_logs(app, output)


def _check_logs(app, output):
    """The .tlog is readable by pymavlink and holds both directions; the CSV has one row per setpoint."""
    from pymavlink import mavutil

    from offboard.vehicle.mavlink_backend import NOOP_TYPE_MASK

    mlog = mavutil.mavlink_connection(str(app.backend.tlog.path))
    counts: dict[str, int] = {}
    while (m := mlog.recv_match()) is not None:
        kind = "noop" if m.get_type() == "SET_ATTITUDE_TARGET" and m.type_mask == NOOP_TYPE_MASK else m.get_type()
        counts[kind] = counts.get(kind, 0) + 1
    assert counts.get("noop", 0) == app.backend.noop_setpoints  # --lockstep (harness): the answers with no setpoint
    sp = "SET_ACTUATOR_CONTROL_TARGET" if output == "actuator" else "SET_ATTITUDE_TARGET"
    assert counts.get(sp, 0) == app.stats.sent
    assert counts.get("ATTITUDE", 0) >= app.stats.cycles
    assert counts.get("HEARTBEAT", 0) > 2 and counts.get("COMMAND_LONG", 0) > 3
    import csv

    with Path(app.stats.extra["csv"]).open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == app.stats.sent - app.stats.neutral  # the neutral pre-arm stream has no controller step
    assert all(math.isfinite(float(r["rho"])) for r in rows)


async def test_actuator_output_is_refused_on_px4_1_15(tmp_path):
    app, code, truth = await _hover(tmp_path, (), ["--output", "actuator"])
    assert code == 2
    assert "silently drops SET_ACTUATOR_CONTROL_TARGET" in app.stats.exit_reason
    assert not any(s.armed for s in truth.samples)


async def test_unknown_firmware_version_is_judged_from_the_vehicles_answer(tmp_path):
    """PX4 built from a tree without git tags reports 0.0.0 (``--px4-version main``): unknown, not ≤ 1.13. The app
    tries ``--output actuator``, PX4 ≥ 1.14 refuses OFFBOARD, and the refusal says why and what to use."""
    app, code, truth = await _hover(tmp_path, ("--px4-version", "main"), ["--output", "actuator"])
    assert code == 2, app.stats.exit_reason
    assert any("reports firmware 0.0.0" in m and "version is unknown" in m for m in app.stats.messages)
    assert "did not take the SET_ACTUATOR_CONTROL_TARGET stream as an offboard signal" in app.stats.exit_reason
    assert "use --output rates" in app.stats.exit_reason
    assert not any(s.armed for s in truth.samples)


async def test_a_hover_point_not_reached_times_out_with_exit_3_and_the_reason(tmp_path):
    task = tmp_path / "tight.toml"
    task.write_text('[task]\nkind = "hover"\naltitude = 2.0\n\n[reach]\ntolerance = 0.001\nspeed = 0.001\n'
                    'timeout = 4.0\n')
    app, code, truth = await _hover(tmp_path, (), ["--task-file", str(task)], duration=5.0)
    assert code == 3, app.stats.exit_reason
    reason = app.stats.exit_reason
    assert reason.startswith("task hover: timeout: the hover point") and "was not reached within 4 s" in reason
    assert "filtered distance" in reason and "(limit 0.001 m" in reason
    assert truth.samples[-1].custom_mode == PX4_HOLD and truth.samples[-1].armed  # handed back, still flying
