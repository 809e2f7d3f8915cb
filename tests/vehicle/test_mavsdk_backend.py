"""``--backend mavsdk`` without a vehicle: unit conversions (rad/s → MAVSDK's deg/s), refusals before anything is
sent, the install hint, and the adapter's receive path and commands with MAVSDK's plugins replaced by fakes (a
real :class:`FlightSupervisor` as the sink)."""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.cli import fly as fly_cli
from offboard.config.fly import add_config_arguments, build_config
from offboard.flight.supervisor import FlightSupervisor, Phase, refusals
from offboard.output.adapters import Setpoint
from offboard.output.thrust import SetpointError
from offboard.tasks.factory import make_task
from offboard.telemetry.state import ATTITUDE, HEARTBEAT, POSITION, LocalPosition
from offboard.vehicle.backend import ARRIVAL_STAMPED_LIMIT_S
from offboard.vehicle.mavsdk_backend import (
    MAVSDK_CAPABILITIES,
    MAVSDK_INSTALL_HINT,
    MavsdkBackend,
    _heartbeat_from_json,
    attitude_rate_deg,
    euler_rad,
    mavsdk_available,
)
from offboard.vehicle.personality import ARDUPILOT, PX4, VehicleError
from tests.e2e.harness import ROOT

pytestmark = pytest.mark.wall_time("mavsdk_server's answers are waited for in wall time")

NAN, INF = math.nan, math.inf
PX4_OFFBOARD, PX4_HOLD = 6 << 16, (4 << 16) | (3 << 24)


def _cfg(*argv: str):
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    return build_config(p.parse_args(["--backend", "mavsdk", *argv]))


def _hb_json(custom_mode: int, armed: bool = False, autopilot: int = 12) -> str:
    return json.dumps({"type": 2, "autopilot": autopilot, "base_mode": 128 if armed else 0,
                       "custom_mode": custom_mode, "system_status": 4, "mavlink_version": 3})


# ------------------------------------------------------------------ units
def test_rates_become_degrees_per_second_and_thrust_is_kept():
    assert attitude_rate_deg((math.pi, -math.pi / 2, 0.0), 0.49) == pytest.approx((180.0, -90.0, 0.0, 0.49))
    assert attitude_rate_deg((1.0, 0.0, 0.0), 0.0)[0] == pytest.approx(57.29577951308232)


@given(st.tuples(*(st.floats(-20.0, 20.0),) * 3), st.floats(0.0, 1.0))
def test_degrees_round_trip_to_the_radians_mavsdk_sends(rates, thrust):
    out = attitude_rate_deg(rates, thrust)
    # MAVSDK's send_attitude_rate converts back with to_rad_from_deg: the rad/s the autopilot gets are ours
    assert [math.radians(v) for v in out[:3]] == pytest.approx(list(rates), abs=1e-12)
    assert out[3] == thrust


@pytest.mark.parametrize(("rates", "thrust"), [
    ((NAN, 0.0, 0.0), 0.5), ((0.0, INF, 0.0), 0.5), ((0.0, 0.0, -INF), 0.5), ((0.0, 0.0, 0.0), NAN),
])
def test_non_finite_setpoints_are_refused(rates, thrust):
    with pytest.raises(SetpointError, match="non-finite"):
        attitude_rate_deg(rates, thrust)


@pytest.mark.parametrize("thrust", [-0.01, 1.01])
def test_thrust_outside_0_1_is_refused(thrust):
    with pytest.raises(SetpointError, match=r"outside \[0, 1\]"):
        attitude_rate_deg((0.0, 0.0, 0.0), thrust)


def test_euler_degrees_become_radians():
    assert euler_rad(90.0, -45.0, 180.0) == pytest.approx((math.pi / 2, -math.pi / 4, math.pi))


def test_heartbeat_json_of_mavlink_direct():
    hb = _heartbeat_from_json(1, 1, json.dumps({"type": 2, "autopilot": 12, "base_mode": 157,
                                                "custom_mode": 393216, "system_status": 4, "mavlink_version": 3}))
    assert hb is not None and hb.custom_mode == 393216 and hb.autopilot == 12 and hb.armed
    assert _heartbeat_from_json(1, 1, "{not json") is None
    assert _heartbeat_from_json(1, 1, json.dumps({"type": 2})) is None


