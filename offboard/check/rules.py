"""The verdict of each line of ``offboard check`` from what was read and measured (pure: no I/O).

Each function returns one :class:`~offboard.check.report.CheckLine` (or None when the line does not apply); the
reasons behind each threshold are in docs/check.md.
"""

from __future__ import annotations

import math
import re
import statistics
from pathlib import Path
from typing import Any

from offboard.check.probe import Spread
from offboard.check.report import FAIL, OK, WARN, CheckLine
from offboard.config.fly import FlyConfig
from offboard.output.thrust import ThrustModel
from offboard.vehicle.check_rates import StreamRates
from offboard.vehicle.link_budget import LinkBudget, largest_rate, refusal
from offboard.vehicle.personality import Heartbeat, Personality

__all__ = [
    "PARAMS",
    "accuracy_line",
    "autopilot_line",
    "budget_line",
    "latency_line",
    "loss_line",
    "param_lines",
    "rate_lines",
    "rate_loop_gains_line",
    "rate_loop_line",
    "spread_line",
]

PARAMS = {
    "px4": ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_IN_MODE", "MPC_THR_HOVER"),
    "ardupilot": ("GUID_OPTIONS", "GUID_TIMEOUT", "FS_GCS_ENABLE", "MOT_THST_HOVER"),
}
"""The autopilot parameters that decide what happens in offboard control."""

OFFBOARD_LOSS_MAX_S = 1.0  # longest COM_OF_LOSS_T: the last body rates are held that long after the app stops
GUIDED_TIMEOUT_MAX_S = 1.0  # GUID_TIMEOUT beyond which a stopped app's last rates are held "long" (warn)
HOVER_MISMATCH = 0.10  # relative difference of the autopilot's hover thrust and the vehicle file's (warn)
CRITICAL_STREAMS = ("attitude", "position", "ft_sensor", "motors")  # a shortfall here FAILs: limits assume the rate
RTT_WARN_PERIODS = 2.0  # RTT over 2 loop periods (one-way latency over one period): warn
LOSS_RUN = 3  # ATTITUDEs lost in a row that trip the staleness failsafe (3 periods)
LOSS_FAIL_S = 600.0  # expected time to a LOSS_RUN loss below this: FAIL
LOSS_WARN_S = 3600.0  # … below this: warn
ATTITUDE_SPREAD_WARN = 0.01  # rad (0.6°) of roll/pitch spread on the ground
ATTITUDE_SPREAD_FAIL = 0.05  # rad (2.9°)
RATE_SPREAD_WARN = 0.05  # rad/s of body-rate spread on the ground
RATE_SPREAD_FAIL = 0.2
PX4_COM_OBL_RC_ACT = {0: "Position mode", 1: "Altitude mode", 2: "Manual", 3: "Return", 4: "Land", 5: "Hold",
                      6: "Terminate", 7: "Disarm"}
PX4_COM_RC_IN_MODE = {0: "RC only", 1: "MAVLink joystick only", 2: "RC and joystick with fallback",
                      3: "RC or joystick, first kept", 4: "stick input disabled"}
APM_FS_GCS_ENABLE = {0: "disabled", 1: "RTL", 2: "continue mission in AUTO, else RTL", 3: "SmartRTL or RTL",
                     4: "SmartRTL or Land", 5: "Land", 6: "auto DO_LAND_START or RTL", 7: "Brake or Land"}
ESTIMATE_FLAGS = 1 | 2 | 4 | 8 | 32  # attitude, velocity horiz/vert, position horiz rel, position vert abs
ESTIMATE_FLAG_NAMES = {1: "attitude", 2: "horizontal velocity", 4: "vertical velocity",
                       8: "relative horizontal position", 32: "vertical position"}
EKF_FAILSAFE_VARIANCE = 0.8  # ArduPilot FS_EKF_THRESH default: two variances above it trigger the EKF failsafe
TEST_RATIO_WARN = 0.5  # an innovation test ratio above this is half-way to a rejected measurement (1.0)


def _version(sw: int | None) -> tuple[int, int, int] | None:
    if sw is None:
        return None
    return ((sw >> 24) & 0xFF, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF)


