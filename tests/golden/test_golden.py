"""Golden streams: flights recorded with the pre-refactor code give bit-identical setpoints through today's code.

Each file of data/ (format: README.md) holds every message the old app received, the supervisor's state changes
(marks) and every setpoint it computed. The replay feeds the messages through the real receive path of
:class:`~offboard.vehicle.mavlink_backend.MavlinkBackend` into a real
:class:`~offboard.flight.supervisor.FlightSupervisor` (no socket), applies the marks with the supervisor's own
factories (cycle, task, pre-task), and compares every setpoint bit for bit.
"""

from __future__ import annotations

import argparse
import gzip
import io
import json
import struct
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.config.fly import add_config_arguments, build_config
from offboard.flight.supervisor import FlightSupervisor
from offboard.output.adapters import Setpoint
from offboard.output.thrust import ThrustModel
from offboard.tasks.factory import make_task
from offboard.tasks.hover import HoverTask
from offboard.vehicle.mavlink_backend import MavlinkBackend
from offboard.vehicle.personality import personality_from_heartbeat

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
FILES = sorted((HERE / "data").glob("*.jsonl.gz"))
MAVLINK_FILES = [f for f in FILES if not f.name.startswith("mavsdk_")]


def load(path: Path) -> list[dict[str, Any]]:
    with gzip.open(path, "rt") as fh:
        return [json.loads(line) for line in fh]


class Clock:
    """The local clock of the replay: the recorded arrival time of the event being handled."""

    value = 0.0

    def __call__(self) -> float:
        return self.value


class _NoDeadline:
    """The stale-ATTITUDE deadline is a timer (an input, recorded as a 'timer' failsafe when it fires)."""

    def arm(self, seconds: float) -> None:
        return None

    def cancel(self) -> None:
        return None


def bits(values: list[float] | tuple[float, ...]) -> bytes:
    return b"".join(struct.pack("<d", float(v)) for v in values)


class Replay:
    """A supervisor and its MAVLink backend fed from a recording."""

    def __init__(self, header: dict[str, Any], tmp: Path) -> None:
        p = argparse.ArgumentParser()
        add_config_arguments(p)
        ns = p.parse_args(["--connect", "udpout://127.0.0.1:9", *header["argv"], "--log-dir", str(tmp)])
        self.cfg = build_config(ns)
        self.clock = Clock()
        self.backend = MavlinkBackend(self.cfg, local_clock=self.clock)
        self.sup = sup = FlightSupervisor(self.cfg, self.backend, out=io.StringIO(), local_clock=self.clock)
        sup._deadline = _NoDeadline()  # type: ignore[assignment]
        sup.recorder.open_csv(tmp / "replay.csv")
        self.backend.open_offline(sup)
        self.outs: list[tuple[float, str, tuple[float, ...], bool]] = []
        self.failsafes: list[str] = []
        send, failsafe = sup._send, sup.on_failsafe

        def capture(sp: Setpoint, arrival: float, rec: Any = None) -> None:
            self.outs.append((sp.t, ("neutral_" if sp.neutral else "") + sp.kind, sp.values,
                              sup.sending and not sup.opts.dry_run))
            send(sp, arrival, rec)

        def capture_failsafe(reason: str) -> None:
            if sup.sending or sup.phase in ("streaming", "active"):
                self.failsafes.append(reason)
            failsafe(reason)

        sup._send = capture  # type: ignore[method-assign]
        sup.on_failsafe = capture_failsafe  # type: ignore[method-assign]
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def mark(self, m: dict[str, Any]) -> None:
        """The supervisor state of the recording, built with the supervisor's own factories."""
        sup, cfg = self.sup, self.cfg
        if m["personality"] and sup.personality is None:
            sup.personality = personality_from_heartbeat(0, m["personality"])
        hover = m.get("thrust_model_hover")
        if hover is not None and sup.cycle is None:
            af = cfg.airframe
            sup.thrust_model = ThrustModel.from_hover(af.mass, af.gravity, hover, af.thrust_model_factor)
            sup.max_thrust = cfg.options.max_thrust_fraction * sup.thrust_model.total_max
        if m["home_z"] is not None and sup.cycle is None:
            sup.home_z = m["home_z"]
        if m["task_created"] and sup.cycle is None:
            assert sup.personality is not None and sup.home_z is not None
            sup.cycle = sup._make_cycle(sup.personality)
            sup.cycle.task = make_task(cfg.task, cfg.airframe, sup._position_loop(), sup.home_z)
        pre = m["pre_task"]
        if pre is not None and sup.cycle is not None and sup.cycle.pre_task is None:
            sup.cycle.pre_task = HoverTask(sup._position_loop(), sup.home_z or 0.0, cfg.task.altitude,
                                           tuple(pre["p0"]), pre["yaw"])
        sup.phase = m["phase"]
        sup.sending = m["sending"]
        if m["task_started"] and sup.cycle is not None:
            sup.cycle.start_task()
        sup.expected_mode = m["expected_mode"]
        sup._armed_in_task = bool(m.get("armed_in_task", False))

    def message(self, ev: dict[str, Any]) -> None:
        self.clock.value = ev["local"]
        msgs = self.parser.parse_buffer(bytes.fromhex(ev["buf"])) or []
        for msg in msgs:
            self.backend.feed(msg)


@pytest.mark.parametrize("path", MAVLINK_FILES, ids=lambda p: p.name.split(".")[0])
def test_mavlink_stream_gives_the_recorded_setpoints(path: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)  # the recorded argv names repository-relative files (tests/golden/inputs/...)
    events = load(path)
    header = events[0]
    assert header["kind"] == "header" and header["version"] == 1 and header["backend"] == "mavlink"
    r = Replay(header, tmp_path)
    want_outs: list[dict[str, Any]] = []
    want_failsafes: list[str] = []
    for ev in events[1:]:
        kind = ev["kind"]
        if kind == "mark":
            r.mark(ev)
        elif kind == "msg":
            r.message(ev)
        elif kind == "out":
            want_outs.append(ev)
        elif kind == "failsafe":
            if ev.get("source") == "timer":
                r.sup.on_failsafe(ev["reason"])
            else:
                want_failsafes.append(ev["reason"])
    assert len(r.outs) == len(want_outs)
    mismatches = []
    for i, (got, want) in enumerate(zip(r.outs, want_outs, strict=True)):
        t, kind, values, sent = got
        wv = want["values"]
        if kind == "neutral_actuator" or kind == "actuator":
            assert wv[4:] == [0.0, 0.0, 0.0, 0.0]
            wv = wv[:4]
        if (bits([t]) != bits([want["t"]]) or kind != want["type"] or bits(values) != bits(wv)
                or sent != want["sent"]):
            mismatches.append((i, got, want))
    assert not mismatches, f"{len(mismatches)} of {len(want_outs)} setpoints differ; first: {mismatches[0]}"
    assert r.failsafes == want_failsafes
    assert len(want_outs) > 400
