"""One ``offboard check``: connect, ask for the flight's streams, read the parameters, measure, judge.

Through the flight's own MAVLink backend (:class:`~offboard.vehicle.mavlink_backend.MavlinkBackend`, with the
ardupilotmega dialect so that ArduPilot's EKF_STATUS_REPORT is read): its connect and binding, its stream
requests (SET_MESSAGE_INTERVAL, the same list a flight asks for), its parameter reads and AUTOPILOT_VERSION
request. Besides those requests and the app's 1 Hz HEARTBEAT and TIMESYNC, nothing is sent: no setpoint, no mode
change, no arming, no PARAM_SET. Every wait has a timeout on the vehicle clock (local time before the vehicle
clock exists) and says what did not come.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from offboard.check.probe import Probe
from offboard.check.px4_zenoh import new_zenoh, torque_path_line, zenoh_lines
from offboard.check.report import FAIL, OK, CheckLine, CheckReport
from offboard.check.rules import (
    PARAMS,
    accuracy_line,
    autopilot_line,
    budget_line,
    latency_line,
    loss_line,
    param_lines,
    rate_lines,
    rate_loop_gains_line,
    rate_loop_line,
    spread_line,
)
from offboard.config.fly import ZENOH_OUTPUTS, FlyConfig
from offboard.telemetry.state import ATTITUDE
from offboard.vehicle.check_rates import RateTap, StreamRates
from offboard.vehicle.link_budget import (
    HEARTBEAT_HZ,
    TIMESYNC_HZ,
    Stream,
    flight_budget,
    flight_streams,
    stream_message_id,
)
from offboard.vehicle.mavlink_backend import MavlinkBackend
from offboard.vehicle.personality import Personality, VehicleError, personality_from_heartbeat

__all__ = ["ACCURACY_HZ", "SETTLE_S", "CheckBackend", "run_check"]

SETTLE_S = 0.5  # vehicle time [s] after the stream requests before anything is counted
ACCURACY_HZ = 2.0  # the accuracy report's rate asked for
CLOCK_TIMEOUT_S = 5.0  # local time [s] for the first stamped message after the stream requests
ACCURACY_MSG = {"px4": ("ESTIMATOR_STATUS", 230), "ardupilot": ("EKF_STATUS_REPORT", 193)}


class CheckBackend(MavlinkBackend):
    """The flight's MAVLink backend with the ardupilotmega dialect (a superset of common: EKF_STATUS_REPORT)."""

    dialect_name = "ardupilotmega"


async def run_check(cfg: FlyConfig, window: float = 3.0, say: Callable[[str], None] = lambda _t: None,
                    backend: MavlinkBackend | None = None) -> tuple[CheckReport, dict[str, Any]]:
    """Check the vehicle and link of ``cfg`` over ``window`` [s of vehicle time]; the report and extra figures
    (the .tlog of the check's traffic, the backend's counters). Never raises for a vehicle or link problem: each
    is a FAIL line."""
    report = CheckReport()
    probe = Probe(cfg, say)
    be = backend if backend is not None else CheckBackend(cfg)
    be.on_vehicle_message = probe.on_vehicle_message
    rates = StreamRates(window=window, settle=SETTLE_S)
    extra: dict[str, Any] = {}
    z = None
    if cfg.options.output in ZENOH_OUTPUTS:  # the router first, as a flight does: PX4 retries every 5 s
        z = new_zenoh(cfg)
        try:
            await z.start()
        except VehicleError as exc:
            report.add(CheckLine("zenoh", FAIL, str(exc), "pip install 'idapbc-offboard[zenoh]'; a free --zenoh port"))
            z = None
    try:
        await be.open(RateTap(probe, rates, lambda: be.waits.now()))
    except (OSError, ValueError, VehicleError) as exc:
        report.add(CheckLine("link", FAIL, f"{cfg.link.url} cannot be opened: {exc}",
                             "check the URL (offboard fly --help), the device and its permissions"))
        report.add(_unmeasured_budget(cfg))
        return report, extra
    probe.now = be.waits.now
    try:
        await _check(cfg, be, probe, rates, window, report, z, say)
    except VehicleError as exc:
        report.add(CheckLine("link", FAIL, str(exc), "check the wiring, the URL and the autopilot's MAVLink "
                             "instance (PX4: MAV_x_CONFIG, mode Onboard; ArduPilot: SERIALx_PROTOCOL 2)"))
        if not any(x.name == "link budget" for x in report.lines):
            report.add(_unmeasured_budget(cfg))
    finally:
        extra = be.summary()
        if z is not None:
            extra["zenoh"] = z.summary()
            await z.close()
        be.close()
    return report, extra


