"""Tests of the desired-physics parameter table (offboard/reconfigure.py)."""

from __future__ import annotations

import math

import pytest

from offboard.flight.reconfigure import PARAM_NAMES, DesiredParamTable, FlightParams
from offboard.physics import DesiredPhysics, IdaPbcController, VehicleParams
from offboard.physics.params import ParameterError

VP = VehicleParams(1.0, (0.025, 0.025, 0.03))
D0 = DesiredPhysics(1.0, (1, 1, 1), (16, 16, 4), 10.0, (8, 8, 4), (0.0, 0.0, 0.0))


def test_names_fit_mavlink_and_are_unique():
    assert len(set(PARAM_NAMES)) == len(PARAM_NAMES)
    assert all(len(n) <= 16 for n in PARAM_NAMES)
    table = DesiredParamTable(VP, D0)
    assert [table.index(n) for n in PARAM_NAMES] == list(range(table.count))
    assert dict(table.items())["IDA_KP_Y"] == 4.0


def test_accepted_set_changes_the_law_as_a_new_controller_would():
    table = DesiredParamTable(VP, D0)
    ctrl = IdaPbcController(VP, table.desired)
    state = ((0, 0, -2), (0.1, 0, 0.2), (0.05, -0.02, 0.1), (0.1, 0.0, -0.1))
    for name, value in (("IDA_MASS", 0.5), ("IDA_N_XX", 3.0), ("IDA_KR_R", 12.0), ("IDA_ATT_Y", 0.5)):
        res = table.set(name, value)
        assert res.accepted and res.value == value and not res.reason
        ctrl.set_desired(res.desired)
    assert ctrl.step(*state) == IdaPbcController(VP, table.desired).step(*state)
    assert table.desired.inertia[0][0] == 3.0 and table.desired.inertia[1][1] == 1.0


@pytest.mark.parametrize(
    ("name", "value", "needle"),
    [
        ("IDA_MASS", -1.0, "desired mass m_d"),
        ("IDA_MASS", math.nan, "finite"),
        ("IDA_N_XX", 20.0, "eq. 36"),      # K_R_bar (8) - k_d N (20) not positive definite
        ("IDA_KR_P", 0.5, "eq. 36"),
        ("IDA_KP_Y", 0.0, "positive definite"),
        ("IDA_ATT_P", 1.5, "singularity"),
        ("IDA_FOO", 1.0, "unknown parameter"),
    ],
)
def test_refused_set_echoes_old_value_with_reason(name, value, needle):
    table = DesiredParamTable(VP, D0)
    before = table.desired
    res = table.set(name, value)
    assert not res.accepted and needle in res.reason
    assert table.desired is before and res.desired is before
    if name in PARAM_NAMES:
        assert res.value == table.value(name)


class _Flight:
    """A FlightParams with hooks as the app gives them (heading of a task, η* of the last cycle)."""

    def __init__(self, heading: float | None = 0.2, live=(0.05, -0.1, 0.25), refuse: str = "") -> None:
        self.applied: list[DesiredPhysics] = []
        self.heading = heading
        self.refuse = refuse
        self.params = FlightParams(DesiredParamTable(VP, D0), self.applied.append, lambda: live,
                                   lambda: self.heading, self._turn)

    def _turn(self, yaw: float) -> str:
        if self.refuse:
            return self.refuse
        self.heading = yaw
        return ""


def test_flight_attitude_reads_the_live_eta_and_the_heading():
    f = _Flight()
    assert f.params.value("IDA_ATT_R") == 0.05 and f.params.value("IDA_ATT_P") == -0.1
    assert f.params.value("IDA_ATT_Y") == 0.2  # the heading the task holds, not η*_ψ with a step offset
    assert _Flight(heading=None).params.value("IDA_ATT_Y") == 0.25
    assert _Flight(heading=None, live=None).params.value("IDA_ATT_Y") == 0.0  # the configuration's η*


def test_flight_roll_pitch_are_read_only_and_yaw_turns_the_task():
    f = _Flight()
    res = f.params.set("IDA_ATT_P", 0.1)
    assert not res.accepted and "read-only" in res.reason and res.value == -0.1
    res = f.params.set("IDA_ATT_Y", -4.0)
    assert res.accepted and res.value == pytest.approx(-4.0 + 2 * math.pi) == f.heading
    assert not f.applied and f.params.desired is f.params.table.desired
    g = _Flight(refuse="no heading in this task")
    res = g.params.set("IDA_ATT_Y", 1.0)
    assert not res.accepted and res.reason == "no heading in this task" and g.heading == 0.2
    assert not g.params.set("IDA_ATT_Y", math.inf).accepted and g.heading == 0.2


def test_flight_physical_set_is_applied_once_or_reverted():
    f = _Flight()
    res = f.params.set("IDA_MASS", 2.0)
    assert res.accepted and f.applied == [res.desired] and f.params.desired.mass == 2.0
    assert not f.params.set("IDA_MASS", -2.0).accepted and len(f.applied) == 1

    def refuse(_d: DesiredPhysics) -> None:
        raise ParameterError("not now")

    g = FlightParams(DesiredParamTable(VP, D0), refuse)
    res = g.set("IDA_KT", 5.0)
    assert not res.accepted and "not now" in res.reason and g.desired is not None and g.value("IDA_KT") == 10.0
    with pytest.raises(KeyError):
        g.index("IDA_NOPE")
    assert g.count == len(PARAM_NAMES) and g.index("IDA_ATT_Y") == len(PARAM_NAMES) - 1
