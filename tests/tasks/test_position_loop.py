"""PositionLoop.update (offboard/tasks/position_loop.py) written out in floats: the bits of the loop over the axes.

The reference is the previous form, verbatim in its operations (a loop over the axes, builtins ``min`` / ``max``,
the thrust axis from the whole rotation matrix): every (z_ρ, η*) and the integral keep their bits.
"""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.physics.rotations import rotation_matrix
from offboard.tasks.position_loop import PositionGains, PositionLoop, attitude_for_force


def _reference_update(loop, state, t, position, velocity, euler, target, target_velocity, yaw, freeze):
    g = loop.gains
    dt = 0.0 if state["t"] is None else min(max(t - state["t"], 0.0), 0.1)
    state["t"] = t
    acc = [0.0, 0.0, 0.0]
    body_damping = loop.ff / loop.mass
    for i in range(3):
        if i == 2:
            kp, kd, ki = g.kp_z, max(g.kd_z - body_damping, 0.0), g.ki_z
        else:
            kp, kd, ki = g.kp_xy, g.kd_xy, g.ki_xy
        e = float(target[i]) - float(position[i])
        de = float(target_velocity[i]) - float(velocity[i])
        if ki > 0.0 and not freeze[i]:
            lim = g.integral_limit / ki
            state["i"][i] = min(max(state["i"][i] + e * dt, -lim), lim)
        a = kp * e + kd * de + ki * state["i"][i]
        acc[i] = min(max(a, -g.max_accel), g.max_accel)
    m = loop.mass
    force = (m * acc[0], m * acc[1], m * (acc[2] - loop.gravity))
    eta, _ = attitude_for_force(force, yaw, g.max_tilt)
    R = rotation_matrix(euler)
    g1 = (-R[0][2], -R[1][2], -R[2][2])
    zr = force[0] * g1[0] + force[1] * g1[1] + force[2] * g1[2]
    zr += loop.ff * (g1[0] * target_velocity[0] + g1[1] * target_velocity[1] + g1[2] * target_velocity[2])
    return min(max(zr, 0.0), loop.max_thrust), eta


_x = st.floats(-20.0, 20.0)
_v3 = st.tuples(_x, _x, _x)
_ang = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-4.0, 4.0))


@settings(max_examples=80, deadline=None)
@given(ff=st.sampled_from([0.0, 1.7, 40.0]), ki=st.sampled_from([0.0, 0.4]),
       steps=st.lists(st.tuples(_v3, _v3, _ang, _v3, _v3, st.floats(-4.0, 4.0),
                                st.tuples(st.booleans(), st.booleans(), st.booleans()),
                                st.one_of(st.floats(-0.01, 0.02), st.just(0.3))), min_size=1, max_size=20))
def test_update_keeps_the_bits_of_the_loop_over_the_axes(ff, ki, steps):
    gains = PositionGains(ki_xy=ki, ki_z=ki) if ki > 0.0 else PositionGains(ki_xy=0.0, ki_z=0.0)
    loop = PositionLoop(1.5, 9.81, ff, 40.0, gains)
    state = {"t": None, "i": [0.0, 0.0, 0.0]}
    t = 0.0
    for pos, vel, eul, tgt, tv, yaw, freeze, dt in steps:
        t += dt
        want = _reference_update(loop, state, t, pos, vel, eul, tgt, tv, yaw, freeze)
        zr, eta = loop.update(t, pos, vel, eul, tgt, tv, yaw, freeze)
        assert [v.hex() for v in (zr, *eta)] == [float(v).hex() for v in (want[0], *want[1])]
        assert [v.hex() for v in loop.integral] == [v.hex() for v in state["i"]]
        assert all(math.isfinite(v) for v in (zr, *eta))
