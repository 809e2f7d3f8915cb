"""``offboard check --output torque|motors``: the lines of PX4's Zenoh set-up, known before arming.

The same preparation as a flight's (:mod:`offboard.vehicle.px4_zenoh`): PX4's ``CA_ROTOR*`` read over MAVLink and
its allocator matched to the vehicle file's rotors; the router (or client) opened before the MAVLink connect, PX4's
tokens, inputs and a first ``vehicle_angular_velocity`` waited for on the vehicle clock. Nothing is published to
PX4 (no publisher puts anything: no setpoint, no ``offboard_control_mode``).
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from pathlib import Path

from offboard.check.report import FAIL, OK, WARN, CheckLine
from offboard.config.fly import FlyConfig
from offboard.output.px4_allocator import Px4Mix, Px4RotorGeometry, ca_param_names
from offboard.physics.params import ParameterError
from offboard.vehicle.mavlink_backend import MavlinkBackend
from offboard.vehicle.personality import Personality, VehicleError
from offboard.vehicle.px4_zenoh import HEALTH_TOPIC, INPUTS, ZENOH_STALE_S, Px4Zenoh

__all__ = ["new_zenoh", "torque_path_line", "zenoh_lines"]

RATE_WINDOW_S = 1.0  # vehicle time [s] over which PX4's vehicle_angular_velocity is counted


def new_zenoh(cfg: FlyConfig) -> Px4Zenoh:
    """The flight's Zenoh side of ``cfg`` (not started)."""
    o = cfg.options
    return Px4Zenoh(o.output, o.zenoh, o.zenoh_mode, ZENOH_STALE_S)


async def zenoh_lines(cfg: FlyConfig, be: MavlinkBackend, pers: Personality, z: Px4Zenoh | None,
                      say: Callable[[str], None]) -> list[CheckLine]:
    """The allocator and Zenoh lines of ``cfg``'s torque or motor output (``z`` started, or None when it could not
    be: its FAIL line is in the report already)."""
    o = cfg.options
    if pers.name != "px4":
        return [CheckLine("zenoh", FAIL, f"--output {o.output}: {pers.name} has no thrust/torque or motor input for "
                          "a companion", "use --output rates")]
    out: list[CheckLine] = []
    params = {n: await be.get_param(n) for n in ca_param_names()}
    try:
        af = cfg.airframe
        mix = Px4Mix(Px4RotorGeometry.from_params(params), af.rotor_positions, af.rotor_spin)
        out.append(CheckLine("PX4 allocator", OK, "CA_ROTOR_COUNT 4; the vehicle file's rotors 1-4 are PX4's "
                             f"{', '.join(str(j) for j in mix.order)} (direction and spin agree)", "",
                             {"order": list(mix.order)}))
    except ParameterError as exc:
        out.append(CheckLine("PX4 allocator", FAIL, str(exc), "fix the vehicle file's [rotors] or PX4's CA_ROTOR*",
                             {k: v for k, v in params.items()}))
    if z is None:
        return out
    try:
        await z.open(be.waits.wait_for, say, o.zenoh_timeout)
    except VehicleError as exc:
        out.append(CheckLine("zenoh", FAIL, str(exc), "see docs/px4-zenoh.md, 'The PX4 side'",
                             {"endpoint": o.zenoh, "mode": o.zenoh_mode}))
        return out
    n0, t0 = z.rate_samples, be.waits.now()
    await be.waits.sleep(RATE_WINDOW_S)
    span = be.waits.now() - t0
    hz = (z.rate_samples - n0) / span if span > 0 else 0.0
    data = {"endpoint": o.zenoh, "mode": o.zenoh_mode, "px4": z.summary()["px4"], "inputs": list(INPUTS[o.output]),
            "health_hz": hz}
    text = (f"{o.zenoh} ({o.zenoh_mode}): PX4 {data['px4']} subscribes {', '.join(INPUTS[o.output])}; "
            f"{HEALTH_TOPIC} {hz:.0f} Hz")
    if hz < 100.0:
        out.append(CheckLine("zenoh", WARN, text + " (expected 250 Hz)", "check PX4's load and the link to it",
                             data))
    else:
        out.append(CheckLine("zenoh", OK, text, "", data))
    return out


def torque_path_line(vehicle_file: str) -> CheckLine:
    """Whether the vehicle file's torque path was identified (``[torque_path] gain``, by ``offboard identify
    --output torque --write``)."""
    fix = f"offboard identify --connect URL --arm --output torque --vehicle {vehicle_file} --write"
    try:
        data = tomllib.loads(Path(vehicle_file).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        return CheckLine("torque-path figures", WARN, f"{vehicle_file} cannot be read: {exc}", fix, {})
    gain = data.get("torque_path", {}).get("gain")
    damping = data.get("body", {}).get("angular_damping")
    figs = {"file": vehicle_file, "gain": gain, "angular_damping": damping}
    if gain is None:
        return CheckLine("torque-path figures", WARN, f"{vehicle_file} has no [torque_path] gain: the torque asked is "
                         "taken as the torque delivered, and the body's damping as "
                         f"{damping if damping is not None else 'zero'}", fix, figs)
    return CheckLine("torque-path figures", OK, f"[torque_path] gain {gain}, [body] angular_damping {damping}", "",
                     figs)