def autopilot_line(pers: Personality, hb: Heartbeat, sw: int | None, cfg: FlyConfig) -> CheckLine:
    """Autopilot, firmware version, mode and armed state; the output path against the firmware."""
    v = _version(sw)
    vtext = "version not reported" if v is None else f"firmware {v[0]}.{v[1]}.{v[2]}"
    text = (f"{pers.name} (system {hb.sysid}, component {hb.compid}), {vtext}, in {pers.mode_name(hb.custom_mode)}, "
            f"{'ARMED' if hb.armed else 'disarmed'}")
    data = {"autopilot": pers.name, "sysid": hb.sysid, "compid": hb.compid, "flight_sw_version": sw,
            "version": None if v is None else ".".join(map(str, v)), "mode": pers.mode_name(hb.custom_mode),
            "armed": hb.armed}
    output = cfg.options.output
    if output == "actuator":
        if pers.name == "ardupilot":
            return CheckLine("autopilot", FAIL, text + "; --output actuator: ArduPilot has no actuator setpoint over "
                             "MAVLink", "use --output rates", data)
        if v is not None and v[:2] >= (1, 14):
            return CheckLine("autopilot", FAIL, text + f"; --output actuator: PX4 {v[0]}.{v[1]} drops "
                             "SET_ACTUATOR_CONTROL_TARGET (removed before 1.14)", "use --output rates", data)
    if v is None or v == (0, 0, 0):
        return CheckLine("autopilot", WARN, text + " (unknown: a build without git tags reports 0.0.0)",
                         "nothing needed for --output rates; with --output actuator the vehicle's answer decides",
                         data)
    if hb.armed:
        return CheckLine("autopilot", WARN, text, "check on the ground, disarmed: the spread below includes motion",
                         data)
    return CheckLine("autopilot", OK, text, "", data)


def _param_missing(name: str) -> CheckLine:
    return CheckLine(f"param {name}", WARN, "could not be read (no PARAM_VALUE)",
                     "check the link's parameter protocol (a router that filters PARAM_*?)", {"value": None})


def _hover_line(name: str, value: float, cfg: FlyConfig) -> CheckLine:
    af = cfg.airframe
    model = ThrustModel.from_airframe(af)
    ours = model.fraction_to_command(min(1.0, af.mass * af.gravity / model.total_max))  # the hover command [-]
    data = {"value": value, "vehicle_file_hover": round(float(ours), 4)}
    rel = abs(value - ours) / ours if ours > 0 else math.inf
    text = f"{value:.3f}; the vehicle file's thrust model hovers at {ours:.3f} ({100.0 * rel:.0f} % apart)"
    if not 0.05 <= value <= 0.9:
        return CheckLine(f"param {name}", WARN, text + ": outside 0.05..0.9", f"set {name} to the measured hover "
                         "throttle (offboard identify fits it)", data)
    if rel > HOVER_MISMATCH:
        src = cfg.options.thrust_source
        fix = (f"the flight uses {name} (--thrust-source autopilot): correct it, or fly --thrust-source vehicle"
               if src == "autopilot" else "correct the vehicle file's max_thrust / mass, or the parameter: "
               "offboard identify fits the hover throttle")
        return CheckLine(f"param {name}", WARN, text, fix, data)
    return CheckLine(f"param {name}", OK, text, "", data)


def param_lines(pers: Personality, values: dict[str, float | None], cfg: FlyConfig) -> list[CheckLine]:
    """The autopilot's offboard parameters (:data:`PARAMS`), one line each."""
    out: list[CheckLine] = []
    for name in PARAMS[pers.name]:
        v = values.get(name)
        if v is None or not math.isfinite(v):
            out.append(_param_missing(name))
            continue
        out.append(_param_line(pers, name, v, cfg))
    return out


