"""Tests of the desired-physics parameter table (offboard/reconfigure.py)."""

from __future__ import annotations

import math

import pytest

from offboard.physics import DesiredPhysics, IdaPbcController, VehicleParams
from offboard.reconfigure import PARAM_NAMES, DesiredParamTable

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