# ------------------------------------------------------------------ capabilities and refusals
def test_capabilities_say_how_mavsdk_differs():
    c = MAVSDK_CAPABILITIES
    assert c.name == "mavsdk" and c.resends_setpoints and c.stamps_position_on_arrival and c.own_thread
    assert not (c.raw_traffic or c.actuator_output or c.wrench_inputs or c.parameter_server or c.signing)
    assert c.tasks == frozenset({"hover", "land", "step", "verify"}) and c.position_name == "position_velocity_ned"


def test_a_position_dated_on_arrival_gets_the_arrival_floor():
    """Its age includes mavsdk_server's and gRPC's delivery lag; the vehicle-stamped attitude keeps 3 periods."""
    cfg = _cfg("--task", "hover")
    app = FlightSupervisor(cfg, MavsdkBackend(cfg), out=sys.stderr)
    assert app.state.limit(POSITION) == ARRIVAL_STAMPED_LIMIT_S
    assert app.state.limit(ATTITUDE) == 0.05  # 250 Hz: the 50 ms floor


def test_hover_land_step_verify_are_served():
    for task in ("hover", "land", "step", "verify"):
        cfg = _cfg("--task", task)
        assert refusals(cfg, MavsdkBackend(cfg)) == []


@pytest.mark.parametrize(("argv", "words"), [
    (("--output", "actuator"), "--output actuator"),
    (("--wrench", "sensor"), "--wrench sensor"),
    (("--task", "slide"), "--task slide"),
])
def test_what_mavsdk_cannot_do_is_refused_with_the_way_out(argv, words):
    cfg = _cfg(*argv)
    msgs = refusals(cfg, MavsdkBackend(cfg))
    assert len(msgs) == 1 and words in msgs[0] and "--backend mavlink" in msgs[0]
    assert "is not available with --backend mavsdk" in msgs[0]


async def test_refused_run_exits_2_without_connecting(tmp_path):
    cfg = _cfg("--output", "actuator", "--connect", "udpout://127.0.0.1:9", "--log-dir", str(tmp_path),
               "--no-status", "--summary-json", str(tmp_path / "s.json"))
    backend = MavsdkBackend(cfg)
    app = FlightSupervisor(cfg, backend, out=sys.stderr)
    assert await app.run() == 2
    assert backend._mavsdk is None and app.stats.sent == 0  # MAVSDK was never created
    doc = json.loads((tmp_path / "s.json").read_text())
    assert doc["backend"] == "mavsdk"
    assert doc["exit_reason"].startswith("refused: --output actuator")


def test_cli_refuses_before_connecting(capsys):
    code = fly_cli.main(["--backend", "mavsdk", "--wrench", "sensor", "--connect", "udpout://127.0.0.1:9"])
    assert code == 2
    assert "--wrench sensor is not available with --backend mavsdk" in capsys.readouterr().err


