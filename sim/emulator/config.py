"""What the emulator's command line sets: :class:`EmulatorConfig`, validated at construction."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field

from offboard.config.paths import config_dir
from offboard.link.urls import parse_url
from sim.faults import FaultSpec
from sim.scheduler import DEFAULT_CLIENT_DELAY
from sim.sensors import SensorParams

__all__ = ["EmulatorConfig", "mavlink_clock_off"]


@dataclass
class EmulatorConfig:
    """Everything the command line sets (see :func:`sim.emulator.cli.build_parser` for the meaning of each)."""

    autopilot: str = "px4"
    px4_version: str = "1.15"
    api: str = "udpout://127.0.0.1:14540"
    gcs: str | None = "udpout://127.0.0.1:14550"
    truth: str | None = None
    vehicle: str = str(config_dir() / "vehicles" / "quad_x.toml")
    world: str | None = None
    speedup: float = 1.0
    seed: int = 0
    physics_hz: float = 1000.0
    rate_loop_hz: float = 500.0
    real_boot: bool = False
    boot: dict[str, float] = field(default_factory=dict)  # overrides of the boot stage times [s]
    rates: dict[str, dict[str, float]] = field(default_factory=dict)  # role -> msg -> Hz
    grant_max: dict[str, dict[str, float]] = field(default_factory=dict)  # role -> msg -> most granted [Hz], 0: refused
    faults: dict[str, FaultSpec] = field(default_factory=dict)
    sensors: SensorParams = field(default_factory=SensorParams)
    ft_rate: float = 100.0
    truth_rate: float = 50.0
    params: dict[str, float] = field(default_factory=dict)
    duration: float | None = None  # simulated seconds, then exit
    tick_s: float = 0.004  # wall period of the scheduler in real-time mode
    lockstep: bool = False  # wait for the client's stamped setpoint after each API-link ATTITUDE (docs/lockstep.md)
    lockstep_timeout: float = 1.0  # wall time [s] one lockstep wait may last
    client_delay: float = DEFAULT_CLIENT_DELAY  # simulated compute time [s] of the client in lockstep
    lockstep_at_boot: bool = False  # engaged from the first ATTITUDE (a client answering from its first one)
    signing_key: str | None = None  # MAVLink 2 signing key file (offboard.link.signing); ArduPilot, PX4 main
    ideal: bool = False  # the clean world of before issue 12: exact estimate, no jitter, rate loop without dead time
    real_world: str | None = None  # realistic-world file (default config/realworld/<autopilot>.toml)
    legacy_sensors: bool = False  # --noise / --wander / --latency given: their estimate model instead
    zenoh: str | None = None  # PX4's Zenoh bridge: the app's router endpoint, tcp/<host>:<port> (PX4 main only)
    zenoh_stall: float | None = None  # vehicle time [s] from which Zenoh inputs no longer arrive (the stall fault)
    zenoh_lockstep_clock: str = "attitude"  # lockstep's samples with --zenoh: ATTITUDE or vehicle_angular_velocity

    def __post_init__(self) -> None:
        if self.autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"--autopilot must be px4 or ardupilot, got {self.autopilot!r}")
        if self.px4_version not in ("1.13", "1.15", "main"):
            raise ValueError(f"--px4-version must be 1.13, 1.15 or main, got {self.px4_version!r}")
        if not (self.speedup > 0.0):
            raise ValueError(f"--speedup must be > 0 (or 'max'), got {self.speedup}")
        if not 200.0 <= self.physics_hz <= 20000.0:
            raise ValueError(f"--physics-hz must be in [200, 20000], got {self.physics_hz}")
        if not 100.0 <= self.rate_loop_hz <= self.physics_hz:
            raise ValueError(f"--rate-loop-hz must be in [100, physics-hz], got {self.rate_loop_hz}")
        if not (0.0 < self.ft_rate <= 1000.0 and 0.0 < self.truth_rate <= 1000.0):
            raise ValueError("--ft-rate and --truth-rate must be in (0, 1000] Hz")
        if not (math.isfinite(self.tick_s) and 0.0005 <= self.tick_s <= 0.05):
            raise ValueError(f"--tick must be in [0.0005, 0.05] s, got {self.tick_s}")
        if not (math.isfinite(self.lockstep_timeout) and 0.01 <= self.lockstep_timeout <= 60.0):
            raise ValueError(f"--lockstep-timeout must be in [0.01, 60] s, got {self.lockstep_timeout}")
        if not (math.isfinite(self.client_delay) and 0.0 <= self.client_delay <= 1.0):
            raise ValueError(f"--client-delay must be in [0, 1] s, got {self.client_delay}")
        if self.signing_key is not None and self.autopilot == "px4" and self.px4_version != "main":
            raise ValueError(f"--signing-key: PX4 {self.px4_version} has no MAVLink 2 signing (PX4 1.13 and 1.15 "
                             "do not sign; use --px4-version main or --autopilot ardupilot)")
        if self.zenoh is not None:
            proto, _, addr = self.zenoh.partition("/")
            host, _, port = addr.rpartition(":")
            if proto not in ("tcp", "udp") or not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise ValueError(f"--zenoh must be a router endpoint tcp/<host>:<port>, e.g. tcp/127.0.0.1:7447, "
                                 f"got {self.zenoh!r}")
            if self.autopilot != "px4" or self.px4_version != "main":
                raise ValueError("--zenoh: the Zenoh bridge is PX4 main's (use --autopilot px4 --px4-version main)")
            if importlib.util.find_spec("zenoh") is None:
                raise ValueError("--zenoh needs eclipse-zenoh, which is not installed: "
                                 "pip install 'idapbc-offboard[zenoh]'")
            if self.zenoh_lockstep_clock not in ("attitude", "angular_velocity"):
                raise ValueError("--zenoh-lockstep-clock must be attitude or angular_velocity, got "
                                 f"{self.zenoh_lockstep_clock!r}")
            if self.lockstep_at_boot and self.zenoh_lockstep_clock != "attitude":
                raise ValueError("--lockstep-at-boot holds for the MAVLink client's ATTITUDE answers: use it with "
                                 "--zenoh-lockstep-clock attitude")
        if self.zenoh_stall is not None:
            if self.zenoh is None:
                raise ValueError("--fault zenoh:stall=S needs --zenoh ENDPOINT")
            if not (math.isfinite(self.zenoh_stall) and self.zenoh_stall >= 0.0):
                raise ValueError(f"--fault zenoh:stall=S: S must be a time >= 0 [s], got {self.zenoh_stall}")
        for role in ("api", "gcs", "truth"):
            url = getattr(self, role)
            if url is not None:
                try:
                    parse_url(url)
                except ValueError as exc:
                    raise ValueError(f"--{role}: {exc}") from None


def mavlink_clock_off(cfg: EmulatorConfig) -> bool:
    """True when lockstep's samples are PX4's Zenoh ``vehicle_angular_velocity``, not the API link's ATTITUDE."""
    return cfg.zenoh is not None and cfg.zenoh_lockstep_clock == "angular_velocity"
