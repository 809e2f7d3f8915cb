"""The sweep runner of emulator flights: each case one flight of the app against the emulator, in lockstep from
boot at full speed (``python -m sim --lockstep-at-boot --speedup max`` and ``offboard fly --lockstep``, which
repeats bit for bit: docs/lockstep.md), for the noise and fault robustness of a desired body.

The inputs document of a flight case (every value a sweep path)::

    task      the task file's tables ([task], [slide], [position_loop], [identify]): task.kind, slide.push_thrust ...
    desired   the desired body ([desired] of config/desired/*.toml): desired.mass, desired.damping_rot[2] ...
    world     the emulator's world file (config/emulator/*.toml), {} for none: world.ceiling.height ...
    flight    the app's flags: duration [s], rate [Hz], wrench (none/sensor/observer), output (rates/actuator)
    emulator  autopilot (px4/ardupilot), ideal (bool: the clean world instead of the realistic default), noise
              (bool), wander [m], latency [s], fault (the API link's faults,
              e.g. "loss=0.1,latency=0.02"), ft_rate [Hz], speedup ("max"), lockstep_timeout [s]
    vehicle   file (the vehicle TOML, app and emulator; relative to the shipped config/ when it lies there)

A case writes its task, desired-physics and world files into a temporary directory, starts the emulator there
(its ``--seed`` the case's seed; UDP ports chosen by the system), waits for its ``EMULATOR READY`` line, runs
``offboard fly --arm`` against it in its own process (``--link-silence 0.5``: the lockstep emulator pauses with
its process, tests/e2e/harness.py says why) and reads the flight's ``--summary-json``. The metrics are the
summary's figures (numbers and booleans; a nested figure as ``outer.inner``), the exit code, and the emulator's
lockstep counters from its stats line. A flight that exits non-zero (a failsafe, an aborted task) is an ``error``
row that keeps its metrics; one that outlives ``timeout`` of wall time is killed and recorded as such.

Validation before anything runs: the app's own configuration (:func:`offboard.config.fly.build_config`: vehicle,
desired body with eq. 36, task) and the emulator's option values; the world file is validated by the emulator
when the case starts (a bad one is that case's error).

This module starts the simulator as a subprocess and never imports it (the companion-computer rule).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import copy
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import tomli_w

from offboard.config.fly import add_config_arguments, build_config
from offboard.config.paths import config_dir
from offboard.physics.params import ParameterError
from offboard.sweep.case import CaseOutcome, ProgressFn, SweepCase
from offboard.sweep.document import read_toml

__all__ = ["FLIGHT_METRIC_DOCS", "FlightRunner", "emulator_args", "start_emulator"]

READY = "EMULATOR READY "
LINK_SILENCE = "0.5"  # s, the app's lost-link limit against a lockstep emulator (tests/e2e/harness.py)
_EMULATOR_KEYS = {"autopilot", "ideal", "noise", "wander", "latency", "fault", "ft_rate", "speedup",
                  "lockstep_timeout"}
_FLIGHT_KEYS = {"duration", "rate", "wrench", "output"}
FLIGHT_METRIC_DOCS = {
    "exit_code": "the app's exit code (0: the task ran to its end)",
    "exit_reason": "why the flight ended (the app's summary)",
    "position_error_max_m": "largest hover position error [m] (the app's summary)",
    "position_error_rms_m": "rms hover position error [m]",
    "contact_time_s": "time in contact with the ceiling [s] (slide)",
    "max_contact_force_n": "largest contact normal force [N] (slide)",
    "slide_length_m": "length slid along the ceiling [m] (slide)",
    "max_tilt_deg": "largest tilt [deg]",
    "lockstep_timeouts": "emulator waits for the app that timed out (0: the flight was in lockstep throughout)",
}



def _vehicle_path(doc: Mapping[str, Any]) -> Path:
    """The case's vehicle file: ``vehicle.file`` as given if absolute, else relative to the shipped config."""
    p = Path(str(doc.get("vehicle", {}).get("file", "vehicles/quad_x.toml")))
    return p if p.is_absolute() else config_dir() / p