def test_cli_without_mavsdk_says_how_to_install():
    """MAVSDK made unimportable in a fresh interpreter (as on a 32-bit ARM companion with no 4.x wheel)."""
    code = ("import sys; sys.modules['mavsdk'] = None\n"
            "from offboard.cli import fly as fly_cli\n"
            "sys.exit(fly_cli.main(['--backend', 'mavsdk', '--connect', 'udpout://127.0.0.1:9']))")
    r = subprocess.run([sys.executable, "-c", code], cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert MAVSDK_INSTALL_HINT in r.stderr and "nothing was sent" in r.stderr


def test_mavsdk_is_installed_here():
    assert mavsdk_available()  # the venv has the extra: the e2e tests run for real


# ------------------------------------------------------------------ fakes of MAVSDK's plugins
class FakeOffboard:
    def __init__(self) -> None:
        self.sent: list[tuple[float, ...]] = []
        self.calls: list[str] = []
        self.fail_start: Exception | None = None

    def set_attitude_rate(self, ar) -> None:
        self.sent.append(tuple(ar))

    def start(self) -> None:
        self.calls.append("start")
        if self.fail_start is not None:
            raise self.fail_start

    def stop(self) -> None:
        self.calls.append("stop")


class FakeParamError(Exception):
    def __init__(self, result: str) -> None:
        super().__init__(result)
        self.result = SimpleNamespace(name=result)


class FakeParam:
    def __init__(self, ints: dict[str, int], floats: dict[str, float]) -> None:
        self.ints, self.floats = ints, floats

    def get_param_int(self, name):
        if name in self.floats:
            raise FakeParamError("WRONG_TYPE")
        if name not in self.ints:
            raise FakeParamError("TIMEOUT")
        return self.ints[name]

    def get_param_float(self, name):
        if name in self.ints:
            raise FakeParamError("WRONG_TYPE")
        if name not in self.floats:
            raise FakeParamError("TIMEOUT")
        return self.floats[name]

    def set_param_int(self, name, value):
        self.ints[name] = value

    def set_param_float(self, name, value):
        self.floats[name] = value


class FakeTelemetry:
    def __init__(self, refuse: set[str] = frozenset()) -> None:
        self.rates: dict[str, float] = {}
        self.refuse = refuse
        for name in ("attitude_euler", "position_velocity_ned", "landed_state"):
            setattr(self, f"set_rate_{name}", self._setter(name))

    def _setter(self, name):
        def set_rate(hz):
            if name in self.refuse:
                raise RuntimeError("COMMAND_DENIED")
            self.rates[name] = hz
        return set_rate


def _wired(tmp_path, *argv: str) -> tuple[FlightSupervisor, MavsdkBackend, FakeOffboard]:
    """A supervisor over a MavsdkBackend whose MAVSDK objects are fakes (what open() and connect() would set)."""
    cfg = _cfg("--log-dir", str(tmp_path), "--no-status", *argv)
    backend = MavsdkBackend(cfg)
    app = FlightSupervisor(cfg, backend, out=sys.stderr)
    backend._sink, backend._loop = app, asyncio.get_running_loop()
    backend._offboard = off = FakeOffboard()
    backend._AttitudeRate = lambda *f: f
    backend._telemetry = FakeTelemetry()
    return app, backend, off


def _active(tmp_path, *argv: str) -> tuple[FlightSupervisor, MavsdkBackend, FakeOffboard]:
    """Flying the hover task: the cycle exists, setpoints stream, the task has started."""
    app, backend, off = _wired(tmp_path, *argv)
    app.personality = PX4
    app.home_z = 0.0
    app.cycle = app.make_cycle(PX4)
    app.cycle.task = make_task(app.cfg.task, app.cfg.airframe, app.new_position_loop(), 0.0)
    app.cycle.start_task()
    app.phase, app.sending = Phase.ACTIVE, True
    return app, backend, off


def _attitude(backend: MavsdkBackend, t: float, deg=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)) -> None:
    backend._on_euler(t, deg, time.perf_counter())
    backend._on_rates(rates)


# ------------------------------------------------------------------ receive-path guards (no vehicle needed)
async def test_non_finite_attitude_fails_safe_and_sends_nothing(tmp_path):
    app, backend, off = _active(tmp_path)
    _attitude(backend, 1.0, (NAN, 0.0, 0.0))
    assert app.exit_kind == "failsafe" and not app.sending
    assert "non-finite ATTITUDE" in app.stop_reason
    assert app.stats.sent == 0 and off.sent == []


async def test_non_finite_position_fails_safe(tmp_path):
    app, backend, _ = _active(tmp_path)
    app.phase = Phase.PREPARING  # the clock starts, no cycle yet
    _attitude(backend, 1.0)
    app.phase = Phase.ACTIVE
    backend._on_position((0.0, NAN, -2.0), (0.0, 0.0, 0.0))
    assert app.exit_kind == "failsafe" and "non-finite LOCAL_POSITION_NED" in app.stop_reason
    assert app.state.position is None and app.state.fault_count == 1


async def test_stale_position_fails_safe_before_any_setpoint(tmp_path):
    app, backend, off = _active(tmp_path)
    app.state.position = LocalPosition(0.3, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0))
    app.state.stamp(POSITION, 0.3)
    _attitude(backend, 1.0)
    assert app.exit_kind == "failsafe"
    assert "stale position_velocity_ned (700 ms old, limit 500 ms)" in app.stop_reason
    assert app.stats.sent == 0 and off.sent == []


