"""offboard.tasks.fixed: a fixed or time-varying z and a fixed η*, no outer loop (the paper's simulations)."""

from __future__ import annotations

import math

import pytest

from offboard.physics.params import DesiredPhysics, ParameterError
from offboard.tasks.base import Task, TaskInput
from offboard.tasks.fixed import FixedInputTask

ETA = (0.05, -0.15, 0.4)


def _inp(t: float) -> TaskInput:
    return TaskInput(t, (1.0, 2.0, -3.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_a_constant_z_and_eta_every_cycle():
    task = FixedInputTask((19.62, 0.0, 0.1, 0.0), ETA)
    a, b = task.update(_inp(0.0)), task.update(_inp(5.0))
    assert a is b  # one and the same output
    assert a.z == (19.62, 0.0, 0.1, 0.0) and a.attitude == ETA and a.phase == "fixed"
    assert not (a.hover_reached or a.done or a.in_contact) and a.reason == "" and a.body_rates is None
    assert all(math.isnan(v) for v in a.target)  # no position reference
    assert task.z_at(3.0) == a.z


def test_a_time_varying_z():
    task = FixedInputTask(lambda t: (9.81 + t, math.sin(t), 0.0, -t), ETA)
    out = task.update(_inp(2.0))
    assert out.z == (11.81, math.sin(2.0), 0.0, -2.0) and out.attitude == ETA
    assert task.z_at(0.5) == (10.31, math.sin(0.5), 0.0, -0.5)


def test_the_protocol_figures():
    task: Task = FixedInputTask((0.0, 0.0, 0.0, 0.0), ETA)
    assert task.name == "fixed" and task.hover_figures is False and task.reached_at is None
    assert task.heading == ETA[2]
    reason = task.set_heading(1.0)
    assert reason and "fixed" in reason and "IDA_ATT_Y" in reason
    assert task.heading == ETA[2] and task.update(_inp(0.0)).attitude == ETA  # unchanged


def test_the_desired_bodys_own_attitude():
    des = DesiredPhysics(1.0, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0), 5.0, (5.0, 5.0, 5.0), (0.0, -0.15, 0.2))
    task = FixedInputTask.of_desired(des, (9.81, 0.0, 0.0, 0.0))
    assert task.update(_inp(0.0)).attitude == des.attitude and task.heading == 0.2


@pytest.mark.parametrize("z", [(1.0, 2.0), (1.0, 2.0, 3.0, math.nan), (math.inf, 0.0, 0.0, 0.0)])
def test_a_bad_constant_z_is_refused(z):
    with pytest.raises(ParameterError, match="z must be 4 finite numbers"):
        FixedInputTask(z, ETA)


@pytest.mark.parametrize("eta", [(0.0, 0.0), (0.0, math.nan, 0.0)])
def test_a_bad_eta_is_refused(eta):
    with pytest.raises(ParameterError, match="eta"):
        FixedInputTask((0.0, 0.0, 0.0, 0.0), eta)
