"""``offboard check`` against the real emulator: ready on the defaults of both personalities, and not ready, each
with its named fix, for a link too slow for the asked rate, a stream the vehicle does not grant, ArduPilot's
GUID_OPTIONS bit 3 clear and PX4's COM_OF_LOSS_T above 1 s; nothing is armed or commanded. And in flight: a
shortfall of a requested stream is said and written into the summary.

The emulator free-runs at ``--speedup max`` (the check sends no setpoint, so there is no lockstep to keep): the
check's window is vehicle time, so its figures do not depend on how fast the machine runs it. The latency line,
whose subject is the wall clock, is judged at 1x in its own ``wall_time`` test.
"""

from __future__ import annotations

import argparse
import asyncio
import json

import pytest
from pymavlink import mavutil

from offboard.check.run import run_check
from offboard.cli import check as check_cli
from offboard.config.fly import add_config_arguments, build_config
from tests.e2e.harness import Truth, app_for, start_emulator, start_vehicle

pytestmark = pytest.mark.e2e

WINDOW = 2.0  # s of vehicle time
# The check counts messages per vehicle second, its window's ends read on MAVLink's clock; what is still in flight
# (a UDP queue, the Zenoh link) at an end moves a count by its lag times the speedup. At --speedup max (30-50x)
# a loaded machine moved the Zenoh health rate to 198.8 Hz and the measured streams past the 57 600 baud budget's
# 50 Hz step (--rate 40) in one make test; at 4x the lag counts a tenth as much.
SPEEDUP = "4"
SENT_BY_CHECK = {"HEARTBEAT", "TIMESYNC", "COMMAND_LONG", "PARAM_REQUEST_READ"}
READ_ONLY_COMMANDS = {511, 512}  # SET_MESSAGE_INTERVAL, REQUEST_MESSAGE