async def test_position_is_dated_by_the_vehicle_clock_at_arrival_and_never_feeds_it(tmp_path):
    local = [10.0]
    app, backend, _ = _wired(tmp_path)
    backend._local = app._local = lambda: local[0]
    backend._on_position((1.0, 2.0, -3.0), (0.0, 0.0, 0.0))
    assert app.state.position is None  # no clock yet: nothing to date it with
    backend._on_euler(5.0, (0.0, 0.0, 0.0), 0.0)
    backend._on_rates((0.0, 0.0, 0.0))
    local[0] = 10.02
    backend._on_position((1.0, 2.0, -3.0), (0.1, 0.0, 0.0))
    pos = app.state.position
    assert pos is not None and pos.t == pytest.approx(5.02) and pos.position == (1.0, 2.0, -3.0)
    assert pos.src == (0, 1, "LOCAL_POSITION_NED")
    assert app.state.age(POSITION, 5.02) == pytest.approx(0.0)
    local[0] = 10.03
    backend._on_euler(5.01, (0.0, 0.0, 0.0), 0.0)  # a stamp behind the position's date still moves the clock
    backend._on_rates((0.0, 0.0, 0.0))
    assert backend.waits.now() == pytest.approx(5.01)


async def test_the_sample_pairs_the_euler_with_the_next_rates_and_skips_duplicates(tmp_path):
    app, backend, _ = _wired(tmp_path)
    backend._sysid = 1
    backend._on_rates((1.0, 2.0, 3.0))  # no euler yet: nothing
    assert app.state.attitude is None
    backend._on_euler(2.0, (90.0, 0.0, -90.0), 0.0)
    assert app.state.attitude is None  # the euler waits for its rates
    backend._on_rates((0.1, 0.2, 0.3))
    att = app.state.attitude
    assert att.t == 2.0 and att.euler == pytest.approx((math.pi / 2, 0.0, -math.pi / 2)) and att.rates == (
        0.1, 0.2, 0.3)
    assert att.src == (1, 1, "ATTITUDE")
    backend._on_rates((9.0, 9.0, 9.0))  # same euler again: the pair was used
    assert app.state.attitude is att


async def test_one_setpoint_per_sample_in_degrees_per_second(tmp_path):
    app, backend, off = _active(tmp_path)
    local = [0.0]
    backend._local = app._local = lambda: local[0]
    backend._on_heartbeat(1, 1, _hb_json(PX4_OFFBOARD, armed=True))
    app.state.position = LocalPosition(0.0, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0))
    for i in range(5):
        local[0] = i * 0.004
        app.state.position = LocalPosition(local[0], (0.0, 0.0, -2.0), (0.0, 0.0, 0.0))
        app.state.stamp(POSITION, local[0])
        _attitude(backend, local[0], rates=(0.01, 0.0, 0.0))
    assert app.exit_kind == "ok", app.stop_reason
    assert len(off.sent) == 5 == app.stats.sent == app.stats.cycles
    rec = app.last_record
    assert off.sent[-1] == pytest.approx(attitude_rate_deg(rec.setpoint[:3], rec.setpoint[3]))
    assert backend._last_thrust == off.sent[-1][3] > 0.0


async def test_heartbeats_before_the_first_attitude_are_dated_at_it(tmp_path):
    local = [100.0]
    app, backend, _ = _wired(tmp_path)
    backend._local = app._local = lambda: local[0]
    backend._on_heartbeat(1, 1, _hb_json(0))
    assert math.isinf(app.state.age(HEARTBEAT, 0.0))  # no vehicle clock yet
    local[0] = 100.4
    backend._on_euler(7.0, (0.0, 0.0, 0.0), 0.0)
    backend._on_rates((0.0, 0.0, 0.0))
    assert app.state.age(HEARTBEAT, 7.0) == pytest.approx(0.4)  # 7.0 - (100.4 - 100.0) * rate 1


async def test_heartbeats_of_other_components_and_systems_are_ignored(tmp_path):
    _, backend, _ = _wired(tmp_path)
    backend._sysid = 1
    backend._on_heartbeat(1, 191, _hb_json(0))
    backend._on_heartbeat(2, 1, _hb_json(0))
    backend._on_heartbeat(1, 1, "{bad json")
    assert backend.heartbeat is None
    backend._on_heartbeat(1, 1, _hb_json(PX4_OFFBOARD, armed=True))
    assert backend.heartbeat.custom_mode == PX4_OFFBOARD and backend.armed  # armed from the heartbeat until told
    backend._on_armed(False)
    assert not backend.armed


