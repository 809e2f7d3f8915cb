"""``--backend mavsdk`` without a vehicle: unit conversions (rad/s → MAVSDK's deg/s), refusals before anything is
sent, the install hint, and the safety guards of the receive path (NaN telemetry, stale position)."""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import subprocess
import sys
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.cli import fly as fly_cli
from offboard.config.fly import add_config_arguments, build_config
from offboard.output.rates import PiRateSetpoint, RateSetpointModel
from offboard.output.thrust import SetpointError
from offboard.telemetry.state import POSITION, LocalPosition
from offboard.vehicle.mavsdk_backend import (
    MAVSDK_INSTALL_HINT,
    MavsdkFlyApp,
    _heartbeat_from_json,
    attitude_rate_deg,
    euler_rad,
    mavsdk_available,
    refusals,
)
from tests.e2e.harness import ROOT

NAN, INF = math.nan, math.inf


def _cfg(*argv: str):
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    return build_config(p.parse_args(["--backend", "mavsdk", *argv]))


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


# ------------------------------------------------------------------ refusals
def test_hover_land_step_are_served():
    for task in ("hover", "land", "step"):
        assert refusals(_cfg("--task", task)) == []


@pytest.mark.parametrize(("argv", "words"), [
    (("--output", "actuator"), "--output actuator"),
    (("--wrench", "sensor"), "--wrench sensor"),
    (("--task", "slide"), "--task slide"),
])
def test_what_mavsdk_cannot_do_is_refused_with_the_way_out(argv, words):
    msgs = refusals(_cfg(*argv))
    assert len(msgs) == 1 and words in msgs[0] and "--backend mavlink" in msgs[0]


async def test_refused_run_exits_2_without_connecting(tmp_path):
    cfg = _cfg("--output", "actuator", "--connect", "udpout://127.0.0.1:9", "--log-dir", str(tmp_path),
               "--no-status", "--summary-json", str(tmp_path / "s.json"))
    app = MavsdkFlyApp(cfg, out=sys.stderr)
    assert await app.run() == 2
    assert app._mavsdk is None and app.stats.sent == 0  # MAVSDK was never created
    doc = json.loads((tmp_path / "s.json").read_text())
    assert doc["backend"] == "mavsdk" and doc["tlog"] is None and "no raw traffic" in doc["tlog_note"]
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


# ------------------------------------------------------------------ receive-path guards (no vehicle needed)
def _active_app(tmp_path) -> MavsdkFlyApp:
    app = MavsdkFlyApp(_cfg("--log-dir", str(tmp_path), "--no-status"), out=sys.stderr)
    app._loop = asyncio.get_running_loop()
    af = app.cfg.airframe
    app.rate_model = PiRateSetpoint(RateSetpointModel(af.inertia, af.rate_time_constants("px4")), None,
                                    1.0 / 250.0, 0.3)
    app.phase, app.sending, app.task_started = "active", True, True
    return app


async def test_non_finite_attitude_fails_safe_and_sends_nothing(tmp_path):
    app = _active_app(tmp_path)
    app._on_euler(1.0, (NAN, 0.0, 0.0), time.perf_counter())
    app._on_rates((0.0, 0.0, 0.0))
    assert app.exit_kind == "failsafe" and not app.sending
    assert "non-finite ATTITUDE" in app._stop_reason
    assert app.stats.sent == 0


async def test_non_finite_position_fails_safe(tmp_path):
    app = _active_app(tmp_path)
    app._on_euler(1.0, (0.0, 0.0, 0.0), time.perf_counter())
    app.phase = "preparing"  # the clock starts, no cycle yet
    app._on_rates((0.0, 0.0, 0.0))
    app.phase = "active"
    app._on_position((0.0, NAN, -2.0), (0.0, 0.0, 0.0))
    assert app.exit_kind == "failsafe" and "non-finite LOCAL_POSITION_NED" in app._stop_reason
    assert app.state.position is None


async def test_stale_position_fails_safe_before_any_setpoint(tmp_path):
    app = _active_app(tmp_path)
    app.state.position = LocalPosition(0.5, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0))
    app.state.stamp(POSITION, 0.5)
    app._on_euler(1.0, (0.0, 0.0, 0.0), time.perf_counter())
    app._on_rates((0.0, 0.0, 0.0))
    assert app.exit_kind == "failsafe" and "stale position_velocity_ned (500 ms old" in app._stop_reason
    assert app.stats.sent == 0
