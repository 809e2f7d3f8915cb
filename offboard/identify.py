"""``offboard identify --from-tlog FLIGHT.tlog``: the autopilot's rate loop and hover thrust from a flight's record.

Reads the .tlog every ``offboard fly`` writes (all MAVLink traffic, both directions): the body-rate setpoints the
app sent (SET_ATTITUDE_TARGET with ATTITUDE_IGNORE, stamped with the vehicle's time_boot_ms) and the body rates and
attitude the autopilot reported (ATTITUDE), plus LOCAL_POSITION_NED for the vertical velocity. Per axis it fits a
first-order-plus-dead-time model (:func:`offboard.identification.fit_first_order_delay`) and reports its 63 % rise
time (dead time + time constant: the T_r the rate conversion uses) and its quality; it fits the hover thrust from
``v̇_z = g − c · thrust · cos φ cos θ``. With ``--vehicle FILE --write`` the rise times are written into the
vehicle file's ``[rate_loop]`` table for the autopilot that flew (``time_constants_px4`` or
``time_constants_ardupilot``), keeping the other tables.

Fly ``offboard fly --task step`` (η* steps in hover, ``config/tasks/step.toml``) for a well-excited record. A fit
whose R² is below ``--min-r2`` (default 0.8) is reported and not written. This is the offline half of
identification; flying dedicated body-rate steps per axis is not built yet.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w

from offboard.identification import FirstOrderFit, HoverThrustFit, fit_first_order_delay, fit_hover_thrust

__all__ = ["RateRecord", "identify", "load_rate_record", "main"]

ATTITUDE_IGNORE = 128
AXES = ("roll", "pitch", "yaw")
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_ARDUPILOTMEGA = 3


@dataclass(frozen=True)
class RateRecord:
    """Time series from one flight, on the vehicle's clock [s].

    Attributes
    ----------
    t : array
        ATTITUDE sample times [s] while rate setpoints were being sent.
    rates : array (n, 3)
        Measured body rates [rad/s], body FRD.
    setpoints : array (n, 3)
        Body-rate setpoint [rad/s] in force at each sample (the last one sent before it).
    thrust : array (n,)
        Normalised thrust [0..1] in force at each sample.
    tilt_cos : array (n,)
        cos φ cos θ at each sample.
    t_vz, vz : arrays
        LOCAL_POSITION_NED times [s] and vertical velocity [m/s] (NED, down positive).
    autopilot : str
        ``"px4"``, ``"ardupilot"`` or ``"unknown"``, from the autopilot's HEARTBEAT.
    """

    t: np.ndarray
    rates: np.ndarray
    setpoints: np.ndarray
    thrust: np.ndarray
    tilt_cos: np.ndarray
    t_vz: np.ndarray
    vz: np.ndarray
    autopilot: str


def load_rate_record(path: str | Path) -> RateRecord:
    """Read a .tlog into a :class:`RateRecord`.

    Raises
    ------
    ValueError
        If the file has no body-rate setpoints or no ATTITUDE while they were sent.
    FileNotFoundError
        If the file does not exist.
    """
    from pymavlink import mavutil

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such .tlog: {p}")
    mlog = mavutil.mavlink_connection(str(p), dialect="common")
    sp_t: list[float] = []
    sp_v: list[tuple[float, float, float, float]] = []
    att: list[tuple[float, float, float, float, float, float]] = []
    pos: list[tuple[float, float]] = []
    autopilot = "unknown"
    while True:
        m = mlog.recv_match(blocking=False)
        if m is None:
            break
        kind = m.get_type()
        if kind == "SET_ATTITUDE_TARGET" and m.type_mask & ATTITUDE_IGNORE:
            v = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust)
            if all(math.isfinite(x) for x in v):
                sp_t.append(m.time_boot_ms * 1e-3)
                sp_v.append(v)
        elif kind == "ATTITUDE" and m.get_srcComponent() == 1:
            att.append((m.time_boot_ms * 1e-3, m.roll, m.pitch, m.rollspeed, m.pitchspeed, m.yawspeed))
        elif kind == "LOCAL_POSITION_NED" and m.get_srcComponent() == 1:
            pos.append((m.time_boot_ms * 1e-3, m.vz))
        elif kind == "HEARTBEAT" and m.get_srcComponent() == 1 and autopilot == "unknown":
            autopilot = {MAV_AUTOPILOT_PX4: "px4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}.get(m.autopilot, autopilot)
    if len(sp_t) < 5:
        raise ValueError(f"{p}: no body-rate setpoints (SET_ATTITUDE_TARGET, type_mask 128) in this record: "
                         "identify from a flight flown with --output rates")
    order = np.argsort(sp_t, kind="stable")
    sp_t_sorted = [sp_t[i] for i in order]
    sp_sorted = [sp_v[i] for i in order]
    att.sort()
    rows = []
    for t, roll, pitch, p_, q_, r_ in att:
        # The setpoint the autopilot held over the interval after this sample: the app answers each ATTITUDE with
        # a setpoint stamped with that sample's time, so take the last one stamped at or before it.
        i = bisect.bisect_right(sp_t_sorted, t) - 1
        if i < 0 or t - sp_t_sorted[i] > 0.05:
            continue  # before streaming started, or a gap: not part of the record
        rows.append((t, p_, q_, r_, *sp_sorted[i], math.cos(roll) * math.cos(pitch)))
    if len(rows) < 20:
        raise ValueError(f"{p}: fewer than 20 ATTITUDE samples while rate setpoints were streaming")
    a = np.array(rows)
    keep = np.concatenate([[True], np.diff(a[:, 0]) > 0])  # drop duplicated stamps
    a = a[keep]
    posa = np.array(sorted(pos)) if pos else np.zeros((0, 2))
    return RateRecord(a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7], a[:, 8], posa[:, 0], posa[:, 1], autopilot)


def identify(record: RateRecord, gravity: float = 9.81) -> tuple[dict[str, FirstOrderFit], HoverThrustFit | None]:
    """Fit each axis's rate-loop time constant and, when the record allows, the hover thrust."""
    fits = {}
    for i, axis in enumerate(AXES):
        fits[axis] = fit_first_order_delay(record.t, record.setpoints[:, i], record.rates[:, i], max_delay=0.05)
    hover = None
    if record.t_vz.size >= 20:
        # Vertical velocity at the ATTITUDE sample times, where the thrust and tilt are known.
        inside = (record.t >= record.t_vz[0]) & (record.t <= record.t_vz[-1])
        if np.count_nonzero(inside) >= 20:
            t = record.t[inside]
            vz = np.interp(t, record.t_vz, record.vz)
            try:
                hover = fit_hover_thrust(t, record.thrust[inside], record.tilt_cos[inside], vz, gravity)
            except ValueError:
                hover = None
    return fits, hover


