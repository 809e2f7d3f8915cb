"""The effective configuration of a flight: TOML files plus command-line overrides, validated before any I/O.

Sources, later ones win::

    config/vehicles/<name>.toml   the vehicle (offboard.config.airframe)          --vehicle FILE
    config/desired/<name>.toml    the desired physics [desired]            --desired FILE
    config/tasks/<task>.toml      the task [task], [slide], [position_loop], [identify]
                                                                           --task-file FILE (default: by --task)
    config/links/<name>.toml      the link [link]                          --link FILE
    flags                         --connect URL, --desired-mass, --desired-inertia a,b,c (or 9 values),
                                  --stiffness a,b,c, --damping-thrust k, --damping-rot a,b,c, --altitude, ...

Everything is checked when :func:`build_config` runs: a bad value raises :class:`ParameterError` with a message
that names it and says what to change, and nothing has been sent to a vehicle yet. ``offboard config show``
prints the effective configuration as TOML (the same tables the files use).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import tomli_w

from offboard.config.airframe import Airframe, load_airframe
from offboard.config.paths import config_dir
from offboard.link.urls import parse_url
from offboard.physics.params import DesiredPhysics, ParameterError, as_matrix3, check_compatible
from offboard.physics.rotations import Vec3
from offboard.tasks.base import ReachParams
from offboard.tasks.identify import IdentifyParams
from offboard.tasks.position_loop import PositionGains
from offboard.tasks.slide import SlideParams
from offboard.tasks.step import StepSettle
from offboard.tasks.verify import VerifyParams

__all__ = [
    "CONFIG_DIR",
    "FlyConfig",
    "FlyOptions",
    "LinkConfig",
    "TaskConfig",
    "add_config_arguments",
    "build_config",
    "main",
    "parse_numbers",
    "to_toml",
]

CONFIG_DIR = config_dir()
TASKS = ("hover", "slide", "land", "step", "identify", "verify")
OUTPUTS = ("rates", "actuator", "torque", "motors")
ZENOH_OUTPUTS = ("torque", "motors")
"""The outputs that go to PX4 over its Zenoh bridge (``offboard.vehicle.px4_zenoh``), not over MAVLink."""
ZENOH_MODES = ("router", "client")
WRENCHES = ("none", "sensor", "observer")
EXIT_MODES = ("auto", "hold", "brake", "brake-land", "land")
BACKENDS = ("mavlink", "mavsdk")


# ---------------------------------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class LinkConfig:
    """How to reach the vehicle.

    Parameters
    ----------
    url : str
        MAVSDK-style URL (``udpin://0.0.0.0:14540``, ``udpout://HOST:PORT``, ``tcpout://HOST:PORT``,
        ``serial:///dev/ttyAMA0:921600``).
    sysid, compid : int
        The app's own MAVLink ids (an onboard computer: the vehicle's system id, component 191).
    target_system, target_component : int
        The autopilot's ids (target_system 0 = the first autopilot heard; see :mod:`offboard.vehicle.binding`).
    vehicle_address : str
        ``host:port`` the autopilot must send from ("" = the peer of its first heartbeat).
    sensor_system, sensor_component : int
        The (system, component) the force/torque sensor's DEBUG_FLOAT_ARRAY "FT_SENSOR" must come from
        (sensor_system 0 = the bound autopilot's system; component 158 = MAV_COMP_ID_PERIPHERAL).
    param_writers : tuple of int
        Systems whose PARAM_SET may change the desired physics in flight (default 255, the usual ground
        station). Without signing this is no security: anyone on the link can send with any system id.
    signing_key : str
        MAVLink 2 signing key file ("" = no signing; see :mod:`offboard.link.signing` for its format; mode 0600).
    serial_baud : int
        Bit rate [bit/s] of the flight controller's serial port when ``url`` reaches it through a router
        (mavlink-router, MAVProxy) over UDP/TCP: the link budget's capacity (:mod:`offboard.vehicle.link_budget`).
        0: none (a serial URL carries its own baud; UDP/TCP without it are taken to have no limit).
    stop_unused_streams : bool
        At the start of a flight, ask the bound autopilot to stop the streams it sends on this link that the flight
        does not read (SET_MESSAGE_INTERVAL −1; back at the rates measured before, as the app closes the link).
        False on a link that others share through a router (a ROS bridge, a second app): they would lose those
        streams for the flight. See :meth:`offboard.vehicle.mavlink_backend.MavlinkBackend.stop_unused_streams`.
    """

    url: str = "udpin://0.0.0.0:14540"
    sysid: int = 1
    compid: int = 191
    target_system: int = 0
    target_component: int = 1
    vehicle_address: str = ""
    sensor_system: int = 0
    sensor_component: int = 158
    param_writers: tuple[int, ...] = (255,)
    signing_key: str = ""
    serial_baud: int = 0
    stop_unused_streams: bool = True

    def __post_init__(self) -> None:
        try:
            parse_url(self.url)
        except ValueError as exc:
            raise ParameterError(f"link url: {exc}") from None
        for name, lo in (("sysid", 1), ("compid", 0), ("target_system", 0), ("target_component", 0),
                         ("sensor_system", 0), ("sensor_component", 0)):
            v = getattr(self, name)
            if not isinstance(v, int) or not lo <= v <= 255:
                raise ParameterError(f"link {name} must be an integer in {lo}..255, got {v!r}")
        va = self.vehicle_address
        if not isinstance(va, str) or (va and not re.fullmatch(r"[A-Za-z0-9.\-:\[\]]+:\d{1,5}", va)):
            raise ParameterError(f"link vehicle_address must be HOST:PORT (e.g. 127.0.0.1:14580) or \"\", got {va!r}")
        pw = self.param_writers
        if isinstance(pw, int) or not all(isinstance(x, int) and 1 <= x <= 255 for x in pw):
            raise ParameterError(f"link param_writers must be a list of system ids in 1..255, got {pw!r}")
        object.__setattr__(self, "param_writers", tuple(pw))
        if not isinstance(self.signing_key, str):
            raise ParameterError(f"link signing_key must be a file path, got {self.signing_key!r}")
        if not isinstance(self.stop_unused_streams, bool):
            raise ParameterError(f"link stop_unused_streams must be true or false, got {self.stop_unused_streams!r}")
        sb = self.serial_baud
        if isinstance(sb, bool) or not isinstance(sb, int) or not 0 <= sb <= 20_000_000:
            raise ParameterError(f"link serial_baud must be the serial port's bit rate, an integer in 0..20000000 "
                                 f"(0: none), got {sb!r}")


@dataclass(frozen=True)
class TaskConfig:
    """The task and its outer-loop parameters.

    Parameters
    ----------
    kind : str
        "hover", "slide", "land", "step" (η* steps while holding altitude: the desired body's step response) or
        "identify" (body-rate steps per axis in a steady hover: the autopilot's rate loop; needs --output rates).
    altitude : float
        Take-off / hover height [m] above home when started on the ground.
    target : Vec3 or None
        Position [m] NED to hold (hover), None: where the task starts.
    yaw : float or None
        ψ* [rad], None: the heading when the task starts.
    duration : float or None
        Seconds [s, vehicle clock] counted from reaching the hover point; None: until the task ends itself
        (slide, land) or Ctrl-C (hover).
    climb_speed, land_speed : float
        Reference speeds [m/s].
    slide : SlideParams
    slide_torque : SlideParams or None
        The slide's values on ``--output torque`` and ``--output motors`` (``[slide_torque]``: keys over
        ``[slide]``), which go straight into PX4's allocator or motors with no rate loop to damp the tip's impact;
        None: ``slide`` on every path. :func:`build_config` puts it in ``slide`` for those outputs.
    gains : PositionGains
    steps : sequence of (t [s], (Δφ, Δθ, Δψ) [rad])
        Step task: attitude offsets from the hover attitude, at times after the hover point.
    step_hold : float
        Step task: seconds after the last step before hovering again.
    step_settle : StepSettle
        Step task: the rest on the hover attitude awaited before the steps (``[step_settle]``).
    identify : IdentifyParams
        Identification task: rate-step amplitudes, lengths, shape, settle criteria and abort limits (``[identify]``).
    verify : VerifyParams
        Verification task (``offboard verify``): η* and z_ρ steps, their sizing and settle rules (``[verify]``).
    reach : ReachParams
        When the hover point counts as reached (filtered distance and speed, settle time) and how long reaching it
        may take (``[reach]``; :class:`offboard.tasks.base.ReachParams`).
    """

    kind: str = "hover"
    altitude: float = 2.0
    target: Vec3 | None = None
    yaw: float | None = None
    duration: float | None = None
    climb_speed: float = 1.0
    land_speed: float = 0.5
    slide: SlideParams = field(default_factory=SlideParams)
    slide_torque: SlideParams | None = None
    gains: PositionGains = field(default_factory=PositionGains)
    steps: tuple[tuple[float, Vec3], ...] = ((1.0, (0.15, 0.0, 0.0)), (5.0, (0.0, 0.0, 0.0)),
                                             (9.0, (0.0, 0.0, 0.5)), (15.0, (0.0, 0.0, 0.0)))
    step_hold: float = 5.0
    step_settle: StepSettle = field(default_factory=StepSettle)
    identify: IdentifyParams = field(default_factory=IdentifyParams)
    verify: VerifyParams = field(default_factory=VerifyParams)
    reach: ReachParams = field(default_factory=ReachParams)

    def __post_init__(self) -> None:
        if self.kind not in TASKS:
            raise ParameterError(f"task must be one of {', '.join(TASKS)}, got {self.kind!r}")
        if not (math.isfinite(self.altitude) and 0.3 <= self.altitude <= 100.0):
            raise ParameterError(f"altitude must be in [0.3, 100] m above home, got {self.altitude!r}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration >= 0.0):
            raise ParameterError(f"duration must be >= 0 s, got {self.duration!r}")
        for name in ("climb_speed", "land_speed"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.05 <= v <= 3.0):
                raise ParameterError(f"{name} must be in [0.05, 3] m/s, got {v!r}")
        if self.target is not None:
            t = tuple(float(x) for x in self.target)
            if len(t) != 3 or not all(math.isfinite(x) for x in t):
                raise ParameterError(f"task target must be 3 finite numbers [m] NED, got {self.target!r}")
            object.__setattr__(self, "target", t)
        if self.yaw is not None and not math.isfinite(self.yaw):
            raise ParameterError(f"task yaw must be finite [rad], got {self.yaw!r}")
        try:
            steps = tuple((float(t), tuple(float(x) for x in o)) for t, o in self.steps)
        except (TypeError, ValueError):
            raise ParameterError(f"task steps must be [[t, [roll, pitch, yaw]], ...], got {self.steps!r}") from None
        object.__setattr__(self, "steps", steps)


@dataclass(frozen=True)
class FlyOptions:
    """How to fly: output path, wrench source, safety and logging.

    Parameters
    ----------
    output : str
        "rates" (SET_ATTITUDE_TARGET type_mask 128), "actuator" (SET_ACTUATOR_CONTROL_TARGET, PX4 <= 1.13),
        "torque" (PX4 >= 1.14 over its Zenoh bridge: vehicle_torque_setpoint + vehicle_thrust_setpoint, the rate
        controller bypassed) or "motors" (PX4 over Zenoh: actuator_motors from the app's own allocation).
    zenoh : str
        ``--output torque|motors``: the Zenoh endpoint, e.g. ``tcp/0.0.0.0:7447``: the app's router listens there
        (``zenoh_mode`` "router", PX4's zenoh client connects to it), or an existing router the app connects to
        (``zenoh_mode`` "client").
    zenoh_mode : str
        "router" (default: the app is the router PX4's zenoh-pico client connects to) or "client".
    zenoh_timeout : float
        How long [s] to wait for PX4's Zenoh session (its liveliness tokens), in [1, 120]; PX4 retries its session
        every 5 s, so the default 12 s sees at least two tries.
    wrench : str
        "none", "sensor" (the tool's force/torque sensor, DEBUG_FLOAT_ARRAY "FT_SENSOR") or "observer" (the
        momentum-based estimate of :mod:`offboard.physics.observer`, from the reported motor outputs or, with
        ``--output actuator``, the commands sent).
    observer_bandwidth : float
        Bandwidth K [rad/s] of the wrench observer's force and torque residuals (time constant 1/K), in [0.5, 100].
    observer_bandwidth_torque : float or None
        Bandwidth [rad/s] of the torque residual alone, in [0.5, 100], default 50 (None: ``observer_bandwidth``;
        docs/observer.md: 10 rad/s lets the contact impact pitch the slide past its speed bound). The torque
        residual runs on the ATTITUDE rates (the loop rate) and its noise spread J K σ is small, so it may be faster
        than the force residual, which runs on the slower LOCAL_POSITION_NED velocity.
    observer_calibration : float
        Length [s] of the observer's bias calibration in free hover (slide: from the start of the approach;
        other tasks: from reaching the hover point), in [0.2, 10].
    sensor_hz : float or None
        FT_SENSOR rate requested [Hz], in [1, min(1000, rate_hz)]; None: min(rate_hz, 100) (a serial link at
        921600 baud cannot carry the sensor and ATTITUDE at 1 kHz). docs/impulse.md: a step torque is cancelled
        late by the sensor period among others.
    motor_lead : float or None
        ``--output actuator|torque|motors``: bandwidth [rad/s] of the impulse-conserving motor-lag lead
        (offboard/motor_lead.py) between the law and the mixer; None: off. At least 1 / (2 T_m).
    link_silence : float
        Least local time [s] without ATTITUDE (and on the Zenoh outputs without PX4's ``vehicle_angular_velocity``)
        that counts as a lost link, in [0, 2]; 0 (default): the staleness limit, max(50 ms, 3 loop periods). Raise
        it only against an emulator in lockstep on a shared machine, whose telemetry pauses whenever its process is
        descheduled.
    lockstep : bool
        Answer every ATTITUDE from the first: where no setpoint goes out (before streaming, after a failsafe,
        while leaving) a no-op SET_ATTITUDE_TARGET (every field ignored) stamped with it, so that a lockstep
        emulator (``python -m sim --lockstep-at-boot``) advances with the app from boot and the whole flight
        repeats bit for bit (docs/lockstep.md). For the emulator only: ArduPilot re-initialises GUIDED on such a
        message. The mavlink backend only.
    arm : bool
        Arm the vehicle (never done without it).
    dry_run : bool
        Compute everything, send no setpoint, no mode change and no arming.
    rate_hz : float
        Control-loop rate [Hz] = the ATTITUDE rate requested.
    position_hz : float
        LOCAL_POSITION_NED rate requested [Hz].
    thrust_source : str
        "vehicle" (thrust model of the vehicle file) or "autopilot" (calibrated from MPC_THR_HOVER /
        MOT_THST_HOVER read over the parameter protocol).
    exit_mode : str
        How to leave: "auto" (PX4 Hold; ArduPilot BRAKE then LAND), "hold", "brake", "brake-land", "land".
    set_guid_options : bool
        ArduPilot: set GUID_OPTIONS bit 3 (thrust as thrust) when clear, instead of refusing.
    max_tilt : float
        Tilt limit [rad] of η* and of the measured attitude (beyond 1.5 × it the app hands back to hold).
    max_thrust_fraction : float
        Largest collective thrust as a fraction of the vehicle's maximum.
    rate_integral_factor : float
        Integral time T_i of the autopilot's PI rate loop as a multiple of T_r (PX4 defaults MC_ROLLRATE_P 0.15,
        MC_ROLLRATE_I 0.2: T_i = 0.75 s = 10 T_r); its integrator is replicated and cancelled so that it does not
        take damping out of the desired body. 0: pure first-order rate-loop model.
    rate_integral_limit : float
        Torque [N m] the autopilot's rate integrator is clamped to (PX4 MC_RR_INT_LIM, in normalised units, times
        the vehicle's torque per unit); the replica is clamped the same way.
    torque_trim : float or None
        Gain [1/s] of the trim that makes the rate loop's steady torque the one asked, from the measured rigid-body
        balance (``--wrench sensor``: the external torque measured; ``--wrench none``: taken as zero, as the law
        takes it; not with the observer; docs/dead-time.md). 0: off; None: the vehicle file's ``[rate_loop]
        torque_trim`` (default 8) with the sensor, ``torque_trim_free_flight`` (default 2) without.
    autopilot : str
        "auto" (from the heartbeat), "px4" or "ardupilot".
    log_dir : str
        Directory for the .tlog and the CSV.
    summary_json : str or None
        Where to write the run's figures.
    status : bool
        Print the one-line live status.
    truth : str or None
        URL of the emulator's ground-truth link (DEBUG_FLOAT_ARRAY "TRUTH"); only for the summary's truth errors.
    backend : str
        "mavlink" (the app's own pymavlink link, default) or "mavsdk" (MAVSDK-Python's telemetry and offboard
        plugins; the ``mavsdk`` extra).
    mavsdk_log_console : bool
        With the MAVSDK backend, print MAVSDK's own log lines on the console too (default: they go only to
        ``<log_dir>/mavsdk-<time>.log``, so they do not interleave with the app's output).
    """

    output: str = "rates"
    zenoh: str = "tcp/0.0.0.0:7447"
    zenoh_mode: str = "router"
    zenoh_timeout: float = 12.0
    wrench: str = "none"
    observer_bandwidth: float = 10.0
    observer_bandwidth_torque: float | None = 50.0
    observer_calibration: float = 1.0
    sensor_hz: float | None = None
    motor_lead: float | None = None
    link_silence: float = 0.0
    lockstep: bool = False
    arm: bool = False
    dry_run: bool = False
    rate_hz: float = 250.0
    position_hz: float = 50.0
    thrust_source: str = "vehicle"
    exit_mode: str = "auto"
    set_guid_options: bool = False
    max_tilt: float = 0.45
    max_thrust_fraction: float = 0.9
    rate_integral_factor: float = 10.0
    rate_integral_limit: float = 0.3
    torque_trim: float | None = None
    autopilot: str = "auto"
    log_dir: str = "logs"
    summary_json: str | None = None
    status: bool = True
    truth: str | None = None
    backend: str = "mavlink"
    mavsdk_log_console: bool = False

    def __post_init__(self) -> None:
        for name, allowed in (
            ("output", OUTPUTS), ("wrench", WRENCHES), ("thrust_source", ("vehicle", "autopilot")),
            ("exit_mode", EXIT_MODES), ("autopilot", ("auto", "px4", "ardupilot")), ("backend", BACKENDS),
            ("zenoh_mode", ZENOH_MODES),
        ):
            if getattr(self, name) not in allowed:
                raise ParameterError(f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if not (math.isfinite(self.rate_hz) and 20.0 <= self.rate_hz <= 2000.0):
            raise ParameterError(f"rate_hz must be in [20, 2000] Hz, got {self.rate_hz!r}")
        if not (math.isfinite(self.position_hz) and 5.0 <= self.position_hz <= 500.0):
            raise ParameterError(f"position_hz must be in [5, 500] Hz, got {self.position_hz!r}")
        if not (math.isfinite(self.max_tilt) and 0.05 <= self.max_tilt <= 1.0):
            raise ParameterError(f"max_tilt must be in [0.05, 1.0] rad, got {self.max_tilt!r}")
        if not (math.isfinite(self.rate_integral_factor) and 0.0 <= self.rate_integral_factor <= 1000.0):
            raise ParameterError(f"rate_integral_factor must be in [0, 1000] (0: off), got {self.rate_integral_factor}")
        if not (math.isfinite(self.rate_integral_limit) and self.rate_integral_limit > 0.0):
            raise ParameterError(f"rate_integral_limit must be > 0 N m, got {self.rate_integral_limit}")
        if self.torque_trim is not None and not (math.isfinite(self.torque_trim) and 0.0 <= self.torque_trim <= 20.0):
            raise ParameterError(f"torque_trim must be in [0, 20] 1/s (0: off), got {self.torque_trim!r}")
        if not (isinstance(self.observer_bandwidth, int | float) and math.isfinite(self.observer_bandwidth)
                and 0.5 <= self.observer_bandwidth <= 100.0):
            raise ParameterError(f"observer_bandwidth must be in [0.5, 100] rad/s, got {self.observer_bandwidth!r}")
        kt = self.observer_bandwidth_torque
        if kt is not None and not (isinstance(kt, int | float) and math.isfinite(kt) and 0.5 <= kt <= 100.0):
            raise ParameterError(f"observer_bandwidth_torque must be in [0.5, 100] rad/s, got {kt!r}")
        if not (isinstance(self.observer_calibration, int | float) and math.isfinite(self.observer_calibration)
                and 0.2 <= self.observer_calibration <= 10.0):
            raise ParameterError(f"observer_calibration must be in [0.2, 10] s, got {self.observer_calibration!r}")
        sh = self.sensor_hz
        if sh is not None and not (isinstance(sh, int | float) and math.isfinite(sh)
                                   and 1.0 <= sh <= min(1000.0, self.rate_hz)):
            raise ParameterError(f"sensor_hz must be in [1, min(1000, rate_hz = {self.rate_hz})] Hz, got {sh!r}")
        ml = self.motor_lead
        if ml is not None:
            if self.output not in ("actuator", *ZENOH_OUTPUTS):
                raise ParameterError("--motor-lead needs --output actuator, torque or motors (it shapes the torque "
                                     "the app allocates on the rotors)")
            if not (isinstance(ml, int | float) and math.isfinite(ml) and 1.0 <= ml <= 2000.0):
                raise ParameterError(f"motor_lead must be in [1, 2000] rad/s, got {ml!r}")
        if not (isinstance(self.link_silence, int | float) and math.isfinite(self.link_silence)
                and 0.0 <= self.link_silence <= 2.0):
            raise ParameterError(f"link_silence must be in [0, 2] s, got {self.link_silence!r}")
        if not (isinstance(self.zenoh_timeout, int | float) and math.isfinite(self.zenoh_timeout)
                and 1.0 <= self.zenoh_timeout <= 120.0):
            raise ParameterError(f"zenoh_timeout must be in [1, 120] s, got {self.zenoh_timeout!r}")
        if not isinstance(self.zenoh, str) or "/" not in self.zenoh or not self.zenoh.split("/", 1)[1]:
            raise ParameterError(f"--zenoh takes a Zenoh endpoint PROTO/ADDRESS:PORT, e.g. tcp/0.0.0.0:7447, got "
                                 f"{self.zenoh!r}")
        if self.lockstep and self.backend != "mavlink":
            raise ParameterError("--lockstep needs --backend mavlink (MAVSDK stamps and resends setpoints itself)")
        if not (math.isfinite(self.max_thrust_fraction) and 0.3 <= self.max_thrust_fraction <= 1.0):
            raise ParameterError(f"max_thrust_fraction must be in [0.3, 1], got {self.max_thrust_fraction!r}")
        if self.truth is not None:
            try:
                parse_url(self.truth)
            except ValueError as exc:
                raise ParameterError(f"--truth: {exc}") from None


@dataclass(frozen=True)
class FlyConfig:
    """Everything a flight needs, validated (vehicle, desired body, task, link, options)."""

    vehicle_file: str
    airframe: Airframe
    desired: DesiredPhysics
    task: TaskConfig
    link: LinkConfig
    options: FlyOptions
    sources: tuple[str, ...] = ()


# ---------------------------------------------------------------------------------------------------- parsing
def parse_numbers(text: str, name: str) -> tuple[float, ...]:
    """Comma/space separated finite numbers, e.g. ``"0.3,0.3,0.5"``; :class:`ParameterError` otherwise."""
    parts = [p for p in text.replace(",", " ").split() if p]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise ParameterError(f"{name} must be numbers separated by commas, got {text!r}") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise ParameterError(f"{name} must be finite numbers, got {text!r}")
    return vals


def _matrix_arg(text: str | None, name: str) -> Any:
    if text is None:
        return None
    vals = parse_numbers(text, name)
    if len(vals) == 1:
        return vals[0]
    if len(vals) not in (3, 9):
        raise ParameterError(f"{name} takes 1, 3 (diagonal) or 9 (row-major) numbers, got {len(vals)}: {text!r}")
    return as_matrix3(name, vals)


def _load_toml(path: Path, what: str) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"{what} file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{what} file {path} is not valid TOML: {exc}") from None


def _table(data: dict[str, Any], key: str, path: Path) -> dict[str, Any]:
    t = data.get(key, {})
    if not isinstance(t, dict):
        raise ParameterError(f"{path}: [{key}] must be a table")
    return t


def _dataclass_from(cls: type, table: dict[str, Any], where: str) -> Any:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ParameterError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    try:
        return cls(**table)
    except TypeError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def desired_from_table(table: dict[str, Any], where: str) -> DesiredPhysics:
    """A DesiredPhysics from a [desired] table (mass, inertia, stiffness, damping_thrust, damping_rot, attitude)."""
    required = ("mass", "inertia", "stiffness", "damping_thrust", "damping_rot")
    missing = [k for k in required if k not in table]
    if missing:
        raise ParameterError(f"{where}: [desired] is missing {', '.join(missing)}")
    return _dataclass_from(DesiredPhysics, table, f"{where} [desired]")


def add_config_arguments(p: argparse.ArgumentParser) -> None:
    """The options shared by ``offboard fly`` and ``offboard config show``; each help line names its default."""
    g = p.add_argument_group("configuration files")
    g.add_argument("--vehicle", default=str(CONFIG_DIR / "vehicles/quad_x.toml"), metavar="FILE",
                   help="vehicle TOML file (default: config/vehicles/quad_x.toml)")
    g.add_argument("--desired", default=str(CONFIG_DIR / "desired/default.toml"), metavar="FILE",
                   help="desired physics TOML (default: config/desired/default.toml)")
    g.add_argument("--task-file", default=None, metavar="FILE", help="task TOML (default: config/tasks/<task>.toml)")
    g.add_argument("--link", default=None, metavar="FILE",
                   help="link TOML ([link] url, sysid, compid, target_system; default: none, --connect and the "
                        "default ids)")
    o = p.add_argument_group("desired physics overrides (default: the --desired file's values)")
    o.add_argument("--desired-mass", type=float, default=None, metavar="M",
                   help="m_d [kg] (default: the --desired file's)")
    o.add_argument("--desired-inertia", default=None, metavar="N",
                   help="N [kg m^2]: 1 number (N = n I), 3 numbers a,b,c (the diagonal) or 9 numbers (the 3x3, row by "
                        "row) (default: the --desired file's)")
    o.add_argument("--stiffness", default=None, metavar="K",
                   help="K_P [N m/rad]: 1, 3 (diagonal) or 9 numbers (default: the --desired file's)")
    o.add_argument("--damping-thrust", type=float, default=None, metavar="K",
                   help="k_T_bar [N s/m] (default: the --desired file's)")
    o.add_argument("--damping-rot", default=None, metavar="K",
                   help="K_R_bar [N m s/rad]: 1, 3 (diagonal) or 9 numbers (default: the --desired file's)")
    o.add_argument("--attitude", default=None, metavar="R,P,Y",
                   help="eta* [rad]: roll,pitch,yaw of the rotational potential (default: the --desired file's)")
    t = p.add_argument_group("task")
    t.add_argument("--task", choices=TASKS, default=None,
                   help="hover, slide, land, step, identify or verify (default hover)")
    t.add_argument("--altitude", type=float, default=None, metavar="M",
                   help="take-off height above home [m] (default: the task file's, 2)")
    t.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds [s, vehicle time] from reaching the hover point (default: the task file's; none: "
                        "until the task ends, hover until Ctrl-C)")
    t.add_argument("--target", default=None, metavar="X,Y,Z",
                   help="hover position x,y,z [m] NED (default: where it starts)")
    t.add_argument("--yaw", type=float, default=None, metavar="RAD",
                   help="yaw to hold [rad] (default: the heading when the task starts)")
    f = p.add_argument_group("flight")
    f.add_argument("--connect", default=None, metavar="URL",
                   help="the vehicle's link, MAVSDK-style: udpin://HOST:PORT listens (PX4 SITL, python -m sim "
                        "--api udpout://...), udpout://HOST:PORT sends first, tcpout://, tcpin://, "
                        "serial:///dev/ttyX:BAUD (default: the --link file's, else udpin://0.0.0.0:14540)")
    f.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (mode 0600: 32 bytes, 64 hex characters or an ASCII passphrase "
                        "as MAVProxy's 'signing setup'); docs/signing.md (default: none, unsigned)")
    f.add_argument("--output", choices=OUTPUTS, default=None,
                   help="rates (default): body-rate setpoints over MAVLink; actuator: SET_ACTUATOR_CONTROL_TARGET "
                        "(PX4 <= 1.13); torque: thrust and body torque straight to PX4's allocator over its Zenoh "
                        "bridge (PX4 >= 1.14, docs/px4-zenoh.md); motors: per-motor thrust over Zenoh")
    f.add_argument("--zenoh", default=None, metavar="ENDPOINT",
                   help="--output torque|motors: the Zenoh endpoint the app's router listens on (default "
                        "tcp/0.0.0.0:7447; PX4's net.txt names this host), or with --zenoh-mode client the router "
                        "to connect to")
    f.add_argument("--zenoh-mode", choices=ZENOH_MODES, default=None,
                   help="router (default: the app is PX4's router) or client (connect to a running zenohd)")
    f.add_argument("--zenoh-timeout", type=float, default=None, metavar="S",
                   help="wait this long [s] for PX4's Zenoh session before refusing (default 12)")
    f.add_argument("--wrench", choices=WRENCHES, default=None,
                   help="external wrench fed to (38)/(8): none, the tool's FT sensor, or the observer (default none)")
    f.add_argument("--observer-bandwidth", type=float, default=None, metavar="K",
                   help="--wrench observer: bandwidth K [rad/s] (default 10)")
    f.add_argument("--observer-bandwidth-torque", type=float, default=None, metavar="K",
                   help="--wrench observer: bandwidth [rad/s] of the torque estimate (default 50)")
    f.add_argument("--observer-calibration", type=float, default=None, metavar="S",
                   help="--wrench observer: bias calibration time [s] in free hover (default 1)")
    f.add_argument("--sensor-rate", dest="sensor_hz", type=float, default=None, metavar="HZ",
                   help="FT_SENSOR rate to request [Hz] (default: min(loop rate, 100))")
    f.add_argument("--motor-lead", dest="motor_lead", type=float, default=None, metavar="RAD_S",
                   help="--output actuator|torque|motors: impulse-conserving motor-lag lead of this bandwidth "
                        "[rad/s] (default off)")
    f.add_argument("--link-silence", type=float, default=None, metavar="S",
                   help="least local time [s] without ATTITUDE (and, on --output torque|motors, without PX4's "
                        "vehicle_angular_velocity over Zenoh) that is a lost link (default: the staleness limit; "
                        "raise it only for an emulator in lockstep on a shared machine)")
    f.add_argument("--lockstep", action="store_true", default=None,
                   help="answer every ATTITUDE (a no-op setpoint where none goes out), for python -m sim "
                        "--lockstep-at-boot: the whole flight repeats bit for bit; never against a real vehicle")
    f.add_argument("--arm", action="store_true", default=None, help="arm the vehicle (never without this flag)")
    f.add_argument("--dry-run", action="store_true", default=None, help="compute without sending anything")
    f.add_argument("--rate", dest="rate_hz", type=float, default=None, metavar="HZ",
                   help="loop rate = ATTITUDE rate [Hz] (default 250)")
    f.add_argument("--thrust-source", choices=("vehicle", "autopilot"), default=None,
                   help="thrust model from the vehicle file or from MPC_THR_HOVER / MOT_THST_HOVER (default vehicle)")
    f.add_argument("--exit-mode", choices=EXIT_MODES, default=None,
                   help="how to leave (default auto: PX4 Hold, ArduPilot BRAKE then LAND; never LOITER)")
    f.add_argument("--set-guid-options", action="store_true", default=None,
                   help="ArduPilot: set GUID_OPTIONS bit 3 (thrust as thrust) if it is clear")
    f.add_argument("--autopilot", choices=("auto", "px4", "ardupilot"), default=None,
                   help="the autopilot to expect (default auto: from its heartbeat)")
    f.add_argument("--backend", choices=BACKENDS, default=None,
                   help="mavlink (the app's own link, default) or mavsdk (MAVSDK-Python; the mavsdk extra)")
    f.add_argument("--max-tilt", type=float, default=None, metavar="RAD", help="tilt limit [rad] (default 0.45)")
    f.add_argument("--rate-integral-factor", type=float, default=None, metavar="F",
                   help="autopilot rate-loop integral time / T_r (default 10; 0: first-order model only)")
    f.add_argument("--rate-integral-limit", type=float, default=None, metavar="NM",
                   help="torque [N m] the autopilot's rate integrator is clamped to (default 0.3)")
    f.add_argument("--torque-trim", type=float, default=None, metavar="K",
                   help="gain [1/s] of the steady-torque trim with --wrench sensor or none (default: the "
                        "vehicle file's [rate_loop] torque_trim, 8, or torque_trim_free_flight, 2; 0: off)")
    f.add_argument("--log-dir", default=None, metavar="DIR", help="directory of the .tlog and CSV (default logs/)")
    f.add_argument("--summary-json", default=None, metavar="FILE",
                   help="write the run's figures to this file (default: none)")
    f.add_argument("--no-status", dest="status", action="store_false", default=None, help="no live status line")
    f.add_argument("--mavsdk-log-console", action="store_true", default=None,
                   help="--backend mavsdk: also print MAVSDK's own log lines (default: only into the log directory)")
    f.add_argument("--truth", default=None, metavar="URL",
                   help="emulator ground-truth link URL (summary truth errors only), e.g. udpout://127.0.0.1:PORT "
                        "(default: none)")


def build_config(ns: argparse.Namespace) -> FlyConfig:
    """Read the files named in ``ns``, apply the flag overrides, validate everything.

    Raises
    ------
    ParameterError
        With a message that names the file / flag and the value to change.
    """
    sources: list[str] = []
    vehicle_path = Path(ns.vehicle)
    airframe = load_airframe(vehicle_path)
    sources.append(str(vehicle_path))
    desired = _desired_config(ns, airframe, sources)
    task = _task_config(ns, sources)
    link = _link_config(ns, sources)
    options = _options_config(ns)
    _check_observer_flags(ns, options)
    _check_task_output(task, options)
    if task.slide_torque is not None and options.output in ("torque", "motors"):
        task = replace(task, slide=task.slide_torque)
    return FlyConfig(str(vehicle_path), airframe, desired, task, link, options, tuple(sources))


def _desired_config(ns: argparse.Namespace, airframe: Airframe, sources: list[str]) -> DesiredPhysics:
    """The ``--desired`` file's [desired] table with the desired-physics flags over it, checked against the vehicle.

    Appends the file read to ``sources``.
    """
    dpath = Path(ns.desired)
    ddata = _load_toml(dpath, "desired physics")
    sources.append(str(dpath))
    dtable = dict(_table(ddata, "desired", dpath))
    dtable.update(_desired_overrides(ns))
    desired = desired_from_table(dtable, str(dpath))
    check_compatible(airframe.vehicle_params(), desired)
    return desired


def _desired_overrides(ns: argparse.Namespace) -> dict[str, Any]:
    """The [desired] keys the flags set (m_d [kg], N [kg m²], K_P, k_T, K_R, η* [rad]); flags not given are absent."""
    overrides = {
        "mass": ns.desired_mass,
        "inertia": _matrix_arg(ns.desired_inertia, "--desired-inertia"),
        "stiffness": _matrix_arg(ns.stiffness, "--stiffness"),
        "damping_thrust": ns.damping_thrust,
        "damping_rot": _matrix_arg(ns.damping_rot, "--damping-rot"),
        "attitude": None if ns.attitude is None else parse_numbers(ns.attitude, "--attitude"),
    }
    return {k: v for k, v in overrides.items() if v is not None}


# (TaskConfig field, task-file table, class) of the task's sub-tables.
_TASK_PARTS = (("slide", "slide", SlideParams), ("gains", "position_loop", PositionGains),
               ("identify", "identify", IdentifyParams), ("verify", "verify", VerifyParams),
               ("reach", "reach", ReachParams), ("step_settle", "step_settle", StepSettle))


def _task_config(ns: argparse.Namespace, sources: list[str]) -> TaskConfig:
    """The task file's tables (``--task-file``, else config/tasks/<task>.toml if present) with the task flags over them.

    Appends the file read, if any, to ``sources``.
    """
    kind = ns.task or "hover"
    tpath = Path(ns.task_file) if ns.task_file else CONFIG_DIR / "tasks" / f"{kind}.toml"
    ttable, parts = _read_task_file(ns, tpath, sources)
    ttable.setdefault("kind", kind)
    _apply_task_flags(ns, ttable)
    for key, toml_key, cls in _TASK_PARTS:
        ttable[key] = _dataclass_from(cls, parts[toml_key], f"{tpath} [{toml_key}]")
    over = parts.get("slide_torque") or {}
    if over:  # keys over [slide] on the paths straight into PX4's allocator or motors
        ttable["slide_torque"] = _dataclass_from(SlideParams, {**parts["slide"], **over}, f"{tpath} [slide_torque]")
    return _dataclass_from(TaskConfig, ttable, f"{tpath} [task]")


def _read_task_file(
    ns: argparse.Namespace, tpath: Path, sources: list[str]
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The [task] table and the sub-tables ([slide], [position_loop], [identify]) of ``tpath``; empty if it is absent.

    Raises
    ------
    ParameterError
        If the file's task kind is not the one ``--task`` names.
    """
    if not (ns.task_file or tpath.exists()):
        return {}, {toml_key: {} for _, toml_key, _ in _TASK_PARTS}
    tdata = _load_toml(tpath, "task")
    sources.append(str(tpath))
    ttable = dict(_table(tdata, "task", tpath))
    parts = {toml_key: dict(_table(tdata, toml_key, tpath)) for _, toml_key, _ in _TASK_PARTS}
    parts["slide_torque"] = dict(_table(tdata, "slide_torque", tpath))
    if ns.task and ttable.get("kind", ns.task) != ns.task:
        raise ParameterError(f"{tpath} is a {ttable['kind']!r} task but --task {ns.task} was given")
    return ttable, parts


def _apply_task_flags(ns: argparse.Namespace, ttable: dict[str, Any]) -> None:
    """Set the [task] keys the flags give: altitude [m], duration [s], yaw [rad], target x,y,z [m] NED."""
    for key in ("altitude", "duration", "yaw"):
        v = getattr(ns, key)
        if v is not None:
            ttable[key] = v
    if ns.target is not None:
        tv = parse_numbers(ns.target, "--target")
        if len(tv) != 3:
            raise ParameterError(f"--target takes x,y,z [m] NED, got {ns.target!r}")
        ttable["target"] = tv


def _link_config(ns: argparse.Namespace, sources: list[str]) -> LinkConfig:
    """The ``--link`` file's [link] table with ``--connect`` over its url; appends the file read to ``sources``."""
    ltable: dict[str, Any] = {}
    if ns.link:
        lpath = Path(ns.link)
        ltable = dict(_table(_load_toml(lpath, "link"), "link", lpath))
        sources.append(str(lpath))
    if ns.connect:
        ltable["url"] = ns.connect
    if getattr(ns, "signing_key", None):
        ltable["signing_key"] = ns.signing_key
    return _dataclass_from(LinkConfig, ltable, "link")


def _options_config(ns: argparse.Namespace) -> FlyOptions:
    """The flight options the flags give; the defaults of :class:`FlyOptions` for the others."""
    opts = {f.name: getattr(ns, f.name, None) for f in fields(FlyOptions)}
    return FlyOptions(**{k: v for k, v in opts.items() if v is not None})


def _check_observer_flags(ns: argparse.Namespace, options: FlyOptions) -> None:
    """Refuse the observer's flags without ``--wrench observer``."""
    given = [flag for flag, v in (("--observer-bandwidth", ns.observer_bandwidth),
                                  ("--observer-bandwidth-torque", ns.observer_bandwidth_torque),
                                  ("--observer-calibration", ns.observer_calibration)) if v is not None]
    if given and options.wrench != "observer":
        raise ParameterError(f"{', '.join(given)} set the wrench observer, which runs only with --wrench observer "
                             f"(got --wrench {options.wrench}): drop {'them' if len(given) > 1 else 'it'} or pass "
                             "--wrench observer")


def _check_task_output(task: TaskConfig, options: FlyOptions) -> None:
    """Refuse the identification task without ``--output rates`` (it flies body-rate steps)."""
    if task.kind == "identify" and options.output != "rates":
        raise ParameterError(f"--task identify flies body-rate steps and needs --output rates (got --output "
                             f"{options.output}): pass --output rates")


# ---------------------------------------------------------------------------------------------------- output
def _compact_matrix(m: Any) -> Any:
    """A 3×3 as 3 numbers when diagonal, else 9 numbers row-major (both forms are accepted back)."""
    rows = [list(r) for r in m]
    if all(rows[i][j] == 0.0 for i in range(3) for j in range(3) if i != j):
        return [rows[i][i] for i in range(3)]
    return [x for r in rows for x in r]


def _plain(v: Any) -> Any:
    if isinstance(v, tuple) and len(v) == 3 and all(isinstance(r, tuple) and len(r) == 3 for r in v):
        return _compact_matrix(v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    return v


def to_toml(cfg: FlyConfig) -> str:
    """The effective configuration as TOML.

    Tables: vehicle, desired, task, slide, position_loop, identify, reach, link, options.
    """
    a = cfg.airframe
    task = asdict(cfg.task)
    slide, gains, ident, reach = task.pop("slide"), task.pop("gains"), task.pop("identify"), task.pop("reach")
    doc = {
        "sources": list(cfg.sources),
        "vehicle": {
            "file": cfg.vehicle_file, "name": a.name, "mass": a.mass, "inertia": a.inertia,
            "max_thrust": a.max_thrust, "thrust_model_factor": a.thrust_model_factor,
            "rate_time_constants_px4": a.rate_time_constants_px4,
            "rate_time_constants_ardupilot": a.rate_time_constants_ardupilot,
            "rate_dead_times_px4": a.rate_dead_times_px4, "rate_dead_times_ardupilot": a.rate_dead_times_ardupilot,
            "rate_gains_px4": a.rate_gains_px4, "rate_gains_ardupilot": a.rate_gains_ardupilot, "k_d": a.k_d,
        },
        "desired": asdict(cfg.desired),
        "task": task,
        "slide": slide,
        "position_loop": gains,
        "identify": ident,
        "reach": reach,
        "link": asdict(cfg.link),
        "options": asdict(cfg.options),
    }
    return tomli_w.dumps(_plain(doc))


def main(argv: Sequence[str] | None = None) -> int:
    """``offboard config show [options]``: print the effective configuration; exit 2 on a bad value."""
    from offboard.cli.args import HelpFormatter

    p = argparse.ArgumentParser(allow_abbrev=False, prog="offboard config",
                                description="Show the effective flight configuration.", formatter_class=HelpFormatter)
    p.add_argument("action", choices=("show",), help="show: print the effective configuration as TOML")
    add_config_arguments(p)
    ns = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        cfg = build_config(ns)
    except ParameterError as exc:
        print(f"offboard config: invalid configuration: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(to_toml(cfg))
    return 0



