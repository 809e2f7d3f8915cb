"""Tests of the tool-tip / ceiling contact (sim.contact), paper eqs. (44)–(46)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.physics.params import ParameterError
from offboard.physics.rotations import quat_from_euler, quat_to_rotation
from sim.contact import ContactParams, FlatCeiling, RoughCeiling, ToolContact
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams

LEVEL = (1.0, 0.0, 0.0, 0.0)
D = (0.2, 0.0, -0.2)


def test_no_force_out_of_contact():
    c = ToolContact(ContactParams(), FlatCeiling(-0.2))
    # Level at z = 0: the tip is at z = −0.2 (on the plane); 1 mm lower it is out of contact.
    f, tau = c(0.0, (0.0, 0.0, 0.001), (1.0, 0.0, -1.0), LEVEL, (0.0, 0.0, 0.0))
    assert f == (0.0, 0.0, 0.0) and tau == (0.0, 0.0, 0.0)
    r = c.reading((0.0, 0.0, 0.001), (1.0, 0.0, -1.0), LEVEL, (0.0, 0.0, 0.0))
    assert not r.in_contact and r.penetration == 0.0 and r.gap == pytest.approx(0.001)


def test_reaction_force_sign_and_magnitude_eq44():
    c = ToolContact(ContactParams(stiffness=2000.0, friction=0.1), FlatCeiling(-0.2))
    # CoG 1 mm up (z = −0.001): the tip is 1 mm inside the ceiling.
    r = c.reading((0.0, 0.0, -0.001), (0.0, 0.0, 0.0), LEVEL, (0.0, 0.0, 0.0))
    assert r.in_contact
    assert r.penetration == pytest.approx(0.001)
    assert r.force_world == pytest.approx((0.0, 0.0, 2.0))  # downward (+z NED), k_wall * 1 mm
    # (46) for a level body: τ = d × f = (0.2, 0, −0.2) × (0, 0, 2) = (0, −0.4, 0): nose down.
    assert r.torque_body == pytest.approx((0.0, -0.4, 0.0))


def test_friction_opposes_tip_velocity_eq45():
    c = ToolContact(ContactParams(friction=0.1), FlatCeiling(-0.2))
    f, _ = c(0.0, (0.0, 0.0, -0.001), (2.0, 0.0, 0.0), LEVEL, (0.0, 0.0, 0.0))
    assert f[0] == pytest.approx(-0.2)
    # Pitching up at 1 rad/s moves the tip (0.2, 0, −0.2) with ω × d = (0,1,0) × d = (−0.2, 0, −0.2):
    # its x velocity is 2 − 0.2 = 1.8 m/s. The 'cog' variant ignores the rotation (paper's q̇₁).
    f, _ = c(0.0, (0.0, 0.0, -0.001), (2.0, 0.0, 0.0), LEVEL, (0.0, 1.0, 0.0))
    assert f[0] == pytest.approx(-0.18)
    cog = ToolContact(ContactParams(friction=0.1, friction_velocity="cog"), FlatCeiling(-0.2))
    f, _ = cog(0.0, (0.0, 0.0, -0.001), (2.0, 0.0, 0.0), LEVEL, (0.0, 1.0, 0.0))
    assert f[0] == pytest.approx(-0.2)


@given(
    euler=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-3.0, 3.0)),
    vel=st.tuples(*[st.floats(-3, 3)] * 3),
    rates=st.tuples(*[st.floats(-3, 3)] * 3),
    depth=st.floats(1e-4, 0.05),
)
def test_wrench_mapping_eq46_matches_numpy(euler, vel, rates, depth):
    ceiling = RoughCeiling(-0.2, bulge_x=0.1, dent_x=1.5, half_width=0.4)
    c = ToolContact(ContactParams(tool_offset=(0.2, 0.05, -0.2)), ceiling)
    q = quat_from_euler(euler)
    R = np.array(quat_to_rotation(q))
    d = np.array((0.2, 0.05, -0.2))
    tip_x = (R @ d)[0]
    tip_z_at_origin = (R @ d)[2]
    pos = (0.0, 0.0, ceiling(tip_x) - depth - tip_z_at_origin)  # tip `depth` inside the ceiling
    f, tau = c(0.0, pos, vel, q, rates)
    tip_v = np.array(vel) + R @ np.cross(rates, d)
    expect_f = np.array([-0.1 * tip_v[0], 0.0, 2000.0 * depth])
    assert np.allclose(f, expect_f, rtol=1e-9, atol=1e-9)
    assert np.allclose(tau, np.cross(d, R.T @ expect_f), rtol=1e-9, atol=1e-9)
    r = c.reading(pos, vel, q, rates)
    assert r.penetration == pytest.approx(depth, rel=1e-9)
    assert np.allclose(r.force_tip_body, R.T @ expect_f, atol=1e-9)
    assert np.allclose(r.tip_velocity, tip_v, atol=1e-12)
    assert c.tip_z(pos, q) == pytest.approx(r.tip_position[2], abs=1e-15)


def test_rough_ceiling_profile():
    c = RoughCeiling(height=-0.2, bulge_x=2.0, dent_x=5.0, amplitude=0.03, half_width=0.5)
    assert c(0.0) == -0.2 and c(3.5) == -0.2 and c(8.0) == -0.2
    assert c(2.0) == pytest.approx(-0.17)  # bulge: 3 cm towards the vehicle (larger z in NED)
    assert c(5.0) == pytest.approx(-0.23)  # dent: 3 cm away
    xs = np.linspace(1.0, 6.0, 5001)
    zs = np.array([c(x) for x in xs])
    assert np.max(np.abs(np.diff(zs))) < 0.03 * np.pi / 2 / 0.5 * 1e-3 * 1.01  # continuous, bounded slope
    with pytest.raises(ParameterError, match="overlap"):
        RoughCeiling(bulge_x=2.0, dent_x=2.5, half_width=0.5)


def test_parameter_validation():
    with pytest.raises(ParameterError, match="k_wall"):
        ContactParams(stiffness=-1.0)
    with pytest.raises(ParameterError, match="friction_velocity"):
        ContactParams(friction_velocity="proxy")


def test_tool_pressed_on_ceiling_comes_to_rest_with_force_balance():
    """A level body pushed up by 2 m g against the ceiling, with a torque holding it level: f_z = m g."""
    p = RigidBodyParams(1.0, (0.025, 0.025, 0.03), drag=(0.5, 0.5, 0.5))
    contact = ToolContact(ContactParams(), FlatCeiling(-0.2))
    rb = RigidBody(p, BodyState(position=(0.0, 0.0, 0.01)))
    for _ in range(4000):
        s = rb.flat
        # The thrust pushes the tip into the ceiling (damped bounce); a feed-forward cancels the contact's
        # nose-down torque d x f = (0, -0.2 m g, 0) and a PD keeps the pitch level.
        rb.step(0.001, 2 * 9.81 + 5.0 * s[5], (0.0, 0.2 * 9.81 - 4.0 * s[8] - 0.2 * s[11], 0.0), contact)
    r = contact.reading(*(rb.flat[0:3], rb.flat[3:6], rb.flat[6:10], rb.flat[10:13]))
    assert r.in_contact
    assert r.force_world[2] == pytest.approx(9.81, rel=1e-3)
    assert r.penetration == pytest.approx(9.81 / 2000.0, rel=1e-3)
