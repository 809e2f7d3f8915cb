"""e2e: --dry-run sends nothing that moves the vehicle; --task land lands a hovering vehicle."""

from __future__ import annotations

import pytest

from tests.e2e.harness import PX4_HOLD, Truth, app_for, start_vehicle

pytestmark = pytest.mark.e2e


async def test_dry_run_computes_without_sending(tmp_path):
    async with start_vehicle() as emu:
        truth = await Truth.open(emu.truth_url)
        app = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", "--dry-run", "--duration", "3"],
                      tmp_path)
        code = await app.run()
        truth.close()
    assert code == 0, app.stats.exit_reason
    assert app.stats.cycles > 500  # the loop ran (3 s at 250 Hz) ...
    assert app.stats.sent == 0  # ... and not one setpoint left
    assert not any(s.armed for s in truth.samples)
    assert all(s.custom_mode == PX4_HOLD for s in truth.samples)


async def test_land_task_lands_a_hovering_vehicle(tmp_path):
    async with start_vehicle() as emu:
        truth = await Truth.open(emu.truth_url)
        hover = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "2"], tmp_path / "a")
        assert await hover.run() == 0
        assert truth.samples[-1].position[2] < -1.5 and truth.samples[-1].armed  # in Hold, in the air
        land = app_for(["--connect", emu.api_url, "--task", "land"], tmp_path / "b")
        code = await land.run()
        t_end = truth.samples[-1].t
        await truth.until_time(t_end + 3.0)  # PX4 disarms 2 s after landing (COM_DISARM_LAND)
        truth.close()
    assert code == 0, land.stats.exit_reason
    assert land.stats.exit_reason == "task land: landed"
    last = truth.samples[-1]
    assert last.landed and abs(last.position[2]) < 0.05
    descent = [s.velocity[2] for s in truth.samples if s.t > t_end - 30.0]
    assert max(descent) < 1.0  # touched down gently