def _param_line(pers: Personality, name: str, v: float, cfg: FlyConfig) -> CheckLine:
    label, data = f"param {name}", {"value": v}
    iv = int(v)
    if name == "COM_OF_LOSS_T":
        text = f"{v:g} s: PX4 holds the last setpoint that long after the app stops, then COM_OBL_RC_ACT"
        if v > OFFBOARD_LOSS_MAX_S:
            return CheckLine(label, FAIL, text + f" (the last body rates for over {OFFBOARD_LOSS_MAX_S:g} s)",
                             f"param set COM_OF_LOSS_T {OFFBOARD_LOSS_MAX_S:g} (or less)", data)
        return CheckLine(label, OK, text, "", data)
    if name == "COM_OBL_RC_ACT":
        what = PX4_COM_OBL_RC_ACT.get(iv, f"unknown action {iv}")
        text = f"{iv} ({what}) on offboard loss"
        if iv in (6, 7):
            return CheckLine(label, FAIL, text + ": the vehicle falls", "param set COM_OBL_RC_ACT 5 (Hold) or 4 (Land)",
                             data)
        if iv in (2, 3) or iv not in PX4_COM_OBL_RC_ACT:
            return CheckLine(label, WARN, text + (": flies away from the work site" if iv == 3 else
                                                  ": needs a pilot on the sticks" if iv == 2 else ""),
                             "param set COM_OBL_RC_ACT 5 (Hold) or 4 (Land)", data)
        return CheckLine(label, OK, text, "", data)
    if name == "COM_RC_IN_MODE":
        what = PX4_COM_RC_IN_MODE.get(iv, f"unknown mode {iv}")
        text = f"{iv} ({what})"
        if iv == 4:
            return CheckLine(label, WARN, text + ": no pilot can take over with the sticks",
                             "for a first flight keep an RC transmitter bound (COM_RC_IN_MODE 0) to take over", data)
        return CheckLine(label, OK, text + ": a pilot can take over (the app yields to a mode change)", "", data)
    if name == "GUID_OPTIONS":
        text = f"{iv}: bit 3 (thrust as thrust, not climb rate) is {'set' if iv & 8 else 'clear'}"
        if iv & 8:
            return CheckLine(label, OK, text, "", data)
        if cfg.options.set_guid_options:
            return CheckLine(label, WARN, text + "; --set-guid-options: the flight will set it",
                             f"param set GUID_OPTIONS {iv | 8} before the flight to change nothing in it", data)
        return CheckLine(label, FAIL, text + ": offboard fly refuses (the thrust would be a climb rate)",
                         f"param set GUID_OPTIONS {iv | 8}, or fly with --set-guid-options", data)
    if name == "GUID_TIMEOUT":
        text = f"{v:g} s: ArduPilot holds the last body rates that long after the app stops, then levels"
        if v > GUIDED_TIMEOUT_MAX_S:
            return CheckLine(label, WARN, text, f"param set GUID_TIMEOUT {GUIDED_TIMEOUT_MAX_S:g} (the app streams "
                             f"at {cfg.options.rate_hz:g} Hz: a gap of {GUIDED_TIMEOUT_MAX_S:g} s is a stopped app)",
                             data)
        return CheckLine(label, OK, text, "", data)
    if name == "FS_GCS_ENABLE":
        what = APM_FS_GCS_ENABLE.get(iv, f"unknown action {iv}")
        text = f"{iv} (GCS failsafe: {what})"
        if iv in (1, 2, 3, 6):
            return CheckLine(label, WARN, text + ": a lost ground station takes the vehicle away (RTL); the app "
                             "then yields", "param set FS_GCS_ENABLE 5 (Land) or 7 (Brake or Land)", data)
        return CheckLine(label, OK, text, "", data)
    if name in ("MPC_THR_HOVER", "MOT_THST_HOVER"):
        return _hover_line(name, v, cfg)
    return CheckLine(label, OK, f"{v:g}", "", data)


def rate_lines(rates: StreamRates, refused: set[str]) -> list[CheckLine]:
    """Granted against requested rate, one line per stream asked for (``refused``: the keys whose request the
    vehicle did not accept); a shortfall of a stream the flight's limits rest on FAILs, of another warns."""
    out = []
    for key, tally in rates.tallies.items():
        got = tally.achieved_hz
        data = {"requested_hz": tally.requested_hz, "achieved_hz": None if got is None else round(got, 2),
                "samples": tally.n, "window_s": tally.window, "request_refused": key in refused}
        name = f"rate {tally.name}"
        why = rates.shortfall(key)
        if key in refused or why is not None:
            text = (why or f"requested {tally.requested_hz:g} Hz") + ("; the request was refused" if key in refused
                                                                      else "")
            fix = ("the loop runs at the ATTITUDE rate and its staleness limits assume it: --rate what is granted, "
                   "or lift the autopilot's limit (PX4: the MAVLink instance's MAV_x_RATE) or use a faster link"
                   if key == "attitude" else "make the vehicle send it at that rate (a stream it does not have, a "
                   "link too slow), or ask for less")
            out.append(CheckLine(name, FAIL if key in CRITICAL_STREAMS else WARN, text, fix, data))
        elif got is None:
            out.append(CheckLine(name, WARN, f"requested {tally.requested_hz:g} Hz, {tally.n} samples: too few to "
                                 "measure", "a longer --window", data))
        else:
            out.append(CheckLine(name, OK, f"requested {tally.requested_hz:g} Hz, granted {got:.1f} Hz", "", data))
    return out


