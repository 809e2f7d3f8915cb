"""The reach rule (offboard/tasks/base.py) and the phase timeouts of the tasks, on synthetic estimates."""

from __future__ import annotations

import math
import random

import pytest

from offboard.physics.params import ParameterError
from offboard.tasks.base import LEGACY_REACH, ReachParams, TaskInput, _Reach
from offboard.tasks.hover import HoverTask
from offboard.tasks.land import LandTask
from offboard.tasks.position_loop import PositionLoop
from offboard.tasks.slide import SlideParams, SlideTask


def _gps_like(seed: int, n: int, h: float = 0.004):
    """A hovering vehicle's estimate on a GPS-aided filter: the position error is smooth (1.5 s) with the spread
    PX4 SIH showed (0.1-0.3 m), the velocity its derivative (0.1-0.25 m/s)."""
    rng = random.Random(seed)
    p, v = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    wn, z = 1.5, 0.7
    g = [rng.gauss(0, 0.2) for _ in range(3)]
    out = []
    for k in range(n):
        if k % 50 == 0:  # 5 Hz fixes
            g = [0.9 * gi + math.sqrt(1 - 0.81) * rng.gauss(0, s) for gi, s in zip(g, (0.12, 0.35, 0.1), strict=True)]
        for i in range(3):
            a = wn * wn * (g[i] - p[i]) - 2 * z * wn * v[i]
            v[i] += a * h
            p[i] += v[i] * h
        out.append((k * h, tuple(p), tuple(v)))
    return out


def test_the_default_rule_is_met_by_a_gps_like_estimate_the_legacy_one_is_not():
    for seed in range(5):
        samples = _gps_like(seed, 15000)  # 60 s
        new = _Reach(ReachParams())
        t_new = None
        for t, p, v in samples:
            if t_new is None and new.update(t, p, v, (0.0, 0.0, 0.0)):
                t_new = t
        assert t_new is not None and t_new < 10.0, seed  # reached within seconds
        raw = sum(math.dist(p, (0, 0, 0)) < 0.1 and math.hypot(*v) < 0.2 for _, p, v in samples) / len(samples)
        assert raw < 0.3, seed  # the legacy rule's raw condition holds rarely (1.3 % of the samples on PX4 SIH)


def test_the_legacy_rule_is_the_raw_one():
    r = _Reach(LEGACY_REACH)
    assert not r.update(0.0, (0.05, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert not r.update(0.5, (0.05, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert not r.update(0.9, (0.15, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))  # one raw sample out: restart
    assert not r.update(1.5, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert r.update(2.5, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) and r.reached_at == 2.5


@pytest.mark.parametrize(("kw", "msg"), [
    ({"tolerance": 0.0}, "tolerance must be a number in (0"),
    ({"speed": -1.0}, "speed must be"),
    ({"timeout": 0.5}, "timeout must be a number in [1"),
    ({"filter_time": float("nan")}, "filter_time"),
    ({"settle": True}, "settle"),
])
def test_reach_params_are_validated(kw, msg):
    with pytest.raises(ParameterError, match=msg.replace("(", r"\(").replace("[", r"\[")):
        ReachParams(**kw)


def _loop() -> PositionLoop:
    return PositionLoop(1.0, 9.81, 0.0, 20.0)


def test_a_hover_point_never_reached_times_out_saying_what_was_not_met():
    task = HoverTask(_loop(), 0.0, 2.0, target=(0.0, 0.0, -2.0), yaw=0.0, reach=ReachParams(timeout=5.0))
    out = None
    for k in range(2000):  # 8 s at 250 Hz, the estimate stuck 1 m away and drifting at 0.5 m/s
        out = task.update(TaskInput(k * 0.004, (1.0, 0.0, -2.0), (0.5, 0.0, 0.0), (0.0, 0.0, 0.0), landed=False))
        if out.done:
            break
    assert out is not None and out.done and not out.hover_reached
    assert out.reason.startswith("timeout: the hover point (0.0, 0.0, -2.0) was not reached within 5 s")
    assert "filtered distance 1.00 m (limit 0.5 m" in out.reason and "filtered speed 0.50 m/s" in out.reason
    assert 5.0 < k * 0.004 < 5.1


def test_a_landing_without_touch_down_times_out():
    task = LandTask(_loop(), 0.0, 0.5, 0.0)
    out = None
    for k in range(20000):  # the estimate stays 2 m up, still: never "still with the reference far below"...
        out = task.update(TaskInput(k * 0.004, (0.0, 0.0, -2.0), (0.0, 0.0, 0.2), (0.0, 0.0, 0.0), landed=False))
        if out.done:
            break
    assert out is not None and out.done and out.reason.startswith("timeout: no touch-down within 18 s")
    assert task.timeout == pytest.approx(2.0 * 2.0 / 0.5 + 10.0)


def test_a_slide_approach_without_contact_times_out():
    p = SlideParams(abort_distance=1.0)
    task = SlideTask(_loop(), p, 0.0, 0.0, reach=ReachParams(tolerance=0.5, settle=0.0, filter_time=0.0))
    out = None
    z = -(p.ceiling_height - p.approach_gap + p.tool_offset[2])  # the approach point: reached at once
    for k in range(20000):
        out = task.update(TaskInput(k * 0.004, (0.0, 0.0, z), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), contact_force=0.0))
        if out.done:
            break
    assert out is not None and out.done
    assert out.reason.startswith(f"timeout: no contact within {task.phase_timeout('approach'):.3g} s of approach")
