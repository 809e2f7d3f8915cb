"""The outer loop and task a configuration names, as both backends build them."""

from __future__ import annotations

import argparse
import math

import pytest

from offboard.config import fly as cfgmod
from offboard.tasks.factory import attitude_frequency, ground_refusal, make_task, position_loop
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


@pytest.mark.parametrize(("inertia", "scaled"), [("0.3,0.3,0.3", False), ("1,1,1", False), ("3,3,3", True)])
def test_a_slow_desired_attitude_gets_a_slower_horizontal_loop(inertia, scaled):
    c = _cfg("--desired-inertia", inertia, "--stiffness", "16,16,4")
    w_att = attitude_frequency(c.desired)
    assert w_att == pytest.approx(math.sqrt(16.0 / float(inertia.split(",")[0])))
    g0 = c.task.gains
    g = position_loop(c.task, c.airframe, c.desired, 15.0, c.options.max_tilt).gains
    assert (g.kp_z, g.kd_z, g.ki_z) == (g0.kp_z, g0.kd_z, g0.ki_z)  # the thrust axis does not run on the attitude
    if not scaled:
        assert g == g0
        return
    s = w_att / (g0.attitude_ratio * math.sqrt(g0.kp_xy))  # N = 3 I: 2.31 rad/s, s = 0.62
    assert math.sqrt(g.kp_xy) == pytest.approx(w_att / g0.attitude_ratio)
    assert (g.kd_xy, g.ki_xy) == (pytest.approx(g0.kd_xy * s), pytest.approx(g0.ki_xy * s ** 3))
    # the damping ratio of the horizontal loop is kept: kd / (2 √kp)
    assert g.kd_xy / math.sqrt(g.kp_xy) == pytest.approx(g0.kd_xy / math.sqrt(g0.kp_xy))


def test_the_attitude_cap_can_be_turned_off_and_is_validated():
    from offboard.physics.params import ParameterError
    from offboard.tasks.position_loop import PositionGains

    assert PositionGains(attitude_ratio=0.0).for_attitude(0.5) == (PositionGains(attitude_ratio=0.0), 1.0)
    with pytest.raises(ParameterError, match="attitude_ratio"):
        PositionGains(attitude_ratio=-1.0)


@pytest.mark.parametrize("kind", ["hover", "slide", "step", "identify", "verify", "land"])
def test_only_land_on_the_ground_has_nothing_to_do(kind):
    why = ground_refusal(kind, on_ground=True)
    assert (why is not None) == (kind == "land")
    assert ground_refusal(kind, on_ground=False) is None  # in the air every task has work
    if why is not None:
        assert "already on the ground" in why and "nothing was armed" in why