def latency_line(rtt_s: list[float], rate_hz: float, staleness_s: float, clock_rate: float = 1.0) -> CheckLine:
    """The link's round trip from the app's TIMESYNC requests (local time); ``clock_rate``: vehicle seconds per
    local second (an emulator faster than real time: the round trip is not judged)."""
    if not rtt_s:
        return CheckLine("link latency", WARN, "no TIMESYNC answer in the window: the latency is unknown",
                         "let the autopilot answer TIMESYNC (PX4, ArduPilot do; a router may filter it)", {})
    med, worst = statistics.median(rtt_s), max(rtt_s)
    data = {"rtt_median_s": round(med, 6), "rtt_max_s": round(worst, 6), "samples": len(rtt_s),
            "clock_rate": round(clock_rate, 3)}
    text = f"TIMESYNC round trip median {1e3 * med:.2f} ms, max {1e3 * worst:.2f} ms ({len(rtt_s)} answers)"
    if not 0.67 <= clock_rate <= 1.5:
        return CheckLine("link latency", WARN, text + f"; the vehicle clock runs {clock_rate:.1f}x local time (an "
                         "emulator): the round trip, in local time, is not judged", "check at 1x real time", data)
    period = 1.0 / rate_hz
    if worst / 2.0 > staleness_s:
        return CheckLine("link latency", FAIL, text + f": one way beyond the ATTITUDE staleness limit "
                         f"{1e3 * staleness_s:.0f} ms", "a direct link (serial or a wired network), not a radio",
                         data)
    if med > RTT_WARN_PERIODS * period:
        return CheckLine("link latency", WARN, text + f": one way over a loop period ({1e3 * period:.1f} ms): a dead "
                         "time the rate-loop figures do not contain", "a more direct link, or identify the rate "
                         "loop over this link (offboard identify --write)", data)
    return CheckLine("link latency", OK, text, "", data)


def loss_line(received: int, lost: int, bad_crc: int, attitude_hz: float) -> CheckLine:
    """Frames lost on the link (MAVLink sequence gaps of the autopilot's frames) and corrupted (bad CRC)."""
    total = received + lost
    p = lost / total if total else 0.0
    data = {"received": received, "lost": lost, "bad_crc": bad_crc, "loss": round(p, 6)}
    text = f"{lost} of {total} frames lost ({100.0 * p:.2f} %), {bad_crc} with a bad CRC"
    if total == 0:
        return CheckLine("link loss", WARN, "no frames counted in the window", "a longer --window", data)
    # the staleness failsafe trips on LOSS_RUN ATTITUDEs lost in a row: expected once in 1 / (rate p^3) seconds
    p_eff = (lost + bad_crc) / (total + bad_crc)
    mean_s = math.inf if p_eff == 0.0 else 1.0 / (attitude_hz * p_eff ** LOSS_RUN)
    data["expected_s_to_failsafe"] = None if math.isinf(mean_s) else round(mean_s, 1)
    if mean_s < LOSS_FAIL_S:
        return CheckLine("link loss", FAIL, text + f": {LOSS_RUN} ATTITUDEs lost in a row (the staleness failsafe) "
                         f"about every {mean_s:.0f} s", "a cleaner link (cable, baud, router buffers)", data)
    if mean_s < LOSS_WARN_S:
        return CheckLine("link loss", WARN, text + f": a staleness failsafe about every {mean_s / 60:.0f} min",
                         "a cleaner link (cable, baud, router buffers)", data)
    return CheckLine("link loss", OK, text, "", data)


