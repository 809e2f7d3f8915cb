"""The step task's rest rule (offboard/tasks/step.py StepSettle): the steps' clock starts with the body at rest.

The loop is the app's control cycle with the real law and the ideal output on the plant's rigid body
(tests/tasks/test_tasks.py's Harness), at 250 Hz, seeing the true state.
"""

from __future__ import annotations

import math

import pytest

from offboard.physics.params import DesiredPhysics, ParameterError
from offboard.tasks.hover import HoverTask
from offboard.tasks.step import StepSettle, StepTask
from tests.tasks.test_tasks import Harness

DESIRED = DesiredPhysics(1.0, (1.0, 1.0, 1.0), (16.0, 16.0, 4.0), 2.0, (8.0, 8.0, 4.0))  # critical in roll
STEPS = ((1.0, (0.15, 0.0, 0.0)), (3.0, (0.0, 0.0, 0.0)))


def _flight(settle: StepSettle, target=(0.6, -0.4, -2.0)):
    """Start in the air at the origin with the hover point ``target`` [m] NED away: the hover tilts the body to
    get there, and its last tilt is what the step task meets at the hover point."""
    h = Harness(lambda lp: StepTask(HoverTask(lp, target=target, yaw=0.0), STEPS, hold=1.0, settle=settle),
                start=(0.0, 0.0, 0.0), desired=DESIRED)
    h.body.state = type(h.body.state)((0.0, 0.0, -2.0), (0.0, 0.0, 0.0), h.body.state.quaternion, (0.0, 0.0, 0.0))
    out = h.run(30.0)
    phases = [(t, o.phase) for t, _, _, _, o in h.log]
    first = {}
    for t, ph in phases:
        first.setdefault(ph, t)
    return h, out, first


def test_the_steps_wait_for_rest_on_the_hover_attitude():
    settle = StepSettle(wait=True)
    h, out, first = _flight(settle)
    assert out.done and out.reason == "complete", out.reason
    assert first["step_settle"] < first["step"]
    t_step = first["step"]
    # at the start of the steps' clock the body is within the rule's limits (the low-pass lags: twice them raw)
    i = next(k for k, row in enumerate(h.log) if row[0] >= t_step)
    for t, _, _, eta, rec in h.log[i - 25:i + 1]:  # the 0.1 s before
        assert abs(eta[0]) < 2 * settle.tolerance and abs(eta[1]) < 2 * settle.tolerance, (t, eta)
        assert max(abs(w) for w in rec.rates) < 2 * settle.rate, (t, rec.rates)
    # and not at the hover point: the hover's tilt had to decay first
    _, _, _, eta0, rec0 = next(row for row in h.log if row[0] >= first["step_settle"])
    assert max(abs(eta0[0]), abs(eta0[1]), *map(abs, rec0.rates)) > settle.tolerance
    assert t_step - first["step_settle"] >= settle.hold


def test_without_wait_the_steps_count_from_the_hover_point():
    h, out, first = _flight(StepSettle(wait=False))
    assert out.done and out.reason == "complete", out.reason
    assert "step_settle" not in first
    reached = next(t for t, _, _, _, o in h.log if o.phase == "step")
    assert first["step"] == reached


def test_a_body_never_at_rest_aborts_at_the_timeout_naming_the_axis():
    settle = StepSettle(wait=True, tolerance=1e-9, rate=1e-9, timeout=3.0)
    h, out, first = _flight(settle)
    assert out.done and out.reason.startswith("abort: step: not at rest on the hover attitude within 3 s ("), \
        out.reason
    assert "step" not in first
    t_end = h.log[-1][0]
    assert t_end - first["step_settle"] == pytest.approx(3.0, abs=0.01)
    assert any(name in out.reason for name in ("roll:", "pitch:", "yaw:"))


@pytest.mark.parametrize("kw, word", [
    ({"tolerance": 0.0}, "tolerance"), ({"rate": -1.0}, "rate"), ({"filter_time": math.nan}, "filter_time"),
    ({"hold": 11.0}, "hold"), ({"timeout": 0.5}, "timeout"), ({"hold": 5.0, "timeout": 4.0}, "exceed"),
    ({"wait": 1}, "wait"), ({"tolerance": "0.01"}, "tolerance"),
])
def test_step_settle_refuses_bad_values_naming_them(kw, word):
    with pytest.raises(ParameterError, match=word):
        StepSettle(**kw)
