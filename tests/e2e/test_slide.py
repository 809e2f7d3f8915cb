"""Acceptance: --task slide --wrench sensor against the emulator's ceiling world; without the ceiling it aborts."""

from __future__ import annotations

import math

import pytest

from offboard.tasks.slide import tip_position
from tests.e2e.harness import IDEAL, IDEAL_VEHICLE, PX4_HOLD, Truth, app_for, start_vehicle

pytestmark = pytest.mark.e2e


async def _slide(tmp_path, world):
    emu_args = ["--world", world] if world else []
    async with start_vehicle(*IDEAL, *emu_args) as emu:  # the paper's Sec. V contact task: the ideal world
        truth = await Truth.open(emu.truth_url)
        app = app_for(["--connect", emu.api_url, "--task", "slide", "--wrench", "sensor", "--arm", *IDEAL_VEHICLE,
                       "--desired", "config/desired/slide.toml"], tmp_path)
        code = await app.run()
        truth.close()
    return app, code, truth


async def test_slide_keeps_contact_within_speed_and_length(tmp_path):
    app, code, truth = await _slide(tmp_path, "tests/e2e/worlds/ceiling.toml")
    p = app.cfg.task.slide
    assert code == 0, app.stats.exit_reason
    assert app.stats.exit_reason == "task slide: complete"
    phases = dict((ph, t) for t, ph in reversed(app.stats.extra["phases"]))  # first time of each phase
    t_slide, t_release = phases["slide"], phases["release"]
    during = [s for s in truth.samples if t_slide <= s.t < t_release]
    assert during
    # in contact all along the slide and the stop (the true contact force on the tool is downwards, > 0.3 N)
    forces = [s.contact_force_body[2] for s in during]
    assert min(forces) > 0.3, f"contact lost: min force {min(forces):.2f} N"
    # bounded: speed within the task's bound, the length as asked
    vmax = max(s.velocity[0] for s in during)
    slid = during[-1].position[0] - during[0].position[0]
    print(f"slide: max speed {vmax:.3f} m/s (ref {p.slide_speed}), length {slid:.3f} m (asked {p.slide_length}), "
          f"contact force {min(forces):.2f}..{max(forces):.2f} N")
    assert vmax <= p.max_slide_speed
    assert vmax <= 1.5 * p.slide_speed
    assert 0.8 * p.slide_length <= slid <= 1.3 * p.slide_length
    # the tip never went more than 1 cm into the ceiling (k_wall = 2000 N/m)
    d = p.tool_offset
    home_z = app.task.home_z
    pen = max(-(tip_position(s.position, truth.euler(s), d)[2] - (home_z - p.ceiling_height)) for s in during)
    assert pen < 0.01
    assert truth.samples[-1].custom_mode == PX4_HOLD


async def test_slide_without_ceiling_aborts_to_hold(tmp_path):
    app, code, truth = await _slide(tmp_path, None)
    p = app.cfg.task.slide
    assert code == 0
    assert app.stats.exit_reason.startswith("task slide: abort: no contact within")
    # it never climbed much past the expected ceiling, and the autopilot holds at the end
    home_z = app.task.home_z
    top_tip = min(tip_position(s.position, truth.euler(s), p.tool_offset)[2] for s in truth.samples)
    assert top_tip > home_z - p.ceiling_height - p.abort_distance - 0.1
    assert truth.samples[-1].custom_mode == PX4_HOLD
    assert not math.isnan(truth.samples[-1].position[2])