def _write_vehicle(path: Path, autopilot: str, taus: Sequence[float]) -> None:
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    data.setdefault("rate_loop", {})[f"time_constants_{autopilot}"] = [round(float(x), 5) for x in taus]
    path.write_text(tomli_w.dumps(data), encoding="utf-8")


def main(argv: Sequence[str] | None = None) -> int:
    """``offboard identify --from-tlog FILE [--vehicle FILE --write] [--json]``; exit 2 on bad input."""
    p = argparse.ArgumentParser(prog="offboard identify", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--from-tlog", required=True, help="the .tlog of a flight flown with --output rates")
    p.add_argument("--vehicle", help="vehicle TOML file to update with --write")
    p.add_argument("--write", action="store_true", help="write the fitted time constants into --vehicle")
    p.add_argument("--min-r2", type=float, default=0.8, help="smallest fit quality R^2 accepted for --write")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    args = p.parse_args(list(argv) if argv is not None else None)
    if args.write and not args.vehicle:
        p.error("--write needs --vehicle FILE")
    try:
        record = load_rate_record(args.from_tlog)
        fits, hover = identify(record)
    except (OSError, ValueError) as exc:
        print(f"offboard identify: {exc}", file=sys.stderr)
        return 2
    result = {
        "autopilot": record.autopilot,
        "samples": int(record.t.size),
        "duration_s": float(record.t[-1] - record.t[0]),
        "rate_loop": {a: {"rise_time_63_s": f.rise_time_63, "time_constant_s": f.time_constant, "delay_s": f.delay,
                          "r_squared": f.r_squared, "rms_error": f.rms_error} for a, f in fits.items()},
        "hover_thrust": None if hover is None else {"value": hover.hover_thrust, "r_squared": hover.r_squared},
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"autopilot {record.autopilot}, {result['samples']} samples over {result['duration_s']:.1f} s")
        for a, f in fits.items():
            print(f"  {a:5s}: 63 % rise {f.rise_time_63:.4f} s (T_r {f.time_constant:.4f} s + delay {f.delay:.3f} s)"
                  f"   R^2 = {f.r_squared:.3f}   rms {f.rms_error:.4f} rad/s")
        if hover is not None:
            print(f"  hover thrust {hover.hover_thrust:.4f}   R^2 = {hover.r_squared:.3f}")
    if args.write:
        weak = [a for a, f in fits.items() if f.r_squared < args.min_r2]
        if weak:
            print(f"offboard identify: not written: fit quality below {args.min_r2} on {', '.join(weak)}; "
                  "fly a record with steps on those axes", file=sys.stderr)
            return 1
        if record.autopilot not in ("px4", "ardupilot"):
            print("offboard identify: not written: the autopilot is unknown in this record", file=sys.stderr)
            return 1
        path = Path(args.vehicle)
        try:
            _write_vehicle(path, record.autopilot, [fits[a].rise_time_63 for a in AXES])
        except (OSError, tomllib.TOMLDecodeError) as exc:
            print(f"offboard identify: cannot update {path}: {exc}", file=sys.stderr)
            return 2
        print(f"wrote rate_loop.time_constants_{record.autopilot} into {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