def emulator_args(doc: Mapping[str, Any], seed: int, world: Path | None) -> list[str]:
    """``python -m sim`` arguments of a case (links excluded).

    Raises
    ------
    ValueError
        For an emulator value of the wrong type or range (the message names the path).
    """
    e = dict(doc.get("emulator", {}))
    unknown = set(e) - _EMULATOR_KEYS
    if unknown:
        raise ValueError(f"emulator.{sorted(unknown)[0]} is not an emulator setting; valid: "
                         f"{', '.join(sorted(_EMULATOR_KEYS))}")
    args = ["--lockstep-at-boot", "--speedup", str(e.get("speedup", "max")), "--seed", str(int(seed))]
    autopilot = e.get("autopilot", "px4")
    if autopilot not in ("px4", "ardupilot"):
        raise ValueError(f"emulator.autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
    args += ["--autopilot", autopilot]
    for key in ("ideal", "noise"):
        if not isinstance(e.get(key, False), bool):
            raise ValueError(f"emulator.{key} must be true or false, got {e[key]!r}")
    if e.get("ideal", False):
        args.append("--ideal")  # the clean world (the realistic one is the emulator's default)
    if e.get("noise", False):
        args.append("--noise")
    for key, flag in (("wander", "--wander"), ("latency", "--latency"), ("ft_rate", "--ft-rate"),
                      ("lockstep_timeout", "--lockstep-timeout")):
        if key in e:
            v = e[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ValueError(f"emulator.{key} must be a finite number >= 0, got {v!r}")
            args += [flag, repr(float(v))]
    fault = e.get("fault", "")
    if not isinstance(fault, str):
        raise ValueError(f"emulator.fault must be text such as \"loss=0.1,latency=0.02\", got {fault!r}")
    if fault:
        args += ["--fault", f"api:{fault}"]
    if doc.get("vehicle", {}).get("file"):
        args += ["--vehicle", str(_vehicle_path(doc))]
    if world is not None:
        args += ["--world", str(world)]
    return args


@contextlib.asynccontextmanager
async def start_emulator(args: Sequence[str], cwd: Path, timeout: float = 60.0):  # type: ignore[no-untyped-def]
    """``python -m sim ARGS --api udpin://127.0.0.1:0 --gcs none`` until the block exits; yields
    ``(process, ready, stderr_lines)`` once its ``EMULATOR READY`` line came (within ``timeout`` s of wall time).

    Raises
    ------
    RuntimeError
        If the emulator exits (e.g. refusing its world file) or stays silent before it is ready; the message
        holds the tail of its stderr.
    """
    cmd = [sys.executable, "-m", "sim", "--api", "udpin://127.0.0.1:0", "--gcs", "none", *args]
    proc = await asyncio.create_subprocess_exec(*cmd, cwd=str(cwd), env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    errs: list[str] = []

    async def pump() -> None:
        assert proc.stderr is not None
        while line := await proc.stderr.readline():
            errs.append(line.decode(errors="replace"))

    pumping = asyncio.create_task(pump())
    try:
        assert proc.stdout is not None
        while True:
            try:
                line = (await asyncio.wait_for(proc.stdout.readline(), timeout)).decode()
            except TimeoutError:
                raise RuntimeError(f"the emulator was not ready within {timeout:g} s: {''.join(errs)[-800:]}") \
                    from None
            if not line:
                await proc.wait()
                await pumping
                raise RuntimeError(f"the emulator exited with {proc.returncode} before it was ready: "
                                   f"{''.join(errs)[-800:]}")
            if line.startswith(READY):
                ready = json.loads(line[len(READY):])
                break
        yield proc, ready, errs
    finally:
        if proc.returncode is None:
            proc.terminate()
            try:
                await asyncio.wait_for(proc.wait(), 10.0)
            except TimeoutError:
                proc.kill()
                await proc.wait()
        with contextlib.suppress(asyncio.TimeoutError, TimeoutError):
            await asyncio.wait_for(pumping, 5.0)
        pumping.cancel()


def _flatten(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The summary's scalar figures; a nested dict's as ``outer.inner`` (lists and paths left out)."""
    out: dict[str, Any] = {}
    for k, v in summary.items():
        if k in ("csv", "tlog", "messages", "stopped_sending_wall"):
            continue
        if isinstance(v, Mapping):
            for k2, v2 in v.items():
                if isinstance(v2, bool | int | float) or v2 is None:
                    out[f"{k}.{k2}"] = v2
        elif isinstance(v, bool | int | float | str) or v is None:
            out[k] = v
    return out


def _lockstep_stats(lines: Sequence[str]) -> dict[str, Any]:
    """The lockstep counters of the emulator's stats line at exit (a JSON object on stderr), if any."""
    for line in reversed(lines):
        i = line.find("{")
        if i < 0 or "lockstep_waits" not in line:
            continue
        try:
            doc = json.loads(line[i:])
        except json.JSONDecodeError:
            continue
        return {k: doc[k] for k in ("lockstep_waits", "lockstep_timeouts", "lockstep_engagements") if k in doc}
    return {}


class FlightRunner:
    """Sweep cases of one emulator flight (see the module docstring).

    Parameters
    ----------
    task_file : str or Path
        The task TOML (config/tasks/*.toml).
    world : str or Path, optional
        The emulator world TOML (config/emulator/*.toml).
    desired : str or Path, optional
        The desired-physics TOML (default config/desired/default.toml).
    vehicle : str or Path, optional
        The vehicle TOML (default config/vehicles/quad_x.toml).
    duration : float, optional
        The flight's ``--duration`` [s] (hover, step).
    timeout : float
        Wall-time limit [s] of one flight.

    Raises
    ------
    ParameterError
        For a missing or unreadable file.
    """

    chunk_size = 1
    metric_docs = FLIGHT_METRIC_DOCS
    units: Mapping[str, str] = {"desired.mass": "kg", "desired.damping_thrust": "N s/m", "emulator.wander": "m",
                                "emulator.latency": "s"}

    def __init__(self, task_file: str | Path, *, world: str | Path | None = None, desired: str | Path | None = None,
                 vehicle: str | Path | None = None, duration: float | None = None, timeout: float = 300.0) -> None:
        cfg = config_dir()
        tpath = Path(task_file)
        task = read_toml(tpath, "task file")
        dpath = Path(desired) if desired else cfg / "desired" / "default.toml"
        dtable = read_toml(dpath, "desired-physics file").get("desired")
        if not isinstance(dtable, dict):
            raise ParameterError(f"desired-physics file {dpath}: needs a [desired] table")
        vpath = Path(vehicle) if vehicle else cfg / "vehicles" / "quad_x.toml"
        world_doc = read_toml(Path(world), "world file") if world else {}
        flight: dict[str, Any] = {}
        if duration is not None:
            flight["duration"] = float(duration)
        kind = task.get("task", {}).get("kind", tpath.stem)
        self.kind = f"flight:{kind}"
        self.timeout = float(timeout)
        vres = vpath.resolve()
        try:  # relative to the shipped config where it lies there: the same key on every machine and checkout
            vfile = str(vres.relative_to(cfg.resolve()))
        except ValueError:
            vfile = str(vres)
        self._base = {"task": task, "desired": dtable, "world": world_doc, "flight": flight, "emulator": {},
                      "vehicle": {"file": vfile}}
        self.known_keys = {"": {"task", "desired", "world", "flight", "emulator", "vehicle"},
                           "emulator": _EMULATOR_KEYS, "flight": _FLIGHT_KEYS, "vehicle": {"file"},
                           "desired": {"mass", "inertia", "stiffness", "damping_thrust", "damping_rot", "attitude"}}

    def base(self) -> dict[str, Any]:
        return copy.deepcopy(self._base)

    # ------------------------------------------------------------------ files and arguments of a case
    def _write(self, doc: Mapping[str, Any], d: Path) -> tuple[Path, Path, Path | None]:
        task, desired = d / "task.toml", d / "desired.toml"
        task.write_bytes(tomli_w.dumps(doc["task"]).encode())
        desired.write_bytes(tomli_w.dumps({"desired": doc["desired"]}).encode())
        world = None
        if doc.get("world"):
            world = d / "world.toml"
            world.write_bytes(tomli_w.dumps(doc["world"]).encode())
        return task, desired, world

    def _app_args(self, doc: Mapping[str, Any], task: Path, desired: Path) -> list[str]:
        f = dict(doc.get("flight", {}))
        unknown = set(f) - _FLIGHT_KEYS
        if unknown:
            raise ValueError(f"flight.{sorted(unknown)[0]} is not a flight setting; valid: "
                             f"{', '.join(sorted(_FLIGHT_KEYS))}")
        args = ["--task-file", str(task), "--desired", str(desired), "--vehicle", str(_vehicle_path(doc))]
        for key, flag in (("duration", "--duration"), ("rate", "--rate"), ("wrench", "--wrench"),
                          ("output", "--output")):
            if key in f:
                args += [flag, str(f[key])]
        return args

    def validate(self, doc: dict[str, Any]) -> None:
        """The app's configuration of the case (vehicle, desired body with eq. 36, task, flags) and the emulator's
        settings; raises ValueError (ParameterError) with the app's message."""
        try:
            with tempfile.TemporaryDirectory(prefix="sweep-check-") as d:
                task, desired, world = self._write(doc, Path(d))
                p = argparse.ArgumentParser(allow_abbrev=False, prog="offboard fly", add_help=False)
                add_config_arguments(p)
                try:
                    ns = p.parse_args(self._app_args(doc, task, desired))
                except SystemExit:
                    raise ValueError(f"the flight settings {doc.get('flight')} are not valid flags of offboard "
                                     "fly") from None
                build_config(ns)
                emulator_args(doc, 0, world)
        except TypeError as exc:  # tomli_w: a value TOML cannot hold
            raise ValueError(f"the case cannot be written as TOML: {exc}") from None

    # ------------------------------------------------------------------ running
    def run(self, cases: Sequence[SweepCase], progress: ProgressFn) -> list[CaseOutcome]:
        out = []
        for i, c in enumerate(cases):
            t0 = time.perf_counter()
            try:
                out.append(asyncio.run(self._fly(c)))
            except Exception as exc:  # the case's error, never the sweep's
                out.append(CaseOutcome(c.key, "error", error=f"{type(exc).__name__}: {exc}"[:1000]))
            out[-1].wall_s = time.perf_counter() - t0
            progress((i + 1) / len(cases))
        return out

    async def _fly(self, case: SweepCase) -> CaseOutcome:
        with tempfile.TemporaryDirectory(prefix="sweep-flight-") as tmp:
            d = Path(tmp)
            task, desired, world = self._write(case.doc, d)
            app_args = self._app_args(case.doc, task, desired)
            async with start_emulator(emulator_args(case.doc, case.seed, world), d) as (emu, ready, errs):
                summary_path = d / "summary.json"
                cmd = [sys.executable, "-m", "offboard.cli", "fly", "--connect",
                       f"udpout://127.0.0.1:{ready['api_local_port']}", *app_args, "--arm", "--lockstep",
                       "--link-silence", LINK_SILENCE, "--log-dir", str(d / "log"), "--no-status",
                       "--summary-json", str(summary_path)]
                app = await asyncio.create_subprocess_exec(*cmd, cwd=str(d), stdout=asyncio.subprocess.DEVNULL,
                                                           stderr=asyncio.subprocess.PIPE)
                try:
                    _, err = await asyncio.wait_for(app.communicate(), self.timeout)
                except TimeoutError:
                    app.kill()
                    await app.wait()
                    return CaseOutcome(case.key, "error", error=f"the flight did not end within {self.timeout:g} s "
                                                                "of wall time (killed)")
                emu.terminate()  # SIGTERM: the emulator prints its stats line and exits
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(emu.wait(), 10.0)
            summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
            metrics = {"exit_code": int(app.returncode or 0), **_flatten(summary), **_lockstep_stats(errs)}
            if app.returncode == 0:
                return CaseOutcome(case.key, "ok", metrics)
            why = summary.get("exit_reason") or err.decode(errors="replace").strip()[-600:]
            return CaseOutcome(case.key, "error", metrics, error=f"the app exited with {app.returncode}: {why}")
