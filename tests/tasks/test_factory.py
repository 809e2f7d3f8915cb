"""The outer loop and task a configuration names, as both backends build them."""

from __future__ import annotations

import argparse

import pytest

from offboard.config import fly as cfgmod
from offboard.tasks.factory import make_task, position_loop
from offboard.tasks.hover import HoverTask
from offboard.tasks.identify import IdentifyTask
from offboard.tasks.land import LandTask
from offboard.tasks.slide import SlideTask
from offboard.tasks.step import StepTask


def _cfg(*argv: str) -> cfgmod.FlyConfig:
    p = argparse.ArgumentParser()
    cfgmod.add_config_arguments(p)
    return cfgmod.build_config(p.parse_args(list(argv)))


@pytest.mark.parametrize(("kind", "cls"), [("hover", HoverTask), ("slide", SlideTask), ("step", StepTask),
                                           ("identify", IdentifyTask), ("land", LandTask)])
def test_each_kind_builds_its_task(kind, cls):
    c = _cfg("--task", kind)
    loop = position_loop(c.task, c.airframe, c.desired, 15.0, c.options.max_tilt)
    task = make_task(c.task, c.airframe, loop, -0.2)
    assert type(task) is cls and task.name == kind


def test_position_loop_takes_the_desired_body_and_the_flight_tilt_limit():
    c = _cfg("--desired-mass", "0.5", "--damping-thrust", "3")
    loop = position_loop(c.task, c.airframe, c.desired, 15.0, 0.1)
    assert loop.ff == pytest.approx(c.airframe.mass * 3.0 / 0.5)  # m k_T_bar / m_d [N s/m]
    assert loop.gains.max_tilt == 0.1 < c.task.gains.max_tilt  # lowered to --max-tilt ...
    assert position_loop(c.task, c.airframe, c.desired, 15.0, 1.0).gains.max_tilt == c.task.gains.max_tilt  # not raised
