"""Tests of the quaternion rigid body (sim.rigid_body)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.config.airframe import load_airframe
from offboard.physics.params import ParameterError
from offboard.physics.rotations import quat_to_rotation
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams

ROOT = Path(__file__).resolve().parents[2]
J_FULL = ((0.03, 0.002, -0.001), (0.002, 0.025, 0.0015), (-0.001, 0.0015, 0.04))


def test_params_from_airframe_and_validation():
    af = load_airframe(ROOT / "config/vehicles/quad_x.toml")
    p = RigidBodyParams.from_airframe(af)
    assert p.mass == af.mass and p.inertia == af.inertia and p.drag == af.drag
    assert RigidBodyParams.from_airframe(af, drag=(0, 0, 0)).drag == (0.0, 0.0, 0.0)
    with pytest.raises(ParameterError, match="drag"):
        RigidBodyParams(1.0, (0.02, 0.02, 0.03), drag=(0.5, -0.1, 0.5))
    with pytest.raises(ParameterError, match="mass"):
        RigidBodyParams(0.0, (0.02, 0.02, 0.03))
    with pytest.raises(ParameterError, match="positive definite"):
        RigidBodyParams(1.0, (0.02, -0.02, 0.03))


def test_state_validation_and_euler_roundtrip():
    s = BodyState(quaternion=(2.0, 0.0, 0.0, 0.0))
    assert s.quaternion == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="quaternion"):
        BodyState(quaternion=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="position"):
        BodyState(position=(0.0, float("nan"), 0.0))
    eta = (0.3, -0.4, 2.5)
    assert np.allclose(BodyState.from_euler(euler=eta).euler(), eta, atol=1e-12)


def test_gravity_fall_matches_half_g_t_squared():
    p = RigidBodyParams(1.3, (0.02, 0.02, 0.03), gravity=9.81)
    rb = RigidBody(p)
    for _ in range(1000):
        rb.step(0.002, 0.0, (0.0, 0.0, 0.0))
    t = rb.time
    assert t == pytest.approx(2.0, abs=1e-9)
    s = rb.state
    assert s.position[2] == pytest.approx(0.5 * 9.81 * t * t, rel=1e-12)
    assert s.velocity[2] == pytest.approx(9.81 * t, rel=1e-12)
    assert abs(s.position[0]) < 1e-15 and abs(s.position[1]) < 1e-15


def test_linear_drag_matches_exponential_approach():
    m, c, g = 1.0, 0.5, 9.81
    rb = RigidBody(RigidBodyParams(m, (0.02, 0.02, 0.03), drag=(c, c, c), gravity=g),
                   BodyState(velocity=(2.0, 0.0, 0.0)))
    for _ in range(2000):
        rb.step(0.001, 0.0, (0.0, 0.0, 0.0))
    t = rb.time
    vz = m * g / c * (1.0 - math.exp(-c * t / m))
    assert rb.state.velocity[2] == pytest.approx(vz, rel=1e-10)
    assert rb.state.velocity[0] == pytest.approx(2.0 * math.exp(-c * t / m), rel=1e-10)


def test_hover_thrust_keeps_level_body_at_rest_and_tilted_thrust_pushes_forward():
    p = RigidBodyParams(1.0, (0.025, 0.025, 0.03), drag=(0.5, 0.5, 0.5))
    rb = RigidBody(p)
    for _ in range(500):
        rb.step(0.002, 9.81, (0.0, 0.0, 0.0))
    assert max(abs(x) for x in rb.flat[:6]) < 1e-12
    # Nose down (θ < 0): the thrust along −z_b has a +x (north) component.
    rb = RigidBody(p, BodyState.from_euler(euler=(0.0, -0.2, 0.0)))
    a, alpha = rb.acceleration(10.0, (0.0, 0.0, 0.0))
    assert a == pytest.approx((10.0 * math.sin(0.2), 0.0, 9.81 - 10.0 * math.cos(0.2)), abs=1e-12)
    assert alpha == (0.0, 0.0, 0.0)
    rb.step(0.01, 10.0, (0.0, 0.0, 0.0))
    assert rb.state.velocity[0] > 0.0


def test_free_rotation_conserves_energy_and_angular_momentum():
    rb = RigidBody(RigidBodyParams(1.0, J_FULL), BodyState.from_euler(euler=(0.2, 0.1, -0.5), rates=(3.0, -2.0, 5.0)))
    e0 = rb.kinetic_energy()
    h0 = np.array(rb.angular_momentum_world())
    for _ in range(2000):
        rb.step(0.001, 0.0, (0.0, 0.0, 0.0))
    # Translation is a free fall: remove its energy from the check.
    s = rb.state
    rot_energy = rb.kinetic_energy() - 0.5 * np.dot(s.velocity, s.velocity)
    assert rot_energy == pytest.approx(e0, rel=1e-8)
    assert np.allclose(rb.angular_momentum_world(), h0, rtol=0, atol=1e-9 * np.linalg.norm(h0))
    # The rates actually changed (a non-trivial tumble), so the check means something.
    assert np.linalg.norm(np.array(s.rates) - (3.0, -2.0, 5.0)) > 0.1


def test_constant_body_torque_about_principal_axis():
    rb = RigidBody(RigidBodyParams(1.0, (0.02, 0.03, 0.04)))
    for _ in range(100):
        rb.step(0.005, 0.0, (0.01, 0.0, 0.0))
    t = rb.time
    phi, theta, psi = rb.state.euler()
    assert phi == pytest.approx(0.5 * 0.01 / 0.02 * t * t, rel=1e-9)
    assert abs(theta) < 1e-12 and abs(psi) < 1e-12
    assert rb.state.rates[0] == pytest.approx(0.01 / 0.02 * t, rel=1e-12)


def test_wrench_is_evaluated_at_every_stage():
    """A spring force −k x as a state-dependent wrench: RK4 with stage evaluation is 4th order accurate."""
    k, m = 40.0, 2.0
    p = RigidBodyParams(m, (0.02, 0.02, 0.03), gravity=9.81)

    def spring(t, pos, vel, quat, rates):
        return (-k * pos[0], 0.0, -m * 9.81), (0.0, 0.0, 0.0)

    rb = RigidBody(p, BodyState(position=(0.1, 0.0, 0.0)))
    for _ in range(1000):
        rb.step(0.002, 0.0, (0.0, 0.0, 0.0), spring)
    w = math.sqrt(k / m)
    assert rb.state.position[0] == pytest.approx(0.1 * math.cos(w * rb.time), abs=1e-9)
    assert abs(rb.state.position[2]) < 1e-12


def test_time_varying_wrench_receives_stage_times():
    seen = []

    def wrench(t, pos, vel, quat, rates):
        seen.append(t)
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)

    rb = RigidBody(RigidBodyParams(1.0, (0.02, 0.02, 0.03)), time=1.0)
    rb.step(0.1, 0.0, (0.0, 0.0, 0.0), wrench)
    assert seen == pytest.approx([1.0, 1.05, 1.05, 1.1])
    assert rb.time == pytest.approx(1.1)


def test_step_controlled_with_constant_control_equals_step():
    p = RigidBodyParams(1.0, J_FULL, drag=(0.5, 0.4, 0.3))
    s0 = BodyState.from_euler(velocity=(1.0, -0.5, 0.2), euler=(0.1, 0.2, 0.3), rates=(0.5, -0.2, 0.1))
    a, b = RigidBody(p, s0), RigidBody(p, s0)
    for _ in range(50):
        a.step(0.01, 8.0, (0.01, -0.02, 0.003))
        b.step_controlled(0.01, lambda t, x, v, q, w, f, e: (8.0, (0.01, -0.02, 0.003)))
    assert a.flat == b.flat


def test_non_finite_state_raises():
    rb = RigidBody(RigidBodyParams(1.0, (0.02, 0.02, 0.03)))
    with pytest.raises(FloatingPointError):
        rb.step(0.01, float("inf"), (0.0, 0.0, 0.0))


@given(
    rates=st.tuples(*[st.floats(-20, 20)] * 3),
    torque=st.tuples(*[st.floats(-1, 1)] * 3),
    euler=st.tuples(st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3, 3)),
)
def test_quaternion_stays_unit_and_matches_rotation(rates, torque, euler):
    rb = RigidBody(RigidBodyParams(1.0, J_FULL), BodyState.from_euler(euler=euler, rates=rates))
    for _ in range(200):
        rb.step(0.002, 5.0, torque)
    q = rb.flat[6:10]
    assert abs(math.fsum(x * x for x in q) - 1.0) < 1e-14
    R = np.array(quat_to_rotation(q))
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-13)


def _random_states(n: int, seed: int = 7):
    """States near a floor at z = 0 (above, on and below it), some rates and torques exactly ±0.0."""
    import random

    rng = random.Random(seed)
    for _ in range(n):
        s = [rng.uniform(-1, 1), rng.uniform(-1, 1), rng.choice([rng.uniform(-0.05, 0.05), 0.0, -0.0, -1.0])]
        s += [rng.gauss(0, 1) for _ in range(3)]
        q = [rng.gauss(0, 1) for _ in range(4)]
        nq = math.sqrt(sum(x * x for x in q))
        s += [x / nq for x in q]
        s += [rng.choice([rng.gauss(0, 2), 0.0, -0.0]) for _ in range(3)]
        yield tuple(s), rng.uniform(0.0, 20.0), [rng.choice([rng.gauss(0, 0.3), 0.0, -0.0]) for _ in range(3)]


def test_the_diagonal_inertia_path_and_the_floor_skip_give_the_general_steps_bit_for_bit():
    """A diagonal J steps without its zero products, and stages above the floor skip its call (Ground.free_z): the
    new state must be that of the general RK4 evaluating the floor at every stage, to the last bit."""
    from sim.ground import Ground
    from sim.rigid_body import _rk4_held, _rk4_held_diag, flat_wrench

    ground = Ground()
    flat, free = flat_wrench(ground)
    assert free == (-math.inf, 0.0)
    body = RigidBody(RigidBodyParams(mass=1.2, inertia=(0.025, 0.027, 0.03), drag=(0.5, 0.5, 0.5)))
    c = body._c
    assert body._rk4 is _rk4_held_diag
    assert RigidBody(RigidBodyParams(mass=1.0, inertia=[[0.02, 0.001, 0], [0.001, 0.02, 0], [0, 0, 0.03]]))._rk4 \
        is _rk4_held
    for s, rho, (u0, u1, u2) in _random_states(3000):
        ref = _rk4_held(c, s, 2.0, 1e-3, rho, u0, u1, u2, flat, None)  # the floor called at every stage
        for fn in (_rk4_held, _rk4_held_diag):
            got = fn(c, s, 2.0, 1e-3, rho, u0, u1, u2, flat, None, free)
            assert [x.hex() for x in got] == [x.hex() for x in ref], (fn.__name__, s)


def _floor_body() -> tuple[RigidBody, object]:
    from sim.ground import Ground
    from sim.wrenches import angular_damping, sum_wrenches

    wrench = sum_wrenches(Ground(), angular_damping((0.025, 0.025, 0.025)))
    return RigidBody(RigidBodyParams(1.0, (0.025, 0.025, 0.03), drag=(0.5, 0.5, 0.5)),
                     BodyState(position=(0.0, 0.0, 0.01))), wrench


def test_a_body_at_rest_skips_the_steps_that_would_give_its_state_back_bit_for_bit():
    """Dropped on the floor it comes to rest (a fixed point of the step); from there the step is skipped (the
    wrench does not depend on time) and every state and clock value is the full RK4's, to the last bit, through
    the rest, the motors spinning up, a thrust of -0.0 against +0.0 and a state set from outside."""
    from sim import rigid_body

    body, wrench = _floor_body()
    ref, _ = _floor_body()
    calls = []
    real = body._rk4

    def counting(*a):
        calls.append(1)
        return real(*a)

    body._rk4 = counting
    plan = [(0.0, (0.0, 0.0, 0.0))] * 3000 + [(-0.0, (0.0, -0.0, 0.0))] * 5 + [(0.0, (0.0, 0.0, 0.0))] * 500 \
        + [(4.0, (0.0, 0.0, 0.0))] * 50 + [(0.0, (0.0, 0.0, 0.0))] * 2000
    for i, (rho, tau) in enumerate(plan):
        if i == 5000:  # a state set from outside ends the rest
            body.state = ref.state = BodyState(position=(0.0, 0.0, 0.002))
        body.step(1e-3, rho, tau, wrench)
        ref._rest = None  # the reference never skips
        ref.step(1e-3, rho, tau, wrench)
        assert [x.hex() for x in body.flat] == [x.hex() for x in ref.flat], i
        assert body.time.hex() == ref.time.hex(), i
    assert rigid_body.time_invariant(wrench) and rigid_body.time_invariant(None)
    assert 500 < len(calls) < len(plan) // 2, len(calls)  # it came to rest, and skipped most of the steps


def test_a_wrench_that_may_depend_on_time_is_never_skipped():
    """A callable without ``time_invariant`` (a scripted load) is stepped every time, even at a fixed point."""
    from sim.rigid_body import time_invariant
    from sim.wrenches import WrenchPulse, sum_wrenches

    body, floor = _floor_body()
    pulse = WrenchPulse(start=10.0, duration=1.0)
    wrench = sum_wrenches(floor, pulse)
    assert not time_invariant(pulse) and not time_invariant(wrench) and not time_invariant(lambda *a: None)
    calls = []
    real = body._rk4
    body._rk4 = lambda *a: (calls.append(1), real(*a))[1]
    for _ in range(3000):
        body.step(1e-3, 0.0, (0.0, 0.0, 0.0), wrench)
    assert len(calls) == 3000
