"""Acceptance (issue 6): --task slide --wrench observer against the emulator's flat ceiling, beside the same slide
flown with --wrench sensor (same seed, initial state and output mode).

Penetration is the tool tip's depth [m] past the ceiling plane, from the emulator's truth, over the contact
phases (push, slide, stop). The observer's estimate is compared with the FT sensor moved to the CoG during contact
(the app's summary: force error [N] world, torque error [N m] body).
"""

from __future__ import annotations

import pytest

from offboard.tasks import tip_position
from tests.app.emulator_harness import Truth, app_for, start_emulator

pytestmark = pytest.mark.e2e
SPEEDUP = "2"
SEED = "7"
# Force residual at the default 10 rad/s, torque residual at 50 rad/s. With the torque at 10 rad/s too the estimate
# lags the impact of the contact by 1/K = 0.1 s, the contact torque (d x f, ~1 N m) pitches the vehicle nose down
# and the push phase runs past the slide-speed bound (measured: 0.95 m/s at 10 rad/s, 0.59 m/s at 20, bound 0.5);
# the force bandwidth does not matter for that (force 50 / torque 10: 0.95 m/s; force 10 / torque 50: completes).
TORQUE_BANDWIDTH = "50"
HOLD = (4 << 16) | (3 << 24)  # PX4 AUTO.LOITER


async def _slide(tmp_path, wrench, *extra):
    async with start_emulator("--speedup", SPEEDUP, "--seed", SEED, "--world", "tests/app/worlds/ceiling.toml") as emu:
        truth = Truth()
        await truth.open(emu.truth_url)
        app = app_for(["--connect", emu.api_url, "--task", "slide", "--wrench", wrench, "--arm",
                       "--desired", "config/desired/slide.toml", *extra], tmp_path / wrench)
        code = await app.run()
        truth.close()
    assert code == 0, app.stats.exit_reason
    assert app.stats.exit_reason == "task slide: complete", app.stats.exit_reason
    phases = dict((ph, t) for t, ph in reversed(app.stats.extra["phases"]))  # first time of each phase
    during = [s for s in truth.samples if phases["slide"] <= s.t < phases["release"]]
    assert during
    p = app.cfg.task.slide
    ceiling = app.task.home_z - p.ceiling_height
    pens = [-(tip_position(s.position, truth.euler(s), p.tool_offset)[2] - ceiling) for s in during]
    forces = [s.contact_force_body[2] for s in during]
    return app, truth, {"max_pen": max(pens), "final_pen": pens[-1], "min_force": min(forces),
                        "max_force": max(forces), "slid": during[-1].position[0] - during[0].position[0]}


async def test_slide_with_observer_keeps_contact_like_the_sensor(tmp_path):
    _, _, sensor = await _slide(tmp_path, "sensor")
    app_o, truth_o, obs = await _slide(tmp_path, "observer", "--observer-bandwidth-torque", TORQUE_BANDWIDTH)
    summary = app_o.stats.summary()
    ob = summary["observer"]
    print(f"sensor:   {sensor}")
    print(f"observer: {obs}")
    print(f"observer vs FT sensor in contact: {ob}; bias {summary.get('observer_bias')}")
    r_max = obs["max_pen"] / sensor["max_pen"]
    r_fin = obs["final_pen"] / sensor["final_pen"]
    print(f"penetration observer/sensor: max {r_max:.3f}, final {r_fin:.3f}")
    assert ob["calibration"] == "done"
    assert ob["contact_samples_vs_sensor"] > 0
    # contact kept along the slide and the stop (true contact force on the tool > 0.3 N), as with the sensor
    assert obs["min_force"] > 0.3, f"contact lost: min force {obs['min_force']:.2f} N"
    assert 0.8 * app_o.cfg.task.slide.slide_length <= obs["slid"] <= 1.3 * app_o.cfg.task.slide.slide_length
    assert obs["max_pen"] < 0.01
    # issue 6: max and final penetration within 20 % of the sensor's
    assert abs(r_max - 1.0) <= 0.2
    assert abs(r_fin - 1.0) <= 0.2
    assert truth_o.samples[-1].custom_mode == HOLD
