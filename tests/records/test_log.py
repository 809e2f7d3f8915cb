"""offboard.records.log.RunStats: the summary's loop rate and the app's pauses."""

from __future__ import annotations

import pytest

from offboard.records.log import RunStats


def test_loop_rate_on_the_vehicle_clock():
    s = RunStats()
    assert s.loop_rate_vehicle() is None and s.summary()["loop_rate_hz_vehicle"] is None
    s.cycle(10.0, 100.0)
    assert s.loop_rate_vehicle() is None  # one cycle: no rate yet
    for k in range(1, 251):
        s.cycle(10.0 + k * 0.004, 100.0 + k * 0.002)  # a vehicle emulated at 2x
    assert s.loop_rate_vehicle() == pytest.approx(250.0)
    assert s.summary()["loop_rate_hz_vehicle"] == pytest.approx(250.0)
    assert s.summary()["loop_rate_hz_wall"] == pytest.approx(500.0)


def test_app_held_up_counts_and_keeps_the_longest():
    s = RunStats()
    assert s.summary()["app_held_up"] == {"count": 0, "max_ms": 0.0}
    for ms in (120.4, 30.0, 151.234):
        s.app_held_up(ms)
    assert s.summary()["app_held_up"] == {"count": 3, "max_ms": 151.23}
