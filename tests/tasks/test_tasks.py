"""Outer loops against the plant: hover with thrust-model error, slide on the ceiling, abort, land.

The loop here is the app's control cycle (offboard.flight.cycle with the ideal output adapter, the task and the
real controller of offboard.physics.idapbc) applied to the plant's rigid body (sim.rigid_body), with the tool
contact of sim.contact; the cycle sees the true state (the emulator tests add the MAVLink path).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.config.airframe import load_airframe
from offboard.config.fly import FlyOptions
from offboard.flight.cycle import ControlCycle
from offboard.output.adapters import IdealOutput
from offboard.physics.idapbc import IdaPbcController
from offboard.physics.params import DesiredPhysics, ParameterError
from offboard.physics.rotations import rotation_matrix
from offboard.records.record import CycleRecord
from offboard.tasks.base import TaskInput
from offboard.tasks.hover import HoverTask
from offboard.tasks.land import LandTask
from offboard.tasks.position_loop import PositionLoop, attitude_for_force
from offboard.tasks.slide import SlideParams, SlideTask, _PushState, tip_position
from offboard.telemetry.state import HEARTBEAT, POSITION, WRENCH, Attitude, LocalPosition, TelemetryState, ToolWrench
from offboard.telemetry.wrench import NoWrench, SensorWrench
from sim.contact import ContactParams, FlatCeiling, ToolContact
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams

ROOT = Path(__file__).resolve().parents[2]
AF = load_airframe(ROOT / "config/vehicles/quad_x.toml")
DESIRED = DesiredPhysics(1.0, (1.0, 1.0, 1.0), (16.0, 16.0, 4.0), 2.0, (8.0, 8.0, 4.0))


@given(
    st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-30, -2)),
    st.floats(-math.pi, math.pi),
)
def test_attitude_for_force_points_thrust_along_force(force, yaw):
    eta, tilt = attitude_for_force(force, yaw, max_tilt=1.0)
    R = np.array(rotation_matrix(eta))
    f = np.array(force)
    if tilt < 1.0 - 1e-9:
        np.testing.assert_allclose(-R[:, 2], f / np.linalg.norm(f), atol=1e-9)
    assert abs(math.remainder(eta[2] - yaw, 2 * math.pi)) < 1e-12
    assert math.acos(min(1.0, R[2, 2])) <= 1.0 + 1e-9


def test_attitude_for_force_signs_and_tilt_limit():
    (phi, theta, _), _ = attitude_for_force((2.0, 0.0, -9.81), 0.0, 0.5)
    assert theta < 0 and abs(phi) < 1e-12  # accelerate north: nose down
    (phi, theta, _), _ = attitude_for_force((0.0, 2.0, -9.81), 0.0, 0.5)
    assert phi > 0  # accelerate east: right side down
    _, tilt = attitude_for_force((50.0, 0.0, -9.81), 0.0, 0.3)
    assert tilt == pytest.approx(0.3)
    eta, _ = attitude_for_force((1.0, 0.0, 5.0), 0.2, 0.3)  # downward force: stay level
    assert eta[:2] == (0.0, 0.0)


class Harness:
    """The app's control cycle (ideal output adapter) + task + rigid body at 250 Hz, optional ground at home_z = 0
    and a tool contact (its force/torque sensor fed to the law when ``sensor``, else only read for contact)."""

    def __init__(self, task_factory, thrust_error=1.0, start=(0.0, 0.0, 0.0), contact=None, sensor=True,
                 desired=DESIRED):
        self.ctrl = IdaPbcController(AF.vehicle_params(), desired)
        self.loop = PositionLoop(AF.mass, AF.gravity, AF.mass * desired.damping_thrust / desired.mass,
                                 4 * AF.max_thrust)
        self.task = task_factory(self.loop)
        # what the app would command: its ControlCycle, with the task started and the app's default tilt limit
        wrench = SensorWrench() if sensor and contact is not None else NoWrench()
        self.cycle = ControlCycle(self.ctrl, IdealOutput(), wrench, max_tilt=FlyOptions.max_tilt,
                                  tool_offset=contact.params.tool_offset if contact is not None else (0.0, 0.0, 0.0),
                                  position_name="simulated position")
        self.cycle.task = self.task
        self.cycle.start_task()
        self.state = TelemetryState({POSITION: 0.004, HEARTBEAT: 1.0, WRENCH: 0.004})
        self.body = RigidBody(RigidBodyParams.from_airframe(AF), BodyState.from_euler(start))
        self.thrust_error = thrust_error
        self.contact = contact
        self.t = 0.0
        self.log = []

    def run(self, seconds, dt=0.004, stop_when_done=True):
        out = None
        state = self.state
        for _ in range(round(seconds / dt)):
            s = self.body.state
            if self.contact is not None:
                self.cycle.tool_offset = self.contact.params.tool_offset
                r = self.contact.reading(s.position, s.velocity, s.quaternion, s.rates)
                state.wrench = ToolWrench(self.t, r.force_tip_body, (0.0, 0.0, 0.0))  # the sensor, at the tip
                state.stamp(WRENCH, self.t)
            state.position = LocalPosition(self.t, s.position, s.velocity)
            state.stamp(POSITION, self.t)
            state.stamp(HEARTBEAT, self.t)
            state.landed = s.position[2] >= -1e-3 and abs(s.velocity[2]) < 0.05
            eta = s.euler()
            out = self.cycle.step(Attitude(self.t, eta, s.rates), state)
            assert isinstance(out, CycleRecord), f"the cycle answered {out!r} at t = {self.t:.3f} s"
            self.log.append((self.t, s.position, s.velocity, eta, out))
            sp = out.setpoint  # (ρ [N], τ̄ [N m]) of the ideal adapter: what the app would command
            self.body.step(dt, max(0.0, sp[0] * self.thrust_error), (sp[1], sp[2], sp[3]), self.contact)
            self._ground()
            self.t += dt
            if stop_when_done and out.done:
                break
        return out

    def _ground(self):
        s = self.body.state
        if s.position[2] > 0.0:
            self.body.state = BodyState((s.position[0], s.position[1], 0.0),
                                        (0.0, 0.0, min(0.0, s.velocity[2])), s.quaternion, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("thrust_error", [0.93, 1.0, 1.06])
def test_hover_takes_off_and_holds_without_offset_despite_thrust_model_error(thrust_error):
    h = Harness(lambda lp: HoverTask(lp, home_z=0.0, altitude=2.0, duration=10.0), thrust_error)
    out = h.run(40.0)
    assert out.done and out.reason == "complete"
    assert h.task.took_off
    tail = [row for row in h.log if row[0] > h.log[-1][0] - 8.0]
    err = max(math.dist(p, (0.0, 0.0, -2.0)) for _, p, _, _, _ in tail)
    assert err < 0.02, f"position error {err:.3f} m with thrust error {thrust_error}"
    # the climb never overshoots much and never tilts hard
    assert min(p[2] for _, p, _, _, _ in h.log) > -2.3
    assert max(abs(e[0]) + abs(e[1]) for _, _, _, e, _ in h.log) < 0.1


def test_hover_holds_given_position_and_yaw_in_air():
    h = Harness(lambda lp: HoverTask(lp, target=(1.0, -0.5, -3.0), yaw=0.5, duration=5.0), start=(0, 0, -2.0))
    h.run(30.0)
    _, p, _, eta, out = h.log[-1]
    assert out.done and not h.task.took_off
    assert math.dist(p, (1.0, -0.5, -3.0)) < 0.05
    assert abs(eta[2] - 0.5) < math.radians(2)


def test_hover_rejects_bad_altitude():
    with pytest.raises(ParameterError, match="altitude"):
        HoverTask(PositionLoop(1, 9.81, 2, 20), altitude=-1)


SLIDE = SlideParams(ceiling_height=1.5, slide_speed=0.3, slide_length=1.0)


def _slide_harness(ceiling_z, sensor=True, params=SLIDE):
    contact = None
    if ceiling_z is not None:
        contact = ToolContact(ContactParams(tool_offset=params.tool_offset), FlatCeiling(ceiling_z))
    return Harness(lambda lp: SlideTask(lp, params, home_z=0.0), contact=contact, sensor=sensor)


def test_slide_keeps_contact_and_slides_within_speed_and_length():
    h = _slide_harness(-1.5)
    out = h.run(60.0)
    assert out.done and out.reason == "complete", out
    phases = [row[4].phase for row in h.log]
    assert "slide" in phases
    contact_rows = [row for row in h.log if row[4].phase in ("slide", "stop")]
    # in contact throughout the slide: the tip stays within 5 mm of the ceiling, never more than 2 cm through
    gaps = [tip_position(p, e, SLIDE.tool_offset)[2] + 1.5 for _, p, _, e, _ in contact_rows]
    assert max(gaps) < 0.005 and min(gaps) > -0.02
    assert all(row[4].in_contact for row in contact_rows)
    vx = [v[0] for _, _, v, _, _ in contact_rows]
    assert max(vx) <= 0.5
    assert max(vx) <= 1.2 * SLIDE.slide_speed
    assert h.task.slid == pytest.approx(SLIDE.slide_length, abs=0.15)
    # released and holding below the ceiling at the end
    assert tip_position(h.log[-1][1], h.log[-1][3], SLIDE.tool_offset)[2] > -1.5 + 0.15


def test_slide_without_ceiling_aborts_to_hold():
    h = _slide_harness(None)
    out = h.run(40.0)
    assert out.done and out.reason.startswith("abort: no contact")
    tip_z = min(tip_position(p, e, SLIDE.tool_offset)[2] for _, p, _, e, _ in h.log)
    assert tip_z > -1.5 - SLIDE.abort_distance - 0.05  # never climbed far past the expected ceiling


def test_slide_contact_loss_aborts():
    h = _slide_harness(-1.5)
    # run until sliding, then remove the ceiling
    while h.task.phase != "slide" and h.t < 40:
        h.run(0.1, stop_when_done=False)
    assert h.task.phase == "slide"
    h.contact = ToolContact(ContactParams(tool_offset=SLIDE.tool_offset), FlatCeiling(-10.0))
    t_cut = h.t
    out = h.run(5.0)
    assert out.done and "contact lost" in out.reason
    assert SLIDE.contact_loss_timeout < h.t - t_cut < SLIDE.contact_loss_timeout + 0.1


@pytest.mark.parametrize("phase", ["push", "stop"])
def test_slide_running_away_in_contact_aborts_in_every_phase(phase):
    """The x-speed bound holds in push and stop as in slide: a body running off in x aborts to the hold."""
    h = _slide_harness(-1.5)
    while h.task.phase != phase and h.t < 60:
        h.run(0.004, stop_when_done=False)
    assert h.task.phase == phase
    s = h.body.state
    h.body.state = BodyState(s.position, (1.5, 0.0, s.velocity[2]), s.quaternion, s.rates)  # kicked along +x
    out = h.run(1.0)
    assert out.done and out.reason.startswith("abort: x speed +") and f"in {phase} beyond the bound" in out.reason
    assert h.task.phase == "hold"


def test_slide_that_does_not_stop_aborts_past_its_overrun():
    p = SlideParams(ceiling_height=1.5, slide_speed=0.3, slide_length=0.3, overrun=0.05, max_slide_speed=2.0)
    task = SlideTask(PositionLoop(AF.mass, AF.gravity, 1.0, 4 * AF.max_thrust), p, home_z=0.0)
    task.update(TaskInput(t=0.0, position=(0.0, 0.0, -1.2), velocity=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                          contact_force=2.0))  # starts the task (goto), then: as if it were stopping after a slide
    task.phase, task._t_phase, task._seen.last = "stop", 0.0, 0.0
    inp = TaskInput(t=0.1, position=(0.4, 0.0, -1.2), velocity=(0.3, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                    contact_force=2.0)
    out = task.update(inp)
    assert out.done and "past the slide length 0.3 m by more than 0.05 m" in out.reason


@pytest.mark.parametrize(("x_end", "done"), [(0.05, True), (0.21, False)])
def test_a_stop_brought_forward_by_a_fast_run_ends_short_in_an_abort_not_complete(x_end, done):
    """0.3 m at 0.3 m/s with a 0.3 s lead: a stop begun at the nominal speed starts at 0.21 m. A run at 1 m/s in
    contact starts it at 0.02 m; a stop that then ends short of 0.21 m is an abort naming it, one past it a release
    (seen in a fault cell: a slide of 0.3 m reported complete after 0.02 m)."""
    p = SlideParams(ceiling_height=1.5, slide_speed=0.3, slide_length=0.3, stop_lead=0.3, max_slide_speed=2.0)
    task = SlideTask(PositionLoop(AF.mass, AF.gravity, 1.0, 4 * AF.max_thrust), p, home_z=0.0)
    task.update(TaskInput(t=0.0, position=(0.0, 0.0, -1.2), velocity=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                          contact_force=2.0))
    task.phase, task._t_phase, task._seen.last = "slide", 0.0, 0.0
    task._push_state = _PushState(x_start=0.0, y_hold=0.0)
    task.update(TaskInput(t=0.1, position=(0.02, 0.0, -1.2), velocity=(1.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                          contact_force=2.0))
    assert task.phase == "stop"  # 0.02 + 0.3 s x 1 m/s >= 0.3 m
    for k in range(1, 17):  # 1.6 s of the stop, in contact, at rest at x_end
        out = task.update(TaskInput(t=0.1 + 0.1 * k, position=(x_end, 0.0, -1.2), velocity=(0.0, 0.0, 0.0),
                                    euler=(0.0, 0.0, 0.0), contact_force=2.0))
    assert out.done == done
    if done:
        assert "stopped after 0.05 m of the slide length 0.3 m" in out.reason and task.phase == "hold"
    else:
        assert task.phase == "release"


@pytest.mark.parametrize(("lead", "x_stop"), [(0.5, 0.85), (1.0, 0.70)])
def test_slide_stop_starts_stop_lead_times_the_speed_before_the_length(lead, x_stop):
    """At 0.3 m/s the stop starts at slide_length − stop_lead × 0.3 m/s, not later and not earlier."""
    p = SlideParams(ceiling_height=1.5, slide_speed=0.3, slide_length=1.0, stop_lead=lead)
    task = SlideTask(PositionLoop(AF.mass, AF.gravity, 1.0, 4 * AF.max_thrust), p, home_z=0.0)
    task.update(TaskInput(t=0.0, position=(0.0, 0.0, -1.2), velocity=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                          contact_force=2.0))
    task.phase, task._t_phase, task._seen.last = "slide", 0.0, 0.0
    task._push_state = _PushState(x_start=0.0, y_hold=0.0)  # as set at first contact, at x = 0
    for k, x in enumerate((x_stop - 0.02, x_stop + 0.001)):
        task.update(TaskInput(t=0.1 * (k + 1), position=(x, 0.0, -1.2), velocity=(0.3, 0.0, 0.0),
                              euler=(0.0, 0.0, 0.0), contact_force=2.0))
        assert task.phase == ("slide" if k == 0 else "stop"), (x, task.phase)
    with pytest.raises(ParameterError, match="stop_lead"):
        SlideParams(stop_lead=-1.0)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, -0.8, math.pi])
def test_slide_tilts_along_the_heading_the_body_has(yaw):
    """In contact the speed loop's world-x demand is a tilt in the body's *actual* heading frame: with the body
    turned by ``yaw`` (ψ* still 0) the thrust still leans towards world +x, and the y hold asks no x tilt."""
    p = SlideParams(ceiling_height=1.5, slide_speed=0.3, pitch_integral=0.0)
    task = SlideTask(PositionLoop(AF.mass, AF.gravity, 1.0, 4 * AF.max_thrust), p, home_z=0.0, yaw=0.0)
    task.update(TaskInput(t=0.0, position=(0.0, 0.0, -1.2), velocity=(0.0, 0.0, 0.0), euler=(0.0, 0.0, yaw),
                          contact_force=2.0))
    task.phase, task._t_phase, task._seen.last = "slide", 0.0, 0.0
    task._push_state = _PushState(x_start=0.0, y_hold=0.0)
    out = task.update(TaskInput(t=0.004, position=(0.1, 0.0, -1.2), velocity=(0.0, 0.0, 0.0),
                                euler=(0.0, 0.0, yaw), contact_force=2.0))  # at rest: accelerate along +x
    phi, theta, psi = out.attitude
    assert psi == 0.0  # the heading asked for is unchanged
    # the thrust direction −R(φ, θ, ψ_body) e3 in world NED: its horizontal part points at +x
    R = rotation_matrix((phi, theta, yaw))
    lean = (-R[0][2], -R[1][2])
    assert lean[0] > 0.005 and abs(lean[1]) < 1e-3 * lean[0], (yaw, lean)  # to the decomposition's 2nd order


def test_slide_y_hold_gain_scales_the_contact_roll():
    """``y_hold_gain`` scales the y hold's demand in contact: half the gain, half the roll (small angles)."""
    rolls = {}
    for gain in (1.0, 0.5, 0.0):
        p = SlideParams(ceiling_height=1.5, y_hold_gain=gain)
        task = SlideTask(PositionLoop(AF.mass, AF.gravity, 1.0, 4 * AF.max_thrust), p, home_z=0.0, yaw=0.0)
        task.update(TaskInput(t=0.0, position=(0.0, 0.0, -1.2), velocity=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                              contact_force=2.0))
        task.phase, task._t_phase, task._seen.last = "push", 0.0, 0.0
        task._push_state = _PushState(x_start=0.0, y_hold=0.0)
        out = task.update(TaskInput(t=0.004, position=(0.0, 0.05, -1.2), velocity=(0.0, 0.1, 0.0),
                                    euler=(0.0, 0.0, 0.0), contact_force=2.0))  # off the hold line, drifting
        rolls[gain] = out.attitude[0]
    assert rolls[1.0] < -1e-3 and rolls[0.0] == 0.0
    assert rolls[0.5] == pytest.approx(0.5 * rolls[1.0], rel=1e-3)
    with pytest.raises(ParameterError, match="y_hold_gain"):
        SlideParams(y_hold_gain=1.5)


def test_slide_params_validation():
    with pytest.raises(ParameterError, match="slide_speed"):
        SlideParams(slide_speed=0.8)
    with pytest.raises(ParameterError, match="tool_offset"):
        SlideParams(tool_offset=(0.2, 0.0, 0.1))


def test_land_descends_and_cuts_thrust():
    h = Harness(lambda lp: LandTask(lp, home_z=0.0, speed=0.5), start=(0.0, 0.0, -2.0))
    out = h.run(20.0)
    assert out.done and out.reason == "landed"
    assert out.z[0] == 0.0
    _, p, _, _, _ = h.log[-1]
    assert p[2] > -0.01
    assert max(row[2][2] for row in h.log) < 1.0  # touch-down speed bounded


