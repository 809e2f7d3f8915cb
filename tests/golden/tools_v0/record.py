# REFERENCE ONLY -- runs only against commit 2baab2451a7e4bb74718d841bd9fb246e0a55eb8 (the pre-refactor module layout: offboard.app.FlyApp,
# offboard.mavsdk_backend.MavsdkFlyApp, tests/app/emulator_harness.py). Run it from the repository root of a
# checkout of that commit, with tests/golden/inputs/ copied into it:
#     git worktree add /tmp/old 2baab2451a7e4bb74718d841bd9fb246e0a55eb8 && cp -r tests/golden/inputs /tmp/old/tests/golden/ \
#     && cp tests/golden/tools_v0/*.py /tmp/old/golden_tools/ && cd /tmp/old && PYTHONPATH=$PWD python golden_tools/record.py ...
# Not collected by pytest (tests/golden/conftest.py ignores tools_v0/).
"""Record golden sample streams with TODAY's code (the pre-refactor module layout).

Runs FlyApp (MAVLink backend) / MavsdkFlyApp (MAVSDK backend) in-process against the real emulator
(``python -m sim`` on loopback) and writes, per flight, one gzip'd JSON-lines file with every input event in
the order the app processed it (received MAVLink frames / MAVSDK callbacks), the supervisor state the control
path reads ("mark" events), and every setpoint the control path produced ("out" events).

Usage (from the repository root of the code under test)::

    cd /work/orig && PYTHONPATH=/work/orig /work/main/.venv/bin/python golden_tools/record.py OUTDIR [NAME ...]

The instrumentation (:class:`Instrument`) is shared with ``replay_old.py``, which replays the recordings into
fresh app instances without any network.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gzip
import json
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path.cwd()  # the repository root of the code under test (see the note at the top)
sys.path.insert(0, str(ROOT))

from offboard.setpoints import ThrustModel  # noqa: E402

from offboard.config import add_config_arguments, build_config  # noqa: E402

FORMAT_VERSION = 1

# ---------------------------------------------------------------------------------------------- thrust model
# ThrustModel.from_hover is called by the supervisor (``--thrust-source autopilot``) with the hover collective read
# from the autopilot's parameter: record the value so that a replay can build the same model.
_HOVER_CALLS: list[float] = []
_orig_from_hover = ThrustModel.from_hover.__func__  # type: ignore[attr-defined]


def _from_hover(cls: Any, mass: float, gravity: float, hover: float, factor: float = 0.0, rotors: int = 4) -> Any:
    _HOVER_CALLS.append(hover)
    return _orig_from_hover(cls, mass, gravity, hover, factor, rotors)


ThrustModel.from_hover = classmethod(_from_hover)  # type: ignore[method-assign]


def build_app(backend: str, argv: Sequence[str], log_dir: Path, local_clock: Callable[[], float],
              connect: str = "udpout://127.0.0.1:9", out: Any = None) -> Any:
    """The app exactly as ``offboard fly --connect CONNECT ARGV --log-dir LOG_DIR`` would build it."""
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    ns = p.parse_args(["--connect", connect, *argv, "--log-dir", str(log_dir)])
    cfg = build_config(ns)
    if backend == "mavsdk":
        from offboard.mavsdk_backend import MavsdkFlyApp
        return MavsdkFlyApp(cfg, out=out or sys.stderr, local_clock=local_clock)
    from offboard.app import FlyApp
    return FlyApp(cfg, out=out or sys.stderr, local_clock=local_clock)


def _jsonable(x: Any) -> Any:
    if isinstance(x, tuple | list):
        return [_jsonable(v) for v in x]
    if isinstance(x, bool | int | str) or x is None:
        return x
    if isinstance(x, float):
        return x
    return float(x)


class Instrument:
    """Wraps one app instance: input events, marks, setpoints and failsafes go to ``self.events``.

    ``clock`` is the local clock handed to the app: in recording mode the real ``time.monotonic``; during a
    dispatch every read is logged (the first one is the event's ``local``). In replay mode ``replay_clock`` is
    set by the replayer.
    """

    MSG_CALLBACKS = ("euler", "rates", "position", "heartbeat", "armed", "landed", "home", "statustext")

    def __init__(self, backend: str) -> None:
        self.backend = backend
        self.events: list[dict[str, Any]] = []
        self.in_dispatch = False
        self.reads: list[float] = []
        self.replay_clock: Callable[[], float] | None = None
        self.cur_t = math.nan
        self.neutral = False
        self.last_mark: dict[str, Any] | None = None
        self.app: Any = None
        self._pre_task_id: int | None = None
        self._pre_task_args: dict[str, Any] | None = None
        self.hover_index = 0  # _HOVER_CALLS seen before this app

    # ------------------------------------------------------------------ clock
    def clock(self) -> float:
        v = self.replay_clock() if self.replay_clock is not None else time.monotonic()
        if self.in_dispatch:
            self.reads.append(v)
        return v

    # ------------------------------------------------------------------ marks
    def snapshot(self) -> dict[str, Any]:
        app = self.app
        pt = app.pre_task
        if pt is None:
            pre = None
        else:
            if id(pt) != self._pre_task_id:  # its creation arguments, read once (before its first update)
                self._pre_task_id = id(pt)
                self._pre_task_args = {"p0": _jsonable(pt.target), "yaw": pt.yaw}
            pre = self._pre_task_args
        hover = _HOVER_CALLS[-1] if len(_HOVER_CALLS) > self.hover_index else None
        m: dict[str, Any] = {
            "phase": app.phase, "sending": bool(app.sending), "task_started": bool(app.task_started),
            "dry_run": bool(app.opts.dry_run),
            "personality": app.personality.name if app.personality is not None else None,
            "home_z": app.home_z, "task_created": app.task is not None, "pre_task": pre,
            "thrust_model_hover": hover, "rate_model": app.rate_model is not None,
            "expected_mode": app.expected_mode,
        }
        if self.backend == "mavlink":
            m["armed_in_task"] = bool(app._armed_in_task)
        else:
            m["sysid"] = app._sysid
        return m

    def check_mark(self) -> None:
        m = self.snapshot()
        if m != self.last_mark:
            self.last_mark = m
            self.events.append({"kind": "mark", "local": time.monotonic() if self.replay_clock is None
                                else self.replay_clock(), **m})

    # ------------------------------------------------------------------ dispatch
    def _dispatch(self, ev: dict[str, Any], fn: Callable[[], None]) -> None:
        if self.in_dispatch:  # never expected: a nested dispatch would break the event order
            raise RuntimeError("nested dispatch")
        self.check_mark()
        self.events.append(ev)
        self.reads = []
        self.in_dispatch = True
        try:
            fn()
        finally:
            self.in_dispatch = False
            if self.reads:
                ev["local"] = self.reads[0]
                if len(self.reads) > 1:
                    ev["locals"] = list(self.reads)
            else:
                ev["local"] = time.monotonic() if self.replay_clock is None else self.replay_clock()

    def attach(self, app: Any) -> None:
        """Wrap the instance methods of ``app`` (call before ``run()``)."""
        self.app = app
        self.hover_index = len(_HOVER_CALLS)
        if self.backend == "mavlink":
            orig_msg = app._on_message

            def on_message(msg: Any, peer: Any) -> None:
                ev = {"kind": "msg", "local": None, "buf": bytes(msg.get_msgbuf()).hex()}
                self._dispatch(ev, lambda: orig_msg(msg, peer))

            app._on_message = on_message
            orig_control = app._control

            def control(att: Any, t_arrival: float) -> None:
                self.cur_t = att.t
                orig_control(att, t_arrival)

            app._control = control
            orig_neutral = app._send_neutral

            def send_neutral(att: Any, t_arrival: float) -> None:
                self.cur_t = att.t
                self.neutral = True
                try:
                    orig_neutral(att, t_arrival)
                finally:
                    self.neutral = False

            app._send_neutral = send_neutral
            orig_send = app._send_setpoint

            def send_setpoint(msg: Any, t_arrival: float) -> None:
                name = msg.get_type()
                if name == "SET_ATTITUDE_TARGET":
                    kind = "rates"
                    values = [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust]
                elif name == "SET_ACTUATOR_CONTROL_TARGET":
                    kind = "actuator"
                    values = list(msg.controls)
                else:
                    raise RuntimeError(f"unexpected setpoint {name}")
                if self.neutral:
                    kind = "neutral_" + kind
                sent = bool(app.sending and not app.opts.dry_run)
                self.events.append({"kind": "out", "t": self.cur_t, "type": kind,
                                    "values": [float(v) for v in values], "sent": sent})
                orig_send(msg, t_arrival)

            app._send_setpoint = send_setpoint
        else:
            for name in self.MSG_CALLBACKS:
                self._wrap_cb(app, name)
            orig_control = app._control

            def control(att: Any, perf: float) -> None:
                self.cur_t = att.t
                orig_control(att, perf)

            app._control = control
            orig_send = app._send
            from offboard.mavsdk_backend import attitude_rate_deg

            def send(rates: Any, thrust: float, perf: float) -> None:
                neutral = not (app.task_started and app.task is not None) and app.pre_task is None
                sent = bool(app.sending and not app.opts.dry_run)
                orig_send(rates, thrust, perf)  # raises SetpointError (nothing recorded) as the original does
                fields = attitude_rate_deg(rates, thrust)  # the values handed to AttitudeRate (pure function)
                self.events.append({"kind": "out", "t": self.cur_t,
                                    "type": "mavsdk_neutral" if neutral else "mavsdk_rates",
                                    "values": [float(v) for v in fields], "sent": sent})

            app._send = send
            orig_neutralise = app._neutralise

            def neutralise(thrust: float | None = None) -> None:
                if not (app._offboard is None or app._AttitudeRate is None or app.opts.dry_run
                        or app.stats.sent == 0):
                    th = app._last_thrust if thrust is None else thrust
                    self.events.append({"kind": "out", "t": self.cur_t, "type": "mavsdk_neutralise",
                                        "values": [0.0, 0.0, 0.0, float(th)], "sent": True})
                orig_neutralise(thrust)

            app._neutralise = neutralise
        orig_failsafe = app._failsafe

        def failsafe(reason: str) -> None:
            active = ("streaming", "active")
            if app.sending or app.phase in active:
                self.events.append({"kind": "failsafe",
                                    "local": time.monotonic() if self.replay_clock is None else None,
                                    "reason": reason, "source": "dispatch" if self.in_dispatch else "timer"})
            orig_failsafe(reason)

        app._failsafe = failsafe

    def _wrap_cb(self, app: Any, name: str) -> None:
        orig = getattr(app, f"_on_{name}")

        def cb(*args: Any) -> None:
            rec_args = list(args[:2]) if name == "euler" else list(args)  # euler: drop the perf_counter
            ev = {"kind": "cb", "local": None, "name": name, "args": _jsonable(rec_args)}
            self._dispatch(ev, lambda: orig(*args))

        setattr(app, f"_on_{name}", cb)


def write_recording(path: Path, header: dict[str, Any], events: list[dict[str, Any]],
                    end: dict[str, Any]) -> None:
    with gzip.open(path, "wt", encoding="utf-8", compresslevel=9) as fh:
        for ev in (header, *events, end):
            fh.write(json.dumps(ev, separators=(",", ":")) + "\n")


# ---------------------------------------------------------------------------------------------- the flights
def _git_rev() -> str:
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()


INPUTS = "tests/golden/inputs"
SHORT_STEP = f"{INPUTS}/step_short.toml"
SHORT_SLIDE = f"{INPUTS}/slide_short.toml"
SHORT_HOLD = f"{INPUTS}/hold_short.toml"
SHORT_IMPULSE = f"{INPUTS}/roll_impulse_short.toml"
STEP_BODY = ["--desired-inertia", "1,1,1", "--stiffness", "16,16,4", "--damping-rot", "8,8,4"]


async def _action_param_sets(app: Any, emu: Any) -> None:
    """A ground station on the emulator's GCS link sets the app's parameters while it hovers."""
    from offboard.link.mavlink import open_mavlink
    await _until(app, lambda: app.task is not None and app.task_started and app.task.reach.reached_at is not None)
    gcs = await open_mavlink(f"udpout://127.0.0.1:{emu.ready['gcs_local_port']}", 255, 190, lambda m, p: None)
    try:
        gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))
        await asyncio.sleep(0.2)
        for name, value in (("IDA_MASS", 0.8), ("IDA_N_XX", 20.0), ("IDA_KT", 3.0), ("IDA_ATT_Y", 0.25),
                            ("IDA_N_ZZ", 1.5)):
            gcs.send(gcs.mav.param_set_encode(1, 191, name.encode(), value, 9))
            await asyncio.sleep(0.3)
        await asyncio.sleep(0.5)
    finally:
        gcs.close()


async def _action_nan(app: Any, emu: Any) -> None:
    """test_e2e_safety.py: a valid-CRC ATTITUDE with a NaN roll through the app's receive path while hovering."""
    from pymavlink.dialects.v20 import common
    await _until(app, lambda: app.task is not None and app.task_started and app.task.reach.reached_at is not None)
    await asyncio.sleep(0.5)
    forger = common.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = forger.attitude_encode(int(app.state.attitude.t * 1e3) + 1, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
    app.conn.feed(bytes(msg.pack(forger)), None)


async def _action_stop_position(app: Any, emu: Any) -> None:
    """test_e2e_safety.py: the vehicle stops streaming LOCAL_POSITION_NED (stale position failsafe)."""
    await _until(app, lambda: app.task is not None and app.task_started and app.task.reach.reached_at is not None)
    await asyncio.sleep(0.5)
    app.link.send(app.conn.mav.command_long_encode(1, 1, 511, 0, 32, -1, 0, 0, 0, 0, 0))


async def _until(app: Any, pred: Callable[[], bool], timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise TimeoutError("condition not reached")
        await asyncio.sleep(0.01)


# name: (backend, emulator args, app argv, pre-flight argv (unrecorded hover first) or None, action or None)
FLIGHTS: dict[str, tuple[str, list[str], list[str], list[str] | None, Any]] = {
    "px4_hover_rates": ("mavlink", ["--speedup", "3"],
                        ["--task", "hover", "--arm", "--duration", "2", "--output", "rates"], None, None),
    "px4_113_hover_actuator": ("mavlink", ["--speedup", "3", "--px4-version", "1.13"],
                               ["--task", "hover", "--arm", "--duration", "2", "--output", "actuator"], None, None),
    "px4_113_impulse_actuator_lead_1khz": (
        "mavlink", ["--speedup", "1", "--truth-rate", "200", "--px4-version", "1.13", "--world", SHORT_IMPULSE,
                    "--rate-loop-hz", "1000", "--tick", "0.001"],
        ["--task-file", SHORT_HOLD, "--arm", "--output", "actuator", "--wrench", "sensor",
         "--desired-inertia", "1.0,1.0,1.0", "--stiffness", "16.0,16.0,4.0", "--damping-rot", "8.0,8.0,4.0",
         "--rate", "1000", "--sensor-rate", "1000", "--motor-lead", "200"], None, None),
    "px4_slide_sensor": ("mavlink", ["--speedup", "2", "--world", "tests/app/worlds/ceiling.toml"],
                         ["--task", "slide", "--wrench", "sensor", "--arm", "--desired", "config/desired/slide.toml",
                          "--task-file", SHORT_SLIDE], None, None),
    "px4_slide_observer_rates": (
        "mavlink", ["--speedup", "2", "--seed", "7", "--world", "tests/app/worlds/ceiling.toml"],
        ["--task", "slide", "--wrench", "observer", "--arm", "--desired", "config/desired/slide.toml",
         "--task-file", SHORT_SLIDE, "--observer-bandwidth-torque", "50"], None, None),
    "px4_113_slide_observer_actuator": (
        "mavlink", ["--speedup", "2", "--seed", "7", "--px4-version", "1.13", "--world",
                    "tests/app/worlds/ceiling.toml"],
        ["--task", "slide", "--wrench", "observer", "--output", "actuator", "--arm", "--desired",
         "config/desired/slide.toml", "--task-file", SHORT_SLIDE, "--observer-bandwidth-torque", "50"], None, None),
    "px4_step": ("mavlink", ["--speedup", "2"],
                 ["--task", "step", "--task-file", SHORT_STEP, "--arm", "--output", "rates", *STEP_BODY], None, None),
    "px4_land_from_air": ("mavlink", ["--speedup", "3"], ["--task", "land"],
                          ["--task", "hover", "--arm", "--duration", "2"], None),
    "ardupilot_hover_rates": ("mavlink", ["--speedup", "3", "--autopilot", "ardupilot"],
                              ["--task", "hover", "--arm", "--duration", "2", "--set-guid-options",
                               "--thrust-source", "autopilot"], None, None),
    "px4_hover_dry_run": ("mavlink", ["--speedup", "3"],
                          ["--task", "hover", "--arm", "--dry-run", "--duration", "2"], None, None),
    "px4_hover_param_sets": ("mavlink", ["--speedup", "2", "--gcs", "udpin://127.0.0.1:0"],
                             ["--task", "hover", "--arm", "--duration", "4"], None, _action_param_sets),
    "px4_failsafe_nan_attitude": ("mavlink", ["--speedup", "3"],
                                  ["--task", "hover", "--arm", "--duration", "60"], None, _action_nan),
    "px4_failsafe_stale_position": ("mavlink", ["--speedup", "3"],
                                    ["--task", "hover", "--arm", "--duration", "60"], None, _action_stop_position),
    "mavsdk_px4_hover": ("mavsdk", ["--speedup", "2", "--autopilot", "px4"],
                         ["--task", "hover", "--arm", "--duration", "2"], None, None),
    "mavsdk_ardupilot_hover": ("mavsdk", ["--speedup", "2", "--autopilot", "ardupilot"],
                               ["--task", "hover", "--arm", "--duration", "2", "--set-guid-options",
                                "--thrust-source", "autopilot"], None, None),
    "mavsdk_px4_step": ("mavsdk", ["--speedup", "2", "--autopilot", "px4"],
                        ["--task", "step", "--task-file", SHORT_STEP, "--arm", *STEP_BODY], None, None),
}


def _files_of(argv: Sequence[str]) -> dict[str, str]:
    """The contents of the golden inputs the flight names (embedded in the header)."""
    return {a: (ROOT / a).read_text() for a in argv if a.startswith(INPUTS)}


async def record(name: str, outdir: Path, logdir: Path) -> Path:
    sys.path.insert(0, str(ROOT))
    from tests.app.emulator_harness import start_emulator

    backend, emu_args, argv0, pre_argv, action = FLIGHTS[name]
    argv = [*argv0, "--no-status"] + (["--backend", "mavsdk"] if backend == "mavsdk" else [])
    # the emulator's --gcs defaults to none in the harness; "--gcs" given here overrides it (last wins)
    work = Path(tempfile.mkdtemp(prefix=f"golden-{name}-", dir=logdir))
    msgs = (work / "app.log").open("w")
    async with start_emulator(*emu_args) as emu:
        if pre_argv is not None:  # an unrecorded flight first (e.g. take off and leave the vehicle in Hold)
            pre = build_app("mavlink", [*pre_argv, "--no-status"], work / "pre", time.monotonic, emu.api_url,
                            out=msgs)
            code = await pre.run()
            if code != 0:
                raise RuntimeError(f"{name}: pre-flight failed: {pre.stats.exit_reason}")
        inst = Instrument(backend)
        app = build_app(backend, argv, work / "app", inst.clock, emu.api_url, out=msgs)
        inst.attach(app)
        run = asyncio.create_task(app.run())
        if action is not None:
            act = asyncio.create_task(action(app, emu))
        code = await asyncio.wait_for(run, 300.0)
        if action is not None:
            act.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await act
    msgs.close()
    header = {"kind": "header", "version": FORMAT_VERSION, "backend": backend, "argv": argv,
              "emulator_args": emu_args, "commit": _git_rev(), "name": name, "files": _files_of(argv),
              "pre_flight_argv": pre_argv, "action": action.__name__ if action else None,
              "recorded_wall": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    end = {"kind": "end", "exit_kind": app.exit_kind, "stop_reason": app._stop_reason, "exit_code": code}
    path = outdir / f"{name}.jsonl.gz"
    write_recording(path, header, inst.events, end)
    outs = [e for e in inst.events if e["kind"] == "out"]
    print(f"{name}: exit {code} ({app._stop_reason}); {len(inst.events)} events, {len(outs)} outs, "
          f"{path.stat().st_size} bytes", flush=True)
    return path


async def main_async(names: Sequence[str], outdir: Path, logdir: Path) -> None:
    for n in names:
        await record(n, outdir, logdir)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("outdir", type=Path)
    ap.add_argument("names", nargs="*")
    ap.add_argument("--logdir", type=Path, default=Path(tempfile.gettempdir()) / "golden_logs")
    a = ap.parse_args()
    a.outdir.mkdir(parents=True, exist_ok=True)
    a.logdir.mkdir(parents=True, exist_ok=True)
    asyncio.run(main_async(a.names or list(FLIGHTS), a.outdir, a.logdir))


if __name__ == "__main__":
    main()