async def test_mode_change_in_the_task_yields(tmp_path):
    app, backend, off = _active(tmp_path)
    app.expected_mode = PX4_OFFBOARD
    off.sent.append((0.0, 0.0, 0.0, 0.5))
    backend._sent, backend._last_thrust = 1, 0.5
    backend._on_heartbeat(1, 1, _hb_json(PX4_HOLD, armed=True))
    assert app.exit_kind == "yielded" and "mode changed to AUTO.LOITER" in app.stop_reason
    assert off.sent[-1] == (0.0, 0.0, 0.0, 0.5)  # neutralised: zero rates, the last thrust


async def test_disarm_in_the_task_stops_at_once_with_zero_thrust(tmp_path):
    app, backend, off = _active(tmp_path)
    backend._sent, backend._last_thrust = 1, 0.5
    backend._on_armed(True)
    backend._on_armed(False)
    assert app.exit_kind == "yielded" and "disarmed" in app.stop_reason and app.phase == Phase.STOPPED
    assert off.sent[-1] == (0.0, 0.0, 0.0, 0.0)


async def test_landed_home_and_statustext(tmp_path):
    app, backend, _ = _wired(tmp_path)
    backend._on_landed(0)  # unknown: not a report
    assert app.state.landed is None
    backend._on_landed(1)
    assert app.state.landed is True
    backend._on_landed(2)
    assert app.state.landed is False
    backend._on_home(-0.25)
    assert app.home_z == -0.25
    for i in range(12):
        backend._on_statustext(f"text {i}")
    assert backend.statustexts() == [f"text {i}" for i in range(2, 12)]


async def test_gaps_are_counted_only_while_streaming(tmp_path):
    local = [0.0]
    app, backend, _ = _wired(tmp_path)  # 250 Hz: a gap beyond 6 ms of vehicle time is a missing sample
    backend._local = app._local = lambda: local[0]
    for t in (0.0, 0.004, 0.02):  # preparing: the gap is measured, not counted
        local[0] = t
        backend._on_euler(t, (0.0, 0.0, 0.0), t)
        backend._on_rates((0.0, 0.0, 0.0))
    app.phase = Phase.STREAMING
    for t in (0.024, 0.04):
        local[0] = t + (0.03 if t == 0.04 else 0.0)
        backend._on_euler(t, (0.0, 0.0, 0.0), local[0])
        backend._on_rates((0.0, 0.0, 0.0))
    s = backend.summary()
    assert s["attitude_gaps_over_1_5_periods"] == 1
    assert s["attitude_gap_ms_max"] == {"local": pytest.approx(46.0), "vehicle": pytest.approx(16.0),
                                        "mavsdk_callbacks": pytest.approx(46.0)}
    assert s["tlog"] is None and "no raw traffic" in s["tlog_note"]
    assert "missed_cycles_note" in s and "attitude_euler" in s["latency_measured_from"]


# ------------------------------------------------------------------ commands
async def test_neutralise_only_once_something_was_sent(tmp_path):
    _, backend, off = _wired(tmp_path)
    backend.neutralise(None)
    assert off.sent == []  # MAVSDK has nothing to resend yet
    backend.send(Setpoint("rates", 1.0, (0.1, 0.0, 0.0, 0.6)))
    assert off.sent[-1] == pytest.approx((math.degrees(0.1), 0.0, 0.0, 0.6))
    backend.neutralise(None)
    assert off.sent[-1] == (0.0, 0.0, 0.0, 0.6)
    backend.neutralise(0.0)
    assert off.sent[-1] == (0.0, 0.0, 0.0, 0.0)
    with pytest.raises(VehicleError, match="cannot send a actuator setpoint"):
        backend.send(Setpoint("actuator", 1.0, (0.0, 0.0, 0.0, 0.0)))
    with pytest.raises(SetpointError):
        backend.send(Setpoint("rates", 1.0, (0.0, 0.0, 0.0, 1.5)))


