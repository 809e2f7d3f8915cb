"""``offboard identify --output torque|motors``: fly the torque identification (or read its CSV), fit, write.

The flight is ``config/tasks/identify_torque.toml`` (η* steps on every axis, both directions, while holding
altitude) on the chosen torque output; the fit is :func:`offboard.identification.torque.fit_torque`; ``--write``
puts the fitted gain (``[torque_path] gain``), the body's damping (``[body] angular_damping``) and the rotors' lag
(``[rotors] time_constant``) into the vehicle file the flight flew with, those lines only, when every axis fits
with R² ≥ ``--min-r2``. ``--csv FLIGHT.csv`` fits a flight flown before (with ``--vehicle`` the file it flew
with). Exit codes as ``offboard identify``: 0 done, 1 not written (poor fit), 2 refused or unreadable, 3 the
flight did not complete.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from offboard.identification.torque import AXES, TorqueFit, fit_torque, load_torque_record

__all__ = ["main_torque", "write_vehicle_torque_path"]


def _fmt3(v: tuple[float, float, float], f: str = ".5g") -> str:
    return "[" + ", ".join(format(x, f) for x in v) + "]"


def write_vehicle_torque_path(path: str | Path, fit: TorqueFit) -> None:
    """Write ``fit`` into a vehicle file: ``[torque_path] gain``, ``[body] angular_damping`` (each axis at least
    0) and ``[rotors] time_constant``; the result is validated as a vehicle file before it replaces the old one.

    Raises
    ------
    OSError, ValueError
        The file cannot be read or written, or is not a valid vehicle file afterwards.
    """
    from offboard.identification.identify import _check_vehicle_text, with_entry

    p = Path(path)
    text = p.read_text(encoding="utf-8")
    tomllib.loads(text)
    damping = tuple(max(0.0, d) for d in fit.damping)
    text = with_entry(text, "torque_path", "gain", _fmt3(fit.gain))
    text = with_entry(text, "body", "angular_damping", _fmt3(damping))  # type: ignore[arg-type]
    text = with_entry(text, "rotors", "time_constant", f"{fit.motor_lag:.4g}")
    _check_vehicle_text(p, text, "torque_path.gain")
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, p)


def main_torque(p: argparse.ArgumentParser, ns: argparse.Namespace) -> int:
    """The torque mode of ``offboard identify`` (see the module docstring)."""
    from offboard.config.airframe import load_airframe
    from offboard.config.fly import CONFIG_DIR
    from offboard.identification.identify import _run_flight
    from offboard.physics.params import ParameterError

    if ns.from_tlog is not None:
        p.error("--output torque identifies from the flight's CSV: give --csv FLIGHT.csv (with --vehicle), not "
                "--from-tlog")
    if ns.motor_lead is not None:
        p.error("--motor-lead changes the torque asked of the rotors: identify the torque path without it")
    ns.vehicle = ns.vehicle or str(CONFIG_DIR / "vehicles/quad_x.toml")
    flight: dict[str, Any] | None = None
    if ns.csv is None:
        if ns.connect is None and ns.link is None:
            p.error("give --connect URL (or --link FILE) to fly the torque identification, or --csv FILE")
        if ns.task not in (None, "step"):
            p.error(f"offboard identify --output {ns.output} flies the step task, not --task {ns.task}")
        ns.task = "step"
        ns.task_file = ns.task_file or str(CONFIG_DIR / "tasks/identify_torque.toml")
        try:
            code, flight = _run_flight(ns)
        except ParameterError as exc:
            print(f"offboard identify: invalid configuration, nothing was sent: {exc}", file=sys.stderr)
            return 2
        if not str(flight["exit_reason"]).endswith(": complete"):
            print(f"offboard identify: the flight did not complete ({flight['exit_reason']}): nothing fitted",
                  file=sys.stderr)
            return code or 3
        csv_path = Path(flight["csv"])
    else:
        csv_path = Path(ns.csv)
    try:
        af = load_airframe(ns.vehicle)
        rec = load_torque_record(csv_path)
        fit = fit_torque(rec, np.array(af.inertia), af.angular_damping, af.torque_gain, af.motor_time_constant or 0.03)
    except (OSError, ValueError, ParameterError) as exc:
        print(f"offboard identify: {exc}", file=sys.stderr)
        return 2
    result: dict[str, Any] = {
        "output": ns.output, "csv": str(csv_path), "vehicle": ns.vehicle, "samples": fit.samples,
        "windows": fit.windows, "motor_lag_s": fit.motor_lag,
        "axes": {a: {"gain": fit.gain[i], "damping_nms_per_rad": fit.damping[i],
                     "accel_per_torque": fit.accel_gain[i], "r_squared": fit.r_squared[i]}
                 for i, a in enumerate(AXES)},
        "flown_with": {"gain": list(af.torque_gain), "angular_damping": list(af.angular_damping),
                       "motor_time_constant": af.motor_time_constant},
        "written": None,
    }
    if flight is not None:
        result["flight"] = flight
    code = 0
    if ns.write:
        weak = [a for i, a in enumerate(AXES) if not fit.r_squared[i] >= ns.min_r2]
        if weak:
            print(f"offboard identify: not written: fit quality below {ns.min_r2} on {', '.join(weak)}",
                  file=sys.stderr)
            code = 1
        else:
            try:
                write_vehicle_torque_path(ns.vehicle, fit)
            except (OSError, ValueError) as exc:
                print(f"offboard identify: cannot update {ns.vehicle}: {exc}", file=sys.stderr)
                return 2
            result["written"] = {"file": ns.vehicle, "torque_path.gain": list(fit.gain),
                                 "body.angular_damping": [max(0.0, d) for d in fit.damping],
                                 "rotors.time_constant": fit.motor_lag}
    if ns.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"torque path ({ns.output}), {fit.samples} samples in {fit.windows} windows; rotors' lag "
              f"{fit.motor_lag:.4f} s")
        for i, a in enumerate(AXES):
            print(f"  {a:5s}: delivered/asked {fit.gain[i]:.3f}   damping {fit.damping[i]:.4f} N m s/rad   "
                  f"{fit.accel_gain[i]:.1f} rad/s^2 per N m   R^2 = {fit.r_squared[i]:.3f}")
        if result["written"]:
            print(f"wrote [torque_path] gain, [body] angular_damping and [rotors] time_constant into {ns.vehicle}")
    return code