def _ns(*args: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    return p.parse_args(list(args))


def _cfg(url: str, tmp_path, *args: str):
    return build_config(_ns("--connect", url, "--log-dir", str(tmp_path), *args))


async def _check(tmp_path, emu_args=(), app_args=(), truth=False):
    async with start_emulator("--speedup", SPEEDUP, *emu_args, truth=truth) as emu:
        t = await Truth.open(emu.truth_url) if truth else None
        report, extra = await run_check(_cfg(emu.api_url, tmp_path, *app_args), WINDOW)
        if t is not None:
            t.close()
    print(report.render())
    return report, extra, t


def _sent(tlog: str) -> list:
    """Every frame the check sent (its own ids: system 1, component 191)."""
    log = mavutil.mavlink_connection(tlog)
    out = []
    while (m := log.recv_match()) is not None:
        if (m.get_srcSystem(), m.get_srcComponent()) == (1, 191):
            out.append(m)
    return out


def _verdicts(report) -> dict[str, str]:
    return {x.name: x.verdict for x in report.lines}


async def test_px4_defaults_are_ready_and_nothing_is_commanded(tmp_path):
    report, extra, truth = await _check(tmp_path, truth=True)
    assert report.ready and report.exit_code == 0, report.render()
    v = _verdicts(report)
    for name in ("link", "autopilot", "param COM_OF_LOSS_T", "param COM_OBL_RC_ACT", "param MPC_THR_HOVER",
                 "rate ATTITUDE", "rate LOCAL_POSITION_NED", "rate ESTIMATOR_STATUS", "link loss", "estimate spread",
                 "autopilot accuracy", "link budget"):
        assert v[name] == "ok", report.line(name).render()
    assert v["param COM_RC_IN_MODE"] == "warn"  # the emulator has no RC: nobody can take over with sticks
    assert v["rate-loop figures"] == "warn"  # config/vehicles/quad_x.toml is not marked as identified
    assert v["rate-loop gains"] == "ok"  # its gains_px4, measured by offboard verify on this world
    att = report.line("rate ATTITUDE").data
    assert att["requested_hz"] == 250.0 and att["achieved_hz"] == pytest.approx(250.0, rel=0.02)
    assert report.line("link loss").data["lost"] == 0
    spread = report.line("estimate spread").data
    assert max(spread["position_std_m"]) < 0.25 and max(spread["euler_std_rad"][:2]) < 0.01
    # nothing armed, no mode change: the truth's every sample is disarmed in the boot mode
    assert truth is not None and truth.samples and not any(s.armed for s in truth.samples)
    assert len({s.custom_mode for s in truth.samples}) == 1
    sent = _sent(extra["tlog"])
    assert {m.get_type() for m in sent} <= SENT_BY_CHECK
    assert {int(m.command) for m in sent if m.get_type() == "COMMAND_LONG"} <= READ_ONLY_COMMANDS


async def test_ardupilot_is_ready_with_guid_options_bit_3_set(tmp_path):
    report, _, _ = await _check(tmp_path, ("--autopilot", "ardupilot", "--param", "GUID_OPTIONS=8"))
    assert report.ready, report.render()
    v = _verdicts(report)
    assert v["param GUID_OPTIONS"] == "ok" and v["rate EKF_STATUS_REPORT"] == "ok"
    assert v["autopilot accuracy"] == "ok" and report.line("autopilot accuracy").data["message"] == "EKF_STATUS_REPORT"
    assert report.line("autopilot").data["version"] == "4.6.0"


async def test_ardupilot_guid_options_bit_3_clear_is_not_ready(tmp_path):
    report, _, _ = await _check(tmp_path, ("--autopilot", "ardupilot", "--param", "GUID_OPTIONS=0"))
    assert not report.ready and report.exit_code == 2
    line = report.line("param GUID_OPTIONS")
    assert line.verdict == "FAIL" and "param set GUID_OPTIONS 8" in line.fix
    assert [x.name for x in report.lines if x.verdict == "FAIL"] == ["param GUID_OPTIONS"]


async def test_px4_offboard_loss_timeout_above_1_s_is_not_ready(tmp_path):
    report, _, _ = await _check(tmp_path, ("--param", "COM_OF_LOSS_T=2",))
    line = report.line("param COM_OF_LOSS_T")
    assert line.verdict == "FAIL" and line.data["value"] == 2.0
    assert "param set COM_OF_LOSS_T 1" in line.fix
    assert [x.name for x in report.lines if x.verdict == "FAIL"] == ["param COM_OF_LOSS_T"]


async def test_a_stream_the_vehicle_does_not_grant_is_not_ready(tmp_path):
    report, _, _ = await _check(tmp_path, ("--grant-max", "api:ATTITUDE=100", "--grant-max", "api:HOME_POSITION=0"))
    att = report.line("rate ATTITUDE")
    assert att.verdict == "FAIL" and att.data["achieved_hz"] == pytest.approx(100.0, rel=0.02)
    assert "requested 250 Hz, the vehicle sends" in att.text and "(40 %)" in att.text and "--rate" in att.fix
    home = report.line("rate HOME_POSITION")  # refused (DENIED): the flight needs no home stream to fly
    assert home.verdict == "warn" and home.data["request_refused"]
    assert not report.ready


async def test_a_link_too_slow_for_the_rate_is_not_ready(tmp_path, capsys):
    link = tmp_path / "router.toml"
    async with start_emulator("--autopilot", "ardupilot", "--speedup", SPEEDUP, truth=False) as emu:
        link.write_text(f'[link]\nurl = "{emu.api_url}"\nserial_baud = 57600\n')
        code = await asyncio.to_thread(check_cli.main, ["--link", str(link), "--window", str(WINDOW), "--log-dir",
                                                        str(tmp_path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 2 and not out["ready"]
    (budget,) = [x for x in out["lines"] if x["name"] == "link budget"]
    assert budget["verdict"] == "FAIL" and budget["fix"] == "--rate 50"
    assert "serial wire of 57600 baud" in budget["text"] and "at most 50 Hz fits" in budget["text"]


async def test_the_autopilots_own_streams_count_in_the_budget(tmp_path):
    """PX4 streams its "onboard" set unasked (HIGHRES_IMU, ATTITUDE_QUATERNION, ODOMETRY …): measured, they alone
    fill a 115200-baud wire behind a router."""
    link = tmp_path / "router.toml"
    async with start_emulator("--speedup", SPEEDUP, truth=False) as emu:
        link.write_text(f'[link]\nurl = "{emu.api_url}"\nserial_baud = 115200\n')
        report, _ = await run_check(build_config(_ns("--link", str(link), "--log-dir", str(tmp_path))), WINDOW)
    budget = report.line("link budget")
    print(budget.render())
    assert budget.verdict == "FAIL" and budget.data["measured_inbound_bytes_per_s"] > 12_000.0
    own = [s for s in budget.data["inbound"] if s["what"] == "measured, not asked for by the flight"]
    assert {s["message"] for s in own} >= {"HIGHRES_IMU", "ATTITUDE_QUATERNION", "ODOMETRY"}
    assert "not even --rate 20 fits" in budget.text and "turn off the autopilot's own streams" in budget.fix


async def test_a_link_that_cannot_be_opened_is_a_fail_line_not_a_traceback(tmp_path):
    report, _ = await run_check(_cfg("serial:///dev/offboard-check-no-such-port:9600", tmp_path), WINDOW)
    assert not report.ready and [x.name for x in report.lines] == ["link", "link budget"]
    assert "cannot be opened" in report.lines[0].text
    budget = report.line("link budget")  # the flight's own streams, known without a vehicle
    assert budget.verdict == "FAIL" and "not even --rate 20 fits" in budget.text


@pytest.mark.wall_time("the TIMESYNC round trip is wall time: judged only at 1x")
async def test_latency_at_real_time_is_judged(tmp_path):
    """At 1x the TIMESYNC round trip is wall time against wall time: judged, and small on loopback."""
    async with start_emulator(truth=False) as emu:
        report, _ = await run_check(_cfg(emu.api_url, tmp_path), WINDOW)
    line = report.line("link latency")
    assert line.verdict == "ok", line.render()
    assert line.data["samples"] >= 2 and line.data["rtt_median_s"] < 0.05


async def test_a_shortfall_in_flight_is_said_and_in_the_summary(tmp_path):
    async with start_vehicle("--grant-max", "api:LOCAL_POSITION_NED=25") as emu:
        app = app_for(["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", "1"], tmp_path)
        code = await app.run()
    assert code == 0, app.stats.exit_reason
    said = [m for m in app.stats.messages if "stream shortfall" in m]
    assert len(said) == 1 and "LOCAL_POSITION_NED: requested 50 Hz, the vehicle sends" in said[0]
    assert "(50 %)" in said[0]
    rates = app.stats.extra["stream_rates"]
    assert rates["position"]["achieved_hz"] == pytest.approx(25.0, rel=0.02) and rates["position"]["shortfall"]
    assert rates["attitude"]["shortfall"] is None


async def test_torque_output_is_checked_over_zenoh_and_a_missing_session_is_named(tmp_path):
    """--output torque: PX4's allocator matched and its Zenoh side seen (ready), nothing published to PX4; the same
    PX4 without its zenoh module: not ready, the fix named."""
    from tests.e2e.harness import ZENOH_PX4, zenoh_endpoint

    ep = zenoh_endpoint()
    report, extra, _ = await _check(tmp_path / "z", (*ZENOH_PX4, "--zenoh", ep),
                                    ("--output", "torque", "--zenoh", ep))
    lines = {x.name: x for x in report.lines}
    assert report.ready, report.render()
    assert lines["PX4 allocator"].verdict == "ok" and lines["zenoh"].verdict == "ok"
    assert lines["zenoh"].data["health_hz"] > 200.0
    assert "torque-path figures" in lines and "rate-loop figures" not in lines and "rate-loop gains" not in lines
    assert extra["zenoh"]["setpoints"] == 0  # nothing commanded
    report, _, _ = await _check(tmp_path / "none", ZENOH_PX4, ("--output", "torque", "--zenoh", zenoh_endpoint(),
                                                             "--zenoh-timeout", "2"))
    z = next(x for x in report.lines if x.name == "zenoh")
    assert not report.ready and z.verdict == "FAIL" and "zenoh start" in z.text