async def test_streams_are_asked_through_the_telemetry_plugin(tmp_path):
    _, backend, _ = _wired(tmp_path)
    backend._telemetry = tel = FakeTelemetry(refuse={"landed_state"})
    warnings = await backend.request_streams([("attitude", 250.0), ("position", 50.0), ("landed", 5.0),
                                              ("home", 1.0)], PX4)
    assert tel.rates == {"attitude_euler": 250.0, "position_velocity_ned": 50.0}
    assert warnings == ["warning: the vehicle did not accept landed_state at 5 Hz (COMMAND_DENIED)"]


async def test_parameters_are_read_with_their_type(tmp_path):
    _, backend, _ = _wired(tmp_path)
    backend._param = FakeParam({"GUID_OPTIONS": 0, "SOME_INT": 3}, {"MOT_THST_HOVER": 0.53})
    assert await backend.get_param("GUID_OPTIONS") == 0.0
    assert await backend.get_param("MOT_THST_HOVER") == pytest.approx(0.53)
    assert await backend.get_param("SOME_INT") == 3.0  # the float read says WRONG_TYPE: read as an integer
    assert await backend.get_param("MISSING") is None
    assert await backend.set_param("GUID_OPTIONS", 8, integer=True) == 8.0
    assert backend._param.ints["GUID_OPTIONS"] == 8


async def test_offboard_start_refused_or_not_shown(tmp_path):
    _, backend, off = _wired(tmp_path)
    backend._on_statustext("Offboard refused")
    off.fail_start = RuntimeError("COMMAND_DENIED")
    with pytest.raises(VehicleError, match=r"offboard.start\(\) refused: COMMAND_DENIED \(Offboard refused\)"):
        await backend.enter_offboard(PX4)
    off.fail_start = None
    backend._on_heartbeat(1, 1, _hb_json(0))
    clock = iter(range(1000))
    backend._local = lambda: float(next(clock))  # 1 s passes at every read: the 6 s run out at once
    with pytest.raises(VehicleError, match="the offboard mode was not shown by the heartbeat within 6 s"):
        await backend.enter_offboard(PX4)


async def test_offboard_confirmed_by_the_heartbeat(tmp_path):
    _, backend, off = _wired(tmp_path)
    loop = asyncio.get_running_loop()
    off.start = lambda: loop.call_soon_threadsafe(backend._on_heartbeat, 1, 1, _hb_json(4, autopilot=3))
    assert await backend.enter_offboard(ARDUPILOT) == 4  # MAVSDK's Offboard is GUIDED on ArduPilot


async def test_px4_leaves_to_hold_through_offboard_stop(tmp_path):
    _, backend, off = _wired(tmp_path)
    loop = asyncio.get_running_loop()
    off.stop = lambda: loop.call_soon_threadsafe(backend._on_heartbeat, 1, 1, _hb_json(PX4_HOLD, True))
    assert await backend.set_mode(PX4, PX4_HOLD, 8.0, leaving=True)


async def test_ardupilot_modes_by_our_own_do_set_mode(tmp_path):
    _, backend, off = _wired(tmp_path)
    backend._sysid = 1
    loop = asyncio.get_running_loop()
    commands: list[dict] = []

    def send_command(msg):
        f = json.loads(msg.fields_json)
        commands.append(f)
        if len(commands) == 2:  # ArduPilot ignores the first one: resent after 1 s
            loop.call_soon_threadsafe(backend._on_heartbeat, 1, 1, _hb_json(int(f["param2"]), True, 3))
        return SimpleNamespace(fields_json=json.dumps({"result": 0}))

    backend._direct = SimpleNamespace(send_command=send_command)
    backend._MavlinkMessage = lambda name, s, c, ts, tc, fields: SimpleNamespace(
        message_name=name, fields_json=fields)
    assert await backend.set_mode(ARDUPILOT, 17, 8.0, leaving=True)  # BRAKE, never MAVSDK's Hold
    assert off.calls == [] and len(commands) == 2
    assert commands[0]["command"] == 176 and commands[0]["target_system"] == 1 and commands[0]["param2"] == 17


async def test_arm_refused_says_why(tmp_path):
    _, backend, _ = _wired(tmp_path)

    def refuse():
        raise RuntimeError("COMMAND_DENIED")

    backend._action = SimpleNamespace(arm=refuse)
    backend._on_statustext("PreArm: no GPS")
    assert await backend.arm() == (False, "COMMAND_DENIED (PreArm: no GPS)")
    backend._action = SimpleNamespace(arm=lambda: None)
    assert await backend.arm() == (True, "")
