"""Invalid parameters are refused with a message that names the parameter and the rule (issue 2, 5e)."""

from __future__ import annotations

import math

import pytest

from offboard.physics.params import (
    DesiredPhysics,
    ParameterError,
    VehicleParams,
    as_matrix3,
    as_vector3,
    check_compatible,
)

GOOD = {"mass": 0.5, "inertia": (1, 1, 1), "stiffness": (5.5, 5.5, 5.5), "damping_thrust": 10.0,
        "damping_rot": (50, 50, 50), "attitude": (0.0, -0.15, 0.0)}


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"mass": 0.0}, "desired mass m_d"),
        ({"mass": -1.0}, "desired mass m_d"),
        ({"mass": math.nan}, "desired mass m_d"),
        ({"mass": "heavy"}, "desired mass m_d"),
        ({"damping_thrust": 0.0}, "thrust damping"),
        ({"damping_thrust": math.inf}, "thrust damping"),
        ({"inertia": (1, -1, 1)}, "desired inertia N must be positive definite"),
        ({"inertia": ((1, 0.5, 0), (0, 1, 0), (0, 0, 1))}, "desired inertia N must be symmetric"),
        ({"inertia": (1, 2)}, "desired inertia N"),
        ({"stiffness": (0, 1, 1)}, "rotational stiffness K_P must be positive definite"),
        ({"damping_rot": ((1, 2, 0), (2, 1, 0), (0, 0, 1))}, "rotational damping K_R_bar must be positive definite"),
        ({"damping_rot": (1, math.nan, 1)}, "rotational damping K_R_bar must be finite"),
        ({"attitude": (0.0, 1.4, 0.0)}, "Euler singularity"),
        ({"attitude": (0.0, 0.0)}, "desired attitude"),
    ],
)
def test_desired_physics_refuses(kwargs, needle):
    with pytest.raises(ParameterError) as exc:
        DesiredPhysics(**{**GOOD, **kwargs})
    assert needle in str(exc.value)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"mass": -1.0}, "vehicle mass m"),
        ({"inertia": (0.02, 0.02, 0.0)}, "vehicle inertia J must be positive definite"),
        ({"k_d": 0.0}, "precompensation gain k_d"),
        ({"gravity": math.nan}, "gravity"),
    ],
)
def test_vehicle_params_refuses(kwargs, needle):
    with pytest.raises(ParameterError) as exc:
        VehicleParams(**{"mass": 1.0, "inertia": (0.025, 0.025, 0.03), **kwargs})
    assert needle in str(exc.value)


def test_eq36_compatibility_refused_with_advice():
    vp = VehicleParams(1.0, (0.025, 0.025, 0.03), k_d=1.0)
    dp = DesiredPhysics(**{**GOOD, "inertia": (6, 6, 6), "damping_rot": (5, 5, 5)})
    with pytest.raises(ParameterError) as exc:
        check_compatible(vp, dp)
    msg = str(exc.value)
    assert "K_R_bar - k_d N must be positive definite" in msg and "raise the rotational damping" in msg
    check_compatible(vp, DesiredPhysics(**GOOD))  # the paper's sliding body is fine


def test_matrix_forms():
    assert as_matrix3("x", 2.0) == ((2, 0, 0), (0, 2, 0), (0, 0, 2))
    assert as_matrix3("x", (1, 2, 3))[2][2] == 3.0
    assert as_matrix3("x", list(range(9)))[1] == (3.0, 4.0, 5.0)
    with pytest.raises(ParameterError, match="3x3"):
        as_matrix3("x", [[1, 2], [3, 4]])


@pytest.mark.parametrize("value", [(0.5, True, 0.5), ["0.5", "0.5", "0.5"], (1.0, (2.0, False), 3.0)])
def test_booleans_and_strings_are_not_numbers(value):
    """numpy reads True as 1.0 and "0.5" as 0.5: a vector or matrix with either is refused, naming the field."""
    with pytest.raises(ParameterError, match=r"body\.drag must be 3 numbers"):
        as_vector3("body.drag", value)
    with pytest.raises(ParameterError, match=r"body\.inertia must be a number"):
        as_matrix3("body.inertia", value)
    with pytest.raises(ParameterError, match="x must be a number"):
        as_matrix3("x", True)
