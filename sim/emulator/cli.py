"""The emulator's command line (``python -m sim``, ``python -m sim.emulator``, ``offboard emulate``): the parser,
the :class:`~sim.emulator.config.EmulatorConfig` it gives, and :func:`main`, which serves until stopped.

Once serving it prints exactly one line ``EMULATOR READY {json}`` on stdout (flushed), and when it ends one line
``emulator: stats {json}`` on stderr (simulated time, wall and CPU time, every counter)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import signal
import sys
import time

from offboard.cli.args import HelpFormatter
from offboard.config.paths import config_dir
from offboard.physics.params import ParameterError
from sim.emulator.config import EmulatorConfig
from sim.emulator.defs import STREAM_IDS
from sim.emulator.emulator import Emulator
from sim.faults import FaultSpec, parse_fault_spec
from sim.scheduler import DEFAULT_CLIENT_DELAY
from sim.sensors import SensorParams

__all__ = ["build_parser", "config_from_args", "main"]


def build_parser(prog: str = "python -m sim") -> argparse.ArgumentParser:
    """The emulator's options; ``prog`` is the command it is run as (``offboard emulate`` names itself)."""
    p = argparse.ArgumentParser(allow_abbrev=False,
        prog=prog, formatter_class=HelpFormatter,
        description="MAVLink 2 emulator of a PX4 or ArduPilot quadrotor (no SITL, no hardware).",
        epilog="Prints one line 'EMULATOR READY {json}' once serving. Stop with Ctrl-C / SIGTERM.",
    )
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4", help="the personality emulated")
    p.add_argument("--px4-version", choices=("1.13", "1.15", "main"), default="1.15",
                   help="reported in AUTOPILOT_VERSION; 1.13 obeys SET_ACTUATOR_CONTROL_TARGET, 1.15 drops it; main "
                   "drops it and reports 0.0.0 (PX4 built from a tree without git tags)")
    p.add_argument("--api", default="udpout://127.0.0.1:14540", help="API (companion) link URL")
    p.add_argument("--gcs", default="udpout://127.0.0.1:14550", help="GCS link URL, or 'none'")
    p.add_argument("--truth", default=None,
                   help="truth link URL for tests (e.g. tcpin://127.0.0.1:0: lossless for a slow reader; "
                   "default: none)")
    p.add_argument("--vehicle", default=str(config_dir() / "vehicles" / "quad_x.toml"), help="vehicle file (TOML)")
    p.add_argument("--world", default=None,
                   help="scenario/world file (TOML): ceiling, tool, wrenches, faults (default: none, open air)")
    p.add_argument("--speedup", default="1", help="simulated time / wall time, or 'max'")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (noise, estimate, faults)")
    p.add_argument("--physics-hz", type=float, default=1000.0, help="rigid-body integration rate [Hz] (RK4)")
    p.add_argument("--rate-loop-hz", type=float, default=500.0, help="autopilot loops (>= 400 recommended)")
    p.add_argument("--real-boot", action="store_true", help="the boot delays measured on SITL (slow)")
    p.add_argument("--boot", default="", metavar="STAGE=S,...",
                   help="override boot stage times [s]: telemetry, position, armable, mode_ignore, spool, "
                   "local_position (default: none, the personality's own)")
    p.add_argument("--rate", action="append", default=[], metavar="ROLE:MSG=HZ",
                   help="stream rate override, e.g. api:ATTITUDE=250 (0 disables; default: none, the "
                   "personality's rates)")
    p.add_argument("--grant-max", action="append", default=[], metavar="ROLE:MSG=HZ",
                   help="the most a SET_MESSAGE_INTERVAL for MSG on ROLE's link is granted: accepted, the stream sent "
                   "at no more than HZ (a vehicle that caps a stream silently); 0 refuses the request (DENIED; "
                   "default: none)")
    p.add_argument("--fault", action="append", default=[], metavar="ROLE:SPEC",
                   help="link faults, e.g. api:loss=0.1,latency=0.05,cut=10-12 (see sim.faults); zenoh:stall=S: "
                   "the Zenoh inputs no longer arrive from S s of vehicle time on (default: none)")
    p.add_argument("--ideal", action="store_true",
                   help="the clean world: exact estimate, no telemetry jitter, rate loop without dead time (default: "
                   "the realistic world of config/realworld/<autopilot>.toml, docs/realworld.md)")
    p.add_argument("--real-world", default=None, metavar="FILE",
                   help="realistic-world file (estimate error, telemetry jitter, rate loop); ignored with --ideal "
                   "(default: config/realworld/<autopilot>.toml)")
    p.add_argument("--noise", action="store_true", help="typical sensor noise on the reported state")
    p.add_argument("--wander", type=float, default=0.0, help="position estimate wander std [m] (PX4 SIH: ~0.7)")
    p.add_argument("--latency", type=float, default=0.0, help="estimate latency [s]")
    p.add_argument("--ft-rate", type=float, default=100.0, help="FT_SENSOR rate on the API link [Hz]")
    p.add_argument("--truth-rate", type=float, default=50.0, help="TRUTH rate on the truth link [Hz]")
    p.add_argument("--tick", type=float, default=0.004,
                   help="wall period [s] of the real-time scheduler (default 0.004): the links are read between two "
                   "ticks, so a setpoint waits up to tick x speedup of simulated time")
    p.add_argument("--lockstep", action="store_true",
                   help="while the client streams setpoints stamped with the ATTITUDE's time, simulated time waits for "
                   "each one (see docs/lockstep.md); free-runs at --speedup before, after and on a timeout")
    p.add_argument("--lockstep-timeout", type=float, default=1.0,
                   help="wall time [s] one lockstep wait may last before it free-runs (counted; default 1.0)")
    p.add_argument("--client-delay", type=float, default=DEFAULT_CLIENT_DELAY,
                   help="simulated compute time [s] of the client between an ATTITUDE and its setpoint in lockstep "
                   f"(default {DEFAULT_CLIENT_DELAY}: the app's measured loop latency p50 at 250 Hz)")
    p.add_argument("--lockstep-at-boot", action="store_true",
                   help="lockstep engaged from the first ATTITUDE (for a client that answers every ATTITUDE from the "
                   "first one: the whole run is then bit for bit)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="initial parameter value (default: none, the personality's defaults)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (mode 0600; 32 bytes, 64 hex characters or an ASCII passphrase): "
                   "telemetry signed, unsigned / badly signed / replayed input dropped and counted, but the "
                   "autopilot's unsigned allow-list (ArduPilot; PX4 main only: 1.13 and 1.15 have no signing; "
                   "default: none)")
    p.add_argument("--zenoh", default=None, metavar="ENDPOINT",
                   help="PX4 main's Zenoh bridge too: a client of the app's router at ENDPOINT (tcp/<host>:<port>), "
                   "tried every 5 s of vehicle time, never reopened once lost (sim.emulator.zenoh; default: none)")
    p.add_argument("--zenoh-lockstep-clock", choices=("attitude", "angular_velocity"), default="attitude",
                   help="with --zenoh --lockstep: the samples simulated time waits on, answered by a Zenoh torque "
                   "setpoint whose timestamp_sample [us] is theirs: the API link's ATTITUDE (default; a MAVLink "
                   "answer counts too) or PX4's vehicle_angular_velocity over Zenoh (a pure Zenoh client)")
    p.add_argument("--duration", type=float, default=None,
                   help="exit after this many simulated seconds (default: none, until stopped)")
    return p


def _role_rates(items: list[str], option: str) -> dict[str, dict[str, float]]:
    """``ROLE:MSG=HZ`` items as role -> message -> Hz (ValueError with the option's name)."""
    rates: dict[str, dict[str, float]] = {}
    for item in items:
        try:
            role, rest = item.split(":", 1)
            name, hz = rest.split("=", 1)
            value = float(hz)
        except ValueError:
            raise ValueError(f"{option} {item!r}: expected ROLE:MSG=HZ, e.g. api:ATTITUDE=250") from None
        if role not in ("api", "gcs") or name.strip().upper() not in STREAM_IDS:
            raise ValueError(f"{option} {item!r}: role api|gcs, message one of {sorted(STREAM_IDS)}")
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{option} {item!r}: the rate must be a number >= 0 Hz")
        rates.setdefault(role, {})[name.strip().upper()] = value
    return rates


def config_from_args(argv: list[str], prog: str = "python -m sim") -> EmulatorConfig:
    """Parse the command line into an :class:`EmulatorConfig` (ValueError with a clear message)."""
    a = build_parser(prog).parse_args(argv)
    rates = _role_rates(a.rate, "--rate")
    grant_max = _role_rates(a.grant_max, "--grant-max")
    faults: dict[str, FaultSpec] = {}
    zenoh_stall: float | None = None
    for item in a.fault:
        role, _, spec = item.partition(":")
        if role == "zenoh":
            key, _, value = spec.partition("=")
            try:
                if key.strip() != "stall":
                    raise ValueError
                zenoh_stall = float(value)
            except ValueError:
                raise ValueError(f"--fault {item!r}: the Zenoh fault is zenoh:stall=SECONDS") from None
            continue
        if role not in ("api", "gcs") or not spec:
            raise ValueError(f"--fault {item!r}: expected ROLE:SPEC with ROLE api, gcs or zenoh")
        faults[role] = parse_fault_spec(spec)
    params: dict[str, float] = {}
    for item in a.param:
        name, _, v = item.partition("=")
        try:
            params[name.strip()] = float(v)
        except ValueError:
            raise ValueError(f"--param {item!r}: expected NAME=NUMBER") from None
    boot: dict[str, float] = {}
    for item in filter(None, (x.strip() for x in a.boot.split(","))):
        k, _, v = item.partition("=")
        try:
            boot[k.strip()] = float(v)
        except ValueError:
            raise ValueError(f"--boot {item!r}: expected STAGE=SECONDS") from None
    speed = math.inf if a.speedup == "max" else float(a.speedup)
    sensors = SensorParams.noisy() if a.noise else SensorParams()
    sensors = SensorParams(**{**sensors.__dict__, "wander": a.wander, "latency": a.latency})
    legacy = bool(a.noise or a.wander or a.latency)
    return EmulatorConfig(
        autopilot=a.autopilot, px4_version=a.px4_version, api=a.api,
        gcs=None if a.gcs.lower() == "none" else a.gcs, truth=a.truth, vehicle=a.vehicle, world=a.world,
        speedup=speed, seed=a.seed, physics_hz=a.physics_hz, rate_loop_hz=a.rate_loop_hz, real_boot=a.real_boot,
        boot=boot,
        rates=rates, grant_max=grant_max,
        faults=faults, sensors=sensors, ft_rate=a.ft_rate, truth_rate=a.truth_rate, params=params,
        duration=a.duration, tick_s=a.tick, lockstep=a.lockstep or a.lockstep_at_boot,
        lockstep_timeout=a.lockstep_timeout, client_delay=a.client_delay, lockstep_at_boot=a.lockstep_at_boot,
        signing_key=a.signing_key,
        ideal=a.ideal, real_world=a.real_world, legacy_sensors=legacy, zenoh=a.zenoh, zenoh_stall=zenoh_stall,
        zenoh_lockstep_clock=a.zenoh_lockstep_clock,
    )


async def _serve(emu: Emulator) -> int:
    try:
        info = await emu.start()
    except OSError as exc:
        print(f"emulator: {exc}", file=sys.stderr)
        emu.close()
        return 2
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, emu.stop)
    print("EMULATOR READY " + json.dumps(info), flush=True)
    try:
        await emu.run()
    finally:
        emu.close()
        wall = time.perf_counter() - emu.runner.wall_start
        cpu = time.process_time() - emu.runner.cpu_start
        print("emulator: stats " + json.dumps({"t": round(emu.t, 3), "wall_s": round(wall, 4), "cpu_s": round(cpu, 4),
                                               **emu.stats()}), file=sys.stderr, flush=True)
    return 0


def main(argv: list[str] | None = None, prog: str = "python -m sim") -> int:
    """Entry point of ``python -m sim`` and ``offboard emulate`` (``prog``); returns the exit code."""
    try:
        cfg = config_from_args(list(sys.argv[1:] if argv is None else argv), prog)
        emu = Emulator(cfg)  # validates the vehicle and world files and the parameters; opens no socket
    except (ValueError, ParameterError) as exc:
        print(f"emulator: {exc}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_serve(emu))
    except KeyboardInterrupt:
        return 0
