"""Acceptance: --task slide --wrench sensor against the emulator's ceiling world (rates, and the torque path over
Zenoh); without the ceiling it aborts."""

from __future__ import annotations

import math

import pytest

from offboard.tasks.slide import SlideParams, tip_position
from tests.e2e.harness import PX4_HOLD, ZENOH_PX4, Truth, fly_slide, fly_subprocess, start_vehicle, zenoh_endpoint

pytestmark = pytest.mark.e2e


async def test_slide_keeps_contact_within_speed_and_length(tmp_path):
    app, code, truth = await fly_slide(tmp_path, "tests/e2e/worlds/ceiling.toml")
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
    app, code, truth = await fly_slide(tmp_path, None)
    p = app.cfg.task.slide
    assert code == 3  # not done: the task held at its own bound
    assert app.stats.exit_reason.startswith("task slide: abort: no contact within")
    # it never climbed much past the expected ceiling, and the autopilot holds at the end
    home_z = app.task.home_z
    top_tip = min(tip_position(s.position, truth.euler(s), p.tool_offset)[2] for s in truth.samples)
    assert top_tip > home_z - p.ceiling_height - p.abort_distance - 0.1
    assert truth.samples[-1].custom_mode == PX4_HOLD
    assert not math.isnan(truth.samples[-1].position[2])


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_slide_on_the_realistic_world_completes_with_the_pitch_held(tmp_path, autopilot):
    """Issue 12: with the rate loops' dead time and the estimate's noise. Before the held-body conversion
    (docs/dead-time.md) every realistic slide ran off in the push, pitched to +0.2..0.4 rad. Bounds from 10
    flights (bench/realworld.py seeds 1-5): the pitch in contact stayed within -0.10..+0.08 rad; the true x speed
    peaked at 0.30..0.58 m/s (the task judges the low-passed estimate against 0.5 m/s); PX4's estimate wanders
    0.35 m, so the true slid length is the estimate's +- that."""
    app, code, truth = await fly_slide(tmp_path, "tests/e2e/worlds/ceiling.toml", autopilot)
    p = app.cfg.task.slide
    assert code == 0, app.stats.exit_reason
    assert app.stats.exit_reason == "task slide: complete"
    _assert_held_in_contact(f"{autopilot} realistic", app.stats.extra["phases"], truth, p)


async def test_slide_on_the_torque_path_completes_with_the_pitch_held(tmp_path):
    """Issue 21: the slide straight into PX4's allocator (``--output torque`` over Zenoh, the realistic PX4-like
    world), with config/tasks/slide.toml's [slide_torque]: the slower approach (the tip's impact) and the contact
    damping through the law's port. Before them 3 of 5 realistic seeds aborted, the impact pitching the body to
    -0.15..-0.18 rad and the push past 0.5 m/s (docs/torque-figures.md)."""
    ep = zenoh_endpoint()
    async with start_vehicle(*ZENOH_PX4, "--zenoh", ep, "--world", "tests/e2e/worlds/ceiling.toml",
                             "--truth-rate", "50") as emu:
        truth = await Truth.open(emu.truth_url)
        code, summary, err = await fly_subprocess(
            ["--connect", emu.api_url, "--truth", emu.truth_url, "--arm", "--output", "torque", "--zenoh", ep,
             "--task", "slide", "--wrench", "sensor", "--desired", "config/desired/slide.toml"], tmp_path)
        truth.close()
    assert code == 0, f"{summary.get('exit_reason')} {err[-2000:]}"
    assert summary["exit_reason"] == "task slide: complete"
    _assert_held_in_contact("torque-path realistic", summary["phases"], truth, SlideParams())


def _assert_held_in_contact(label: str, phase_log: list, truth: Truth, p: SlideParams) -> None:
    """The realistic slide's bounds on the truth, from push to release: pitch within 0.15 rad, contact kept above
    0.3 N in the slide, the true x speed below the task's bound + 0.1 m/s, the length within 0.6..1.5 x asked."""
    phases = dict((ph, t) for t, ph in reversed(phase_log))
    contact = [s for s in truth.samples if phases["push"] <= s.t < phases["release"]]
    during = [s for s in contact if s.t >= phases["slide"]]
    pitch = [truth.euler(s)[1] for s in contact]
    forces = [s.contact_force_body[2] for s in during]
    vmax = max(s.velocity[0] for s in during)
    slid = during[-1].position[0] - during[0].position[0]
    print(f"{label} slide: pitch {min(pitch):+.3f}..{max(pitch):+.3f} rad, max speed {vmax:.3f} m/s, "
          f"length {slid:.3f} m, contact force {min(forces):.2f}..{max(forces):.2f} N")
    assert max(abs(x) for x in pitch) < 0.15
    assert min(forces) > 0.3, f"contact lost: min force {min(forces):.2f} N"
    assert vmax < p.max_slide_speed + 0.1
    assert 0.6 * p.slide_length <= slid <= 1.5 * p.slide_length
