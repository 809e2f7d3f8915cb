"""offboard.flight.cycle: the one control cycle, pure (no event loop, no socket): pre-checks, wrench sources, tasks,
the law, the Euler guard band, the output adapters, the NaN/Inf guard and the record (the CSV's schema)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.config.airframe import load_airframe
from offboard.flight.cycle import ControlCycle, Failsafe, tilt_of
from offboard.output.actuator import ActuatorMixer
from offboard.output.adapters import ActuatorOutput, IdealOutput, RatesOutput, Setpoint
from offboard.output.rates import PiRateSetpoint, RateSetpointModel
from offboard.output.thrust import SetpointError, ThrustModel
from offboard.physics.idapbc import ControllerInputError, IdaPbcController
from offboard.physics.observer import ObserverParams
from offboard.physics.params import DesiredPhysics
from offboard.physics.rotations import rotation_matrix
from offboard.records.record import CSV_COLUMNS, CycleRecord
from offboard.tasks.base import TaskInput, TaskOutput
from offboard.tasks.fixed import FixedInputTask
from offboard.telemetry.state import (
    ATTITUDE,
    HEARTBEAT,
    POSITION,
    WRENCH,
    Attitude,
    LocalPosition,
    TelemetryState,
    ToolWrench,
    tool_wrench_to_cog,
)
from offboard.telemetry.wrench import NoWrench, ObserverWrench, SensorWrench
from tests.physics.strategies import vec3

ROOT = Path(__file__).resolve().parents[2]
AF = load_airframe(ROOT / "config/vehicles/quad_x.toml")
VEHICLE = AF.vehicle_params()
DESIRED = DesiredPhysics(1.0, (1.0, 1.0, 1.0), (4.0, 4.0, 2.0), 8.0, (5.0, 5.0, 5.0), (0.0, 0.0, 0.3))
PERIODS = {ATTITUDE: 1 / 250, POSITION: 1 / 50, HEARTBEAT: 1.0, WRENCH: 1 / 100}
J = (0.025, 0.025, 0.03)
TR = (0.076, 0.076, 0.401)
HOVER_Z = (VEHICLE.mass * VEHICLE.gravity, 0.0, 0.0, 0.0)
POS = (1.0, 2.0, -2.0)
MAX_TILT = math.radians(35)

# The CSV schema before the cycle became one (offboard/log.py at 2baab24): the record must keep it.
OLD_CSV_COLUMNS: tuple[str, ...] = (
    "t", "phase", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "p", "q", "r",
    "target_x", "target_y", "target_z", "att_roll", "att_pitch", "att_yaw",
    "z_rho", "z_tau_r", "z_tau_p", "z_tau_y", "f_ex", "f_ey", "f_ez", "t_ex", "t_ey", "t_ez",
    "rho", "tau_bar_x", "tau_bar_y", "tau_bar_z",
    "sp_0", "sp_1", "sp_2", "sp_3", "saturated",
    "hamiltonian", "kinetic", "potential", "power_z", "power_ext", "dissipation",
    "latency_ms", "in_contact",
    "obs_fx", "obs_fy", "obs_fz", "obs_tx", "obs_ty", "obs_tz", "obs_valid", "obs_used",
    "ft_fx", "ft_fy", "ft_fz", "ft_tx", "ft_ty", "ft_tz",
    "param_set",
)


# ---------------------------------------------------------------------------------------------------- helpers
def _state(t_pos: float | None = 10.0, t_hb: float | None = 10.0, position=POS, velocity=(0.0, 0.0, 0.0),
           ) -> TelemetryState:
    s = TelemetryState(PERIODS)
    if t_pos is not None:
        assert s.update_position(LocalPosition(t_pos, position, velocity), 0.0)
    if t_hb is not None:
        s.stamp(HEARTBEAT, t_hb)
    return s


def _att(t: float = 10.0, euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)) -> Attitude:
    return Attitude(t, euler, rates)


def _rate_model(**kw) -> PiRateSetpoint:
    return PiRateSetpoint(RateSetpointModel(J, TR, max_rate=(3.8, 3.8, 3.5)), **kw)


def _rates() -> RatesOutput:
    tm = ThrustModel.from_airframe(AF)
    return RatesOutput(tm, _rate_model(), tm.total_max)


def _actuator() -> ActuatorOutput:
    return ActuatorOutput(ActuatorMixer(AF), AF.max_thrust * 4)


def _cycle(output=None, wrench=None, task=None, *, start=True, max_tilt=MAX_TILT, **kw) -> ControlCycle:
    c = ControlCycle(IdaPbcController(VEHICLE, DESIRED), output or IdealOutput(), wrench or NoWrench(),
                     max_tilt=max_tilt, **kw)
    c.task = task if task is not None else FixedInputTask(HOVER_Z, DESIRED.attitude)
    if start:
        c.start_task()
    return c


class _Task:
    """A task that records its inputs and returns a set output (phase = its name)."""

    hover_figures = False
    heading = None
    reached_at = None

    def __init__(self, name: str, **out) -> None:
        self.name = name
        self.out = TaskOutput(**{"z": HOVER_Z, "attitude": (0.0, 0.0, 0.3), "phase": name,
                                 "target": (1.0, 2.0, -2.5), **out})
        self.inputs: list[TaskInput] = []

    def update(self, inp: TaskInput) -> TaskOutput:
        self.inputs.append(inp)
        return self.out

    def set_heading(self, yaw: float) -> str:
        return "refused"


class _Spy(NoWrench):
    """NoWrench that records what the cycle tells it."""

    uses_commands = True

    def __init__(self) -> None:
        super().__init__()
        self.after: list[TaskOutput] = []
        self.applied: list[object] = []

    def after_task(self, now, out):
        self.after.append(out)

    def commanded(self, applied):
        self.applied.append(applied)


# ---------------------------------------------------------------------------------------------------- pre-checks
def test_fresh_telemetry_and_a_level_vehicle_give_a_record():
    c = _cycle()
    rec = c.step(_att(10.01), _state())
    assert isinstance(rec, CycleRecord) and rec.phase == "fixed" and rec.t == 10.01
    assert c.max_tilt_seen == 0.0


def test_stale_position_names_the_message_and_the_limit():
    c = _cycle(position_name="position_velocity_ned")
    assert c.step(_att(10.2), _state(t_pos=10.0)) == Failsafe("stale position_velocity_ned (200 ms old, limit 60 ms)")
    missing = _cycle().step(_att(), _state(t_pos=None))
    assert isinstance(missing, Failsafe) and missing.reason.startswith("stale LOCAL_POSITION_NED")


def test_stale_position_fails_even_on_the_ground_before_any_task():
    c = _cycle(start=False)
    c.task = None
    assert isinstance(c.step(_att(10.2), _state(t_pos=10.0)), Failsafe)


def test_no_heartbeat_for_3_s_fails():
    c = _cycle()
    assert c.step(_att(13.5), _state(t_pos=13.5, t_hb=10.0)) == Failsafe("no autopilot HEARTBEAT for 3.5 s (limit 3 s)")
    never = c.step(_att(13.5), _state(t_pos=13.5, t_hb=None))
    assert isinstance(never, Failsafe) and never.reason.startswith("no autopilot HEARTBEAT")


def test_tilt_beyond_1_5_limit_fails_only_once_the_task_runs():
    tilted = _att(10.0, (math.radians(40), math.radians(30), 0.0))
    c = _cycle(task=_Task("task"), start=False, max_tilt=math.radians(30))
    c.pre_task = _Task("pre")
    rec = c.step(tilted, _state())  # before the task: recorded only, the pre-task flies
    assert isinstance(rec, CycleRecord) and rec.phase == "pre"
    assert c.max_tilt_seen == pytest.approx(tilt_of(tilted.euler))
    c.start_task()
    assert c.step(tilted, _state()) == Failsafe("tilt 48 deg beyond 1.5 x the limit 30")
    level = c.step(_att(10.0), _state())
    assert isinstance(level, CycleRecord) and c.max_tilt_seen == pytest.approx(tilt_of(tilted.euler))  # the largest


def test_a_tilt_within_1_5_limit_flies():
    c = _cycle(max_tilt=math.radians(30))
    assert isinstance(c.step(_att(10.0, (math.radians(40), 0.0, 0.0)), _state()), CycleRecord)  # 40 < 45 deg


@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5))
def test_tilt_is_the_angle_between_body_z_and_down(phi, theta):
    # body z in world for ZYX angles (yaw does not matter): R e3 = (cφ sθ cψ + sφ sψ, ..., cφ cθ)
    assert tilt_of((phi, theta, 0.7)) == pytest.approx(math.acos(math.cos(phi) * math.cos(theta)), abs=1e-12)
    assert 0.0 <= tilt_of((phi, theta, 0.0)) <= math.pi


# ---------------------------------------------------------------------------------------------------- tasks
@pytest.mark.parametrize("make", [_rates, _actuator, IdealOutput], ids=["rates", "actuator", "ideal"])
def test_neutral_setpoint_on_the_ground_without_a_task(make):
    spy = _Spy()
    c = _cycle(make(), spy, start=False)
    c.task = None
    sp = c.step(_att(), _state())
    assert isinstance(sp, Setpoint) and sp.neutral and sp.values == (0.0, 0.0, 0.0, 0.0) and sp.kind == c.output.kind
    assert spy.after == []  # no task output
    assert spy.applied == [c.output.applied(sp)]


def test_the_neutral_setpoint_resets_the_rate_replica():
    out = RatesOutput(ThrustModel.from_airframe(AF), _rate_model(integral_times=(0.76, 0.76, 4.0)), 20.0)
    c = _cycle(out, task=_Task("hold"), start=False)
    c.pre_task = _Task("hold", z=(9.81, 2.0, 0.0, 0.0))
    for k in range(10):  # wind the replica's integrator up with a roll torque
        wound = c.step(_att(10.0 + 0.004 * k), _state(10.0 + 0.004 * k, 10.0))
    c.pre_task = _Task("hold")
    after = c.step(_att(10.04), _state(10.04, 10.0))  # no roll torque now: the replica still has state
    assert isinstance(wound, CycleRecord) and isinstance(after, CycleRecord) and wound.setpoint[0] > 0.0
    assert after.setpoint[0] != pytest.approx(0.0, abs=1e-6)
    c.pre_task = None
    assert c.step(_att(10.04), _state(10.04, 10.0)).neutral  # type: ignore[union-attr]
    c.pre_task = _Task("hold")
    fresh = c.step(_att(10.044), _state(10.044, 10.0))
    assert isinstance(fresh, CycleRecord) and fresh.setpoint[0] == pytest.approx(0.0, abs=1e-12)


def test_the_pre_task_flies_before_start_task_then_the_task():
    spy = _Spy()
    c = _cycle(wrench=spy, task=_Task("task"), start=False)
    pre = _Task("pre")
    c.pre_task = pre
    assert c.flying is pre
    st0 = _state(velocity=(0.1, 0.2, 0.3))
    st0.landed = False
    rec = c.step(_att(10.0, (0.01, 0.02, 0.3), (0.1, -0.1, 0.2)), st0)
    assert rec.phase == "pre" and spy.after == []  # type: ignore[union-attr]  # the wrench source sees the task only
    inp = pre.inputs[0]
    assert (inp.t, inp.position, inp.velocity, inp.euler, inp.rates, inp.landed, inp.contact_force) == (
        10.0, POS, (0.1, 0.2, 0.3), (0.01, 0.02, 0.3), (0.1, -0.1, 0.2), False, None)
    c.start_task()
    assert c.flying is c.task
    rec = c.step(_att(10.004), _state(10.004))
    assert rec.phase == "task" and len(spy.after) == 1  # type: ignore[union-attr]


def test_the_ideal_adapter_commands_the_law_and_the_record_holds_its_inputs():
    c = _cycle()
    att = _att(10.0, (0.05, -0.1, 0.2), (0.1, 0.0, -0.2))
    state = _state(position=(0.3, -0.2, -1.0), velocity=(0.5, -0.3, 0.2))
    rec = c.step(att, state)
    u = IdaPbcController(VEHICLE, DESIRED).step((0.3, -0.2, -1.0), (0.5, -0.3, 0.2), att.euler, att.rates,
                                                 (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), HOVER_Z)
    assert isinstance(rec, CycleRecord)
    assert rec.setpoint == (u.thrust, *u.torque) and rec.thrust == u.thrust and rec.torque_bar == u.torque
    assert (rec.hamiltonian, rec.power_z, rec.dissipation) == (u.hamiltonian, u.power_z, u.dissipation)
    assert rec.z == HOVER_Z and rec.attitude_sp == DESIRED.attitude and rec.euler == att.euler
    assert math.isnan(rec.latency_ms) and rec.param_set == ""  # filled by the supervisor


def test_last_output_is_the_laws_output_of_the_last_step():
    c = _cycle()
    assert c.last_output is None
    att = _att(10.0, (0.05, -0.1, 0.2), (0.1, 0.0, -0.2))
    rec = c.step(att, _state())
    u = IdaPbcController(VEHICLE, DESIRED).step(POS, (0.0, 0.0, 0.0), att.euler, att.rates, (0.0, 0.0, 0.0),
                                                 (0.0, 0.0, 0.0), HOVER_Z)
    assert isinstance(rec, CycleRecord) and c.last_output == u
    assert isinstance(c.step(_att(10.2), _state(t_pos=10.0)), Failsafe)  # stopped before the law
    assert c.last_output is None


# ---------------------------------------------------------------------------------------------------- guards
def test_the_euler_guard_band_fails_safe():
    c = _cycle(max_tilt=1.2)  # 1.5 x 1.2 rad: the tilt check lets 83 deg through, the guard band does not
    fs = c.step(_att(10.0, (0.0, 1.45, 0.0)), _state())
    assert fs == Failsafe("attitude pitch 83 deg in the Euler guard band (Remark 2)")
    assert isinstance(c.step(_att(10.0, (0.0, 1.3, 0.0)), _state()), CycleRecord)  # 74.5 deg: outside the band


def test_actuator_output_refuses_a_task_asking_for_body_rates():
    c = _cycle(_actuator(), task=_Task("identify", body_rates=(0.5, 0.0, 0.0)))
    fs = c.step(_att(), _state())
    assert fs == Failsafe("task identify asks for body rates, which --output actuator cannot send")


def test_rates_output_sends_a_task_rate_setpoint_as_it_is():
    c = _cycle(_rates(), task=_Task("identify", body_rates=(0.5, 0.0, 0.0)))
    rec = c.step(_att(), _state())
    assert isinstance(rec, CycleRecord) and rec.setpoint[:3] == (0.5, 0.0, 0.0)
    assert rec.setpoint[3] == pytest.approx(ThrustModel.from_airframe(AF).normalize(rec.thrust).normalized)


def test_a_non_finite_task_rate_is_never_sent():
    c = _cycle(_rates(), task=_Task("identify", body_rates=(math.inf, 0.0, 0.0)))
    fs = c.step(_att(), _state())
    assert isinstance(fs, Failsafe) and fs.reason.startswith("non-finite setpoint")


OUTPUTS = {"ideal": IdealOutput, "rates": _rates, "actuator": _actuator}


@given(
    output=st.sampled_from(sorted(OUTPUTS)),
    started=st.booleans(),
    position=vec3(-50.0, 50.0),
    velocity=vec3(-8.0, 8.0),
    euler=st.tuples(st.floats(-1.57, 1.57), st.floats(-1.57, 1.57), st.floats(-3.14159, 3.14159)),
    rates=vec3(-6.0, 6.0),
    z=st.tuples(st.floats(-50.0, 50.0), *[st.floats(-20.0, 20.0)] * 3),
    eta=st.tuples(st.floats(-1.1, 1.1), st.floats(-1.1, 1.1), st.floats(-3.14, 3.14)),
)
def test_the_cycle_never_returns_a_non_finite_setpoint(output, started, position, velocity, euler, rates, z, eta):
    """Random finite states: a record or a setpoint is always finite; otherwise a failsafe (or one of the errors
    of bad input that the supervisor fails safe on)."""
    c = _cycle(OUTPUTS[output](), task=FixedInputTask(z, eta), start=started)
    if not started:
        c.pre_task = FixedInputTask(z, eta)
    try:
        res = c.step(_att(10.0, euler, rates), _state(position=position, velocity=velocity))
    except (ControllerInputError, SetpointError):
        return
    if isinstance(res, CycleRecord):
        assert all(math.isfinite(v) for v in res.setpoint) and math.isfinite(res.thrust)
        assert len(res.row()) == len(CSV_COLUMNS)
    elif isinstance(res, Setpoint):
        assert res.finite
    else:
        assert isinstance(res, Failsafe) and res.reason


# ---------------------------------------------------------------------------------------------------- wrench sources
def test_a_stale_or_missing_force_sensor_fails_safe():
    c = _cycle(wrench=SensorWrench())
    missing = c.step(_att(), _state())
    assert isinstance(missing, Failsafe) and missing.reason.startswith("stale force/torque sensor")
    st_old = _state()
    assert st_old.update_wrench(ToolWrench(9.8, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0)), 0.0)
    assert c.step(_att(10.0), st_old) == Failsafe("stale force/torque sensor (200 ms old)")


def test_a_fresh_force_sensor_reading_is_moved_to_the_cog_and_fed_to_the_law():
    c = _cycle(wrench=SensorWrench(), tool_offset=(0.1, 0.0, -0.2))
    s = _state()
    assert s.update_wrench(ToolWrench(9.99, (0.5, -0.2, 2.0), (0.01, 0.0, 0.0)), 0.0)
    euler = (0.05, -0.1, 0.2)
    rec = c.step(_att(10.0, euler), s)
    fe, te = tool_wrench_to_cog((0.5, -0.2, 2.0), (0.01, 0.0, 0.0), (0.1, 0.0, -0.2), rotation_matrix(euler))
    assert isinstance(rec, CycleRecord)
    assert rec.force_ext == fe and rec.torque_ext == te and rec.sensor == (fe, te) and rec.contact_force == fe[2]
    u = IdaPbcController(VEHICLE, DESIRED).step(POS, (0.0, 0.0, 0.0), euler, (0.0, 0.0, 0.0), fe, te, HOVER_Z)
    assert rec.setpoint == (u.thrust, *u.torque)


def test_no_wrench_feeds_zeros_but_logs_a_sensor_reading():
    c = _cycle()
    s = _state()
    assert s.update_wrench(ToolWrench(9.99, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0)), 0.0)
    rec = c.step(_att(), s)
    assert isinstance(rec, CycleRecord)
    assert rec.force_ext == (0.0, 0.0, 0.0) and rec.sensor is not None and rec.contact_force == 2.0


def _observer() -> ObserverWrench:
    return ObserverWrench(VEHICLE, ObserverParams(10.0, 10.0), AF.motor_time_constant, 0.1, from_commands=True,
                          calibration=1.0)


@pytest.mark.parametrize("make", [IdealOutput, _actuator], ids=["ideal", "actuator"])
def test_the_observer_from_commands_gets_the_commanded_wrench(make):
    obs = _observer()
    c = _cycle(make(), obs, start=False)
    task, c.task = c.task, None
    assert isinstance(c.step(_att(10.0), _state()), Setpoint)
    assert obs._commanded == (0.0, (0.0, 0.0, 0.0))  # on the ground: zero controls, zero thrust
    c.task = task
    c.start_task()
    rec = c.step(_att(10.004), _state(10.004))
    assert isinstance(rec, CycleRecord) and rec.observer is not None and not rec.observer[7]  # not yet calibrated
    expected = c.output.applied(Setpoint(c.output.kind, rec.t, rec.setpoint))
    assert obs._commanded == expected
    if c.output.kind == "ideal":
        assert expected == (rec.thrust, rec.torque_bar)


# ---------------------------------------------------------------------------------------------------- record
def test_the_record_row_is_the_csv_schema_and_the_schema_is_unchanged():
    assert CSV_COLUMNS == OLD_CSV_COLUMNS
    rec = _cycle().step(_att(), _state())
    assert isinstance(rec, CycleRecord)
    row = rec.row()
    assert len(row) == len(CSV_COLUMNS)
    assert row[CSV_COLUMNS.index("phase")] == "fixed" and row[CSV_COLUMNS.index("rho")] == rec.thrust
    assert row[CSV_COLUMNS.index("obs_fx")] == "" and row[CSV_COLUMNS.index("ft_fx")] == ""
    obs_rec = _cycle(wrench=_observer()).step(_att(), _state())
    assert isinstance(obs_rec, CycleRecord) and len(obs_rec.row()) == len(CSV_COLUMNS)
    assert obs_rec.row()[CSV_COLUMNS.index("obs_valid")] in (0, 1)


# ---------------------------------------------------------------------------------------------------- rates adapter
def _u(thrust: float = 15.0, torque=(0.0, 0.0, 0.0)):
    from offboard.physics.idapbc import ControlOutput

    z3 = (0.0, 0.0, 0.0)
    return ControlOutput(thrust, torque, z3, z3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)


def _out(**kw) -> TaskOutput:
    base = {"z": (0.0, 0.0, 0.0, 0.0), "attitude": (0.0, 0.0, 0.3), "phase": "hold", "target": (1.0, 2.0, -2.5)}
    return TaskOutput(**{**base, **kw})


def test_rates_output_converts_torque_and_thrust():
    tm = ThrustModel.from_hover(1.0, 9.81, 0.5)
    sp = RatesOutput(tm, _rate_model(), tm.total_max).convert(_u(9.81, (0.01, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0,
                                                               _out())
    assert sp.values[3] == pytest.approx(0.5, abs=1e-6) and not sp.saturated and sp.finite
    assert sp.values[0] == pytest.approx(TR[0] * 0.01 / J[0]) and sp.values[1:3] == (0.0, 0.0)


def test_rates_output_clips_thrust_and_says_so():
    tm = ThrustModel.from_hover(1.0, 9.81, 0.5)
    neg = RatesOutput(tm, _rate_model(), tm.total_max).convert(_u(-3.0), (0.0, 0.0, 0.0), 1.0, _out())
    assert neg.values[3] == 0.0 and neg.saturated
    high = RatesOutput(tm, _rate_model(), 0.8 * tm.total_max).convert(_u(100.0), (0.0, 0.0, 0.0), 1.0, _out())
    assert high.saturated and high.values[3] <= 0.8 + 1e-9


def test_a_task_rate_setpoint_resets_the_replica():
    tm = ThrustModel.from_hover(1.0, 9.81, 0.5)
    out = RatesOutput(tm, _rate_model(integral_times=(0.76, 0.76, 4.0)), tm.total_max)
    for k in range(10):  # wind the replica's integrator up
        out.convert(_u(9.81, (0.02, 0.0, 0.0)), (0.0, 0.0, 0.0), k * 0.004, _out())
    wound = out.convert(_u(9.81), (0.0, 0.0, 0.0), 0.04, _out())
    step = out.convert(_u(9.81, (0.05, 0.0, 0.0)), (0.0, 0.0, 0.0), 0.044, _out(body_rates=(0.5, 0.0, 0.0)))
    assert step.values[:3] == (0.5, 0.0, 0.0)
    fresh = out.convert(_u(9.81), (0.0, 0.0, 0.0), 0.048, _out())
    assert wound.values[0] != 0.0 and fresh.values[0] == 0.0  # the integrator started afresh


def test_a_non_finite_torque_is_refused_by_the_rates_output():
    tm = ThrustModel.from_hover(1.0, 9.81, 0.5)
    with pytest.raises(SetpointError, match="non-finite torque"):  # the supervisor fails safe on it
        RatesOutput(tm, _rate_model(), tm.total_max).convert(_u(9.81, (math.nan, 0.0, 0.0)), (0.0, 0.0, 0.0), 1.0,
                                                             _out())
