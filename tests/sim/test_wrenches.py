"""Tests of the scripted external wrenches (sim.wrenches)."""

from __future__ import annotations

import math

import pytest

from offboard.physics.params import ParameterError
from sim.contact import ContactParams, FlatCeiling, ToolContact
from sim.wrenches import SineWrench, WrenchPulse, sum_wrenches, wrench_from_table, wrenches_from_tables

ARGS = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_pulse_window():
    p = WrenchPulse(1.0, 1.0, torque_body=(1.0, 0.0, 0.0))
    assert p(0.999, *ARGS) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert p(1.0, *ARGS) == ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    assert p(1.999, *ARGS)[1] == (1.0, 0.0, 0.0)
    assert p(2.0, *ARGS)[1] == (0.0, 0.0, 0.0)
    with pytest.raises(ParameterError, match="duration"):
        WrenchPulse(0.0, 0.0)


def test_sine_and_sum():
    s = SineWrench(0.25, force_world=(2.0, 0.0, 0.0))
    assert s(1.0, *ARGS)[0] == pytest.approx((2.0, 0.0, 0.0))
    total = sum_wrenches(s, None, WrenchPulse(0.0, 5.0, force_world=(1.0, 1.0, 0.0), torque_body=(0.0, 0.0, 3.0)))
    f, e = total(1.0, *ARGS)
    assert f == pytest.approx((3.0, 1.0, 0.0)) and e == pytest.approx((0.0, 0.0, 3.0))
    assert sum_wrenches(None) is None


def test_sum_fast_path_equals_plain_call():
    contact = ToolContact(ContactParams(), FlatCeiling(-0.2))
    total = sum_wrenches(contact, WrenchPulse(0.0, 5.0, force_world=(1.0, 0.0, 0.0), torque_body=(0.0, 0.5, 0.0)))
    pos, vel, quat, rates = (0.1, 0.0, -0.03), (1.0, 0.2, 0.0), (0.999, 0.0, -0.0447, 0.0), (0.1, 0.2, 0.3)
    slow = total(1.0, pos, vel, quat, rates)
    fast = total.wrench_flat(1.0, (*pos, *vel, *quat, *rates))
    assert slow == fast and slow[0][2] > 0.0  # in contact, plus the pulse
    assert slow[0][0] == pytest.approx(1.0 + contact(1.0, pos, vel, quat, rates)[0][0])


def test_tables():
    w = wrenches_from_tables([
        {"kind": "pulse", "start": 1.0, "duration": 1.0, "torque_body": [1.0, 0.0, 0.0]},
        {"kind": "constant", "force_world": [0.0, 0.0, 0.5]},
        {"kind": "sine", "frequency": 1.0, "phase": math.pi / 2, "torque_body": [0.0, 0.1, 0.0]},
    ])
    f, e = w(1.5, *ARGS)
    assert f == pytest.approx((0.0, 0.0, 0.5))
    assert e == pytest.approx((1.0, -0.1, 0.0))
    assert wrenches_from_tables([]) is None
    with pytest.raises(ParameterError, match="kind"):
        wrench_from_table({"kind": "kick"})
    with pytest.raises(ParameterError, match="unknown key"):
        wrench_from_table({"kind": "pulse", "start": 0.0, "duration": 1.0, "torqe_body": [1, 0, 0]})
    with pytest.raises(ParameterError, match="needs the key 'duration'"):
        wrench_from_table({"kind": "pulse", "start": 0.0})


def test_sine_phase_and_frequency_are_validated():
    assert SineWrench(1.0, force_world=(1.0, 0.0, 0.0), phase=math.pi / 2)(0.0, *ARGS)[0][0] == pytest.approx(1.0)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ParameterError, match="phase"):
            SineWrench(1.0, phase=bad)
    with pytest.raises(ParameterError, match="phase"):
        SineWrench(1.0, phase="half")
    with pytest.raises(ParameterError, match="frequency"):
        SineWrench("fast")
    with pytest.raises(ParameterError, match="frequency"):
        SineWrench(-1.0)


@pytest.mark.parametrize(
    "table, key",
    [
        ({"kind": "pulse", "start": "1", "duration": 1.0}, "start"),
        ({"kind": "pulse", "start": 1.0, "duration": True}, "duration"),
        ({"kind": "pulse", "start": 1.0, "duration": -1.0}, "duration"),
        ({"kind": "sine", "frequency": 1.0, "phase": "0"}, "phase"),
        ({"kind": "sine", "frequency": 1.0, "torque_body": [0.0, 0.1]}, "torque_body"),
        ({"kind": "constant", "force_world": [0.0, "1", 0.0]}, "force_world"),
        ({"kind": 3}, "kind"),
    ],
)
def test_table_values_must_have_their_toml_types(table, key):
    with pytest.raises(ParameterError, match=rf"fig9\.toml \[\[wrench\]\] #2: {key} must be"):
        wrench_from_table(table, "fig9.toml [[wrench]] #2")


def test_tables_name_their_position():
    with pytest.raises(ParameterError, match=r"x\.toml \[\[wrench\]\] #2: .*needs the key 'frequency'"):
        wrenches_from_tables([{"kind": "constant"}, {"kind": "sine"}], "x.toml")


def test_angular_damping_opposes_the_rotation_and_is_left_out_at_zero():
    from sim.wrenches import AngularDamping, angular_damping

    d = AngularDamping((0.025, 0.02, 0.01))
    s = (0.0,) * 10 + (2.0, -1.0, 0.5)
    f, e = d(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (2.0, -1.0, 0.5))
    assert f == (0.0, 0.0, 0.0) and e == (-0.05, 0.02, -0.005)
    assert d.wrench_flat(0.0, s) == (f, e)
    assert angular_damping((0.0, 0.0, 0.0)) is None
