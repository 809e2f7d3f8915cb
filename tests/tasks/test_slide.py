"""The slide's contact terms (offboard/tasks/slide.py): the damping injected through the law's port and the thrust
damping given back on a held tip, cycle by cycle in the push phase (the whole slide against the plant:
tests/tasks/test_tasks.py)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.physics.params import ParameterError
from offboard.physics.rotations import euler_rate_matrix
from offboard.tasks.base import TaskInput
from offboard.tasks.position_loop import PositionLoop
from offboard.tasks.slide import SlideParams, SlideTask, _PushState


def _pushing(params: SlideParams) -> SlideTask:
    """A slide task already in contact, pushing at x = 0 (the phases before are flown in test_tasks.py)."""
    task = SlideTask(PositionLoop(1.0, 9.81, 2.0, 20.0), params, home_z=0.0, yaw=0.0)
    task.phase, task._t_phase = "push", 0.0
    task._push_state = _PushState(x_start=0.0, y_hold=0.0)
    return task


def _cycle(task: SlideTask, t: float, euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), force=3.0):
    return task.update(TaskInput(t, (0.0, 0.0, -1.6), (0.0, 0.0, 0.0), euler, force, False, rates))


@given(st.tuples(*[st.floats(-0.3, 0.3)] * 2), st.tuples(*[st.floats(-3.0, 3.0)] * 3), st.floats(0.5, 60.0))
def test_contact_damping_is_minus_c_times_the_euler_rates_on_roll_and_pitch(tilt, rates, c):
    task = _pushing(SlideParams(contact_damping=c))
    euler = (tilt[0], tilt[1], 0.0)
    out = _cycle(task, 0.004, euler, rates)
    tm = euler_rate_matrix(euler)
    ed = [sum(tm[i][j] * rates[j] for j in range(3)) for i in range(3)]
    assert out.z[1] == pytest.approx(-c * ed[0], abs=1e-12)
    assert out.z[2] == pytest.approx(-c * ed[1], abs=1e-12)
    assert out.z[3] == 0.0
    # the port only takes energy out of the desired body: z_τ · η̇ ≤ 0
    assert out.z[1] * ed[0] + out.z[2] * ed[1] <= 1e-12


def test_without_contact_damping_the_port_is_zero_as_before():
    out = _cycle(_pushing(SlideParams()), 0.004, (0.05, -0.05, 0.0), (1.0, -2.0, 0.5))
    assert out.z[1:] == (0.0, 0.0, 0.0)


def test_contact_damping_needs_the_rates():
    task = _pushing(SlideParams(contact_damping=10.0))
    out = task.update(TaskInput(0.004, (0.0, 0.0, -1.6), (0.0, 0.0, 0.0), (0.0, 0.1, 0.0), 3.0, False, None))
    assert out.z[1:] == (0.0, 0.0, 0.0)


def test_contact_thrust_filter_gives_back_the_damping_of_the_low_passed_speed_along_the_thrust():
    """Held by the ceiling, an estimate that says 0.12 m/s upwards for seconds is the estimate's error: the push adds
    back k̄_T m / m_d × that speed low-passed over τ (the law takes it off), and nothing without the filter."""
    tau, vz = 0.5, -0.12  # NED: upwards
    plain, held = _pushing(SlideParams()), _pushing(SlideParams(contact_thrust_filter=tau))
    ff, rho0 = held.loop.ff, SlideParams().push_thrust * 9.81
    t = 0.0
    for k in range(1, 751):  # 3 s at 250 Hz
        t += 0.004
        a = plain.update(TaskInput(t, (0.0, 0.0, -1.6), (0.0, 0.0, vz), (0.0, 0.0, 0.0), 3.0, False, (0, 0, 0)))
        b = held.update(TaskInput(t, (0.0, 0.0, -1.6), (0.0, 0.0, vz), (0.0, 0.0, 0.0), 3.0, False, (0, 0, 0)))
        assert a.z[0] == pytest.approx(rho0)
        lp = -vz * (1.0 - (math.exp(-0.004 / tau)) ** (k - 1))  # the first cycle has dt = 0
        assert b.z[0] == pytest.approx(rho0 + ff * lp, rel=1e-9), k
    assert b.z[0] == pytest.approx(rho0 + ff * 0.12, rel=1e-2)


@pytest.mark.parametrize("kw", [{"contact_damping": -1.0}, {"contact_damping": 101.0}, {"contact_damping": math.nan},
                                {"contact_thrust_filter": -0.1}, {"contact_thrust_filter": 11.0}])
def test_contact_terms_out_of_range_are_refused_naming_them(kw):
    with pytest.raises(ParameterError, match=next(iter(kw))):
        SlideParams(**kw)