def spread_line(sp: Spread, landed: bool | None, armed: bool | None, reach_tolerance: float) -> CheckLine:
    """The estimate's spread while on the ground: position against the hover reach rule, attitude and rates."""
    data: dict[str, Any] = {"position_std_m": sp.position_m, "euler_std_rad": sp.euler_rad,
                            "rates_std_rad_s": sp.rates_rad_s, "samples_position": sp.samples_position,
                            "samples_attitude": sp.samples_attitude, "samples_refused": sp.refused}
    if sp.refused:
        return CheckLine("estimate spread", FAIL, f"{sp.refused} attitude/position samples refused (non-finite "
                         "values, or a clock that went back)", "a vehicle that sends NaN cannot be flown: check its "
                         "estimator; a reboot: check again", data)
    if sp.position_m is None or sp.euler_rad is None or sp.rates_rad_s is None:
        return CheckLine("estimate spread", FAIL, f"too few samples ({sp.samples_position} positions, "
                         f"{sp.samples_attitude} attitudes) in the window", "wait for the estimate (ArduPilot: the "
                         "EKF origin), then check again", data)
    pos, eul, rat = max(sp.position_m), max(sp.euler_rad[:2]), max(sp.rates_rad_s)
    text = (f"position std {', '.join(f'{x:.3f}' for x in sp.position_m)} m, roll/pitch std "
            f"{sp.euler_rad[0]:.4f}/{sp.euler_rad[1]:.4f} rad, rate std {max(sp.rates_rad_s):.3f} rad/s")
    moving = armed or landed is False
    if moving:
        text += " (not on the ground: includes motion)"
    if pos > reach_tolerance or eul > ATTITUDE_SPREAD_FAIL or rat > RATE_SPREAD_FAIL:
        return CheckLine("estimate spread", FAIL, text, f"an estimate this noisy cannot hold a hover (reach tolerance "
                         f"{reach_tolerance:g} m): check the sensors, GPS and estimator tuning", data)
    if pos > reach_tolerance / 2 or eul > ATTITUDE_SPREAD_WARN or rat > RATE_SPREAD_WARN or moving:
        return CheckLine("estimate spread", WARN, text, "check on the ground, disarmed, motors still; raise the "
                         "task's [reach] tolerance if the position spread is the estimate's", data)
    return CheckLine("estimate spread", OK, text, "", data)


def accuracy_line(acc: dict[str, Any] | None, pers: Personality) -> CheckLine:
    """The autopilot's own report of its estimate (PX4 ESTIMATOR_STATUS, ArduPilot EKF_STATUS_REPORT)."""
    msg = "ESTIMATOR_STATUS" if pers.name == "px4" else "EKF_STATUS_REPORT"
    if acc is None:
        return CheckLine("autopilot accuracy", WARN, f"no {msg} in the window", f"let the autopilot stream {msg}",
                         {})
    flags = int(acc["flags"])
    missing = [n for bit, n in ESTIMATE_FLAG_NAMES.items() if not flags & bit]
    unreported = sorted(k for k, v in acc.items() if isinstance(v, float) and not math.isfinite(v))
    if unreported:
        return CheckLine("autopilot accuracy", WARN, f"{msg}: {', '.join(unreported)} not finite (not reported)",
                         "the estimator's own figures are missing: judge it by the spread line", acc)
    if pers.name == "px4":
        ratios = {k: acc[k] for k in ("vel_ratio", "pos_horiz_ratio", "pos_vert_ratio")}
        text = (f"{msg}: horizontal accuracy {acc['pos_horiz_accuracy_m']:.2f} m, vertical "
                f"{acc['pos_vert_accuracy_m']:.2f} m, test ratios " + ", ".join(f"{v:.2f}" for v in ratios.values()))
        bad = any(v >= 1.0 for v in ratios.values())
        high = any(v > TEST_RATIO_WARN for v in ratios.values())
    else:
        ratios = {k: acc[k] for k in ("velocity_variance", "pos_horiz_variance", "pos_vert_variance",
                                      "compass_variance")}
        text = f"{msg}: variances " + ", ".join(f"{k.split('_variance')[0]} {v:.2f}" for k, v in ratios.items())
        bad = sum(v > EKF_FAILSAFE_VARIANCE for v in ratios.values()) >= 2
        high = any(v > TEST_RATIO_WARN for v in ratios.values())
    if missing:
        text += f"; no {', '.join(missing)} solution"
    if missing or bad:
        return CheckLine("autopilot accuracy", FAIL, text, "wait for the estimator to converge (GPS fix, EKF "
                         "origin); check its sensors", acc)
    if high:
        return CheckLine("autopilot accuracy", WARN, text, "the estimator rejects some measurements: check its "
                         "sensors before flying", acc)
    return CheckLine("autopilot accuracy", OK, text, "", acc)