async def _check(cfg: FlyConfig, be: MavlinkBackend, probe: Probe, rates: StreamRates, window: float,
                 report: CheckReport, z: Any = None, say: Callable[[str], None] = lambda _t: None) -> None:
    hb = await be.connect()
    report.add(CheckLine("link", OK, f"{cfg.link.url}: heartbeat of system {hb.sysid}, component {hb.compid}",
                         "", {"url": cfg.link.url, "sysid": hb.sysid, "compid": hb.compid}))
    pers = personality_from_heartbeat(hb.autopilot, cfg.options.autopilot)
    streams = flight_streams(cfg)
    refused: set[str] = set()
    for key, hz in streams:  # one by one, to know which the vehicle refused
        if await be.request_streams([(key, hz)], pers):
            refused.add(key)
    acc_name, acc_id = ACCURACY_MSG[pers.name]
    link = be.link
    assert link is not None
    if not await link.set_message_interval(acc_id, ACCURACY_HZ):
        refused.add(acc_name)
    if not await be.waits.wait_for(lambda: not math.isnan(be.waits.now()), CLOCK_TIMEOUT_S):
        raise VehicleError(f"no stamped telemetry within {CLOCK_TIMEOUT_S:g} s of asking for the streams "
                           "(ATTITUDE, LOCAL_POSITION_NED …): the vehicle sends heartbeats only")
    t0 = be.waits.now()
    rates.expect([*streams, (acc_name, ACCURACY_HZ)], t0)
    probe.rates = rates  # the accuracy report is counted from the message tap (no sample kind of its own)
    longest = max(t.window for t in rates.tallies.values())
    probe.measure(t0 + SETTLE_S, t0 + SETTLE_S + window)
    values = {name: await be.get_param(name) for name in PARAMS[pers.name]}
    sw = await be.flight_sw_version()
    done = await be.waits.wait_for(
        lambda: all(t.complete(be.waits.now()) for t in rates.tallies.values())
        and be.waits.now() >= t0 + SETTLE_S + window, SETTLE_S + longest + 5.0)
    if not done and math.isnan(be.waits.now()):
        raise VehicleError("the vehicle went silent during the measurement")
    be.refuse_rivals()
    _judge(cfg, be, probe, rates, refused, pers, hb, values, sw, report)
    if cfg.options.output in ZENOH_OUTPUTS:
        for line in await zenoh_lines(cfg, be, pers, z, say):
            report.add(line)


def _judge(cfg: FlyConfig, be: MavlinkBackend, probe: Probe, rates: StreamRates, refused: set[str],
           pers: Personality, hb: Any, values: dict[str, float | None], sw: int | None, report: CheckReport) -> None:
    report.add(autopilot_line(pers, probe.heartbeat or hb, sw, cfg))
    for line in param_lines(pers, values, cfg):
        report.add(line)
    for line in rate_lines(rates, refused):
        report.add(line)
    report.add(latency_line(probe.rtt_s, cfg.options.rate_hz, probe.state.limit(ATTITUDE),
                            probe.state.clock.rate))
    att = rates.tallies["attitude"].achieved_hz or cfg.options.rate_hz
    bad_crc = be.conn.codec.stats.bad_crc if be.conn is not None else 0
    report.add(loss_line(probe.sequence.received, probe.sequence.lost, bad_crc, att))
    report.add(spread_line(probe.spread(), probe.landed, probe.armed, cfg.task.reach.tolerance))
    report.add(accuracy_line(probe.accuracy, pers))
    asked = {stream_message_id(k, pers.name) for k, _ in flight_streams(cfg)}
    on_top = {0: HEARTBEAT_HZ, 111: TIMESYNC_HZ}  # already in the budget at 1 Hz each
    measured = probe.message_rates()
    extra = tuple(Stream(mid, hz - on_top.get(mid, 0.0), "measured, not asked for by the flight")
                  for mid, (_name, hz, _b) in sorted(measured.items())
                  if mid not in asked and hz - on_top.get(mid, 0.0) > 0.0)
    budget = flight_budget(cfg, pers.name, extra_inbound=extra)
    report.add(budget_line(budget, cfg, pers.name, extra, sum(b for _n, _hz, b in measured.values())))
    if cfg.options.output in ZENOH_OUTPUTS:  # PX4's rate loop is bypassed: the torque path's own figures matter
        report.add(torque_path_line(cfg.vehicle_file))
    else:
        report.add(rate_loop_line(cfg.vehicle_file, pers.name))
        if cfg.options.output == "rates":  # the actuator output has no rate loop between the law and the mixer
            report.add(rate_loop_gains_line(cfg.airframe, cfg.vehicle_file, pers.name))


def _unmeasured_budget(cfg: FlyConfig) -> CheckLine:
    """The budget of the flight's own streams, when nothing could be measured."""
    ap = cfg.options.autopilot if cfg.options.autopilot != "auto" else None
    return budget_line(flight_budget(cfg, ap), cfg, ap, (), None)