def budget_line(budget: LinkBudget, cfg: FlyConfig, autopilot: str | None, extra: tuple[Any, ...],
                measured_in: float | None) -> CheckLine:
    """The link budget with the streams the flight does not ask for as measured on top of the flight's
    (``measured_in`` [B/s] everything measured from the vehicle; None: nothing measured, the flight's own only)."""
    data = {**budget.as_dict(),
            "measured_inbound_bytes_per_s": None if measured_in is None else round(measured_in, 1)}
    text = budget.text() + (" (the flight's streams only: nothing measured)" if measured_in is None else
                            f" (measured now: {measured_in / 1e3:.1f} kB/s from the vehicle)")
    if budget.capacity.bytes_per_s is None:
        return CheckLine("link budget", OK, text, "", data)
    if not budget.fits:
        best = largest_rate(cfg, autopilot, extra)
        own = sum(s.bytes_per_s(budget.signed) for s in extra)
        usable = budget.capacity.usable_bytes_per_s or 0.0
        text = refusal(budget, best) + (f"; the streams the flight does not ask for take {own / 1e3:.1f} kB/s of it"
                                        if own > 0.0 else "")
        if best is not None:
            fix = f"--rate {best:g}"
        elif own > 0.5 * usable:
            fix = ("turn off the autopilot's own streams on this MAVLink instance (PX4: MAV_x_MODE Minimal or "
                   "Onboard at a lower MAV_x_RATE; ArduPilot: SRx_* 0), or a faster link")
        else:
            fix = "a faster link"
        return CheckLine("link budget", FAIL, text, fix, data)
    return CheckLine("link budget", OK, text, "", data)


def rate_loop_line(vehicle_file: str, autopilot: str) -> CheckLine:
    """Whether the vehicle file's rate-loop figures for ``autopilot`` were identified (``offboard identify
    --write`` marks the line it adds with ``# written by offboard identify``)."""
    key = f"time_constants_{autopilot}"
    fix = f"offboard identify --connect URL --arm --vehicle {vehicle_file} --write"
    try:
        text = Path(vehicle_file).read_text(encoding="utf-8")
    except OSError as exc:
        return CheckLine("rate-loop figures", WARN, f"{vehicle_file} cannot be read: {exc}", fix, {})
    section, line = None, None
    for raw in text.splitlines():
        s = raw.strip()
        if s.startswith("[") and not s.startswith("[["):
            section = s.split("#", 1)[0].strip()[1:-1].strip()
        elif section == "rate_loop" and re.match(rf"^{key}\s*=", s):
            line = s
    data = {"file": vehicle_file, "key": f"rate_loop.{key}", "line": line}
    if line is None:
        return CheckLine("rate-loop figures", WARN, f"{vehicle_file} has no [rate_loop] {key}: the defaults are "
                         "used", fix, data)
    if "written by offboard identify" in line:
        return CheckLine("rate-loop figures", OK, f"[rate_loop] {key} identified (offboard identify --write)", "",
                         data)
    return CheckLine("rate-loop figures", WARN, f"[rate_loop] {key} not marked as identified for {autopilot} (the "
                     "desired inertia is realised only with the autopilot's real rate loop)", fix, data)


def rate_loop_gains_line(airframe: Any, vehicle_file: str, autopilot: str) -> CheckLine:
    """Whether the vehicle file carries ``autopilot``'s rate-loop gains (``[rate_loop] gains_<autopilot>``, the
    angular acceleration the rate loop realises per one the rates output asks, as ``offboard verify`` measures it):
    all 1 (or absent) asks through J/T_r alone, and the body comes out heavier by the loop's own fraction."""
    key = f"gains_{autopilot}"
    gains = airframe.rate_gains(autopilot)
    data = {"file": vehicle_file, "key": f"rate_loop.{key}", "gains": list(gains)}
    if gains == (1.0, 1.0, 1.0):
        return CheckLine("rate-loop gains", WARN, f"[rate_loop] {key} not measured (1, 1, 1: the rate loop taken to "
                         "realise the asked angular acceleration; the real PX4 SIH realised 0.80 in roll and pitch, "
                         "the body 23-26 % heavy)",
                         f"offboard verify --connect URL --arm --vehicle {vehicle_file} --write-rate-gains", data)
    return CheckLine("rate-loop gains", OK, f"[rate_loop] {key} = {list(gains)} (offboard verify's; measured with "
                     "one desired body: verify again for another)", "", data)
